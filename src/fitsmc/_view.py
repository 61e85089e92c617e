"""Views of a flat float64 buffer as C-contiguous arrays, without numba's general ``reshape``;
arrays with shapes the compiled code knows (:func:`pin_shapes`).

Blocks carry their nominal model and scratch as flat arrays and carve them into (n, 3, 3), (n, 3)
... views on every update (:func:`fitsmc.arm.chain.unpack_model`, :func:`~fitsmc.arm.chain.work_from_buffer`).
numba lowers each ``reshape`` to an out-of-line call into its C helper
``numba_attempt_nocopy_reshape`` plus a shape normaliser: measured with ``perf`` on the kernel
scenario, 16 of them per FIT-SMC update were about 1 % of the whole process and more than any
other helper (issue 14 item 4).  :func:`view2` and :func:`view3` build the same view (same data pointer, shape
and C strides, layout ``C``, so every kernel keeps its compiled signature) in a few instructions.
Under ``NUMBA_DISABLE_JIT`` it is the slice and reshape it replaces.
"""

from __future__ import annotations

from ._jit import CACHE_KERNELS, JIT_DISABLED


def _view_py(a, off, shape):
    size = 1
    for s in shape:
        size *= s
    if off < 0 or off + size > a.shape[0]:
        raise ValueError("c_view: the view runs past the end of the buffer")
    return a[off:off + size].reshape(shape)


def _view2_py(a, off, d0, d1):
    return _view_py(a, off, (d0, d1))


def _view3_py(a, off, d0, d1, d2):
    return _view_py(a, off, (d0, d1, d2))


def _pin_shapes_py(arrays, shapes):
    differs = any(x.shape != tuple(d) for x, d in zip(arrays, shapes))
    return arrays, differs


if JIT_DISABLED:
    view2 = _view2_py
    view3 = _view3_py
    pin_shapes = _pin_shapes_py
else:
    import numba
    from numba.core import cgutils, types
    from numba.core.extending import intrinsic
    from numba.core.imputils import impl_ret_borrowed
    from numba.np.arrayobj import make_array, populate_array

    def _intp_dims(context, builder, value, tuple_type):
        """The entries of an integer tuple ``value`` as intp LLVM values."""
        return [context.cast(builder, d, t, types.intp) for d, t in zip(cgutils.unpack_tuple(builder, value), tuple_type)]

    def _populate_c(context, builder, out, ary, data, dims):
        """Fill the array struct ``out`` as a C-contiguous array of shape ``dims`` at ``data``,
        owned as ``ary`` is (its meminfo and parent): the last axis strides by the item size,
        each earlier one by the product of the later dims."""
        intp = context.get_value_type(types.intp)
        strides = [None] * len(dims)
        acc = ary.itemsize
        for k in range(len(dims) - 1, -1, -1):
            strides[k] = acc
            acc = builder.mul(acc, dims[k])
        populate_array(out, data=data, shape=[builder.bitcast(d, intp) for d in dims], strides=strides,
                       itemsize=ary.itemsize, meminfo=ary.meminfo, parent=ary.parent)

    @intrinsic
    def _c_view_unchecked(typingctx, a, off, shape):
        """``a[off:off + prod(shape)].reshape(shape)`` for a 1-D C-contiguous ``a``, unchecked."""
        if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
            return None
        if not (isinstance(off, types.Integer) and isinstance(shape, types.BaseTuple)
                and all(isinstance(s, types.Integer) for s in shape)):
            return None
        nd = len(shape)
        retty = a.copy(ndim=nd, layout="C")

        def codegen(context, builder, sig, args):
            aryty = sig.args[0]
            ary = make_array(aryty)(context, builder, args[0])
            out = make_array(sig.return_type)(context, builder)
            off_v = context.cast(builder, args[1], sig.args[1], types.intp)
            dims = _intp_dims(context, builder, args[2], sig.args[2])
            _populate_c(context, builder, out, ary, cgutils.gep(builder, ary.data, off_v), dims)
            return impl_ret_borrowed(context, builder, sig.return_type, out._getvalue())

        return retty(a, off, shape), codegen

    def _pin_types_ok(arrays, shapes):
        return (isinstance(arrays, types.BaseTuple) and isinstance(shapes, types.BaseTuple)
                and len(arrays) == len(shapes)
                and all(isinstance(a, types.Array) and a.layout == "C" and isinstance(d, types.BaseTuple)
                        and len(d) == a.ndim and all(isinstance(x, types.Integer) for x in d)
                        for a, d in zip(arrays, shapes)))

    @intrinsic
    def pin_shapes(typingctx, arrays, shapes):
        """``(arrays, differs)``: the tuple (or named tuple) of C-contiguous ``arrays`` itself, each
        array's shape taken by the compiled code from its entry of ``shapes`` (a tuple of integer
        tuples), and whether any array's shape differs from it (then the arrays must not be used).
        Where ``shapes`` holds compile-time constants, LLVM knows every loop bound and index
        stride over the arrays (:func:`fitsmc.loop.joint_count`).  One intrinsic for a whole
        tuple: the loop pins 45 arrays, and a kernel per array (inlined, with a tuple comparison
        and a raise each) made the loop's compile 11.6-15.9 s against 8.4-11.0 s unpinned (one
        process, blocks cached, a slow phase of the VM); with this intrinsic it took 7.7 s against
        7.9-10.7 s."""
        if not _pin_types_ok(arrays, shapes):
            return None

        def codegen(context, builder, sig, args):
            tup_ty, shapes_ty = sig.args
            members = cgutils.unpack_tuple(builder, args[0])
            dims_all = cgutils.unpack_tuple(builder, args[1])
            differs = cgutils.false_bit
            out_members = []
            for aty, val, dty, dval in zip(tup_ty, members, shapes_ty, dims_all):
                ary = make_array(aty)(context, builder, val)
                dims = _intp_dims(context, builder, dval, dty)
                for have, want in zip(cgutils.unpack_tuple(builder, ary.shape), dims):
                    differs = builder.or_(differs, builder.icmp_signed("!=", have, want))
                out = make_array(aty)(context, builder)
                _populate_c(context, builder, out, ary, ary.data, dims)
                out_members.append(impl_ret_borrowed(context, builder, aty, out._getvalue()))
            pinned = context.make_tuple(builder, tup_ty, out_members)
            return context.make_tuple(builder, sig.return_type, [pinned, differs])

        return types.Tuple((arrays, types.boolean))(arrays, shapes), codegen

    @numba.njit(inline="always", cache=CACHE_KERNELS)
    def view2(a, off, d0, d1):
        """A C-contiguous (d0, d1) view of ``a[off:off + d0 d1]`` (ValueError past the end)."""
        if off < 0 or off + d0 * d1 > a.shape[0]:
            raise ValueError("c_view: the view runs past the end of the buffer")
        return _c_view_unchecked(a, off, (d0, d1))

    @numba.njit(inline="always", cache=CACHE_KERNELS)
    def view3(a, off, d0, d1, d2):
        """A C-contiguous (d0, d1, d2) view of ``a[off:off + d0 d1 d2]`` (ValueError past the end)."""
        if off < 0 or off + d0 * d1 * d2 > a.shape[0]:
            raise ValueError("c_view: the view runs past the end of the buffer")
        return _c_view_unchecked(a, off, (d0, d1, d2))


__all__ = ["pin_shapes", "view2", "view3"]

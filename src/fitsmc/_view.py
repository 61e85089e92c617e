"""Views of a flat float64 buffer as C-contiguous arrays, without numba's general ``reshape``.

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


if JIT_DISABLED:
    view2 = _view2_py
    view3 = _view3_py
else:
    import numba
    from numba.core import cgutils, types
    from numba.core.extending import intrinsic
    from numba.core.imputils import impl_ret_borrowed
    from numba.np.arrayobj import make_array, populate_array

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
            intp = context.get_value_type(types.intp)
            off_v = context.cast(builder, args[1], sig.args[1], types.intp)
            dims = [context.cast(builder, d, t, types.intp)
                    for d, t in zip(cgutils.unpack_tuple(builder, args[2]), sig.args[2])]
            itemsize = ary.itemsize
            # C strides: the last axis itemsize, each earlier one the product of the later dims
            strides = [None] * nd
            acc = itemsize
            for k in range(nd - 1, -1, -1):
                strides[k] = acc
                acc = builder.mul(acc, dims[k])
            data = cgutils.gep(builder, ary.data, off_v)
            populate_array(out, data=data, shape=[builder.bitcast(d, intp) for d in dims], strides=strides,
                           itemsize=itemsize, meminfo=ary.meminfo, parent=ary.parent)
            return impl_ret_borrowed(context, builder, sig.return_type, out._getvalue())

        return retty(a, off, shape), codegen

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


__all__ = ["view2", "view3"]

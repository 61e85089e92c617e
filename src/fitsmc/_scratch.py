"""Zeroed float64 scratch arrays that a kernel compiled without NRT allocates for itself.

Why (issue 14 item 4): the plant step's scratch (:class:`fitsmc.plant.PlantWork`) reached
:func:`fitsmc.loop.run_loop` as arguments, and LLVM must assume that arrays passed in may
overlap one another and the state and bus vectors: every store into a scratch row forced the
values it had in registers from the others to be loaded again.  The hand-fused kernel allocates
its scratch itself and did not pay that.  Measured on the plant step alone: 1,971 ns/step with
the scratch passed in, 1,808 ns/step with it allocated inside the function (bitwise the same
trajectory); in :func:`fitsmc.loop.run_loop` with these arrays, 25,374 -> 24,502 instructions of
the loop's code per plant step (callgrind, the bench's kernel scenario).  The rest of the gap to
the hand-fused kernel is elsewhere (issue 14's notes).

:func:`zeros1` ... :func:`zeros3` build C-contiguous arrays (the type of ``np.zeros``, so every
kernel keeps its compiled signature) on memory from ``calloc``, whose return LLVM is told is
``noalias``: distinct from every other pointer the function sees.  They carry no meminfo (no
reference count, usable where NRT is off), so the caller frees each with :func:`free` before
it returns; nothing else may keep them.  ``calloc`` failing gives an array with a NULL data
pointer, which :func:`is_null` reports.  Numba's own ``np.zeros`` would need NRT in the loop,
whose reference counting of the model tuples cost 2x there (``fitsmc.loop``).

Under ``NUMBA_DISABLE_JIT`` they are ``np.zeros`` and :func:`free` does nothing.
"""

from __future__ import annotations

import numpy as np

from ._jit import JIT_DISABLED

if JIT_DISABLED:
    def zeros1(d0):
        return np.zeros(d0)

    def zeros2(d0, d1):
        return np.zeros((d0, d1))

    def zeros3(d0, d1, d2):
        return np.zeros((d0, d1, d2))

    def free(a):
        return None

    def is_null(a):
        return False

    def any_null(arrays):
        return False

    def free_all(arrays):
        return None
else:
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.core.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    def _libc(builder, name, ret, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ret, args), name)
        if name == "calloc" and "noalias" not in fn.return_value.attributes:
            # C's calloc returns storage no other live pointer reaches
            fn.return_value.add_attribute("noalias")
        return fn

    def _is_int(*ts):
        return all(isinstance(t, types.Integer) for t in ts)

    def _calloc_codegen(context, builder, sig, args):
        """A zeroed C-contiguous float64 array of the integer dimensions ``args`` from calloc,
        without meminfo; NULL data when calloc fails."""
        nd = len(args)
        intp = context.get_value_type(types.intp)
        dims = [context.cast(builder, d, t, types.intp) for d, t in zip(args, sig.args)]
        zero = ir.Constant(intp, 0)
        one = ir.Constant(intp, 1)
        itemsize = ir.Constant(intp, 8)
        strides = [None] * nd
        acc = itemsize
        count = one
        overflow = ir.Constant(ir.IntType(1), 0)
        for k in range(nd - 1, -1, -1):
            strides[k] = acc
            d = builder.select(builder.icmp_signed(">", dims[k], zero), dims[k], zero)
            dims[k] = d
            acc = builder.mul(acc, d)
            prod = builder.smul_with_overflow(count, d)
            count = builder.extract_value(prod, 0)
            overflow = builder.or_(overflow, builder.extract_value(prod, 1))
        # calloc(0, 8) may return NULL on success: ask for one element at least; an element
        # count past intp asks for SIZE_MAX elements, which calloc refuses (NULL)
        count = builder.select(builder.icmp_signed(">", count, zero), count, one)
        count = builder.select(overflow, ir.Constant(intp, -1), count)
        calloc = _libc(builder, "calloc", cgutils.voidptr_t, [intp, intp])
        raw = builder.call(calloc, [count, itemsize])
        data = builder.bitcast(raw, context.get_value_type(types.float64).as_pointer())
        out = make_array(sig.return_type)(context, builder)
        populate_array(out, data=data, shape=dims, strides=strides, itemsize=itemsize, meminfo=None)
        return out._getvalue()

    # intrinsics, not njit functions: a call is lowered in place, where an ``inline="always"``
    # wrapper is translated from bytecode and typed again at every call site (the loop's 14
    # allocations, 14 checks and 28 frees cost ~1 s of its first JIT that way, measured)
    @intrinsic
    def zeros1(typingctx, d0):
        if not _is_int(d0):
            return None
        return types.Array(types.float64, 1, "C")(d0), _calloc_codegen

    @intrinsic
    def zeros2(typingctx, d0, d1):
        if not _is_int(d0, d1):
            return None
        return types.Array(types.float64, 2, "C")(d0, d1), _calloc_codegen

    @intrinsic
    def zeros3(typingctx, d0, d1, d2):
        if not _is_int(d0, d1, d2):
            return None
        return types.Array(types.float64, 3, "C")(d0, d1, d2), _calloc_codegen

    def _is_null_bit(context, builder, ty, val):
        """i1: the data pointer of array ``val`` (numba type ``ty``) is NULL."""
        # LLVM may drop an allocation whose data is never needed and then take this as False
        # (allocation elision, legal in C, and right: nothing needs that memory); in the loop's
        # optimised IR 13 of the 14 scratch allocations remain, with their checks
        # (inspect_llvm on an empty cache: 13 calloc, 26 free calls, error path and exit)
        intp = context.get_value_type(types.intp)
        addr = builder.ptrtoint(make_array(ty)(context, builder, val).data, intp)
        return builder.icmp_unsigned("==", addr, ir.Constant(intp, 0))

    def _free_one(context, builder, ty, val):
        free_fn = _libc(builder, "free", ir.VoidType(), [cgutils.voidptr_t])
        builder.call(free_fn, [builder.bitcast(make_array(ty)(context, builder, val).data, cgutils.voidptr_t)])

    @intrinsic
    def free(typingctx, a):
        """Release an array of :func:`zeros1` ... :func:`zeros3` (free(NULL) is a no-op)."""
        if not isinstance(a, types.Array):
            return None

        def codegen(context, builder, sig, args):
            _free_one(context, builder, sig.args[0], args[0])
            return context.get_dummy_value()

        return types.none(a), codegen

    @intrinsic
    def is_null(typingctx, a):
        """True when the allocation of ``a`` failed."""
        if not isinstance(a, types.Array):
            return None

        def codegen(context, builder, sig, args):
            return _is_null_bit(context, builder, sig.args[0], args[0])

        return types.boolean(a), codegen

    def _arrays(t):
        return isinstance(t, types.BaseTuple) and len(t) >= 1 and all(isinstance(x, types.Array) for x in t)

    # one call for all of a kernel's scratch: 14 calls and a chain of 13 `or` branches were ~250
    # numba-IR statements of the loop, typed, lowered and optimised on every first JIT
    @intrinsic
    def any_null(typingctx, arrays):
        """True when the allocation of any array of the tuple ``arrays`` failed."""
        if not _arrays(arrays):
            return None

        def codegen(context, builder, sig, args):
            out = ir.Constant(ir.IntType(1), 0)
            for ty, val in zip(sig.args[0], cgutils.unpack_tuple(builder, args[0])):
                out = builder.or_(out, _is_null_bit(context, builder, ty, val))
            return out

        return types.boolean(arrays), codegen

    @intrinsic
    def free_all(typingctx, arrays):
        """Release every array of the tuple ``arrays`` (each from :func:`zeros1` ... :func:`zeros3`)."""
        if not _arrays(arrays):
            return None

        def codegen(context, builder, sig, args):
            for ty, val in zip(sig.args[0], cgutils.unpack_tuple(builder, args[0])):
                _free_one(context, builder, ty, val)
            return context.get_dummy_value()

        return types.none(arrays), codegen

__all__ = ["zeros1", "zeros2", "zeros3", "free", "is_null", "any_null", "free_all"]

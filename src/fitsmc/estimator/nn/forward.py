"""Forward-pass kernels of the friction network (Eq. 23) on the packed vector.

Online adaptation (Eq. 56 with the sign corrected, ``dQ/dt = -zeta1 P w``) acts on the physical
output weights ``Q`` and bias ``c``; :func:`nn_forward_with_weights` takes the adapted ``Q, c``
directly.  Layout and input clamp: :mod:`fitsmc.estimator.nn.packed`.

The activation runs as one loop over a whole hidden layer (:func:`tansig_layer`; the estimator
block passes every joint's layer at once), with an exponential that LLVM can vectorise
(:func:`exp_poly`): libm's ``exp`` is an opaque call, one per neuron, and numba vectorises
transcendental functions only with Intel's SVML, which pip's llvmlite lacks (``numba -s``: "SVML
Operational: False").  Measured (numba 0.68, AMD EPYC KVM guest, AVX-512), 40 activations (the
paper run's 4 joints x 10 neurons per control update): 220-340 ns with libm's ``exp``, 95 ns with
:func:`exp_poly`.
"""

from __future__ import annotations

from ..._jit import JIT_DISABLED, kernel
from .packed import INPUT_CLAMP, TANSIG_FLOOR

__all__ = ["exp_poly", "tansig", "tansig_layer", "nn_preactivation_packed", "nn_hidden_packed", "nn_output",
           "nn_forward_with_weights", "nn_forward_packed"]

if JIT_DISABLED:
    import struct

    def _f64_bits(x):
        return struct.unpack("<q", struct.pack("<d", x))[0]

    def _bits_f64(i):
        # int64 wrap-around, as the compiled shift
        return struct.unpack("<d", struct.pack("<Q", i & 0xFFFFFFFFFFFFFFFF))[0]
else:
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def _f64_bits(typingctx, x):
        """The IEEE-754 bits of a float64 as an int64 (an LLVM bitcast, vectorisable)."""
        def codegen(context, builder, sig, args):
            return builder.bitcast(args[0], context.get_value_type(types.int64))
        return types.int64(types.float64), codegen

    @intrinsic
    def _bits_f64(typingctx, i):
        """The float64 whose IEEE-754 bits are the int64 ``i``."""
        def codegen(context, builder, sig, args):
            return builder.bitcast(args[0], context.get_value_type(types.float64))
        return types.float64(types.int64), codegen

#: Cody-Waite reduction by ln 2 (fdlibm's split: LN2_HI has 21 trailing zero bits, so k LN2_HI is
#: exact for |k| < 2^21), and the round-to-nearest shifter 1.5 * 2^52
_INV_LN2 = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_SHIFTER = 6755399441055744.0
#: 1/k! for k = 2..13: Taylor to degree 13 on |r| <= ln2/2 leaves 0.347^14/14! = 4e-18 relative
_C2, _C3, _C4, _C5, _C6, _C7 = 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040
_C8, _C9, _C10, _C11, _C12, _C13 = 1 / 40320, 1 / 362880, 1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800


@kernel(forceinline=True, refcount=False)
def exp_poly(x):
    """``e^x`` for ``-700 <= x <= 700`` without a call, so that a loop of it vectorises.

    ``x = k ln2 + r`` (``k`` rounded by the shifter, ``|r| <= ln2/2``), ``e^r`` by Horner on its
    Taylor series to degree 13, times ``2^k`` built in the exponent bits.  Within 1 ulp of
    ``np.exp`` (``tests/test_nn.py``); no branch, no table.  Outside the range the exponent bits
    wrap: callers clamp (:func:`tansig` passes ``|x| <= 2 TANSIG_FLOOR``).  NaN gives NaN."""
    t = x * _INV_LN2 + _SHIFTER
    kf = t - _SHIFTER
    r = (x - kf * _LN2_HI) - kf * _LN2_LO
    p = _C13
    p = p * r + _C12
    p = p * r + _C11
    p = p * r + _C10
    p = p * r + _C9
    p = p * r + _C8
    p = p * r + _C7
    p = p * r + _C6
    p = p * r + _C5
    p = p * r + _C4
    p = p * r + _C3
    p = p * r + _C2
    p = p * r + 1.0
    p = p * r + 1.0
    k = _f64_bits(t) - _f64_bits(_SHIFTER)
    return p * _bits_f64((k + 1023) << 52)


@kernel(forceinline=True, refcount=False)
def tansig(n):
    """Eq. 23's tan-sigmoid, MATLAB's formula ``2 / (1 + exp(-2 n)) - 1`` (the NumPy statement and
    its source: :func:`fitsmc.estimator.nn.packed.tansig`), with :func:`exp_poly` for ``exp``.

    ``n`` is first clamped to ``[-TANSIG_FLOOR, TANSIG_FLOOR]``: beyond it the formula rounds to
    exactly -1 or 1 (``2 e^{-2|n|} < 2^-53``), and so does the clamped value; ``exp`` would
    overflow past ``n = -354`` (inf in numba, ``OverflowError`` in Python without the JIT).  The
    clamp is two selects, so a loop of it still vectorises.  NaN stays NaN (it fails both
    comparisons).  Against the formula with libm's ``exp``: within 4.5e-16 absolute (2 ulp of 1)."""
    m = n
    if m > TANSIG_FLOOR:
        m = TANSIG_FLOOR
    if m < -TANSIG_FLOOR:
        m = -TANSIG_FLOOR
    return 2.0 / (1.0 + exp_poly(-2.0 * m)) - 1.0


@kernel(forceinline=True, refcount=False)
def tansig_layer(a):
    """:func:`tansig` of every entry of the 1-D contiguous ``a``, in place (one vectorised loop)."""
    for j in range(a.shape[0]):
        a[j] = tansig(a[j])


@kernel(forceinline=True, refcount=False)
def _scaled_input(p, oxmin, oxmax, x, i):
    """Input ``i`` of ``x`` scaled to [-1, 1] by the packed ``x_min``/``x_max``, clamped to
    ``+-INPUT_CLAMP`` (:func:`fitsmc.estimator.nn.packed.scale_inputs`)."""
    lo = p[oxmin + i]
    xs = (x[i] - lo) * (2.0 / (p[oxmax + i] - lo)) - 1.0
    if xs > INPUT_CLAMP:
        xs = INPUT_CLAMP
    elif xs < -INPUT_CLAMP:
        xs = -INPUT_CLAMP
    return xs


@kernel(forceinline=True, refcount=False)
def nn_preactivation_packed(p, x, P_out):
    """Hidden-layer input ``W1 xs + b1`` (Eq. 23, before the activation) for one input ``x``
    (n_in,) into ``P_out`` (H,); ``xs`` is ``x`` scaled to [-1, 1] and clamped.

    ``p`` is the packed vector (see module docstring).  No allocation, no validation.  Each
    neuron's sum is ``((b_j + W_j0 xs_0) + W_j1 xs_1) + ...``, in that order.  For the network's
    three inputs (:data:`~fitsmc.estimator.nn.packed.N_INPUTS`) the scaled inputs stay in
    registers and each sum in one, then one store per neuron; the general loop accumulates in
    ``P_out``, whose every store the compiler must reload since it may alias ``p`` (measured, the
    paper run's estimator update with 4 joints x 10 neurons: 411 -> ~330 ns with the adaptation's
    hoisted step, bit for bit the same; ``tests/test_nn.py`` checks both paths against NumPy).
    """
    H = int(p[0])
    n = int(p[1])
    ow = 2
    ob = ow + H * n
    oxmin = ob + 2 * H + 1
    oxmax = oxmin + n
    if n == 3:
        x0 = _scaled_input(p, oxmin, oxmax, x, 0)
        x1 = _scaled_input(p, oxmin, oxmax, x, 1)
        x2 = _scaled_input(p, oxmin, oxmax, x, 2)
        for j in range(H):
            o = ow + 3 * j
            P_out[j] = ((p[ob + j] + p[o] * x0) + p[o + 1] * x1) + p[o + 2] * x2
        return
    for j in range(H):
        P_out[j] = p[ob + j]
    # scale each input once (the same sums, in the same order, as a per-neuron loop)
    for i in range(n):
        xs = _scaled_input(p, oxmin, oxmax, x, i)
        for j in range(H):
            P_out[j] += p[ow + j * n + i] * xs


@kernel(refcount=False)
def nn_hidden_packed(p, x, P_out):
    """Hidden-layer output P (Eq. 23) for one input ``x`` (n_in,) into ``P_out`` (H,).

    ``p`` is the packed vector (see module docstring).  No allocation, no validation.
    """
    nn_preactivation_packed(p, x, P_out)
    tansig_layer(P_out)


@kernel(forceinline=True, refcount=False)
def nn_output(Q, c, P):
    """The linear output layer of Eq. 23, ``c + P . Q`` (summed in the order of ``P``)."""
    acc = c
    for j in range(P.shape[0]):
        acc += Q[j] * P[j]
    return acc


@kernel(refcount=False)
def nn_forward_with_weights(p, x, Q, c, P_out):
    """Estimated friction torque ``P . Q + c`` with externally supplied (adapted) ``Q`` (H,), ``c``.

    The hidden layer comes from the packed vector ``p``; ``P_out`` (H,) receives P.
    """
    nn_hidden_packed(p, x, P_out)
    return nn_output(Q, c, P_out)


@kernel(refcount=False)
def nn_forward_packed(p, x, P_out):
    """Estimated friction torque ``P . Q + c`` [N m] with the packed (offline) ``Q, c``."""
    nn_hidden_packed(p, x, P_out)
    H = int(p[0])
    n = int(p[1])
    oq = 2 + H * n + H
    return nn_output(p[oq:oq + H], p[oq + H], P_out)

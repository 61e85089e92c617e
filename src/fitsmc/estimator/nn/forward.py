"""Forward-pass kernels of the friction network (Eq. 23) on the packed vector.

Online adaptation (Eq. 56 with the sign corrected, ``dQ/dt = -zeta1 P w``) acts on the physical
output weights ``Q`` and bias ``c``; :func:`nn_forward_with_weights` takes the adapted ``Q, c``
directly.  Layout and input clamp: :mod:`fitsmc.estimator.nn.packed`.
"""

from __future__ import annotations

import math

from ..._jit import kernel
from .packed import INPUT_CLAMP, TANSIG_FLOOR

__all__ = ["tansig", "nn_hidden_packed", "nn_forward_with_weights", "nn_forward_packed"]


@kernel(forceinline=True, refcount=False)
def tansig(n):
    """Eq. 23's tan-sigmoid, MATLAB's formula ``2 / (1 + exp(-2 n)) - 1`` (the NumPy statement and
    its source: :func:`fitsmc.estimator.nn.packed.tansig`).

    Below ``n = -TANSIG_FLOOR`` the formula rounds to exactly -1 (``2 e^{2n} < 2^-53``), which is
    returned without calling ``exp``: that call would overflow past ``n = -354`` (inf in numba,
    ``OverflowError`` in Python without the JIT).  NaN stays NaN."""
    if n < -TANSIG_FLOOR:
        return -1.0
    return 2.0 / (1.0 + math.exp(-2.0 * n)) - 1.0


@kernel(refcount=False)
def nn_hidden_packed(p, x, P_out):
    """Hidden-layer output P (Eq. 23) for one input ``x`` (n_in,) into ``P_out`` (H,).

    ``p`` is the packed vector (see module docstring).  No allocation, no validation.
    """
    H = int(p[0])
    n = int(p[1])
    ow = 2
    ob = ow + H * n
    oxmin = ob + 2 * H + 1
    oxmax = oxmin + n
    for j in range(H):
        P_out[j] = p[ob + j]
    # scale each input once (the same sums, in the same order, as a per-neuron loop)
    for i in range(n):
        lo = p[oxmin + i]
        xs = (x[i] - lo) * (2.0 / (p[oxmax + i] - lo)) - 1.0
        if xs > INPUT_CLAMP:
            xs = INPUT_CLAMP
        elif xs < -INPUT_CLAMP:
            xs = -INPUT_CLAMP
        for j in range(H):
            P_out[j] += p[ow + j * n + i] * xs
    for j in range(H):
        P_out[j] = tansig(P_out[j])


@kernel(refcount=False)
def nn_forward_with_weights(p, x, Q, c, P_out):
    """Estimated friction torque ``P . Q + c`` with externally supplied (adapted) ``Q`` (H,), ``c``.

    The hidden layer comes from the packed vector ``p``; ``P_out`` (H,) receives P.
    """
    nn_hidden_packed(p, x, P_out)
    acc = c
    for j in range(P_out.shape[0]):
        acc += Q[j] * P_out[j]
    return acc


@kernel(refcount=False)
def nn_forward_packed(p, x, P_out):
    """Estimated friction torque ``P . Q + c`` [N m] with the packed (offline) ``Q, c``."""
    nn_hidden_packed(p, x, P_out)
    H = int(p[0])
    n = int(p[1])
    oq = 2 + H * n + H
    acc = p[oq + H]
    for j in range(H):
        acc += p[oq + j] * P_out[j]
    return acc

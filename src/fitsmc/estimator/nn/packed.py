"""Packed format of the friction network: one flat float64 vector read by the kernels.

Layout (:meth:`~fitsmc.estimator.nn.FrictionNN.pack`)::

    [H, n_in, W1 (H*n_in, row-major: W1[j, i] at 2 + j*n_in + i), b1 (H), Q (H), c,
     x_min (n_in), x_max (n_in)]                                   length 2 + H (n_in + 2) + 1 + 2 n_in

``W1, b1`` act on the mapminmax-scaled input; ``Q, c`` are in physical output units, so the packed
forward pass never needs the output scaling.  59 entries for the 3-10-1 net.

Input saturation: the kernels and the NumPy forward pass clamp each *scaled* input to
``+-INPUT_CLAMP`` before the hidden layer, so any finite or infinite input gives a finite,
saturated output (tansig); NaN inputs still propagate (the simulation detects divergence by NaN).
:func:`scale_inputs` and :func:`tansig` are the one NumPy statement of the scaling and of the
hidden layer's activation that the kernels repeat per sample.
"""

from __future__ import annotations

import numpy as np

__all__ = ["N_INPUTS", "INPUT_CLAMP", "packed_size", "packed_layout", "validate_packed",
           "packed_output_layer", "scale_inputs", "tansig"]

N_INPUTS = 3                 # X = [z, zdot, v]
INPUT_CLAMP = 1e100          # scaled inputs are clamped to +-INPUT_CLAMP (see module docstring)
#: below n = -TANSIG_FLOOR, tansig(n) = 2 / (1 + e^-2n) - 1 rounds to exactly -1 (2 e^2n < 2^-53)
TANSIG_FLOOR = 20.0
_HEADER = 2                  # [H, n_in]


# ============================================================================ packed vector
def packed_size(hidden_units: int, n_in: int = N_INPUTS) -> int:
    """Length of the packed vector of an ``n_in``-``hidden_units``-1 net."""
    return _HEADER + hidden_units * (n_in + 2) + 1 + 2 * n_in


def packed_layout(hidden_units: int, n_in: int = N_INPUTS) -> dict:
    """Slices of each block in the packed vector: keys W1, b1, Q, c, x_min, x_max."""
    H, n = int(hidden_units), int(n_in)
    o = _HEADER
    out = {"W1": slice(o, o + H * n)}
    o += H * n
    out["b1"] = slice(o, o + H)
    o += H
    out["Q"] = slice(o, o + H)
    o += H
    out["c"] = slice(o, o + 1)
    o += 1
    out["x_min"] = slice(o, o + n)
    o += n
    out["x_max"] = slice(o, o + n)
    return out


def validate_packed(p) -> np.ndarray:
    """Check a packed vector (header, length, finiteness, x_max > x_min); return it as float64."""
    a = np.asarray(p)
    if a.ndim != 1 or a.dtype.kind not in "fiu":
        raise ValueError(f"packed vector must be a 1-D float array, got dtype {a.dtype}, shape {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.size < _HEADER:
        raise ValueError(f"packed vector too short ({a.size} entries) for the [H, n_in] header")
    H, n = a[0], a[1]
    if not (np.isfinite(H) and np.isfinite(n) and H == int(H) and n == int(n) and H >= 1 and n >= 1):
        raise ValueError(f"packed header [H, n_in] must be positive integers, got [{H}, {n}]")
    H, n = int(H), int(n)
    if a.size != packed_size(H, n):
        raise ValueError(f"packed vector for H={H}, n_in={n} must have {packed_size(H, n)} entries, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError("packed vector must be finite")
    lay = packed_layout(H, n)
    if np.any(a[lay["x_max"]] <= a[lay["x_min"]]):
        raise ValueError("packed vector: x_max must be > x_min in every input")
    return a


def packed_output_layer(p):
    """``(Q, c)`` copied out of a packed vector: the initial state of the online adaptation."""
    a = validate_packed(p)
    lay = packed_layout(int(a[0]), int(a[1]))
    return a[lay["Q"]].copy(), float(a[lay["c"]][0])



def scale_inputs(X, x_min, x_max):
    """mapminmax to [-1, 1] with the clamp of the module docstring (same formula as the kernel)."""
    Xs = (X - x_min) * (2.0 / (x_max - x_min)) - 1.0
    return np.clip(Xs, -INPUT_CLAMP, INPUT_CLAMP)


def tansig(n):
    """The hidden layer's tan-sigmoid of Eq. 23 as MATLAB's ``tansig`` computes it (the paper's
    network is MATLAB's, research notes Sec. 1e): ``a = 2 / (1 + exp(-2 n)) - 1``.

    MathWorks documents that formula as tansig's algorithm, "mathematically equivalent to
    tanh(N)" (https://www.mathworks.com/help/deeplearning/ref/tansig.html), and until R2021a
    added that it is faster than tanh "with very small numerical differences"
    (https://www.mathworks.com/help/releases/R2021a/deeplearning/ref/tansig.html).  Measured here: within
    3.4e-16 of ``np.tanh`` (absolute, 1.5 ulp of 1) on [-20, 20] and beyond; not to a few ulp
    relative near 0, where ``1 + exp(-2 n)`` absorbs ``n`` (exactly 0 for ``|n| < 8e-17``, and
    +0.0 for -0.0), and the kernel form (:func:`fitsmc.estimator.nn.forward.tansig`) 2.1x (a
    dependent chain) to 3.7x (independent calls) faster than libm's ``tanh`` in numba.  The
    paper run calls it 40 times per control update; with it the run took 0.170 s against
    0.180 s (issue 14).  The training, :meth:`FrictionNN.hidden` and the online kernels all use
    this formula, though not bit for bit: the kernel takes ``exp`` from a vectorisable polynomial
    (:func:`fitsmc.estimator.nn.forward.exp_poly`, within 1 ulp of libm's; one loop over the 40
    activations, the paper run 4 % faster), so this function and the kernel's differ by up to
    4.5e-16 on a fraction of a per cent of arguments (``np.tanh`` and ``math.tanh`` did on a
    quarter).  ``n`` far below
    :data:`TANSIG_FLOOR` gives exactly -1, as the formula rounds there (``exp`` would overflow
    past -354).  Float64 out, of ``n``'s shape; a scalar for a scalar, as ``np.tanh`` gives.
    """
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(over="ignore"):
        a = 2.0 / (1.0 + np.exp(-2.0 * n)) - 1.0
    return np.where(n < -TANSIG_FLOOR, -1.0, a)[()]

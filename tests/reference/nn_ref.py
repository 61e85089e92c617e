"""Slow, loop-based NumPy reference of the FrictionNN forward pass (for tests only).

Written from the definitions (MATLAB mapminmax, Eq. 23) independently of
``fitsmc.estimator.nn``: explicit loops over samples, neurons and inputs.
"""

from __future__ import annotations

import math

import numpy as np

from .twins import twin


def mapminmax_apply(x, x_min, x_max, y_min=-1.0, y_max=1.0):
    """MATLAB mapminmax forward: y = (y_max - y_min) (x - x_min) / (x_max - x_min) + y_min."""
    return (y_max - y_min) * (x - x_min) / (x_max - x_min) + y_min


def mapminmax_reverse(y, x_min, x_max, y_min=-1.0, y_max=1.0):
    """MATLAB mapminmax reverse: x = (y - y_min) (x_max - x_min) / (y_max - y_min) + x_min."""
    return (y - y_min) * (x_max - x_min) / (y_max - y_min) + x_min


def _clamp(v, bound=1e100):
    if v > bound:
        return bound
    if v < -bound:
        return -bound
    return v


def hidden_ref(W1, b1, x_min, x_max, X):
    """P[k, j] = tanh(sum_i W1[j, i] xs[k, i] + b1[j]) with xs the mapminmax-scaled input."""
    X = np.asarray(X, dtype=float)
    H, n = W1.shape
    P = np.empty((X.shape[0], H))
    for k in range(X.shape[0]):
        xs = [_clamp(mapminmax_apply(float(X[k, i]), float(x_min[i]), float(x_max[i]))) for i in range(n)]
        for j in range(H):
            s = float(b1[j])
            for i in range(n):
                s += float(W1[j, i]) * xs[i]
            P[k, j] = math.tanh(s)
    return P


def predict_ref(W1, b1, w2, b2, x_min, x_max, y_min, y_max, X):
    """Physical output: mapminmax-reverse of the scaled linear output sum_j w2_j P_j + b2."""
    P = hidden_ref(W1, b1, x_min, x_max, X)
    out = np.empty(P.shape[0])
    for k in range(P.shape[0]):
        ys = float(b2)
        for j in range(P.shape[1]):
            ys += float(w2[j]) * P[k, j]
        out[k] = mapminmax_reverse(ys, y_min, y_max)
    return out


def physical_layer_ref(w2, b2, y_min, y_max):
    """Q, c with reverse(w2 . P + b2) = Q . P + c: Q = w2 (y_max - y_min)/2, c = reverse(b2)."""
    Q = np.array([float(w) * (y_max - y_min) / 2.0 for w in w2])
    c = mapminmax_reverse(float(b2), y_min, y_max)
    return Q, c


def unpack_ref(p):
    """Parse the packed layout [H, n_in, W1 (row-major), b1, Q, c, x_min, x_max] by walking it."""
    p = list(map(float, p))
    H, n = int(p[0]), int(p[1])
    pos = 2
    W1 = np.zeros((H, n))
    for j in range(H):
        for i in range(n):
            W1[j, i] = p[pos]
            pos += 1
    b1 = np.array(p[pos:pos + H]); pos += H
    Q = np.array(p[pos:pos + H]); pos += H
    c = p[pos]; pos += 1
    x_min = np.array(p[pos:pos + n]); pos += n
    x_max = np.array(p[pos:pos + n]); pos += n
    assert pos == len(p), "packed vector longer than its layout"
    return W1, b1, Q, c, x_min, x_max


@twin("estimator", "nn")
def packed_forward_ref(p, X, Q=None, c=None):
    """Forward pass from a packed vector, optionally with replacement output weights Q, c."""
    W1, b1, Qp, cp, x_min, x_max = unpack_ref(p)
    Q = Qp if Q is None else Q
    c = cp if c is None else c
    P = hidden_ref(W1, b1, x_min, x_max, X)
    out = np.empty(P.shape[0])
    for k in range(P.shape[0]):
        s = float(c)
        for j in range(P.shape[1]):
            s += float(Q[j]) * P[k, j]
        out[k] = s
    return out, P

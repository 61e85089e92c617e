"""Slow pure-Python references of the velocity observers (tests only).

Written from the equations, independently of :mod:`fitsmc.observer`:

* RED gains, Eqs. 17-18: ``gamma_1 = chi + (1/beta) [V^2/(2 eps) + 2 eps (beta + 4 eps^2)
  + 4 eps V]``, ``gamma_2 = 2 eps gamma_1 + beta + 4 eps^2``; the differentiator of Eqs. 15-16
  is ``dx1 = -k1 |psi|^1/2 sign psi + x2``, ``dx2 = -k2 sign psi`` with ``psi = x1 - q``,
  ``k1 = gamma_1``, ``k2 = gamma_2 / 2``.
* Explicit (forward) Euler over ``h``: the right-hand side at the old state and the *old*
  measurement.
* Implicit (backward) Euler over ``h`` with the set-valued sign:
  ``X1 = x1 + h (-k1 |P|^1/2 s + X2)``, ``X2 = x2 - h k2 s``, ``P = X1 - q_new``,
  ``s in Sgn(P)``.  Eliminating ``X2`` gives ``P + h k1 |P|^1/2 s + h^2 k2 s = w`` with
  ``w = x1 - q_new + h x2``.  The left side is strictly increasing in ``P`` (a maximal monotone
  graph), so the solution is unique: ``P = 0`` when ``|w| <= h^2 k2`` (then ``s = w/(h^2 k2)``),
  otherwise ``sign P = sign w`` and ``r = |P|^1/2 >= 0`` solves ``r^2 + h k1 r - (|w| - h^2 k2)
  = 0``, taken here in the cancellation-free form ``r = 2 c / (a + sqrt(a^2 + 4 c))``.
* Backward difference ``v_k = (q_k - q_{k-1}) / h``, low-passed ``y_k = y_{k-1} + h/(tau + h)
  (v_k - y_{k-1})`` (backward-Euler discretisation of ``tau dy/dt = v - y``), ``y_0 = 0``.
"""

from __future__ import annotations

import math

from .twins import twin


def red_gains_ref(chi, eps, beta, V):
    """(gamma_1, gamma_2) of Eqs. 17-18 for scalars, term by term."""
    t1 = V * V / (2.0 * eps)
    t2 = 2.0 * eps * (beta + 4.0 * eps ** 2)
    t3 = 4.0 * eps * V
    g1 = chi + (t1 + t2 + t3) / beta
    g2 = 2.0 * eps * g1 + beta + 4.0 * eps ** 2
    return g1, g2


def _sgn(x):
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0


def sta_euler_ref(x1, x2, q_old, k1, k2, h):
    """One explicit-Euler step of the super-twisting differentiator."""
    psi = x1 - q_old
    s = _sgn(psi)
    dx1 = -k1 * math.sqrt(abs(psi)) * s + x2
    dx2 = -k2 * s
    return x1 + h * dx1, x2 + h * dx2


def sta_implicit_ref(x1, x2, q_new, k1, k2, h):
    """One implicit-Euler step; returns (X1, X2, s) with ``s`` the selected sign value."""
    # w in the order of its definition: on the P = 0 branch the sign value w / (h^2 k2) and
    # X2 = x2 - w / h amplify the rounding of w by 1 / h, so the grouping matters at 1e-12
    w = x1 - q_new + h * x2
    thr = k2 * h * h
    if abs(w) <= thr:
        s = w / thr if thr > 0 else 0.0
        P = 0.0
    else:
        s = 1.0 if w > 0 else -1.0
        a = h * k1
        c = abs(w) - thr
        r = 2.0 * c / (a + math.sqrt(a * a + 4.0 * c))
        P = s * r * r
    X2 = x2 - h * k2 * s
    return q_new + P, X2, s


def sta_update_ref(x1, x2, q, k1, k2, h, method):
    """``method`` "euler" (``q`` = previous sample) or "implicit" (``q`` = new sample)."""
    if h <= 0.0:
        return x1, x2
    if method == "euler":
        return sta_euler_ref(x1, x2, q, k1, k2, h)
    if method == "implicit":
        X1, X2, _ = sta_implicit_ref(x1, x2, q, k1, k2, h)
        return X1, X2
    raise ValueError(method)


@twin("observer", "red")
@twin("observer", "levant")
def sta_observer_ref(times, q_samples, gains, method, x_init=None):
    """Run one joint of a STA differentiator over samples; returns lists (x1, x2).

    ``gains(x2) -> (k1, k2)`` (state-dependent for the variable-gain RED).  The first sample
    initialises ``x1 = q_0``, ``x2 = 0`` (or ``x_init`` = (x1, x2) given after it).
    """
    out1, out2 = [], []
    x1, x2 = q_samples[0], 0.0
    if x_init is not None:
        x1, x2 = x_init
    out1.append(x1)
    out2.append(x2)
    for k in range(1, len(times)):
        h = times[k] - times[k - 1]
        k1, k2 = gains(x2)
        q = q_samples[k - 1] if method == "euler" else q_samples[k]
        x1, x2 = sta_update_ref(x1, x2, q, k1, k2, h, method)
        out1.append(x1)
        out2.append(x2)
    return out1, out2


@twin("observer", "backward_difference")
def backward_difference_ref(times, q_samples, tau=0.0):
    """Filtered backward difference of one joint; returns the velocity list."""
    y = [0.0]
    for k in range(1, len(times)):
        h = times[k] - times[k - 1]
        if h > 0:
            v = (q_samples[k] - q_samples[k - 1]) / h
            y.append(y[-1] + h / (tau + h) * (v - y[-1]))
        else:
            y.append(y[-1])
    return y

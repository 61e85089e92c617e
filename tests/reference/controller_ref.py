"""Slow NumPy reference of the FIT-SMC law (tests only), written from the corrected equations.

Uses only the Python dynamics API of :class:`fitsmc.Arm` (``mass_matrix``, ``bias``), not the
packed kernels.  Per joint i (Eqs. 27-28, 35-38 with the corrections of docs/paper-notes.md)::

    e      = q - q_d,   e_dot = qd_hat - qd_d,   g(e) = |e|^gamma sign(e)
    I_k    = I_{k-1} + (t_k - t_{k-1}) g(e_{k-1})          (forward Euler; I unchanged on the
                                                            first call, which only stores g)
    s      = e_dot + alpha e + beta I
    v_eq   = qdd_d - alpha e_dot - beta g(e)
    inside M:  tau = M(q) (v_eq - U1 s - U2 sw(s)) + C(q, qd_hat) qd_hat + G(q) + T_F_hat
    outside:   tau = M(q) v_eq + C qd_hat + G + T_F_hat - U1 s - U2 sw(s)
    fb     = M(q)^-1 s ("minv_s"), s ("s") or 0 ("none")

``sw`` is sign, sat(s / phi) or tanh(s / phi).
"""

from __future__ import annotations

import math

import numpy as np

from .twins import twin


def switch_ref(x, phi, kind):
    if kind == "sign":
        return float(np.sign(x))
    if kind == "sat":
        return float(min(1.0, max(-1.0, x / phi)))
    if kind == "tanh":
        return math.tanh(x / phi)
    raise ValueError(kind)


@twin("controller", "fitsmc")
def fitsmc_ref(arm, gains, state, t, q, qd_hat, ref, tf_hat):
    """One FIT-SMC update.

    ``gains``: dict alpha, beta, exponent, U1, U2, phi ((n,) arrays), switch, inside (bool),
    feedback.  ``state``: dict started (bool), t_prev, integral (n,), g_prev (n,) - not
    modified.  ``ref``: (3, n) q_d, qd_d, qdd_d.  Returns (tau, fb, signals (4, n), new_state).
    """
    n = arm.n
    q = np.asarray(q, dtype=float)
    qd_hat = np.asarray(qd_hat, dtype=float)
    al, be, ga = gains["alpha"], gains["beta"], gains["exponent"]
    u1, u2, phi = gains["U1"], gains["U2"], gains["phi"]
    integral = np.array(state["integral"], dtype=float)
    g_prev = np.array(state["g_prev"], dtype=float)
    if state["started"]:
        integral = integral + (t - state["t_prev"]) * g_prev
    e = q - ref[0]
    ed = qd_hat - ref[1]
    g = np.array([abs(e[i]) ** ga[i] * np.sign(e[i]) for i in range(n)])
    s = ed + al * e + be * integral
    sw = np.array([switch_ref(s[i], phi[i], gains["switch"]) for i in range(n)])
    v = ref[2] - al * ed - be * g
    M = arm.mass_matrix(q)
    bias = arm.bias(q, qd_hat)
    reach = u1 * s + u2 * sw
    if gains["inside"]:
        tau = M @ (v - reach) + bias + tf_hat
    else:
        tau = M @ v + bias + tf_hat - reach
    if gains["feedback"] == "minv_s":
        fb = np.linalg.solve(M, s)
    elif gains["feedback"] == "s":
        fb = s.copy()
    else:
        fb = np.zeros(n)
    sig = np.vstack([s, e, ed, integral])
    new_state = dict(started=True, t_prev=t, integral=integral, g_prev=g)
    return tau, fb, sig, new_state


@twin("controller", "ctc")
def ctc_ref(arm, omega, zeta, q, qd_hat, ref, tf_hat):
    """Computed torque: M (qdd_d - Kd e_dot - Kp e) + C qd_hat + G + T_F_hat."""
    e = np.asarray(q) - ref[0]
    ed = np.asarray(qd_hat) - ref[1]
    a = ref[2] - 2.0 * zeta * omega * ed - omega ** 2 * e
    return arm.mass_matrix(q) @ a + arm.bias(q, qd_hat) + tf_hat

"""Slow NumPy references of the realism blocks and the baseline controllers (tests only).

Written from the documented equations, not from the kernels:

* encoder: ``y_k = Q(q_k + w_k)``, ``Q(x) = floor(x c / 2pi + 1/2) 2pi / c`` (c = 0: identity),
  output ``y_(k-d)`` for k >= d and ``y_0`` before;
* limited actuator: clip to +-limit, then to ``u_prev +- rate h`` (not at the first call), plus
  the disturbance d(t) (none / constant / step at t_start / sine from t_start);
* quintic ``q0 + D (10u^3 - 15u^4 + 6u^5)`` and its derivatives; sine and its derivatives;
* PID: ``-(Kp e + Ki I + Kd e_dot) + G(q) + tf_hat``, I by forward Euler of the previous error,
  clamped to |Ki I| <= limit;
* SMC: ``M(q) (qdd_d - alpha e_dot - K sat(s / phi)) + C(q, qd) qd + G(q) + tf_hat``.
"""

from __future__ import annotations

import math

import numpy as np

from .twins import twin


def quantise_ref(x, cpr):
    x = np.asarray(x, dtype=float)
    cpr = np.broadcast_to(np.asarray(cpr, dtype=float), x.shape)
    out = x.copy()
    m = cpr > 0
    out[m] = np.floor(x[m] * cpr[m] / (2 * math.pi) + 0.5) * (2 * math.pi) / cpr[m]
    return out


@twin("sensor", "encoder")
def encoder_ref(q_seq, cpr, noise, delay):
    """Measurements for a sequence of true angles (K, n); ``noise`` (K, n) or None."""
    q_seq = np.asarray(q_seq, dtype=float)
    y = np.array([quantise_ref(q_seq[k] + (0 if noise is None else noise[k]), cpr) for k in range(len(q_seq))])
    out = np.empty_like(y)
    for k in range(len(y)):
        out[k] = y[k - delay] if k >= delay else y[0]
    return out


def disturbance_ref(kind, t, t_start, amp, freq, phase):
    amp = np.asarray(amp, dtype=float)
    if kind == "none":
        return np.zeros_like(amp)
    if kind == "constant":
        return amp.copy()
    if t < t_start:
        return np.zeros_like(amp)
    if kind == "step":
        return amp.copy()
    return amp * np.sin(2 * math.pi * np.asarray(freq) * (t - t_start) + np.asarray(phase))


@twin("actuator", "limited")
def actuator_ref(times, cmds, limit, rate, kind="none", t_start=0.0, amp=0.0, freq=0.0, phase=0.0):
    """Applied torques for commands ``cmds`` (K, n) at ``times`` (K,)."""
    cmds = np.asarray(cmds, dtype=float)
    n = cmds.shape[1]
    amp = np.broadcast_to(np.asarray(amp, dtype=float), (n,))
    freq = np.broadcast_to(np.asarray(freq, dtype=float), (n,))
    phase = np.broadcast_to(np.asarray(phase, dtype=float), (n,))
    limit = np.broadcast_to(np.asarray(limit, dtype=float), (n,))
    rate = np.broadcast_to(np.asarray(rate, dtype=float), (n,))
    out = np.empty_like(cmds)
    prev = None
    for k, t in enumerate(times):
        u = np.clip(cmds[k], -limit, limit)
        if prev is not None:
            h = t - times[k - 1]
            fin = np.isfinite(rate)
            u[fin] = np.clip(u[fin], prev[fin] - rate[fin] * h, prev[fin] + rate[fin] * h)
        prev = u.copy()
        out[k] = u + disturbance_ref(kind, t, t_start, amp, freq, phase)
    return out


@twin("reference", "quintic")
def quintic_ref(t, q0, qf, t_start, T):
    q0 = np.asarray(q0, dtype=float)
    D = np.asarray(qf, dtype=float) - q0
    u = min(1.0, max(0.0, (t - t_start) / T))
    return np.vstack([q0 + D * (10 * u**3 - 15 * u**4 + 6 * u**5),
                      D * (30 * u**2 - 60 * u**3 + 30 * u**4) / T,
                      D * (60 * u - 180 * u**2 + 120 * u**3) / T**2])


@twin("reference", "sine")
def sine_ref(t, offset, amp, freq, phase):
    w = 2 * math.pi * np.asarray(freq, dtype=float)
    x = w * t + np.asarray(phase, dtype=float)
    a = np.asarray(amp, dtype=float)
    return np.vstack([np.asarray(offset, dtype=float) + a * np.sin(x), a * w * np.cos(x), -a * w * w * np.sin(x)])


@twin("controller", "pid")
def pid_ref(arm, gains, state, t, q, qd_hat, ref, tf_hat):
    """One PID update; ``state`` dict started, t_prev, integral, e_prev (not modified)."""
    kp, ki, kd, lim = gains["kp"], gains["ki"], gains["kd"], gains["integral_limit"]
    integral = np.array(state["integral"], dtype=float)
    if state["started"]:
        integral = integral + (t - state["t_prev"]) * np.asarray(state["e_prev"])
    cap = np.where(ki > 0, lim / np.where(ki > 0, ki, 1.0), np.inf)
    integral = np.clip(integral, -cap, cap)
    e = np.asarray(q) - ref[0]
    ed = np.asarray(qd_hat) - ref[1]
    tau = -(kp * e + ki * integral + kd * ed) + arm.gravity(q) + tf_hat
    return tau, dict(started=True, t_prev=t, integral=integral, e_prev=e)


@twin("controller", "smc")
def smc_ref(arm, alpha, K, phi, q, qd_hat, ref, tf_hat):
    e = np.asarray(q) - ref[0]
    ed = np.asarray(qd_hat) - ref[1]
    s = ed + alpha * e
    a = ref[2] - alpha * ed - K * np.clip(s / phi, -1.0, 1.0)
    return arm.mass_matrix(q) @ a + arm.bias(q, qd_hat) + tf_hat, s

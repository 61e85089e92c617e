"""Slow, plain NumPy reference of the sampled-data closed loop (tests and benchmarks only).

It reproduces what :func:`fitsmc.simulation.simulate` does for one fixed block set::

    simulate(arm, friction, reference=Step(n, 0, q_final), controller=ComputedTorque(arm, omega, zeta),
             observer=TrueState(n), estimator=NoCompensation(n), t_final=..., dt_plant=dt,
             control_period=n_sub * dt)

one plant step at a time in Python, without the simulation kernel, the plant kernel or the
LuGre kernels.  Only the arm's Python API (``arm.forward_dynamics``, ``arm.inverse_dynamics``)
and the friction object's parameter arrays are used; the bristle update is the independent
closed form of ``tests/reference/lugre_ref.py``.

Timing, as documented in :mod:`fitsmc.simulation` and :mod:`fitsmc.plant`:

* every ``n_sub`` plant steps (at ``t = step * dt``) the controller runs once on the true state
  (ideal encoder, true-state observer, no friction estimate) and its torque is held
  (zero-order hold) over the next ``n_sub`` steps;
* one plant step (:func:`_friction_solve`): the friction ``T(v) = sigma0 z_mean + sigma1
  zdot_mean + sigma2 v`` of the exact bristle update with the velocity v held, taken at the
  end-of-step velocity of a backward-Euler predictor, RK4 on ``(q, qd)`` under it, and a
  corrector that makes the friction implicit against the RK4 velocity;
* a sample is logged before every plant step whose index is a multiple of ``log_every``: the
  state at the start of the step, the torque held over it, the outputs of the last control
  update and the friction torque held over the coming plant step; a final sample after the last step
  is logged, with the friction a further step would see, when the step count is a multiple of
  ``log_every``.

The horizon is rounded as the kernel does: ``round(t_final / dt)`` plant steps, rounded up to
whole control periods.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from . import lugre_ref
except ImportError:  # imported as a top-level module with tests/reference on sys.path
    import lugre_ref

# numbers only; the reference uses no plant kernel
from fitsmc.plant import NEWTON_ATOL, NEWTON_ITERATIONS, NEWTON_RTOL

__all__ = ["reference_closed_loop"]


def _lugre_params(friction, i):
    return dict(sigma0=float(friction.sigma0[i]), sigma1=float(friction.sigma1[i]),
                sigma2=float(friction.sigma2[i]), tau_c=float(friction.tau_coulomb[i]),
                tau_s=float(friction.tau_static[i]), omega_s=float(friction.omega_stribeck[i]),
                k=float(friction.exponent[i]))


def _held(friction, v, z, dt):
    """Per joint with v held over dt: z at the end, mean friction torque, its slope in v."""
    n = len(v)
    z_new, t, d = z.copy(), np.zeros(n), np.zeros(n)
    for i in range(n):
        if friction.enabled[i]:
            z_new[i], t[i], d[i] = lugre_ref.held(v[i], z[i], dt, **_lugre_params(friction, i))
    return z_new, t, d


def _friction_solve(arm, friction, q, qd, z, tau, dt):
    """One plant step: (q_new, qd_new, z_new, friction torque held over the step).

    1. predictor: one linearly implicit Euler step (M + dt T'(qd)) dv = dt (tau - C qd - G - T(qd)),
       T' clamped at 0; the friction over the RK4 stages is the linear model T(qd) + T' dv;
    2. RK4 on (q, qd) under tau and that friction;
    3. corrector: M (v - v_rk4) + dt (T(v) - T_pred) = 0, first one step with the predictor's
       matrix taking T = T_pred at the predicted v, then Newton (matrix M + dt max(T'(v), 0))
       until the next step is below NEWTON_RTOL |v| + NEWTON_ATOL or NEWTON_ITERATIONS steps;
       z takes the exact update at the final v, and q moves by dt/2 times the velocity change.
    """
    M = arm.mass_matrix(q)
    rhs = tau - arm.inverse_dynamics(q, qd, np.zeros(len(q)))
    _, t0, d0 = _held(friction, qd, z, dt)
    d0 = np.maximum(d0, 0.0)
    A = M + dt * np.diag(d0)
    dv = np.linalg.solve(A, dt * (rhs - t0))
    v = qd + dv
    tp = t0 + d0 * dv

    def accel(qs, vs):
        return arm.forward_dynamics(qs, vs, tau - tp)

    k1q, k1v = qd, accel(q, qd)
    k2q = qd + 0.5 * dt * k1v
    k2v = accel(q + 0.5 * dt * k1q, k2q)
    k3q = qd + 0.5 * dt * k2v
    k3v = accel(q + 0.5 * dt * k2q, k3q)
    k4q = qd + dt * k3v
    k4v = accel(q + dt * k3q, k4q)
    q_rk = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
    v_rk = qd + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    v = v - np.linalg.solve(A, M @ (v - v_rk))
    for it in range(NEWTON_ITERATIONS + 1):
        z_new, t, d = _held(friction, v, z, dt)
        res = M @ (v - v_rk) + dt * (t - tp)
        if np.all(np.abs(np.linalg.solve(A, res)) <= NEWTON_RTOL * np.abs(v) + NEWTON_ATOL) or it == NEWTON_ITERATIONS:
            break
        A = M + dt * np.diag(np.maximum(d, 0.0))
        v = v - np.linalg.solve(A, res)
    return q_rk + 0.5 * dt * (v - v_rk), v, z_new, t


def _held_friction(arm, friction, q, qd, z, tau, dt):
    """Friction torque held over a step that starts at (q, qd, z) under tau."""
    return _friction_solve(arm, friction, q, qd, z, tau, dt)[3]


def _plant_step(arm, friction, q, qd, z, tau, dt):
    """One plant step of length dt under the held torque tau; returns (q, qd, z, friction)."""
    return _friction_solve(arm, friction, q, qd, z, tau, dt)


def reference_closed_loop(arm, friction, q_final, omega, zeta, t_final, dt, n_sub, *,
                          q0=None, qd0=None, z0=None, log_every=None) -> dict:
    """Computed-torque step response of the LuGre plant, one plant step at a time.

    Parameters
    ----------
    arm : fitsmc.Arm
        Plant arm, also the controller's nominal model.
    friction : fitsmc.friction.LuGre
        Plant friction.
    q_final : float or (n,)
        Step target [rad] (the step is at t = 0).
    omega, zeta : float or (n,)
        Computed-torque gains: ``Kp = omega^2``, ``Kd = 2 zeta omega``.
    t_final, dt : float
        Horizon and plant step [s].
    n_sub : int
        Plant steps per control period.
    q0, qd0, z0 : (n,), optional
        Initial state (default zeros).
    log_every : int, optional
        Plant steps per logged sample (default ``n_sub``, as ``simulate``'s default).

    Returns
    -------
    dict
        ``time`` (K,), and (K, n) arrays ``q``, ``qd``, ``z``, ``tau``, ``friction``, ``q_ref``,
        ``qd_ref``, ``qdd_ref``, ``q_meas``, ``q_hat``, ``qd_hat``, ``friction_hat``, ``e`` and
        ``accel_cmd`` (the controller's logged signals), named as in ``SimResult``.
    """
    n = arm.n
    n_sub = int(n_sub)
    log_every = n_sub if log_every is None else int(log_every)
    q_d = np.broadcast_to(np.asarray(q_final, dtype=float), (n,)).copy()
    kp = np.broadcast_to(np.asarray(omega, dtype=float) ** 2, (n,))
    kd = np.broadcast_to(2.0 * np.asarray(zeta, dtype=float) * np.asarray(omega, dtype=float), (n,))
    q = np.zeros(n) if q0 is None else np.array(q0, dtype=float)
    qd = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float)
    z = np.zeros(n) if z0 is None else np.array(z0, dtype=float)
    n_steps = int(math.ceil(round(t_final / dt) / n_sub)) * n_sub

    keys = ("q", "qd", "z", "tau", "friction", "q_ref", "qd_ref", "qdd_ref", "q_meas", "q_hat",
            "qd_hat", "friction_hat", "e", "accel_cmd")
    log = {k: [] for k in keys}
    log["time"] = []
    zero = np.zeros(n)
    tf = None
    tau = e = a = q_meas = q_hat = qd_hat = None

    def sample(step):
        row = dict(q=q, qd=qd, z=z, tau=tau, friction=tf, q_ref=q_d, qd_ref=zero, qdd_ref=zero,
                   q_meas=q_meas, q_hat=q_hat, qd_hat=qd_hat, friction_hat=zero, e=e, accel_cmd=a)
        log["time"].append(step * dt)
        for k in keys:
            log[k].append(np.array(row[k], dtype=float))

    for step in range(n_steps):
        if step % n_sub == 0:
            # control update on the true state: encoder, observer and estimator are ideal/none
            q_meas, q_hat, qd_hat = q.copy(), q.copy(), qd.copy()
            e = q_meas - q_d
            a = 0.0 - kd * (qd_hat - 0.0) - kp * e
            tau = arm.inverse_dynamics(q_meas, qd_hat, a) + 0.0
        tf = _held_friction(arm, friction, q, qd, z, tau, dt)
        if step % log_every == 0:
            sample(step)
        q, qd, z, _ = _plant_step(arm, friction, q, qd, z, tau, dt)
    if n_steps % log_every == 0:
        tf = _held_friction(arm, friction, q, qd, z, tau, dt)
        sample(n_steps)
    return {k: np.array(v) for k, v in log.items()}

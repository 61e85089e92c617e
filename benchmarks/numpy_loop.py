"""The benchmark's plain-NumPy closed loop: what fitsmc's kernel does, one Python step at a time.

Scenario (``fitsmc bench``, "kernel" and "reference"): an n-joint arm with per-joint LuGre
friction, FIT-SMC (computed torque + sliding mode, reaching terms inside M, sat switch) fed the
true state, no friction compensation, step reference, the plant of :mod:`fitsmc.plant` at
``dt`` (implicit friction with the exact bristle update around RK4), one control update every
``n_sub`` plant steps.  Everything is NumPy on small
arrays (the way a user would write it without a compiler); no fitsmc kernel is called, only the
arm's and friction's parameter arrays are read.  ``tests/test_bench_reference.py`` checks the
kernel against it to 1e-9 on a short horizon.
"""

from __future__ import annotations

import math

import numpy as np

# numbers only: the loop calls no fitsmc kernel
from fitsmc.plant import NEWTON_ATOL, NEWTON_ITERATIONS, NEWTON_RTOL


def _fk(dh, com, inertia, q):
    n = dh.shape[0]
    R = [np.eye(3)]
    o = [np.zeros(3)]
    for i in range(n):
        a, alpha, d, off = dh[i]
        th = q[i] + off
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(alpha), math.sin(alpha)
        A = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
        o.append(o[-1] + R[-1] @ np.array([a * ct, a * st, d]))
        R.append(R[-1] @ A)
    c = [o[i + 1] + R[i + 1] @ com[i] for i in range(n)]
    Iw = [R[i + 1] @ inertia[i] @ R[i + 1].T for i in range(n)]
    return R, o, c, Iw


def _rnea(model, fk, qd, qdd, g_scale):
    dh, mass, com, inertia, armature, gravity = model
    R, o, c, Iw = fk
    n = dh.shape[0]
    w = np.zeros(3)
    al = np.zeros(3)
    ao = -g_scale * np.asarray(gravity)
    F, N = [], []
    for i in range(n):
        z = R[i][:, 2]
        al = al + z * qdd[i] + np.cross(w, z * qd[i])
        w = w + z * qd[i]
        r = c[i] - o[i]
        ac = ao + np.cross(al, r) + np.cross(w, np.cross(w, r))
        F.append(mass[i] * ac)
        N.append(Iw[i] @ al + np.cross(w, Iw[i] @ w))
        p = o[i + 1] - o[i]
        ao = ao + np.cross(al, p) + np.cross(w, np.cross(w, p))
    f = np.zeros(3)
    nm = np.zeros(3)
    tau = np.zeros(n)
    for i in range(n - 1, -1, -1):
        nm = N[i] + np.cross(c[i] - o[i], F[i]) + nm + np.cross(o[i + 1] - o[i], f)
        f = f + F[i]
        tau[i] = R[i][:, 2] @ nm + armature[i] * qdd[i]
    return tau


def _mass_matrix(model, fk):
    n = model[0].shape[0]
    zero = np.zeros(n)
    h = _rnea(model, fk, zero, zero, 0.0)
    M = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        M[:, j] = _rnea(model, fk, zero, e, 0.0) - h
    return M


def _g(f, v):
    x = np.abs(v / f["omega_stribeck"])
    return f["tau_coulomb"] + (f["tau_static"] - f["tau_coulomb"]) * np.exp(-x ** f["exponent"])


def _held(f, v, z, dt):
    """Exact bristle update with v held: z_new, held torque T = sigma0 mean z + sigma1 mean dz/dt
    + sigma2 v and its slope dT/dv with z fixed (NumPy, vectorised; fitsmc.friction.lugre_held).
    One NumPy version for this loop and the peers of ``fitsmc bench --peers``."""
    from fitsmc.bench_peers import lugre_held

    return lugre_held(f, v, z, dt)


def fitsmc_numpy_loop(arm, friction, q_final, *, alpha=25.0, beta=2.0, exponent=0.5, ups1=25.0, ups2=1.0,
                      phi=0.05, t_final=5.0, dt=1e-4, n_sub=1, q0=None):
    """Closed loop in NumPy; returns ``dict(t, q, qd, z, tau)`` sampled before every plant step
    plus the final state (the kernel's logging with ``log_period = dt``)."""
    model = (arm.dh, arm.mass, arm.com, arm.inertia, arm.armature, arm.gravity_vector)
    f = {k: np.asarray(getattr(friction, k), float) for k in
         ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck", "exponent", "enabled")}
    n = arm.n
    q = np.zeros(n) if q0 is None else np.array(q0, float)
    qd = np.zeros(n)
    z = np.zeros(n)
    qf = np.broadcast_to(np.asarray(q_final, float), (n,))
    n_steps = int(math.ceil(round(t_final / dt) / n_sub)) * n_sub
    integ = np.zeros(n)
    gprev = np.zeros(n)
    tau = np.zeros(n)
    T, Q, QD, Z, TAU = [], [], [], [], []

    def accel(qs, vs, tau_net):
        fk = _fk(arm.dh, arm.com, arm.inertia, qs)
        M = _mass_matrix(model, fk)
        h = _rnea(model, fk, vs, np.zeros(n), 1.0)
        return np.linalg.solve(M, tau_net - h)

    for step in range(n_steps):
        if step % n_sub == 0:
            # FIT-SMC (Eqs. 28, 37 corrected, reaching inside M) on the true state
            e = q - qf
            ed = qd.copy()
            ge = np.abs(e) ** exponent * np.sign(e)
            if step > 0:
                integ += (n_sub * dt) * gprev
            gprev = ge
            s = ed + alpha * e + beta * integ
            v = -alpha * ed - beta * ge - ups1 * s - ups2 * np.clip(s / phi, -1.0, 1.0)
            fk = _fk(arm.dh, arm.com, arm.inertia, q)
            tau = _rnea(model, fk, qd, v, 1.0)
        T.append(step * dt)
        Q.append(q.copy())
        QD.append(qd.copy())
        Z.append(z.copy())
        TAU.append(tau.copy())
        # implicit friction (fitsmc.plant): linearly implicit predictor, RK4, Newton corrector
        fk = _fk(arm.dh, arm.com, arm.inertia, q)
        M = _mass_matrix(model, fk)
        rhs = tau - _rnea(model, fk, qd, np.zeros(n), 1.0)
        _, t0, d0 = _held(f, qd, z, dt)
        A = M + dt * np.diag(d0)
        dv = np.linalg.solve(A, dt * (rhs - t0))
        v = qd + dv
        tp = t0 + d0 * dv
        k1 = np.linalg.solve(M, rhs - tp)
        q2, v2 = q + 0.5 * dt * qd, qd + 0.5 * dt * k1
        k2 = accel(q2, v2, tau - tp)
        q3, v3 = q + 0.5 * dt * v2, qd + 0.5 * dt * k2
        k3 = accel(q3, v3, tau - tp)
        q4, v4 = q + dt * v3, qd + dt * k3
        k4 = accel(q4, v4, tau - tp)
        q_rk = q + dt / 6.0 * (qd + 2 * v2 + 2 * v3 + v4)
        v_rk = qd + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        v = v - np.linalg.solve(A, M @ (v - v_rk))
        for it in range(NEWTON_ITERATIONS + 1):
            z_new, t, d = _held(f, v, z, dt)
            res = M @ (v - v_rk) + dt * (t - tp)
            if np.all(np.abs(np.linalg.solve(A, res)) <= NEWTON_RTOL * np.abs(v) + NEWTON_ATOL) or it == NEWTON_ITERATIONS:
                break
            A = M + dt * np.diag(d)
            v = v - np.linalg.solve(A, res)
        q = q_rk + 0.5 * dt * (v - v_rk)
        qd = v
        z = z_new
    T.append(n_steps * dt)
    Q.append(q.copy())
    QD.append(qd.copy())
    Z.append(z.copy())
    TAU.append(tau.copy())
    return {"t": np.array(T), "q": np.array(Q), "qd": np.array(QD), "z": np.array(Z), "tau": np.array(TAU)}

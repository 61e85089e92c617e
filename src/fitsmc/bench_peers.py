"""``fitsmc bench --peers``: fitsmc's kernel against what a user would pick instead.

Scenario: the bench's "kernel" closed loop (:func:`fitsmc.bench_scenarios.kernel_scenario`): 4 joints of
the ED-7220C, LuGre friction of Table 2 on every joint, FIT-SMC (Eqs. 28, 37, reaching terms
inside M, sat switch) on the true state, step reference, plant and control at ``dt = 0.1 ms``.

Peers, each stepped from Python one control period at a time:

* ``numpy``      - the rigid body written competently in NumPy, vectorised per step (Jacobians
  of every link at once, M and the bias by projected Newton-Euler, no per-joint RNEA calls);
* ``pinocchio``  - ``crba`` + ``nle`` at the step's start, ``aba`` at the RK4 stages;
* ``mujoco``     - ``mj_forward`` (``qM``, ``qfrc_bias``) at the step's start, then ``mj_step``
  with MuJoCo's own RK4 integrator and the LuGre torque as ``qfrc_applied``;
* ``solve_ivp``  - the rigid body over each step by :func:`scipy.integrate.solve_ivp` (RK45 at a
  dense tolerance) under the held torques, NumPy dynamics for its right-hand side.

Fairness: fitsmc's plant (:mod:`fitsmc.plant`) is a discrete map, not a converged solution of the
ODE: its implicit friction step is first order in ``dt``, and at 0.1 ms it lies ~1e-4 rad from the
continuous trajectory (``dt`` -> ``dt / 32`` moves q by 1.0e-4 rad).  A peer that integrated the
continuous LuGre ODE could never agree to 1e-6 rad.  So every peer runs *the same discrete map*
(:func:`plant_step`): the friction part (exact bristle update with the velocity held, linearly
implicit predictor, Newton corrector: NumPy, :func:`lugre_held`) is shared, and the peers differ
in what a user hands to the library: the rigid-body dynamics (M, C qd + G, forward dynamics) and,
for MuJoCo and solve_ivp, the integration of the rigid body within the step.  Each peer's
trajectory is compared with fitsmc's at every step (max |dq|); only a peer within
:data:`AGREEMENT_RAD` gets a ratio.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .plant import NEWTON_ATOL, NEWTON_ITERATIONS, NEWTON_RTOL

#: the peers, in report order
PEERS = ("numpy", "pinocchio", "mujoco", "solve_ivp")
#: largest |q_peer - q_fitsmc| [rad] over the run at which a peer's time counts
AGREEMENT_RAD = 1e-6
#: solve_ivp's tolerances for the rigid body over one step (dense: RK4's local error at 0.1 ms
#: is ~1e-18 rad, so the two agree to round-off when solve_ivp converges)
SOLVE_IVP_RTOL = 1e-10
SOLVE_IVP_ATOL = 1e-12

#: the paragraph under docs/benchmarks.md's peer table
FAIRNESS_NOTE = (
    "Every peer steps the same closed loop one 0.1 ms period at a time from Python: FIT-SMC on the true state "
    "(computed torque from the peer's own M and C qd + G), then one plant step.  fitsmc's plant is a discrete map "
    "(`fitsmc.plant`: implicit friction with the exact bristle update around RK4), first order in the step: at "
    "0.1 ms it lies about 1e-4 rad from the continuous solution (measured against a 1/32 step), so a peer that "
    "integrated the continuous LuGre ODE could never agree to 1e-6 rad, and the agreement check would time "
    "different work.  Each peer therefore runs the same map: the friction part (bristle update, linearly implicit "
    "predictor, Newton corrector) is shared NumPy code (`fitsmc.bench_peers.plant_step`), and the peers differ in "
    "the rigid body, the part a user hands to the library: **numpy** its own vectorised dynamics (every link's "
    "Jacobian at once, M and C qd + G by projected Newton-Euler) and RK4; **pinocchio** `crba` + `nle` at the step's "
    "start and `aba` at the RK4 stages; **mujoco** `mj_forward` (M, qfrc_bias) and `mj_step` with its RK4 "
    "integrator, the LuGre torque applied per joint as `qfrc_applied`; **solve_ivp** RK45 at rtol 1e-10 over each "
    "step for the rigid body (NumPy right-hand side).  A peer's ratio counts only if its trajectory agrees with "
    "fitsmc's at every step to 1e-6 rad; a peer whose library is missing is listed as skipped.  The ratio is "
    "fitsmc's kernel figure (the kernel row of fitsmc's own figures) over the peer's median steps/s; the plain "
    "NumPy loop of that table (`benchmarks/numpy_loop.py`, per-link RNEA calls) is the kernel's correctness twin, not a peer."
)

_FRICTION_FIELDS = ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck", "exponent", "enabled")


class PeerUnavailable(RuntimeError):
    """A peer's library is not installed (or too old); the message says which and how to get it."""


# ------------------------------------------------------------------------------ friction (shared)
def friction_arrays(friction) -> dict:
    return {k: np.asarray(getattr(friction, k), dtype=np.float64) for k in _FRICTION_FIELDS}


def lugre_held(f: dict, v, z, dt: float):
    """Every joint at once: ``(z_new, T_held, max(dT/dv, 0))`` over a step ``dt`` with ``v`` held.

    The vectorised twin of :func:`fitsmc.friction.lugre_held` (Eqs. 6-9 with the exact bristle
    update; same series below ``x = a dt = 1e-2``).
    """
    s0, s1 = f["sigma0"], f["sigma1"]
    av = np.abs(v)
    xk = (av / f["omega_stribeck"]) ** f["exponent"]
    e = np.exp(-xk)
    dg = f["tau_static"] - f["tau_coulomb"]
    g = f["tau_coulomb"] + dg * e
    a = s0 * av / g
    x = a * dt
    small = x < 1e-2
    xs = np.where(small, 1.0, x)
    em = -np.expm1(-xs)
    p1 = em / xs
    p2 = (xs - em) / xs ** 2
    phi1 = np.where(small, 1 - x / 2 + x ** 2 / 6 - x ** 3 / 24 + x ** 4 / 120 - x ** 5 / 720, p1)
    phi2 = np.where(small, 0.5 - x / 6 + x ** 2 / 24 - x ** 3 / 120 + x ** 4 / 720 - x ** 5 / 5040, p2)
    d1 = np.where(small, -0.5 + x / 3 - x ** 2 / 8 + x ** 3 / 30 - x ** 4 / 144 + x ** 5 / 840, (1 - em - p1) / xs)
    d2 = np.where(small, -1 / 6 + x / 12 - x ** 2 / 40 + x ** 3 / 180 - x ** 4 / 1008 + x ** 5 / 6720,
                  (p1 - 2 * p2) / xs)
    r = v - a * z
    da = np.sign(v) * s0 * (1.0 / g + dg * f["exponent"] * xk * e / g ** 2)
    S = s0 * dt * phi2 + s1 * phi1
    on = f["enabled"]
    t = (s0 * (z + r * dt * phi2) + s1 * r * phi1 + f["sigma2"] * v) * on
    d = ((1 - da * z) * S + r * dt * da * (s0 * dt * d2 + s1 * d1) + f["sigma2"]) * on
    z_new = np.where(on != 0, z + r * dt * phi1, z)
    return z_new, t, np.maximum(d, 0.0)


def plant_step(peer, f: dict, q, qd, z, tau, dt: float, M0, b0):
    """One step of fitsmc's plant map (:mod:`fitsmc.plant`) with ``peer``'s rigid body.

    ``M0``, ``b0`` = M(q), C(q, qd) qd + G(q) at the step's start (the peer computed them for the
    controller already).  1. linearly implicit predictor ``(M0 + h T') dv = h (tau - b0 - T)``;
    2. the rigid body over the step under ``tau`` and the predicted friction (``peer.rigid_step``);
    3. Newton corrector ``M0 (v - v_rk) + h (T(v) - T_pred) = 0``; ``z`` exact with ``v`` held.
    """
    rhs = tau - b0
    _, t0, d0 = lugre_held(f, qd, z, dt)
    A = M0 + dt * np.diag(d0)
    dv = np.linalg.solve(A, dt * (rhs - t0))
    v = qd + dv
    tp = t0 + d0 * dv
    q_rk, v_rk = peer.rigid_step(q, qd, tau - tp, dt, M0, b0)
    v = v - np.linalg.solve(A, M0 @ (v - v_rk))
    for it in range(NEWTON_ITERATIONS + 1):
        z_new, t, d = lugre_held(f, v, z, dt)
        res = M0 @ (v - v_rk) + dt * (t - tp)
        # stop on the size of the step the current factor would take (fitsmc.plant's rule)
        if it == NEWTON_ITERATIONS or np.all(np.abs(np.linalg.solve(A, res)) <= NEWTON_RTOL * np.abs(v) + NEWTON_ATOL):
            break
        A = M0 + dt * np.diag(d)
        v = v - np.linalg.solve(A, res)
    return q_rk + 0.5 * dt * (v - v_rk), v, z_new


def rk4(accel, q, qd, tau_net, dt, k1):
    """Classical RK4 on (q, qd) with ``qdd = accel(q, qd, tau_net)``; ``k1`` = the first stage."""
    q2, v2 = q + 0.5 * dt * qd, qd + 0.5 * dt * k1
    k2 = accel(q2, v2, tau_net)
    q3, v3 = q + 0.5 * dt * v2, qd + 0.5 * dt * k2
    k3 = accel(q3, v3, tau_net)
    q4, v4 = q + dt * v3, qd + dt * k3
    k4 = accel(q4, v4, tau_net)
    return q + dt / 6.0 * (qd + 2 * v2 + 2 * v3 + v4), qd + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


# ------------------------------------------------------------------------------ peers' rigid bodies
class NumpyPeer:
    """The arm's dynamics in NumPy, vectorised per step (what a competent NumPy user writes).

    Forward kinematics is the one loop (a product of n rotations); then every link's Jacobian at
    once, ``M = sum Jv^T m Jv + Jw^T I Jw + diag(armature)`` and the bias ``C qd + G`` as the
    projection ``sum Jv^T m a_c + Jw^T (I alpha + w x I w)`` of the link accelerations at zero
    joint acceleration (Newton-Euler for Eq. 1's M, C qd and G; fitsmc's own is :mod:`fitsmc.arm.dynamics`).
    """

    name = "numpy"

    def __init__(self, arm):
        self.n = arm.n
        self.dh = np.asarray(arm.dh, dtype=np.float64)
        self.mass = np.asarray(arm.mass, dtype=np.float64)
        self.com = np.asarray(arm.com, dtype=np.float64)
        self.inertia = np.asarray(arm.inertia, dtype=np.float64)
        self.armature = np.diag(np.asarray(arm.armature, dtype=np.float64))
        self.g = np.asarray(arm.gravity_vector, dtype=np.float64)
        self.lower = np.tril(np.ones((self.n, self.n)))[:, :, None]       # link i moves with joint j <= i
        a, alpha, d, off = self.dh.T
        self._ca, self._sa = np.cos(alpha), np.sin(alpha)
        self._a, self._d, self._off = a, d, off

    def mass_bias(self, q, qd):
        n = self.n
        th = q + self._off
        ct, st = np.cos(th), np.sin(th)
        ca, sa = self._ca, self._sa
        # DH rotations of every joint at once, then the one sequential product
        A = np.empty((n, 3, 3))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = ct, -st * ca, st * sa
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = st, ct * ca, -ct * sa
        A[:, 2, 0], A[:, 2, 1], A[:, 2, 2] = 0.0, sa, ca
        p_loc = np.stack([self._a * ct, self._a * st, self._d], axis=1)
        R = np.empty((n + 1, 3, 3))
        o = np.zeros((n + 1, 3))
        R[0] = np.eye(3)
        for i in range(n):
            o[i + 1] = o[i] + R[i] @ p_loc[i]
            R[i + 1] = R[i] @ A[i]
        z = R[:n, :, 2]                                     # joint i turns about z of frame i-1
        c = o[1:] + np.einsum("ijk,ik->ij", R[1:], self.com)
        Iw = R[1:] @ self.inertia @ np.transpose(R[1:], (0, 2, 1))
        Jv = np.cross(z[None, :, :], c[:, None, :] - o[None, :n, :]) * self.lower
        Jw = z[None, :, :] * self.lower
        M = np.einsum("ijk,i,ilk->jl", Jv, self.mass, Jv) + np.einsum("ijk,ikm,ilm->jl", Jw, Iw, Jw) + self.armature
        # link velocities and accelerations at qdd = 0 (gravity as a base acceleration)
        zq = z * qd[:, None]
        w = np.cumsum(zq, axis=0)
        w_prev = np.vstack([np.zeros(3), w[:-1]])
        al = np.cumsum(np.cross(w_prev, zq), axis=0)
        p = o[1:] - o[:n]
        dao = np.cross(al, p) + np.cross(w, np.cross(w, p))
        ao = -self.g + np.vstack([np.zeros(3), np.cumsum(dao[:-1], axis=0)])
        r = c - o[:n]
        ac = ao + np.cross(al, r) + np.cross(w, np.cross(w, r))
        F = self.mass[:, None] * ac
        N = np.einsum("ijk,ik->ij", Iw, al) + np.cross(w, np.einsum("ijk,ik->ij", Iw, w))
        b = np.einsum("ijk,ik->j", Jv, F) + np.einsum("ijk,ik->j", Jw, N)
        return M, b

    def accel(self, q, qd, tau):
        M, b = self.mass_bias(q, qd)
        return np.linalg.solve(M, tau - b)

    def rigid_step(self, q, qd, tau_net, dt, M0, b0):
        return rk4(self.accel, q, qd, tau_net, dt, np.linalg.solve(M0, tau_net - b0))


class PinocchioPeer:
    """Pinocchio on the arm's URDF (:meth:`fitsmc.arm.model.Arm.to_urdf`) with ``model.armature``."""

    name = "pinocchio"

    def __init__(self, arm):
        try:
            import pinocchio as pin
        except ImportError as exc:
            raise PeerUnavailable(f"pinocchio is not installed ({exc}); pip install 'fitsmc[pinocchio]'") from None
        self.pin = pin
        self.model = pin.buildModelFromXML(arm.to_urdf())
        if not hasattr(self.model, "armature"):
            raise PeerUnavailable(f"pinocchio {pin.__version__} has no Model.armature (needs >= 3)")
        self.model.armature[:] = np.asarray(arm.armature, dtype=np.float64)
        self.model.gravity.linear = np.asarray(arm.gravity_vector, dtype=np.float64)
        self.data = self.model.createData()

    def mass_bias(self, q, qd):
        M = self.pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T                    # crba fills the upper triangle
        return M, self.pin.nle(self.model, self.data, q, qd).copy()

    def accel(self, q, qd, tau):
        return self.pin.aba(self.model, self.data, q, qd, tau).copy()

    def rigid_step(self, q, qd, tau_net, dt, M0, b0):
        return rk4(self.accel, q, qd, tau_net, dt, np.linalg.solve(M0, tau_net - b0))


class MujocoPeer:
    """MuJoCo on the arm's URDF: joint armature, no limits or contacts, its RK4 integrator."""

    name = "mujoco"

    def __init__(self, arm, dt: float):
        try:
            import mujoco
        except ImportError as exc:
            raise PeerUnavailable(f"mujoco is not installed ({exc}); pip install 'fitsmc[mujoco]'") from None
        self.mj = mujoco
        m = mujoco.MjModel.from_xml_string(arm.to_urdf())
        m.dof_armature[:] = np.asarray(arm.armature, dtype=np.float64)
        m.dof_damping[:] = 0.0
        m.jnt_limited[:] = 0
        m.opt.gravity[:] = np.asarray(arm.gravity_vector, dtype=np.float64)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
        m.opt.timestep = dt
        self.m, self.d = m, mujoco.MjData(m)
        self._M = np.zeros((m.nv, m.nv))
        try:
            mujoco.mj_fullM(m, self.d, self._M)                 # mujoco >= 4: (model, data, dst)
            self._full_m = lambda: mujoco.mj_fullM(m, self.d, self._M)
        except TypeError:
            self._full_m = lambda: mujoco.mj_fullM(m, self._M, self.d.qM)   # mujoco 2.x / 3.x: (model, dst, qM)

    def mass_bias(self, q, qd):
        d = self.d
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qfrc_applied[:] = 0.0
        self.mj.mj_forward(self.m, d)
        self._full_m()
        return self._M.copy(), d.qfrc_bias.copy()

    def rigid_step(self, q, qd, tau_net, dt, M0, b0):
        d = self.d
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qfrc_applied[:] = tau_net
        self.mj.mj_step(self.m, d)
        return d.qpos.copy(), d.qvel.copy()


class SolveIvpPeer(NumpyPeer):
    """scipy's ``solve_ivp`` (RK45, dense tolerance) for the rigid body over each step."""

    name = "solve_ivp"

    def __init__(self, arm):
        from scipy.integrate import solve_ivp

        super().__init__(arm)
        self._solve_ivp = solve_ivp

    def rigid_step(self, q, qd, tau_net, dt, M0, b0):
        n = self.n

        def rhs(_t, y):
            return np.concatenate([y[n:], self.accel(y[:n], y[n:], tau_net)])

        sol = self._solve_ivp(rhs, (0.0, dt), np.concatenate([q, qd]), method="RK45", rtol=SOLVE_IVP_RTOL,
                              atol=SOLVE_IVP_ATOL, first_step=dt)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        y = sol.y[:, -1]
        return y[:n].copy(), y[n:].copy()


def make_peer(name: str, arm, dt: float):
    """The peer ``name`` for ``arm``; :class:`PeerUnavailable` if its library is missing."""
    if name == "numpy":
        return NumpyPeer(arm)
    if name == "pinocchio":
        return PinocchioPeer(arm)
    if name == "mujoco":
        return MujocoPeer(arm, dt)
    if name == "solve_ivp":
        try:
            return SolveIvpPeer(arm)
        except ImportError as exc:
            raise PeerUnavailable(f"scipy.integrate is not available ({exc})") from None
    raise ValueError(f"peer must be one of {', '.join(PEERS)}, got {name!r}")


# ------------------------------------------------------------------------------ the closed loop
def closed_loop(peer, arm, friction, q_final, gains: dict, t_final: float, dt: float):
    """The kernel scenario stepped by ``peer``: q before every step and at the end, (steps + 1, n).

    FIT-SMC as :class:`fitsmc.controller.FITSMC` with ``feedback="none"`` and a sat switch on the
    true state (Eqs. 28, 37, reaching terms inside M), control updated every plant step.
    """
    f = friction_arrays(friction)
    n = arm.n
    alpha, beta, p = gains["alpha"], gains["beta"], gains["exponent"]
    ups1, ups2, phi = gains["reaching_linear"], gains["reaching_switch"], gains["boundary_layer"]
    q, qd, z = np.zeros(n), np.zeros(n), np.zeros(n)
    qf = np.broadcast_to(np.asarray(q_final, dtype=np.float64), (n,))
    steps = int(round(t_final / dt))
    integ = np.zeros(n)
    gprev = np.zeros(n)
    out = np.empty((steps + 1, n))
    for k in range(steps):
        out[k] = q
        e = q - qf
        ge = np.abs(e) ** p * np.sign(e)
        if k > 0:
            integ += dt * gprev
        gprev = ge
        s = qd + alpha * e + beta * integ
        v = -alpha * qd - beta * ge - ups1 * s - ups2 * np.clip(s / phi, -1.0, 1.0)
        M0, b0 = peer.mass_bias(q, qd)
        tau = M0 @ v + b0
        q, qd, z = plant_step(peer, f, q, qd, z, tau, dt, M0, b0)
    out[steps] = q
    return out


def fitsmc_trajectory(t_final: float, dt: float = 1e-4):
    """fitsmc's own trajectory of the kernel scenario, logged at every step, and its wall time."""
    from .bench_scenarios import kernel_scenario
    from .simulation import simulate

    arm, fr, kw = kernel_scenario(t_final=t_final, dt=dt)
    kw["log_period"] = dt
    simulate(arm, fr, **kw)                              # warm-up (JIT / cache load)
    t0 = time.perf_counter()
    res = simulate(arm, fr, **kw)
    wall = time.perf_counter() - t0
    if not res.success:
        raise RuntimeError(f"fitsmc's kernel scenario failed: {res.message}")
    return np.asarray(res.q), wall


def run_peers(names=PEERS, *, t_final: float = 0.2, dt: float = 1e-4, repeats: int = 3,
              kernel_steps_per_s: float | None = None, log=None) -> dict:
    """Every peer on the kernel scenario for ``t_final`` seconds: agreement, timing, ratio.

    Returns ``{"horizon_s", "steps", "agreement_limit_rad", "fitsmc_steps_per_s", "peers": {name:
    {"status": "agrees" | "disagrees" | "skipped" | "failed", "note", "agreement_rad",
    "steps_per_s", "ratio"}}}``.  ``ratio`` is fitsmc's steps/s (``kernel_steps_per_s`` when given,
    the kernel bench's figure; else the horizon's own run) over the peer's median, and only for a
    peer that agrees.  A peer that is not installed is skipped with a note, never faked.
    """
    from .bench_scenarios import KERNEL_GAINS, Q_FINAL, _stats, kernel_scenario

    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final >= dt):
        raise ValueError(f"peer horizon must be a finite number >= dt = {dt:g} s, got {t_final!r}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"peer repeats must be an integer >= 1, got {repeats!r}")
    names = (names,) if isinstance(names, str) else tuple(names)
    unknown = [p for p in names if p not in PEERS]
    if unknown:
        raise ValueError(f"peer must be one of {', '.join(PEERS)}, got {unknown[0]!r}")
    arm, fr, _ = kernel_scenario(t_final=t_final, dt=dt)
    q_ref, wall_fitsmc = fitsmc_trajectory(t_final, dt)
    steps = q_ref.shape[0] - 1
    own = steps / wall_fitsmc
    base = kernel_steps_per_s if kernel_steps_per_s else own
    out: dict = {"horizon_s": float(t_final), "steps": int(steps), "dt_s": float(dt), "agreement_limit_rad": AGREEMENT_RAD,
           "fitsmc_steps_per_s": float(base), "fitsmc_horizon_steps_per_s": float(own), "peers": {}}
    for name in names:
        if log:
            log(f"peer {name} ({steps} steps, {repeats} runs)")
        entry: dict = {"status": None, "note": "", "agreement_rad": None, "steps_per_s": None, "ratio": None}
        try:
            peer = make_peer(name, arm, dt)
        except PeerUnavailable as exc:
            entry.update(status="skipped", note=str(exc))
            out["peers"][name] = entry
            continue
        times = []
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                q = closed_loop(peer, arm, fr, Q_FINAL, KERNEL_GAINS, t_final, dt)
                times.append(time.perf_counter() - t0)
        except Exception as exc:   # a peer library's failure is reported, not raised: the others still count
            entry.update(status="failed", note=f"{type(exc).__name__}: {exc}")
            out["peers"][name] = entry
            continue
        dq = float(np.max(np.abs(q - q_ref))) if np.all(np.isfinite(q)) else float("inf")
        entry["agreement_rad"] = dq
        entry["steps_per_s"] = _stats([steps / t for t in times])
        if dq <= AGREEMENT_RAD:
            entry["status"] = "agrees"
            entry["ratio"] = float(base / entry["steps_per_s"]["median"])
        else:
            entry["status"] = "disagrees"
            entry["note"] = f"max |dq| = {dq:.3g} rad > {AGREEMENT_RAD:g} rad: no ratio"
        out["peers"][name] = entry
    return out

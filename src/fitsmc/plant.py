"""The true plant of Fig. 2: arm dynamics (Eq. 1) with per-joint LuGre friction (Eqs. 6-10).

State ``(q, qd, z)`` (paper r_1, r_2, r_z of Eq. 10).  One plant step of length ``h``:

1. **friction, implicit** (:func:`plant_friction`): the friction torque held over the step is
   the mean of Eq. 8 over the exact bristle update (see :mod:`fitsmc.friction`) with the joint
   velocity held at ``v``, ``T(v)``, and ``v`` is the velocity at the *end* of the step, from the
   backward-Euler equation of the rigid body coupled through the mass matrix::

       M(q0) (v - qd0) = h (tau - C(q0, qd0) qd0 - G(q0) - T(v))

   solved by :data:`NEWTON_ITERATIONS` Newton steps with ``M + h diag(dT/dv)`` (``dT/dv`` is
   diagonal, one joint's friction depends on its own velocity; its negative Stribeck part is
   left explicit so the matrix stays positive definite).  ``z`` then advances exactly with
   that ``v`` held.
2. **rigid body, RK4** (:func:`plant_rk4`): classical RK4 on ``(q, qd)`` under the held input
   torque and the held friction torque ``T(v)``.

Why: holding the bristle damping ``sigma1 dz/dt`` at the start-of-step velocity is explicit
Euler on the pre-sliding mode ``M v' = -sigma1 v - sigma0 z``, stable only for
``h < 2 lambda_min(M) / sigma1`` (18 us for the roll joint without armature, 3.7 ms for the
paper's wrist).  Beyond it light joints oscillated and drifted while the run said ok (issue 9,
A2).  The implicit friction is L-stable in that mode at any ``h``, and reduces to the old
split for ``h sigma1 << lambda_min(M)``.  What remains explicit is the smooth rigid body and
the Stribeck slope; :func:`max_step` gives the step up to which the result is accurate,
and :func:`fitsmc.simulation.simulate` refuses a longer one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import kernel
from .arm import dynamics as dyn
from .arm.numpy_dynamics import mass_matrices
from .friction import LUGRE_CACHE_ROWS, bristle_rate, lugre_held_cached

#: Newton steps of the corrector at most, after its first quasi-Newton step (which converges
#: alone in smooth sliding and steady stick), and its stopping rule on the next step's size:
#: ``|dv| <= NEWTON_RTOL |v| + NEWTON_ATOL`` [rad/s] on every joint
NEWTON_ITERATIONS = 6
NEWTON_RTOL = 1e-8
NEWTON_ATOL = 1e-9


class PlantWork(NamedTuple):
    """Scratch of one plant step and the end stops of the run.

    :func:`fitsmc.loop.run_loop` takes the end stops from it and allocates its own scratch per
    call (:func:`fitsmc.loop.local_plant_work`); :func:`plant_step` and the other Python-callable kernels
    work on these arrays."""

    arm: dyn.ArmWork
    buf: np.ndarray    # (PLANT_ROWS, n) friction solves, RK4 stages, the new state, the friction cache
    mat: np.ndarray    # (3, n, n) M(q0), M(q0) + h diag(dT/dv) and its L D L^T factor (dynamics.ldl_solve)
    stop: np.ndarray   # (4, n) end stops: lower, upper [rad or m], stiffness, damping (0 = none)


# rows of PlantWork.buf, named once; from _CACHE on the cache of fitsmc.friction.lugre_held_cached
(_ZNEW, _TF, _AFREE, _V, _DTDV, _RES, _KV, _SQ, _SV, _QS, _VS, _TMP, _QN, _VN, _TP, _TS, _CACHE) = range(17)
PLANT_ROWS = _CACHE + LUGRE_CACHE_ROWS
PLANT_CACHE = _CACHE            #: the cache's velocity row (NaN: nothing cached)


def make_plant_work(n: int, stops=None) -> PlantWork:
    """Plant scratch for ``n`` joints; ``stops`` (4, n) = :func:`fitsmc.arm.stops.end_stops` rows
    (lower, upper, stiffness, damping), None = no end stops."""
    stop = np.zeros((4, n))
    stop[0], stop[1] = -np.inf, np.inf
    if stops is not None:
        stop[:] = np.asarray(stops, dtype=np.float64).reshape(4, n)
    buf = np.concatenate([np.zeros((_CACHE, n)), np.full((LUGRE_CACHE_ROWS, n), np.nan)])   # nothing cached
    return PlantWork(dyn.make_work(n), buf, np.zeros((3, n, n)), stop)


@kernel(forceinline=True, refcount=False)
def stop_torque(stop, i, q, v):
    """End-stop torque on joint ``i`` at position ``q``, velocity ``v`` [N m or N]: one-sided
    penalty ``k p + c dp/dt`` on the penetration ``p`` past a limit, never pulling (>= 0 into the
    range); exactly 0 inside the range and for ``k = 0``."""
    k = stop[2, i]
    if k == 0.0:
        return 0.0
    p = stop[0, i] - q
    if p > 0.0:
        f = k * p - stop[3, i] * v
        return f if f > 0.0 else 0.0
    p = q - stop[1, i]
    if p > 0.0:
        f = k * p + stop[3, i] * v
        return -f if f > 0.0 else 0.0
    return 0.0


#: steps per time constant of the slowest pre-sliding mode that :func:`max_step` requires
STEPS_PER_PRESLIDING_TIME = 4.0


#: fewest radians of an underdamped pre-sliding oscillation a step may span per unit damping ratio
#: (implicit Euler damps it by about omega h / 2 per radian: at h <= 2 zeta / omega the numerical
#: damping stays below the physical one), and the floor used for an undamped bristle
UNDERDAMPED_STEP_PER_ZETA = 2.0
UNDERDAMPED_MIN_OMEGA_H = 0.01
#: seeded poses inside the joint limits at which the mass matrix's eigenvalue range is sampled
MAX_STEP_POSES = 16


def kernel_model(model):
    """A model tuple (:class:`~fitsmc.arm.dynamics.ArmModel`, :class:`~fitsmc.friction.LuGreModel`)
    as the plant kernels take it: writable C-contiguous float64 copies of its arrays.

    A block's nominal model reaches its kernel as writable views of its packed parameters
    (:func:`fitsmc.arm.dynamics.unpack_model`, the estimators' LuGre rows); an
    :class:`~fitsmc.arm.Arm`'s or a :class:`~fitsmc.friction.LuGre`'s own model is read-only.
    numba compiles a kernel once per argument type, and read-only differs from writable, so
    giving the plant writable arrays too makes the plant and the blocks share one compiled
    forward kinematics, CRBA, RNEA, L D L^T solve and Stribeck curve (measured: about 4 s of
    the first JIT).  The kernels never write a model.
    """
    return type(model)._make(np.array(a, dtype=np.float64, order="C") for a in model)


def _check_poses(arm, q) -> list:
    """``q`` (default 0) and :data:`MAX_STEP_POSES` poses drawn inside the joint limits (seed 0)."""
    lo, hi = np.asarray(arm.limits, dtype=np.float64).T
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    rng = np.random.default_rng(0)
    poses = [np.zeros(arm.n) if q is None else np.asarray(q, dtype=np.float64)]
    return poses + [lo + (hi - lo) * rng.random(arm.n) for _ in range(MAX_STEP_POSES)]


def _mass_matrices(arm, poses) -> np.ndarray:
    """M (with the rotor inertia) at each pose (P, n, n), by the NumPy CRBA of
    :func:`fitsmc.arm.numpy_dynamics.mass_matrices`: the kernel's arithmetic term by term, with no
    compile unit of its own (the compiled forward dynamics called from here was one more, with its
    CPython wrapper unboxing the model and scratch tuples, on the first run's critical path)."""
    return mass_matrices(arm.model, np.array(poses, dtype=np.float64).reshape(len(poses), arm.n))


def arm_key(arm, *extra) -> bytes:
    """A digest of everything of ``arm`` that its dynamics and joint ranges depend on (every array
    field and the joint types; not the name or provenance), and of ``extra`` arrays: equal arms
    built twice get the same key."""
    import hashlib

    from .arm.model import _FIELDS

    h = hashlib.blake2b(digest_size=16)
    for f in _FIELDS:
        v = getattr(arm, f)
        if isinstance(v, np.ndarray):
            h.update(f"{f}{v.dtype.str}{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        elif f in ("joint_types", "payload"):
            h.update(f"{f}{v!r}".encode())
    for x in extra:
        h.update(b"-" if x is None else np.ascontiguousarray(x, dtype=np.float64).tobytes())
    return h.digest()


#: {(arm_key(arm, q), MAX_STEP_POSES): _inertia_range(arm, q)}: a Monte Carlo's runs and controllers share the
#: plant arm (the samples vary its friction or the nominal model), so a worker checks it once
_INERTIA_CACHE: dict = {}
_INERTIA_CACHE_SIZE = 16


def _inertia_range(arm, q) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of M over ``q`` and :data:`MAX_STEP_POSES` seeded poses inside
    the joint limits (the stick modes of identical joint friction are M's eigenvectors).

    M comes from :func:`_mass_matrices` (NumPy, nothing to compile).  Cached by content
    (:func:`arm_key`)."""
    key = (arm_key(arm, q), MAX_STEP_POSES)
    hit = _INERTIA_CACHE.get(key)
    if hit is not None:
        return hit
    # one LAPACK call for the stack of matrices
    eig = np.linalg.eigvalsh(_mass_matrices(arm, _check_poses(arm, q)))[:, [0, -1]]
    out = (float(eig[:, 0].min()), float(eig[:, 1].max()))
    if len(_INERTIA_CACHE) >= _INERTIA_CACHE_SIZE:
        _INERTIA_CACHE.pop(next(iter(_INERTIA_CACHE)))
    _INERTIA_CACHE[key] = out
    return out


def max_step(arm, friction, q=None, stops=None) -> float:
    """The largest plant step [s] at which the plant stays accurate, computed from the model.

    The implicit friction keeps every step stable; what bounds accuracy is the pre-sliding mode
    ``m x'' + c x' + sigma0 x = 0`` per joint (c = sigma1 + sigma2), for every inertia ``m`` the
    arm can present: the eigenvalue range of ``M`` over ``q`` (default 0; ``simulate`` passes q0)
    and :data:`MAX_STEP_POSES` seeded poses inside the joint limits.

    * Overdamped (``c^2 >= 4 sigma0 m``): the slow root ``|lambda| = 2 sigma0 / (c + sqrt(c^2 -
      4 sigma0 m))`` must be resolved, ``h <= 1 / (4 |lambda|)``.  ``|lambda|`` grows with ``m`` up
      to ``2 sigma0 / c`` at critical damping ``m* = c^2 / (4 sigma0)`` (0.2 kg m^2 with Table 2),
      so ``m*`` is taken when it lies in the range: ``h <= c / (8 sigma0)`` = 2.1 ms with Table 2.
    * Underdamped: ``h <= min(1 / (4 omega), max(2 zeta, 0.01) / omega)`` with ``omega =
      sqrt(sigma0 / m)`` and ``zeta = c / (2 sqrt(sigma0 m))``: implicit Euler damps the oscillation
      by about ``omega h / 2`` per radian, which then stays below the physical damping (an undamped
      bristle, ``c = 0``, gets the floor ``omega h <= 0.01``).

    Measured against LSODA (tests/test_plant.py, docs/paper-notes.md §3.4): a stuck joint within
    2e-4 rad and a sliding one within 1.5 % of its travel at 4 ms with Table 2.
    """
    q = np.zeros(arm.n) if q is None else np.asarray(q, dtype=np.float64)
    h_stop = stop_step(arm, stops, q)
    on = np.asarray(friction.enabled) != 0
    if not np.any(on):
        return h_stop
    m_lo, m_hi = _inertia_range(arm, q)
    s0 = np.asarray(friction.sigma0, dtype=np.float64)[on]
    c = (np.asarray(friction.sigma1, dtype=np.float64) + np.asarray(friction.sigma2, dtype=np.float64))[on]
    h = np.inf
    for j in range(s0.size):
        m_crit = c[j] * c[j] / (4.0 * s0[j])
        for m in {m_lo, m_hi, min(max(m_crit, m_lo), m_hi)}:
            disc = c[j] * c[j] - 4.0 * s0[j] * m
            if disc >= 0:
                # overdamped: (c - sqrt(disc)) / 2m written without the cancellation
                lam = 2.0 * s0[j] / (c[j] + np.sqrt(disc))
                hj = 1.0 / (STEPS_PER_PRESLIDING_TIME * lam)
            else:
                omega = np.sqrt(s0[j] / m)
                zeta = c[j] / (2.0 * np.sqrt(s0[j] * m))
                hj = min(1.0 / (STEPS_PER_PRESLIDING_TIME * omega),
                         max(UNDERDAMPED_STEP_PER_ZETA * zeta, UNDERDAMPED_MIN_OMEGA_H) / omega)
            h = min(h, hj)
    return float(min(h, h_stop))


#: RK4 resolves an end stop's contact mode when omega h <= STOP_OMEGA_H and (c / m) h <=
#: STOP_DAMPING_H (RK4 is stable to omega h = 2.8 and c h / m = 2.8; a quarter of that keeps
#: the bounce within a few per cent of the exact one)
STOP_OMEGA_H = 0.5
STOP_DAMPING_H = 0.7


def stop_step(arm, stops, q=None) -> float:
    """The largest step [s] at which RK4 resolves the end stops ``stops`` (4, n).

    One engaged stop ``j`` rings at ``omega_j^2 = k_j (M^-1)_jj`` and decays at ``c_j (M^-1)_jj``
    (the constraint-space inertia, as MuJoCo's ``1 / A_jj``); over ``q`` and the poses of
    :func:`max_step` the step keeps ``omega h <= STOP_OMEGA_H`` and ``rate h <= STOP_DAMPING_H``.
    Several stops engaged at once ring at most at ``lambda_max(M^-1 K) <= sum_j k_j (M^-1)_jj <= n
    max omega_j^2``: ``sqrt(n) STOP_OMEGA_H`` stays inside RK4's stability limit 2.8 for n <= 31
    joints, so the bound is for accuracy with one contact and stability with any.  ``inf``
    without stops."""
    if stops is None:
        return float("inf")
    st = np.asarray(stops, dtype=np.float64).reshape(4, arm.n)
    k, c = st[2], st[3]
    if not np.any(k > 0):
        return float("inf")
    ainv = np.max(np.diagonal(np.linalg.inv(_mass_matrices(arm, _check_poses(arm, q))), axis1=1, axis2=2), axis=0)
    h = STOP_OMEGA_H / np.sqrt(float(np.max(k * ainv)))
    rate = float(np.max(c * ainv))
    if rate > 0:
        h = min(h, STOP_DAMPING_H / rate)
    return float(h)


def check_step(arm, friction, dt: float, q=None, stops=None) -> None:
    """Refuse a plant step beyond :func:`max_step` with a one-line ValueError that quotes the bound."""
    h = max_step(arm, friction, q, stops)
    hs = stop_step(arm, stops, q)
    if dt > h * (1.0 + 1e-12) and hs <= h:
        raise ValueError(
            f"sim.dt_plant = {dt:g} s is beyond the largest step {h:.3g} s that resolves the joint end stops "
            f"(omega h <= {STOP_OMEGA_H:g} for the stiffest stop, see fitsmc.plant.stop_step); choose "
            f"sim.dt_plant <= {h:.3g} s, a longer plant.stop_time_constant or plant.joint_limits = false")
    if dt > h * (1.0 + 1e-12):
        raise ValueError(
            f"sim.dt_plant = {dt:g} s is beyond the largest accurate plant step {h:.3g} s for this arm and "
            f"friction (a quarter of the slowest pre-sliding time constant, about (sigma1 + sigma2) / sigma0; "
            f"see fitsmc.plant.max_step); choose sim.dt_plant <= {h:.3g} s")


# the plant's helpers with two call sites are inlined by LLVM (forceinline), not at numba-IR
# level: the same machine code, but numba types and lowers each once instead of once per call
# site; _accel (one call site) is inlined at numba-IR level, without a compile unit of its own
@kernel(inline="always", refcount=False)
def _accel(arm, work, q, qd, tau, tf, qdd, tmp, stop):
    """qdd for applied torque tau, held friction torque tf and the end stops at (q, qd)."""
    n = q.shape[0]
    for i in range(n):
        tmp[i] = tau[i] - tf[i] + stop_torque(stop, i, q[i], qd[i])
    return dyn.forward_dynamics(arm, work, q, qd, tmp, qdd)


@kernel(forceinline=True, refcount=False)
def _residual(pw, base, force, dt, out):
    """``out = -(M0 (v - base) + h (T - force))`` with v, T from ``pw``."""
    b = pw.buf
    M = pw.mat[0]
    n = out.shape[0]
    for i in range(n):
        s = dt * (b[_TF, i] - force[i])
        for j in range(n):
            s += M[i, j] * (b[_V, j] - base[j])
        out[i] = -s


@kernel(forceinline=True, refcount=False)
def _factor_solve(pw, dt, rhs, x):
    """Factor ``M0 + h diag(dT/dv)`` (dT/dv from ``pw``, already >= 0) and solve it for ``x``."""
    M = pw.mat[0]
    A = pw.mat[1]
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = M[i, j]
        A[i, i] += dt * pw.buf[_DTDV, i]
    return dyn.ldl_solve(A, rhs, pw.mat[2], x)


@kernel(forceinline=True, refcount=False)
def _friction_eval(fric, pw, z, dt):
    """Held friction ``T``, clamped slope ``max(dT/dv, 0)`` and ``z_new`` at the ``v`` in ``pw``."""
    b = pw.buf
    cache = b[_CACHE:]
    for i in range(z.shape[0]):
        zn, t_i, d_i = lugre_held_cached(fric, i, b[_V, i], z[i], dt, cache)
        b[_ZNEW, i] = zn
        b[_TF, i] = t_i
        b[_DTDV, i] = d_i if d_i > 0.0 else 0.0


# inlined at numba-IR level: one call site in the loop (and one in plant_step), so it is typed
# once either way, and it has no compile unit of its own, whose optimisation and machine code
# the loop's would only repeat (measured: the loop's first compile 55.65G -> 54.41G instructions
# with _accel inlined so too, callgrind)
@kernel(inline="always", refcount=False)
def plant_solve(arm, fric, pw, q, qd, z, tau, dt, tf_out):
    """Compute one plant step from ``(q, qd, z)`` into ``pw`` (module docstring); no state change.

    ``tf_out`` receives the friction torque held over the step [N m]; :func:`plant_commit`
    then writes the new state.  Returns 0, or 1 if a mass matrix is not positive definite (the
    state written is then what was computed up to that point, possibly non-finite).
    ``pw``'s friction cache (:func:`fitsmc.friction.lugre_held_cached`) must be for ``fric`` and
    ``dt`` or empty: the predictor's ``qd`` is the velocity the last corrector ended at, so its
    terms come from there (half of the step's exp/expm1 calls, ab_trees: kernel 1.2 % faster).
    """
    n = q.shape[0]
    b = pw.buf
    w = pw.arm
    M0 = pw.mat[0]
    LA = pw.mat[2]
    v = b[_V]
    res = b[_RES]
    rhs = b[_SQ]
    # a failed step commits what it computed, so a non-finite state shows as divergence
    for i in range(n):
        b[_QN, i] = q[i]
        b[_VN, i] = qd[i]
        b[_ZNEW, i] = z[i]
    kv = b[_KV]        # stage acceleration
    sq = b[_SQ]        # running sum of position slopes
    sv = b[_SV]        # running sum of velocity slopes
    qs = b[_QS]
    vs = b[_VS]
    tmp = b[_TMP]
    tp = b[_TP]
    zero = b[_TS]
    for i in range(n):
        zero[i] = 0.0
    st = 0
    # pass -1 is the free acceleration at the start of the step, passes 0..3 the stages of
    # classical RK4 (weights 1, 2, 2, 1; offsets 0, h/2, h/2, h): one loop and one call of the
    # dynamics, so that they appear once in the compiled code (unrolled and inlined took 78 s
    # to compile against 6 s; a second call site for pass -1 cost about 1 s of the first JIT)
    for stage in range(-1, 4):
        if stage != 0:
            first = stage < 0
            # pass -1: tau and the stops without friction (tau - 0.0 is tau, bit for bit)
            code = _accel(arm, w, q if first else qs, qd if first else vs, tau, zero if first else tp,
                          b[_AFREE] if first else kv, tmp, pw.stop)
            if first:
                # M(q0) (kept), w.L = its L D L^T factor, w.h = tau + stops - C qd0 - G, a_free =
                # M^-1 w.h; the end stops are a smooth force of (q, qd), integrated by RK4 with
                # the rigid body
                if code != 0:
                    return 1
                for i in range(n):
                    v[i] = qd[i]
                    for j in range(n):
                        M0[i, j] = w.M[i, j]
                # 1. predictor: one linearly implicit Euler step, (M0 + h T') dv = h (tau - C qd -
                # G - T(qd0)); the friction over the RK4 stages is its linear model T(qd0) + T' dv
                _friction_eval(fric, pw, z, dt)
                for i in range(n):
                    rhs[i] = dt * (w.h[i] - b[_TF, i])
                if _factor_solve(pw, dt, rhs, res) != 0:
                    return 1
                for i in range(n):
                    v[i] += res[i]
                    tp[i] = b[_TF, i] + b[_DTDV, i] * res[i]
                # 2. RK4 on (q, qd) under tau and the predicted friction; stage 1 reuses M(q0)'s
                # factor
                dyn.ldl_substitute(w.L, tp, kv)
                for i in range(n):
                    kv[i] = b[_AFREE, i] - kv[i]
                    qs[i] = q[i]
                    vs[i] = qd[i]
                    sq[i] = 0.0
                    sv[i] = 0.0
                continue
            st += code
        wgt = 1.0 if (stage == 0 or stage == 3) else 2.0
        c = 0.5 * dt if stage < 2 else dt
        for i in range(n):
            sq[i] += wgt * vs[i]
            sv[i] += wgt * kv[i]
            # next stage state from this stage's slopes (unused after the last stage)
            nq = q[i] + c * vs[i]
            vs[i] = qd[i] + c * kv[i]
            qs[i] = nq
    vn = b[_VN]
    for i in range(n):
        b[_QN, i] = q[i] + dt / 6.0 * sq[i]
        vn[i] = qd[i] + dt / 6.0 * sv[i]
    if st != 0:
        return 1
    # 3. corrector: M0 (v - v_rk4) + h (T(v) - T_pred) = 0, the step's friction implicit against
    # the RK4 velocity, so that a stuck light joint absorbs the rigid-body forces that changed
    # within the step.  First a step with the predictor's factor, taking T(v) = T_pred at v
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M0[i, j] * (v[j] - vn[j])
        tmp[i] = -s
    dyn.ldl_substitute(LA, tmp, res)
    for i in range(n):
        v[i] += res[i]
    for it in range(NEWTON_ITERATIONS + 1):
        _friction_eval(fric, pw, z, dt)
        _residual(pw, vn, tp, dt, tmp)
        dyn.ldl_substitute(LA, tmp, res)
        done = True
        for i in range(n):
            if not (abs(res[i]) <= NEWTON_RTOL * abs(v[i]) + NEWTON_ATOL):
                done = False
        if done or it == NEWTON_ITERATIONS:
            break
        # Newton with the slope at this v
        if _factor_solve(pw, dt, tmp, res) != 0:
            return 1
        for i in range(n):
            v[i] += res[i]
    for i in range(n):
        # position: the velocity change moves the step's mean velocity by half of it
        b[_QN, i] += 0.5 * dt * (v[i] - vn[i])
        vn[i] = v[i]
        tf_out[i] = b[_TF, i]
    return 0


@kernel(inline="always", refcount=False)
def plant_commit(pw, q, qd, z):
    """Second half of a plant step: ``(q, qd, z) <-`` the state :func:`plant_solve` computed."""
    b = pw.buf
    for i in range(q.shape[0]):
        q[i] = b[_QN, i]
        qd[i] = b[_VN, i]
        z[i] = b[_ZNEW, i]


@kernel(refcount=False)
def plant_step(arm, fric, pw, q, qd, z, tau, dt, tf_out):
    """Advance ``(q, qd, z)`` in place by one step ``dt`` under held torque ``tau``.

    ``tf_out`` receives the friction torque held over the step [N m].
    Returns 0, or 1 if the mass matrix lost positive definiteness (non-finite state).
    """
    for i in range(q.shape[0]):     # another model or step may come with the same pw
        pw.buf[_CACHE, i] = np.nan
    st = plant_solve(arm, fric, pw, q, qd, z, tau, dt, tf_out)
    plant_commit(pw, q, qd, z)
    return st


@kernel(inline="always", refcount=False)
def plant_truth(fric, q, qd, z, truth):
    """Fill the (5, n) truth rows: q, qd, z, dz/dt (Eq. 6) and T_F (Eq. 8) at this instant."""
    n = q.shape[0]
    for i in range(n):
        v = qd[i]
        truth[0, i] = q[i]
        truth[1, i] = v
        truth[2, i] = z[i]
        if fric.enabled[i] != 0.0:
            zd = bristle_rate(fric, i, v, z[i])
            truth[3, i] = zd
            truth[4, i] = fric.sigma0[i] * z[i] + fric.sigma1[i] * zd + fric.sigma2[i] * v
        else:
            truth[3, i] = 0.0
            truth[4, i] = 0.0

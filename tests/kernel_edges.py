"""Edge-input calls of every numba kernel in fitsmc, as a table (used by tests/test_kernel_edges.py).

Each case calls kernels directly (as the simulation loop does, no Python wrapper in between)
with the inputs at which a careless denominator or domain error shows up: velocities 0, -0,
+-1e-300, +-5e-324 (subnormal), +-1e10; the bristle state at its bound +-tau_s/sigma0; zero and
subnormal step lengths; repeated and first-call sample times; zero masses; a tiny boundary
layer.  A case returns every number it computed (outputs and status codes) as a flat list of
floats.

Run as a script it prints ``{case: {"error": str | None, "out": [...]}}`` as JSON, so the test
can run the same table under ``NUMBA_DISABLE_JIT=1`` in a subprocess (JIT state is process
wide) and compare:

* under the JIT (``error_model="numpy"``, :mod:`fitsmc._jit`), a float division by zero gives
  inf or NaN, which the case's finiteness check then catches;
* without the JIT, Python floats raise ``ZeroDivisionError``, ``OverflowError`` or a math domain
  ``ValueError`` where numba returns inf or NaN.

``nonfinite`` on a case says why NaN/inf outputs are legitimate for it (non-finite inputs, or an
overflow that the divergence check of the loop then catches); every other case must return
finite numbers only.
"""

from __future__ import annotations

import json
import math
import sys
import traceback

import numpy as np

import fitsmc
from fitsmc import observer as obs
from fitsmc import friction as frm
from fitsmc import plant as pl
from fitsmc import reference as refm
from fitsmc import sensors as sen
from fitsmc import loop as loopm
from fitsmc import simulation as simm
from fitsmc.arm import dynamics as dyn
from fitsmc.controller import ctc as ctcm
from fitsmc.controller import fitsmc as fsm
from fitsmc.estimator import compensation as comp
from fitsmc.estimator import nn as nnm
from fitsmc.config.controller import FITSMCConfig
from fitsmc.friction import LuGre, _phi12, bristle_torque, lugre_step, lugre_zdot, stribeck

TINY, SUB, HUGE = 1e-300, 5e-324, 1e10


def unchecked_fitsmc(arm, **kw):
    """A FIT-SMC controller with gains past the config's ranges (e.g. boundary_layer = TINY): the
    constructor validates like the config does, so an edge case of the kernel builds its table
    without validation (pydantic's model_construct)."""
    return fsm.FITSMC.from_model(arm, FITSMCConfig.model_construct(kind="fitsmc", **kw))
V_EDGE = [0.0, -0.0, TINY, -TINY, SUB, -SUB, HUGE, -HUGE, 1.0, -1.0]
V_NONFINITE = [math.nan, math.inf, -math.inf]
H_EDGE = [0.0, SUB, TINY, 1e-4, 1.0]

CASES: dict = {}


def case(*covers, nonfinite=None):
    """Register a case; ``covers`` names the kernels (module.function) it calls."""

    def wrap(fn):
        CASES[fn.__name__] = dict(fn=fn, covers=covers, nonfinite=nonfinite)
        return fn

    return wrap


def flat(*xs) -> list:
    out = []
    for x in xs:
        if isinstance(x, (tuple, list)):
            out += flat(*x)
        else:
            out += [float(v) for v in np.ravel(np.asarray(x, dtype=np.float64))]
    return out


# ------------------------------------------------------------------ shared objects
def lugre3():
    """Three joints with Stribeck exponents 1, 2 and 1.5 (the three code paths of stribeck)."""
    return LuGre(3, exponent=[1.0, 2.0, 1.5])


def arm4():
    return fitsmc.ed7220c(joints=4)


def massless(arm):
    return arm.replace(mass=np.zeros(arm.n), inertia=np.zeros((arm.n, 3, 3)), armature=np.zeros(arm.n))


def edge_vectors(n, values=(0.0, -0.0, TINY, -TINY, SUB, -SUB, 1.0, -1.0)):
    """Velocity vectors of length n cycling through ``values`` (and all-zero); +-1e10 is separate."""
    values = list(values)
    vs = [np.zeros(n)]
    for k in range(0, len(values), n):
        vs.append(np.array((values[k:k + n] + values)[:n]))
    return vs


# ============================================================================ friction
@case("friction.stribeck")
def friction_stribeck():
    m = lugre3().model
    return flat([stribeck(m, i, v) for i in range(3) for v in V_EDGE])


@case("friction.stribeck", nonfinite="NaN velocity propagates (inf gives the Coulomb level)")
def friction_stribeck_nonfinite():
    m = lugre3().model
    return flat([stribeck(m, i, v) for i in range(3) for v in V_NONFINITE])


@case("friction._phi12")
def friction_phi12():
    xs = [0.0, SUB, TINY, 1e-8, np.nextafter(1e-2, 0.0), 1e-2, 1.0, 30.0, 1e10, 1e300, np.finfo(float).max]
    return flat([_phi12(x) for x in xs])


@case("friction.lugre_step", "friction.bristle_torque", "friction.lugre_zdot", "friction.bristle_rate",
      "friction.bristle_rate_g")
def friction_lugre_at_the_bound():
    f = lugre3()
    m = f.model
    b = f.z_bound()
    out = []
    for v in V_EDGE:
        for zs in (-1.0, 0.0, 1.0):
            for dt in H_EDGE:
                V = np.full(3, v)
                Z = zs * b
                zn, zm, zd, tb, zr = (np.zeros(3) for _ in range(5))
                lugre_step(m, V, Z, dt, zn, zm, zd)
                bristle_torque(m, zm, zd, tb)
                lugre_zdot(m, V, Z, zr)
                out += flat(zn, zm, zd, tb, zr)
    return out


@case("friction.lugre_step", "friction.lugre_zdot", nonfinite="non-finite velocities propagate")
def friction_lugre_nonfinite():
    f = lugre3()
    out = []
    for v in V_NONFINITE:
        zn, zm, zd, zr = (np.zeros(3) for _ in range(4))
        lugre_step(f.model, np.full(3, v), f.z_bound(), 1e-4, zn, zm, zd)
        lugre_zdot(f.model, np.full(3, v), f.z_bound(), zr)
        out += flat(zn, zm, zd, zr)
    return out


# ============================================================================ arm dynamics
def _dynamics(arm, q, qd, tau):
    m = arm.model
    n = arm.n
    w = dyn.make_work(n)
    M = np.zeros((n, n))
    C = np.zeros((n, n))
    tq = np.zeros(n)
    qdd = np.zeros(n)
    x = np.zeros(n)
    dyn.forward_kinematics(m, w, q)
    dyn.crba(m, w, M, True)
    dyn.rnea(m, w, qd, np.ones(n), 1.0, tq, True)
    st_chol = dyn.ldl_solve(M.copy(), np.ones(n), np.zeros((n, n)), x)
    dyn.coriolis_matrix(m, w, qd, C, np.zeros((3, n)), np.zeros((3, n)), np.zeros((3, n)), np.zeros((3, n)),
                        np.zeros((n + 1, 3)))
    T, U = dyn.energy(m, w, q, qd)
    st = dyn.forward_dynamics(m, w, q, qd, tau, qdd)
    c3 = np.zeros(3)
    dyn._cross(w.o[1], w.o[2], c3)
    d3 = dyn._dot3(w.o[1], w.o[2])
    return flat(M, tq, C, T, U, st, qdd, st_chol, x if st_chol == 0 else 0.0, c3, d3)


@case("dynamics.forward_kinematics", "dynamics.crba", "dynamics.rnea", "dynamics.ldl_solve", "dynamics.ldl_substitute",
      "coriolis.coriolis_matrix", "dynamics.energy", "dynamics.forward_dynamics", "coriolis._cross",
      "dynamics._dot3")
def arm_dynamics_edges():
    arm = arm4()
    out = []
    for q in (np.zeros(4), np.full(4, TINY), np.array([HUGE, -HUGE, 1.0, SUB])):
        for qd in edge_vectors(4):
            out += _dynamics(arm, q, qd, np.zeros(4))
    return out


@case("dynamics.forward_kinematics", "dynamics.crba", "dynamics.rnea", "dynamics.ldl_solve",
      "coriolis.coriolis_matrix", "dynamics.energy", "dynamics.forward_dynamics")
def arm_dynamics_zero_masses():
    # M = 0: the L D L^T solve reports "not positive definite" (status 1) instead of dividing by zero
    arm = massless(arm4())
    out = []
    for qd in (np.zeros(4), np.full(4, HUGE)):
        out += _dynamics(arm, np.zeros(4), qd, np.ones(4))
    return out


@case("dynamics.ldl_solve", "dynamics.ldl_substitute")
def ldl_tiny_and_huge_pivots():
    # the factor keeps 1 / d_j: pivots of 1e-300 and 1e300 (reciprocals within range), one below
    # LDL_MIN_PIVOT (refused: status 1), a coupled pair with a tiny pivot, a pivot of 2^-50 left by
    # cancellation, entries of 1e200 (no intermediate overflow), and a refactorisation into a
    # factor left by a failed one
    out = []
    for A in (np.diag([TINY, 1.0, 1e300, 1.0]), np.array([[TINY, 1e-150], [1e-150, 2.0]]),
              np.array([[1.0, 0.5], [0.5, 0.25 + 2.0 ** -50]]), np.array([[1e200, 5e199], [5e199, 1e200]])):
        n = A.shape[0]
        L = np.full((n, n), np.nan)
        x = np.zeros(n)
        st = dyn.ldl_solve(A, np.ones(n), L, x)
        y = np.zeros(n)
        dyn.ldl_substitute(L, np.ones(n), y)
        out += flat(st, x, y, np.tril(L))
    L = np.zeros((2, 2))
    x = np.zeros(2)
    out.append(dyn.ldl_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2), L, x))   # fails: 1
    out.append(dyn.ldl_solve(np.diag([1.0, SUB]), np.ones(2), L, x))              # pivot < LDL_MIN_PIVOT: 1
    out.append(dyn.ldl_solve(np.array([[4.0, 2.0], [2.0, 5.0]]), np.ones(2), L, x))   # reuses L: 0
    return out + flat(x, np.tril(L))


@case("dynamics.forward_dynamics", "dynamics.rnea", "coriolis.coriolis_matrix", "dynamics.energy")
def arm_dynamics_huge_velocity():
    # |qd| = 1e10: |C qd| ~ 1e20 and T ~ 1e20 J, still finite
    arm = arm4()
    return _dynamics(arm, np.zeros(4), np.array([HUGE, -HUGE, HUGE, -HUGE]), np.full(4, HUGE))


@case("dynamics.forward_kinematics", "dynamics.crba", "dynamics.rnea", "coriolis.coriolis_matrix",
      "dynamics.forward_dynamics", "dynamics.energy")
def arm_dynamics_ordinary_configurations():
    # not an edge: seeded poses inside the joint ranges, so that M, G, C are compared between
    # the JIT and plain Python where they matter (the JIT parity of item 5)
    arm = arm4()
    rng = np.random.default_rng(11)
    out = []
    for _ in range(8):
        q = rng.uniform(arm.limits[:, 0], arm.limits[:, 1])
        qd = rng.uniform(-3.0, 3.0, 4)
        tau = rng.uniform(-20.0, 20.0, 4)
        out += _dynamics(arm, q, qd, tau)
        out += _dynamics(arm, q, np.zeros(4), np.zeros(4))      # M and G alone (qd = 0)
    return out


@case("chain.unpack_model", "chain.work_from_buffer")
def arm_packing():
    arm = arm4()
    p = dyn.pack_model(arm.model)
    m2, o = dyn.unpack_model(p, 0)
    b = np.zeros(dyn.work_size(4) + 3)
    w, o2 = dyn.work_from_buffer(b, 3, 4)
    return flat(o, o2, m2.mass, m2.rot, w.M.shape)


@case("chain.model_shapes", "chain.nominal_model")
def nominal_models():
    # a packed model as a controller reads it, pinned to its own joint count (1 and 4 joints: the
    # model itself) and to one more and one fewer (refused: ok False)
    out = []
    for n in (1, 4):
        p = dyn.pack_model(fitsmc.ed7220c(joints=n).model)
        m, ok = dyn.nominal_model(p, n)
        out += flat(ok, m.mass, m.rot, m.inertia, m.gravity, [len(s) for s in dyn.model_shapes(n)])
        for k in (n + 1, n - 1):
            out.append(float(dyn.nominal_model(p, k)[1]))
    return out


# ============================================================================ plant
def _plant(arm, fric, q, qd, z, tau, dt):
    pw = pl.make_plant_work(arm.n)
    q, qd, z = q.copy(), qd.copy(), z.copy()
    tf = np.zeros(arm.n)
    truth = np.zeros((5, arm.n))
    pl.plant_truth(fric.model, q, qd, z, truth)
    s1 = pl.plant_solve(arm.model, fric.model, pw, q, qd, z, tau, dt, tf)
    pl.plant_commit(pw, q, qd, z)
    s2 = pl.plant_step(arm.model, fric.model, pw, q, qd, z, tau, dt, tf)
    return flat(truth, tf, s1, s2, q, qd, z)


@case("plant.plant_truth", "plant.plant_solve", "plant.plant_commit", "plant.plant_step", "plant._accel",
      "plant._friction_eval", "plant._residual", "plant._factor_solve", "friction.lugre_held", "friction._phi12_d",
      "friction.lugre_velocity_terms", "friction.lugre_held_from_terms", "friction.lugre_held_cached")
def plant_edges():
    arm = arm4()
    fric = LuGre(4, exponent=[1.0, 2.0, 1.5, 1.0], enabled=[True, True, True, False])
    b = fric.z_bound()
    out = []
    for qd in edge_vectors(4):
        for z in (b, -b, np.zeros(4)):
            for dt in (0.0, TINY, 1e-4):
                out += _plant(arm, fric, np.zeros(4), qd, z, np.zeros(4), dt)
    return out


@case("friction.lugre_held_cached", "friction.lugre_velocity_terms", "friction.lugre_held_from_terms",
      nonfinite="a NaN velocity propagates; the empty cache and its disabled joint hold NaN")
def friction_held_cache():
    # misses, hits (a repeated velocity, +0 after -0), a NaN velocity (never a hit), a disabled joint
    fric = LuGre(3, exponent=[1.0, 2.0, 1.5], enabled=[True, True, False])
    cache = np.full((9, 3), np.nan)
    out = []
    for v in (0.0, -0.0, 0.0, TINY, TINY, -HUGE, -HUGE, np.nan, np.nan, 1.0, SUB):
        for dt in (1e-4, 1e-4):
            for i in range(3):
                out += flat(frm.lugre_held_cached(fric.model, i, v, 0.5 * fric.z_bound()[i], dt, cache))
    return out + flat(cache)


@case("plant.stop_torque", "plant.plant_solve", "plant.plant_step", "plant._accel")
def plant_end_stops():
    # positions at, inside and past the limits, edge velocities, zero/huge stiffness, inf limits
    stop = np.array([[-1.0, -np.inf, -1.0, 0.0], [1.0, np.inf, 1.0, 0.0], [1e4, 1e4, 0.0, HUGE], [50.0, 0.0, 0.0, 0.0]])
    out = []
    for qv in (-2.0, -1.0, -1.0 - TINY, 0.0, 1.0, 1.0 + SUB, 2.0, HUGE, -HUGE):
        for v in V_EDGE:
            out += [pl.stop_torque(stop, i, qv, v) for i in range(4)]
    arm = arm4()
    pw = pl.make_plant_work(4, stop)
    q, qd, z, tf = np.array([-1.5, 0.0, 2.0, 0.0]), np.zeros(4), np.zeros(4), np.zeros(4)
    out.append(pl.plant_step(arm.model, LuGre(4).model, pw, q, qd, z, np.zeros(4), 1e-4, tf))
    return out + flat(q, qd)


@case("plant.plant_solve", "plant.plant_step", "plant._accel")
def plant_zero_masses():
    # singular M: status 1 from every stage, no exception
    arm = massless(arm4())
    return _plant(arm, LuGre(4), np.zeros(4), np.ones(4), np.zeros(4), np.ones(4), 1e-4)


@case("plant.plant_step", "plant.plant_truth", nonfinite="|qd| = 1e10 with dt = 1 ms: the state overflows within "
      "the RK4 stages (inf - inf = NaN); the loop's divergence check reports it")
def plant_huge_velocity():
    arm = arm4()
    return _plant(arm, LuGre(4), np.zeros(4), np.array([HUGE, -HUGE, HUGE, -HUGE]), np.zeros(4), np.zeros(4), 1e-3)


# ============================================================================ observers
@case("observer.sta_update", "observer._red_gain_scalar")
def observer_sta_update():
    out = []
    for chi, e, b, V in ((1.0, 10.0, 1000.0, 0.0), (1.0, 10.0, 1000.0, HUGE), (TINY, TINY, 1.0, 0.0)):
        k1, k2 = obs._red_gain_scalar(chi, e, b, V)
        out += flat(k1, k2)
        for method in (0, 1):
            for h in H_EDGE + [-1e-4]:
                for x1, q in ((0.0, 0.0), (0.0, TINY), (HUGE, -HUGE), (SUB, 0.0), (1.0, 1.0 + 1e-16)):
                    for x2 in (0.0, -TINY, HUGE):
                        out += flat(obs.sta_update(x1, x2, q, k1, k2, h, method))
    return out


@case("observer.sta_update", nonfinite="non-finite positions propagate")
def observer_sta_update_nonfinite():
    out = []
    for method in (0, 1):
        for q in V_NONFINITE:
            out += flat(obs.sta_update(0.0, 0.0, q, 30.0, 1000.0, 1e-4, method))
    return out


def _observer_sequence(blk, times, qs):
    """Run an observer kernel over a sequence of (t, q) samples; returns est rows and codes."""
    n = blk.n
    p = np.ascontiguousarray(blk.params(), dtype=np.float64)
    s = np.ascontiguousarray(blk.initial_state(np.zeros(n)), dtype=np.float64)
    truth = np.zeros((5, n))
    est = np.zeros((2, n))
    out = []
    for t, q in zip(times, qs):
        code = blk.kernel(p, s, t, np.asarray(q, dtype=np.float64), truth, est)
        out += flat(code, est)
    return out


SEQ_T = [0.0, 0.0, SUB, 1e-4, 1e-4, 2e-4, 2e-4 + 1e-300, 1.0]           # first call, repeated t, tiny h
SEQ_Q = [[0.0, TINY], [0.0, TINY], [TINY, 0.0], [1e-3, -1e-3], [1e-3, -1e-3], [0.0, 0.0], [1e-3, 0.0], [HUGE, -HUGE]]


@case("observer.red_step", "observer._sta_observer", "observer.levant_step")
def observer_red_levant_sequence():
    out = []
    for blk in (obs.RED(2), obs.RED(2, method="euler", accel_bound_velocity=1.0), obs.Levant(2), obs.Levant(2, method="euler")):
        out += _observer_sequence(blk, SEQ_T, SEQ_Q)
    return out


@case("observer.backward_difference", "observer.backward_difference_step")
def observer_backward_difference_sequence():
    out = []
    for blk in (obs.BackwardDifference(2), obs.BackwardDifference(2, filter_time_constant=0.01)):
        out += _observer_sequence(blk, SEQ_T, SEQ_Q)
    return out


@case("observer.backward_difference", "observer.backward_difference_step")
def observer_backward_difference_zero_and_repeated_h():
    # h = 0 (repeated t) and the first call never divide
    out = []
    for tau in (0.0, 1e-2):
        blk = obs.BackwardDifference(2, filter_time_constant=tau)
        out += _observer_sequence(blk, [0.0, 0.0, 0.0, 1e-4, 1e-4], [[0.0, 0.0], [1.0, -1.0], [HUGE, -HUGE], [0.0, 0.0], [1.0, 1.0]])
    return out


@case("observer.true_state_step")
def observer_true_state():
    blk = obs.TrueState(2)
    truth = np.zeros((5, 2))
    truth[0] = [HUGE, -TINY]
    truth[1] = [SUB, -HUGE]
    est = np.zeros((2, 2))
    code = blk.kernel(blk.params(), blk.initial_state(np.zeros(2)), 0.0, np.zeros(2), truth, est)
    return flat(code, est)


# ============================================================================ controllers
def _controller_sequence(ctl, q_list, qd_list, times):
    n = ctl.n
    p = np.ascontiguousarray(ctl.params(), dtype=np.float64)
    s = np.ascontiguousarray(ctl.initial_state(np.zeros(n)), dtype=np.float64)
    sig = np.zeros((max(len(ctl.signal_names), 1), n))
    tau = np.zeros(n)
    fb = np.zeros(n)
    out = []
    for t, q, qd in zip(times, q_list, qd_list):
        est = np.vstack([q, qd]).astype(np.float64)
        ref = np.zeros((3, n))
        ref[0] = 0.5
        code = ctl.kernel(p, s, t, np.asarray(q, dtype=np.float64), est, ref, np.zeros(n), tau, fb, sig)
        out += flat(code, tau if code == 0 else 0.0, fb if code == 0 else 0.0)
    return out


CTL_T = [0.0, 0.0, SUB, 1e-4, 2e-4]
CTL_Q = [np.zeros(4), np.full(4, TINY), np.full(4, -TINY), np.full(4, SUB), np.array([0.5, 0.5 + 1e-16, 0.5, 0.5])]
CTL_QD = [np.zeros(4), np.full(4, -TINY), np.full(4, SUB), np.zeros(4), np.full(4, TINY)]


@case("base.finish_update")
def controller_finish_update():
    from fitsmc.controller import base as cbase

    out = []
    for t in CTL_T:
        for x in V_EDGE + [1e15, -1e15, 1e300]:
            s = np.zeros(2)
            tau = np.full(3, x)
            fb = np.ones(3)
            code = cbase.finish_update(s, ctcm.STATE, t, tau, np.full(3, TINY), fb)
            out += flat(code, tau if code == 0 else 0.0, fb, s if code == 0 else 0.0)
    return out


@case("layout.row", "layout.blob", "layout.part")
def layout_accessors():
    # empty rows (n = 0), empty blobs and parts past the end of a blob (empty views)
    from fitsmc import layout as lay

    L = lay.Layout("edge params", scalars=("a",), rows=("r", "q"), blobs=("b", "c"))
    out = []
    for n in (0, 1, 3):
        for bsize in (0, 1, 6):
            p = L.pack(n, a=-HUGE, r=np.full(n, HUGE), q=np.full(n, -TINY), b=np.full(bsize, SUB),
                       c=np.arange(float(bsize)))
            out += flat(lay.row(p, L.r, n), lay.row(p, L.q, n), lay.blob(p, L.b), lay.blob(p, L.c))
            for i in range(3):
                out += flat(lay.part(lay.blob(p, L.c), i, 2))
    return out


@case("fitsmc.switch_fn")
def controller_switch_fn():
    out = []
    for kind in (0, 1, 2):
        for phi in (SUB, TINY, 1e-3, 1.0):
            for x in V_EDGE:
                out.append(fsm.switch_fn(x, phi, kind))
    return flat(out)


@case("fitsmc.fitsmc_step", "fitsmc.switch_fn")
def controller_fitsmc_edges():
    arm = arm4()
    out = []
    for switch in ("sat", "tanh", "sign"):
        for inside in (True, False):
            for feedback in ("minv_s", "s", "none"):
                ctl = unchecked_fitsmc(arm, switch=switch, boundary_layer=TINY, reaching_inside_mass=inside, feedback=feedback,
                                 exponent=[0.5, 0.25, 0.75, 0.5])
                out += _controller_sequence(ctl, CTL_Q, CTL_QD, CTL_T)
    return out


@case("fitsmc.fitsmc_step")
def controller_fitsmc_zero_masses():
    # a massless nominal model: M^-1 s fails with status 2 (not positive definite), no division
    ctl = fsm.FITSMC(massless(arm4()), feedback="minv_s")
    return _controller_sequence(ctl, CTL_Q, CTL_QD, CTL_T)


@case("fitsmc.fitsmc_step", "ctc.ctc_step")
def controller_huge_velocity_estimate():
    # |qd_hat| = 1e10: C qd_hat qd_hat ~ 1e20 N m exceeds the 1e15 guard: code 1, no exception
    arm = arm4()
    big = [np.zeros(4)] * 3
    qd = [np.full(4, HUGE), np.full(4, -HUGE), np.zeros(4)]
    return (_controller_sequence(fsm.FITSMC(arm), big, qd, [0.0, 1e-4, 2e-4])
            + _controller_sequence(ctcm.ComputedTorque(arm), big, qd, [0.0, 1e-4, 2e-4]))


@case("ctc.ctc_step")
def controller_ctc_edges():
    out = []
    for arm in (arm4(), massless(arm4())):
        out += _controller_sequence(ctcm.ComputedTorque(arm, omega=[TINY, 1.0, 20.0, 1e3]), CTL_Q, CTL_QD, CTL_T)
    return out


@case("pid.pid_step", "smc.smc_step")
def controller_pid_smc_edges():
    from fitsmc.controller import PID, SMC

    arm = arm4()
    out = []
    for ctl in (PID(arm, kp=1.0, ki=0.0, kd=0.0), PID(arm, kp=TINY, ki=TINY, kd=TINY, integral_limit=TINY),
                SMC(arm, boundary_layer=TINY), SMC(arm, switch="sign"), SMC(arm, switch="tanh")):
        out += _controller_sequence(ctl, CTL_Q, CTL_QD, CTL_T)
    return out


@case("pd.pd_step", "pd._pd_c", "loop.run_loop")
def controller_pd_edges():
    from fitsmc.controller.pd import PD
    from fitsmc.reference import Step

    out = []
    for arm in (arm4(), massless(arm4())):
        for ctl in (PD(arm), PD(arm, kp=TINY, kd=0.0), PD(arm, kp=[TINY, 1.0, 100.0, 1e12], kd=[0.0, TINY, 10.0, 1e7])):
            out += _controller_sequence(ctl, CTL_Q, CTL_QD, CTL_T)
    out += _loop(dict(reference=Step(4, 0.0, [TINY, -1.0, 1.0, 0.0]), controller=PD(arm4(), kp=TINY, kd=TINY)),
                 np.array([0.0, TINY, -SUB, 0.0]), LuGre(4).z_bound())
    return out


# ============================================================================ estimators
def _nets(n):
    rng = np.random.default_rng(0)
    p = rng.uniform(-1.0, 1.0, nnm.packed_size(10))
    p[:2] = [10, 3]
    lay = nnm.packed_layout(10)
    p[lay["x_min"]] = [-3e-3, -10.0, -10.0]
    p[lay["x_max"]] = [3e-3, 10.0, 10.0]
    return [nnm.FrictionNN.from_packed(p)] * n


def _estimator_sequence(blk, vs, times, fbs):
    n = blk.n
    p = np.ascontiguousarray(blk.params(), dtype=np.float64)
    s = np.ascontiguousarray(blk.initial_state(np.zeros(n)), dtype=np.float64)
    f = LuGre(n)
    truth = np.zeros((5, n))
    truth[2] = f.z_bound()
    truth[3] = -HUGE
    tfh = np.zeros(n)
    out = []
    for t, v, fb in zip(times, vs, fbs):
        est = np.zeros((2, n))
        est[1] = v
        code = blk.kernel(p, s, t, np.zeros(n), est, np.asarray(fb, dtype=np.float64), truth, tfh)
        out += flat(code, tfh)
    return out


EST_T = [0.0, 0.0, SUB, 1e-4, 2e-4, 3e-4, 3e-4]
EST_V = [np.zeros(2), np.array([TINY, -TINY]), np.array([SUB, -SUB]), np.array([HUGE, -HUGE]), np.array([-HUGE, 0.0]),
         np.array([1.0, -0.0]), np.zeros(2)]
EST_FB = [np.zeros(2), np.array([HUGE, -HUGE]), np.zeros(2), np.array([TINY, 1.0]), np.zeros(2), np.ones(2), np.zeros(2)]


@case("compensation.none_step", "compensation.ideal_step")
def estimator_none_ideal():
    out = []
    for blk in (comp.NoCompensation(2), comp.IdealCompensation(2)):
        out += _estimator_sequence(blk, EST_V, EST_T, EST_FB)
    return out


@case("compensation.lugre_observer_step", "compensation.lugre_observer_block_step", "compensation._lugre_copy",
      "compensation._lugre_rows")
def estimator_lugre_observer_edges():
    out = []
    for f in (LuGre(2, exponent=[1.0, 1.5]), LuGre(2, enabled=[True, False])):
        out += _estimator_sequence(comp.LuGreObserver(f), EST_V, EST_T, EST_FB)
    return out


@case("compensation.nn_step", "compensation.nn_block_step", "compensation._lugre_copy", "forward.nn_forward_with_weights",
      "forward.nn_hidden_packed")
def estimator_nn_edges():
    # feedback w = 1e10 drives |Q| to ~1e10 per step: finite, or the 1e12 guard returns code 1
    f = LuGre(2)
    out = []
    for inputs in ("observer", "paper"):
        for rate, leak in ((0.0, 0.0), (1e-3, 0.0), (1.0, 1.0)):
            blk = comp.NNCompensation(_nets(2), f, inputs=inputs, adapt_rate=rate, leakage=leak)
            out += _estimator_sequence(blk, EST_V, EST_T, EST_FB)
    return out


@case("forward.nn_hidden_packed", "forward.nn_preactivation_packed", "forward._scaled_input", "forward.nn_output",
      "forward.nn_forward_packed",
      "forward.nn_forward_with_weights")
def nn_forward_edges():
    p = _nets(1)[0].pack()
    Q, c = nnm.packed_output_layer(p)
    P = np.zeros(10)
    out = []
    for x0 in (0.0, TINY, -HUGE, 1e300, -np.finfo(float).max):
        for x2 in (0.0, SUB, HUGE):
            x = np.array([x0, -x0, x2])
            out += flat(nnm.nn_forward_packed(p, x, P), P, nnm.nn_forward_with_weights(p, x, Q, c, P))
    # a constant input column stored with unit gain (x_max = x_min + 2)
    lay = nnm.packed_layout(10)
    p2 = p.copy()
    p2[lay["x_min"]] = 0.0
    p2[lay["x_max"]] = 2.0
    out += flat(nnm.nn_forward_packed(p2, np.zeros(3), P))
    return out


@case("forward.tansig")
def tansig_edges():
    # around the floor where exp is skipped, the overflow point of exp(-2n), 0, subnormals, huge
    fl = nnm.packed.TANSIG_FLOOR
    xs = [0.0, -0.0, SUB, -SUB, TINY, -TINY, 1e-8, -1e-8, 1.0, -1.0, fl, -fl, np.nextafter(-fl, 0.0),
          np.nextafter(-fl, -np.inf), -354.0, -355.0, 355.0, HUGE, -HUGE, np.finfo(float).max, -np.finfo(float).max]
    return [nnm.forward.tansig(x) for x in xs]


@case("forward.exp_poly", "forward.tansig_layer")
def exp_poly_edges():
    # exp_poly's range ends, 0, subnormals, the reduction's rounding ties (+-ln2/2), the values
    # tansig's clamp passes; then one layer over the tansig edge inputs (in place)
    ln2 = math.log(2.0)
    xs = [0.0, -0.0, SUB, -SUB, TINY, -TINY, 0.5 * ln2, -0.5 * ln2, 1.5 * ln2, 40.0, -40.0, 700.0, -700.0]
    out = [nnm.forward.exp_poly(x) for x in xs]
    fl = nnm.packed.TANSIG_FLOOR
    a = np.array([0.0, -0.0, SUB, -SUB, TINY, 1e-8, -1.0, fl, -fl, np.nextafter(-fl, -np.inf), -355.0, 355.0,
                  HUGE, -HUGE])
    nnm.forward.tansig_layer(a)
    return out + flat(a)


@case("forward.nn_forward_packed", nonfinite="NaN inputs propagate (the clamp keeps +-inf finite)")
def nn_forward_nonfinite():
    p = _nets(1)[0].pack()
    P = np.zeros(10)
    return flat([nnm.nn_forward_packed(p, np.array([v, 0.0, v]), P) for v in V_NONFINITE])


@case("training_data._integrate_bristle")
def nn_integrate_bristle_edges():
    f = LuGre(2, exponent=[1.0, 2.0])
    v = np.array(V_EDGE)
    zm = np.zeros(v.size)
    zd = np.zeros(v.size)
    out = []
    for joint in (0, 1):
        for dt in (TINY, 1e-4, 1.0):
            nnm._integrate_bristle(f.model, joint, v, dt, zm, zd)
            out += flat(zm, zd)
    return out


# ============================================================================ references, sensors, actuators
@case("reference.step_reference", "reference.quintic_reference", "reference.sine_reference")
def reference_edges():
    out = []
    blocks = [refm.Step(2, [0.0, -HUGE], [HUGE, TINY], t_step=TINY),
              refm.Quintic(2, [0.0, -1.0], [1.0, HUGE], t_start=TINY, duration=1e-150),
              refm.Quintic(2, 0.0, 1.0, t_start=0.0, duration=3600.0),
              refm.Sine(2, offset=[0.0, TINY], amplitude=[1.0, HUGE], frequency=[0.0, 1e3], phase=[TINY, -1.0])]
    for blk in blocks:
        p = np.ascontiguousarray(blk.params(), dtype=np.float64)
        for t in (0.0, SUB, TINY, 2 * TINY, 1.0, HUGE):
            r = np.zeros((3, 2))
            out += flat(blk.kernel(p, t, r), r)
    return out


@case("reference.quintic_reference", nonfinite="duration = 1e-300 s is valid (> 0): qdd_d = D (...) / T / T "
      "overflows to inf (it used to divide by T * T = 0: ZeroDivisionError); the controller then reports code 1")
def reference_quintic_tiny_duration():
    blk = refm.Quintic(2, 0.0, 1.0, duration=TINY)
    r = np.zeros((3, 2))
    return flat(blk.kernel(blk.params(), 0.5 * TINY, r), r)


@case("sensors.ideal_encoder", "sensors.ideal_actuator", "sensors.quantise", "sensors.encoder_step")
def sensor_edges():
    out = []
    for x in V_EDGE:
        for cpr in (0.0, 1.0, 4096.0, 1e9):
            out.append(sen.quantise(x, cpr))
    truth = np.zeros((5, 2))
    truth[0] = [HUGE, -TINY]
    for blk in (sen.IdealEncoder(2), sen.Encoder(2, counts_per_rev=[0.0, 1e9], noise_std=[0.0, TINY], delay=2, seed=1)):
        blk.prepare(4, 1e-4)
        p = np.ascontiguousarray(blk.params(), dtype=np.float64)
        s = np.ascontiguousarray(blk.initial_state(np.zeros(2)), dtype=np.float64)
        qm = np.zeros(2)
        for k in range(4):
            step = getattr(blk, "kernel", None) or sen.ideal_encoder
            out += flat(step(p, s, k * 1e-4, truth, qm), qm)
    tau = np.zeros(2)
    out += flat(sen.ideal_actuator(np.zeros(1), np.zeros(1), 0.0, np.array([HUGE, -TINY]), tau), tau)
    return flat(out)


@case("sensors.limited_actuator_step", "sensors.disturbance_torque", "sensors._disturbance_series")
def actuator_edges():
    out = []
    for dist in ("none", "constant", "step", "sine"):
        blk = sen.LimitedActuator(2, torque_limit=[TINY, math.inf], rate_limit=[TINY, 1e10], disturbance=dist,
                                  amplitude=[1.0, TINY], t_start=TINY, frequency=[0.0, 1e3], phase=[0.0, 1.0])
        p = np.ascontiguousarray(blk.params(), dtype=np.float64)
        s = np.ascontiguousarray(blk.initial_state(np.zeros(2)), dtype=np.float64)
        tau = np.zeros(2)
        for t, cmd in ((0.0, [HUGE, -HUGE]), (0.0, [1.0, -1.0]), (SUB, [0.0, 0.0]), (1e-4, [-1.0, 1e14])):
            out += flat(blk.kernel(p, s, t, np.array(cmd), tau), tau)
        out += flat(blk.disturbance_at([0.0, TINY, 1.0, HUGE]))
    return out


# ============================================================================ the loop itself
@case("loop._check_state")
def simulation_check_state():
    out = []
    for bad in (0.0, HUGE, np.nextafter(HUGE, math.inf), math.inf, -math.inf, math.nan):
        q = np.zeros(3)
        q[1] = bad
        out.append(loopm._check_state(q, np.zeros(3), np.zeros(3), HUGE))
        out.append(loopm._check_state(np.zeros(3), np.zeros(3), q, HUGE))
    return flat(out)


def _loop(blocks, qd0, z0, t_final=0.0006, dt=1e-4, control_period=2e-4, friction=None):
    arm = arm4()
    friction = LuGre(4) if friction is None else friction
    res = simm.simulate(arm, friction, t_final=t_final, dt_plant=dt, control_period=control_period, log_period=dt,
                        qd0=qd0, z0=z0, throw=False, **blocks)
    code = {name: k for k, name in simm.STATUS_NAMES.items()}[res.status]
    return flat(code, len(res.time), res.q, res.qd,
                res.z, res.tau, res.friction, res.q_hat, res.qd_hat, res.friction_hat)


@case("loop.run_loop", "loop._log_sample", "loop._check_state", "control.control_update", "observer._red_c",
      "fitsmc._fitsmc_c", "compensation._lugre_obs_c", "reference._step_c",
      "sensors._ideal_encoder_c", "sensors._ideal_actuator_c")
def loop_paper_blocks_at_edges():
    from fitsmc.controller import FITSMC
    from fitsmc.estimator import LuGreObserver
    from fitsmc.reference import Step

    arm = arm4()
    f = LuGre(4)
    out = []
    for qd0, z0 in ((np.zeros(4), f.z_bound()), (np.array([TINY, -TINY, SUB, 0.0]), -f.z_bound())):
        out += _loop(dict(reference=Step(4, 0.0, [TINY, -1.0, 1.0, 0.0]), controller=unchecked_fitsmc(arm, boundary_layer=TINY),
                          observer=obs.RED(4), estimator=LuGreObserver(f)), qd0, z0)
    return out


@case("loop.run_loop", "observer._levant_c", "observer._bd_c", "observer._true_c", "ctc._ctc_c",
      "compensation._none_c", "compensation._ideal_c", "compensation._nn_c",
      "pid._pid_c", "smc._smc_c", "reference._quintic_c", "reference._sine_c",
      "sensors._encoder_c", "sensors._limited_actuator_c")
def loop_other_blocks_at_edges():
    from fitsmc.controller import PID, SMC, ComputedTorque
    from fitsmc.estimator import IdealCompensation, NNCompensation, NoCompensation
    from fitsmc.reference import Quintic, Sine

    arm = arm4()
    f = LuGre(4)
    combos = [
        dict(reference=Quintic(4, 0.0, 1.0, duration=1e-3), controller=ComputedTorque(arm), observer=obs.Levant(4),
             estimator=NoCompensation(4), sensor=sen.Encoder(4, counts_per_rev=1e9, noise_std=TINY, delay=1),
             actuator=sen.LimitedActuator(4, torque_limit=TINY, rate_limit=TINY, disturbance="sine", amplitude=TINY)),
        dict(reference=Sine(4, amplitude=TINY, frequency=1e3), controller=PID(arm, kp=1.0, ki=TINY, kd=TINY),
             observer=obs.BackwardDifference(4), estimator=IdealCompensation(4)),
        dict(reference=Quintic(4, 0.0, -1.0), controller=SMC(arm, boundary_layer=TINY), observer=obs.TrueState(4),
             estimator=NNCompensation(_nets(4), f, adapt_rate=1e-3)),
    ]
    out = []
    for blocks in combos:
        out += _loop(blocks, np.array([0.0, TINY, -SUB, 0.0]), f.z_bound())
    return out


@case("loop.run_loop", "loop._check_state")
def loop_diverging_start():
    # qd0 = 1e10 with dt = 1 ms: the plant state overflows in the first step and the loop stops
    # with status diverged; the logged prefix (one sample) is finite
    from fitsmc.controller import PID
    from fitsmc.reference import Step

    arm = arm4()
    return _loop(dict(reference=Step(4, 0.0, 0.0), controller=PID(arm, kp=1.0, ki=0.0, kd=0.0)), np.array([0.0, 0.0, HUGE, 0.0]),
                 np.zeros(4), t_final=0.01, dt=1e-3, control_period=1e-3, friction=LuGre(4, enabled=False))


@case("plant_mujoco.run_loop_mujoco", "plant_mujoco.mj_begin", "plant_mujoco.mj_end", "plant_mujoco.mj_final",
      "plant_mujoco._friction_linear")
def mujoco_loop_at_edges():
    # the MuJoCo plant (issue 11) with the paper's blocks at edge velocities and the bristle state
    # at its bounds, then a start that overflows in the first step (status diverged, finite prefix)
    from fitsmc.controller import PID
    from fitsmc.estimator import LuGreObserver
    from fitsmc.reference import Step

    arm = arm4()
    f = LuGre(4)
    out = []
    for qd0, z0 in ((np.zeros(4), f.z_bound()), (np.array([TINY, -TINY, SUB, 0.0]), -f.z_bound())):
        res = simm.simulate(arm, f, t_final=0.0006, dt_plant=1e-4, control_period=2e-4, log_period=1e-4,
                            qd0=qd0, z0=z0, throw=False, engine="mujoco",
                            reference=Step(4, 0.0, [TINY, -1.0, 1.0, 0.0]),
                            controller=unchecked_fitsmc(arm, boundary_layer=TINY), observer=obs.RED(4),
                            estimator=LuGreObserver(f))
        out += flat(len(res.time), res.q, res.qd, res.z, res.tau, res.friction)
    res = simm.simulate(arm, LuGre(4, enabled=False), t_final=0.01, dt_plant=1e-3, control_period=1e-3,
                        qd0=np.array([0.0, 0.0, HUGE, 0.0]), throw=False, engine="mujoco",
                        reference=Step(4, 0.0, 0.0), controller=PID(arm, kp=1.0, ki=0.0, kd=0.0))
    code = {name: k for k, name in simm.STATUS_NAMES.items()}[res.status]
    return out + flat(code, len(res.time), res.q[:1], res.qd[:1])


@case()   # the fused step of fitsmc.deploy is built per block combination, not a module kernel
def deployed_step_edges():
    from fitsmc.controller import FITSMC
    from fitsmc.deploy import DeployedController
    from fitsmc.estimator import LuGreObserver
    from fitsmc.reference import Step

    arm = arm4()
    dc = DeployedController(unchecked_fitsmc(arm, boundary_layer=TINY), obs.RED(4), LuGreObserver(LuGre(4)), Step(4, 0.0, TINY))
    out = []
    for t, q in ((0.0, np.zeros(4)), (0.0, np.full(4, TINY)), (SUB, np.full(4, -TINY)), (1e-4, np.full(4, SUB)),
                 (2e-4, np.zeros(4))):
        out += flat(dc.step(t, q), dc.velocity_estimate, dc.friction_estimate)
    return out


# ============================================================================ harness
def run_all(names=None) -> dict:
    """Run every case (or ``names``); never raises, records the exception of a failing case."""
    import warnings

    results = {}
    unraisable = []
    hook = sys.unraisablehook
    # an exception inside a cfunc block cannot propagate: numba reports it through
    # sys.unraisablehook ("Exception ignored in ...") and the loop goes on; count it as a failure
    sys.unraisablehook = lambda u: unraisable.append(f"{type(u.exc_value).__name__}: {u.exc_value} (inside a cfunc)")
    try:
        for name, c in CASES.items():
            if names is not None and name not in names:
                continue
            unraisable.clear()
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                try:
                    out = c["fn"]()
                    err = unraisable[0] if unraisable else None
                    results[name] = {"error": err, "out": out}
                except BaseException as exc:   # noqa: BLE001 - the harness reports every failure
                    frame = traceback.extract_tb(exc.__traceback__)[-1]
                    where = f"{frame.filename.rsplit('/', 1)[-1]}:{frame.lineno}"
                    results[name] = {"error": f"{type(exc).__name__}: {exc} ({where})", "out": []}
    finally:
        sys.unraisablehook = hook
    return results


if __name__ == "__main__":
    json.dump(run_all(), sys.stdout)


@case("_view.view2", "_view.view3")
def view_edges():
    # empty views (a zero dimension, offset at the very end), the whole buffer, and offsets or
    # sizes past the end (ValueError under the JIT as in Python)
    from fitsmc._view import view2, view3

    a = np.arange(12.0)
    out = []
    for off, d0, d1 in ((0, 0, 5), (12, 0, 0), (0, 3, 4), (6, 2, 3), (11, 1, 1)):
        out += flat(view2(a, off, d0, d1))
    for off, d0, d1, d2 in ((0, 0, 2, 2), (0, 2, 2, 3), (4, 2, 2, 2)):
        out += flat(view3(a, off, d0, d1, d2))
    for bad in ((-1, 1, 1), (11, 1, 2), (0, 13, 1)):
        try:
            view2(a, *bad)
            out.append(0.0)
        except ValueError:
            out.append(1.0)
    try:
        view3(a, 10, 1, 1, 3)
        out.append(0.0)
    except ValueError:
        out.append(1.0)
    return out


@case("loop.pin_arguments")
def pin_edges():
    # the loop's arguments with their shapes pinned (fitsmc._view.pin_shapes, an intrinsic): those
    # of a 1-joint and a 3-joint arm (one signal row and no log samples, four rows and two), then
    # the same arrays pinned to one joint more or fewer (ValueError under the JIT as in Python)
    from fitsmc.control import make_bus

    out = []
    for n, k, K in ((1, 1, 0), (3, 4, 2)):
        arm = fitsmc.ed7220c(joints=n)
        q = np.linspace(-0.5, 0.5, n)
        args = (pl.kernel_model(arm.model), pl.kernel_model(LuGre(n).model), np.zeros((4, n)),
                q, -q, 0.5 * q, make_bus(n, k), loopm.make_log(K, n, k, fill=0.25))
        out += flat(loopm.pin_arguments(n, *args))
        for m in (n + 1, n - 1):
            try:
                loopm.pin_arguments(m, *args)
                out.append(0.0)
            except ValueError:
                out.append(1.0)
    return out


def _scratch_probe():
    import numba

    from fitsmc import _scratch as S

    cache_row = pl.PLANT_CACHE

    @numba.njit
    def probe(n, pw):
        # every array zeroed at its shape, written and read back, freed; the plant's own
        # scratch with pw's end stops, one plant step on it
        out = np.zeros(12)
        a = S.zeros1(n)
        b = S.zeros2(n, 3)
        c = S.zeros3(2, n, 2)
        e = S.zeros2(0, 4)
        out[0] = a.shape[0] + b.shape[0] + b.shape[1] + c.shape[1] + e.shape[1] + e.size
        for i in range(n):
            out[1] += a[i] + b[i, 0] + b[i, 2] + c[1, i, 1]
            a[i] = 1.0 + i
            b[i, 2] = 2.0 * i
            c[1, i, 1] = -3.0
        for i in range(n):
            out[2] += a[i] + b[i, 2] + c[1, i, 1]
        out[3] = 1.0 if (S.is_null(a) or S.is_null(b) or S.is_null(c) or S.is_null(e)) else 0.0
        out[8] = 1.0 if S.any_null((a, b, c, e)) else 0.0
        S.free(a)
        S.free(b)
        S.free_all((c, e))
        lw, ok = loopm.local_plant_work(pw.stop, pw.buf.shape[1])
        out[4] = 1.0 if ok else 0.0
        out[5] = lw.buf.shape[0] * 100 + lw.buf.shape[1] + lw.mat.shape[0] * 10 + lw.arm.R.shape[0]
        s = 0.0
        for i in range(lw.buf.shape[0]):
            for j in range(lw.buf.shape[1]):
                x = lw.buf[i, j]
                # zeroed, but the friction cache's velocities: NaN (nothing cached)
                if i == cache_row:
                    out[9] += 1.0 if x != x else 0.0
                else:
                    s += x
        out[6] = s
        out[7] = lw.stop[2, 0]
        loopm.free_plant_work(lw)
        return out

    return probe


# (the _scratch allocators are numba intrinsics, not kernels: exercised here through the probe)
@case("loop.local_plant_work", "loop.free_plant_work")
def scratch_edges():
    # zero-length and ordinary arrays, the plant's scratch of a model with end stops
    stop = np.zeros((4, 3))
    stop[2] = [10.0, 0.0, 5.0]
    out = []
    probe = _scratch_probe()
    for n in (0, 1, 3):
        out += flat(probe(n, pl.make_plant_work(3, stop)))
    return out


@case("bench_fused_kernel.fused_run")
def fused_run_edges():
    # the hand-fused ceiling: no step at all (only the initial sample), a subnormal step, and a
    # huge start state (the divergence check stops it at once with its code)
    from fitsmc.bench_fused import pack_scenario
    from fitsmc.bench_fused_kernel import fused_run
    from fitsmc.bench_scenarios import Q_FINAL, kernel_scenario

    arm, fr, kw = kernel_scenario(0.001, 1e-4)
    packed = pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    out = []
    for dt, n_steps, x_fill in ((1e-4, 0, 0.0), (SUB, 3, 0.0), (1e-4, 3, HUGE * 10), (1e-4, 3, 0.0)):
        log_t = np.zeros(n_steps + 1)
        log_x = np.zeros((n_steps + 1, 4, arm.n))
        status = np.zeros(3, dtype=np.int64)
        x0 = np.full((3, arm.n), x_fill)
        fused_run(*packed, x0, float(dt), n_steps, 1, log_t, log_x, status)
        k = int(status[2])
        out += flat(status, log_t[:k], np.clip(log_x[:k], -1e300, 1e300))
    return out

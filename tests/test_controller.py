"""Tests of fitsmc.controller: FIT-SMC (Eqs. 27-38, corrected) and computed torque.

Closed-loop checks use the 4-joint ED-7220C with a frictionless plant, the true state and a
nominal model equal to the plant, so the corrected law makes the sliding variable obey
``ds/dt = -U1 s - U2 sw(s)`` exactly in continuous time; the sampled loop adds O(Ts).

Observed when written (the assertions are looser):

* ds/dt (finite difference of the logged s, Ts = 1e-5) vs -U1 s - U2 sw(s): relative RMS
  6.5e-5 (sign, reaching phase only: 24 % of the samples) and 8.2e-5 (sat, 99.99 %); with s
  recomputed from the printed Eq. 29 integrand |e_dot|^gamma sign(e) the mismatch is 0.84
  (sat, beta = 2) - the printed derivative does not describe the law's sliding variable.
* reaching time with sign, U1 = 5, U2 = 50, Ts = 1e-4, s0 = alpha e0 = -10, 7.5, -12.5, -5:
  bound 0.13863, 0.11192, 0.16219, 0.08109 s; first sample with s past zero 0.1386, 0.1119,
  0.1622, 0.0811 s (within 0.3 Ts); afterwards |s| <= 1.0 U2 Ts (discrete sliding band).
* computed torque vs e0 (1 + w t) exp(-w t): max error 1.8e-5 rad at Ts = 1e-5 and 1.8e-4 rad
  at Ts = 1e-4 (first order: zero-order hold).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import fitsmc
from fitsmc import blocks
from fitsmc.controller import FITSMC, ComputedTorque, reaching_time_bound
from fitsmc.controller.ctc import ctc_step
from fitsmc.controller.fitsmc import fitsmc_step
from fitsmc.friction import LuGre
from fitsmc.observer import TrueState
from fitsmc.reference import Step
from fitsmc.simulation import simulate

try:
    from reference import controller_ref as ref
except ImportError:  # pragma: no cover - tests/ importable as a package
    from tests.reference import controller_ref as ref

N = 4
ALPHA, BETA, GAMMA = 25.0, 2.0, 0.5
U1, U2, PHI = 5.0, 50.0, 0.05


@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=N, payload=1.0)


def frictionless():
    return LuGre(N, enabled=False)


def run_fitsmc(arm, ctl, q_final, t_final, dt_plant, control_period=None, q0=None):
    return simulate(arm, frictionless(), reference=Step(N, 0.0, q_final), controller=ctl,
                    observer=TrueState(N), t_final=t_final, dt_plant=dt_plant,
                    control_period=control_period, q0=q0)


# ============================================================================ ds/dt
Q_FINAL = np.array([0.2, -0.15, 0.25, 0.1])


@pytest.fixture(scope="module")
def sdot_runs(arm):
    out = {}
    for sw in ("sign", "sat"):
        ctl = FITSMC(arm, alpha=ALPHA, beta=BETA, exponent=GAMMA, reaching_linear=U1,
                     reaching_switch=U2, switch=sw, boundary_layer=PHI)
        out[sw] = run_fitsmc(arm, ctl, Q_FINAL, 0.3, 1e-5)
    return out


def _sw(s, kind):
    return np.sign(s) if kind == "sign" else np.clip(s / PHI, -1.0, 1.0)


def _smooth_mask(s, kind):
    """Sample pairs (k, k+1) away from kinks of sw: no sign change (sign) / no boundary
    crossing (sat) at k-1..k+1."""
    if kind == "sign":
        same = np.sign(s[:-1]) == np.sign(s[1:])
    else:
        same = (np.abs(s[:-1]) > PHI) == (np.abs(s[1:]) > PHI)
    ok = same.copy()
    ok[1:] &= same[:-1]
    ok[-1] = False
    return ok


def _rel_rms(a, b, mask):
    return float(np.sqrt(np.mean((a - b)[mask] ** 2)) / np.sqrt(np.mean(b[mask] ** 2)))


@pytest.mark.parametrize("kind", ["sign", "sat"])
def test_sdot_matches_reaching_law(sdot_runs, kind):
    r = sdot_runs[kind]
    assert r.success
    h = 1e-5
    s = r.signals["s"]
    assert np.allclose(r.time[1] - r.time[0], h)
    # s(0) = e_dot(0) + alpha e(0) with the plant at rest and I(0) = 0
    np.testing.assert_allclose(s[0], -ALPHA * Q_FINAL, rtol=1e-14)
    ds = np.diff(s, axis=0) / h
    model = -U1 * s[:-1] - U2 * _sw(s[:-1], kind)
    mask = _smooth_mask(s, kind)
    assert mask.mean() > (0.2 if kind == "sign" else 0.99)
    rel = _rel_rms(ds, model, mask)
    assert rel < 0.02, rel                       # observed 6.5e-5 (sign), 8.2e-5 (sat)
    # and the signals are consistent with Eq. 28: s = e_dot + alpha e + beta I
    sig = r.signals
    np.testing.assert_allclose(sig["s"], sig["e_dot"] + ALPHA * sig["e"] + BETA * sig["integral"],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sig["e"], r.q_meas - r.q_ref, rtol=0, atol=1e-15)


def test_printed_eq29_integrand_breaks_sdot(sdot_runs):
    """Recompute s with the printed Eq. 29 integrand |e_dot|^gamma sign(e): the closed-form
    reaching law no longer describes it (the correction |e|^gamma matters)."""
    r = sdot_runs["sat"]
    h = 1e-5
    e, ed = r.signals["e"], r.signals["e_dot"]
    g_printed = np.abs(ed) ** GAMMA * np.sign(e)
    I_printed = np.vstack([np.zeros((1, N)), np.cumsum(g_printed[:-1], axis=0) * h])
    s_printed = ed + ALPHA * e + BETA * I_printed
    ds = np.diff(s_printed, axis=0) / h
    model = -U1 * s_printed[:-1] - U2 * _sw(s_printed[:-1], "sat")
    rel_printed = _rel_rms(ds, model, _smooth_mask(s_printed, "sat"))
    # the same recomputation with the corrected integrand reproduces the law
    g = np.abs(e) ** GAMMA * np.sign(e)
    I = np.vstack([np.zeros((1, N)), np.cumsum(g[:-1], axis=0) * h])
    s_ok = ed + ALPHA * e + BETA * I
    # (the last sample is the final state with the last update's signals: skip it)
    np.testing.assert_allclose(s_ok[:-1], r.signals["s"][:-1], rtol=1e-9, atol=1e-12)
    rel_ok = _rel_rms(np.diff(s_ok, axis=0) / h, -U1 * s_ok[:-1] - U2 * _sw(s_ok[:-1], "sat"),
                      _smooth_mask(s_ok, "sat"))
    assert rel_ok < 0.02
    assert rel_printed > 0.3, rel_printed        # observed 0.84
    assert rel_printed > 100 * rel_ok


# ============================================================================ reaching time
def test_reaching_time_matches_bound(arm):
    """sign switch, U1 = 5, U2 = 50: with the exact model s obeys ds/dt = -U1 s - U2 sign s
    from s(0) = alpha e(0), reaching s = 0 at T = ln(1 + U1 |s0| / U2) / U1.  The discrete
    law cannot hold s = 0; the measured time is the first controller sample at which s has
    changed sign, which must lie within 2 Ts of T; afterwards s stays in the discrete
    sliding band |s| <= U2 Ts (+ margin)."""
    Ts = 1e-4
    q_final = np.array([0.4, -0.3, 0.5, 0.2])
    ctl = FITSMC(arm, alpha=ALPHA, beta=BETA, exponent=GAMMA, reaching_linear=U1,
                 reaching_switch=U2, switch="sign")
    r = run_fitsmc(arm, ctl, q_final, 0.25, 1e-5, control_period=Ts)
    s, t = r.signals["s"], r.time
    s0 = s[0]
    np.testing.assert_allclose(s0, -ALPHA * q_final, rtol=1e-14)
    T = reaching_time_bound(s0, U1, U2)
    for j in range(N):
        k = int(np.nonzero(np.sign(s[:, j]) != np.sign(s0[j]))[0][0])
        assert abs(t[k] - T[j]) <= 2 * Ts, (j, t[k], T[j])
        # reaching phase: |s| strictly decreasing
        assert np.all(np.diff(np.abs(s[:k, j])) < 0)
        assert np.max(np.abs(s[k:, j])) <= 1.5 * U2 * Ts


def printed_eq45(s0, u1, u2):
    """Eq. 45 as printed, with U1~ = 2 U1, U2~ = sqrt(2) U2, L(0) = s0^2 / 2."""
    a, b = 2 * u1, math.sqrt(2) * u2
    return 1.0 / (2 * a) * math.log((a * math.sqrt(s0 * s0 / 2) + b) / b)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(st.floats(1e-3, 50.0), st.sampled_from([-1.0, 1.0]), st.floats(0.1, 100.0),
       st.floats(0.1, 100.0))
def test_reaching_time_bound_vs_ode(mag, sgn, u1, u2):
    s0 = sgn * mag

    def rhs(t, y):
        return [-u1 * y[0] - u2 * np.sign(s0)]     # sign(s) = sign(s0) until s = 0

    def hit(t, y):
        return y[0]

    hit.terminal = True
    sol = solve_ivp(rhs, (0.0, 100.0), [s0], events=hit, rtol=1e-11, atol=1e-13, method="DOP853")
    T_ode = sol.t_events[0][0]
    T = float(reaching_time_bound(s0, u1, u2))
    assert T == pytest.approx(T_ode, rel=1e-7)
    # Eq. 45 as printed is a quarter of the true time (a misplaced factor)
    assert printed_eq45(s0, u1, u2) == pytest.approx(T / 4, rel=1e-12)


def test_reaching_time_bound_edges():
    assert float(reaching_time_bound(0.0, 5.0, 50.0)) == 0.0
    assert reaching_time_bound(-3.0, 5.0, 50.0) == reaching_time_bound(3.0, 5.0, 50.0)
    # U1 -> 0: pure sign law, T = |s0| / U2
    assert float(reaching_time_bound(2.0, 1e-9, 4.0)) == pytest.approx(0.5, rel=1e-8)
    # U2 -> 0 with U1 > 0: T -> infinity (exponential decay never reaches 0)
    assert float(reaching_time_bound(1.0, 1.0, 1e-300)) > 600
    got = reaching_time_bound(np.array([1.0, -2.0]), np.array([1.0, 2.0]), 3.0)
    np.testing.assert_allclose(got, [math.log1p(1 / 3), math.log1p(4 / 3) / 2], rtol=1e-15)
    for u1, u2 in ((0.0, 1.0), (-1.0, 1.0), (1.0, 0.0), (1.0, -2.0)):
        with pytest.raises(ValueError, match="reaching_linear and reaching_switch"):
            reaching_time_bound(1.0, u1, u2)


# ============================================================================ outside M
def test_outside_mass_variant_tracks_and_differs(arm):
    q_final = np.array([0.05, -0.05, 0.05, 0.05])
    res = {}
    for inside in (True, False):
        ctl = FITSMC(arm, reaching_inside_mass=inside, switch="sat")
        res[inside] = run_fitsmc(arm, ctl, q_final, 1.0, 1e-4)
        r = res[inside]
        assert r.success
        e = r.q - q_final
        assert np.max(np.abs(e[r.time > 0.5])) < 2e-3     # observed 1.1e-3
        assert np.max(np.abs(e[-1])) < 5e-4               # observed 1.4e-4
    tin, tout = res[True].tau, res[False].tau
    assert np.max(np.abs(tin - tout)) > 1.0
    # first update: same s, the reaching term enters as M(q0) r (inside) or r (outside)
    ctl = FITSMC(arm, switch="sat")
    s0 = res[True].signals["s"][0]
    reach = -ctl.reaching_linear * s0 - ctl.reaching_switch * np.clip(s0 / ctl.boundary_layer, -1, 1)
    M0 = arm.mass_matrix(np.zeros(N))
    np.testing.assert_allclose(tin[0] - tout[0], M0 @ reach - reach, rtol=1e-10, atol=1e-10)


# ============================================================================ computed torque
@pytest.mark.parametrize("Ts, tol", [(1e-5, 1e-4), (1e-4, 1e-3)])
def test_ctc_critically_damped_response(arm, Ts, tol):
    """Exact model + true state: e'' + 2 w e' + w^2 e = 0, e(0) = e0, e'(0) = 0, so
    e(t) = e0 (1 + w t) exp(-w t) per joint (zeta = 1).  The zero-order hold adds O(Ts)."""
    w = 20.0
    q_final = np.array([0.4, -0.3, 0.5, 0.2])
    r = simulate(arm, frictionless(), reference=Step(N, 0.0, q_final),
                 controller=ComputedTorque(arm, omega=w, zeta=1.0), observer=TrueState(N),
                 t_final=0.5, dt_plant=Ts, control_period=Ts, log_period=1e-3)
    t = r.time[:, None]
    e_exact = -q_final * (1.0 + w * t) * np.exp(-w * t)
    err = np.max(np.abs(r.q - q_final - e_exact))
    assert err < tol, err                        # observed 1.8e-5 / 1.8e-4
    assert err > 0.01 * tol                      # the O(Ts) hold error is really there
    np.testing.assert_allclose(r.signals["e"], r.q_meas - r.q_ref, atol=1e-15)


@settings(derandomize=True, deadline=None, max_examples=40)
@given(st.integers(0, 2 ** 31))
def test_ctc_step_matches_reference(seed):
    arm = fitsmc.ed7220c(joints=N, payload=1.0)
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.limits[:, 0], arm.limits[:, 1])
    est = np.vstack([q + 0.01, rng.uniform(-3, 3, N)])
    refv = rng.uniform(-1, 1, (3, N))
    tf = rng.uniform(-5, 5, N)
    omega, zeta = rng.uniform(1, 50, N), rng.uniform(0.2, 2, N)
    ctl = ComputedTorque(arm, omega=omega, zeta=zeta)
    tau, fb, sig = np.zeros(N), np.ones(N), np.zeros((2, N))
    assert ctc_step(ctl.params(), ctl.initial_state(q), 0.0, q, est, refv, tf, tau, fb, sig) == 0
    want = ref.ctc_ref(arm, omega, zeta, q, est[1], refv, tf)
    np.testing.assert_allclose(tau, want, rtol=1e-10, atol=1e-10)
    assert np.all(fb == 0.0)


# ============================================================================ no truth
def test_controller_signature_has_no_truth():
    # controller(params, state, t, q_meas, est, ref, tf_hat, tau_out, fb_out, sig_out)
    assert len(blocks.CONTROLLER_SIG.args) == 10
    # the blocks that may read truth have it as an extra (5, n) argument
    assert len(blocks.OBSERVER_SIG.args) == 6 and len(blocks.ESTIMATOR_SIG.args) == 8
    for fn in (fitsmc_step, ctc_step):
        py = getattr(fn, "py_func", fn)           # NUMBA_DISABLE_JIT=1 gives the plain function
        names = list(inspect.signature(py).parameters)
        assert names == ["p", "st", "t", "q_meas", "est", "ref", "tf_hat", "tau", "fb", "sig"]
        assert "truth" not in inspect.getsource(py)


def _one_update(ctl, q, est, refv, tf):
    tau, fb, sig = np.zeros(N), np.zeros(N), np.zeros((4, N))
    st_ = ctl.initial_state(q)
    assert fitsmc_step(ctl.params(), st_, 0.0, q, est, refv, tf, tau, fb, sig) == 0
    return tau, fb


def test_controller_uses_nominal_model_not_plant(arm):
    heavy = arm.replace(mass=arm.mass * 1.2)
    q = np.array([0.3, -0.5, 0.4, 0.2])
    est = np.vstack([q, [0.5, -0.3, 0.2, 0.1]])
    refv = np.vstack([q + 0.1, np.zeros(N), np.zeros(N)])
    tf = np.zeros(N)
    exact, heavy_c = FITSMC(arm, switch="sat"), FITSMC(heavy, switch="sat")
    t1, _ = _one_update(exact, q, est, refv, tf)
    t2, _ = _one_update(heavy_c, q, est, refv, tf)
    assert np.max(np.abs(t1 - t2)) > 0.1
    g = dict(alpha=heavy_c.alpha, beta=heavy_c.beta, exponent=heavy_c.exponent, U1=heavy_c.reaching_linear,
             U2=heavy_c.reaching_switch, phi=heavy_c.boundary_layer, switch="sat", inside=True, feedback="minv_s")
    st0 = dict(started=False, t_prev=0.0, integral=np.zeros(N), g_prev=np.zeros(N))
    want, _, _, _ = ref.fitsmc_ref(heavy, g, st0, 0.0, q, est[1], refv, tf)
    np.testing.assert_allclose(t2, want, rtol=1e-10, atol=1e-10)
    # closed loop on the same plant: different torques
    q_final = np.array([0.2, -0.2, 0.2, 0.2])
    ra = run_fitsmc(arm, exact, q_final, 0.05, 1e-4)
    rb = run_fitsmc(arm, heavy_c, q_final, 0.05, 1e-4)
    assert np.max(np.abs(ra.tau - rb.tau)) > 0.1


# ============================================================================ reference law
@st.composite
def fitsmc_case(draw):
    seed = draw(st.integers(0, 2 ** 31))
    switch = draw(st.sampled_from(["sign", "sat", "tanh"]))
    inside = draw(st.booleans())
    feedback = draw(st.sampled_from(["minv_s", "s", "none"]))
    dt = draw(st.sampled_from([1e-5, 1e-4, 1e-3, 0.0137]))
    return seed, switch, inside, feedback, dt


@settings(derandomize=True, deadline=None, max_examples=80)
@given(fitsmc_case())
def test_fitsmc_step_matches_reference(case):
    """Kernel vs NumPy reference for a first call (I unchanged, g stored) and a second call
    dt later (I += dt g_prev), random states, gains and modes, to 1e-10."""
    seed, switch, inside, feedback, dt = case
    arm = fitsmc.ed7220c(joints=N, payload=1.0)
    rng = np.random.default_rng(seed)
    gains = dict(alpha=rng.uniform(1, 50, N), beta=rng.uniform(0.1, 20, N),
                 exponent=rng.uniform(0.05, 0.95, N), U1=rng.uniform(0.5, 50, N),
                 U2=rng.uniform(0.0, 20, N), phi=rng.uniform(0.01, 1, N),
                 switch=switch, inside=inside, feedback=feedback)
    ctl = FITSMC(arm, alpha=gains["alpha"], beta=gains["beta"], exponent=gains["exponent"],
                 reaching_linear=gains["U1"], reaching_switch=gains["U2"], boundary_layer=gains["phi"],
                 switch=switch, reaching_inside_mass=inside, feedback=feedback)
    p = ctl.params()
    kstate = ctl.initial_state(np.zeros(N))
    rstate = dict(started=False, t_prev=0.0, integral=np.zeros(N), g_prev=np.zeros(N))
    t = float(rng.uniform(0, 5))
    for call in range(2):
        q = rng.uniform(arm.limits[:, 0], arm.limits[:, 1])
        est = np.vstack([q + rng.uniform(-0.01, 0.01, N), rng.uniform(-3, 3, N)])
        refv = np.vstack([q + rng.uniform(-0.5, 0.5, N), rng.uniform(-2, 2, N), rng.uniform(-10, 10, N)])
        if call == 1:
            refv[0, 0] = q[0]                     # e = 0 exactly on one joint: sign(0) = 0
        tf = rng.uniform(-10, 10, N)
        tau, fb, sig = np.zeros(N), np.full(N, np.nan), np.zeros((4, N))
        assert fitsmc_step(p, kstate, t, q, est, refv, tf, tau, fb, sig) == 0
        want_tau, want_fb, want_sig, rstate = ref.fitsmc_ref(arm, gains, rstate, t, q, est[1], refv, tf)
        np.testing.assert_allclose(tau, want_tau, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(fb, want_fb, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(sig, want_sig, rtol=1e-10, atol=1e-12)
        S = FITSMC.STATE
        assert S.view(kstate, "t_prev", N) == t and S.view(kstate, "started", N) == 1.0
        np.testing.assert_allclose(S.view(kstate, "integral", N), rstate["integral"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(S.view(kstate, "integrand_prev", N), rstate["g_prev"], rtol=1e-12, atol=1e-15)
        if call == 0:
            assert np.all(S.view(kstate, "integral", N) == 0.0)
        t += dt


# ============================================================================ validation
@pytest.mark.parametrize("kw, field", [
    (dict(exponent=0.0), "controller.exponent"), (dict(exponent=1.0), "controller.exponent"),
    (dict(exponent=1.5), "controller.exponent"), (dict(exponent=-0.5), "controller.exponent"),
    (dict(alpha=-1.0), "controller.alpha"), (dict(alpha=0.0), "controller.alpha"),
    (dict(beta=-2.0), "controller.beta"), (dict(reaching_linear=-1.0), "controller.reaching_linear"),
    (dict(reaching_switch=-1.0), "controller.reaching_switch"),
    (dict(boundary_layer=0.0), "controller.boundary_layer"),
    (dict(alpha=[1.0, 2.0, np.nan, 3.0]), "controller.alpha"),
    (dict(switch="signum"), "controller.switch"), (dict(feedback="q"), "controller.feedback"),
])
def test_fitsmc_validation(arm, kw, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        FITSMC(arm, **kw)


def test_ctc_validation_and_nominal_type(arm):
    with pytest.raises(ValueError, match=r"controller\.omega"):
        ComputedTorque(arm, omega=-1.0)
    with pytest.raises(ValueError, match=r"controller\.zeta"):
        ComputedTorque(arm, zeta=0.0)
    with pytest.raises(TypeError, match="nominal model must be an Arm"):
        FITSMC("ed7220c")
    FITSMC(arm, reaching_switch=0.0)              # U2 = 0 is allowed (no switching term)

"""Tests of fitsmc.observer: the RED of Eqs. 15-18, Levant's differentiator, backward difference.

The step kernels are driven directly from Python (no closed loop) with a known signal
``q(t) = A sin(w t) + B t^2`` whose second derivative is bounded by ``L = A w^2 + 2 B``.
Independent references: the hand-computed gains of Eqs. 17-18, the pure-Python observers of
``tests/reference/observer_ref.py``, the implicit-Euler equations themselves, and Taylor's
bound ``|(q_k - q_{k-1})/Ts - qd(t_k)| <= Ts L / 2``.

Observed (recorded when these tests were written; the assertions are looser):

* noise-free max velocity error after 0.1 s, Ts = 1e-3, 1e-4, 1e-5: implicit RED = implicit
  Levant = backward difference = 5.25e-3, 5.25e-4, 5.25e-5 (order 1.00, exactly Ts L / 2
  with L = 10.5 at the worst instant); explicit-Euler RED 2.22, 0.222, 0.0223 (order 1.00,
  ~2.1 k2 Ts: chattering); explicit-Euler Levant (L = 50) 0.106, 0.0108, 0.00108 (order 1.00).
* measurement noise, Ts = 1e-5: with uniform noise held over 1 ms the max error scales as
  eps^0.53 (implicit) / eps^0.43 (Euler), ~1.1 sqrt(k2 eps): the sqrt(eps) law of the
  continuous differentiator.  With independent uniform noise at every sample the slope is
  only ~0.29 (0.24 at Ts = 2e-6, 0.36 at 3e-5): white noise is averaged over the
  differentiator's time scale sqrt(eps / k2), which spans several samples, so the worst-case
  sqrt law is not reached; backward difference gives slope 1.00 (2 eps / Ts).
* finite-time convergence from a 5 rad/s velocity error: 8.6-8.7 ms (RED defaults, k2 = 1035,
  Ts = 1e-5), twice that from 10 rad/s (homogeneity); bound used 3 |dx2| / (k2 - L) = 14.7 ms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fitsmc
from fitsmc.controller import FITSMC
from fitsmc.friction import LuGre
from fitsmc.observer import (
    RED, BackwardDifference, Levant, TrueState, _bd_c, _levant_c, _red_c, _sta_observer,
    backward_difference, red_gains, sta_update,
)
from fitsmc.reference import Step
from fitsmc.simulation import simulate

try:
    from reference import observer_ref as ref
except ImportError:  # pragma: no cover - tests/ importable as a package
    from tests.reference import observer_ref as ref

A, W, B = 0.5, 5.0, 1.0
L_SIG = A * W * W + 2.0 * B           # bound on |qdd| of the test signal [rad/s^2]


def sig(t):
    return A * np.sin(W * t) + B * t * t


def dsig(t):
    return A * W * np.cos(W * t) + 2.0 * B * t


def run_observer(block, times, q_samples, x2_after_first=None, truth=None):
    """Drive one joint of ``block`` over the samples; returns (x1, x2) arrays.

    RED/Levant through ``_sta_observer``, BD through ``backward_difference`` (the jitted
    kernels the cfuncs wrap).  ``x2_after_first`` overwrites the velocity estimate after the
    first sample (a wrong initial estimate).
    """
    p = block.params()
    s = block.initial_state(np.zeros(block.n))
    est = np.zeros((2, 1))
    q = np.zeros(1)
    x1 = np.empty(len(times))
    x2 = np.empty(len(times))
    bd = isinstance(block, BackwardDifference)
    lev = 1 if isinstance(block, Levant) else 0
    for k in range(len(times)):
        q[0] = q_samples[k]
        if bd:
            assert backward_difference(p, s, float(times[k]), q, est) == 0
        else:
            assert _sta_observer(p, s, float(times[k]), q, est, lev) == 0
            if k == 0 and x2_after_first is not None:
                s[2 + 2] = x2_after_first
                est[1, 0] = x2_after_first
        x1[k] = est[0, 0]
        x2[k] = est[1, 0]
    return x1, x2


def grid(Ts, T):
    return np.arange(int(round(T / Ts)) + 1) * Ts


OBSERVERS = {
    "red-implicit": lambda: RED(1, method="implicit"),
    "red-euler": lambda: RED(1, method="euler"),
    "levant-implicit": lambda: Levant(1, lipschitz=50.0, method="implicit"),
    "levant-euler": lambda: Levant(1, lipschitz=50.0, method="euler"),
    "backward-difference": lambda: BackwardDifference(1),
}


# ============================================================================ gains
def test_red_gains_hand_value():
    # chi = 1, eps = 10, beta = 1000, V = 100:
    # gamma1 = 1 + (100^2/20 + 20 (1000 + 400) + 4000)/1000 = 1 + (500 + 28000 + 4000)/1000
    # gamma2 = 20 * 33.5 + 1000 + 400
    g1, g2 = red_gains(1.0, 10.0, 1000.0, 100.0)
    assert float(g1) == 33.5
    assert float(g2) == 2070.0
    blk = RED(3, offset=1.0, eps=10.0, beta=1000.0, accel_bound=100.0)
    assert np.array_equal(blk.gains[0], [33.5] * 3) and np.array_equal(blk.gains[1], [2070.0] * 3)


def test_red_gains_non_round_case():
    chi, eps, beta, V = 0.37, 2.9, 41.3, 17.25
    # Eq. 17 written out: chi + V^2/(2 eps beta) + 2 eps (beta + 4 eps^2)/beta + 4 eps V/beta
    g1 = chi + V ** 2 / (2 * eps * beta) + 2 * eps * (beta + 4 * eps ** 2) / beta + 4 * eps * V / beta
    # Eq. 18
    g2 = 2 * eps * g1 + beta + 4 * eps ** 2
    got1, got2 = red_gains(chi, eps, beta, V)
    assert got1 == pytest.approx(g1, rel=1e-14)
    assert got2 == pytest.approx(g2, rel=1e-14)
    assert (got1, got2) == pytest.approx(ref.red_gains_ref(chi, eps, beta, V), rel=1e-14)
    # elementwise broadcasting
    G1, G2 = red_gains([chi, 1.0], [eps, 10.0], [beta, 1000.0], [V, 100.0])
    assert G1[0] == got1 and G2[0] == got2 and G1[1] == 33.5 and G2[1] == 2070.0


@settings(derandomize=True, deadline=None, max_examples=60)
@given(st.floats(0.01, 100), st.floats(0.01, 100), st.floats(0.01, 1e4), st.floats(0.0, 1e4))
def test_red_gains_match_reference(chi, eps, beta, V):
    g1, g2 = red_gains(chi, eps, beta, V)
    r1, r2 = ref.red_gains_ref(chi, eps, beta, V)
    assert g1 == pytest.approx(r1, rel=1e-12) and g2 == pytest.approx(r2, rel=1e-12)
    assert g1 > chi and g2 > 2 * eps * g1


# ============================================================================ accuracy vs Ts
@pytest.mark.parametrize("name", list(OBSERVERS))
def test_noise_free_error_is_first_order_in_Ts(name):
    errs = []
    for Ts in (1e-3, 1e-4, 1e-5):
        t = grid(Ts, 0.3)
        _, x2 = run_observer(OBSERVERS[name](), t, sig(t))
        errs.append(np.max(np.abs(x2 - dsig(t))[t > 0.1]))
    errs = np.array(errs)
    order = np.polyfit(np.log([1e-3, 1e-4, 1e-5]), np.log(errs), 1)[0]
    assert np.all(np.diff(errs) < 0), errs
    assert 0.9 < order < 1.1, (order, errs)       # observed 1.00 for all five
    if name.endswith("implicit") or name == "backward-difference":
        # Taylor: |(q_k - q_{k-1})/Ts - qd(t_k)| <= Ts max|qdd| / 2
        assert np.all(errs <= 0.5 * np.array([1e-3, 1e-4, 1e-5]) * L_SIG * (1 + 1e-6))
    else:
        # explicit Euler chatters: error of the order of k2 Ts
        blk = OBSERVERS[name]()
        k2 = blk.gains[1][0] / 2 if isinstance(blk, RED) else 1.1 * blk.lipschitz[0]
        ratio = errs / (k2 * np.array([1e-3, 1e-4, 1e-5]))
        assert np.all((ratio > 0.3) & (ratio < 10)), ratio


@pytest.mark.parametrize("blk", [RED(1, method="implicit"), Levant(1, 50.0, method="implicit")],
                         ids=["red", "levant"])
def test_implicit_sta_reduces_to_backward_difference(blk):
    """Once |q_{k+1} - 2 q_k + q_{k-1}| <= Ts^2 k2, the implicit scheme has psi = 0 and
    x2_{k+1} = (q_{k+1} - q_k)/Ts: exactly the backward difference, x1 = q."""
    t = grid(1e-4, 0.3)
    q = sig(t)
    x1, x2 = run_observer(blk, t, q)
    _, v_bd = run_observer(BackwardDifference(1), t, q)
    late = t > 0.2          # Levant (k2 = 55) needs ~0.1 s to converge from x2 = 0
    assert np.array_equal(x1[late], q[late])
    np.testing.assert_allclose(x2[late], v_bd[late], rtol=0, atol=1e-9)


# ============================================================================ noise
def _noise_slope(block, Ts, noise_unit, eps_list=(1e-6, 1e-5, 1e-4)):
    t = grid(Ts, 0.3)
    errs = []
    for eps in eps_list:
        _, x2 = run_observer(block, t, sig(t) + eps * noise_unit)
        errs.append(np.max(np.abs(x2 - dsig(t))[t > 0.1]))
    slope = np.polyfit(np.log(eps_list), np.log(errs), 1)[0]
    return slope, np.array(errs)


@pytest.mark.parametrize("method", ["implicit", "euler"])
def test_noise_error_follows_sqrt_eps_law(method):
    """Bounded uniform noise held over 1 ms (100 samples): worst-case-like, the differentiator
    settles between jumps; the error grows ~ sqrt(k2 eps) (observed slopes 0.53 / 0.43)."""
    Ts = 1e-5
    n = len(grid(Ts, 0.3))
    u = np.random.default_rng(1234).uniform(-1.0, 1.0, n // 100 + 1)
    noise = np.repeat(u, 100)[:n]
    blk = RED(1, method=method)
    slope, errs = _noise_slope(blk, Ts, noise)
    assert 0.3 < slope < 0.8, (slope, errs)
    k2 = blk.gains[1][0] / 2
    c = errs / np.sqrt(k2 * np.array([1e-6, 1e-5, 1e-4]))
    assert np.all((c > 0.3) & (c < 3.0)), c
    if method == "implicit":
        assert 0.4 < slope < 0.65, slope


def test_white_noise_error_is_sublinear():
    """Independent uniform noise at every sample (Ts = 1e-5): RED's error is sub-linear in
    eps (observed slope 0.29 - white noise is partly averaged, below the sqrt worst case);
    backward difference is linear (2 eps / Ts) and much worse."""
    Ts = 1e-5
    n = len(grid(Ts, 0.3))
    noise = np.random.default_rng(99).uniform(-1.0, 1.0, n)
    slope_red, err_red = _noise_slope(RED(1, method="implicit"), Ts, noise)
    slope_bd, err_bd = _noise_slope(BackwardDifference(1), Ts, noise)
    assert 0.1 < slope_red < 0.6, (slope_red, err_red)
    assert 0.95 < slope_bd < 1.05, (slope_bd, err_bd)
    assert np.all(err_bd[1:] > 5 * err_red[1:])
    assert err_bd[-1] <= 2e-4 / Ts * (1 + 1e-9) + 0.5 * Ts * L_SIG


# ============================================================================ finite time
def _convergence_time(t, err, tol):
    bad = np.nonzero(np.abs(err) >= tol)[0]
    assert bad.size and bad[-1] + 1 < len(t), "never converged within the horizon"
    return t[bad[-1] + 1]


@pytest.mark.parametrize("method, tol", [("implicit", 1e-3), ("euler", 5e-2)])
@pytest.mark.parametrize("offset", [5.0, -5.0])
def test_finite_time_convergence_from_wrong_velocity(method, tol, offset):
    """From x2(0) = qd(0) + offset, |x2 - qd| < tol from a finite T on and for ever after.

    Bounds from the gains: x2 moves by at most k2 Ts per sample and qd by at most L Ts, so
    T >= (|offset| - tol)/(k2 + L) (exact); the first half-twist alone takes |offset|/(k2 - L),
    and T <= 3 |offset| / (k2 - L) (observed 1.76 x the half-twist).  Euler's tolerance sits
    above its chattering floor ~2 k2 Ts = 0.02 rad/s.
    """
    Ts = 1e-5
    blk = RED(1, method=method)
    k2 = blk.gains[1][0] / 2
    t = grid(Ts, 0.06)
    _, x2 = run_observer(blk, t, sig(t), x2_after_first=dsig(0.0) + offset)
    T = _convergence_time(t, x2 - dsig(t), tol)
    lower = (abs(offset) - tol) / (k2 + L_SIG)
    upper = 3.0 * abs(offset) / (k2 - L_SIG)
    assert lower <= T <= upper, (T, lower, upper)


def test_convergence_time_scales_with_initial_error():
    """Homogeneity of the STA: (psi1, psi2, t) -> (k^2 psi1, k psi2, k t); with L << k2 the
    convergence time from psi1 = 0 is proportional to |psi2(0)| (observed ratio 2.00)."""
    Ts = 1e-5
    t = grid(Ts, 0.06)
    T = []
    for off in (5.0, 10.0):
        _, x2 = run_observer(RED(1), t, sig(t), x2_after_first=dsig(0.0) + off)
        T.append(_convergence_time(t, x2 - dsig(t), 1e-3))
    assert 1.8 < T[1] / T[0] < 2.2, T


# ============================================================================ chattering
def test_implicit_constant_signal_is_exact():
    Ts = 1e-4
    t = grid(Ts, 0.2)
    q = np.full_like(t, 0.7)
    x1, x2 = run_observer(RED(1, method="implicit"), t, q)
    assert np.all(x1 == 0.7) and np.all(x2 == 0.0)
    # from a wrong velocity: exact after finitely many samples, then frozen (no chattering)
    x1, x2 = run_observer(RED(1, method="implicit"), t, q, x2_after_first=1.0)
    late = t > 0.02
    assert np.all(x1[late] == 0.7) and np.all(x2[late] == 0.0)
    # Levant too
    x1, x2 = run_observer(Levant(1, 50.0, method="implicit"), t, q, x2_after_first=-0.3)
    assert np.all(x1[late] == 0.7) and np.all(x2[late] == 0.0)


@pytest.mark.parametrize("Ts", [1e-3, 1e-4, 1e-5])
def test_euler_constant_signal_chatters_with_amplitude_k2_Ts(Ts):
    t = grid(Ts, 0.2)
    blk = RED(1, method="euler")
    k2 = blk.gains[1][0] / 2
    x1, x2 = run_observer(blk, t, np.full_like(t, 0.7), x2_after_first=1.0)
    late = t > 0.1
    amp = np.max(np.abs(x2[late]))
    assert 0.3 < amp / (k2 * Ts) < 3.0, amp / (k2 * Ts)      # observed 1.0-1.7
    assert np.count_nonzero(x2[late]) > 0.3 * np.count_nonzero(late)
    assert np.max(np.abs(x1[late] - 0.7)) < 3.0 * k2 * Ts * Ts


finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def sta_inputs(draw):
    x1 = draw(st.floats(-10, 10, **finite))
    x2 = draw(st.floats(-100, 100, **finite))
    k1 = draw(st.floats(0.0, 100.0, **finite))
    k2 = draw(st.floats(0.0, 1e4, **finite))
    h = draw(st.floats(1e-6, 1e-2, **finite))
    # q near the prediction x1 + h x2, on the scale of the threshold h^2 k2 or far away
    scale = draw(st.sampled_from([0.0, 0.5, 1.0, 2.0, 1e3]))
    frac = draw(st.floats(-1.0, 1.0, **finite))
    far = draw(st.floats(-5, 5, **finite))
    q = x1 + h * x2 - frac * scale * h * h * k2 + (far if scale == 1e3 else 0.0)
    return x1, x2, q, k1, k2, h


@settings(derandomize=True, deadline=None, max_examples=300)
@given(sta_inputs())
def test_implicit_update_solves_its_inclusion(args):
    """(X1, X2) satisfy X1 = x1 + h(-k1 |P|^1/2 s + X2), X2 = x2 - h k2 s, P = X1 - q with
    s in Sgn(P): s = sign P if P != 0, s in [-1, 1] if P = 0."""
    x1, x2, q, k1, k2, h = args
    X1, X2 = sta_update(x1, x2, q, k1, k2, h, 1)
    P = X1 - q
    scale = 1.0 + abs(x1) + abs(q) + h * abs(x2) + h * h * k2
    # s can be recovered from X2 only when the update h k2 s is not lost in the rounding of x2
    # (h k2 below eps |x2|, e.g. k2 = 1e-182, leaves X2 == x2); otherwise use sign(P)
    if h * k2 > 1e-12 * (1.0 + abs(x2)):
        s = (x2 - X2) / (h * k2)
        # s recovered from X2: its rounding (~eps |x2|) is amplified by 1 / (h k2)
        tol_s = 1e-12 + 4e-16 * (abs(x2) + abs(X2)) / (h * k2)
        assert abs(s) <= 1.0 + tol_s
        if abs(P) > 1e-13 * scale:
            assert s == pytest.approx(math.copysign(1.0, P), abs=tol_s)
        s = max(-1.0, min(1.0, s))
    else:
        s = math.copysign(1.0, P) if P != 0 else 0.0
        assert abs(X2 - x2) <= h * k2 * (1.0 + 1e-12) + 4e-16 * abs(x2)
    resid = X1 - (x1 + h * (-k1 * math.sqrt(abs(P)) * s + X2))
    # P = X1 - q carries a rounding of ~eps |q|, which sqrt amplifies by 1 / (2 sqrt|P|) near the
    # sliding set: e.g. P = 6e-12 gives 3e-11 in the residual (hypothesis found it, k1 = 98, h = 1/128)
    cond = h * k1 * 4.4e-16 * scale / (2.0 * math.sqrt(abs(P))) if P != 0 else 0.0
    assert abs(resid) <= 1e-12 * scale + cond, resid


# ============================================================================ references
@settings(derandomize=True, deadline=None, max_examples=300)
@given(sta_inputs(), st.sampled_from(["euler", "implicit"]))
def test_sta_update_matches_reference(args, method):
    x1, x2, q, k1, k2, h = args
    got = sta_update(x1, x2, q, k1, k2, h, 0 if method == "euler" else 1)
    want = ref.sta_update_ref(x1, x2, q, k1, k2, h, method)
    for g, w, sc in zip(got, want, (1 + abs(x1) + abs(q), 1 + abs(x2) + h * k2)):
        assert abs(g - w) <= 1e-12 * sc, (g, w)


def test_sta_update_zero_step_is_identity():
    for m in (0, 1):
        assert sta_update(0.3, -2.0, 1.0, 5.0, 50.0, 0.0, m) == (0.3, -2.0)
        assert sta_update(0.3, -2.0, 1.0, 5.0, 50.0, -1e-3, m) == (0.3, -2.0)


@pytest.mark.parametrize("method", ["euler", "implicit"])
def test_red_observer_matches_reference_variable_gain(method):
    """The whole RED step (state-dependent V = V0 + V1 |x2|, Eq. 17 per sample) vs the
    reference loop, on a noisy signal with jittered sampling instants."""
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.5e-4, 1.5e-4, 2000))
    q = sig(t) + 1e-4 * rng.uniform(-1, 1, t.size)
    blk = RED(1, offset=0.8, eps=7.0, beta=600.0, accel_bound=40.0, accel_bound_velocity=3.0,
              method=method)
    x1, x2 = run_observer(blk, t, q)

    def gains(v):
        g1, g2 = ref.red_gains_ref(0.8, 7.0, 600.0, 40.0 + 3.0 * abs(v))
        return g1, g2 / 2

    r1, r2 = ref.sta_observer_ref(list(t), list(q), gains, method)
    np.testing.assert_allclose(x1, r1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x2, r2, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("tau", [0.0, 2e-3])
def test_backward_difference_matches_reference(tau):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5e-4, 1.5e-4, 3000))
    q = sig(t) + 1e-5 * rng.standard_normal(t.size)
    x1, x2 = run_observer(BackwardDifference(1, filter_time_constant=tau), t, q)
    assert np.array_equal(x1, q)
    np.testing.assert_allclose(x2, ref.backward_difference_ref(list(t), list(q), tau), rtol=1e-12, atol=1e-12)


def test_levant_gains_are_levant_2003():
    """Levant: k1 = 1.5 L^1/2, k2 = 1.1 L (checked through one explicit step)."""
    Lc = 37.0
    blk = Levant(1, lipschitz=Lc, method="euler")
    p, s, est = blk.params(), blk.initial_state(np.zeros(1)), np.zeros((2, 1))
    _sta_observer(p, s, 0.0, np.array([0.0]), est, 1)        # x1 = 0, x2 = 0
    _sta_observer(p, s, 1e-3, np.array([0.01]), est, 1)      # uses q_prev = 0: psi = 0
    _sta_observer(p, s, 2e-3, np.array([0.02]), est, 1)      # psi = x1 - 0.01 = -0.01
    want = ref.sta_euler_ref(0.0, 0.0, 0.01, 1.5 * math.sqrt(Lc), 1.1 * Lc, 1e-3)
    assert (est[0, 0], est[1, 0]) == pytest.approx(want, rel=1e-14, abs=1e-16)


# ============================================================================ only positions
@pytest.mark.parametrize("cf, blk", [(_red_c, RED(2)), (_levant_c, Levant(2, 80.0)),
                                     (_bd_c, BackwardDifference(2, 1e-3))],
                         ids=["red", "levant", "bd"])
def test_observer_step_ignores_truth(cf, blk):
    """The observer cfuncs receive ``truth``; RED/Levant/BD must not read it.  The cfunc's
    Python path (``CFunc.__call__``) runs the same step with a NaN truth array."""
    rng = np.random.default_rng(5)
    t = np.arange(200) * 1e-4
    qs = np.column_stack([sig(t), 0.3 * np.cos(3 * t)]) + 1e-5 * rng.uniform(-1, 1, (200, 2))
    outs = []
    for truth in (np.full((5, 2), np.nan), rng.standard_normal((5, 2)) * 1e3):
        p, s, est = blk.params(), blk.initial_state(np.zeros(2)), np.zeros((2, 2))
        rows = []
        for k in range(t.size):
            assert cf(p, s, float(t[k]), np.ascontiguousarray(qs[k]), truth, est) == 0
            rows.append(est.copy())
        outs.append(np.array(rows))
    assert np.all(np.isfinite(outs[0]))
    assert np.array_equal(outs[0], outs[1])


def test_red_in_closed_loop_depends_on_measured_positions_only():
    """A FIT-SMC + RED run on the LuGre plant, replayed: feeding the logged encoder samples to
    the RED kernel by hand (no plant truth anywhere) reproduces the logged estimates bit for bit."""
    arm = fitsmc.ed7220c(joints=4, payload=1.0)
    red = RED(4, method="implicit")
    r = simulate(arm, LuGre(4), reference=Step(4, 0.0, [0.3, -0.2, 0.25, 0.1]),
                 controller=FITSMC(arm), observer=red, t_final=0.05, dt_plant=1e-4)
    p, s, est = red.params(), red.initial_state(np.zeros(4)), np.zeros((2, 4))
    K = len(r.time) - 1            # the last sample repeats the last update's outputs
    for k in range(K):
        _sta_observer(p, s, float(r.time[k]), np.ascontiguousarray(r.q_meas[k]), est, 0)
        assert np.array_equal(est[0], r.q_hat[k]) and np.array_equal(est[1], r.qd_hat[k]), k
    assert "observer" not in r.meta["reads_truth"]
    # the velocity estimate is not the plant velocity (it is an estimate) but close to it
    assert not np.array_equal(r.qd_hat, r.qd)
    assert np.max(np.abs(r.qd_hat - r.qd)[r.time > 0.02]) < 0.1


def test_true_state_reads_truth():
    assert TrueState(3).reads_truth and not RED(3).reads_truth
    assert not Levant(3).reads_truth and not BackwardDifference(3).reads_truth


# ============================================================================ validation
@pytest.mark.parametrize("kw, field", [
    (dict(eps=-1.0), "observer.eps"), (dict(eps=0.0), "observer.eps"),
    (dict(beta=-5.0), "observer.beta"), (dict(offset=-1.0), "observer.offset"),
    (dict(accel_bound=-1.0), "observer.accel_bound"),
    (dict(accel_bound_velocity=-0.1), "observer.accel_bound_velocity"),
    (dict(eps=[1.0, np.nan]), "observer.eps"),
    (dict(method="rk4"), "observer.method"),
])
def test_red_validation(kw, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        RED(2, **kw)


def test_levant_and_bd_validation():
    with pytest.raises(ValueError, match=r"observer\.method"):
        Levant(1, method="explicit")
    with pytest.raises(ValueError, match=r"observer\.lipschitz"):
        Levant(1, lipschitz=0.0)
    with pytest.raises(ValueError, match=r"observer\.filter_time_constant"):
        BackwardDifference(1, filter_time_constant=-1e-3)
    RED(1, accel_bound=0.0)            # V = 0 is allowed (>= 0)

"""Closed-loop tests of the friction estimators (fitsmc.estimator.compensation).

The 4-joint ED-7220C with Table 2 LuGre friction on every joint is driven by FIT-SMC
(paper-like gains, sat switch, feedback M^-1 s) along a sinusoidal reference defined here (a
test-only reference block), so every joint keeps moving and the friction keeps changing sign.

Observed when written (dt_plant = control_period = 1e-4 s, 4 s, RED observer): the offline net
(``train_default(LuGre(1), v_max=10)``) estimates the friction to RMS 0.003-0.008 N m (RMS
friction 9 N m).  With its output layer perturbed (Q * 0.5, c + 2 N m) the error is RMS 5.9,
6.5, 6.3, 5.7 N m over the second half with adaptation off; with Eq. 56 (sign corrected,
feedback M^-1 s) and zeta1 = 30 it falls to 0.68, 1.55, 0.91, 0.82 N m (mean over joints:
zeta1 = 10 -> 1.10, 100 -> 1.02, 300 -> 1.07 N m; with the true state 1e3 -> 1.6, 1e4 -> 10.6
and 1e5 diverges: too fast for the 1e-4 s sampling), and the tracking RMS drops from
0.005-0.074 rad to 0.0004-0.0018 rad.  The adapted error stays well above the unperturbed
net's: only the 11 output parameters adapt, driven by the small M^-1 s.  The printed sign
(dQ/dt = +zeta1 P delta) diverges within 0.08 s at zeta1 = 30.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import fitsmc
from fitsmc.blocks import ESTIMATOR_SIG, REFERENCE_SIG, Block
from fitsmc.controller import FITSMC
from fitsmc.estimator import (
    FrictionNN, IdealCompensation, LuGreObserver, NNCompensation, NoCompensation, train_default,
)
from fitsmc.estimator.compensation import nn_step
from fitsmc.estimator.nn import packed_layout
from fitsmc.friction import LuGre
from fitsmc.observer import RED, TrueState
from fitsmc.simulation import simulate

N = 4
ZETA = 30.0


# ============================================================================ test blocks
@numba.cfunc(REFERENCE_SIG, nopython=True)
def _sine_c(p, t, out):
    n = int(p[0])
    for i in range(n):
        a = p[1 + i]
        w = p[1 + n + i]
        c = p[1 + 2 * n + i]
        out[0, i] = c + a * math.sin(w * t)
        out[1, i] = a * w * math.cos(w * t)
        out[2, i] = -a * w * w * math.sin(w * t)
    return 0


class Sine(Block):
    """q_d = offset + amp sin(omega t) per joint, with exact derivatives (test-only block)."""

    kind = "reference"
    name = "sine"
    step = _sine_c

    def __init__(self, n, amp, omega, offset=0.0):
        self.n = n
        self.amp = np.broadcast_to(np.asarray(amp, float), (n,)).copy()
        self.omega = np.broadcast_to(np.asarray(omega, float), (n,)).copy()
        self.offset = np.broadcast_to(np.asarray(offset, float), (n,)).copy()

    def params(self):
        return np.concatenate([[self.n], self.amp, self.omega, self.offset])

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)


@numba.cfunc(ESTIMATOR_SIG, nopython=True)
def _printed_sign_c(p, s, t, q_meas, est, fb, truth, tf_hat):
    # Eq. 56 as printed: dQ/dt = +zeta1 P delta, i.e. the kernel's law with the feedback negated
    return nn_step(p, s, t, est, -fb, truth, tf_hat)


class PrintedSignNN(NNCompensation):
    """NNCompensation with Eq. 56's printed (positive) sign (test-only)."""

    step = _printed_sign_c


# ============================================================================ fixtures
@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=N, payload=1.0)


@pytest.fixture(scope="module")
def net():
    return train_default(LuGre(1), v_max=10)


@pytest.fixture(scope="module")
def perturbed(net):
    p = net.pack()
    lay = packed_layout(int(p[0]))
    p = p.copy()
    p[lay["Q"]] *= 0.5
    p[lay["c"]] += 2.0
    return FrictionNN.from_packed(p)


REF = Sine(N, [0.5, 0.4, 0.5, 0.6], [3.0, 2.5, 3.5, 4.0])


def controller(arm):
    return FITSMC(arm, alpha=30.0, beta=1.0, exponent=0.5, reaching_linear=30.0,
                  reaching_switch=1.0, switch="sat", boundary_layer=0.05, feedback="minv_s")


def run(arm, estimator, observer=None, t_final=4.0, dt=1e-4, throw=True):
    return simulate(arm, LuGre(N), reference=REF, controller=controller(arm),
                    observer=observer if observer is not None else RED(N), estimator=estimator,
                    t_final=t_final, dt_plant=dt, throw=throw)


def synthetic_net(seed=0):
    """A cheap 3-10-1 net from a packed vector (for tests that need any net, not a good one)."""
    rng = np.random.default_rng(seed)
    H = 10
    p = np.concatenate([[H, 3], rng.normal(0, 1, 3 * H), rng.normal(0, 1, H), rng.normal(0, 1, H),
                        [0.5], [-3e-3, -10.0, -10.0], [3e-3, 10.0, 10.0]])
    return FrictionNN.from_packed(p)


def second_half_rms(r):
    half = r.time >= r.time[-1] / 2
    return np.sqrt(np.mean((r.friction - r.friction_hat)[half] ** 2, axis=0))


# ============================================================================ NN adaptation
@pytest.fixture(scope="module")
def frozen_and_adapted(arm, perturbed):
    frozen = run(arm, NNCompensation([perturbed] * N, LuGre(N), inputs="observer", adapt_rate=0.0))
    adapted = run(arm, NNCompensation([perturbed] * N, LuGre(N), inputs="observer", adapt_rate=ZETA))
    return frozen, adapted


@pytest.mark.slow
def test_offline_net_is_accurate_in_closed_loop(arm, net):
    r = run(arm, NNCompensation([net] * N, LuGre(N), inputs="observer"), t_final=2.0)
    rms = second_half_rms(r)
    assert np.all(rms < 0.2), rms                 # observed 0.003-0.008 N m
    assert np.sqrt(np.mean(r.friction ** 2)) > 5.0  # the friction is large: the joints move


@pytest.mark.slow
def test_adaptation_reduces_friction_error(frozen_and_adapted):
    frozen, adapted = frozen_and_adapted
    assert frozen.success and adapted.success
    e0, e1 = second_half_rms(frozen), second_half_rms(adapted)
    assert np.all(e0 > 3.0), e0                    # the perturbation is visible (~6 N m)
    assert np.all(e1 < 0.5 * e0), (e0, e1)         # observed ratio 0.12-0.24
    assert e1.mean() < 0.3 * e0.mean()
    # better friction compensation -> better tracking
    half = frozen.time >= frozen.time[-1] / 2
    trk0 = np.sqrt(np.mean((frozen.q - frozen.q_ref)[half] ** 2))
    trk1 = np.sqrt(np.mean((adapted.q - adapted.q_ref)[half] ** 2))
    assert trk1 < 0.5 * trk0, (trk0, trk1)


@pytest.mark.slow
def test_printed_adaptation_sign_makes_it_worse(arm, perturbed, frozen_and_adapted):
    """dQ/dt = +zeta1 P delta (Eq. 56 as printed) is positive feedback on the estimation
    error: the run diverges (observed at t = 0.079 s) or at least does worse than no adaptation."""
    frozen, _ = frozen_and_adapted
    r = run(arm, PrintedSignNN([perturbed] * N, LuGre(N), inputs="observer", adapt_rate=ZETA),
            t_final=1.0, throw=False)
    if r.success:
        assert np.mean(second_half_rms(r)) > 2.0 * np.mean(second_half_rms(frozen))
    else:
        assert r.status in ("diverged", "block error", "singular mass matrix")
        assert r.time[-1] < 1.0


def test_negative_adapt_rate_is_rejected_and_inert(arm):
    perturbed = synthetic_net(1)
    with pytest.raises(ValueError, match=r"estimator\.adapt_rate"):
        NNCompensation([perturbed] * N, LuGre(N), adapt_rate=-1.0)
    with pytest.raises(ValueError, match=r"estimator\.leakage"):
        NNCompensation([perturbed] * N, LuGre(N), leakage=-1.0)
    with pytest.raises(ValueError, match=r"estimator\.inputs"):
        NNCompensation([perturbed] * N, LuGre(N), inputs="plant")

    # a raw params array with zeta < 0 does not flip the law: the kernel adapts only for
    # zeta > 0 (that is why the printed sign is tested by negating the feedback instead)
    class RawNegative(NNCompensation):
        def params(self):
            a = super().params()
            a[self.PARAMS.adapt_rate] = -ZETA
            return a

    ra = run(arm, RawNegative([perturbed] * N, LuGre(N), adapt_rate=ZETA), t_final=0.2)
    rb = run(arm, NNCompensation([perturbed] * N, LuGre(N), adapt_rate=0.0), t_final=0.2)
    assert np.array_equal(ra.friction_hat, rb.friction_hat)


# ============================================================================ LuGre observer
def test_lugre_observer_with_exact_model_tracks_true_friction(arm):
    """Nominal friction = plant friction, true velocity, control period = plant step: the copy's
    bristle state follows the plant's to first order in the step (the copy holds the velocity at
    the start of each step, the implicit plant the velocity at its end, fitsmc.plant), so T_F_hat
    stays within 0.2 % (RMS) of the instantaneous LuGre torque; against the torque the plant
    holds over the following step the difference is the within-step bristle transient."""
    fr = LuGre(N)
    r = simulate(arm, fr, reference=REF, controller=controller(arm), observer=TrueState(N),
                 estimator=LuGreObserver(fr), t_final=1.0, dt_plant=1e-4)
    K = len(r.time) - 1
    inst = fr.torque(r.qd[:K], r.z[:K])
    diff = np.abs(r.friction_hat[:K] - inst)
    # measured: RMS 0.19 % of the torque; after the first 50 ms at most 0.027 N m of ~10 N m
    assert np.sqrt(np.mean(diff ** 2)) <= 0.005 * np.sqrt(np.mean(inst ** 2))
    assert np.max(diff[r.time[:K] > 0.05]) <= 0.05
    moving = np.abs(r.qd[:K]) > 0.1
    assert moving.mean() > 0.8
    err = np.abs(r.friction_hat[:K] - r.friction[:K])[moving]
    assert np.sqrt(np.mean(err ** 2)) < 0.01 * np.sqrt(np.mean(r.friction[:K][moving] ** 2))
    # with the RED velocity instead of the true one the estimate is still close
    r2 = simulate(arm, fr, reference=REF, controller=controller(arm), observer=RED(N),
                  estimator=LuGreObserver(fr), t_final=1.0, dt_plant=1e-4)
    half = r2.time > 0.5
    rel = np.sqrt(np.mean((r2.friction_hat - r2.friction)[half] ** 2)) / np.sqrt(np.mean(r2.friction[half] ** 2))
    assert rel < 0.1, rel


# ============================================================================ truth flags
def test_reads_truth_flags():
    net = synthetic_net()
    assert IdealCompensation(N).reads_truth
    assert not NoCompensation(N).reads_truth
    assert not LuGreObserver(LuGre(N)).reads_truth
    assert NNCompensation([net] * N, LuGre(N), inputs="paper").reads_truth
    assert not NNCompensation([net] * N, LuGre(N), inputs="observer").reads_truth
    assert NNCompensation([net] * N, LuGre(N), inputs="paper").describe()["reads_truth"] is True


def test_ideal_compensation_is_the_true_friction(arm):
    fr = LuGre(N)
    r = simulate(arm, fr, reference=REF, controller=controller(arm), observer=TrueState(N),
                 estimator=IdealCompensation(N), t_final=0.3, dt_plant=1e-4)
    K = len(r.time) - 1
    np.testing.assert_allclose(r.friction_hat[:K], fr.torque(r.qd[:K], r.z[:K]), rtol=0, atol=1e-9)
    assert r.meta["reads_truth"] == ["observer", "estimator"]


# ============================================================================ the nominal copies
@pytest.mark.parametrize("kind", ["lugre_observer", "nn"])
def test_nominal_lugre_copy_advances_with_the_previous_velocitys_stribeck_value(kind):
    """The copy keeps g(v) of each update's dz/dt for the next update's bristle step (one exp
    fewer); update by update its z_hat must be the exact update of tests/reference/lugre_ref.py
    with g evaluated afresh at the held (previous) velocity, and T_F_hat (LuGre observer) Eq. 8
    at the new velocity.  A stale or misplaced cached value (another joint's, this update's
    velocity's) moves z_hat by far more than the tolerance."""
    try:
        from reference import lugre_ref as ref
    except ImportError:  # pragma: no cover - run from the repository root as a package
        from tests.reference import lugre_ref as ref
    from fitsmc.estimator import compensation as comp

    fr = LuGre(3, exponent=[1.0, 2.0, 1.5])
    if kind == "nn":
        net = train_default(LuGre(1), seed=0, duration=2.0, max_samples=400)
        blk = NNCompensation([net] * 3, fr, adapt_rate=0.0)
        z_row = comp.NN_STATE.z_hat
    else:
        blk = LuGreObserver(fr)
        z_row = comp.LUGRE_STATE.z_hat
    p = np.ascontiguousarray(blk.params(), dtype=np.float64)
    s = np.ascontiguousarray(blk.initial_state(np.zeros(3)), dtype=np.float64)
    rng = np.random.default_rng(5)
    vs = np.vstack([np.zeros(3), rng.uniform(-3.0, 3.0, (60, 3)), np.zeros((3, 3)), rng.normal(0.0, 1e-3, (20, 3))])
    truth = np.zeros((5, 3))
    tfh = np.zeros(3)
    z = np.zeros(3)
    v_prev = vs[0]
    h = 1e-3
    for k, v in enumerate(vs):
        est = np.zeros((2, 3))
        est[1] = v
        assert blk.kernel(p, s, k * h, np.zeros(3), est, np.zeros(3), truth, tfh) == 0
        for i in range(3):
            par = dict(sigma0=fr.sigma0[i], tau_c=fr.tau_coulomb[i], tau_s=fr.tau_static[i],
                       omega_s=fr.omega_stribeck[i], k=fr.exponent[i])
            if k > 0:
                z[i] = ref.step(v_prev[i], z[i], h, **par)[0]
            if kind == "lugre_observer":
                zd = ref.zdot(v[i], z[i], **par)
                want = fr.sigma0[i] * z[i] + fr.sigma1[i] * zd + fr.sigma2[i] * v[i]
                assert tfh[i] == pytest.approx(want, rel=1e-11, abs=1e-13)
        o = z_row[0] + z_row[1] * 3          # the row's start (fitsmc.layout.row)
        np.testing.assert_allclose(s[o:o + 3], z, rtol=1e-11, atol=1e-16)
        v_prev = v

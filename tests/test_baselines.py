"""Tests of the baseline controllers (PID + gravity compensation, classical SMC), the nominal
model of ``[nominal]``, and the comparison variants: every kernel against its NumPy reference,
every baseline tracking a step on the 4-joint arm, and the ideal friction compensation as an
upper bound of the FFNN on the paper preset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fitsmc
from fitsmc import config as C
from fitsmc.arm import dynamics as dyn
from fitsmc.build import build, build_nominal_arm
from fitsmc.compare import evaluate, variant_config
from fitsmc.controller import PID, SMC
from fitsmc.controller.pid import pid_step
from fitsmc.controller.smc import smc_step

try:
    from reference import realism_ref as ref
except ImportError:  # pragma: no cover
    from tests.reference import realism_ref as ref

N = 4
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=N, payload=1.0)


def _call(kernel, ctl, p, s, t, q, qd_hat, refv, tf_hat):
    est = np.vstack([q, qd_hat])
    tau, fb = np.zeros(N), np.zeros(N)
    sig = np.zeros((len(ctl.signal_names), N))
    assert kernel(p, s, t, np.ascontiguousarray(q), est, np.ascontiguousarray(refv), tf_hat, tau, fb, sig) == 0
    return tau, fb, sig


# ============================================================================ kernels vs references
def test_pid_step_matches_reference(arm):
    rng = np.random.default_rng(2)
    ctl = PID(arm, kp=[300.0, 400.0, 100.0, 30.0], ki=[900.0, 1000.0, 300.0, 80.0], kd=[40.0, 38.0, 11.0, 3.7],
              integral_limit=[15.0, 15.0, 2.0, 15.0])
    p, s = ctl.params(), ctl.initial_state(np.zeros(N))
    st = dict(started=False, t_prev=0.0, integral=np.zeros(N), e_prev=np.zeros(N))
    gains = dict(kp=ctl.kp, ki=ctl.ki, kd=ctl.kd, integral_limit=ctl.integral_limit)
    t = 0.0
    for k in range(8):
        q, qd = rng.uniform(-1, 1, N), rng.uniform(-2, 2, N)
        refv = rng.uniform(-1, 1, (3, N))
        tf = rng.uniform(-5, 5, N)
        tau, fb, sig = _call(pid_step, ctl, p, s, t, q, qd, refv, tf)
        exp, st = ref.pid_ref(arm, gains, st, t, q, qd, refv, tf)
        np.testing.assert_allclose(tau, exp, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(sig[2], st["integral"], rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(fb, 0.0)
        t += rng.uniform(5e-4, 0.3)
    # the integral of joint 2 (limit 2 N m) was clamped at some point
    assert np.isclose(abs(ctl.ki[2] * st["integral"][2]), 2.0) or abs(ctl.ki[2] * st["integral"][2]) < 2.0


def test_pid_anti_windup_clamps_the_integral_torque(arm):
    ctl = PID(arm, kp=1.0, ki=100.0, kd=0.0, integral_limit=[15.0, 5.0, 1.0, 0.5])
    p, s = ctl.params(), ctl.initial_state(np.zeros(N))
    q = np.zeros(N)
    refv = np.zeros((3, N))
    refv[0] = -0.5                                     # a constant error e = +0.5 rad that never closes
    for k in range(200):
        _, _, sig = _call(pid_step, ctl, p, s, 0.01 * k, q, np.zeros(N), refv, np.zeros(N))
    np.testing.assert_allclose(ctl.ki * sig[2], ctl.integral_limit, rtol=1e-12)


def test_smc_step_matches_reference(arm):
    rng = np.random.default_rng(3)
    ctl = SMC(arm, alpha=[30.0, 20.0, 25.0, 10.0], switch_gain=[150.0, 100.0, 50.0, 10.0],
              boundary_layer=[0.5, 0.2, 1.0, 0.05])
    p, s = ctl.params(), ctl.initial_state(np.zeros(N))
    for k in range(8):
        q, qd = rng.uniform(-1, 1, N), rng.uniform(-2, 2, N)
        refv = rng.uniform(-1, 1, (3, N))
        tf = rng.uniform(-5, 5, N)
        tau, fb, sig = _call(smc_step, ctl, p, s, 1e-3 * k, q, qd, refv, tf)
        exp, sv = ref.smc_ref(arm, ctl.alpha, ctl.switch_gain, ctl.boundary_layer, q, qd, refv, tf)
        np.testing.assert_allclose(tau, exp, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(sig[0], sv, rtol=1e-13, atol=1e-14)


def test_pid_bandwidth_gains_place_a_triple_pole(arm):
    q0 = np.array([0.0, -0.5, 0.5, 0.0])
    kp, ki, kd = PID.bandwidth_gains(arm, q0, 15.0)
    m = np.diag(arm.mass_matrix(q0))
    for i in range(N):
        roots = np.roots([m[i], kd[i], kp[i], ki[i]])
        np.testing.assert_allclose(roots, -15.0, rtol=1e-4)


def test_baseline_validation_names_the_key(arm):
    for kw, key in ((dict(kp=0.0, ki=0.0, kd=0.0), "controller.kp"), (dict(kp=1.0, ki=-1.0, kd=0.0), "controller.ki"),
                    (dict(kp=1.0, ki=1.0, kd=1.0, integral_limit=0.0), "controller.integral_limit")):
        with pytest.raises(ValueError, match=key):
            PID(arm, **kw)
    with pytest.raises(ValueError, match="controller.switch_gain"):
        SMC(arm, switch_gain=-1.0)
    with pytest.raises(ValueError, match="controller.switch"):
        SMC(arm, switch="bang")


# ============================================================================ closed loop
def _step_config(friction="lugre", **tables):
    d = {"arm": {"joints": N, "payload": 1.0}, "friction": {"model": friction},
         "sim": {"t_final": 1.5, "dt_plant": 1e-4, "control_period": 1e-3, "log_period": 1e-3,
                 "q0": [0.0, -0.5, 0.5, 0.0]},
         "reference": {"kind": "step", "initial": [0.0, -0.5, 0.5, 0.0], "final": [0.3, -0.8, 0.8, 0.3]},
         "observer": {"kind": "backward_difference", "filter_time_constant": 0.002},
         "controller": {"kind": "fitsmc", "alpha": 30.0, "beta": 20.0, "reaching_linear": 30.0}}
    d.update(tables)
    return C.parse_config(d)


# (variant, friction model, tolerance on the final |q - q_d| [rad] after 1.5 s); computed torque
# has no integral action, so it is checked on the frictionless arm only; the PID's integrator
# creeps the light wrist out of stiction slowly (observed: 0.026 rad at 1.5 s, 0.002 at 4 s)
CASES = [("pid", "none", 2e-3), ("ctc", "none", 1e-3), ("smc", "none", 2e-3), ("fitsmc_nocomp", "none", 1e-3),
         ("fitsmc_ideal", "none", 1e-3), ("pid", "lugre", 3e-2), ("smc", "lugre", 1e-2), ("fitsmc_nocomp", "lugre", 5e-3),
         ("fitsmc_ideal", "lugre", 2e-3)]


@pytest.mark.parametrize("name, friction, tol", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_each_baseline_tracks_a_step_on_the_4_joint_arm(name, friction, tol):
    rec = evaluate(_step_config(friction), name)
    res = rec["result"]
    assert res.success, res.message
    err = np.abs(res.q[-1] - res.q_ref[-1])
    assert np.all(err < tol), (name, err)
    # and it got there: past 90 % of every 0.3 rad step within the first second
    reached = np.abs(res.q - res.q[0]) >= 0.27
    assert np.all(reached[res.time <= 1.0].any(axis=0)), name
    assert rec["record"]["reads_truth"] == (["estimator"] if name == "fitsmc_ideal" else [])


@pytest.mark.slow
def test_ideal_compensation_bounds_the_ffnn_on_the_paper_preset():
    """Observed when written: ITAE 0.03143 (ideal) vs 0.03254 rad s^2 (FFNN); RMS error after the
    first 0.5 s 1.18e-3 vs 1.25e-3 rad.  Over the whole window the RMS is the 1 rad step itself
    (0.0911 rad for both, equal to 4 digits), so it is compared after the transient."""
    cfg = C.load_config(ROOT / "configs" / "paper.toml")
    ev = {nm: evaluate(cfg, nm) for nm in ("fitsmc", "fitsmc_ideal")}
    nn, ideal = ev["fitsmc"]["record"], ev["fitsmc_ideal"]["record"]
    assert nn["status"] == ideal["status"] == "ok"
    assert nn["blocks"]["estimator"]["name"] == "nn" and ideal["blocks"]["estimator"]["name"] == "ideal"
    assert ideal["metrics"]["itae_rad_s2"] <= nn["metrics"]["itae_rad_s2"]

    def late_rms(res):
        m = res.time >= 0.5
        return float(np.sqrt(np.mean((res.q[m] - res.q_ref[m]) ** 2)))

    assert late_rms(ev["fitsmc_ideal"]["result"]) <= late_rms(ev["fitsmc"]["result"])
    assert ideal["reads_truth"] == ["estimator"] and nn["reads_truth"] == []


# ============================================================================ nominal model
def test_nominal_model_is_the_plant_by_default():
    run = build(_step_config())
    assert run.nominal_arm is run.arm and run.nominal_friction is run.friction
    # and the nominal construction with every factor 1 reproduces the plant bit for bit
    cfg = _step_config()
    nom = build_nominal_arm(cfg.arm, cfg.nominal)
    for key in ("mass", "com", "inertia", "armature", "dh"):
        np.testing.assert_array_equal(getattr(nom, key), getattr(run.arm, key))
    assert nom.payload == run.arm.payload


def test_nominal_model_differs_from_the_plant_when_asked():
    cfg = _step_config(nominal={"mass_scale": [0.8, 0.8, 1.2, 1.0], "inertia_scale": 0.8, "com_scale": 1.1,
                                "armature_scale": 0.5, "payload": 0.5, "tau_coulomb_scale": 0.9, "sigma2_scale": 2.0})
    run = build(cfg)
    plant, nom = run.arm, run.nominal_arm
    bare = fitsmc.ed7220c(joints=N, payload=0.0)
    # links 0-2 are scaled exactly; the last link carries the nominal 0.5 kg payload instead of 1 kg
    np.testing.assert_allclose(nom.mass[:3], bare.mass[:3] * [0.8, 0.8, 1.2], rtol=1e-15)
    np.testing.assert_allclose(nom.mass[3], bare.mass[3] * 1.0 + 0.5, rtol=1e-15)
    np.testing.assert_allclose(nom.com[:3], bare.com[:3] * 1.1, rtol=1e-15)
    np.testing.assert_allclose(nom.inertia[:3], bare.inertia[:3] * 0.8, rtol=1e-15)
    np.testing.assert_allclose(nom.armature, plant.armature * 0.5, rtol=1e-15)
    assert nom.payload == 0.5 and plant.payload == 1.0
    q = np.array([0.0, -0.5, 0.5, 0.0])
    assert not np.allclose(nom.gravity(q), plant.gravity(q))
    assert not np.allclose(nom.mass_matrix(q), plant.mass_matrix(q))
    # the controller carries the nominal model, not the plant's
    ctl = run.blocks["controller"]
    packed = ctl.PARAMS.view(ctl.params(), "model", N)
    np.testing.assert_array_equal(packed, dyn.pack_model(nom.model))
    assert not np.array_equal(packed, dyn.pack_model(plant.model))
    # the estimators' friction model is scaled, the plant's is Table 2
    np.testing.assert_allclose(run.nominal_friction.tau_coulomb, run.friction.tau_coulomb * 0.9)
    np.testing.assert_allclose(run.nominal_friction.sigma2, run.friction.sigma2 * 2.0)
    np.testing.assert_array_equal(run.friction.tau_coulomb, 6.975275)


def test_nominal_payload_alone_changes_only_the_last_link():
    run = build(_step_config(nominal={"payload": 0.0}))
    np.testing.assert_array_equal(run.nominal_arm.mass[:3], run.arm.mass[:3])
    assert run.nominal_arm.mass[3] == pytest.approx(run.arm.mass[3] - 1.0)
    assert run.nominal_friction is run.friction
    assert build(_step_config(nominal={"payload": 1.0})).nominal_arm is not None


def test_nominal_config_errors_name_the_key():
    with pytest.raises(C.ConfigError, match="nominal.mass_scale: must be greater than or equal to 0.001"):
        _step_config(nominal={"mass_scale": 0.0})
    with pytest.raises(C.ConfigError, match="nominal.mass_scale must have length 4"):
        _step_config(nominal={"mass_scale": [1.0, 1.0]})
    with pytest.raises(C.ConfigError, match=r"nominal.tau_static_scale: the nominal tau_static .* on joint 0"):
        _step_config(nominal={"tau_static_scale": 0.5})
    with pytest.raises(C.ConfigError, match="nominal.mass: unknown key"):
        _step_config(nominal={"mass": 1.0})


def test_variant_configs_choose_gains_and_estimators():
    cfg = _step_config(estimator={"kind": "lugre_observer"}, compare={"pid": {"omega": 7.0}})
    assert variant_config(cfg, "pid").controller.omega == 7.0              # [compare.pid]
    assert variant_config(cfg, "smc").controller == C.SMCConfig(kind="smc")  # defaults
    f = variant_config(cfg, "fitsmc")
    assert f.controller.beta == 20.0 and f.estimator.kind == "lugre_observer"   # [controller], config estimator
    assert variant_config(cfg, "fitsmc_nocomp").estimator.kind == "none"
    assert variant_config(cfg, "fitsmc_ideal").estimator.kind == "ideal"
    assert variant_config(cfg, "pid").estimator.kind == "none"
    with pytest.raises(ValueError, match="lqr"):
        variant_config(cfg, "lqr")

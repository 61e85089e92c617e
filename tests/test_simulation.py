"""Tests of fitsmc.simulation: the closed-loop kernel, its Python front and the result object.

Independent checks: a plain NumPy closed loop (``tests/reference/simulation_ref.py``), energy
conservation of the unforced frictionless arm, bitwise determinism (in process, across
processes, chunked vs one call) and parity with ``NUMBA_DISABLE_JIT=1``.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import re
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
import pytest

import fitsmc
from fitsmc._jit import component
from fitsmc.blocks import ACTUATOR_SIG, CONTROLLER_SIG, ESTIMATOR_SIG, OBSERVER_SIG, REFERENCE_SIG, SENSOR_SIG, Block
from fitsmc.estimator.compensation import none_step as _none_k
from fitsmc.observer import true_state_step as _true_k
from fitsmc.reference import step_reference as _step_k
from fitsmc.sensors import IdealActuator, IdealEncoder, ideal_actuator as _act_k, ideal_encoder as _enc_k
from fitsmc.build import build
from fitsmc.config import config_to_dict, parse_config
from fitsmc.controller import ComputedTorque
from fitsmc.estimator import NoCompensation
from fitsmc.friction import LuGre
from fitsmc.observer import TrueState
from fitsmc.reference import Step
from fitsmc.simulation import SimResult, SimulationError, config_hash, simulate

try:
    from reference.simulation_ref import reference_closed_loop
except ImportError:  # tests/ importable as a package
    from tests.reference.simulation_ref import reference_closed_loop

PYTHON = sys.executable
Q_FINAL4 = np.array([1.0, -1.0, 0.5, 1.0])


@pytest.fixture(scope="module")
def arm4():
    return fitsmc.ed7220c(joints=4)


@pytest.fixture(scope="module")
def arm5():
    return fitsmc.ed7220c(joints=5)


def ctc_run(arm, friction=None, *, omega=20.0, zeta=1.0, q_final=1.0, **kw):
    n = arm.n
    friction = LuGre(n) if friction is None else friction
    kw.setdefault("t_final", 0.01)
    kw.setdefault("dt_plant", 1e-4)
    return simulate(arm, friction, reference=Step(n, 0.0, q_final),
                    controller=ComputedTorque(arm, omega=omega, zeta=zeta),
                    observer=TrueState(n), estimator=NoCompensation(n), **kw)


def all_arrays(res: SimResult) -> dict:
    out = {k: getattr(res, k) for k in SimResult.ARRAYS}
    out.update({f"signal.{k}": v for k, v in res.signals.items()})
    return out


def assert_bitwise_equal(a: SimResult, b: SimResult):
    aa, bb = all_arrays(a), all_arrays(b)
    assert aa.keys() == bb.keys()
    for k in aa:
        assert aa[k].shape == bb[k].shape, k
        assert aa[k].tobytes() == bb[k].tobytes(), k
    assert (a.status, a.joint_names) == (b.status, b.joint_names)


def max_scaled_error(a, b) -> float:
    """max |a - b| / max |b| (absolute when b is all zeros)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b))) / (scale if scale > 0 else 1.0) if b.size else 0.0


# ============================================================================ test blocks
# Controllers are cfuncs with CONTROLLER_SIG behind a Block; the kernel calls them through a
# function pointer, so the two below run in the same compiled loop as the built-in ones: adding a
# controller never requires editing the simulation kernel.
@component(CONTROLLER_SIG)
def _zero_torque_c(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig):
    for i in range(tau.shape[0]):
        tau[i] = 0.0
        fb[i] = 0.0
    return 0


@component(CONTROLLER_SIG)
def _failing_c(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig):
    # zero torque until t >= p[0], then error code 7
    for i in range(tau.shape[0]):
        tau[i] = 0.0
        fb[i] = 0.0
    if t >= p[0]:
        return 7
    return 0


class ZeroTorque(Block):
    """An unforced arm: tau = 0."""

    kind = "controller"
    name = "zero_torque"
    step = _zero_torque_c

    def __init__(self, n):
        self.n = int(n)

    def params(self):
        return np.zeros(1)

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)


class FailingController(ZeroTorque):
    """Returns error code 7 from ``t_fail`` on."""

    name = "failing"
    step = _failing_c

    def __init__(self, n, t_fail):
        super().__init__(n)
        self.t_fail = float(t_fail)

    def params(self):
        return np.array([self.t_fail])

    def error_message(self, code):
        return "deliberate test failure" if code == 7 else f"code {code}"


# ============================================================================ kernel vs reference
@pytest.mark.parametrize("case", ["n_sub=1", "n_sub=5", "n_sub=5, mixed friction, moving start"])
def test_kernel_matches_numpy_reference(arm4, case):
    n_sub = 1 if case == "n_sub=1" else 5
    kw = {}
    friction = LuGre(4)
    log_every = None
    if "mixed" in case:
        friction = LuGre(4, enabled=[True, False, True, True], tau_static=[8.875, 8.0, 9.0, 7.5])
        kw = dict(q0=[0.1, -0.2, 0.3, 0.0], qd0=[0.5, 0.0, -0.7, 0.2],
                  z0=0.5 * friction.z_bound() * np.array([1.0, 0.0, -1.0, 1.0]))
        log_every = 2
    t_final, dt = 0.02, 1e-4
    ref = reference_closed_loop(arm4, friction, Q_FINAL4, 20.0, 1.0, t_final, dt, n_sub,
                                log_every=log_every, **kw)
    res = ctc_run(arm4, friction, q_final=Q_FINAL4, t_final=t_final, dt_plant=dt,
                  control_period=n_sub * dt,
                  log_period=None if log_every is None else log_every * dt, **kw)
    assert res.success, res.message
    assert len(res.time) == len(ref["time"]) == 200 // (log_every or n_sub) + 1
    np.testing.assert_array_equal(res.time, ref["time"])
    for key, want in ref.items():
        got = res.signals[key] if key in res.signals else getattr(res, key)
        assert got.shape == want.shape, key
        assert max_scaled_error(got, want) <= 1e-9, key
    # the run did something: the arm moved and the bristles deflected
    assert np.max(np.abs(res.q[-1] - res.q[0])) > 1e-3
    assert np.max(np.abs(res.z)) > 1e-4


# ============================================================================ energy
def test_unforced_frictionless_arm_conserves_energy(arm5):
    """T + U of the unforced arm swinging under gravity is conserved by RK4 at dt = 1e-4."""
    n = 5
    res = simulate(arm5, LuGre(n, enabled=False), reference=Step(n, 0.0, 0.0),
                   controller=ZeroTorque(n), t_final=5.0, dt_plant=1e-4, log_period=1e-2,
                   q0=[0.3, -0.6, 0.9, -0.4, 0.2], qd0=[0.8, -0.5, 0.6, 1.0, -1.5], throw=False)
    # the free arm swings through its joint stops (the plant has none): the run is flagged
    assert res.status == "suspect" and {f["check"] for f in res.meta["sanity"]} == {"joint_range"}, res.message
    assert len(res.time) == 501
    TU = np.array([arm5.energy(q, qd) for q, qd in zip(res.q, res.qd)])
    E = TU.sum(axis=1)
    assert E[0] > 0
    # it swung: far from the start, with a large exchange between T and U (~29 J of ~66 J)
    assert np.max(np.abs(res.q - res.q[0])) > 1.0
    assert np.ptp(TU[:, 0]) > 0.2 * E[0]
    assert np.max(np.abs(E - E[0])) / E[0] <= 1e-6      # measured ~1e-13
    # no friction acted and the bristles never moved
    assert np.all(res.friction == 0.0) and np.all(res.z == 0.0) and np.all(res.tau == 0.0)


# ============================================================================ determinism
DET_CONFIG = {
    "name": "determinism",
    "arm": {"joints": 4},
    "sim": {"t_final": 0.0252, "dt_plant": 1e-4, "control_period": 2e-4, "log_period": 3e-4,
            "q0": [0.0, 0.1, -0.1, 0.0], "seed": 3},
    "reference": {"final": [1.0, -1.0, 1.0, 1.0]},
    "controller": {"kind": "fitsmc"},
    "observer": {"kind": "red"},
    "estimator": {"kind": "lugre_observer"},
}

SAVE_SCRIPT = """
import json, sys
from fitsmc.build import build
from fitsmc.config import parse_config
import fitsmc._jit
build(parse_config(json.loads(sys.argv[1]))).simulate().save_npz(sys.argv[2])
print(json.dumps({"jit_disabled": fitsmc._jit.JIT_DISABLED,
                  "run_loop": type(__import__("fitsmc.simulation").simulation.run_loop).__name__}))
"""


def _run_in_subprocess(cfg: dict, out: Path, env_extra=None) -> dict:
    env = dict(os.environ)
    env.update(env_extra or {})
    proc = subprocess.run([PYTHON, "-c", SAVE_SCRIPT, json.dumps(cfg), str(out)], capture_output=True,
                          text=True, env=env, timeout=300, cwd=out.parent)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_same_config_is_bitwise_identical_in_process():
    cfg = parse_config(DET_CONFIG)
    a = build(cfg).simulate()
    b = build(cfg).simulate()
    assert a.success, a.message
    assert_bitwise_equal(a, b)
    assert a.meta["config_hash"] == b.meta["config_hash"]


def test_chunked_run_is_bitwise_identical_to_one_call():
    run = build(parse_config(DET_CONFIG))
    one = run.simulate(chunk_wall_time=math.inf)
    # a tiny wall-time target makes every control update its own kernel call
    chunked = run.simulate(chunk_wall_time=1e-12)
    shown = run.simulate(progress=True)
    assert one.meta["kernel_calls"] == 1
    assert chunked.meta["kernel_calls"] == 126    # control updates: ceil(251 steps / 2)
    assert len(one.time) == 252 // 3 + 1
    assert_bitwise_equal(one, chunked)
    assert_bitwise_equal(one, shown)


def test_same_config_is_bitwise_identical_in_another_process(tmp_path):
    info = _run_in_subprocess(DET_CONFIG, tmp_path / "other.npz")
    assert info["jit_disabled"] is False
    here = build(parse_config(DET_CONFIG)).simulate()
    other = SimResult.load_npz(tmp_path / "other.npz")
    assert_bitwise_equal(here, other)
    assert other.meta["config_hash"] == here.meta["config_hash"]


# ============================================================================ NUMBA_DISABLE_JIT
@pytest.mark.parametrize("blocks", [
    {"controller": {"kind": "ctc"}, "observer": {"kind": "true_state"}, "estimator": {"kind": "none"}},
    {"controller": {"kind": "fitsmc"}, "observer": {"kind": "red"}, "estimator": {"kind": "lugre_observer"}},
], ids=["ctc+true_state", "fitsmc+red+lugre_observer"])
def test_numba_disable_jit_matches_the_jitted_loop(tmp_path, blocks):
    cfg = {"arm": {"joints": 4}, "sim": {"t_final": 0.005, "dt_plant": 1e-4},
           "reference": {"final": [1.0, -1.0, 1.0, 1.0]}, **blocks}
    info = _run_in_subprocess(cfg, tmp_path / "nojit.npz", {"NUMBA_DISABLE_JIT": "1"})
    # the loop really ran as Python
    assert info == {"jit_disabled": True, "run_loop": "function"}
    py = SimResult.load_npz(tmp_path / "nojit.npz")
    jit = build(parse_config(cfg)).simulate()
    assert py.success and jit.success
    a, b = all_arrays(py), all_arrays(jit)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].shape == b[k].shape, k
        assert max_scaled_error(a[k], b[k]) <= 1e-12, k


# ============================================================================ failures
DIVERGED_MSG = re.compile(r"^diverged at plant step (\d+) \(t = ([0-9.e+-]+) s\), joint (\d+) \((\w+)\): ")


def test_divergence_returns_status_and_finite_prefix(arm4):
    res = ctc_run(arm4, omega=1500.0, zeta=0.05, q_final=0.1, t_final=1.0, dt_plant=1e-3, throw=False)
    assert res.status == "diverged" and not res.success
    m = DIVERGED_MSG.match(res.message)
    assert m, res.message
    step, t, joint, name = int(m[1]), float(m[2]), int(m[3]), m[4]
    assert 2 <= step < 100                        # measured: step 8
    assert t == pytest.approx(step * 1e-3) and name == arm4.joint_names[joint]
    assert "state became non-finite or exceeded 1e10" in res.message
    assert res.meta["plant_steps"] == step
    # the prefix: samples at steps 0 .. step-1, every one finite
    assert len(res.time) == step
    np.testing.assert_allclose(res.time, np.arange(step) * 1e-3, rtol=0, atol=1e-15)
    for k, v in all_arrays(res).items():
        assert np.all(np.isfinite(v)), k

    with pytest.raises(SimulationError) as ei:
        ctc_run(arm4, omega=1500.0, zeta=0.05, q_final=0.1, t_final=1.0, dt_plant=1e-3)
    assert str(ei.value) == res.message
    assert ei.value.result.status == "diverged"
    assert_bitwise_equal(ei.value.result, res)


def test_huge_initial_velocity_diverges_and_names_the_joint(arm4):
    res = simulate(arm4, LuGre(4, enabled=False), reference=Step(4, 0.0, 0.0), controller=ZeroTorque(4),
                   t_final=1.0, dt_plant=1e-3, qd0=[0.0, 0.0, 3e6, 0.0], throw=False)
    assert res.status == "diverged"
    m = DIVERGED_MSG.match(res.message)
    assert m and int(m[1]) == res.meta["plant_steps"] == len(res.time), res.message
    assert len(res.time) >= 1 and np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.qd))


def test_unstable_gains_stop_early_instead_of_running_the_horizon(arm4):
    """omega = 1e5 (the largest accepted) at dt = 1 ms: the run stops at the first step, not after 100 s of NaNs."""
    t0 = time.perf_counter()
    res = ctc_run(arm4, omega=1e5, t_final=100.0, dt_plant=1e-3, throw=False)
    assert time.perf_counter() - t0 < 5.0
    assert res.status == "diverged", res.message
    assert res.meta["plant_steps"] < 10 and len(res.time) >= 1
    assert np.all(np.isfinite(res.q))


def test_block_error_names_the_controller(arm4):
    kw = dict(reference=Step(4, 0.0, 0.0), controller=FailingController(4, t_fail=0.0025),
              t_final=0.01, dt_plant=1e-4, control_period=5e-4)
    res = simulate(arm4, LuGre(4), throw=False, **kw)
    assert res.status == "block error" and not res.success
    assert res.message.startswith("controller block 'failing' returned error code 7 at plant step 25 (t = 0.0025 s)")
    assert "deliberate test failure" in res.message
    assert len(res.time) == 5 and res.time[-1] == pytest.approx(0.002)
    with pytest.raises(SimulationError, match="controller block 'failing'") as ei:
        simulate(arm4, LuGre(4), **kw)
    assert ei.value.result.status == "block error"


# ============================================================================ validation
@pytest.mark.parametrize("kw, match", [
    (dict(control_period=1.5e-4), r"sim\.control_period must be a positive integer multiple of sim\.dt_plant"),
    (dict(log_period=2.5e-4), r"sim\.log_period must be a positive integer multiple"),
    (dict(q0=np.zeros(5)), r"^q0 must have length 4, got 5$"),
    (dict(qd0=[0.0, np.nan, 0.0, 0.0]), r"^qd0 must be finite"),
    (dict(q0=[0.0, np.nan, 0.0, 0.0]), r"^q0 must be finite"),
    (dict(z0=[0.0, 0.0, 1e-2, 0.0]), r"z0 must satisfy \|z0\| <= tau_static/sigma0"),
    (dict(t_final=-1.0), r"sim\.t_final must be a finite number > 0, got -1\.0"),
    (dict(t_final=float("nan")), r"sim\.t_final must be a finite number > 0"),
    (dict(dt_plant=0.0), r"sim\.dt_plant must be a finite number > 0"),
    (dict(dt_plant=5e-324), r"sim\.t_final / sim\.dt_plant = inf steps is beyond the 2e9 limit"),
    (dict(t_final=1e6), r"beyond the 2e9 limit"),
])
def test_simulate_validates_arguments(arm4, kw, match):
    args = dict(t_final=0.01, dt_plant=1e-4)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        ctc_run(arm4, **args)


def test_simulate_rejects_mismatched_friction_and_blocks(arm4, arm5):
    with pytest.raises(ValueError, match="^friction has 5 joints but the arm has 4$"):
        ctc_run(arm4, LuGre(5))
    with pytest.raises(ValueError, match="controller 'ctc' is built for 5 joints, the arm has 4"):
        simulate(arm4, LuGre(4), reference=Step(4, 0.0, 1.0), controller=ComputedTorque(arm5),
                 t_final=0.01, dt_plant=1e-4)
    with pytest.raises(TypeError, match="observer must be a observer block, got ComputedTorque"):
        simulate(arm4, LuGre(4), reference=Step(4, 0.0, 1.0), controller=ComputedTorque(arm4),
                 observer=ComputedTorque(arm4), t_final=0.01, dt_plant=1e-4)


# ============================================================================ result I/O
@pytest.fixture(scope="module")
def small_result():
    return build(parse_config({**DET_CONFIG, "sim": {**DET_CONFIG["sim"], "t_final": 0.0048}})).simulate()


def test_npz_round_trip(small_result, tmp_path):
    p = small_result.save_npz(tmp_path / "r.npz")
    back = SimResult.load_npz(p)
    assert_bitwise_equal(small_result, back)
    assert list(back.signals) == list(small_result.signals) == ["s", "e", "e_dot", "integral", "tau_command"]
    assert back.joint_names == small_result.joint_names
    assert back.message == small_result.message
    assert back.config == small_result.config == config_to_dict(parse_config(back.config))
    assert back.meta == json.loads(json.dumps(small_result.meta))
    # readable without pickle by plain NumPy
    with np.load(p, allow_pickle=False) as d:
        assert "header" in d.files and "signal__s" in d.files


def test_csv_has_units_and_one_row_per_sample(small_result, tmp_path):
    p = small_result.save_csv(tmp_path / "r.csv")
    lines = p.read_text().splitlines()
    header = lines[0].split(",")
    n, k = small_result.n, len(small_result.time)
    n_cols = 1 + 12 * n + len(small_result.signals) * n
    assert len(header) == n_cols and len(lines) == k + 1
    assert header[0] == "time [s]"
    assert header[1] == "q.waist [rad]"
    assert "qd.shoulder [rad/s]" in header and "tau.elbow [Nm]" in header
    assert "qdd_ref.wrist_pitch [rad/s2]" in header and "friction_hat.waist [Nm]" in header
    assert "signal.s.waist" in header
    table = np.loadtxt(p, delimiter=",", skiprows=1)
    assert table.shape == (k, n_cols)
    np.testing.assert_allclose(table[:, 0], small_result.time, rtol=1e-9, atol=1e-15)
    j = header.index("qd.shoulder [rad/s]")
    np.testing.assert_allclose(table[:, j], small_result.qd[:, 1], rtol=1e-9, atol=1e-12)


class _Payload:
    """Unpickling this creates ``marker``: proof that a loader executed pickle."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_load_npz_refuses_object_arrays(small_result, tmp_path):
    marker = tmp_path / "pwned"
    arrays = {k: np.asarray(getattr(small_result, k)) for k in SimResult.ARRAYS}
    np.savez(tmp_path / "obj.npz", header=np.array([_Payload(marker)], dtype=object), **arrays)
    with pytest.raises(ValueError, match="refused, it holds object/pickled data"):
        SimResult.load_npz(tmp_path / "obj.npz")
    assert not marker.exists()


def test_load_npz_refuses_a_renamed_pickle(tmp_path):
    marker = tmp_path / "pwned"
    p = tmp_path / "fake.npz"
    p.write_bytes(pickle.dumps({"header": _Payload(marker)}))
    with pytest.raises(ValueError, match="not an .npz archive"):
        SimResult.load_npz(p)
    assert not marker.exists()


def test_load_npz_refuses_foreign_npz(small_result, tmp_path):
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="missing keys"):
        SimResult.load_npz(tmp_path / "other.npz")
    arrays = {k: np.asarray(getattr(small_result, k)) for k in SimResult.ARRAYS}
    np.savez(tmp_path / "fmt.npz", header=np.array(json.dumps({"format": "something-else"})), **arrays)
    with pytest.raises(ValueError, match="not a fitsmc result file"):
        SimResult.load_npz(tmp_path / "fmt.npz")
    with pytest.raises(ValueError, match="no such file"):
        SimResult.load_npz(tmp_path / "missing.npz")


# ============================================================================ logging, metadata
def test_log_decimation_gives_the_grid_and_ends_at_t_final(arm4):
    dt = 1e-4
    res = ctc_run(arm4, t_final=0.01, dt_plant=dt, control_period=2 * dt, log_period=10 * dt)
    assert len(res.time) == 11
    np.testing.assert_array_equal(res.time, np.arange(11) * 10 * dt)
    assert res.time[-1] == pytest.approx(0.01, rel=1e-12)
    assert res.meta["plant_steps"] == 100
    # the last sample is the state after the last step: same as a run logging every step
    full = ctc_run(arm4, t_final=0.01, dt_plant=dt, control_period=2 * dt, log_period=dt)
    assert len(full.time) == 101
    assert full.q[::10].tobytes() == res.q.tobytes()
    assert full.tau[::10].tobytes() == res.tau.tobytes()


def test_results_record_versions_hash_and_seed():
    cfg = parse_config({**DET_CONFIG, "sim": {**DET_CONFIG["sim"], "t_final": 0.0024, "seed": 1234}})
    res = build(cfg).simulate()
    m = res.meta
    assert m["fitsmc"] == fitsmc.__version__
    assert m["numpy"] == np.__version__
    assert m["numba"] == numba.__version__
    assert m["seed"] == 1234
    assert m["config_hash"] == config_hash(config_to_dict(cfg))
    assert len(m["config_hash"]) == 16 and int(m["config_hash"], 16) >= 0
    other = build(parse_config({**DET_CONFIG, "sim": {**DET_CONFIG["sim"], "t_final": 0.0024, "seed": 1235}}))
    assert other.simulate().meta["config_hash"] != m["config_hash"]
    assert res.config == config_to_dict(cfg)
    assert m["blocks"]["controller"]["name"] == "fitsmc" and m["blocks"]["observer"]["name"] == "red"
    assert m["reads_truth"] == []
    json.dumps(m, allow_nan=False)


def test_result_names_stay_importable_from_simulation():
    # the result object, its I/O and the JSON helpers moved to fitsmc.result; old imports work
    from fitsmc import loop, result, simulation

    for name in ("SimResult", "RunStatus", "SanityCheck", "sanity_checks", "to_jsonable", "config_hash",
                 "environment_meta", "STATUS_NAMES", "RANGE_MARGIN"):
        assert getattr(simulation, name) is getattr(result, name), name
    for name in ("run_loop", "DIVERGENCE_LIMIT", "_check_state", "_log_sample"):
        assert getattr(simulation, name) is getattr(loop, name), name
    assert loop.STATUS_BLOCK_ERROR == result.RunStatus.BLOCK_ERROR.code


def test_loop_front_and_result_modules_stay_small():
    # split by reason to change (issue 10): kernel, front, result + I/O, control update, deploy
    from fitsmc import control, deploy, loop, result, simulation

    for mod in (control, deploy, loop, result, simulation):
        lines = Path(mod.__file__).read_text(encoding="utf-8").count("\n")
        assert lines <= 500, f"{mod.__name__} has {lines} lines"


def test_the_log_is_one_allocation_of_c_contiguous_zeroed_series():
    # one buffer gets NumPy's huge pages (above 4 MB); separate arrays took a page fault per 4 kB
    # in the loop's first writes.  The loop is compiled for C-contiguous series, as before
    from fitsmc.loop import Log, make_log

    log = make_log(7, 3, 2)
    shapes = {"time": (7,), "ref": (7, 3, 3), "obs": (7, 2, 3), "sig": (7, 2, 3)}
    base = log.time.base
    assert base is not None and base.size == sum(a.size for a in log)
    for f, a in zip(Log._fields, log):
        assert a.shape == shapes.get(f, (7, 3)) and a.flags.c_contiguous and a.dtype == np.float64, f
        assert a.base is base and not a.any(), f
    starts = sorted(a.__array_interface__["data"][0] for a in log)
    assert len(set(starts)) == len(starts)        # no two series overlap at their start
    assert make_log(0, 2, 0).sig.shape == (0, 1, 2)



def test_every_value_a_result_holds_was_written_by_the_loop(monkeypatch, arm4):
    """A NaN-filled log shows any sample, row or series that a result exposes and the loop did not
    write (a zeroed one would pass it off as zeros): finished, decimated with the final sample,
    diverged and stopped by a block error; the paper stack, configs/realistic.toml, a controller
    without signals.  (Exposing one sample past the last written fails it.)"""
    import fitsmc.simulation as S
    from fitsmc import config as C
    from fitsmc.loop import make_log
    from fitsmc.paper import paper_config_path

    monkeypatch.setattr(S, "make_log", lambda k, n, m: make_log(k, n, m, fill=np.nan))
    runs = [ctc_run(arm4, t_final=0.0099, log_period=3e-4),                 # decimated, final sample
            ctc_run(arm4, omega=1500.0, zeta=0.05, q_final=0.1, t_final=1.0, dt_plant=1e-3, throw=False),
            simulate(arm4, LuGre(4), reference=Step(4, 0.0, 0.5), controller=ZeroTorque(4), t_final=0.005,
                     dt_plant=1e-4),
            simulate(arm4, LuGre(4), reference=Step(4, 0.0, 0.0), controller=FailingController(4, t_fail=0.0025),
                     t_final=0.01, dt_plant=1e-4, throw=False)]
    for path in (paper_config_path(), Path(fitsmc.__file__).parent / "configs" / "realistic.toml"):
        d = config_to_dict(C.load_config(path))
        d["sim"]["t_final"] = 0.02
        runs.append(build(parse_config(d, source=str(path))).simulate())
    assert [r.status for r in runs][:4] == ["ok", "diverged", "ok", "block error"]
    for r in runs:
        assert len(r.time) > 0
        for k, v in all_arrays(r).items():
            assert not np.any(np.isnan(v)), (r.config.get("name"), r.status, k)


# the built-in ideal blocks' kernels behind steps of their own: called through their pointers


@component(REFERENCE_SIG)
def _step_own(p, t, out):
    return _step_k(p, t, out)


@component(SENSOR_SIG)
def _enc_own(p, st, t, truth, q_meas):
    return _enc_k(p, st, t, truth, q_meas)


@component(OBSERVER_SIG)
def _true_own(p, st, t, q_meas, truth, est):
    return _true_k(p, st, t, q_meas, truth, est)


@component(ESTIMATOR_SIG)
def _none_own(p, st, t, q_meas, est, fb, truth, tf_hat):
    return _none_k(p, st, t, q_meas, est, fb, truth, tf_hat)


@component(ACTUATOR_SIG)
def _act_own(p, st, t, tau_cmd, tau):
    return _act_k(p, st, t, tau_cmd, tau)


def test_the_ideal_blocks_inline_give_the_numbers_of_their_steps_through_pointers():
    # the loop runs the built-in ideal blocks' kernels inline (fitsmc.control.INLINE); the same
    # kernels behind steps of their own go through the function pointers: the same run, bitwise
    from fitsmc.control import inline_codes

    own = [type(f"Own{c.__name__}", (c,), {"step": s}) for c, s in
           ((Step, _step_own), (IdealEncoder, _enc_own), (TrueState, _true_own), (NoCompensation, _none_own),
            (IdealActuator, _act_own))]
    arm = fitsmc.ed7220c(joints=4)
    ctl = fitsmc.controller.FITSMC(arm, feedback="none")
    q_f = [0.4, -0.3, 0.2, 0.5]
    builtin = dict(reference=Step(4, 0.0, q_f), sensor=IdealEncoder(4), observer=TrueState(4),
                   estimator=NoCompensation(4), actuator=IdealActuator(4))
    mine = dict(reference=own[0](4, 0.0, q_f), sensor=own[1](4), observer=own[2](4), estimator=own[3](4),
                actuator=own[4](4))
    order = ("reference", "sensor", "observer", "estimator", "actuator")
    assert inline_codes([builtin[k] for k in order[:4]] + [ctl, builtin["actuator"]]).tolist() == [1, 1, 1, 1, 0, 1]
    assert not inline_codes([mine[k] for k in order[:4]] + [ctl, mine["actuator"]]).any()
    runs = [simulate(arm, fitsmc.friction.LuGre(4), controller=ctl, t_final=0.05, dt_plant=1e-4, **b)
            for b in (builtin, mine)]
    for key in SimResult.ARRAYS:
        np.testing.assert_array_equal(getattr(runs[0], key), getattr(runs[1], key), err_msg=key)
    assert runs[0].status == runs[1].status == "ok"


def _loop_args(status, iconf):
    # run_loop's arguments for one control update of a 2-joint arm with the default blocks
    from fitsmc.control import make_bus
    from fitsmc.loop import DIVERGENCE_LIMIT, joint_count, make_log
    from fitsmc.plant import kernel_model, make_plant_work

    arm = fitsmc.ed7220c(joints=2)
    fr = LuGre(2)
    blocks = (Step(2, 0.0, 0.1), IdealEncoder(2), TrueState(2), NoCompensation(2), ComputedTorque(arm),
              IdealActuator(2))
    q = np.zeros(2)
    k = len(blocks[4].signal_names)
    return (kernel_model(arm.model), kernel_model(fr.model), make_plant_work(2, None), q, q.copy(), q.copy(),
            tuple(b.step for b in blocks), tuple(np.ascontiguousarray(b.params(), dtype=np.float64) for b in blocks),
            tuple(np.ascontiguousarray(b.initial_state(q.copy(), 0.0), dtype=np.float64) for b in blocks),
            make_bus(2, k), iconf, np.array([1e-4, 0.0, DIVERGENCE_LIMIT]), make_log(4, 2, k), status, joint_count(2))


def test_the_loop_refuses_status_and_iconf_vectors_of_the_old_layout():
    # run_loop (exported by fitsmc.simulation) writes status[ST_FINITE] and reads the six inline
    # codes at iconf[ICONF_INLINE:]; numba checks no bounds, so vectors of the layouts before
    # them (6 and 5 entries) were written and read past their ends.  Views of longer buffers
    # here, so that an unchecked loop writes into the sentinel instead of the heap
    from fitsmc.loop import ICONF_INLINE, ICONF_SIZE, STATUS_SIZE, run_loop

    good_iconf = np.array([1, 1, 1, 0, 1, 0, 0, 0, 0, 0, 0], dtype=np.int64)
    assert good_iconf.size == ICONF_SIZE == ICONF_INLINE + len(fitsmc.blocks.BLOCK_ORDER)
    assert run_loop(*_loop_args(np.zeros(STATUS_SIZE, dtype=np.int64), good_iconf)) == 0
    buf = np.full(STATUS_SIZE + 1, -7, dtype=np.int64)
    buf[:STATUS_SIZE - 1] = 0
    with pytest.raises(ValueError, match=rf"^run_loop: status must have STATUS_SIZE = {STATUS_SIZE} entries"):
        run_loop(*_loop_args(buf[:STATUS_SIZE - 1], good_iconf))
    assert buf[STATUS_SIZE - 1] == -7
    ibuf = np.zeros(ICONF_SIZE, dtype=np.int64)
    ibuf[:5] = [1, 1, 1, 0, 1]
    with pytest.raises(ValueError, match=rf"^run_loop: iconf must have ICONF_INLINE \+ len\(BLOCK_ORDER\) = {ICONF_SIZE} entries"):
        run_loop(*_loop_args(np.zeros(STATUS_SIZE, dtype=np.int64), ibuf[:ICONF_INLINE]))


def test_import_to_first_simulate_loads_no_scipy_integrate_or_optimize():
    """scipy.integrate and scipy.optimize are imported where they are used (the metrics'
    integrals, the network's training): as module-level imports they were 0.2-0.3 s of every
    process's time to a first result (issue 14)."""
    code = ("import sys, fitsmc, fitsmc.simulation, fitsmc.build, fitsmc.cli; "
            "print([m for m in ('scipy.integrate', 'scipy.optimize') if m in sys.modules])")
    out = subprocess.run([PYTHON, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout

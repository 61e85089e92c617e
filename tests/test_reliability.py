"""Reliability guarantees that cut across modules (docs/reliability.md lists them all).

* Divergence: a NaN injected at step k, a state beyond 1e10 without any NaN, and unstable
  gains all stop the run with ``status == "diverged"`` at the right step, time and joint, keep
  the finite prefix, and do so quickly.
* Determinism: a batch run serially and in two spawned worker processes gives bitwise-equal
  arrays; no kernel is compiled with fastmath; NaN propagates through the kernels.
* Safe I/O: no pickle, joblib, eval/exec or ``allow_pickle=True`` in the package source, every
  ``np.load`` passes ``allow_pickle=False``, crafted pickles are never executed, and
  ``fitsmc reproduce`` writes only under ``--out``.
* JIT parity: the paper's stack (RED + FFNN + FIT-SMC) gives the same arrays with
  ``NUMBA_DISABLE_JIT=1`` to 1e-12.
"""

from __future__ import annotations

import ast
import json
import multiprocessing
import os
import pickle
import re
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import fitsmc
from fitsmc._jit import component
from fitsmc.arm import dynamics as dyn
from fitsmc.blocks import CONTROLLER_SIG, Block
from fitsmc.controller import FITSMC
from fitsmc.estimator import FrictionNN
from fitsmc.estimator.nn import packed_layout, packed_size
from fitsmc.friction import LuGre, lugre_step
from fitsmc.reference import Quintic, Step
from fitsmc.simulation import SimResult, SimulationError, simulate

try:
    import reliability_batch as batch
except ImportError:  # tests/ importable as a package
    from tests import reliability_batch as batch

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "fitsmc"
HERE = Path(__file__).resolve().parent
DIVERGED = re.compile(r"^diverged at plant step (\d+) \(t = ([0-9.e+-]+) s\), joint (\d+) \((\w+)\): (.*)$")


# ============================================================================ divergence
@component(CONTROLLER_SIG)
def _nan_after_c(p, s, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    # zero torque, then NaN on joint p[1] from t >= p[0]
    for i in range(tau.shape[0]):
        tau[i] = 0.0
        fb[i] = 0.0
    if t >= p[0]:
        tau[int(p[1])] = np.nan
    return 0


class NaNTorque(Block):
    """Zero torque until ``t_nan``, then NaN on ``joint``: a NaN injected into the plant at a known step."""

    kind = "controller"
    name = "nan_torque"
    step = _nan_after_c

    def __init__(self, n, t_nan, joint):
        self.n, self.t_nan, self.joint = int(n), float(t_nan), int(joint)

    def params(self):
        return np.array([self.t_nan, float(self.joint)])

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)


@pytest.fixture(scope="module")
def arm4():
    return fitsmc.ed7220c(joints=4)


def test_nan_injected_at_step_k_stops_the_run_at_step_k_plus_1(arm4):
    dt, k = 1e-4, 37
    kw = dict(reference=Step(4, 0.0, 0.0), controller=NaNTorque(4, t_nan=(k - 0.5) * dt, joint=2),
              t_final=0.01, dt_plant=dt)
    res = simulate(arm4, LuGre(4), throw=False, **kw)
    assert res.status == "diverged" and not res.success
    m = DIVERGED.match(res.message)
    assert m, res.message
    step, t, joint, name, what = int(m[1]), float(m[2]), int(m[3]), m[4], m[5]
    # the NaN torque acts over plant step k; the state after it (step k + 1) is the first bad one
    assert step == k + 1 == res.meta["plant_steps"]
    assert t == pytest.approx((k + 1) * dt, rel=1e-12)
    assert name == arm4.joint_names[joint]
    assert what.startswith("state became non-finite or exceeded 1e10; q = nan")
    # the prefix: samples 0..k, the state finite throughout, the cause (NaN torque) logged last
    assert len(res.time) == k + 1
    for key in ("q", "qd", "z", "friction", "q_ref", "q_meas", "q_hat", "qd_hat"):
        assert np.all(np.isfinite(getattr(res, key))), key
    assert np.all(np.isfinite(res.tau[:-1])) and np.isnan(res.tau[-1, 2])
    with pytest.raises(SimulationError) as ei:
        simulate(arm4, LuGre(4), **kw)
    assert str(ei.value) == res.message and ei.value.result.status == "diverged"


def test_a_state_beyond_1e10_without_nan_is_divergence():
    """1-DoF waist spinning freely: q = qd0 t crosses 1e10 at a known step, with no NaN anywhere."""
    arm1 = fitsmc.ed7220c(joints=1)            # vertical axis: no gravity torque, constant M
    res = simulate(arm1, LuGre(1, enabled=False), reference=Step(1, 0.0, 0.0), controller=NaNTorque(1, 1e300, 0),
                   t_final=10.0, dt_plant=1.0, qd0=[4e9], throw=False)
    m = DIVERGED.match(res.message)
    assert res.status == "diverged" and m, res.message
    # q = 4e9, 8e9, 1.2e10: the third step crosses the limit
    assert (int(m[1]), float(m[2]), int(m[3]), m[4]) == (3, 3.0, 0, "waist")
    assert "q = 1.2e+10 rad, qd = 4e+09 rad/s" in res.message
    # (the cancelling centrifugal terms of ~1e19 N m leave a rounding torque: 1e-8 relative)
    np.testing.assert_allclose(res.q[:, 0], [0.0, 4e9, 8e9], rtol=1e-7)
    assert np.all(np.abs(res.q) <= 1e10)


@pytest.mark.parametrize("gains", [dict(reaching_linear=1e5), dict(alpha=1e5, reaching_linear=1e5), dict(beta=1e8)],
                         ids=["reaching_linear=1e5", "alpha=1e5", "beta=1e8"])
def test_unstable_fitsmc_gains_stop_early_instead_of_running_the_horizon(arm4, gains):
    t0 = time.perf_counter()
    res = simulate(arm4, LuGre(4), reference=Step(4, 0.0, 0.5), controller=FITSMC(arm4, **gains),
                   t_final=100.0, dt_plant=1e-3, throw=False)
    wall = time.perf_counter() - t0
    assert res.status in ("diverged", "block error"), res.message
    assert res.meta["plant_steps"] < 1000 and wall < 10.0, (res.meta["plant_steps"], wall)
    assert re.search(r"at plant step \d+ \(t = [0-9.e+-]+ s\)", res.message), res.message
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.qd))


def test_a_degenerate_block_input_never_yields_a_silent_ok(arm4):
    """A quintic move of 1e-300 s (valid: > 0) used to raise ZeroDivisionError inside the reference
    cfunc, which numba swallows ('Exception ignored'): the reference stayed 0 and the run said ok.
    Now it divides by T twice (inf mid-move, which the controller's finiteness check would stop;
    at these sample times the move is already over).  An exception swallowed in a block is a
    failure here either way."""
    swallowed = []
    hook = sys.unraisablehook
    sys.unraisablehook = lambda u: swallowed.append(u.exc_value)
    try:
        res = simulate(arm4, LuGre(4), reference=Quintic(4, 0.0, 1.0, duration=1e-300),
                       controller=FITSMC(arm4), t_final=0.001, dt_plant=1e-4, throw=False)
    except ValueError:
        return                                   # refusing the duration would be a fix too
    finally:
        sys.unraisablehook = hook
    assert swallowed == []
    # the move is over before the second sample: a step to 1 from then on (or a failure status)
    assert not res.success or np.all(res.q_ref[1:] == 1.0), (res.status, res.q_ref[:3])


@component(CONTROLLER_SIG)
def _bad_signal_c(p, s, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    # zero torque throughout; the logged signal row 0 of joint p[1] is p[2] (NaN, +-inf) at
    # t in [p[0], p[3]) and 0 otherwise: a non-finite logged value that never reaches the state
    for i in range(tau.shape[0]):
        tau[i] = 0.0
        fb[i] = 0.0
        sig[0, i] = 0.0
    if p[0] <= t < p[3]:
        sig[0, int(p[1])] = p[2]
    return 0


class BadSignal(Block):
    kind = "controller"
    name = "bad_signal"
    step = _bad_signal_c
    signal_names = ("s",)

    def __init__(self, n, t_bad, joint, value, t_end=np.inf):
        self.n, self.vals = int(n), np.array([t_bad, float(joint), value, t_end])

    def params(self):
        return self.vals.copy()

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("chunk", [np.inf, 1e-9])
def test_a_non_finite_logged_signal_makes_the_run_suspect_even_when_it_is_gone_later(arm4, value, chunk):
    # the loop checks every logged value as it writes it (status[ST_FINITE]) and the sanity check
    # skips its NumPy scan only when that check passed: a bad value in one early sample, in the
    # first of many kernel calls (chunk 1e-9 s: one update per call after the first), is found
    dt = 1e-4
    kw = dict(reference=Step(4, 0.0, 0.0), controller=BadSignal(4, 3.5 * dt, 1, value, t_end=4.5 * dt),
              t_final=0.01, dt_plant=dt, chunk_wall_time=chunk)
    res = simulate(arm4, LuGre(4), throw=False, **kw)
    assert res.status == "suspect" and res.meta["plant_steps"] == 100
    fails = res.meta["sanity"]
    assert [f["check"] for f in fails] == ["non_finite"]
    assert fails[0]["message"] == (f"non_finite: logged signal s is not finite from t = {4 * dt:.6g} s on "
                                   f"{arm4.joint_names[1]}")
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))


def test_the_sanity_checks_of_a_run_equal_the_full_numpy_scan(arm4):
    # the skipped scan changes no verdict: a finished run's checks against the full pass
    from fitsmc.result import sanity_checks

    kw = dict(reference=Step(4, 0.0, 0.3), controller=FITSMC(fitsmc.ed7220c(joints=4)), t_final=0.05, dt_plant=1e-4)
    for res in (simulate(arm4, LuGre(4), **kw),
                simulate(arm4, LuGre(4), throw=False, **{**kw, "controller": BadSignal(4, 0.0, 0, np.nan)})):
        assert res.meta["sanity"] == sanity_checks(res, arm4)


# ============================================================================ determinism
BATCH_BASE = {
    "arm": {"joints": 4},
    "sim": {"t_final": 0.01, "dt_plant": 1e-4, "control_period": 2e-4, "log_period": 5e-4},
    "controller": {"kind": "fitsmc"},
    "observer": {"kind": "red"},
    "estimator": {"kind": "lugre_observer"},
}


def _batch_configs():
    out = []
    for i in range(6):
        cfg = json.loads(json.dumps(BATCH_BASE))
        cfg["name"] = f"batch-{i}"
        cfg["sim"]["seed"] = 100 + i
        cfg["sim"]["q0"] = [0.01 * i, -0.02 * i, 0.0, 0.01]
        cfg["reference"] = {"final": [1.0, -1.0, 0.5 + 0.1 * i, 1.0]}
        if i % 2:
            # the seed matters: a noisy, quantised encoder draws from default_rng(sim.seed)
            cfg["sensor"] = {"kind": "encoder", "noise_std": 1e-4, "counts_per_rev": 4096.0}
        out.append(cfg)
    return out


def test_serial_and_parallel_batches_are_bitwise_equal():
    configs = _batch_configs()
    serial = [batch.run(c) for c in configs]
    # spawned workers: fresh interpreters, so this is also a cross-process determinism check
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as ex:
        parallel = list(ex.map(batch.run, configs))
    assert parallel == serial
    assert all(r["status"] == "ok" and r["samples"] == 21 for r in serial), serial
    assert [r["seed"] for r in serial] == [100 + i for i in range(6)]
    assert len({r["sha256"] for r in serial}) == len({r["config_hash"] for r in serial}) == 6
    # and the same config twice in one process is the same digest
    assert batch.run(configs[1]) == serial[1]


def test_montecarlo_runs_are_bitwise_equal_serially_and_in_worker_processes():
    """fitsmc.montecarlo's unit of work, run_one(base, i, seed), in this process and in 2 spawned workers.

    (tests/test_montecarlo.py::test_same_records_in_process_in_local_processes_and_on_dask checks
    the whole run_montecarlo driver the same way.)"""
    mc = pytest.importorskip("fitsmc.montecarlo")
    from fitsmc.config import config_to_dict, parse_config

    cfg = parse_config({**BATCH_BASE, "name": "mc-batch",
                        "sensor": {"kind": "encoder", "noise_std": 1e-4, "counts_per_rev": 4096.0},
                        "montecarlo": {"seed": 7, "controllers": ["ctc", "fitsmc_nocomp"],
                                       "sample": {"nominal.mass_scale": {"dist": "uniform", "low": 0.8, "high": 1.2},
                                                  "sim.q0": {"dist": "normal", "mean": 0.0, "std": 0.05, "per_joint": True}}}})
    base = config_to_dict(cfg)
    args = [(base, i, 7) for i in range(4)]
    serial = [mc.run_one(*a) for a in args]
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as ex:
        parallel = list(ex.map(mc.run_one, *zip(*args)))

    def stable(rec):
        return json.dumps({k: v for k, v in rec.items() if k not in ("wall_time_s", "finished_at", "worker")},
                          sort_keys=True)

    assert [stable(r) for r in parallel] == [stable(r) for r in serial]
    assert all(r["status"] == "ok" for r in serial), [r["message"] for r in serial]
    assert len({json.dumps(r["sample"], sort_keys=True) for r in serial}) == 4        # each run draws its own sample
    assert len({r["noise_seed"] for r in serial}) == 4


def _kernels():
    import importlib
    import pkgutil

    import numba

    out = {}
    for info in pkgutil.walk_packages(fitsmc.__path__, "fitsmc."):
        mod = importlib.import_module(info.name)
        for attr, obj in vars(mod).items():
            if isinstance(obj, numba.core.dispatcher.Dispatcher) and obj.py_func.__module__ == info.name:
                out[f"{info.name}.{attr}"] = obj
    return out


def _calls(tree):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)]


def _sources():
    files = sorted(SRC.rglob("*.py"))
    assert len(files) >= 25, files
    return [(p.relative_to(ROOT), p.read_text(), ast.parse(p.read_text(), filename=str(p))) for p in files]


def test_no_kernel_enables_fastmath():
    """IEEE NaN semantics are what the divergence check relies on (fastmath 'nnan' would break it)."""
    for rel, text, tree in _sources():
        for call in _calls(tree):
            for kw in call.keywords:
                if kw.arg == "fastmath":
                    ok = isinstance(kw.value, ast.Constant) and kw.value.value is False
                    assert ok, f"{rel}:{kw.value.lineno}: fastmath enabled"
        # and no options dict smuggles it in
        assert not re.search(r"""["']fastmath["']\s*[:\]]""", text), rel
    from fitsmc._jit import JIT_DISABLED

    if not JIT_DISABLED:
        kernels = _kernels()
        assert len(kernels) >= 50
        for name, d in kernels.items():
            assert not d.targetoptions.get("fastmath"), name


def test_nan_propagates_through_the_kernels(arm4):
    m = arm4.model
    w = dyn.make_work(4)
    qdd = np.zeros(4)
    nan1 = np.array([0.0, np.nan, 0.0, 0.0])
    z4 = np.zeros(4)
    # NaN velocity or torque: every acceleration is NaN (the solve couples the joints), status 0
    assert dyn.forward_dynamics(m, w, z4, nan1, z4, qdd) == 0 and np.all(np.isnan(qdd))
    assert dyn.forward_dynamics(m, w, z4, z4, nan1, qdd) == 0 and np.all(np.isnan(qdd))
    # NaN position: M is NaN, so the Cholesky test "s > 0" fails and the status says so
    assert dyn.forward_dynamics(m, w, nan1, z4, z4, qdd) == 1
    tau = np.zeros(4)
    dyn.forward_kinematics(m, w, nan1)
    dyn.rnea(m, w, z4, z4, 1.0, tau, True)
    assert np.isnan(tau).any()
    f = LuGre(1)
    zn, zm, zd = np.zeros(1), np.zeros(1), np.zeros(1)
    lugre_step(f.model, np.array([np.nan]), np.zeros(1), 1e-4, zn, zm, zd)
    assert np.isnan(zn[0]) and np.isnan(zm[0]) and np.isnan(zd[0])
    # and the loop turns it into a status, not garbage (test above, and here at step 0)
    res = simulate(arm4, LuGre(4), reference=Step(4, 0.0, 0.0), controller=NaNTorque(4, 0.0, 0),
                   t_final=0.001, dt_plant=1e-4, throw=False)
    assert res.status == "diverged" and res.message.startswith("diverged at plant step 1 ")


# ============================================================================ safe I/O
FORBIDDEN_MODULES = {"pickle", "cPickle", "_pickle", "joblib", "dill", "cloudpickle", "shelve", "marshal"}


def test_package_source_has_no_pickle_joblib_eval_exec_or_allow_pickle():
    hits = []
    for rel, text, tree in _sources():
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                hits += [f"{rel}:{node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] in FORBIDDEN_MODULES]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in FORBIDDEN_MODULES:
                hits.append(f"{rel}:{node.lineno}: from {node.module} import")
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in FORBIDDEN_MODULES:
                hits.append(f"{rel}:{node.lineno}: {node.value.id}.{node.attr}")
            elif isinstance(node, ast.Call):
                f = node.func
                if isinstance(f, ast.Name) and f.id in ("eval", "exec", "__import__"):
                    hits.append(f"{rel}:{node.lineno}: {f.id}()")
                if isinstance(f, ast.Attribute) and f.attr in ("load", "unsafe_load") and isinstance(f.value, ast.Name) \
                        and f.value.id == "yaml":
                    hits.append(f"{rel}:{node.lineno}: yaml.{f.attr}()")
                for kw in node.keywords:
                    if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                        hits.append(f"{rel}:{node.lineno}: allow_pickle={ast.unparse(kw.value)}")
        # the text scan catches what the AST cannot (strings handed to a shell, getattr tricks)
        for pat in (r"\bimport\s+pickle\b", r"\bpickle\.", r"\bjoblib\b", r"allow_pickle\s*=\s*True"):
            for mt in re.finditer(pat, text):
                hits.append(f"{rel}:{text.count(chr(10), 0, mt.start()) + 1}: text {mt.group(0)!r}")
    assert hits == []


def test_every_np_load_in_the_package_passes_allow_pickle_false():
    loads = []
    for rel, _, tree in _sources():
        for call in _calls(tree):
            f = call.func
            if isinstance(f, ast.Attribute) and f.attr == "load" and isinstance(f.value, ast.Name) and f.value.id in ("np", "numpy"):
                kws = {k.arg: k.value for k in call.keywords}
                ok = "allow_pickle" in kws and isinstance(kws["allow_pickle"], ast.Constant) and kws["allow_pickle"].value is False
                loads.append((f"{rel}:{call.lineno}", ok))
    assert all(ok for _, ok in loads), loads
    # every .npz is read by io.load_npz_safe (its own .npy reader: bounded, never unpickles)
    readers = [rel for rel, _, tree in _sources() for call in _calls(tree)
               if getattr(call.func, "id", getattr(call.func, "attr", None)) == "load_npz_safe"]
    assert len(readers) >= 2, readers          # SimResult.load_npz and FrictionNN.load


class _Unpickled:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _tiny_net() -> FrictionNN:
    p = np.random.default_rng(0).uniform(-1.0, 1.0, packed_size(10))
    p[:2] = [10, 3]
    lay = packed_layout(10)
    p[lay["x_min"]] = [-3e-3, -10.0, -10.0]
    p[lay["x_max"]] = [3e-3, 10.0, 10.0]
    return FrictionNN.from_packed(p)


@pytest.mark.parametrize("key", ["meta", "coefs_hidden", "loss"])
def test_frictionnn_load_never_unpickles(tmp_path, key):
    good = _tiny_net().save(tmp_path / "good.npz")
    with np.load(good, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}
    marker = tmp_path / "pwned"
    arrays[key] = np.array([_Unpickled(marker)], dtype=object)
    np.savez(tmp_path / "evil.npz", **arrays)
    with pytest.raises(ValueError, match="FrictionNN.load"):
        FrictionNN.load(tmp_path / "evil.npz")
    assert not marker.exists()
    # a raw pickle renamed .npz is refused before numpy sees it as a pickle
    (tmp_path / "raw.npz").write_bytes(pickle.dumps(_Unpickled(marker)))
    with pytest.raises(ValueError):
        FrictionNN.load(tmp_path / "raw.npz")
    with pytest.raises(ValueError):
        SimResult.load_npz(tmp_path / "raw.npz")
    assert not marker.exists()


def _tiny_paper_config(tmp_path: Path, t_final=0.02) -> Path:
    net = _tiny_net().save(tmp_path / "net.npz")
    text = (ROOT / "configs" / "paper.toml").read_text()
    text, k = re.subn(r"(?m)^t_final = .*$", f"t_final = {t_final}", text)
    assert k == 1
    text, k = re.subn(r"(?m)^(\[estimator\]\n)", rf'\1file = "{net}"\n', text)
    assert k == 1
    p = tmp_path / "tiny-paper.toml"
    p.write_text(text)
    return p


def _listing(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.slow
def test_reproduce_writes_only_under_out(tmp_path, monkeypatch, capsys):
    from fitsmc.cli import main

    cfg_dir = tmp_path / "cfg"
    cfg_dir.mkdir()
    cfg = _tiny_paper_config(cfg_dir)
    before_cfg = _listing(cfg_dir)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["reproduce", "--out", "out", "--config", str(cfg), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "Traceback" not in cap.out + cap.err and cap.err == ""
    new = _listing(work)
    assert {p.split("/")[0] for p in new} == {"out"}, new
    assert {"out/report.md", "out/metrics.json", "out/table3.csv", "out/table4.csv", "out/with_red.npz",
            "out/fig04_step_response.png"} <= new
    assert _listing(cfg_dir) == before_cfg


# ============================================================================ JIT parity
PAPER_SCRIPT = """
import json, sys
from fitsmc.build import build
from fitsmc.config import load_config
import fitsmc._jit
res = build(load_config(sys.argv[1])).simulate()
res.save_npz(sys.argv[2])
print(json.dumps({"jit_disabled": fitsmc._jit.JIT_DISABLED}))
"""


def test_paper_stack_without_jit_matches_the_jitted_loop(tmp_path):
    """RED + FFNN (adapting) + FIT-SMC on the 4-joint arm, 5 ms: plain Python vs numba to 1e-12."""
    from fitsmc.build import build
    from fitsmc.config import load_config

    cfg = _tiny_paper_config(tmp_path, t_final=0.005)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", PAPER_SCRIPT, str(cfg), str(tmp_path / "nojit.npz")],
                          capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"jit_disabled": True}
    py = SimResult.load_npz(tmp_path / "nojit.npz")
    c = load_config(cfg)
    assert (c.controller.kind, c.observer.kind, c.estimator.kind, c.estimator.adapt_rate) == ("fitsmc", "red", "nn", 1e-3)
    jit = build(c).simulate()
    assert py.success and jit.success and len(jit.time) == 51
    names = list(SimResult.ARRAYS) + [f"signal.{k}" for k in jit.signals]
    for name in names:
        a = py.signals[name[7:]] if name.startswith("signal.") else getattr(py, name)
        b = jit.signals[name[7:]] if name.startswith("signal.") else getattr(jit, name)
        assert a.shape == b.shape, name
        scale = float(np.max(np.abs(b))) or 1.0
        assert float(np.max(np.abs(a - b))) <= 1e-12 * scale, name
    # the run did something: the arm moved and the estimator produced a torque
    assert np.max(np.abs(jit.q[-1])) > 1e-4 and np.max(np.abs(jit.friction_hat)) > 0

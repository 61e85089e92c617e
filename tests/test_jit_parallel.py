"""The first JIT on two cores (fitsmc.jit_parallel): when a child compiles the blocks, what it
may write, that a run is bitwise the same either way, and that every doubt means no child."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
import pytest

from fitsmc import jit_parallel as jp
from fitsmc.bench_scenarios import kernel_scenario
from fitsmc.estimator import NoCompensation
from fitsmc.loop import STATUS_SIZE, joint_count, make_log, run_loop
from fitsmc.control import make_bus
from fitsmc.plant import kernel_model, make_plant_work
from fitsmc.sensors import IdealActuator, IdealEncoder
from fitsmc.simulation import LOOP_STEPS_ARG, loop_probe, simulate
from helpers import GAIN_ACTUATOR_BLOCK

ROOT = Path(__file__).resolve().parents[1]


def _blocks(kw, n):
    return (kw["reference"], IdealEncoder(n), kw["observer"], NoCompensation(n), kw["controller"], IdealActuator(n))


@pytest.fixture(scope="module")
def scenario():
    arm, fr, kw = kernel_scenario(t_final=0.002)
    simulate(arm, fr, **kw)         # compiled in this process: nothing is left to compile
    return arm, fr, kw


def _probe(arm, fr):
    n = arm.n
    q = np.zeros(n)
    return loop_probe(kernel_model(arm.model), kernel_model(fr.model), make_plant_work(n, None), q, q.copy(),
                      q.copy(), np.zeros(3), np.zeros(STATUS_SIZE, dtype=np.int64))


# ----------------------------------------------------------------------------- the setting
@pytest.mark.parametrize("value", ["2", "yes", "on", "-1"])
def test_the_setting_names_itself_and_its_values(monkeypatch, value):
    monkeypatch.setenv(jp.ENV, value)
    with pytest.raises(ValueError, match=r"FITSMC_JIT_PARALLEL must be one of 0, 1, auto"):
        jp.mode()


@pytest.mark.parametrize("value,expected", [("0", "0"), ("1", "1"), ("auto", "auto"), (" AUTO ", "auto"), ("", "auto")])
def test_the_setting_accepts(monkeypatch, value, expected):
    monkeypatch.setenv(jp.ENV, value)
    assert jp.mode() == expected


def test_a_bad_setting_stops_simulate_with_its_name(monkeypatch, scenario):
    arm, fr, kw = scenario
    monkeypatch.setenv(jp.ENV, "maybe")
    with pytest.raises(ValueError, match="FITSMC_JIT_PARALLEL"):
        simulate(arm, fr, **kw)


def test_a_bad_setting_stops_a_mujoco_run_too(monkeypatch, scenario):
    """The setting is checked on either engine: a MuJoCo run refuses a bad one alike."""
    pytest.importorskip("mujoco")
    from fitsmc import plant_mujoco

    arm, fr, kw = scenario

    def reached(*a, **k):
        raise AssertionError("the MuJoCo loop ran with a bad FITSMC_JIT_PARALLEL")

    monkeypatch.setattr(plant_mujoco, "run_mujoco", reached)
    monkeypatch.setenv(jp.ENV, "maybe")
    with pytest.raises(ValueError, match="FITSMC_JIT_PARALLEL"):
        simulate(arm, fr, engine="mujoco", **kw)


def test_a_bad_setting_stops_a_monte_carlo_batch_before_its_first_run(monkeypatch, tmp_path):
    """One error, not a batch of runs each failed by the same ValueError."""
    from fitsmc import config as C
    from fitsmc.montecarlo import RUNS_FILE, run_montecarlo

    cfg = C.load_config(ROOT / "configs" / "realistic.toml")
    monkeypatch.setenv(jp.ENV, "maybe")
    with pytest.raises(ValueError, match="FITSMC_JIT_PARALLEL"):
        run_montecarlo(cfg, 2, tmp_path / "mc", workers=1, progress=False, plots=False)
    assert not (tmp_path / "mc" / RUNS_FILE).exists()


def test_a_bad_setting_stops_a_tune_study_before_its_outputs(monkeypatch, tmp_path):
    pytest.importorskip("optuna")
    import tomllib

    from helpers import short_config_text

    from fitsmc import config as C
    from fitsmc.tune import run_tune

    text = short_config_text(t_final=0.1, control_period=1e-3) + (
        "[tune]\nweights = { itae_rad_s2 = 1.0 }\n[tune.space.ctc]\nomega = { low = 5.0, high = 60.0 }\n")
    monkeypatch.setenv(jp.ENV, "maybe")
    with pytest.raises(ValueError, match="FITSMC_JIT_PARALLEL"):
        run_tune(C.parse_config(tomllib.loads(text)), "ctc", 2, tmp_path / "t", progress=False)
    assert not (tmp_path / "t").exists()


def test_a_bad_setting_stops_warmup_before_it_compiles(monkeypatch, capsys):
    from fitsmc import cli_commands
    from fitsmc.cli import main

    def compiled(*a, **k):
        raise AssertionError("warmup compiled blocks with a bad FITSMC_JIT_PARALLEL")

    monkeypatch.setattr(cli_commands, "warmup_modules", compiled)
    monkeypatch.setenv(jp.ENV, "maybe")
    assert main(["warmup", "--quiet"]) == 2
    assert "FITSMC_JIT_PARALLEL" in capsys.readouterr().err


# ----------------------------------------------------------------------------- when a child starts
def test_nothing_starts_when_the_blocks_are_compiled(monkeypatch, scenario):
    arm, fr, kw = scenario
    monkeypatch.setenv(jp.ENV, "1")
    blocks = _blocks(kw, arm.n)
    assert jp.to_compile(blocks, arm.n) == []
    assert jp.start(blocks, run_loop, _probe(arm, fr), LOOP_STEPS_ARG, arm.n) is None


class _Started:
    def __init__(self, keys):
        self.keys = list(keys)


def _cold(monkeypatch, scenario, loop_on_disk=False):
    """Pretend the blocks are not compiled anywhere, and the loop as ``loop_on_disk`` says."""
    arm, fr, kw = scenario
    blocks = _blocks(kw, arm.n)
    comps = jp.components_of(blocks)
    monkeypatch.setattr(jp, "to_compile", lambda b, n: comps)
    monkeypatch.setattr(jp, "_on_disk", lambda f, s: loop_on_disk)
    monkeypatch.setattr(jp, "BlockCompile", _Started)
    monkeypatch.setattr(run_loop, "overloads", {}, raising=False)
    return blocks, _probe(arm, fr)


def test_forced_mode_starts_a_child_for_the_missing_blocks(monkeypatch, scenario):
    monkeypatch.setenv(jp.ENV, "1")
    blocks, probe = _cold(monkeypatch, scenario)
    started = jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4)
    assert isinstance(started, _Started)
    assert started.keys[0] == jp.DYNAMICS_KEY
    assert [k.split(":")[1] for k in started.keys[1:]] == [c.fn.__name__ for c in jp.components_of(blocks)]


def test_no_child_when_the_loop_is_ready(monkeypatch, scenario):
    """Then only blocks compile, and they cost less here than a child's start-up."""
    monkeypatch.setenv(jp.ENV, "1")
    blocks, probe = _cold(monkeypatch, scenario, loop_on_disk=True)
    assert jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4) is None


@pytest.mark.parametrize("what", ["worker", "one_cpu", "busy"])
def test_auto_needs_an_idle_second_core_outside_a_pool(monkeypatch, scenario, what):
    monkeypatch.setenv(jp.ENV, "auto")
    blocks, probe = _cold(monkeypatch, scenario)
    monkeypatch.setattr(jp, "_in_worker", lambda: False)
    monkeypatch.setattr(jp, "usable_cpus", lambda: 2)
    monkeypatch.setattr(jp, "spare_cores", lambda window_s=jp.PROBE_S: 1.0)
    assert isinstance(jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4), _Started)
    if what == "worker":
        monkeypatch.setattr(jp, "_in_worker", lambda: True)
    elif what == "one_cpu":
        monkeypatch.setattr(jp, "usable_cpus", lambda: 1)
    else:
        monkeypatch.setattr(jp, "spare_cores", lambda window_s=jp.PROBE_S: 0.3)
    assert jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4) is None


def test_off_means_off(monkeypatch, scenario):
    monkeypatch.setenv(jp.ENV, "0")
    blocks, probe = _cold(monkeypatch, scenario)
    assert jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4) is None


def test_no_child_for_the_mujoco_engine(monkeypatch, scenario):
    monkeypatch.setenv(jp.ENV, "1")
    blocks, probe = _cold(monkeypatch, scenario)
    assert jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4, engine="mujoco") is None


def test_a_block_without_a_lazy_component_keeps_everything_here(monkeypatch, scenario):
    monkeypatch.setenv(jp.ENV, "1")
    blocks, probe = _cold(monkeypatch, scenario)
    monkeypatch.setattr(jp, "components_of", lambda b: [None] * len(b))
    assert jp.start(blocks, run_loop, probe, LOOP_STEPS_ARG, 4) is None


@pytest.mark.parametrize("own,machine,expected", [
    (0.0, 0.0, 1.0),     # idle machine, this process asleep: one core beside it
    (1.0, 1.0, 1.0),     # this process busy on one core, nothing else: still one spare
    (0.0, 1.0, 0.0),     # another process busy on one core: none
    (1.0, 2.0, 0.0),     # this process and another busy: none
    (0.5, 0.7, 0.8),     # this process half busy, others 0.2 of a core
])
def test_spare_cores_counts_the_others_not_this_process(own, machine, expected):
    # two cores, a 1 s window: /proc/stat's idle time is 2 - machine core-seconds
    last = (0.0, (0.0, 0.0, 2), 0.0)
    now = (1.0, (2.0 - machine, 2.0, 2), own)
    assert jp._spare(last, now, 2) == pytest.approx(expected)


@pytest.mark.parametrize("others,expected", [(0.0, 1.0), (6.0, 1.0), (7.0, 0.0)])
def test_a_quota_below_the_cpus_read_counts_the_quota(others, expected):
    """Eight CPUs in the affinity mask, a quota of two cores: one core beside this process while
    the others use at most six of the eight, none when they use seven."""
    last = (0.0, (0.0, 0.0, 8), 0.0)
    now = (1.0, (8.0 - others, 8.0, 8), 0.0)
    assert jp._spare(last, now, 2) == pytest.approx(expected)


def test_spare_cores_is_a_core_count_here():
    n = os.cpu_count() or 1
    assert -1.0 - 1e-9 <= jp.spare_cores(0.02) <= n - 1 + 1e-9


def test_spare_cores_are_this_processs_cores(monkeypatch):
    """Pinned to cores 0 and 1 of four, with another job busy on core 1: no core is spare, however
    idle cores 2 and 3 are (the machine-wide line of /proc/stat said two were)."""
    import io

    def stat(per_cpu):
        agg = [sum(c[k] for c in per_cpu) for k in range(4)]
        lines = [" ".join(["cpu "] + [str(v) for v in agg] + ["0"] * 6)]
        lines += [" ".join([f"cpu{i}"] + [str(v) for v in c] + ["0"] * 6) for i, c in enumerate(per_cpu)]
        return "\n".join(lines + ["intr 1", ""])

    before = stat([(0, 0, 0, 100)] * 4)
    after = stat([(0, 0, 0, 200), (100, 0, 0, 100), (0, 0, 0, 200), (0, 0, 0, 200)])
    monkeypatch.setattr(jp.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(jp.os, "cpu_count", lambda: 4)
    monkeypatch.setattr(jp, "usable_cpus", lambda: 2)     # no container quota of the test machine
    text = [before]
    monkeypatch.setattr(jp, "open", lambda *a, **k: io.StringIO(text[0]), raising=False)
    monkeypatch.setattr(jp, "_LAST", (time.monotonic() - 1.0, jp._cpu_times(), time.process_time()))
    text[0] = after
    assert jp.spare_cores(0.05) == pytest.approx(0.0, abs=0.05)


def test_a_stale_reading_is_not_the_window(monkeypatch):
    monkeypatch.setattr(jp, "_LAST", (time.monotonic() - 3600.0,) + jp._sample()[1:])
    slept = []
    monkeypatch.setattr(jp.time, "sleep", lambda s: slept.append(s))
    jp.spare_cores(0.05)
    assert slept == [0.05]


def test_a_block_edited_since_its_import_compiles_here(monkeypatch, tmp_path):
    """A child imports the file as it is now: for a file edited after this process imported it,
    the cache would then hold the edited code under this process's key (bitwise another run)."""
    src = tmp_path / "fitsmc_edited_block.py"
    src.write_text(GAIN_ACTUATOR_BLOCK.format(gain="1.0"))
    monkeypatch.syspath_prepend(str(tmp_path))
    import fitsmc_edited_block as mod

    comp = mod.Block.__dict__["step"]
    assert jp.to_compile([mod.Block()], 2) == [comp]
    src.write_text(GAIN_ACTUATOR_BLOCK.format(gain="10.0"))
    assert jp.to_compile([mod.Block()], 2) == []


def test_a_cached_block_is_found_on_disk(scenario):
    """The index check reads numba's own index: a block this suite compiled is in it."""
    arm, fr, kw = scenario
    comp = jp.components_of(_blocks(kw, arm.n))[4]
    assert jp._on_disk(comp.fn, jp._cfunc_signature(comp))
    # another signature of the same function is not
    from numba.core.typing import signature

    assert not jp._on_disk(comp.fn, signature(numba.int64, numba.float64))


def test_a_child_that_fails_only_costs_time():
    child = jp.BlockCompile(["fitsmc_no_such_module:f:()"])
    # exit 1: it ran and could not compile that block (not killed at a timeout, not a crash)
    assert child.join(timeout=120) is False and child.proc.returncode == 1
    child.cancel()      # a finished child: nothing to do, no error


def test_the_child_imports_this_fitsmc_not_one_in_the_working_directory(monkeypatch, tmp_path):
    """``python -m`` puts the working directory first on the child's path: a fitsmc (or numpy)
    there was the one the child imported."""
    shadow = tmp_path / "fitsmc"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("raise SystemExit(7)\n")
    monkeypatch.chdir(tmp_path)
    child = jp.BlockCompile([])
    assert child.join(timeout=120) is True


def test_a_hung_child_is_killed_at_the_timeout():
    # a child that sleeps in place of one that compiles, then a join with a short timeout
    child = object.__new__(jp.BlockCompile)
    child.keys, child.started = [], time.perf_counter()
    child.proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    assert child.join(timeout=0.5) is False
    assert child.proc.poll() is not None


# ----------------------------------------------------------------------------- the types
def test_the_probe_types_are_the_runs_types(scenario):
    """The loop compiled for the probe is the loop the run calls (else it would compile twice)."""
    arm, fr, kw = scenario
    n = arm.n
    blocks = _blocks(kw, n)
    comps = jp.components_of(blocks)
    probe = _probe(arm, fr)
    q = np.zeros(n)
    sig_names = tuple(kw["controller"].signal_names)
    real = (kernel_model(arm.model), kernel_model(fr.model), make_plant_work(n, None), q, q.copy(), q.copy(),
            tuple(b.step for b in blocks),
            tuple(np.ascontiguousarray(b.params(), dtype=np.float64) for b in blocks),
            tuple(np.ascontiguousarray(b.initial_state(q.copy(), 0.0), dtype=np.float64) for b in blocks),
            make_bus(n, len(sig_names)), np.zeros(5, dtype=np.int64), np.zeros(3), make_log(10, n, len(sig_names)),
            np.zeros(STATUS_SIZE, dtype=np.int64), joint_count(n))
    assert jp.loop_types(probe, LOOP_STEPS_ARG, comps) == tuple(numba.typeof(a) for a in real)
    # and the very types the fixture's real run compiled the loop for
    assert jp.loop_types(probe, LOOP_STEPS_ARG, comps) in run_loop.overloads


# ----------------------------------------------------------------------------- end to end
_COLD_RUN = r"""
import hashlib, json
import numpy as np
from fitsmc import jit_parallel as jp
from fitsmc.bench_scenarios import kernel_scenario
from fitsmc.loop import run_loop
from fitsmc.simulation import simulate
from fitsmc._jit import COMPONENTS
arm, fr, kw = kernel_scenario(t_final=0.02)
res = simulate(arm, fr, **kw)
h = hashlib.sha256()
for a in (res.time, res.q, res.qd, res.z, res.tau, res.friction, res.q_hat, res.qd_hat):
    h.update(np.ascontiguousarray(a).tobytes())
# the steps the loop called: each block's for the arm's joint count (LazyComponent.for_count)
hits = {k.split(":")[1]: cf._cache_hits for k, c in COMPONENTS.items() for cf in c._counts.values()}
assert not any(c._cf is not None for c in COMPONENTS.values()), "a step for any count was compiled"
from fitsmc import plant
from numba.core.caching import FunctionCache
entries = {}
from fitsmc import jit_plant
from fitsmc.arm import dynamics as dyn
for name in jp.PLANT_LATE:
    hits[name] = sum(getattr(plant, name)._cache_hits.values())
    entries[name] = len(FunctionCache(getattr(plant, name).py_func)._cache_file._load_index())
fd = dyn.forward_dynamics
hits["forward_dynamics"] = sum(fd._cache_hits.values())
entries["forward_dynamics"] = len(FunctionCache(fd.py_func)._cache_file._load_index())
print(json.dumps({"hash": h.hexdigest(), "status": res.status, "started": jp.children_started, "entries": entries,
                  "loop_signatures": len(run_loop.signatures), "hits": hits,
                  "dynamics_types": [tuple(s) for s in fd.signatures] == [jit_plant.dynamics_types()],
                  "below_dynamics": sorted(k.__name__ for k in (dyn.forward_kinematics, dyn.crba, dyn.rnea)
                                           if k.signatures)}))
"""


def _cold_run(tmp_path, mode):
    cache = tmp_path / f"cache-{mode}"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), **{jp.ENV: mode})
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", _COLD_RUN], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1]), cache


@pytest.mark.slow
def test_a_cold_run_compiled_in_two_processes_is_bitwise_the_serial_one(tmp_path):
    par, cache = _cold_run(tmp_path, "1")
    ser, _ = _cold_run(tmp_path, "0")
    assert par["status"] == ser["status"] == "ok"
    assert par["hash"] == ser["hash"]
    assert par["started"] == 1 and ser["started"] == 0
    # the loop compiled once, for the probe's types; every block and the plant's forward
    # dynamics came from the child's cache (the parent waited for the dynamics and compiled
    # neither it nor the kinematics, CRBA and RNEA below it), the late kernels were the parent's
    assert par["loop_signatures"] == 1
    late = set(jp.PLANT_LATE)
    assert par["hits"] and all(v == 1 for k, v in par["hits"].items() if k not in late), par["hits"]
    assert all(par["hits"][k] == 0 for k in late), par["hits"]
    assert par["below_dynamics"] == [], par["below_dynamics"]
    # the dynamics were asked for with the very types the child compiled them for
    assert par["dynamics_types"] and ser["dynamics_types"]
    # one entry per kernel: one writer each
    assert par["entries"] == {k: 1 for k in late | {"forward_dynamics"}}, par["entries"]
    assert all(v == 0 for v in ser["hits"].values()), ser["hits"]


@pytest.mark.slow
def test_the_child_saves_only_the_block_cfuncs(tmp_path, monkeypatch, scenario):
    """The kernels below a block (the dynamics) are the parent's to save: two writers of one
    numba index can pair an entry with the other's data file."""
    arm, fr, kw = scenario
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    ctl = jp.components_of(_blocks(kw, arm.n))[4]
    saved = _saved_by_child(tmp_path, [ctl.key_for(arm.n)])
    assert saved == ["fitsmc_step"], saved


def _saved_by_child(cache, keys) -> list:
    """The functions a child given ``keys`` saved into the (empty) cache folder ``cache``."""
    child = jp.BlockCompile(keys)
    assert child.join() is True
    return sorted(p.name.split("-")[0].split(".")[-1] for p in cache.rglob("*.nbi"))


@pytest.mark.slow
def test_the_child_saves_the_forward_dynamics_alone(tmp_path, monkeypatch):
    """Not the kinematics, CRBA, RNEA and solves below it, which the parent may be saving."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    saved = _saved_by_child(tmp_path, [jp.DYNAMICS_KEY])
    assert saved == ["forward_dynamics"], saved


@pytest.mark.slow
def test_the_child_saves_the_plant_kernels_the_loop_reaches_last(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    saved = _saved_by_child(tmp_path, [jp.PLANT_KEY])
    assert saved == sorted(jp.PLANT_LATE), saved


@pytest.mark.parametrize("text,expected", [("max 100000\n", None), ("150000 100000\n", 1.5), ("50000 100000", 0.5),
                                           ("garbage", None), ("0 100000", None)])
def test_a_container_cpu_quota_caps_the_usable_cores(tmp_path, text, expected):
    from fitsmc.envinfo import cpu_quota, usable_cpus

    f = tmp_path / "cpu.max"
    f.write_text(text)
    none = (str(tmp_path / "no1"), str(tmp_path / "no2"))
    assert cpu_quota(str(f), none) == (pytest.approx(expected) if expected is not None else None)
    n = usable_cpus(str(tmp_path / "missing"), none)
    capped = usable_cpus(str(f), none)
    assert capped == (n if expected is None else max(1, min(n, int(expected))))


@pytest.mark.parametrize("quota,expected", [("-1", None), ("200000", 2.0), ("100000", 1.0)])
def test_a_cgroup_v1_quota_is_read_too(tmp_path, quota, expected):
    from fitsmc.envinfo import cpu_quota

    (tmp_path / "q").write_text(quota + "\n")
    (tmp_path / "p").write_text("100000\n")
    got = cpu_quota(str(tmp_path / "no-v2"), (str(tmp_path / "q"), str(tmp_path / "p")))
    assert got == (pytest.approx(expected) if expected is not None else None)

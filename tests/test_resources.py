"""Issue 9, C1 and C4: a run's memory is estimated and bounded before allocation, and the loop
runs in short kernel calls so that Ctrl-C is honoured within a second."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

from fitsmc.build import build, estimate_config_memory
from fitsmc.config import parse_config
from fitsmc.simulation import MemoryBudgetError, estimate_memory, memory_budget_mb

SRC = str(Path(__file__).resolve().parents[1] / "src")
FITSMC = [sys.executable, "-c", "import sys; from fitsmc.cli import main; sys.exit(main())"]


def _env(**extra):
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    env.update(extra)
    return env


# ============================================================================ C1 memory
def test_estimate_matches_the_arrays_a_run_allocates():
    cfg = parse_config({"sim": {"t_final": 0.5, "dt_plant": 1e-4}, "controller": {"kind": "fitsmc"},
                        "sensor": {"kind": "encoder", "noise_std": 1e-4}})
    run = build(cfg)
    run.simulate(t_final=1e-3)                   # load the kernels outside the measurement
    est = estimate_config_memory(cfg)
    tracemalloc.start()
    res = run.simulate()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    logged = sum(getattr(res, k).nbytes for k in res.ARRAYS) + sum(v.nbytes for v in res.signals.values())
    assert est["samples"] == len(res.time)
    assert abs(est["logs"] - logged) <= 0.1 * logged
    # the noise table: the draw and its copy in the sensor's parameters
    assert abs(est["noise"] - 2 * run.blocks["sensor"].noise_table().nbytes) <= 0.1 * est["noise"]
    # everything simulate() allocates is covered to within 20 %
    assert 0.8 * peak <= est["total"] <= 1.2 * peak


def test_training_record_estimate_covers_its_peak():
    from fitsmc.estimator.nn import lugre_training_data
    from fitsmc.friction import LuGre

    lugre_training_data(LuGre(1), duration=0.1, dt=1e-4, seed=0, v_max=10.0)   # compile outside
    tracemalloc.start()
    lugre_training_data(LuGre(1), duration=2.0, dt=1e-4, seed=0, v_max=10.0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    est = estimate_memory(1, t_final=1e-4, dt_plant=1e-4, training_samples=20_000)["training"]
    assert 0.8 * peak <= est <= 1.5 * peak


@pytest.mark.parametrize("sim", [
    {"t_final": 3600.0, "dt_plant": 1e-4},                 # 36e6 samples x 5 joints x 16 series
    {"t_final": 1.0, "dt_plant": 1e-9},                    # a tiny step: 1e9 samples
])
def test_a_run_over_the_budget_is_refused_before_allocating(sim):
    cfg = parse_config({"sim": sim})
    with pytest.raises(MemoryBudgetError) as exc:
        build(cfg)
    msg = str(exc.value)
    assert "\n" not in msg and "MiB" in msg
    assert "sim.log_period" in msg and "sim.t_final" in msg and "sim.memory_budget_mb" in msg


def test_the_budget_can_be_set_in_the_config_and_the_environment(monkeypatch):
    big = {"t_final": 2.0, "dt_plant": 1e-4}               # ~25 MiB of logs
    monkeypatch.delenv("FITSMC_MEMORY_BUDGET_MB", raising=False)
    assert build(parse_config({"sim": big}))
    with pytest.raises(MemoryBudgetError, match=r"budget is 10 MiB \(sim.memory_budget_mb\)"):
        build(parse_config({"sim": {**big, "memory_budget_mb": 10.0}}))
    monkeypatch.setenv("FITSMC_MEMORY_BUDGET_MB", "10")
    assert memory_budget_mb() == (10.0, "FITSMC_MEMORY_BUDGET_MB")
    with pytest.raises(MemoryBudgetError, match="FITSMC_MEMORY_BUDGET_MB"):
        build(parse_config({"sim": big}))
    # the explicit setting wins over the environment; a longer log period is the other way out
    assert build(parse_config({"sim": {**big, "memory_budget_mb": 100.0}}))
    assert build(parse_config({"sim": {**big, "log_period": 1e-2}}))
    monkeypatch.setenv("FITSMC_MEMORY_BUDGET_MB", "lots")
    with pytest.raises(ValueError, match="FITSMC_MEMORY_BUDGET_MB = 'lots' must be a number"):
        memory_budget_mb()


def test_default_budget_is_a_safe_fraction_of_the_available_memory(monkeypatch):
    monkeypatch.delenv("FITSMC_MEMORY_BUDGET_MB", raising=False)
    mb, source = memory_budget_mb()
    assert 0 < mb <= 4096 and source.startswith("default")


def test_simulate_api_checks_the_budget_too():
    run = build(parse_config({"sim": {"t_final": 2.0, "dt_plant": 1e-4}}))
    with pytest.raises(MemoryBudgetError):
        run.simulate(memory_budget_mb=1.0)


def test_cli_refuses_an_oversized_run_with_one_line(tmp_path):
    cfg = tmp_path / "big.toml"
    cfg.write_text("[sim]\nt_final = 3600.0\ndt_plant = 1e-4\n")
    proc = subprocess.run(FITSMC + ["simulate", str(cfg), "--quiet", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=_env(), timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "memory budget" in lines[0], proc.stderr


# ============================================================================ C4 interrupts
LONG = """\
[arm]
joints = 2
[sim]
t_final = 3600.0
dt_plant = 1e-4
log_period = 1.0
[controller]
kind = "ctc"
"""


def test_ctrl_c_stops_a_quiet_simulation_promptly(tmp_path):
    # the run takes ~80 s; without chunked kernel calls SIGINT would wait for its end
    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG)
    out = tmp_path / "out"
    proc = subprocess.Popen(FITSMC + ["simulate", str(cfg), "--quiet", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        # --out is created after the config is read; then build and the one-period warm-up
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(2.0)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["fitsmc: interrupted"]

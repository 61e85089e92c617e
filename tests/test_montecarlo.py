"""Tests of ``fitsmc montecarlo``: seeded samples, identical records in this process, in local
worker processes and on a Dask LocalCluster, fsync'd JSON lines that survive SIGKILL and
resume without recomputation, failed runs recorded without stopping the batch."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.montecarlo import RUNS_FILE, apply_sample, noise_seed, read_runs, run_montecarlo, sample_run

ROOT = Path(__file__).resolve().parents[1]
REALISTIC = ROOT / "configs" / "realistic.toml"
SCRIPT = Path(sys.executable).with_name("fitsmc")
VOLATILE = ("wall_time_s", "finished_at", "worker")

try:
    from test_compare import _toml
except ImportError:  # pragma: no cover
    from tests.test_compare import _toml


def mc_dict(t_final=0.2, controllers=("pid",), **sample):
    """configs/realistic.toml shortened (0.15 s move), PID only unless told, for fast batches."""
    d = tomllib.loads(REALISTIC.read_text())
    d["sim"]["t_final"] = t_final
    d["reference"]["duration"] = 0.15
    d["actuator"]["disturbance"]["t_start"] = 0.1
    d["montecarlo"]["controllers"] = list(controllers)
    d["montecarlo"]["sample"].update(sample)
    return d


def write_cfg(tmp_path, d, name="mc.toml") -> Path:
    p = tmp_path / name
    p.write_text(_toml(d))
    return p


def comparable(rec):
    return {k: v for k, v in rec.items() if k not in VOLATILE}


# ============================================================================ sampling
def test_run_i_sample_is_a_function_of_seed_run_and_key():
    cfg = C.parse_config(mc_dict(**{"sensor.delay": {"dist": "choice", "values": [0, 1, 2]},
                                    "nominal.payload": {"dist": "normal", "mean": 1.0, "std": 5.0, "low": 0.0, "high": 2.0}}))
    a, b = sample_run(cfg, 3, 7), sample_run(cfg, 3, 7)
    assert a == b
    assert sample_run(cfg, 3, 8) != a and sample_run(cfg, 4, 7) != a
    assert len(a["nominal.mass_scale"]) == 4 and all(0.8 <= x < 1.2 for x in a["nominal.mass_scale"])
    assert 0.0 <= a["sensor.noise_std"] < 2e-4 and 0.0 <= a["nominal.payload"] <= 2.0
    assert a["sensor.delay"] in (0.0, 1.0, 2.0)
    # another key does not change this key's draw
    fewer = C.parse_config(mc_dict())
    assert sample_run(fewer, 3, 7)["nominal.mass_scale"] == a["nominal.mass_scale"]
    # the draw is default_rng([seed, i, crc32(key)])
    import zlib

    exp = np.random.default_rng([3, 7, zlib.crc32(b"sensor.noise_std")]).uniform(0.0, 2e-4)
    assert a["sensor.noise_std"] == exp
    d = apply_sample(C.config_to_dict(cfg), a, noise_seed(3, 7))
    assert isinstance(d["sensor"]["delay"], int) and d["sensor"]["seed"] == noise_seed(3, 7)
    C.parse_config(d)


def test_sample_keys_and_distributions_are_validated():
    for sample, needle in (({"nominal.mass": {"dist": "uniform", "low": 0, "high": 1}}, 'montecarlo.sample."nominal.mass"'),
                           ({"sim.seed": {"dist": "uniform", "low": 0, "high": 1}}, "cannot be sampled"),
                           ({"compare.pid.kind": {"dist": "uniform", "low": 0, "high": 1}}, "is not a number"),
                           ({"nominal.mass_scale": {"dist": "uniform", "low": 2, "high": 1}}, "must be >= low"),
                           ({"nominal.mass_scale": {"dist": "beta"}}, ".dist: must be one of 'uniform', 'normal'")):
        d = mc_dict()
        d["montecarlo"]["sample"] = sample
        with pytest.raises(C.ConfigError, match=needle.replace(".", r"\.").replace("(", r"\(")):
            C.parse_config(d)


# ============================================================================ executors
@pytest.mark.slow
def test_same_records_in_process_in_local_processes_and_on_dask(tmp_path):
    from distributed import LocalCluster

    cfg = C.parse_config(mc_dict())
    s1 = run_montecarlo(cfg, 4, tmp_path / "one", workers=1, progress=False, plots=False)
    run_montecarlo(cfg, 4, tmp_path / "two", workers=2, progress=False, plots=False)
    # a real TCP scheduler on loopback (processes=False alone would use the in-process transport)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tcp://",
                      dashboard_address=None) as cluster:
        sd = run_montecarlo(cfg, 4, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False, plots=False)
    recs = {k: read_runs(tmp_path / k / RUNS_FILE) for k in ("one", "two", "dask")}
    for i in range(4):
        ref = comparable(recs["one"][i])
        assert comparable(recs["two"][i]) == ref
        assert comparable(recs["dask"][i]) == ref
    assert recs["two"][0]["worker"] != recs["one"][0]["worker"]          # really another process
    assert s1["execution"]["mode"] == "in-process" and sd["execution"]["mode"] == "dask"
    assert json.dumps(s1["controllers"]) == json.dumps(sd["controllers"])


def test_forked_and_spawned_workers_record_the_runs_of_this_process(tmp_path, monkeypatch):
    from fitsmc.montecarlo.execution import START_ENV

    cfg = C.parse_config(mc_dict(controllers=("pid", "fitsmc")))
    run_montecarlo(cfg, 4, tmp_path / "one", workers=1, progress=False, plots=False)
    ref = read_runs(tmp_path / "one" / RUNS_FILE)
    for m in ("fork", "spawn"):
        monkeypatch.setenv(START_ENV, m)
        s = run_montecarlo(cfg, 4, tmp_path / m, workers=2, progress=False, plots=False)
        assert s["execution"]["start_method"] == m and s["execution"]["mode"] == "local processes"
        assert f"started by {m}" in (tmp_path / m / "summary.md").read_text()
        recs = read_runs(tmp_path / m / RUNS_FILE)
        for i in range(4):
            assert comparable(recs[i]) == comparable(ref[i]), (m, i)
        assert recs[0]["worker"] != ref[0]["worker"]


def test_workers_fork_only_from_a_single_threaded_process_on_linux(monkeypatch):
    import threading

    from fitsmc.montecarlo.execution import START_ENV, start_method

    monkeypatch.delenv(START_ENV, raising=False)
    if threading.active_count() == 1 and sys.platform.startswith("linux"):
        assert start_method() == "fork"
    monkeypatch.setattr(sys, "platform", "darwin")
    assert start_method() == "spawn"
    monkeypatch.undo()
    monkeypatch.delenv(START_ENV, raising=False)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    try:
        # a thread may hold a lock at the fork, which the child would then wait for for ever
        assert start_method() == "spawn"
        monkeypatch.setenv(START_ENV, "spawn")
        assert start_method() == "spawn"
    finally:
        stop.set()
        t.join()
    for bad in ("thread", "1", "fork spawn"):
        monkeypatch.setenv(START_ENV, bad)
        with pytest.raises(ValueError, match=r"FITSMC_MC_START must be one of auto, fork, forkserver, spawn"):
            start_method()


def test_a_bad_start_method_is_one_error_before_the_batch_touches_its_folder(tmp_path, capsys, monkeypatch):
    from fitsmc.montecarlo.execution import START_ENV

    p = write_cfg(tmp_path, mc_dict())
    monkeypatch.setenv(START_ENV, "threads")
    out = tmp_path / "out"
    code = main(["montecarlo", str(p), "--runs", "2", "--workers", "2", "--out", str(out), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code != 0 and "FITSMC_MC_START must be one of" in err and "Traceback" not in err
    assert not (out / RUNS_FILE).exists()


def test_the_batch_progress_bar_starts_no_thread():
    import threading

    from fitsmc.montecarlo.execution import progress_bar

    before = threading.active_count()
    bar = progress_bar(total=3, disable=True)
    try:
        assert threading.active_count() == before
    finally:
        bar.close()


# ============================================================================ kill and resume
@pytest.mark.slow
def test_sigkill_then_resume_gives_exactly_the_uninterrupted_batch(tmp_path):
    runs = 30
    p = write_cfg(tmp_path, mc_dict(t_final=0.4))
    out = tmp_path / "killed"
    proc = subprocess.Popen([str(SCRIPT), "montecarlo", str(p), "--runs", str(runs), "--workers", "1", "--out", str(out),
                             "--quiet", "--no-plots"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    path = out / RUNS_FILE
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < 120:
            if path.exists() and path.read_bytes().count(b"\n") >= 4:
                break
            if proc.poll() is not None:
                pytest.fail(f"montecarlo exited early: {proc.stderr.read().decode()}")
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    before = path.read_bytes()
    n_before = before.count(b"\n")
    assert 4 <= n_before < runs, "killed too late to test a resume"
    # simulate a kill in the middle of a write as well: a torn last line
    with path.open("ab") as fh:
        fh.write(b'{"run": 999, "experiment": "torn')
    assert len(read_runs(path)) == n_before                              # the torn line is ignored on read
    assert main(["montecarlo", str(p), "--runs", str(runs), "--workers", "1", "--out", str(out), "--resume",
                 "--quiet", "--no-plots"]) == 0
    after = path.read_bytes()
    assert after.startswith(before)                                       # finished runs untouched, torn tail cut
    lines = after.decode().splitlines()
    idx = [json.loads(ln)["run"] for ln in lines]
    assert sorted(idx) == list(range(runs))                               # exactly N unique runs
    assert len(lines) == runs                                             # none recomputed
    # equal to an uninterrupted batch
    fresh = tmp_path / "fresh"
    assert main(["montecarlo", str(p), "--runs", str(runs), "--workers", "1", "--out", str(fresh), "--quiet",
                 "--no-plots"]) == 0
    a, b = read_runs(path), read_runs(fresh / RUNS_FILE)
    assert all(comparable(a[i]) == comparable(b[i]) for i in range(runs))
    summ = json.loads((out / "summary.json").read_text())
    assert summ["execution"]["resumed_runs"] == n_before and summ["execution"]["computed_runs"] == runs - n_before


# ============================================================================ failures
def test_a_diverging_run_is_recorded_as_failed_and_the_batch_goes_on(tmp_path):
    d = mc_dict(**{"compare.pid.omega": {"dist": "choice", "values": [15.0, 5000.0]}})
    d["actuator"] = {"kind": "ideal"}          # no torque limit: a 5000 rad/s PID at 1 kHz blows up
    cfg = C.parse_config(d)
    s = run_montecarlo(cfg, 8, tmp_path / "div", workers=1, progress=False, plots=True)
    recs = read_runs(tmp_path / "div" / RUNS_FILE)
    assert sorted(recs) == list(range(8))
    failed = [i for i, r in recs.items() if r["status"] == "failed"]
    ok = [i for i, r in recs.items() if r["status"] == "ok"]
    assert failed and ok
    for i in failed:
        assert recs[i]["sample"]["compare.pid.omega"] == 5000.0
        assert "diverged" in recs[i]["message"] or "not finite" in recs[i]["message"], recs[i]["message"]
        assert all(v is None for v in recs[i]["controllers"]["pid"]["metrics"].values())
    assert s["failed_runs"] == sorted(failed)
    c = s["controllers"]["pid"]
    assert c["failed_runs"] == len(failed) and c["metrics"]["itae_rad_s2"]["n"] == len(ok)
    # a failed run never meets a target
    assert c["targets"]["final_tool_error_mm"]["count"] <= len(ok)
    assert (tmp_path / "div" / "mc_hist.png").stat().st_size > 0 and (tmp_path / "div" / "mc_box.png").stat().st_size > 0


def test_an_invalid_sample_is_refused_before_the_first_run(tmp_path):
    # negative payloads are invalid: the normal's -6 std extreme is found before anything runs
    d = mc_dict(**{"nominal.payload": {"dist": "normal", "mean": 0.0, "std": 1.0}})
    with pytest.raises(C.ConfigError, match=r'montecarlo\.sample\."nominal\.payload" = -6: .*nominal\.payload'):
        run_montecarlo(C.parse_config(d), 6, tmp_path / "inv", workers=1, progress=False, plots=False)
    assert not (tmp_path / "inv" / RUNS_FILE).exists()
    # clipped to the valid range it runs
    d["montecarlo"]["sample"]["nominal.payload"].update(low=0.0, high=2.0)
    s = run_montecarlo(C.parse_config(d), 2, tmp_path / "ok", workers=1, progress=False, plots=False)
    assert s["failed_count"] == 0


# ============================================================================ files, summary, CLI
def _rec(i, **kw):
    """A valid synthetic run record."""
    r = {"run": i, "experiment": "e", "seed": 0, "sample": {}, "noise_seed": None, "status": "ok", "message": "",
         "controllers": {"pid": {"status": "ok", "message": "", "metrics": {"itae": 0.1, "settling_time_s": None}}},
         "wall_time_s": 0.5, "finished_at": 1.0, "worker": "h:1"}
    r.update(kw)
    return r


def _line(r):
    return json.dumps(r, sort_keys=True) + "\n"


def test_read_runs_ignores_a_torn_last_line_and_rejects_a_corrupt_one(tmp_path):
    p = tmp_path / RUNS_FILE
    torn = '{"run": 2, "x"'
    p.write_text(_line(_rec(0)) + _line(_rec(1)) + torn)
    assert sorted(read_runs(p)) == [0, 1]
    notes = []
    read_runs(p, truncate_torn=True, report=notes.append)
    assert p.read_text() == _line(_rec(0)) + _line(_rec(1))
    assert notes == [f"{RUNS_FILE}: dropped a torn last line of {len(torn)} bytes"]
    p.write_text(_line(_rec(0)) + "not json\n" + _line(_rec(1)))
    with pytest.raises(ValueError, match="line 2"):
        read_runs(p)


def test_summary_percentiles_and_target_fraction(tmp_path):
    cfg = C.parse_config(mc_dict())
    s = run_montecarlo(cfg, 5, tmp_path / "s", workers=1, progress=False, plots=False)
    recs = read_runs(tmp_path / "s" / RUNS_FILE)
    v = np.array([recs[i]["controllers"]["pid"]["metrics"]["final_tool_error_mm"] for i in range(5)])
    st = s["controllers"]["pid"]["metrics"]["final_tool_error_mm"]
    np.testing.assert_allclose([st[f"p{p}"] for p in (5, 50, 95)], np.percentile(v, [5, 50, 95]))
    assert s["controllers"]["pid"]["targets"]["final_tool_error_mm"]["fraction"] == pytest.approx(np.mean(v <= 0.5))
    doc = json.loads((tmp_path / "s" / "summary.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert doc["runs"] == 5 and "execution" in doc
    md = (tmp_path / "s" / "summary.md").read_text()
    assert "final_tool_error_mm <= 0.5" in md and "| pid |" in md


def test_cli_montecarlo_errors_are_one_line_exit_2(tmp_path, capsys):
    p = write_cfg(tmp_path, mc_dict())
    out = tmp_path / "o"
    assert main(["montecarlo", str(p), "--runs", "2", "--workers", "1", "--out", str(out), "--quiet", "--no-plots"]) == 0
    capsys.readouterr()
    cases = [(["--runs", "2"], "exists: pass --resume"),
             (["--runs", "2", "--resume", "--seed", "5"], "another experiment"),
             (["--runs", "0", "--resume"], "--runs must be an integer in [1, 1000000]"),
             (["--runs", "2", "--resume", "--workers", "0"], "--workers must be an integer"),
             (["--runs", "2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "exclude each other"),
             (["--runs", "two"], "invalid int value")]
    for argv, needle in cases:
        assert main(["montecarlo", str(p), "--out", str(out), "--quiet", "--no-plots", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("fitsmc: error:") and needle in err[0], (argv, err)
    # resuming a complete batch computes nothing
    assert main(["montecarlo", str(p), "--runs", "2", "--workers", "1", "--out", str(out), "--resume", "--quiet",
                 "--no-plots"]) == 0
    assert "(0 computed, 2 resumed)" in capsys.readouterr().out

"""Reliability of ``fitsmc montecarlo`` (issue 9): gains sampled per controller kind and the batch
validated before the first run (A5), resume keyed on file contents and versions (B1), strict
``runs.jsonl`` records (B3), workers that end with their parent and lost workers retried (B4),
a ``--scheduler`` that cannot hang (C3), workers capped by cores and memory (C4)."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import psutil
import pytest

from fitsmc import config as C
from fitsmc import montecarlo as MC
from fitsmc.arm import preset_path
from fitsmc.cli import main
from fitsmc.compare import variant_config
from fitsmc.montecarlo import EXPERIMENT_FILE, RUNS_FILE, apply_sample, run_montecarlo, scan_runs

try:
    from test_montecarlo import SCRIPT, _line, _rec, mc_dict, write_cfg
except ImportError:  # pragma: no cover
    from tests.test_montecarlo import SCRIPT, _line, _rec, mc_dict, write_cfg


def _quiet(**kw):
    return dict(workers=1, progress=False, plots=False, **kw)


# ============================================================================ A5: per-controller keys
def test_a_controller_key_is_refused_with_the_scoped_spelling():
    d = mc_dict(controllers=("fitsmc", "pid"), **{"controller.alpha": {"dist": "uniform", "low": 10, "high": 40}})
    with pytest.raises(C.ConfigError, match=r'"controller\.alpha": controller gains are sampled per controller kind, '
                                            r'write "compare\.fitsmc\.alpha"'):
        C.parse_config(d)


@pytest.mark.parametrize("key, controllers, needle", [
    ("compare.smc.alpha", ("pid",), "is of kind smc: nothing would use it"),
    ("estimator.adapt_rate", ("pid", "smc"), "only the controller fitsmc uses [estimator]"),
    ("compare.fitsmc", ("fitsmc",), "must name a gain"),
    ("compare.fitsmc.alphaa", ("fitsmc",), "compare.fitsmc.alphaa is not a key"),
])
def test_sample_keys_nothing_would_use_are_refused(key, controllers, needle):
    d = mc_dict(controllers=controllers, **{key: {"dist": "uniform", "low": 0.1, "high": 1}})
    with pytest.raises(C.ConfigError, match=needle.replace(".", r"\.").replace("[", r"\[")):
        C.parse_config(d)


def test_a_scoped_gain_reaches_its_kind_only():
    # realistic.toml has [controller] kind = "fitsmc" and no [compare.fitsmc]: the sample goes into
    # the gains fitsmc runs with (its [controller] table), and pid keeps [compare.pid]
    d = mc_dict(controllers=("fitsmc", "fitsmc_nocomp", "pid"),
                **{"compare.fitsmc.alpha": {"dist": "uniform", "low": 10, "high": 40}})
    cfg = C.parse_config(d)
    sample = MC.sample_run(cfg, 0, 3)
    pc = C.parse_config(apply_sample(C.config_to_dict(cfg), sample, None))
    for name in ("fitsmc", "fitsmc_nocomp"):
        vc = variant_config(pc, name).controller
        assert vc.alpha == sample["compare.fitsmc.alpha"]
        assert vc.beta == cfg.controller.beta                 # the rest of [controller] is kept
    assert variant_config(pc, "pid").controller == variant_config(cfg, "pid").controller
    k = len(cfg.montecarlo.sample)
    # (2 extremes per key + 2 per pair of keys + all low + all high) x 3 controllers
    assert MC.validate_batch(cfg) == (2 * k + k * (k - 1) + 2) * 3


def test_the_batch_is_validated_per_controller_before_the_first_run(tmp_path, capsys):
    # exponent must be in (0, 1): the high extreme is invalid for fitsmc only
    d = mc_dict(controllers=("pid", "fitsmc"), **{"compare.fitsmc.exponent": {"dist": "uniform", "low": 0.5, "high": 1.5}})
    p = write_cfg(tmp_path, d)
    out = tmp_path / "o"
    assert main(["montecarlo", str(p), "--runs", "3", "--workers", "1", "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'montecarlo.sample."compare.fitsmc.exponent" = 1.5' in err[0] and "exponent" in err[0], err
    assert not (out / RUNS_FILE).exists()


def test_a_batch_with_failed_runs_exits_1_with_the_count_and_first_reasons(tmp_path, capsys):
    d = mc_dict(**{"compare.pid.omega": {"dist": "choice", "values": [15.0, 5000.0]}})
    d["actuator"] = {"kind": "ideal"}          # no torque limit: a 5000 rad/s PID at 1 kHz blows up
    p = write_cfg(tmp_path, d)
    out = tmp_path / "o"
    rc = main(["montecarlo", str(p), "--runs", "4", "--workers", "1", "--out", str(out), "--quiet", "--no-plots"])
    recs = scan_runs(out / RUNS_FILE).records
    failed = sorted(i for i, r in recs.items() if r["status"] != "ok")
    assert failed, "the sample should make some runs diverge"
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{len(failed)} of 4 runs failed" in err[0] and f"run {failed[0]}: pid:" in err[0], err


# ============================================================================ B1: the experiment id
def _arm_config(tmp_path, mass="9.0"):
    arm = tmp_path / "arm.toml"
    text = preset_path("ed7220c").read_text()
    assert "mass = 9.0" in text
    arm.write_text(text.replace("mass = 9.0", f"mass = {mass}", 1))
    d = mc_dict(t_final=0.05)
    d["arm"]["file"] = str(arm)
    return d, arm


def test_resume_refuses_a_changed_arm_file_and_names_it(tmp_path):
    d, arm = _arm_config(tmp_path)
    out = tmp_path / "o"
    run_montecarlo(C.parse_config(d), 1, out, **_quiet())
    exp = json.loads((out / EXPERIMENT_FILE).read_text())
    assert exp["ingredients"]["files"]["arm.file"]["path"] == str(arm)
    assert set(exp["ingredients"]["versions"]) >= {"fitsmc", "numpy", "numba", "scipy"}
    before = (out / RUNS_FILE).read_bytes()
    arm.write_text(arm.read_text().replace("mass = 9.0", "mass = 9.5", 1))     # same path, another plant
    with pytest.raises(ValueError, match=r"another experiment; refusing to resume \(changed: files\.arm\.file content \(sha256\)"):
        run_montecarlo(C.parse_config(d), 2, out, resume=True, **_quiet())
    assert (out / RUNS_FILE).read_bytes() == before


def test_resume_refuses_other_versions_and_other_config_values(tmp_path, monkeypatch):
    d = mc_dict(t_final=0.05)
    out = tmp_path / "o"
    run_montecarlo(C.parse_config(d), 1, out, **_quiet())
    real = MC.experiment._versions()
    monkeypatch.setattr(MC.experiment, "_versions", lambda: {**real, "numba": "0.0.1"})
    with pytest.raises(ValueError, match=r'versions\.numba: "' + real["numba"].replace(".", r"\.") + r'" -> "0\.0\.1"'):
        run_montecarlo(C.parse_config(d), 2, out, resume=True, **_quiet())
    monkeypatch.undo()
    d["nominal"]["mass_scale"] = 0.9
    with pytest.raises(ValueError, match=r"config\.nominal\.mass_scale: 0\.8 -> 0\.9"):
        run_montecarlo(C.parse_config(d), 2, out, resume=True, **_quiet())


def test_a_worker_with_other_versions_records_its_run_as_failed():
    cfg = C.parse_config(mc_dict())
    base = C.config_to_dict(cfg)
    ing = MC.experiment_ingredients(base, 0)
    expect = {"id": "parent", "files": ing["files"], "versions": {**ing["versions"], "numpy": "1.0"}}
    rec = MC.run_one(base, 0, 0, expect)
    assert rec["status"] == "failed" and rec["experiment"] == "parent"
    assert "differs from the experiment" in rec["message"] and "versions.numpy" in rec["message"]


# ============================================================================ B3: runs.jsonl
@pytest.mark.parametrize("bad, needle", [
    ({"run": 1.7}, "run = 1.7 is not an integer"), ({"run": "3"}, 'run = "3" is not an integer'),
    ({"run": True}, "run = true is not an integer"), ({"run": -1}, "run = -1"),
    ({"run": 10}, "a larger --runs continues it"), ({"metrics_null": None}, "metrics an object"),
    ({"status": "maybe"}, "status"), ({"extra": 1}, "unknown key(s) extra"), ({"drop": "seed"}, "missing key(s) seed"),
    ({"metric": "x"}, "metrics.itae = \"x\" is not a number"), ({"controllers": []}, "controllers"),
])
def test_strict_records_name_the_line(tmp_path, bad, needle):
    r = _rec(1)
    if "metrics_null" in bad:
        r["controllers"]["pid"]["metrics"] = None
    elif "drop" in bad:
        del r[bad["drop"]]
    elif "metric" in bad:
        r["controllers"]["pid"]["metrics"]["itae"] = bad["metric"]
    else:
        r.update(bad)
    p = tmp_path / RUNS_FILE
    p.write_text(_line(_rec(0)) + _line(r))
    with pytest.raises(ValueError, match=r"line 2 is not a run record: .*" + needle.replace("(", r"\(").replace(")", r"\)")
                       .replace(".", r"\.").replace("[", r"\[")):
        scan_runs(p, runs=10)


def test_non_json_numbers_and_deep_nesting_are_one_line_errors(tmp_path):
    p = tmp_path / RUNS_FILE
    for text in (_line(_rec(0)).replace('"run": 0', '"run": Infinity'), _line(_rec(0)).replace("0.1", "NaN"),
                 "[" * 100_000 + "]" * 100_000 + "\n"):
        p.write_text(text)
        with pytest.raises(ValueError, match="line 1 is not a run record"):
            scan_runs(p, runs=10)


def test_duplicates_identical_are_tolerated_conflicting_are_an_error(tmp_path):
    p = tmp_path / RUNS_FILE
    p.write_text(_line(_rec(0)) + _line(_rec(1)) + _line(_rec(0, wall_time_s=9.0, worker="other:2")))
    assert sorted(scan_runs(p, 10).records) == [0, 1]
    p.write_text(_line(_rec(0)) + _line(_rec(1)) + _line(_rec(0, status="failed", message="x")))
    with pytest.raises(ValueError, match=r"line 3 holds run 0 again with other content than line 1 \(differs in message, status\)"):
        scan_runs(p, 10)


def test_resume_into_another_experiments_folder_changes_nothing(tmp_path):
    d = mc_dict(t_final=0.05)
    out = tmp_path / "o"
    run_montecarlo(C.parse_config(d), 1, out, **_quiet())
    path = out / RUNS_FILE
    with path.open("ab") as fh:
        fh.write(b'{"run": 1, "exp')                       # a torn tail that a resume would cut
    before = {f: (out / f).read_bytes() for f in (RUNS_FILE, EXPERIMENT_FILE)}
    with pytest.raises(ValueError, match="another experiment"):
        run_montecarlo(C.parse_config(d), 2, out, resume=True, seed=5, **_quiet())
    assert {f: (out / f).read_bytes() for f in before} == before


def test_resume_reports_each_repair_and_keeps_an_unterminated_record(tmp_path):
    d = mc_dict(t_final=0.05)
    out = tmp_path / "o"
    cfg = C.parse_config(d)
    run_montecarlo(cfg, 2, out, **_quiet())
    path = out / RUNS_FILE
    full = path.read_bytes()
    path.write_bytes(full[:-1])                             # the last record lost only its newline
    notes = []
    s = run_montecarlo(cfg, 2, out, resume=True, report=notes.append, **_quiet())
    assert notes == [f"{RUNS_FILE}: completed the last record (run 1) with its missing newline"]
    assert path.read_bytes() == full and s["execution"]["computed_runs"] == 0
    path.write_bytes(full + b'{"run": 2, "st')
    notes.clear()
    s = run_montecarlo(cfg, 3, out, resume=True, report=notes.append, **_quiet())
    assert notes == [f"{RUNS_FILE}: dropped a torn last line of 14 bytes"] and s["notes"] == notes
    assert s["execution"]["computed_runs"] == 1 and sorted(scan_runs(path, 3).records) == [0, 1, 2]


# ============================================================================ C3: --scheduler
class _Server:
    """A TCP server on 127.0.0.1 that accepts and either never answers or sends ``reply``; it
    stops by itself after ``life`` seconds."""

    def __init__(self, reply: bytes | None = None, life: float = 20.0):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.reply, self.stop_at, self.conns = reply, time.monotonic() + life, []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while time.monotonic() < self.stop_at:
            try:
                c, _ = self.sock.accept()
            except (socket.timeout, OSError):
                continue
            self.conns.append(c)
            if self.reply is not None:
                try:
                    c.sendall(self.reply)
                except OSError:
                    pass
        self.close()

    def close(self):
        self.stop_at = 0
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("reply, needle", [(None, "sent no Dask handshake within 2 s"),
                                           (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 3,
                                            "not the Dask protocol"),
                                           # plausible lengths, garbage inside (distributed would size a buffer by it)
                                           (struct.pack("<QQQ", 16, 1, 2**60), "not a Dask handshake"),
                                           (struct.pack("<QQQ", 17, 1, 1) + b"\xff", "not a Dask handshake")])
def test_scheduler_that_never_answers_or_answers_garbage_is_a_one_line_error(tmp_path, capsys, monkeypatch, reply, needle):
    monkeypatch.setattr(MC.execution, "CONNECT_TIMEOUT_S", 2.0)
    srv = _Server(reply)
    try:
        p = write_cfg(tmp_path, mc_dict(t_final=0.05))
        t0 = time.monotonic()
        rc = main(["montecarlo", str(p), "--runs", "1", "--scheduler", f"tcp://127.0.0.1:{srv.port}",
                   "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
        assert time.monotonic() - t0 < 25
    finally:
        srv.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0] and "Dask scheduler" in err[0], err
    assert "Traceback" not in capsys.readouterr().err


def test_scheduler_port_without_a_server_is_a_one_line_error(tmp_path, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    p = write_cfg(tmp_path, mc_dict(t_final=0.05))
    assert main(["montecarlo", str(p), "--runs", "1", "--scheduler", f"tcp://127.0.0.1:{port}", "--out",
                 str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot connect" in err[0], err


# ============================================================================ C4: workers capped
def test_workers_are_capped_by_cores_and_memory():
    cfg = C.parse_config(mc_dict())
    per = MC.worker_bytes(cfg)
    assert MC.WORKER_BASE_BYTES < per < 2 * MC.WORKER_BASE_BYTES
    n, msg = MC.cap_workers(32, cfg, cores=2, available=64 * 2**30)
    assert n == 2 and msg == "--workers 32 capped to 2 (2 CPU cores)"
    n, msg = MC.cap_workers(8, cfg, cores=16, available=int(3.5 * per))
    assert n == 3 and "available memory" in msg and "per worker" in msg
    assert MC.cap_workers(2, cfg, cores=4, available=64 * 2**30) == (2, None)
    assert MC.cap_workers(4, cfg, cores=4, available=1)[0] == 1      # never below one
    # a long fine log costs memory: 3600 s at 1 kHz on 4 joints
    d = mc_dict()
    d["sim"]["t_final"] = 3600.0
    assert MC.worker_bytes(C.parse_config(d)) > 4 * 2**30


# ============================================================================ B4: workers
def _descendants(pid):
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


# far more runs than the test lets finish: forked workers compute 50 of these in about a second
def _start_batch(tmp_path, runs=2000, start="auto"):
    p = write_cfg(tmp_path, mc_dict(t_final=2.0))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), MC.START_ENV: start}
    proc = subprocess.Popen([str(SCRIPT), "montecarlo", str(p), "--runs", str(runs), "--workers", "2", "--out",
                             str(tmp_path / "o"), "--quiet", "--no-plots"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env)
    t0 = time.monotonic()
    workers = []
    while time.monotonic() - t0 < 60:
        # spawned workers run multiprocessing's spawn_main, forked ones the parent's command line
        workers = [c for c in _descendants(proc.pid) if c.ppid() == proc.pid
                   and "resource_tracker" not in " ".join(c.cmdline())]
        if len(workers) >= 2:
            break
        if proc.poll() is not None:
            pytest.fail(f"montecarlo exited early: {proc.stderr.read().decode()}")
        time.sleep(0.1)
    assert len(workers) >= 2, "the workers did not start"
    time.sleep(1.0)                      # let them reach their initializer
    return proc, _descendants(proc.pid)


def _gone(procs, within=20.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < within:
        alive = [p for p in procs if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


@pytest.mark.slow
@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_sigkill_of_the_parent_ends_its_workers(tmp_path, start):
    proc, kids = _start_batch(tmp_path, start=start)
    try:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        alive = _gone(kids)
        assert not alive, f"workers outlived their parent: {[p.pid for p in alive]}"
    finally:
        for k in kids:
            try:
                k.kill()
            except psutil.NoSuchProcess:
                pass


@pytest.mark.slow
@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_sigterm_of_the_parent_stops_its_workers_and_exits_143(tmp_path, start):
    proc, kids = _start_batch(tmp_path, start=start)
    try:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(30)
        alive = _gone(kids)                  # before reading stderr: a live worker holds the pipe open
        assert not alive, f"workers outlived their parent: {[p.pid for p in alive]}"
        err = proc.communicate(timeout=10)[1].decode()
        assert rc == 143 and "terminated (SIGTERM)" in err and "Traceback" not in err, err
    finally:
        for k in kids:
            try:
                k.kill()
            except psutil.NoSuchProcess:
                pass


@pytest.mark.slow
def test_a_lost_worker_is_retried_once_then_reported_failed(tmp_path, monkeypatch):
    cfg = C.parse_config(mc_dict(t_final=0.05))
    notes = []
    # the worker of run 1 dies at its first attempt only: the retry computes it
    monkeypatch.setenv(MC.CRASH_ENV, "1@0")
    s = run_montecarlo(cfg, 3, tmp_path / "once", workers=64, progress=False, plots=False, report=notes.append)
    recs = scan_runs(tmp_path / "once" / RUNS_FILE, 3).records
    assert sorted(recs) == [0, 1, 2] and all(r["status"] == "ok" for r in recs.values()), recs
    assert s["failed_count"] == 0
    assert any(n.startswith("--workers 64 capped to") for n in notes), notes
    assert any("a worker process was lost" in n and "retried alone" in n for n in notes), notes
    # dies at every attempt: failed after the retry, the others ok, no traceback
    monkeypatch.setenv(MC.CRASH_ENV, "1")
    s = run_montecarlo(cfg, 3, tmp_path / "twice", workers=2, progress=False, plots=False, report=notes.append)
    recs = scan_runs(tmp_path / "twice" / RUNS_FILE, 3).records
    assert recs[1]["status"] == "failed" and recs[1]["message"] == "worker lost twice"
    assert recs[0]["status"] == "ok" and recs[2]["status"] == "ok"
    assert s["failed_runs"] == [1]
    assert any("run(s) 1 failed (worker lost twice)" in n for n in notes), notes


def test_the_number_of_sample_keys_is_bounded():
    d = mc_dict()
    d["montecarlo"]["sample"] = {f"nominal.k{i}": {"dist": "uniform", "low": 0, "high": 1} for i in range(C.MAX_SAMPLE_KEYS + 1)}
    t0 = time.monotonic()
    with pytest.raises(C.ConfigError, match=f"montecarlo.sample has {C.MAX_SAMPLE_KEYS + 1} keys; at most {C.MAX_SAMPLE_KEYS}"):
        C.parse_config(d)
    assert time.monotonic() - t0 < 10


@pytest.mark.slow
def test_an_error_raised_in_a_worker_or_on_dask_is_a_failed_run_not_a_traceback(tmp_path, monkeypatch):
    from distributed import LocalCluster

    cfg = C.parse_config(mc_dict(t_final=0.05))
    monkeypatch.setenv(MC.CRASH_ENV, "1:raise")
    s = run_montecarlo(cfg, 3, tmp_path / "pool", workers=2, progress=False, plots=False, report=lambda m: None)
    recs = scan_runs(tmp_path / "pool" / RUNS_FILE, 3).records
    assert s["failed_runs"] == [1] and "error in the worker: RuntimeError: test crash of run 1" in recs[1]["message"]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tcp://",
                      dashboard_address=None) as cluster:
        s = run_montecarlo(cfg, 3, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False, plots=False)
    recs = scan_runs(tmp_path / "dask" / RUNS_FILE, 3).records
    assert s["failed_runs"] == [1] and "error on the cluster: RuntimeError: test crash of run 1" in recs[1]["message"]
    assert recs[0]["status"] == "ok" and recs[2]["status"] == "ok"


def test_resume_without_or_with_a_corrupt_experiment_file_is_refused(tmp_path):
    d = mc_dict(t_final=0.05)
    out = tmp_path / "o"
    run_montecarlo(C.parse_config(d), 1, out, **_quiet())
    before = (out / RUNS_FILE).read_bytes()
    for text, needle in ((None, "missing, so the runs"), ("[1, ", "unreadable"), ('{"id": NaN}', "unreadable"),
                         ("[]", "not a JSON object")):
        if text is None:
            (out / EXPERIMENT_FILE).unlink()
        else:
            (out / EXPERIMENT_FILE).write_text(text)
        with pytest.raises(ValueError, match=needle):
            run_montecarlo(C.parse_config(d), 2, out, resume=True, **_quiet())
        assert (out / RUNS_FILE).read_bytes() == before


def test_time_grid_keys_need_a_choice_and_pairs_are_checked_at_opposite_ends(tmp_path):
    """Hostile test: sampling sim.t_final uniformly made every run fail (torn horizons), and
    tau_static low with tau_coulomb high failed a third of the runs; both are now refused up front."""
    from fitsmc import config as C
    from fitsmc.montecarlo.sampling import validate_batch

    def cfg_with(sample):
        d = {"name": "g", "arm": {"joints": 2}, "sim": {"t_final": 0.2, "dt_plant": 1e-4, "control_period": 1e-3},
             "reference": {"final": 0.2}, "montecarlo": {"controllers": ["ctc"], "sample": sample}}
        return C.parse_config(d)

    with pytest.raises(C.ConfigError, match='time-grid key can only be sampled with dist = "choice"'):
        validate_batch(cfg_with({"sim.t_final": {"dist": "uniform", "low": 0.2, "high": 0.3}}))
    with pytest.raises(C.ConfigError, match="sim.t_final.*0.2505"):
        validate_batch(cfg_with({"sim.t_final": {"dist": "choice", "values": [0.2, 0.2505, 0.3]}}))
    assert validate_batch(cfg_with({"sim.t_final": {"dist": "choice", "values": [0.2, 0.3]}})) == 2
    with pytest.raises(C.ConfigError, match='"friction.tau_static" = 7 with "friction.tau_coulomb" = 8.5'):
        validate_batch(cfg_with({"friction.tau_static": {"dist": "uniform", "low": 7.0, "high": 9.0},
                                 "friction.tau_coulomb": {"dist": "uniform", "low": 6.0, "high": 8.5}}))


def test_scheduler_without_distributed_names_the_extra(monkeypatch):
    """distributed is the optional [cluster] extra: without it --scheduler is one clear line."""
    import sys

    from fitsmc.montecarlo.execution import connect_dask

    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    with pytest.raises(ValueError, match=r"pip install 'fitsmc\[cluster\]'"):
        connect_dask("tcp://127.0.0.1:1", timeout=1.0)


# ============================================================================ quasi-random designs
def _qmc_cfg(sampler, design_runs, sample):
    from fitsmc import config as C

    d = {"name": "q", "arm": {"joints": 2}, "sim": {"t_final": 0.2, "dt_plant": 1e-4, "control_period": 1e-3},
         "reference": {"final": 0.2},
         "montecarlo": {"controllers": ["ctc"], "sampler": sampler, "design_runs": design_runs, "sample": sample}}
    return C.parse_config(d)


def test_latin_hypercube_puts_one_run_in_every_stratum_of_every_value():
    from fitsmc.montecarlo.sampling import sample_run

    N = 16
    cfg = _qmc_cfg("lhs", N, {"nominal.payload": {"dist": "uniform", "low": 0.5, "high": 1.5},
                              "nominal.mass_scale": {"dist": "loguniform", "low": 0.8, "high": 1.25, "per_joint": True}})
    runs = [sample_run(cfg, 3, i) for i in range(N)]
    pay = np.array([r["nominal.payload"] for r in runs])
    assert sorted(np.floor((pay - 0.5) / 1.0 * N).astype(int)) == list(range(N))
    for j in range(2):
        u = (np.log([r["nominal.mass_scale"][j] for r in runs]) - np.log(0.8)) / (np.log(1.25) - np.log(0.8))
        assert sorted(np.floor(u * N).astype(int)) == list(range(N))
    # deterministic: the same design in another call (another process computes it from the seed alone)
    assert [sample_run(cfg, 3, i) for i in range(N)] == runs
    assert [sample_run(cfg, 4, i) for i in range(N)] != runs


def test_sobol_design_is_low_discrepancy_and_maps_every_distribution():
    from scipy.stats import qmc

    from fitsmc.montecarlo.sampling import sample_run

    N = 64
    cfg = _qmc_cfg("sobol", N, {"nominal.payload": {"dist": "uniform", "low": 0.0, "high": 1.0},
                                "nominal.com_scale": {"dist": "normal", "mean": 1.0, "std": 0.05, "low": 0.9, "high": 1.1},
                                "nominal.inertia_scale": {"dist": "choice", "values": [0.9, 1.0, 1.1]}})
    runs = [sample_run(cfg, 0, i) for i in range(N)]
    u = np.array([r["nominal.payload"] for r in runs])[:, None]
    rand = np.random.default_rng(0).random((N, 1))
    assert qmc.discrepancy(u) < qmc.discrepancy(rand)
    assert all(0.9 <= r["nominal.com_scale"] <= 1.1 for r in runs)
    assert {r["nominal.inertia_scale"] for r in runs} == {0.9, 1.0, 1.1}


def test_a_design_needs_its_size_and_the_run_count_must_match(tmp_path, capsys):
    from fitsmc import config as C
    from fitsmc.cli import main

    with pytest.raises(C.ConfigError, match="montecarlo.design_runs"):
        _qmc_cfg("lhs", None, {})
    cfg = tmp_path / "q.toml"
    cfg.write_text('name = "q"\n[arm]\njoints = 2\n[friction]\nmodel = "none"\n[sim]\nt_final = 0.02\ndt_plant = 1e-3\n'
                   '[montecarlo]\ncontrollers = ["ctc"]\nsampler = "lhs"\ndesign_runs = 3\n'
                   '[montecarlo.sample]\n"nominal.payload" = { dist = "uniform", low = 0.5, high = 1.5 }\n')
    assert main(["montecarlo", str(cfg), "--runs", "2", "--workers", "1", "--out", str(tmp_path / "a"), "--quiet",
                 "--no-plots"]) == 2
    assert "design_runs = 3" in capsys.readouterr().err
    assert main(["montecarlo", str(cfg), "--runs", "3", "--workers", "1", "--out", str(tmp_path / "b"), "--quiet",
                 "--no-plots"]) == 0
    recs = [json.loads(x) for x in (tmp_path / "b" / "runs.jsonl").read_text().splitlines()]
    pay = sorted(r["sample"]["nominal.payload"] for r in recs)
    assert [int((p - 0.5) * 3) for p in pay] == [0, 1, 2]

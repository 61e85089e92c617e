"""Outputs are never torn or mixed (issue 9, B2).

Every file goes through :func:`fitsmc.io.atomic_path` (temporary name, fsync, ``os.replace``);
the commands that write ``--out`` hold a lock on it and write ``manifest.json`` last.  These
tests check the set left in ``--out`` after a second writer, a kill at every point of the save,
a full disk and an earlier run with other outputs.
"""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fitsmc import io
from fitsmc.cli import main
from fitsmc.simulation import SimResult

ROOT = Path(__file__).resolve().parents[1]
CTC = ROOT / "configs" / "ctc-step.toml"
SCRIPT = Path(sys.executable).with_name("fitsmc")
FILES = ["metrics.json", "response.png", "result.csv", "result.npz", "tool_path.png"]


try:
    from helpers import short_config, short_config_text  # noqa: F401
except ImportError:  # tests/ importable as a package
    from tests.helpers import short_config, short_config_text  # noqa: F401


def assert_consistent(out: Path, *, killed: bool = False) -> dict | None:
    """No torn file under a final name; if a manifest exists, it lists one run's complete set.

    Returns the manifest (None when there is none: no complete set is claimed).  Only a SIGKILL
    (``killed``) may leave temporary files (never under a final name; the next run removes them)."""
    if not killed:
        assert not [p.name for p in out.iterdir() if io.TMP_TAG in p.name], "temporary files left"
    if (out / "result.npz").exists():
        SimResult.load_npz(out / "result.npz")                 # never a torn .npz
    if (out / "metrics.json").exists():
        json.loads((out / "metrics.json").read_text())          # never a torn JSON
    if not (out / io.MANIFEST_NAME).exists():
        return None
    man = io.check_output_set(out)                              # sizes and SHA-256 match
    names = {f["name"] for f in man["files"]}
    if {"result.npz", "metrics.json"} <= names:
        res = SimResult.load_npz(out / "result.npz")
        metrics = json.loads((out / "metrics.json").read_text())
        assert res.meta["config_hash"] == metrics["meta"]["config_hash"] == man["config_hash"], "mixed set"
    return man


# ============================================================================ the writer
def test_atomic_path_replaces_whole_or_not_at_all(tmp_path):
    p = tmp_path / "a.txt"
    io.write_text_atomic(p, "old\n")
    with pytest.raises(RuntimeError):
        with io.atomic_open(p) as fh:
            fh.write("new, half")
            raise RuntimeError("killed mid-way")
    assert p.read_text() == "old\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]
    io.write_text_atomic(p, "new\n")
    assert p.read_text() == "new\n"
    assert p.stat().st_mode & 0o777 == 0o666 & ~io._UMASK     # the usual mode, not mkstemp's 0600


def test_full_disk_leaves_no_truncated_file(tmp_path, monkeypatch):
    """A write that fails with ENOSPC half-way: the final name keeps its old content."""
    p = tmp_path / "x.npz"
    np.savez(p, a=np.zeros(3))
    old = p.read_bytes()
    real = np.savez_compressed

    def full(file, **kw):
        real(file, **kw)
        with open(file, "r+b") as fh:
            fh.truncate(50)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.raises(io.OutputError, match=r"cannot write .*x\.npz: No space left on device"):
        with io.atomic_path(p) as tmp:
            np.savez_compressed(tmp, a=np.ones(1000))
    assert p.read_bytes() == old
    assert sorted(x.name for x in tmp_path.iterdir()) == ["x.npz"]


# ============================================================================ simulate end to end
def test_manifest_lists_this_runs_files_and_stale_outputs_are_removed(tmp_path, capsys):
    cfg = short_config(tmp_path)
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 0
    man = assert_consistent(out)
    assert [f["name"] for f in man["files"]] == FILES
    assert man["command"] == "simulate" and man["exit_code"] == 0
    assert man["config"]["sha256"] == io.sha256_file(cfg)
    assert man["fitsmc_version"]
    # a second run without plots: response.png of the first is removed, the manifest lists 3 files
    cfg2 = short_config(tmp_path, "short2.toml", t_final=0.03)
    assert main(["simulate", str(cfg2), "--out", str(out), "--quiet", "--no-plots"]) == 0
    man = assert_consistent(out)
    assert [f["name"] for f in man["files"]] == ["metrics.json", "result.csv", "result.npz"]
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "result.csv", "result.npz"]
    assert man["config"]["sha256"] == io.sha256_file(cfg2)
    capsys.readouterr()


def test_a_failed_run_has_a_manifest_with_its_exit_code(tmp_path, capsys):
    text = short_config(tmp_path).read_text().replace("omega = 20.0", "omega = 9.0e4")
    cfg = tmp_path / "unstable.toml"
    cfg.write_text(text.replace("dt_plant = 0.0001", "dt_plant = 0.001")
                   .replace("control_period = 0.0001", "control_period = 0.001"))
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--no-plots"]) == 1
    capsys.readouterr()
    man = assert_consistent(out)
    assert man["exit_code"] == 1 and man["status"] == "diverged"


@pytest.mark.parametrize("command", ["simulate", "compare", "montecarlo", "reproduce"])
def test_second_writer_is_refused_naming_the_holder(tmp_path, capsys, command):
    """A held lock on --out: the second command exits 2 with one line naming the holder's pid,
    before it writes anything."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    cfg = str(ROOT / "configs" / "realistic.toml")
    argv = {"simulate": ["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet"],
            "compare": ["compare", cfg, "--out", str(out), "--quiet"],
            "montecarlo": ["montecarlo", cfg, "--runs", "1", "--workers", "1", "--out", str(out), "--quiet"],
            "reproduce": ["reproduce", "--out", str(out), "--quiet"]}[command]
    holder = io.OutputSession(out, command="holder")
    try:
        before = sorted(p.name for p in out.iterdir())
        assert main(argv) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and f"pid {os.getpid()}" in err[0] and "in use by another fitsmc process" in err[0], err
        assert sorted(p.name for p in out.iterdir()) == before
    finally:
        holder.close()
    assert not (out / io.LOCK_NAME).exists()      # released and removed


def test_second_process_is_refused(tmp_path):
    """The lock holds across processes (the console script against a lock held here)."""
    out = tmp_path / "out"
    out.mkdir()
    with io.OutputSession(out, command="holder"):
        proc = subprocess.run([str(SCRIPT), "simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet"],
                              capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and f"(pid {os.getpid()})" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_two_simulate_processes_on_one_out(tmp_path):
    """Two writers started together (different configs): one may be refused (exit 2), the set left
    is the complete output of exactly one of them."""
    out = tmp_path / "out"
    cfgs = [short_config(tmp_path, f"c{k}.toml", t_final=0.05 + 0.02 * k) for k in range(2)]
    for trial in range(2):
        procs = [subprocess.Popen([str(SCRIPT), "simulate", str(c), "--out", str(out), "--quiet"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cfgs]
        codes = []
        for p in procs:
            _, err = p.communicate(timeout=300)
            codes.append(p.returncode)
            assert "Traceback" not in err
            if p.returncode == 2:
                assert "in use by another fitsmc process" in err
        assert 0 in codes and set(codes) <= {0, 2}, codes
        man = assert_consistent(out)
        assert man is not None and man["config"]["sha256"] in {io.sha256_file(c) for c in cfgs}


# ============================================================================ kills and full disks
class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs but ``finally`` blocks (which only unlock)."""


def _count_replaces(tmp_path, monkeypatch, argv) -> int:
    n = [0]
    real = os.replace

    def counting(a, b):
        n[0] += 1
        return real(a, b)

    monkeypatch.setattr(os, "replace", counting)
    assert main(argv) == 0
    monkeypatch.setattr(os, "replace", real)
    return n[0]


def test_kill_at_every_rename_never_leaves_a_mixture(tmp_path, monkeypatch, capsys):
    """An earlier complete set (config A, with plots), then a run of config B killed before its
    k-th rename, for every k: a manifest is either absent (no complete set claimed) or lists one
    run's files with matching hashes; no file is torn; the next run cleans up."""
    out = tmp_path / "out"
    a = short_config(tmp_path, "a.toml")
    b = short_config(tmp_path, "b.toml", t_final=0.03)
    argv_b = ["simulate", str(b), "--out", str(out), "--quiet"]
    n = _count_replaces(tmp_path, monkeypatch, ["simulate", str(a), "--out", str(out), "--quiet"])
    assert n == len(FILES) + 1                  # the outputs, then the manifest
    real = os.replace
    for k in range(n + 1):
        assert main(["simulate", str(a), "--out", str(out), "--quiet"]) == 0
        calls = [0]

        def dying(src, dst, k=k):
            if calls[0] == k:
                raise Killed()
            calls[0] += 1
            return real(src, dst)

        monkeypatch.setattr(os, "replace", dying)
        if k < n:
            with pytest.raises(Killed):
                main(argv_b)
        else:
            assert main(argv_b) == 0
        monkeypatch.setattr(os, "replace", real)
        man = assert_consistent(out) if k < n else io.check_output_set(out)
        if k < n:
            assert man is None, f"killed before rename {k}: a manifest claims a complete set"
        else:
            assert man["config"]["sha256"] == io.sha256_file(b)
        assert not (out / io.LOCK_NAME).exists()
    capsys.readouterr()


@pytest.mark.slow
def test_sigkill_at_random_points(tmp_path):
    """SIGKILL of the console script at spread-out moments of a run into a folder holding an
    earlier complete set: afterwards no torn file, and a manifest only for a complete set."""
    out = tmp_path / "out"
    a = short_config(tmp_path, "a.toml")
    b = short_config(tmp_path, "b.toml", t_final=0.03)
    t0 = time.perf_counter()
    subprocess.run([str(SCRIPT), "simulate", str(b), "--out", str(tmp_path / "probe"), "--quiet"], check=True,
                   capture_output=True, timeout=300)
    wall = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    for frac in sorted(rng.uniform(0.5, 1.05, size=4)):
        assert main(["simulate", str(a), "--out", str(out), "--quiet"]) == 0
        p = subprocess.Popen([str(SCRIPT), "simulate", str(b), "--out", str(out), "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            p.wait(timeout=frac * wall)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait()
        man = assert_consistent(out, killed=True)
        if man is not None:
            assert man["config"]["sha256"] in (io.sha256_file(a), io.sha256_file(b))
    # the next run removes the killed run's temporary files and writes a complete set
    assert main(["simulate", str(a), "--out", str(out), "--quiet"]) == 0
    assert assert_consistent(out) is not None


@pytest.mark.parametrize("victim", ["result.npz", "result.csv", "metrics.json", "response.png"])
def test_full_disk_during_simulate_is_one_line_and_no_torn_file(tmp_path, monkeypatch, capsys, victim):
    out = tmp_path / "out"
    cfg = short_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = os.fsync

    def full_disk(fd):
        target = os.readlink(f"/proc/self/fd/{fd}")
        if os.path.basename(target).startswith(f".{victim}{io.TMP_TAG}"):
            os.truncate(target, max(1, os.fstat(fd).st_size // 2))   # half reached the disk, then ENOSPC
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    monkeypatch.setattr(os, "fsync", full_disk)
    code = main(["simulate", str(short_config(tmp_path, "b.toml", t_final=0.03)), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert code == 1
    assert len(err) == 1 and victim in err[0] and "No space left on device" in err[0], err
    assert (out / victim).read_bytes() == before[victim]        # the old file, whole
    man = assert_consistent(out)
    # before the first rename the earlier set is untouched and still complete; after it, no manifest
    assert man is None or man["config"]["sha256"] == io.sha256_file(cfg)


def test_internal_error_exit_3_with_a_trace_file(tmp_path, monkeypatch, capsys):
    import fitsmc.build

    def boom(cfg):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(fitsmc.build, "build", boom)
    out = tmp_path / "out"
    assert main(["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fitsmc: internal error: ZeroDivisionError: a bug"), err
    assert "Traceback" not in err
    trace = Path(re.search(r"full traceback in (\S+)", lines[0]).group(1))
    text = trace.read_text()
    assert "Traceback" in text and "ZeroDivisionError" in text and "boom" in text
    trace.unlink()
    assert not (out / io.MANIFEST_NAME).exists() and not (out / io.LOCK_NAME).exists()


# ============================================================================ the other writers
def test_compare_and_montecarlo_write_a_manifest(tmp_path, capsys):
    cfg = short_config(tmp_path)
    out = tmp_path / "cmp"
    assert main(["compare", str(cfg), "--controllers", "pid,ctc", "--out", str(out), "--quiet"]) == 0
    man = assert_consistent(out)
    assert man["command"] == "compare"
    assert {f["name"] for f in man["files"]} == {"compare.csv", "compare.json", "compare.md", "compare_joints.csv",
                                                 "compare_position.png", "compare_error.png", "compare_torque.png"}
    mc = tmp_path / "mc.toml"
    mc.write_text(cfg.read_text() + '\n[montecarlo]\nseed = 0\ncontrollers = ["ctc"]\n')
    out = tmp_path / "mc"
    assert main(["montecarlo", str(mc), "--runs", "2", "--workers", "1", "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    man = assert_consistent(out)
    assert man["command"] == "montecarlo"
    assert {f["name"] for f in man["files"]} == {"experiment.json", "runs.jsonl", "summary.json", "summary.md"}
    capsys.readouterr()


def test_a_refused_command_leaves_the_earlier_set_complete(tmp_path, capsys):
    """A command that fails before writing (a missing arm file) keeps the earlier manifest."""
    out = tmp_path / "out"
    assert main(["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(short_config(tmp_path).read_text().replace('preset = "ed7220c"', 'file = "no-such-arm.toml"'))
    assert main(["simulate", str(bad), "--out", str(out), "--quiet"]) == 2
    assert [f["name"] for f in assert_consistent(out)["files"]] == FILES
    capsys.readouterr()


def test_a_hostile_old_manifest_removes_nothing_outside_out(tmp_path, capsys):
    """Stale-file removal only touches plain file names inside --out that the old manifest listed."""
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / "sub").mkdir()
    (out / "mine.txt").write_text("mine")
    names = ["../victim.txt", str(victim), "sub", "", ".", "a/../../victim.txt", io.LOCK_NAME, "mine.txt"]
    (out / io.MANIFEST_NAME).write_text(json.dumps({"format": io.MANIFEST_FORMAT, "files": [{"name": n} for n in names]
                                                    + [{"name": 3}, "x", None]}))
    assert main(["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert victim.read_text() == "keep" and (out / "sub").is_dir()
    assert not (out / "mine.txt").exists()          # listed by the earlier run, not rewritten: removed
    assert_consistent(out)
    # a manifest that is not JSON, or nested 100,000 deep, is simply replaced
    for text in ("{", "[" * 100_000 + "]" * 100_000):
        (out / io.MANIFEST_NAME).write_text(text)
        assert main(["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet", "--no-plots"]) == 0
        assert assert_consistent(out) is not None
    capsys.readouterr()


def test_writers_keep_their_names_without_a_suffix(tmp_path):
    from fitsmc import config as C
    from fitsmc.build import build

    res = build(C.load_config(short_config(tmp_path, t_final=0.002))).simulate()
    assert res.save_npz(tmp_path / "r") == tmp_path / "r.npz"
    SimResult.load_npz(tmp_path / "r.npz")
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".toml") == ["r.npz"]


def test_out_holding_another_commands_outputs_is_refused(tmp_path, capsys):
    """simulate into a Monte Carlo folder used to delete runs.jsonl silently (hostile test)."""
    cfg = short_config(tmp_path)
    mc = tmp_path / "mc.toml"
    mc.write_text(cfg.read_text() + '\n[montecarlo]\nseed = 0\ncontrollers = ["ctc"]\n')
    out = tmp_path / "mc"
    assert main(["montecarlo", str(mc), "--runs", "1", "--workers", "1", "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    capsys.readouterr()
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds the outputs of 'fitsmc montecarlo'" in err[0]
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert_consistent(out)
    # the same command may replace its own outputs
    assert main(["montecarlo", str(mc), "--runs", "1", "--workers", "1", "--out", str(out), "--quiet",
                 "--no-plots", "--resume"]) == 0


def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = short_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", "", "--quiet"]) == 2
    assert "--out: give a directory" in capsys.readouterr().err
    assert not (tmp_path / "result.npz").exists()

"""Third hostile pass (issues 11 and 13): the defects found by attacking the MuJoCo plant, the
animation, ``--set``, ``--format``/``--figure-format`` and ``fitsmc info``, one regression test
per defect class (docs/reliability.md, "Third hostile pass")."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main

from helpers import ROOT, short_config

PAPER = ROOT / "configs" / "paper.toml"
REALISTIC = ROOT / "configs" / "realistic.toml"
#: the paper scenario cut to 20 control periods without the network (no training): a cheap run
TINY = ["--set", "sim.t_final=0.002", "--set", 'estimator={kind = "none"}']


def _one_line_exit_2(capsys, code):
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("fitsmc: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


# ------------------------------------------------------------------ refused commands leave no new --out
def _refuse_compare_engine(out):
    return main(["compare", str(REALISTIC), "--controllers", "pid", "--engines", "bullet", "--out", str(out),
                 "--quiet", "--no-plots"])


def _refuse_compare_controller(out):
    return main(["compare", str(REALISTIC), "--controllers", "pid,pid", "--out", str(out), "--quiet", "--no-plots"])


def _refuse_missing_mujoco(out):
    return main(["simulate", str(PAPER), *TINY, "--set", "plant.engine=mujoco", "--out", str(out), "--quiet"])


@pytest.mark.parametrize("refuse", [_refuse_compare_engine, _refuse_compare_controller, _refuse_missing_mujoco],
                         ids=["compare-engines", "compare-controllers", "simulate-mujoco-missing"])
def test_a_refused_command_leaves_no_new_out_folder(tmp_path, capsys, monkeypatch, refuse):
    """Bad input found after ``--out`` was created (a bad ``--engines``, a duplicate controller,
    a missing optional package found while building) used to leave the new, empty folders."""
    from fitsmc import plant_mujoco

    def missing():
        raise plant_mujoco.MissingExtraError("plant.engine = \"mujoco\" needs the MuJoCo package (blocked by the test)")

    monkeypatch.setattr(plant_mujoco, "import_mujoco", missing)
    out = tmp_path / "a" / "b" / "out"
    _one_line_exit_2(capsys, refuse(out))
    assert not (tmp_path / "a").exists()
    # a folder that existed before, with the files of an earlier run, is left exactly as it was
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "notes.txt").write_text("mine")
    _one_line_exit_2(capsys, refuse(keep))
    assert sorted(p.name for p in keep.iterdir()) == ["notes.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_line_exit_2(capsys, refuse(empty))
    assert empty.is_dir()


# ------------------------------------------------------------------ --set: bare words, paths, broken literals
@pytest.mark.parametrize("text, key, value", [
    ("arm.file=my_arm.toml", ("arm", "file"), "my_arm.toml"),
    ("arm.file=../robots/ed 7220c.toml", ("arm", "file"), "../robots/ed 7220c.toml"),
    ("arm.file=/abs/arm.toml", ("arm", "file"), "/abs/arm.toml"),
    ("estimator.file=nets/w.npz", ("estimator", "file"), "nets/w.npz"),
    ("observer.kind=red", ("observer", "kind"), "red"),
    ("name=écrou", ("name",), "écrou"),
    ("sim.t_final=0x10", ("sim", "t_final"), 16),          # TOML's own literals stay TOML
    ("sim.t_final=1 # s", ("sim", "t_final"), 1),
])
def test_set_takes_a_bare_word_or_path_as_a_string(text, key, value):
    """A path typed without TOML quotes (``--set arm.file=my_arm.toml``) used to be refused as
    "not a TOML value"; only words of letters, digits, ``_`` and ``-`` were strings."""
    assert C.parse_override(text) == (key, value)


@pytest.mark.parametrize("text", ["sim.t_final=1.5s", "sim.t_final=0.2=3", "reference.final=[1, 2",
                                  "name=\"open", "name=a=b", "sim.q0=-0.5 rad", "arm=x]", "sim.t_final=+",
                                  "name=two\nlines", "name=tab\there", "name=bell\x07"])
def test_set_refuses_a_broken_literal(text):
    with pytest.raises(C.ConfigError, match=r"not a TOML value .*quote a string"):
        C.parse_override(text)


def test_set_relative_file_resolves_against_the_working_directory(tmp_path, monkeypatch):
    """A relative path typed on the command line names a file where the user is, as every other
    command-line path does (it used to resolve against the config's folder); paths written in
    the file still resolve against the config's folder."""
    from test_inputs import _arm_text

    cfg_dir, here = tmp_path / "cfg", tmp_path / "here"
    cfg_dir.mkdir()
    here.mkdir()
    (here / "arm.toml").write_text(_arm_text(5))
    (cfg_dir / "arm.toml").write_text(_arm_text(5).replace('name = "j0_', 'name = "other_', 1))
    cfg = short_config(cfg_dir)
    monkeypatch.chdir(here)
    assert C.load_config(cfg, overrides=["arm.file=arm.toml"]).arm.file == str(here / "arm.toml")
    assert C.load_config(cfg, overrides=['arm={file = "arm.toml", joints = 5}']).arm.file == str(here / "arm.toml")
    cfg.write_text(cfg.read_text().replace('preset = "ed7220c"', 'preset = "ed7220c"\nfile = "arm.toml"'))
    assert C.load_config(cfg).arm.file == str(cfg_dir / "arm.toml")
    assert C.load_config(cfg, overrides=["arm.joints=5"]).arm.file == str(cfg_dir / "arm.toml")
    with pytest.raises(C.ConfigError, match=re.escape(str(here / "nope.toml"))):
        C.load_config(cfg, overrides=["arm.file=nope.toml"])


# ------------------------------------------------------------------ every file a command says it wrote exists
def _wrote(stdout: str) -> tuple[Path, list[str]]:
    """``(folder, names)`` of the ``wrote FOLDER/a, b, c`` line of a command's output."""
    line = next(x for x in stdout.splitlines() if x.startswith("wrote ") or "; wrote " in x)
    first, *others = line.split("wrote ", 1)[1].split(", ")
    return Path(first).parent, [Path(first).name] + others


@pytest.mark.parametrize("fmt", ["pdf", "svg,pdf"])
def test_compare_lists_the_files_it_wrote(tmp_path, capsys, fmt):
    """compare's summary line used to name compare_*.png whatever --figure-format said, and
    never its result files."""
    out = tmp_path / "cmp"
    code = main(["compare", str(PAPER), *TINY, "--controllers", "pid", "--out", str(out), "--quiet",
                 "--figure-format", fmt, "--format", "npz,mat"])
    assert code == 0
    folder, names = _wrote(capsys.readouterr().out)
    assert folder == out
    on_disk = {p.name for p in out.iterdir()} - {"manifest.json"}
    assert set(names) == on_disk
    assert {"result_pid.npz", "result_pid.mat"} <= set(names)
    assert not [n for n in names if n.endswith(".png")]


def test_simulate_lists_the_files_it_wrote(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", str(PAPER), *TINY, "--out", str(out), "--quiet", "--figure-format", "pdf",
                 "--format", "mat,npz,npz"]) == 0
    folder, names = _wrote(capsys.readouterr().out)
    assert folder == out and set(names) == {p.name for p in out.iterdir()} - {"manifest.json"}
    assert sorted(names) == sorted(["result.mat", "result.npz", "metrics.json", "response.pdf", "tool_path.pdf"])


def test_figure_files_follow_the_active_formats():
    from fitsmc.plots import figure_files, figure_formats

    assert figure_files(["a", "b"]) == ["a.png", "b.png"]
    with figure_formats(("pdf", "svg")):
        assert figure_files(["a"]) == ["a.pdf", "a.svg"]
    assert figure_files(["a"], ("svg",)) == ["a.svg"]


# ------------------------------------------------------------------ MuJoCo: a divergence names what diverged
def test_a_mujoco_divergence_by_acceleration_names_qacc():
    """MuJoCo's instability test (|qacc| > 1e10) stops a run whose state is still bounded; the
    message used to say "state became non-finite or exceeded 1e10" next to q = 142 rad."""
    pytest.importorskip("mujoco")
    from fitsmc.build import run_config

    cfg = C.load_config(REALISTIC, overrides=["sim.t_final=0.1", 'estimator={kind = "none"}',
                                              'controller={kind = "ctc", omega = 1500.0}', 'actuator={kind = "ideal"}',
                                              "plant.engine=mujoco"])
    res = run_config(cfg, throw=False)
    assert res.status == "diverged"
    j = int(re.search(r"joint (\d+)", res.message).group(1))
    bounded = all(np.isfinite(x) and abs(x) <= 1e10 for x in (res.q[-1, j], res.qd[-1, j]))
    q, qd = (float(v) for v in re.search(r"q = (\S+) rad, qd = (\S+) rad/s", res.message).groups())
    if abs(q) <= 1e10 and abs(qd) <= 1e10 and bounded:
        assert "qacc" in res.message and "QACC" in res.message, res.message
    else:   # pragma: no cover - the state itself diverged first on this machine
        assert "state became non-finite" in res.message


# ------------------------------------------------------------------ --set of a kind: how to replace the table
def test_set_of_a_kind_says_how_to_replace_the_table(capsys):
    """``--set estimator.kind=none`` on the paper config keeps its seven network keys, which are
    then unknown: seven errors without the way out (``--set 'estimator={kind = "none"}'``)."""
    with pytest.raises(C.ConfigError) as exc:
        C.load_config(PAPER, overrides=["estimator.kind=none"])
    msg = str(exc.value)
    assert msg.startswith("--set estimator.kind changes only the kind") and "estimator.inputs: unknown key" in msg
    assert "--set 'estimator={kind = \"none\"}'" in msg
    assert C.load_config(PAPER, overrides=['estimator={kind = "none"}']).estimator.kind == "none"
    # the hint's own advice works, and an unrelated error gets no hint
    with pytest.raises(C.ConfigError) as exc:
        C.load_config(PAPER, overrides=["observer.kind=red", "sim.t_final=-1"])
    assert not str(exc.value).startswith("--set") and "sim.t_final" in str(exc.value)
    code = main(["simulate", str(PAPER), "--set", "estimator.kind=none", "--out", "/nonexistent/never", "--quiet"])
    err = _one_line_exit_2(capsys, code)
    assert "replace the table instead" in err


# ------------------------------------------------------------------ animate --out: a folder, a path through a file
def test_animate_out_that_is_a_folder_or_under_a_file(tmp_path, capsys):
    """``--out DIR`` said "unknown extension" and ``--out FILE/x.gif`` "the folder FILE does not
    exist"; both now say what the path is, before anything is loaded."""
    (tmp_path / "f.txt").write_text("x")
    code = main(["animate", str(tmp_path / "missing.npz"), "--out", str(tmp_path), "--quiet"])
    assert "is a directory" in _one_line_exit_2(capsys, code)
    code = main(["animate", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "f.txt" / "x.gif"), "--quiet"])
    assert "f.txt is a file, not a folder" in _one_line_exit_2(capsys, code)


# ------------------------------------------------------------------ info: the kernel count under NUMBA_CACHE_DIR
def test_info_counts_every_package_folders_cache_under_numba_cache_dir(tmp_path):
    """Under ``NUMBA_CACHE_DIR`` numba keeps each source folder's cache in a sibling folder;
    ``fitsmc info`` counted the loop's folder only (0 of 68 kernels after a warm-up)."""
    import numba.core.caching as caching

    import fitsmc
    from fitsmc.envinfo import _package_cache_dirs

    pkg = Path(fitsmc.__file__).resolve().parent
    loop_dir = tmp_path / caching._CacheLocator.get_suitable_cache_subpath(str(pkg / "loop.py"))
    dirs = _package_cache_dirs(loop_dir)
    # the oracle: numba's own naming, for a source file of every folder of the package
    want = {tmp_path / caching._CacheLocator.get_suitable_cache_subpath(str(next(d.glob("*.py"))))
            for d in [pkg, *pkg.rglob("*")] if d.is_dir() and "__pycache__" not in d.parts and any(d.glob("*.py"))}
    assert set(dirs) == want and loop_dir in dirs and len(dirs) > 5
    # beside the sources: every folder's __pycache__
    beside = _package_cache_dirs(pkg / "__pycache__")
    assert pkg / "__pycache__" in beside and pkg / "arm" / "__pycache__" in beside


# ------------------------------------------------------------------ report.md names only files that exist
@pytest.mark.slow
def test_a_pdf_only_report_names_only_files_it_wrote(tmp_path):
    """``reproduce --figure-format pdf`` linked the PDFs but its Files section still named
    ``tool_path.png``, which was never written: every file name report.md mentions must exist."""
    out = tmp_path / "paper"
    assert main(["reproduce", "--set", "sim.t_final=0.2", "--figure-format", "pdf", "--out", str(out), "--quiet"]) == 0
    md = (out / "report.md").read_text()
    named = set(re.findall(r"[\w.-]+\.(?:png|svg|pdf|npz|csv|json)\b", md))
    assert named and not [n for n in named if n.endswith((".png", ".svg"))]
    missing = [n for n in sorted(named) if not (out / n).is_file()]
    assert not missing, missing


# ------------------------------------------------------------------ animate: only the arm of a stored config matters
def test_animate_a_result_whose_other_tables_this_version_refuses(tmp_path):
    """An ``.npz`` written by another fitsmc version, with a controller key this one does not
    know, was refused ("its stored config is not valid here") though only its arm is drawn."""
    from fitsmc import animate as A
    from fitsmc.result import SimResult

    out = tmp_path / "run"
    assert main(["simulate", str(PAPER), *TINY, "--out", str(out), "--quiet", "--no-plots", "--format", "npz"]) == 0
    res = SimResult.load_npz(out / "result.npz")
    res.config["controller"]["renamed_gain"] = 1.0
    res.config["future_table"] = {"x": 1}
    res.save_npz(tmp_path / "other.npz")
    info = A.animate(tmp_path / "other.npz", tmp_path / "a.gif", fps=10, dpi=30)
    assert info["frames"] >= 1 and (tmp_path / "a.gif").stat().st_size > 0
    # a bad arm table is still refused by name
    res.config["arm"]["joints"] = 99
    res.save_npz(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"stored config is not valid here: .*arm\.joints"):
        A.animate(tmp_path / "bad.npz", tmp_path / "b.gif")


# ------------------------------------------------------------------ summaries state the run's own time span
def test_summary_states_the_logged_time_span(tmp_path):
    """A run started at t0 = 2 s (``simulate(..., t0=2)``, or a window of a log) was summarised
    as "0 .. 2.002 s"."""
    import dataclasses

    from fitsmc.result import SimResult

    out = tmp_path / "run"
    assert main(["simulate", str(PAPER), *TINY, "--out", str(out), "--quiet", "--no-plots", "--format", "npz"]) == 0
    res = SimResult.load_npz(out / "result.npz")
    late = dataclasses.replace(res, time=res.time + 2.0)
    assert "(21 samples, 2 .. 2.002 s, 4 joints)" in late.summary().splitlines()[0]
    assert "21 samples, 2 .. 2.002 s, 4 joints" in late._repr_html_()
    empty = dataclasses.replace(res, **{k: getattr(res, k)[:0] for k in SimResult.ARRAYS},
                                signals={k: v[:0] for k, v in res.signals.items()})
    assert "(0 samples, 0 .. 0 s, 4 joints)" in empty.summary()


# ------------------------------------------------------------------ montecarlo: a bad --scheduler writes nothing
@pytest.mark.parametrize("address", ["nonsense", "tcp://127.0.0.1:{port}"], ids=["malformed", "nobody-listens"])
def test_a_bad_scheduler_is_refused_before_the_batch_touches_out(tmp_path, capsys, address):
    """``--scheduler nonsense`` and a port nobody listens on were found only after
    experiment.json and an empty runs.jsonl were written into ``--out`` (then exit 2)."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    cfg = short_config(tmp_path)
    cfg.write_text(cfg.read_text() + '\n[montecarlo]\ncontrollers = ["ctc"]\n')
    new, old = tmp_path / "new" / "mc", tmp_path / "old"
    old.mkdir()
    for out in (new, old):
        code = main(["montecarlo", str(cfg), "--runs", "1", "--scheduler", address.format(port=port), "--out", str(out),
                     "--quiet", "--no-plots"])
        assert "--scheduler" in _one_line_exit_2(capsys, code)
    assert not (tmp_path / "new").exists()
    assert list(old.iterdir()) == []


def test_montecarlo_without_mujoco_is_refused_before_the_batch(tmp_path, capsys, monkeypatch):
    """``plant.engine = "mujoco"`` without MuJoCo ran the whole batch, every run failing with
    the same MissingExtraError, into a new experiment folder (exit 1)."""
    from fitsmc import plant_mujoco

    def missing():
        raise plant_mujoco.MissingExtraError("plant.engine = \"mujoco\" needs the MuJoCo package (blocked by the test)")

    monkeypatch.setattr(plant_mujoco, "import_mujoco", missing)
    cfg = short_config(tmp_path)
    cfg.write_text(cfg.read_text() + '\n[plant]\nengine = "mujoco"\n\n[montecarlo]\ncontrollers = ["ctc"]\n')
    out = tmp_path / "mc"
    code = main(["montecarlo", str(cfg), "--runs", "2", "--workers", "1", "--out", str(out), "--quiet", "--no-plots"])
    assert "needs the MuJoCo package" in _one_line_exit_2(capsys, code)
    assert not out.exists()


# ------------------------------------------------------------------ a figure saved by path keeps that path
def test_a_figure_saved_by_path_is_written_under_that_name(tmp_path):
    """``result.plot("fig.JPG")`` wrote ``fig.jpg`` (and returned it), not the file asked for."""
    from fitsmc.plots import figure_formats, new_figure, save_figure

    fig, ax = new_figure()
    ax.plot([0, 1], [0, 1])
    assert save_figure(fig, tmp_path / "a.JPG") == [tmp_path / "a.JPG"]
    assert save_figure(fig, tmp_path / "b") == [tmp_path / "b.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.JPG", "b.png"]
    with figure_formats(("svg", "pdf")):          # the active formats replace the suffix
        assert save_figure(fig, tmp_path / "c.png") == [tmp_path / "c.svg", tmp_path / "c.pdf"]
    with pytest.raises(ValueError, match="Format 'xyz' is not supported"):
        save_figure(fig, tmp_path / "d.xyz")
    assert not list(tmp_path.glob("d*"))


def test_animate_of_a_compare_folder_names_its_result_files(tmp_path, capsys):
    """``fitsmc animate results/compare`` said only "a folder without result.npz"; a compare
    folder holds result_<controller>.npz (with --format npz)."""
    (tmp_path / "result_pid.npz").write_bytes(b"")
    (tmp_path / "result_fitsmc_mujoco.npz").write_bytes(b"")
    code = main(["animate", str(tmp_path), "--out", str(tmp_path / "a.gif"), "--quiet"])
    err = _one_line_exit_2(capsys, code)
    assert "without result.npz" in err and "it holds result_fitsmc_mujoco.npz, result_pid.npz: give one" in err


# ------------------------------------------------------------------ result headers are strict JSON
def test_result_headers_are_strict_json_with_a_non_finite_meta_value(tmp_path):
    """A suspect run's ``meta["sanity"]`` holds ``value: NaN`` for a non-finite signal; the
    ``.npz``/``.mat`` header carried the ``NaN`` literal, which strict JSON readers (MATLAB's
    jsondecode) refuse."""
    import scipy.io

    from fitsmc.result import SimResult

    out = tmp_path / "run"
    assert main(["simulate", str(PAPER), *TINY, "--out", str(out), "--quiet", "--no-plots", "--format", "npz"]) == 0
    res = SimResult.load_npz(out / "result.npz")
    res.meta["sanity"] = [{"check": "non_finite", "value": float("nan"), "bound": float("inf")}]
    res.meta["peak"] = np.float64("-inf")

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c} in the header"))

    npz = res.save_npz(tmp_path / "r.npz")
    h = strict(str(np.load(npz)["header"][()]))
    assert h["meta"]["sanity"][0]["value"] is None and h["meta"]["peak"] is None
    mat = scipy.io.loadmat(res.save_mat(tmp_path / "r.mat"), squeeze_me=True)
    assert strict(str(mat["header"]))["meta"]["sanity"][0]["bound"] is None
    back = SimResult.load_npz(npz)
    assert back.meta["sanity"][0]["check"] == "non_finite" and np.array_equal(back.q, res.q)

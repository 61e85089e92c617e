"""Tests of the command line: help, ``fitsmc simulate`` outputs, and one-line errors (exit 2).

Most cases call :func:`fitsmc.cli.main` in process (fast); one runs the installed console
script in a subprocess to check the entry point, the exit code and that nothing is written
outside ``--out``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.simulation import SimResult

ROOT = Path(__file__).resolve().parents[1]
CTC = ROOT / "configs" / "ctc-step.toml"
SCRIPT = Path(sys.executable).with_name("fitsmc")


try:
    from helpers import short_config, short_config_text  # noqa: F401
except ImportError:  # tests/ importable as a package
    from tests.helpers import short_config, short_config_text  # noqa: F401


def strict_json(text: str):
    def bad(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=bad)


def listing(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ============================================================================ help
def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    for word in ("simulate", "reproduce", "info", "--version"):
        assert word in out


def test_simulate_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["simulate", "--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    for word in ("config", "--out", "--quiet", "--no-plots"):
        assert word in out


def test_version(capsys):
    import fitsmc

    with pytest.raises(SystemExit) as ei:
        main(["--version"])
    assert ei.value.code == 0
    assert capsys.readouterr().out.strip() == f"fitsmc {fitsmc.__version__}"


# ============================================================================ simulate
def test_simulate_writes_every_output(tmp_path, capsys, monkeypatch):
    cfg = short_config(tmp_path)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    # the wall time is reported
    assert re.search(r"plant steps simulated in \d+\.\d+ s", cap.out), cap.out
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "response.png", "result.csv",
                                                     "result.npz", "tool_path.png"]
    assert listing(work) == set()                    # nothing written in the working directory

    res = SimResult.load_npz(out / "result.npz")
    assert res.success and len(res.time) == 51 and res.time[-1] == pytest.approx(0.05)
    assert res.config["sim"]["t_final"] == 0.05

    metrics = strict_json((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert set(metrics["joints"]) == set(res.joint_names)
    walls = metrics["wall_time_s"]
    assert all(isinstance(v, float) and math.isfinite(v) and v >= 0 for v in walls.values())
    assert {"simulation", "build", "total"} <= set(walls)
    assert metrics["meta"]["config_hash"] == res.meta["config_hash"]

    lines = (out / "result.csv").read_text().splitlines()
    assert lines[0].startswith("time [s],q.waist [rad]") and len(lines) == 52
    assert np.loadtxt(out / "result.csv", delimiter=",", skiprows=1).shape[0] == 51

    assert (out / "response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_no_plots_skips_the_figure(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["simulate", str(short_config(tmp_path)), "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert not (out / "response.png").exists() and (out / "result.npz").is_file()


def test_console_script_writes_only_under_out(tmp_path):
    """The installed entry point end to end, with a clean working directory."""
    assert SCRIPT.is_file(), SCRIPT
    work = tmp_path / "cwd"
    work.mkdir()
    shutil.copy(short_config(tmp_path), work / "short.toml")
    before = listing(work)
    proc = subprocess.run([str(SCRIPT), "simulate", "short.toml", "--out", "run"], cwd=work,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    after = listing(work)
    new = after - before
    assert new == {"run", "run/result.npz", "run/result.csv", "run/metrics.json", "run/response.png",
                   "run/tool_path.png", "run/manifest.json"}, new
    assert re.search(r"simulated in \d+\.\d+ s", proc.stdout)


def test_failed_run_exits_1_and_still_writes_the_prefix(tmp_path, capsys):
    text = short_config(tmp_path).read_text().replace("omega = 20.0", "omega = 9.0e4")
    cfg = tmp_path / "unstable.toml"
    cfg.write_text(text.replace("dt_plant = 0.0001", "dt_plant = 0.001")
                   .replace("control_period = 0.0001", "control_period = 0.001"))
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--no-plots"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fitsmc: run failed: diverged at plant step")
    res = SimResult.load_npz(out / "result.npz")
    assert res.status == "diverged" and len(res.time) >= 1
    assert strict_json((out / "metrics.json").read_text())["status"] == "diverged"


# ============================================================================ input errors
def _bad_config(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("case", [
    "unknown option", "unknown command", "missing arguments", "missing config", "bad value",
    "unknown key", "out is a file", "missing arm file", "invalid toml",
])
def test_input_errors_exit_2_with_one_line(tmp_path, capsys, case):
    out = str(tmp_path / "out")
    good = str(short_config(tmp_path))
    args, needle = {
        "unknown option": (["simulate", good, "--out", out, "--bogus"], "unrecognized arguments: --bogus"),
        "unknown command": (["simulat"], "invalid choice: 'simulat'"),
        "missing arguments": (["simulate"], "the following arguments are required: config, --out"),
        "missing config": (["simulate", str(tmp_path / "nope.toml"), "--out", out], "nope.toml: no such config file"),
        "bad value": (["simulate", str(_bad_config(tmp_path, '[controller]\nkind = "fitsmc"\nexponent = 1.5\n', "value.toml")),
                       "--out", out], "controller.exponent: must be less than 1 (got 1.5)"),
        "unknown key": (["simulate", str(_bad_config(tmp_path, "[sim]\nfoo = 1\n", "key.toml")), "--out", out],
                        "sim.foo: unknown key"),
        "out is a file": (["simulate", good, "--out", good], "--out " + good + ": exists and is not a directory"),
        "missing arm file": (["simulate", str(_bad_config(tmp_path, '[arm]\nfile = "no-such-arm.toml"\n', "arm.toml")),
                              "--out", out], "arm.file = 'no-such-arm.toml': no such file"),
        "invalid toml": (["simulate", str(_bad_config(tmp_path, "[sim\n")), "--out", out], "invalid TOML"),
    }[case]
    assert main(args) == 2
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("fitsmc: error: ") and needle in lines[0], lines[0]
    assert "Traceback" not in cap.out + cap.err
    if case not in ("out is a file", "missing arm file"):    # the latter fails after --out is made
        assert not Path(out).exists()


def test_usage_error_in_a_subprocess_has_no_traceback(tmp_path):
    bad = _bad_config(tmp_path, "[sim]\ndt_plant = -1\n")
    proc = subprocess.run([str(SCRIPT), "simulate", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fitsmc: error: ") and "sim.dt_plant" in lines[0]
    assert "Traceback" not in proc.stdout + proc.stderr


def test_warmup_compiles_every_block(capsys):
    """`fitsmc warmup` (run by `make install`) compiles every block's step for each joint count
    (the steps the loop calls, LazyComponent.for_count) and the loop for each count."""
    from fitsmc import _jit, controller, estimator, observer, reference, sensors  # noqa: F401
    from fitsmc.warmup import WARM_JOINTS, components

    assert main(["warmup", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "numba cache warm: 20 blocks for 1, 2, 3, 4, 5, 6, 7 joints (140 steps" in out
    import fitsmc.estimator.compensation as comp
    comps = components()
    for mod in (reference, sensors, observer, comp, controller.fitsmc, controller.pid):
        for obj in vars(mod).values():
            if isinstance(obj, _jit.LazyComponent):
                assert obj in comps
                assert all(obj.compiled_for(n) for n in WARM_JOINTS) or _jit.JIT_DISABLED
    # and the loop for every joint count of the ED-7220C preset (one compiled loop per count)
    if not _jit.JIT_DISABLED:
        from fitsmc.cli_commands import WARM_JOINTS
        from fitsmc.loop import run_loop

        counts = {len(sig[-1]) for sig in run_loop.overloads}
        assert set(WARM_JOINTS) <= counts and WARM_JOINTS == (1, 2, 3, 4, 5, 6, 7)


def test_readme_one_liner_works_after_import_fitsmc(tmp_path):
    """The README's `fitsmc.build.run_config(fitsmc.config.load_config(...))` after a bare
    `import fitsmc` (it raised AttributeError: the subpackages were not attributes)."""
    import subprocess
    import sys

    cfg = tmp_path / "c.toml"
    cfg.write_text('[arm]\njoints = 2\n[friction]\nmodel = "none"\n[sim]\nt_final = 0.01\ndt_plant = 1e-3\n'
                   '[controller]\nkind = "ctc"\n')
    code = ("import fitsmc; r = fitsmc.build.run_config(fitsmc.config.load_config(%r)); print(r.status)" % str(cfg))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "ok"
    import fitsmc

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        fitsmc.nope


def test_config_list_show_copy_for_pip_users(tmp_path, capsys):
    """The bundled configs are reachable without the repository: list, show, copy (refusing to
    overwrite), and the copy is the very file a run uses."""
    from importlib import resources

    assert main(["config", "list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ("paper", "ctc-step", "realistic"))
    assert main(["config", "show", "paper"]) == 0
    bundled = resources.files("fitsmc").joinpath("configs", "paper.toml").read_text(encoding="utf-8")
    assert capsys.readouterr().out == bundled
    dest = tmp_path / "mine.toml"
    assert main(["config", "copy", "paper", str(dest)]) == 0
    assert dest.read_text(encoding="utf-8") == bundled
    C.load_config(dest)
    capsys.readouterr()
    assert main(["config", "copy", "paper", str(dest)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert main(["config", "copy", "realistic.toml", str(dest), "--force"]) == 0
    assert main(["config", "show", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a bundled config; one of ctc-step, panda, paper, realistic, ur5" in err[0]


def test_an_error_raised_while_handling_ctrl_c_is_an_interruption(monkeypatch, tmp_path, capsys):
    # CI: SIGINT inside numba's first compile surfaced as a TypeError of the half-built dispatcher
    # and was reported as a usage error (exit 2); its context still holds the KeyboardInterrupt
    import fitsmc.cli as cli

    def broken(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise TypeError("_get_wrapper_address() missing 1 required positional argument: 'sig'")

    monkeypatch.setattr(cli, "cmd_simulate", broken)
    cfg = tmp_path / "c.toml"
    cfg.write_text("")
    assert cli.main(["simulate", str(cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["fitsmc: interrupted"]
    monkeypatch.setattr(cli, "cmd_simulate", lambda a: (_ for _ in ()).throw(TypeError("bad value")))
    assert cli.main(["simulate", str(cfg), "--out", str(tmp_path / "o2"), "--quiet"]) == 2

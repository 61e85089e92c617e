"""``fitsmc tune`` (issue 12): search-space validation, determinism, pruning, resume after SIGKILL,
re-runnable trial configs, the TOML writer, and the realistic preset's motor-side encoder."""

from __future__ import annotations

import json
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
from fitsmc.tune import run_tune, study_name
from fitsmc.tune.toml import dumps

from helpers import ROOT, short_config_text

SCRIPT = Path(sys.executable).with_name("fitsmc")

TUNE = '''
[tune]
weights = { itae_rad_s2 = 1.0, final_tool_error_mm = 0.5 }
startup_trials = 3
[tune.space.ctc]
omega = { low = 5.0, high = 60.0, log = true }
zeta = { low = 0.3, high = 2.0 }
'''


def _cfg_text(extra=TUNE, **sim):
    return short_config_text(**{"t_final": 0.1, "control_period": 1e-3, **sim}) + extra


def _write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _study(out, controller="ctc"):
    import optuna

    return optuna.load_study(study_name=study_name(controller), storage=f"sqlite:///{out / 'study.db'}")


def _finished_params(study):
    return [t.params for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
            if t.state.name in ("COMPLETE", "PRUNED")]


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("space, expect", [
    ("omegax = { low = 1.0, high = 2.0 }", "tune.space.ctc.omegax: not a gain of controller 'ctc'"),
    ("omega = { low = 3.0, high = 1.0 }", "low (3) must be < high (1)"),
    ("omega = { low = 0.0, high = 1.0, log = true }", "log = true needs low > 0"),
    ("omega = { low = 1e-9, high = 1.0 }", "tune.space.ctc.omega.low = 1e-09 is outside the gain's range"),
    ("omega = { low = 1.0, high = 1e9 }", "tune.space.ctc.omega.high = 1e+09 is outside the gain's range"),
    ("omega = { low = 1.0 }", "tune.space.ctc.omega.high"),
    ("omega = { low = 1.0, high = 2.0, step = 1 }", "step"),
])
def test_space_errors_one_line_exit_2(tmp_path, capsys, space, expect):
    p = _write(tmp_path, _cfg_text(f"\n[tune.space.ctc]\n{space}\n"))
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fitsmc: error:") and expect in err[0], err
    assert "Traceback" not in err[0]


@pytest.mark.parametrize("extra, argv, expect", [
    ("\n[tune.space.nosuch]\nomega = { low = 1.0, high = 2.0 }\n", [], "tune.space.nosuch: 'nosuch' is not a controller kind"),
    ("\n[tune.space.ctc]\n", [], "tune.space.ctc: names no gain"),
    ("\n[tune]\nweights = { foo = 1.0 }\n", [], "tune.weights: 'foo' is not a metric"),
    ("\n[tune]\nweights = { itae_rad_s2 = 0.0 }\n", [], "at least one weight must be > 0"),
    ("\n[tune]\nt_final = 0.0105\n", [], "tune.t_final = 0.0105 s is not a whole number"),
    ("\n[tune.space.fitsmc]\nswitch = { low = 1.0, high = 2.0 }\n", [], "is not a number"),
    (TUNE, ["--controller", "smc"], "no [tune.space.smc] table"),
    (TUNE, ["--controller", "nope"], "--controller 'nope': not one of"),
    (TUNE, ["--trials", "0"], "--trials 0: must be an integer in [1, 100000]"),
    (TUNE, ["--workers", "0"], "--workers 0"),
    (TUNE, ["--seed", "-1"], "--seed -1"),
    (TUNE, ["--resume"], "there is no study to continue"),
    (TUNE, ["--storage", "notaurl"], "--storage 'notaurl': not a database URL"),
    (TUNE, ["--storage", "foo://x/y"], "--storage foo://x/y: cannot open"),
    (TUNE, ["--storage", "sqlite://", "--resume"], "in-memory database"),
])
def test_tune_input_errors(tmp_path, capsys, extra, argv, expect):
    p = _write(tmp_path, _cfg_text(extra))
    args = {"--controller": "ctc", "--trials": "2", "--out": str(tmp_path / "o")}
    for k, v in zip(argv[::2], argv[1::2] + [None]):
        args[k] = v
    flat = [x for k, v in args.items() for x in ((k,) if v is None else (k, v))]
    assert main(["tune", str(p)] + flat) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err


@pytest.mark.parametrize("content", [b"hello\n", bytes(range(256)) * 8, b"SQLite format 2\x00" + b"\x00" * 100])
@pytest.mark.parametrize("resume", [False, True])
def test_corrupt_study_db_is_one_line_and_left_alone(tmp_path, capsys, content, resume):
    p = _write(tmp_path, _cfg_text())
    out = tmp_path / "o"
    out.mkdir()
    (out / "study.db").write_bytes(content)
    argv = ["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(out), "--quiet"]
    assert main(argv + (["--resume"] if resume else [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not an SQLite database" in err[0], err
    assert (out / "study.db").read_bytes() == content
    assert not (out / "trials").exists()


def test_resume_on_an_empty_dir_creates_no_study(tmp_path, capsys):
    p = _write(tmp_path, _cfg_text())
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(out), "--quiet", "--resume"]) == 2
    assert "no study to continue" in capsys.readouterr().err
    assert not (out / "study.db").exists() and not (out / "trials").exists()
    # a storage path that is a directory, an --out that is a file
    (tmp_path / "d.db").mkdir()
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(tmp_path / "o2"), "--quiet",
                 "--storage", f"sqlite:///{tmp_path / 'd.db'}"]) == 2
    assert "is not a file" in capsys.readouterr().err
    (tmp_path / "f").write_text("x")
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(tmp_path / "f"), "--quiet"]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err


def test_fixed_scales_make_the_objective_independent_of_the_untuned_gains(tmp_path):
    from fitsmc.tune import _score

    text = _cfg_text(TUNE.replace("startup_trials = 3", "startup_trials = 3\nscales = { itae_rad_s2 = 0.01 }"))
    tune = C.parse_config(tomllib.loads(text)).tune
    out = {"status": "ok", "message": "", "reasons": {}, "torque_use": None,
           "metrics": {"itae_rad_s2": 0.02, "final_tool_error_mm": 3.0}}
    a, _, _ = _score(tune, out, {"itae_rad_s2": 1.0, "final_tool_error_mm": 2.0})
    b, _, _ = _score(tune, out, {"itae_rad_s2": 5.0, "final_tool_error_mm": 2.0})
    # itae over its fixed scale (2.0) + 0.5 x tool error over the untuned run's (0.5 x 1.5)
    assert a == b == [pytest.approx(2.0 + 0.75)]
    with pytest.raises(C.ConfigError, match="tune.scales: 'foo' is not a metric"):
        C.parse_config(tomllib.loads(_cfg_text(TUNE + "\n").replace("startup_trials = 3", "scales = { foo = 1.0 }")))
    with pytest.raises(C.ConfigError, match="tune.scales.itae_rad_s2"):
        C.parse_config(tomllib.loads(_cfg_text(TUNE).replace("startup_trials = 3", "scales = { itae_rad_s2 = 0.0 }")))
    # the realistic preset's objective is the same function for every controller
    real = C.load_config(ROOT / "configs" / "realistic.toml").tune
    assert set(real.scales) == {k for k, w in real.weights.items() if w > 0}


def test_scenarios_run_the_monte_carlo_samples_and_combine_them(tmp_path):
    from fitsmc.montecarlo.experiment import run_one
    from fitsmc.tune import evaluate_scenarios, scenario_configs, trial_config

    mc = ('\n[montecarlo]\ncontrollers = ["ctc"]\n[montecarlo.sample]\n'
          '"plant.friction_scale.tau_coulomb" = { dist = "uniform", low = 0.9, high = 1.1, per_joint = true }\n'
          '"nominal.mass_scale" = { dist = "uniform", low = 0.8, high = 1.2 }\n')
    text = _cfg_text(TUNE.replace("startup_trials = 3", "startup_trials = 3\nscenarios = 3") + mc)
    cfg = C.parse_config(tomllib.loads(text))
    d = trial_config(cfg, "ctc", {"omega": 20.0, "zeta": 1.0})
    ds = scenario_configs(cfg, d)
    assert len(ds) == 3 and len({json.dumps(x["plant"], sort_keys=True) for x in ds}) == 3
    res = evaluate_scenarios(cfg, d)
    # each scenario is the Monte Carlo's run i of the same gains: the metrics are their mean
    base = C.config_to_dict(C.parse_config(d))
    runs = [run_one(base, i, cfg.tune.scenario_seed)["controllers"]["ctc"]["metrics"] for i in range(3)]
    assert cfg.tune.scenario_seed != cfg.montecarlo.seed   # a Monte Carlo of the result tests unseen samples
    for k in ("itae_rad_s2", "final_tool_error_mm"):
        assert res["metrics"][k] == pytest.approx(np.mean([r[k] for r in runs]), rel=1e-12), k
    assert [m["itae_rad_s2"] for m in res["scenario_metrics"]] == pytest.approx([r["itae_rad_s2"] for r in runs], rel=1e-12)
    cmax = C.parse_config(tomllib.loads(text.replace("scenarios = 3", 'scenarios = 3\nscenario_stat = "max"')))
    assert evaluate_scenarios(cmax, d)["metrics"]["itae_rad_s2"] == pytest.approx(max(r["itae_rad_s2"] for r in runs), rel=1e-12)
    # a study on scenarios runs and re-runs deterministically
    a = run_tune(cfg, "ctc", 3, tmp_path / "a", seed=1, progress=False)
    b = run_tune(cfg, "ctc", 3, tmp_path / "b", seed=1, progress=False)
    assert a["best"] == b["best"]


@pytest.mark.parametrize("extra, expect", [
    ("", "tune.scenarios = 2: needs [montecarlo.sample]"),
    ('\n[montecarlo]\ncontrollers = ["ctc"]\n[montecarlo.sample]\n"compare.ctc.omega" = { dist = "uniform", low = 5.0, high = 9.0 }\n',
     "samples the tuned gains"),
])
def test_scenarios_need_a_sample_without_gains(tmp_path, capsys, extra, expect):
    p = _write(tmp_path, _cfg_text(TUNE.replace("startup_trials = 3", "startup_trials = 3\nscenarios = 2") + extra))
    # the config itself stays valid for every other command (a Monte Carlo may sample gains)
    C.load_config(p)
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not (tmp_path / "o" / "study.db").exists()


def test_start_from_config_enqueues_the_config_gains_first(tmp_path, capsys):
    from fitsmc.tune import start_params

    text = _cfg_text(TUNE.replace("startup_trials = 3", "startup_trials = 3\nstart_from_config = true"))
    cfg = C.parse_config(tomllib.loads(text))
    s = run_tune(cfg, "ctc", 2, tmp_path / "a", seed=0, progress=False)
    first = sorted(_study(tmp_path / "a").get_trials(), key=lambda t: t.number)[0]
    assert first.params == {"omega": cfg.controller.omega, "zeta": cfg.controller.zeta}
    assert first.user_attrs["start"] == "the config's own gains"
    # its score is the untuned run's: the best can only be as good or better
    assert s["best"]["values"][0] <= first.value
    # outside the space: not enqueued, and the note says why
    out_of = C.parse_config(tomllib.loads(text.replace("omega = { low = 5.0, high = 60.0, log = true }",
                                                        "omega = { low = 30.0, high = 60.0, log = true }")))
    assert start_params(out_of, "ctc") == (None, "omega = 20.0 is outside tune.space.ctc.omega [30, 60]")
    notes = []
    run_tune(out_of, "ctc", 1, tmp_path / "b", seed=0, progress=False, report=notes.append)
    assert any("not enqueued" in m for m in notes)


def test_per_joint_space_and_integer_gains(tmp_path):
    from fitsmc.tune import _param_names, trial_config

    cfg = C.parse_config(tomllib.loads(_cfg_text(
        "\n[tune.space.ctc]\nomega = { low = 5.0, high = 60.0, per_joint = true }\nzeta = { low = 0.5, high = 1.5 }\n")))
    names = [p for p, _, _ in _param_names(cfg.tune.space["ctc"], cfg.arm.joints)]
    assert names == [f"omega[{j}]" for j in range(5)] + ["zeta"]
    d = trial_config(cfg, "ctc", {**{f"omega[{j}]": 10.0 + j for j in range(5)}, "zeta": 0.7})
    assert d["controller"]["omega"] == [10.0, 11.0, 12.0, 13.0, 14.0] and d["controller"]["zeta"] == 0.7
    assert d["compare"]["ctc"]["omega"] == d["controller"]["omega"]   # fitsmc compare on it runs the same gains


# ---------------------------------------------------------------------------- determinism, outputs
def test_same_seed_same_trials_and_rerunnable_configs(tmp_path):
    cfg = C.parse_config(tomllib.loads(_cfg_text()))
    a = run_tune(cfg, "ctc", 5, tmp_path / "a", seed=3, progress=False)
    b = run_tune(cfg, "ctc", 5, tmp_path / "b", seed=3, progress=False)
    c = run_tune(cfg, "ctc", 5, tmp_path / "c", seed=4, progress=False)
    pa, pb, pc = (_finished_params(_study(tmp_path / x)) for x in "abc")
    assert len(pa) == 5 and pa == pb and pa != pc
    assert a["best"] == b["best"]
    # outputs: trials.csv rows = trials, best.toml re-runs with fitsmc simulate to the stored metrics
    rows = (tmp_path / "a" / "trials.csv").read_text().strip().splitlines()
    assert len(rows) == 6 and rows[0].startswith("number,state,value")
    for f in ("best.toml", "best.json", "trials.json", "history.png", "importances.png", "summary.json"):
        assert (tmp_path / "a" / f).is_file(), f
    out = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "a" / "best.toml"), "--out", str(out), "--quiet", "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())["aggregate"]
    assert m["itae_rad_s2"] == pytest.approx(a["best"]["metrics"]["itae_rad_s2"], rel=1e-12)
    # every trial's config file is a valid config holding the trial's gains
    for r in json.loads((tmp_path / "a" / "trials.json").read_text()):
        tc = C.load_config(tmp_path / "a" / r["config_file"])
        assert tc.controller.omega == pytest.approx(r["params"]["omega"])


def test_study_exists_without_resume_is_refused_and_resume_adds_trials(tmp_path, capsys):
    p = _write(tmp_path, _cfg_text())
    out = tmp_path / "o"
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "3", "--out", str(out), "--quiet"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "3", "--out", str(out), "--quiet", "--resume"]) == 0
    assert len(_finished_params(_study(out))) == 3
    assert (out / "study.db").is_file() and "study.db" in (out / "manifest.json").read_text()
    # another seed or config cannot continue the study
    capsys.readouterr()
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "4", "--out", str(out), "--quiet", "--resume",
                 "--seed", "9"]) == 2
    assert "--seed" in capsys.readouterr().err


def test_pruned_trial_keeps_its_reason(tmp_path, capsys):
    # gains far past what a 1 kHz loop can hold: every trial diverges and is pruned with the reason
    p = _write(tmp_path, _cfg_text("\n[tune]\nstartup_trials = 1\n[tune.space.ctc]\nomega = { low = 5e3, high = 9e4, log = true }\n"))
    out = tmp_path / "o"
    assert main(["tune", str(p), "--controller", "ctc", "--trials", "2", "--out", str(out), "--quiet"]) == 1
    st = _study(out)
    trials = st.get_trials()
    assert [t.state.name for t in trials] == ["PRUNED", "PRUNED"]
    for t in trials:
        assert t.user_attrs["prune_reason"].startswith("run diverged"), t.user_attrs
    rows = json.loads((out / "trials.json").read_text())
    assert all(r["prune_reason"].startswith("run diverged") for r in rows)
    assert "trials.csv" in capsys.readouterr().out


def test_pareto_objective_writes_a_front(tmp_path):
    cfg = C.parse_config(tomllib.loads(_cfg_text(TUNE.replace("weights = { itae_rad_s2 = 1.0, final_tool_error_mm = 0.5 }",
                                                              'objective = "pareto"\nobjectives = ["itae_rad_s2", "peak_torque_Nm"]'))))
    s = run_tune(cfg, "ctc", 6, tmp_path / "p", seed=0, progress=False)
    assert s["pareto_front"] and s["best"]["number"] in s["pareto_front"]
    assert (tmp_path / "p" / "pareto.png").is_file() and (tmp_path / "p" / "pareto.csv").is_file()
    vals = {t.number: t.values for t in _study(tmp_path / "p").get_trials() if t.state.name == "COMPLETE"}
    for k in s["pareto_front"]:         # no trial dominates a front member
        assert not any(all(a <= b for a, b in zip(v, vals[k])) and v != vals[k] for v in vals.values())


def test_importances_with_too_few_trials(tmp_path):
    cfg = C.parse_config(tomllib.loads(_cfg_text()))
    s = run_tune(cfg, "ctc", 1, tmp_path / "one", seed=0, progress=False)
    assert s["importances"] == {} and s["importances_method"].startswith("not computed")
    assert (tmp_path / "one" / "importances.png").is_file()


# ---------------------------------------------------------------------------- SIGKILL and resume
def _counts(out):
    import optuna

    try:
        st = _study(out)
    except Exception:
        return {}
    c = {}
    for t in st.get_trials(deepcopy=False):
        c[t.state.name] = c.get(t.state.name, 0) + 1
    return c


def _poll(out) -> tuple[dict, bool]:
    """(trial counts by state, whether a RUNNING trial has parameters) read straight from the
    study's SQLite file in one read-only query pair, about 1 ms.  ``optuna.load_study`` twice per
    poll took 50-100 ms, longer than a whole trial once the kernels got faster: a fresh-clone CI
    run saw all 10 trials finish between polls.  Reads optuna's RDB tables ``trials`` and
    ``trial_params``; a locked or not yet created database is "nothing seen yet"."""
    import sqlite3

    db = out / "study.db"
    if not db.exists():
        return {}, False
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.05)
        try:
            counts = dict(con.execute("SELECT state, COUNT(*) FROM trials GROUP BY state").fetchall())
            (with_params,) = con.execute(
                "SELECT COUNT(*) FROM trial_params p JOIN trials t ON p.trial_id = t.trial_id "
                "WHERE t.state = 'RUNNING'").fetchone()
        finally:
            con.close()
    except sqlite3.Error:
        return {}, False
    return {str(k): int(v) for k, v in counts.items()}, with_params > 0


@pytest.mark.slow
def test_resume_after_sigkill_no_trial_lost_or_repeated(tmp_path):
    # trials long enough that the poll (_poll, ~1 ms) sees a running trial on a fast, idle machine
    # too: a trial is ~30 ms at t_final = 1.2 s (at 0.3 s, with optuna's 50-100 ms poll, a
    # fresh-clone CI run finished all 8 between two polls; at 1.2 s, all 10 after the diet of 22b0aa0)
    p = _write(tmp_path, _cfg_text(t_final=1.2))
    out = tmp_path / "o"
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT / "src")}
    n = 10
    proc = subprocess.Popen([str(SCRIPT), "tune", str(p), "--controller", "ctc", "--trials", str(n), "--out", str(out),
                             "--quiet", "--seed", "1"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    try:
        while time.time() < deadline:
            c, has_params = _poll(out)
            # kill a trial that has its parameters (between ask() and the suggestions a RUNNING
            # trial has none: nothing to retry, and the next trial is sampled afresh by design)
            if c.get("COMPLETE", 0) >= 2 and c.get("RUNNING", 0) == 1 and has_params:
                break
            if proc.poll() is not None:
                pytest.fail(f"tune ended before it could be killed: {c}")
            time.sleep(0.002)
        else:
            pytest.fail("no RUNNING trial seen")
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = _counts(out)
    killed = [t for t in _study(out).get_trials() if t.state.name == "RUNNING"]
    r = subprocess.run([str(SCRIPT), "tune", str(p), "--controller", "ctc", "--trials", str(n), "--out", str(out),
                        "--quiet", "--seed", "1", "--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    st = _study(out)
    trials = st.get_trials()
    states = [t.state.name for t in trials]
    assert states.count("COMPLETE") + states.count("PRUNED") == n          # exactly the budget
    assert "RUNNING" not in states
    numbers = [t.number for t in trials]
    assert len(set(numbers)) == len(numbers)
    # the poll aims at a running trial with parameters; under load the trial may finish (or the
    # kill land before its suggestions) first: each outcome has its own invariant
    assert len(killed) == before.get("RUNNING", 0) <= 1
    assert states.count("FAIL") == len(killed)
    if killed:
        failed = next(t for t in trials if t.state.name == "FAIL")
        assert failed.number == killed[0].number and "interrupted" in failed.user_attrs["fail_reason"]
        retry = [t for t in trials if t.user_attrs.get("retry_of") == failed.number]
        if set(killed[0].params) == {"omega", "zeta"}:
            assert len(retry) == 1 and retry[0].params == failed.params       # retried, not lost
        else:
            # killed before (all) its suggestions: nothing to retry, its place is sampled afresh
            assert retry == [] and "sampled afresh" in failed.user_attrs["fail_reason"]
    # the same sequence of finished trials as an uninterrupted study with the same seed
    cfg = C.load_config(p)
    run_tune(cfg, "ctc", n, tmp_path / "clean", seed=1, progress=False)
    assert _finished_params(st) == _finished_params(_study(tmp_path / "clean"))


def test_resume_after_a_kill_before_the_suggestions(tmp_path):
    """A process killed between ask() and the suggestions leaves a RUNNING trial without
    parameters: FAIL on resume, nothing to retry, and the study still equals an uninterrupted one."""
    cfg = C.parse_config(tomllib.loads(_cfg_text()))
    out = tmp_path / "o"
    run_tune(cfg, "ctc", 2, out, seed=2, progress=False)
    _study(out).ask()                       # the killed process's last act
    s = run_tune(cfg, "ctc", 4, out, seed=2, progress=False, resume=True)
    states = [t.state.name for t in _study(out).get_trials()]
    assert states.count("COMPLETE") + states.count("PRUNED") == 4 and states.count("FAIL") == 1
    assert not any(t.user_attrs.get("retry_of") is not None for t in _study(out).get_trials())
    run_tune(cfg, "ctc", 4, tmp_path / "clean", seed=2, progress=False)
    assert _finished_params(_study(out)) == _finished_params(_study(tmp_path / "clean"))
    assert s["trial_states"]["FAIL"] == 1


def test_resume_after_a_kill_between_the_suggestions(tmp_path):
    """A process killed after the first of a trial's suggestions leaves a RUNNING trial with part
    of its parameters: FAIL on resume and not enqueued (fixing omega would make the sampler draw
    zeta from a shifted stream, a trial no uninterrupted study has), so the study still equals an
    uninterrupted one."""
    cfg = C.parse_config(tomllib.loads(_cfg_text()))
    out = tmp_path / "o"
    run_tune(cfg, "ctc", 3, out, seed=3, progress=False)
    killed = _study(out).ask()              # the killed process got as far as omega
    killed.suggest_float("omega", 5.0, 60.0, log=True)
    run_tune(cfg, "ctc", 5, out, seed=3, progress=False, resume=True)
    trials = _study(out).get_trials()
    failed = [t for t in trials if t.state.name == "FAIL"]
    assert [t.number for t in failed] == [killed.number] and list(failed[0].params) == ["omega"]
    assert "sampled afresh" in failed[0].user_attrs["fail_reason"]
    assert not any(t.user_attrs.get("retry_of") is not None for t in trials)
    run_tune(cfg, "ctc", 5, tmp_path / "clean", seed=3, progress=False)
    assert _finished_params(_study(out)) == _finished_params(_study(tmp_path / "clean"))


# ---------------------------------------------------------------------------- TOML writer
@pytest.mark.parametrize("name", ["paper", "ctc-step", "realistic"])
def test_toml_round_trip_of_the_bundled_configs(name):
    cfg = C.load_config(ROOT / "configs" / f"{name}.toml")
    text = dumps(C.config_to_dict(cfg), header="a\nb")
    assert text.startswith("# a\n# b\n")
    assert C.parse_config(tomllib.loads(text)) == cfg


def test_toml_writer_refuses_non_finite_and_quotes_keys():
    with pytest.raises(ValueError, match="x.y = nan"):
        dumps({"x": {"y": float("nan")}})
    t = dumps({"montecarlo": {"sample": {"nominal.mass_scale": {"dist": "uniform", "low": 0.8}}}, "a": None})
    assert tomllib.loads(t) == {"montecarlo": {"sample": {"nominal.mass_scale": {"dist": "uniform", "low": 0.8}}}}


# ---------------------------------------------------------------------------- motor-side encoder
def _sensor(**kw):
    from pydantic import TypeAdapter

    return TypeAdapter(C.schema().Sensor).validate_python({"kind": "encoder", **kw})


def test_motor_side_encoder_counts_are_motor_counts_times_gear():
    s = _sensor(motor_counts_per_rev=512.0, gear_ratio=[100.0, 100.0, 120.0, 80.0])
    assert s.counts_per_rev == [51200.0, 51200.0, 61440.0, 40960.0]
    assert _sensor(**s.model_dump(mode="json")) == s            # a dumped config carries all three, consistent
    for bad, msg in [(dict(gear_ratio=100.0), "needs sensor.motor_counts_per_rev"),
                     (dict(motor_counts_per_rev=512.0, gear_ratio=100.0, counts_per_rev=3000.0), "disagrees"),
                     (dict(motor_counts_per_rev=512.0, gear_ratio=[1.0, 2.0], ), None),
                     (dict(motor_counts_per_rev=0.5, gear_ratio=100.0), "greater than or equal to 1")]:
        if msg is None:
            continue
        with pytest.raises(ValueError, match=msg):
            _sensor(**bad)


def test_realistic_quantisation_floor():
    """The preset's joint resolution (512 x 100 counts/rev) puts the worst-case quantisation
    error at the tool (half a count on every joint, summed with the lever arms at the final
    pose) at a small fraction of the arm's 0.5 mm (docs/paper-notes.md states 0.056 mm, 11 %)."""
    from fitsmc.build import build_arm

    cfg = C.load_config(ROOT / "configs" / "realistic.toml")
    assert cfg.sensor.counts_per_rev == 51200.0
    arm = build_arm(cfg.arm)
    q = np.array(cfg.reference.final, dtype=float)
    half = np.pi / np.array(C.joint_array(cfg.sensor.counts_per_rev, 4))
    p0 = arm.tool_position(q)
    lever = [np.linalg.norm(arm.tool_position(q + 1e-6 * np.eye(4)[j]) - p0) / 1e-6 for j in range(4)]
    floor_mm = float(np.dot(lever, half) * 1e3)
    assert floor_mm == pytest.approx(0.056, abs=0.001)
    assert floor_mm < 0.2 * 0.5

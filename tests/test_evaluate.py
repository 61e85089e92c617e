"""One metrics entry point (fitsmc.metrics.evaluate_run) for every command, the run's sanity
status and the horizon checks (issue 9, items A1, A3, A4, A7)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.metrics import AGGREGATE_METRICS, ERROR_CONVENTION, JOINT_METRICS, STEP_METRICS, evaluate_run
from fitsmc.simulation import RANGE_MARGIN, RunStatus, SanityCheck, SimResult, sanity_checks

ROOT = Path(__file__).resolve().parents[1]


def _toml(d: dict, prefix: str = "") -> str:
    """Minimal TOML writer for flat config dicts (tables of scalars and lists)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    top = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    out = "\n".join(top) + "\n"
    for k, v in d.items():
        if isinstance(v, dict):
            subs = {a: b for a, b in v.items() if isinstance(b, dict)}
            out += f"\n[{prefix}{k}]\n" + "\n".join(f"{a} = {val(b)}" for a, b in v.items() if a not in subs) + "\n"
            for a, b in subs.items():
                out += _toml({a: b}, prefix=f"{prefix}{k}.")
    return out


def _write(tmp_path, d, name="cfg.toml") -> Path:
    p = tmp_path / name
    p.write_text(_toml(d))
    C.load_config(p)  # valid
    return p


def _result(t, q, q_ref, *, ref_block, tau=None, qd=None, limits=None, names=None) -> SimResult:
    """A SimResult built by hand (analytic cases: no simulation)."""
    t = np.asarray(t, float)
    q = np.asarray(q, float).reshape(len(t), -1)
    q_ref = np.asarray(q_ref, float).reshape(len(t), -1)
    n = q.shape[1]
    z = np.zeros_like(q)
    tau = z if tau is None else np.asarray(tau, float).reshape(len(t), n)
    qd = np.gradient(q, t, axis=0) if qd is None else qd
    return SimResult(time=t, q=q, qd=qd, z=z, tau=tau, friction=z, q_ref=q_ref, qd_ref=z, qdd_ref=z, q_meas=q,
                     q_hat=q, qd_hat=qd, friction_hat=z, signals={},
                     joint_names=tuple(names or [f"j{i}" for i in range(n)]),
                     meta={"blocks": {"reference": ref_block}})


# ============================================================================ A1: analytic cases
def test_sine_reference_has_no_step_metrics_and_exact_tracking_error():
    # q = q_ref + c: every tracking metric has a closed form; a sine is not a step
    T, c = 2.0, 0.01
    t = np.linspace(0.0, T, 20001)
    q_ref = 0.5 * np.sin(2 * np.pi * 1.5 * t)
    ev = evaluate_run(_result(t, q_ref + c, q_ref, ref_block={"kind": "reference", "name": "sine"}))
    row = ev["joints"]["j0"]
    for k in STEP_METRICS:
        assert row[k] is None and "'sine', not a step" in ev["joint_reasons"]["j0"][k]
        assert ev["aggregate"].get(k, None) is None
    assert ev["aggregate"]["overshoot_pct"] is None and "no joint has a step" in ev["aggregate_reasons"]["overshoot_pct"]
    assert row["rms_error_rad"] == pytest.approx(c, rel=1e-12)
    assert row["max_error_rad"] == pytest.approx(c, rel=1e-12)
    assert row["final_error_rad"] == pytest.approx(c, rel=1e-12)
    assert row["iae_rad_s"] == pytest.approx(c * T, rel=1e-12)
    assert row["itae_rad_s2"] == pytest.approx(c * T ** 2 / 2, rel=1e-12)
    assert ev["convention"] == ERROR_CONVENTION


def test_quintic_reference_tracking_error_against_the_trajectory_not_the_end_point():
    # e = k t on a quintic move: the error is measured against q_ref(t), not q_ref(T)
    T, k = 2.0, 1e-3
    t = np.linspace(0.0, T, 20001)
    u = t / T
    q_ref = 0.5 * u ** 3 * (10 - 15 * u + 6 * u ** 2)
    ev = evaluate_run(_result(t, q_ref + k * t, q_ref, ref_block={"kind": "reference", "name": "quintic"}))
    row = ev["joints"]["j0"]
    assert row["overshoot_pct"] is None and row["settling_time_s"] is None
    assert row["iae_rad_s"] == pytest.approx(k * T ** 2 / 2, rel=1e-9)
    assert row["itae_rad_s2"] == pytest.approx(k * T ** 3 / 3, rel=1e-6)
    assert row["rms_error_rad"] == pytest.approx(k * math.sqrt(np.mean(t ** 2)), rel=1e-12)
    assert row["final_error_rad"] == pytest.approx(k * T, rel=1e-12)
    assert row["rms_error_rad"] < 2e-3  # the old simulate reported ~0.2 rad here (error against q_ref(T))


def test_sign_convention_is_q_minus_q_ref_everywhere():
    from fitsmc.paper import joint_metrics

    t = np.linspace(0.0, 1.0, 1001)
    names = ("waist", "shoulder", "elbow", "wrist_pitch")
    q_ref = np.ones((t.size, 4))
    q = (1.0 - np.exp(-10 * t))[:, None] * np.ones(4) + np.array([0.02, -0.03, 0.0, 0.01])
    res = _result(t, q, q_ref, names=names,
                  ref_block={"kind": "reference", "name": "step", "initial": [0.0] * 4, "final": [1.0] * 4, "t_step": 0.0})
    ev = evaluate_run(res)
    assert [ev["joints"][n]["final_error_rad"] for n in names] == pytest.approx(list(q[-1] - 1.0))
    assert ev["joints"]["waist"]["final_error_rad"] > 0 > ev["joints"]["shoulder"]["final_error_rad"]
    pj = joint_metrics(res)
    assert pj["waist"]["final_error_rad"] == ev["joints"]["waist"]["final_error_rad"]
    assert pj["shoulder"]["overshoot_pct"] == ev["joints"]["shoulder"]["overshoot_pct"]


def test_null_with_reason_never_a_number():
    t = np.linspace(0.0, 1.0, 1001)
    slow = 1.0 - np.exp(-0.5 * t)            # not settled within 1 s
    fast = 1.0 - np.exp(-20.0 * t)
    q = np.column_stack([fast, slow, np.zeros_like(t)])
    q_ref = np.column_stack([np.ones_like(t), np.ones_like(t), np.zeros_like(t)])
    ref = {"kind": "reference", "name": "step", "initial": [0.0, 0.0, 0.0], "final": [1.0, 1.0, 0.0], "t_step": 0.0}
    ev = evaluate_run(_result(t, q, q_ref, ref_block=ref))
    assert ev["step_joints"] == ["j0", "j1"]
    assert ev["joints"]["j0"]["settling_time_s"] == pytest.approx(math.log(50) / 20, abs=2e-3)
    assert ev["joints"]["j1"]["settling_time_s"] is None
    assert "not settled" in ev["joint_reasons"]["j1"]["settling_time_s"]
    for k in STEP_METRICS:   # a zero-amplitude step joint has no step metrics
        assert ev["joints"]["j2"][k] is None and "zero amplitude" in ev["joint_reasons"]["j2"][k]
    assert ev["aggregate"]["settling_time_s"] is None and ev["aggregate_reasons"]["settling_time_s"].startswith("j1:")
    assert ev["aggregate"]["overshoot_pct"] == 0.0
    assert ev["aggregate"]["final_tool_error_mm"] is None and "no arm" in ev["aggregate_reasons"]["final_tool_error_mm"]
    # every value is a float or None (never NaN), every None has a reason
    for name, row in ev["joints"].items():
        assert list(row) == list(JOINT_METRICS)
        for k, v in row.items():
            assert v is None or (isinstance(v, float) and math.isfinite(v))
            assert (v is None) == (k in ev["joint_reasons"][name])
    for k, v in ev["aggregate"].items():
        assert (v is None) == (k in ev["aggregate_reasons"]), k
    assert list(ev["aggregate"]) == list(AGGREGATE_METRICS)
    json.dumps(ev, allow_nan=False)


def test_step_metrics_are_measured_from_the_step_instant():
    t = np.linspace(0.0, 2.0, 2001)
    ts = 0.5
    y = np.where(t >= ts, 1.0 - np.exp(-10.0 * (t - ts)), 0.0)
    ref = {"kind": "reference", "name": "step", "initial": [0.0], "final": [1.0], "t_step": ts}
    q_ref = np.where(t >= ts, 1.0, 0.0)
    ev = evaluate_run(_result(t, y, q_ref, ref_block=ref))
    assert ev["joints"]["j0"]["settling_time_s"] == pytest.approx(math.log(50) / 10, abs=2e-3)
    assert ev["joints"]["j0"]["rise_time_s"] == pytest.approx(math.log(9) / 10, abs=1e-3)


# ============================================================================ A1: one run, four commands
def _small_paper(tmp_path) -> Path:
    import tomllib

    d = tomllib.loads((ROOT / "configs" / "paper.toml").read_text())
    d["sim"].update(t_final=0.2)
    d["estimator"].update(train_duration=2.0)
    d["montecarlo"] = {"controllers": ["fitsmc"], "seed": 0}
    return _write(tmp_path, d, "small_paper.toml")


@pytest.mark.slow
def test_one_runs_metrics_are_identical_through_every_command(tmp_path):
    cfg = _small_paper(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "sim"), "--quiet", "--no-plots"]) == 0
    assert main(["compare", str(cfg), "--controllers", "fitsmc", "--out", str(tmp_path / "cmp"), "--quiet",
                 "--no-plots"]) == 0
    assert main(["montecarlo", str(cfg), "--runs", "1", "--workers", "1", "--out", str(tmp_path / "mc"), "--quiet",
                 "--no-plots"]) == 0
    assert main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "rep"), "--quiet"]) == 0
    sim = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())["controllers"]["fitsmc"]
    mc = json.loads((tmp_path / "mc" / "runs.jsonl").read_text().splitlines()[0])["controllers"]["fitsmc"]
    rep = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    rep_main = rep["runs"]["with_red"]["metrics"]
    assert sim["status"] == cmp["status"] == mc["status"] == rep["runs"]["with_red"]["status"] == "ok"
    assert sim["aggregate"] == cmp["metrics"] == mc["metrics"] == rep_main["aggregate"]
    assert sim["joints"] == cmp["joints"] == rep_main["joints"]
    assert sim["joint_reasons"] == cmp["joint_reasons"] == rep_main["joint_reasons"]
    # Table 3 is the step metrics of that same evaluation
    for tj, aj in {"waist": "waist", "wrist": "wrist_pitch"}.items():
        for k in STEP_METRICS:
            assert rep["table3"][tj][k] == sim["joints"][aj][k]
    assert sim["aggregate"]["settling_time_s"] is not None  # steps: step metrics exist


def test_simulate_quintic_config_reports_tracking_error_against_the_trajectory(tmp_path):
    d = {"name": "q", "arm": {"joints": 4}, "friction": {"model": "none"},
         "sim": {"t_final": 0.2, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3},
         "reference": {"kind": "quintic", "initial": 0.0, "final": [0.5, -0.5, 0.5, 0.5], "duration": 0.15},
         "controller": {"kind": "ctc", "omega": 40.0}}
    cfg = _write(tmp_path, d)
    out = tmp_path / "o"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    res = SimResult.load_npz(out / "result.npz")
    e = res.q - res.q_ref
    assert m["aggregate"]["overshoot_pct"] is None and "quintic" in m["aggregate_reasons"]["overshoot_pct"]
    assert m["aggregate"]["rms_error_rad"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=1e-12)
    assert m["joints"]["waist"]["final_error_rad"] == pytest.approx(float(e[-1, 0]), rel=1e-12)


# ============================================================================ A3: horizons
@pytest.mark.parametrize("sim, match", [
    ({"t_final": 0.01, "dt_plant": 1e-3, "control_period": 1.0},
     r"sim\.t_final = 0\.01 s is not a whole number of control periods \(sim\.control_period = 1 s\); nearest valid horizons: 1 s$"),
    ({"t_final": 0.0251, "dt_plant": 1e-4, "control_period": 2e-4},
     r"nearest valid horizons: 0\.025 s or 0\.0252 s"),
    ({"t_final": 0.00025, "dt_plant": 1e-4}, r"whole number of plant steps"),
    ({"t_final": 0.5, "dt_plant": 1e-4, "log_period": 0.3}, r"whole number of log periods .*0\.3 s or 0\.6 s"),
])
def test_horizon_must_be_whole_periods(sim, match):
    with pytest.raises(C.ConfigError, match=match):
        C.parse_config({"sim": sim})


def test_simulate_api_refuses_a_torn_horizon_and_reports_what_ran():
    from fitsmc.build import build

    run = build(C.parse_config({"arm": {"joints": 4}, "friction": {"model": "none"},
                                "sim": {"t_final": 0.002, "dt_plant": 1e-4, "control_period": 5e-4}}))
    with pytest.raises(ValueError, match=r"not a whole number of control periods.*nearest valid horizons: 0\.0005 s or 0\.001 s"):
        run.simulate(t_final=0.0007)
    res = run.simulate()
    assert res.time[-1] == pytest.approx(0.002) and "20 plant steps (0.002 s)" in res.message


@pytest.mark.parametrize("ref, match", [
    ({"kind": "step", "t_step": 1.0}, r"reference\.t_step = 1 s must be < sim\.t_final = 0\.5 s"),
    ({"kind": "quintic", "t_start": 0.5}, r"reference\.t_start = 0\.5 s must be < sim\.t_final"),
])
def test_reference_starting_after_the_horizon_is_refused(ref, match):
    with pytest.raises(C.ConfigError, match=match):
        C.parse_config({"sim": {"t_final": 0.5}, "reference": ref})


def test_cli_torn_horizon_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text("[sim]\nt_final = 0.01\ndt_plant = 1e-3\ncontrol_period = 1.0\n")
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nearest valid horizons: 1 s" in err


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.toml")), ids=lambda p: p.name)
def test_bundled_configs_stay_valid(path):
    C.load_config(path)


# ============================================================================ A4: sanity status
def _still(n=1, K=101):
    t = np.linspace(0.0, 1.0, K)
    z = np.zeros((K, n))
    return t, z


class _Arm:
    def __init__(self, limits):
        self.limits = np.asarray(limits, float)


def test_sanity_joint_range():
    t, z = _still()
    q = np.linspace(0.0, 2.0 + RANGE_MARGIN + 0.1, t.size)
    res = _result(t, q, z, ref_block={"name": "step"})
    fails = sanity_checks(res, _Arm([[-2.0, 2.0]]))
    assert [f["check"] for f in fails] == [SanityCheck.JOINT_RANGE.label]
    assert "j0 reached q = 2.6 rad" in fails[0]["message"] and "[-2, 2] rad" in fails[0]["message"]
    q2 = np.linspace(0.0, 2.0 + RANGE_MARGIN - 0.1, t.size)    # inside the margin: fine
    assert sanity_checks(_result(t, q2, z, ref_block={"name": "step"}), _Arm([[-2.0, 2.0]])) == []


def test_sanity_velocity_and_friction_estimates():
    t, z = _still()
    qd = np.sin(2 * np.pi * t)[:, None]
    res = _result(t, np.zeros_like(qd), z, qd=qd, ref_block={"name": "step"})
    res.qd_hat = -qd * 1.2                      # error 2.2 x the signal
    res.friction = 5.0 * np.sign(qd)
    res.friction_hat = -1.1 * res.friction      # error 2.1 x the signal
    fails = sanity_checks(res, _Arm([[-3, 3]]))
    assert {f["check"] for f in fails} == {"velocity_estimate", "friction_estimate"}
    assert any("RMS(qd_hat - qd) = " in f["message"] for f in fails)
    # an estimate as poor as zero (error = the signal, e.g. an observer's first milliseconds) passes
    res.qd_hat = -0.9 * qd
    res.friction_hat = -0.9 * res.friction
    assert sanity_checks(res, _Arm([[-3, 3]])) == []
    # small errors below the floors never fail, whatever the signal
    res.qd = 0 * qd
    res.qd_hat = 0.05 * np.ones_like(qd)
    res.friction = 0 * qd
    res.friction_hat = 0.5 * np.ones_like(qd)
    assert sanity_checks(res, _Arm([[-3, 3]])) == []
    # no compensation (estimate identically zero) is a choice, not a failed estimate
    res.friction = 5.0 * np.ones_like(qd)
    res.friction_hat = 0 * qd
    assert sanity_checks(res, _Arm([[-3, 3]])) == []


def test_sanity_non_finite_log():
    t, z = _still()
    res = _result(t, z.copy(), z, ref_block={"name": "step"})
    res.signals["s"] = z.copy()
    res.signals["s"][50, 0] = np.nan
    fails = sanity_checks(res, _Arm([[-3, 3]]))
    assert [f["check"] for f in fails] == ["non_finite"] and "signal s" in fails[0]["message"]


def test_status_vocabulary():
    assert RunStatus.SUSPECT.label == "suspect" and RunStatus.OK.label == "ok"
    assert {s.code for s in RunStatus} == {0, 1, 2, 3, 4}
    assert all(s.text for s in RunStatus) and all(c.text for c in SanityCheck)


def _suspect_config(tmp_path) -> Path:
    # a CTC that faithfully drives the waist to 3.5 rad, 0.8 rad past its 155 deg stop
    d = {"name": "past-the-stop", "arm": {"joints": 4}, "friction": {"model": "none"},
         "sim": {"t_final": 0.5, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3},
         "reference": {"kind": "step", "final": [3.5, 0.0, 0.0, 0.0]},
         "controller": {"kind": "ctc", "omega": 40.0},
         "compare": {"controllers": ["ctc"]},
         "montecarlo": {"controllers": ["ctc"]}}
    return _write(tmp_path, d)


def test_suspect_run_fails_simulate_compare_and_montecarlo(tmp_path, capsys):
    cfg = _suspect_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "s"), "--quiet", "--no-plots"]) == 1
    m = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert m["status"] == "suspect" and "joint_range: waist reached q = 3.5" in m["message"]
    assert m["meta"]["sanity"][0]["check"] == "joint_range" and m["meta"]["sanity"][0]["joint"] == "waist"
    assert "suspect" in capsys.readouterr().err
    assert main(["compare", str(cfg), "--out", str(tmp_path / "c"), "--quiet", "--no-plots"]) == 1
    rec = json.loads((tmp_path / "c" / "compare.json").read_text())["controllers"]["ctc"]
    assert rec["status"] == "suspect"
    main(["montecarlo", str(cfg), "--runs", "1", "--workers", "1", "--out", str(tmp_path / "m"), "--quiet", "--no-plots"])
    run = json.loads((tmp_path / "m" / "runs.jsonl").read_text().splitlines()[0])
    assert run["status"] != "ok" and run["controllers"]["ctc"]["status"] == "suspect"
    summ = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert summ["failed_runs"] == [0] and summ["controllers"]["ctc"]["ok_runs"] == 0


# ============================================================================ A7: reproduce refuses other experiments
@pytest.mark.parametrize("change, match", [
    ({"reference": {"kind": "sine", "amplitude": 0.1, "frequency": 1.0}}, r"needs a step reference.*'sine'"),
    ({"arm": {"joints": 2}, "reference": {"kind": "step", "final": 1.0}}, r"needs the joints waist, shoulder, elbow, wrist_pitch"),
    ({"reference": {"kind": "step", "initial": 0.0, "final": [1.0, 0.0, 1.0, 1.0]}}, r"nonzero step .* on shoulder"),
])
def test_reproduce_refuses_a_non_paper_config(tmp_path, capsys, change, match):
    import re
    import tomllib

    d = tomllib.loads((ROOT / "configs" / "paper.toml").read_text())
    for k, v in change.items():
        d[k] = {**d[k], **v} if k == "arm" else v
    cfg = _write(tmp_path, d)
    assert main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(match, err), err


def test_compare_table_has_no_numbers_for_a_suspect_run(tmp_path):
    cfg = _suspect_config(tmp_path)
    main(["compare", str(cfg), "--out", str(tmp_path / "c"), "--quiet", "--no-plots"])
    md = (tmp_path / "c" / "compare.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| ctc |"))
    assert row.startswith("| ctc | suspect | - | - |")
    assert "* `ctc` suspect: suspect: joint_range: waist" in md


# ============================================================================ hostile-test findings
def _first_order(t, t_step=0.0, y0=0.0, y1=1.0, tau=0.05):
    """A first-order step response from y0 to y1 starting at t_step (analytic)."""
    s = np.clip(t - t_step, 0.0, None)
    return np.where(t < t_step, y0, y1 + (y0 - y1) * np.exp(-s / tau))


def test_step_metrics_are_null_when_the_joint_is_not_at_the_steps_initial_value():
    # the reference steps 0 -> -0.3 but the joint already sits at -0.2999: normalising by the
    # actual 1e-4 rad motion gave 62,946 % overshoot with status ok
    t = np.linspace(0.0, 0.5, 501)
    q = -0.2999 + 0.0 * t
    block = {"kind": "reference", "name": "step", "initial": 0.0, "final": -0.3, "t_step": 0.0}
    ev = evaluate_run(_result(t, q, np.full_like(t, -0.3), ref_block=block))
    for k in STEP_METRICS:
        assert ev["joints"]["j0"][k] is None
        assert "not a step response" in ev["joint_reasons"]["j0"][k]
    assert ev["aggregate"]["overshoot_pct"] is None
    # within the 2 % band of the initial value it is a step response, normalised by the reference
    q = _first_order(t, y0=0.001, y1=1.0)
    block = {"kind": "reference", "name": "step", "initial": 0.0, "final": 1.0, "t_step": 0.0}
    row = evaluate_run(_result(t, q, np.ones_like(t), ref_block=block))["joints"]["j0"]
    assert row["overshoot_pct"] == 0.0 and row["rise_time_s"] == pytest.approx(0.05 * np.log(9), rel=2e-2)


def test_step_metrics_are_null_without_a_log_sample_at_the_step_or_with_a_coarse_log():
    block = {"kind": "reference", "name": "step", "initial": 0.0, "final": 1.0, "t_step": 0.01}
    # log every 0.1 s, step at 0.01 s: the first sample after the step would become its start
    t = np.arange(0.0, 1.0 + 1e-12, 0.1)
    ev = evaluate_run(_result(t, _first_order(t, 0.01), np.where(t >= 0.01, 1.0, 0.0), ref_block=block))
    assert all(ev["joints"]["j0"][k] is None for k in STEP_METRICS)
    assert "no log sample at the step instant" in ev["joint_reasons"]["j0"]["rise_time_s"]
    # a sample at the step, but a rise (0.11 s) resolved by ~1 sample: too coarse
    block["t_step"] = 0.0
    ev = evaluate_run(_result(t, _first_order(t), np.ones_like(t), ref_block=block))
    assert all(ev["joints"]["j0"][k] is None for k in STEP_METRICS)
    assert "too coarse" in ev["joint_reasons"]["j0"]["rise_time_s"]
    # a fine log gives the analytic rise time tau ln 9
    t = np.linspace(0.0, 1.0, 10001)
    row = evaluate_run(_result(t, _first_order(t), np.ones_like(t), ref_block=block))["joints"]["j0"]
    assert row["rise_time_s"] == pytest.approx(0.05 * np.log(9), rel=1e-4)


def test_chattering_is_null_when_the_log_is_coarser_than_the_control_period():
    t = np.linspace(0.0, 1.0, 11)
    tau = np.where(np.arange(11) % 2 == 0, 1.0, -1.0)
    r = _result(t, np.zeros(11), np.zeros(11), tau=tau, ref_block={"kind": "reference", "name": "sine"})
    r.meta.update(log_period=0.1, control_period=0.1)
    assert evaluate_run(r)["aggregate"]["chattering_Nm_per_s"] == pytest.approx(20.0)
    r.meta.update(control_period=1e-3)
    ev = evaluate_run(r)
    assert ev["aggregate"]["chattering_Nm_per_s"] is None and ev["joints"]["j0"]["chattering_Nm_per_s"] is None
    assert "every control update" in ev["aggregate_reasons"]["chattering_Nm_per_s"]


# ============================================================================ hostile-test findings, second pass
def test_logged_reference_is_the_trajectory_at_every_sample_and_at_t_final():
    """The last row held the reference of the last control update (a final error of 0.026 rad
    reported where it was 0.0006 on a 2 Hz sine), and so did rows between control updates."""
    import fitsmc
    from fitsmc.controller import ComputedTorque
    from fitsmc.friction import LuGre
    from fitsmc.reference import Sine
    from fitsmc.simulation import simulate

    arm = fitsmc.ed7220c(joints=2)
    ref = Sine(2, offset=0.0, amplitude=0.2, frequency=2.0, phase=0.0)
    for log in (1e-2, 1e-3):
        res = simulate(arm, LuGre(2), reference=ref, controller=ComputedTorque(arm), t_final=0.5, dt_plant=1e-4,
                       control_period=1e-2, log_period=log)
        assert res.time[-1] == pytest.approx(0.5)
        expect = 0.2 * np.sin(2 * np.pi * 2.0 * res.time)
        np.testing.assert_allclose(res.q_ref[:, 0], expect, atol=1e-12)
        ev = evaluate_run(res, arm)
        assert ev["joints"]["waist"]["final_error_rad"] == pytest.approx(res.q[-1, 0] - expect[-1], abs=1e-12)


def test_metrics_of_a_run_that_did_not_finish_are_null_with_its_status():
    t = np.linspace(0.0, 0.1, 11)
    r = _result(t, t, np.zeros_like(t), ref_block={"kind": "reference", "name": "sine"})
    r.status, r.message = "diverged", "diverged at plant step 7"
    ev = evaluate_run(r)
    assert ev["status"] == "diverged"
    assert all(v is None for v in ev["aggregate"].values())
    assert "did not finish (diverged)" in ev["aggregate_reasons"]["rms_error_rad"]
    r.status = "suspect"
    ev = evaluate_run(r)
    assert ev["status"] == "suspect" and ev["aggregate"]["rms_error_rad"] is not None


def test_simulate_logs_the_actuator_disturbance_so_the_drive_torque_excludes_it():
    import fitsmc
    from fitsmc.controller import ComputedTorque
    from fitsmc.friction import LuGre
    from fitsmc.reference import Step
    from fitsmc.sensors import LimitedActuator
    from fitsmc.simulation import simulate

    arm = fitsmc.ed7220c(joints=2)
    act = LimitedActuator(2, torque_limit=[15.0, 55.0], disturbance="constant", amplitude=[10.0, 10.0])
    res = simulate(arm, LuGre(2), reference=Step(2, 0.0, 0.2), controller=ComputedTorque(arm), actuator=act,
                   t_final=0.2, dt_plant=1e-4, control_period=1e-3)
    assert "disturbance" in res.signals
    ev = evaluate_run(res, arm)
    assert ev["joints"]["waist"]["peak_torque_Nm"] <= 15.0 + 1e-9
    assert ev["joints"]["shoulder"]["peak_torque_Nm"] <= 55.0 + 1e-9


def test_itae_and_iae_of_a_step_start_at_the_step_instant():
    t = np.linspace(0.0, 1.0, 1001)
    for ts in (0.0, 0.5):
        q = np.where(t < ts, 0.0, 1.0 - np.exp(-np.clip(t - ts, 0, None) / 0.05))
        block = {"kind": "reference", "name": "step", "initial": 0.0, "final": 1.0, "t_step": ts}
        row = evaluate_run(_result(t, q, np.where(t < ts, 0.0, 1.0), ref_block=block))["joints"]["j0"]
        T = 1.0 - ts   # analytic: int_0^T e^{-s/tau} ds and int_0^T s e^{-s/tau} ds
        tau = 0.05
        assert row["iae_rad_s"] == pytest.approx(tau * (1 - np.exp(-T / tau)), rel=2e-3)
        assert row["itae_rad_s2"] == pytest.approx(tau * tau * (1 - np.exp(-T / tau) * (1 + T / tau)), rel=2e-3)


def test_a_target_whose_metric_never_applies_is_na_not_a_miss():
    from fitsmc.montecarlo.summary import summarise, summary_markdown

    d = {"name": "t", "arm": {"joints": 2}, "sim": {"t_final": 0.2}, "reference": {"kind": "sine"},
         "montecarlo": {"controllers": ["ctc"], "targets": {"settling_time_s": 1.0, "rms_error_rad": 0.1}}}
    cfg = C.parse_config(d)
    recs = [{"run": i, "status": "ok", "controllers": {"ctc": {"status": "ok", "message": "",
             "metrics": {"settling_time_s": None, "rms_error_rad": 0.01}}}} for i in range(3)]
    s = summarise(cfg, recs, runs=3, seed=0)
    t = s["controllers"]["ctc"]["targets"]
    assert t["settling_time_s"]["fraction"] is None and "does not apply" in t["settling_time_s"]["reason"]
    assert t["rms_error_rad"]["fraction"] == 1.0 and s["controllers"]["ctc"]["all_targets_fraction"] == 1.0
    assert "n/a" in summary_markdown(cfg, s)

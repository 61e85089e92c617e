"""The paper's experiment: ``fitsmc reproduce`` (Section IV, Tables 3-4, Figs. 4-10).

Runs, all from ``configs/paper.toml`` (bundled with the package):

* ``with_red`` - the full stack: FIT-SMC + variable-gain RED + FFNN (Table 3, Figs. 4-8);
* ``without_red`` - the same with the controller fed the *true* joint velocity (the paper's
  comparison: "when velocities ... are available for control design"; Table 4, Figs. 9-10);
* ``without_red_differenced`` - the other reading of "without RED": the backward difference of
  the encoder position;
* ``converged`` - ``with_red`` at a quarter of the plant step and control period, to show the
  Table 3 numbers do not depend on the step;
* ablations: ideal friction compensation (upper bound, reads plant truth), no compensation, the
  frozen offline net, the paper's input mode (reads the plant's z), explicit-Euler RED, and the
  reaching terms outside M as Eq. 38 prints them.
"""

from __future__ import annotations

import csv
import json
import math
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from . import config as C
from .io import atomic_open, md_table, write_json_atomic, write_text_atomic
from .build import build, build_arm
from .metrics import evaluate_run
from .simulation import SimResult, to_jsonable

#: Table 3's joint names -> the arm's joint names
TABLE_JOINTS = {"waist": "waist", "shoulder": "shoulder", "elbow": "elbow", "wrist": "wrist_pitch"}
TABLE4_JOINTS = ("waist", "shoulder")
#: Table 3's metrics (keys of fitsmc.metrics.evaluate_run's step metrics)
METRICS = ("settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s", "peak_time_s")
#: friction-estimate errors of the adaptation comparison are split at this time [s]: every joint of
#: the paper run has settled (2 % band) by ~0.19 s, so the later window is the joints at rest
ADAPT_SPLIT_S = 0.3
METRIC_LABELS = {"settling_time_s": "Settling time t_s [s]", "overshoot_pct": "Overshoot [%]",
                 "undershoot_pct": "Undershoot [%]", "rise_time_s": "Rise time t_r [s]",
                 "peak_time_s": "Peak time t_p [s]"}


def paper_config_path():
    return resources.files("fitsmc").joinpath("configs", "paper.toml")


def paper_values() -> dict:
    """The paper's Tables 3 and 4 (``data/paper_results.toml``)."""
    text = resources.files("fitsmc").joinpath("data", "paper_results.toml").read_text()
    return tomllib.loads(text)


def joint_metrics(res: SimResult, arm=None) -> dict:
    """Table 3 metrics per paper joint, taken from :func:`fitsmc.metrics.evaluate_run` (the metrics
    of every command: MATLAB stepinfo with y_final = the reference, y_initial = q0, error
    q - q_ref), plus peak |tau|, peak |qd| and the final error.  A metric that does not exist
    (e.g. not settled) is None."""
    ev = evaluate_run(res, arm)
    keys = METRICS + ("peak_torque_Nm", "peak_speed_rad_s", "final_error_rad")
    return {tj: {k: ev["joints"][aj][k] for k in keys} for tj, aj in TABLE_JOINTS.items() if aj in ev["joints"]}


def _num(x) -> float:
    """None (a metric that does not exist) as NaN, for arithmetic."""
    return math.nan if x is None else float(x)


def check_paper_config(cfg: C.Config, source) -> None:
    """Refuse a config the paper's experiment cannot be run on (one-line ValueError)."""
    names = build_arm(cfg.arm).joint_names
    missing = [aj for aj in TABLE_JOINTS.values() if aj not in names]
    if missing:
        raise ValueError(f"{source}: the paper experiment needs the joints {', '.join(TABLE_JOINTS.values())} of the "
                         f"ED-7220C (arm.joints >= 4), got {cfg.arm.joints} joints ({', '.join(names)})")
    ref = cfg.reference
    if ref.kind != "step":
        raise ValueError(f"{source}: the paper experiment needs a step reference (Table 3 is stepinfo of step "
                         f"responses), got reference.kind = {ref.kind!r}")
    n = len(names)
    ini = np.broadcast_to(np.asarray(ref.initial, float), (n,))
    fin = np.broadcast_to(np.asarray(ref.final, float), (n,))
    flat = [aj for aj in TABLE_JOINTS.values() if ini[names.index(aj)] == fin[names.index(aj)]]
    if flat:
        raise ValueError(f"{source}: the paper experiment needs a nonzero step on {', '.join(TABLE_JOINTS.values())}, "
                         f"got reference.initial = reference.final on {', '.join(flat)}")


def _variant(base: dict, **tables) -> C.Config:
    d = json.loads(json.dumps(base))
    for table, changes in tables.items():
        if "kind" in changes:
            d[table] = dict(changes)
        else:
            d[table].update(changes)
    return C.parse_config(d, source="paper variant")


def _fmt(x, digits=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if x == 0:
        return "0"
    if abs(x) < 1e-3:
        return f"{x:.2e}"
    return f"{x:.{digits}f}"


def _fl(v) -> str:
    """A scalar or list as plain text (no numpy reprs)."""
    return "[" + ", ".join(f"{float(x):g}" for x in np.atleast_1d(v)) + "]"


def _write_csv(path: Path, rows: list[list]):
    with atomic_open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def reproduce(out, *, config_path=None, quiet: bool = False) -> str:
    """Run the paper's experiment and write every table, figure and the report into ``out``."""
    from tqdm.auto import tqdm

    from . import plots

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = Path(config_path) if config_path else paper_config_path()
    cfg = C.load_config(cfg_path)
    check_paper_config(cfg, cfg_path)
    base = C.config_to_dict(cfg)
    s = cfg.sim
    variants = {
        "with_red": cfg,
        "without_red": _variant(base, observer={"kind": "true_state"}),
        "without_red_differenced": _variant(base, observer={"kind": "backward_difference"}),
        "converged": _variant(base, sim={"dt_plant": s.dt_plant / 4, "control_period": (s.control_period or s.dt_plant) / 4,
                                         "log_period": s.log_period or s.control_period or s.dt_plant}),
    }
    ablations = {
        "ideal_compensation": ("FFNN replaced by the plant's true friction torque (upper bound; reads plant truth)",
                               _variant(base, estimator={"kind": "ideal"})),
        "no_compensation": ("no friction compensation (T_F_hat = 0)", _variant(base, estimator={"kind": "none"})),
        "nn_frozen": ("offline FFNN, no online adaptation (zeta1 = 0)", _variant(base, estimator={"adapt_rate": 0.0})),
        "nn_paper_inputs": ("FFNN fed the plant's z, dz (the paper's inputs; z is not measurable)",
                            _variant(base, estimator={"inputs": "paper"})),
        "red_explicit_euler": ("RED discretised by explicit Euler instead of implicit Euler",
                               _variant(base, observer={"method": "euler"})),
        "reaching_outside_mass": ("reaching terms outside M exactly as Eq. 38 prints them (same numbers, Upsilon in N m)",
                                  _variant(base, controller={"reaching_inside_mass": False})),
    }
    jobs = list(variants.items()) + [(k, v[1]) for k, v in ablations.items()]
    results: dict[str, SimResult] = {}
    arms = {}
    wall: dict[str, float] = {}
    bar = tqdm(jobs, desc="reproduce", unit="run", disable=quiet or None, leave=False)
    for name, c in bar:
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        run = build(c)
        results[name] = run.simulate(throw=False)
        arms[name] = run.arm
        wall[name] = time.perf_counter() - t0
    bar.close()

    main = results["with_red"]
    # one evaluation per run (fitsmc.metrics.evaluate_run); Table 3 is its step metrics
    evals = {name: evaluate_run(r, arms[name]) for name, r in results.items()}
    ours = {name: joint_metrics(r, arms[name]) for name, r in results.items()}
    paper = paper_values()
    metrics = {
        "table3": ours["with_red"],
        "table4": {
            "with_red": {j: ours["with_red"][j] for j in TABLE4_JOINTS},
            "without_red": {j: ours["without_red"][j] for j in TABLE4_JOINTS},
            "without_red_differenced": {j: ours["without_red_differenced"][j] for j in TABLE4_JOINTS},
        },
        "paper": {"table3": paper["table3"], "table4": paper["table4"], "source": paper["source"]},
        "convergence": _convergence(ours["with_red"], ours["converged"], main, results["converged"]),
        "targets": _targets(ours["with_red"], paper["table3"]),
        "ablations": {k: {"description": ablations[k][0], "status": results[k].status, "table3": ours[k]} for k in ablations},
        "runs": {k: {"status": r.status, "message": r.message, "wall_time_s": wall[k],
                     "reads_truth": r.meta["reads_truth"], "config_hash": r.meta["config_hash"],
                     "sanity": r.meta.get("sanity", []), "metrics": evals[k]} for k, r in results.items()},
        "adaptation": _adaptation(main, results["nn_frozen"], ours["with_red"], ours["nn_frozen"],
                                  base["estimator"].get("adapt_rate")),
        "velocity_estimate": _velocity_errors(main),
        "friction_estimate": _friction_errors(main),
        "meta": main.meta,
    }
    write_json_atomic(out / "metrics.json", to_jsonable(metrics))
    _write_table3(out / "table3.csv", ours["with_red"], paper["table3"])
    _write_table4(out / "table4.csv", metrics["table4"], paper["table4"])
    main.save_npz(out / "with_red.npz")

    # figures 4-10
    labels = list(TABLE_JOINTS)
    joints = [TABLE_JOINTS[k] for k in labels]
    figs = {}
    figs["fig04"] = plots.plot_step_responses(main, out / "fig04_step_response.png", joints=joints, labels=labels,
                                              t_max=1.0, metrics=ours["with_red"],
                                              title="Fig. 4 - step responses, FIT-SMC + RED + FFNN (first second of 5 s)")
    figs["fig05"] = plots.plot_joint_series(main, out / "fig05_control_torque.png", main.tau, ylabel="torque [N m]",
                                            joints=joints, labels=labels, t_max=1.0, symlog=10.0,
                                            title="Fig. 5 - control torque (symmetric log scale, |tau| < 10 N m linear)")
    err = main.q - main.q_ref
    figs["fig06"] = plots.plot_joint_series(main, out / "fig06_tracking_error.png", err, ylabel="error [deg]",
                                            joints=joints, labels=labels, scale=180 / math.pi, symlog=0.01,
                                            title="Fig. 6 - tracking error e = q - q_d over 5 s (symmetric log scale)")
    figs["fig07"] = plots.plot_joint_series(main, out / "fig07_friction.png", main.friction, ylabel="friction [N m]",
                                            joints=joints, labels=labels, t_max=1.0, overlay=main.friction_hat,
                                            series_label="plant LuGre T_F", overlay_label="FFNN estimate",
                                            title="Fig. 7 - friction torque: plant vs FFNN estimate")
    figs["fig08"] = plots.plot_joint_series(main, out / "fig08_velocity_estimate.png", main.qd, ylabel="velocity [rad/s]",
                                            joints=joints, labels=labels, t_max=1.0, overlay=main.qd_hat,
                                            series_label="true velocity", overlay_label="RED estimate",
                                            title="Fig. 8 - joint velocity: true vs RED estimate")
    cmp = {"with RED": main, "without RED (true velocity)": results["without_red"],
           "without RED (differenced encoder)": results["without_red_differenced"]}
    figs["fig09"] = plots.plot_compare(cmp, "waist", out / "fig09_waist_red.png", label="waist",
                                       title="Fig. 9 - waist with and without RED")
    figs["fig10"] = plots.plot_compare(cmp, "shoulder", out / "fig10_shoulder_red.png", label="shoulder",
                                       title="Fig. 10 - shoulder with and without RED")
    total = time.perf_counter() - t_start
    report = _report(cfg, cfg_path, metrics, ours, paper, results, ablations, wall, total)
    write_text_atomic(out / "report.md", report)
    t3 = ours["with_red"]
    lines = [f"reproduced in {total:.1f} s -> {out}/report.md",
             "joint     t_s [s] (paper)      OS [%] (paper)     t_r [s] (paper)"]
    for j in TABLE_JOINTS:
        p = paper["table3"][j]
        lines.append(f"{j:9s} {_fmt(t3[j]['settling_time_s'])} ({_fmt(p['settling_time_s'])})   "
                     f"{_fmt(t3[j]['overshoot_pct'], 3)} ({_fmt(p['overshoot_pct'], 3)})      "
                     f"{_fmt(t3[j]['rise_time_s'])} ({_fmt(p['rise_time_s'])})")
    return "\n".join(lines)


def _convergence(a: dict, b: dict, ra: SimResult, rb: SimResult) -> dict:
    """Table 3 at the configured step vs a quarter of it: relative change, or within one sample."""
    dt = float(ra.time[1] - ra.time[0]) if len(ra.time) > 1 else 0.0
    worst = {}
    ok = True
    for j in a:
        for k in METRICS:
            x, y = _num(a[j][k]), _num(b[j][k])
            if not (math.isfinite(x) and math.isfinite(y)):
                same = not math.isfinite(x) and not math.isfinite(y)
                rel = 0.0 if same else math.inf
            else:
                rel = abs(x - y) / max(abs(y), 1e-12)
                if k.endswith("_s") and abs(x - y) <= dt + 1e-12:
                    rel = 0.0
                if k.endswith("_pct") and abs(x - y) <= 0.01:
                    rel = 0.0  # 0.01 percentage points: below the resolution Table 3 prints
            worst[f"{j}.{k}"] = rel
            ok = ok and rel <= 0.01
    return {"converged": ok, "criterion": "every Table 3 metric within 1 % (or one log sample / 0.01 %-points) at a quarter of the step",
            "max_relative_change": max(worst.values()) if worst else 0.0, "per_metric": worst,
            "dt_plant": [ra.meta["dt_plant"], rb.meta["dt_plant"]], "control_period": [ra.meta["control_period"], rb.meta["control_period"]]}


def _targets(t3: dict, p3: dict) -> dict:
    res = {}
    for j, row in t3.items():
        res[j] = {"settling_below_paper": bool(_num(row["settling_time_s"]) < p3[j]["settling_time_s"]),
                  "overshoot_at_most_1pct": bool(_num(row["overshoot_pct"]) <= 1.0)}
    res["all_met"] = all(v["settling_below_paper"] and v["overshoot_at_most_1pct"] for v in res.values())
    return res


def _max_abs(e) -> float:
    # NaN (reported as null) when there are no samples: a run shorter than the window, or one
    # that diverged early
    return float(np.max(np.abs(e))) if e.size else math.nan


def _rms(e) -> float:
    return float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan


def _velocity_errors(r: SimResult) -> dict:
    out = {}
    for tj, aj in TABLE_JOINTS.items():
        j = r.joint_names.index(aj)
        e = r.qd_hat[:, j] - r.qd[:, j]
        late = r.time >= 0.05
        out[tj] = {"max_abs_after_50ms_rad_s": _max_abs(e[late]), "rms_rad_s": _rms(e)}
    return out


def _friction_errors(r: SimResult) -> dict:
    out = {}
    for tj, aj in TABLE_JOINTS.items():
        j = r.joint_names.index(aj)
        e = r.friction_hat[:, j] - r.friction[:, j]
        out[tj] = {"rms_Nm": _rms(e), "max_abs_Nm": _max_abs(e)}
    return out


def _adaptation(adaptive: SimResult, frozen: SimResult, m_adapt: dict, m_frozen: dict, rate) -> dict:
    """The online adaptation's effect in numbers: the adaptive net (the main run) against the frozen
    offline net (zeta1 = 0), per Table 3 joint: friction-estimate RMS error before and after
    :data:`ADAPT_SPLIT_S` and the overshoot."""
    out = {"adapt_rate": rate, "split_s": ADAPT_SPLIT_S, "joints": {}}
    for tj, aj in TABLE_JOINTS.items():
        row = {}
        for label, r in (("adaptive", adaptive), ("frozen", frozen)):
            j = r.joint_names.index(aj)
            e = r.friction_hat[:, j] - r.friction[:, j]
            early = r.time < ADAPT_SPLIT_S
            row[f"{label}_rms_before_Nm"] = _rms(e[early])
            row[f"{label}_rms_after_Nm"] = _rms(e[~early])
        row["adaptive_overshoot_pct"] = m_adapt[tj]["overshoot_pct"]
        row["frozen_overshoot_pct"] = m_frozen[tj]["overshoot_pct"]
        with np.errstate(divide="ignore", invalid="ignore"):
            row["after_ratio"] = float(np.float64(row["adaptive_rms_after_Nm"]) / row["frozen_rms_after_Nm"])
        out["joints"][tj] = row
    return out


def _write_table3(path, ours, paper):
    rows = [["metric", "joint", "fitsmc", "paper", "difference"]]
    for k in METRICS:
        for j in TABLE_JOINTS:
            a, b = _num(ours[j][k]), paper[j][k]
            rows.append([k, j, repr(a), repr(b), repr(a - b)])
    for k in ("peak_torque_Nm", "peak_speed_rad_s"):
        for j in TABLE_JOINTS:
            rows.append([k, j, repr(ours[j][k]), "", ""])
    _write_csv(path, rows)


def _write_table4(path, t4, p4):
    rows = [["metric", "case", "joint", "fitsmc", "paper"]]
    for k in METRICS:
        for case in ("with_red", "without_red", "without_red_differenced"):
            for j in TABLE4_JOINTS:
                pv = p4.get(case, {}).get(j, {}).get(k, "")
                rows.append([k, case, j, repr(t4[case][j][k]), repr(pv) if pv != "" else ""])
    _write_csv(path, rows)


def _report(cfg, cfg_path, metrics, ours, paper, results, ablations, wall, total) -> str:
    t3, p3 = ours["with_red"], paper["table3"]
    main = results["with_red"]
    g1, g2 = None, None
    obs = main.meta["blocks"]["observer"]
    g1, g2 = obs.get("gamma1"), obs.get("gamma2")
    L = []
    L.append("# fitsmc reproduction of Ali et al. (IEEE Access 2021), Section IV\n")
    L.append(f"Generated by `fitsmc reproduce` from `{cfg_path.name}` (config hash `{main.meta['config_hash']}`) "
             f"with fitsmc {main.meta['fitsmc']}, numpy {main.meta['numpy']}, numba {main.meta['numba']}; "
             f"all {len(results)} runs took {total:.1f} s including JIT.\n")
    tg = metrics["targets"]
    conv = metrics["convergence"]
    L.append("## Summary\n")
    L.append(f"* Scenario: the 4 reported joints of the ED-7220C (roll locked), {cfg.arm.payload:g} kg payload, LuGre friction "
             f"of Table 2 on every joint, steps of {_fl(cfg.reference.final)} rad from q = 0, "
             f"{cfg.sim.t_final:g} s, RK4 plant at {cfg.sim.dt_plant:g} s, controller every {cfg.sim.control_period or cfg.sim.dt_plant:g} s, "
             "no actuator limits (as in the paper).")
    L.append(f"* Targets (every joint settles faster than Table 3 and overshoots at most 1.0 %): "
             f"**{'met' if tg['all_met'] else 'NOT met'}**.")
    L.append(f"* Numerical convergence (same run at a quarter of the plant step and control period): "
             f"**{'converged' if conv['converged'] else 'NOT converged'}**, largest relative change of a Table 3 metric "
             f"{conv['max_relative_change']:.2%} ({conv['criterion']}).")
    L.append(f"* The main run's blocks reading plant internals: {main.meta['reads_truth'] or 'none'} "
             "(the plant's true state reaches the controller only through the observer and estimator, and only where the "
             "config says so; see 'Oracle runs' below).\n")

    L.append("## Table 3 - performance of the four joints (FIT-SMC + RED + FFNN)\n")
    L.append("Our value first, the paper's in parentheses.  Metrics follow MATLAB `stepinfo` with y_final = the "
             "reference and y_initial = the initial angle (2 % settling band, 10-90 % rise).\n")
    rows = []
    for k, lab in METRIC_LABELS.items():
        rows.append([lab] + [f"{_fmt(t3[j][k])} ({_fmt(p3[j][k])})" for j in TABLE_JOINTS])
    rows.append(["Peak torque [N m]"] + [f"{t3[j]['peak_torque_Nm']:.0f}" for j in TABLE_JOINTS])
    rows.append(["Peak speed [rad/s]"] + [f"{t3[j]['peak_speed_rad_s']:.2f}" for j in TABLE_JOINTS])
    L.append(md_table(["metric"] + list(TABLE_JOINTS), rows) + "\n")

    L.append("## Table 4 - with and without RED (waist, shoulder)\n")
    L.append("\"Without RED\" has two readings, both shown: the paper compares with the case \"when velocities of waist "
             "and shoulder joints are available for control design\", i.e. the controller is fed the **true joint "
             "velocity** (`without_red`); the practical alternative is the **backward difference of the encoder "
             "position**, (q_k - q_(k-1))/Ts (`without_red_differenced`). Everything else is identical.\n")
    p4 = paper["table4"]
    rows = []
    for k, lab in METRIC_LABELS.items():
        row = [lab]
        for j in TABLE4_JOINTS:
            row.append(f"{_fmt(metrics['table4']['with_red'][j][k])} ({_fmt(p4['with_red'][j][k])})")
            row.append(f"{_fmt(metrics['table4']['without_red'][j][k])} ({_fmt(p4['without_red'][j][k])})")
            row.append(f"{_fmt(metrics['table4']['without_red_differenced'][j][k])}")
        rows.append(row)
    hdr = ["metric"]
    for j in TABLE4_JOINTS:
        hdr += [f"{j} with RED", f"{j} true velocity", f"{j} differenced"]
    L.append(md_table(hdr, rows) + "\n")

    # ------------------------------------------------------------- discussion
    L.append("## Discussion of every difference\n")
    for j in TABLE_JOINTS:
        a, b = t3[j], p3[j]
        L.append(f"* **{j}**: settling {_fmt(a['settling_time_s'])} s vs {_fmt(b['settling_time_s'])} s, overshoot "
                 f"{_fmt(a['overshoot_pct'], 3)} % vs {_fmt(b['overshoot_pct'], 3)} %, rise {_fmt(a['rise_time_s'])} s vs "
                 f"{_fmt(b['rise_time_s'])} s, peak time {_fmt(a['peak_time_s'])} s vs {_fmt(b['peak_time_s'])} s.")
    L.append("")
    L.append("* **Why the shapes differ.** The paper gives no controller, observer or network gains, no masses or inertias "
             "and no step amplitudes (docs/paper-notes.md). Our gains were chosen once, the same on every joint, so that the "
             "linear part of the sliding dynamics has a double pole at -alpha = -Upsilon_1 (critically damped) and the "
             "integral terminal term adds a small overshoot; with reaching terms inside M and exact friction compensation the "
             "closed loop is nearly decoupled, so all four joints respond almost identically. The paper's joints differ "
             "(elbow slowest, shoulder with 1.5 % overshoot), which points to per-joint gains, a different mass model or "
             "reaching terms outside M (Eq. 38), none of which can be recovered from the text.")
    L.append("* **Peak times.** The paper's elbow and wrist peak at 5 s and 4.9992 s, i.e. at the end of the window: "
             "MATLAB's stepinfo reports the time of the largest |y|, and a monotone response that creeps towards its "
             "final value peaks at the last sample. Our responses overshoot slightly on every joint, so the peak time is "
             "the time of that overshoot. This is a property of the metric, not of the control.")
    L.append("* **Undershoot.** Table 3 reports 0.1064 % on the shoulder and 0.0015 % on the elbow, ours are "
             f"{_fmt(t3['shoulder']['undershoot_pct'], 3)} % and {_fmt(t3['elbow']['undershoot_pct'], 3)} %: with exact "
             "inverse dynamics there is no initial motion against the step. An undershoot needs a model or friction error "
             "at t = 0 (the research note's prototype produced one only with the reaching terms outside M).")
    wr, wo, wd = (metrics["table4"][c] for c in ("with_red", "without_red", "without_red_differenced"))
    worse = all(_num(wo[j]["settling_time_s"]) > _num(wr[j]["settling_time_s"]) + 1e-3 for j in TABLE4_JOINTS)
    L.append(f"* **Table 4: without RED is {'worse' if worse else 'NOT worse'} than with RED here.** With the true "
             f"velocity the waist settles in {_fmt(wo['waist']['settling_time_s'])} s (with RED "
             f"{_fmt(wr['waist']['settling_time_s'])} s) and overshoots {_fmt(wo['waist']['overshoot_pct'], 3)} % "
             f"({_fmt(wr['waist']['overshoot_pct'], 3)} %); the paper reports 0.2863 s / 2.57 % without RED against "
             "0.2060 s / 1.08 % with it. A differentiator cannot give the controller better information than the exact "
             "derivative, so in this noise-free simulation the RED can at best match the true velocity; it does so "
             f"within {metrics['velocity_estimate']['waist']['max_abs_after_50ms_rad_s']:.3f} rad/s after 50 ms "
             "(Fig. 8). The paper's gap must come from something it does not describe (e.g. a different controller tuning "
             "in its without-RED run, or a filtered or noisy velocity signal).")
    L.append(f"* **Differenced encoder position.** The backward difference gives "
             f"{_fmt(wd['waist']['settling_time_s'])} s / {_fmt(wd['waist']['overshoot_pct'], 3)} % on the waist - the same as the "
             "RED. This is exact, not a coincidence: with noise-free samples the implicit-Euler RED stays in its discrete "
             "sliding mode (|q_(k+1) - q_k - Ts x2_k| <= Ts^2 k2), where its update reduces to x1 = q_k and "
             "x2 = (q_k - q_(k-1))/Ts. The RED earns its keep only with measurement noise or quantisation, which the paper's "
             "simulation does not have.")
    ad = metrics["adaptation"]
    aj = ad["joints"]

    def arrow(key):
        return ", ".join(f"{j} {_fmt(aj[j]['frozen_' + key])} -> {_fmt(aj[j]['adaptive_' + key])}" for j in TABLE_JOINTS)

    ratios = [aj[j]["after_ratio"] for j in TABLE_JOINTS if math.isfinite(aj[j]["after_ratio"])]
    worse = sum(r > 1.0 for r in ratios)
    verdict = (f"after {ad['split_s']:g} s the adaptive estimate is worse than the frozen one on {worse} of {len(ratios)} "
               f"joints (adaptive / frozen RMS error {min(ratios):.3g} to {max(ratios):.3g})" if ratios else
               f"no samples after {ad['split_s']:g} s")
    L.append(f"* **Online adaptation (Eq. 56), zeta1 = {ad['adapt_rate']}, against the frozen offline net (zeta1 = 0)** "
             f"(`nn_frozen`; frozen -> adaptive): friction-estimate RMS error before {ad['split_s']:g} s [N m]: "
             f"{arrow('rms_before_Nm')}; after {ad['split_s']:g} s [N m]: {arrow('rms_after_Nm')}; overshoot [%]: "
             f"{arrow('overshoot_pct')}.  So {verdict}.  Adaptation from a wrong offline net is exercised in "
             "`tests/test_estimator_closed_loop.py` (a perturbed net; the printed (+) sign of Eq. 56 diverges there).")
    L.append("* **Torques and speed.** The 1 rad steps demand peak torques of "
             + ", ".join(f"{j} {t3[j]['peak_torque_Nm']:.0f} N m" for j in TABLE_JOINTS)
             + " and joint speeds up to "
             + f"{max(t3[j]['peak_speed_rad_s'] for j in TABLE_JOINTS):.1f} rad/s at t = 0, far beyond a 33 kg educational "
             "arm whose Table 1 tool speed is about 100 mm/s; 0.2 s settling is a property of the paper's idealised setting "
             "(no torque limits), not of the real ED-7220C.\n")

    L.append("## Ablations (same scenario, one change each)\n")
    rows = []
    suspect = []
    for k, (desc, _) in ablations.items():
        m = ours[k]
        r = results[k]
        # the label is the run's own status, with its sanity checks (fitsmc.simulation.SanityCheck)
        if r.status != "ok" or not m:
            rows.append([k, desc, r.status, "", "", ""])
            suspect.append(f"* `{k}` ({r.status}): {r.message}")
            continue
        rows.append([k, desc, r.status,
                     " / ".join(_fmt(m[j]["settling_time_s"], 3) for j in TABLE_JOINTS),
                     " / ".join(_fmt(m[j]["overshoot_pct"], 2) for j in TABLE_JOINTS),
                     "yes" if r.meta["reads_truth"] else "no"])
    L.append(md_table(["run", "change", "status", "t_s [s] waist/shoulder/elbow/wrist", "OS [%]", "reads plant truth"], rows) + "\n")
    if suspect:
        L.append("Runs without numbers above did not pass the run's checks; their metrics are not reported:\n")
        L.extend(suspect)
        L.append("")
    if "reaching_outside_mass" in results:
        L.append(f"The Eq. 38 variant (reaching terms outside M) ended `{results['reaching_outside_mass'].status}`. With the "
                 "same Upsilon values it acts through M^-1: on the light "
                 "joints (M_ii ~ 0.1-0.3 kg m^2) the initial reaching acceleration Upsilon_1 |s(0)| / M_ii reaches several "
                 "thousand rad/s^2, above the RED's gain k2 = gamma_2/2 (the bound on |qdd| it can follow exactly), so the "
                 "velocity estimate loses its sliding mode and the loop goes unstable. With the true velocity the same variant "
                 "is stable (and faster on the light joints); Eq. 38 therefore needs per-joint Upsilon scaled to each joint's "
                 "inertia, or the reaching terms inside M as fitsmc does by default.\n")
    fe = metrics["friction_estimate"]
    L.append("Friction estimate of the main run (FFNN, observer inputs): RMS error "
             + ", ".join(f"{j} {fe[j]['rms_Nm']:.3f} N m" for j in TABLE_JOINTS)
             + " against a Table 2 Coulomb level of 6.98 N m.\n")

    L.append("## Oracle runs\n")
    L.append("Blocks that read plant internals, per run (`meta.reads_truth` in the results): "
             + "; ".join(f"`{k}`: {r.meta['reads_truth'] or 'none'}" for k, r in results.items())
             + ". `true_state` is the observer of the 'without RED (true velocity)' reading; `ideal` and the `paper` input "
             "mode of the FFNN read the plant's friction state, which no real sensor measures.\n")

    L.append("## Assumptions (values the paper does not give)\n")
    c = main.meta["blocks"]["controller"]
    e = main.meta["blocks"]["estimator"]
    L.append(md_table(["quantity", "value", "reason"], [
        ["link masses, COMs, inertias", "ed7220c preset", "not published; 33 kg total split by link size, rods/cylinders (arm/presets/ed7220c.toml)"],
        ["reflected actuator inertia", "0.05 kg m^2 per joint", "geared DC servo N^2 J_m; keeps the light wrist from stick-slip"],
        ["payload", f"{cfg.arm.payload:g} kg at the tool point", "Table 1 load capacity"],
        ["step amplitudes", f"{_fl(cfg.reference.final)} rad", "shoulder upwards to stay inside its range; metrics are relative"],
        ["horizon", f"{cfg.sim.t_final:g} s", "Table 3 peak times 5 and 4.9992 s"],
        ["plant step / control period", f"{cfg.sim.dt_plant:g} s / {cfg.sim.control_period or cfg.sim.dt_plant:g} s", "converged (see above)"],
        ["FIT-SMC alpha, beta, gamma", f"{c['alpha'][0]:g}, {c['beta'][0]:g}, {c['exponent'][0]:g}", "double pole at -alpha with Upsilon_1 = alpha"],
        ["Upsilon_1, Upsilon_2, switch", f"{c['reaching_linear'][0]:g}, {c['reaching_switch'][0]:g}, {c['switch']} (phi = {c['boundary_layer'][0]:g})", "paper: 'no switch function'"],
        ["RED chi, eps, beta, V", f"{obs.get('offset', ['-'])[0]}, {obs.get('eps', ['-'])[0]}, {obs.get('beta', ['-'])[0]}, {obs.get('accel_bound', ['-'])[0]} -> gamma1 = {g1[0] if g1 else '-'}, gamma2 = {g2[0] if g2 else '-'}", "Eqs. 17-18; research note 2d"],
        ["RED discretisation", obs.get("method", "-"), "implicit Euler: no discretisation chattering"],
        ["FFNN", f"3-{e.get('hidden_units', 10)}-1, inputs '{e.get('inputs')}', zeta1 = {e.get('adapt_rate')}", "LM training on LuGre data; sign of Eq. 56 corrected"],
    ]) + "\n")
    L.append("The full list with sources is `docs/paper-notes.md`.\n")
    L.append("## Corrections to the printed equations used here\n")
    L.append("* Eq. 29 (and 30-33, 41, 46, 49-52): `beta |e|^gamma sign(e)` instead of `beta |e_dot|^gamma sign(e)` (exact derivative of Eq. 28).")
    L.append("* Eqs. 34, 37, 38, 51: `alpha e_dot` and `|e|^gamma` instead of `alpha (r_1 - r_dot_d)` and `|r_1 - r_dot_d|^gamma`.")
    L.append("* Eq. 19: the velocity estimate drives the position estimate (`+ r_hat_2b`, as in Eqs. 20-22).")
    L.append("* Eq. 36/42: reaching terms premultiplied by M so that Eq. 42 holds; `sat(s/phi)` for `sign(s)` (the paper claims no switching function).")
    L.append("* Eq. 45: T <= (1/Upsilon_1) ln(1 + Upsilon_1 |s(0)| / Upsilon_2).")
    L.append("* Eq. 56: dQ/dt = -zeta1 P (M^-1 s) (the printed + sign makes V_dot grow).")
    L.append("* FFNN inputs: [z_hat, dz_hat, qd_hat] from a LuGre observer; the plant's z is not measurable.\n")
    L.append("## Files\n")
    L.append("`metrics.json` (all numbers, machine-readable), `table3.csv`, `table4.csv`, `with_red.npz` (the main run, "
             "loadable with `fitsmc.simulation.SimResult.load_npz`), figures `fig04_step_response.png`, "
             "`fig05_control_torque.png`, `fig06_tracking_error.png`, `fig07_friction.png`, `fig08_velocity_estimate.png`, "
             "`fig09_waist_red.png`, `fig10_shoulder_red.png`.\n")
    L.append("Run wall times [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in wall.items()) + ".\n")
    return "\n".join(L)

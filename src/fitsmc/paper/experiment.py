"""The paper's experiment: the runs of ``fitsmc reproduce`` and the numbers they give.

Runs, variants and ablations: :mod:`fitsmc.paper` (package docstring).  The report's prose is
:mod:`fitsmc.paper.report`; every number in it comes from here (``metrics.json``), from
``data/paper_results.toml`` or from the config.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from .. import config as C
from ..io import atomic_open, fmt_number, write_json_atomic, write_text_atomic
from ..build import build, build_arm
from ..metrics import evaluate_run
from ..simulation import SimResult, to_jsonable

#: Table 3's joint names -> the arm's joint names
TABLE_JOINTS = {"waist": "waist", "shoulder": "shoulder", "elbow": "elbow", "wrist": "wrist_pitch"}
TABLE4_JOINTS = ("waist", "shoulder")
#: Table 3's metrics (keys of fitsmc.metrics.evaluate_run's step metrics)
METRICS = ("settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s", "peak_time_s")
#: friction-estimate errors of the adaptation comparison are split at this time [s]: every joint of
#: the paper run has settled (2 % band) by ~0.19 s, so the later window is the joints at rest
ADAPT_SPLIT_S = 0.3
#: the targets of the reproduction: every joint settles faster than Table 3 and overshoots at most this [%]
OVERSHOOT_TARGET_PCT = 1.0
#: the velocity-estimate error is also reported after this time [s] (the observer's transient is over)
VELOCITY_LATE_S = 0.05
#: the convergence check: every Table 3 metric within this relative change at a quarter of the step,
#: or within one log sample (times) or PCT_RESOLUTION percentage points (overshoots)
CONVERGENCE_REL = 0.01
PCT_RESOLUTION = 0.01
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
    keys = METRICS + ("peak_torque_Nm", "peak_speed_rad_per_s", "final_error_rad")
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


#: numbers of the console summary and the report: fixed decimals, as Table 3 prints them
_fmt = functools.partial(fmt_number, decimals=True)


def _write_csv(path: Path, rows: list[list]):
    with atomic_open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def reproduce(out, *, config_path=None, quiet: bool = False, overrides=None) -> str:
    """Run the paper's experiment and write every table, figure and the report into ``out``
    (``overrides``: ``["key=value", ...]`` applied to the config as ``--set`` does)."""
    from tqdm.auto import tqdm

    from .. import plots
    from .report import report_markdown

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = Path(config_path) if config_path else paper_config_path()
    cfg = C.load_config(cfg_path, overrides=overrides)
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
                                            joints=joints, labels=labels, t_max=1.0, zoom_from=0.05,
                                            title="Fig. 5 - control torque (right: zoom after the first 50 ms)")
    err = main.q - main.q_ref
    figs["fig06"] = plots.plot_joint_series(main, out / "fig06_tracking_error.png", err, ylabel="error [deg]",
                                            joints=joints, labels=labels, scale=180 / math.pi, zoom_from=0.5,
                                            title="Fig. 6 - tracking error e = q - q_d over 5 s (right: zoom after 0.5 s)")
    figs["fig07"] = plots.plot_joint_series(main, out / "fig07_friction.png", main.friction, ylabel="friction [N m]",
                                            joints=joints, labels=labels, t_max=1.0, overlay=main.friction_hat,
                                            series_label="plant LuGre T_F", overlay_label="FFNN estimate", error_label="estimate - plant [N m]",
                                            title="Fig. 7 - friction torque: plant vs FFNN estimate")
    figs["fig08"] = plots.plot_joint_series(main, out / "fig08_velocity_estimate.png", main.qd, ylabel="velocity [rad/s]",
                                            joints=joints, labels=labels, t_max=1.0, overlay=main.qd_hat,
                                            series_label="true velocity", overlay_label="RED estimate", error_label="estimate - true [rad/s]",
                                            title="Fig. 8 - joint velocity: true vs RED estimate")
    cmp = {"with RED": main, "without RED (true velocity)": results["without_red"],
           "without RED (differenced encoder)": results["without_red_differenced"]}
    figs["fig09"] = plots.plot_compare(cmp, "waist", out / "fig09_waist_red.png", label="waist",
                                       title="Fig. 9 - waist with and without RED")
    figs["fig10"] = plots.plot_compare(cmp, "shoulder", out / "fig10_shoulder_red.png", label="shoulder",
                                       title="Fig. 10 - shoulder with and without RED")
    from ..animate import plot_tool_path

    figs["tool_path"] = plot_tool_path(main, arms["with_red"], out / "tool_path.png",
                                       title="Tool path (not in the paper): forward kinematics of q and q_d")
    total = time.perf_counter() - t_start
    report = report_markdown(cfg, cfg_path, metrics, ours, paper, results, arms, ablations, wall, total)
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
                if k.endswith("_pct") and abs(x - y) <= PCT_RESOLUTION:
                    rel = 0.0  # below the resolution Table 3 prints
            worst[f"{j}.{k}"] = rel
            ok = ok and rel <= CONVERGENCE_REL
    criterion = (f"every Table 3 metric within {CONVERGENCE_REL * 100:g} % (or one log sample / {PCT_RESOLUTION:g} "
                 "%-points) at a quarter of the step")
    return {"converged": ok, "criterion": criterion,
            "max_relative_change": max(worst.values()) if worst else 0.0, "per_metric": worst,
            "dt_plant": [ra.meta["dt_plant"], rb.meta["dt_plant"]], "control_period": [ra.meta["control_period"], rb.meta["control_period"]]}


def _targets(t3: dict, p3: dict) -> dict:
    res = {}
    for j, row in t3.items():
        res[j] = {"settling_below_paper": bool(_num(row["settling_time_s"]) < p3[j]["settling_time_s"]),
                  "overshoot_at_most_1pct": bool(_num(row["overshoot_pct"]) <= OVERSHOOT_TARGET_PCT)}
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
        late = r.time >= VELOCITY_LATE_S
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
    for k in ("peak_torque_Nm", "peak_speed_rad_per_s"):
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



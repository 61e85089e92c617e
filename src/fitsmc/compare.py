"""``fitsmc compare``: every controller on one scenario, with the same sensors, limits and plant.

Variants: every registered controller declares its own in its config model
(:meth:`fitsmc.config.types.ControllerConfig.compare_variants`: a name, a description and the
estimator it runs with; by default one variant named as the controller, without friction
compensation), so a new controller is in ``fitsmc compare --controllers <name>`` without an edit
here.  The built-in ones (default ``compare.controllers``):

==================  ==========================================================================
``pid``             PID + nominal gravity compensation (:class:`fitsmc.controller.PID`), no
                    friction compensation
``ctc``             computed-torque PD (:class:`fitsmc.controller.ComputedTorque`), no
                    friction compensation
``smc``             classical SMC, linear surface (:class:`fitsmc.controller.SMC`), no
                    friction compensation
``fitsmc``          FIT-SMC with the config's ``[estimator]`` (the paper: FFNN)
``fitsmc_nocomp``   FIT-SMC without friction compensation (``estimator.kind = "none"``)
``fitsmc_ideal``    FIT-SMC with the plant's true friction torque (``estimator.kind =
                    "ideal"``): an upper bound that reads plant truth, flagged in every table
==================  ==========================================================================

Gains: ``[compare.<kind>]`` when given, else ``[controller]`` when it is of that kind, else the
defaults of the config tables (:class:`fitsmc.config.PIDConfig` etc.).  Everything else
(``[arm]``, ``[friction]``, ``[sim]``, ``[reference]``, ``[sensor]``, ``[observer]``,
``[actuator]``, ``[nominal]``) is shared, so the variants differ only in the controller and the
estimator.

Metrics per variant: :func:`fitsmc.metrics.evaluate_run`, the one definition every command uses
(error ``e = q - q_ref``, tracking metrics against the reference trajectory, step metrics only for
joints whose reference is a step, null with a reason where a metric does not apply).  The table
shows the aggregates of :data:`METRIC_KEYS`; ``compare_joints.csv`` and ``compare.json`` hold the
per-joint values and the reasons.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from . import config as C
from .io import fmt_number, md_table
from .build import build
from .metrics import AGGREGATE_METRICS, evaluate_run, unavailable
from .simulation import to_jsonable

METRIC_KEYS = AGGREGATE_METRICS
#: the aggregates shown in compare.md (compare.csv and compare.json hold every one)
TABLE_KEYS = ("settling_time_s", "overshoot_pct", "itae_rad_s2", "rms_error_rad", "max_error_rad", "final_tool_error_mm",
              "max_final_error_rad", "max_final_error_counts", "peak_torque_Nm", "chattering_Nm_per_s")
METRIC_LABELS = {
    "settling_time_s": "settling [s]", "overshoot_pct": "overshoot [%]", "undershoot_pct": "undershoot [%]",
    "rise_time_s": "rise [s]", "iae_rad_s": "IAE [rad s]", "itae_rad_s2": "ITAE [rad s^2]",
    "rms_error_rad": "RMS error [rad]", "max_error_rad": "max error [rad]",
    "max_final_error_rad": "max final joint error [rad]", "max_final_error_counts": "max final joint error [counts]",
    "final_tool_error_mm": "final tool error [mm]",
    "peak_torque_Nm": "peak |tau| [N m]", "chattering_Nm_per_s": "chattering [N m/s]",
    "peak_speed_rad_per_s": "peak |qd| [rad/s]",
}
def variants() -> dict:
    """``{variant name: (controller kind, Variant)}`` of every registered controller, in the
    table's order (:func:`fitsmc.config.compare_variants`)."""
    return C.compare_variants()


def variant_config(cfg: C.Config, name: str, engine: str | None = None) -> C.Config:
    """The validated config of variant ``name`` of ``cfg`` (see the module docstring), on the
    plant ``engine`` (default: the config's ``plant.engine``)."""
    table_of = variants()
    if name not in table_of:
        raise ValueError(f"controller {name!r} is not one of {', '.join(table_of)}")
    kind, variant = table_of[name]
    d = C.config_to_dict(cfg)
    table = getattr(cfg.compare, kind)
    if table is not None:
        d["controller"] = table.model_dump(mode="json")
    elif cfg.controller.kind != kind:
        d["controller"] = {"kind": kind}
    if variant.estimator is not None:
        d["estimator"] = {"kind": variant.estimator}
    d["name"] = f"{cfg.name}:{name}"
    if engine is not None:
        d["plant"] = {**d.get("plant", {}), "engine": engine}
    return C.parse_config(d, source=f"compare variant {name}")


def nan_metrics() -> dict:
    """Every aggregate metric null (a run that could not be evaluated)."""
    return {k: None for k in METRIC_KEYS}


def run_metrics(res, arm, drive_torque=None) -> dict:
    """:func:`fitsmc.metrics.evaluate_run` of a finished run, or every metric null with the
    reason when the run did not finish (a diverged or failed run's prefix is not measured)."""
    if res.status not in ("ok", "suspect"):
        return unavailable(f"the run did not finish ({res.status}): {res.message}", res.joint_names)
    return evaluate_run(res, arm, drive_torque=drive_torque)


def evaluate(cfg: C.Config, name: str, engine: str | None = None, **sim_options) -> dict:
    """Build and simulate variant ``name`` (on the plant ``engine``, default the config's);
    returns a JSON-ready record and the result.

    ``sim_options`` go to :func:`fitsmc.simulation.simulate` (a Monte Carlo worker passes
    ``chunk_wall_time=math.inf``: one kernel call, bitwise the same result)."""
    vc = variant_config(cfg, name, engine)
    t0 = time.perf_counter()
    run = build(vc)
    res = run.simulate(throw=False, **sim_options)
    wall = time.perf_counter() - t0
    ev = run_metrics(res, run.arm, run.drive_torque(res))
    rec = {
        "controller": name, "engine": vc.plant.engine, "description": variants()[name][1].description,
        "status": res.status, "message": res.message,
        "metrics": ev["aggregate"], "metric_reasons": ev["aggregate_reasons"], "joints": ev["joints"],
        "joint_reasons": ev["joint_reasons"], "step_joints": ev["step_joints"], "convention": ev["convention"],
        "reads_truth": res.meta["reads_truth"],
        "config_hash": res.meta["config_hash"], "wall_time_s": wall,
        "blocks": {k: res.meta["blocks"][k] for k in ("controller", "estimator")},
    }
    return {"record": rec, "result": res}


def markdown_table(records: dict) -> str:
    """The comparison as a Markdown table (one row per controller)."""
    header = ["controller", "status"] + [METRIC_LABELS[k] for k in TABLE_KEYS] + ["reads plant truth"]
    rows = []
    for name, r in records.items():
        # a run that is not ok has no numbers in the table (they stay in compare.json for diagnosis)
        cells = [fmt_number(r["metrics"][k]) if r["status"] == "ok" else "-" for k in TABLE_KEYS]
        rows.append([name, r["status"]] + cells
                    + ["yes" if r["reads_truth"] else "no"])
    return md_table(header, rows)


def _scenario(cfg: C.Config) -> dict:
    d = C.config_to_dict(cfg)
    return {k: d[k] for k in ("name", "description", "arm", "friction", "plant", "sim", "reference", "sensor", "observer",
                              "actuator", "nominal")}


def _engines(engines, cfg) -> list:
    from .plant_mujoco import ENGINES

    names = [cfg.plant.engine] if engines is None else list(engines)
    for e in names:
        if e not in ENGINES:
            raise ValueError(f"--engines: {e!r} is not one of {', '.join(ENGINES)}")
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"--engines must name each plant engine once, got {','.join(names) or '(none)'}")
    return names


def compare(cfg: C.Config, *, controllers=None, engines=None, out=None, plots: bool = True, progress: bool = False,
            source: str = "") -> dict:
    """Run every variant in ``controllers`` (default ``compare.controllers``) on ``cfg``.

    ``engines`` (e.g. ``["fitsmc", "mujoco"]``, default the config's ``plant.engine``) runs
    every variant on each plant; with more than one, rows are labelled ``<variant>@<engine>``
    (records carry ``engine`` either way).

    Writes ``compare.csv``, ``compare_joints.csv``, ``compare.json``, ``compare.md`` and (with
    ``plots``) ``compare_position.png``, ``compare_error.png``, ``compare_torque.png`` into
    ``out`` when given.  Returns ``{"records": {name: record}, "results": {name: SimResult},
    "markdown": str}``.
    """
    from tqdm.auto import tqdm

    names = list(controllers) if controllers is not None else list(cfg.compare.controllers)
    known = variants()
    for nm in names:
        if nm not in known:
            raise ValueError(f"--controllers: {nm!r} is not one of {', '.join(known)}")
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"--controllers must name each controller once, got {','.join(names) or '(none)'}")
    plants = _engines(engines, cfg)
    if "mujoco" in plants:
        from .plant_mujoco import import_mujoco

        import_mujoco()          # a missing extra is reported before any run
    t_start = time.perf_counter()
    records, results = {}, {}
    jobs = [(nm, e) for nm in names for e in plants]
    bar = tqdm(jobs, desc="compare", unit="run", disable=not progress, leave=False)
    for nm, e in bar:
        label = nm if len(plants) == 1 else f"{nm}@{e}"
        bar.set_postfix_str(label)
        ev = evaluate(cfg, nm, e)
        records[label] = ev["record"]
        results[label] = ev["result"]
    bar.close()
    total = time.perf_counter() - t_start
    md = markdown_table(records)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        _write(out, cfg, records, md, total, source)
        if plots:
            plot_comparison(results, out)
    return {"records": records, "results": results, "markdown": md, "wall_time_s": total}


def _cell(x) -> str:
    """A CSV cell: the float's repr, empty for a metric that does not apply (reason in compare.json)."""
    return "" if x is None else repr(x)


def _write(out: Path, cfg, records, md, total, source):
    from .io import atomic_open, write_json_atomic, write_text_atomic

    with atomic_open(out / "compare.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "status"] + list(METRIC_KEYS) + ["reads_truth", "message"])
        for nm, r in records.items():
            w.writerow([nm, r["status"]] + [_cell(r["metrics"][k]) for k in METRIC_KEYS]
                       + [";".join(r["reads_truth"]), r["message"]])
    with atomic_open(out / "compare_joints.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        keys = None
        for nm, r in records.items():
            for joint, row in r["joints"].items():
                if keys is None:
                    keys = list(row)
                    w.writerow(["controller", "status", "joint"] + keys)
                w.writerow([nm, r["status"], joint] + [_cell(row[k]) for k in keys])
    doc = {"format": "fitsmc-compare", "version": 1, "source": source, "scenario": _scenario(cfg),
           "controllers": records, "wall_time_s": total}
    write_json_atomic(out / "compare.json", to_jsonable(doc))
    s = cfg.sim
    lines = [f"# Controller comparison: {cfg.name}\n",
             f"{cfg.description}\n" if cfg.description else "",
             f"Scenario: {cfg.arm.joints} joints, {cfg.arm.payload:g} kg payload, reference `{cfg.reference.kind}`, "
             f"sensor `{cfg.sensor.kind}`, observer `{cfg.observer.kind}`, actuator `{cfg.actuator.kind}`, "
             f"{s.t_final:g} s, plant step {s.dt_plant:g} s, control period {s.control_period or s.dt_plant:g} s, "
             f"plant {', '.join(sorted({r.get('engine', cfg.plant.engine) for r in records.values()}))}; "
             f"all {len(records)} runs took {total:.1f} s.\n",
             md + "\n",
             "Metrics: `fitsmc.metrics.evaluate_run` (the same for simulate, compare, montecarlo and reproduce); error "
             "e = q - q_d against the reference trajectory.  Settling, overshoot: MATLAB stepinfo (2 % band) on the joints "
             "whose reference is a step, the largest over them, n/a for a move or a sine; ITAE: sum over joints; RMS: over "
             "all joints and samples; tool error: |p(q(T)) - p(q_d(T))|; peak |tau| and chattering (total variation per "
             "second, summed over joints) of the drive torque without the external disturbance.  `fitsmc_ideal` reads the "
             "plant's friction torque (an upper bound, not a realisable controller).\n"]
    why = {}
    for r in records.values():
        for k, reason in r.get("metric_reasons", {}).items():
            if k in TABLE_KEYS:
                why.setdefault(k, reason)
    for k, reason in why.items():
        lines.append(f"* {METRIC_LABELS[k]} n/a: {reason}")
    for nm, r in records.items():
        if r["status"] != "ok":
            lines.append(f"* `{nm}` {r['status']}: {r['message']}")
    write_text_atomic(out / "compare.md", "\n".join(lines) + "\n")


def plot_comparison(results: dict, out: Path | None = None) -> list:
    """Three :class:`matplotlib.figure.Figure` s (saved into ``out`` when given): position vs
    reference and tracking error (one panel per joint, the controllers overlaid), and the drive
    torque as small multiples, one panel per controller with a line per joint (six controllers'
    torques overlaid, a sliding-mode controller's chattering hides every other curve).  A torque
    panel whose few spikes would squeeze the rest into under half its height shows the central
    98 % of its samples and says so in its title; the legends sit below the panels."""
    from .plots import PALETTE, RAD2DEG, _finish_saved, joint_grid, legend_below, pretty, style

    first = next(iter(results.values()))
    n = first.n
    figs = []
    styles = ["-", "--", "-.", ":"]
    with style():
        for what, ylabel, fname in (("q", "angle [deg]", "compare_position.png"),
                                    ("e", "error q - q_d [deg]", "compare_error.png")):
            fig, axes = joint_grid(n, height=2.4, width=10.0)
            for k, (nm, res) in enumerate(results.items()):
                if len(res.time) < 2:
                    continue
                c = PALETTE[k % len(PALETTE)]
                ls = styles[k % len(styles)]
                for j, ax in enumerate(axes):
                    y = res.q[:, j] if what == "q" else res.q[:, j] - res.q_ref[:, j]
                    ax.plot(res.time, y * RAD2DEG, color=c, lw=1.1, ls=ls,
                            label=nm + ("" if res.success else f" ({res.status})"))
                    if what == "q" and k == 0:
                        ax.plot(res.time, res.q_ref[:, j] * RAD2DEG, color="0.5", lw=0.9, ls="--", label="reference")
            for j, ax in enumerate(axes):
                ax.set_title(pretty(first.joint_names[j]))
                ax.set_ylabel(ylabel)
            for ax in axes[-2:]:
                ax.set_xlabel("time [s]")
            fig.suptitle({"q": "joint angle (dashed grey: reference)", "e": "tracking error"}[what], fontsize=11)
            legend_below(fig, axes[:1], ncol=min(len(results) + 1, 4))
            figs.append(_finish_saved(fig, None if out is None else Path(out) / fname))
        figs.append(_finish_saved(_torque_figure(results), None if out is None else Path(out) / "compare_torque.png"))
    return figs


def _torque_figure(results: dict):
    """Drive torque (without the external disturbance): one panel per controller, a line per joint."""
    from .plots import PALETTE, drive_torque, joint_grid, legend_below, pretty

    names = list(results)
    fig, axes = joint_grid(len(names), height=2.3, width=10.0)
    for ax, nm in zip(axes, names):
        res = results[nm]
        ax.set_title(nm + ("" if res.success else f" ({res.status})"))
        ax.set_ylabel("drive torque [N m]")
        if len(res.time) < 2:
            continue
        drive = drive_torque(res)
        for j, jn in enumerate(res.joint_names):
            ax.plot(res.time, drive[:, j], color=PALETTE[j % len(PALETTE)], lw=0.9, label=pretty(jn))
        allv = drive[np.isfinite(drive)]
        if allv.size:
            lo, hi = np.percentile(allv, [1.0, 99.0], method="inverted_cdf")
            # clipped only when a few spikes would squeeze the rest into under half the axis
            if hi > lo and allv.max() - allv.min() > 2.0 * (hi - lo):
                pad = 0.1 * (hi - lo)
                ax.set_ylim(lo - pad, hi + pad)
                # in the title, not over the data
                ax.set_title(f"{ax.get_title()}  (clipped; full range [{allv.min():.3g}, {allv.max():.3g}] N m)")
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    fig.suptitle("drive torque per controller (without the external disturbance)", fontsize=11)
    legend_below(fig, axes, ncol=min(next(iter(results.values())).n, 6))
    return fig

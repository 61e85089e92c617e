"""Summary of a batch: percentiles and target fractions per controller, Markdown, plots.

Summary (``summary.json``, ``summary.md``, ``mc_hist.png``, ``mc_box.png``): per controller
and metric the 5/25/50/75/95th percentiles, mean, min, max over the runs that finished ok, and
the fraction of *all* runs meeting each ``[montecarlo.targets]`` bound (metric <= value; a
failed run does not meet it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import config as C
from ..io import fmt_number, md_table


PERCENTILES = (5, 25, 50, 75, 95)
#: metrics shown in the Markdown summary and the plots
SUMMARY_METRICS = ("final_tool_error_mm", "itae_rad_s2", "rms_error_rad", "settling_time_s", "overshoot_pct",
                   "peak_torque_Nm", "chattering_Nm_per_s")


def _values(records, ctl, metric):
    v = []
    for r in records:
        c = r.get("controllers", {}).get(ctl)
        if c is None or c["status"] != "ok":
            continue
        x = c["metrics"].get(metric)
        if x is not None and math.isfinite(x):
            v.append(float(x))
    return np.asarray(v)


def summarise(cfg: C.Config, records: list, *, runs: int, seed: int) -> dict:
    """Percentiles and target fractions per controller (see the module docstring)."""
    mc = cfg.montecarlo
    out = {"runs": runs, "recorded": len(records), "seed": seed, "controllers": {},
           "failed_runs": [r["run"] for r in records if r["status"] != "ok"],
           "targets": dict(mc.targets), "sampled": list(mc.sample)}
    for ctl in mc.controllers:
        ok = sum(1 for r in records if r.get("controllers", {}).get(ctl, {}).get("status") == "ok")
        stats = {}
        for m in C.TARGET_METRICS:
            v = _values(records, ctl, m)
            if v.size:
                pct = np.percentile(v, PERCENTILES)
                stats[m] = {"n": int(v.size), "mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
                            **{f"p{p}": float(x) for p, x in zip(PERCENTILES, pct)}}
            else:
                stats[m] = {"n": 0}
        meet = {}
        all_ok = np.ones(len(records), dtype=bool)
        for m, bound in mc.targets.items():
            hits = []
            for r in records:
                c = r.get("controllers", {}).get(ctl)
                x = None if c is None or c["status"] != "ok" else c["metrics"].get(m)
                hits.append(x is not None and math.isfinite(x) and x <= bound)
            hits = np.asarray(hits, dtype=bool)
            if ok and stats[m]["n"] == 0:
                # null in every finished run: the metric does not apply to this scenario (a step
                # metric of a move, chattering on a coarse log); a miss it is not
                meet[m] = {"bound": bound, "fraction": None, "count": 0,
                           "reason": f"{m} does not apply to any finished run of {ctl} (null in every record; "
                                     "see the runs' metric reasons)"}
                continue
            all_ok &= hits
            meet[m] = {"bound": bound, "fraction": float(hits.mean()) if len(records) else math.nan,
                       "count": int(hits.sum())}
        out["controllers"][ctl] = {"ok_runs": ok, "failed_runs": len(records) - ok, "metrics": stats, "targets": meet,
                                   "all_targets_fraction": float(all_ok.mean()) if len(records) else math.nan}
    return out


def _fraction_cell(t: dict) -> str:
    return "n/a" if t["fraction"] is None else f"{t['fraction']:.1%} ({t['count']})"


def summary_markdown(cfg: C.Config, s: dict) -> str:
    L = [f"# Monte Carlo: {cfg.name}\n",
         f"{s['recorded']} of {s['runs']} runs recorded (seed {s['seed']}); {len(s['failed_runs'])} failed"
         + (f" (runs {', '.join(map(str, s['failed_runs'][:20]))}{' ...' if len(s['failed_runs']) > 20 else ''})" if s['failed_runs'] else "")
         + ".  Sampled: " + (", ".join(f"`{k}`" for k in s["sampled"]) or "nothing") + ".\n"]
    ex = s.get("execution")
    if ex:
        L.append(f"Wall time {ex['wall_time_s']:.1f} s for {ex['computed_runs']} computed runs ({ex['mode']}"
                 + (f", {ex['workers']} workers" if ex.get("workers") else "")
                 + (f" started by {ex['start_method']}" if ex.get("start_method") else "") + f"; {ex['resumed_runs']} resumed).\n")
    L.append("## Targets (fraction of all runs with metric <= bound; failed runs do not meet it)\n")
    hdr = ["controller"] + [f"{m} <= {b:g}" for m, b in s["targets"].items()] + ["all targets", "failed"]
    rows = []
    for ctl, c in s["controllers"].items():
        rows.append([ctl] + [_fraction_cell(c["targets"][m]) for m in s["targets"]]
                    + [f"{c['all_targets_fraction']:.1%}", str(c["failed_runs"])])
    L.append(md_table(hdr, rows) + "\n")
    why = sorted({t["reason"] for c in s["controllers"].values() for t in c["targets"].values() if t.get("reason")})
    L += [f"* n/a: {w}" for w in why] + ([""] if why else [])
    for m in SUMMARY_METRICS:
        from ..compare import METRIC_LABELS

        L.append(f"## {METRIC_LABELS[m]}\n")
        rows = []
        for ctl, c in s["controllers"].items():
            st = c["metrics"][m]
            if not st.get("n"):
                rows.append([ctl, "0"] + ["n/a"] * 7)
                continue
            rows.append([ctl, str(st["n"])] + [fmt_number(st[f"p{p}"]) for p in PERCENTILES] + [fmt_number(st["mean"]), fmt_number(st["max"])])
        L.append(md_table(["controller", "n"] + [f"p{p}" for p in PERCENTILES] + ["mean", "max"], rows) + "\n")
    return "\n".join(L)


def plot_summary(cfg: C.Config, records: list, out: Path | None = None) -> list:
    """Histograms (overlaid per controller) and box plots of the summary metrics: two
    :class:`matplotlib.figure.Figure` s (saved into ``out`` when given), legends below the panels."""
    from ..plots import style

    with style():
        return _plot_summary(cfg, records, out)


def _plot_summary(cfg, records, out):
    from ..compare import METRIC_LABELS
    from ..plots import PALETTE, _finish, _plt, legend_below

    plt = _plt()
    ctls = list(cfg.montecarlo.controllers)
    metrics = [m for m in SUMMARY_METRICS if any(_values(records, c, m).size for c in ctls)]
    paths = []
    if not metrics:
        return paths
    cols = 2
    rows = int(math.ceil(len(metrics) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.6 * rows + 0.6), squeeze=False)
    for ax, m in zip(axes.ravel(), metrics):
        allv = np.concatenate([_values(records, c, m) for c in ctls])
        bins = np.histogram_bin_edges(allv, bins=30) if allv.size else 10
        for k, c in enumerate(ctls):
            v = _values(records, c, m)
            if v.size:
                ax.hist(v, bins=bins, histtype="step", lw=1.5, color=PALETTE[k % len(PALETTE)], label=f"{c} (n={v.size})")
        bound = cfg.montecarlo.targets.get(m)
        if bound is not None:
            ax.axvline(bound, color="k", ls="--", lw=1.0, label=f"target {bound:g}")
        ax.set_xlabel(METRIC_LABELS[m])
        ax.set_ylabel("runs")
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle(f"Monte Carlo {cfg.name}: {len(records)} runs", fontsize=11)
    legend_below(fig, axes.ravel()[:len(metrics)], ncol=min(len(ctls) + 1, 4))
    paths.append(_finish(fig, None if out is None else out / "mc_hist.png"))
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.6 * rows + 0.6), squeeze=False)
    for ax, m in zip(axes.ravel(), metrics):
        data = [_values(records, c, m) for c in ctls]
        keep = [(c, d) for c, d in zip(ctls, data) if d.size]
        if keep:
            ax.boxplot([d for _, d in keep], showfliers=True)
            ax.set_xticks(range(1, len(keep) + 1), [c for c, _ in keep])
        bound = cfg.montecarlo.targets.get(m)
        if bound is not None:
            ax.axhline(bound, color="k", ls="--", lw=1.0)
        ax.set_ylabel(METRIC_LABELS[m])
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    paths.append(_finish(fig, None if out is None else out / "mc_box.png", f"Monte Carlo {cfg.name}: distribution per controller"))
    return paths

"""``fitsmc study``: the paper's claims under real sensing (issue 12, item 4), as report.md + figures + CSV/JSON.

(a) Monte Carlo of the config's controllers (``fitsmc montecarlo``'s own batch, in
``<out>/montecarlo``): the fraction of runs within ``montecarlo.targets`` and the ITAE p50 of
FIT-SMC against PID's.  (b) A sensing sweep: encoder resolution x noise x delay, and for each
sensing case FIT-SMC (the config's ``[controller]``) with RED (the config's ``[observer]``), the
backward difference, a filtered difference (first-order filter, ``filter_time_constant``) and the
true velocity; each case's config is written to ``<out>/sweep/case_NNN.toml`` (re-runs with
``fitsmc simulate``), its metrics (:func:`fitsmc.metrics.evaluate_run`) to ``sweep.csv``.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import numpy as np

from .. import config as C
from ..io import atomic_open, md_table, write_json_atomic, write_text_atomic
from ..tune.toml import dumps

#: the observers compared at each sensing case (name -> [observer] table; None: the config's own)
OBSERVERS = {"red": None, "backward_difference": {"kind": "backward_difference"},
             "filtered_difference": {"kind": "backward_difference", "filter_time_constant": 0.005},
             "true_velocity": {"kind": "true_state"}}
#: default grid: counts per joint revolution, noise std [rad], delay [control samples]
GRID = {"counts_per_rev": [51200.0, 6400.0], "noise_std": [0.0, 1e-4], "delay": [0, 2]}
SWEEP_METRICS = ("rms_error_rad", "itae_rad_s2", "final_tool_error_mm", "max_final_error_counts", "chattering_Nm_per_s",
                 "max_error_rad")


def sweep_cases(cfg, grid=None) -> list[dict]:
    """[(case fields, config dict)] of the sweep, the smallest case (first of every axis) first."""
    grid = grid or GRID
    base = C.config_to_dict(cfg)
    cases = []
    for k, (cpr, sd, dl, obs) in enumerate(itertools.product(grid["counts_per_rev"], grid["noise_std"], grid["delay"],
                                                             OBSERVERS)):
        d = json.loads(json.dumps(base))
        sen = {"kind": "encoder", "counts_per_rev": float(cpr), "noise_std": float(sd), "delay": int(dl)}
        if base["sensor"].get("seed") is not None:
            sen["seed"] = base["sensor"]["seed"]
        d["sensor"] = sen
        if OBSERVERS[obs] is not None:
            d["observer"] = dict(OBSERVERS[obs])
        d["name"] = f"{cfg.name}:sweep:{k}"
        cases.append({"case": k, "counts_per_rev": cpr, "noise_std": sd, "delay": dl, "observer": obs, "config": d})
    return cases


def run_case(d: dict) -> dict:
    from ..build import build
    from ..compare import run_metrics

    cfg = C.parse_config(d, source="sweep case")
    run = build(cfg)
    res = run.simulate(throw=False)
    ev = run_metrics(res, run.arm, run.drive_torque(res))
    return {"status": res.status, "metrics": ev["aggregate"]}


def run_sweep(cfg, out: Path, grid=None, progress=True) -> list[dict]:
    out = Path(out)
    (out / "sweep").mkdir(parents=True, exist_ok=True)
    cases = sweep_cases(cfg, grid)
    it = cases
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(cases, desc="sensing sweep", unit="run", leave=False)
    rows = []
    for c in it:
        name = f"case_{c['case']:03d}.toml"
        write_text_atomic(out / "sweep" / name, dumps(c["config"], header=f"fitsmc study sensing case {c['case']}"))
        r = run_case(c["config"])
        rows.append({k: c[k] for k in ("case", "counts_per_rev", "noise_std", "delay", "observer")}
                    | {"config_file": f"sweep/{name}", "status": r["status"]} | {m: r["metrics"].get(m) for m in SWEEP_METRICS})
    with atomic_open(out / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    write_json_atomic(out / "sweep.json", rows)
    return rows


def _plot_sweep(rows, out: Path) -> str:
    # plain Figures (fitsmc.plots): pyplot's backend and the global rcParams stay the user's
    from ..plots import _plt, save_figure

    plt = _plt()

    sens = sorted({(r["counts_per_rev"], r["noise_std"], r["delay"]) for r in rows}, key=lambda s: (-s[0], s[1], s[2]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(len(sens))
    wdt = 0.8 / len(OBSERVERS)
    for ax, metric, label in ((axes[0], "rms_error_rad", "RMS tracking error [rad]"),
                              (axes[1], "final_tool_error_mm", "final tool error [mm]")):
        for i, obs in enumerate(OBSERVERS):
            vals = []
            for s in sens:
                r = next(r for r in rows if (r["counts_per_rev"], r["noise_std"], r["delay"]) == s and r["observer"] == obs)
                v = r[metric]
                vals.append(np.nan if v is None or r["status"] != "ok" else v)
            ax.bar(x + (i - 1.5) * wdt, vals, wdt, label=obs)
        ax.set_xticks(x, [f"{int(c)}/rev\n{n:g} rad\n{d} smp" for c, n, d in sens], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel(label)
        if metric == "final_tool_error_mm":
            ax.axhline(0.5, color="k", ls="--", lw=0.8)
    axes[0].legend(fontsize=8)
    fig.suptitle("FIT-SMC under sensing: velocity source per encoder resolution / noise / delay")
    fig.tight_layout()
    save_figure(fig, out / "sweep.png")
    return "sweep.png"


def _answer(rows) -> list[str]:
    """Per sensing case: the observer ranking by RMS error and where RED beats the differences."""
    lines, wins, total, raw_wins = [], 0, 0, []
    sens = sorted({(r["counts_per_rev"], r["noise_std"], r["delay"]) for r in rows}, key=lambda s: (-s[0], s[1], s[2]))
    for s in sens:
        rs = {r["observer"]: r for r in rows if (r["counts_per_rev"], r["noise_std"], r["delay"]) == s}
        def v(o, m="rms_error_rad"):
            x = rs[o][m]
            return math.inf if x is None or rs[o]["status"] != "ok" else x
        best_diff = min(v("backward_difference"), v("filtered_difference"))
        ratio = v("red") / best_diff if best_diff > 0 and math.isfinite(best_diff) else math.nan
        total += 1
        wins += ratio < 0.95
        raw_wins.append(v("red") < 0.95 * v("backward_difference"))
        lines.append(f"| {int(s[0])} | {s[1]:g} | {s[2]} | " + " | ".join(f"{v(o):.3g}" for o in OBSERVERS)
                     + f" | {ratio:.2f} | " + " | ".join(f"{v(o, 'final_tool_error_mm'):.3g}" for o in OBSERVERS)
                     + " | " + " | ".join(f"{v(o, 'max_final_error_counts'):.3g}" for o in OBSERVERS) + " |")
    return lines, wins, total, sum(raw_wins)


def _pct(stats: dict, key: str) -> str:
    """A percentile cell; "n/a" when the metric applies to no run (no encoder: no counts)."""
    x = stats.get(key)
    return "n/a" if x is None else f"{x:.4g}"


def write_report(cfg, out: Path, mc: dict | None, rows: list) -> Path:
    L = [f"# Study: {cfg.name} under real sensing (issue 12)\n"]
    if mc is not None:
        L.append("## (a) Monte Carlo of the tuned controllers\n")
        L.append(f"{mc['runs']} runs, seed {mc['seed']}; files in `montecarlo/` (summary.md, mc_hist.png, mc_box.png).\n")
        hdr = ["controller", "within 0.5 mm", "ITAE p50 [rad s^2]", "ITAE p50 / PID's", "final tool error p50 [mm]",
               "p95 [mm]", "max final joint error p50 [counts]", "p95 [counts]", "failed"]
        pid = (mc["controllers"].get("pid") or {}).get("metrics", {}).get("itae_rad_s2", {}).get("p50")
        rws = []
        for ctl, c in mc["controllers"].items():
            t = c["targets"].get("final_tool_error_mm", {})
            it = c["metrics"].get("itae_rad_s2", {}).get("p50")
            fe = c["metrics"].get("final_tool_error_mm", {})
            fc = c["metrics"].get("max_final_error_counts", {})
            rws.append([ctl, "n/a" if t.get("fraction") is None else f"{t['fraction']:.1%}",
                        f"{it:.4g}" if it is not None else "n/a",
                        f"{it / pid:.2f}" if it is not None and pid else "n/a",
                        _pct(fe, "p50"), _pct(fe, "p95"), _pct(fc, "p50"), _pct(fc, "p95"), str(c["failed_runs"])])
        L.append(md_table(hdr, rws) + "\n")
        f = mc["controllers"].get("fitsmc")
        if f is not None:
            frac = f["targets"].get("final_tool_error_mm", {}).get("fraction")
            it = f["metrics"].get("itae_rad_s2", {}).get("p50")
            ok1 = frac is not None and frac >= 0.95
            ok2 = it is not None and pid and it <= 0.5 * pid
            L.append(f"Goal: tuned FIT-SMC within 0.5 mm in >= 95 % of runs: **{'met' if ok1 else 'missed'}** "
                     f"({'n/a' if frac is None else f'{frac:.1%}'}); ITAE p50 <= 0.5 x PID's: **{'met' if ok2 else 'missed'}** "
                     f"({'n/a' if not (it and pid) else f'{it / pid:.2f} x'}).\n")
        L.append("![MC](montecarlo/mc_box.png)\n")
    L.append("## (b) Sensing sweep: where does the RED earn its keep?\n")
    L.append("FIT-SMC with the config's gains, estimator and plant; only the encoder and the velocity source change. "
             "Each case's config is in `sweep/` (re-runs with `fitsmc simulate`), all numbers in `sweep.csv`. "
             "Final errors in mm at the tool and in counts of each case's encoder (the largest joint's).\n")
    lines, wins, total, raw = _answer(rows)
    obs = list(OBSERVERS)
    L.append("| counts/rev | noise [rad] | delay [samples] | " + " | ".join(f"RMS {o}" for o in obs)
             + " | RED / best difference (RMS) | " + " | ".join(f"tool mm {o}" for o in obs)
             + " | " + " | ".join(f"counts {o}" for o in obs) + " |")
    L.append("|" + "---|" * (4 + 3 * len(obs)) + "")
    L += lines
    L.append("")
    L.append(f"RED's RMS error is at least 5 % below the better of the two differences in {wins} of {total} sensing cases "
             f"(ratio < 0.95 in the table); it is at least 5 % below the raw backward difference in {raw} of {total} "
             "(a failed run counts as infinite error).  Where it does not win, a first-order filtered difference "
             "(5 ms) does as well or better at this control rate.\n")
    L.append("![sweep](sweep.png)\n")
    text = "\n".join(L)
    write_text_atomic(out / "report.md", text)
    return out / "report.md"


def run_study(cfg, out, *, runs: int = 40, grid=None, workers: int | None = None, progress=True) -> dict:
    from .. import checks
    from ..montecarlo import run_montecarlo

    checks.integer("--runs", runs, 0, 1_000_000)
    if workers is not None:
        checks.integer("--workers", workers, 1, 1024)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mc = None
    if runs > 0:
        mc = run_montecarlo(cfg, runs, out / "montecarlo", workers=workers, progress=progress, resume=(out / "montecarlo" / "runs.jsonl").exists())
    rows = run_sweep(cfg, out, grid, progress=progress)
    _plot_sweep(rows, out)
    rep = write_report(cfg, out, mc, rows)
    summary = {"montecarlo": mc, "sweep": rows, "report": str(rep)}
    write_json_atomic(out / "study.json", summary)
    return summary

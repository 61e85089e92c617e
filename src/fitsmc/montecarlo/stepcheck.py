"""Distribution-level plant-step check of a Monte Carlo batch: ``fitsmc montecarlo ... --check-step``.

Why distributions: with quantised, noisy encoders one run's end is sensitive to tiny
perturbations, so *per-run* metrics do not converge with the plant step at any step (a run's
final tool error moves by up to 15x between 0.1 ms and 0.05 ms); what a Monte Carlo reports is
the distribution of each metric over the runs, and that is what must not depend on the step.

The check runs the same batch (same samples, same noise seeds) at the config's plant step
``dt`` and at ``dt / 2`` and ``dt / 4`` (:func:`step_levels`; each a resumable Monte Carlo folder
``OUT/dt_<step>``), and compares, per controller, ``dt`` against each finer step, paired by run:

* the median and the 95th percentile of each metric of :data:`HEADLINE_METRICS`;
* the fraction of runs meeting each ``[montecarlo.targets]`` bound.

Each difference (coarse minus fine) gets a paired bootstrap confidence interval
(``scipy.stats.bootstrap``, ``paired=True``, percentile method, :data:`RESAMPLES` resamples,
seeded: the same report every time).  The intervals are simultaneous (Bonferroni): with ``m``
differences each interval has confidence ``1 - (1 - CONFIDENCE) / m``, so that a step without
any effect passes with probability >= :data:`CONFIDENCE` (with 66 differences at 95 % each,
about 3 would exclude 0 by chance alone: measured on the realistic batch, 0.5 ms "failed"
against 0.25 ms on FIT-SMC's p95 final tool error, 0.271 vs 0.324 mm, while the p95 at 1, 0.5,
0.25, 0.125, 0.1 ms is 0.304, 0.271, 0.324, 0.287, 0.285 mm: noise, no trend).  A difference passes when its
interval contains 0 (no step effect is resolved) **or** its size is within the stated tolerance:
:data:`REL_TOL` of the finer step's statistic for a metric, :data:`FRACTION_TOL` for a pass
fraction.  The step passes when every difference passes, no run failed at any step, and the
step is inside the plant's :func:`fitsmc.plant.max_step` for every run's sampled plant (the
smallest bound over the runs is reported).

Writes ``OUT/step_check.json`` (every difference with its interval, tolerance and verdict),
``OUT/step_check.md`` and ``OUT/step_check.png`` (the distributions at the steps: empirical CDFs
per controller and metric).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import config as C

#: the metrics whose distributions are compared (Monte Carlo headline metrics)
HEADLINE_METRICS = ("final_tool_error_mm", "itae_rad_s2", "rms_error_rad", "max_error_rad", "peak_torque_Nm")
#: the statistics of each metric's distribution that are compared: name -> percentile
STATS = {"median": 50.0, "p95": 95.0}
#: a statistic's difference within this fraction of the finer step's value passes
REL_TOL = 0.05
#: a target's pass-fraction difference within this (absolute, 0..1) passes
FRACTION_TOL = 0.03
#: family confidence of all intervals of one check together (Bonferroni, see the module docstring)
CONFIDENCE = 0.95
RESAMPLES = 10000
#: fewer runs give bootstrap intervals of a p95 that mean nothing
MIN_RUNS = 20
#: the finer steps: dt / 2 and dt / 4
LEVELS = 3
CHECK_FILE = "step_check.json"


def step_levels(dt: float, levels: int = LEVELS) -> list[float]:
    """``[dt, dt / 2, dt / 4, ...]`` (``levels`` steps; halving is exact in binary)."""
    return [dt / 2**k for k in range(levels)]


def step_dir(out, dt: float) -> Path:
    return Path(out) / f"dt_{dt:.6g}"


def step_config(cfg: C.Config, dt: float) -> C.Config:
    """``cfg`` with ``sim.dt_plant = dt``, validated (a step the time grid refuses is a one-line error)."""
    d = C.config_to_dict(cfg)
    d["sim"]["dt_plant"] = float(dt)
    return C.parse_config(d, source=f"--check-step at sim.dt_plant = {dt:g}")


def _stat(p):
    def f(x, y, axis=-1):
        return np.percentile(x, p, axis=axis) - np.percentile(y, p, axis=axis)
    return f


def _fraction(x, y, axis=-1):
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def _interval(a, b, statistic, seed: int, level: float) -> tuple[float, float]:
    """Paired bootstrap interval of ``statistic(a, b)`` at confidence ``level`` (see the module docstring)."""
    from scipy.stats import bootstrap

    if np.array_equal(a, b):
        return 0.0, 0.0                   # identical samples: every resample's difference is 0
    res = bootstrap((a, b), statistic, paired=True, vectorized=True, n_resamples=RESAMPLES, batch=2000,
                    confidence_level=level, method="percentile", rng=np.random.default_rng(seed))
    lo, hi = res.confidence_interval
    return float(lo), float(hi)


def _verdict(diff, lo, hi, tol) -> tuple[bool, str]:
    if lo <= 0.0 <= hi:
        return True, "interval contains 0"
    if abs(diff) <= tol:
        return True, "within tolerance"
    return False, "step effect beyond tolerance"


def _metric(records: dict, ctl: str, m: str, runs: list) -> np.ndarray:
    out = []
    for i in runs:
        x = records[i]["controllers"][ctl]["metrics"].get(m)
        out.append(np.nan if x is None else float(x))
    return np.asarray(out, dtype=float)


def compare_steps(cfg: C.Config, by_step: dict, *, seed: int = 0, rel_tol: float = REL_TOL,
                  fraction_tol: float = FRACTION_TOL) -> dict:
    """Compare the records of the coarsest step of ``by_step`` ({dt: {run: record}}) with each finer
    step (see the module docstring); returns the JSON-ready report (no ``max_step`` entry)."""
    steps = sorted(by_step, reverse=True)
    dt = steps[0]
    mc = cfg.montecarlo
    common = sorted(set.intersection(*(set(r) for r in by_step.values())))
    failed = {f"{h:g}": sorted(i for i in common if by_step[h][i]["status"] != "ok") for h in steps}
    report = {"dt_plant": dt, "steps": steps, "runs": len(common), "rel_tol": rel_tol, "fraction_tol": fraction_tol,
              "confidence": CONFIDENCE, "resamples": RESAMPLES,
              "method": "paired bootstrap, percentile, Bonferroni-simultaneous intervals",
              "failed_runs": failed, "comparisons": []}
    ok_runs = [i for i in common if all(by_step[h][i]["status"] == "ok" for h in steps)]
    m_total = (len(steps) - 1) * len(mc.controllers) * (len(HEADLINE_METRICS) * len(STATS) + len(mc.targets))
    level = 1.0 - (1.0 - CONFIDENCE) / max(m_total, 1)
    report["interval_confidence"] = level
    k = 0
    for fine in steps[1:]:
        for ctl in mc.controllers:
            for m in HEADLINE_METRICS:
                a, b = _metric(by_step[dt], ctl, m, ok_runs), _metric(by_step[fine], ctl, m, ok_runs)
                keep = np.isfinite(a) & np.isfinite(b)
                a, b = a[keep], b[keep]
                for sname, p in STATS.items():
                    k += 1
                    row = {"against": fine, "controller": ctl, "quantity": f"{m} {sname}", "n": int(a.size)}
                    if a.size < 2:
                        row.update(coarse=None, fine=None, diff=None, lo=None, hi=None, tol=None, passed=a.size == 0,
                                   why="not measured in these runs" if a.size == 0 else "fewer than 2 runs")
                    else:
                        ca, cb = float(np.percentile(a, p)), float(np.percentile(b, p))
                        lo, hi = _interval(a, b, _stat(p), seed + k, level)
                        tol = rel_tol * abs(cb)
                        passed, why = _verdict(ca - cb, lo, hi, tol)
                        row.update(coarse=ca, fine=cb, diff=ca - cb, lo=lo, hi=hi, tol=tol, passed=passed, why=why)
                    report["comparisons"].append(row)
            for m, bound in mc.targets.items():
                k += 1
                a, b = _metric(by_step[dt], ctl, m, ok_runs), _metric(by_step[fine], ctl, m, ok_runs)
                # a null metric (not applicable) does not meet the bound, as in the summary
                ha, hb = (np.nan_to_num(a, nan=np.inf) <= bound).astype(float), (np.nan_to_num(b, nan=np.inf) <= bound).astype(float)
                row = {"against": fine, "controller": ctl, "quantity": f"fraction {m} <= {bound:g}", "n": int(ha.size)}
                if ha.size < 2:
                    row.update(coarse=None, fine=None, diff=None, lo=None, hi=None, tol=fraction_tol,
                               passed=False, why="fewer than 2 runs")
                else:
                    ca, cb = float(ha.mean()), float(hb.mean())
                    lo, hi = _interval(ha, hb, _fraction, seed + k, level)
                    passed, why = _verdict(ca - cb, lo, hi, fraction_tol)
                    row.update(coarse=ca, fine=cb, diff=ca - cb, lo=lo, hi=hi, tol=fraction_tol, passed=passed, why=why)
                report["comparisons"].append(row)
    bad = [c for c in report["comparisons"] if not c["passed"]]
    report["failed_comparisons"] = len(bad)
    report["passed"] = not bad and not any(failed.values()) and len(ok_runs) >= 2
    return report


def plant_max_step(cfg: C.Config, runs: int, seed: int) -> dict:
    """The smallest :func:`fitsmc.plant.max_step` over the runs' sampled plants (arm, true
    friction, at ``sim.q0``) and the run that has it."""
    from ..build import build_arm, build_friction, build_plant_friction, build_stops
    from ..plant import max_step

    from .sampling import apply_sample, noise_seed, sample_run

    base = C.config_to_dict(cfg)
    lo, where, cache = math.inf, None, {}
    for i in range(runs):
        s = sample_run(cfg, seed, i)
        try:
            rc = C.parse_config(apply_sample(base, s, noise_seed(seed, i) if cfg.sensor.kind == "encoder" else None),
                                source=f"montecarlo run {i}")
        except C.ConfigError:
            continue                         # the run itself records the error
        d = C.config_to_dict(rc)
        key = json.dumps([d["arm"], d["friction"], d["plant"], d["sim"]["q0"]], sort_keys=True)
        if key not in cache:
            arm = build_arm(rc.arm)
            friction = build_plant_friction(build_friction(rc.friction, arm.n, arm), rc.plant.friction_scale)
            q0 = np.broadcast_to(np.asarray(rc.sim.q0, dtype=float), (arm.n,))
            cache[key] = max_step(arm, friction, q0, build_stops(rc, arm))
        if cache[key] < lo:
            lo, where = cache[key], i
    return {"max_step_s": lo, "run": where}


def check_step(cfg: C.Config, runs: int, out, *, seed: int | None = None, workers: int | None = None,
               progress: bool = True, plots: bool = True, report=None, levels: int = LEVELS,
               min_runs: int = MIN_RUNS, rel_tol: float = REL_TOL, fraction_tol: float = FRACTION_TOL) -> dict:
    """Run the batch at ``dt, dt / 2, ...`` into ``out/dt_<step>`` (resumed when present) and
    compare the distributions (see the module docstring); writes the report files into ``out``."""
    from .. import checks
    from ..io import write_json_atomic, write_text_atomic
    from ..simulation import to_jsonable
    from .records import RUNS_FILE, scan_runs
    from .run import run_montecarlo

    checks.integer("--runs", runs, 1, 1_000_000)
    if runs < min_runs:
        raise ValueError(f"--runs {runs}: --check-step needs at least {min_runs} runs (bootstrap intervals of a "
                         f"median and a 95th percentile of fewer mean nothing); allowed [{min_runs}, 1000000]")
    if "sim.dt_plant" in cfg.montecarlo.sample:
        raise ValueError("--check-step: [montecarlo.sample] varies sim.dt_plant; the check compares fixed plant steps "
                         "(remove the key or run the check on a config without it)")
    seed = cfg.montecarlo.seed if seed is None else seed
    steps = step_levels(cfg.sim.dt_plant, levels)
    cfgs = {h: step_config(cfg, h) for h in steps}    # every step validated before anything runs
    out = Path(out)
    _check_folders(cfgs, out, seed)                   # and every step's folder, before any runs
    by_step, wall = {}, {}
    for h in steps:
        d = step_dir(out, h)
        resume = (d / RUNS_FILE).exists() and (d / RUNS_FILE).stat().st_size > 0
        s = run_montecarlo(cfgs[h], runs, d, seed=seed, workers=workers, resume=resume, progress=progress,
                           plots=False, source=f"--check-step dt_plant {h:g}", report=report or (lambda m: None))
        wall[f"{h:g}"] = s["execution"]["wall_time_s"]
        recs = scan_runs(d / RUNS_FILE, runs).records
        by_step[h] = {i: recs[i] for i in range(runs) if i in recs}
    rep = compare_steps(cfg, by_step, seed=seed, rel_tol=rel_tol, fraction_tol=fraction_tol)
    ms = plant_max_step(cfg, runs, seed)
    rep["plant_max_step"] = ms
    rep["inside_max_step"] = bool(cfg.sim.dt_plant <= ms["max_step_s"] * (1 + 1e-12))
    rep["passed"] = bool(rep["passed"] and rep["inside_max_step"])
    rep["wall_time_s"] = wall
    rep["folders"] = {f"{h:g}": str(step_dir(out, h)) for h in steps}
    write_json_atomic(out / CHECK_FILE, to_jsonable(rep))
    write_text_atomic(out / "step_check.md", check_markdown(cfg, rep))
    if plots:
        plot_steps(cfg, by_step, out / "step_check.png")
    return rep


def _check_folders(cfgs: dict, out: Path, seed: int) -> None:
    """Refuse, before anything runs, a step folder that holds another experiment's runs (another
    config, seed or version), which ``run_montecarlo`` would refuse only when its step comes."""
    from .experiment import EXPERIMENT_FILE, experiment_ingredients, ingredients_id
    from .records import RUNS_FILE

    for h, c in cfgs.items():
        d = step_dir(out, h)
        if not ((d / RUNS_FILE).exists() and (d / RUNS_FILE).stat().st_size > 0):
            continue
        want = ingredients_id(experiment_ingredients(C.config_to_dict(c), seed))
        try:
            have = json.loads((d / EXPERIMENT_FILE).read_text(encoding="utf-8")).get("id")
        except (OSError, ValueError, AttributeError):
            have = None
        if have != want:
            raise ValueError(f"--check-step: {d} holds runs of another experiment (its {EXPERIMENT_FILE} is "
                             f"{'missing or unreadable' if have is None else repr(have)}, this check's step "
                             f"{h:g} s is {want!r}: another config, seed or version); choose another --out")


def _g(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def check_markdown(cfg: C.Config, rep: dict) -> str:
    steps = ", ".join(f"{h:g}" for h in rep["steps"])
    ms = rep.get("plant_max_step") or {}
    L = [f"# Plant-step check: {cfg.name}\n",
         f"{rep['runs']} runs at sim.dt_plant = {steps} s; paired bootstrap of coarse - fine ({rep['resamples']} "
         f"resamples; simultaneous {rep['confidence']:.0%} intervals, each at {rep['interval_confidence']:.3%}); a difference passes when its interval contains 0 or "
         f"|diff| <= {rep['rel_tol']:.0%} of the fine value (pass fractions: <= {rep['fraction_tol']:g}).\n",
         f"**{'PASS' if rep['passed'] else 'FAIL'}**: {rep['failed_comparisons']} of {len(rep['comparisons'])} "
         "differences fail; failed runs: " + ", ".join(f"{k} s: {len(v)}" for k, v in rep["failed_runs"].items())
         + (f"; plant max_step over the runs {ms['max_step_s']:.3g} s (run {ms['run']})" if ms else "") + ".\n",
         "| against | controller | quantity | coarse | fine | diff | CI | tol | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for c in rep["comparisons"]:
        ci = "-" if c["lo"] is None else f"[{c['lo']:.3g}, {c['hi']:.3g}]"
        L.append(f"| {c['against']:g} | {c['controller']} | {c['quantity']} | {_g(c['coarse'])} | {_g(c['fine'])} | "
                 f"{_g(c['diff'])} | {ci} | {_g(c['tol'])} | {'pass' if c['passed'] else 'FAIL'} ({c['why']}) |")
    return "\n".join(L) + "\n"


def check_lines(rep: dict) -> list[str]:
    """The lines ``fitsmc montecarlo --check-step`` prints."""
    steps = ", ".join(f"{h:g}" for h in rep["steps"][1:])
    ms = rep["plant_max_step"]
    out = [f"plant-step check of sim.dt_plant = {rep['dt_plant']:g} s against {steps} s on {rep['runs']} runs: "
           f"{'PASS' if rep['passed'] else 'FAIL'} ({rep['failed_comparisons']} of {len(rep['comparisons'])} "
           f"differences fail; plant max_step {ms['max_step_s']:.3g} s)"]
    for k, v in rep["failed_runs"].items():
        if v:
            out.append(f"  {len(v)} run(s) failed at {k} s (runs {', '.join(map(str, v[:10]))})")
    for c in rep["comparisons"]:
        if not c["passed"]:
            out.append(f"  {c['controller']} {c['quantity']} vs {c['against']:g} s: {_g(c['coarse'])} vs {_g(c['fine'])}, "
                       f"diff {_g(c['diff'])}, CI [{_g(c['lo'])}, {_g(c['hi'])}], tolerance {_g(c['tol'])}")
    return out


def plot_steps(cfg: C.Config, by_step: dict, path=None):
    """Empirical CDFs of each headline metric per controller, one line per plant step."""
    from ..compare import METRIC_LABELS
    from ..plots import PALETTE, _finish, _plt, legend_below, style

    with style():
        plt = _plt()
        ctls = list(cfg.montecarlo.controllers)
        ms = list(HEADLINE_METRICS)
        fig, axes = plt.subplots(len(ms), len(ctls), figsize=(3.3 * len(ctls), 2.1 * len(ms) + 0.8), squeeze=False)
        for r, m in enumerate(ms):
            for c, ctl in enumerate(ctls):
                ax = axes[r, c]
                for k, h in enumerate(sorted(by_step, reverse=True)):
                    recs = by_step[h]
                    v = np.sort(_metric(recs, ctl, m, [i for i in sorted(recs) if recs[i]["status"] == "ok"]))
                    v = v[np.isfinite(v)]
                    if v.size:
                        ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=PALETTE[k % len(PALETTE)],
                                lw=1.3, label=f"dt_plant {h:g} s")
                bound = cfg.montecarlo.targets.get(m)
                if bound is not None:
                    ax.axvline(bound, color="k", ls="--", lw=0.9, label=f"target {bound:g}")
                if r == 0:
                    ax.set_title(f"{ctl}: one line per plant step", fontsize=9)
                ax.set_xlabel(METRIC_LABELS.get(m, m), fontsize=8)
                if c == 0:
                    ax.set_ylabel("fraction of runs", fontsize=8)
        legend_below(fig, [axes[0, 0]], ncol=4)
        return _finish(fig, path)


def cli_check_step(args, cfg: C.Config, out, on_write=None) -> int:
    """``fitsmc montecarlo CONFIG --runs N --check-step``: prints :func:`check_lines`; exit 0 when
    the step passes, 1 when it fails (the report files name every failing difference)."""
    import sys

    from ..io import record_output
    from .records import RUNS_FILE
    from .run import _stderr
    from .execution import Terminated

    if args.scheduler is not None:
        raise ValueError("--check-step runs on local workers; drop --scheduler")
    if on_write is not None:
        on_write()
    try:
        rep = check_step(cfg, args.runs, out, seed=args.seed, workers=args.workers, progress=not args.quiet,
                         plots=not args.no_plots, report=_stderr)
    except Terminated:
        print(f"fitsmc: terminated (SIGTERM): workers stopped; finished runs are in {out}/dt_*/{RUNS_FILE}, "
              "rerunning --check-step continues", file=sys.stderr)
        return 143
    for h in rep["steps"]:
        for f in (RUNS_FILE, "experiment.json", "summary.json", "summary.md"):
            record_output(step_dir(out, h) / f)
    print("\n".join(check_lines(rep)))
    print(f"wrote {out}/{CHECK_FILE}, step_check.md" + ("" if args.no_plots else ", step_check.png")
          + " and one Monte Carlo folder per step (dt_*/)")
    return 0 if rep["passed"] else 1

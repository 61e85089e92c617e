"""``fitsmc montecarlo``: a config's scenario under sampled parameters, run by run, resumable.

Sampling (``[montecarlo.sample]``, dotted config key -> distribution): run ``i`` draws the value
of key ``k`` from ``np.random.default_rng([seed, i, crc32(k)])``, so run i's sample depends
only on (seed, i, key) - the same in every process, on a Dask cluster and in every invocation,
and adding a key leaves the other keys' draws unchanged.  ``per_joint = true`` draws one value
per joint.  A key whose config value is an integer gets the sample rounded.  A config with an
encoder gets a per-run noise seed ``default_rng([seed, i, crc32("sensor.seed")])``.  Every
controller of ``montecarlo.controllers`` (names of :data:`fitsmc.config.COMPARE_CONTROLLERS`,
see :mod:`fitsmc.compare`) is evaluated on the same sample.

Records: each finished run is appended to ``DIR/runs.jsonl`` as one JSON line
``{"run", "experiment", "seed", "sample", "noise_seed", "status", "message", "controllers":
{name: {"status", "message", "metrics"}}, "wall_time_s", "finished_at", "worker"}``, then
flushed and ``os.fsync``'d; everything but the last three keys is a function of (config,
seed, i).  A run in which a controller diverges (or the sampled config is
invalid) is recorded with ``status = "failed"`` and its message; the batch goes on.  Reading
ignores a torn last line (a run killed mid-write); ``--resume`` truncates it, keeps every
complete record and computes only the missing runs (a failed run is finished, not retried).
``experiment`` (a hash of the config and the seed) must match to resume.

Execution: local processes (``concurrent.futures.ProcessPoolExecutor``, spawn), in this process
for ``workers = 1``, or a Dask distributed cluster (``scheduler = "tcp://host:port"``).

Summary (``summary.json``, ``summary.md``, ``mc_hist.png``, ``mc_box.png``): per controller
and metric the 5/25/50/75/95th percentiles, mean, min, max over the runs that finished ok, and
the fraction of *all* runs meeting each ``[montecarlo.targets]`` bound (metric <= value; a
failed run does not meet it).
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
import zlib
from pathlib import Path

import numpy as np

from . import config as C
from .io import fmt_number, md_table, write_json_atomic, write_text_atomic
from .simulation import config_hash, to_jsonable

RUNS_FILE = "runs.jsonl"
PERCENTILES = (5, 25, 50, 75, 95)
#: metrics shown in the Markdown summary and the plots
SUMMARY_METRICS = ("final_tool_error_mm", "itae_rad_s2", "rms_error_rad", "settling_time_s", "overshoot_pct",
                   "peak_torque_Nm", "chattering_Nm_s")
NOISE_KEY = "sensor.seed"


def _stream(key: str) -> int:
    return zlib.crc32(key.encode("utf-8"))


def draw(dist, rng: np.random.Generator, size=None):
    """One sample (``size`` None) or ``size`` samples of a validated distribution table."""
    if dist.dist == "uniform":
        x = rng.uniform(dist.low, dist.high, size)
    elif dist.dist == "normal":
        x = rng.normal(dist.mean, dist.std, size)
        if dist.low is not None or dist.high is not None:
            x = np.clip(x, -np.inf if dist.low is None else dist.low, np.inf if dist.high is None else dist.high)
    elif dist.dist == "loguniform":
        x = np.exp(rng.uniform(math.log(dist.low), math.log(dist.high), size))
    else:
        x = np.asarray(dist.values, dtype=float)[rng.integers(0, len(dist.values), size)]
    return np.asarray(x, dtype=float).tolist() if size is not None else float(x)


def sample_run(cfg: C.Config, seed: int, i: int) -> dict:
    """Run ``i``'s sampled values {dotted key: float or per-joint list} (see the module docstring)."""
    out = {}
    n = cfg.arm.joints
    for key, dist in cfg.montecarlo.sample.items():
        rng = np.random.default_rng([seed, i, _stream(key)])
        out[key] = draw(dist, rng, n if dist.per_joint else None)
    return out


def noise_seed(seed: int, i: int) -> int:
    """Run ``i``'s encoder noise seed."""
    return int(np.random.default_rng([seed, i, _stream(NOISE_KEY)]).integers(0, 2**63 - 1))


def _get(d: dict, parts):
    for p in parts:
        d = d[p]
    return d


def apply_sample(base: dict, sample: dict, nseed: int | None) -> dict:
    """A copy of the config dict ``base`` with the sampled values set (integers rounded)."""
    d = json.loads(json.dumps(base))
    for key, val in sample.items():
        parts = key.split(".")
        table = _get(d, parts[:-1])
        old = table.get(parts[-1])
        if isinstance(old, int) and not isinstance(old, bool):
            val = [int(round(v)) for v in val] if isinstance(val, list) else int(round(val))
        table[parts[-1]] = val
    if nseed is not None and d.get("sensor", {}).get("kind") == "encoder":
        d["sensor"]["seed"] = nseed
    return d


def experiment_id(base: dict, seed: int) -> str:
    """Hash of the config and the seed: records of one experiment share it."""
    return config_hash({"config": base, "seed": int(seed)})


def run_one(base: dict, i: int, seed: int) -> dict:
    """Compute run ``i`` of the experiment ``(base, seed)``; returns its JSON-ready record.

    Never raises for a bad sample or a diverging controller: those are ``status = "failed"``.
    """
    from .compare import evaluate, nan_metrics

    t0 = time.perf_counter()
    cfg = C.parse_config(base, source="montecarlo config")
    sample = sample_run(cfg, seed, i)
    nseed = noise_seed(seed, i) if cfg.sensor.kind == "encoder" else None
    rec = {"run": int(i), "experiment": experiment_id(base, seed), "seed": int(seed), "sample": sample,
           "noise_seed": nseed, "status": "ok", "message": "", "controllers": {}}
    try:
        rcfg = C.parse_config(apply_sample(base, sample, nseed), source=f"montecarlo run {i}")
    except C.ConfigError as exc:
        rec.update(status="failed", message=" | ".join(str(exc).splitlines()))
        rcfg = None
    if rcfg is not None:
        for name in cfg.montecarlo.controllers:
            try:
                r = evaluate(rcfg, name)["record"]
                # an ok run's message only carries its wall time: keep records deterministic
                entry = {"status": r["status"], "message": "" if r["status"] == "ok" else r["message"],
                         "metrics": r["metrics"]}
            except Exception as exc:  # a batch records every failure and goes on
                entry = {"status": "error", "message": f"{type(exc).__name__}: {exc}", "metrics": nan_metrics()}
            rec["controllers"][name] = entry
        bad = {k: v for k, v in rec["controllers"].items() if v["status"] != "ok"}
        if bad:
            rec["status"] = "failed"
            rec["message"] = "; ".join(f"{k}: {v['message']}" for k, v in bad.items())
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["finished_at"] = time.time()
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return to_jsonable(rec)


# ============================================================================ the records file
def read_runs(path, *, truncate_torn: bool = False) -> dict:
    """{run: record} of a ``runs.jsonl``; a torn last line is ignored (and cut off with
    ``truncate_torn``); a corrupt complete line is an error naming it.  The first record of a
    run index wins."""
    path = Path(path)
    if not path.exists():
        return {}
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if truncate_torn and end < len(data):
        with path.open("r+b") as fh:
            fh.truncate(end)
            fh.flush()
            os.fsync(fh.fileno())
    out = {}
    for k, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            i = int(rec["run"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: line {k} is not a run record ({exc})") from None
        out.setdefault(i, rec)
    return out


class _Appender:
    """Append one JSON line per record, flushed and fsync'd before the next."""

    def __init__(self, path: Path):
        self.fh = path.open("a", encoding="utf-8")

    def write(self, rec: dict):
        self.fh.write(json.dumps(rec, allow_nan=False, sort_keys=True) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


def _execute(base, todo, seed, workers, scheduler, sink):
    """Run ``todo`` and hand each record to ``sink`` as it finishes."""
    if not todo:
        return
    if scheduler is not None:
        try:
            from distributed import Client, as_completed
        except ImportError as exc:  # pragma: no cover - a project dependency
            raise ValueError(f"--scheduler needs the 'distributed' package ({exc})") from None
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler ({exc})") from None
        try:
            exp = experiment_id(base, seed)
            futs = [client.submit(run_one, base, i, seed, pure=False, key=f"fitsmc-mc-{exp}-{i}") for i in todo]
            for fut in as_completed(futs):
                sink(fut.result())
        finally:
            client.close()
        return
    if workers == 1:
        for i in todo:
            sink(run_one(base, i, seed))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed

    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
        futs = [pool.submit(run_one, base, i, seed) for i in todo]
        try:
            for fut in cf_completed(futs):
                sink(fut.result())
        except BaseException:
            for f in futs:
                f.cancel()
            raise


def run_montecarlo(cfg: C.Config, runs: int, out, *, seed: int | None = None, workers: int | None = None,
                   scheduler: str | None = None, resume: bool = False, progress: bool = True,
                   plots: bool = True, source: str = "") -> dict:
    """Run (or resume) ``runs`` Monte Carlo runs of ``cfg`` into ``out``; returns the summary."""
    from tqdm.auto import tqdm

    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= 1_000_000:
        raise ValueError(f"--runs must be an integer in [1, 1000000], got {runs!r}")
    seed = cfg.montecarlo.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= 2**63 - 1:
        raise ValueError(f"--seed must be an integer in [0, 2**63 - 1], got {seed!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise ValueError(f"--workers must be an integer in [1, 1024], got {workers!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RUNS_FILE
    base = C.config_to_dict(cfg)
    exp = experiment_id(base, seed)
    if path.exists() and path.stat().st_size > 0 and not resume:
        raise ValueError(f"{path} exists: pass --resume to continue it, or choose another --out")
    done = read_runs(path, truncate_torn=True) if resume else {}
    other = sorted({r.get("experiment") for r in done.values()} - {exp})
    if other:
        raise ValueError(f"{path} holds runs of another experiment (config or seed differ: {other[0]} != {exp}); "
                         "choose another --out")
    todo = [i for i in range(runs) if i not in done]
    t0 = time.perf_counter()
    bar = tqdm(total=runs, initial=runs - len(todo), desc="montecarlo", unit="run", disable=not progress or None,
               dynamic_ncols=True)
    app = _Appender(path)

    def sink(rec):
        app.write(rec)
        bar.update(1)
        if rec["status"] != "ok":
            bar.set_postfix_str(f"run {rec['run']} failed")

    try:
        _execute(base, todo, seed, workers, scheduler, sink)
    finally:
        app.close()
        bar.close()
    wall = time.perf_counter() - t0
    records = read_runs(path)
    summary = summarise(cfg, [records[i] for i in range(runs) if i in records], runs=runs, seed=seed)
    summary["execution"] = {"wall_time_s": wall, "computed_runs": len(todo), "resumed_runs": runs - len(todo),
                            "workers": None if scheduler else workers, "scheduler": scheduler,
                            "mode": "dask" if scheduler else ("in-process" if workers == 1 else "local processes")}
    summary["source"] = source
    summary["experiment"] = exp
    write_json_atomic(out / "summary.json", to_jsonable(summary))
    write_text_atomic(out / "summary.md", summary_markdown(cfg, summary))
    if plots:
        plot_summary(cfg, [records[i] for i in range(runs) if i in records], out)
    return summary


# ============================================================================ summary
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
            all_ok &= hits
            meet[m] = {"bound": bound, "fraction": float(hits.mean()) if len(records) else math.nan,
                       "count": int(hits.sum())}
        out["controllers"][ctl] = {"ok_runs": ok, "failed_runs": len(records) - ok, "metrics": stats, "targets": meet,
                                   "all_targets_fraction": float(all_ok.mean()) if len(records) else math.nan}
    return out


def summary_markdown(cfg: C.Config, s: dict) -> str:
    L = [f"# Monte Carlo: {cfg.name}\n",
         f"{s['recorded']} of {s['runs']} runs recorded (seed {s['seed']}); {len(s['failed_runs'])} failed"
         + (f" (runs {', '.join(map(str, s['failed_runs'][:20]))}{' ...' if len(s['failed_runs']) > 20 else ''})" if s['failed_runs'] else "")
         + ".  Sampled: " + (", ".join(f"`{k}`" for k in s["sampled"]) or "nothing") + ".\n"]
    ex = s.get("execution")
    if ex:
        L.append(f"Wall time {ex['wall_time_s']:.1f} s for {ex['computed_runs']} computed runs ({ex['mode']}"
                 + (f", {ex['workers']} workers" if ex.get("workers") else "") + f"; {ex['resumed_runs']} resumed).\n")
    L.append("## Targets (fraction of all runs with metric <= bound; failed runs do not meet it)\n")
    hdr = ["controller"] + [f"{m} <= {b:g}" for m, b in s["targets"].items()] + ["all targets", "failed"]
    rows = []
    for ctl, c in s["controllers"].items():
        rows.append([ctl] + [f"{c['targets'][m]['fraction']:.1%} ({c['targets'][m]['count']})" for m in s["targets"]]
                    + [f"{c['all_targets_fraction']:.1%}", str(c["failed_runs"])])
    L.append(md_table(hdr, rows) + "\n")
    for m in SUMMARY_METRICS:
        from .compare import METRIC_LABELS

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


def plot_summary(cfg: C.Config, records: list, out: Path) -> list:
    """Histograms (overlaid per controller) and box plots of the summary metrics."""
    from .compare import METRIC_LABELS
    from .plots import PALETTE, _finish, _plt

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
        ax.legend(loc="best")
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    paths.append(_finish(fig, out / "mc_hist.png", f"Monte Carlo {cfg.name}: {len(records)} runs"))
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
    paths.append(_finish(fig, out / "mc_box.png", f"Monte Carlo {cfg.name}: distribution per controller"))
    return paths

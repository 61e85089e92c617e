"""The Monte Carlo figures of ``fitsmc bench --montecarlo``: batches of ``fitsmc montecarlo`` on
configs/realistic.toml (:func:`bench_montecarlo`), where one run's CPU time goes
(:func:`montecarlo_profile`) and their lines in docs/benchmarks.md (:func:`montecarlo_lines`,
:data:`MONTECARLO_NOTE`).

Changes here when the Monte Carlo benchmark or its findings change.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from .bench_scenarios import _log


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its reaped children (the workers)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def bench_montecarlo(quick: bool = False, sizes=None, workers: int | None = None) -> dict:
    """``fitsmc montecarlo configs/realistic.toml`` (three controllers) for 200 and 1,000 runs.

    Each batch starts fresh worker processes on every core (as the CLI does), into a temporary
    folder, without plots or progress; reported: wall time and CPU seconds per run (this process
    plus its workers, so a shared machine's load does not inflate it).  ``--quick``: 8 and 16 runs.
    """
    from . import config as C
    from .montecarlo import run_montecarlo
    from .montecarlo.execution import _cores

    cfg = C.load_config(Path(__file__).resolve().parent / "configs" / "realistic.toml")
    sizes = tuple(sizes or ((8, 16) if quick else (200, 1000)))
    workers = workers or _cores()
    batches = []
    for runs in sizes:
        with tempfile.TemporaryDirectory(prefix="fitsmc-bench-mc-") as d:
            c0, t0 = _cpu_s(), time.perf_counter()
            s = run_montecarlo(cfg, runs, d, workers=workers, progress=False, plots=False, report=_log)
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
        batches.append({"runs": runs, "workers": workers, "wall_s": wall, "cpu_s": cpu, "cpu_s_per_run": cpu / runs,
                        "failed": s["failed_count"]})
        _log(f"montecarlo {runs} runs on {workers} workers: {wall:.1f} s wall, {cpu / runs:.3f} CPU s/run")
    _log("Monte Carlo profile (one warm process)")
    profile = montecarlo_profile(runs=2 if quick else 10)
    return {"config": "configs/realistic.toml", "controllers": list(cfg.montecarlo.controllers), "batches": batches,
            "profile": profile,
            "cpu_s_per_run": batches[-1]["cpu_s_per_run"],
            "targets_s": {"200": 12.0, "1000": 60.0}}


#: (label, how to find it in a cProfile of run_one): "tot" = own time of that function, "cum" = with callees
_MC_PARTS = (
    ("simulation kernel (numba run_loop)", "tot", "loop.py", "run_loop"),
    ("build (arms, blocks, plant checks)", "cum", "build.py", "build"),
    ("JIT dispatch (numba argument typing)", "cum", "dispatcher.py", "typeof_pyval"),
    ("metrics", "cum", "compare.py", "run_metrics"),
    ("config parsing (run, sample, variants)", "cum", "config/__init__.py", "parse_config"),
)


def montecarlo_profile(runs: int = 10) -> dict:
    """CPU seconds per Monte Carlo run of configs/realistic.toml by part, in one warm process.

    A cProfile (process-time clock) of :func:`fitsmc.montecarlo.experiment.run_one`; the
    profiler inflates Python-heavy parts, so the shares are scaled to the run's CPU time measured
    without it.  Per worker, once: importing fitsmc, and training the friction network (the
    on-disk cache's miss, :mod:`fitsmc.estimator.nn.cache`) against loading it (its hit).
    Transport = the record sent through a multiprocessing pipe and back (what a worker sends); file write = appending
    it to runs.jsonl.
    """
    import cProfile
    import pstats

    from . import config as C
    from .estimator.nn import cache as nn_cache
    from .montecarlo.experiment import run_one
    from .montecarlo.records import _Appender

    cfg = C.load_config(Path(__file__).resolve().parent / "configs" / "realistic.toml")
    base = C.config_to_dict(cfg)
    est = cfg.estimator
    from .config.estimator import _friction_key
    from .friction import LuGre

    key = _friction_key(LuGre(1), 0)
    c0 = time.process_time()
    nn_cache._train(key, est.hidden_units, est.train_seed, est.train_duration, est.train_v_max)
    train = time.process_time() - c0
    with tempfile.TemporaryDirectory(prefix="fitsmc-bench-nn-") as d:
        old = os.environ.get(nn_cache.CACHE_ENV)
        os.environ[nn_cache.CACHE_ENV] = d
        try:
            nn_cache.trained_net(key, est.hidden_units, est.train_seed, est.train_duration, est.train_v_max)
            c0 = time.process_time()
            nn_cache.trained_net(key, est.hidden_units, est.train_seed, est.train_duration, est.train_v_max)
            load = time.process_time() - c0
        finally:
            if old is None:
                os.environ.pop(nn_cache.CACHE_ENV, None)
            else:
                os.environ[nn_cache.CACHE_ENV] = old
    run_one(base, 0, 0)                                   # warm (JIT cache, nets)
    c0 = time.process_time()
    recs = [run_one(base, i, 0) for i in range(1, runs + 1)]
    per_run = (time.process_time() - c0) / runs
    pr = cProfile.Profile(time.process_time)
    pr.enable()
    for i in range(1, runs + 1):
        run_one(base, i, 0)
    pr.disable()
    st = pstats.Stats(pr).stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in st.values())
    parts = {}
    for label, kind, fname, func in _MC_PARTS:
        idx = 2 if kind == "tot" else 3
        parts[label] = sum(v[idx] for k, v in st.items() if k[0].endswith(fname) and k[2] == func) / total * per_run
    parts["other Python (result assembly, checks, records)"] = per_run - sum(parts.values())
    # what a worker's record costs to send: through a multiprocessing pipe and back, as the
    # process pool moves it (serialised by multiprocessing; fitsmc itself never unpickles files)
    import multiprocessing

    a, b = multiprocessing.Pipe()
    c0 = time.process_time()
    for r in recs:
        a.send(r)
        b.recv()
    transport = (time.process_time() - c0) / runs
    a.close()
    b.close()
    with tempfile.TemporaryDirectory(prefix="fitsmc-bench-mc-") as d:
        app = _Appender(Path(d) / "runs.jsonl")
        c0 = time.process_time()
        for r in recs:
            app.write(r)
        app.close()
        writes = (time.process_time() - c0) / runs
    parts["result transport (pipe)"] = transport
    parts["file writes (runs.jsonl)"] = writes
    return {"runs": runs, "cpu_s_per_run": per_run + transport + writes, "parts_s": parts,
            "per_worker_s": {"network training (cache miss)": train, "network load (cache hit)": load}}


def montecarlo_lines(mc: dict) -> str:
    tg = mc.get("targets_s", {})

    def one(b):
        txt = f"{b['runs']:,} runs: {b['wall_s']:.1f} s wall on {b['workers']} workers, {b['cpu_s_per_run']:.3f} CPU s/run"
        # what idle cores would take: the CPU time spread over the workers
        idle = b["cpu_s"] / b["workers"]
        txt += f" (CPU / workers = {idle:.1f} s"
        if str(b["runs"]) in tg:
            t = tg[str(b["runs"])]
            txt += f"; target {t:g} s: {'met' if idle <= t else f'missed by {idle / t:.1f}x'}"
        txt += ")"
        return txt + (f", {b['failed']} failed" if b["failed"] else "")

    parts = [one(b) for b in mc["batches"]]
    text = (f"Monte Carlo ({mc['config']}, controllers {', '.join(mc['controllers'])}; targets: 200 runs <= 12 s, "
            f"1,000 <= 60 s on 2 cores): " + "; ".join(parts) + ".")
    prof = mc.get("profile")
    if prof:
        rows = ["", f"Where a Monte Carlo run's CPU time goes (one warm worker, {prof['runs']} runs, "
                    f"{prof['cpu_s_per_run']:.3f} CPU s per run):", "", "| part | CPU s per run | share |", "|---|---|---|"]
        for k, v in prof["parts_s"].items():
            rows.append(f"| {k} | {v:.4f} | {v / prof['cpu_s_per_run']:.0%} |")
        for k, v in prof["per_worker_s"].items():
            rows.append(f"| once per worker: {k} | {v:.3f} | |")
        text += "\n" + "\n".join(rows)
    return text + "\n\n" + MONTECARLO_NOTE


#: the measured findings under the Monte Carlo figure (issue 14 item 2)
MONTECARLO_NOTE = (
    "The simulation kernel is most of a run: each run simulates 3 controllers x 3 s at the plant step 0.1 ms, "
    "90,000 plant steps, and a plant step (implicit friction around RK4, 4 mass-matrix factorisations) costs about "
    "as much as the kernel figure above says.  Fixed per-run work (building arms and blocks, plant checks, metrics, "
    "config parsing) is most of the rest; result transport and file writes are negligible.  Levers taken: the friction "
    "network is trained once per machine, not once per worker (an on-disk cache by content hash, "
    "`fitsmc.estimator.nn.cache`, ~2.5 CPU s per worker per batch and per `fitsmc compare`), and a parsed arm file is "
    "reused.  Lever refused after checking: the plant step at the control period (1 ms) is inside `plant.max_step` "
    "(2.1 ms) but fails the convergence check at half the step: per-run final tool errors move by up to 10x between "
    "1 ms and 0.5 ms (e.g. FIT-SMC 0.10 -> 1.03 mm), and even 0.1 ms against 0.05 ms moves them by up to 2.7x "
    "(FIT-SMC 1.17 -> 3.11 mm; the stick-slip end of the move is sensitive to the step), so a coarser step would "
    "change the Monte Carlo's answer, not only its speed.  What would close the gap: a plant step 3x cheaper (the "
    "kernel work of issue 14 items 3-4), or several runs advanced in lockstep in one kernel so the per-step work "
    "vectorises across runs."
)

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


#: a batch as a user starts it: ``fitsmc montecarlo CONFIG --runs N --workers W --out DIR``
_CLI = "import sys\nfrom fitsmc.cli import main\nsys.exit(main(sys.argv[1:]))\n"


def _cli_batch(config: Path, runs: int, workers: int, out: str) -> tuple[float, float, dict]:
    """Wall and CPU seconds (the command's whole process tree) of one ``fitsmc montecarlo`` in a
    fresh process, and its summary.json."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-c", _CLI, "montecarlo", str(config), "--runs", str(runs), "--workers", str(workers),
           "--out", out, "--quiet", "--no-plots"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    c0, t0 = _cpu_s(), time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    try:
        summary = json.loads((Path(out) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise RuntimeError(f"fitsmc montecarlo exited {done.returncode} without a summary: {done.stderr[-2000:]}") from None
    return wall, cpu, summary


def bench_montecarlo(quick: bool = False, sizes=None, workers: int | None = None) -> dict:
    """``fitsmc montecarlo configs/realistic.toml`` (three controllers) for 200 and 1,000 runs.

    Each batch is the command a user types, in a fresh process (which starts its workers, forked
    or spawned, on every core), into a temporary folder, without plots or progress.  In the
    bench's own process the workers would fork from a process that has every kernel loaded and
    the network in memory, which a user's command has not: measured so, 200 runs took 5.5 s.
    Reported: wall time and CPU seconds per run of the command's process tree (so a shared
    machine's load does not inflate it).  ``--quick``: 8 and 16 runs.
    """
    from . import config as C
    from .montecarlo.execution import _cores

    path = Path(__file__).resolve().parent / "configs" / "realistic.toml"
    cfg = C.load_config(path)
    sizes = tuple(sizes or ((8, 16) if quick else (200, 1000)))
    workers = workers or _cores()
    net_s = _warm_network(cfg)
    batches = []
    for runs in sizes:
        with tempfile.TemporaryDirectory(prefix="fitsmc-bench-mc-") as d:
            wall, cpu, s = _cli_batch(path, runs, workers, d)
        batches.append({"runs": runs, "workers": workers, "wall_s": wall, "cpu_s": cpu, "cpu_s_per_run": cpu / runs,
                        "failed": s["failed_count"], "start_method": s["execution"].get("start_method")})
        _log(f"montecarlo {runs} runs on {workers} workers: {wall:.1f} s wall, {cpu / runs:.3f} CPU s/run")
    _log("Monte Carlo profile (one warm process)")
    profile = montecarlo_profile(runs=2 if quick else 10)
    return {"config": "configs/realistic.toml", "controllers": list(cfg.montecarlo.controllers), "batches": batches,
            "profile": profile, "network_before_s": net_s,
            "cpu_s_per_run": batches[-1]["cpu_s_per_run"],
            "targets_s": {"200": 12.0, "1000": 60.0}}


def _warm_network(cfg) -> float:
    """Put the config's friction networks into the on-disk cache before the timed batches; returns
    the seconds it took (a training on a cache miss, else a load).

    The network is trained once per machine (:mod:`fitsmc.estimator.nn.cache`); on a fresh
    machine the first batch's two workers each trained it inside the timed 200 runs (measured:
    8.75 s wall with an empty cache, 6.97 s with it warm, the same code), which is not batch
    throughput.  The report states this time apart, and the profile prices a cache miss per worker."""
    from .build import build

    # building the config builds its estimator, which trains or loads each joint's network
    t0 = time.perf_counter()
    build(cfg)
    return time.perf_counter() - t0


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

    The kernel's CPU time is measured directly (a process-time clock around each kernel call);
    the Python parts are a cProfile (process-time clock) of
    :func:`fitsmc.montecarlo.experiment.run_one`, whose shares of the profiled Python time are
    scaled to the Python time measured without the profiler (which inflates Python, not the kernel).  Per worker, once: importing fitsmc, and training the friction network (the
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
    from . import simulation

    run_one(base, 0, 0)                                   # warm (JIT cache, nets)
    # the kernel's CPU time is measured directly (the profiler inflates only the Python around it)
    kernel_s = [0.0]
    loop = simulation.run_loop

    def timed_loop(*a):
        k0 = time.process_time()
        try:
            return loop(*a)
        finally:
            kernel_s[0] += time.process_time() - k0

    simulation.run_loop = timed_loop
    try:
        c0 = time.process_time()
        recs = [run_one(base, i, 0) for i in range(1, runs + 1)]
        per_run = (time.process_time() - c0) / runs
    finally:
        simulation.run_loop = loop
    kernel = kernel_s[0] / runs
    pr = cProfile.Profile(time.process_time)
    pr.enable()
    for i in range(1, runs + 1):
        run_one(base, i, 0)
    pr.disable()
    st = pstats.Stats(pr).stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in st.values())
    kern_prof = sum(v[2] for k, v in st.items() if k[0].endswith("loop.py") and k[2] == "run_loop")
    if kernel_s[0] == 0.0:
        # simulate no longer calls simulation.run_loop: fall back to the profiled share
        kernel = kern_prof / total * per_run
    python = max(total - kern_prof, 1e-12)
    parts = {_MC_PARTS[0][0]: kernel}
    # the Python parts: their shares of the profiled Python time, scaled to the measured Python time
    for label, kind, fname, func in _MC_PARTS[1:]:
        idx = 2 if kind == "tot" else 3
        parts[label] = sum(v[idx] for k, v in st.items() if k[0].endswith(fname) and k[2] == func) / python * (per_run - kernel)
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
    start = _worker_startup()
    return {"runs": runs, "cpu_s_per_run": per_run + transport + writes, "parts_s": parts,
            "config": {"dt_plant": cfg.sim.dt_plant, "t_final": cfg.sim.t_final,
                       "controllers": list(cfg.montecarlo.controllers)},
            "per_worker_s": {"network training (cache miss)": train, "network load (cache hit)": load,
                             "start-up: imports (a spawned worker; a forked one has them)": start["import"],
                             "start-up: the first run's extra (JIT cache loads, jitted twins, network load)": start["first_extra"]}}


def _worker_startup() -> dict:
    """CPU seconds a fresh worker spends before its runs cost their steady price, measured in a
    new interpreter as a spawned worker starts: importing the worker's modules (which a worker
    forked from the batch's process, the default on Linux, :func:`fitsmc.montecarlo.start_method`,
    inherits), then the first run of configs/realistic.toml minus a later one (JIT cache loads,
    jitted twins, network load: every worker pays these)."""
    import json
    import subprocess
    import sys

    code = (
        "import time, json\n"
        "t0 = time.process_time()\n"
        "from fitsmc import config as C\n"
        "from fitsmc.montecarlo.experiment import run_one\n"
        "t1 = time.process_time()\n"
        f"base = C.config_to_dict(C.load_config({str(Path(__file__).resolve().parent / 'configs' / 'realistic.toml')!r}))\n"
        "run_one(base, 0, 0)\n"
        "t2 = time.process_time()\n"
        "run_one(base, 1, 0)\n"
        "t3 = time.process_time()\n"
        "print(json.dumps({'import': t1 - t0, 'first_extra': (t2 - t1) - (t3 - t2)}))\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    return json.loads(out.stdout.strip().splitlines()[-1])


def montecarlo_lines(mc: dict) -> str:
    tg = mc.get("targets_s", {})

    def one(b):
        how = f" ({b['start_method']})" if b.get("start_method") else ""
        txt = f"{b['runs']:,} runs: {b['wall_s']:.1f} s wall on {b['workers']} workers{how}, {b['cpu_s_per_run']:.3f} CPU s/run"
        # what idle cores would take: the CPU time spread over the workers (context only: the
        # target is the wall time the user waits for, serial parts and a busy machine included;
        # judged by this figure, a batch whose wall time missed the target was reported as met)
        idle = b["cpu_s"] / b["workers"]
        txt += f" (CPU / workers = {idle:.1f} s"
        if str(b["runs"]) in tg:
            t = tg[str(b["runs"])]
            w = b["wall_s"]
            txt += f"; target {t:g} s wall: {'met' if w <= t else f'missed by {w / t:.2f}x'}"
        txt += ")"
        return txt + (f", {b['failed']} failed" if b["failed"] else "")

    parts = [one(b) for b in mc["batches"]]
    targets = ", ".join(f"{int(k):,} runs <= {v:g} s" for k, v in sorted(tg.items(), key=lambda kv: int(kv[0])))
    text = (f"Monte Carlo ({mc['config']}, controllers {', '.join(mc['controllers'])}; targets: "
            f"{targets or 'none'} of wall time on 2 cores, issue 14): " + "; ".join(parts) + ".")
    if "network_before_s" in mc:
        text += (f"  The friction network was put into its on-disk cache before the batches "
                 f"({mc['network_before_s']:.3f} s: a training once per machine, a load after that).")
    prof = mc.get("profile")
    if prof:
        rows = ["", f"Where a Monte Carlo run's CPU time goes (one warm worker, {prof['runs']} runs, "
                    f"{prof['cpu_s_per_run']:.3f} CPU s per run):", "", "| part | CPU s per run | share |", "|---|---|---|"]
        for k, v in prof["parts_s"].items():
            rows.append(f"| {k} | {v:.4f} | {v / prof['cpu_s_per_run']:.0%} |")
        for k, v in prof["per_worker_s"].items():
            rows.append(f"| once per worker: {k} | {v:.3f} | |")
        text += "\n" + "\n".join(rows)
    cfg = (prof or {}).get("config")
    if cfg:
        steps = len(cfg["controllers"]) * cfg["t_final"] / cfg["dt_plant"]
        text += (f"\n\nEach run simulates {len(cfg['controllers'])} controllers x {cfg['t_final']:g} s at the plant step "
                 f"{cfg['dt_plant'] * 1e3:g} ms ({steps:,.0f} plant steps).")
    return text + "\n\n" + MONTECARLO_NOTE


#: the measured findings under the Monte Carlo figure (issue 14 item 2)
MONTECARLO_NOTE = (
    "Lever taken, after checking: the plant step of configs/realistic.toml is the control period, 1 ms (was 0.1 ms: "
    "3.5x the CPU per run).  The earlier refusal compared runs one by one (per-run final tool errors moved 10x between "
    "1 and 0.5 ms), but with quantised, jittering encoders per-run values converge at no step: 0.1 ms fails that "
    "same check against 0.05 ms (up to 15x).  A Monte Carlo reports distributions, so the check is by distribution "
    "(`fitsmc montecarlo configs/realistic.toml --runs 200 --check-step`, `fitsmc.montecarlo.stepcheck`): the same "
    "200 samples at 1, 0.5 and 0.25 ms (and 0.125 and 0.1 ms), per controller the median and p95 of final tool error, "
    "ITAE, RMS and max error and peak torque and the 0.5 mm pass fraction, paired bootstrap intervals, simultaneous "
    "at 95 %.  1 ms passes against every finer step (no difference resolved; largest point difference 6.3 %, FIT-SMC's "
    "p95 final error 0.304 vs 0.324 mm, which wanders 0.27-0.32 mm over the finer steps too); the plant's `max_step` "
    "over the 200 sampled plants is 1.64 ms.  What 200 runs cannot resolve: a shift of the final-error median below "
    "about +-35 % (FIT-SMC; PID +-15 %), of ITAE medians below 2-9 %.  Levers taken before: the friction network is "
    "trained once per machine (an on-disk cache by content hash, `fitsmc.estimator.nn.cache`), a parsed arm file is "
    "reused.  Per-run reuse (issue 14): a worker parses the batch's base config once, hashes input files once per "
    "content, builds the nominal arm once per content (a run's 3 controllers share it) and computes the plant's "
    "inertia range for `max_step` once per arm (the same plant arm in every run); records bitwise unchanged.  "
    "Where the rest goes: the kernel is about two thirds of a run at 1 ms; of the Python left per run (~20 ms), "
    "metrics, the result's sanity checks, the 3 variant configs' validation and the blocks' build are the largest parts "
    "(1-4 ms each), in modules outside the Monte Carlo; a spawned worker spends 0.4-1.1 CPU s importing and about "
    "as much on its first run's JIT cache loads (of which numba's own registries, with the scipy.linalg import of its "
    "BLAS check, are ~0.4 s), most of the fixed cost of a 200-run batch.  Lever taken (issue 14): workers are forked "
    "from the batch's process where that is safe (Linux, one thread; `FITSMC_MC_START`), so they start with its "
    "imports: the first run began 0.66-1.13 s after the batch started instead of 1.26-1.74 s, and 200 runs took "
    "6.4/6.8/8.7 s against 9.3/7.4/10.2 s spawned (3 alternating pairs), the same records.  Lever taken (issue 14): the 3 "
    "Python-callable twins of kernels a worker calls (`fitsmc._jit.Kernel`) are cached on disk; numba keyed them on a "
    "per-process uuid, so every worker compiled them again (0.15-0.26 s each).  What would cut further: metrics and "
    "sanity checks in one jitted pass over the log, and one validation per run for the 3 variant configs."
)

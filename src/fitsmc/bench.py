"""``fitsmc bench``: fitsmc's speed, measured against a plain NumPy loop in the same run.

Scenarios (each figure the median of ``repeats`` >= 5 timed runs after a warm-up, with min/max):

* **kernel** - 4 joints (waist..wrist pitch), LuGre plant, FIT-SMC (computed torque + sliding
  mode) on the true state, 5 s at 0.1 ms with one control update per step: plant steps/s;
* **fused** - the kernel scenario hand-fused into one numba function (:mod:`fitsmc.bench_fused`),
  timed alternately with the kernel in CPU seconds: ``kernel_vs_hand_fused`` (fitsmc / fused
  steps/s), counted only when the two trajectories agree to 1e-12 rad at every step;
* **reference** - the same closed loop as a plain NumPy per-step loop
  (``benchmarks/numpy_loop.py``, checked against the kernel by ``tests/test_bench_reference.py``)
  on a short horizon: the ratio kernel / NumPy in steps/s;
* **paper** - ``fitsmc reproduce``'s main run (RED + FFNN + FIT-SMC, 5 s) after JIT, and whether
  it is converged (Table 3 at its step and at a quarter of it within 1 % or one sample);
* **jit** - in fresh processes with an empty numba cache directory: the compile time of the
  first result; then a second process's wall time to its first result with that cache warm;
* **batch** - 64 runs (the kernel scenario, 1 s simulated each) on 1 and on 2 worker
  processes, a few runs per task message: the speed-up;
* **step** - latency of one :meth:`fitsmc.deploy.DeployedController.step` (observer, estimator
  and controller) for the 5-joint arm;
* **peers** (``--peers``) - the kernel scenario stepped from Python by NumPy, Pinocchio, MuJoCo
  and scipy's solve_ivp (:mod:`fitsmc.bench_peers`); a peer's ratio counts only when its
  trajectory agrees with fitsmc's to 1e-6 rad;
* **montecarlo** (``--montecarlo``) - ``fitsmc montecarlo`` on configs/realistic.toml (three
  controllers) for 200 and 1,000 runs on every core (:func:`bench_montecarlo`).

Timed figures are reported, never asserted: targets are listed beside them.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

TARGETS = {
    "kernel_steps_per_s": (">=", 250_000.0),
    "numpy_ratio": (">=", 100.0),
    "paper_run_s": ("<=", 0.5),
    "jit_first_s": ("<=", 10.0),
    "cold_start_s": ("<=", 3.0),
    "batch_speedup": (">=", 1.7),
    "step_latency_us": ("<=", 5.0),
    "kernel_vs_hand_fused": (">=", 1.0),
}


def _log(msg: str):
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _stats(xs) -> dict:
    xs = [float(x) for x in xs]
    return {"median": float(np.median(xs)), "min": float(np.min(xs)), "max": float(np.max(xs)), "n": len(xs)}


def machine() -> dict:
    import numba
    import scipy

    from . import __version__

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "scipy": scipy.__version__, "fitsmc": __version__,
            "platform": platform.platform()}


# ------------------------------------------------------------------------------ scenarios
KERNEL_GAINS = dict(alpha=25.0, beta=2.0, exponent=0.5, reaching_linear=25.0, reaching_switch=1.0,
                    switch="sat", boundary_layer=0.05)
Q_FINAL = (1.0, -1.0, 1.0, 1.0)


def kernel_scenario(t_final=5.0, dt=1e-4):
    """The kernel benchmark's closed loop as ``simulate`` keyword arguments."""
    import fitsmc
    from fitsmc.controller import FITSMC
    from fitsmc.friction import LuGre
    from fitsmc.observer import TrueState
    from fitsmc.reference import Step

    arm = fitsmc.ed7220c(joints=4)
    fr = LuGre(4)
    kw = dict(reference=Step(4, 0.0, Q_FINAL), controller=FITSMC(arm, feedback="none", **KERNEL_GAINS),
              observer=TrueState(4), t_final=t_final, dt_plant=dt, control_period=dt, log_period=min(1e-3, t_final))
    return arm, fr, kw


def bench_kernel(repeats: int, t_final: float) -> dict:
    from .simulation import simulate

    arm, fr, kw = kernel_scenario(t_final)
    simulate(arm, fr, **kw)                       # warm-up (JIT / cache load)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = simulate(arm, fr, **kw)
        times.append(time.perf_counter() - t0)
    steps = res.meta["plant_steps"]
    return {"steps": steps, "wall_s": _stats(times), "steps_per_s": _stats([steps / t for t in times])}


def _numpy_loop():
    root = Path(__file__).resolve().parents[2] / "benchmarks"
    if not (root / "numpy_loop.py").is_file():
        return None
    sys.path.insert(0, str(root))
    try:
        from numpy_loop import fitsmc_numpy_loop
    finally:
        sys.path.pop(0)
    return fitsmc_numpy_loop


def bench_numpy(repeats: int, t_final: float) -> dict | None:
    loop = _numpy_loop()
    if loop is None:
        return None
    arm, fr, _ = kernel_scenario()
    g = KERNEL_GAINS
    args = dict(alpha=g["alpha"], beta=g["beta"], exponent=g["exponent"], ups1=g["reaching_linear"],
                ups2=g["reaching_switch"], phi=g["boundary_layer"], dt=1e-4, n_sub=1)
    loop(arm, fr, np.array(Q_FINAL), t_final=2e-4, **args)
    times = []
    steps = round(t_final / 1e-4)
    for _ in range(repeats):
        t0 = time.perf_counter()
        loop(arm, fr, np.array(Q_FINAL), t_final=t_final, **args)
        times.append(time.perf_counter() - t0)
    return {"steps": steps, "wall_s": _stats(times), "steps_per_s": _stats([steps / t for t in times])}


def bench_paper(repeats: int) -> dict:
    from . import config as C
    from .build import build
    from .paper import _convergence, _variant, joint_metrics, paper_config_path

    cfg = C.load_config(paper_config_path())
    run = build(cfg)
    run.simulate()                                 # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = run.simulate()
        times.append(time.perf_counter() - t0)
    base = C.config_to_dict(cfg)
    s = cfg.sim
    fine = _variant(base, sim={"dt_plant": s.dt_plant / 4, "control_period": (s.control_period or s.dt_plant) / 4,
                               "log_period": s.log_period or s.control_period or s.dt_plant})
    res_fine = build(fine).simulate()
    conv = _convergence(joint_metrics(res), joint_metrics(res_fine), res, res_fine)
    return {"wall_s": _stats(times), "converged": conv["converged"],
            "max_relative_change": conv["max_relative_change"], "plant_steps": res.meta["plant_steps"]}


_FIRST_RESULT = r"""
import time, json, sys
t0 = time.perf_counter()
from fitsmc.bench import kernel_scenario
from fitsmc.simulation import simulate
arm, fr, kw = kernel_scenario(t_final=0.01)
t1 = time.perf_counter()
parts = {}
if "--parts" in sys.argv:
    from fitsmc.observer import TrueState
    from fitsmc.estimator import NoCompensation
    from fitsmc.sensors import IdealActuator, IdealEncoder
    for name, b in [("reference", kw["reference"]), ("controller (FIT-SMC)", kw["controller"]),
                    ("observer", kw["observer"]), ("sensor", IdealEncoder(4)), ("actuator", IdealActuator(4)),
                    ("estimator", NoCompensation(4))]:
        tb = time.perf_counter()
        type(b).__dict__["step"].compile()
        parts[name] = time.perf_counter() - tb
t2a = time.perf_counter()
simulate(arm, fr, **kw)
t2 = time.perf_counter()
parts["simulation loop (plant, friction, logging)"] = t2 - t2a
simulate(arm, fr, **kw)
t3 = time.perf_counter()
print(json.dumps({"import_build_s": t1 - t0, "first_s": t2 - t1, "second_s": t3 - t2, "parts": parts}))
"""


def _run_first_result(cache_dir: str, parts: bool = False) -> tuple[float, dict]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    env.pop("NUMBA_DISABLE_JIT", None)
    t0 = time.perf_counter()
    cmd = [sys.executable, "-c", _FIRST_RESULT] + (["--parts"] if parts else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    return wall, json.loads(out.stdout.strip().splitlines()[-1])


def _run_first_default() -> tuple[float, dict]:
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _FIRST_RESULT], env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(out.stdout.strip().splitlines()[-1])


def bench_jit(repeats: int, quick: bool = False) -> dict:
    """Compile time with an empty cache, and time to first result with the cache warm.

    ``quick`` skips the empty-cache compile (tens of seconds) and times one process on the
    package's own, warm cache.
    """
    if quick:
        wall, _ = _run_first_default()
        return {"jit_first_s": None, "cold_start_s": _stats([wall]), "note": "--quick: empty-cache compile not measured"}
    first, cold = [], []
    with tempfile.TemporaryDirectory(prefix="fitsmc-bench-cache-") as d:
        _, breakdown = _run_first_result(d, parts=True)
    for _ in range(max(1, min(repeats, 3))):
        with tempfile.TemporaryDirectory(prefix="fitsmc-bench-cache-") as d:
            wall, r = _run_first_result(d)
            # compile = everything before the first result minus the work itself (second call)
            first.append(r["import_build_s"] + r["first_s"] - r["second_s"])
            for _ in range(repeats):
                wall2, _r2 = _run_first_result(d)
                cold.append(wall2)
    return {"jit_first_s": _stats(first), "cold_start_s": _stats(cold), "compile_breakdown_s": breakdown["parts"]}


def _batch_worker_init():
    from .simulation import simulate

    arm, fr, kw = kernel_scenario(t_final=0.001)
    simulate(arm, fr, **kw)


def _batch_task(i: int) -> float:
    from .simulation import simulate

    arm, fr, kw = kernel_scenario(t_final=1.0)
    kw["reference"].final[:] = np.array(Q_FINAL) * (0.5 + i / 64.0)
    res = simulate(arm, fr, **kw)
    return float(res.q[-1, 0])


def bench_batch(repeats: int, n_runs: int = 64) -> dict:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    out = {}
    for workers in (1, 2):
        # a few runs per message: one run of 1 s simulated is ~30 ms, and per-task IPC is ~1 ms
        chunk = max(1, n_runs // (8 * workers))
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_batch_worker_init) as ex:
            list(ex.map(_batch_task, range(workers)))          # every worker warm
            times = []
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                vals = list(ex.map(_batch_task, range(n_runs), chunksize=chunk))
                times.append(time.perf_counter() - t0)
        out[workers] = (_stats(times), vals)
    same = out[1][1] == out[2][1]
    return {"runs": n_runs, "one_worker_s": out[1][0], "two_workers_s": out[2][0],
            "speedup": out[1][0]["median"] / out[2][0]["median"], "serial_equals_parallel": same}


def bench_step(repeats: int, n_calls: int = 20000) -> dict:
    from . import config as C
    from .build import build
    from .deploy import DeployedController
    from .paper import paper_config_path

    d = C.config_to_dict(C.load_config(paper_config_path()))
    d["arm"]["joints"] = 5
    d["reference"]["final"] = [1.0, -1.0, 1.0, 1.0, 1.0]
    b = build(C.parse_config(d, source="bench step")).blocks
    dc = DeployedController(b["controller"], b["observer"], b["estimator"], b["reference"])
    q = np.zeros(5)
    dc.step(0.0, q)
    per = []
    k = 1
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _i in range(n_calls):
            dc.step(1e-4 * k, q)
            k += 1
        per.append((time.perf_counter() - t0) / n_calls * 1e6)
    return {"joints": 5, "stack": "reference + RED + FFNN + FIT-SMC", "latency_us": _stats(per)}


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


# ------------------------------------------------------------------------------ driver
def _met(key, value):
    op, target = TARGETS[key]
    if value is None:
        return None
    return bool(value >= target) if op == ">=" else bool(value <= target)


def markdown_table(result: dict) -> str:
    d = result["details"]
    rows = []

    def row(name, key, stat, unit, fmt="{:,.0f}"):
        val = result.get(key)
        op, target = TARGETS[key]
        met = _met(key, val)
        if stat is None:
            rows.append(f"| {name} | n/a | | | {op} {target:g} {unit} | n/a |")
            return
        rows.append(f"| {name} | {fmt.format(stat['median'])} | {fmt.format(stat['min'])} | {fmt.format(stat['max'])} | "
                    f"{op} {target:g} {unit} | {'yes' if met else 'no'} |")

    row("kernel: plant steps/s (4 joints, LuGre, FIT-SMC, true state)", "kernel_steps_per_s", d["kernel"]["steps_per_s"], "steps/s")
    if d.get("numpy"):
        np_sps = d["numpy"]["steps_per_s"]
        ratio = {k: d["kernel"]["steps_per_s"]["median"] / np_sps[k] for k in ("median", "min", "max")}
        ratio["min"], ratio["max"] = d["kernel"]["steps_per_s"]["median"] / np_sps["max"], d["kernel"]["steps_per_s"]["median"] / np_sps["min"]
        row("reference: kernel / plain NumPy loop", "numpy_ratio", ratio, "x", "{:,.0f}")
    else:
        row("reference: kernel / plain NumPy loop", "numpy_ratio", None, "x")
    row("kernel / hand-fused numba kernel, same run (steps/s ratio)", "kernel_vs_hand_fused",
        d["fused"]["ratio"] if d.get("fused") else None, "x", "{:.2f}")
    row("paper run after JIT [s] (RED + FFNN + FIT-SMC, 5 s)", "paper_run_s", d["paper"]["wall_s"], "s", "{:.3f}")
    row("first JIT [s] (empty cache)", "jit_first_s", d["jit"].get("jit_first_s"), "s", "{:.2f}")
    row("cold start to first result [s] (cache warm)", "cold_start_s", d["jit"]["cold_start_s"], "s", "{:.2f}")
    b = d["batch"]
    rows.append(f"| batch: 64 runs, 1 vs 2 workers speed-up | {b['speedup']:.2f} | | | >= 1.7 | "
                f"{'yes' if _met('batch_speedup', b['speedup']) else 'no'} |")
    row("deployment step latency [us] (5 joints)", "step_latency_us", d["step"]["latency_us"], "us", "{:.2f}")
    m = result["machine"]
    head = [
        "# Benchmarks", "",
        f"Measured by `fitsmc bench{' --peers' if d.get('peers') else ''}{' --montecarlo' if d.get('montecarlo') else ''} "
        f"--markdown docs/benchmarks.md` ({'quick' if result['quick'] else 'full'} mode) on "
        f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, fitsmc {m['fitsmc']}. "
        "Each figure is the median of the timed runs after a warm-up, with min and max; targets are from issue 4 "
        "and are never asserted by tests.", "",
        "| figure | median | min | max | target | met |", "|---|---|---|---|---|---|",
    ]
    tail = ["", f"Paper run converged: **{result['paper_converged']}** (largest relative change of a Table 3 metric at a "
                f"quarter of the step: {d['paper']['max_relative_change']:.2%}). Serial and parallel batch results equal: "
                f"**{d['batch']['serial_equals_parallel']}**.", ""]
    if d.get("numpy"):
        tail.append(f"NumPy loop: {d['numpy']['steps_per_s']['median']:,.0f} steps/s over {d['numpy']['steps']} steps.")
    if d.get("fused"):
        from .bench_fused import fused_lines

        tail += ["", fused_lines(d["fused"])]
    bd = d["jit"].get("compile_breakdown_s")
    if bd:
        tail += ["", "Where the first JIT goes (empty cache, one process, seconds): "
                 + ", ".join(f"{k} {v:.1f}" for k, v in bd.items()) + ".  Numba's front end (type inference "
                 "of the inlined dynamics) dominates, not LLVM (`NUMBA_OPT=0` saves under 10 %).  `make install` "
                 "ends with `fitsmc warmup`, which puts every block and the loop into the on-disk cache once "
                 "(~30 s), so users and the test suite start from the cold-start figure above."]
    if d.get("peers"):
        from .bench_peers import FAIRNESS_NOTE

        tail += ["", "## Peers", "", FAIRNESS_NOTE]
        head = head[:4] + peer_table(d["peers"], d["kernel"]["steps_per_s"]["median"]) + [
            "", "How the peers are made comparable: see *Peers* below.", "", "## fitsmc's own figures", ""] + head[4:]
    if d.get("montecarlo"):
        tail += ["", montecarlo_lines(d["montecarlo"])]
    return "\n".join(head + rows + tail) + "\n"


def bench_peer_section(repeats: int, quick: bool, kernel_steps_per_s: float) -> dict:
    """The peers (:func:`fitsmc.bench_peers.run_peers`) on the kernel scenario, ratios against the kernel figure."""
    from .bench_peers import run_peers

    return run_peers(t_final=0.01 if quick else 0.2, repeats=1 if quick else max(1, min(repeats, 3)),
                     kernel_steps_per_s=kernel_steps_per_s, log=_log)


def peer_keys(peers: dict) -> dict:
    """``peer_ratios`` and ``peer_agreement_rad`` by peer (None for a skipped or disagreeing peer)."""
    p = peers["peers"]
    return {"peer_ratios": {k: v["ratio"] for k, v in p.items()},
            "peer_agreement_rad": {k: v["agreement_rad"] for k, v in p.items()},
            "peer_status": {k: v["status"] for k, v in p.items()}}


def peer_table(peers: dict, kernel_steps_per_s: float) -> list[str]:
    """Markdown lines: the peer table that leads docs/benchmarks.md."""
    rows = [f"fitsmc's kernel against what a user would pick instead, on the same scenario (the kernel figure: 4 joints, "
            f"LuGre, FIT-SMC on the true state, 0.1 ms), each peer stepped from Python over {peers['steps']:,} steps "
            f"and its trajectory checked against fitsmc's at every step (max |dq| <= "
            f"{peers['agreement_limit_rad']:g} rad) before its time counts.", "",
            "| peer | steps/s (median) | min | max | max abs dq vs fitsmc [rad] | fitsmc / peer |",
            "|---|---|---|---|---|---|",
            f"| fitsmc kernel (numba) | {kernel_steps_per_s:,.0f} | | | | 1 |"]
    for name, e in peers["peers"].items():
        if e["status"] in ("skipped", "failed"):
            rows.append(f"| {name} | {e['status']}: {e['note']} | | | | n/a |")
            continue
        sp = e["steps_per_s"]
        ratio = f"{e['ratio']:,.0f}" if e["ratio"] is not None else "n/a (disagrees)"
        rows.append(f"| {name} | {sp['median']:,.0f} | {sp['min']:,.0f} | {sp['max']:,.0f} | {e['agreement_rad']:.1e} | {ratio} |")
    return rows


def run_bench(*, json_out: bool = False, markdown: str | None = None, quick: bool = False, repeats: int = 5,
              peers: bool = False, montecarlo: bool = False) -> int:
    if isinstance(repeats, bool) or repeats < 1:
        raise ValueError(f"--repeats must be an integer >= 1, got {repeats!r}")
    if quick:
        repeats = min(repeats, 2)
    t_kernel = 0.5 if quick else 5.0
    t_numpy = 0.002 if quick else 0.02
    details = {}
    _log(f"kernel ({t_kernel:g} s simulated, {repeats} runs)")
    details["kernel"] = bench_kernel(repeats, t_kernel)
    _log("hand-fused kernel (same scenario, alternating with fitsmc's)")
    from .bench_fused import bench_fused

    details["fused"] = bench_fused(repeats, t_kernel, log=_log)
    _log("plain NumPy loop")
    details["numpy"] = bench_numpy(max(1, min(repeats, 3)), t_numpy)
    _log("paper run")
    details["paper"] = bench_paper(repeats)
    _log("JIT and cold start (fresh processes)")
    details["jit"] = bench_jit(1 if quick else repeats, quick=quick)
    _log("batch on 1 and 2 workers")
    details["batch"] = bench_batch(1 if quick else min(repeats, 3), n_runs=8 if quick else 64)
    _log("deployment step latency")
    details["step"] = bench_step(repeats, n_calls=2000 if quick else 20000)
    ksps = details["kernel"]["steps_per_s"]["median"]
    if peers:
        _log("peers: NumPy, Pinocchio, MuJoCo, solve_ivp on the kernel scenario")
        details["peers"] = bench_peer_section(repeats, quick, ksps)
    if montecarlo:
        _log("Monte Carlo batches (configs/realistic.toml, three controllers)")
        details["montecarlo"] = bench_montecarlo(quick=quick)
    result = {
        "kernel_steps_per_s": ksps,
        "numpy_ratio": ksps / details["numpy"]["steps_per_s"]["median"] if details["numpy"] else None,
        "paper_run_s": details["paper"]["wall_s"]["median"],
        "paper_converged": details["paper"]["converged"],
        "jit_first_s": details["jit"]["jit_first_s"]["median"] if details["jit"]["jit_first_s"] else None,
        "cold_start_s": details["jit"]["cold_start_s"]["median"],
        "batch_speedup": details["batch"]["speedup"],
        "step_latency_us": details["step"]["latency_us"]["median"],
        "kernel_vs_hand_fused": details["fused"]["kernel_vs_hand_fused"],
        "machine": machine(),
        "quick": quick,
        "targets": {k: {"op": op, "value": v, "met": _met(k, None if k not in ("kernel_steps_per_s",) else ksps)}
                    for k, (op, v) in TARGETS.items()},
        "details": details,
    }
    for k in TARGETS:
        result["targets"][k]["met"] = _met(k, result[k])
    if peers:
        result.update(peer_keys(details["peers"]))
    if montecarlo:
        result["montecarlo_cpu_s_per_run"] = details["montecarlo"]["cpu_s_per_run"]
        result["montecarlo_wall_s"] = {str(r["runs"]): r["wall_s"] for r in details["montecarlo"]["batches"]}
    if markdown:
        p = Path(markdown)
        p.parent.mkdir(parents=True, exist_ok=True)
        from .io import write_text_atomic

        write_text_atomic(p, markdown_table(result))
        _log(f"wrote {p}")
    if json_out:
        from .simulation import to_jsonable

        print(json.dumps(to_jsonable(result), indent=2))
    else:
        for k in TARGETS:
            v = result[k]
            op, tgt = TARGETS[k]
            print(f"{k:20s} {v if v is None else round(v, 4)!s:>14}   target {op} {tgt:g}   {'met' if result['targets'][k]['met'] else 'NOT met'}")
        print(f"{'paper_converged':20s} {result['paper_converged']!s:>14}")
        if peers:
            for k, e in details["peers"]["peers"].items():
                val = f"{e['ratio']:.4g}" if e["ratio"] is not None else e["status"]
                print(f"{'peer_ratios.' + k:20s} {val:>14}   {e['note']}")
        if montecarlo:
            for r in details["montecarlo"]["batches"]:
                print(f"{'montecarlo_' + str(r['runs']):20s} {r['wall_s']:>14.2f}   s wall, {r['cpu_s_per_run']:.4f} CPU s/run")
    return 0

"""The scenarios ``fitsmc bench`` times (:mod:`fitsmc.bench` runs them and writes the figures):

* **kernel** - 4 joints, LuGre plant, FIT-SMC on the true state, 5 s at 0.1 ms
  (:func:`kernel_scenario`, also the scenario of the peers and of ``fitsmc warmup``);
* **reference** - the same closed loop as the plain NumPy loop ``benchmarks/numpy_loop.py``
  (repository only: ``None`` outside it);
* **paper** - ``fitsmc reproduce``'s main run after JIT, and its convergence at a quarter step;
* **batch** - 64 kernel-scenario runs on 1 and 2 spawned worker processes;
* **step** - one :meth:`fitsmc.deploy.DeployedController.step` for the 5-joint paper stack;
* **peers** - :func:`fitsmc.bench_peers.run_peers` on the kernel scenario.

Changes here when what a figure measures changes.  Each timing is the median of ``repeats`` runs
after a warm-up, with min and max (:func:`_stats`).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _log(msg: str):
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _stats(xs) -> dict:
    xs = [float(x) for x in xs]
    return {"median": float(np.median(xs)), "min": float(np.min(xs)), "max": float(np.max(xs)), "n": len(xs)}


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


#: the fewest timed paper runs: this VM runs at two speeds that alternate every few seconds (the
#: paper run 0.13 s in one and 0.17-0.19 s in the other, the hand-fused kernel 0.10 against 0.12 s
#: in the same minutes), so five runs in under a second all fell in one of them
PAPER_REPEATS = 15


def bench_paper(repeats: int) -> dict:
    """``fitsmc reproduce``'s main run after a warm-up, timed ``max(repeats, PAPER_REPEATS)``
    times, and its convergence at a quarter of the step."""
    from . import config as C
    from .build import build
    from .paper import _convergence, _variant, joint_metrics, paper_config_path

    cfg = C.load_config(paper_config_path())
    run = build(cfg)
    run.simulate()                                 # warm-up
    times = []
    for _ in range(max(int(repeats), PAPER_REPEATS)):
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


def _batch_pid(_i: int) -> int:
    time.sleep(0.05)       # long enough that an idle, initialised worker takes the next task
    return os.getpid()


def _every_worker_warm(ex, workers: int, rounds: int = 400) -> None:
    """Return once every one of ``workers`` has run its initializer and a task.  A plain warm-up
    map can be served by the first worker alone while the second still loads its JIT cache
    (~1 s) inside the timed batch: measured, the speed-up read 1.33 and 1.83 in two runs."""
    seen: set = set()
    for _ in range(rounds):
        seen |= set(ex.map(_batch_pid, range(workers)))
        if len(seen) >= workers:
            return
    raise RuntimeError(f"bench batch: only {len(seen)} of {workers} workers started")


def bench_batch(repeats: int, n_runs: int = 64) -> dict:
    """``n_runs`` runs on 1 and on 2 workers, the two timed in alternation with both pools alive.

    Timed one pool after the other, a VM phase that slows one core for a few seconds lands on
    one side only: measured on a 2-core KVM guest, two such runs read 1.37 and 1.91 with the
    same code.  The speed-up is the median over the alternating pairs of one-worker over
    two-worker time, each pair measured within about 3 s."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    pools = {w: ProcessPoolExecutor(max_workers=w, mp_context=ctx, initializer=_batch_worker_init) for w in (1, 2)}
    try:
        for w, ex in pools.items():
            _every_worker_warm(ex, w)
        times: dict = {1: [], 2: []}
        vals: dict = {}
        for _ in range(max(1, repeats)):
            for w, ex in pools.items():
                # a few runs per message: one run of 1 s simulated is ~30 ms, and per-task IPC is ~1 ms
                chunk = max(1, n_runs // (8 * w))
                t0 = time.perf_counter()
                vals[w] = list(ex.map(_batch_task, range(n_runs), chunksize=chunk))
                times[w].append(time.perf_counter() - t0)
    finally:
        for ex in pools.values():
            ex.shutdown()
    ratios = [a / b for a, b in zip(times[1], times[2])]
    return {"runs": n_runs, "one_worker_s": _stats(times[1]), "two_workers_s": _stats(times[2]),
            "speedup": float(np.median(ratios)), "speedup_pairs": ratios,
            "serial_equals_parallel": vals[1] == vals[2]}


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


def bench_peer_section(repeats: int, quick: bool, kernel_steps_per_s: float) -> dict:
    """The peers (:func:`fitsmc.bench_peers.run_peers`) on the kernel scenario, ratios against the kernel figure."""
    from .bench_peers import run_peers

    return run_peers(t_final=0.01 if quick else 0.2, repeats=1 if quick else max(1, min(repeats, 3)),
                     kernel_steps_per_s=kernel_steps_per_s, log=_log)

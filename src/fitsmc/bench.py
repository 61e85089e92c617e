"""``fitsmc bench``: fitsmc's speed, measured against a plain NumPy loop in the same run.

Scenarios (each figure the median of ``repeats`` >= 5 timed runs after a warm-up, with min/max):

* **kernel** - 4 joints (waist..wrist pitch), LuGre plant, FIT-SMC (computed torque + sliding
  mode) on the true state, 5 s at 0.1 ms with one control update per step: plant steps/s;
* **fused** - the kernel scenario hand-fused into one numba function (:mod:`fitsmc.bench_fused`),
  timed alternately with the kernel in CPU seconds, in pairs in several fresh processes:
  ``kernel_vs_hand_fused`` (fitsmc / fused steps/s, the median of every pair's ratio, with a 95 %
  interval), counted only when the two trajectories agree to 1e-12 rad at every step;
* **reference** - the same closed loop as a plain NumPy per-step loop
  (``benchmarks/numpy_loop.py``, checked against the kernel by ``tests/test_bench_reference.py``)
  on a short horizon: the ratio kernel / NumPy in steps/s;
* **paper** - ``fitsmc reproduce``'s main run (RED + FFNN + FIT-SMC, 5 s) after JIT (at least
  ``PAPER_REPEATS`` = 15 runs: this VM alternates between two speeds every few seconds), and whether
  it is converged (Table 3 at its step and at a quarter of it within 1 % or one sample);
* **jit** - in fresh processes with an empty numba cache directory: the compile time of the
  first result as a user gets it (blocks compiled in a child beside the loop when a core is
  idle, :mod:`fitsmc.jit_parallel`) and in one process, each with the CPU time of the process
  tree; then a second process's wall time to its first result with that cache warm;
* **batch** - 64 runs (the kernel scenario, 1 s simulated each) on 1 and on 2 worker
  processes, a few runs per task message, the two timed in alternation: the speed-up (median
  of the pairs' ratios);
* **step** - latency of one :meth:`fitsmc.deploy.DeployedController.step` (observer, estimator
  and controller) for the 5-joint arm;
* **peers** (``--peers``) - the kernel scenario stepped from Python by NumPy, Pinocchio, MuJoCo
  and scipy's solve_ivp (:mod:`fitsmc.bench_peers`); a peer's ratio counts only when its
  trajectory agrees with fitsmc's to 1e-6 rad;
* **montecarlo** (``--montecarlo``) - ``fitsmc montecarlo`` on configs/realistic.toml (three
  controllers) for 200 and 1,000 runs on every core (:func:`bench_montecarlo`).

Timed figures are reported, never asserted: targets are listed beside them.

This module runs the scenarios and prints or writes the result (:func:`run_bench`); the
scenarios are :mod:`fitsmc.bench_scenarios`, the JIT figures :mod:`fitsmc.bench_jit`, the Monte
Carlo figures :mod:`fitsmc.bench_montecarlo`, the targets and the Markdown
:mod:`fitsmc.bench_report`, the peers :mod:`fitsmc.bench_peers`.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

from .bench_jit import _FIRST_RESULT, _run_first_default, _run_first_result, bench_jit  # noqa: F401
from .bench_montecarlo import (MONTECARLO_NOTE, _MC_PARTS, _cpu_s, bench_montecarlo,  # noqa: F401
                               montecarlo_lines, montecarlo_profile)
from .bench_report import TARGET_SOURCE, TARGETS, _met, markdown_table, peer_keys, peer_table, verdict  # noqa: F401
from .bench_scenarios import (KERNEL_GAINS, Q_FINAL, _batch_task, _batch_worker_init, _log,  # noqa: F401
                              _numpy_loop, _stats, bench_batch, bench_kernel, bench_numpy, bench_paper,
                              bench_peer_section, bench_step, kernel_scenario)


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
    from .bench_fused import FUSED_PROCESSES, bench_fused

    details["fused"] = bench_fused(repeats, t_kernel, log=_log, processes=2 if quick else FUSED_PROCESSES)
    _log("plain NumPy loop")
    details["numpy"] = bench_numpy(max(1, min(repeats, 3)), t_numpy)
    _log("paper run")
    details["paper"] = bench_paper(repeats)
    _log("JIT and cold start (fresh processes)")
    details["jit"] = bench_jit(1 if quick else repeats, quick=quick)
    _log("batch on 1 and 2 workers")
    details["batch"] = bench_batch(1 if quick else max(repeats, 5), n_runs=8 if quick else 64)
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
        "jit_first_serial_s": (details["jit"]["jit_first_serial_s"]["median"]
                               if details["jit"].get("jit_first_serial_s") else None),
        "jit_first_cpu_s": details["jit"]["jit_first_cpu_s"]["median"] if details["jit"].get("jit_first_cpu_s") else None,
        "batch_speedup": details["batch"]["speedup"],
        "step_latency_us": details["step"]["latency_us"]["median"],
        "kernel_vs_hand_fused": details["fused"]["kernel_vs_hand_fused"],
        "machine": machine(),
        "quick": quick,
        "details": details,
    }
    result["targets"] = {k: {"op": op, "value": v, "source": TARGET_SOURCE[k], "met": _met(k, result[k])}
                         for k, (op, v) in TARGETS.items()}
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
            print(f"{k:20s} {v if v is None else round(v, 4)!s:>14}   target {op} {tgt:g} ({TARGET_SOURCE[k]})   "
                  f"{verdict(result['targets'][k]['met'])}")
        print(f"{'paper_converged':20s} {result['paper_converged']!s:>14}")
        if peers:
            for k, e in details["peers"]["peers"].items():
                val = f"{e['ratio']:.4g}" if e["ratio"] is not None else e["status"]
                print(f"{'peer_ratios.' + k:20s} {val:>14}   {e['note']}")
        if montecarlo:
            for r in details["montecarlo"]["batches"]:
                print(f"{'montecarlo_' + str(r['runs']):20s} {r['wall_s']:>14.2f}   s wall, {r['cpu_s_per_run']:.4f} CPU s/run")
    return 0

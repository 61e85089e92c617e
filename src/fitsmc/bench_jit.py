"""The JIT figures of ``fitsmc bench``: the compile time of a first result in a fresh process
with an empty numba cache, as a user gets it (``FITSMC_JIT_PARALLEL`` at its default: the
blocks compile in a child beside the loop when a core is idle, :mod:`fitsmc.jit_parallel`) and
in one process (``=0``), each with the CPU time of the process tree; where the serial compile
goes by block; and the time to a first result with that cache warm (cold start).

Changes here when what the first-JIT or cold-start figure measures changes.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from .bench_scenarios import _stats

_FIRST_RESULT = r"""
import time, json, sys
t0 = time.perf_counter()
from fitsmc import jit_parallel
from fitsmc.bench_scenarios import kernel_scenario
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
        type(b).__dict__["step"].for_count(arm.n)
        parts[name] = time.perf_counter() - tb
t2a = time.perf_counter()
simulate(arm, fr, **kw)
t2 = time.perf_counter()
parts["simulation loop (plant, friction, logging)"] = t2 - t2a
simulate(arm, fr, **kw)
t3 = time.perf_counter()
print(json.dumps({"import_build_s": t1 - t0, "first_s": t2 - t1, "second_s": t3 - t2, "parts": parts,
                  "child": jit_parallel.children_started > 0}))
"""


def _run_first_result(cache_dir: str, parts: bool = False, parallel: str | None = None) -> tuple[float, dict]:
    """Wall time of one first-result process and its report; ``parallel`` sets
    ``FITSMC_JIT_PARALLEL`` (None: the caller's setting).  The report's ``cpu_s`` is the CPU
    time of the process and of its compile child."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    env.pop("NUMBA_DISABLE_JIT", None)
    if parallel is not None:
        env["FITSMC_JIT_PARALLEL"] = parallel
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cmd = [sys.executable, "-c", _FIRST_RESULT] + (["--parts"] if parts else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rep = json.loads(out.stdout.strip().splitlines()[-1])
    rep["cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, rep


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
    first, cold, cpu, serial, serial_cpu, child = [], [], [], [], [], []
    with tempfile.TemporaryDirectory(prefix="fitsmc-bench-cache-") as d:
        # the breakdown compiles block by block in one process
        _, breakdown = _run_first_result(d, parts=True, parallel="0")
    for _ in range(max(1, min(repeats, 3))):
        for mode, times, cpus in (("auto", first, cpu), ("0", serial, serial_cpu)):
            with tempfile.TemporaryDirectory(prefix="fitsmc-bench-cache-") as d:
                _, r = _run_first_result(d, parallel=mode)
                # compile = everything before the first result minus the work itself (second call)
                times.append(r["import_build_s"] + r["first_s"] - r["second_s"])
                cpus.append(r["cpu_s"])
                if mode == "auto":
                    child.append(r["child"])
                    for _ in range(repeats):
                        wall2, _r2 = _run_first_result(d)
                        cold.append(wall2)
    return {"jit_first_s": _stats(first), "jit_first_cpu_s": _stats(cpu), "jit_first_child": child,
            "jit_first_serial_s": _stats(serial), "jit_first_serial_cpu_s": _stats(serial_cpu),
            "cold_start_s": _stats(cold), "compile_breakdown_s": breakdown["parts"]}

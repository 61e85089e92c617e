"""The JIT figures of ``fitsmc bench``: the compile time of a first result in a fresh process
with an empty numba cache, where it goes by block, and the time to a first result with that
cache warm (cold start).

Changes here when what the first-JIT or cold-start figure measures changes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from .bench_scenarios import _stats

_FIRST_RESULT = r"""
import time, json, sys
t0 = time.perf_counter()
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

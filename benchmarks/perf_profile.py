"""Profile fitsmc's compiled kernels with Linux ``perf``: a perf map of numba's JIT code.

``perf`` sees numba's machine code as ``[JIT] tid N`` without names (LLVM's perf listener is not
built into llvmlite).  This script runs the kernel scenario and the hand-fused kernel
(:mod:`fitsmc.bench_fused`) once each to compile or load them, writes ``/tmp/perf-<pid>.map``
with the address range of every function in their libraries (``run_loop`` with the plant inlined,
each block's cfunc, the fused kernel), then runs ``--runs`` alternating repetitions, so that one
recording holds both and their sample counts compare directly::

    perf record -o k.data python benchmarks/perf_profile.py --runs 20
    perf report -n -i k.data --no-children --sort sym | grep -E "run_loop|cfunc|fused|sincos|exp"

Keep the map file until ``perf report`` has run (it is read at report time).  Measured with it
(session 5, 21 alternating runs of 5 s): ``run_loop`` 8,971 samples, the whole hand-fused kernel
8,905, the FIT-SMC cfunc 1,120, the four trivial blocks' cfuncs about 150 together.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _functions(lib):
    mod = lib._shared_module if lib._shared_module is not None else lib._final_module
    return [f.name for f in mod.functions if not f.is_declaration]


def write_perf_map(path: str | None = None) -> str:
    """Write the perf map of the compiled loop, block cfuncs and fused kernel; returns its path."""
    from fitsmc import bench_fused_kernel as fk
    from fitsmc import loop
    from fitsmc._jit import COMPONENTS

    syms = []
    for label, disp in (("run_loop", loop.run_loop), ("fused", fk.fused_run)):
        for cres in disp.overloads.values():
            for name in _functions(cres.library):
                addr = cres.library.get_pointer_to_function(name)
                if addr:
                    syms.append((addr, f"{label}:{name[-60:]}"))
    for key, comp in COMPONENTS.items():
        if comp.compiled:
            lib = comp._cf._library
            for name in _functions(lib):
                addr = lib.get_pointer_to_function(name)
                if addr:
                    syms.append((addr, f"cfunc {key.split(':')[1]}:{name[-50:]}"))
    syms.sort()
    path = path or f"/tmp/perf-{os.getpid()}.map"
    with open(path, "w", encoding="ascii") as f:
        for i, (addr, name) in enumerate(syms):
            end = syms[i + 1][0] if i + 1 < len(syms) else addr + 0x100000
            f.write(f"{addr:x} {min(end - addr, 0x100000):x} {name}\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20, help="alternating repetitions of each kernel (1-1000)")
    ap.add_argument("--t-final", type=float, default=5.0, help="simulated seconds per run (0 < t <= 60)")
    a = ap.parse_args(argv)
    if not 1 <= a.runs <= 1000 or not 0 < a.t_final <= 60:
        ap.error("--runs must be in 1..1000 and --t-final in (0, 60] s")
    from fitsmc.bench_fused import pack_scenario, run_fused
    from fitsmc.bench_scenarios import Q_FINAL, kernel_scenario
    from fitsmc.simulation import simulate

    arm, fr, kw = kernel_scenario(t_final=a.t_final)
    simulate(arm, fr, **kw)
    packed = pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    run_fused(a.t_final, packed=packed)
    print("perf map:", write_perf_map(), file=sys.stderr)
    t_k = t_f = 0.0
    for _ in range(a.runs):
        c = time.process_time()
        simulate(arm, fr, **kw)
        t_k += time.process_time() - c
        c = time.process_time()
        run_fused(a.t_final, packed=packed)
        t_f += time.process_time() - c
    print(f"fitsmc {t_k:.3f} s, hand-fused {t_f:.3f} s CPU over {a.runs} runs each", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

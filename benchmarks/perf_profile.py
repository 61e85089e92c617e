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

Per instruction (``perf annotate`` cannot read numba's code, which lives only in the process):
``--dump DIR`` also copies each mapped function's machine code out of the running process into
``DIR/<address>.bin`` (with ``DIR/index.txt``); then ::

    perf script -i k.data -F ip > ips.txt
    python benchmarks/perf_profile.py --annotate ips.txt DIR run_loop > run_loop.asm

prints ``objdump``'s disassembly of the first function whose map name contains ``run_loop``,
each instruction prefixed by its sample count.  A sample lands on the instruction after a slow
one (a division, a square root, a call's return).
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
        # the step for any count, and the ones per joint count the loop calls (LazyComponent.for_count)
        libs = ([comp._cf._library] if comp.compiled else []) + [cf._library for cf in comp._counts.values()]
        for lib in libs:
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


def dump_code(map_path: str, out_dir: str) -> str:
    """Copy the machine code of every function in the perf map ``map_path`` out of this process
    into ``out_dir/<address hex>.bin``, listed in ``out_dir/index.txt``; returns the index path."""
    import ctypes

    os.makedirs(out_dir, exist_ok=True)
    index = os.path.join(out_dir, "index.txt")
    with open(map_path, encoding="ascii") as f, open(index, "w", encoding="ascii") as idx:
        for line in f:
            addr_s, size_s, name = line.rstrip("\n").split(" ", 2)
            addr, size = int(addr_s, 16), int(size_s, 16)
            if size >= 0x100000:      # the last entry's open end: the code of a kernel is far shorter
                size = 0x4000
            with open(os.path.join(out_dir, f"{addr:x}.bin"), "wb") as out:
                out.write(ctypes.string_at(addr, size))
            idx.write(f"{addr:x} {size:x} {name}\n")
    return index


def annotate(ips_path: str, dump_dir: str, name_part: str) -> str:
    """``objdump`` disassembly of the first dumped function whose name contains ``name_part``, each
    instruction prefixed by the number of sample addresses in ``ips_path`` (``perf script -F ip``)."""
    import collections
    import re
    import subprocess

    with open(os.path.join(dump_dir, "index.txt"), encoding="ascii") as idx:
        rows = [ln.rstrip("\n").split(" ", 2) for ln in idx]
    hit = next((r for r in rows if name_part in r[2]), None)
    if hit is None:
        raise SystemExit(f"perf_profile: no dumped function's name contains {name_part!r}")
    base, size = int(hit[0], 16), int(hit[1], 16)
    counts = collections.Counter()
    with open(ips_path, encoding="ascii") as f:
        for ln in f:
            ln = ln.strip()
            if ln:
                ip = int(ln, 16)
                if base <= ip < base + size:
                    counts[ip] += 1
    dis = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64", f"--adjust-vma={base:#x}",
                          os.path.join(dump_dir, f"{base:x}.bin")], capture_output=True, text=True, check=True).stdout
    out = [f"# {hit[2]}: {sum(counts.values())} samples"]
    for line in dis.splitlines():
        m = re.match(r"\s*([0-9a-f]+):", line)
        out.append(f"{counts.get(int(m.group(1), 16), 0):6d} {line}" if m else line)
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20, help="alternating repetitions of each kernel (1-1000)")
    ap.add_argument("--t-final", type=float, default=5.0, help="simulated seconds per run (0 < t <= 60)")
    ap.add_argument("--dump", metavar="DIR", default=None, help="also copy the mapped functions' machine code to DIR")
    ap.add_argument("--annotate", nargs=3, metavar=("IPS", "DIR", "NAME"), default=None,
                    help="print the dumped function NAME with the sample counts of IPS (perf script -F ip) and exit")
    a = ap.parse_args(argv)
    if a.annotate is not None:
        print(annotate(*a.annotate))
        return 0
    if not 1 <= a.runs <= 1000 or not 0 < a.t_final <= 60:
        ap.error("--runs must be in 1..1000 and --t-final in (0, 60] s")
    from fitsmc.bench_fused import pack_scenario, run_fused
    from fitsmc.bench_scenarios import Q_FINAL, kernel_scenario
    from fitsmc.simulation import simulate

    arm, fr, kw = kernel_scenario(t_final=a.t_final)
    simulate(arm, fr, **kw)
    packed = pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    run_fused(a.t_final, packed=packed)
    path = write_perf_map()
    print("perf map:", path, file=sys.stderr)
    if a.dump:
        print("machine code:", dump_code(path, a.dump), file=sys.stderr)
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

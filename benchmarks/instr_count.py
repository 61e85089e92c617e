"""Count the machine instructions a plant step executes, with valgrind's callgrind: a noise-free A/B.

Why: the 2-core KVM guest this project is measured on has no hardware counters and its speed
drifts by 10-40 % within minutes, so timing resolves a change to 1-2 % at best
(``benchmarks/ab_trees.py``).  Instruction counts are exact and repeat to the instruction.  They
are not time (a spill reload and a square root count one each), but a change that moves them
says what it did.  Session 15: fitsmc 28,041 JIT instructions per plant step against the
hand-fused kernel's 24,043 (1.17x, close to the time ratio 1 / 0.87-1 / 0.84), but removing 5 % of
fitsmc's count (cheap, predictable checks) moved its time by only 1.3 %: the gap in time sits in
spill reloads on the critical path, which ``--breakdown`` shows as stack loads.

How: each kernel runs in a process under callgrind twice, for ``--t-short`` and ``--t-long``
simulated seconds; the difference of the instructions executed in numba's JIT code (callgrind's
functions without an object file, named by their address) over the difference of plant steps
is the count per step: start-up, imports and JIT cache loads cancel.  numba keys its cache on the
CPU, and valgrind's emulated CPU is not the host's, so the first run of a tree under valgrind
compiles everything (minutes) into ``--cache``; later runs load it.  ``FITSMC_JIT_PARALLEL=0``:
valgrind does not follow the compile child.

``--breakdown DIR`` also compiles both kernels afresh under callgrind with per-instruction counts
(about 10 minutes), keeps each compiled function's object code, and writes per-function counts,
counts by mnemonic, the stack-relative loads and stores (register spills and their reloads) and
an annotated disassembly per function into DIR.

Usage::

    python benchmarks/instr_count.py                    # fitsmc and the hand-fused kernel
    python benchmarks/instr_count.py --which fitsmc --json out.json
    python benchmarks/instr_count.py --breakdown /tmp/breakdown
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DT = 1e-4          # the kernel scenario's plant step [s]
KERNELS = ("fitsmc", "fused")

_CHILD = r"""
import sys
which, t_final = sys.argv[1], float(sys.argv[2])
from fitsmc.bench_scenarios import kernel_scenario
if which == "fitsmc":
    from fitsmc.simulation import simulate
    arm, fr, kw = kernel_scenario(t_final)
    simulate(arm, fr, **kw)
else:
    from fitsmc.bench_fused import run_fused
    run_fused(t_final)
if len(sys.argv) > 3:
    sys.path.insert(0, sys.argv[4])
    import instr_count
    instr_count.save_objects(sys.argv[3])
"""


# ------------------------------------------------------------------------------ callgrind output
def _resolve(table: dict, rest: str) -> str:
    """A compressed name: ``(id) name`` defines ``id``, ``(id)`` refers to it, else the name itself."""
    m = re.match(r"\((\d+)\)\s*(.*)", rest)
    if not m:
        return rest
    if m.group(2):
        table[m.group(1)] = m.group(2)
    return table.get(m.group(1), f"({m.group(1)})")


def _position(token: str, last: int) -> int:
    if token == "*":
        return last
    if token[0] in "+-":
        return last + int(token, 0)
    return int(token, 0)


def parse_callgrind(lines) -> tuple[collections.Counter, collections.Counter]:
    """Self cost (the first event, Ir) per ``(object, function)`` and per instruction address of a
    callgrind output file (its lines), without the inclusive costs of calls."""
    per_fn: collections.Counter = collections.Counter()
    per_addr: collections.Counter = collections.Counter()
    tables = {"ob": {}, "fn": {}, "fl": {}}
    alias = {"ob": "ob", "cob": "ob", "fn": "fn", "cfn": "fn", "fl": "fl", "fi": "fl", "fe": "fl", "cfl": "fl",
             "cfi": "fl"}
    cols = ["line"]
    last = [0]
    ob = fn = "???"
    skip = False
    for raw in lines:
        line = raw.rstrip("\n")
        if not line:
            continue
        if line.startswith("positions:"):
            cols = line.split()[1:]
            last = [0] * len(cols)
            continue
        key, eq, rest = line.partition("=")
        if eq and key in alias:
            name = _resolve(tables[alias[key]], rest)
            if key == "ob":
                ob = name
            elif key == "fn":
                fn = name
            continue
        if line.startswith("calls="):
            skip = True
            continue
        c = line[0]
        if not (c.isdigit() or c in "+-*"):
            continue
        parts = line.split()
        for k in range(len(cols)):
            last[k] = _position(parts[k], last[k])
        if skip:            # the inclusive cost of the call above: not this function's own
            skip = False
            continue
        ir = int(parts[len(cols)]) if len(parts) > len(cols) else 0
        per_fn[(ob, fn)] += ir
        if "instr" in cols:
            per_addr[last[cols.index("instr")]] += ir
    return per_fn, per_addr


def jit_instructions(per_fn) -> int:
    """Instructions executed in JIT code: functions without an object file, named by their address."""
    return sum(v for (ob, fn), v in per_fn.items() if ob == "???" and re.fullmatch(r"0x[0-9a-fA-F]+", fn))


# ------------------------------------------------------------------------------ runs
def _tree_stamp() -> str:
    """A digest of the fitsmc sources as imported (path, size, mtime of each module): an edit
    makes the next count warm the cache again, before the two runs that must not both compile."""
    import hashlib

    import fitsmc

    h = hashlib.sha1()
    for f in sorted(Path(fitsmc.__file__).parent.rglob("*.py")):
        st = f.stat()
        h.update(f"{f}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:12]


def count(which: str, cache: str, t_short: float, t_long: float, tmp: str) -> dict:
    """JIT instructions per plant step of kernel ``which`` (one of :data:`KERNELS`)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, FITSMC_JIT_PARALLEL="0")
    env.pop("NUMBA_DISABLE_JIT", None)
    marker = Path(cache) / f".warm-{which}-{_tree_stamp()}"
    if not marker.exists():
        print(f"[instr] {which}: compiling under valgrind into {cache} (once per tree; minutes)", file=sys.stderr)
        p = subprocess.run(["valgrind", "--tool=none", sys.executable, "-c", _CHILD, which, "0.001"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if p.returncode != 0:
            raise SystemExit(f"instr_count: the warm-up run of {which} failed:\n{p.stderr[-2000:]}")
        marker.touch()
    outs, procs = {}, []
    for t in (t_short, t_long):
        outs[t] = os.path.join(tmp, f"cg.{which}.{t}.out")
        procs.append(subprocess.Popen(["valgrind", "--tool=callgrind", f"--callgrind-out-file={outs[t]}",
                                       sys.executable, "-c", _CHILD, which, str(t)], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    for p in procs:
        if p.wait() != 0:
            raise SystemExit(f"instr_count: a callgrind run of {which} failed (exit {p.returncode})")
    jit = {}
    for t, path in outs.items():
        with open(path, encoding="utf-8", errors="replace") as f:
            per_fn, _ = parse_callgrind(f)
        jit[t] = jit_instructions(per_fn)
    steps = round((t_long - t_short) / DT)
    return {"kernel": which, "jit_instructions_per_step": (jit[t_long] - jit[t_short]) / steps,
            "steps": steps, "jit_instructions": {str(k): v for k, v in jit.items()}}


# ------------------------------------------------------------------------------ breakdown
def save_objects(out_dir: str) -> None:
    """In a process that has just compiled the loop, the fused kernel and the block cfuncs afresh:
    write each library's object code and its functions' addresses (``index.json``)."""
    from fitsmc import bench_fused_kernel as fk
    from fitsmc import loop
    from fitsmc._jit import COMPONENTS

    libs = [("run_loop", c.library) for c in loop.run_loop.overloads.values()]
    libs += [("fused", c.library) for c in fk.fused_run.overloads.values()]
    libs += [("cfunc " + key.split(":")[1], comp._cf._library) for key, comp in COMPONENTS.items() if comp.compiled]
    # the steps the loop calls: one per joint count (LazyComponent.for_count)
    libs += [(f"cfunc {key.split(':')[1]} n={n}", cf._library) for key, comp in COMPONENTS.items()
             for n, cf in comp._counts.items()]
    os.makedirs(out_dir, exist_ok=True)
    index = []
    for k, (label, lib) in enumerate(libs):
        try:
            obj = lib.serialize_using_object_code()[2][0]
        except RuntimeError:        # loaded from a cache: numba keeps no object code then
            continue
        mod = lib._shared_module if lib._shared_module is not None else lib._final_module
        funcs = {f.name: lib.get_pointer_to_function(f.name) for f in mod.functions if not f.is_declaration}
        path = os.path.join(out_dir, f"lib{k}.o")
        Path(path).write_bytes(obj)
        index.append({"label": label, "obj": path, "funcs": {n: a for n, a in funcs.items() if a}})
    Path(out_dir, "index.json").write_text(json.dumps(index))


def classify(disassembly: str, counts, base: int, offset: int) -> dict:
    """Executed instructions of an ``objdump -d`` listing by mnemonic, with the stack-relative
    loads and stores apart; ``counts`` by run-time address, the listing at ``offset`` in its file
    and at ``base`` in the process."""
    by = collections.Counter()
    stack_loads = stack_stores = 0
    for ln in disassembly.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\s+([a-z][\w.]*)\s*(.*)", ln)
        if not m:
            continue
        c = counts.get(int(m.group(1), 16) - offset + base, 0)
        if not c:
            continue
        mn, ops = m.group(2), m.group(3)
        by[mn] += c
        if "(%rsp)" in ops and mn.startswith(("mov", "vmov")):
            src, _, dst = ops.partition(",")
            if "(%rsp)" in src:
                stack_loads += c
            elif "(%rsp)" in dst:
                stack_stores += c
    return {"by_mnemonic": dict(by.most_common()), "stack_loads": stack_loads, "stack_stores": stack_stores,
            "total": sum(by.values())}


def breakdown(out_dir: str, t_final: float) -> dict:
    """Per-function and per-mnemonic counts of both kernels, compiled afresh under callgrind."""
    os.makedirs(out_dir, exist_ok=True)
    here = str(Path(__file__).resolve().parent)
    report = {}
    for which in KERNELS:
        cache = tempfile.mkdtemp(prefix="fitsmc-instr-fresh-")
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, FITSMC_JIT_PARALLEL="0")
        env.pop("NUMBA_DISABLE_JIT", None)
        cg = os.path.join(out_dir, f"callgrind.{which}.out")
        objs = os.path.join(out_dir, which)
        print(f"[instr] breakdown of {which}: a fresh compile under callgrind (~5 minutes)", file=sys.stderr)
        subprocess.run(["valgrind", "--tool=callgrind", "--dump-instr=yes", f"--callgrind-out-file={cg}",
                        sys.executable, "-c", _CHILD, which, str(t_final), objs, here], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        shutil.rmtree(cache, ignore_errors=True)
        with open(cg, encoding="utf-8", errors="replace") as f:
            _, per_addr = parse_callgrind(f)
        steps = round(t_final / DT)
        for e in json.loads(Path(objs, "index.json").read_text()):
            nm = subprocess.run(["nm", "-S", "--defined-only", e["obj"]], capture_output=True, text=True).stdout
            sizes = {p[3]: (int(p[0], 16), int(p[1], 16)) for p in (ln.split() for ln in nm.splitlines()) if len(p) == 4}
            for name, addr in e["funcs"].items():
                if name not in sizes:
                    continue
                off, size = sizes[name]
                dis = subprocess.run(["objdump", "-d", "--no-show-raw-insn", f"--start-address={off}",
                                      f"--stop-address={off + size}", e["obj"]], capture_output=True, text=True).stdout
                cls = classify(dis, per_addr, addr, off)
                if not cls["total"]:
                    continue
                key = f"{which}: {e['label']}: {name[:70]}"
                report[key] = {"per_step": cls["total"] / steps, "stack_loads_per_step": cls["stack_loads"] / steps,
                               "stack_stores_per_step": cls["stack_stores"] / steps,
                               "by_mnemonic_per_step": {k: v / steps for k, v in list(cls["by_mnemonic"].items())[:40]}}
                with open(os.path.join(out_dir, f"{which}.{len(report)}.asm"), "w", encoding="utf-8") as fo:
                    fo.write(f"# {key}\n")
                    for ln in dis.splitlines():
                        m = re.match(r"\s*([0-9a-f]+):", ln)
                        c = per_addr.get(int(m.group(1), 16) - off + addr, 0) / steps if m else 0.0
                        fo.write(f"{c:10.2f} {ln}\n" if m else ln + "\n")
    Path(out_dir, "breakdown.json").write_text(json.dumps(report, indent=1))
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--which", default="fitsmc,fused", help="kernels to count, comma-separated (fitsmc, fused)")
    ap.add_argument("--t-short", type=float, default=0.2, help="simulated seconds of the short run (> 0)")
    ap.add_argument("--t-long", type=float, default=1.0, help="simulated seconds of the long run (> t-short)")
    ap.add_argument("--cache", default=os.path.join(tempfile.gettempdir(), "fitsmc-instr-cache"),
                    help="numba cache for the runs under valgrind (keyed on valgrind's CPU, not the host's)")
    ap.add_argument("--json", metavar="FILE", default=None, help="also write the counts as JSON")
    ap.add_argument("--breakdown", metavar="DIR", default=None, help="also write per-function and per-mnemonic counts")
    a = ap.parse_args(argv)
    which = [w.strip() for w in a.which.split(",") if w.strip()]
    if not which or any(w not in KERNELS for w in which):
        ap.error(f"--which must name some of {', '.join(KERNELS)}, got {a.which!r}")
    if not (0 < a.t_short < a.t_long <= 60):
        ap.error(f"need 0 < --t-short < --t-long <= 60 s, got {a.t_short} and {a.t_long}")
    if shutil.which("valgrind") is None:
        raise SystemExit("instr_count: valgrind is not installed (apt install valgrind)")
    os.makedirs(a.cache, exist_ok=True)
    res = {}
    with tempfile.TemporaryDirectory(prefix="fitsmc-instr-") as tmp:
        for w in which:
            res[w] = count(w, a.cache, a.t_short, a.t_long, tmp)
            print(f"{w}: {res[w]['jit_instructions_per_step']:,.1f} JIT instructions per plant step")
    if len(res) == 2:
        r = res["fitsmc"]["jit_instructions_per_step"] / res["fused"]["jit_instructions_per_step"]
        res["fitsmc_over_fused"] = r
        print(f"fitsmc / hand-fused: {r:.4f}")
    if a.breakdown:
        res["breakdown"] = breakdown(a.breakdown, a.t_long)
        for k, v in res["breakdown"].items():
            print(f"  {v['per_step']:9.1f} per step ({v['stack_loads_per_step']:.0f} stack loads, "
                  f"{v['stack_stores_per_step']:.0f} stores)  {k}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

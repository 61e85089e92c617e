"""Time two versions of fitsmc in one process, alternating: an A/B that resolves 1-2 %.

Why: on a shared or virtual machine the speed drifts by 10-40 % between minutes (this 2-core KVM
guest: the paper run read 0.146 s and 0.164 s within ten minutes of the same code), so two
versions timed one after the other, in two processes, differ by more than most changes make.
Issue 14's kernel work measured each version against the hand-fused kernel in its own process,
which still left +-3-5 % between processes; and changes that won 3-6 % in a micro-benchmark of
one part (the plant step alone) lost 4-5 % in the whole loop.  Here both versions are imported
side by side as two packages (``fitsmc_a`` and ``fitsmc_b``: copies of their ``src/fitsmc`` with
the package's absolute imports renamed), each compiles into its own copy's cache, and their runs
alternate (A B B A ...) so that every pair sees the same machine.  Which package runs first
matters too: with the very same code, the one whose kernels were first called second ran 7-13 %
slower in the kernel scenario and 4 % in the paper run (five processes; it follows the order of
the first calls, not of the imports).  Not because of alignment (both loops start on a page
boundary, with the same size), the controller's cfunc (swapping the two packages' cfuncs moved
nothing) or where malloc puts the run's arrays (shifting them moved < 2 %): something of where the
code sits that this VM's counters cannot show.  So each order runs in a process of its own and
the two ratios are combined (:func:`combine`), which cancels a constant penalty of running
second.  Two copies of one revision then read 1.003-1.006 (8-10 pairs each).

Usage::

    python benchmarks/ab_trees.py HEAD~1 HEAD              # git revisions of this repository
    python benchmarks/ab_trees.py /path/to/tree_a .          # or trees holding src/fitsmc
    python benchmarks/ab_trees.py HEAD WORKTREE --pairs 10 --json out.json

``WORKTREE`` is this checkout's working tree (uncommitted edits included).  The copies live under
``--cache`` (default ``~/.cache/fitsmc-ab``), one per revision id, so a second A/B of the same
revision compiles nothing.  Scenarios: ``kernel`` (``fitsmc bench``'s kernel scenario, 2 s
simulated) and ``paper`` (``fitsmc reproduce``'s main run); CPU time of this process per run.
Before timing, the two versions' trajectories are compared: ``bitwise`` or the largest
``|q_a - q_b|`` [rad].  The block cfuncs compile in this process (``FITSMC_JIT_PARALLEL=0``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("kernel", "paper")

# absolute references to the package inside its own source: imports, and the module names that
# fitsmc resolves at run time (block registry, preset resources, the compile child)
_IMPORT = re.compile(r"^(\s*)(from|import) fitsmc(\.|\b)", re.M)
_MODULE_STRING = re.compile(r"""(["'])fitsmc\.(?=[a-z_]+(\.[a-z_]+)*\1)""")
# a string that names a module but is not imported (pydantic's model module): kept; names with
# capitals (a saved network's format, "fitsmc.FrictionNN") never match _MODULE_STRING
_KEEP = ("fitsmc.config\"",)


def rename_package(src: str, name: str) -> str:
    """``src`` (a module of the package) with the package's absolute name ``fitsmc`` renamed to
    ``name`` in imports and module-name strings; ``import fitsmc`` becomes ``import NAME as
    fitsmc``, so the rest of the module reads as before."""

    def imp(m):
        indent, kw, tail = m.group(1), m.group(2), m.group(3)
        if kw == "import" and tail != ".":
            return f"{indent}import {name} as fitsmc"
        return f"{indent}{kw} {name}{tail}"

    out = _IMPORT.sub(imp, src)

    def mod(m):
        start = m.start()
        if any(out.startswith(k, start + 1) for k in _KEEP):
            return m.group(0)
        return f"{m.group(1)}{name}."

    return _MODULE_STRING.sub(mod, out)


def _rev_id(spec: str) -> tuple[str, Path | None]:
    """(id, tree) of a side: a directory holding ``src/fitsmc`` (id from its files' contents),
    ``WORKTREE`` (this checkout) or a git revision (id = its commit)."""
    p = ROOT if spec == "WORKTREE" else Path(spec)
    if (p / "src" / "fitsmc").is_dir():
        h = hashlib.sha256()
        for f in sorted((p / "src" / "fitsmc").rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(p)).encode())
                h.update(f.read_bytes())
        return "tree-" + h.hexdigest()[:16], p
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", spec + "^{commit}"],
                                capture_output=True, text=True, check=True).stdout.strip()
    except (subprocess.CalledProcessError, FileNotFoundError):
        raise SystemExit(f"ab_trees: {spec!r} is neither a directory holding src/fitsmc nor a git revision of {ROOT}")
    return "rev-" + commit[:16], None


def prepare(spec: str, name: str, cache: Path) -> Path:
    """A directory on ``sys.path`` that holds the side ``spec`` as package ``name``."""
    rid, tree = _rev_id(spec)
    dest = cache / rid / name
    marker = dest / ".complete"
    if marker.is_file():
        return dest.parent
    tmp = cache / rid / (name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    if tree is not None:
        shutil.copytree(tree / "src" / "fitsmc", tmp, ignore=shutil.ignore_patterns("__pycache__"))
    else:
        tmp.mkdir(parents=True)
        arc = subprocess.run(["git", "-C", str(ROOT), "archive", rid[4:], "src/fitsmc"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(tmp), "--strip-components=2"], input=arc.stdout, check=True)
    for f in tmp.rglob("*.py"):
        f.write_text(rename_package(f.read_text(encoding="utf-8"), name), encoding="utf-8")
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    marker.write_text(spec + "\n", encoding="utf-8")
    return dest.parent


def _runner(pkg, scenario: str):
    """A zero-argument function that runs ``scenario`` with package ``pkg`` and returns its q."""
    if scenario == "kernel":
        arm, fr, kw = pkg.bench_scenarios.kernel_scenario(2.0)
        return lambda: pkg.simulation.simulate(arm, fr, **kw).q
    run = pkg.build.build(pkg.config.load_config(pkg.paper.paper_config_path()))
    return lambda: run.simulate().q


def _median(xs):
    xs = sorted(xs)
    m = len(xs) // 2
    return xs[m] if len(xs) % 2 else 0.5 * (xs[m - 1] + xs[m])


def ab(side_a: str, side_b: str, pairs: int = 8, scenarios=SCENARIOS, cache: Path | None = None, log=print,
       b_first: bool = False) -> dict:
    """Import both sides (B first when ``b_first``), check their trajectories against each other
    and time them in alternation; returns ``{scenario: {"a_s", "b_s", "b_over_a", "pairs",
    "bitwise", "max_dq_rad"}}`` (CPU seconds, medians; ``b_over_a`` the median of the per-pair
    ratios, with min and max)."""
    import importlib

    import numpy as np

    os.environ["FITSMC_JIT_PARALLEL"] = "0"
    cache = Path(cache or Path.home() / ".cache" / "fitsmc-ab")
    pkgs = {}
    sides = [("a", side_a, "fitsmc_a"), ("b", side_b, "fitsmc_b")]
    for key, side, name in (sides[::-1] if b_first else sides):
        d = prepare(side, name, cache)
        sys.path.insert(0, str(d))
        mods = {m: importlib.import_module(f"{name}.{m}") for m in
                ("bench_scenarios", "simulation", "build", "config", "paper")}
        pkgs[key] = type("Pkg", (), mods)
    out = {}
    for sc in scenarios:
        runs = {}
        qs = {}
        for key, pkg in pkgs.items():
            t0 = time.perf_counter()
            runs[key] = _runner(pkg, sc)
            qs[key] = runs[key]()
            log(f"[ab] {sc}: {key.upper()} built and run once (compile included) in {time.perf_counter() - t0:.1f} s")
        qa, qb = qs["a"], qs["b"]
        same_shape = qa.shape == qb.shape
        bitwise = bool(same_shape and np.array_equal(qa, qb))
        dq = float(np.max(np.abs(qa - qb))) if same_shape and qa.size else float("inf")
        # one untimed run each after both compiled (the first timed run read 0.72x the others:
        # the other side's compile had just left its garbage and caches behind)
        runs["a"]()
        runs["b"]()
        ta, tb = [], []
        for i in range(pairs):
            for key in ("a", "b") if i % 2 == 0 else ("b", "a"):
                c0 = time.process_time()
                runs[key]()
                (ta if key == "a" else tb).append(time.process_time() - c0)
        ratios = [b / a for a, b in zip(ta, tb)]
        out[sc] = {"a_s": _median(ta), "b_s": _median(tb), "b_over_a": _median(ratios),
                   "b_over_a_min": min(ratios), "b_over_a_max": max(ratios), "pairs": pairs,
                   "bitwise": bitwise, "max_dq_rad": dq}
        log(f"[ab] {sc}: A {out[sc]['a_s'] * 1e3:.1f} ms, B {out[sc]['b_s'] * 1e3:.1f} ms CPU; B/A {out[sc]['b_over_a']:.3f} "
            f"(pairs {min(ratios):.3f}..{max(ratios):.3f}, n = {pairs}); "
            + ("trajectories bitwise equal" if bitwise else f"max |q_a - q_b| = {dq:.3g} rad"))
    return out


def combine(ab_first: dict, b_first: dict) -> dict:
    """The two import orders' figures per scenario: ``b_over_a = sqrt(r1 r2)`` of the ratio with A
    imported first (``r1``) and with B first (``r2``), which cancels a constant slowdown ``p`` of
    the package imported second (``r1 = t p``, ``r2 = t / p``), and ``second_import = sqrt(r1 /
    r2)``, that slowdown itself."""
    out = {}
    for sc in ab_first:
        r1, r2 = ab_first[sc]["b_over_a"], b_first[sc]["b_over_a"]
        out[sc] = {"b_over_a": (r1 * r2) ** 0.5, "second_import": (r1 / r2) ** 0.5,
                   "a_first": ab_first[sc], "b_first": b_first[sc],
                   "bitwise": ab_first[sc]["bitwise"] and b_first[sc]["bitwise"],
                   "max_dq_rad": max(ab_first[sc]["max_dq_rad"], b_first[sc]["max_dq_rad"])}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a", help="side A: a git revision, WORKTREE, or a directory holding src/fitsmc")
    ap.add_argument("b", help="side B: the same kinds")
    ap.add_argument("--pairs", type=int, default=8, help="alternating A/B pairs per scenario and import order (1-200)")
    ap.add_argument("--scenario", default=",".join(SCENARIOS), help=f"comma-separated, of {', '.join(SCENARIOS)}")
    ap.add_argument("--cache", default=None, help="where the renamed copies live (default ~/.cache/fitsmc-ab)")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--one-order", choices=("a-first", "b-first"), default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    scen = tuple(s.strip() for s in a.scenario.split(",") if s.strip())
    if not 1 <= a.pairs <= 200:
        ap.error(f"--pairs must be in 1..200, got {a.pairs}")
    bad = [s for s in scen if s not in SCENARIOS]
    if bad or not scen:
        ap.error(f"--scenario must name some of {', '.join(SCENARIOS)}, got {a.scenario!r}")
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if a.one_order:
        res = ab(a.a, a.b, a.pairs, scen, a.cache, log=log, b_first=a.one_order == "b-first")
        Path(a.json).write_text(json.dumps(res), encoding="utf-8")
        return 0
    # each import order in a process of its own (the package imported second ran 6-10 % slower
    # on this machine with the very same code: where numba's code lands in memory)
    import tempfile

    parts = {}
    with tempfile.TemporaryDirectory() as td:
        for order in ("a-first", "b-first"):
            out = Path(td) / f"{order}.json"
            cmd = [sys.executable, __file__, a.a, a.b, "--pairs", str(a.pairs), "--scenario", ",".join(scen),
                   "--one-order", order, "--json", str(out)] + (["--cache", a.cache] if a.cache else [])
            log(f"[ab] import order {order}")
            if subprocess.run(cmd).returncode != 0:
                raise SystemExit(f"ab_trees: the {order} run failed (its output is above)")
            parts[order] = json.loads(out.read_text(encoding="utf-8"))
    res = combine(parts["a-first"], parts["b-first"])
    if a.json:
        Path(a.json).write_text(json.dumps({"a": a.a, "b": a.b, "results": res}, indent=2), encoding="utf-8")
    for sc, r in res.items():
        r1, r2 = r["a_first"], r["b_first"]
        print(f"{sc}: B/A = {r['b_over_a']:.3f} (A imported first {r1['b_over_a']:.3f}, B first {r2['b_over_a']:.3f}; "
              f"importing second x{r['second_import']:.3f}; {a.pairs} pairs each); "
              f"A {r1['a_s'] * 1e3:.1f} ms, B {r1['b_s'] * 1e3:.1f} ms; "
              + ("bitwise" if r["bitwise"] else f"max |dq| {r['max_dq_rad']:.3g} rad"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

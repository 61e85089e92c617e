"""The writers of ``fitsmc bench``: the targets each figure is compared with (:data:`TARGETS`),
the Markdown of docs/benchmarks.md (:func:`markdown_table`) and the peer table and keys.

Changes here when a figure's target or its presentation changes.
"""

from __future__ import annotations

from .bench_montecarlo import montecarlo_lines

#: the target of each timed figure, ``key: (op, value)``; the issue that set it is :data:`TARGET_SOURCE`'s
TARGETS = {
    "kernel_steps_per_s": (">=", 250_000.0),
    "numpy_ratio": (">=", 100.0),
    "paper_run_s": ("<=", 0.15),
    "jit_first_s": ("<=", 10.0),
    "cold_start_s": ("<=", 3.0),
    "batch_speedup": (">=", 1.7),
    "step_latency_us": ("<=", 5.0),
    "kernel_vs_hand_fused": (">=", 1.0),
}
#: where each target comes from: the issue that set it (a later issue's target replaces an earlier
#: one's; the paper run's was issue 4's 0.5 s until issue 14 made it 0.15 s, and a report that still
#: compared with 0.5 s said "met" of a run that misses the open target)
TARGET_SOURCE = {
    "kernel_steps_per_s": "issue 4",
    "numpy_ratio": "issue 4",
    "paper_run_s": "issue 14; issue 4: <= 0.5 s",
    "jit_first_s": "issues 4, 14",
    "cold_start_s": "issue 4",
    "batch_speedup": "issue 4",
    "step_latency_us": "issue 4",
    "kernel_vs_hand_fused": "issue 14",
}


def target_text(key: str, unit: str) -> str:
    """``"<= 0.15 s (issue 14; ...)"``: the target of ``key`` as the report prints it, with its issue."""
    op, target = TARGETS[key]
    return f"{op} {target:g} {unit} ({TARGET_SOURCE[key]})"


def verdict(met) -> str:
    """The text output's word for :func:`_met`'s answer: ``met``, ``NOT met``, or ``n/a`` when the
    figure was not measured in this mode or did not count (``None``: neither met nor missed)."""
    return "n/a" if met is None else ("met" if met else "NOT met")


def _met(key, value):
    op, target = TARGETS[key]
    if value is None:
        return None
    return bool(value >= target) if op == ">=" else bool(value <= target)


def markdown_table(result: dict) -> str:
    d = result["details"]
    rows = []

    def row(name, key, stat, unit, fmt="{:,.0f}"):
        met = _met(key, result.get(key))
        if stat is None:
            rows.append(f"| {name} | n/a | | | {target_text(key, unit)} | n/a |")
            return
        rows.append(f"| {name} | {fmt.format(stat['median'])} | {fmt.format(stat['min'])} | {fmt.format(stat['max'])} | "
                    f"{target_text(key, unit)} | {'yes' if met else 'no'} |")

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
    row("first JIT [s] (empty cache, FITSMC_JIT_PARALLEL=auto)", "jit_first_s", d["jit"].get("jit_first_s"), "s", "{:.2f}")
    row("cold start to first result [s] (cache warm)", "cold_start_s", d["jit"]["cold_start_s"], "s", "{:.2f}")
    b = d["batch"]
    pairs = b.get("speedup_pairs") or [b["speedup"]]
    rows.append(f"| batch: 64 runs, 1 vs 2 workers speed-up (median of {len(pairs)} alternating pairs) | "
                f"{b['speedup']:.2f} | {min(pairs):.2f} | {max(pairs):.2f} | {target_text('batch_speedup', 'x')} | "
                f"{'yes' if _met('batch_speedup', b['speedup']) else 'no'} |")
    row("deployment step latency [us] (5 joints)", "step_latency_us", d["step"]["latency_us"], "us", "{:.2f}")
    m = result["machine"]
    head = [
        "# Benchmarks", "",
        f"Measured by `fitsmc bench{' --peers' if d.get('peers') else ''}{' --montecarlo' if d.get('montecarlo') else ''} "
        f"--markdown docs/benchmarks.md` ({'quick' if result['quick'] else 'full'} mode) on "
        f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, fitsmc {m['fitsmc']}. "
        "Each figure is the median of the timed runs after a warm-up, with min and max; each target names the issue "
        "that set it (a later issue's replaces an earlier one's), and none is asserted by tests.", "",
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
    tail += jit_lines(d["jit"])
    if d.get("peers"):
        from .bench_peers import FAIRNESS_NOTE

        tail += ["", "## Peers", "", FAIRNESS_NOTE]
        head = head[:4] + peer_table(d["peers"], d["kernel"]["steps_per_s"]["median"]) + [
            "", "How the peers are made comparable: see *Peers* below.", "", "## fitsmc's own figures", ""] + head[4:]
    if d.get("montecarlo"):
        tail += ["", montecarlo_lines(d["montecarlo"])]
    return "\n".join(head + rows + tail) + "\n"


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


def jit_lines(j: dict) -> list[str]:
    """Markdown lines on the first JIT: one process against two, CPU beside wall, and where the
    serial compile goes."""
    out = []
    if j.get("jit_first_serial_s"):
        ch = j.get("jit_first_child") or []
        out += ["", f"First JIT as a user gets it (the figure above: `FITSMC_JIT_PARALLEL` at its default, so the blocks' "
                    f"cfuncs and the plant's forward dynamics compile in a child process beside the loop when a core "
                    f"is idle, `fitsmc/jit_parallel.py`; the child ran in "
                    f"{sum(bool(c) for c in ch)} of {len(ch)} runs): {j['jit_first_s']['median']:.2f} s to the first result; "
                    f"{j['jit_first_cpu_s']['median']:.2f} s CPU of the whole process tree from start to exit.  In one process "
                    f"(`FITSMC_JIT_PARALLEL=0`, also what a one-core or busy machine gets): "
                    f"{j['jit_first_serial_s']['median']:.2f} s (min {j['jit_first_serial_s']['min']:.2f}, max "
                    f"{j['jit_first_serial_s']['max']:.2f}); {j['jit_first_serial_cpu_s']['median']:.2f} s CPU from start to exit."]
    bd = j.get("compile_breakdown_s")
    if bd:
        out += ["", "Where the serial first JIT goes (empty cache, one process, seconds): "
                + ", ".join(f"{k} {v:.1f}" for k, v in bd.items()) + ".  By numba's pipeline timings, lowering "
                "(LLVM IR generation, optimisation and machine code) is about 60 % of it and type inference the "
                "rest; every compile unit re-optimises the code it inlines, and `NUMBA_OPT` 1 to 3 change it by "
                "under 5 %.  Python's cyclic garbage collector runs at a generation-0 threshold of 50,000 while numba "
                "compiles (`fitsmc._jit.COMPILE_GC`): at the default 700 it took 1.4-1.75 s of the loop's compile, "
                "now about 0.4 s.  numba's compile flags are compared without rebuilding their ~40 values on each of "
                "type inference's template-cache lookups (`fitsmc._numba_flags`, the same answers, checked before "
                "use; `FITSMC_NUMBA_FLAGS=numba` turns it off): the loop's compile took 10.8 s with numba's own "
                "comparison and 7.7-8.3 s with it.  numba inlines an `inline=\"always\"` kernel without its two deep "
                "copies of the callee IR it has just built (`fitsmc._numba_inline`, the same compiled code, tested; "
                "`FITSMC_NUMBA_INLINE=numba` turns it off): those copies were 1.0-1.4 s of a serial first result.  "
                "`make install` ends with `fitsmc warmup`, which puts the loop and "
                "every block's step, once per joint count from 1 to 7 (both are compiled for their count, "
                "`fitsmc.loop.joint_count`, `fitsmc._per_count`), into the on-disk cache once (about 1-2 min on this "
                "VM's two cores, with a compile child), so users and the test suite start from the cold-start figure above."]
    return out

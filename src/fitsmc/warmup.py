"""``fitsmc warmup``: every registered block's step and the simulation loop, compiled into numba's
on-disk cache for each joint count of :data:`WARM_JOINTS`.

Both are compiled once per joint count (:func:`fitsmc.loop.joint_count`,
:meth:`fitsmc._jit.LazyComponent.for_count`): seven loops and 20 blocks x 7 counts of steps, about
220 s of one core on this machine (the five controllers, with their nominal dynamics, are about
125 s of it).  On two usable cores (``FITSMC_JIT_PARALLEL`` not ``0``) a child process
(:class:`fitsmc.jit_parallel.BlockCompile`) compiles the block steps from the start of the list,
while this process compiles the loops and then the block steps from the end of the list, until it
reaches one the child has saved; each (block, count) has a cache index of its own, so the two
never write one index with different entries.  Then this process loads every step from the cache
(and compiles any the child did not finish), so that warmup ends with all of them here.
"""

from __future__ import annotations

import importlib
import time

#: the joint counts ``fitsmc warmup`` compiles for: the ED-7220C preset's
#: (``fitsmc.ed7220c(joints=1..5)``) and the 6 and 7 of common URDF arms (UR5, Panda); an arm
#: of another count compiles its loop and block steps on its first run
WARM_JOINTS = (1, 2, 3, 4, 5, 6, 7)


def warmup_modules() -> list:
    """The modules whose compiled components ``fitsmc warmup`` compiles: every registered
    block's module (:func:`fitsmc.blocks.registrations`), in block order, each once."""
    from .blocks import registrations

    out = []
    for reg in registrations():
        if reg.cls.__module__ not in out:
            out.append(reg.cls.__module__)
    return out


def components() -> list:
    """Every :class:`fitsmc._jit.LazyComponent` of :func:`warmup_modules`, in their order."""
    from ._jit import LazyComponent

    out = []
    for modname in warmup_modules():
        for obj in list(vars(importlib.import_module(modname)).values()):
            if isinstance(obj, LazyComponent) and obj not in out:
                out.append(obj)
    return out


def _child_allowed() -> bool:
    from . import _jit, jit_parallel
    from .envinfo import usable_cpus

    return (jit_parallel.mode() != "0" and not _jit.JIT_DISABLED and _jit.CACHE_KERNELS
            and jit_parallel._python_executable() and usable_cpus() >= 2)


def warmup(say=None) -> dict:
    """Compile (or load) every block step and loop for :data:`WARM_JOINTS`; ``say(text)`` reports
    progress.  Returns ``{"blocks", "steps", "child_steps", "seconds"}``: components, (block,
    count) steps made ready here, how many of them the child compiled."""
    from . import jit_parallel
    from ._jit import JIT_DISABLED
    from .bench_scenarios import kernel_scenario
    from .simulation import simulate

    say = say or (lambda text: None)
    jit_parallel.mode()     # a bad FITSMC_JIT_PARALLEL is refused before anything compiles
    t0 = time.perf_counter()
    comps = components()
    # the loop for 4 joints first, with the kernel scenario's blocks (one compiled loop per count
    # serves every block set); it also gives the loop's signature for the other counts
    arm, fr, kw = kernel_scenario(t_final=1e-4)
    simulate(arm, fr, **kw)
    say(f"warm: the simulation loop for {arm.n} joints ({time.perf_counter() - t0:.1f} s)")
    todo = [] if JIT_DISABLED else [(c, n) for c in comps for n in WARM_JOINTS
                                    if not c.compiled_for(n) and not c.cached_for(n)]
    child = None
    if todo and _child_allowed():
        try:
            child = jit_parallel.BlockCompile([c.key_for(n) for c, n in todo])
        except OSError:
            child = None
    by_child = 0
    try:
        if not JIT_DISABLED:
            # numba types carry no shapes: the run's signature with another count's is that count's loop
            from numba.core import types as nbt

            from .loop import run_loop

            base = next(sig for sig in run_loop.overloads if len(sig[-1]) == arm.n)
            for n in WARM_JOINTS:
                run_loop.compile(base[:-1] + (nbt.UniTuple(nbt.int64, n),))
                say(f"warm: the simulation loop for {n} joint{'s' if n > 1 else ''} ({time.perf_counter() - t0:.1f} s)")
        # the steps from the end, until one the child has saved (then the rest are its own)
        mine = set()
        for c, n in reversed(todo):
            if child is not None and c.cached_for(n):
                break
            c.for_count(n)
            mine.add((c.key, n))
            say(f"warm: {c.__name__} for {n} joint{'s' if n > 1 else ''} ({time.perf_counter() - t0:.1f} s)")
        if child is not None:
            child.join(timeout=jit_parallel.JOIN_TIMEOUT_S)
            by_child = sum(1 for c, n in todo if (c.key, n) not in mine and c.cached_for(n))
    finally:
        if child is not None:
            child.cancel()
    # every step ready in this process too: loaded from the cache, or compiled where the child failed
    for c in comps:
        for n in WARM_JOINTS:
            c.for_count(n)
    return {"blocks": len(comps), "steps": len(comps) * len(WARM_JOINTS), "child_steps": by_child,
            "seconds": time.perf_counter() - t0}

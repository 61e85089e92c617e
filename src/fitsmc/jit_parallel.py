"""The first JIT on two cores: a run's block cfuncs (each block's step for the run's joint count,
:meth:`fitsmc._jit.LazyComponent.for_count`), and the plant's forward dynamics, compile in a child
process into the numba on-disk cache while this process compiles the loop; the loop then finds
them in the cache.

Why (measured with numba's pipeline timings on the kernel scenario, issue 14 item 3): on an
empty cache the first result costs ~12.5 s of one core, of which ~8 s is the loop's critical
path (the plant chain and the loop itself, which need no block code: the loop calls the blocks
through function pointers of a fixed signature, :mod:`fitsmc.blocks`) and ~4 s the blocks'
cfuncs (the FIT-SMC controller with its nominal dynamics).  Compiled side by side (``make
bench`` on 2 cores, idle): 9.4 s instead of 13.5 s to the first result, for 16.5 instead of
14.3 s of CPU (the child's interpreter, the dynamics that both compile, and two compiles
slowing each other on the two cores).

When (``FITSMC_JIT_PARALLEL``): ``0`` never, ``1`` whenever something is to compile, ``auto``
(default) only when it can pay: the JIT is on, this is not a worker process of a pool (a batch
has its own parallelism), at least two cores are usable and one beside this process is idle now
(:func:`spare_cores`, over the time since fitsmc was imported or a fresh 0.1 s), some block
cfunc of the run is neither compiled in this process nor in the cache, and neither is the loop
for the run's argument types.

Order in the child: first the plant's forward dynamics for the loop's types (kinematics, CRBA,
RNEA and the L D L^T solve below it, :data:`DYNAMICS_KEY`: ~2.5 s of one core, the largest
piece of the loop's compile that it need not do itself), then the blocks.  This process reaches
that kernel about 1.5 s into the loop's compile, before the child has saved it, so its compile
waits there (:func:`fitsmc.jit_plant.wait_for_child`) and compiles the plant's late kernels meanwhile (friction
evaluation, factor-and-solve and residual, :data:`PLANT_LATE`, which the loop reaches right
after); then numba loads the dynamics from the cache.  Measured (``fitsmc bench``'s first-result
process, kernel scenario, empty cache, six alternating pairs in a slow phase of this VM): 11.04
s (10.75-12.02) with the child compiling the late kernels and the blocks and this process the
dynamics, 9.05 s (7.90-11.37) with this split.
(When the arm model's types are not the ones the child compiles for, the child compiles the late
kernels first instead, :data:`PLANT_KEY`, and this process compiles the dynamics.)

Safety: one writer per cache index.  The child saves only the block cfuncs and the one kernel it
was given first (``FITSMC_JIT_CHILD=1``, :data:`fitsmc._jit.CACHE_KERNELS`; the kernels below
them it compiles too, unsaved); this process saves the rest, and compiles the dynamics itself
only once the child has ended without saving it, or after stopping it
(:data:`fitsmc.jit_plant.DYNAMICS_WAIT_S`):
two writers of one numba index with different entries can pair an entry with the other's data
file.  The child's results are numba's own cache entries, checked by numba on load (source
stamp, signature, CPU); a child that fails, is killed or is not done in time
(:meth:`BlockCompile.join`) only means this process compiles the rest itself, and the numbers of
a run never depend on where a kernel was compiled.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from . import _jit, jit_plant
from .envinfo import usable_cpus
from .jit_plant import DYNAMICS_KEY, PLANT_KEY, PLANT_LATE  # noqa: F401  (the child's first tasks)

#: how many compile children this process has started (read by the bench and the tests)
children_started = 0

ENV = "FITSMC_JIT_PARALLEL"
MODES = ("0", "1", "auto")
#: the longest the loop waits for the child before it compiles the remaining blocks itself [s]
JOIN_TIMEOUT_S = 300.0
#: the shortest such wait [s] (the child's blocks take about 5 s of one core on this machine)
JOIN_MIN_S = 60.0
#: a core for the child: at least this much of one core free beside this process
IDLE_CORE = 0.8
#: the window of a fresh idle reading [s]
PROBE_S = 0.1


def mode() -> str:
    """The ``FITSMC_JIT_PARALLEL`` setting; a ValueError names the variable and its values."""
    m = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if m not in MODES:
        raise ValueError(f"{ENV} must be one of {', '.join(MODES)} (got {os.environ.get(ENV)!r})")
    return m


def _cpu_times():
    """(idle, total, cpus) since boot of the CPUs this process may run on (the machine's where
    that is unknown), from ``/proc/stat``: seconds, seconds, and how many CPUs they sum.  Another
    job busy on those is busy for the child, however many other cores the machine has idle."""
    try:
        mine = {f"cpu{i}" for i in os.sched_getaffinity(0)}
    except (AttributeError, OSError):
        mine = None
    idle = total = 0
    cpus = 0
    with open("/proc/stat", encoding="ascii") as f:
        for line in f:
            name, *vals = line.split()
            if not name.startswith("cpu"):
                break
            if (name != "cpu") if mine is None else (name not in mine):
                continue
            vals = [int(x) for x in vals[:8]]       # guest time (fields 9, 10) is in user time already
            idle += vals[3] + (vals[4] if len(vals) > 4 else 0)   # idle + iowait
            total += sum(vals)
            cpus += 1
    hz = os.sysconf("SC_CLK_TCK")
    return idle / hz, total / hz, (cpus if mine is not None else (os.cpu_count() or 1))


def _sample():
    try:
        return time.monotonic(), _cpu_times(), time.process_time()
    except (OSError, ValueError, IndexError):
        return None


#: the last reading (first: at import), so that a run started soon after needs no wait of its
#: own: the time since then is the measurement window
_LAST = _sample()
#: a reading older than this says nothing about now [s]
STALE_S = 5.0


def _spare(last, now, n: int):
    """:func:`spare_cores` from two readings ``(wall, (idle, total, cpus), own CPU)`` [s] and
    ``n`` usable cores (a quota may allow fewer than the CPUs read), or None."""
    (w0, (i0, t0, m), p0), (w1, (i1, t1, _m), p1) = last, now
    if not (t1 > t0 and w1 > w0):
        return None
    # the busy time of the CPUs read over the window, in cores, less this process's own share:
    # what the others leave of those CPUs beside this process, and at most what the quota (n)
    # allows beside it
    busy = m * (1.0 - (i1 - i0) / (t1 - t0))
    others = max(0.0, busy - (p1 - p0) / (w1 - w0))
    return min(n - 1.0, m - 1.0 - others)


def spare_cores(window_s: float = PROBE_S) -> float:
    """Cores free beside this process now: its usable cores, minus one for this process, minus what
    other processes used over the window (``/proc/stat``'s busy time less this process's own CPU
    time).  The window is the time since the last reading if that is between ``window_s`` and
    :data:`STALE_S` ago (the import of this module is one), else a fresh ``window_s``; without
    ``/proc/stat``, the one-minute load average stands in for the others' use."""
    global _LAST
    n = usable_cpus()
    last = _LAST
    now = _sample()
    if now is not None:
        if last is None or not (window_s <= now[0] - last[0] <= STALE_S):
            last = now
            time.sleep(window_s)
            now = _sample()
        _LAST = now
        if now is not None and last is not None:
            spare = _spare(last, now, n)
            if spare is not None:
                return spare
    try:
        return n - 1 - os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def _package_stamps() -> dict:
    """``(mtime, size)`` of every source file of this fitsmc: a block's cfunc compiles in the
    kernels it calls from other files, which the child reads as they are on disk now."""
    root = Path(_jit.__file__).resolve().parent
    out = {}
    for f in root.rglob("*.py"):
        try:
            st = f.stat()
        except OSError:
            continue
        out[str(f)] = (st.st_mtime, st.st_size)
    return out


#: the package's source files as this process read them (at import)
_STAMPS = _package_stamps()


def _in_worker() -> bool:
    import multiprocessing

    return multiprocessing.parent_process() is not None


def _codegen():
    from numba.core.registry import cpu_target

    return cpu_target.target_context.codegen()


def _on_disk(py_func, sig) -> bool:
    """Whether numba's cache holds ``py_func`` compiled for ``sig`` (a numba Signature for a
    cfunc, an argument-type tuple for a dispatcher), read from the cache index as numba's own
    load would (source stamp included).  Any doubt counts as cached: then nothing is started."""
    try:
        from numba.core.caching import FunctionCache

        cache = FunctionCache(py_func)
        return cache._index_key(sig, _codegen()) in cache._cache_file._load_index()
    except Exception:       # a numba without these internals: fall back to the serial compile
        return True


def _cfunc_signature(component):
    from numba.core import sigutils
    from numba.core.typing import signature

    args, ret = sigutils.normalize_signature(component.signature)
    return signature(ret, *args)


def components_of(blocks) -> list:
    """The :class:`fitsmc._jit.LazyComponent` behind each block's ``step`` (None for a block
    whose step is something else, which then compiles where it is read)."""
    return [_jit.component_of(b) for b in blocks]


def to_compile(blocks, n: int) -> list:
    """The block components of a run on an ``n``-joint arm whose step for ``n`` joints
    (:meth:`fitsmc._jit.LazyComponent.for_count`, what the loop calls) neither this process nor
    the cache has compiled and that a child can import (a step defined in ``__main__`` is not the
    child's to find), from a source file unchanged since this process read it (else the child
    would compile the edited file, not the code this process runs)."""
    return [c for c in components_of(blocks)
            if c is not None and not c.compiled_for(n) and not c.key.startswith("__main__:")
            and c.source_stamp is not None and _jit.source_stamp(c.fn) == c.source_stamp
            and not c.cached_for(n)]


def loop_types(args, steps_index: int, components) -> tuple:
    """The loop's argument types with the blocks' function types in place of ``args[steps_index]``
    (what ``numba.typeof`` gives for the tuple of compiled cfuncs, without compiling them)."""
    import numba
    from numba.core import types

    fts = [types.FunctionType(_cfunc_signature(c)) for c in components]
    return tuple(types.BaseTuple.from_types(fts) if i == steps_index else numba.typeof(a) for i, a in enumerate(args))


def _child_path() -> list:
    """The child's ``PYTHONPATH``: the folder of this very fitsmc, then this process's
    ``sys.path``, each without the interpreter's own folders (the standard library and
    site-packages, which the child has anyway, and in their order: ahead of the standard library,
    a site-packages module could shadow one of it)."""
    own = tuple(os.path.realpath(p) + os.sep for p in {sys.prefix, sys.base_prefix, sys.exec_prefix})
    out = []
    for p in [str(Path(_jit.__file__).resolve().parents[1])] + sys.path:
        p = p or os.getcwd()
        if not (os.path.realpath(p) + os.sep).startswith(own) and p not in out:
            out.append(p)
    return out


class BlockCompile:
    """A child process compiling block cfuncs into the cache (``join`` waits for it)."""

    def __init__(self, keys):
        self.keys = list(keys)
        # the child imports this very fitsmc (a caller may have put another one on sys.path), and
        # the blocks' modules from where this process finds them: this sys.path, not the working
        # directory that "-m" would put first (a fitsmc or numpy there would be the child's)
        env = dict(os.environ, FITSMC_JIT_CHILD="1", PYTHONSAFEPATH="1", **{ENV: "0"})
        env["PYTHONPATH"] = os.pathsep.join(_child_path())
        self.started = time.perf_counter()
        self.proc = subprocess.Popen([sys.executable, "-m", "fitsmc.jit_parallel", *self.keys], env=env,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the child; True if it compiled every block it was given.  The default timeout
        is the time the child has run so far (what this process compiled meanwhile), at least
        :data:`JOIN_MIN_S` and at most :data:`JOIN_TIMEOUT_S`: a child that needs much longer
        than that is stuck, and this process compiles the blocks itself."""
        if timeout is None:
            timeout = min(JOIN_TIMEOUT_S, max(JOIN_MIN_S, time.perf_counter() - self.started))
        try:
            return self.proc.wait(timeout=timeout) == 0
        except subprocess.TimeoutExpired:
            self.cancel()
            return False

    def cancel(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def start(blocks, loop, args, steps_index: int, joints: int, engine: str = "fitsmc"):
    """Start the block compile beside the loop's, or None when it would not pay (module docstring).

    ``loop`` is the loop dispatcher and ``args`` its arguments, with any placeholder at
    ``steps_index`` (the blocks' cfuncs, which are not compiled yet); the child compiles each
    block's step for ``joints`` joints (:meth:`fitsmc._jit.LazyComponent.for_count`).  Another
    ``engine`` than fitsmc's runs no such loop: None, after the setting is checked (a bad one is
    refused alike).
    """
    m = mode()
    if m == "0" or engine != "fitsmc" or _jit.JIT_DISABLED or not _jit.CACHE_KERNELS or not _python_executable():
        return None
    if m == "auto" and (_in_worker() or usable_cpus() < 2):
        return None
    comps = components_of(blocks)
    if any(c is None for c in comps):
        return None
    pending = to_compile(blocks, joints)
    if not pending or _package_stamps() != _STAMPS:
        return None     # nothing to compile, or fitsmc's sources changed since this process read them
    sig = loop_types(args, steps_index, comps)
    if sig in loop.overloads or _on_disk(loop.py_func, sig):
        return None     # the loop is ready: the blocks compiling here cost less than a child
    if m == "auto" and spare_cores() < IDLE_CORE:
        return None
    # the plant's forward dynamics (and this process then compiles the late plant kernels) only
    # when the child's types for them are this run's: else the two processes would add different
    # entries to one cache index, and this one would wait for an entry its loop does not use
    if jit_plant.plant_types_match(args):
        first = [DYNAMICS_KEY] if jit_plant.dynamics_types_match(args) else [PLANT_KEY]
    else:
        first = []
    try:
        child = BlockCompile(first + [c.key_for(joints) for c in pending])
    except OSError:
        return None
    _count_child()
    return child


def _python_executable() -> bool:
    """Whether ``sys.executable`` is a Python interpreter (an embedding program's is not, and
    ``-m`` would start that program instead)."""
    return os.path.basename(sys.executable or "").lower().startswith("python")


def _count_child() -> None:
    global children_started
    children_started += 1


def compile_loop(loop, args, steps_index: int, blocks, child=None) -> None:
    """Compile ``loop`` for the run's argument types without the blocks' cfuncs (while the
    child compiles those).  With a ``child`` that compiles the plant's forward dynamics
    (:data:`DYNAMICS_KEY`), the loop's compile waits for it where it reaches that kernel
    (:func:`fitsmc.jit_plant.wait_for_child`), compiling the plant's late kernels meanwhile."""
    if child is not None and DYNAMICS_KEY in child.keys:
        jit_plant.expect_dynamics(child)
    try:
        loop.compile(loop_types(args, steps_index, components_of(blocks)))
    finally:
        jit_plant.expect_nothing()


def _child(keys) -> int:
    import importlib
    import warnings

    warnings.simplefilter("ignore")
    bad = 0
    for key in keys:
        if key in (PLANT_KEY, DYNAMICS_KEY):
            try:
                jit_plant.compile_late() if key == PLANT_KEY else jit_plant.compile_dynamics()
            except Exception:
                bad = 1
            continue
        mod = key.split(":", 1)[0]
        # a block step for one joint count (LazyComponent.key_for), or for any count
        base, _, count = key.partition(_jit.COUNT_MARK)
        try:
            importlib.import_module(mod)
            comp = _jit.COMPONENTS[base]
            comp.for_count(int(count)) if count else comp.compile()
        except Exception:   # the parent compiles what is missing; exit 1 says something was
            bad = 1
    return bad


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))

"""Shared numba settings for every kernel in fitsmc.

All kernels are compiled with ``cache=True`` (on-disk cache next to the sources) and *without*
``fastmath``: fastmath assumes no NaN/inf, and the simulation relies on IEEE NaN semantics to
detect divergence.  ``NUMBA_DISABLE_JIT=1`` keeps working: :func:`kernel` then returns the plain
Python function and :func:`component` the plain Python step, so coverage and debuggers see the
source.

Components (controller, observer, estimator, reference, sensor, actuator) are compiled as
``numba.cfunc`` objects with one fixed signature per block kind (see :mod:`fitsmc.blocks`).  The
simulation kernel receives them as first-class function values, so one compiled loop serves
every combination of components and is itself cached on disk (a dispatcher argument would make
numba recompile the loop in every process; measured: 0 cache hits with dispatchers, hits with
cfuncs).
"""

from __future__ import annotations

import gc
import hashlib
import os
import threading
import warnings

import numba
from numba.core import config as _nbconfig
from numba.core import event as _nbevent
from numba.core.caching import FunctionCache
from numba.core.registry import CPUDispatcher
from numba.core.errors import NumbaExperimentalFeatureWarning

# first-class function values are the documented mechanism we rely on; the notice is noise
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

JIT_DISABLED: bool = bool(_nbconfig.DISABLE_JIT)

# numba's compile flags compared without rebuilding their values on every typing-template lookup
# (same answers, checked before installing; a quarter of the loop's first compile), and numba's
# IR inlining without its copies of a callee it has just built (the same code; ~1.3 s of a first
# result): see the modules
if not JIT_DISABLED:
    from . import _numba_flags, _numba_inline

    _numba_flags.install()
    _numba_inline.install()

#: False in the child process of :mod:`fitsmc.jit_parallel`: it compiles a run's block cfuncs
#: into the on-disk cache while its parent compiles the loop, and saves only those cfuncs (the
#: kernels below them it compiles too, but the parent may be writing their cache entries, and
#: two writers of one numba cache index can pair an entry with the other's data file)
CACHE_KERNELS: bool = os.environ.get("FITSMC_JIT_CHILD") != "1"

#: every :class:`LazyComponent` by ``"module:qualname:signature"`` of its step function
#: (``LazyComponent.key``), so that the compile child finds the very object its parent reads
COMPONENTS: dict = {}

#: the options of every block cfunc: no reference counting (blocks neither allocate nor return
#: arrays), IEEE division (see :func:`kernel`)
CFUNC_OPTIONS = dict(nopython=True, _nrt=False, error_model="numpy")
#: between a block step's key and a joint count in :meth:`LazyComponent.key_for`
COUNT_MARK = "#joints="

#: Python's generation-0 collection threshold while numba compiles (0: leave the collector alone)
COMPILE_GC_THRESHOLD: int = 50_000


class _CompileGC(_nbevent.Listener):
    """Collects less often while numba holds its compiler lock: the generation-0 threshold is
    :data:`COMPILE_GC_THRESHOLD` from the first ``numba:compiler_lock`` start to the last end
    (nested and concurrent acquisitions are counted), then the thresholds before it again.

    numba's compiler allocates millions of short-lived objects (IR nodes, deep copies of the
    inlined callees' IR, type-inference records).  At Python's default threshold of 700 the
    collector ran 812 generation-0, 74 generation-1 and 7 full collections during the loop's
    first compile and took 1.39-1.75 s of it (``gc.callbacks`` timestamps, kernel scenario,
    empty cache, one process).  At 50,000: 12 and 1 collections, 0.38-0.50 s, peak memory of
    the process 274 -> 278 MB, and the young objects stay bounded by the threshold (a disabled
    collector left 400,000 more objects alive at the compile's end; 200,000 and 1,000,000 took
    no less time, 0.38-0.45 s).  A threshold a user set to 0 (no automatic collection) or above
    this one is left as it is, and so is one changed during the compile."""

    def __init__(self, threshold: int):
        self.threshold = int(threshold)
        # re-entrant: a gc callback that compiles would otherwise deadlock in on_start
        self._lock = threading.RLock()
        self._depth = 0
        self._saved = None

    def on_start(self, event):
        with self._lock:
            if self._depth == 0:
                before = gc.get_threshold()
                if 0 < before[0] < self.threshold:
                    self._saved = before
                    gc.set_threshold(self.threshold, *before[1:])
            self._depth += 1

    def on_end(self, event):
        with self._lock:
            self._depth -= 1
            if self._depth == 0 and self._saved is not None:
                if gc.get_threshold()[0] == self.threshold:
                    gc.set_threshold(*self._saved)
                self._saved = None


COMPILE_GC = _CompileGC(COMPILE_GC_THRESHOLD)
if not JIT_DISABLED and COMPILE_GC_THRESHOLD > 0:
    _nbevent.register("numba:compiler_lock", COMPILE_GC)


class TwinCache(FunctionCache):
    """The on-disk cache of a closure that calls a kernel, keyed on that kernel: a :class:`Kernel`'s
    Python-callable twin, and a block step compiled for one joint count
    (:meth:`LazyComponent.for_count`, whose ``options`` name the count).

    numba keys a closure's cache entry on its cells pickled, and a dispatcher pickles with a uuid
    drawn once per process: every process missed the twin's entry, compiled it again (measured
    0.15-0.26 s per twin; a Monte Carlo worker's first run calls three) and appended one more
    data file to the index (28 of them after a day of this machine's runs).  The key here is the
    twin's bytecode, the kernel's compile options and numba's own key of the kernel (its index
    file, source stamp as imported, bytecode and closure variables), so a twin is stale only
    where numba would load the kernel itself stale.  Like any
    numba-cached function, the twin does not see edits of the kernels its kernel calls from other
    files (``make clean-cache``), and two processes adding *different* signatures of one kernel's
    twin at the same instant can pair an index entry with the other's data file (numba's index
    is read-modify-write); each kernel has its own index, so different kernels never race."""

    def __init__(self, py_func, kernel_cache, options: str):
        # numba's cache of the kernel itself, made when the kernel was decorated: its key holds
        # the kernel's bytecode and closure variables, its index file the kernel's module,
        # qualname and line, its stamp the source as imported.  Module and qualname alone let
        # two kernels of one name (made in a loop or a factory, redefined in a file or a
        # notebook) load each other's twin, and a stamp read at the first Python call files
        # code imported before an edit under the edited file's stamp
        self._kernel_cache = kernel_cache
        self._options = options
        super().__init__(py_func)

    def _index_key(self, sig, codegen):
        kc = self._kernel_cache
        # the options too: two kernels of one function compiled differently (refcount, inline)
        # must not share an entry
        ident = f"{kc._cache_file._index_path}:{kc._cache_file._source_stamp}:{self._options}".encode()
        code = self._py_func.__code__.co_code
        return (sig, codegen.magic_tuple(), (hashlib.sha256(code).hexdigest(), hashlib.sha256(ident).hexdigest(),
                                             kc._index_key(sig, codegen)[2]))


class Kernel(CPUDispatcher):
    """An njit dispatcher compiled *without* a CPython wrapper (see :func:`kernel`).

    Kernels call it directly (the wrapper is code that only a Python caller needs); a Python
    call goes through a small jitted twin, built on first use, that calls this dispatcher, so
    both share one compiled body per signature.  ``signatures``, ``py_func`` and the cache work
    as for any dispatcher.
    """

    def _public(self):
        pub = self.__dict__.get("_public_dispatcher")
        if pub is None:
            inner = self
            opts = {k: v for k, v in self.targetoptions.items() if k not in ("no_cpython_wrapper", "nopython")}

            def call(*args):
                return inner(*args)

            f = self.py_func
            # one cache index file per kernel (numba names it after the qualname): the twins of
            # different kernels never write one index, which two processes could pair wrongly
            call.__qualname__ = f"{call.__qualname__}.{f.__module__}.{f.__qualname__}"
            pub = numba.njit(**opts)(call)
            if isinstance(self._cache, FunctionCache):      # cached as its kernel is
                pub._cache = TwinCache(call, self._cache, repr(sorted(opts.items())))
            self.__dict__["_public_dispatcher"] = pub
        return pub

    def __call__(self, *args, **kws):
        if kws:
            raise TypeError(f"{self.py_func.__name__}: a kernel takes positional arguments only")
        return self._public()(*args)

    def compile(self, sig):
        # a compile child may be producing this very overload (fitsmc.jit_parallel): wait for it
        hook = BEFORE_COMPILE
        if hook is not None:
            hook(self, sig)
        return super().compile(sig)


#: None, or ``hook(kernel, sig)`` called before a :class:`Kernel` compiles (numba then finds the
#: overload in its on-disk cache when the hook waited for another process to save it):
#: :func:`fitsmc.jit_plant.wait_for_child` while a compile child works for this process
BEFORE_COMPILE = None


def kernel(fn=None, *, refcount: bool = True, python: bool = False, **kw):
    """Decorate a numerical kernel: ``numba.njit(cache=True, nogil=True)``.

    ``refcount=False`` compiles without numba's reference counting (``_nrt=False``) for hot
    kernels that neither allocate nor return arrays: each array taken from a tuple or sliced
    otherwise costs an atomic incref/decref pair, and measured on this machine that was more
    than half of the LuGre update (450 -> 190 ns) and of the truth sampling (160 -> 40 ns).
    Such a kernel must never return an array (the caller would release memory it does not own).

    ``python=True`` marks an entry point that Python calls on every run (the simulation loop,
    the plant check): it is compiled with numba's CPython wrapper.  Every other kernel is a
    :class:`Kernel`, compiled without one (measured: 2-3 s of the first JIT of the paper run
    were wrappers, with their unboxing of model tuples, that no Python caller used) and still
    callable from Python through a jitted twin.
    """
    # error_model="numpy": a float division by zero gives inf/nan (IEEE, caught by the loop's
    # divergence check) instead of raising, which inside a block cfunc numba could only print
    # and ignore; the pure-Python path (NUMBA_DISABLE_JIT) guards every such division itself
    opts = dict(cache=CACHE_KERNELS, nogil=True, error_model="numpy")
    # no C-callable wrapper per kernel: numba builds one for every njit function so that it can
    # be passed as a first-class function value, and no kernel is (blocks are passed as the
    # cfuncs of LazyComponent, which make their own); measured: about 0.5 s of the first JIT
    opts["no_cfunc_wrapper"] = True
    if not refcount:
        opts["_nrt"] = False
    opts.update(kw)

    def wrap(f):
        if JIT_DISABLED:
            return f
        # numba-IR inlined kernels are never compiled on their own inside a caller (and a star-
        # args twin cannot inline them): a Python call compiles them with a wrapper, as before
        if python or opts.get("inline") == "always":
            return numba.njit(**opts)(f)
        targetoptions = {k: v for k, v in opts.items() if k != "cache"}
        targetoptions.update(nopython=True, no_cpython_wrapper=True)
        d = Kernel(py_func=f, locals={}, targetoptions=targetoptions)
        if opts["cache"]:                   # CACHE_KERNELS unless the decorator says otherwise
            d.enable_caching()
        return d

    return wrap(fn) if fn is not None else wrap


def resolved_entry(disp, args=None):
    """The compiled CPython entry point of ``disp`` for the types of ``args``, or None.

    For a caller that has just called ``disp`` with ``args`` and calls it again with arguments
    of the same types (the simulation loop's later chunks): the dispatcher resolved the first
    call to an overload (or compiled one), and its entry point unboxes the same arguments
    without the dispatcher's typing of each (measured, the paper run's 14 arguments with 18
    block functions in tuples: 83 us per call through the dispatcher, 20 us through the entry
    point).  With one overload that is the one; with several (the loop is compiled once per
    joint count, :func:`fitsmc.loop.joint_count`) the one whose signature is the types numba
    gives ``args`` (``Dispatcher.typeof_pyval``, as its own call does), else None.  None under
    ``NUMBA_DISABLE_JIT``, and for several overloads without ``args``: the caller then keeps
    calling the dispatcher."""
    overloads = getattr(disp, "overloads", None)
    if not overloads:
        return None
    if len(overloads) == 1:
        return next(iter(overloads.values())).entry_point
    if args is None:
        return None
    try:
        cres = overloads.get(tuple(disp.typeof_pyval(a) for a in args))
    except Exception:       # a value numba cannot type: the dispatcher would have refused it
        return None
    return None if cres is None else cres.entry_point


def source_stamp(fn):
    """``(mtime, size)`` of the file that defines ``fn`` (numba's cache stamp), or None."""
    try:
        st = os.stat(fn.__code__.co_filename)
    except (AttributeError, OSError):
        return None
    return st.st_mtime, st.st_size


class LazyComponent:
    """A block step compiled as a cached ``cfunc`` on first use (a class-attribute descriptor).

    Compiling every block at import made ``import fitsmc.build`` pay for blocks a run never
    uses (measured: ~1-2 s each on a cold cache); now a run compiles only its own.  Reading
    the attribute (``Block.step``) returns the compiled cfunc, or the Python function under
    ``NUMBA_DISABLE_JIT=1``.
    """

    def __init__(self, signature, fn):
        self.signature = signature
        # a kernel with the block's signature is compiled from its own source: the cfunc is then
        # its one compiled level (a forwarding function would compile, link and re-optimise the
        # kernel below it once more; measured with numba's compile events, issue 14)
        fn = getattr(fn, "py_func", fn)
        self.fn = fn
        self._cf = None
        self._counts: dict = {}
        self.__doc__ = fn.__doc__
        self.__name__ = getattr(fn, "__name__", "component")
        self.key = f"{getattr(fn, '__module__', '')}:{getattr(fn, '__qualname__', self.__name__)}:{signature}"
        #: the source file as this process read it ((mtime, size), None if unknown): the compile
        #: child of :mod:`fitsmc.jit_parallel` compiles the file as it is when the child reads it
        self.source_stamp = source_stamp(fn)
        COMPONENTS.setdefault(self.key, self)

    @property
    def compiled(self) -> bool:
        """Whether this process has compiled (or loaded) the cfunc already."""
        return self._cf is not None

    def compile(self):
        if self._cf is None:
            # no reference counting inside blocks either (they neither allocate nor return arrays)
            self._cf = numba.cfunc(self.signature, cache=self._cacheable(), **CFUNC_OPTIONS)(self.fn)
        return self._cf

    def _cacheable(self) -> bool:
        """Whether numba can keep this step in its on-disk cache: not when its source is no file
        (a step defined in ``exec``'d code or ``python -c``), where numba's ``cache=True`` raised
        a RuntimeError from deep inside the first run; such a step compiles in each process."""
        try:
            FunctionCache(self.fn)
        except RuntimeError:
            return False
        return True

    # ------------------------------------------------------------ one cfunc per joint count
    def key_for(self, n: int) -> str:
        """The key of this step compiled for ``n`` joints (:meth:`for_count`; the compile child
        of :mod:`fitsmc.jit_parallel` takes it)."""
        return f"{self.key}{COUNT_MARK}{int(n)}"

    def _count_cfunc(self, n: int):
        """The (not yet compiled) cfunc of this step for ``n`` joints with its on-disk cache, or
        None when the signature is no block kind's (:func:`fitsmc._per_count.make_step`)."""
        from numba.core import sigutils
        from numba.core.ccallback import CFunc

        from ._per_count import make_step

        step = make_step(self.fn, self.signature, n)
        if step is None:
            return None
        cf = CFunc(step, sigutils.normalize_signature(self.signature), locals={}, options=dict(CFUNC_OPTIONS))
        if self._cacheable():       # else numba's NullCache: compiled in each process
            cf._cache = TwinCache(step, FunctionCache(self.fn), f"joints={int(n)}")
        return cf

    def for_count(self, n: int):
        """This step compiled for ``n`` joints (loaded from the on-disk cache when it is there):
        the kernel with every bus array's joint axis pinned to ``n``, so that ``n`` is a constant
        in it (:mod:`fitsmc._per_count`; the simulation loop passes these).  The plain function
        under ``NUMBA_DISABLE_JIT``; :meth:`compile`'s cfunc for a signature of no block kind."""
        if JIT_DISABLED:
            return self.fn
        n = int(n)
        cf = self._counts.get(n)
        if cf is None:
            cf = self._count_cfunc(n)
            if cf is None:
                return self.compile()
            cf.compile()
            self._counts[n] = cf
        return cf

    def compiled_for(self, n: int) -> bool:
        """Whether this process has compiled (or loaded) :meth:`for_count` ``(n)`` already."""
        return int(n) in self._counts

    def cached_for(self, n: int) -> bool:
        """Whether numba's on-disk cache holds :meth:`for_count` ``(n)`` for the current sources
        (an index read as numba's own load does, no compile); any doubt reads True."""
        try:
            cf = self._count_cfunc(n)
            if cf is None:
                return True
            from numba.core.registry import cpu_target

            return cf._cache._index_key(cf._sig, cpu_target.target_context.codegen()) in \
                cf._cache._cache_file._load_index()
        except Exception:
            return True

    def __get__(self, obj, owner=None):
        if JIT_DISABLED:
            return self.fn
        return self.compile()

    def __call__(self, *args):
        # a Python call runs the compiled cfunc (through ctypes), as numba's CFunc does
        if JIT_DISABLED:
            return self.fn(*args)
        return self.compile()(*args)


def component_of(block):
    """The :class:`LazyComponent` behind ``block``'s ``step`` (the instance's own ``step``, else
    that of the first class in its MRO that defines one, as attribute lookup finds it), or None
    when that step is something else (a cfunc of its own, a plain function)."""
    own = getattr(block, "__dict__", {})
    if "step" in own:
        comp = own["step"]
        return comp if isinstance(comp, LazyComponent) else None
    for klass in type(block).__mro__:
        if "step" in klass.__dict__:
            comp = klass.__dict__["step"]
            return comp if isinstance(comp, LazyComponent) else None
    return None


def block_step(block, n: int):
    """What the simulation loop calls for ``block`` on an ``n``-joint arm: its step compiled for
    ``n`` joints (:meth:`LazyComponent.for_count`), or its ``step`` as it is when that is no
    :class:`LazyComponent` (a plain function read through the instance is unbound again, as a
    cfunc would be under ``NUMBA_DISABLE_JIT``)."""
    import types as _types

    comp = component_of(block)
    if comp is not None:
        return comp.for_count(n)
    step = block.step
    return step.__func__ if isinstance(step, _types.MethodType) else step


def component(signature):
    """Declare a block step function as a lazily compiled, cached ``cfunc`` with ``signature``.

    The function may be a :func:`kernel` of that signature (``component(SIG)(my_step)``).

    Use the result as a class attribute (``step = _my_c``); see :class:`LazyComponent`.
    """

    def wrap(f):
        return LazyComponent(signature, f)

    return wrap

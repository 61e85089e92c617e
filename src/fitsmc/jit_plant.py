"""The plant kernels that a compile child takes off the loop's first compile (:mod:`fitsmc.jit_parallel`).

Two ways, by what the child is given first:

* :data:`DYNAMICS_KEY`: the child compiles and saves the plant's forward dynamics for the loop's
  types (:func:`compile_dynamics`); the loop's compile here waits for it where it reaches that kernel
  (:func:`wait_for_child`, through :data:`fitsmc._jit.BEFORE_COMPILE`) and compiles the late
  kernels (:data:`PLANT_LATE`) meanwhile;
* :data:`PLANT_KEY`: the child compiles and saves the late kernels, and this process the dynamics.

Either way one process writes each cache index (see :mod:`fitsmc.jit_parallel`).
"""

from __future__ import annotations

import os
import time

from . import _jit

#: the longest the loop's compile waits for the child's forward dynamics [s]: the child saves it
#: about 3 s after it starts, on this machine, and this process would compile it in about 2.5 s;
#: a child still at it after this long is stuck or starved, and compiling here is no slower
DYNAMICS_WAIT_S = 10.0
#: how often the wait looks for the child's entry [s]
WAIT_POLL_S = 0.01
#: {id(kernel): (kernel, argument types, child)} this process waits for (:func:`expect_dynamics`)
_WAITS: dict = {}


def expect_dynamics(child) -> None:
    """Until :func:`expect_nothing`, a compile here of the plant's forward dynamics for the
    child's types waits for ``child`` (a :class:`fitsmc.jit_parallel.BlockCompile` given
    :data:`DYNAMICS_KEY`) to save it."""
    from .arm import dynamics as dyn

    _WAITS[id(dyn.forward_dynamics)] = (dyn.forward_dynamics, dynamics_types(), child)
    _jit.BEFORE_COMPILE = wait_for_child


def expect_nothing() -> None:
    _WAITS.clear()
    _jit.BEFORE_COMPILE = None


def _saved(disp, types) -> bool:
    """Whether numba's cache holds ``disp`` compiled for ``types``: its index entry and the data
    file it names (numba writes the index before the data, each by an atomic rename)."""
    try:
        cache = disp._cache
        key = cache._index_key(types, disp.targetctx.codegen())
        name = cache._cache_file._load_index().get(key)
        return name is not None and os.path.exists(cache._cache_file._data_path(name))
    except Exception:       # numba's internals moved: this process compiles it
        return True


def wait_for_child(disp, sig) -> None:
    """``fitsmc._jit.BEFORE_COMPILE`` after :func:`expect_dynamics`: before the plant's forward
    dynamics compiles here for the child's types, wait until the child has saved it (numba then
    loads it instead), has ended, or :data:`DYNAMICS_WAIT_S` have passed (the child is then
    stopped, so that this process alone writes the entry; it also compiles the blocks then).
    The plant's late kernels (:data:`PLANT_LATE`), which the loop reaches next, compile here
    meanwhile (or after, when the child was first)."""
    entry = _WAITS.get(id(disp))
    if entry is None:
        return
    from numba.core import sigutils

    d, types, child = entry
    args, _ = sigutils.normalize_signature(sig)
    if d is not disp or tuple(args) != tuple(types):
        return
    del _WAITS[id(disp)]
    if tuple(types) in d.overloads:
        return          # compiled in this process already (a plant_step call before the run)
    t_end = time.perf_counter() + DYNAMICS_WAIT_S
    late = False
    while not _saved(d, types):
        if child.proc.poll() is not None:
            break
        if not late:
            late = True
            _late_here()
        elif time.perf_counter() > t_end:
            child.cancel()
            break
        else:
            time.sleep(WAIT_POLL_S)
    if not late:
        _late_here()


def _late_here() -> None:
    """The plant's late kernels in this process, saved to its cache as any kernel here; a failure
    only leaves them to the loop's compile, which reaches them next."""
    try:
        compile_late(enable_cache=False)
    except Exception:
        pass


#: the plant step's kernels that its solve reaches last (after the dynamics): this process
#: compiles them while it waits for the child's dynamics (:data:`DYNAMICS_KEY`), or the child
#: compiles and saves them first (:data:`PLANT_KEY`), so that the loop finds them when it gets there
PLANT_LATE = ("_friction_eval", "_factor_solve", "_residual")


PLANT_KEY = "plant:late"
#: the child compiles and saves the plant's forward dynamics (for the loop's types) first
DYNAMICS_KEY = "plant:dynamics"


def dynamics_args() -> tuple:
    """Arguments with the types of the plant's forward-dynamics call (:func:`fitsmc.plant._accel`):
    its model (:func:`fitsmc.plant.kernel_model`), scratch and four joint vectors."""
    import numpy as np

    from . import plant
    from .arm import dynamics as dyn

    n = 2
    eye = np.tile(np.eye(3), (n, 1, 1))
    model = dyn.make_model(np.zeros(n), np.zeros(n), eye, np.zeros((n, 3)), np.eye(3), np.zeros(3), np.ones(n),
                           np.zeros((n, 3)), eye, np.zeros(n), np.array([0.0, 0.0, -9.81]))
    v = np.zeros(n)
    return (plant.kernel_model(model), plant.make_plant_work(n).arm, v, v, v, v)


def dynamics_types() -> tuple:
    import numba

    return tuple(numba.typeof(a) for a in dynamics_args())


def dynamics_types_match(args) -> bool:
    """Whether the loop's arm model (``args[0]``) has the type the child compiles the dynamics for."""
    import numba

    try:
        return numba.typeof(args[0]) == dynamics_types()[0]
    except (IndexError, ValueError, TypeError):
        return False


def compile_dynamics() -> None:
    """The compile child's first task (:data:`DYNAMICS_KEY`): the forward dynamics for
    :func:`dynamics_types`, saved (the kernels below it are not)."""
    from .arm import dynamics as dyn

    d = dyn.forward_dynamics
    d.enable_caching()
    d.compile(dynamics_types())


def plant_late_args() -> dict:
    """Arguments with the types of the plant's: {kernel name: args} for :data:`PLANT_LATE`."""
    import numpy as np

    from . import plant
    from .friction import LuGre

    n = 2
    fr = plant.kernel_model(LuGre(n).model)
    pw = plant.make_plant_work(n)
    v = np.zeros(n)
    dt = 1e-4
    return {"_friction_eval": (fr, pw, v, dt), "_factor_solve": (pw, dt, v, v), "_residual": (pw, v, v, dt, v)}


def plant_types_match(args) -> bool:
    """Whether the loop's friction model and plant scratch (``args[1]``, ``args[2]``) have the types
    the child compiles the plant kernels for."""
    import numba

    fr, pw = plant_late_args()["_friction_eval"][:2]
    try:
        return numba.typeof(args[1]) == numba.typeof(fr) and numba.typeof(args[2]) == numba.typeof(pw)
    except (IndexError, ValueError, TypeError):
        return False


def compile_late(enable_cache: bool = True) -> None:
    """Compile :data:`PLANT_LATE` for the plant's types; ``enable_cache``: save them even where
    kernels are not cached (the compile child)."""
    import numba

    from . import plant

    for name, args in plant_late_args().items():
        d = getattr(plant, name)
        if enable_cache:
            d.enable_caching()
        d.compile(tuple(numba.typeof(a) for a in args))

"""The kernel decorator (fitsmc._jit): kernels compile without numba's CPython wrapper, Python
calls still work through a jitted twin that shares the compiled body (issue 14, first JIT)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from fitsmc._jit import JIT_DISABLED, Kernel, component, kernel
from fitsmc.arm import dynamics as dyn
from fitsmc.loop import run_loop

pytestmark = pytest.mark.skipif(JIT_DISABLED, reason="dispatchers exist only when compiled")


@kernel(refcount=False)
def _axpy(a, x, y, out):
    for i in range(x.shape[0]):
        out[i] = a * x[i] + y[i]
    return x.shape[0]


@kernel(refcount=False)
def _twice(a, x, y, out):
    return _axpy(a, x, y, out) + _axpy(a, out, y, out)


def test_a_kernel_has_no_python_wrapper_and_python_calls_share_its_body():
    x, y, out = np.arange(3.0), np.ones(3), np.zeros(3)
    assert isinstance(_axpy, Kernel) and _axpy.targetoptions["no_cpython_wrapper"]
    assert _twice(2.0, x, y, out) == 6                 # a kernel calling a kernel
    assert np.array_equal(out, 2.0 * (2.0 * x + 1.0) + 1.0)
    assert _axpy(3.0, x, y, out) == 3                  # a Python call
    assert np.array_equal(out, 3.0 * x + 1.0)
    # one compiled body per signature, whether reached from a kernel or from Python; a twin
    # loaded from the on-disk cache carries the kernel's code, so nothing compiles then
    both_loaded = _twice._public().stats.cache_hits and _axpy._public().stats.cache_hits
    assert len(_axpy.signatures) == (0 if both_loaded else 1)
    with pytest.raises(TypeError, match="positional arguments only"):
        _axpy(a=1.0, x=x, y=y, out=out)


def test_entry_points_called_every_run_keep_their_wrapper():
    # a Python call of these would otherwise compile a twin that links (and re-optimises)
    # everything below it
    from fitsmc.plant_mujoco import run_loop_mujoco

    for k in (run_loop, run_loop_mujoco):
        assert not isinstance(k, Kernel) and not k.targetoptions.get("no_cpython_wrapper", False)


def test_the_step_checks_of_every_run_call_no_compiled_dynamics(monkeypatch):
    """The plant's step checks take M from NumPy (fitsmc.arm.numpy_dynamics), so the forward
    dynamics is a kernel without a wrapper: no Python call of it is on a run's path."""
    from fitsmc import plant
    from fitsmc.arm.model import ed7220c
    from fitsmc.arm.stops import end_stops
    from fitsmc.friction import LuGre

    assert isinstance(dyn.forward_dynamics, Kernel)

    def boom(*a):
        raise AssertionError("the compiled forward dynamics was called from Python")

    monkeypatch.setattr(dyn, "forward_dynamics", boom)
    plant._INERTIA_CACHE.clear()
    arm = ed7220c()
    assert plant.max_step(arm, LuGre(arm.n)) > 0
    assert plant.stop_step(arm, end_stops(arm)) > 0


def test_a_kernel_pickles_and_stays_callable():
    k = pickle.loads(pickle.dumps(_axpy))
    out = np.zeros(2)
    assert k(1.0, np.ones(2), np.ones(2), out) == 2 and np.array_equal(out, [2.0, 2.0])


def test_a_kernel_as_a_block_cfunc_compiles_its_own_source():
    from fitsmc.blocks import ACTUATOR_SIG
    from fitsmc.sensors import ideal_actuator

    lc = component(ACTUATOR_SIG)(ideal_actuator)
    assert lc.fn is ideal_actuator.py_func
    tau = np.zeros(2)
    assert lc(np.zeros(0), np.zeros(0), 0.0, np.array([1.0, -2.0]), tau) == 0
    assert np.array_equal(tau, [1.0, -2.0])


@kernel(inline="always", refcount=False)
def _inlined(x):
    return x[0] + 1.0


@kernel(refcount=False)
def _uses_inlined(x):
    return _inlined(x) * 2.0


def test_ir_inlined_kernels_are_plain_dispatchers_callable_from_python():
    assert not isinstance(_inlined, Kernel)
    x = np.array([1.5])
    assert _inlined(x) == 2.5 and _uses_inlined(x) == 5.0


_TWIN_MODULE = '''
from fitsmc._jit import kernel

@kernel(refcount=False)
def first(x):
    return x[0] + {k}.0

@kernel(refcount=False)
def second(x):
    return x[0] * 2.0
'''

_TWIN_CALLER = '''
import numpy as np, twinmod
print(twinmod.first(np.array([1.0])), twinmod.second(np.array([1.0])))
'''


def _twin_process(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    # the twins' cache lives beside fitsmc/_jit.py (their source): a cache dir of the test's own
    env = dict(os.environ, NUMBA_DEBUG_CACHE="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), src]))
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", _TWIN_CALLER], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    saved = [ln for ln in lines if "data saved" in ln and "locals.call" in ln]
    loaded = [ln for ln in lines if "data loaded" in ln and "locals.call" in ln]
    return lines[-1], saved, loaded


def test_a_kernels_python_twin_is_cached_across_processes(tmp_path):
    """A Python call of a kernel goes through a twin; numba keyed its cache entry on the closed-
    over dispatcher's per-process uuid, so every process compiled it again and added one more
    data file.  Now a second process loads both twins, and an edit of the kernels' file
    compiles them afresh (the key holds the kernel's source stamp)."""
    import os
    import time

    mod = tmp_path / "twinmod.py"
    mod.write_text(_TWIN_MODULE.format(k=1))
    value, saved, _ = _twin_process(tmp_path)
    assert value == "2.0 2.0" and len(saved) == 2
    # one index per kernel: the two twins never share an index file
    assert len({ln.split("'")[1].rsplit(".", 2)[0] for ln in saved}) == 2
    value, saved, loaded = _twin_process(tmp_path)
    assert value == "2.0 2.0" and saved == [] and len(loaded) == 2
    files = sorted(p.name for p in (tmp_path / "cache").rglob("*locals.call*.nbc"))
    assert len(files) == 2, files
    # an edited kernel file (another size and mtime) is a new key: the twin compiles the new code
    mod.write_text(_TWIN_MODULE.format(k=10))
    st = mod.stat()
    os.utime(mod, (st.st_atime, max(st.st_mtime, time.time()) + 2))
    value, saved, _ = _twin_process(tmp_path)
    assert value == "11.0 2.0" and len(saved) == 2


def _make_adder(c):
    @kernel(refcount=False)
    def add(x):
        return x[0] + c

    return add


@kernel(refcount=False)
def _redefined(x):
    return x[0] + 1.0


_first_redefined = _redefined


@kernel(refcount=False)
def _redefined(x):  # noqa: F811 -- a second kernel of the same module and qualname
    return x[0] * 3.0


def test_kernels_of_one_name_never_load_each_others_twin():
    """Kernels of one module and qualname (a factory's closures, a redefinition) are different
    code: keyed on module, qualname and file alone, the second's twin loaded the first's."""
    x = np.array([1.0])
    assert (_make_adder(1.0)(x), _make_adder(2.0)(x)) == (2.0, 3.0)
    assert (_first_redefined(x), _redefined(x)) == (2.0, 3.0)


_EDIT_CALLER = '''
import os, numpy as np, twinmod
from pathlib import Path
p = Path(twinmod.__file__)
p.write_text(p.read_text().replace("{k}.0", "{k2}.0"))          # same size, new mtime
st = p.stat()
os.utime(p, (st.st_atime, st.st_mtime + 2))
print(twinmod.first(np.array([1.0])))
'''


def test_a_twin_compiled_after_its_file_was_edited_is_not_filed_under_the_edit(tmp_path):
    """A process that calls a kernel from Python after its file changed compiles the code it
    imported: that twin must not be loaded by a process that imports the edited file."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "twinmod.py").write_text(_TWIN_MODULE.format(k=1))
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=os.pathsep.join([str(tmp_path), src]))
    env.pop("NUMBA_DISABLE_JIT", None)
    outs = []
    for script in (_EDIT_CALLER.format(k=1, k2=7), "import numpy as np, twinmod; print(twinmod.first(np.array([1.0])))"):
        out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, out.stderr
        outs.append(out.stdout.split()[-1])
    assert outs == ["2.0", "8.0"]


def test_a_kernel_declared_uncached_is_not_cached_nor_its_twin():
    from numba.core.caching import NullCache

    def f(x):
        return x[0]

    k = kernel(cache=False)(f)
    assert isinstance(k._cache, NullCache) and isinstance(k._public()._cache, NullCache)
    assert k(np.array([4.0])) == 4.0


def test_a_resolved_entry_is_the_overload_of_the_arguments_and_computes_what_the_dispatcher_does():
    import numba

    from fitsmc._jit import resolved_entry

    @numba.njit
    def axpy(a, x):
        return a * x + 1.0

    assert resolved_entry(axpy) is None               # nothing compiled yet
    x = np.arange(4.0)
    ref = axpy(2.0, x)
    entry = resolved_entry(axpy)
    assert entry is not None
    np.testing.assert_array_equal(entry(2.0, x), ref)
    axpy(2, np.arange(4))                             # a second overload (int64)
    assert resolved_entry(axpy) is None
    # with several overloads, the one of the arguments' types (the loop has one per joint count)
    np.testing.assert_array_equal(resolved_entry(axpy, (2.0, x))(2.0, x), ref)
    assert resolved_entry(axpy, (2, np.arange(4)))(2, np.arange(4)).tolist() == [1, 3, 5, 7]
    assert resolved_entry(axpy, (2.0, np.arange(4.0).reshape(2, 2))) is None     # not compiled
    assert resolved_entry(axpy.py_func) is None       # a plain function (NUMBA_DISABLE_JIT)


def test_the_loops_later_chunks_go_through_the_entry_point(monkeypatch):
    """Every chunk after the first calls the overload the first resolved to, not the dispatcher;
    the run is the one-call run bit for bit (test_simulation's chunk test covers the rest)."""
    import math

    import fitsmc.simulation as S
    from fitsmc.bench_scenarios import kernel_scenario

    calls = {"dispatcher": 0, "entry": 0}
    real = S.resolved_entry

    def disp(*a):
        calls["dispatcher"] += 1
        return run_loop(*a)

    def resolved(d, args=None):
        e = real(run_loop, args)
        assert e is not None

        def counted(*a):
            calls["entry"] += 1
            return e(*a)
        return counted

    arm, fr, kw = kernel_scenario(t_final=0.01)
    one = S.simulate(arm, fr, chunk_wall_time=math.inf, **kw)
    # the loop of another joint count too (one overload per count): still the entry point
    from fitsmc import ed7220c
    from fitsmc.controller import PID
    from fitsmc.friction import LuGre
    from fitsmc.reference import Step

    a2 = ed7220c(joints=2)
    S.simulate(a2, LuGre(2), t_final=0.002, dt_plant=1e-4, reference=Step(2, 0.0, 0.1),
               controller=PID(a2, kp=10.0, ki=0.0, kd=1.0))
    assert len(run_loop.overloads) >= 2
    monkeypatch.setattr(S, "run_loop", disp)
    monkeypatch.setattr(S, "resolved_entry", resolved)
    chunked = S.simulate(arm, fr, chunk_wall_time=1e-12, **kw)
    assert calls["dispatcher"] == 1 and calls["entry"] == chunked.meta["kernel_calls"] - 1 > 10
    for k in ("q", "qd", "z", "tau"):
        np.testing.assert_array_equal(getattr(one, k), getattr(chunked, k))

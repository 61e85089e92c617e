"""The collector while numba compiles (fitsmc._jit.COMPILE_GC, issue 14's first JIT): a higher
generation-0 threshold from the first compiler-lock acquisition to the last release, and the
user's thresholds back afterwards, whatever happened in between."""

from __future__ import annotations

import gc
import threading

import numba
import pytest
from numba.core import types
from numba.extending import intrinsic

from fitsmc._jit import COMPILE_GC, COMPILE_GC_THRESHOLD, JIT_DISABLED, _CompileGC

pytestmark = pytest.mark.skipif(JIT_DISABLED, reason="numba compiles nothing under NUMBA_DISABLE_JIT")


@pytest.fixture
def thresholds():
    before = gc.get_threshold()
    yield before
    gc.set_threshold(*before)


def _recording_intrinsic(seen):
    # its typing runs inside numba's compile: it sees the collector as the compile does
    @intrinsic
    def probe(typingctx, x):
        seen.append(gc.get_threshold())

        def codegen(context, builder, sig, args):
            return args[0]
        return types.float64(types.float64), codegen
    return probe


def _probed_function(seen, fails):
    probe = _recording_intrinsic(seen)
    if fails:
        @numba.njit(cache=False)
        def f(x):
            y = probe(x)
            return y + "a"                           # a typing error, after the probe
    else:
        @numba.njit(cache=False)
        def f(x):
            return probe(x) + 1.0
    return f


@pytest.mark.parametrize("fails", [False, True], ids=["compiles", "typing-error"])
def test_a_real_compile_runs_at_the_raised_threshold_and_restores_the_users(thresholds, fails):
    gc.set_threshold(700, 11, 12)
    seen = []
    f = _probed_function(seen, fails)
    if fails:
        with pytest.raises(numba.core.errors.TypingError):
            f(1.0)
    else:
        assert f(1.0) == 2.0
    assert seen and all(s == (COMPILE_GC_THRESHOLD, 11, 12) for s in seen)
    assert gc.get_threshold() == (700, 11, 12)
    # numba keeps its listeners by event kind (numba.core.event, no public query)
    assert COMPILE_GC in numba.core.event._registered.get("numba:compiler_lock", ())


def test_nested_acquisitions_restore_once_at_the_outermost_end(thresholds):
    gc.set_threshold(700, 10, 10)
    cg = _CompileGC(50_000)
    cg.on_start(None)
    cg.on_start(None)
    assert gc.get_threshold()[0] == 50_000
    cg.on_end(None)
    assert gc.get_threshold()[0] == 50_000          # still inside the outer one
    cg.on_end(None)
    assert gc.get_threshold() == (700, 10, 10)


@pytest.mark.parametrize("user", [(0, 10, 10), (80_000, 10, 10)])
def test_a_threshold_of_zero_or_above_the_compile_threshold_is_left_alone(thresholds, user):
    gc.set_threshold(*user)
    cg = _CompileGC(50_000)
    cg.on_start(None)
    assert gc.get_threshold() == user
    cg.on_end(None)
    assert gc.get_threshold() == user


def test_a_threshold_the_user_changes_during_a_compile_is_kept(thresholds):
    gc.set_threshold(700, 10, 10)
    cg = _CompileGC(50_000)
    cg.on_start(None)
    gc.set_threshold(2_000, 5, 5)                    # e.g. from another thread
    cg.on_end(None)
    assert gc.get_threshold() == (2_000, 5, 5)


def test_concurrent_compiles_restore_after_the_last_one(thresholds):
    gc.set_threshold(700, 10, 10)
    cg = _CompileGC(50_000)
    inside = threading.Barrier(3)
    leave = threading.Event()

    def compile_once():
        cg.on_start(None)
        inside.wait()
        leave.wait()
        cg.on_end(None)

    ts = [threading.Thread(target=compile_once) for _ in range(2)]
    for t in ts:
        t.start()
    inside.wait()
    assert gc.get_threshold()[0] == 50_000
    leave.set()
    for t in ts:
        t.join()
    assert gc.get_threshold() == (700, 10, 10)

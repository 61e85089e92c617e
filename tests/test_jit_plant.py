"""The plant kernels a compile child takes off the loop's first compile (fitsmc.jit_plant): the
loop's compile waits for the child's forward dynamics only for those very types, only while the
child lives and for a bounded time, compiles the late plant kernels meanwhile, and a failure of
any of that only means this process compiles the kernel itself."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from fitsmc import _jit, jit_plant
from fitsmc.arm import dynamics as dyn
from fitsmc.bench_scenarios import kernel_scenario
from fitsmc.plant import kernel_model


class _Proc:
    """A child process that ends after ``ends_after`` polls (None: never)."""

    def __init__(self, ends_after=None):
        self.ends_after = ends_after
        self.polls = 0

    def poll(self):
        self.polls += 1
        return 0 if self.ends_after is not None and self.polls > self.ends_after else None


class _Child:
    def __init__(self, ends_after=None):
        self.keys = [jit_plant.DYNAMICS_KEY]
        self.proc = _Proc(ends_after)
        self.cancelled = False

    def cancel(self):
        self.cancelled = True


@pytest.fixture
def waits(monkeypatch):
    """The wait armed for a fake child, with the cache lookups and the late compile recorded."""
    state = {"saved_after": None, "looks": 0, "late": 0, "late_fails": False}

    def saved(disp, types):
        state["looks"] += 1
        return state["saved_after"] is not None and state["looks"] > state["saved_after"]

    def late(enable_cache=True):
        assert enable_cache is False        # this process saves as its kernels always do
        state["late"] += 1
        if state["late_fails"]:
            raise RuntimeError("no late kernels")

    monkeypatch.setattr(jit_plant, "_saved", saved)
    monkeypatch.setattr(jit_plant, "compile_late", late)
    # as in a process that has not compiled the dynamics (another test may have, in this one)
    monkeypatch.setattr(dyn.forward_dynamics, "overloads", {}, raising=False)
    monkeypatch.setattr(jit_plant, "WAIT_POLL_S", 0.001)
    yield state
    jit_plant.expect_nothing()


def _arm(child):
    jit_plant.expect_dynamics(child)
    return jit_plant.dynamics_types()


def test_it_waits_until_the_child_has_saved_the_dynamics(waits):
    child = _Child()
    types = _arm(child)
    waits["saved_after"] = 3
    jit_plant.wait_for_child(dyn.forward_dynamics, types)
    assert waits["looks"] == 4 and waits["late"] == 1 and not child.cancelled
    # once: a second compile of the dynamics (another caller) does not wait again
    jit_plant.wait_for_child(dyn.forward_dynamics, types)
    assert waits["looks"] == 4


def test_a_child_that_ends_without_it_ends_the_wait(waits):
    child = _Child(ends_after=2)
    jit_plant.wait_for_child(dyn.forward_dynamics, _arm(child))
    assert child.proc.polls == 3 and waits["late"] == 1 and not child.cancelled


def test_a_child_that_takes_too_long_is_stopped(waits, monkeypatch):
    monkeypatch.setattr(jit_plant, "DYNAMICS_WAIT_S", 0.02)
    child = _Child()
    jit_plant.wait_for_child(dyn.forward_dynamics, _arm(child))
    # stopped before this process compiles and saves the entry itself: one writer
    assert child.cancelled and waits["late"] == 1


def test_a_saved_entry_needs_no_wait(waits):
    child = _Child()
    types = _arm(child)
    waits["saved_after"] = 0
    jit_plant.wait_for_child(dyn.forward_dynamics, types)
    assert waits["looks"] == 1 and child.proc.polls == 0 and waits["late"] == 1


def test_only_the_dynamics_for_the_childs_types_wait(waits):
    child = _Child()
    types = _arm(child)
    other = (types[0], types[1]) + (numba.types.Array(numba.float64, 1, "A"),) * 4
    jit_plant.wait_for_child(dyn.forward_dynamics, other)
    jit_plant.wait_for_child(dyn.crba, types)
    assert waits["looks"] == 0 and waits["late"] == 0
    # a numba Signature of the child's types is the same request
    waits["saved_after"] = 0
    jit_plant.wait_for_child(dyn.forward_dynamics, numba.int64(*types))
    assert waits["looks"] == 1


def test_dynamics_compiled_here_already_need_no_wait(waits, monkeypatch):
    child = _Child()
    types = _arm(child)
    monkeypatch.setattr(dyn.forward_dynamics, "overloads", {tuple(types): object()}, raising=False)
    jit_plant.wait_for_child(dyn.forward_dynamics, types)
    assert waits["looks"] == 0 and child.proc.polls == 0 and waits["late"] == 0


def test_a_failing_late_compile_is_left_to_the_loop(waits):
    waits["late_fails"] = True
    waits["saved_after"] = 1
    jit_plant.wait_for_child(dyn.forward_dynamics, _arm(_Child()))     # no exception
    assert waits["late"] == 1


def test_the_wait_is_off_after_the_loop_compile():
    jit_plant.expect_dynamics(_Child())
    assert _jit.BEFORE_COMPILE is jit_plant.wait_for_child
    jit_plant.expect_nothing()
    assert _jit.BEFORE_COMPILE is None and jit_plant._WAITS == {}


def test_a_kernel_compile_asks_the_hook_first(monkeypatch):
    seen = []
    monkeypatch.setattr(_jit, "BEFORE_COMPILE", lambda d, sig: seen.append((d, sig)))

    @_jit.kernel(cache=False)
    def twice(x):
        return 2.0 * x

    sig = (numba.float64,)
    twice.compile(sig)
    assert seen == [(twice, sig)]


def test_the_childs_types_are_the_plants(tmp_path):
    """The arm model of every run has the child's type (kernel_model), and the saved-entry check
    reads numba's own cache: nothing before a compile, the entry after."""
    arm, _fr, _kw = kernel_scenario(t_final=0.002)
    args = (kernel_model(arm.model),)
    assert jit_plant.dynamics_types_match(args)
    assert not jit_plant.dynamics_types_match((np.zeros(3),))
    assert not jit_plant.dynamics_types_match(())
    types = jit_plant.dynamics_types()
    assert types[1] == numba.typeof(dyn.make_work(3))


def test_the_saved_check_reads_numbas_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))

    @_jit.kernel(cache=True)
    def plus_one(x):
        return x + 1.0

    plus_one.enable_caching()
    sig = (numba.float64,)
    assert not jit_plant._saved(plus_one, sig)
    plus_one.compile(sig)
    assert jit_plant._saved(plus_one, sig)
    assert not jit_plant._saved(plus_one, (numba.int64,))
    # a dispatcher without a cache: no way to know, so this process compiles it
    assert jit_plant._saved(object(), sig)

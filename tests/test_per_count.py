"""Block steps compiled for one joint count (fitsmc._per_count, LazyComponent.for_count).

The oracle is the block's step compiled for any count (``LazyComponent.compile``, what the loop
called before): the same kernel, so every output must be bitwise the same.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from fitsmc import _jit
from fitsmc import _per_count as pc
from fitsmc.blocks import (ACTUATOR_SIG, BLOCK_ORDER, CONTROLLER_SIG, ESTIMATOR_SIG, N_TRUTH, OBSERVER_SIG,
                           OTHER_JOINTS, REFERENCE_SIG, SENSOR_SIG, error_text)

from helpers import GAIN_ACTUATOR_BLOCK
from test_layout import all_blocks

pytestmark = pytest.mark.skipif(_jit.JIT_DISABLED, reason="per-count cfuncs are compiled code")


# one caller per block kind: a cfunc is called from compiled code, as the loop calls it
@numba.njit
def _call_reference(f, p, s, t, a):
    return f(p, t, a[0])


@numba.njit
def _call_sensor(f, p, s, t, a):
    return f(p, s, t, a[0], a[1])


@numba.njit
def _call_observer(f, p, s, t, a):
    return f(p, s, t, a[0], a[1], a[2])


@numba.njit
def _call_estimator(f, p, s, t, a):
    return f(p, s, t, a[0], a[1], a[2], a[3], a[4])


@numba.njit
def _call_controller(f, p, s, t, a):
    return f(p, s, t, a[0], a[1], a[2], a[3], a[4], a[5], a[6])


@numba.njit
def _call_actuator(f, p, s, t, a):
    return f(p, s, t, a[0], a[1])


_CALL = {"reference": _call_reference, "sensor": _call_sensor, "observer": _call_observer,
         "estimator": _call_estimator, "controller": _call_controller, "actuator": _call_actuator}


def _bus_arrays(kind, n, k_sig, rng, extra=0):
    """The bus arrays of a ``kind`` step, in its signature's order (``extra`` more joints)."""
    m = n + extra
    truth = rng.normal(size=(N_TRUTH, m))
    ref = rng.normal(size=(3, m))
    obs = rng.normal(size=(2, m))
    q = rng.normal(size=m) * 0.3
    return {"reference": (ref,),
            "sensor": (truth, np.zeros(m)),
            "observer": (q, truth, obs),
            "estimator": (q, obs, rng.normal(size=m), truth, np.zeros(m)),
            "controller": (q, obs, ref, rng.normal(size=m), np.zeros(m), np.zeros(m), np.zeros((max(k_sig, 1), m))),
            "actuator": (rng.normal(size=m) * 5.0, np.zeros(m))}[kind]


def _run(step, block, n, seed, extra=0, t=0.013):
    """Two updates of ``step`` for the ``n``-joint ``block`` on random bus arrays of ``n + extra``
    joints, so that a step's state (integrals, filters, delays) is read back too: (codes, state,
    arrays)."""
    rng = np.random.default_rng(seed)
    p = np.ascontiguousarray(block.params(), dtype=np.float64)
    s = np.ascontiguousarray(block.initial_state(np.zeros(n), 0.0), dtype=np.float64)
    arrays = _bus_arrays(block.kind, n, len(block.signal_names), rng, extra)
    codes = [int(_CALL[block.kind](step, p, s, t + 1e-3 * k, arrays)) for k in range(2)]
    return codes, s, arrays


@pytest.mark.parametrize("n", [1, 3])
def test_every_block_step_for_its_count_is_bitwise_the_step_for_any_count(n):
    seen = set()
    for block in all_blocks(n):
        comp = _jit.component_of(block)
        assert comp is not None, block
        seen.add(block.kind)
        general, pinned = comp.compile(), comp.for_count(n)
        assert pinned is not general and comp.compiled_for(n)
        want = _run(general, block, n, seed=n)
        got = _run(pinned, block, n, seed=n)
        assert got[0] == want[0], (block.kind, block.name)
        np.testing.assert_array_equal(got[1], want[1], err_msg=f"{block.kind} {block.name}: state")
        for a, b in zip(got[2], want[2]):
            np.testing.assert_array_equal(a, b, err_msg=f"{block.kind} {block.name}: bus")
    assert seen == set(BLOCK_ORDER)


@pytest.mark.parametrize("extra", [1, -1])
def test_a_step_for_one_count_refuses_arrays_of_another_and_writes_nothing(extra):
    """Its code then reads and writes nothing: the arrays would be walked with the wrong bounds."""
    n = 3
    for block in all_blocks(n):
        comp = _jit.component_of(block)
        codes, state, arrays = _run(comp.for_count(n), block, n, seed=5, extra=extra)
        assert codes == [OTHER_JOINTS, OTHER_JOINTS], (block.kind, block.name, codes)
        fresh = np.ascontiguousarray(block.initial_state(np.zeros(n), 0.0), dtype=np.float64)
        np.testing.assert_array_equal(state, fresh)
        rng = np.random.default_rng(5)
        for a, b in zip(arrays, _bus_arrays(block.kind, n, len(block.signal_names), rng, extra)):
            np.testing.assert_array_equal(a, b, err_msg=f"{block.kind} {block.name}: written")


@pytest.mark.parametrize("model_n", [2, 4])
def test_a_controller_refuses_a_nominal_model_of_another_count(model_n):
    """The controllers pin their nominal model to the bus's count (fitsmc.arm.chain.nominal_model):
    a model of another count is refused, by the step for any count as by the one for three."""
    import fitsmc
    from fitsmc.controller import FITSMC, PD, PID, SMC, ComputedTorque

    arm = fitsmc.ed7220c(joints=model_n)
    for block in (FITSMC(arm), ComputedTorque(arm), PID(arm, 10.0, 1.0, 1.0), SMC(arm), PD(arm)):
        comp = _jit.component_of(block)
        for step in (comp.compile(), comp.for_count(3)):
            rng = np.random.default_rng(0)
            p = np.ascontiguousarray(block.params(), dtype=np.float64)
            s = np.ascontiguousarray(block.initial_state(np.zeros(model_n), 0.0), dtype=np.float64)
            arrays = _bus_arrays("controller", 3, len(block.signal_names), rng)
            assert _call_controller(step, p, s, 0.0, arrays) == OTHER_JOINTS, block.name


def test_the_kernel_refuses_it_without_the_jit_too():
    """The same check in the plain-Python step (NUMBA_DISABLE_JIT), which coverage sees."""
    code = (
        "import numpy as np, fitsmc\n"
        "from fitsmc.controller import FITSMC\n"
        "from fitsmc.controller.fitsmc import fitsmc_step\n"
        "b = FITSMC(fitsmc.ed7220c(joints=2))\n"
        "p = b.params(); s = b.initial_state(np.zeros(2))\n"
        "n = 3\n"
        "print(fitsmc_step(p, s, 0.0, np.zeros(n), np.zeros((2, n)), np.zeros((3, n)), np.zeros(n), np.zeros(n),"
        " np.zeros(n), np.zeros((4, n))))\n")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.strip().splitlines()[-1]) == OTHER_JOINTS


def test_the_code_has_its_words():
    assert "another number of joints" in error_text(object(), OTHER_JOINTS)
    assert error_text(object(), 3) == "code 3"

    class B:
        def error_message(self, code):
            return f"mine {code}"

    assert error_text(B(), 2) == "mine 2"


def test_every_block_kind_has_a_wrapper_and_nothing_else_has_one():
    for sig in (REFERENCE_SIG, SENSOR_SIG, OBSERVER_SIG, ESTIMATOR_SIG, CONTROLLER_SIG, ACTUATOR_SIG):
        assert pc.wrapper_for(sig) is not None
    assert pc.wrapper_for(numba.int64(numba.float64)) is None
    # a component of another signature is compiled once for every count
    comp = _jit.LazyComponent(numba.int64(numba.float64), lambda x: 0)
    assert comp.for_count(3) is comp.compile()


# ----------------------------------------------------------------------------- the on-disk cache
_CACHE_RUN = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import fitsmc_count_block as mod
comp = mod.Block.__dict__["step"]
before = {n: comp.cached_for(n) for n in (2, 3)}
cf = comp.for_count(3)
import numba
@numba.njit
def call(f, a, b):
    return f(np.zeros(1), np.zeros(1), 0.0, a, b)
a = np.ones(3); b = np.zeros(3)
call(cf, a, b)
print(json.dumps({"before": before, "hits": cf.cache_hits, "after": comp.cached_for(3), "out": b.tolist()}))
"""

def _cache_run(tmp_path, cache):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", _CACHE_RUN, str(tmp_path)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_step_for_one_count_is_cached_for_that_count_alone_and_sees_its_kernels_edits(tmp_path):
    src = tmp_path / "fitsmc_count_block.py"
    src.write_text(GAIN_ACTUATOR_BLOCK.format(gain="2.0"))
    cache = tmp_path / "cache"
    first = _cache_run(tmp_path, cache)
    assert first["before"] == {"2": False, "3": False}
    assert first["hits"] == 0 and first["after"] is True and first["out"] == [2.0] * 3
    second = _cache_run(tmp_path, cache)
    # loaded, and only for the count it was compiled for
    assert second["before"] == {"2": False, "3": True}
    assert second["hits"] == 1 and second["out"] == [2.0] * 3
    # one index per (block, count), named after both
    names = sorted(p.name for p in cache.rglob("*.nbi"))
    assert any("joints3" in nm and "gain_actuator" in nm for nm in names), names
    # an edit of the kernel's file: not the stale entry
    src.write_text(GAIN_ACTUATOR_BLOCK.format(gain="10.0") + "\n# edited\n")
    third = _cache_run(tmp_path, cache)
    assert third["before"]["3"] is False and third["hits"] == 0 and third["out"] == [10.0] * 3


# ----------------------------------------------------------------------------- warmup's split
class _FakeStep:
    """A component whose compiles are recorded: by this process (``for_count``) or by the child
    (keys the fake child has 'saved')."""

    def __init__(self, name, saved, log):
        self.key, self.__name__, self._saved, self._log = f"m:{name}:sig", name, saved, log
        self._here = set()

    def key_for(self, n):
        return f"{self.key}{_jit.COUNT_MARK}{n}"

    def compiled_for(self, n):
        return n in self._here

    def cached_for(self, n):
        return self.key_for(n) in self._saved or n in self._here

    def for_count(self, n):
        if not self.cached_for(n):
            self._log.append(self.key_for(n))      # compiled here
        self._here.add(n)
        return self


@pytest.mark.parametrize("child", [True, False, "fails"])
def test_warmup_splits_the_steps_with_its_child_and_ends_with_all_of_them(monkeypatch, child):
    from fitsmc import jit_parallel, warmup as wu

    saved, log = set(), []
    comps = [_FakeStep(f"s{k}", saved, log) for k in range(4)]
    started = []

    class Child:
        def __init__(self, keys):
            started.append(list(keys))
            if child != "fails":
                saved.update(keys[:3])      # it has saved three steps when the parent looks

        def join(self, timeout=None):
            if child == "fails":            # it saved nothing and exits 1
                return False
            saved.update(started[0])        # and the rest by the time it ends
            return True

        def cancel(self):
            pass

    monkeypatch.setattr(wu, "components", lambda: comps)
    monkeypatch.setattr(wu, "WARM_JOINTS", (1, 2))
    monkeypatch.setattr(wu, "_child_allowed", lambda: bool(child))
    monkeypatch.setattr(jit_parallel, "BlockCompile", Child)
    rep = wu.warmup()
    keys = [c.key_for(n) for c in comps for n in (1, 2)]
    assert all(c.compiled_for(n) for c in comps for n in (1, 2))
    if child == "fails":
        # this process compiled every step itself, each once
        assert started == [keys] and log == keys[::-1] and rep["child_steps"] == 0
    elif child:
        assert started == [keys]
        # this process took the steps from the end until the first the child had saved, each once
        assert log == keys[3:][::-1]
        assert rep["child_steps"] == 3
    else:
        assert started == [] and log == keys[::-1] and rep["child_steps"] == 0
    assert rep["blocks"] == 4 and rep["steps"] == 8


# ----------------------------------------------------------------------------- which step runs
def _tripled(p, st, t, tau_cmd, tau):
    for i in range(tau.shape[0]):
        tau[i] = 3.0 * tau_cmd[i]
    return 0


def test_a_step_set_on_the_instance_is_the_one_the_loop_calls():
    """Attribute lookup finds an instance's own ``step`` before its class's: so does the loop
    (a cfunc of its own as it is, a LazyComponent compiled for the run's count)."""
    import fitsmc
    from fitsmc.sensors import IdealActuator
    from fitsmc.simulation import simulate

    own_cfunc = numba.cfunc(ACTUATOR_SIG)(_tripled)
    a = IdealActuator(2)
    a.step = own_cfunc
    assert _jit.component_of(a) is None and _jit.block_step(a, 2) is own_cfunc
    lazy = _jit.LazyComponent(ACTUATOR_SIG, _tripled)
    b = IdealActuator(2)
    b.step = lazy
    assert _jit.component_of(b) is lazy and _jit.block_step(b, 2) is lazy.for_count(2)
    # and a run with it applies three times the command
    arm = fitsmc.ed7220c(joints=2)
    from fitsmc.controller import PD
    from fitsmc.friction import LuGre
    from fitsmc.reference import Step

    res = simulate(arm, LuGre(2), reference=Step(2, 0.0, 0.1), controller=PD(arm), actuator=b, t_final=2e-3,
                   dt_plant=1e-3)
    cmd = res.signals["tau_command"]
    assert res.status == "ok" and np.any(cmd != 0.0)
    np.testing.assert_array_equal(res.tau, 3.0 * cmd)


_NO_FILE_BLOCK = r"""
import numpy as np, fitsmc
from fitsmc._jit import component
from fitsmc.blocks import ACTUATOR_SIG
from fitsmc.controller import PD
from fitsmc.friction import LuGre
from fitsmc.reference import Step
from fitsmc.sensors import IdealActuator
from fitsmc.simulation import simulate

def half(p, st, t, tau_cmd, tau):
    for i in range(tau.shape[0]):
        tau[i] = 0.5 * tau_cmd[i]
    return 0

class Half(IdealActuator):
    step = component(ACTUATOR_SIG)(half)

arm = fitsmc.ed7220c(joints=3)
r = simulate(arm, LuGre(3), reference=Step(3, 0.0, 0.1), controller=PD(arm), actuator=Half(3), t_final=2e-3,
             dt_plant=1e-3)
comp = Half.__dict__["step"]
print(r.status, bool(np.all(r.tau == 0.5 * r.signals["tau_command"])), comp.cached_for(3), comp.compile() is not None)
"""


def test_a_block_whose_source_is_no_file_runs_uncached():
    """``python -c`` (or exec'd code): numba has no file to cache the step beside, and its
    ``cache=True`` raised a RuntimeError from deep inside the first run; the step now compiles
    in the process, for any count and for the run's."""
    out = subprocess.run([sys.executable, "-c", _NO_FILE_BLOCK], capture_output=True, text=True, timeout=300,
                         env={k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"})
    assert out.returncode == 0, out.stderr[-3000:]
    # cached_for reads True in doubt (no compile child is started for it)
    assert out.stdout.split() == ["ok", "True", "True", "True"]

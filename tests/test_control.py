"""fitsmc.control: the one control update shared by the simulation loop and deployment.

Checks: the wiring and order of Fig. 2 with stub blocks whose outputs depend on their inputs;
a failing block stops the update and names itself; the jitted update equals its plain-Python
twin (``tests/reference/control_ref.py``) on the paper's blocks; the loop and the deployment
step both call it.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import fitsmc
from fitsmc import control, deploy, loop
from fitsmc._jit import JIT_DISABLED, kernel
from fitsmc.control import NO_INLINE, Bus, control_update, inline_codes, make_bus

try:
    from reference.control_ref import control_update_ref
except ImportError:  # tests/ importable as a package
    from tests.reference.control_ref import control_update_ref

N = 3


# stub blocks: each output is a distinct function of the inputs it must read, so a wrong order or
# a wrong wire changes the numbers
@kernel
def _ref(p, t, ref):
    for i in range(ref.shape[1]):
        ref[0, i] = t + i
        ref[1, i] = 0.0
        ref[2, i] = 0.0
    return 0


@kernel
def _sen(p, s, t, truth, q_meas):
    for i in range(q_meas.shape[0]):
        q_meas[i] = truth[0, i] + 0.5
    return 0


@kernel
def _obs(p, s, t, q_meas, truth, obs):
    for i in range(q_meas.shape[0]):
        obs[0, i] = 2.0 * q_meas[i]
        obs[1, i] = -q_meas[i]
    return 0


@kernel
def _est(p, s, t, q_meas, obs, fb, truth, tf_hat):
    for i in range(q_meas.shape[0]):
        tf_hat[i] = obs[0, i] + 10.0 * fb[i]
    if p[0] > 0.0 and t >= p[0]:
        return 5
    return 0


@kernel
def _ctl(p, s, t, q_meas, obs, ref, tf_hat, tau, fb_new, sig):
    for i in range(q_meas.shape[0]):
        tau[i] = ref[0, i] - obs[0, i] + tf_hat[i]
        fb_new[i] = obs[1, i]
        sig[0, i] = tau[i]
    return 0


@kernel
def _act(p, s, t, tau_cmd, tau):
    for i in range(tau.shape[0]):
        tau[i] = 3.0 * tau_cmd[i]
    return 0


STEPS = (_ref, _sen, _obs, _est, _ctl, _act)


def _args(fail_at=0.0):
    params = tuple(np.zeros(1) for _ in range(6))
    params[3][0] = fail_at
    states = tuple(np.zeros(1) for _ in range(6))
    return params, states


def _expected(t, q, fb):
    q_meas = q + 0.5
    obs0, obs1 = 2.0 * q_meas, -q_meas
    tf_hat = obs0 + 10.0 * fb
    tau_cmd = (t + np.arange(N)) - obs0 + tf_hat
    return q_meas, obs0, tf_hat, tau_cmd, 3.0 * tau_cmd, obs1


def test_blocks_run_in_fig2_order_and_feedback_lags_one_update():
    bus = make_bus(N, 1)
    params, states = _args()
    fb = np.zeros(N)
    for t, q in ((0.0, np.array([0.1, 0.2, 0.3])), (1e-3, np.array([-1.0, 0.0, 2.0]))):
        bus.truth[0] = q
        assert control_update(t, STEPS, params, states, bus, NO_INLINE) == (-1, 0)
        q_meas, obs0, tf_hat, tau_cmd, tau, fb_next = _expected(t, q, fb)
        np.testing.assert_array_equal(bus.q_meas, q_meas)
        np.testing.assert_array_equal(bus.obs[0], obs0)
        np.testing.assert_array_equal(bus.tf_hat, tf_hat)     # read the *previous* update's feedback
        np.testing.assert_array_equal(bus.tau_cmd, tau_cmd)
        np.testing.assert_array_equal(bus.tau, tau)
        np.testing.assert_array_equal(bus.sig[0], tau_cmd)
        np.testing.assert_array_equal(bus.fb, fb_next)        # advanced after the actuator
        fb = fb_next


def test_a_failing_block_stops_the_update_and_names_itself():
    bus = make_bus(N, 1)
    params, states = _args(fail_at=1.0)
    bus.truth[0] = 1.0
    assert control_update(0.0, STEPS, params, states, bus, NO_INLINE) == (-1, 0)
    tau, fb = bus.tau.copy(), bus.fb.copy()
    bus.tau_cmd[:] = -7.0
    assert control_update(2.0, STEPS, params, states, bus, NO_INLINE) == (3, 5)   # estimator, its code
    np.testing.assert_array_equal(bus.tau_cmd, -7.0)                  # the controller did not run
    np.testing.assert_array_equal(bus.tau, tau)                       # nor the actuator
    np.testing.assert_array_equal(bus.fb, fb)                         # feedback not advanced


def test_jitted_update_equals_plain_python_twin_on_the_paper_blocks():
    from fitsmc.controller import FITSMC
    from fitsmc.estimator import LuGreObserver
    from fitsmc.friction import LuGre
    from fitsmc.observer import RED, TrueState
    from fitsmc.reference import Quintic
    from fitsmc.sensors import IdealActuator, IdealEncoder, ideal_actuator, ideal_encoder

    arm = fitsmc.ed7220c(joints=4)
    blocks = (Quintic(4, 0.0, [1.0, -1.0, 0.5, 1.0], duration=0.05), IdealEncoder(4), RED(4), LuGreObserver(LuGre(4)),
              FITSMC(arm), IdealActuator(4))
    # the jitted update through the blocks' cfuncs (as the loop calls them); the twin through
    # their njit kernels (as deployment does) or plain functions under NUMBA_DISABLE_JIT
    cfuncs = tuple(b.step for b in blocks)
    kernels = (blocks[0].kernel, ideal_encoder, blocks[2].kernel, blocks[3].kernel, blocks[4].kernel, ideal_actuator)
    rng = np.random.default_rng(0)
    q0 = rng.uniform(-0.5, 0.5, 4)
    truths = [rng.uniform(-1.0, 1.0, (5, 4)) for _ in range(20)]
    runs = []
    # the jitted update with the built-in ideal blocks inline (as the loop runs them) and with
    # every block through its pointer, then the twin
    inline = inline_codes(blocks)
    assert inline.tolist() == [0, 1, 0, 0, 0, 1]
    for fn, steps, codes in ((control_update, cfuncs, inline), (control_update, cfuncs, NO_INLINE),
                             (lambda t, st, p, s, bus, _c: control_update_ref(t, st, p, s, bus), kernels, None)):
        params = tuple(np.ascontiguousarray(b.params(), dtype=float) for b in blocks)
        states = tuple(np.ascontiguousarray(b.initial_state(q0.copy(), 0.0), dtype=float) for b in blocks)
        bus = make_bus(4, len(blocks[4].signal_names))
        out = []
        for k, truth in enumerate(truths):
            bus.truth[:] = truth
            assert tuple(fn(k * 1e-3, steps, params, states, bus, codes)) == (-1, 0)
            out.append(np.concatenate([np.ravel(a) for a in bus] + list(states)))
        runs.append(np.array(out))
    assert np.all(np.isfinite(runs[0]))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_the_loop_and_the_deployment_step_call_the_one_update():
    # the chain is written once: neither caller calls a block step itself
    assert loop.control_update is control.control_update and deploy.control_update is control.control_update
    for src in (inspect.getsource(loop.run_loop), inspect.getsource(deploy._make_step)):
        assert "control_update(" in src
        assert not any(f"{x}(" in src for x in ("sen_f", "obs_f", "est_f", "ctl_f", "act_f", "obs_k", "ctl_k", "ref_k"))
    # the one exception: the loop evaluates the (stateless) reference at its log instants between
    # control updates and at t_final, so logged tracking errors are against the trajectory; each
    # such call writes the log's reference row just before _log_sample
    src = inspect.getsource(loop.run_loop)
    calls = [ln.strip() for ln in src.splitlines() if "ref_f(" in ln and "=" not in ln.split("ref_f(")[0]]
    assert calls and all(c == "ref_f(ref_p, t0 + step * dt, bus.ref)" for c in calls), calls
    assert "ref_f(" not in inspect.getsource(deploy._make_step)


def test_bus_fields_name_their_writer():
    assert Bus._fields == ("ref", "truth", "q_meas", "obs", "tf_hat", "tau_cmd", "fb_new", "sig", "tau", "fb",
                           "friction")
    bus = make_bus(5, 0)
    assert bus.obs.shape == (2, 5) and bus.sig.shape == (1, 5) and bus.truth.shape == (5, 5)


def test_inline_codes_name_the_built_in_steps_only():
    # a block is run inline only when its class's step was declared from that very kernel: a
    # subclass inherits it, a subclass with a step of its own is called through its pointer
    from fitsmc._jit import component
    from fitsmc.blocks import SENSOR_SIG
    from fitsmc.controller import FITSMC
    from fitsmc.estimator import IdealCompensation, NoCompensation
    from fitsmc.observer import RED, TrueState
    from fitsmc.reference import Quintic, Step
    from fitsmc.sensors import Encoder, IdealActuator, IdealEncoder, ideal_encoder

    class Inherits(IdealEncoder):
        pass

    def own(p, st, t, truth, q_meas):
        return ideal_encoder(p, st, t, truth, q_meas)

    class OwnStep(IdealEncoder):
        step = component(SENSOR_SIG)(own)

    class SameKernel(IdealEncoder):     # a component of the very kernel is that kernel
        step = component(SENSOR_SIG)(ideal_encoder.py_func)

    arm = fitsmc.ed7220c(joints=2)
    ctl = FITSMC(arm)
    assert inline_codes([Step(2, 0, 1), IdealEncoder(2), TrueState(2), NoCompensation(2), ctl,
                         IdealActuator(2)]).tolist() == [1, 1, 1, 1, 0, 1]
    assert inline_codes([Step(2, 0, 1), Inherits(2), TrueState(2), IdealCompensation(2), ctl,
                         IdealActuator(2)]).tolist() == [1, 1, 1, 2, 0, 1]
    assert inline_codes([Quintic(2, 0, 1, duration=1.0), OwnStep(2), RED(2), NoCompensation(2), ctl,
                         IdealActuator(2)]).tolist() == [0, 0, 0, 1, 0, 1]
    assert inline_codes([Step(2, 0, 1), Encoder(2, counts_per_rev=4096), RED(2), NoCompensation(2), ctl,
                         IdealActuator(2)])[1] == 0
    assert inline_codes([Step(2, 0, 1), SameKernel(2), RED(2), NoCompensation(2), ctl, IdealActuator(2)])[1] == 1
    # every inline kernel is the declared step of a registered block of its kind
    from fitsmc.blocks import registrations

    for kind, kerns in control.INLINE.items():
        for kern in kerns:
            assert any(getattr(inspect.getattr_static(r.cls, "step"), "fn", None) is kern.py_func
                       for r in registrations(kind)), (kind, kern)


_INLINE_CALLER = '''
import sys, numpy as np
from fitsmc import control, sensors
a = (np.zeros(0), np.zeros(0), 0.0, np.array([1.0, -2.0]), np.zeros(2))
k = sensors.ideal_actuator if sys.argv[1] == "kernel" else control._ideal_actuator
print(k(*a), a[4].tolist())
'''


@pytest.mark.skipif(JIT_DISABLED, reason="dispatchers exist only when compiled")
def test_an_inlined_copy_of_a_kernel_never_loads_the_kernels_cache_entry(tmp_path):
    """numba's cache key has no compile options: the IR-inlined copy of a block's kernel (the same
    Python function, with a CPython wrapper) read the kernel's wrapper-less entry and a Python
    call of it crashed the process."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    env.pop("NUMBA_DISABLE_JIT", None)
    for which in ("kernel", "inline"):
        out = subprocess.run([sys.executable, "-c", _INLINE_CALLER, which], env=env, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0 and out.stdout.split("\n")[0] == "0 [1.0, -2.0]", (which, out.returncode, out.stderr)


def _truth_spy(reads_truth):
    """An encoder that reads q from the truth and returns 7 when the truth is not as a run with
    (``reads_truth``: every row finite) or without a block reading the friction internals (q,
    qd, z finite, dz/dt and T_F NaN) must give it."""
    from fitsmc._jit import component
    from fitsmc.blocks import SENSOR_SIG
    from fitsmc.sensors import IdealEncoder

    def spy_all(p, st, t, truth, q_meas):
        for i in range(q_meas.shape[0]):
            q_meas[i] = truth[0, i]
            for r in range(truth.shape[0]):
                if not np.isfinite(truth[r, i]):
                    return 7
        return 0

    def spy_state(p, st, t, truth, q_meas):
        for i in range(q_meas.shape[0]):
            q_meas[i] = truth[0, i]
            for r in range(3):
                if not np.isfinite(truth[r, i]):
                    return 7
            for r in range(3, truth.shape[0]):
                if not np.isnan(truth[r, i]):
                    return 7
        return 0

    class Spy(IdealEncoder):
        step = component(SENSOR_SIG)(spy_all if reads_truth else spy_state)

    Spy.reads_truth = reads_truth
    return Spy


@pytest.mark.parametrize("reads_truth", [False, True])
@pytest.mark.parametrize("observer", ["red", "true_state"])
def test_plant_internals_are_sampled_only_for_a_run_whose_blocks_read_them(reads_truth, observer):
    # without a block reading them (Block.truth_rows) the truth rows dz/dt and T_F are NaN at every
    # update (not sampled); with one they are the plant's, finite, at every update (as q, qd, z
    # always are); RED and the true-state observer (truth_rows = 2) read neither
    from fitsmc.controller import FITSMC
    from fitsmc.friction import LuGre
    from fitsmc.observer import RED, TrueState
    from fitsmc.reference import Step
    from fitsmc.simulation import simulate

    arm = fitsmc.ed7220c(joints=2)
    spy = _truth_spy(reads_truth)(2)
    res = simulate(arm, LuGre(2), reference=Step(2, 0.0, [0.2, -0.1]), controller=FITSMC(arm, feedback="none"),
                   sensor=spy, observer=RED(2) if observer == "red" else TrueState(2), t_final=0.02, dt_plant=1e-4, control_period=1e-3, log_period=1e-3)
    assert res.status == "ok", res.message
    assert res.meta["reads_truth"] == (["sensor"] if reads_truth else []) + ([] if observer == "red" else ["observer"])
    # (the final sample is the state after the last update, q_meas that of the last update)
    assert np.array_equal(res.q_meas[:-1], res.q[:-1])

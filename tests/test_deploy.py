"""Deployment API: same torques as the simulation loop from the same measurements."""

import numpy as np
import pytest

import fitsmc
from fitsmc._jit import component, kernel
from fitsmc.blocks import CONTROLLER_SIG, Block
from fitsmc.controller import FITSMC, PID, SMC
from fitsmc.deploy import DeployedController
from fitsmc.estimator import IdealCompensation, LuGreObserver, NNCompensation
from fitsmc.friction import LuGre
from fitsmc.observer import RED, BackwardDifference, Levant, TrueState
from fitsmc.reference import Quintic, Step
from fitsmc.simulation import simulate


@pytest.fixture(scope="module")
def stack():
    arm = fitsmc.ed7220c(joints=5)
    fr = LuGre(5)
    blocks = dict(reference=Step(5, 0.0, [1.0, -1.0, 1.0, 1.0, 1.0]), controller=FITSMC(arm),
                  observer=RED(5), estimator=LuGreObserver(fr))
    res = simulate(arm, fr, **blocks, t_final=0.02, dt_plant=1e-4, control_period=2e-4, log_period=2e-4)
    return blocks, res


def test_deployed_step_equals_simulation(stack):
    blocks, res = stack
    dc = DeployedController(blocks["controller"], blocks["observer"], blocks["estimator"], blocks["reference"])
    # every logged sample but the last is a control instant; the last is the state after the run
    for k in range(len(res.time) - 1):
        tau = dc.step(res.time[k], res.q_meas[k])
        np.testing.assert_array_equal(tau, res.tau[k])
    np.testing.assert_array_equal(dc.velocity_estimate, res.qd_hat[-2])
    np.testing.assert_array_equal(dc.friction_estimate, res.friction_hat[-2])


def test_deploy_refuses_plant_truth(stack):
    blocks, _ = stack
    with pytest.raises(ValueError, match="reads plant internals"):
        DeployedController(blocks["controller"], TrueState(5))
    with pytest.raises(ValueError, match="reads plant internals"):
        DeployedController(blocks["controller"], RED(5), IdealCompensation(5))


def test_deploy_validates_measurements(stack):
    blocks, _ = stack
    dc = DeployedController(blocks["controller"], RED(5))
    with pytest.raises(ValueError, match="q_measured must have length 5"):
        dc.step(0.0, np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        dc.step(0.0, np.array([0.0, np.nan, 0.0, 0.0, 0.0]))
    tau = dc.step(0.0, [0.0, 0.0, 0.0, 0.0, 0.0])   # lists are accepted; holds q0 by default
    assert tau.shape == (5,) and np.all(np.isfinite(tau))


def _nets(n):
    from fitsmc.estimator import nn as nnm

    rng = np.random.default_rng(0)
    p = rng.uniform(-1.0, 1.0, nnm.packed_size(10))
    p[:2] = [10, 3]
    lay = nnm.packed_layout(10)
    p[lay["x_min"]] = [-3e-3, -10.0, -10.0]
    p[lay["x_max"]] = [3e-3, 10.0, 10.0]
    return [nnm.FrictionNN.from_packed(p)] * n


@pytest.mark.parametrize("stack", ["fitsmc+levant+nn adapting", "smc+backward difference", "pid+red+lugre"])
def test_deployed_step_equals_simulation_for_other_stacks(stack):
    # both run fitsmc.control.control_update; the NN estimator adapts on the controller's
    # feedback of the previous update, so a wrong lag or order would show in tau
    arm = fitsmc.ed7220c(joints=4)
    fr = LuGre(4)
    ref = Quintic(4, 0.0, [1.0, -1.0, 0.5, 1.0], duration=0.01)
    blocks = {
        "fitsmc+levant+nn adapting": dict(controller=FITSMC(arm), observer=Levant(4),
                                          estimator=NNCompensation(_nets(4), fr, adapt_rate=1e-3)),
        "smc+backward difference": dict(controller=SMC(arm), observer=BackwardDifference(4)),
        "pid+red+lugre": dict(controller=PID(arm, kp=50.0, ki=5.0, kd=5.0), observer=RED(4),
                              estimator=LuGreObserver(fr)),
    }[stack]
    res = simulate(arm, fr, reference=ref, **blocks, t_final=0.01, dt_plant=1e-4, control_period=2e-4,
                   log_period=2e-4)
    dc = DeployedController(blocks["controller"], blocks["observer"], blocks.get("estimator"), ref)
    for k in range(len(res.time) - 1):
        np.testing.assert_array_equal(dc.step(res.time[k], res.q_meas[k]), res.tau[k])
    np.testing.assert_array_equal(dc.velocity_estimate, res.qd_hat[-2])
    np.testing.assert_array_equal(dc.friction_estimate, res.friction_hat[-2])


@kernel
def _failing_kernel(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig):
    for i in range(tau.shape[0]):
        tau[i] = 1.0
        fb[i] = 0.0
    if t >= p[0]:
        return 7
    return 0


@component(CONTROLLER_SIG)
def _failing_c(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig):
    return _failing_kernel(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig)


class _Failing(Block):
    kind = "controller"
    name = "failing"
    step = _failing_c
    kernel = staticmethod(_failing_kernel)

    def __init__(self, n, t_fail):
        self.n = n
        self.t_fail = t_fail

    def params(self):
        return np.array([self.t_fail])

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)

    def error_message(self, code):
        return "deliberate test failure" if code == 7 else f"code {code}"


def test_deployed_block_error_names_the_block_and_its_message():
    dc = DeployedController(_Failing(3, 1e-3), RED(3))
    np.testing.assert_array_equal(dc.step(0.0, np.zeros(3)), np.ones(3))
    with pytest.raises(RuntimeError, match=r"^controller block 'failing' failed at t = 0.001 s: deliberate test failure$"):
        dc.step(1e-3, np.zeros(3))

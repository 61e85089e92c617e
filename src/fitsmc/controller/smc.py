"""Classical sliding-mode control with a linear surface (the textbook SMC baseline).

Slotine & Li's computed-torque form with a boundary layer::

    s   = e_dot + alpha e                                       (linear sliding surface)
    tau = M_hat(q) (qdd_d - alpha e_dot - K sw(s)) + C_hat(q, qd_hat) qd_hat + G_hat(q) + T_F_hat

with ``e = q_meas - q_d`` and ``e_dot = qd_hat - qd_d`` (FIT-SMC's convention, Eq. 27), the
controller's *nominal* M, C, G (one RNEA call) and ``sw`` = sat(s/phi) (default), tanh(s/phi)
or sign(s).  With an exact model ``ds/dt = -K sw(s) + M^-1 (T_F_hat - T_F)``: the switching
gain ``K`` [rad/s^2] must exceed the acceleration the uncertainty produces, and inside the
boundary layer the loop is linear with bandwidth ``K/phi`` [1/s].  Compared with FIT-SMC
(Eq. 28) it has neither the integral terminal term nor the linear reaching term Upsilon_1.

Paper symbols: none (the paper has no SMC baseline); names as in :mod:`fitsmc.controller.fitsmc`:
``alpha`` (lambda of the textbook) [1/s], ``switch_gain`` (K), ``boundary_layer`` (phi) [rad/s].

Default gains (for the ED-7220C preset with Table 2 friction): ``alpha = 30`` (FIT-SMC's surface
slope in the paper preset); ``K = 150 rad/s^2`` >= 1.5 x the largest acceleration the
uncertainty produces, which is the stiction of Table 2 on the lightest joint (8.9 N m over
M_44 ~ 0.083 kg m^2 ~ 107 rad/s^2); a uniform K keeps the torques M_hat K sw(s) consistent
across the inertia coupling (per-joint K sized by M_ii fight each other through the
off-diagonal M_ij: measured, the shoulder then sticks); ``phi = 0.5 rad/s`` puts the layer's
linear bandwidth K/phi = 300/s below a third of a 1 kHz sampling rate.  Inside the layer the
steady error is up to ``phi |M^-1 Delta| / (K alpha)``: no integral action, by design of the
baseline.
"""

from __future__ import annotations

import numpy as np

from .._jit import component, kernel
from ..arm import dynamics as dyn
from ..blocks import CONTROLLER_SIG, OBS_QD, OTHER_JOINTS, REF_Q, REF_QD, REF_QDD, register
from ..layout import Layout, blob, row
from ..config.controller import SMCConfig
from .base import ModelBasedController, finish_update, per_joint
from .fitsmc import SWITCHES, switch_fn


PARAMS = Layout("controller 'smc' params", scalars=("switch",), rows=("alpha", "switch_gain", "boundary_layer"),
                blobs=("model",))
STATE = Layout("controller 'smc' state", scalars=("t_prev", "started"), blobs=("scratch",))


@kernel(refcount=False)
def smc_step(p, st, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    """One classical SMC update (layouts :data:`PARAMS`, :data:`STATE`); signal rows ``s, e, e_dot``.

    ``st`` is the block's state, ``sv`` the sliding variable of one joint.
    """
    n = tau.shape[0]
    arm, ok = dyn.nominal_model(blob(p, PARAMS.model), n)
    if not ok:
        return OTHER_JOINTS
    sw_kind = int(p[PARAMS.switch])
    alpha = row(p, PARAMS.alpha, n)
    gain = row(p, PARAMS.switch_gain, n)
    phi = row(p, PARAMS.boundary_layer, n)
    work, _ = dyn.work_from_buffer(blob(st, STATE.scratch), 0, n)
    acc = work.h
    for i in range(n):
        e = q_meas[i] - ref[REF_Q, i]
        ed = est[OBS_QD, i] - ref[REF_QD, i]
        sv = ed + alpha[i] * e
        sig[0, i] = sv
        sig[1, i] = e
        sig[2, i] = ed
        acc[i] = ref[REF_QDD, i] - alpha[i] * ed - gain[i] * switch_fn(sv, phi[i], sw_kind)
    dyn.forward_kinematics(arm, work, q_meas)
    # tau = M a + C qd_hat qd_hat + G (rnea does not use work.h)
    dyn.rnea(arm, work, est[OBS_QD], acc, 1.0, tau, True)
    return finish_update(st, STATE, t, tau, tf_hat, fb)


_smc_c = component(CONTROLLER_SIG)(smc_step)


@register("controller", "smc", SMCConfig)
class SMC(ModelBasedController):
    """Classical SMC on a nominal arm (see the module docstring).

    Parameters
    ----------
    nominal_arm : Arm
    alpha : float or (n,)
        Surface slope [1/s] > 0 (lambda).
    switch_gain : float or (n,)
        K [rad/s^2] >= 0.
    boundary_layer : float or (n,)
        phi [rad/s] > 0 (for sat/tanh).
    switch : {"sat", "tanh", "sign"}
    """

    name = "smc"
    step = _smc_c
    kernel = staticmethod(smc_step)
    signal_names = ("s", "e", "e_dot")
    PARAMS = PARAMS
    STATE = STATE

    def __init__(self, nominal_arm, alpha=30.0, switch_gain=150.0, boundary_layer=0.5, switch="sat"):
        super().__init__(nominal_arm)
        n = self.n
        # ranges of fitsmc.config.SMCConfig
        self.alpha = per_joint("controller.alpha", alpha, n, lo=0.0, hi=1e5)
        self.switch_gain = per_joint("controller.switch_gain", switch_gain, n, lo=0.0, lo_open=False, hi=1e8)
        self.boundary_layer = per_joint("controller.boundary_layer", boundary_layer, n, lo=0.0, hi=1e6)
        if switch not in SWITCHES:
            raise ValueError(f"controller.switch must be one of {sorted(SWITCHES)}, got {switch!r}")
        self.switch = switch

    def params(self):
        return PARAMS.pack(self.n, switch=SWITCHES[self.switch], alpha=self.alpha, switch_gain=self.switch_gain,
                           boundary_layer=self.boundary_layer, model=self._packed_model())

    def initial_state(self, q0, t0=0.0):
        return STATE.pack(self.n, fill=0.0, scratch=self._scratch())

    def describe(self):
        d = super().describe()
        d.update(alpha=self.alpha.tolist(), switch_gain=self.switch_gain.tolist(),
                 boundary_layer=self.boundary_layer.tolist(), switch=self.switch)
        return d

"""Computed-torque PD control (the model-based baseline; a demo of the block interface).

``tau = M_hat(q) (qdd_d - Kd e_dot - Kp e) + C_hat(q, qd_hat) qd_hat + G_hat(q) + T_F_hat``
with ``e = q_meas - q_d``, ``e_dot = qd_hat - qd_d``, ``Kp = omega^2``, ``Kd = 2 zeta omega``;
one nominal inverse-dynamics (RNEA) call per update.
"""

from __future__ import annotations

import numpy as np

from .._jit import component, kernel
from ..arm import dynamics as dyn
from ..blocks import CONTROLLER_SIG, OBS_QD, OTHER_JOINTS, REF_Q, REF_QD, REF_QDD, register
from ..layout import Layout, blob, row
from ..config.controller import CTCConfig
from .base import ModelBasedController, finish_update, per_joint

PARAMS = Layout("controller 'ctc' params", rows=("kp", "kd"), blobs=("model",))
STATE = Layout("controller 'ctc' state", scalars=("t_prev", "started"), blobs=("scratch",))


@kernel(refcount=False)
def ctc_step(p, st, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    """One computed-torque update (layouts :data:`PARAMS`, :data:`STATE`); signal rows ``e, accel_cmd``."""
    n = tau.shape[0]
    arm, ok = dyn.nominal_model(blob(p, PARAMS.model), n)
    if not ok:
        return OTHER_JOINTS
    kp = row(p, PARAMS.kp, n)
    kd = row(p, PARAMS.kd, n)
    work, _ = dyn.work_from_buffer(blob(st, STATE.scratch), 0, n)
    a = sig[1]           # commanded acceleration, logged as a signal
    for i in range(n):
        e = q_meas[i] - ref[REF_Q, i]
        ed = est[OBS_QD, i] - ref[REF_QD, i]
        a[i] = ref[REF_QDD, i] - kd[i] * ed - kp[i] * e
        sig[0, i] = e
    dyn.forward_kinematics(arm, work, q_meas)
    dyn.rnea(arm, work, est[OBS_QD], a, 1.0, tau, True)
    return finish_update(st, STATE, t, tau, tf_hat, fb)


_ctc_c = component(CONTROLLER_SIG)(ctc_step)


@register("controller", "ctc", CTCConfig)
class ComputedTorque(ModelBasedController):
    """Computed-torque PD on a nominal arm.

    Parameters
    ----------
    nominal_arm : Arm
        The controller's model (not the plant).
    omega : float or (n,)
        Closed-loop natural frequency [rad/s] > 0; ``Kp = omega^2``.
    zeta : float or (n,)
        Damping ratio > 0; ``Kd = 2 zeta omega``.
    """

    name = "ctc"
    step = _ctc_c
    kernel = staticmethod(ctc_step)
    signal_names = ("e", "accel_cmd")
    PARAMS = PARAMS
    STATE = STATE

    def __init__(self, nominal_arm, omega=20.0, zeta=1.0):
        super().__init__(nominal_arm)
        # ranges of fitsmc.config.CTCConfig (finite kp = omega^2, kd = 2 zeta omega)
        self.omega = per_joint("controller.omega", omega, self.n, lo=0.0, hi=1e5)
        self.zeta = per_joint("controller.zeta", zeta, self.n, lo=0.0, hi=100.0)

    def params(self):
        kp = self.omega ** 2
        kd = 2.0 * self.zeta * self.omega
        return PARAMS.pack(self.n, kp=kp, kd=kd, model=self._packed_model())

    def initial_state(self, q0, t0=0.0):
        return STATE.pack(self.n, fill=0.0, scratch=self._scratch())

    def describe(self):
        d = super().describe()
        d.update(omega=self.omega.tolist(), zeta=self.zeta.tolist())
        return d

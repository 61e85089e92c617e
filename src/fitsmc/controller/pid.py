"""PID control with nominal gravity compensation (the classical industrial baseline).

``tau = -(Kp e + Ki I + Kd e_dot) + G_hat(q_meas) + T_F_hat`` with ``e = q_meas - q_d`` (the
sign convention of FIT-SMC and computed torque, Eq. 27), ``e_dot = qd_hat - qd_d`` (observer
velocity) and ``I = integral of e``; ``G_hat`` from the controller's *nominal* arm (one RNEA
call with zero velocity and acceleration).  There is no inertia or Coriolis feed-forward:
that is what distinguishes it from computed torque.

Integration: forward Euler with the previous sample's error over the actual time between
calls (as FIT-SMC integrates Eq. 28), so the first call adds nothing.

Anti-windup: the integrator is clamped so that its torque ``|Ki_i I_i|`` never exceeds
``integral_limit_i`` [N m].  Back-calculation would need the applied (saturated) torque,
which the block ports do not carry to the controller (the actuator is a separate block), so
clamping is the standard alternative.  The default limit (15 N m) covers what the integral
has to supply at rest on this arm: the static friction of Table 2 (8.9 N m) plus a 20 %
gravity-model error of the shoulder (~5 N m of 24 N m with a 1 kg payload).

Default gains (:meth:`PID.from_bandwidth`) place a triple closed-loop pole at ``-omega`` for
each joint's nominal diagonal inertia ``m_i = M_hat_ii(q0)``:
``m s^3 + Kd s^2 + Kp s + Ki = m (s + omega)^3`` gives ``Kd = 3 m omega``,
``Kp = 3 m omega^2``, ``Ki = m omega^3``.
"""

from __future__ import annotations

import numpy as np

from .._jit import component, kernel
from ..arm import dynamics as dyn
from ..blocks import CONTROLLER_SIG, OBS_QD, OTHER_JOINTS, REF_Q, REF_QD, register
from ..layout import Layout, blob, row
from ..config.controller import PIDConfig
from .base import ModelBasedController, finish_update, per_joint


PARAMS = Layout("controller 'pid' params", rows=("kp", "ki", "kd", "integral_limit"), blobs=("model",))
STATE = Layout("controller 'pid' state", scalars=("t_prev", "started"), rows=("integral", "e_prev", "zero"),
               blobs=("scratch",))


@kernel(refcount=False)
def pid_step(p, st, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    """One PID update (layouts :data:`PARAMS`, :data:`STATE`); signal rows ``e, e_dot, integral``.

    The state row ``zero`` stays zero: the velocity and acceleration of the G_hat RNEA call.
    """
    n = tau.shape[0]
    arm, ok = dyn.nominal_model(blob(p, PARAMS.model), n)
    if not ok:
        return OTHER_JOINTS
    kp = row(p, PARAMS.kp, n)
    ki = row(p, PARAMS.ki, n)
    kd = row(p, PARAMS.kd, n)
    ilim = row(p, PARAMS.integral_limit, n)
    started = st[STATE.started] != 0.0
    h = t - st[STATE.t_prev] if started else 0.0
    integ = row(st, STATE.integral, n)
    eprev = row(st, STATE.e_prev, n)
    zero = row(st, STATE.zero, n)
    work, _ = dyn.work_from_buffer(blob(st, STATE.scratch), 0, n)
    for i in range(n):
        e = q_meas[i] - ref[REF_Q, i]
        ed = est[OBS_QD, i] - ref[REF_QD, i]
        if started:
            integ[i] += h * eprev[i]
        # anti-windup by clamping: |ki I| <= integral_limit
        if ki[i] > 0.0:
            cap = ilim[i] / ki[i]
            if integ[i] > cap:
                integ[i] = cap
            elif integ[i] < -cap:
                integ[i] = -cap
        eprev[i] = e
        sig[0, i] = e
        sig[1, i] = ed
        sig[2, i] = integ[i]
    # G_hat(q): nominal RNEA with zero velocity and acceleration
    dyn.forward_kinematics(arm, work, q_meas)
    dyn.rnea(arm, work, zero, zero, 1.0, tau, True)
    for i in range(n):
        tau[i] -= kp[i] * sig[0, i] + ki[i] * sig[2, i] + kd[i] * sig[1, i]
    return finish_update(st, STATE, t, tau, tf_hat, fb)


_pid_c = component(CONTROLLER_SIG)(pid_step)


@register("controller", "pid", PIDConfig)
class PID(ModelBasedController):
    """PID with nominal gravity compensation (see the module docstring).

    Parameters
    ----------
    nominal_arm : Arm
        The controller's model (for G_hat only).
    kp : float or (n,)
        Proportional gain [N m/rad] > 0.
    ki : float or (n,)
        Integral gain [N m/(rad s)] >= 0.
    kd : float or (n,)
        Derivative gain [N m s/rad] >= 0.
    integral_limit : float or (n,)
        Anti-windup clamp of the integral torque |Ki I| [N m] > 0.
    """

    name = "pid"
    step = _pid_c
    kernel = staticmethod(pid_step)
    signal_names = ("e", "e_dot", "integral")
    PARAMS = PARAMS
    STATE = STATE

    def __init__(self, nominal_arm, kp, ki, kd, integral_limit=15.0):
        super().__init__(nominal_arm)
        n = self.n
        # ranges of fitsmc.config.PIDConfig
        self.kp = per_joint("controller.kp", kp, n, lo=0.0, hi=1e12)
        self.ki = per_joint("controller.ki", ki, n, lo=0.0, lo_open=False, hi=1e17)
        self.kd = per_joint("controller.kd", kd, n, lo=0.0, lo_open=False, hi=1e7)
        self.integral_limit = per_joint("controller.integral_limit", integral_limit, n, lo=0.0, hi=1e6)

    @staticmethod
    def bandwidth_gains(nominal_arm, q0, omega):
        """(kp, ki, kd) for a triple pole at ``-omega`` [rad/s] on each joint's M_hat_ii(q0)."""
        omega = per_joint("controller.omega", omega, nominal_arm.n, lo=0.0, hi=1e5)
        m = np.diag(nominal_arm.mass_matrix(np.asarray(q0, dtype=float)))
        return 3.0 * m * omega ** 2, m * omega ** 3, 3.0 * m * omega

    @classmethod
    def from_bandwidth(cls, nominal_arm, q0, omega=15.0, integral_limit=15.0):
        """PID whose gains place a triple pole at ``-omega`` on the nominal diagonal inertia."""
        kp, ki, kd = cls.bandwidth_gains(nominal_arm, q0, omega)
        return cls(nominal_arm, kp=kp, ki=ki, kd=kd, integral_limit=integral_limit)

    def params(self):
        return PARAMS.pack(self.n, kp=self.kp, ki=self.ki, kd=self.kd, integral_limit=self.integral_limit,
                           model=self._packed_model())

    def initial_state(self, q0, t0=0.0):
        return STATE.pack(self.n, fill=0.0, scratch=self._scratch())

    def describe(self):
        d = super().describe()
        d.update(kp=self.kp.tolist(), ki=self.ki.tolist(), kd=self.kd.tolist(),
                 integral_limit=self.integral_limit.tolist())
        return d

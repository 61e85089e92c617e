"""PD control with nominal gravity compensation: the simplest model-based baseline.

``tau = G_hat(q_meas) - Kp e - Kd e_dot + T_F_hat`` with ``e = q_meas - q_d`` and ``e_dot =
qd_hat - qd_d`` (the sign convention of FIT-SMC, Eq. 27); ``G_hat`` from the controller's
*nominal* arm (one RNEA call with zero velocity and acceleration).  Without an integral term
stiction and a gravity-model error leave a steady error ``Kp^-1 (T_F + G - G_hat)`` (Takegaki and
Arimoto, 1981: with exact G the closed loop is globally asymptotically stable for any Kp, Kd > 0).

This module is the worked example of ``docs/extending.md``: the config table, the kernel and the
block class are all here, and the registration line puts ``[controller] kind = "pd"`` into the
config schema, the build, ``fitsmc compare --controllers pd`` and ``fitsmc warmup``.
"""

from __future__ import annotations

from typing import ClassVar, Literal


from .._jit import component, kernel
from ..arm import dynamics as dyn
from ..blocks import CONTROLLER_SIG, OBS_QD, OTHER_JOINTS, REF_Q, REF_QD, register
from ..config.types import ControllerConfig, _J, _f
from ..layout import Layout, blob, row
from .base import ModelBasedController, finish_update, per_joint

# the block's parameters and state, declared once: packing and the kernel's reads come from here
PARAMS = Layout("controller 'pd' params", rows=("kp", "kd"), blobs=("model",))
STATE = Layout("controller 'pd' state", scalars=("t_prev", "started"), rows=("zero",), blobs=("scratch",))


class PDConfig(ControllerConfig):
    """``[controller] kind = "pd"``: PD + nominal gravity compensation.

    ``kp`` [N m/rad] and ``kd`` [N m s/rad], a scalar or one per joint.  Defaults: on the
    ED-7220C's lightest joint (wrist pitch, M_44 ~ 0.083 kg m^2) kp = 100 and kd = 10 give a
    closed-loop bandwidth sqrt(kp / M) ~ 35 rad/s, damped (zeta = kd / (2 sqrt(kp M)) ~ 1.7),
    far below a 1 kHz sampling rate; the heavier joints are slower and more damped.  Ranges: as
    the PID's gains (:data:`fitsmc.config.types.PGainJ`, :data:`~fitsmc.config.types.DGainJ`).
    """

    description: ClassVar[str] = "PD + nominal gravity compensation, no friction compensation"

    kind: Literal["pd"]
    kp: _J(_f(gt=0, le=1e12)) = 100.0
    kd: _J(_f(ge=0, le=1e7)) = 10.0

    def arguments(self, ctx):
        return dict(nominal_arm=ctx.nominal_arm, kp=self.kp, kd=self.kd)


@kernel(refcount=False)
def pd_step(p, st, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    """One PD update (layouts :data:`PARAMS`, :data:`STATE`); signal rows ``e, e_dot``."""
    n = tau.shape[0]
    arm, ok = dyn.nominal_model(blob(p, PARAMS.model), n)
    if not ok:
        return OTHER_JOINTS
    kp = row(p, PARAMS.kp, n)
    kd = row(p, PARAMS.kd, n)
    zero = row(st, STATE.zero, n)
    work, _ = dyn.work_from_buffer(blob(st, STATE.scratch), 0, n)
    for i in range(n):
        sig[0, i] = q_meas[i] - ref[REF_Q, i]
        sig[1, i] = est[OBS_QD, i] - ref[REF_QD, i]
    # G_hat(q): nominal RNEA with zero velocity and acceleration
    dyn.forward_kinematics(arm, work, q_meas)
    dyn.rnea(arm, work, zero, zero, 1.0, tau, True)
    for i in range(n):
        tau[i] -= kp[i] * sig[0, i] + kd[i] * sig[1, i]
    return finish_update(st, STATE, t, tau, tf_hat, fb)


_pd_c = component(CONTROLLER_SIG)(pd_step)


@register("controller", "pd", PDConfig)
class PD(ModelBasedController):
    """PD with nominal gravity compensation (see the module docstring).

    Parameters
    ----------
    nominal_arm : Arm
        The controller's model (for G_hat only).
    kp : float or (n,)
        Proportional gain [N m/rad] > 0 (default: :class:`PDConfig`).
    kd : float or (n,)
        Derivative gain [N m s/rad] >= 0.
    """

    name = "pd"
    step = _pd_c
    kernel = staticmethod(pd_step)
    signal_names = ("e", "e_dot")
    PARAMS = PARAMS
    STATE = STATE

    def __init__(self, nominal_arm, kp=None, kd=None):
        super().__init__(nominal_arm)
        # defaults and ranges of PDConfig
        kp = PDConfig.model_fields["kp"].default if kp is None else kp
        kd = PDConfig.model_fields["kd"].default if kd is None else kd
        self.kp = per_joint("controller.kp", kp, self.n, lo=0.0, hi=1e12)
        self.kd = per_joint("controller.kd", kd, self.n, lo=0.0, lo_open=False, hi=1e7)

    def params(self):
        return PARAMS.pack(self.n, kp=self.kp, kd=self.kd, model=self._packed_model())

    def initial_state(self, q0, t0=0.0):
        return STATE.pack(self.n, fill=0.0, scratch=self._scratch())

    def describe(self):
        d = super().describe()
        d.update(kp=self.kp.tolist(), kd=self.kd.tolist())
        return d

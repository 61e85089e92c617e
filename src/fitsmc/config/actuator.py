"""``[actuator]`` and ``[actuator.disturbance]``: what reaches the joints (blocks in :mod:`fitsmc.sensors`)."""

from __future__ import annotations

import math  # noqa: F401
from typing import Annotated, ClassVar, Literal, Union  # noqa: F401

from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, _vec, joint_array  # noqa: F401


class IdealActuatorConfig(BlockConfig):
    """``[actuator] kind = "ideal"`` (default): tau = tau_cmd (the paper)."""

    kind: Literal["ideal"]

    def arguments(self, ctx):
        return dict(n=ctx.n)


class NoDisturbanceConfig(_Table):
    """``[actuator.disturbance] kind = "none"`` (default)."""

    kind: Literal["none"]


class ConstantDisturbanceConfig(_Table):
    """``[actuator.disturbance] kind = "constant"``: d = amplitude [N m] at all times."""

    kind: Literal["constant"]
    amplitude: TorqueJ = 0.0


class StepDisturbanceConfig(_Table):
    """``[actuator.disturbance] kind = "step"``: d = amplitude [N m] from ``t_start`` [s] on."""

    kind: Literal["step"]
    amplitude: TorqueJ = 0.0
    t_start: Time = 0.0


class SineDisturbanceConfig(_Table):
    """``[actuator.disturbance] kind = "sine"``: d = amplitude sin(2 pi frequency (t - t_start) + phase)
    from ``t_start`` on [N m, Hz, rad, s]."""

    kind: Literal["sine"]
    amplitude: TorqueJ = 0.0
    frequency: FreqJ = 1.0
    phase: PhaseJ = 0.0
    t_start: Time = 0.0


Disturbance = Annotated[Union[NoDisturbanceConfig, ConstantDisturbanceConfig, StepDisturbanceConfig,
                              SineDisturbanceConfig], Field(discriminator="kind")]


class LimitedActuatorConfig(BlockConfig):
    """``[actuator] kind = "limited"``: |tau| <= ``torque_limit`` [N m], |d tau/dt| <=
    ``rate_limit`` [N m/s] (omitted = no limit), plus ``[actuator.disturbance]``."""

    kind: Literal["limited"]
    torque_limit: PosTorqueJ | None = None
    #: [N m/s]: 1e9 N m/s reaches the largest torque in 1 ms
    rate_limit: _J(_f(gt=0, le=1e9)) | None = None
    disturbance: Disturbance = NoDisturbanceConfig(kind="none")


    def arguments(self, ctx):
        n, d = ctx.n, self.disturbance
        kw = {}
        if d.kind != "none":
            kw["amplitude"] = joint_array(d.amplitude, n)
        if d.kind in ("step", "sine"):
            kw["t_start"] = d.t_start
        if d.kind == "sine":
            kw["frequency"] = joint_array(d.frequency, n)
            kw["phase"] = joint_array(d.phase, n)
        inf = float("inf")
        # no torque_limit: the arm's own effort limits (URDF <limit effort>; inf for the presets)
        effort = getattr(ctx.nominal_arm, "effort_limit", None)
        default = inf if effort is None else effort
        return dict(n=n, torque_limit=default if self.torque_limit is None else joint_array(self.torque_limit, n),
                    rate_limit=inf if self.rate_limit is None else joint_array(self.rate_limit, n),
                    disturbance=d.kind, **kw)

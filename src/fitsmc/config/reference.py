"""``[reference]``: the desired trajectory q_d(t) (block implementations in :mod:`fitsmc.reference`)."""

from __future__ import annotations

import math  # noqa: F401
from typing import Annotated, ClassVar, Literal, Union  # noqa: F401

from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, _vec, joint_array  # noqa: F401


class StepReferenceConfig(BlockConfig):
    """``[reference] kind = "step"`` (the default kind): q_d jumps from ``initial`` to ``final`` at ``t_step``."""

    kind: Literal["step"] = "step"
    initial: AngleJ = 0.0
    final: AngleJ = 1.0
    t_step: Time = 0.0

    def arguments(self, ctx):
        n = ctx.n
        return dict(n=n, initial=joint_array(self.initial, n), final=joint_array(self.final, n), t_step=self.t_step)


class QuinticReferenceConfig(BlockConfig):
    """``[reference] kind = "quintic"``: minimum-jerk move from ``initial`` to ``final`` [rad],
    starting at ``t_start`` [s] and lasting ``duration`` [s] (zero velocity and acceleration at both ends)."""

    kind: Literal["quintic"]
    initial: AngleJ = 0.0
    final: AngleJ = 1.0
    t_start: Time = 0.0
    duration: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 1.0

    def arguments(self, ctx):
        n = ctx.n
        return dict(n=n, initial=joint_array(self.initial, n), final=joint_array(self.final, n),
                    t_start=self.t_start, duration=self.duration)


class SineReferenceConfig(BlockConfig):
    """``[reference] kind = "sine"``: q_d = offset + amplitude sin(2 pi frequency t + phase)
    [rad, rad, Hz, rad]."""

    kind: Literal["sine"]
    offset: AngleJ = 0.0
    amplitude: AngleJ = 0.1
    frequency: FreqJ = 0.5
    phase: PhaseJ = 0.0


    def arguments(self, ctx):
        n = ctx.n
        return dict(n=n, offset=joint_array(self.offset, n), amplitude=joint_array(self.amplitude, n),
                    frequency=joint_array(self.frequency, n), phase=joint_array(self.phase, n))

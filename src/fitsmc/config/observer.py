"""``[observer]``: the velocity estimate (block implementations in :mod:`fitsmc.observer`)."""

from __future__ import annotations

import math  # noqa: F401
from typing import Annotated, ClassVar, Literal, Union  # noqa: F401

from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, _vec, joint_array  # noqa: F401


class TrueStateConfig(BlockConfig):
    """``[observer] kind = "true_state"``: the plant's exact q, qd (oracle; flagged in reports)."""

    kind: Literal["true_state"]

    def arguments(self, ctx):
        return dict(n=ctx.n)


class REDConfig(BlockConfig):
    """``[observer] kind = "red"``: variable-gain RED (Eqs. 15-18).

    Ranges keep the Eq. 17-18 gains finite and meaningful: ``offset`` chi in [1e-6, 1e6],
    ``eps`` in [1e-3, 1e3] (gamma_1 grows as eps^3 / beta and gamma_2 as eps gamma_1), ``beta``
    in [1e-3, 1e9] (gamma_1 grows as 1 / beta), ``accel_bound`` V <= 1e8 rad/s^2 and
    ``accel_bound_velocity`` <= 1e4 1/s; a Config check also bounds the gains themselves
    (gamma_1, gamma_2 <= 1e12, computed from these values)."""

    kind: Literal["red"]
    method: Literal["implicit", "euler"] = "implicit"
    offset: _J(_f(ge=1e-6, le=1e6)) = 1.0
    eps: _J(_f(ge=1e-3, le=1e3)) = 10.0
    beta: _J(_f(ge=1e-3, le=1e9)) = 1000.0
    accel_bound: AccelJ = 100.0
    accel_bound_velocity: _J(_f(ge=0, le=1e4)) = 0.0

    def arguments(self, ctx):
        return dict(n=ctx.n, offset=self.offset, eps=self.eps, beta=self.beta, accel_bound=self.accel_bound,
                    accel_bound_velocity=self.accel_bound_velocity, method=self.method)


class LevantConfig(BlockConfig):
    """``[observer] kind = "levant"``: fixed-gain Levant differentiator."""

    kind: Literal["levant"]
    method: Literal["implicit", "euler"] = "implicit"
    #: L [rad/s^2]: the acceleration bound, as RED's accel_bound
    lipschitz: PosAccelJ = 500.0

    def arguments(self, ctx):
        return dict(n=ctx.n, lipschitz=self.lipschitz, method=self.method)


class BackwardDifferenceConfig(BlockConfig):
    """``[observer] kind = "backward_difference"``: differenced encoder position."""

    kind: Literal["backward_difference"]
    #: [s]: a filter slower than 10 s passes no motion of a servo task
    filter_time_constant: _f(ge=0, le=10.0) = 0.0


    def arguments(self, ctx):
        return dict(n=ctx.n, filter_time_constant=self.filter_time_constant)

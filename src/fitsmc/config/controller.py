"""``[controller]``: the control law on the nominal model (implementations in :mod:`fitsmc.controller`).

Each table also declares its ``fitsmc compare`` variants (:class:`~fitsmc.config.types.ControllerConfig`)."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal  # noqa: F401

import numpy as np
from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import ControllerConfig, Variant, _J, _f, joint_array  # noqa: F401


#: closed-loop bandwidths [rad/s]: gains are omega^2 and omega^3 times inertias, so the range
#: keeps them finite and non-zero (omega = 5e-324 squared underflows to a zero gain)
Omega = _f(ge=1e-3, le=1e5)
OmegaJ = _J(Omega)


class CTCConfig(ControllerConfig):
    """``[controller] kind = "ctc"``: computed-torque PD."""

    description: ClassVar[str] = "computed-torque PD, no friction compensation"
    compare_rank: ClassVar[int] = 20
    compare_default: ClassVar[bool] = True

    kind: Literal["ctc"]
    omega: OmegaJ = 20.0
    #: damping ratio: 1e-3 (nearly undamped) to 100 (100x overdamped; kd = 2 zeta omega stays finite)
    zeta: _J(_f(ge=1e-3, le=100.0)) = 1.0

    def arguments(self, ctx):
        return dict(nominal_arm=ctx.nominal_arm, omega=self.omega, zeta=self.zeta)


class FITSMCConfig(ControllerConfig):
    """``[controller] kind = "fitsmc"``: the paper's FIT-SMC (Eqs. 27-38 corrected).

    ``feedback`` is what the controller sends the friction estimator for its Eq. 56 adaptation
    (M^-1 s, s or nothing).  Only an estimator that adapts (``estimator.adapt_rate > 0``) reads
    it, so with any other estimator the controller is built with ``feedback = "none"`` (the same
    torques: the feedback reaches nothing) and its ``describe()`` notes say so."""

    variants: ClassVar[tuple] = (
        Variant("fitsmc", "FIT-SMC with the config's friction estimator", None),
        Variant("fitsmc_nocomp", "FIT-SMC without friction compensation", "none"),
        Variant("fitsmc_ideal", "FIT-SMC with the plant's true friction (upper bound; reads plant truth)", "ideal"),
    )
    compare_rank: ClassVar[int] = 40
    compare_default: ClassVar[bool] = True

    kind: Literal["fitsmc"]
    alpha: SlopeJ = 25.0
    beta: PosAccelJ = 2.0
    exponent: Exp01J = 0.5
    reaching_linear: SlopeJ = 25.0
    reaching_switch: AccelJ = 1.0
    switch: Literal["sat", "tanh", "sign"] = "sat"
    boundary_layer: LayerJ = 0.05
    reaching_inside_mass: bool = True
    feedback: Literal["minv_s", "s", "none"] = "minv_s"

    def build(self, cls, ctx):
        # validated once (here, by pydantic): the block packs its parameters straight from this
        # table, without a keyword copy and a second validation in its constructor
        table = self if ctx.estimator_adapts else self.model_copy(update={"feedback": "none"})
        block = cls.from_model(ctx.nominal_arm, table)
        if not ctx.estimator_adapts and self.feedback != "none":
            block.build_notes = (f"controller.feedback = {self.feedback!r} is unused: the estimator does not adapt "
                                 "(no estimator.adapt_rate > 0), so no feedback is sent",)
        return block


class PIDConfig(ControllerConfig):
    """``[controller] kind = "pid"``: PID + nominal gravity compensation (clamped integrator).

    Gains ``kp`` [N m/rad], ``ki`` [N m/(rad s)], ``kd`` [N m s/rad] all three or none; without
    them a triple pole at ``-omega`` [rad/s] on each joint's nominal M_ii(q0) sets them.
    ``integral_limit`` [N m] bounds |ki I| (anti-windup).
    """

    description: ClassVar[str] = "PID + nominal gravity compensation, no friction compensation"
    compare_rank: ClassVar[int] = 10
    compare_default: ClassVar[bool] = True

    kind: Literal["pid"]
    omega: OmegaJ = 15.0
    kp: PGainJ | None = None
    ki: IGainJ | None = None
    kd: DGainJ | None = None
    integral_limit: PosTorqueJ = 15.0

    @model_validator(mode="after")
    def _all_or_none(self):
        given = [k for k in ("kp", "ki", "kd") if getattr(self, k) is not None]
        if given and len(given) != 3:
            raise ValueError(f"kp, ki and kd must be given together (got only {', '.join(given)}), "
                             "or none of them to derive the gains from omega")
        return self

    def build(self, cls, ctx):
        if self.kp is not None:
            return cls(ctx.nominal_arm, kp=self.kp, ki=self.ki, kd=self.kd, integral_limit=self.integral_limit)
        # the gains from the nominal inertia at the run's initial pose
        q0 = np.zeros(ctx.nominal_arm.n) if ctx.q0 is None else joint_array(ctx.q0, ctx.nominal_arm.n)
        return cls.from_bandwidth(ctx.nominal_arm, q0, omega=self.omega, integral_limit=self.integral_limit)


class SMCConfig(ControllerConfig):
    """``[controller] kind = "smc"``: classical SMC, s = e_dot + alpha e,
    tau = M (qdd_d - alpha e_dot - switch_gain sw(s / boundary_layer)) + C qd + G.

    Defaults (see fitsmc.controller.smc): ``alpha`` [1/s] as FIT-SMC's surface slope in the
    paper preset; ``switch_gain`` K [rad/s^2] >= 1.5 x the largest acceleration the Table 2
    stiction produces on the ED-7220C (8.9 N m / M_44 ~ 0.083 kg m^2 ~ 107 rad/s^2, wrist pitch)
    rounded up to 150; ``boundary_layer`` phi [rad/s] so that the layer's bandwidth K/phi = 300/s
    stays below a third of a 1 kHz sampling rate.
    """

    description: ClassVar[str] = "classical SMC (linear surface, boundary layer), no friction compensation"
    compare_rank: ClassVar[int] = 30
    compare_default: ClassVar[bool] = True

    kind: Literal["smc"]
    alpha: SlopeJ = 30.0
    switch_gain: AccelJ = 150.0
    boundary_layer: LayerJ = 0.5
    switch: Literal["sat", "tanh", "sign"] = "sat"


    def arguments(self, ctx):
        return dict(nominal_arm=ctx.nominal_arm, alpha=self.alpha, switch_gain=self.switch_gain,
                    boundary_layer=self.boundary_layer, switch=self.switch)

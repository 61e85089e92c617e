"""The plant and the run: ``[arm]``, ``[friction]``, ``[plant]``, ``[sim]`` and ``[nominal]``."""

from __future__ import annotations

import math  # noqa: F401
from typing import Annotated, ClassVar, Literal, Union  # noqa: F401

from pathlib import Path

from pydantic import Field, ValidationInfo, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, _vec, joint_array  # noqa: F401


class ArmConfig(_Table):
    """``[arm]``: the plant arm: the ``preset``, a DH TOML ``file`` or a ``urdf`` (relative paths
    resolve against the config file's folder; ``urdf = "example-robot-data:ur5_robot.urdf"`` names
    a URDF of the example-robot-data package).  ``joints`` defaults to all joints of the arm (a DH
    arm may keep fewer: the trailing ones are locked at q = 0); a URDF chain is chosen with
    ``base_link`` / ``tip_link`` instead."""

    preset: Literal["ed7220c"] = "ed7220c"
    file: str | None = None
    urdf: str | None = None
    base_link: str | None = None
    tip_link: str | None = None
    joints: Annotated[int, Field(ge=1, le=MAX_JOINTS, strict=True)] | None = None
    payload: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 1.0

    @model_validator(mode="after")
    def _source(self, info: ValidationInfo):
        if self.file is not None and self.urdf is not None:
            raise ValueError("give at most one of arm.file and arm.urdf")
        if self.urdf is None and (self.base_link is not None or self.tip_link is not None):
            raise ValueError("arm.base_link and arm.tip_link need arm.urdf")
        if self.joints is None:
            # the arm's own joint count: the other tables' per-joint lists are checked against it
            n = arm_joint_count(self, (info.context or {}).get("folder"))
            if n is not None:
                object.__setattr__(self, "joints", n)
        elif self.urdf is not None:
            n = arm_joint_count(self, (info.context or {}).get("folder"))
            if n is not None and n != self.joints:
                raise ValueError(f"arm.joints = {self.joints}, but the chain of arm.urdf has {n} joints "
                                 "(choose the chain with arm.base_link / arm.tip_link)")
        return self


def arm_file_path(value: str, folder) -> Path:
    """The path a ``[arm] file``/``urdf`` value names (``folder``: the config's, None = cwd)."""
    from ..arm.urdf_import import ERD_SCHEME, resolve_urdf_path

    if value.startswith(ERD_SCHEME):
        return resolve_urdf_path(value)
    p = Path(value)
    if not p.is_absolute():
        p = (Path(folder) if folder is not None else Path.cwd()) / p
    return p


def arm_joint_count(cfg: "ArmConfig", folder) -> int | None:
    """Joints of the configured arm, None when its file is missing (:func:`resolve_files` reports
    that, naming the key); a file that exists but is not a valid arm is an error here."""
    if cfg.urdf is None and cfg.file is None:
        return 5  # the ed7220c preset
    key, value = ("urdf", cfg.urdf) if cfg.urdf is not None else ("file", cfg.file)
    try:
        p = arm_file_path(value, folder)
    except ValueError as exc:
        raise ValueError(f"arm.{key}: {exc}") from None
    try:
        if not p.is_file():
            return None
    except OSError as exc:      # a name too long for the file system, a loop of links
        raise ValueError(f"arm.{key} = {value[:80]!r}{'...' if len(value) > 80 else ''}: cannot be a file "
                         f"({exc.strerror})") from None
    from ..arm import Arm, from_urdf

    try:
        if cfg.urdf is not None:
            return from_urdf(p, base_link=cfg.base_link, tip_link=cfg.tip_link).n
        return Arm.from_file(p).n
    except ValueError as exc:
        raise ValueError(f"arm.{key}: {exc}") from None


#: a factor on a model parameter (the [nominal] model's and the [plant] friction's)
Scale = Annotated[float, Field(ge=1e-3, le=100, allow_inf_nan=False)]
ScaleJ = _J(Scale)


class FrictionScaleConfig(_Table):
    """``[plant.friction_scale]``: the plant's true LuGre parameters as factors on ``[friction]``.

    ``[friction]`` is the identified model (Table 2): what the controller and the estimators
    know (times the ``[nominal]`` friction factors, default 1).  These factors make the plant's
    *true* friction differ from it, per parameter (scalar or one value per joint), so a Monte
    Carlo can sample the real friction around the identification while the nominal model, and
    hence the trained network (cached by its content), stays the same.  All defaults 1: the
    plant's friction is ``[friction]``, as in the paper.
    """

    sigma0: ScaleJ = 1.0
    sigma1: ScaleJ = 1.0
    sigma2: ScaleJ = 1.0
    tau_coulomb: ScaleJ = 1.0
    tau_static: ScaleJ = 1.0
    omega_stribeck: ScaleJ = 1.0


class PlantConfig(_Table):
    """``[plant]``: the true plant's own options.

    ``engine = "fitsmc"`` (default): fitsmc's plant (implicit friction around RK4,
    :mod:`fitsmc.plant`); ``"mujoco"``: MuJoCo's ``implicitfast`` integrator on the arm's
    exported URDF with LuGre applied as a generalised force (:mod:`fitsmc.plant_mujoco`; needs
    ``pip install 'fitsmc[mujoco]'``).  The blocks and the log are the same for both.

    ``joint_limits`` enforces the arm's position limits as end stops (:mod:`fitsmc.arm.stops`):
    default on for a URDF arm, off for the DH presets and files (the paper's model has none,
    and its results stay as they were).  ``stop_time_constant`` [s] and ``stop_damping_ratio``
    set the stops' stiffness and damping; with stops on, a reference or initial pose outside the
    limits is refused before the run (``reference_outside_limits = "warn"``: warned about).
    ``friction_scale`` (:class:`FrictionScaleConfig`): the true friction around the identified
    ``[friction]``."""

    engine: Literal["fitsmc", "mujoco"] = "fitsmc"
    joint_limits: bool | None = None
    stop_time_constant: Annotated[float, Field(ge=1e-4, le=10, allow_inf_nan=False)] = 0.01
    stop_damping_ratio: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 1.0
    reference_outside_limits: Literal["error", "warn"] = "error"
    friction_scale: FrictionScaleConfig = FrictionScaleConfig()


class FrictionConfig(_Table):
    """``[friction]``: LuGre (Eqs. 6-9); defaults are Table 2."""

    model: Literal["lugre", "none"] = "lugre"
    # physical ranges (SI, joint side), wide enough for any servo joint and narrow enough that
    # products with the [nominal] scales can neither underflow to 0 nor overflow
    sigma0: _J(_f(ge=1e-3, le=1e9)) = 2750.0
    sigma1: _J(_f(ge=0, le=1e6)) = 45.2
    sigma2: _J(_f(ge=0, le=1e6)) = 1.819
    tau_static: _J(_f(ge=1e-6, le=1e6)) = 8.875
    tau_coulomb: _J(_f(ge=1e-6, le=1e6)) = 6.975275
    omega_stribeck: _J(_f(ge=1e-6, le=1e3)) = 6.109e-2
    stribeck_exponent: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0

    @model_validator(mode="after")
    def _order(self):
        ts = self.tau_static if isinstance(self.tau_static, list) else [self.tau_static]
        tc = self.tau_coulomb if isinstance(self.tau_coulomb, list) else [self.tau_coulomb]
        k = max(len(ts), len(tc))
        ts = ts * k if len(ts) == 1 else ts
        tc = tc * k if len(tc) == 1 else tc
        for i, (a, b) in enumerate(zip(ts, tc)):
            if a < b:
                raise ValueError(f"friction.tau_static ({a}) must be >= friction.tau_coulomb ({b})" + (f" on joint {i}" if k > 1 else ""))
        return self



def horizon_error(t_final: float, period: float, period_key: str, what: str) -> str | None:
    """Why ``t_final`` is not a whole number of ``period`` (with the nearest valid horizons), or None.

    The loop runs whole control periods and logs every ``log_period``: any other horizon would be
    simulated (or logged) to a different end than the one asked for."""
    r = t_final / period
    if not math.isfinite(r):
        return f"sim.t_final / {period_key} = {r} is not finite"
    k = round(r)
    if k >= 1 and abs(k * period - t_final) <= 1e-9 * t_final:
        return None
    lo, hi = math.floor(r), math.ceil(r)
    near = [f"{m * period:.12g} s" for m in sorted({max(lo, 1), max(hi, 1)})]
    return (f"sim.t_final = {t_final:.12g} s is not a whole number of {what} ({period_key} = {period:.12g} s); "
            f"nearest valid horizons: {' or '.join(near)}")


class SimConfig(_Table):
    """``[sim]``: timing and initial state."""

    t_final: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 5.0
    dt_plant: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 1e-4
    control_period: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] | None = None
    log_period: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] | None = None
    q0: AngleJ = 0.0
    qd0: RateJ = 0.0
    seed: Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)] = 0
    #: refuse a run whose memory estimate exceeds this [MiB]; default FITSMC_MEMORY_BUDGET_MB or
    #: min(4096 MiB, 50 % of the available memory) (fitsmc.simulation.memory_budget_mb)
    memory_budget_mb: Annotated[float, Field(ge=1, le=1 << 30, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _multiples(self):
        for key in ("control_period", "log_period"):
            val = getattr(self, key)
            if val is None:
                continue
            r = val / self.dt_plant
            # a subnormal dt_plant makes the ratio inf, which round() cannot take
            k = round(r) if math.isfinite(r) else 0
            if k < 1 or k > 2e9 or abs(k * self.dt_plant - val) > 1e-9 * val:
                raise ValueError(f"sim.{key} = {val:g} s must be a positive integer multiple of sim.dt_plant = {self.dt_plant:g} s")
        if self.t_final / self.dt_plant > 2e9:
            raise ValueError(f"sim.t_final / sim.dt_plant = {self.t_final / self.dt_plant:.3g} steps exceeds 2e9")
        if self.control_period is None:
            period, key, what = self.dt_plant, "sim.dt_plant", "plant steps"
        else:
            period, key, what = self.control_period, "sim.control_period", "control periods"
        for p, k, w in ((period, key, what), (self.log_period, "sim.log_period", "log periods")):
            msg = None if p is None else horizon_error(self.t_final, p, k, w)
            if msg:
                raise ValueError(msg)
        return self



# ============================================================================ nominal model


class NominalConfig(_Table):
    """``[nominal]``: the controller's (and the estimators') model, as factors on the plant.

    Link ``mass``, ``com`` (centre-of-mass vector), ``inertia`` (tensor about the COM) and
    rotor ``armature`` are scaled per joint (scalar or one value per joint); ``payload`` [kg]
    is the payload the controller assumes (default: the plant's ``arm.payload``), merged at
    the tool point after scaling.  The friction factors scale the identified ``[friction]``
    parameters for the nominal copy used by the estimators (the plant's true friction is
    ``[friction]`` times ``[plant.friction_scale]``).  All defaults: nominal = plant.
    """

    mass_scale: ScaleJ = 1.0
    com_scale: ScaleJ = 1.0
    inertia_scale: ScaleJ = 1.0
    armature_scale: ScaleJ = 1.0
    payload: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] | None = None
    sigma0_scale: ScaleJ = 1.0
    sigma1_scale: ScaleJ = 1.0
    sigma2_scale: ScaleJ = 1.0
    tau_coulomb_scale: ScaleJ = 1.0
    tau_static_scale: ScaleJ = 1.0
    omega_stribeck_scale: ScaleJ = 1.0

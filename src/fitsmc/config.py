"""TOML configuration: one table per block of Fig. 2, validated by pydantic.

Tables: ``[arm]``, ``[friction]``, ``[sim]``, ``[reference]``, ``[sensor]``, ``[observer]``,
``[estimator]``, ``[controller]``, ``[actuator]`` (with ``[actuator.disturbance]``), ``[nominal]``
(the controller's model when it differs from the plant), and for the experiments ``[compare]``
(``fitsmc compare``) and ``[montecarlo]`` (``fitsmc montecarlo``).  A missing table means the
paper's setting: exact sensors and actuators, nominal model = plant.  Every field has a type and
a range; unknown keys, NaN/inf and wrong types are errors.  :func:`load_config` raises :class:`ConfigError` (a ``ValueError``) whose message is one
line per problem naming the key, the value and the allowed range.  SI units and radians
throughout; angles may be written in degrees with the ``_deg`` variants where offered.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .metrics import AGGREGATE_METRICS

MAX_CONFIG_BYTES = 1 << 20
#: joints of the largest arm (= fitsmc.arm.model.MAX_JOINTS; a test checks they agree): per-joint
#: lists longer than this are refused before their items are validated
MAX_JOINTS = 5
#: the coarsest encoder accepted: a count of 2 pi / 64 = 0.098 rad (coarser resolves no servo task)
MIN_COUNTS_PER_REV = 64
#: the largest RED gain (Eqs. 17-18) accepted: gamma_2 h^2 at h = 1e-4 s is still 1e4, far past
#: any sampled differentiator's stability; larger gains only overflow
MAX_RED_GAIN = 1e12
#: the longest list or table a config may hold anywhere (montecarlo choice values); larger ones
#: are refused before validation, so that reporting a bad value takes bounded time
MAX_ITEMS = 1000
#: characters of a value echoed in an error message
ECHO_CHARS = 80
#: problems listed in one error message
MAX_ERRORS_SHOWN = 8


class ConfigError(ValueError):
    """Invalid configuration; ``str(err)`` names the field, the value and the allowed range."""


def _f(**kw):
    return Annotated[float, Field(allow_inf_nan=False, **kw)]


def _J(t):
    """A scalar of type ``t`` or a per-joint list of them (at most :data:`MAX_JOINTS`, checked
    before the items, so a huge bad list costs one error, not one per item)."""
    return Union[t, Annotated[list[t], Field(max_length=MAX_JOINTS)]]


Pos = _f(gt=0)
NonNeg = _f(ge=0)
Real = _f()
Exponent01 = _f(gt=0, lt=1)
PosJ = _J(Pos)
NonNegJ = _J(NonNeg)
RealJ = _J(Real)
Exp01J = _J(Exponent01)

# ---------------------------------------------------------------------------- physical ranges
# Every number a block reads has a range that keeps its output meaningful and its arithmetic
# finite (issue 9, A4).  The reasons, in SI units; docs/reliability.md lists them too.
#: joint angles a reference or an initial state may name [rad]: 16 turns; the ED-7220C's widest
#: joint spans 5.8 rad, and q^2-sized products must stay far from overflow
Angle = _f(ge=-100.0, le=100.0)
AngleJ = _J(Angle)
#: joint rates [rad/s]: 1000 rad/s is 10x any servo joint's top speed
Rate = _f(ge=-1e3, le=1e3)
RateJ = _J(Rate)
#: times inside a run [s]: the longest accepted run (sim.t_final <= 3600)
Time = _f(ge=0.0, le=3600.0)
#: periodic signals [Hz]: at most 1 MHz; the sampling rate bounds it further (a Config check)
Freq = _f(ge=0.0, le=1e6)
FreqJ = _J(Freq)
#: phases [rad]: any phase is equivalent to one in (-2 pi, 2 pi]; a bound keeps sin() exact
PhaseJ = _J(_f(ge=-100.0, le=100.0))
#: torques [N m]: 1e6 N m is 1000x the largest industrial-arm joint torque
TorqueJ = _J(_f(ge=-1e6, le=1e6))
PosTorqueJ = _J(_f(gt=0, le=1e6))
#: surface slopes and linear reaching rates [1/s]: the bandwidth range of Omega below
Slope = _f(ge=1e-3, le=1e5)
SlopeJ = _J(Slope)
#: accelerations and switching gains [rad/s^2] (SMC K, FIT-SMC beta and Upsilon_2, RED V):
#: 1e8 rad/s^2 is omega^2 at the top bandwidth 1e4 rad/s; beyond it M K overflows nothing but
#: the control is a pure chatter whose amplitude no actuator can deliver
AccelJ = _J(_f(ge=0.0, le=1e8))
PosAccelJ = _J(_f(gt=0, le=1e8))
#: boundary layers [rad/s or sliding-variable units]: below 1e-9 sat() is sign() at 64-bit
#: precision, above 1e6 the switching term never acts
LayerJ = _J(_f(ge=1e-9, le=1e6))
#: a joint's PID gains [N m/rad, N m/(rad s), N m s/rad]: what the bandwidth range (omega <= 1e5
#: rad/s, kp = 3 m omega^2, ki = m omega^3, kd = 3 m omega) gives on a 10 kg m^2 joint; beyond,
#: ki times an integral at the divergence limit (1e10) leaves the float range
PGainJ = _J(_f(gt=0, le=1e12))
IGainJ = _J(_f(ge=0, le=1e17))
DGainJ = _J(_f(ge=0, le=1e7))


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class ArmConfig(_Table):
    """``[arm]``: the plant arm."""

    preset: Literal["ed7220c"] = "ed7220c"
    file: str | None = None
    joints: Annotated[int, Field(ge=1, le=MAX_JOINTS, strict=True)] = 5
    payload: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 1.0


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


class StepReferenceConfig(_Table):
    """``[reference] kind = "step"`` (the default kind): q_d jumps from ``initial`` to ``final`` at ``t_step``."""

    kind: Literal["step"] = "step"
    initial: AngleJ = 0.0
    final: AngleJ = 1.0
    t_step: Time = 0.0


class QuinticReferenceConfig(_Table):
    """``[reference] kind = "quintic"``: minimum-jerk move from ``initial`` to ``final`` [rad],
    starting at ``t_start`` [s] and lasting ``duration`` [s] (zero velocity and acceleration at both ends)."""

    kind: Literal["quintic"]
    initial: AngleJ = 0.0
    final: AngleJ = 1.0
    t_start: Time = 0.0
    duration: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 1.0


class SineReferenceConfig(_Table):
    """``[reference] kind = "sine"``: q_d = offset + amplitude sin(2 pi frequency t + phase)
    [rad, rad, Hz, rad]."""

    kind: Literal["sine"]
    offset: AngleJ = 0.0
    amplitude: AngleJ = 0.1
    frequency: FreqJ = 0.5
    phase: PhaseJ = 0.0


# ============================================================================ sensor / actuator
class IdealSensorConfig(_Table):
    """``[sensor] kind = "ideal"`` (default): exact joint angles (the paper)."""

    kind: Literal["ideal"]


class EncoderConfig(_Table):
    """``[sensor] kind = "encoder"``: q_meas = quantise(q + noise), delayed by ``delay`` samples.

    ``counts_per_rev`` counts per joint revolution (0 = not quantised), ``noise_std`` [rad]
    (Gaussian, drawn from ``np.random.default_rng(seed)``; ``seed`` defaults to ``sim.seed``),
    ``delay`` in control samples.

    Ranges: ``counts_per_rev`` 0 or >= 64 (a count of at most 0.1 rad: coarser cannot resolve a
    servo task; the reference's move must also span a count, a Config check) up to 1e9 (a count
    of 6e-9 rad, beyond any encoder); ``noise_std`` <= 0.1 rad (5.7 deg: a larger noise hides
    any commanded motion; a Config check also compares it with the move); ``delay`` shorter
    than the run.
    """

    kind: Literal["encoder"]
    counts_per_rev: _J(_f(ge=0, le=1e9)) = 0.0
    noise_std: _J(_f(ge=0, le=0.1)) = 0.0
    delay: Annotated[int, Field(ge=0, le=10_000, strict=True)] = 0
    seed: Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)] | None = None


class IdealActuatorConfig(_Table):
    """``[actuator] kind = "ideal"`` (default): tau = tau_cmd (the paper)."""

    kind: Literal["ideal"]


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


class LimitedActuatorConfig(_Table):
    """``[actuator] kind = "limited"``: |tau| <= ``torque_limit`` [N m], |d tau/dt| <=
    ``rate_limit`` [N m/s] (omitted = no limit), plus ``[actuator.disturbance]``."""

    kind: Literal["limited"]
    torque_limit: PosTorqueJ | None = None
    #: [N m/s]: 1e9 N m/s reaches the largest torque in 1 ms
    rate_limit: _J(_f(gt=0, le=1e9)) | None = None
    disturbance: Disturbance = NoDisturbanceConfig(kind="none")


# ============================================================================ nominal model
Scale = Annotated[float, Field(ge=1e-3, le=100, allow_inf_nan=False)]
ScaleJ = _J(Scale)


class NominalConfig(_Table):
    """``[nominal]``: the controller's (and the estimators') model, as factors on the plant.

    Link ``mass``, ``com`` (centre-of-mass vector), ``inertia`` (tensor about the COM) and
    rotor ``armature`` are scaled per joint (scalar or one value per joint); ``payload`` [kg]
    is the payload the controller assumes (default: the plant's ``arm.payload``), merged at
    the tool point after scaling.  The friction factors scale the plant's LuGre parameters
    for the nominal copy used by the estimators.  All defaults: nominal = plant.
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


#: closed-loop bandwidths [rad/s]: gains are omega^2 and omega^3 times inertias, so the range
#: keeps them finite and non-zero (omega = 5e-324 squared underflows to a zero gain)
Omega = _f(ge=1e-3, le=1e5)
OmegaJ = _J(Omega)


class CTCConfig(_Table):
    """``[controller] kind = "ctc"``: computed-torque PD."""

    kind: Literal["ctc"]
    omega: OmegaJ = 20.0
    #: damping ratio: 1e-3 (nearly undamped) to 100 (100x overdamped; kd = 2 zeta omega stays finite)
    zeta: _J(_f(ge=1e-3, le=100.0)) = 1.0


class FITSMCConfig(_Table):
    """``[controller] kind = "fitsmc"``: the paper's FIT-SMC (Eqs. 27-38 corrected)."""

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


class PIDConfig(_Table):
    """``[controller] kind = "pid"``: PID + nominal gravity compensation (clamped integrator).

    Gains ``kp`` [N m/rad], ``ki`` [N m/(rad s)], ``kd`` [N m s/rad] all three or none; without
    them a triple pole at ``-omega`` [rad/s] on each joint's nominal M_ii(q0) sets them.
    ``integral_limit`` [N m] bounds |ki I| (anti-windup).
    """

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


class SMCConfig(_Table):
    """``[controller] kind = "smc"``: classical SMC, s = e_dot + alpha e,
    tau = M (qdd_d - alpha e_dot - switch_gain sw(s / boundary_layer)) + C qd + G.

    Defaults (see fitsmc.controller.smc): ``alpha`` [1/s] as FIT-SMC's surface slope in the
    paper preset; ``switch_gain`` K [rad/s^2] >= 1.5 x the largest acceleration the Table 2
    stiction produces on the ED-7220C (8.9 N m / M_44 ~ 0.083 kg m^2 ~ 107 rad/s^2, wrist pitch)
    rounded up to 150; ``boundary_layer`` phi [rad/s] so that the layer's bandwidth K/phi = 300/s
    stays below a third of a 1 kHz sampling rate.
    """

    kind: Literal["smc"]
    alpha: SlopeJ = 30.0
    switch_gain: AccelJ = 150.0
    boundary_layer: LayerJ = 0.5
    switch: Literal["sat", "tanh", "sign"] = "sat"


class TrueStateConfig(_Table):
    """``[observer] kind = "true_state"``: the plant's exact q, qd (oracle; flagged in reports)."""

    kind: Literal["true_state"]


class REDConfig(_Table):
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


class LevantConfig(_Table):
    """``[observer] kind = "levant"``: fixed-gain Levant differentiator."""

    kind: Literal["levant"]
    method: Literal["implicit", "euler"] = "implicit"
    #: L [rad/s^2]: the acceleration bound, as RED's accel_bound
    lipschitz: PosAccelJ = 500.0


class BackwardDifferenceConfig(_Table):
    """``[observer] kind = "backward_difference"``: differenced encoder position."""

    kind: Literal["backward_difference"]
    #: [s]: a filter slower than 10 s passes no motion of a servo task
    filter_time_constant: _f(ge=0, le=10.0) = 0.0


class NoEstimatorConfig(_Table):
    kind: Literal["none"]


class IdealEstimatorConfig(_Table):
    """``[estimator] kind = "ideal"``: the true friction torque (upper bound; reads plant truth)."""

    kind: Literal["ideal"]


class LuGreObserverConfig(_Table):
    """``[estimator] kind = "lugre_observer"``: nominal LuGre copy (friction table = nominal)."""

    kind: Literal["lugre_observer"]


class NNEstimatorConfig(_Table):
    """``[estimator] kind = "nn"``: 3-10-1 FFNN per joint with Eq. 56 adaptation (sign corrected)."""

    kind: Literal["nn"]
    inputs: Literal["observer", "paper"] = "observer"
    #: zeta_1 (the paper: 1e-3) and the leakage [1/s per zeta]: up to 1e3, beyond which the
    #: forward-Euler weight update (Eq. 56) at any control period is unstable for unit features
    adapt_rate: _f(ge=0, le=1e3) = 0.0
    leakage: _f(ge=0, le=1e3) = 0.0
    hidden_units: Annotated[int, Field(ge=1, le=200, strict=True)] = 10
    train_seed: Annotated[int, Field(ge=0, le=2**32 - 1, strict=True)] = 0
    train_duration: Annotated[float, Field(gt=0, le=600, allow_inf_nan=False)] = 20.0
    train_v_max: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = 10.0
    file: str | None = None


Controller = Annotated[Union[CTCConfig, FITSMCConfig, PIDConfig, SMCConfig], Field(discriminator="kind")]
Reference = Annotated[Union[StepReferenceConfig, QuinticReferenceConfig, SineReferenceConfig], Field(discriminator="kind")]
Sensor = Annotated[Union[IdealSensorConfig, EncoderConfig], Field(discriminator="kind")]
Actuator = Annotated[Union[IdealActuatorConfig, LimitedActuatorConfig], Field(discriminator="kind")]
Observer = Annotated[Union[TrueStateConfig, REDConfig, LevantConfig, BackwardDifferenceConfig], Field(discriminator="kind")]
Estimator = Annotated[Union[NoEstimatorConfig, IdealEstimatorConfig, LuGreObserverConfig, NNEstimatorConfig], Field(discriminator="kind")]


# ============================================================================ experiments
#: controller variants of ``fitsmc compare`` / ``fitsmc montecarlo`` (see fitsmc.compare)
COMPARE_CONTROLLERS = ("pid", "ctc", "smc", "fitsmc", "fitsmc_nocomp", "fitsmc_ideal")
#: per-run metrics a Monte Carlo target may bound (value <= target): the aggregates of
#: fitsmc.metrics.evaluate_run, the one metrics definition of every command
TARGET_METRICS = AGGREGATE_METRICS

_GAIN_TABLES = {"pid": PIDConfig, "ctc": CTCConfig, "smc": SMCConfig, "fitsmc": FITSMCConfig}


class CompareConfig(_Table):
    """``[compare]``: ``controllers`` to run (default: all of :data:`COMPARE_CONTROLLERS`) and
    optional gain tables ``[compare.pid]``, ``[compare.ctc]``, ``[compare.smc]``,
    ``[compare.fitsmc]`` (the fields of the ``[controller]`` table of that kind; ``kind`` may
    be left out).  A variant without a table uses ``[controller]`` when it is of that kind,
    else the defaults (documented in fitsmc.compare)."""

    controllers: Annotated[list[Literal[COMPARE_CONTROLLERS]], Field(max_length=len(COMPARE_CONTROLLERS))] = list(COMPARE_CONTROLLERS)
    pid: PIDConfig | None = None
    ctc: CTCConfig | None = None
    smc: SMCConfig | None = None
    fitsmc: FITSMCConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _kind_optional(cls, data):
        if isinstance(data, dict):
            data = dict(data)
            for key in _GAIN_TABLES:
                if isinstance(data.get(key), dict) and "kind" not in data[key]:
                    data[key] = {"kind": key, **data[key]}
        return data

    @model_validator(mode="after")
    def _unique(self):
        if not self.controllers:
            raise ValueError("compare.controllers must name at least one of " + ", ".join(COMPARE_CONTROLLERS))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"compare.controllers must not repeat a name, got {self.controllers}")
        return self


class _Dist(_Table):
    per_joint: bool = False


class UniformDist(_Dist):
    """``{dist = "uniform", low, high}``: uniform on [low, high)."""

    dist: Literal["uniform"]
    low: Real
    high: Real

    @model_validator(mode="after")
    def _order(self):
        if not self.low <= self.high:
            raise ValueError(f"high ({self.high}) must be >= low ({self.low})")
        return self


class NormalDist(_Dist):
    """``{dist = "normal", mean, std, low?, high?}``: Gaussian, clipped to [low, high] when given."""

    dist: Literal["normal"]
    mean: Real
    std: NonNeg
    low: Real | None = None
    high: Real | None = None

    @model_validator(mode="after")
    def _order(self):
        if self.low is not None and self.high is not None and not self.low <= self.high:
            raise ValueError(f"high ({self.high}) must be >= low ({self.low})")
        return self


class LogUniformDist(_Dist):
    """``{dist = "loguniform", low, high}``: log-uniform on [low, high), 0 < low <= high."""

    dist: Literal["loguniform"]
    low: Pos
    high: Pos

    @model_validator(mode="after")
    def _order(self):
        if not self.low <= self.high:
            raise ValueError(f"high ({self.high}) must be >= low ({self.low})")
        return self


class ChoiceDist(_Dist):
    """``{dist = "choice", values = [...]}``: one of the values, equally likely."""

    dist: Literal["choice"]
    values: Annotated[list[Real], Field(min_length=1, max_length=1000)]


Distribution = Annotated[Union[UniformDist, NormalDist, LogUniformDist, ChoiceDist], Field(discriminator="dist")]
MAX_SAMPLE_KEYS = 256
SAMPLE_FORBIDDEN = ("name", "description", "montecarlo", "compare.controllers", "sensor.seed", "sim.seed")


class MonteCarloConfig(_Table):
    """``[montecarlo]``: ``seed`` (run i samples from ``np.random.default_rng([seed, i, crc32(key)])``),
    ``controllers`` evaluated on every sample (names of :data:`COMPARE_CONTROLLERS`),
    ``[montecarlo.sample]`` (dotted config key -> distribution) and ``[montecarlo.targets]``
    (metric of :data:`TARGET_METRICS` -> upper bound)."""

    seed: Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)] = 0
    controllers: Annotated[list[Literal[COMPARE_CONTROLLERS]], Field(max_length=len(COMPARE_CONTROLLERS))] = ["fitsmc"]
    sample: dict[str, Distribution] = {}
    targets: dict[str, Annotated[float, Field(allow_inf_nan=False)]] = {"final_tool_error_mm": 0.5}

    @model_validator(mode="after")
    def _names(self):
        if not self.controllers:
            raise ValueError("montecarlo.controllers must name at least one of " + ", ".join(COMPARE_CONTROLLERS))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"montecarlo.controllers must not repeat a name, got {self.controllers}")
        for key in self.targets:
            if key not in TARGET_METRICS:
                raise ValueError(f"montecarlo.targets.{key}: unknown metric; must be one of " + ", ".join(TARGET_METRICS))
        if len(self.sample) > MAX_SAMPLE_KEYS:
            raise ValueError(f"montecarlo.sample has {len(self.sample)} keys; at most {MAX_SAMPLE_KEYS} "
                             "(each is validated at its extremes for every controller before a batch)")
        for key in self.sample:
            if key in SAMPLE_FORBIDDEN or key.split(".")[0] in SAMPLE_FORBIDDEN:
                raise ValueError(f'montecarlo.sample."{key}" cannot be sampled (seeds are derived per run; '
                                 "the experiment's own settings are not run parameters)")
        return self


class Config(_Table):
    """A whole run."""

    name: str = "run"
    description: str = ""
    arm: ArmConfig = ArmConfig()
    friction: FrictionConfig = FrictionConfig()
    sim: SimConfig = SimConfig()
    reference: Reference = StepReferenceConfig()
    sensor: Sensor = IdealSensorConfig(kind="ideal")
    observer: Observer = TrueStateConfig(kind="true_state")
    estimator: Estimator = NoEstimatorConfig(kind="none")
    controller: Controller = CTCConfig(kind="ctc")
    actuator: Actuator = IdealActuatorConfig(kind="ideal")
    nominal: NominalConfig = NominalConfig()
    compare: CompareConfig = CompareConfig()
    montecarlo: MonteCarloConfig = MonteCarloConfig()

    @model_validator(mode="before")
    @classmethod
    def _default_reference_kind(cls, data):
        # configs written before the quintic and sine references had no reference.kind
        if isinstance(data, dict) and isinstance(data.get("reference"), dict) and "kind" not in data["reference"]:
            data = dict(data)
            data["reference"] = {"kind": "step", **data["reference"]}
        return data

    @model_validator(mode="after")
    def _lengths(self):
        n = self.arm.joints
        tables = [(t, getattr(self, t)) for t in ("friction", "sim", "reference", "sensor", "controller", "observer",
                                                  "estimator", "actuator", "nominal")]
        if self.actuator.kind == "limited":
            tables.append(("actuator.disturbance", self.actuator.disturbance))
        for key in _GAIN_TABLES:
            if getattr(self.compare, key) is not None:
                tables.append((f"compare.{key}", getattr(self.compare, key)))
        for table, obj in tables:
            for key, val in obj:
                if isinstance(val, list) and len(val) != n:
                    raise ValueError(f"{table}.{key} must have length {n} (arm.joints), got {len(val)}")
        self._check_nominal_friction()
        self._check_blocks()
        self._check_sample_keys()
        self._check_reference_time()
        return self

    def _check_reference_time(self):
        # a step or a move that starts at or after the horizon is never seen by the run
        ref, T = self.reference, self.sim.t_final
        key = {"step": "t_step", "quintic": "t_start"}.get(ref.kind)
        if key is not None and getattr(ref, key) >= T:
            raise ValueError(f"reference.{key} = {getattr(ref, key):g} s must be < sim.t_final = {T:g} s "
                             f"(the {ref.kind} would start after the run ends)")

    def _check_blocks(self):
        """Ranges that depend on more than one table (issue 9, A4): a sensor must resolve the
        commanded motion, periodic signals must lie below the Nyquist rate that samples them,
        a delay must be shorter than the run, and RED's Eq. 17-18 gains must be finite."""
        n, sim, ref, sen = self.arm.joints, self.sim, self.reference, self.sensor
        period = sim.control_period or sim.dt_plant
        if ref.kind == "sine":
            move = [2 * abs(a) for a in _vec(ref.amplitude, n)]
            for j, f in enumerate(_vec(ref.frequency, n)):
                if f >= 0.5 / period:
                    raise ValueError(f"reference.frequency = {f:g} Hz on joint {j} must be below the controller's "
                                     f"Nyquist rate 0.5 / control_period = {0.5 / period:g} Hz")
        else:
            move = [abs(b - a) for a, b in zip(_vec(ref.initial, n), _vec(ref.final, n))]
        if ref.kind == "quintic" and ref.duration < period:
            # qdd_d peaks at 5.77 (final - initial) / duration^2: a move shorter than one
            # control period is a step the controller never sees, with a huge feedforward
            raise ValueError(f"reference.duration = {ref.duration:g} s must be at least one control period "
                             f"({period:g} s); a shorter move is a step (reference.kind = \"step\")")
        if sen.kind == "encoder":
            for j, (cpr, sd) in enumerate(zip(_vec(sen.counts_per_rev, n), _vec(sen.noise_std, n))):
                if 0 < cpr < MIN_COUNTS_PER_REV:
                    raise ValueError(f"sensor.counts_per_rev = {cpr:g} on joint {j} must be 0 (not quantised) or >= "
                                     f"{MIN_COUNTS_PER_REV} (a count of at most {2 * math.pi / MIN_COUNTS_PER_REV:.3g} rad)")
                if cpr > 0 and move[j] > 0 and 2 * math.pi / cpr > move[j]:
                    raise ValueError(f"sensor.counts_per_rev = {cpr:g} on joint {j}: one count ({2 * math.pi / cpr:.3g} rad) "
                                     f"is larger than the reference's motion ({move[j]:.3g} rad); it must be >= "
                                     f"{2 * math.pi / move[j]:.4g}")
                if sd > 0 and move[j] > 0 and sd >= move[j]:
                    raise ValueError(f"sensor.noise_std = {sd:g} rad on joint {j} must be smaller than the reference's "
                                     f"motion ({move[j]:.3g} rad)")
            if sen.delay > 0 and sen.delay * period >= sim.t_final:
                raise ValueError(f"sensor.delay = {sen.delay} samples ({sen.delay * period:g} s) must be shorter than "
                                 f"the run (sim.t_final = {sim.t_final:g} s)")
        act = self.actuator
        if act.kind == "limited" and act.disturbance.kind == "sine":
            for j, f in enumerate(_vec(act.disturbance.frequency, n)):
                if f >= 0.5 / sim.dt_plant:
                    raise ValueError(f"actuator.disturbance.frequency = {f:g} Hz on joint {j} must be below the plant "
                                     f"step's Nyquist rate 0.5 / sim.dt_plant = {0.5 / sim.dt_plant:g} Hz")
        obs = self.observer
        if obs.kind == "red":
            # Eqs. 17-18 at V = accel_bound (fitsmc.observer.red_gains; the run raises V with |qd|)
            for j, (chi, e, b, v) in enumerate(zip(_vec(obs.offset, n), _vec(obs.eps, n), _vec(obs.beta, n),
                                                    _vec(obs.accel_bound, n))):
                g1 = chi + (v * v / (2 * e) + 2 * e * (b + 4 * e * e) + 4 * e * v) / b
                g2 = 2 * e * g1 + b + 4 * e * e
                if not max(g1, g2) <= MAX_RED_GAIN:
                    raise ValueError(f"observer: the Eq. 17-18 gains on joint {j} (gamma_1 = {g1:.3g}, gamma_2 = {g2:.3g}) "
                                     f"exceed {MAX_RED_GAIN:g}; lower observer.eps or observer.accel_bound, or raise "
                                     f"observer.beta (offset = {chi:g}, eps = {e:g}, beta = {b:g}, accel_bound = {v:g})")

    def _check_nominal_friction(self):
        n = self.arm.joints
        f, m = self.friction, self.nominal
        ts = [a * b for a, b in zip(_vec(f.tau_static, n), _vec(m.tau_static_scale, n))]
        tc = [a * b for a, b in zip(_vec(f.tau_coulomb, n), _vec(m.tau_coulomb_scale, n))]
        for i, (a, b) in enumerate(zip(ts, tc)):
            if a < b:
                raise ValueError(f"nominal.tau_static_scale: the nominal tau_static ({a:g} N m) must be >= the nominal "
                                 f"tau_coulomb ({b:g} N m) on joint {i}")

    def _check_sample_keys(self):
        mc_kinds = {"fitsmc" if c.startswith("fitsmc") else c for c in self.montecarlo.controllers}
        for key in self.montecarlo.sample:
            obj = self
            parts = key.split(".")
            where = f'montecarlo.sample."{key}"'
            if len(parts) < 2 or not all(parts):
                raise ValueError(f"{where}: must be a dotted config key such as \"nominal.mass_scale\"")
            if parts[0] == "controller":
                # every controller of a batch takes its gains from [compare.<kind>] (else from
                # [controller] when of that kind): a [controller] key would reach one kind only,
                # or silently none, so gains are sampled per controller kind
                has = sorted(k for k in mc_kinds if parts[1] in _GAIN_TABLES[k].model_fields)
                hint = ("write " + " or ".join(f'"compare.{k}.{".".join(parts[1:])}"' for k in has) if has else
                        f"and no controller kind of the batch has a gain {parts[1]!r}")
                raise ValueError(f"{where}: controller gains are sampled per controller kind, {hint} "
                                 f"(montecarlo.controllers = {list(self.montecarlo.controllers)})")
            if parts[0] == "compare" and parts[1] in _GAIN_TABLES:
                kind = parts[1]
                if kind not in mc_kinds:
                    raise ValueError(f"{where}: no controller of montecarlo.controllers "
                                     f"({', '.join(self.montecarlo.controllers)}) is of kind {kind}: nothing would use it")
                table = getattr(self.compare, kind)
                if table is None:
                    # the gains that kind runs with: [controller] when of that kind, else the defaults
                    table = self.controller if self.controller.kind == kind else _GAIN_TABLES[kind](kind=kind)
                obj, parts, done = table, parts[2:], parts[:2]
                if not parts:
                    raise ValueError(f"{where}: must name a gain of the table, e.g. \"compare.{kind}.{next(iter(_GAIN_TABLES[kind].model_fields))}\"")
            else:
                done = []
            if parts and parts[0] == "estimator" and not done and "fitsmc" not in self.montecarlo.controllers:
                raise ValueError(f"{where}: only the controller fitsmc uses [estimator] and montecarlo.controllers "
                                 f"({', '.join(self.montecarlo.controllers)}) does not run it: nothing would use it")
            for k, part in enumerate(parts):
                fields = type(obj).model_fields if isinstance(obj, BaseModel) else {}
                if part not in fields:
                    known = ", ".join(sorted(fields)) or "(none: not a table)"
                    path = done + parts[:k]
                    raise ValueError(f"{where}: {'.'.join(path + [part])} is not a key of this config "
                                     f"(keys of {'.'.join(path) or 'the top level'}: {known})")
                obj = getattr(obj, part)
            if isinstance(obj, BaseModel) or isinstance(obj, str) or isinstance(obj, bool):
                raise ValueError(f"{where}: {key} is not a number (cannot be sampled)")


def _vec(v, n: int) -> list:
    """A scalar or per-joint config value as a list of ``n`` floats."""
    if isinstance(v, list):
        return [float(x) for x in (v * n if len(v) == 1 else v)]
    return [float(v)] * n


def _union_members(annotation) -> list:
    """The pydantic model classes an annotation admits (through Annotated, Optional, Union)."""
    out = []
    stack = [annotation]
    while stack:
        a = stack.pop(0)
        if isinstance(a, type) and issubclass(a, BaseModel):
            out.append(a)
            continue
        stack.extend(get_args(a))
    return out


def _tag_field(members) -> str | None:
    """The discriminator shared by a union's members ("kind" or "dist"), or None."""
    for name in ("kind", "dist"):
        if members and all(name in m.model_fields for m in members):
            return name
    return None


def _tags(members, disc) -> list:
    out = []
    for m in members:
        out += list(get_args(m.model_fields[disc].annotation))
    return out


def _walk(loc):
    """Clean an error location: drop the union tags pydantic inserts after a discriminated
    table (``controller.fitsmc.alpha`` -> ``controller.alpha``), quote dict keys with dots,
    and return the union (allowed tags, discriminator) found at the end of the path."""
    out = []
    cls = Config
    members, disc = [], None
    i = 0
    while i < len(loc):
        part = str(loc[i])
        i += 1
        if part.startswith(("float", "list[", "constrained", "function-", "int", "str", "bool", "dict[", "none")) and cls is None:
            continue
        fields = getattr(cls, "model_fields", None) if cls is not None else None
        if fields is None or part not in fields:
            if part.startswith(("float", "list[", "constrained", "function-")):
                continue
            out.append(f'"{part}"' if "." in part else part)
            cls, members, disc = None, [], None
            continue
        out.append(part)
        ann = fields[part].annotation
        if get_origin(ann) is dict or any(get_origin(x) is dict for x in get_args(ann)):
            # dict[str, X]: the next element is the user's key, then X
            dict_ann = ann if get_origin(ann) is dict else next(x for x in get_args(ann) if get_origin(x) is dict)
            if i < len(loc):
                key = str(loc[i])
                i += 1
                out.append(f'"{key}"' if "." in key else key)
            ann = get_args(dict_ann)[1]
        members = _union_members(ann)
        disc = _tag_field(members) if len(members) > 1 else None
        if disc is not None and i < len(loc) and loc[i] in _tags(members, disc):
            tag = loc[i]
            i += 1
            cls = next(m for m in members if tag in get_args(m.model_fields[disc].annotation))
            members, disc = [], None
        elif len(members) == 1:
            cls = members[0]
            members, disc = ([], None)
        else:
            cls = None
    return out, members, disc


def _kinds(table: str) -> list:
    """The ``kind`` values a table accepts (the tags of its discriminated union)."""
    field = Config.model_fields.get(table)
    if field is None:
        return []
    members = _union_members(field.annotation)
    disc = _tag_field(members)
    return _tags(members, disc) if disc else []


_BOUNDS = {"greater_than": ("greater than", "gt"), "greater_than_equal": ("greater than or equal to", "ge"),
           "less_than": ("less than", "lt"), "less_than_equal": ("less than or equal to", "le")}


def _shown(val, limit: int = ECHO_CHARS) -> str:
    """``repr(val)`` cut to ``limit`` characters with "..."; long lists and tables are summarised
    from their first items, so the cost does not grow with the value's size."""
    if isinstance(val, (list, tuple)) and len(val) > 8:
        text = "[" + ", ".join(_shown(v, 20) for v in val[:4]) + f", ... ({len(val)} items)]"
    elif isinstance(val, dict) and len(val) > 8:
        text = "{" + ", ".join(f"{_shown(k, 20)}: {_shown(v, 20)}" for k, v in list(val.items())[:4]) + f", ... ({len(val)} keys)}}"
    elif isinstance(val, str) and len(val) > limit:
        text = repr(val[:limit])
    else:
        text = repr(val)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _check_sizes(data: dict, source: str) -> None:
    """Refuse a list or table longer than :data:`MAX_ITEMS` anywhere in ``data`` before
    validation (one pass, no recursion), so a huge bad value is reported in bounded time."""
    stack = [((), data)]
    while stack:
        path, obj = stack.pop()
        if isinstance(obj, dict):
            items = obj.items()
        elif isinstance(obj, list):
            items = enumerate(obj)
        else:
            continue
        if len(obj) > MAX_ITEMS:
            key = ".".join(_shown(str(p), 40).strip("'") for p in path) or "(root)"
            what = "list" if isinstance(obj, list) else "table"
            raise ConfigError(f"{source}: {key}: a {what} of {len(obj)} items; a config holds at most {MAX_ITEMS} "
                              f"(per-joint lists at most {MAX_JOINTS}) (got {_shown(obj)})")
        for k, v in items:
            if isinstance(v, (dict, list)):
                stack.append((path + (k,), v))


def _format_errors(err: ValidationError, source: str) -> str:
    entries = []
    for e in err.errors(include_url=False):
        loc, members, disc = _walk(list(e["loc"]))
        key = ".".join('""' if x == "" else x for x in loc) or "(root)"
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (not allowed)"
        if e["type"] in _BOUNDS and "ctx" in e:
            op, name = _BOUNDS[e["type"]]
            bound = e["ctx"].get(name)
            if isinstance(bound, (int, float)):
                msg = f"must be {op} {bound:g}"
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            # the discriminator is the key at fault: name it and list the implementations
            disc = disc or "kind"
            key += f".{disc}"
            allowed = ", ".join(repr(k) for k in (_tags(members, disc) if members else []))
            tag = (e.get("ctx") or {}).get("tag")
            msg = (f"must be one of {allowed}" + (f" (got {_shown(tag)})" if tag is not None else " (missing)"))
        if e["type"] == "too_long" and "ctx" in e:
            mx = e["ctx"].get("max_length")
            msg = (f"must have at most {mx} items" + (" (one per joint)" if mx == MAX_JOINTS else "")
                   + f", got {e['ctx'].get('actual_length')}")
        val = e.get("input")
        shown = "" if e["type"] in ("missing", "too_long") or isinstance(val, dict) else f" (got {_shown(val)})"
        key = key if len(key) <= 2 * ECHO_CHARS else key[:2 * ECHO_CHARS - 3] + "..."
        if e["type"] == "value_error" and (msg.startswith(key + ".") or (key == "(root)" and "." in msg.split(" ", 1)[0])):
            # validators of a table name the dotted keys themselves
            entries.append((key, e["type"], val, f"{source}: {msg}"))
            continue
        entries.append((key, e["type"], val, f"{source}: {key}: {msg}{shown}"))
    # a "scalar or per-joint list" field reports one error per union member: keep the one that
    # matches what was written (a list's error for a list, the scalar's for a scalar)
    keys_with_more = {}
    for key, typ, val, _ in entries:
        keys_with_more[key] = keys_with_more.get(key, 0) + 1
        # an error inside a list item (key.2) also counts against the list's key
        parent = key.rsplit(".", 1)[0] if "." in key and key.rsplit(".", 1)[1].isdigit() else None
        if parent is not None:
            keys_with_more[parent] = keys_with_more.get(parent, 0) + 1
    lines, seen = [], set()
    for key, typ, val, line in entries:
        if keys_with_more.get(key, 0) > 1:
            if typ == "list_type" and not isinstance(val, list):
                continue
            if typ in ("float_type", "int_type", "bool_type") and isinstance(val, list):
                continue
        if len(line) > 4 * ECHO_CHARS:
            # a validator's message that quotes a long user key or value
            line = line[:4 * ECHO_CHARS - 3] + "..."
        if line not in seen:
            seen.add(line)
            lines.append(line)
    k = MAX_ERRORS_SHOWN
    return "\n".join(lines[:k]) + (f"\n... and {len(lines) - k} more" if len(lines) > k else "")


def parse_config(data: dict, source: str = "config") -> Config:
    """Validate an already-parsed TOML mapping."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a table, got {type(data).__name__}")
    _check_sizes(data, source)
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, source)) from None


#: config keys that name files; relative paths resolve against the folder of the config file
FILE_KEYS = (("arm", "file"), ("estimator", "file"))


def resolve_files(cfg: Config, folder: Path | None, source: str = "config") -> Config:
    """``cfg`` with every file key (:data:`FILE_KEYS`) made absolute and checked to exist.

    A relative path resolves against ``folder`` (the folder of the config file that names it);
    ``folder=None`` (a bundled config, or one built from a dict) resolves against the working
    directory.  A missing file is a :class:`ConfigError` naming the key, the value written and
    the resolved path."""
    for table, key in FILE_KEYS:
        sub = getattr(cfg, table)
        val = getattr(sub, key, None)
        if val is None:
            continue
        p = Path(val)
        where = ""
        if not p.is_absolute():
            if folder is None:
                where = " (relative to the working directory: the config has no folder)"
                p = Path.cwd() / p
            else:
                where = f" (relative to the config's folder {folder})"
                p = folder / p
        if not p.is_file():
            raise ConfigError(f"{source}: {table}.{key} = {_shown(val)}: no such file {p}{where}")
        cfg = cfg.model_copy(update={table: sub.model_copy(update={key: str(p)})})
    return cfg


def load_config(path) -> Config:
    """Read, size-check (<= 1 MiB), parse and validate a TOML config file.

    Relative ``arm.file`` and ``estimator.file`` resolve against the config file's folder
    (absolute paths are kept; a bundled config that is not a file on disk has no folder: the
    working directory is used and an error says so); the returned config holds absolute paths."""
    from .io import read_toml

    data = read_toml(path, kind="config", limit=MAX_CONFIG_BYTES, error=ConfigError)
    if isinstance(path, (str, bytes)) or hasattr(path, "__fspath__"):
        import os

        p = Path(os.fsdecode(path))
        source, folder = str(p), p.absolute().parent
    else:
        source, folder = str(path), None
    return resolve_files(parse_config(data, source=source), folder, source)


def config_to_dict(cfg: Config) -> dict:
    """JSON-ready dict of a validated config (for results and hashes)."""
    return cfg.model_dump(mode="json")


"""Assemble a run from a validated :class:`~fitsmc.config.Config`: plant, blocks, timing.

This is the only place that turns config tables into block objects, so the CLI, the paper
experiment and the Python API build identical runs from identical configs.

The plant is the configured ``[arm]`` and ``[friction]``; the controller and the estimators get
the *nominal* model of ``[nominal]`` (:func:`build_nominal`).  Without a ``[nominal]`` table (or
with every factor 1 and the plant's payload) the nominal model is the plant's own object, as in
the paper.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import config as C
from .arm import Arm, load_preset
from .arm.model import combine_bodies
from .controller import FITSMC, PID, SMC, ComputedTorque
from .estimator import IdealCompensation, LuGreObserver, NNCompensation, NoCompensation
from .friction import LuGre
from .observer import RED, BackwardDifference, Levant, TrueState
from .reference import Quintic, Sine, Step
from .sensors import Encoder, IdealActuator, IdealEncoder, LimitedActuator
from .simulation import SimResult, check_memory, estimate_memory, simulate


@dataclass
class Run:
    """Everything :func:`fitsmc.simulation.simulate` needs, built from a config."""

    config: C.Config
    arm: Arm
    friction: LuGre
    nominal_arm: Arm
    nominal_friction: LuGre
    blocks: dict

    def simulate(self, *, throw: bool = True, **overrides) -> SimResult:
        s = self.config.sim
        kw = dict(
            t_final=s.t_final, dt_plant=s.dt_plant, control_period=s.control_period,
            log_period=s.log_period, q0=_vec(s.q0, self.arm.n), qd0=_vec(s.qd0, self.arm.n),
            throw=throw, config=C.config_to_dict(self.config), seed=s.seed,
            memory_budget_mb=s.memory_budget_mb,
        )
        kw.update(self.blocks)
        kw.update(overrides)
        res = simulate(self.arm, self.friction, **kw)
        act = kw["actuator"]
        if isinstance(act, LimitedActuator) and act.has_disturbance:
            # res.tau is drive torque + disturbance; keep the disturbance beside it
            res.signals["disturbance"] = act.logged_disturbance(res)
        return res

    def drive_torque(self, res: SimResult) -> np.ndarray:
        """The actuator's own torque in ``res`` (K, n) [N m]: ``res.tau`` without the external
        disturbance (``res.tau`` itself when there is none)."""
        d = res.signals.get("disturbance")
        return res.tau if d is None else res.tau - d


def _vec(v, n):
    return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()


def _existing_file(key: str, path: str) -> str:
    # a missing file is an input error naming its key and the path it resolved to
    # (FileNotFoundError is no ValueError); load_config has made relative paths absolute
    # against the config's folder, a config built from a dict resolves against the cwd
    resolved = Path(path).absolute()
    if not resolved.is_file():
        how = "" if Path(path).is_absolute() else " (relative to the working directory)"
        raise ValueError(f"{key} = {path!r}: no such file {resolved}{how}")
    return str(resolved)


def build_arm(cfg: C.ArmConfig, *, payload: float | None = None) -> Arm:
    """The arm of ``[arm]`` (``payload`` overrides ``arm.payload``).

    An arm file must have at least ``arm.joints`` joints (fewer are locked, never added) and at
    most :data:`fitsmc.arm.model.MAX_JOINTS`; both are refused with the counts, never cut."""
    p = cfg.payload if payload is None else payload
    if cfg.file is None:
        return load_preset(cfg.preset, joints=cfg.joints, payload=p)
    path = _existing_file("arm.file", cfg.file)
    try:
        return Arm.from_file(path, joints=cfg.joints, payload=p)
    except ValueError as exc:
        if str(exc).startswith("joints must be"):
            n_file = str(exc).split("[1, ", 1)[1].split("]", 1)[0]
            default = "" if "joints" in cfg.model_fields_set else " (the default)"
            raise ValueError(f"arm.joints = {cfg.joints}{default} is more than the {n_file} joints of arm.file "
                             f"{path}; set arm.joints to at most {n_file}") from None
        raise


def _scale(v, n):
    return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()


def build_nominal_arm(arm_cfg: C.ArmConfig, nom: C.NominalConfig) -> Arm:
    """The controller's arm: the configured arm without payload, its links scaled, then the
    nominal payload merged at the tool point.

    Per link i: ``mass_i * mass_scale_i``, ``com_i * com_scale_i``, ``inertia_i *
    inertia_scale_i`` (about the COM), ``armature_i * armature_scale_i``; the payload
    (``nominal.payload``, default ``arm.payload``) is a point mass at the tool point, combined
    with the last link exactly as :meth:`fitsmc.arm.Arm.from_file` combines the plant's.  With
    every factor 1 and the plant's payload the arrays equal the plant's bit for bit.
    """
    base = build_arm(arm_cfg, payload=0.0)
    n = base.n
    mass = base.mass * _scale(nom.mass_scale, n)
    com = base.com * _scale(nom.com_scale, n)[:, None]
    inertia = base.inertia * _scale(nom.inertia_scale, n)[:, None, None]
    armature = base.armature * _scale(nom.armature_scale, n)
    payload = arm_cfg.payload if nom.payload is None else nom.payload
    if payload > 0:
        m, c, I = combine_bodies(mass[-1], com[-1], inertia[-1], payload, base.tool_offset, np.zeros((3, 3)))
        mass[-1], com[-1], inertia[-1] = m, c, I
    return base.replace(name=base.name + "-nominal", mass=mass, com=com, inertia=inertia, armature=armature,
                        payload=float(payload))


def build_nominal_friction(friction: LuGre, nom: C.NominalConfig) -> LuGre:
    """The estimators' LuGre model: the plant's parameters times the ``[nominal]`` factors."""
    n = friction.n
    return LuGre(n, sigma0=friction.sigma0 * _scale(nom.sigma0_scale, n),
                 sigma1=friction.sigma1 * _scale(nom.sigma1_scale, n),
                 sigma2=friction.sigma2 * _scale(nom.sigma2_scale, n),
                 tau_coulomb=friction.tau_coulomb * _scale(nom.tau_coulomb_scale, n),
                 tau_static=friction.tau_static * _scale(nom.tau_static_scale, n),
                 omega_stribeck=friction.omega_stribeck * _scale(nom.omega_stribeck_scale, n),
                 exponent=friction.exponent, enabled=friction.enabled.astype(bool))


def build_nominal(cfg: C.Config, arm: Arm, friction: LuGre) -> tuple[Arm, LuGre]:
    """(nominal arm, nominal friction): the plant's own objects unless ``[nominal]`` changes them."""
    nom = cfg.nominal
    n = arm.n

    def ones(keys):
        return all(np.all(_scale(getattr(nom, k), n) == 1.0) for k in keys)

    nominal_arm = arm
    if not (ones(("mass_scale", "com_scale", "inertia_scale", "armature_scale"))
            and (nom.payload is None or nom.payload == cfg.arm.payload)):
        nominal_arm = build_nominal_arm(cfg.arm, nom)
    nominal_friction = friction
    if not ones(("sigma0_scale", "sigma1_scale", "sigma2_scale", "tau_coulomb_scale", "tau_static_scale",
                 "omega_stribeck_scale")):
        nominal_friction = build_nominal_friction(friction, nom)
    return nominal_arm, nominal_friction


def build_friction(cfg: C.FrictionConfig, n: int) -> LuGre:
    import warnings

    from .friction import PassivityWarning

    f = LuGre(n, sigma0=cfg.sigma0, sigma1=cfg.sigma1, sigma2=cfg.sigma2, tau_coulomb=cfg.tau_coulomb,
              tau_static=cfg.tau_static, omega_stribeck=cfg.omega_stribeck,
              exponent=cfg.stribeck_exponent, enabled=cfg.model == "lugre")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PassivityWarning)
        f.check_passivity(warn=False)
    return f


def _friction_key(f: LuGre, j: int):
    return tuple(float(getattr(f, k)[j]) for k in ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck", "exponent"))


@functools.lru_cache(maxsize=32)
def _trained_net(key, hidden_units, seed, duration, v_max):
    from .estimator.nn import train_default

    f = LuGre(1, sigma0=key[0], sigma1=key[1], sigma2=key[2], tau_coulomb=key[3], tau_static=key[4],
              omega_stribeck=key[5], exponent=key[6])
    return train_default(f, joint=0, seed=seed, duration=duration, v_max=v_max, hidden_units=hidden_units)


def build_estimator(cfg, nominal_friction: LuGre):
    n = nominal_friction.n
    if cfg.kind == "none":
        return NoCompensation(n)
    if cfg.kind == "ideal":
        return IdealCompensation(n)
    if cfg.kind == "lugre_observer":
        return LuGreObserver(nominal_friction)
    # nn: one net per joint; joints with identical nominal friction share one offline fit
    if cfg.file is not None:
        from .estimator.nn import FrictionNN

        net = FrictionNN.load(_existing_file("estimator.file", cfg.file))
        nets = [net] * n
    else:
        nets = [_trained_net(_friction_key(nominal_friction, j), cfg.hidden_units, cfg.train_seed,
                             cfg.train_duration, cfg.train_v_max) for j in range(n)]
    return NNCompensation(nets, nominal_friction, inputs=cfg.inputs, adapt_rate=cfg.adapt_rate,
                          leakage=cfg.leakage)


def build_observer(cfg, n: int):
    if cfg.kind == "true_state":
        return TrueState(n)
    if cfg.kind == "red":
        return RED(n, offset=cfg.offset, eps=cfg.eps, beta=cfg.beta, accel_bound=cfg.accel_bound,
                   accel_bound_velocity=cfg.accel_bound_velocity, method=cfg.method)
    if cfg.kind == "levant":
        return Levant(n, lipschitz=cfg.lipschitz, method=cfg.method)
    return BackwardDifference(n, filter_time_constant=cfg.filter_time_constant)


def build_controller(cfg, nominal: Arm, estimator_adapts: bool, q0=None):
    """The controller of a ``[controller]``-like table on the nominal arm; ``q0`` [rad] is the
    pose at which a PID without explicit gains reads the nominal inertia (default zeros)."""
    if cfg.kind == "ctc":
        return ComputedTorque(nominal, omega=cfg.omega, zeta=cfg.zeta)
    if cfg.kind == "pid":
        if cfg.kp is not None:
            return PID(nominal, kp=cfg.kp, ki=cfg.ki, kd=cfg.kd, integral_limit=cfg.integral_limit)
        q0 = np.zeros(nominal.n) if q0 is None else _vec(q0, nominal.n)
        return PID.from_bandwidth(nominal, q0, omega=cfg.omega, integral_limit=cfg.integral_limit)
    if cfg.kind == "smc":
        return SMC(nominal, alpha=cfg.alpha, switch_gain=cfg.switch_gain, boundary_layer=cfg.boundary_layer,
                   switch=cfg.switch)
    fb = cfg.feedback if estimator_adapts else "none"
    return FITSMC(nominal, alpha=cfg.alpha, beta=cfg.beta, exponent=cfg.exponent,
                  reaching_linear=cfg.reaching_linear, reaching_switch=cfg.reaching_switch,
                  switch=cfg.switch, boundary_layer=cfg.boundary_layer,
                  reaching_inside_mass=cfg.reaching_inside_mass, feedback=fb)


def build_reference(cfg, n: int):
    if cfg.kind == "quintic":
        return Quintic(n, _vec(cfg.initial, n), _vec(cfg.final, n), t_start=cfg.t_start, duration=cfg.duration)
    if cfg.kind == "sine":
        return Sine(n, offset=_vec(cfg.offset, n), amplitude=_vec(cfg.amplitude, n),
                    frequency=_vec(cfg.frequency, n), phase=_vec(cfg.phase, n))
    return Step(n, _vec(cfg.initial, n), _vec(cfg.final, n), cfg.t_step)


def build_sensor(cfg, n: int, sim_seed: int = 0):
    if cfg.kind == "encoder":
        return Encoder(n, counts_per_rev=_vec(cfg.counts_per_rev, n), noise_std=_vec(cfg.noise_std, n),
                       delay=cfg.delay, seed=sim_seed if cfg.seed is None else cfg.seed)
    return IdealEncoder(n)


def build_actuator(cfg, n: int):
    if cfg.kind == "limited":
        d = cfg.disturbance
        kw = {}
        if d.kind != "none":
            kw["amplitude"] = _vec(d.amplitude, n)
        if d.kind in ("step", "sine"):
            kw["t_start"] = d.t_start
        if d.kind == "sine":
            kw["frequency"] = _vec(d.frequency, n)
            kw["phase"] = _vec(d.phase, n)
        inf = float("inf")
        return LimitedActuator(n, torque_limit=inf if cfg.torque_limit is None else _vec(cfg.torque_limit, n),
                               rate_limit=inf if cfg.rate_limit is None else _vec(cfg.rate_limit, n),
                               disturbance=d.kind, **kw)
    return IdealActuator(n)


_CONTROLLER_CLASSES = {"ctc": ComputedTorque, "fitsmc": FITSMC, "pid": PID, "smc": SMC}
#: the NN estimator's offline training record is sampled at this step (fitsmc.estimator.nn.train_default)
_TRAIN_DT = 1e-4


def estimate_config_memory(cfg: C.Config, n: int | None = None) -> dict:
    """:func:`fitsmc.simulation.estimate_memory` of a config's run (logs, encoder noise table,
    NN training records), computed before anything is built."""
    n = cfg.arm.joints if n is None else n
    s = cfg.sim
    noise_joints = 0
    if cfg.sensor.kind == "encoder" and np.any(_vec(cfg.sensor.noise_std, n) > 0):
        noise_joints = n
    train = 0
    if cfg.estimator.kind == "nn" and cfg.estimator.file is None:
        # one record at a time (joints with the same friction share one fit)
        train = int(round(cfg.estimator.train_duration / _TRAIN_DT))
    return estimate_memory(n, t_final=s.t_final, dt_plant=s.dt_plant, control_period=s.control_period,
                           log_period=s.log_period,
                           n_signals=len(_CONTROLLER_CLASSES[cfg.controller.kind].signal_names),
                           noise_joints=noise_joints, training_samples=train)


def build(cfg: C.Config) -> Run:
    """Build the plant and every block of a validated config.

    A run whose memory estimate (:func:`estimate_config_memory`) exceeds the budget is refused
    here, before an NN estimator is trained or anything is allocated."""
    arm = build_arm(cfg.arm)
    n = arm.n
    try:
        estimate = estimate_config_memory(cfg, n)
    except ValueError:
        # a horizon the kernel front refuses (e.g. t_final < dt_plant) is reported by simulate(),
        # which a caller may still call with valid overrides
        estimate = None
    if estimate is not None:
        check_memory(estimate, cfg.sim.memory_budget_mb)
    friction = build_friction(cfg.friction, n)
    # the paper's controller knows the plant exactly; [nominal] makes it differ
    nominal_arm, nominal_friction = build_nominal(cfg, arm, friction)
    estimator = build_estimator(cfg.estimator, nominal_friction)
    adapts = getattr(estimator, "adapt_rate", 0.0) > 0
    blocks = dict(
        reference=build_reference(cfg.reference, n),
        sensor=build_sensor(cfg.sensor, n, cfg.sim.seed),
        observer=build_observer(cfg.observer, n),
        estimator=estimator,
        controller=build_controller(cfg.controller, nominal_arm, adapts, q0=cfg.sim.q0),
        actuator=build_actuator(cfg.actuator, n),
    )
    return Run(cfg, arm, friction, nominal_arm, nominal_friction, blocks)


def run_config(cfg: C.Config, *, throw: bool = True) -> SimResult:
    """Build and simulate a config."""
    return build(cfg).simulate(throw=throw)

"""Assemble a run from a validated :class:`~fitsmc.config.Config`: plant, blocks, timing.

This is the only place that turns a config into a run, so the CLI, the paper experiment and
the Python API build identical runs from identical configs.  Blocks are built through the block
registry (:func:`fitsmc.blocks.build_block`: the table's ``kind`` names the registered
implementation, whose config model maps its fields onto the constructor); an unregistered kind
is an error, never a fallback to a default class.

The plant is the configured ``[arm]`` and ``[friction]`` (times ``[plant.friction_scale]``, the
true friction around the identified one); the controller and the estimators get the *nominal*
model of ``[nominal]`` on the identified friction (:func:`build_nominal`).  Without a ``[nominal]`` table (or
with every factor 1 and the plant's payload) the nominal model is the plant's own object, as in
the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import config as C
from .arm import Arm, load_preset
from .arm.model import combine_bodies
from .blocks import BLOCK_ORDER, BuildContext, build_block, lookup
from .friction import LuGre
from .plant import arm_key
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
    #: (4, n) plant end stops (fitsmc.arm.stops.end_stops) or None ([plant] joint_limits)
    joint_stops: object = None

    def simulate(self, *, throw: bool = True, **overrides) -> SimResult:
        s = self.config.sim
        kw = dict(
            t_final=s.t_final, dt_plant=s.dt_plant, control_period=s.control_period,
            log_period=s.log_period, q0=_vec(s.q0, self.arm.n), qd0=_vec(s.qd0, self.arm.n),
            throw=throw, config=C.config_to_dict(self.config), seed=s.seed,
            memory_budget_mb=s.memory_budget_mb,
        )
        kw.update(self.blocks)
        kw["engine"] = self.config.plant.engine
        kw["joint_stops"] = self.joint_stops
        kw.update(overrides)
        # simulate() logs an actuator's external disturbance beside res.tau
        return simulate(self.arm, self.friction, **kw)

    def drive_torque(self, res: SimResult) -> np.ndarray:
        """The actuator's own torque in ``res`` (K, n) [N m]: ``res.tau`` without the external
        disturbance (``res.tau`` itself when there is none)."""
        d = res.signals.get("disturbance")
        return res.tau if d is None else res.tau - d


def _vec(v, n):
    return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()


def _existing_file(key: str, path: str) -> str:
    return C.existing_file(key, path)


def build_arm(cfg: C.ArmConfig, *, payload: float | None = None) -> Arm:
    """The arm of ``[arm]`` (``payload`` overrides ``arm.payload``).

    An arm file must have at least ``arm.joints`` joints (fewer are locked, never added) and at
    most :data:`fitsmc.arm.model.MAX_JOINTS`; both are refused with the counts, never cut."""
    p = cfg.payload if payload is None else payload
    if cfg.urdf is not None:
        from .arm import from_urdf

        from .arm.urdf_import import resolve_urdf_path

        path = _existing_file("arm.urdf", str(resolve_urdf_path(cfg.urdf)))
        return from_urdf(path, base_link=cfg.base_link, tip_link=cfg.tip_link, payload=p)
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
    payload = arm_cfg.payload if nom.payload is None else nom.payload
    # the controllers of one Monte Carlo run share this arm: built (and validated) once
    key = (arm_key(base), float(payload), *(np.asarray(getattr(nom, k), dtype=np.float64).tobytes()
                                            for k in ("mass_scale", "com_scale", "inertia_scale", "armature_scale")))
    hit = _NOMINAL_CACHE.get(key)
    if hit is not None:
        return hit
    n = base.n
    mass = base.mass * _scale(nom.mass_scale, n)
    com = base.com * _scale(nom.com_scale, n)[:, None]
    inertia = base.inertia * _scale(nom.inertia_scale, n)[:, None, None]
    armature = base.armature * _scale(nom.armature_scale, n)
    if payload > 0:
        m, c, I = combine_bodies(mass[-1], com[-1], inertia[-1], payload, base.tool_offset, np.zeros((3, 3)))
        mass[-1], com[-1], inertia[-1] = m, c, I
    arm = base.replace(name=base.name + "-nominal", mass=mass, com=com, inertia=inertia, armature=armature,
                       payload=float(payload))
    if len(_NOMINAL_CACHE) >= 8:
        _NOMINAL_CACHE.pop(next(iter(_NOMINAL_CACHE)))
    _NOMINAL_CACHE[key] = arm
    return arm


#: {(arm_key of the base arm, nominal payload, scale factors): nominal Arm} (Arms are immutable)
_NOMINAL_CACHE: dict = {}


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


FRICTION_PARAMS = ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck")


def build_plant_friction(identified: LuGre, scale: C.FrictionScaleConfig) -> LuGre:
    """The plant's true LuGre model: the identified ``[friction]`` parameters times the
    ``[plant.friction_scale]`` factors (the same object when every factor is 1).

    The nominal model (:func:`build_nominal`) is built from ``identified``, not from this, so
    sampling these factors changes the plant only: the controller, the estimators and the
    network trained on the nominal friction (cached by content) stay the same."""
    n = identified.n
    if all(np.all(_scale(getattr(scale, k), n) == 1.0) for k in FRICTION_PARAMS):
        return identified
    return LuGre(n, **{k: getattr(identified, k) * _scale(getattr(scale, k), n) for k in FRICTION_PARAMS},
                 exponent=identified.exponent, enabled=identified.enabled.astype(bool))


def build_nominal(cfg: C.Config, arm: Arm, friction: LuGre, identified: LuGre | None = None) -> tuple[Arm, LuGre]:
    """(nominal arm, nominal friction): the plant's own objects unless ``[nominal]`` changes them.

    ``identified``: the ``[friction]`` model before the plant's ``[plant.friction_scale]``
    (default ``friction``); the nominal friction is ``identified`` times the ``[nominal]``
    friction factors, so it never sees the plant's true friction."""
    identified = friction if identified is None else identified
    nom = cfg.nominal
    n = arm.n

    def ones(keys):
        return all(np.all(_scale(getattr(nom, k), n) == 1.0) for k in keys)

    nominal_arm = arm
    if not (ones(("mass_scale", "com_scale", "inertia_scale", "armature_scale"))
            and (nom.payload is None or nom.payload == cfg.arm.payload)):
        nominal_arm = build_nominal_arm(cfg.arm, nom)
    nominal_friction = identified
    if not ones(("sigma0_scale", "sigma1_scale", "sigma2_scale", "tau_coulomb_scale", "tau_static_scale",
                 "omega_stribeck_scale")):
        nominal_friction = build_nominal_friction(identified, nom)
    return nominal_arm, nominal_friction


def arm_friction_defaults(cfg: C.FrictionConfig, arm: Arm) -> dict:
    """LuGre keys the arm's own joint friction (URDF ``<dynamics damping friction>``) fills where
    ``[friction]`` does not set them: per joint with a nonzero value, ``sigma2`` = damping
    [N m s/rad], ``tau_coulomb`` = friction [N m] and ``tau_static`` = friction times Table 2's
    stiction/Coulomb ratio 8.875 / 6.975275.  Joints with 0 keep the config (Table 2) values."""
    out = {}
    n = arm.n
    damping = np.asarray(arm.damping, dtype=float)
    coulomb = np.asarray(arm.friction, dtype=float)
    unset = lambda k: k not in cfg.model_fields_set  # noqa: E731
    if unset("sigma2") and np.any(damping > 0):
        out["sigma2"] = np.where(damping > 0, damping, _vec(cfg.sigma2, n))
    if unset("tau_coulomb") and np.any(coulomb > 0):
        tc = np.where(coulomb > 0, coulomb, _vec(cfg.tau_coulomb, n))
        out["tau_coulomb"] = tc
        if unset("tau_static"):
            out["tau_static"] = np.where(coulomb > 0, coulomb * (8.875 / 6.975275), _vec(cfg.tau_static, n))
        else:
            out["tau_static"] = np.maximum(_vec(cfg.tau_static, n), tc)
    return out


def build_friction(cfg: C.FrictionConfig, n: int, arm: Arm | None = None) -> LuGre:
    import warnings

    from .friction import PassivityWarning

    kw = dict(sigma2=cfg.sigma2, tau_coulomb=cfg.tau_coulomb, tau_static=cfg.tau_static)
    if arm is not None:
        kw.update(arm_friction_defaults(cfg, arm))
    f = LuGre(n, sigma0=cfg.sigma0, sigma1=cfg.sigma1, **kw, omega_stribeck=cfg.omega_stribeck,
              exponent=cfg.stribeck_exponent, enabled=cfg.model == "lugre")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PassivityWarning)
        f.check_passivity(warn=False)
    return f


def build_estimator(cfg, nominal_friction: LuGre):
    """The estimator of an ``[estimator]`` table on the nominal friction model."""
    return build_block("estimator", cfg, BuildContext(n=nominal_friction.n, nominal_friction=nominal_friction))


def build_observer(cfg, n: int):
    return build_block("observer", cfg, BuildContext(n=n))


def build_controller(cfg, nominal: Arm, estimator_adapts: bool, q0=None):
    """The controller of a ``[controller]``-like table on the nominal arm.

    ``estimator_adapts``: whether the run's estimator adapts (FIT-SMC sends its adaptation
    feedback only then; see :class:`fitsmc.config.FITSMCConfig`); ``q0`` [rad] is the pose at
    which a PID without explicit gains reads the nominal inertia (default zeros)."""
    return build_block("controller", cfg, BuildContext(n=nominal.n, nominal_arm=nominal, q0=q0,
                                                       estimator_adapts=estimator_adapts))


def build_reference(cfg, n: int):
    return build_block("reference", cfg, BuildContext(n=n))


def build_sensor(cfg, n: int, sim_seed: int = 0):
    return build_block("sensor", cfg, BuildContext(n=n, sim_seed=sim_seed))


def build_actuator(cfg, n: int):
    return build_block("actuator", cfg, BuildContext(n=n))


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
                           n_signals=len(lookup("controller", cfg.controller.kind).cls.signal_names),
                           noise_joints=noise_joints, training_samples=train)


def build(cfg: C.Config) -> Run:
    """Build the plant and every block of a validated config.

    A run whose memory estimate (:func:`estimate_config_memory`) exceeds the budget is refused
    here, before an NN estimator is trained or anything is allocated."""
    if cfg.plant.engine == "mujoco":
        from .plant_mujoco import import_mujoco

        import_mujoco()          # a missing extra is reported before an NN estimator is trained
    arm = build_arm(cfg.arm)
    n = arm.n
    warn_reference_speed(cfg, arm)   # before an NN estimator is trained
    try:
        estimate = estimate_config_memory(cfg, n)
    except ValueError:
        # a horizon the kernel front refuses (e.g. t_final < dt_plant) is reported by simulate(),
        # which a caller may still call with valid overrides
        estimate = None
    if estimate is not None:
        check_memory(estimate, cfg.sim.memory_budget_mb)
    identified = build_friction(cfg.friction, n, arm)
    # the plant's true friction varies around the identified one; the controller keeps the latter
    friction = build_plant_friction(identified, cfg.plant.friction_scale)
    # the paper's controller knows the plant exactly; [nominal] makes it differ
    nominal_arm, nominal_friction = build_nominal(cfg, arm, friction, identified)
    ctx = BuildContext(n=n, nominal_arm=nominal_arm, nominal_friction=nominal_friction, sim_seed=cfg.sim.seed,
                       q0=cfg.sim.q0)
    estimator = build_block("estimator", cfg.estimator, ctx)
    # the controller is built knowing whether the estimator adapts (FIT-SMC's feedback)
    ctx = replace(ctx, estimator_adapts=getattr(estimator, "adapt_rate", 0.0) > 0)
    blocks = {kind: estimator if kind == "estimator" else build_block(kind, getattr(cfg, kind), ctx)
              for kind in BLOCK_ORDER}
    return Run(cfg, arm, friction, nominal_arm, nominal_friction, blocks, build_stops(cfg, arm))


def joint_limits_on(cfg: C.Config) -> bool:
    """``[plant] joint_limits``, whose default is on for a URDF arm and off for a DH arm."""
    on = cfg.plant.joint_limits
    return cfg.arm.urdf is not None if on is None else bool(on)


def build_stops(cfg: C.Config, arm: Arm):
    """The plant's end stops of ``[plant]`` (None when off); with stops on, a reference or an
    initial pose outside the joint limits is refused (or warned about, ``reference_outside_limits``)."""
    if not joint_limits_on(cfg):
        return None
    import warnings

    from .arm.stops import end_stops, reference_outside

    n, ref = arm.n, cfg.reference
    points = {"sim.q0": _vec(cfg.sim.q0, n)}
    if ref.kind in ("step", "quintic"):
        points.update({"reference.initial": _vec(ref.initial, n), "reference.final": _vec(ref.final, n)})
    elif ref.kind == "sine":
        off, amp = _vec(ref.offset, n), np.abs(_vec(ref.amplitude, n))
        points.update({"reference.offset - amplitude": off - amp, "reference.offset + amplitude": off + amp})
    bad = reference_outside(arm, points)
    if bad:
        msg = (f"{bad[0]}" + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else "")
               + " with plant.joint_limits on; move the reference inside, set plant.joint_limits = false, or "
               "plant.reference_outside_limits = \"warn\"")
        if cfg.plant.reference_outside_limits == "error":
            raise ValueError(msg)
        warnings.warn(msg, stacklevel=2)
    return end_stops(arm, cfg.plant.stop_time_constant, cfg.plant.stop_damping_ratio, _vec(cfg.sim.q0, n))


def warn_reference_speed(cfg: C.Config, arm: Arm) -> None:
    """Warn before the run when the reference itself is faster than the arm's velocity limit
    (the run would end ``suspect``, :func:`fitsmc.arm.stops.speed_excess`)."""
    from .arm.stops import reference_too_fast

    bad = reference_too_fast(arm, cfg.reference)
    if bad:
        import warnings

        warnings.warn(bad[0] + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else "")
                      + "; the run will be marked suspect if the arm follows it", stacklevel=2)


def run_config(cfg: C.Config, *, throw: bool = True) -> SimResult:
    """Build and simulate a config."""
    return build(cfg).simulate(throw=throw)

"""TOML configuration: one table per block of Fig. 2, validated by pydantic.

Tables: ``[arm]``, ``[friction]``, ``[plant]``, ``[sim]``, ``[reference]``, ``[sensor]``, ``[observer]``,
``[estimator]``, ``[controller]``, ``[actuator]`` (with ``[actuator.disturbance]``), ``[nominal]``
(the controller's model when it differs from the plant), and for the experiments ``[compare]``
(``fitsmc compare``), ``[montecarlo]`` (``fitsmc montecarlo``) and ``[tune]`` (``fitsmc tune``).  A missing table means the
paper's setting: exact sensors and actuators, nominal model = plant.  Every field has a type and
a range; unknown keys, NaN/inf and wrong types are errors.  :func:`load_config` raises
:class:`ConfigError` (a ``ValueError``) whose message is one line per problem naming the key, the
value and the allowed range.  SI units and radians throughout; angles may be written in degrees
with the ``_deg`` variants where offered.

The package is split by block (``plant``, ``reference``, ``sensor``, ``actuator``, ``observer``,
``estimator``, ``controller``, ``experiments``; the error formatter in ``errors``, the file keys
and their resolution in ``files``, ``--set`` overrides in ``overrides``).  The block
tables are the config models of the block registry (:mod:`fitsmc.blocks`): the unions of
``[reference]`` ... ``[controller]``, the ``[compare]`` gain tables and the variant names are
assembled from the registered implementations on first use (:func:`schema`), so a block
registered in its own module appears here without an edit.  ``Config``, ``CompareConfig``,
``MonteCarloConfig``, ``COMPARE_CONTROLLERS`` and the unions are attributes of this module that
come from the assembled schema (rebuilt when a block registers later).
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Annotated, Union

from pydantic import BaseModel, Field, ValidationError, create_model, model_validator

from .. import blocks as _blocks
from .actuator import (ConstantDisturbanceConfig, IdealActuatorConfig, LimitedActuatorConfig,  # noqa: F401
                       NoDisturbanceConfig, SineDisturbanceConfig, StepDisturbanceConfig)
from .controller import CTCConfig, FITSMCConfig, PIDConfig, SMCConfig  # noqa: F401
from .errors import _kinds as _kinds_of
from .errors import _check_sizes, format_errors
from .estimator import (IdealEstimatorConfig, LuGreObserverConfig, NNEstimatorConfig,  # noqa: F401
                        NoEstimatorConfig, existing_file)
from .experiments import (SAMPLE_FORBIDDEN, MAX_SAMPLE_KEYS, TARGET_METRICS, ChoiceDist,  # noqa: F401
                          Distribution, LogUniformDist, NormalDist, UniformDist, make_compare_config,
                          make_montecarlo_config, variant_table)
from .files import FILE_KEYS, resolve_files  # noqa: F401
from .observer import BackwardDifferenceConfig, LevantConfig, REDConfig, TrueStateConfig  # noqa: F401
from .overrides import (MAX_OVERRIDES, _kind_hint, _overridden_files_from_cwd, apply_overrides,  # noqa: F401
                        parse_override)
from .plant import ArmConfig, FrictionConfig, FrictionScaleConfig, NominalConfig, PlantConfig, SimConfig, horizon_error  # noqa: F401
from .reference import QuinticReferenceConfig, SineReferenceConfig, StepReferenceConfig  # noqa: F401
from .sensor import EncoderConfig, IdealSensorConfig  # noqa: F401
from .tune import GainRange, TuneConfig, check_tune  # noqa: F401
from .types import *  # noqa: F401,F403
from .types import (ECHO_CHARS, MAX_CONFIG_BYTES, MAX_ERRORS_SHOWN, MAX_ITEMS, MAX_JOINTS,  # noqa: F401
                    MAX_RED_GAIN, MIN_COUNTS_PER_REV, BlockConfig, ConfigError, ControllerConfig, Variant,
                    _Table, _vec, joint_array)

#: the implementation a missing table (or a table without ``kind``, for ``[reference]``) means:
#: the paper's setting
DEFAULT_KINDS = {"reference": "step", "sensor": "ideal", "observer": "true_state", "estimator": "none",
                 "controller": "ctc", "actuator": "ideal"}
#: config table of each block kind
BLOCK_TABLES = ("reference", "sensor", "observer", "estimator", "controller", "actuator")


class _ConfigChecks(_Table):
    """A whole run (the assembled model adds the block tables and the experiments)."""

    name: str = "run"
    description: str = ""
    arm: ArmConfig = ArmConfig()
    plant: PlantConfig = PlantConfig()
    friction: FrictionConfig = FrictionConfig()
    sim: SimConfig = SimConfig()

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
        if n is None:
            return self  # the arm's file is missing: resolve_files names it (nothing to count against)
        tables = [(t, getattr(self, t)) for t in ("friction", "sim", "reference", "sensor", "controller", "observer",
                                                  "estimator", "actuator", "nominal")]
        tables.append(("plant.friction_scale", self.plant.friction_scale))
        if self.actuator.kind == "limited":
            tables.append(("actuator.disturbance", self.actuator.disturbance))
        for key in _gain_tables():
            if getattr(self.compare, key) is not None:
                tables.append((f"compare.{key}", getattr(self.compare, key)))
        for table, obj in tables:
            for key, val in obj:
                if isinstance(val, list) and len(val) != n:
                    raise ValueError(f"{table}.{key} must have length {n} (arm.joints), got {len(val)}")
        self._check_nominal_friction()
        self._check_plant_friction()
        self._check_blocks()
        self._check_sample_keys()
        self._check_reference_time()
        check_tune(self, _gain_tables())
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
            # a delay of most of the run leaves the controller blind (hostile test: 199 of 200
            # samples, the velocity estimate 0 throughout and a runaway joint ending "ok")
            if sen.delay > 0 and sen.delay * period > 0.5 * sim.t_final:
                raise ValueError(f"sensor.delay = {sen.delay} samples ({sen.delay * period:g} s) must be at most half "
                                 f"the run (sim.t_final = {sim.t_final:g} s): <= {int(0.5 * sim.t_final / period)} samples")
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
                    raise ValueError(f"observer.accel_bound = {v:g} on joint {j}: the Eq. 17-18 gains (gamma_1 = {g1:.3g}, gamma_2 = {g2:.3g}) "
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

    def _check_plant_friction(self):
        # the plant's true friction must be a LuGre model too: static >= Coulomb on every joint
        n = self.arm.joints
        f, s = self.friction, self.plant.friction_scale
        ts = [a * b for a, b in zip(_vec(f.tau_static, n), _vec(s.tau_static, n))]
        tc = [a * b for a, b in zip(_vec(f.tau_coulomb, n), _vec(s.tau_coulomb, n))]
        for i, (a, b) in enumerate(zip(ts, tc)):
            if a < b:
                raise ValueError(f"plant.friction_scale.tau_static: the plant's tau_static ({a:g} N m) must be >= its "
                                 f"tau_coulomb ({b:g} N m) on joint {i} (friction.tau_static x friction_scale.tau_static "
                                 ">= friction.tau_coulomb x friction_scale.tau_coulomb)")

    def _check_sample_keys(self):
        variants = schema().variants
        _GAIN_TABLES = _gain_tables()
        mc_kinds = {variants[c][0] for c in self.montecarlo.controllers}
        # the variants that run with the config's own [estimator]
        users = [c for c in self.montecarlo.controllers if variants[c][1].estimator is None]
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
            if parts and parts[0] == "estimator" and not done and not users:
                own = [nm for nm, (_, v) in variants.items() if v.estimator is None]
                raise ValueError(f"{where}: only the controller {', '.join(own)} uses [estimator] and montecarlo.controllers "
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




if TYPE_CHECKING:         # assembled from the block registry at run time (schema())
    Config = _ConfigChecks


def _gain_tables() -> dict:
    """{controller kind: its config model}, the ``[compare.<kind>]`` tables."""
    return schema().gain_tables


def _union(kind: str, regs: list):
    # the default implementation first, then registration order
    models = [r.config for r in regs]
    default = next(r.config for r in regs if r.name == DEFAULT_KINDS[kind])
    models = [default] + [m for m in models if m is not default]
    if len(models) == 1:
        return models[0]
    return Annotated[Union[tuple(models)], Field(discriminator="kind")]


_SCHEMA: dict = {}


def schema() -> SimpleNamespace:
    """The config schema assembled from the block registry (cached; rebuilt after a new
    registration): ``Config``, ``CompareConfig``, ``MonteCarloConfig``, the union of each block
    table (``Reference`` ... ``Actuator``), ``gain_tables`` ({kind: model}), ``variants``
    ({variant name: (controller kind, Variant)}) and ``COMPARE_CONTROLLERS`` (the names)."""
    _blocks.load_builtin()
    gen = _blocks.generation()
    cached = _SCHEMA.get("schema")
    if cached is not None and _SCHEMA.get("generation") == gen:
        return cached
    regs = {k: _blocks.registrations(k) for k in BLOCK_TABLES}
    unions = {k: _union(k, regs[k]) for k in BLOCK_TABLES}
    gain_tables = {r.name: r.config for r in regs["controller"]}
    variants = variant_table(gain_tables)
    compare_model = make_compare_config(gain_tables, variants)
    montecarlo_model = make_montecarlo_config(variants)
    defaults = {k: _blocks.lookup(k, DEFAULT_KINDS[k]).config for k in BLOCK_TABLES}
    fields = {k: (unions[k], defaults[k](kind=DEFAULT_KINDS[k])) for k in BLOCK_TABLES}
    fields["nominal"] = (NominalConfig, NominalConfig())
    fields["compare"] = (compare_model, compare_model())
    fields["montecarlo"] = (montecarlo_model, montecarlo_model())
    fields["tune"] = (TuneConfig, TuneConfig())
    config_model = create_model("Config", __base__=_ConfigChecks, __module__=__name__,  # type: ignore[call-overload]
                                __doc__="A whole run.", **fields)
    out = SimpleNamespace(Config=config_model, CompareConfig=compare_model, MonteCarloConfig=montecarlo_model,
                          gain_tables=gain_tables, variants=variants, COMPARE_CONTROLLERS=tuple(variants),
                          _GAIN_TABLES=gain_tables,
                          **{k.capitalize(): unions[k] for k in BLOCK_TABLES})
    _SCHEMA.update(schema=out, generation=gen)
    return out


_LAZY = ("Config", "CompareConfig", "MonteCarloConfig", "COMPARE_CONTROLLERS", "_GAIN_TABLES", "Reference",
         "Sensor", "Observer", "Estimator", "Controller", "Actuator")


def __getattr__(name):
    if name in _LAZY:
        return getattr(schema(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def compare_variants() -> dict:
    """``{variant name: (controller kind, Variant)}`` of every registered controller, in the
    order of ``fitsmc compare``'s table."""
    return schema().variants


def _kinds(table: str) -> list:
    """The ``kind`` values a table accepts (the tags of its discriminated union)."""
    return _kinds_of(table, schema().Config)


def _format_errors(err: ValidationError, source: str) -> str:
    return format_errors(err, source, schema().Config)


def parse_config(data: dict, source: str = "config", folder: Path | None = None):
    """Validate an already-parsed TOML mapping."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a table, got {type(data).__name__}")
    _check_sizes(data, source)
    model = schema().Config
    try:
        # folder: where relative [arm] file/urdf paths live (the arm's joint count is read there)
        return model.model_validate(data, context={"folder": folder})
    except ValidationError as err:
        raise ConfigError(format_errors(err, source, model)) from None


def load_config(path, overrides=None) -> Config:
    """Read, size-check (<= 1 MiB), parse and validate a TOML config file.

    Relative ``arm.file`` and ``estimator.file`` resolve against the config file's folder
    (absolute paths are kept; a bundled config that is not a file on disk has no folder: the
    working directory is used and an error says so); the returned config holds absolute paths.
    ``overrides``: ``["key.sub=value", ...]`` (``fitsmc ... --set``) applied to the file's
    mapping before validation (:func:`apply_overrides`), so an override is checked exactly as the
    same key written in the file."""
    from ..io import read_toml

    data = read_toml(path, kind="config", limit=MAX_CONFIG_BYTES, error=ConfigError)
    if overrides:
        data = apply_overrides(data, overrides, source=str(path))
        data = _overridden_files_from_cwd(data, overrides)
    if isinstance(path, (str, bytes)) or hasattr(path, "__fspath__"):
        import os

        p = Path(os.fsdecode(path))
        source, folder = str(p), p.absolute().parent
    else:
        source, folder = str(path), None
    if overrides:
        source += " with --set " + " ".join(str(o) for o in overrides)[:200]
    try:
        cfg = parse_config(data, source=source, folder=folder)
    except ConfigError as exc:
        raise ConfigError(_kind_hint(str(exc), overrides) + str(exc)) from None
    return resolve_files(cfg, folder, source)


def config_to_dict(cfg: Config) -> dict:
    """JSON-ready dict of a validated config (for results and hashes)."""
    return cfg.model_dump(mode="json")


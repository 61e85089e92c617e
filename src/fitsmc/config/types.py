"""Building blocks of every config table: limits, range-checked number types and the table bases.

Every number a block reads has a range that keeps its output meaningful and its arithmetic
finite (issue 9, A4); the reasons are in the comments, in SI units (docs/reliability.md lists
them too).
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal, NamedTuple, Union, get_args  # noqa: F401

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

MAX_CONFIG_BYTES = 1 << 20
#: joints of the largest arm (= fitsmc.arm.model.MAX_JOINTS; a test checks they agree): per-joint
#: lists longer than this are refused before their items are validated
MAX_JOINTS = 32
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


class Variant(NamedTuple):
    """A ``fitsmc compare`` / ``fitsmc montecarlo`` variant of a controller: its ``name``, the
    ``description`` shown in the tables and the ``estimator`` kind it runs with (None: the
    config's own ``[estimator]``)."""

    name: str
    description: str
    estimator: str | None = "none"


class BlockConfig(_Table):
    """Base of the config table of one block implementation (``kind: Literal[name]``).

    The model owns the implementation's defaults (the registry copies them into the class's
    constructor) and knows how its fields map onto the constructor: :meth:`arguments` returns
    the keywords, :meth:`build` calls the class (override it for another constructor).
    ``notes`` (class-level) and the builders' notes are reported by ``describe()``."""

    def arguments(self, context) -> dict:  # pragma: no cover - interface
        raise NotImplementedError(f"{type(self).__name__} does not say how to build its block")

    def build(self, cls, context):
        return cls(**self.arguments(context))


class ControllerConfig(BlockConfig):
    """Base of a ``[controller]`` table: its compare variants beside the defaults.

    ``variants`` (default: one variant named as the kind, without friction compensation),
    ``compare_rank`` (the order of ``fitsmc compare``'s rows) and ``compare_default`` (whether
    it is in the default ``compare.controllers``: new controllers are not, so that adding one
    does not change the recorded comparisons; name it with ``--controllers``)."""

    description: ClassVar[str] = ""
    variants: ClassVar[tuple] = ()
    compare_rank: ClassVar[int] = 100
    compare_default: ClassVar[bool] = False

    @classmethod
    def compare_variants(cls) -> tuple:
        name = get_args(cls.model_fields["kind"].annotation)[0]
        return cls.variants or (Variant(name, cls.description or name),)


def _plain(v):
    # what a Python caller may hand a constructor (NumPy arrays and scalars) as the plain values a
    # strict config model takes; anything else goes to pydantic as it is, to be refused there
    if isinstance(v, np.ndarray):
        return v.tolist() if v.ndim else v.item()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (tuple, list)) and len(v) <= MAX_ITEMS:
        return [_plain(x) for x in v]
    return v


def validated(model, table: str, n: int | None = None, **values):
    """The config model ``model`` of ``values`` (keywords of a block constructor), validated once.

    A block built from Python (``FITSMC(arm, alpha=...)``) builds the same pydantic table a config
    file gives, so both refuse a value with the same text: ``"{table}.{field}: must be ...
    (got ...)"``, the config's message without its ``"file: "`` prefix, raised as
    :class:`ConfigError` (a ValueError).  With ``n``, per-joint lists must have ``n`` items (the
    config's ``arm.joints`` check)."""
    from pydantic import ValidationError

    from .errors import format_errors

    name = get_args(model.model_fields["kind"].annotation)[0]
    try:
        cfg = model(kind=name, **{k: _plain(v) for k, v in values.items()})
    except ValidationError as err:
        mark = "\x00"
        lines = format_errors(err, mark, model).split("\n")
        out = []
        for line in lines:
            if line.startswith(mark + ": "):
                rest = line[len(mark) + 2:]
                head = rest.split(":", 1)[0]
                # a field's error names the field ("alpha: ..."), a table validator's says it all
                line = f"{table}.{rest}" if head.replace(".", "").replace("_", "").isalnum() else f"{table}: {rest}"
            out.append(line)
        raise ConfigError("\n".join(out)) from None
    if n is not None:
        for key, val in cfg:
            if isinstance(val, list) and len(val) != n:
                raise ConfigError(f"{table}.{key} must have length {n} (the arm's joints), got {len(val)}")
    return cfg


def joint_array(v, n: int) -> np.ndarray:
    """A scalar or per-joint config value as an (n,) float64 array."""
    return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()


def _vec(v, n: int) -> list:
    """A scalar or per-joint config value as a list of ``n`` floats."""
    if isinstance(v, list):
        return [float(x) for x in (v * n if len(v) == 1 else v)]
    return [float(v)] * n


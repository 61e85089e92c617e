"""The ports of Fig. 2: one fixed step signature per block kind, shared by every implementation.

Every block (reference, sensor, observer, estimator, controller, actuator) is a pure function
``step(params, state, t, inputs..., outputs...) -> status`` over flat float64 arrays, compiled as
a cached ``cfunc`` with the signature below.  The simulation kernel calls them through function
pointers, so a new controller is a new step function with ``CONTROLLER_SIG``; the kernel is
never edited.  ``params`` is immutable for a run, ``state`` is the block's own preallocated
memory (its layout is the block's own), outputs are written into preallocated rows.  A
non-zero return value stops the run and is reported with the block's name.  Each block
declares its ``params`` and ``state`` arrays once as a :func:`fitsmc.layout.Layout` (class
attributes ``PARAMS`` and ``STATE``; :meth:`Block.layout` prints them).

Signal layouts (n = number of joints)
-------------------------------------
``ref``   (3, n): desired position, velocity, acceleration q_d, qd_d, qdd_d  [rad, rad/s, rad/s^2]
``obs``   (2, n): observer output q_hat, qd_hat (the *state* estimate; the estimator block
          estimates the friction, ``tf_hat``)                               [rad, rad/s]
``truth`` (5, n): plant internals q, qd, z, dz/dt, T_F at the sampling instant.  Only the
          sensor, the observer and the estimator receive it, and only implementations whose
          config explicitly asks for plant truth (``observer.kind = "true_state"``,
          ``estimator.kind = "ideal"``, ``estimator.inputs = "paper"``) read it; the report flags
          every such run.  Controllers never receive it.  Rows dz/dt and T_F (an exp and a
          power per joint) are sampled only when a block of the run reads them
          (:attr:`Block.truth_rows`); otherwise they are NaN.
``fb``    (n,): feedback from the controller to the estimator for adaptation (FIT-SMC: M^-1 s),
          from the previous control update (explicit Euler in time, as a discrete controller).
``sig``   (k, n): named controller signals for logging (e.g. sliding variable s).
"""

from __future__ import annotations

import functools
import importlib
import inspect
from dataclasses import dataclass
from typing import get_args

import numpy as np
from numba import types

from .layout import Layout

f8 = types.float64
A1 = types.Array(f8, 1, "C")
A2 = types.Array(f8, 2, "C")
i8 = types.int64

#: rows of ``truth`` (read by kernels as ``truth[TRUTH_Z, i]``)
TRUTH_Q, TRUTH_QD, TRUTH_Z, TRUTH_ZDOT, TRUTH_TF = range(5)
N_TRUTH = 5


def truth_rows_read(blocks) -> int:
    """How many leading rows of ``truth`` the steps of ``blocks`` read, at most (1..N_TRUTH)."""
    rows = 1
    for b in blocks:
        r = getattr(b, "truth_rows", None)
        if r is None:
            r = N_TRUTH if getattr(b, "reads_truth", False) else 1
        rows = max(rows, min(int(r), N_TRUTH))
    return rows
#: rows of ``ref``
REF_Q, REF_QD, REF_QDD = range(3)
#: rows of ``obs`` (the observer's output)
OBS_Q, OBS_QD = range(2)

#: reference(params, t, ref_out) -> status
REFERENCE_SIG = i8(A1, f8, A2)
#: sensor(params, state, t, truth, q_meas_out) -> status
SENSOR_SIG = i8(A1, A1, f8, A2, A1)
#: observer(params, state, t, q_meas, truth, obs_out) -> status
OBSERVER_SIG = i8(A1, A1, f8, A1, A2, A2)
#: estimator(params, state, t, q_meas, obs, fb, truth, tf_hat_out) -> status
ESTIMATOR_SIG = i8(A1, A1, f8, A1, A2, A1, A2, A1)
#: controller(params, state, t, q_meas, obs, ref, tf_hat, tau_out, fb_out, sig_out) -> status
CONTROLLER_SIG = i8(A1, A1, f8, A1, A2, A2, A1, A1, A1, A2)
#: actuator(params, state, t, tau_cmd, tau_out) -> status
ACTUATOR_SIG = i8(A1, A1, f8, A1, A1)

BLOCK_ORDER = ("reference", "sensor", "observer", "estimator", "controller", "actuator")

#: a step's status when its arrays have another number of joints than it was compiled for
#: (:mod:`fitsmc._per_count`) or than its nominal model (:func:`fitsmc.arm.chain.nominal_model`);
#: no block's own code (blocks return small positive codes)
OTHER_JOINTS = 1_000_001


def error_text(block, code: int) -> str:
    """What a block's non-zero step status ``code`` means: :data:`OTHER_JOINTS`, else the block's
    own ``error_message`` (``code N`` without one)."""
    code = int(code)
    if code == OTHER_JOINTS:
        return "its arrays have another number of joints than its step was compiled for or its model has"
    msg = getattr(block, "error_message", None)
    return msg(code) if msg is not None else f"code {code}"


class Block:
    """Python side of a block: validated parameters, a state allocator and the compiled step.

    Subclasses set ``kind`` (block kind, one of :data:`BLOCK_ORDER`), ``name`` (implementation
    name used in configs and reports), ``step`` (the cfunc), ``PARAMS`` and ``STATE`` (the
    :func:`~fitsmc.layout.Layout` of each array, read by the kernel) and implement
    :meth:`params` and :meth:`initial_state` with ``PARAMS.pack`` / ``STATE.pack``.
    ``reads_truth`` says whether the implementation reads plant internals (``truth`` rows other
    than q); reports list every block for which it is True.  ``truth_rows`` is how many leading
    rows of ``truth`` its step reads (None: all of them when ``reads_truth``, else q alone); a
    run samples dz/dt and T_F only when a block's ``truth_rows`` reaches them
    (:func:`truth_rows_read`), and they are NaN otherwise.
    """

    kind: str = ""
    name: str = ""
    step = None
    #: the same step as a numba njit function (for composing blocks in other kernels)
    kernel = None
    reads_truth: bool = False
    truth_rows: int | None = None
    signal_names: tuple = ()
    #: undeclared (the default): :meth:`params` and :meth:`initial_state` are not checked
    PARAMS = Layout("block params")
    STATE = Layout("block state")

    def __init_subclass__(cls, **kw):
        # the size check of a declared layout runs on whatever a subclass's params() or
        # initial_state() returns, packed by the layout or by hand
        super().__init_subclass__(**kw)
        for meth, attr in (("params", "PARAMS"), ("initial_state", "STATE")):
            fn = cls.__dict__.get(meth)
            if fn is not None and not getattr(fn, "_layout_checked", False):
                setattr(cls, meth, _checked(fn, attr))

    def prepare(self, n_updates: int, control_period: float) -> None:
        """Get ready for a run of ``n_updates`` control updates every ``control_period`` [s].

        :func:`fitsmc.simulation.simulate` calls it on every block before :meth:`params` and
        :meth:`initial_state`.  Blocks that need run-length data computed in Python (e.g. a
        sensor's pre-drawn noise table, so that the noise depends only on the seed and not on
        the process or the kernel) build it here; the default does nothing.
        """
        return None

    def params(self):  # pragma: no cover - interface
        raise NotImplementedError

    def initial_state(self, q0, t0: float = 0.0):  # pragma: no cover - interface
        raise NotImplementedError

    def layout(self, q0=None) -> str:
        """The declared params and state layouts, with the packed slots for this block's ``n``."""
        n = getattr(self, "n", None)
        p = self.params()
        st = self.initial_state(np.zeros(n) if q0 is None else q0)
        return self.PARAMS.describe(n, p) + "\n" + self.STATE.describe(n, st)

    @classmethod
    def from_config(cls, cfg, context: "BuildContext"):
        """The block of a validated config table ``cfg`` (a model of :mod:`fitsmc.config`).

        The config model owns the defaults and knows how its fields map onto the constructor
        (``cfg.build(cls, context)``); an implementation overrides this only when it builds
        itself differently."""
        return cfg.build(cls, context)

    def describe(self) -> dict:
        """A JSON-ready description for results and reports (``notes``: how the builder
        interpreted the config, e.g. a setting the run does not use)."""
        d = {"kind": self.kind, "name": self.name, "reads_truth": self.reads_truth}
        notes = getattr(self, "build_notes", None)
        if notes:
            d["notes"] = list(notes)
        return d


def _checked(fn, attr):
    """``fn`` (a block's params or initial_state) followed by its declared layout's size check."""
    default = getattr(Block, attr, None)

    @functools.wraps(fn)
    def wrapper(self, *args, **kwargs):
        out = fn(self, *args, **kwargs)
        layout = getattr(type(self), attr)
        if layout is not default:
            layout.check(out, self.n)
        return out

    wrapper._layout_checked = True
    return wrapper


def per_joint(name, v, n, *, lo=None, lo_open=True, hi=None, hi_open=False):
    """Broadcast a scalar or per-joint value to (n,), checking finiteness and range."""
    try:
        a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number or {n} of them, got {v!r}") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    if lo is not None and np.any(a <= lo if lo_open else a < lo):
        rng = f"{'>' if lo_open else '>='} {lo}" + (f" and {'<' if hi_open else '<='} {hi}" if hi is not None else "")
        raise ValueError(f"{name} must be {rng}, got {a.tolist()}")
    if hi is not None and np.any(a >= hi if hi_open else a > hi):
        rng = (f"{'>' if lo_open else '>='} {lo} and " if lo is not None else "") + f"{'<' if hi_open else '<='} {hi}"
        raise ValueError(f"{name} must be {rng}, got {a.tolist()}")
    return a


# ============================================================================ registry
@dataclass(frozen=True)
class BuildContext:
    """What a block's builder may know besides its own table: the joint count, the nominal
    models (controllers and estimators get the nominal arm and friction, never the plant), the
    run's seed and initial pose, and whether the run's estimator adapts (the FIT-SMC builder
    sends its adaptation feedback only to one that does)."""

    n: int
    nominal_arm: object = None
    nominal_friction: object = None
    sim_seed: int = 0
    q0: object = None
    estimator_adapts: bool = False


@dataclass(frozen=True)
class Registration:
    """One implementation of a block kind: its config ``name``, its pydantic ``config`` model
    (which owns every default) and its ``cls`` (a :class:`Block`)."""

    kind: str
    name: str
    config: type
    cls: type

    def from_config(self, cfg, context: BuildContext):
        return self.cls.from_config(cfg, context)


_REGISTRY: dict = {k: {} for k in BLOCK_ORDER}
_GENERATION = [0]
#: the package modules that register the built-in blocks (imported by :func:`load_builtin`)
BUILTIN_MODULES = ("fitsmc.reference", "fitsmc.sensors", "fitsmc.observer", "fitsmc.estimator", "fitsmc.controller")


def _literal_name(config) -> str | None:
    field = getattr(config, "model_fields", {}).get("kind")
    args = get_args(field.annotation) if field is not None else ()
    return args[0] if len(args) == 1 else None


def _defaults_from_config(cls, config) -> None:
    # the config model owns the defaults: a constructor keyword that is also a field of the
    # model takes the model's default (plain values only: None means "derived" in a table)
    init = cls.__dict__.get("__init__")
    if init is None:
        return
    fields = config.model_fields
    params = list(inspect.signature(init).parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    defaults = list(init.__defaults__ or ())
    first = len(positional) - len(defaults)
    for i, p in enumerate(positional[first:]):
        f = fields.get(p.name)
        if f is not None and f.default is not None and isinstance(f.default, (int, float, str)):
            defaults[i] = f.default
    if defaults:
        init.__defaults__ = tuple(defaults)


def register(kind: str, name: str, config):
    """Class decorator: register a :class:`Block` implementation of ``kind`` under ``name``.

    ``config`` is its pydantic table (``kind: Literal[name]``).  The config schema, the build
    dispatch, the compare variants (controllers), ``fitsmc warmup`` and the docs table all
    iterate the registry, so a new block is one module with this decorator.  The class's
    constructor defaults are taken from the model (defaults live once)."""
    if kind not in _REGISTRY:
        raise ValueError(f"block kind must be one of {', '.join(BLOCK_ORDER)}, got {kind!r}")
    if _literal_name(config) != name:
        raise ValueError(f"{kind} {name!r}: its config model {config.__name__} must declare kind: Literal[{name!r}]")

    def deco(cls):
        if not (isinstance(cls, type) and issubclass(cls, Block)):
            raise TypeError(f"{kind} {name!r}: {cls!r} is not a fitsmc.blocks.Block")
        if cls.kind != kind or cls.name != name:
            raise ValueError(f"{cls.__name__} declares kind {cls.kind!r}, name {cls.name!r}; registered as {kind!r}, {name!r}")
        old = _REGISTRY[kind].get(name)
        if old is not None and (old.cls.__module__, old.cls.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(f"{kind} {name!r} is already registered by {old.cls.__module__}.{old.cls.__qualname__}")
        _defaults_from_config(cls, config)
        _REGISTRY[kind][name] = Registration(kind, name, config, cls)
        _GENERATION[0] += 1
        return cls

    return deco


def load_builtin() -> None:
    """Import the modules that register the built-in blocks (idempotent)."""
    for mod in BUILTIN_MODULES:
        importlib.import_module(mod)


def generation() -> int:
    """A counter that changes on every registration (the config schema is rebuilt on change)."""
    return _GENERATION[0]


def registrations(kind: str | None = None) -> list:
    """Every :class:`Registration` of ``kind`` (all kinds, in :data:`BLOCK_ORDER`, when None),
    in registration order."""
    load_builtin()
    kinds = BLOCK_ORDER if kind is None else (kind,)
    return [r for k in kinds for r in _REGISTRY[k].values()]


def available() -> dict:
    """``{kind: [names]}`` of every registered block, kinds in :data:`BLOCK_ORDER`."""
    load_builtin()
    return {k: list(_REGISTRY[k]) for k in BLOCK_ORDER}


def lookup(kind: str, name: str) -> Registration:
    """The registration of ``kind`` ``name``; a ValueError lists the registered names."""
    load_builtin()
    reg = _REGISTRY.get(kind, {}).get(name)
    if reg is None:
        names = ", ".join(repr(k) for k in _REGISTRY.get(kind, {}))
        raise ValueError(f"{kind}.kind = {name!r} is not a registered {kind} (registered: {names})")
    return reg


def build_block(kind: str, cfg, context: BuildContext):
    """The block of config table ``cfg`` (its ``kind`` field names the implementation)."""
    return lookup(kind, cfg.kind).from_config(cfg, context)


def _unregister(kind: str, name: str) -> None:
    """Remove a registration (tests of plugins registered at run time)."""
    if _REGISTRY[kind].pop(name, None) is not None:
        _GENERATION[0] += 1


def markdown_table() -> str:
    """The registered blocks as the Markdown table of README's layout section
    (``python -m fitsmc.blocks`` prints it)."""
    rows = ["| block kind | `kind =` in its config table | modules |", "|---|---|---|"]
    for kind, names in available().items():
        regs = [lookup(kind, nm) for nm in names]
        mods = []
        for r in regs:
            m = "`" + r.cls.__module__.replace(".", "/") + ".py`"
            if m not in mods:
                mods.append(m)
        rows.append(f"| {kind} | " + ", ".join(f"`{nm}`" for nm in names) + " | " + ", ".join(mods) + " |")
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover
    # the registry is fitsmc.blocks', not this __main__ copy's
    from fitsmc.blocks import markdown_table as _table

    print(_table())

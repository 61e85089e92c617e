"""The experiments' tables: ``[compare]`` (``fitsmc compare``) and ``[montecarlo]`` (``fitsmc montecarlo``).

Both depend on the registered controllers: ``compare.controllers`` and ``montecarlo.controllers``
name the controllers' variants (:meth:`~fitsmc.config.types.ControllerConfig.compare_variants`)
and ``[compare.<kind>]`` is a gain table per controller kind, so the two models are made by
:func:`make_compare_config` and :func:`make_montecarlo_config` from the registry when the schema
is assembled (:mod:`fitsmc.config`).
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional, Union

from pydantic import Field, create_model, model_validator

from ..metrics import AGGREGATE_METRICS
from .types import NonNeg, Pos, Real, _Table

#: per-run metrics a Monte Carlo target may bound (value <= target): the aggregates of
#: fitsmc.metrics.evaluate_run, the one metrics definition of every command
TARGET_METRICS = AGGREGATE_METRICS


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


def variant_table(controllers: dict) -> dict:
    """``{variant name: (controller kind, Variant)}`` of ``controllers`` ({kind: config model}),
    ordered by each model's ``compare_rank``, then by registration."""
    rows = []
    for i, (kind, model) in enumerate(controllers.items()):
        for v in model.compare_variants():
            rows.append((model.compare_rank, i, v.name, kind, v))
    out = {}
    for _, _, name, kind, v in sorted(rows, key=lambda r: r[:2]):
        if name in out:
            raise ValueError(f"compare variant {name!r} is declared by both {out[name][0]} and {kind}")
        out[name] = (kind, v)
    return out


class _CompareChecks(_Table):
    @model_validator(mode="before")
    @classmethod
    def _kind_optional(cls, data):
        if isinstance(data, dict):
            data = dict(data)
            for key in cls.model_fields:
                if key != "controllers" and isinstance(data.get(key), dict) and "kind" not in data[key]:
                    data[key] = {"kind": key, **data[key]}
        return data

    @model_validator(mode="after")
    def _unique(self):
        names = get_names(type(self))
        if not self.controllers:
            raise ValueError("compare.controllers must name at least one of " + ", ".join(names))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"compare.controllers must not repeat a name, got {self.controllers}")
        return self


def get_names(model) -> tuple:
    return get_args_literal(model.model_fields["controllers"].annotation)


def get_args_literal(ann) -> tuple:
    from typing import get_args, get_origin

    stack = [ann]
    while stack:
        a = stack.pop(0)
        if get_origin(a) is Literal:
            return get_args(a)
        stack.extend(get_args(a))
    return ()


def make_compare_config(controllers: dict, variants: dict):
    """The ``[compare]`` model: ``controllers`` (default: every variant whose controller is in
    the default comparison) and an optional gain table ``[compare.<kind>]`` per controller."""
    names = tuple(variants)
    default = [nm for nm, (kind, _) in variants.items() if controllers[kind].compare_default]
    fields = {"controllers": (Annotated[list[Literal[names]], Field(max_length=len(names))], default)}
    for kind, model in sorted(controllers.items(), key=lambda kv: kv[1].compare_rank):
        fields[kind] = (Optional[model], None)
    doc = ("``[compare]``: ``controllers`` to run (default: " + ", ".join(default) + ") and optional gain tables "
           + ", ".join(f"``[compare.{k}]``" for k in controllers) + " (the fields of the ``[controller]`` table "
           "of that kind; ``kind`` may be left out).  A variant without a table uses ``[controller]`` when it is "
           "of that kind, else the defaults (documented in fitsmc.compare).")
    model = create_model("CompareConfig", __base__=_CompareChecks, __module__="fitsmc.config", __doc__=doc, **fields)
    return model


class _MonteCarloChecks(_Table):
    @model_validator(mode="after")
    def _names(self):
        names = get_names(type(self))
        if not self.controllers:
            raise ValueError("montecarlo.controllers must name at least one of " + ", ".join(names))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"montecarlo.controllers must not repeat a name, got {self.controllers}")
        for key in self.targets:
            if key not in TARGET_METRICS:
                raise ValueError(f"montecarlo.targets.{key}: unknown metric; must be one of " + ", ".join(TARGET_METRICS))
        if len(self.sample) > MAX_SAMPLE_KEYS:
            raise ValueError(f"montecarlo.sample has {len(self.sample)} keys; at most {MAX_SAMPLE_KEYS} "
                             "(each is validated at its extremes for every controller before a batch)")
        if self.sampler != "random" and self.design_runs is None:
            raise ValueError(f'montecarlo.design_runs: a {self.sampler!r} design needs its size (the number of runs, '
                             "an integer in [1, 100000]); fitsmc montecarlo --runs must equal it")
        if self.sampler == "random" and self.design_runs is not None:
            raise ValueError('montecarlo.design_runs applies to sampler = "sobol" or "lhs" only')
        for key in self.sample:
            if key in SAMPLE_FORBIDDEN or key.split(".")[0] in SAMPLE_FORBIDDEN:
                raise ValueError(f'montecarlo.sample."{key}" cannot be sampled (seeds are derived per run; '
                                 "the experiment's own settings are not run parameters)")
        return self


def make_montecarlo_config(variants: dict):
    """The ``[montecarlo]`` model: ``seed`` (run i samples from ``np.random.default_rng([seed, i,
    crc32(key)])``), ``controllers`` evaluated on every sample (variant names, default
    ``["fitsmc"]``), ``[montecarlo.sample]`` (dotted config key -> distribution) and
    ``[montecarlo.targets]`` (metric of :data:`TARGET_METRICS` -> upper bound)."""
    names = tuple(variants)
    fields = dict(
        seed=(Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)], 0),
        controllers=(Annotated[list[Literal[names]], Field(max_length=len(names))], ["fitsmc"]),
        sample=(dict[str, Distribution], {}),
        # "random": independent draws per (seed, run, key); "sobol" (scrambled Sobol' points) and
        # "lhs" (Latin hypercube) spread a design of design_runs points over every sampled value
        # (scipy.stats.qmc), run i taking point i
        sampler=(Literal["random", "sobol", "lhs"], "random"),
        design_runs=(Optional[Annotated[int, Field(ge=1, le=100_000, strict=True)]], None),
        targets=(dict[str, Annotated[float, Field(allow_inf_nan=False)]], {"final_tool_error_mm": 0.5}),
    )
    return create_model("MonteCarloConfig", __base__=_MonteCarloChecks, __module__="fitsmc.config",
                        __doc__=make_montecarlo_config.__doc__.replace("The ``[montecarlo]`` model", "``[montecarlo]``"),
                        **fields)

"""``[tune]``: the search space and objective of ``fitsmc tune`` (implementation in :mod:`fitsmc.tune`).

::

    [tune]
    objective = "weighted"                     # or "pareto": several objectives, a Pareto front
    weights = { itae_rad_s2 = 1.0, final_tool_error_mm = 1.0 }   # weighted: sum w_k m_k / s_k
    scales = { itae_rad_s2 = 0.005, final_tool_error_mm = 0.5 }  # s_k (units of the metric); default m_k(untuned run)
    objectives = ["itae_rad_s2", "peak_torque_Nm", "chattering_Nm_per_s"]   # pareto: minimised together
    max_torque_use = 0.98                      # constraint: peak drive torque <= 0.98 x actuator.torque_limit
    max_overshoot_pct = 5.0                    # constraint (step references only; no step: not applied)
    t_final = 3.0                              # s: the trials' horizon (default sim.t_final)
    scenarios = 8                              # robust: each trial on Monte Carlo samples 0..7 (default 0: the config's own)
    scenario_stat = "mean"                     # or "max": each metric over those scenarios
    start_from_config = true                   # warm start: the config's own gains are trial 0
    startup_trials = 10                        # random trials before TPE models the history

    [tune.space.fitsmc]                        # per controller kind: its gains (config fields)
    alpha = { low = 5.0, high = 100.0, log = true }
    beta = { low = 1.0, high = 200.0, log = true, per_joint = true }

Metric names are the aggregates of :func:`fitsmc.metrics.evaluate_run` (the one metrics
definition); gain names are the fields of the controller kind's config table (the block
registry, :mod:`fitsmc.blocks`), checked when the whole config is validated
(:meth:`fitsmc.config.Config._check_tune`): the name, and ``low``/``high`` inside the gain's own
range, each error one line naming the key and the range.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from ..metrics import AGGREGATE_METRICS
from .types import _Table, _f

#: objectives and weights may name these (all minimised; aggregates of evaluate_run)
TUNE_METRICS = AGGREGATE_METRICS
#: the most gains one controller may tune, and the most trials one command may ask for
MAX_GAINS = 32
MAX_TRIALS = 100_000


class GainRange(_Table):
    """``{low, high, log = false, per_joint = false}``: a gain's search interval.

    ``log``: sampled log-uniformly (``low > 0``); ``per_joint``: one value per joint (else one
    value shared by every joint)."""

    low: _f()
    high: _f()
    log: bool = False
    per_joint: bool = False

    @model_validator(mode="after")
    def _order(self):
        if not self.low < self.high:
            raise ValueError(f"low ({self.low:g}) must be < high ({self.high:g})")
        if self.log and not self.low > 0:
            raise ValueError(f"log = true needs low > 0, got low = {self.low:g}")
        return self


class TuneConfig(_Table):
    """``[tune]``: see the module docstring."""

    space: Annotated[dict[str, Annotated[dict[str, GainRange], Field(max_length=MAX_GAINS)]],
                     Field(max_length=64)] = {}
    objective: Literal["weighted", "pareto"] = "weighted"
    weights: Annotated[dict[str, _f(ge=0, le=1e6)], Field(max_length=len(TUNE_METRICS))] = {"itae_rad_s2": 1.0}
    #: fixed normalisers of the metrics (their units): the weighted objective is then the same
    #: function of the metrics for every controller; a metric without one is divided by its value
    #: on the untuned run (which differs per controller and per starting gains)
    scales: Annotated[dict[str, _f(gt=0, le=1e12)], Field(max_length=len(TUNE_METRICS))] = {}
    objectives: Annotated[list[str], Field(min_length=2, max_length=len(TUNE_METRICS))] = [
        "itae_rad_s2", "peak_torque_Nm", "chattering_Nm_per_s"]
    #: constraint: the peak drive torque over the actuator's torque limit, per joint (limited actuator)
    max_torque_use: _f(gt=0, le=1.0) | None = None
    #: constraint: the aggregate step overshoot [%] (a run without a step reference: not applied)
    max_overshoot_pct: _f(ge=0, le=1e4) | None = None
    t_final: _f(gt=0, le=3600.0) | None = None
    startup_trials: Annotated[int, Field(ge=0, le=10_000, strict=True)] = 10
    #: robust tuning: each trial runs on the first ``scenarios`` Monte Carlo samples of
    #: ``[montecarlo.sample]`` (runs 0..K-1 drawn with ``scenario_seed``: the same for every trial
    #: and controller) instead of the config's own scenario; every metric is then the
    #: ``scenario_stat`` over them (a constraint: the worst).  0: the config's scenario only.
    #: ``scenario_seed`` differs from ``montecarlo.seed`` by default so that a Monte Carlo of the
    #: tuned gains is evaluated on samples the tuning never saw
    scenarios: Annotated[int, Field(ge=0, le=1000, strict=True)] = 0
    scenario_stat: Literal["mean", "max"] = "mean"
    scenario_seed: Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)] = 1_000_003
    #: warm start: the config's own gains of the tuned kind are the study's first trial (when
    #: inside the space), so the best is never worse than the starting point
    start_from_config: bool = False

    @model_validator(mode="after")
    def _metrics(self):
        for where, names in (("tune.weights", list(self.weights)), ("tune.objectives", self.objectives),
                             ("tune.scales", list(self.scales))):
            for k in names:
                if k not in TUNE_METRICS:
                    raise ValueError(f"{where}: {k!r} is not a metric; one of {', '.join(TUNE_METRICS)}")
        if len(set(self.objectives)) != len(self.objectives):
            raise ValueError(f"tune.objectives: {self.objectives} names a metric twice")
        if self.objective == "weighted" and not any(w > 0 for w in self.weights.values()):
            raise ValueError(f"tune.weights = {dict(self.weights)}: at least one weight must be > 0")
        return self


def _try_value(model, kind: str, gain: str, value):
    """The pydantic error of ``model(kind=kind, gain=value)`` in one line, or None."""
    from pydantic import ValidationError

    try:
        model(kind=kind, **{gain: value})
    except ValidationError as err:
        e = err.errors()[0]
        return e.get("msg", str(err)).removeprefix("Value error, ")
    return None


def check_tune(cfg, gain_tables: dict) -> None:
    """Checks of ``[tune]`` against the rest of the config: every ``tune.space`` kind is a
    registered controller, every gain a numeric field of its config table and ``low``/``high``
    inside that field's range (a per-joint gain also as a list of ``arm.joints`` values), the
    trials' horizon a whole number of control and log periods."""
    from .plant import horizon_error

    tune, n = cfg.tune, cfg.arm.joints
    for kind, gains in tune.space.items():
        where = f"tune.space.{kind}"
        if kind not in gain_tables:
            raise ValueError(f"{where}: {kind!r} is not a controller kind; one of {', '.join(gain_tables)}")
        model = gain_tables[kind]
        if not gains:
            raise ValueError(f"{where}: names no gain (give e.g. {next(iter(model.model_fields))!r} = {{low, high}})")
        for gain, rng in gains.items():
            fields = {k: f for k, f in model.model_fields.items() if k != "kind"}
            if gain not in fields:
                raise ValueError(f"{where}.{gain}: not a gain of controller {kind!r}; its keys: {', '.join(sorted(fields))}")
            default = fields[gain].default
            if isinstance(default, (bool, str)):
                raise ValueError(f"{where}.{gain}: is not a number (default {default!r}) and cannot be tuned")
            for end in ("low", "high"):
                v = getattr(rng, end)
                value = [v] * n if rng.per_joint else v
                if isinstance(default, int) and not isinstance(default, bool):
                    if float(v) != int(v):
                        raise ValueError(f"{where}.{gain}.{end} = {v:g}: the gain is an integer")
                    value = int(v)
                msg = _try_value(model, kind, gain, value)
                if msg is not None:
                    also = " (per_joint = true needs a gain that takes one value per joint)" if rng.per_joint else ""
                    raise ValueError(f"{where}.{gain}.{end} = {v:g} is outside the gain's range: {msg}{also}")
    if tune.t_final is not None:
        for period, key in ((cfg.sim.control_period, "sim.control_period"), (cfg.sim.log_period, "sim.log_period")):
            if period:
                msg = horizon_error(tune.t_final, period, key, "periods")
                if msg:
                    raise ValueError(msg.replace("sim.t_final", "tune.t_final"))

"""The objective of ``fitsmc tune``: one trial config run (on one scenario or on ``tune.scenarios``
Monte Carlo samples) and scored from :func:`fitsmc.metrics.evaluate_run` as the weighted sum or
the Pareto objectives of ``[tune]``, with the constraints' values.

Changes here when what a trial is judged by changes (metrics, weights, scales, constraints,
robust scenarios).
"""

from __future__ import annotations

import math

import numpy as np

from .. import config as C
from .space import TuneError

#: a trial whose run did not finish or finished with these statuses is pruned
BAD_STATUSES = ("diverged", "failed", "suspect", "error")


def _torque_use(cfg, ev) -> float | None:
    act = cfg.actuator
    if act.kind != "limited":
        return None
    n = cfg.arm.joints
    lim = C.joint_array(act.torque_limit, n)
    peaks = [ev["joints"][j]["peak_torque_Nm"] for j in ev["joints"]]
    if any(p is None for p in peaks):
        return None
    return float(max(p / l for p, l in zip(peaks, lim) if math.isfinite(l)) if any(map(math.isfinite, lim)) else 0.0)


def evaluate_trial(d: dict) -> dict:
    """Build and run one trial config; ``{"status", "message", "metrics", "torque_use"}``
    (metrics: the aggregates of :func:`fitsmc.metrics.evaluate_run`)."""
    from ..build import build
    from ..compare import run_metrics

    cfg = C.parse_config(d, source="trial config")
    run = build(cfg)
    res = run.simulate(throw=False)
    ev = run_metrics(res, run.arm, run.drive_torque(res))
    return {"status": res.status, "message": str(res.message)[:300], "metrics": ev["aggregate"],
            "reasons": ev.get("aggregate_reasons", {}), "torque_use": _torque_use(cfg, ev)}


def scenario_configs(cfg, d: dict) -> list[dict]:
    """The configs a trial runs: ``[d]``, or with ``tune.scenarios = K`` the Monte Carlo samples
    0..K-1 of ``[montecarlo.sample]`` drawn with ``tune.scenario_seed`` (and the encoder noise
    seed per run, exactly as ``fitsmc montecarlo --seed <scenario_seed>`` draws runs 0..K-1)
    applied to ``d``."""
    from ..montecarlo.sampling import apply_sample, noise_seed, sample_run

    k = cfg.tune.scenarios
    if not k:
        return [d]
    seed = cfg.tune.scenario_seed
    enc = cfg.sensor.kind == "encoder"
    out = []
    for i in range(k):
        sd = apply_sample(d, sample_run(cfg, seed, i), noise_seed(seed, i) if enc else None)
        sd["name"] = f"{d.get('name', cfg.name)}:scenario{i}"
        out.append(sd)
    return out


def _check_scenarios(cfg, kind: str) -> None:
    """``tune.scenarios`` needs a sample to draw from, and one that does not set the tuned gains
    (checked here, not in the config: a Monte Carlo of the same config may sample them)."""
    k = cfg.tune.scenarios
    if not k:
        return
    if not cfg.montecarlo.sample:
        raise TuneError(f"tune.scenarios = {k}: needs [montecarlo.sample] to draw the scenarios from (it is empty); "
                        "set tune.scenarios = 0 to tune on the config's own scenario")
    gains = [key for key in cfg.montecarlo.sample if key.startswith(f"compare.{kind}.")]
    if gains:
        raise TuneError(f'tune.scenarios = {k}: [montecarlo.sample] samples the tuned gains ("{gains[0]}"), which each trial '
                        f"sets: remove them or set tune.scenarios = 0")


def evaluate_scenarios(cfg, d: dict) -> dict:
    """:func:`evaluate_trial` of every scenario of ``d`` (:func:`scenario_configs`), combined:
    each metric the ``tune.scenario_stat`` over the scenarios (null if null in any), the torque
    use the worst; a scenario that does not finish ok makes the trial's status (named)."""
    ds = scenario_configs(cfg, d)
    if len(ds) == 1:
        return evaluate_trial(ds[0])
    rs = [evaluate_trial(x) for x in ds]
    for i, r in enumerate(rs):
        if r["status"] != "ok":
            return {**r, "message": f"scenario {i}: {r['message']}"}
    stat = np.mean if cfg.tune.scenario_stat == "mean" else np.max
    metrics, reasons = {}, {}
    for k in rs[0]["metrics"]:
        vals = [r["metrics"][k] for r in rs]
        if any(v is None for v in vals):
            i = next(i for i, v in enumerate(vals) if v is None)
            metrics[k] = None
            reasons[k] = f"scenario {i}: {rs[i]['reasons'].get(k, 'null')}"
        else:
            metrics[k] = float(stat(vals))
    uses = [r["torque_use"] for r in rs]
    return {"status": "ok", "message": "", "metrics": metrics, "reasons": reasons,
            "torque_use": None if any(u is None for u in uses) else float(max(uses)),
            "scenario_metrics": [r["metrics"] for r in rs]}


def _score(tune, out: dict, baseline: dict | None):
    """(values or None, reason, constraints) of one evaluated trial."""
    m = out["metrics"]
    if out["status"] in BAD_STATUSES or out["status"] not in ("ok",):
        return None, f"run {out['status']}: {out['message']}", None
    names = list(tune.objectives) if tune.objective == "pareto" else [k for k, w in tune.weights.items() if w > 0]
    for k in names:
        if m.get(k) is None or not math.isfinite(m[k]):
            return None, f"metric {k} is not available: {out['reasons'].get(k, 'null')}", None
    if tune.objective == "pareto":
        values = [float(m[k]) for k in names]
    else:
        total = 0.0
        for k in names:
            # a fixed scale (tune.scales) makes the objective the same for every controller
            scale = tune.scales.get(k, (baseline or {}).get(k))
            scale = scale if scale is not None and math.isfinite(scale) and scale > 0 else 1.0
            total += tune.weights[k] * m[k] / scale
        values = [total]
    cons = []
    if tune.max_torque_use is not None:
        u = out["torque_use"]
        cons.append(0.0 if u is None else u - tune.max_torque_use)
    if tune.max_overshoot_pct is not None:
        o = m.get("overshoot_pct")
        cons.append(0.0 if o is None else o - tune.max_overshoot_pct)
    return values, None, cons or [0.0]

"""Sampling of a Monte Carlo batch: per-run draws, the sampled config, the batch validation.

Sampling (``[montecarlo.sample]``, dotted config key -> distribution): run ``i`` draws the value
of key ``k`` from ``np.random.default_rng([seed, i, crc32(k)])``, so run i's sample depends
only on (seed, i, key) - the same in every process, on a Dask cluster and in every invocation,
and adding a key leaves the other keys' draws unchanged.  ``per_joint = true`` draws one value
per joint.  A key whose config value is an integer gets the sample rounded.  A config with an
encoder gets a per-run noise seed ``default_rng([seed, i, crc32("sensor.seed")])``.  Every
controller of ``montecarlo.controllers`` (names of :data:`fitsmc.config.COMPARE_CONTROLLERS`,
see :mod:`fitsmc.compare`) is evaluated on the same sample.

Controller gains are sampled *per controller kind*: ``compare.<kind>.<gain>`` (kind ``pid``,
``ctc``, ``smc`` or ``fitsmc``; the last reaches ``fitsmc``, ``fitsmc_nocomp`` and
``fitsmc_ideal``), e.g. ``"compare.fitsmc.alpha"`` or ``"compare.pid.omega"``.  Without a
``[compare.<kind>]`` table the sample is set into the gains that kind runs with (``[controller]``
when of that kind, else the defaults).  ``controller.*`` keys are refused (they would reach one
kind only, or silently none), and so are keys no controller of the batch uses
(``compare.pid.*`` without ``pid``, ``estimator.*`` without ``fitsmc``).

Samplers (``[montecarlo] sampler``): ``"random"`` (the default) draws as above; ``"sobol"``
(scrambled Sobol' points) and ``"lhs"`` (a Latin hypercube), both from ``scipy.stats.qmc``, build
one design of ``montecarlo.design_runs`` points over every sampled value (a per-joint key takes
one dimension per joint), seeded by ``seed`` alone, and run ``i`` takes point ``i`` through each
distribution's inverse CDF (:func:`from_unit`).  ``--runs`` must equal ``design_runs``: a Latin
hypercube is one only as a whole, and a different size is a different experiment.

Before the first run the whole batch is validated (:func:`validate_batch`): every controller's
config is parsed with every sampled key at each extreme of its distribution (uniform and
log-uniform: low and high; normal: low/high when given, else mean -/+ 6 std; choice: the
smallest and largest value), one key at a time on the config's own values, then (up to
:data:`MAX_PAIRWISE_KEYS` keys) every pair at opposite ends, then all keys at their smallest and
all at their largest value.  Keys on the time grid (:data:`GRID_KEYS`: ``sim.t_final``,
``sim.dt_plant``, ...) take only ``dist = "choice"``, and every listed value is checked.  A key
that makes any controller's config invalid is a one-line error before anything runs.  What is
not guaranteed: the interior of a region whose ends are valid (a constraint that fails only
between the ends), and combinations of three or more keys at mixed ends.  A run that still fails
(a diverging controller, a normal draw beyond 6 std) is recorded
with ``status = "failed"``; the batch goes on and ``fitsmc montecarlo`` exits 1, printing the
count and the first reasons.
"""

from __future__ import annotations

import functools
import json
import math
import zlib

import numpy as np

from .. import config as C

NOISE_KEY = "sensor.seed"
#: a normal distribution without low/high is validated at mean -/+ this many std
NORMAL_EXTREME_STD = 6.0
MESSAGE_CHARS = 300


def _stream(key: str) -> int:
    return zlib.crc32(key.encode("utf-8"))


def _short(text, n: int = MESSAGE_CHARS) -> str:
    text = " | ".join(str(text).splitlines())
    return text if len(text) <= n else text[: n - 3] + "..."


def draw(dist, rng: np.random.Generator, size=None):
    """One sample (``size`` None) or ``size`` samples of a validated distribution table."""
    if dist.dist == "uniform":
        x = rng.uniform(dist.low, dist.high, size)
    elif dist.dist == "normal":
        x = rng.normal(dist.mean, dist.std, size)
        if dist.low is not None or dist.high is not None:
            x = np.clip(x, -np.inf if dist.low is None else dist.low, np.inf if dist.high is None else dist.high)
    elif dist.dist == "loguniform":
        x = np.exp(rng.uniform(math.log(dist.low), math.log(dist.high), size))
    else:
        x = np.asarray(dist.values, dtype=float)[rng.integers(0, len(dist.values), size)]
    return np.asarray(x, dtype=float).tolist() if size is not None else float(x)


def extremes(dist) -> tuple[float, float, float]:
    """(smallest, centre, largest) value of a distribution; :func:`validate_batch` checks the two ends."""
    if dist.dist in ("uniform", "loguniform"):
        lo, hi = dist.low, dist.high
        mid = math.sqrt(lo * hi) if dist.dist == "loguniform" else 0.5 * (lo + hi)
    elif dist.dist == "normal":
        lo = dist.mean - NORMAL_EXTREME_STD * dist.std if dist.low is None else max(dist.low, dist.mean - NORMAL_EXTREME_STD * dist.std)
        hi = dist.mean + NORMAL_EXTREME_STD * dist.std if dist.high is None else min(dist.high, dist.mean + NORMAL_EXTREME_STD * dist.std)
        lo, hi = min(lo, hi), max(lo, hi)
        mid = min(max(dist.mean, lo), hi)
    else:
        lo, hi = min(dist.values), max(dist.values)
        mid = sorted(dist.values)[len(dist.values) // 2]
    return float(lo), float(mid), float(hi)


def from_unit(dist, u):
    """The value of a distribution at quantile ``u`` in [0, 1) (inverse CDF; array or float)."""
    u = np.asarray(u, dtype=float)
    if dist.dist == "uniform":
        x = dist.low + u * (dist.high - dist.low)
    elif dist.dist == "loguniform":
        x = np.exp(math.log(dist.low) + u * (math.log(dist.high) - math.log(dist.low)))
    elif dist.dist == "normal":
        from scipy.stats import norm

        # a quantile of exactly 0 (the first Sobol' point unscrambled) would be -inf
        x = dist.mean + dist.std * norm.ppf(np.clip(u, 1e-12, 1 - 1e-12))
        if dist.low is not None or dist.high is not None:
            x = np.clip(x, -np.inf if dist.low is None else dist.low, np.inf if dist.high is None else dist.high)
    else:
        k = len(dist.values)
        x = np.asarray(dist.values, dtype=float)[np.minimum((u * k).astype(int), k - 1)]
    return x


@functools.lru_cache(maxsize=4)
def _design(sampler: str, seed: int, runs: int, dims: int) -> np.ndarray:
    """The (runs, dims) quasi-random design in [0, 1) of ``sampler`` (scipy.stats.qmc), seeded by
    ``seed`` only: the same in every process and on every worker."""
    import warnings

    from scipy.stats import qmc

    rng = np.random.default_rng([seed, _stream(f"montecarlo.{sampler}")])
    engine = qmc.Sobol(d=dims, scramble=True, seed=rng) if sampler == "sobol" else qmc.LatinHypercube(d=dims, seed=rng)
    with warnings.catch_warnings():
        # Sobol' balance is best for 2^m points; any design size is still a valid low-discrepancy set
        warnings.simplefilter("ignore", UserWarning)
        pts = engine.random(runs)
    pts.setflags(write=False)
    return pts


def sample_run(cfg: C.Config, seed: int, i: int) -> dict:
    """Run ``i``'s sampled values {dotted key: float or per-joint list} (see the module docstring)."""
    out = {}
    n = cfg.arm.joints
    mc = cfg.montecarlo
    if mc.sampler != "random" and mc.sample:
        if not 0 <= i < mc.design_runs:
            raise ValueError(f"run {i} is outside the {mc.sampler} design of montecarlo.design_runs = {mc.design_runs} points")
        dims = sum(n if d.per_joint else 1 for d in mc.sample.values())
        row = _design(mc.sampler, int(seed), int(mc.design_runs), dims)[i]
        k = 0
        for key, dist in mc.sample.items():
            w = n if dist.per_joint else 1
            x = from_unit(dist, row[k:k + w])
            out[key] = [float(v) for v in x] if dist.per_joint else float(x[0])
            k += w
        return out
    for key, dist in mc.sample.items():
        rng = np.random.default_rng([seed, i, _stream(key)])
        out[key] = draw(dist, rng, n if dist.per_joint else None)
    return out


def noise_seed(seed: int, i: int) -> int:
    """Run ``i``'s encoder noise seed."""
    return int(np.random.default_rng([seed, i, _stream(NOISE_KEY)]).integers(0, 2**63 - 1))


def _get(d: dict, parts):
    for p in parts:
        d = d[p]
    return d


def apply_sample(base: dict, sample: dict, nseed: int | None) -> dict:
    """A copy of the config dict ``base`` with the sampled values set (integers rounded).

    A ``compare.<kind>.<gain>`` key without a ``[compare.<kind>]`` table first gets the table
    that kind runs with (``[controller]`` when of that kind, else the defaults)."""
    d = json.loads(json.dumps(base))
    for key, val in sample.items():
        parts = key.split(".")
        if parts[0] == "compare" and parts[1] in C._GAIN_TABLES and d["compare"].get(parts[1]) is None:
            ctl = d.get("controller", {})
            d["compare"][parts[1]] = dict(ctl) if ctl.get("kind") == parts[1] else {"kind": parts[1]}
        table = _get(d, parts[:-1])
        old = table.get(parts[-1])
        if isinstance(old, int) and not isinstance(old, bool):
            val = [int(round(v)) for v in val] if isinstance(val, list) else int(round(val))
        table[parts[-1]] = val
    if nseed is not None and d.get("sensor", {}).get("kind") == "encoder":
        d["sensor"]["seed"] = nseed
    return d


#: keys on the time grid of a run (see :func:`validate_batch`)
GRID_KEYS = frozenset({"sim.t_final", "sim.dt_plant", "sim.control_period", "sim.log_period", "reference.t_step",
                       "reference.t_start", "reference.duration"})
#: up to this many sampled keys, every pair is also checked at opposite ends (2 k (k - 1) / 2 configs)
MAX_PAIRWISE_KEYS = 12


def validate_batch(cfg: C.Config) -> int:
    """Parse every controller's config of the batch at the extremes of every sampled key.

    Raises :class:`fitsmc.config.ConfigError` (one line) naming the key, the extreme value, the
    controller and the config's own message.  Returns the number of configs checked."""
    from ..compare import variant_config

    base = C.config_to_dict(cfg)
    sample = cfg.montecarlo.sample
    if not sample:
        return 0
    n = cfg.arm.joints
    ext = {k: extremes(d) for k, d in sample.items()}

    def val(key, x):
        return [x] * n if sample[key].per_joint else x

    # keys on the time grid: a continuous draw is almost never a whole number of control periods
    # (every run of such a batch failed), so they take a choice, and every choice is checked
    for key, dist in sample.items():
        if key in GRID_KEYS and dist.dist != "choice":
            raise C.ConfigError(f'montecarlo.sample."{key}": a time-grid key can only be sampled with dist = "choice" '
                                f"(a {dist.dist} draw is almost never a whole number of control and log periods); "
                                "list the values to try")
    # one key at a time on the config's own values (so a message blames the right key), then
    # pairs of keys at opposite ends (tau_static low with tau_coulomb high), then all keys
    # together at their smallest and largest values (interactions between keys)
    probes = []
    for key, (lo, _, hi) in ext.items():
        values = sorted(set(sample[key].values)) if key in GRID_KEYS else (lo, hi)
        for x in values:
            probes.append((f'montecarlo.sample."{key}" = {x:.6g}' + (" (every joint)" if sample[key].per_joint else ""),
                           {key: val(key, x)}))
    keys = list(ext)
    if 1 < len(keys) <= MAX_PAIRWISE_KEYS:
        for a in range(len(keys)):
            for b in range(a + 1, len(keys)):
                ka, kb = keys[a], keys[b]
                for ia, ib in ((0, 2), (2, 0)):
                    probes.append((f'montecarlo.sample."{ka}" = {ext[ka][ia]:.6g} with "{kb}" = {ext[kb][ib]:.6g}',
                                   {ka: val(ka, ext[ka][ia]), kb: val(kb, ext[kb][ib])}))
    if len(sample) > 1:
        for side, j in (("smallest", 0), ("largest", 2)):
            probes.append((f"every sampled key at its {side} value", {k: val(k, e[j]) for k, e in ext.items()}))
    checked = 0
    for what, probe in probes:
        try:
            pc = C.parse_config(apply_sample(base, probe, None), source="sampled config")
        except C.ConfigError as exc:
            raise C.ConfigError(f"{what}: the sampled config is invalid: {_short(exc)} "
                                "(narrow the distribution, or give a normal one low/high)") from None
        for name in cfg.montecarlo.controllers:
            try:
                variant_config(pc, name)
            except C.ConfigError as exc:
                raise C.ConfigError(f"{what}: controller {name}'s config is invalid: {_short(exc)} "
                                    "(narrow the distribution, or give a normal one low/high)") from None
            checked += 1
    return checked


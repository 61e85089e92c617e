"""``fitsmc montecarlo``: a config's scenario under sampled parameters, run by run, resumable.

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

Before the first run the whole batch is validated (:func:`validate_batch`): every controller's
config is parsed with every sampled key at each extreme of its distribution (uniform and
log-uniform: low and high; normal: low/high when given, else mean -/+ 6 std; choice: the
smallest and largest value), one key at a time on the config's own values, then all keys at
their smallest and all at their largest value.  A key that makes any controller's config invalid is a one-line error before anything
runs.  A run that still fails (a diverging controller, a normal draw beyond 6 std) is recorded
with ``status = "failed"``; the batch goes on and ``fitsmc montecarlo`` exits 1, printing the
count and the first reasons.

Experiment (``DIR/experiment.json``, written before the first record): the id of the
experiment is the hash of its ingredients: the validated config, the seed, the SHA-256 of every
input file (``arm.file``, ``estimator.file``) and the versions of fitsmc, numpy, numba and
scipy.  ``--resume`` recomputes them and refuses, naming every difference (a config key, a
file's content, a version), to continue a batch whose ingredients changed.  Every worker
recomputes them too; a worker that differs (another numba on a cluster node, another weight
file) records its runs as failed with the difference as message.

Records: each finished run is appended to ``DIR/runs.jsonl`` as one JSON line
``{"run", "experiment", "seed", "sample", "noise_seed", "status", "message", "controllers":
{name: {"status", "message", "metrics"}}, "wall_time_s", "finished_at", "worker"}``, then
flushed and ``os.fsync``'d; everything but the last three keys is a function of (config,
seed, i).  Reading is strict (:func:`scan_runs`): every key present with its type, ``run`` an
integer (not a bool, not 1.7, not "3") in [0, runs), metrics numbers or null, no NaN/Infinity;
a duplicate run identical but for the last three keys is tolerated, a conflicting one is an
error naming the run and both lines.  ``--resume`` decides the file is this experiment's before
it changes anything, then repairs and reports each repair on stderr: a torn last line (a kill
mid-write) is dropped ("runs.jsonl: dropped a torn last line of N bytes"), a complete last
record that only lacks its newline gets it.  Only missing runs are computed (a failed run is
finished, not retried).

Execution: in this process for ``workers = 1``; local processes
(``concurrent.futures.ProcessPoolExecutor``, spawn) otherwise, capped by the CPU cores and the
available memory (~300 MB + the run's log per worker; the cap is reported); or a Dask
distributed cluster (``scheduler = "tcp://host:port"``, which must answer the Dask handshake
within :data:`CONNECT_TIMEOUT_S`).  Local workers end with their parent (``PR_SET_PDEATHSIG``
on Linux, and a thread watching the parent pid everywhere); SIGTERM of the parent stops its
workers and exits 143.  A run whose worker is lost (killed, out of memory) is retried once in a
fresh single-worker pool; lost again it is recorded as failed with ``"worker lost twice"``.

Summary (``summary.json``, ``summary.md``, ``mc_hist.png``, ``mc_box.png``): per controller
and metric the 5/25/50/75/95th percentiles, mean, min, max over the runs that finished ok, and
the fraction of *all* runs meeting each ``[montecarlo.targets]`` bound (metric <= value; a
failed run does not meet it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import socket
import struct
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np

from . import config as C
from .io import fmt_number, md_table, write_json_atomic, write_text_atomic
from .simulation import config_hash, to_jsonable

RUNS_FILE = "runs.jsonl"
EXPERIMENT_FILE = "experiment.json"
PERCENTILES = (5, 25, 50, 75, 95)
#: metrics shown in the Markdown summary and the plots
SUMMARY_METRICS = ("final_tool_error_mm", "itae_rad_s2", "rms_error_rad", "settling_time_s", "overshoot_pct",
                   "peak_torque_Nm", "chattering_Nm_s")
NOISE_KEY = "sensor.seed"
#: record keys that depend on where and when a run was computed, not on (config, seed, i)
VOLATILE_KEYS = ("wall_time_s", "finished_at", "worker")
#: a normal distribution without low/high is validated at mean -/+ this many std
NORMAL_EXTREME_STD = 6.0
#: seconds a --scheduler has to answer the Dask handshake (and to hand out a client)
CONNECT_TIMEOUT_S = 10.0
#: memory of one worker process beyond its run's log (interpreter, numpy, numba, kernels, the
#: FFNN fit) [bytes]; measured: 277 MB peak RSS for one run of configs/realistic.toml (3 controllers)
WORKER_BASE_BYTES = 300 * 2**20
#: test hook: "RUN" kills the worker computing RUN at every attempt, "RUN@0" at the first only;
#: "RUN:raise" raises an error in the task instead
CRASH_ENV = "FITSMC_MC_TEST_CRASH"
MESSAGE_CHARS = 300


class Terminated(BaseException):
    """The batch received SIGTERM (its workers were stopped).  A BaseException, so that the
    per-controller ``except Exception`` of :func:`run_one` cannot record it as a failed run."""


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


def sample_run(cfg: C.Config, seed: int, i: int) -> dict:
    """Run ``i``'s sampled values {dotted key: float or per-joint list} (see the module docstring)."""
    out = {}
    n = cfg.arm.joints
    for key, dist in cfg.montecarlo.sample.items():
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


def validate_batch(cfg: C.Config) -> int:
    """Parse every controller's config of the batch at the extremes of every sampled key.

    Raises :class:`fitsmc.config.ConfigError` (one line) naming the key, the extreme value, the
    controller and the config's own message.  Returns the number of configs checked."""
    from .compare import variant_config

    base = C.config_to_dict(cfg)
    sample = cfg.montecarlo.sample
    if not sample:
        return 0
    n = cfg.arm.joints
    ext = {k: extremes(d) for k, d in sample.items()}

    def val(key, x):
        return [x] * n if sample[key].per_joint else x

    # one key at a time on the config's own values (so a message blames the right key), then all
    # keys together at their smallest and largest values (interactions between keys)
    probes = []
    for key, (lo, _, hi) in ext.items():
        for x in (lo, hi):
            probes.append((f'montecarlo.sample."{key}" = {x:.6g}' + (" (every joint)" if sample[key].per_joint else ""),
                           {key: val(key, x)}))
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


# ============================================================================ the experiment
def _versions() -> dict:
    import numba
    import scipy

    from . import __version__

    return {"fitsmc": __version__, "numpy": np.__version__, "numba": numba.__version__, "scipy": scipy.__version__}


def input_files(base: dict) -> dict:
    """{config key: path} of the files a config reads (``arm.file``, ``estimator.file``)."""
    out = {}
    for table in ("arm", "estimator"):
        f = (base.get(table) or {}).get("file")
        if f is not None:
            out[f"{table}.file"] = f
    return out


def file_sha256(key: str, path) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise ValueError(f"{key} = {str(path)[:200]!r}: cannot read it ({exc.strerror or exc})") from None
    return h.hexdigest()


def experiment_ingredients(base: dict, seed: int) -> dict:
    """What an experiment's numbers depend on beyond the run index (see the module docstring)."""
    return {"config": base, "seed": int(seed),
            "files": {k: {"path": str(p), "sha256": file_sha256(k, p)} for k, p in input_files(base).items()},
            "versions": _versions()}


def ingredients_id(ing: dict) -> str:
    return config_hash(ing)


def experiment_id(base: dict, seed: int) -> str:
    """Hash of the experiment's ingredients: records of one experiment share it."""
    return ingredients_id(experiment_ingredients(base, seed))


def _flat(d, prefix=""):
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    return {prefix[:-1]: d}


def diff_ingredients(old: dict, new: dict, limit: int = 6) -> list:
    """Human-readable differences ``key: old -> new`` between two ingredient sets."""
    a, b = _flat(old), _flat(new)
    out = []
    for k in sorted(set(a) | set(b)):
        if a.get(k, "(absent)") != b.get(k, "(absent)"):
            label = k.replace(".sha256", " content (sha256)")
            out.append(f"{label}: {_short(json.dumps(a.get(k, '(absent)')), 60)} -> {_short(json.dumps(b.get(k, '(absent)')), 60)}")
    return out[:limit] + ([f"... and {len(out) - limit} more"] if len(out) > limit else [])


def run_one(base: dict, i: int, seed: int, expect: dict | None = None) -> dict:
    """Compute run ``i`` of the experiment ``(base, seed)``; returns its JSON-ready record.

    ``expect`` is the parent's ``{"id", "files", "versions"}``: a worker whose own input files or
    versions differ records the run as failed naming the difference.  Never raises for a bad
    sample or a diverging controller: those are ``status = "failed"``.
    """
    from .compare import evaluate, nan_metrics

    t0 = time.perf_counter()
    cfg = C.parse_config(base, source="montecarlo config")
    sample = sample_run(cfg, seed, i)
    nseed = noise_seed(seed, i) if cfg.sensor.kind == "encoder" else None
    rec = {"run": int(i), "experiment": None, "seed": int(seed), "sample": sample,
           "noise_seed": nseed, "status": "ok", "message": "", "controllers": {}}
    bad_env = None
    try:
        mine = experiment_ingredients(base, seed)
        rec["experiment"] = ingredients_id(mine)
        if expect is not None and rec["experiment"] != expect["id"]:
            theirs = {"files": expect["files"], "versions": expect["versions"]}
            bad_env = "; ".join(diff_ingredients(theirs, {"files": mine["files"], "versions": mine["versions"]}))
    except ValueError as exc:
        bad_env = f"it cannot read an input file: {exc}"
    if expect is not None:
        rec["experiment"] = expect["id"]
    elif rec["experiment"] is None:
        rec["experiment"] = "unknown"
    if bad_env is not None:
        rec.update(status="failed", message=_short(f"worker {socket.gethostname()} differs from the experiment: {bad_env}"))
        rcfg = None
    else:
        try:
            rcfg = C.parse_config(apply_sample(base, sample, nseed), source=f"montecarlo run {i}")
        except C.ConfigError as exc:
            rec.update(status="failed", message=" | ".join(str(exc).splitlines()))
            rcfg = None
    if rcfg is not None:
        for name in cfg.montecarlo.controllers:
            try:
                r = evaluate(rcfg, name)["record"]
                # an ok run's message only carries its wall time: keep records deterministic
                entry = {"status": r["status"], "message": "" if r["status"] == "ok" else r["message"],
                         "metrics": r["metrics"]}
            except Exception as exc:  # a batch records every failure and goes on
                entry = {"status": "error", "message": f"{type(exc).__name__}: {exc}", "metrics": nan_metrics()}
            rec["controllers"][name] = entry
        bad = {k: v for k, v in rec["controllers"].items() if v["status"] != "ok"}
        if bad:
            rec["status"] = "failed"
            rec["message"] = "; ".join(f"{k}: {v['message']}" for k, v in bad.items())
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["finished_at"] = time.time()
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return to_jsonable(rec)


def _lost_record(base: dict, i: int, seed: int, expect: dict, message: str = "worker lost twice") -> dict:
    """The failed record of a run that returned no record (its worker lost twice, or an error
    raised in the worker: ``message``)."""
    from .compare import nan_metrics

    cfg = C.parse_config(base, source="montecarlo config")
    rec = {"run": int(i), "experiment": expect["id"], "seed": int(seed), "sample": sample_run(cfg, seed, i),
           "noise_seed": noise_seed(seed, i) if cfg.sensor.kind == "encoder" else None,
           "status": "failed", "message": _short(message),
           "controllers": {n: {"status": "failed", "message": _short(message), "metrics": nan_metrics()}
                           for n in cfg.montecarlo.controllers},
           "wall_time_s": None, "finished_at": time.time(), "worker": f"{socket.gethostname()}:lost"}
    return to_jsonable(rec)


# ============================================================================ the records file
_REC_TYPES = {"run": "int", "experiment": "str", "seed": "int", "sample": "dict", "noise_seed": "int?",
              "status": "status", "message": "str", "controllers": "controllers", "wall_time_s": "num?",
              "finished_at": "num", "worker": "str"}


def _is_int(x):
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x):
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


def _record_problem(rec, runs) -> str | None:
    """Why ``rec`` is not a valid run record (None when it is)."""
    if not isinstance(rec, dict):
        return f"not a JSON object ({type(rec).__name__})"
    missing = [k for k in _REC_TYPES if k not in rec]
    if missing:
        return "missing key(s) " + ", ".join(missing)
    extra = [k for k in rec if k not in _REC_TYPES]
    if extra:
        return "unknown key(s) " + ", ".join(_short(k, 40) for k in extra[:5])
    r = rec["run"]
    if not _is_int(r) or r < 0 or (runs is not None and r >= runs):
        rng = f"[0, {runs})" if runs is not None else ">= 0"
        return (f"run = {_short(json.dumps(r), 40)} is not an integer in {rng}"
                + (" (a larger --runs continues it)" if _is_int(r) and runs is not None and r >= runs else ""))
    for k, t in _REC_TYPES.items():
        v = rec[k]
        ok = {"int": _is_int(v), "str": isinstance(v, str), "dict": isinstance(v, dict),
              "int?": v is None or _is_int(v), "num": _is_num(v), "num?": v is None or _is_num(v),
              "status": v in ("ok", "failed"), "controllers": isinstance(v, dict)}[t]
        if not ok:
            return f"{k} = {_short(json.dumps(v), 40)} has the wrong type or value"
    for name, c in rec["controllers"].items():
        if not isinstance(c, dict) or set(c) != {"status", "message", "metrics"}:
            return f"controllers.{_short(name, 40)} must be an object with status, message, metrics"
        if not isinstance(c["status"], str) or not isinstance(c["message"], str) or not isinstance(c["metrics"], dict):
            return f"controllers.{_short(name, 40)}: status and message must be strings, metrics an object"
        for m, x in c["metrics"].items():
            if x is not None and not _is_num(x):
                return f"controllers.{_short(name, 40)}.metrics.{_short(m, 40)} = {_short(json.dumps(x), 40)} is not a number or null"
    return None


def _reject_constant(c):
    raise ValueError(f"{c} is not JSON")


class RunsFile:
    """A scanned ``runs.jsonl``: ``records`` {run: record}, ``lines`` {run: line number}, and the
    state of its tail: ``end`` (bytes up to the last newline), ``torn`` (bytes after it that do not
    form a record), ``unterminated`` (a valid last record lacking its newline)."""

    def __init__(self, path, records, lines, end, torn, unterminated):
        self.path, self.records, self.lines = path, records, lines
        self.end, self.torn, self.unterminated = end, torn, unterminated


def scan_runs(path, runs: int | None = None) -> RunsFile:
    """Read and validate a ``runs.jsonl`` without changing it (see the module docstring).

    Raises ``ValueError`` naming the file, the line and the problem."""
    path = Path(path)
    if not path.exists():
        return RunsFile(path, {}, {}, 0, 0, None)
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    out, where = {}, {}

    def parse(line, k):
        try:
            rec = json.loads(line, parse_constant=_reject_constant)
        except (ValueError, RecursionError) as exc:
            return None, f"not JSON ({_short(exc, 80)})"
        return rec, _record_problem(rec, runs)

    def add(rec, k):
        i = rec["run"]
        if i in out:
            a = {x: v for x, v in out[i].items() if x not in VOLATILE_KEYS}
            b = {x: v for x, v in rec.items() if x not in VOLATILE_KEYS}
            if a != b:
                diff = sorted(x for x in set(a) | set(b) if a.get(x) != b.get(x))
                raise ValueError(f"{path}: line {k} holds run {i} again with other content than line {where[i]} "
                                 f"(differs in {', '.join(diff)}); remove one of them")
            return
        out[i], where[i] = rec, k

    k = 0
    for k, line in enumerate(data[:end].split(b"\n")[:-1], 1):
        if not line.strip():
            continue
        rec, problem = parse(line, k)
        if problem is not None:
            raise ValueError(f"{path}: line {k} is not a run record: {problem}")
        add(rec, k)
    tail = data[end:]
    torn, unterminated = 0, None
    if tail.strip():
        rec, problem = parse(tail, k + 1)
        if problem is None:
            add(rec, k + 1)
            unterminated = rec["run"]
        else:
            torn = len(tail)
    elif tail:
        torn = len(tail)
    return RunsFile(path, out, where, end, torn, unterminated)


def read_runs(path, *, truncate_torn: bool = False, runs: int | None = None, report=None) -> dict:
    """{run: record} of a valid ``runs.jsonl`` (:func:`scan_runs`); with ``truncate_torn`` the
    tail is repaired (:func:`repair_tail`), each repair passed to ``report``."""
    rf = scan_runs(path, runs)
    if truncate_torn:
        repair_tail(rf, report)
    return rf.records


def repair_tail(rf: RunsFile, report=None) -> list:
    """Drop a torn last line or complete an unterminated last record; returns the repair messages."""
    notes = []
    if rf.torn:
        with rf.path.open("r+b") as fh:
            fh.truncate(rf.end)
            fh.flush()
            os.fsync(fh.fileno())
        notes.append(f"{rf.path.name}: dropped a torn last line of {rf.torn} bytes")
    elif rf.unterminated is not None:
        with rf.path.open("ab") as fh:
            fh.write(b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        notes.append(f"{rf.path.name}: completed the last record (run {rf.unterminated}) with its missing newline")
    for n in notes:
        if report is not None:
            report(n)
    return notes


class _Appender:
    """Append one JSON line per record, flushed and fsync'd before the next."""

    def __init__(self, path: Path):
        self.fh = path.open("a", encoding="utf-8")

    def write(self, rec: dict):
        self.fh.write(json.dumps(rec, allow_nan=False, sort_keys=True) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


# ============================================================================ local workers
def _available_memory() -> int | None:
    """Available memory [bytes]: MemAvailable of /proc/meminfo, else the free physical pages."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def worker_bytes(cfg: C.Config) -> int:
    """Estimated memory of one worker running one run of ``cfg`` [bytes]: the base process plus
    the logged signals (about 40 float64 rows per joint per log sample, twice for copies)."""
    s = cfg.sim
    period = s.log_period or s.control_period or s.dt_plant
    samples = s.t_final / period + 2
    return int(WORKER_BASE_BYTES + 2 * 8 * 40 * cfg.arm.joints * samples)


def cap_workers(requested: int, cfg: C.Config, *, cores=None, available=None) -> tuple[int, str | None]:
    """(workers to start, message naming what capped them or None)."""
    cores = _cores() if cores is None else cores
    available = _available_memory() if available is None else available
    per = worker_bytes(cfg)
    n, why = requested, []
    if n > cores:
        n = cores
        why.append(f"{cores} CPU cores")
    if available is not None:
        by_mem = max(1, int(available // per))
        if n > by_mem:
            n = by_mem
            why.append(f"{available / 2**30:.2f} GiB available memory / ~{per / 2**30:.2f} GiB per worker")
    msg = f"--workers {requested} capped to {n} ({'; '.join(why)})" if n < requested else None
    return n, msg


_STARTED = None       # in a worker: the file each task appends its run index to when it starts


def _die_with_parent(parent_pid: int):
    """Make this worker end when ``parent_pid`` ends (prctl on Linux, a watchdog thread everywhere)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)          # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):                        # pragma: no cover - no prctl
            pass
    if os.getppid() != parent_pid:                               # the parent died before the prctl
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="fitsmc-parent-watch", daemon=True).start()


def _worker_init(parent_pid: int, started: str):
    global _STARTED
    _STARTED = started
    # the parent handles Ctrl-C and stops the workers: a worker must not die with a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent_pid)


def _pool_task(base, i, seed, attempt, expect):
    if _STARTED is not None:
        # one small O_APPEND write: atomic, and nothing a killed worker can leave half-written for
        # the parent to block on (a pipe or queue could)
        fd = os.open(_STARTED, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, f"{int(i)}\n".encode())
        finally:
            os.close(fd)
    crash = os.environ.get(CRASH_ENV)
    if crash:
        spec, _, mode = crash.partition(":")
        run, _, at = spec.partition("@")
        if int(run) == i and (not at or int(at) == attempt):
            if mode == "raise":
                raise RuntimeError(f"test crash of run {i}")
            os.kill(os.getpid(), signal.SIGKILL)
    return run_one(base, i, seed, expect)


def _kill_pool(pool):
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(2.0)
        except (OSError, ValueError, AssertionError, AttributeError):
            pass


def _run_pool(base, todo, seed, workers, sink, expect, report):
    """Run ``todo`` in local processes; a lost run is retried once alone (see the module docstring)."""
    import multiprocessing as mp
    import tempfile
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    attempts = {i: 0 for i in todo}
    queue, alone = list(todo), []
    while queue or alone:
        if queue:
            batch, n, queue = queue, min(workers, len(queue)), []
        else:
            batch, n = [alone.pop(0)], 1
        fd, started = tempfile.mkstemp(prefix="fitsmc-mc-started-", suffix=".txt")
        os.close(fd)
        pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(), started))
        lost = []
        try:
            futs = {pool.submit(_pool_task, base, i, seed, attempts[i], expect): i for i in batch}
            for fut in as_completed(futs):
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    lost.append(futs[fut])
                    continue
                except Exception as exc:  # noqa: BLE001 - a bug in one run must not end the batch
                    rec = _lost_record(base, futs[fut], seed, expect, f"error in the worker: {type(exc).__name__}: {exc}")
                sink(rec)
        except BaseException:
            _kill_pool(pool)
            os.unlink(started)
            raise
        pool.shutdown(wait=True)
        try:
            with open(started, "rb") as fh:
                began = {int(x) for x in fh.read().split() if x.isdigit()}
        finally:
            os.unlink(started)
        if not lost:
            continue
        again, retry, dead = [], [], []
        for i in sorted(lost):
            if i not in began:
                again.append(i)                     # never started: not an attempt
            elif attempts[i] >= 1:
                dead.append(i)
                sink(_lost_record(base, i, seed, expect))
            else:
                attempts[i] += 1
                retry.append(i)
        queue += again
        alone += retry
        parts = ([f"run(s) {', '.join(map(str, retry[:10]))} retried alone"] if retry else []) \
            + ([f"{len(again)} queued run(s) resubmitted"] if again else []) \
            + ([f"run(s) {', '.join(map(str, dead[:10]))} failed (worker lost twice)"] if dead else [])
        report("a worker process was lost (killed or out of memory): " + "; ".join(parts))


# ============================================================================ Dask
def _probe_dask(address: str, timeout: float):
    """Check that ``address`` answers the Dask TCP handshake within ``timeout`` seconds.

    A Dask server writes its handshake right after accepting: an 8-byte little-endian length
    and that many bytes of frames (a count, their lengths, a msgpack map).  Silence, a closed
    connection or anything else (an HTTP server, another protocol, random bytes) is a
    ``ValueError``: garbage must not reach ``distributed``, which sizes buffers from it."""
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, _, port = hostport.rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port.split("/")[0])
    except ValueError:
        raise ValueError(f"--scheduler {address[:200]}: expected tcp://HOST:PORT") from None
    where = f"--scheduler {address[:200]}"
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            def read(n):
                buf = b""
                while len(buf) < n:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError
                    s.settimeout(left)
                    chunk = s.recv(min(n - len(buf), 1 << 16))
                    if not chunk:
                        raise ConnectionError("closed the connection")
                    buf += chunk
                return buf
            try:
                (size,) = struct.unpack("<Q", read(8))
                if not 16 <= size <= 1 << 20:
                    raise ValueError(f"{where}: the server answered, but not the Dask protocol "
                                     f"(its first 8 bytes announce {size} bytes); is this a Dask scheduler?")
                msg = read(size)
                # the message: uint64 frame count, the frames' uint64 lengths, then the frames; the
                # handshake is one msgpack map (the local info: compression, python, pickle-protocol)
                (nf,) = struct.unpack_from("<Q", msg)
                lengths = struct.unpack_from(f"<{nf}Q", msg, 8) if 1 <= nf <= 16 and 8 * (1 + nf) < size else ()
                head = 8 * (1 + nf)
                if not lengths or head + sum(lengths) != size or not (0x80 <= msg[head] <= 0x8F or msg[head] in (0xDE, 0xDF)):
                    raise ValueError(f"{where}: the server answered, but its first message is not a Dask handshake; "
                                     "is this a Dask scheduler?")
            except TimeoutError:
                raise ValueError(f"{where}: the server accepted the connection but sent no Dask handshake within "
                                 f"{timeout:g} s; is this a Dask scheduler?") from None
            except ConnectionError as exc:
                raise ValueError(f"{where}: the server {exc} without a Dask handshake; is this a Dask scheduler?") from None
    except (socket.timeout, TimeoutError):
        raise ValueError(f"{where}: no connection within {timeout:g} s") from None
    except OSError as exc:
        raise ValueError(f"{where}: cannot connect ({exc.strerror or exc})") from None


def connect_dask(address: str, timeout: float | None = None):
    """A ``distributed.Client`` for ``address``, or a one-line ``ValueError`` within about
    2 x ``timeout`` seconds (default :data:`CONNECT_TIMEOUT_S`; a handshake probe for tcp://,
    then the client created in a thread that is abandoned when it does not return in time)."""
    timeout = CONNECT_TIMEOUT_S if timeout is None else float(timeout)
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - a project dependency
        raise ValueError(f"--scheduler needs the 'distributed' package ({exc})") from None
    if address.startswith("tcp://") or "://" not in address:
        _probe_dask(address, timeout)
    box = {}

    def make():
        try:
            box["client"] = Client(address, timeout=f"{timeout}s")
        except BaseException as exc:  # noqa: BLE001 - reported below as one line
            box["error"] = exc

    t = threading.Thread(target=make, name="fitsmc-dask-connect", daemon=True)
    t.start()
    t.join(timeout + 5.0)
    if t.is_alive():
        raise ValueError(f"--scheduler {address[:200]}: no Dask client within {timeout + 5:g} s")
    if "error" in box:
        exc = box["error"]
        raise ValueError(f"--scheduler {address[:200]}: cannot connect to a Dask scheduler "
                         f"({type(exc).__name__}: {_short(exc, 200)})")
    return box["client"]


def _run_dask(base, todo, seed, scheduler, sink, expect):
    from distributed import as_completed

    from concurrent.futures import CancelledError as CfCancelled
    from asyncio import CancelledError as AioCancelled

    client = connect_dask(scheduler)
    try:
        futs = {client.submit(_pool_task, base, i, seed, 0, expect, pure=False, key=f"fitsmc-mc-{expect['id']}-{i}"): i
                for i in todo}
        for fut in as_completed(futs):
            try:
                rec = fut.result()
            except (CfCancelled, AioCancelled, OSError, TimeoutError) as exc:
                # the scheduler went away: nothing is recorded for the missing runs, --resume computes them
                raise ValueError(f"--scheduler {scheduler[:200]}: lost the cluster ({type(exc).__name__}: "
                                 f"{_short(exc, 120)}); finished runs are recorded, --resume continues") from None
            except Exception as exc:  # noqa: BLE001 - KilledWorker (the task killed its workers) or a worker error
                rec = _lost_record(base, futs[fut], seed, expect, f"error on the cluster: {type(exc).__name__}: {exc}")
            sink(rec)
    finally:
        try:
            client.close(timeout=CONNECT_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - closing a client of a dead scheduler
            pass


def _execute(base, todo, seed, workers, scheduler, sink, expect=None, report=print):
    """Run ``todo`` and hand each record to ``sink`` as it finishes."""
    if not todo:
        return
    if scheduler is not None:
        _run_dask(base, todo, seed, scheduler, sink, expect)
    elif workers == 1:
        for i in todo:
            sink(run_one(base, i, seed, expect))
    else:
        _run_pool(base, todo, seed, workers, sink, expect, report)


class _SigtermAsException:
    """While active (main thread only), SIGTERM raises :class:`Terminated` in the main thread."""

    def __enter__(self):
        self.old = None
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                raise Terminated("SIGTERM")
            self.old = signal.signal(signal.SIGTERM, handler)
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)
        return False


def _stderr(msg: str):
    print(f"fitsmc: {msg}", file=sys.stderr, flush=True)


def run_montecarlo(cfg: C.Config, runs: int, out, *, seed: int | None = None, workers: int | None = None,
                   scheduler: str | None = None, resume: bool = False, progress: bool = True,
                   plots: bool = True, source: str = "", report=_stderr, on_write=None) -> dict:
    """Run (or resume) ``runs`` Monte Carlo runs of ``cfg`` into ``out``; returns the summary.

    ``report`` receives one-line notes (repairs of runs.jsonl, capped workers, lost workers);
    ``on_write`` (optional) is called once, after every check and before the first change to
    ``out`` (the CLI drops the previous run's manifest there)."""
    from tqdm.auto import tqdm

    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= 1_000_000:
        raise ValueError(f"--runs must be an integer in [1, 1000000], got {runs!r}")
    seed = cfg.montecarlo.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= 2**63 - 1:
        raise ValueError(f"--seed must be an integer in [0, 2**63 - 1], got {seed!r}")
    explicit = workers is not None
    if workers is None:
        workers = _cores()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise ValueError(f"--workers must be an integer in [1, 1024], got {workers!r}")
    validate_batch(cfg)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path, exp_path = out / RUNS_FILE, out / EXPERIMENT_FILE
    base = C.config_to_dict(cfg)
    ing = experiment_ingredients(base, seed)
    exp = ingredients_id(ing)
    has_runs = path.exists() and path.stat().st_size > 0
    if has_runs and not resume:
        raise ValueError(f"{path} exists: pass --resume to continue it, or choose another --out")
    notes = []
    if resume and has_runs:
        # decide that the folder is this experiment's before changing anything in it
        try:
            old = json.loads(exp_path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except FileNotFoundError:
            raise ValueError(f"{exp_path}: missing, so the runs in {out} cannot be checked to be this experiment's "
                             "(written by an older fitsmc?); choose another --out") from None
        except (ValueError, RecursionError, OSError) as exc:
            raise ValueError(f"{exp_path}: unreadable ({_short(exc, 120)}); choose another --out") from None
        if old.get("id") != exp or old.get("ingredients") != ing:
            changes = diff_ingredients(old.get("ingredients", {}), ing) or [f"id {old.get('id')!r} != {exp!r}"]
            raise ValueError(f"{out} holds another experiment; refusing to resume (changed: {'; '.join(changes)}); "
                             "choose another --out")
        rf = scan_runs(path, runs)
        other = sorted({r["experiment"] for r in rf.records.values()} - {exp})
        if other:
            raise ValueError(f"{path}: line {min(rf.lines[i] for i, r in rf.records.items() if r['experiment'] != exp)} "
                             f"holds a run of another experiment ({other[0]} != {exp}); choose another --out")
        if on_write is not None:
            on_write()
        notes += repair_tail(rf, report)
        done = rf.records
    else:
        done = {}
        if on_write is not None:
            on_write()
        write_text_atomic(exp_path, json.dumps({"id": exp, "ingredients": ing}, indent=2, sort_keys=True,
                                               allow_nan=False) + "\n")
    todo = [i for i in range(runs) if i not in done]
    if scheduler is None and workers > 1 and todo:
        capped, msg = cap_workers(workers, cfg)
        if msg is not None and (explicit or capped < min(workers, len(todo))):
            report(msg)
            notes.append(msg)
        workers = capped
    t0 = time.perf_counter()
    bar = tqdm(total=runs, initial=runs - len(todo), desc="montecarlo", unit="run", disable=not progress or None,
               dynamic_ncols=True)
    app = _Appender(path)

    def sink(rec):
        app.write(rec)
        bar.update(1)
        if rec["status"] != "ok":
            bar.set_postfix_str(f"run {rec['run']} failed")

    def note(msg):
        notes.append(msg)
        report(msg)

    try:
        with _SigtermAsException():
            _execute(base, todo, seed, workers, scheduler, sink,
                     {"id": exp, "files": ing["files"], "versions": ing["versions"]}, note)
    finally:
        app.close()
        bar.close()
    wall = time.perf_counter() - t0
    records = scan_runs(path, runs).records
    summary = summarise(cfg, [records[i] for i in range(runs) if i in records], runs=runs, seed=seed)
    summary["execution"] = {"wall_time_s": wall, "computed_runs": len(todo), "resumed_runs": runs - len(todo),
                            "workers": None if scheduler else workers, "scheduler": scheduler,
                            "mode": "dask" if scheduler else ("in-process" if workers == 1 else "local processes")}
    summary["source"] = source
    summary["experiment"] = exp
    summary["notes"] = notes
    failed = [i for i in sorted(records) if records[i]["status"] != "ok"]
    summary["failed_count"] = len(failed)
    summary["first_failures"] = [{"run": i, "message": _short(records[i]["message"], 200)} for i in failed[:5]]
    write_json_atomic(out / "summary.json", to_jsonable(summary))
    write_text_atomic(out / "summary.md", summary_markdown(cfg, summary))
    if plots:
        plot_summary(cfg, [records[i] for i in range(runs) if i in records], out)
    return summary


# ============================================================================ summary
def _values(records, ctl, metric):
    v = []
    for r in records:
        c = r.get("controllers", {}).get(ctl)
        if c is None or c["status"] != "ok":
            continue
        x = c["metrics"].get(metric)
        if x is not None and math.isfinite(x):
            v.append(float(x))
    return np.asarray(v)


def summarise(cfg: C.Config, records: list, *, runs: int, seed: int) -> dict:
    """Percentiles and target fractions per controller (see the module docstring)."""
    mc = cfg.montecarlo
    out = {"runs": runs, "recorded": len(records), "seed": seed, "controllers": {},
           "failed_runs": [r["run"] for r in records if r["status"] != "ok"],
           "targets": dict(mc.targets), "sampled": list(mc.sample)}
    for ctl in mc.controllers:
        ok = sum(1 for r in records if r.get("controllers", {}).get(ctl, {}).get("status") == "ok")
        stats = {}
        for m in C.TARGET_METRICS:
            v = _values(records, ctl, m)
            if v.size:
                pct = np.percentile(v, PERCENTILES)
                stats[m] = {"n": int(v.size), "mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
                            **{f"p{p}": float(x) for p, x in zip(PERCENTILES, pct)}}
            else:
                stats[m] = {"n": 0}
        meet = {}
        all_ok = np.ones(len(records), dtype=bool)
        for m, bound in mc.targets.items():
            hits = []
            for r in records:
                c = r.get("controllers", {}).get(ctl)
                x = None if c is None or c["status"] != "ok" else c["metrics"].get(m)
                hits.append(x is not None and math.isfinite(x) and x <= bound)
            hits = np.asarray(hits, dtype=bool)
            all_ok &= hits
            meet[m] = {"bound": bound, "fraction": float(hits.mean()) if len(records) else math.nan,
                       "count": int(hits.sum())}
        out["controllers"][ctl] = {"ok_runs": ok, "failed_runs": len(records) - ok, "metrics": stats, "targets": meet,
                                   "all_targets_fraction": float(all_ok.mean()) if len(records) else math.nan}
    return out


def summary_markdown(cfg: C.Config, s: dict) -> str:
    L = [f"# Monte Carlo: {cfg.name}\n",
         f"{s['recorded']} of {s['runs']} runs recorded (seed {s['seed']}); {len(s['failed_runs'])} failed"
         + (f" (runs {', '.join(map(str, s['failed_runs'][:20]))}{' ...' if len(s['failed_runs']) > 20 else ''})" if s['failed_runs'] else "")
         + ".  Sampled: " + (", ".join(f"`{k}`" for k in s["sampled"]) or "nothing") + ".\n"]
    ex = s.get("execution")
    if ex:
        L.append(f"Wall time {ex['wall_time_s']:.1f} s for {ex['computed_runs']} computed runs ({ex['mode']}"
                 + (f", {ex['workers']} workers" if ex.get("workers") else "") + f"; {ex['resumed_runs']} resumed).\n")
    L.append("## Targets (fraction of all runs with metric <= bound; failed runs do not meet it)\n")
    hdr = ["controller"] + [f"{m} <= {b:g}" for m, b in s["targets"].items()] + ["all targets", "failed"]
    rows = []
    for ctl, c in s["controllers"].items():
        rows.append([ctl] + [f"{c['targets'][m]['fraction']:.1%} ({c['targets'][m]['count']})" for m in s["targets"]]
                    + [f"{c['all_targets_fraction']:.1%}", str(c["failed_runs"])])
    L.append(md_table(hdr, rows) + "\n")
    for m in SUMMARY_METRICS:
        from .compare import METRIC_LABELS

        L.append(f"## {METRIC_LABELS[m]}\n")
        rows = []
        for ctl, c in s["controllers"].items():
            st = c["metrics"][m]
            if not st.get("n"):
                rows.append([ctl, "0"] + ["n/a"] * 7)
                continue
            rows.append([ctl, str(st["n"])] + [fmt_number(st[f"p{p}"]) for p in PERCENTILES] + [fmt_number(st["mean"]), fmt_number(st["max"])])
        L.append(md_table(["controller", "n"] + [f"p{p}" for p in PERCENTILES] + ["mean", "max"], rows) + "\n")
    return "\n".join(L)


def plot_summary(cfg: C.Config, records: list, out: Path) -> list:
    """Histograms (overlaid per controller) and box plots of the summary metrics."""
    from .compare import METRIC_LABELS
    from .plots import PALETTE, _finish, _plt

    plt = _plt()
    ctls = list(cfg.montecarlo.controllers)
    metrics = [m for m in SUMMARY_METRICS if any(_values(records, c, m).size for c in ctls)]
    paths = []
    if not metrics:
        return paths
    cols = 2
    rows = int(math.ceil(len(metrics) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.6 * rows + 0.6), squeeze=False)
    for ax, m in zip(axes.ravel(), metrics):
        allv = np.concatenate([_values(records, c, m) for c in ctls])
        bins = np.histogram_bin_edges(allv, bins=30) if allv.size else 10
        for k, c in enumerate(ctls):
            v = _values(records, c, m)
            if v.size:
                ax.hist(v, bins=bins, histtype="step", lw=1.5, color=PALETTE[k % len(PALETTE)], label=f"{c} (n={v.size})")
        bound = cfg.montecarlo.targets.get(m)
        if bound is not None:
            ax.axvline(bound, color="k", ls="--", lw=1.0, label=f"target {bound:g}")
        ax.set_xlabel(METRIC_LABELS[m])
        ax.set_ylabel("runs")
        ax.legend(loc="best")
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    paths.append(_finish(fig, out / "mc_hist.png", f"Monte Carlo {cfg.name}: {len(records)} runs"))
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.6 * rows + 0.6), squeeze=False)
    for ax, m in zip(axes.ravel(), metrics):
        data = [_values(records, c, m) for c in ctls]
        keep = [(c, d) for c, d in zip(ctls, data) if d.size]
        if keep:
            ax.boxplot([d for _, d in keep], showfliers=True)
            ax.set_xticks(range(1, len(keep) + 1), [c for c, _ in keep])
        bound = cfg.montecarlo.targets.get(m)
        if bound is not None:
            ax.axhline(bound, color="k", ls="--", lw=1.0)
        ax.set_ylabel(METRIC_LABELS[m])
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    paths.append(_finish(fig, out / "mc_box.png", f"Monte Carlo {cfg.name}: distribution per controller"))
    return paths

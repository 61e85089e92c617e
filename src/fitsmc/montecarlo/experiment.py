"""The experiment's identity (its ingredients) and one run's unit of work, :func:`run_one`.

Experiment (``DIR/experiment.json``, written before the first record): the id of the
experiment is the hash of its ingredients: the validated config, the seed, the SHA-256 of every
input file (``arm.file``, ``estimator.file``) and the versions of fitsmc, numpy, numba and
scipy.  ``--resume`` recomputes them and refuses, naming every difference (a config key, a
file's content, a version), to continue a batch whose ingredients changed.  Every worker
recomputes them too; a worker that differs (another numba on a cluster node, another weight
file) records its runs as failed with the difference as message.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time

import numpy as np

from .. import config as C
from ..simulation import config_hash, to_jsonable

from .sampling import _short, apply_sample, noise_seed, sample_run

EXPERIMENT_FILE = "experiment.json"


def _versions() -> dict:
    import numba
    import scipy

    from .. import __version__

    return {"fitsmc": __version__, "numpy": np.__version__, "numba": numba.__version__, "scipy": scipy.__version__}


def input_files(base: dict) -> dict:
    """{config key: path} of the files a config reads (``arm.file``, ``estimator.file``)."""
    out = {}
    for table in ("arm", "estimator"):
        f = (base.get(table) or {}).get("file")
        if f is not None:
            out[f"{table}.file"] = f
    return out


#: per process: {(path, mtime_ns, size): sha256} (a worker hashes an unchanged input file once,
#: not once per run; a file rewritten mid-batch has another key and is hashed again)
_SHA_CACHE: dict = {}
#: per process: {canonical JSON of a base config: its validated Config} (the base of a batch is
#: the same for every run; parsing it again per run was ~0.6 ms of Python)
_BASE_CACHE: dict = {}
_CACHE_SIZE = 8


def _remember(cache: dict, key, value):
    if len(cache) >= _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def file_sha256(key: str, path) -> str:
    try:
        st = os.stat(path)
        fkey = (os.path.abspath(os.fspath(path)), st.st_mtime_ns, st.st_size)
    except (OSError, ValueError, TypeError):
        fkey = None                           # the read below names the problem
    if fkey is not None and fkey in _SHA_CACHE:
        return _SHA_CACHE[fkey]
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise ValueError(f"{key} = {str(path)[:200]!r}: cannot read it ({exc.strerror or exc})") from None
    return h.hexdigest() if fkey is None else _remember(_SHA_CACHE, fkey, h.hexdigest())


def base_config(base: dict) -> C.Config:
    """The validated config of a batch's base dict, parsed once per process (the dict's canonical
    JSON is the key, so an equal dict from another pickle hits; Config objects are immutable)."""
    key = json.dumps(base, sort_keys=True, allow_nan=True)
    hit = _BASE_CACHE.get(key)
    return hit if hit is not None else _remember(_BASE_CACHE, key, C.parse_config(base, source="montecarlo config"))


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
    from ..compare import evaluate, nan_metrics

    t0 = time.perf_counter()
    cfg = base_config(base)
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
                # one kernel call per simulation: the chunks exist so that Ctrl-C is seen between them,
                # and a batch is stopped by its parent; each call re-types ~20 arguments (~1.5 ms)
                r = evaluate(rcfg, name, chunk_wall_time=math.inf)["record"]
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
    from ..compare import nan_metrics

    cfg = base_config(base)
    rec = {"run": int(i), "experiment": expect["id"], "seed": int(seed), "sample": sample_run(cfg, seed, i),
           "noise_seed": noise_seed(seed, i) if cfg.sensor.kind == "encoder" else None,
           "status": "failed", "message": _short(message),
           "controllers": {n: {"status": "failed", "message": _short(message), "metrics": nan_metrics()}
                           for n in cfg.montecarlo.controllers},
           "wall_time_s": None, "finished_at": time.time(), "worker": f"{socket.gethostname()}:lost"}
    return to_jsonable(rec)


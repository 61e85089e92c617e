"""``fitsmc tune``: controller gains tuned by Optuna on a config's scenario (issue 12).

Search space ``[tune.space.<kind>]`` and objective ``[tune]`` (:mod:`fitsmc.config.tune`); each
trial runs the variant ``--controller`` of ``fitsmc compare`` (:func:`fitsmc.compare.variant_config`:
the same plant, sensors, limits and estimator) with the trial's gains in ``[controller]``, and is
scored from :func:`fitsmc.metrics.evaluate_run` (the one metrics definition):

* ``objective = "weighted"``: ``sum_k w_k m_k / s_k``, each metric divided by its fixed scale
  ``tune.scales[k]`` (the same objective for every controller) or, without one, by its value on
  the untuned run (the config's own gains, run once first and stored in the study), so that
  weights compare dimensionless numbers;
* ``tune.start_from_config = true``: the config's own gains are the first trial (warm start);
* ``tune.scenarios = K``: robust tuning, each trial run on K Monte Carlo samples of
  ``[montecarlo.sample]`` (seed ``tune.scenario_seed``), each metric their mean (or max), the
  torque use their worst (:func:`evaluate_scenarios`);
* ``objective = "pareto"``: the metrics of ``tune.objectives`` minimised together (NSGA-free: TPE
  handles several objectives), the front plotted and written.

Constraints (``max_torque_use``, ``max_overshoot_pct``) go through Optuna's ``constraints_func``
(the TPE sampler models feasibility; a trial that breaks one stays ``COMPLETE`` with
``user_attrs["constraints"] > 0`` and is never chosen as best), not through penalties.  A run that
diverged, failed or finished ``suspect``, or whose objective metric does not exist, is ``PRUNED``
with ``user_attrs["prune_reason"]``.

Storage: ``sqlite:///<out>/study.db`` unless ``--storage URL`` (any SQLAlchemy URL Optuna takes).
``--resume`` continues a study: trials left ``RUNNING`` by a killed process are marked ``FAIL``
(``user_attrs["fail_reason"]``) and their parameters enqueued again, so the study ends with exactly
``--trials`` finished (complete + pruned) trials whose numbers are unique.

Determinism: the k-th finished trial is sampled by ``TPESampler(seed=hash(seed, k))`` from the k
trials finished before it (failed ones are ignored by TPE), so with one worker the same seed gives
the same sequence of finished trials, whether the run was interrupted and resumed or not (only the
trial numbers shift by the failed ones).  With ``--workers K > 1`` each trial is still a deterministic
function of (seed, its number, the trials finished when it was asked), but which trials have
finished then depends on timing: the set of trials is not reproducible; each trial's config is
(``trials/trial_NNNN.toml`` re-runs with ``fitsmc simulate``).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import config as C
from ..config import tune as TC
from ..io import atomic_open, write_json_atomic, write_text_atomic
from .toml import dumps

__all__ = ["TuneError", "trial_config", "evaluate_trial", "evaluate_scenarios", "scenario_configs", "run_tune",
           "default_storage", "study_name"]

#: a trial whose run did not finish or finished with these statuses is pruned
BAD_STATUSES = ("diverged", "failed", "suspect", "error")


class TuneError(ValueError):
    """A bad ``fitsmc tune`` request (exit 2): one line naming the flag or key."""


def study_name(controller: str) -> str:
    return f"fitsmc-tune-{controller}"


def default_storage(out: Path) -> str:
    return f"sqlite:///{Path(out).absolute() / 'study.db'}"


def _space(cfg, controller: str) -> tuple[str, dict]:
    variants = C.compare_variants()
    if controller not in variants:
        raise TuneError(f"--controller {controller!r}: not one of {', '.join(variants)}")
    kind = variants[controller][0]
    space = cfg.tune.space.get(kind)
    if not space:
        have = ", ".join(cfg.tune.space) or "none"
        raise TuneError(f"--controller {controller}: the config has no [tune.space.{kind}] table (it has: {have}); "
                        f"declare the gains to tune, e.g. [tune.space.{kind}] with {{ low, high, log }} per gain")
    return kind, space


def _param_names(space: dict, n: int) -> list[tuple[str, str, int | None]]:
    """(Optuna parameter name, gain, joint or None) in a fixed order."""
    out = []
    for gain, rng in space.items():
        if rng.per_joint:
            out += [(f"{gain}[{j}]", gain, j) for j in range(n)]
        else:
            out.append((gain, gain, None))
    return out


def _is_int_gain(model, gain) -> bool:
    d = model.model_fields[gain].default
    return isinstance(d, int) and not isinstance(d, bool)


def trial_config(cfg, controller: str, params: dict) -> dict:
    """The config dict of one trial: the variant ``controller`` of ``cfg`` with ``params``
    (Optuna names, ``gain`` or ``gain[j]``) in ``[controller]`` and ``[compare.<kind>]``, the
    horizon ``tune.t_final``.  Validated; it re-runs with ``fitsmc simulate``."""
    from ..compare import variant_config

    kind, space = _space(cfg, controller)
    n = cfg.arm.joints
    model = C.schema().gain_tables[kind]
    vc = variant_config(cfg, controller)
    d = C.config_to_dict(vc)
    ctl = dict(d["controller"])
    for pname, gain, j in _param_names(space, n):
        if pname not in params:
            raise TuneError(f"trial parameters lack {pname!r} (the study's space differs from the config's)")
        v = params[pname]
        v = int(round(v)) if _is_int_gain(model, gain) else float(v)
        if j is None:
            ctl[gain] = v
        else:
            cur = ctl.get(gain)
            vec = list(cur) if isinstance(cur, list) else [cur] * n
            vec[j] = v
            ctl[gain] = vec
    d["controller"] = ctl
    d["compare"] = {**d.get("compare", {}), kind: {k: v for k, v in ctl.items()}}
    if cfg.tune.t_final is not None:
        d["sim"] = {**d["sim"], "t_final": cfg.tune.t_final}
    d["name"] = f"{cfg.name}:{controller}:tuned"
    C.parse_config(d, source="trial config")     # raises with the key if a gain combination is invalid
    return d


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


def _seed_of(seed: int, number: int) -> int:
    h = hashlib.sha256(f"fitsmc-tune:{seed}:{number}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def _constraints(ft):
    return ft.user_attrs.get("constraints", [0.0])


def _new_constraints_api() -> bool:
    import optuna

    # Optuna >= 5: Trial.set_constraint (constraints_func is deprecated); 3.6-4.x: constraints_func
    return hasattr(optuna.trial.Trial, "set_constraint")


def _sampler(tune, seed: int, number: int):
    import optuna

    kw = {} if _new_constraints_api() else {"constraints_func": _constraints}
    return optuna.samplers.TPESampler(seed=_seed_of(seed, number), n_startup_trials=tune.startup_trials, **kw)


def _set_constraints(trial, tune, cons) -> None:
    trial.set_user_attr("constraints", cons)
    if _new_constraints_api():
        names = [k for k in ("max_torque_use", "max_overshoot_pct") if getattr(tune, k) is not None] or ["none"]
        for k, v in zip(names, cons):
            trial.set_constraint(k, float(v))


def _config_digest(cfg) -> str:
    return hashlib.sha256(json.dumps(C.config_to_dict(cfg), sort_keys=True).encode()).hexdigest()


#: the first 16 bytes of every SQLite 3 database file
SQLITE_MAGIC = b"SQLite format 3\x00"


def _check_storage(url: str, out: Path, resume: bool, explicit: bool) -> None:
    """One-line :class:`TuneError` for a storage that cannot hold the study, before ``out`` is touched:
    not an SQLAlchemy URL, ``--resume`` without a database to continue, a file that is not SQLite."""
    from sqlalchemy.engine import make_url

    flag = "--storage" if explicit else "--out"
    try:
        u = make_url(url)
    except Exception:
        raise TuneError(f"--storage {url!r}: not a database URL; give an SQLAlchemy URL such as sqlite:///DIR/study.db "
                        "or postgresql://user:pw@host/db") from None
    if not u.drivername.startswith("sqlite"):
        return
    db = Path(u.database) if u.database else None
    if db is None or str(db) == ":memory:":
        if resume:
            raise TuneError(f"--resume: {url} is an in-memory database: there is no study to continue")
        return
    if db.exists() and not db.is_file():
        raise TuneError(f"{flag} {url}: {db} is not a file")
    if resume and not db.is_file():
        raise TuneError(f"--resume: {db} does not exist, so there is no study to continue "
                        "(run without --resume first, or point --out/--storage at the study)")
    if db.is_file() and db.stat().st_size > 0:
        with open(db, "rb") as fh:
            head = fh.read(len(SQLITE_MAGIC))
        if head != SQLITE_MAGIC:
            raise TuneError(f"{flag} {url}: {db} is not an SQLite database (corrupt, or another file); "
                            "move it away or choose another --out")


def _storage(url: str):
    import optuna

    if url.startswith("sqlite:"):
        # several worker processes share one SQLite file: wait for the lock instead of failing
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 120}})
    return optuna.storages.RDBStorage(url)


def _suggest(trial, space: dict, n: int):
    params = {}
    for pname, gain, j in _param_names(space, n):
        rng = space[gain]
        params[pname] = trial.suggest_float(pname, rng.low, rng.high, log=rng.log)
    return params


def _run_trials(cfg, controller: str, storage_url: str, out: Path, seed: int, count: int, progress=None) -> None:
    """Ask, run and tell ``count`` trials of the study (one process)."""
    import optuna

    kind, space = _space(cfg, controller)
    n = cfg.arm.joints
    storage = _storage(storage_url)
    study = optuna.load_study(study_name=study_name(controller), storage=storage)
    baseline = study.user_attrs.get("baseline_metrics")
    trial_dir = out / "trials"
    for _ in range(count):
        # the sampler is seeded by (seed, trials finished so far): the same history gives the same
        # trial, and a trial failed by a kill (ignored by TPE) shifts neither seeds nor history
        study.sampler = _sampler(cfg.tune, seed, len(_finished(study)))
        trial = study.ask()
        params = _suggest(trial, space, n)
        try:
            d = trial_config(cfg, controller, params)
        except ValueError as exc:
            trial.set_user_attr("prune_reason", f"invalid gains: {' '.join(str(exc).split())[:300]}")
            trial.set_user_attr("constraints", [0.0])
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            if progress:
                progress(trial.number)
            continue
        name = f"trial_{trial.number:04d}.toml"
        trial.set_user_attr("config_file", f"trials/{name}")
        write_text_atomic(trial_dir / name, dumps(d, header=(
            f"fitsmc tune trial {trial.number} of study {study_name(controller)} (controller {controller})\n"
            f"re-run: fitsmc simulate {trial_dir.name}/{name} --out DIR")))
        try:
            res = evaluate_scenarios(cfg, d)
        except Exception as exc:           # a block refused these gains: the trial fails, the study goes on
            trial.set_user_attr("prune_reason", f"build/run error: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
            trial.set_user_attr("constraints", [0.0])
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            if progress:
                progress(trial.number)
            continue
        values, reason, cons = _score(cfg.tune, res, baseline)
        trial.set_user_attr("status", res["status"])
        trial.set_user_attr("metrics", {k: v for k, v in res["metrics"].items()})
        trial.set_user_attr("torque_use", res["torque_use"])
        _set_constraints(trial, cfg.tune, cons if cons is not None else [0.0])
        if values is None:
            trial.set_user_attr("prune_reason", reason)
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        else:
            study.tell(trial, values if len(values) > 1 else values[0])
        if progress:
            progress(trial.number)


def _worker(cfg_dict, controller, storage_url, out, seed, count):   # pragma: no cover - a child process
    cfg = C.parse_config(cfg_dict, source="tune worker")
    _run_trials(cfg, controller, storage_url, Path(out), seed, count)


def _finished(study) -> list:
    import optuna

    S = optuna.trial.TrialState
    return [t for t in study.get_trials(deepcopy=False) if t.state in (S.COMPLETE, S.PRUNED)]


def run_tune(cfg, controller: str, trials: int, out, *, storage: str | None = None, resume: bool = False,
             workers: int = 1, seed: int = 0, progress: bool = True, report=print) -> dict:
    """Run (or continue) the study of ``controller`` on ``cfg`` until ``trials`` trials have
    finished; write the outputs (see :func:`write_outputs`); return the summary dict."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= TC.MAX_TRIALS:
        raise TuneError(f"--trials {trials!r}: must be an integer in [1, {TC.MAX_TRIALS}]")
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 64:
        raise TuneError(f"--workers {workers!r}: must be an integer in [1, 64]")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise TuneError(f"--seed {seed!r}: must be an integer in [0, 2^32)")
    kind, space = _space(cfg, controller)
    _check_scenarios(cfg, kind)
    out = Path(out)
    url = storage or default_storage(out)
    # refuse a bad request before anything is created in --out
    _check_storage(url, out, resume, explicit=storage is not None)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    try:
        store = _storage(url)
    except Exception as exc:
        raise TuneError(f"--storage {url}: cannot open ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    name = study_name(controller)
    exists = name in [s.study_name for s in optuna.study.get_all_study_summaries(store)]
    digest = _config_digest(cfg)
    directions = ["minimize"] * (len(cfg.tune.objectives) if cfg.tune.objective == "pareto" else 1)
    if exists and not resume:
        raise TuneError(f"--out {out}: the storage already holds study {name!r}; pass --resume to continue it "
                        "or choose another --out/--storage")
    if resume and not exists:
        raise TuneError(f"--resume: the storage {url} holds no study {name!r} to continue")
    if not exists:
        study = optuna.create_study(study_name=name, storage=store, directions=directions)
        study.set_user_attr("config_sha256", digest)
        study.set_user_attr("seed", seed)
        study.set_user_attr("controller", controller)
        # the untuned run: the weighted objective's scales (its metrics divide the trial's)
        base = evaluate_scenarios(cfg, C.config_to_dict(_untuned(cfg, controller)))
        study.set_user_attr("baseline_metrics", base["metrics"])
        study.set_user_attr("baseline_status", base["status"])
        if cfg.tune.start_from_config:
            start, why = start_params(cfg, controller)
            if start is None:
                report(f"fitsmc: tune.start_from_config: not enqueued ({why})")
            else:
                study.enqueue_trial(start, user_attrs={"start": "the config's own gains"})
            study.set_user_attr("start_from_config", why or "enqueued as the first trial")
    else:
        study = optuna.load_study(study_name=name, storage=store)
        for key, want in (("config_sha256", digest), ("seed", seed)):
            have = study.user_attrs.get(key)
            if have != want:
                what = "the config (its validated content)" if key == "config_sha256" else f"--seed ({have} in the study)"
                raise TuneError(f"--resume: {what} differs from the study's; resume with the same config and seed "
                                "or start a new study in another --out")
        _recover(study)
    done = len(_finished(study))
    waiting = len([t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.WAITING])
    todo = max(trials - done, 0)
    if todo and waiting > todo:
        todo = waiting
    t0 = time.perf_counter()
    if todo:
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=todo, unit="trial", desc=f"tune {controller}", leave=False, file=sys.stderr)
        if workers == 1:
            _run_trials(cfg, controller, url, out, seed, todo, progress=(lambda k: bar.update(1)) if bar else None)
        else:
            _parallel(cfg, controller, url, out, seed, todo, workers, bar, study)
        if bar is not None:
            bar.close()
    study = optuna.load_study(study_name=name, storage=_storage(url))
    summary = write_outputs(study, cfg, controller, out, storage=url, budget=trials, seed=seed, workers=workers)
    summary["wall_time_s"] = time.perf_counter() - t0
    return summary


def start_params(cfg, controller: str) -> tuple[dict | None, str | None]:
    """(Optuna parameters of the config's own gains of ``controller``'s kind, None) or (None, why
    not): a gain outside its ``[low, high]``, or a per-joint value for a shared gain."""
    kind, space = _space(cfg, controller)
    n = cfg.arm.joints
    ctl = C.config_to_dict(_untuned(cfg, controller))["controller"]
    params = {}
    for pname, gain, j in _param_names(space, n):
        v = ctl.get(gain)
        if isinstance(v, list):
            if j is None and len(set(v)) > 1:
                return None, f"{gain} = {v} is per joint and the space shares one value"
            v = v[0] if j is None else v[j]
        rng = space[gain]
        if v is None or not rng.low <= float(v) <= rng.high:
            return None, f"{gain} = {v} is outside tune.space.{kind}.{gain} [{rng.low:g}, {rng.high:g}]"
        params[pname] = float(v)
    return params, None


def _untuned(cfg, controller):
    from ..compare import variant_config

    vc = variant_config(cfg, controller)
    if cfg.tune.t_final is None:
        return vc
    d = C.config_to_dict(vc)
    d["sim"] = {**d["sim"], "t_final": cfg.tune.t_final}
    return C.parse_config(d, source="untuned run")


def _recover(study) -> list:
    """Trials left RUNNING by a killed process: FAIL, with their parameters enqueued again."""
    import optuna

    S = optuna.trial.TrialState
    storage = study._storage
    retried = []
    for t in study.get_trials(deepcopy=False, states=(S.RUNNING,)):
        storage.set_trial_user_attr(t._trial_id, "fail_reason", "interrupted: the process running it stopped "
                                    "(killed); its parameters were enqueued again")
        storage.set_trial_state_values(t._trial_id, S.FAIL)
        if t.params:
            study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)
        retried.append(t.number)
    return retried


def _parallel(cfg, controller, url, out, seed, todo, workers, bar, study):
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    quotas = [todo // workers + (1 if i < todo % workers else 0) for i in range(workers)]
    procs = [ctx.Process(target=_worker, args=(C.config_to_dict(cfg), controller, url, str(out), seed, q))
             for q in quotas if q > 0]
    start = len(_finished(study))
    for p in procs:
        p.start()
    try:
        while any(p.is_alive() for p in procs):
            time.sleep(1.0)
            if bar is not None:
                bar.n = min(len(_finished(study)) - start, todo)
                bar.refresh()
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"{len(bad)} tune worker(s) exited with codes {bad}; --resume continues the study")


# ---------------------------------------------------------------------------- outputs
def _feasible(t) -> bool:
    return all(c <= 0 for c in t.user_attrs.get("constraints", [0.0]))


def _best(study, cfg) -> tuple:
    """(best trial or None, Pareto front list, note)."""
    import optuna

    S = optuna.trial.TrialState
    done = [t for t in study.get_trials(deepcopy=False) if t.state == S.COMPLETE]
    feas = [t for t in done if _feasible(t)]
    note = ""
    if not feas and done:
        note = "no trial meets the constraints: best of the infeasible trials"
        feas = done
    if not feas:
        return None, [], "no trial completed"
    if len(study.directions) == 1:
        return min(feas, key=lambda t: (t.value, t.number)), [], note
    front = [t for t in feas if not any(all(a <= b for a, b in zip(o.values, t.values)) and o.values != t.values
                                        for o in feas)]
    base = study.user_attrs.get("baseline_metrics") or {}

    def norm(t):
        s = 0.0
        for k, v in zip(cfg.tune.objectives, t.values):
            b = cfg.tune.scales.get(k, base.get(k))
            s += v / b if b else v
        return s
    front.sort(key=lambda t: t.number)
    return min(front, key=lambda t: (norm(t), t.number)), front, (note + "; " if note else "") + \
        "best.toml: the front member with the lowest sum of objectives over the untuned run's"


def _importances(study) -> tuple[dict, str]:
    """Parameter importances: fANOVA when scikit-learn is installed (Optuna's fANOVA needs it),
    else PED-ANOVA (Optuna's own, no extra package); a note instead when there are too few trials."""
    import optuna

    target = (lambda t: t.values[0]) if len(study.directions) > 1 else None
    evaluators = [("fANOVA (optuna FanovaImportanceEvaluator, seed 0)",
                   lambda: optuna.importance.FanovaImportanceEvaluator(seed=0))]
    if hasattr(optuna.importance, "PedAnovaImportanceEvaluator"):
        evaluators.append(("PED-ANOVA (optuna PedAnovaImportanceEvaluator; scikit-learn for fANOVA is not installed)",
                           lambda: optuna.importance.PedAnovaImportanceEvaluator()))
    why = "no evaluator"
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if len(complete) < 2:
        return {}, f"not computed: {len(complete)} completed trial(s), importances need at least 2"
    for how, make in evaluators:
        try:
            imp = optuna.importance.get_param_importances(study, evaluator=make(), target=target)
            return {k: float(v) for k, v in imp.items()}, how
        except ImportError as exc:
            why = f"{how.split(' (')[0]} needs {exc.name or 'a package'}"
            continue
        except (RuntimeError, ValueError, ZeroDivisionError, IndexError) as exc:
            return {}, f"not computed: {' '.join(str(exc).split())[:200]}"
    return {}, f"not computed: {why}"


def write_outputs(study, cfg, controller, out: Path, *, storage: str, budget: int, seed: int, workers: int) -> dict:
    """trials.csv, trials.json, best.toml, best.json, summary.json and the plots."""
    import optuna

    trials = study.get_trials(deepcopy=False)
    metrics = list(TC.TUNE_METRICS)
    pnames = sorted({p for t in trials for p in t.params})
    rows = []
    for t in trials:
        m = t.user_attrs.get("metrics") or {}
        rows.append({
            "number": t.number, "state": t.state.name,
            "value": (None if t.values is None else (t.values[0] if len(t.values) == 1 else None)),
            "values": None if t.values is None else list(t.values),
            "feasible": _feasible(t) if t.state.name == "COMPLETE" else None,
            "constraints": t.user_attrs.get("constraints"), "status": t.user_attrs.get("status"),
            "prune_reason": t.user_attrs.get("prune_reason"), "fail_reason": t.user_attrs.get("fail_reason"),
            "retry_of": t.user_attrs.get("retry_of"), "config_file": t.user_attrs.get("config_file"),
            "params": dict(t.params), "metrics": m,
        })
    with atomic_open(out / "trials.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "state", "value", "values", "feasible", "status", "prune_reason", "fail_reason",
                    "retry_of", "config_file"] + pnames + metrics)
        for r in rows:
            w.writerow([r["number"], r["state"], r["value"], json.dumps(r["values"]) if r["values"] else "",
                        r["feasible"], r["status"] or "", r["prune_reason"] or "", r["fail_reason"] or "",
                        "" if r["retry_of"] is None else r["retry_of"], r["config_file"] or ""]
                       + [r["params"].get(p, "") for p in pnames]
                       + ["" if r["metrics"].get(k) is None else r["metrics"][k] for k in metrics])
    write_json_atomic(out / "trials.json", rows)
    best, front, note = _best(study, cfg)
    counts = {}
    for t in trials:
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    summary = {"controller": controller, "study": study.study_name, "storage": storage, "budget": budget,
               "seed": seed, "workers": workers, "objective": cfg.tune.objective,
               "weights": dict(cfg.tune.weights), "objectives": list(cfg.tune.objectives),
               "constraints": {"max_torque_use": cfg.tune.max_torque_use, "max_overshoot_pct": cfg.tune.max_overshoot_pct},
               "constraints_via": "optuna constraints_func (TPESampler), not penalties",
               "trial_states": counts, "baseline_metrics": study.user_attrs.get("baseline_metrics"),
               "best": None, "note": note, "pareto_front": [t.number for t in front]}
    if best is not None:
        d = trial_config(cfg, controller, best.params)
        write_text_atomic(out / "best.toml", dumps(d, header=(
            f"best trial {best.number} of {study.study_name} ({budget} trials, seed {seed}, objective {cfg.tune.objective})\n"
            f"re-run: fitsmc simulate best.toml --out DIR")))
        summary["best"] = {"number": best.number, "values": list(best.values), "params": dict(best.params),
                           "metrics": best.user_attrs.get("metrics"), "feasible": _feasible(best)}
    imp, how = _importances(study)
    summary["importances"], summary["importances_method"] = imp, how
    write_json_atomic(out / "best.json" if best is not None else out / "summary.json", summary)
    if best is not None:
        write_json_atomic(out / "summary.json", summary)
    summary["plots"] = _plots(study, trials, front, imp, how, cfg, out)
    return summary


def _plots(study, trials, front, imp, how, cfg, out: Path) -> list:
    # plain Figures (fitsmc.plots): pyplot's backend and the global rcParams stay the user's
    from ..plots import _plt, save_figure

    plt = _plt()

    files = []
    done = [t for t in trials if t.state.name == "COMPLETE"]
    fig, ax = plt.subplots(figsize=(7, 4))
    if done:
        x = [t.number for t in done]
        y = [t.values[0] for t in done]
        ax.scatter(x, y, s=12, label="trial" if len(study.directions) == 1 else f"trial ({cfg.tune.objectives[0]})")
        best = []
        cur = math.inf
        for t in sorted(done, key=lambda t: t.number):
            if _feasible(t):
                cur = min(cur, t.values[0])
            best.append(cur)
        ax.step(sorted(x), best, where="post", color="C3", label="best feasible so far")
        ax.set_yscale("log" if min(y) > 0 else "linear")
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no trial completed", ha="center", transform=ax.transAxes)
    ax.set_xlabel("trial")
    ax.set_ylabel("objective" if len(study.directions) == 1 else cfg.tune.objectives[0])
    ax.set_title(f"{study.study_name}: history")
    fig.tight_layout()
    save_figure(fig, out / "history.png")
    files.append("history.png")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if imp:
        ks = list(imp)[::-1]
        ax.barh(ks, [imp[k] for k in ks])
        ax.set_xlabel("importance")
    else:
        ax.text(0.5, 0.5, f"importances {how}", ha="center", va="center", wrap=True, transform=ax.transAxes, fontsize=8)
    ax.set_title(f"parameter importances ({how.split(' (')[0]})")
    fig.tight_layout()
    save_figure(fig, out / "importances.png")
    files.append("importances.png")
    if len(study.directions) > 1:
        objs = cfg.tune.objectives
        fig, ax = plt.subplots(figsize=(6, 4.5))
        if done:
            ax.scatter([t.values[0] for t in done], [t.values[1] for t in done], s=10, c="0.6", label="trials")
            f = sorted(front, key=lambda t: t.values[0])
            ax.plot([t.values[0] for t in f], [t.values[1] for t in f], "o-", color="C3", label="Pareto front")
            ax.legend()
        ax.set_xlabel(objs[0])
        ax.set_ylabel(objs[1])
        ax.set_title("Pareto front (first two objectives)")
        fig.tight_layout()
        save_figure(fig, out / "pareto.png")
        files.append("pareto.png")
        with atomic_open(out / "pareto.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["number"] + list(objs) + sorted(front[0].params) if front else ["number"] + list(objs))
            for t in front:
                w.writerow([t.number] + list(t.values) + [t.params[k] for k in sorted(t.params)])
        files.append("pareto.csv")
    return files

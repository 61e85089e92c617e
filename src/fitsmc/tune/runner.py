"""Running a ``fitsmc tune`` study: the seeded sampler, the ask/run/tell loop of one process,
worker processes for ``--workers K``, and :func:`run_tune`, which checks the request, creates or
resumes the study, runs the missing trials and writes the outputs.

Changes here when how trials are scheduled or seeded changes.
"""

from __future__ import annotations

import hashlib
import sys
import time
from pathlib import Path

from .. import config as C
from ..config import tune as TC
from ..io import write_text_atomic
from .objective import _check_scenarios, _score, evaluate_scenarios
from .outputs import write_outputs
from .space import TuneError, _param_names, _space, _suggest, _untuned, start_params, trial_config
from .storage import (_check_storage, _config_digest, _finished, _recover, _storage, default_storage,
                      study_name)
from .toml import dumps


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


def _prune(study, trial, reason: str, progress=None) -> None:
    """Tell ``trial`` PRUNED with its ``prune_reason`` (infeasible), and count it as done."""
    import optuna

    trial.set_user_attr("prune_reason", reason)
    trial.set_user_attr("constraints", [0.0])
    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
    if progress:
        progress(trial.number)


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
            _prune(study, trial, f"invalid gains: {' '.join(str(exc).split())[:300]}", progress)
            continue
        name = f"trial_{trial.number:04d}.toml"
        trial.set_user_attr("config_file", f"trials/{name}")
        write_text_atomic(trial_dir / name, dumps(d, header=(
            f"fitsmc tune trial {trial.number} of study {study_name(controller)} (controller {controller})\n"
            f"re-run: fitsmc simulate {trial_dir.name}/{name} --out DIR")))
        try:
            res = evaluate_scenarios(cfg, d)
        except Exception as exc:           # a block refused these gains: the trial fails, the study goes on
            _prune(study, trial, f"build/run error: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}", progress)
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
    from ..jit_parallel import mode

    mode()          # a bad FITSMC_JIT_PARALLEL is one error before --out, not a study of failed trials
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
        _recover(study, [name for name, _, _ in _param_names(space, cfg.arm.joints)])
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


def _parallel(cfg, controller, url, out, seed, todo, workers, bar, study):
    import multiprocessing as mp

    # spawned, not forked as a Monte Carlo's workers are (fitsmc.montecarlo.start_method): this
    # process holds the study's storage open, and SQLite says a connection must not cross a fork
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

"""The driver of ``fitsmc montecarlo``: checks, resume decision, execution, summary files."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .. import checks
from .. import config as C
from ..io import write_json_atomic, write_text_atomic
from ..simulation import to_jsonable

from .execution import _SigtermAsException, _cores, _execute, cap_workers, progress_bar, start_method
from .experiment import EXPERIMENT_FILE, diff_ingredients, experiment_ingredients, ingredients_id
from .records import RUNS_FILE, _Appender, _reject_constant, repair_tail, scan_runs
from .sampling import _short, validate_batch
from .summary import plot_summary, summarise, summary_markdown


def _stderr(msg: str):
    print(f"fitsmc: {msg}", file=sys.stderr, flush=True)


def run_montecarlo(cfg: C.Config, runs: int, out, *, seed: int | None = None, workers: int | None = None,
                   scheduler: str | None = None, resume: bool = False, progress: bool = True,
                   plots: bool = True, source: str = "", report=_stderr, on_write=None) -> dict:
    """Run (or resume) ``runs`` Monte Carlo runs of ``cfg`` into ``out``; returns the summary.

    ``report`` receives one-line notes (repairs of runs.jsonl, capped workers, lost workers);
    ``on_write`` (optional) is called once, after every check and before the first change to
    ``out`` (the CLI drops the previous run's manifest there)."""
    checks.integer("--runs", runs, 1, 1_000_000)
    mc = cfg.montecarlo
    if mc.sampler != "random" and runs != mc.design_runs:
        # a Latin hypercube is one only as a whole; a Sobol' design is fixed by its size too
        raise ValueError(f"--runs {runs}: a {mc.sampler!r} design has montecarlo.design_runs = {mc.design_runs} points; "
                         f"run exactly that many (or change design_runs, which makes a new experiment)")
    seed = cfg.montecarlo.seed if seed is None else seed
    checks.integer("--seed", seed, 0, 2**63 - 1, hi_text="2**63 - 1")
    explicit = workers is not None
    if workers is None:
        workers = _cores()
    checks.integer("--workers", workers, 1, 1024)
    validate_batch(cfg)
    from ..jit_parallel import mode

    mode()                              # a bad FITSMC_JIT_PARALLEL is one error, not N failed runs
    # and so is a bad FITSMC_MC_START; decided before the progress bar exists
    start = start_method() if scheduler is None and workers > 1 else None
    if scheduler is not None:
        from .execution import check_scheduler

        check_scheduler(scheduler)      # a bad or dead --scheduler is refused before out is touched
    elif cfg.plant.engine == "mujoco":
        from ..plant_mujoco import import_mujoco

        import_mujoco()                 # local runs: a missing extra is one error, not N failed runs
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
    bar = progress_bar(total=runs, initial=runs - len(todo), desc="montecarlo", unit="run", disable=not progress or None,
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
                     {"id": exp, "files": ing["files"], "versions": ing["versions"]}, note, start)
    finally:
        app.close()
        bar.close()
    wall = time.perf_counter() - t0
    records = scan_runs(path, runs).records
    summary = summarise(cfg, [records[i] for i in range(runs) if i in records], runs=runs, seed=seed)
    summary["execution"] = {"wall_time_s": wall, "computed_runs": len(todo), "resumed_runs": runs - len(todo),
                            "workers": None if scheduler else workers, "scheduler": scheduler,
                            "mode": "dask" if scheduler else ("in-process" if workers == 1 else "local processes"),
                            "start_method": start if todo and scheduler is None and workers > 1 else None}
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


"""The outputs of a ``fitsmc tune`` study: trials.csv, trials.json, best.toml, best.json,
summary.json, the parameter importances and the plots (history, importances, Pareto front).

Changes here when a file or a figure of the study changes.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from ..config import tune as TC
from ..io import atomic_open, write_json_atomic, write_text_atomic
from .space import trial_config
from .toml import dumps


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

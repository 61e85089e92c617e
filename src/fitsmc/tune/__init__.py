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
(``user_attrs["fail_reason"]``) and their parameters enqueued again (a complete set only: a trial
killed between two suggestions is sampled afresh, see :func:`~fitsmc.tune.storage._recover`), so the study ends with exactly
``--trials`` finished (complete + pruned) trials whose numbers are unique.

Determinism: the k-th finished trial is sampled by ``TPESampler(seed=hash(seed, k))`` from the k
trials finished before it (failed ones are ignored by TPE), so with one worker the same seed gives
the same sequence of finished trials, whether the run was interrupted and resumed or not (only the
trial numbers shift by the failed ones).  With ``--workers K > 1`` each trial is still a deterministic
function of (seed, its number, the trials finished when it was asked), but which trials have
finished then depends on timing: the set of trials is not reproducible; each trial's config is
(``trials/trial_NNNN.toml`` re-runs with ``fitsmc simulate``).

The package by reason to change: :mod:`~fitsmc.tune.space` (gains as Optuna parameters, trial
configs), :mod:`~fitsmc.tune.objective` (running and scoring a trial), :mod:`~fitsmc.tune.storage`
(the study's storage and ``--resume`` recovery), :mod:`~fitsmc.tune.runner` (sampler, trial loop,
workers, :func:`run_tune`), :mod:`~fitsmc.tune.outputs` (files and plots),
:mod:`~fitsmc.tune.toml` (writing configs) and :mod:`~fitsmc.tune.cli` (the command).
"""

from __future__ import annotations

from .objective import (BAD_STATUSES, _check_scenarios, _score, _torque_use, evaluate_scenarios,  # noqa: F401
                        evaluate_trial, scenario_configs)
from .outputs import _best, _feasible, _importances, _plots, write_outputs  # noqa: F401
from .runner import (_constraints, _new_constraints_api, _parallel, _run_trials, _sampler,  # noqa: F401
                     _seed_of, _set_constraints, _worker, run_tune)
from .space import (TuneError, _is_int_gain, _param_names, _space, _suggest, _untuned,  # noqa: F401
                    start_params, trial_config)
from .storage import (SQLITE_MAGIC, _check_storage, _config_digest, _finished, _recover,  # noqa: F401
                      _storage, default_storage, study_name)

__all__ = ["TuneError", "trial_config", "evaluate_trial", "evaluate_scenarios", "scenario_configs", "run_tune",
           "default_storage", "study_name"]


"""``fitsmc montecarlo``: a config's scenario under sampled parameters, run by run, resumable.

One module per reason to change (each module's docstring states its rules):

===================  ===========================================================================
:mod:`.sampling`     which value run ``i`` draws for each sampled key; the batch validation
:mod:`.experiment`   the experiment's identity (config, seed, input files, versions); :func:`run_one`
:mod:`.records`      ``runs.jsonl``: strict reading, repair of a torn tail, durable appends
:mod:`.execution`    where runs execute: this process, local worker processes, a Dask cluster
:mod:`.summary`      percentiles and target fractions per controller, Markdown, plots
:mod:`.run`          :func:`run_montecarlo`, the driver that ties them together
===================  ===========================================================================

Arrows point down the table's reverse order: ``run`` uses all others; ``execution`` uses
``experiment``; ``experiment`` and ``records`` use ``sampling`` only for its message shortener.
"""

from __future__ import annotations

from .execution import (CONNECT_TIMEOUT_S, CRASH_ENV, START_ENV, START_MODES, WORKER_BASE_BYTES, Terminated,
                        cap_workers, connect_dask, start_method, worker_bytes)
from .experiment import (EXPERIMENT_FILE, diff_ingredients, experiment_id, experiment_ingredients,
                         file_sha256, ingredients_id, input_files, run_one)
from .records import RUNS_FILE, VOLATILE_KEYS, RunsFile, read_runs, repair_tail, scan_runs
from .run import run_montecarlo
from .sampling import (MESSAGE_CHARS, NOISE_KEY, NORMAL_EXTREME_STD, apply_sample, draw, extremes,
                       noise_seed, sample_run, validate_batch)
from .summary import PERCENTILES, SUMMARY_METRICS, plot_summary, summarise, summary_markdown

__all__ = [
    "run_montecarlo", "Terminated", "sample_run", "apply_sample", "noise_seed", "draw", "extremes",
    "validate_batch", "experiment_ingredients", "experiment_id", "ingredients_id", "input_files",
    "file_sha256", "diff_ingredients", "run_one", "RunsFile", "scan_runs", "read_runs", "repair_tail",
    "cap_workers", "worker_bytes", "connect_dask", "start_method", "START_ENV", "START_MODES", "summarise", "summary_markdown", "plot_summary",
    "RUNS_FILE", "EXPERIMENT_FILE", "VOLATILE_KEYS", "PERCENTILES", "SUMMARY_METRICS", "NOISE_KEY",
    "NORMAL_EXTREME_STD", "CONNECT_TIMEOUT_S", "WORKER_BASE_BYTES", "CRASH_ENV", "MESSAGE_CHARS",
]

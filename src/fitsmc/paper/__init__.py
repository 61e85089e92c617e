"""The paper's experiment: ``fitsmc reproduce`` (Section IV, Tables 3-4, Figs. 4-10).

Runs, all from ``configs/paper.toml`` (bundled with the package):

* ``with_red`` - the full stack: FIT-SMC + variable-gain RED + FFNN (Table 3, Figs. 4-8);
* ``without_red`` - the same with the controller fed the *true* joint velocity (the paper's
  comparison: "when velocities ... are available for control design"; Table 4, Figs. 9-10);
* ``without_red_differenced`` - the other reading of "without RED": the backward difference of
  the encoder position;
* ``converged`` - ``with_red`` at a quarter of the plant step and control period, to show the
  Table 3 numbers do not depend on the step;
* ablations: ideal friction compensation (upper bound, reads plant truth), no compensation, the
  frozen offline net, the paper's input mode (reads the plant's z), explicit-Euler RED, and the
  reaching terms outside M as Eq. 38 prints them.

One module per reason to change: :mod:`.experiment` (the runs, their numbers, ``metrics.json``,
the CSV tables, the figures) and :mod:`.report` (the prose of ``report.md``, driven by those
numbers, ``data/paper_results.toml`` and the config).
"""

from __future__ import annotations

from .experiment import (ADAPT_SPLIT_S, CONVERGENCE_REL, METRIC_LABELS, METRICS, OVERSHOOT_TARGET_PCT,
                         PCT_RESOLUTION, TABLE4_JOINTS, TABLE_JOINTS, VELOCITY_LATE_S, _convergence, _variant,
                         check_paper_config, joint_metrics, paper_config_path, paper_values, reproduce)
from .report import report_markdown

__all__ = ["reproduce", "paper_config_path", "paper_values", "joint_metrics", "check_paper_config",
           "report_markdown", "TABLE_JOINTS", "TABLE4_JOINTS", "METRICS", "METRIC_LABELS", "ADAPT_SPLIT_S",
           "OVERSHOOT_TARGET_PCT", "VELOCITY_LATE_S", "CONVERGENCE_REL", "PCT_RESOLUTION"]

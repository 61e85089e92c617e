r"""Step-response and tracking performance metrics.

This module computes the per-joint performance figures reported in the
paper's Table 3 (settling time, % overshoot, % undershoot, rise time, peak
time) following the definitions of MATLAB's ``stepinfo`` for response
*data* (``S = stepinfo(y, t, yfinal, yinit)``), plus a few tracking metrics
(IAE, ITAE, RMS error, final error, peak torque, chattering index).

All times are in seconds (SI); the functions never assume a uniform grid.

One module per reason to change:

=================  ===========================================================================
:mod:`.step`       MATLAB ``stepinfo`` characteristics of a response (definitions in full there)
:mod:`.tracking`   IAE, ITAE, RMS error, final error, peak, chattering index of sampled signals
:mod:`.run`        :func:`evaluate_run`: which metric applies to which joint of a result, and why not
=================  ===========================================================================

Argument checks (shapes, finiteness, ranges) are in :mod:`fitsmc.checks`.

Examples: :func:`fitsmc.metrics.step_info` (a first-order lag, rise time tau ln 9).
"""

from __future__ import annotations

from .run import (AGGREGATE_METRICS, EFFORT_METRICS, ERROR_CONVENTION, JOINT_METRICS, RISE_LIMITS,
                  SETTLING_BAND, STEP_METRICS, TRACKING_METRICS, evaluate_run, unavailable)
from .step import STEP_INFO_KEYS, step_info
from .tracking import chattering_index, final_error, iae, itae, peak_abs, rms_error

__all__ = [
    "STEP_INFO_KEYS",
    "step_info",
    "iae",
    "itae",
    "rms_error",
    "final_error",
    "peak_abs",
    "chattering_index",
    "ERROR_CONVENTION",
    "JOINT_METRICS",
    "AGGREGATE_METRICS",
    "evaluate_run",
    "unavailable",
]

r"""Step-response and tracking performance metrics.

This module computes the per-joint performance figures reported in the
paper's Table 3 (settling time, % overshoot, % undershoot, rise time, peak
time) following the definitions of MATLAB's ``stepinfo`` for response
*data* (``S = stepinfo(y, t, yfinal, yinit)``), plus a few tracking metrics
(IAE, ITAE, RMS error, final error, peak torque, chattering index).

All times are in seconds (SI); the functions never assume a uniform grid.

Step-response characteristics (``step_info``)
---------------------------------------------
Notation: ``y(t)`` is the response sampled at ``t[0] < t[1] < ... <
t[n-1]``; ``y_init`` is the value *before* the step (MATLAB's ``yinit``),
``y_final`` the steady-state value (MATLAB's ``yfinal``),
``A = y_final - y_init`` the (signed) step amplitude, ``ST`` the settling
threshold and ``RT = (RT1, RT2)`` the rise-time limits.  It is convenient to
use the normalised response ``z(t) = (y(t) - y_init) / A``, which goes from
0 towards 1 whatever the sign of ``A``.

Defaults follow MATLAB for response data: ``y_init = 0`` and
``y_final = y[-1]`` (the last sample), ``ST = 0.02``, ``RT = (0.1, 0.9)``
[1]_.

``rise_time``
    Time taken by the response to go from ``RT1`` to ``RT2`` of the way
    from ``y_init`` to ``y_final`` [1]_, i.e. ``T_high - T_low`` where
    ``T_low`` (``T_high``) is the first time ``z`` reaches ``RT1``
    (``RT2``).  The crossing instants are located by **linear
    interpolation** between the two samples that bracket the level (if the
    first sample already satisfies ``z >= level``, the instant is ``t[0]``).
    MATLAB interpolates the crossings of continuous-time responses: the
    MathWorks rise-time characteristic code (``@StepRiseTimeData/update.m``,
    Control System Toolbox, 2004) interpolates linearly between samples for
    ``Ts == 0`` and later versions obtain ``RiseTimeLow/High`` from
    ``stepinfo`` itself.  MATLAB's printed rise times are reproduced only
    with interpolation (see ``tests/golden/stepinfo_matlab.json``: on
    MATLAB's inferred grid, interpolation gives 0.20746 s for MATLAB's
    0.20739 s, sample times would give 0.19119 s).  python-control's
    ``step_info`` does **not** interpolate (it returns sample times), so
    the two agree to within one sample interval.  NaN if ``z`` never
    reaches ``RT2`` (never rises).
``settling_time``
    First time ``T`` such that ``|y(t) - y_final| <= ST * |y_final -
    y_init|`` for all ``t >= T`` (MathWorks ``stepinfo``/``lsiminfo``
    definition [1]_ [2]_; before R2021b MATLAB used ``ST`` times the peak
    error instead, which MATLAB now calls ``TransientTime``; both coincide
    whenever the peak error is ``|A|``, e.g. for ``y[0] = y_init`` without
    undershoot).  The instant at which the response enters the band for
    the last time is linearly interpolated between the last sample outside
    the band and the next sample (consistent with MATLAB, whose settling
    time characteristic code interpolates ``y`` at the SettlingTime
    returned by ``stepinfo``, i.e. at an instant between samples).  It is ``0`` if every sample is inside
    the band, and **NaN if the last sample is outside the band** (the
    response has not settled within the window).  Note that with the
    default ``y_final = y[-1]`` the last sample is always inside the band,
    so a response that has not really settled gets a settling time in the
    last part of the window, exactly as MATLAB's data syntax does; pass the
    reference value as ``y_final`` to detect unsettled responses.
``settling_min``, ``settling_max``
    Minimum / maximum of ``y`` "once the response has risen", i.e. over the
    samples from the first one with ``z >= RT2`` onwards (the MATLAB 2007
    documentation states that ``RT(2)`` is used to compute SettlingMin and
    SettlingMax [3]_).  These are raw values of ``y`` (not normalised).  NaN
    if the response never rises.
``overshoot``
    Percentage overshoot relative to ``y_final``, measured in the direction
    of the step and normalised by ``|A|``:
    ``100 * max(0, max_t z(t) - 1) = 100 * max(0, max_t sgn(A) (y - y_final))
    / |A|``.  Always ``>= 0``.
``undershoot``
    Percentage undershoot: largest excursion in the direction *opposite* to
    the step, beyond ``y_init``, normalised by ``|A|``:
    ``100 * max(0, -min_t z(t))``.  Always ``>= 0`` (non-minimum-phase
    responses have a positive undershoot).
``peak``
    Peak absolute value of ``y``, ``max_t |y(t)|``, as documented for
    ``stepinfo`` ("Peak -- Peak absolute value of y(t)") [1]_ [4]_.  Note
    that this is *not* relative to ``y_init`` (MATLAB's ``lsiminfo`` defines
    its Peak as ``max |y(t) - y_init|`` since R2025a [2]_, ``stepinfo``'s
    documentation says ``|y(t)|``); python-control also uses ``max |y|``.
``peak_time``
    Time at which the peak occurs (first occurrence).  For a monotone
    response this is the end of the window -- the paper's elbow/wrist peak
    times of 5 s and 4.9992 s are such artefacts.

Time origin: ``settling_time`` and ``peak_time`` are measured from
``t[0]``, which is taken to be the step instant (with ``t[0] = 0``, as in
MATLAB's simulated responses, they equal MATLAB's absolute times).
``rise_time`` is a difference of instants and does not depend on the
origin.  All three are thus invariant under a shift of the time axis.

Zero amplitude (``y_final == y_init``): all characteristics that are
relative to the amplitude (``rise_time``, ``settling_time``,
``settling_min``, ``settling_max``, ``overshoot``, ``undershoot``) are NaN;
``peak`` and ``peak_time`` are still returned.  No exception is raised for
responses that never rise or settle: the corresponding entries are NaN.

Multi-channel data: ``y`` may be 2-D with shape ``(n_samples,
n_channels)``; each column is analysed independently and every entry of
the returned dict is an array of length ``n_channels`` (``y_final`` and
``y_initial`` may then be scalars or length-``n_channels`` arrays).

Tracking metrics
----------------
With ``e`` the tracking error (``n_samples`` or ``(n_samples,
n_channels)``):

* ``iae(t, e) = int |e| dt``,
* ``itae(t, e) = int (t - t[0]) |e| dt`` (time measured from ``t[0]``),
* ``rms_error(e) = sqrt(mean(e**2))`` over samples, or
  ``sqrt(int e**2 dt / (t[-1] - t[0]))`` if ``t`` is given,
* ``final_error(e) = e[-1]`` (signed),
* ``peak_abs(x) = max |x|``,
* ``chattering_index(t, tau) = sum |tau[k+1] - tau[k]| / (t[-1] - t[0])``,
  the total variation of the torque per second (units of ``tau`` per s).

Integrals use the trapezoidal rule, ``scipy.integrate.trapezoid``.

The metrics of a run (``evaluate_run``)
---------------------------------------
:func:`evaluate_run` is the one definition that ``fitsmc simulate`` (``metrics.json``),
``compare`` (``compare.json``), ``montecarlo`` (``runs.jsonl``) and ``reproduce`` (Table 3)
report: the error is ``e = q - q_ref`` (:data:`ERROR_CONVENTION`) against the reference
trajectory; step metrics (``step_info``) only on joints whose reference is a nonzero step; a
metric that does not apply is ``None`` with a reason, never a number.  Names carry their units
(``settling_time_s``, ``overshoot_pct``, ``itae_rad_s2``, ``rms_error_rad``, ...).

References
----------
.. [1] MathWorks, "stepinfo -- Rise time, settling time, and other
   step-response characteristics", Control System Toolbox documentation,
   https://uk.mathworks.com/help/control/ref/dynamicsystem.stepinfo.html
   (R2021a version:
   https://www.mathworks.com/help/releases/R2021a/control/ref/lti.stepinfo.html).
.. [2] MathWorks, "lsiminfo -- Compute linear response characteristics",
   https://mathworks.com/help/ident/ref/lsiminfo.html
.. [3] MathWorks, "stepinfo" (Control System Toolbox, 2007 documentation):
   "Note that RT(2) is also used to calculate SettlingMin and SettlingMax".
.. [4] python-control, ``control.step_info``,
   https://python-control.readthedocs.io/en/0.10.2/generated/control.step_info.html

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0.0, 10.0, 10001)
>>> y = 1.0 - np.exp(-t)          # first-order lag, tau = 1 s
>>> info = step_info(t, y, y_final=1.0)
>>> round(info["rise_time"], 4)   # tau * ln 9
2.1972
>>> info["overshoot"]
0.0
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np
from scipy.integrate import trapezoid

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

#: Keys of the dict returned by :func:`step_info`, in a stable order.
STEP_INFO_KEYS: tuple[str, ...] = (
    "rise_time",
    "settling_time",
    "settling_min",
    "settling_max",
    "overshoot",
    "undershoot",
    "peak",
    "peak_time",
)


# ---------------------------------------------------------------------------
# Input validation helpers
# ---------------------------------------------------------------------------
def _as_real_array(name: str, value) -> np.ndarray:
    """Convert ``value`` to a float ndarray or raise a TypeError naming it."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be a real numeric array, got a string {value!r}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - exotic objects
        raise TypeError(f"{name} must be a real numeric array, got {type(value).__name__}") from exc
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"{name} must be real-valued, got complex dtype {arr.dtype}")
    return arr.astype(float, copy=False)


def _check_time(t) -> np.ndarray:
    """Validate a time vector: 1-D, >= 2 samples, finite, strictly increasing."""
    t = _as_real_array("t", t)
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D, got an array of shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"t must be finite, got t[{k}] = {t[k]!r}")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.flatnonzero(~(dt > 0))[0])
        raise ValueError(
            "t must be strictly increasing (t[k+1] > t[k] for all k), "
            f"got t[{k}] = {t[k]!r} and t[{k + 1}] = {t[k + 1]!r}"
        )
    return t


def _check_signal(name: str, x, n: int | None) -> np.ndarray:
    """Validate a signal of shape (n,) or (n, m) with finite entries."""
    x = _as_real_array(name, x)
    if x.ndim not in (1, 2):
        raise ValueError(
            f"{name} must be 1-D (n_samples,) or 2-D (n_samples, n_channels), "
            f"got an array of shape {x.shape}"
        )
    if n is not None and x.shape[0] != n:
        raise ValueError(
            f"{name} must have as many samples (rows) as t: expected {n}, got {x.shape[0]} "
            f"(shape {x.shape})"
        )
    if x.shape[0] < 1 or (x.ndim == 2 and x.shape[1] < 1):
        raise ValueError(f"{name} must not be empty, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(x))[0])
        where = ", ".join(map(str, idx))
        raise ValueError(f"{name} must be finite, got {name}[{where}] = {x[idx]!r}")
    return x


def _check_level(name: str, value, n_channels: int) -> np.ndarray:
    """Validate ``y_final``/``y_initial``: finite scalar or one value per channel."""
    arr = _as_real_array(name, value)
    if arr.ndim == 0:
        arr = np.full(n_channels, float(arr))
    elif arr.ndim == 1 and arr.size == n_channels:
        arr = arr.copy()
    else:
        raise ValueError(
            f"{name} must be a scalar or have one value per channel "
            f"(shape ({n_channels},)), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _check_scalar(name: str, value) -> float:
    """Validate a real scalar (bools rejected)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    return float(value)


def _check_options(settling_threshold, rise_limits) -> tuple[float, float, float]:
    st = _check_scalar("settling_threshold", settling_threshold)
    if not (0.0 < st < 1.0):
        raise ValueError(
            f"settling_threshold must be in the open interval (0, 1), got {settling_threshold!r}"
        )
    if isinstance(rise_limits, (str, bytes)) or not isinstance(rise_limits, (Sequence, np.ndarray)):
        raise TypeError(
            f"rise_limits must be a pair (low, high) with 0 <= low < high <= 1, got {rise_limits!r}"
        )
    if len(rise_limits) != 2:
        raise ValueError(
            f"rise_limits must be a pair (low, high) with 0 <= low < high <= 1, "
            f"got {len(rise_limits)} values: {rise_limits!r}"
        )
    lo = _check_scalar("rise_limits[0]", rise_limits[0])
    hi = _check_scalar("rise_limits[1]", rise_limits[1])
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(
            "rise_limits must satisfy 0 <= rise_limits[0] < rise_limits[1] <= 1, "
            f"got {rise_limits!r}"
        )
    return st, lo, hi


def _squeeze(values: np.ndarray, one_d: bool):
    """Return a Python float for 1-D input, the array otherwise."""
    return float(values[0]) if one_d else values


# ---------------------------------------------------------------------------
# step_info
# ---------------------------------------------------------------------------
def _first_reach(t: np.ndarray, z: np.ndarray, level: float) -> tuple[float, int]:
    """Interpolated first instant at which ``z`` reaches ``level`` and its index.

    Returns ``(nan, -1)`` if ``z`` never reaches the level.  The index is the
    first sample with ``z >= level``.
    """
    hits = np.flatnonzero(z >= level)
    if hits.size == 0:
        return np.nan, -1
    i = int(hits[0])
    if i == 0:
        return float(t[0]), 0
    # z[i-1] < level <= z[i]: linear interpolation between the two samples.
    frac = (level - z[i - 1]) / (z[i] - z[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1])), i


def _settling_instant(t: np.ndarray, z: np.ndarray, st: float) -> float:
    """Interpolated instant after which ``|z - 1| <= st`` holds for good."""
    outside = np.flatnonzero(np.abs(z - 1.0) > st)
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == z.size - 1:
        return np.nan  # last sample still outside the band: not settled
    # z[k] is outside, z[k+1] inside: cross the band edge on z[k]'s side.
    edge = 1.0 + st * np.sign(z[k] - 1.0)
    frac = (z[k] - edge) / (z[k] - z[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]))


def _step_info_channel(
    t: np.ndarray, y: np.ndarray, y_final: float, y_init: float, st: float, lo: float, hi: float
) -> tuple[float, ...]:
    """Characteristics of one channel, in the order of :data:`STEP_INFO_KEYS`."""
    t0 = t[0]
    i_peak = int(np.argmax(np.abs(y)))
    peak = float(abs(y[i_peak]))
    peak_time = float(t[i_peak] - t0)

    # Extreme magnitudes (e.g. an amplitude so small that the normalisation
    # overflows) yield inf/NaN entries rather than warnings or exceptions.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        amp = y_final - y_init
        if amp == 0.0:
            nan = np.nan
            return (nan, nan, nan, nan, nan, nan, peak, peak_time)
        z = (y - y_init) / amp
        return _relative_characteristics(t, y, z, st, lo, hi) + (peak, peak_time)


def _relative_characteristics(
    t: np.ndarray, y: np.ndarray, z: np.ndarray, st: float, lo: float, hi: float
) -> tuple[float, ...]:
    """Amplitude-relative characteristics from the normalised response ``z``."""
    t0 = t[0]
    t_low, _ = _first_reach(t, z, lo)
    t_high, i_high = _first_reach(t, z, hi)
    rise_time = t_high - t_low  # NaN propagates if either level is never reached
    if i_high >= 0:
        settling_min = float(np.min(y[i_high:]))
        settling_max = float(np.max(y[i_high:]))
    else:
        settling_min = settling_max = np.nan
    settling_time = _settling_instant(t, z, st) - t0
    overshoot = 100.0 * max(0.0, float(np.max(z)) - 1.0)
    undershoot = 100.0 * max(0.0, -float(np.min(z)))
    return (
        float(rise_time),
        float(settling_time),
        settling_min,
        settling_max,
        overshoot,
        undershoot,
    )


def step_info(
    t,
    y,
    *,
    y_final=None,
    y_initial=None,
    settling_threshold: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> dict:
    """Step-response characteristics following MATLAB's ``stepinfo``.

    The definitions are given in full in the module docstring
    (:mod:`fitsmc.metrics`); in short, relative to ``y_initial`` (before the
    step) and ``y_final`` (steady state), with amplitude
    ``A = y_final - y_initial``: rise time between ``rise_limits`` of the
    way from ``y_initial`` to ``y_final`` (interpolated crossings), settling
    time after which ``|y - y_final| <= settling_threshold * |A|`` holds,
    overshoot / undershoot in percent of ``|A|``, peak ``max |y|`` and its
    time.  Times are measured from ``t[0]``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times in seconds, finite and strictly increasing, ``n >= 2``.
    y : array_like, shape (n,) or (n, m)
        Response samples; a 2-D array holds one channel per column.  Must be
        finite.
    y_final : float or array_like of shape (m,), optional
        Steady-state value (MATLAB ``yfinal``).  Default: the last sample of
        each channel, ``y[-1]`` (as MATLAB does for response data).
    y_initial : float or array_like of shape (m,), optional
        Value before the step (MATLAB ``yinit``).  Default ``0`` (as MATLAB).
    settling_threshold : float, optional
        Settling band as a fraction of ``|A|``, in ``(0, 1)``.  Default 0.02.
    rise_limits : tuple of float, optional
        ``(low, high)`` fractions of ``A`` for the rise time, with
        ``0 <= low < high <= 1``.  Default ``(0.1, 0.9)``.  ``high`` is also
        the level after which ``settling_min``/``settling_max`` are taken.

    Returns
    -------
    dict
        Keys ``rise_time``, ``settling_time``, ``settling_min``,
        ``settling_max``, ``overshoot`` (%), ``undershoot`` (%), ``peak``,
        ``peak_time`` (see :data:`STEP_INFO_KEYS`).  Values are floats for a
        1-D ``y`` and float arrays of shape ``(m,)`` for a 2-D ``y``.
        Characteristics that do not exist (no rise, not settled within the
        window, zero amplitude) are NaN.

    Raises
    ------
    TypeError
        If an argument is not real numeric (or ``rise_limits`` not a pair).
    ValueError
        If ``t`` is not 1-D, finite and strictly increasing, if ``y`` has
        the wrong shape or non-finite values, if ``y_final``/``y_initial``
        are not finite scalars or per-channel arrays, if
        ``settling_threshold`` is not in ``(0, 1)`` or if ``rise_limits``
        does not satisfy ``0 <= low < high <= 1``.

    See Also
    --------
    evaluate_run : the metrics of a simulation result (step metrics only for step joints).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 5.0, 5001)
    >>> wn, zeta = 4.0, 0.5
    >>> wd = wn * np.sqrt(1 - zeta**2)
    >>> y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
    ...                                   + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    >>> round(step_info(t, y, y_final=1.0)["overshoot"], 2)
    16.3
    """
    st, lo, hi = _check_options(settling_threshold, rise_limits)
    t = _check_time(t)
    y = _check_signal("y", y, t.size)
    one_d = y.ndim == 1
    Y = y[:, None] if one_d else y
    m = Y.shape[1]
    yf = Y[-1, :].copy() if y_final is None else _check_level("y_final", y_final, m)
    yi = np.zeros(m) if y_initial is None else _check_level("y_initial", y_initial, m)

    rows = np.array(
        [_step_info_channel(t, Y[:, j], yf[j], yi[j], st, lo, hi) for j in range(m)],
        dtype=float,
    )  # shape (m, n_keys)
    return {key: _squeeze(rows[:, k], one_d) for k, key in enumerate(STEP_INFO_KEYS)}


# ---------------------------------------------------------------------------
# Tracking metrics
# ---------------------------------------------------------------------------
def _time_and_signal(t, x, name: str) -> tuple[np.ndarray, np.ndarray, bool]:
    t = _check_time(t)
    x = _check_signal(name, x, t.size)
    return t, x, x.ndim == 1


def _per_channel(value, one_d: bool):
    return float(value) if one_d else np.asarray(value, dtype=float)


def iae(t, e):
    """Integral of the absolute error, ``int |e(t)| dt``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times in seconds (strictly increasing).
    e : array_like, shape (n,) or (n, m)
        Error samples, one channel per column.

    Returns
    -------
    float or numpy.ndarray
        IAE (units of ``e`` times seconds); an array of shape ``(m,)`` for
        2-D ``e``.  Trapezoidal rule (``scipy.integrate.trapezoid``).
    """
    t, e, one_d = _time_and_signal(t, e, "e")
    return _per_channel(trapezoid(np.abs(e), t, axis=0), one_d)


def itae(t, e):
    """Integral of time-weighted absolute error, ``int (t - t[0]) |e(t)| dt``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times in seconds (strictly increasing); the weight is the time
        elapsed since ``t[0]`` (the step instant).
    e : array_like, shape (n,) or (n, m)
        Error samples, one channel per column.

    Returns
    -------
    float or numpy.ndarray
        ITAE (units of ``e`` times s**2); an array of shape ``(m,)`` for 2-D
        ``e``.  Trapezoidal rule (``scipy.integrate.trapezoid``).
    """
    t, e, one_d = _time_and_signal(t, e, "e")
    w = t - t[0]
    weighted = np.abs(e) * (w if one_d else w[:, None])
    return _per_channel(trapezoid(weighted, t, axis=0), one_d)


def rms_error(e, t=None):
    """Root-mean-square error.

    Parameters
    ----------
    e : array_like, shape (n,) or (n, m)
        Error samples, one channel per column.
    t : array_like, shape (n,), optional
        Sample times.  If omitted the RMS is over samples,
        ``sqrt(mean(e**2))``; if given it is over time,
        ``sqrt(int e**2 dt / (t[-1] - t[0]))`` (trapezoidal rule), which is
        the appropriate choice for non-uniform grids.

    Returns
    -------
    float or numpy.ndarray
        RMS error (units of ``e``); an array of shape ``(m,)`` for 2-D ``e``.
    """
    if t is None:
        e = _check_signal("e", e, None)
        return _per_channel(np.sqrt(np.mean(e**2, axis=0)), e.ndim == 1)
    t, e, one_d = _time_and_signal(t, e, "e")
    return _per_channel(np.sqrt(trapezoid(e**2, t, axis=0) / (t[-1] - t[0])), one_d)


def final_error(e):
    """Signed error at the last sample, ``e[-1]``.

    Parameters
    ----------
    e : array_like, shape (n,) or (n, m)
        Error samples, one channel per column.

    Returns
    -------
    float or numpy.ndarray
        ``e[-1]``; an array of shape ``(m,)`` for 2-D ``e``.
    """
    e = _check_signal("e", e, None)
    return _per_channel(e[-1], e.ndim == 1)


def peak_abs(x):
    """Peak absolute value, ``max |x|`` over samples.

    Parameters
    ----------
    x : array_like, shape (n,) or (n, m)
        Samples (e.g. joint torques in N m), one channel per column.

    Returns
    -------
    float or numpy.ndarray
        ``max |x|``; an array of shape ``(m,)`` for 2-D ``x``.
    """
    x = _check_signal("x", x, None)
    return _per_channel(np.max(np.abs(x), axis=0), x.ndim == 1)


def chattering_index(t, tau):
    """Total variation of the control signal per second.

    ``sum_k |tau[k+1] - tau[k]| / (t[-1] - t[0])``.  A smooth signal that
    moves monotonically from ``a`` to ``b`` over the window gives
    ``|b - a| / T``; a square wave of amplitude ``A`` (peak-to-peak ``2A``)
    and frequency ``f`` gives about ``4 A f``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times in seconds (strictly increasing).
    tau : array_like, shape (n,) or (n, m)
        Control signal (e.g. joint torques), one channel per column.

    Returns
    -------
    float or numpy.ndarray
        Chattering index in units of ``tau`` per second; an array of shape
        ``(m,)`` for 2-D ``tau``.  It depends on the sampling of ``tau``
        (it counts every sample-to-sample change), so compare signals
        sampled on the same grid.
    """
    t, tau, one_d = _time_and_signal(t, tau, "tau")
    tv = np.sum(np.abs(np.diff(tau, axis=0)), axis=0)
    return _per_channel(tv / (t[-1] - t[0]), one_d)


# ---------------------------------------------------------------------------
# The metrics of a simulation result: one entry point for every command
# ---------------------------------------------------------------------------
#: the sign convention of every error fitsmc reports
ERROR_CONVENTION = "e = q - q_ref [rad]: positive when the joint is past (above) its reference"

#: step metrics (MATLAB stepinfo) -> the :func:`step_info` key they come from
_STEP_KEYS = {"rise_time_s": "rise_time", "settling_time_s": "settling_time", "overshoot_pct": "overshoot",
              "undershoot_pct": "undershoot", "peak_time_s": "peak_time"}
STEP_METRICS: tuple[str, ...] = tuple(_STEP_KEYS)
TRACKING_METRICS: tuple[str, ...] = ("iae_rad_s", "itae_rad_s2", "rms_error_rad", "max_error_rad",
                                     "final_error_rad")
EFFORT_METRICS: tuple[str, ...] = ("peak_torque_Nm", "chattering_Nm_s", "peak_speed_rad_s")
#: per-joint metrics of :func:`evaluate_run`, in a stable order
JOINT_METRICS: tuple[str, ...] = STEP_METRICS + TRACKING_METRICS + EFFORT_METRICS
#: aggregated metrics of :func:`evaluate_run` (also the metrics a Monte Carlo target may bound)
AGGREGATE_METRICS: tuple[str, ...] = (
    "settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s", "iae_rad_s", "itae_rad_s2",
    "rms_error_rad", "max_error_rad", "max_final_error_rad", "final_tool_error_mm", "peak_torque_Nm",
    "chattering_Nm_s", "peak_speed_rad_s")

_NAN_REASON = {
    "rise_time_s": "the response never reached {hi:.0%} of the step within the window",
    "settling_time_s": "not settled: the last sample is outside the {st:.0%} band around the final reference",
    "overshoot_pct": "the step amplitude is too small to normalise by",
    "undershoot_pct": "the step amplitude is too small to normalise by",
    "peak_time_s": "no peak (empty window)",
}


def unavailable(reason: str, joint_names=()) -> dict:
    """An :func:`evaluate_run` answer in which no metric applies, each null with ``reason``
    (a failed run, a result without samples)."""
    names = [str(n) for n in joint_names]
    return {
        "convention": ERROR_CONVENTION,
        "step_joints": [],
        "joints": {n: {k: None for k in JOINT_METRICS} for n in names},
        "joint_reasons": {n: {k: reason for k in JOINT_METRICS} for n in names},
        "aggregate": {k: None for k in AGGREGATE_METRICS},
        "aggregate_reasons": {k: reason for k in AGGREGATE_METRICS},
    }


def _step_joints(ref: dict | None, t: np.ndarray, n: int) -> tuple[list, list]:
    """(t_step or None per joint, reason per non-step joint) from a result's reference block."""
    if not isinstance(ref, dict) or "name" not in ref:
        return [None] * n, ["the result does not say which reference made it (meta.blocks.reference)"] * n
    kind = ref["name"]
    if kind != "step":
        return [None] * n, [f"the reference is a {kind!r}, not a step (step metrics need a step reference)"] * n
    ts = float(ref.get("t_step", 0.0))
    initial = np.broadcast_to(np.asarray(ref.get("initial", 0.0), float), (n,))
    final = np.broadcast_to(np.asarray(ref.get("final", 0.0), float), (n,))
    steps, reasons = [], []
    for j in range(n):
        if final[j] == initial[j]:
            steps.append(None)
            reasons.append("this joint's step has zero amplitude (reference.initial = reference.final)")
        elif ts > t[-1]:
            steps.append(None)
            reasons.append(f"the step (reference.t_step = {ts:g} s) comes after the last sample ({t[-1]:g} s)")
        else:
            steps.append(ts)
            reasons.append("")
    return steps, reasons


def _finite_or_reason(value: float, reason: str) -> tuple[float | None, str | None]:
    return (float(value), None) if math.isfinite(value) else (None, reason)


def evaluate_run(result, arm=None, *, drive_torque=None, settling_threshold: float = 0.02,
                 rise_limits: tuple[float, float] = (0.1, 0.9)) -> dict:
    r"""The metrics of one simulation result: what ``fitsmc simulate``, ``compare``, ``montecarlo``
    and ``reproduce`` all report.

    Tracking metrics, for every joint and every reference, of the error
    ``e = q - q_ref`` (:data:`ERROR_CONVENTION`) against the reference *trajectory*:
    ``iae_rad_s`` = int |e| dt, ``itae_rad_s2`` = int (t - t[0]) |e| dt, ``rms_error_rad``
    (over samples), ``max_error_rad`` = max |e|, ``final_error_rad`` = e(T) (signed); effort:
    ``peak_torque_Nm`` and ``chattering_Nm_s`` of the drive torque, ``peak_speed_rad_s`` = max |qd|.

    Step metrics (MATLAB ``stepinfo`` through :func:`step_info`, 2 % band, 10-90 % rise):
    ``rise_time_s``, ``settling_time_s``, ``overshoot_pct``, ``undershoot_pct``,
    ``peak_time_s`` - only for joints whose reference *is* a step (``meta.blocks.reference``
    is a ``step`` with ``initial != final`` on that joint, at a time inside the window), with
    y_final = the final reference and y_initial = q at the first sample at or after the step
    instant, times measured from that sample (for ``t_step = 0``: from t = 0, as the paper's
    Table 3).  A quintic move or a sine is not a step: its joints have no step metrics.

    Aggregates: settling, rise: the largest over the step joints; overshoot, undershoot: the
    largest; IAE, ITAE, chattering: sums over joints; RMS: over all joints and samples;
    ``max_error_rad``, ``peak_torque_Nm``, ``peak_speed_rad_s``: the largest;
    ``max_final_error_rad`` = max_j |e_j(T)|; ``final_tool_error_mm`` = |p(q(T)) - p(q_ref(T))|
    of the tool point (``arm.tool_position``) [mm].

    A metric that does not apply or does not exist (no step on the joint, not settled in the
    window, no arm given for the tool error) is ``None`` and its reason is in
    ``joint_reasons[joint][metric]`` / ``aggregate_reasons[metric]``; it is never a number.

    Parameters
    ----------
    result : fitsmc.simulation.SimResult
        A run with at least 2 samples (otherwise every metric is null with that reason).
    arm : fitsmc.Arm, optional
        The plant arm, for ``final_tool_error_mm``.
    drive_torque : (K, n) array, optional
        The actuator's own torque; default ``result.tau`` minus ``result.signals["disturbance"]``
        when the run logged an external disturbance, else ``result.tau``.

    Returns
    -------
    dict
        ``{"convention", "step_joints", "joints": {joint: {metric: float | None}},
        "joint_reasons": {joint: {metric: reason}}, "aggregate": {metric: float | None},
        "aggregate_reasons": {metric: reason}}`` (JSON-ready: plain floats, None, str).
    """
    st, lo, hi = _check_options(settling_threshold, rise_limits)
    names = [str(n) for n in result.joint_names]
    t = np.asarray(result.time, dtype=float)
    if t.ndim != 1 or t.size < 2:
        return unavailable(f"the result has {t.size} sample(s); metrics need at least 2", names)
    q, q_ref, qd = (np.asarray(a, dtype=float) for a in (result.q, result.q_ref, result.qd))
    if drive_torque is None:
        d = result.signals.get("disturbance")
        drive_torque = result.tau if d is None else np.asarray(result.tau) - np.asarray(d)
    tau = np.asarray(drive_torque, dtype=float)
    for label, arr in (("q", q), ("q_ref", q_ref), ("qd", qd), ("drive torque", tau)):
        if arr.shape != (t.size, len(names)):
            raise ValueError(f"evaluate_run: {label} must have shape {(t.size, len(names))}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            return unavailable(f"the logged {label} is not finite", names)
    _check_time(t)
    n = len(names)
    e = q - q_ref
    ref = (result.meta.get("blocks") or {}).get("reference") if isinstance(result.meta, dict) else None
    steps, step_reasons = _step_joints(ref, t, n)
    joints, reasons = {}, {}
    for j, name in enumerate(names):
        row, why = {}, {}
        if steps[j] is None:
            for k in STEP_METRICS:
                row[k], why[k] = None, step_reasons[j]
        else:
            w = np.flatnonzero(t >= steps[j])
            i0 = int(w[0])
            y_init = float(q[i0, j])
            y_final = float(q_ref[-1, j])
            if t.size - i0 < 2 or y_final == y_init:
                msg = ("fewer than 2 samples after the step" if t.size - i0 < 2 else
                       "zero amplitude: the joint starts at the step's final value")
                for k in STEP_METRICS:
                    row[k], why[k] = None, msg
            else:
                si = step_info(t[i0:], q[i0:, j], y_final=y_final, y_initial=y_init,
                               settling_threshold=st, rise_limits=(lo, hi))
                for k, key in _STEP_KEYS.items():
                    row[k], r = _finite_or_reason(si[key], _NAN_REASON[k].format(hi=hi, st=st))
                    if r:
                        why[k] = r
        ej = e[:, j]
        row["iae_rad_s"] = float(iae(t, ej))
        row["itae_rad_s2"] = float(itae(t, ej))
        row["rms_error_rad"] = float(rms_error(ej))
        row["max_error_rad"] = float(np.max(np.abs(ej)))
        row["final_error_rad"] = float(ej[-1])
        row["peak_torque_Nm"] = float(peak_abs(tau[:, j]))
        row["chattering_Nm_s"] = float(chattering_index(t, tau[:, j]))
        row["peak_speed_rad_s"] = float(np.max(np.abs(qd[:, j])))
        joints[name] = {k: row[k] for k in JOINT_METRICS}
        reasons[name] = why

    agg, agg_why = {}, {}
    step_names = [nm for j, nm in enumerate(names) if steps[j] is not None]
    for k in ("settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s"):
        if not step_names:
            agg[k], agg_why[k] = None, "no joint has a step reference: " + step_reasons[0]
            continue
        missing = [nm for nm in step_names if joints[nm][k] is None]
        if missing:
            agg[k] = None
            agg_why[k] = f"{missing[0]}: {reasons[missing[0]][k]}"
        else:
            agg[k] = float(max(joints[nm][k] for nm in step_names))
    col = {k: np.array([joints[nm][k] for nm in names], dtype=float) for k in TRACKING_METRICS + EFFORT_METRICS}
    agg["iae_rad_s"] = float(np.sum(col["iae_rad_s"]))
    agg["itae_rad_s2"] = float(np.sum(col["itae_rad_s2"]))
    agg["rms_error_rad"] = float(np.sqrt(np.mean(col["rms_error_rad"] ** 2)))
    agg["max_error_rad"] = float(np.max(col["max_error_rad"]))
    agg["max_final_error_rad"] = float(np.max(np.abs(col["final_error_rad"])))
    if arm is None:
        agg["final_tool_error_mm"] = None
        agg_why["final_tool_error_mm"] = "no arm given (the tool position needs the plant's kinematics)"
    else:
        dp = arm.tool_position(q[-1]) - arm.tool_position(q_ref[-1])
        agg["final_tool_error_mm"] = float(np.linalg.norm(dp) * 1e3)
    agg["peak_torque_Nm"] = float(np.max(col["peak_torque_Nm"]))
    agg["chattering_Nm_s"] = float(np.sum(col["chattering_Nm_s"]))
    agg["peak_speed_rad_s"] = float(np.max(col["peak_speed_rad_s"]))
    return {"convention": ERROR_CONVENTION, "step_joints": step_names, "joints": joints,
            "joint_reasons": reasons, "aggregate": {k: agg[k] for k in AGGREGATE_METRICS},
            "aggregate_reasons": agg_why}

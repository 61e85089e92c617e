r"""Step-response characteristics following MATLAB's ``stepinfo`` (Table 3's metrics).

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

import numpy as np

from .. import checks

__all__ = ["STEP_INFO_KEYS", "step_info"]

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


def _squeeze(values: np.ndarray, one_d: bool):
    """Return a Python float for 1-D input, the array otherwise."""
    return float(values[0]) if one_d else values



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
    (:mod:`fitsmc.metrics.step`); in short, relative to ``y_initial`` (before the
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
    st = checks.open_fraction("settling_threshold", settling_threshold)
    lo, hi = checks.fraction_pair("rise_limits", rise_limits)
    t = checks.time_vector(t)
    y = checks.samples("y", y, t.size)
    one_d = y.ndim == 1
    Y = y[:, None] if one_d else y
    m = Y.shape[1]
    yf = Y[-1, :].copy() if y_final is None else checks.level("y_final", y_final, m)
    yi = np.zeros(m) if y_initial is None else checks.level("y_initial", y_initial, m)

    rows = np.array(
        [_step_info_channel(t, Y[:, j], yf[j], yi[j], st, lo, hi) for j in range(m)],
        dtype=float,
    )  # shape (m, n_keys)
    return {key: _squeeze(rows[:, k], one_d) for k, key in enumerate(STEP_INFO_KEYS)}


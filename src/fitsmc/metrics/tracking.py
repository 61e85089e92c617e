"""Tracking and effort metrics of sampled signals (IAE, ITAE, RMS, final error, peak, chattering).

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

"""

from __future__ import annotations

import numpy as np

from .. import checks

__all__ = ["iae", "itae", "rms_error", "final_error", "peak_abs", "chattering_index"]


def _trapezoid(y, x, axis=0):
    """``scipy.integrate.trapezoid``, imported at the first integral: ``scipy.integrate`` took
    0.2-0.3 s of ``import fitsmc`` (``python -X importtime``), which every process paid before its
    first result, the first JIT's and the cold start's included (issue 14)."""
    from scipy.integrate import trapezoid

    return trapezoid(y, x, axis=axis)


def _time_and_signal(t, x, name: str) -> tuple[np.ndarray, np.ndarray, bool]:
    t = checks.time_vector(t)
    x = checks.samples(name, x, t.size)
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
    return _per_channel(_trapezoid(np.abs(e), t, axis=0), one_d)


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
    return _per_channel(_trapezoid(weighted, t, axis=0), one_d)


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
        e = checks.samples("e", e, None)
        return _per_channel(np.sqrt(np.mean(e**2, axis=0)), e.ndim == 1)
    t, e, one_d = _time_and_signal(t, e, "e")
    return _per_channel(np.sqrt(_trapezoid(e**2, t, axis=0) / (t[-1] - t[0])), one_d)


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
    e = checks.samples("e", e, None)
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
    x = checks.samples("x", x, None)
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


"""Argument checks shared by the public functions: one place for each rule and its message.

Each check takes the argument's *name* (as the caller's user knows it: ``"t"``, ``"rise_limits"``,
``"--runs"``) and its value, returns the value converted (float array, float, int), and raises a
one-line ``TypeError`` (wrong kind) or ``ValueError`` (wrong shape or range) that names the
argument, the value and the allowed range.  Nothing here knows about robots or controllers.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

__all__ = ["real_array", "time_vector", "samples", "level", "real_scalar", "open_fraction",
           "fraction_pair", "integer", "positive_number", "shape"]


def real_array(name: str, value) -> np.ndarray:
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


def time_vector(t, name: str = "t") -> np.ndarray:
    """A time vector [s]: 1-D, >= 2 samples, finite, strictly increasing."""
    t = real_array(name, t)
    if t.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"{name} must have at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"{name} must be finite, got {name}[{k}] = {float(t[k])!r}")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.flatnonzero(~(dt > 0))[0])
        raise ValueError(
            f"{name} must be strictly increasing ({name}[k+1] > {name}[k] for all k), "
            f"got {name}[{k}] = {float(t[k])!r} and {name}[{k + 1}] = {float(t[k + 1])!r}"
        )
    return t


def samples(name: str, x, n: int | None) -> np.ndarray:
    """A sampled signal of shape (n,) or (n, m) with finite entries (``n`` None: any length)."""
    x = real_array(name, x)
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
        raise ValueError(f"{name} must be finite, got {name}[{where}] = {float(x[idx])!r}")
    return x


def level(name: str, value, n_channels: int) -> np.ndarray:
    """A finite scalar or one value per channel, returned as an array of shape (n_channels,)."""
    arr = real_array(name, value)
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


def real_scalar(name: str, value) -> float:
    """A real scalar (bools rejected)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    return float(value)


def open_fraction(name: str, value) -> float:
    """A real number in the open interval (0, 1)."""
    x = real_scalar(name, value)
    if not (0.0 < x < 1.0):
        raise ValueError(f"{name} must be in the open interval (0, 1), got {value!r}")
    return x


def fraction_pair(name: str, value) -> tuple[float, float]:
    """A pair ``(low, high)`` with ``0 <= low < high <= 1``."""
    rule = f"{name} must be a pair (low, high) with 0 <= low < high <= 1"
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(f"{rule}, got {value!r}")
    if len(value) != 2:
        raise ValueError(f"{rule}, got {len(value)} values: {value!r}")
    lo = real_scalar(f"{name}[0]", value[0])
    hi = real_scalar(f"{name}[1]", value[1])
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"{name} must satisfy 0 <= {name}[0] < {name}[1] <= 1, got {value!r}")
    return lo, hi


def integer(name: str, value, lo: int, hi: int | None = None, *, hi_text: str | None = None) -> int:
    """An integer (Python or NumPy, not a bool) in ``[lo, hi]`` (``hi`` None: ``>= lo``).

    ``hi_text`` spells ``hi`` in the message when a formula reads better (``"2**63 - 1"``).
    """
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, np.integer))
    if ok and value >= lo and (hi is None or value <= hi):
        return int(value)
    if hi is None:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    raise ValueError(f"{name} must be an integer in [{lo}, {hi_text or hi}], got {value!r}")


def positive_number(name: str, value, unit: str = "") -> float:
    """A finite real number > 0 (bools and strings rejected); ``unit`` is appended to the rule."""
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))
    if ok and math.isfinite(value) and value > 0:
        return float(value)
    raise ValueError(f"{name} must be a finite number > 0{' ' + unit if unit else ''}, got {value!r}")


def shape(name: str, arr: np.ndarray, want: tuple) -> np.ndarray:
    """An array of exactly the shape ``want``."""
    if arr.shape != tuple(want):
        raise ValueError(f"{name} must have shape {tuple(want)}, got {arr.shape}")
    return arr

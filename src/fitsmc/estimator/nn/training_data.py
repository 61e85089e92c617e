"""Training data of the friction network: LuGre excitation records, and the default fit."""

from __future__ import annotations

import math

import numpy as np

from ... import checks
from ..._jit import kernel
from ...friction import LuGre, lugre_step
from .estimator import FrictionNN

__all__ = ["lugre_training_data", "train_default"]


@kernel
def _integrate_bristle(m, joint, v_seq, dt, z_mean_out, zdot_mean_out):
    """Exact LuGre bristle update (friction.lugre_step) along ``v_seq`` for one joint, z(0) = 0."""
    n = m.sigma0.shape[0]
    v = np.zeros(n)
    z = np.zeros(n)
    zn = np.zeros(n)
    zm = np.zeros(n)
    zd = np.zeros(n)
    for k in range(v_seq.shape[0]):
        v[joint] = v_seq[k]
        lugre_step(m, v, z, dt, zn, zm, zd)
        z_mean_out[k] = zm[joint]
        zdot_mean_out[k] = zd[joint]
        z[joint] = zn[joint]


def _first_order(x, dt, tau):
    """Causal first-order low-pass (exact discretisation), y(0) = x(0)."""
    from scipy.signal import lfilter
    a = math.exp(-dt / tau)
    y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[a * x[0]])
    return y


def _excitation(rng, N, dt, v_max):
    """Velocity excitation [rad/s] of N samples (see :func:`lugre_training_data`)."""
    T = N * dt
    t = np.arange(N) * dt
    # broadband part: multisine (random phases) + slow chirp + filtered random steps
    freqs = np.geomspace(0.05, 5.0, 12)
    phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)
    amps = rng.uniform(0.5, 1.0, freqs.size) / np.sqrt(1.0 + freqs)
    ms = np.zeros(N)
    for a, f, ph in zip(amps, freqs, phases):
        ms += a * np.sin(2.0 * np.pi * f * t + ph)
    ms /= np.max(np.abs(ms))
    f0, f1 = 0.02, 2.0
    chirp = np.sin(2.0 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / T) + rng.uniform(0.0, 2.0 * np.pi))
    steps = np.empty(N)
    i = 0
    while i < N:
        L = max(1, int(rng.uniform(0.1, 0.8) / dt))
        steps[i:i + L] = rng.uniform(-1.0, 1.0)
        i += L
    steps = _first_order(steps, dt, 0.05)
    broad = ms + 0.5 * chirp + 0.7 * steps
    broad *= v_max / np.max(np.abs(broad))

    # segments: sliding (broadband), dwell near v = 0 with pre-sliding micro-motion, slow crossings
    v = np.empty(N)
    sliding = np.zeros(N, dtype=bool)
    i = 0
    while i < N:
        L = min(N - i, max(1, int(rng.uniform(0.4, 1.6) / dt)))
        kind = rng.choice(3, p=[0.6, 0.2, 0.2])
        tt = np.arange(L) * dt
        if kind == 0:
            v[i:i + L] = broad[i:i + L]
            sliding[i:i + L] = True
        elif kind == 1:
            # dwell: rest (1/3 of dwells) or micro-oscillation with displacement amplitude
            # A / (2 pi f) below the bristle break-away deflection (pre-sliding)
            A = 0.0 if rng.uniform() < 1.0 / 3.0 else rng.uniform(1e-3, 3e-2)
            f = rng.uniform(0.5, 5.0)
            v[i:i + L] = A * np.sin(2.0 * np.pi * f * tt + rng.uniform(0.0, 2.0 * np.pi))
        else:
            a = rng.uniform(0.02, 0.5) * v_max / 3.0 * rng.choice([-1.0, 1.0])
            v[i:i + L] = a * (1.0 - 2.0 * tt / max(tt[-1], dt))
        i += L
    v = _first_order(v, dt, 0.01)
    # the sliding segments reach max |v| = v_max exactly (after the filter); if there are none
    # (very short records) nothing is rescaled, so dwell/crossing amplitudes keep their meaning
    if np.any(sliding):
        peak = np.max(np.abs(v[sliding]))
        if peak > 0.0:
            v *= v_max / peak
    return np.clip(v, -v_max, v_max)


def lugre_training_data(lugre: LuGre, joint: int = 0, duration: float = 20.0, dt: float = 1e-4,
                        seed: int = 0, v_max: float = 3.0, max_samples: int | None = None):
    """LuGre training data ``(X, y)`` for one joint: ``X = [z, zdot, v]`` (k, 3), ``y`` (k,) [N m].

    Excitation (all from ``np.random.default_rng(seed)``): the time axis is cut into segments of
    0.4-1.6 s, each of one kind -- *sliding* (60 %): a broadband signal = 12-tone multisine
    (0.05-5 Hz, random phases) + slow linear chirp (0.02 -> 2 Hz) + random steps (0.1-0.8 s
    holds) low-passed at 50 ms; *dwell* (20 %): rest, or a micro-oscillation of 1e-3..3e-2 rad/s
    at 0.5-5 Hz whose displacement stays inside the bristle (pre-sliding); *slow crossing* (20 %):
    a linear ramp through v = 0 from +-(0.02..0.5) v_max/3.  The concatenation is low-passed at
    10 ms and scaled so that the sliding segments peak at exactly |v| = ``v_max`` (then clipped
    to +-v_max; a record without a sliding segment is not rescaled).

    The bristle state starts at z = 0 and is integrated with the exact update of
    :func:`fitsmc.friction.lugre_step` (what :meth:`LuGre.step` calls) with v held over each
    ``dt``.  Per step, ``X`` holds the step means ``z_mean``, ``zdot_mean`` and the held ``v``,
    and ``y = sigma0 z_mean + sigma1 zdot_mean + sigma2 v`` -- exactly the torque the plant holds
    over that step.  (The target is therefore *linear* in X; the net has to learn that linear map
    over the visited region, and saturates outside it.)  ``max_samples`` decimates by a constant
    stride ``ceil(N / max_samples)``, starting at the first step.

    Input modes: the same data serve the 'paper' mode (X from the plant's z, zdot) and the
    'observer' mode (X from a LuGre copy driven by the estimated velocity): during training the
    copy is driven by the true v, so both coincide; they differ only in closed loop.
    """
    if not isinstance(lugre, LuGre):
        raise ValueError(f"lugre must be a fitsmc.friction.LuGre, got {type(lugre).__name__}")
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < lugre.n:
        raise ValueError(f"joint must be an integer in [0, {lugre.n}), got {joint!r}")
    joint = int(joint)
    if lugre.enabled[joint] == 0.0:
        raise ValueError(f"joint {joint} is frictionless (enabled=False): nothing to train")
    for name, val in (("duration", duration), ("dt", dt), ("v_max", v_max)):
        checks.positive_number(name, val)
    N = int(round(duration / dt))
    if N < 2:
        raise ValueError(f"duration / dt must give at least 2 steps, got {N}")
    if max_samples is not None:
        max_samples = checks.integer("max_samples", max_samples, 1)
    rng = np.random.default_rng(seed)
    v = _excitation(rng, N, float(dt), float(v_max))
    zm = np.empty(N)
    zd = np.empty(N)
    _integrate_bristle(lugre.model, joint, v, float(dt), zm, zd)
    s0, s1, s2 = lugre.sigma0[joint], lugre.sigma1[joint], lugre.sigma2[joint]
    y = s0 * zm + s1 * zd + s2 * v
    X = np.column_stack([zm, zd, v])
    if max_samples is not None and N > max_samples:
        stride = -(-N // max_samples)
        X, y = X[::stride], y[::stride]
    return np.ascontiguousarray(X), np.ascontiguousarray(y)


def train_default(lugre: LuGre, joint: int = 0, seed: int = 0, *, duration: float = 20.0,
                  dt: float = 1e-4, v_max: float = 3.0, max_samples: int = 5000,
                  **estimator_params) -> FrictionNN:
    """Fit the default 3-10-1 net on :func:`lugre_training_data` (used by the simulator).

    ``seed`` seeds both the excitation and the estimator (``random_state``); remaining keywords
    go to :class:`FrictionNN`.  ~5,000 decimated samples keep it well under 5 s.
    """
    X, y = lugre_training_data(lugre, joint=joint, duration=duration, dt=dt, seed=seed,
                               v_max=v_max, max_samples=max_samples)
    params = dict(random_state=seed)
    params.update(estimator_params)
    return FrictionNN(**params).fit(X, y)

"""Sensor and actuator blocks of Fig. 2 (encoders on the joints, DC servo torque).

The paper's setting is ideal: the encoder returns the exact joint angle and the actuator the
commanded torque.  :class:`IdealEncoder` and :class:`IdealActuator` are those (the paper preset
uses them).  The realistic blocks, every feature off by default:

* :class:`Encoder` - additive Gaussian noise (seeded, drawn in Python), quantisation to
  ``counts_per_rev`` counts per joint revolution and a delay of ``delay`` control samples::

      y_k    = Q(q(t_k) + w_k),     Q(x) = floor(x c / (2 pi) + 1/2) (2 pi / c)
      q_meas = y_(k - d)  (k >= d),  y_0  (k < d)

  Order: the noise is added to the *shaft angle* and the sum is quantised, because the encoder
  is the last element of the chain and its output is a whole number of counts: a real encoder
  reading jitters by whole counts (vibration, electrical noise on the edges), it never reports a
  fraction of a count.  The measurement is therefore always on the count grid, and noise smaller
  than a count acts as dither.  ``w_k`` is row ``k`` of a table drawn by
  ``np.random.default_rng(seed).standard_normal((n_updates, n)) * noise_std`` in
  :meth:`Encoder.prepare`, so it depends only on the seed (the same in every process and with
  ``NUMBA_DISABLE_JIT``) and row ``k`` does not depend on the run length.
* :class:`LimitedActuator` - per-joint torque saturation ``|tau| <= torque_limit``, slew-rate
  limit ``|d tau/dt| <= rate_limit`` over the actual time between calls, plus an external
  disturbance torque ``d(t)`` (none, constant, step at ``t_start``, sinusoid)::

      u_k   = clip(tau_cmd_k, -limit, limit)
      u_k   = clip(u_k, u_(k-1) - rate (t_k - t_(k-1)), u_(k-1) + rate (t_k - t_(k-1)))   (k > 0)
      tau_k = u_k + d(t_k)

  The first call is not rate limited (the drive is taken to be holding its first command at
  t0, as a servo already regulating before the run starts).  ``tau_k`` is what drives the plant
  and what :attr:`fitsmc.simulation.SimResult.tau` logs (drive torque *plus* disturbance);
  :meth:`LimitedActuator.logged_disturbance` recomputes ``d`` on a result's time grid (the
  same kernel, held over each control period), and :class:`fitsmc.build.Run` stores it as the
  signal ``"disturbance"``, so the drive torque is ``res.tau - res.signals["disturbance"]``.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import component, kernel
from .blocks import ACTUATOR_SIG, SENSOR_SIG, TRUTH_Q, Block, register
from .layout import Layout, blob, row
from .config.actuator import IdealActuatorConfig, LimitedActuatorConfig
from .config.sensor import EncoderConfig, IdealSensorConfig

TWO_PI = 2.0 * math.pi


@kernel
def ideal_encoder(p, st, t, truth, q_meas):
    """q_meas = q (exact encoder)."""
    for i in range(q_meas.shape[0]):
        q_meas[i] = truth[TRUTH_Q, i]
    return 0


_ideal_encoder_c = component(SENSOR_SIG)(ideal_encoder)


@kernel
def ideal_actuator(p, st, t, tau_cmd, tau):
    """tau = tau_cmd (no limits, no dynamics)."""
    for i in range(tau.shape[0]):
        tau[i] = tau_cmd[i]
    return 0


_ideal_actuator_c = component(ACTUATOR_SIG)(ideal_actuator)


@register("sensor", "ideal", IdealSensorConfig)
class IdealEncoder(Block):
    """Exact joint-angle measurement (the paper's assumption).

    Reading the plant's angle is what an encoder does, so ``reads_truth`` is False.
    """

    kind = "sensor"
    name = "ideal"
    step = _ideal_encoder_c
    PARAMS = Layout("sensor 'ideal' params")
    STATE = Layout("sensor 'ideal' state")

    def __init__(self, n: int):
        self.n = int(n)

    def params(self):
        return self.PARAMS.pack(self.n)

    def initial_state(self, q0, t0=0.0):
        return self.STATE.pack(self.n)


@register("actuator", "ideal", IdealActuatorConfig)
class IdealActuator(Block):
    """Applies the commanded torque exactly (no saturation, as in the paper)."""

    kind = "actuator"
    name = "ideal"
    step = _ideal_actuator_c
    PARAMS = Layout("actuator 'ideal' params")
    STATE = Layout("actuator 'ideal' state")

    def __init__(self, n: int):
        self.n = int(n)

    def params(self):
        return self.PARAMS.pack(self.n)

    def initial_state(self, q0, t0=0.0):
        return self.STATE.pack(self.n)


# ============================================================================ realistic encoder
@kernel(refcount=False)
def quantise(x, counts_per_rev):
    """Nearest whole count of an encoder with ``counts_per_rev`` counts per joint revolution.

    ``floor(x c / (2 pi) + 1/2) (2 pi / c)`` [rad] (ties towards +inf); ``c <= 0`` returns
    ``x`` unchanged.  NaN stays NaN (``np.floor``, not an integer cast).
    """
    if counts_per_rev > 0.0:
        return np.floor(x * counts_per_rev / TWO_PI + 0.5) * TWO_PI / counts_per_rev
    return x


#: ``noise`` holds ``noise_rows`` x n values (row k: the update k; 0 rows = no noise)
ENCODER_PARAMS = Layout("sensor 'encoder' params", scalars=("delay", "noise_rows"), rows=("counts_per_rev",),
                        blobs=("noise",))
#: ``k`` counts the updates so far; ``ring`` holds the last ``delay`` measurements (delay x n)
ENCODER_STATE = Layout("sensor 'encoder' state", scalars=("k",), blobs=("ring",))


@kernel(refcount=False)
def encoder_step(p, st, t, truth, q_meas):
    """Noisy, quantised, delayed encoder (``SENSOR_SIG``; see the module docstring).

    Layouts :data:`ENCODER_PARAMS`, :data:`ENCODER_STATE`.  Returns 1 when the noise table has
    fewer rows than updates (``prepare`` was called for a shorter run).
    """
    n = q_meas.shape[0]
    d = int(p[ENCODER_PARAMS.delay])
    noise_rows = int(p[ENCODER_PARAMS.noise_rows])
    cpr = row(p, ENCODER_PARAMS.counts_per_rev, n)
    noise = blob(p, ENCODER_PARAMS.noise)
    k = int(st[ENCODER_STATE.k])
    if noise_rows > 0 and k >= noise_rows:
        return 1
    buf = blob(st, ENCODER_STATE.ring)
    slot = k % d if d > 0 else 0
    for i in range(n):
        x = truth[TRUTH_Q, i]
        if noise_rows > 0:
            x += noise[k * n + i]
        y = quantise(x, cpr[i])
        if d == 0:
            q_meas[i] = y
        elif k < d:
            # not yet d samples old: hold the first measurement (stored in slot 0 at k = 0)
            buf[slot * n + i] = y
            q_meas[i] = buf[i]
        else:
            # slot k mod d holds y_(k-d): read it, then overwrite it with y_k
            q_meas[i] = buf[slot * n + i]
            buf[slot * n + i] = y
    st[ENCODER_STATE.k] = k + 1.0
    return 0


_encoder_c = component(SENSOR_SIG)(encoder_step)


def _per_joint(name, v, n, *, lo, lo_open, unit):
    a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
    bad = ~np.isfinite(a) | ((a <= lo) if lo_open else (a < lo))
    if np.any(bad):
        raise ValueError(f"{name} must be finite and {'>' if lo_open else '>='} {lo} {unit}, got {a.tolist()}")
    return a


@register("sensor", "encoder", EncoderConfig)
class Encoder(Block):
    """Joint encoders with quantisation, additive noise and a measurement delay.

    Parameters
    ----------
    n : int
        Number of joints.
    counts_per_rev : float or (n,), optional
        Counts per joint revolution (joint side, after any gearing); 0 = no quantisation.
    noise_std : float or (n,), optional
        Standard deviation of the additive Gaussian noise on the angle [rad]; 0 = none.
    delay : int, optional
        Measurement delay in control samples (0 = the current sample).
    seed : int, optional
        Seed of the noise table (``np.random.default_rng(seed)``).

    Notes
    -----
    Noise is added before quantisation (see the module docstring for why), so the output is
    always a whole number of counts.  The noise table is drawn in :meth:`prepare` (called by
    :func:`fitsmc.simulation.simulate`), not in the kernel.  Reading the shaft angle is what an
    encoder does, so ``reads_truth`` is False.
    """

    kind = "sensor"
    name = "encoder"
    step = _encoder_c
    kernel = staticmethod(encoder_step)
    PARAMS = ENCODER_PARAMS
    STATE = ENCODER_STATE

    def __init__(self, n: int, counts_per_rev=0.0, noise_std=0.0, delay: int = 0, seed: int = 0):
        self.n = int(n)
        self.counts_per_rev = _per_joint("sensor.counts_per_rev", counts_per_rev, self.n, lo=0.0, lo_open=False, unit="counts/rev")
        self.noise_std = _per_joint("sensor.noise_std", noise_std, self.n, lo=0.0, lo_open=False, unit="rad")
        # ranges of fitsmc.config.EncoderConfig: a count of at most 2 pi / 64 = 0.1 rad, and
        # noise that cannot hide every motion of a servo task
        cpr = self.counts_per_rev
        if np.any((cpr > 0) & (cpr < 64)) or np.any(cpr > 1e9):
            raise ValueError(f"sensor.counts_per_rev must be 0 (not quantised) or in [64, 1e9] counts/rev, got {cpr.tolist()}")
        if np.any(self.noise_std > 0.1):
            raise ValueError(f"sensor.noise_std must be <= 0.1 rad, got {self.noise_std.tolist()}")
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay <= 10_000:
            raise ValueError(f"sensor.delay must be an integer number of samples in [0, 10000], got {delay!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"sensor.seed must be an integer >= 0, got {seed!r}")
        self.delay = int(delay)
        self.seed = int(seed)
        self._noise = None

    @property
    def noisy(self) -> bool:
        return bool(np.any(self.noise_std > 0))

    def prepare(self, n_updates: int, control_period: float) -> None:
        """Draw the (n_updates, n) noise table from ``np.random.default_rng(seed)``."""
        if self.noisy:
            rng = np.random.default_rng(self.seed)
            self._noise = rng.standard_normal((int(n_updates), self.n)) * self.noise_std
        else:
            self._noise = None

    def memory_bytes(self, n_updates: int) -> int:
        """Bytes :meth:`prepare` allocates for ``n_updates`` (the draw and its scaled copy in the
        parameters), read by :func:`fitsmc.simulation.simulate` before it calls :meth:`prepare`."""
        return 2 * 8 * int(n_updates) * self.n if self.noisy else 0

    def noise_table(self) -> np.ndarray | None:
        """The noise added at each update (rows) and joint [rad], or None without noise."""
        return None if self._noise is None else self._noise.copy()

    def params(self):
        if self.noisy and self._noise is None:
            raise ValueError("sensor 'encoder' with noise_std > 0 needs prepare(n_updates, control_period) "
                             "before params() (fitsmc.simulation.simulate calls it)")
        rows = 0 if self._noise is None else self._noise.shape[0]
        table = np.zeros(0) if self._noise is None else self._noise.ravel()
        return ENCODER_PARAMS.pack(self.n, delay=self.delay, noise_rows=rows, counts_per_rev=self.counts_per_rev,
                                   noise=table)

    def initial_state(self, q0, t0=0.0):
        return ENCODER_STATE.pack(self.n, k=0.0, ring=np.zeros(self.delay * self.n))

    def error_message(self, code):
        return ("the noise table is shorter than the run (call prepare with the run's number of updates)"
                if code == 1 else f"code {code}")

    def describe(self):
        d = super().describe()
        d.update(counts_per_rev=self.counts_per_rev.tolist(), noise_std=self.noise_std.tolist(),
                 delay=self.delay, seed=self.seed)
        return d


# ============================================================================ limited actuator
DISTURBANCES = {"none": 0, "constant": 1, "step": 2, "sine": 3}


@kernel(refcount=False)
def disturbance_torque(kind, t, t_start, amplitude, frequency, phase):
    """External disturbance torque d(t) [N m] of one joint.

    ``none``: 0; ``constant``: A; ``step``: A for t >= t_start, else 0; ``sine``:
    A sin(2 pi f (t - t_start) + phase) for t >= t_start, else 0.
    """
    if kind == 1:
        return amplitude
    if kind == 0 or t < t_start:
        return 0.0
    if kind == 2:
        return amplitude
    return amplitude * math.sin(TWO_PI * frequency * (t - t_start) + phase)


#: ``disturbance``: 0 none, 1 constant, 2 step, 3 sine (:data:`DISTURBANCES`); ``inf`` limits = none
ACTUATOR_PARAMS = Layout("actuator 'limited' params", scalars=("disturbance", "t_start"),
                         rows=("torque_limit", "rate_limit", "amplitude", "frequency", "phase"))
ACTUATOR_STATE = Layout("actuator 'limited' state", scalars=("t_prev", "started"), rows=("u_prev",))


@kernel(refcount=False)
def limited_actuator_step(p, st, t, tau_cmd, tau):
    """Saturation, rate limit and disturbance (``ACTUATOR_SIG``; see the module docstring).

    Layouts :data:`ACTUATOR_PARAMS`, :data:`ACTUATOR_STATE`.  Returns 1 for a non-finite command.
    """
    n = tau.shape[0]
    kind = int(p[ACTUATOR_PARAMS.disturbance])
    t_start = p[ACTUATOR_PARAMS.t_start]
    lim = row(p, ACTUATOR_PARAMS.torque_limit, n)
    rate = row(p, ACTUATOR_PARAMS.rate_limit, n)
    amp = row(p, ACTUATOR_PARAMS.amplitude, n)
    freq = row(p, ACTUATOR_PARAMS.frequency, n)
    phase = row(p, ACTUATOR_PARAMS.phase, n)
    started = st[ACTUATOR_STATE.started] != 0.0
    h = t - st[ACTUATOR_STATE.t_prev] if started else 0.0
    prev = row(st, ACTUATOR_STATE.u_prev, n)
    for i in range(n):
        u = tau_cmd[i]
        if not (abs(u) < 1e15):
            return 1
        if u > lim[i]:
            u = lim[i]
        elif u < -lim[i]:
            u = -lim[i]
        if started and rate[i] < math.inf:
            du = rate[i] * h
            if u > prev[i] + du:
                u = prev[i] + du
            elif u < prev[i] - du:
                u = prev[i] - du
        prev[i] = u
        tau[i] = u + disturbance_torque(kind, t, t_start, amp[i], freq[i], phase[i])
    st[ACTUATOR_STATE.t_prev] = t
    st[ACTUATOR_STATE.started] = 1.0
    return 0


_limited_actuator_c = component(ACTUATOR_SIG)(limited_actuator_step)


@kernel
def _disturbance_series(p, times, out):
    n = out.shape[1]
    kind = int(p[ACTUATOR_PARAMS.disturbance])
    t_start = p[ACTUATOR_PARAMS.t_start]
    amp = row(p, ACTUATOR_PARAMS.amplitude, n)
    freq = row(p, ACTUATOR_PARAMS.frequency, n)
    phase = row(p, ACTUATOR_PARAMS.phase, n)
    for k in range(times.shape[0]):
        for i in range(n):
            out[k, i] = disturbance_torque(kind, times[k], t_start, amp[i], freq[i], phase[i])


@register("actuator", "limited", LimitedActuatorConfig)
class LimitedActuator(Block):
    """Joint drives with torque saturation, a slew-rate limit and an external disturbance.

    Parameters
    ----------
    n : int
    torque_limit : float or (n,), optional
        |tau| limit per joint [N m] > 0; ``inf`` (default) = none.
    rate_limit : float or (n,), optional
        |d tau / dt| limit per joint [N m/s] > 0; ``inf`` (default) = none.
    disturbance : {"none", "constant", "step", "sine"}
        Profile of the external torque added after the limits (it is not the drive's torque).
    amplitude : float or (n,)
        Disturbance amplitude [N m].
    t_start : float
        Step time / sine start [s] (``constant`` ignores it).
    frequency : float or (n,)
        Sine frequency [Hz]; ``phase`` [rad].
    """

    kind = "actuator"
    name = "limited"
    step = _limited_actuator_c
    kernel = staticmethod(limited_actuator_step)
    PARAMS = ACTUATOR_PARAMS
    STATE = ACTUATOR_STATE

    def __init__(self, n: int, torque_limit=math.inf, rate_limit=math.inf, disturbance: str = "none",
                 amplitude=0.0, t_start: float = 0.0, frequency=0.0, phase=0.0):
        self.n = int(n)
        self.torque_limit = self._limit("actuator.torque_limit", torque_limit, "N m")
        self.rate_limit = self._limit("actuator.rate_limit", rate_limit, "N m/s")
        if disturbance not in DISTURBANCES:
            raise ValueError(f"actuator.disturbance.kind must be one of {sorted(DISTURBANCES)}, got {disturbance!r}")
        self.disturbance = disturbance
        self.amplitude = self._finite("actuator.disturbance.amplitude", amplitude)
        self.frequency = self._finite("actuator.disturbance.frequency", frequency)
        self.phase = self._finite("actuator.disturbance.phase", phase)
        if np.any(self.frequency < 0):
            raise ValueError(f"actuator.disturbance.frequency must be >= 0 Hz, got {self.frequency.tolist()}")
        if not (isinstance(t_start, (int, float, np.floating, np.integer)) and math.isfinite(t_start) and t_start >= 0):
            raise ValueError(f"actuator.disturbance.t_start must be a finite time >= 0 s, got {t_start!r}")
        self.t_start = float(t_start)

    def _limit(self, name, v, unit):
        a = np.broadcast_to(np.asarray(v, dtype=np.float64), (self.n,)).copy()
        if np.any(np.isnan(a)) or np.any(a <= 0):
            raise ValueError(f"{name} must be > 0 {unit} (inf = no limit), got {a.tolist()}")
        return a

    def _finite(self, name, v):
        a = np.broadcast_to(np.asarray(v, dtype=np.float64), (self.n,)).copy()
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a.tolist()}")
        return a

    def params(self):
        return ACTUATOR_PARAMS.pack(self.n, disturbance=DISTURBANCES[self.disturbance], t_start=self.t_start,
                                    torque_limit=self.torque_limit, rate_limit=self.rate_limit,
                                    amplitude=self.amplitude, frequency=self.frequency, phase=self.phase)

    def initial_state(self, q0, t0=0.0):
        return ACTUATOR_STATE.pack(self.n, fill=0.0)

    @property
    def has_disturbance(self) -> bool:
        return self.disturbance != "none" and bool(np.any(self.amplitude != 0))

    def disturbance_at(self, times) -> np.ndarray:
        """d(t) [N m] at each time in ``times`` (K, n) (the kernel's function)."""
        times = np.ascontiguousarray(np.atleast_1d(np.asarray(times, dtype=np.float64)))
        out = np.zeros((times.shape[0], self.n))
        _disturbance_series(self.params(), times, out)
        return out

    def logged_disturbance(self, res) -> np.ndarray:
        """The disturbance inside ``res.tau`` (K, n) [N m]: d at the control instant whose output
        is held over each logged sample (the kernel evaluates d only when the block runs)."""
        t = np.asarray(res.time, dtype=np.float64)
        if t.size == 0:
            return np.zeros((0, self.n))
        dt = float(res.meta["dt_plant"])
        n_sub = int(round(float(res.meta["control_period"]) / dt))
        t0 = float(t[0])
        steps = np.rint((t - t0) / dt).astype(np.int64)
        n_ctl = max(1, -(-int(res.meta["plant_steps"]) // n_sub))
        ctl = np.minimum(steps // n_sub, n_ctl - 1) * n_sub
        # the loop's own time arithmetic: t = t0 + step * dt
        return self.disturbance_at(t0 + ctl * dt)

    def error_message(self, code):
        return "commanded torque is not finite" if code == 1 else f"code {code}"

    def describe(self):
        d = super().describe()
        d.update(torque_limit=[x if math.isfinite(x) else None for x in self.torque_limit.tolist()],
                 rate_limit=[x if math.isfinite(x) else None for x in self.rate_limit.tolist()],
                 disturbance=self.disturbance, amplitude=self.amplitude.tolist(), t_start=self.t_start,
                 frequency=self.frequency.tolist(), phase=self.phase.tolist())
        return d

"""Reference block of Fig. 2: desired joint trajectories q_d(t), qd_d(t), qdd_d(t) (Eq. 27).

Implementations: :class:`Step` (the paper's scenario, Section IV), :class:`Quintic`
(point-to-point move with zero boundary velocity and acceleration) and :class:`Sine`.  Each is
a block with ``REFERENCE_SIG``; its parameters are a flat array of the block's declared
layout (``PARAMS``); references have no state.  Smooth references feed their exact
derivatives forward (the controllers' qd_d, qdd_d).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import component, kernel
from .blocks import REFERENCE_SIG, REF_Q, REF_QD, REF_QDD, Block, register
from .config.reference import QuinticReferenceConfig, SineReferenceConfig, StepReferenceConfig
from .layout import Layout, row

NO_STATE = Layout("reference state (none)")
STEP_PARAMS = Layout("reference 'step' params", scalars=("t_step",), rows=("initial", "final"))
QUINTIC_PARAMS = Layout("reference 'quintic' params", scalars=("t_start", "duration"), rows=("initial", "final"))
SINE_PARAMS = Layout("reference 'sine' params", rows=("offset", "amplitude", "frequency", "phase"))


def _vec(name, v, n):
    try:
        a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number or {n} of them (one per joint), got {v!r}") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _n(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"reference n (number of joints) must be an integer >= 1, got {n!r}")
    return int(n)


@kernel
def step_reference(p, t, out):
    """Step from ``initial`` to ``final`` at ``t_step`` per joint; derivatives are zero.

    Layout :data:`STEP_PARAMS`.  A step is the paper's input (Section IV); its infinite
    derivatives are not fed forward (qd_d = qdd_d = 0), as a Simulink Step block driving Eq. 37
    would do.
    """
    n = out.shape[1]
    ts = p[STEP_PARAMS.t_step]
    initial = row(p, STEP_PARAMS.initial, n)
    final = row(p, STEP_PARAMS.final, n)
    for i in range(n):
        out[REF_Q, i] = final[i] if t >= ts else initial[i]
        out[REF_QD, i] = 0.0
        out[REF_QDD, i] = 0.0
    return 0


_step_c = component(REFERENCE_SIG)(step_reference)


@register("reference", "step", StepReferenceConfig)
class Step(Block):
    """Joint-space step reference.

    Parameters
    ----------
    initial, final : float or (n,) array
        Positions before and after the step [rad].
    t_step : float
        Step time [s] (default 0: the reference is ``final`` from the first sample).
    """

    kind = "reference"
    name = "step"
    PARAMS = STEP_PARAMS
    STATE = NO_STATE
    step = _step_c
    kernel = staticmethod(step_reference)

    def __init__(self, n: int, initial, final, t_step: float = 0.0):
        self.n = _n(n)
        self.initial = _vec("reference.initial", initial, self.n)
        self.final = _vec("reference.final", final, self.n)
        self.t_step = _time("reference.t_step", t_step)

    def params(self):
        return STEP_PARAMS.pack(self.n, t_step=self.t_step, initial=self.initial, final=self.final)

    def initial_state(self, q0, t0=0.0):
        return NO_STATE.pack(self.n)

    def evaluate(self, t) -> np.ndarray:
        """(3, n) reference at time ``t`` (Python convenience, same kernel)."""
        out = np.zeros((3, self.n))
        step_reference(self.params(), float(t), out)
        return out

    def describe(self):
        d = super().describe()
        d.update(initial=self.initial.tolist(), final=self.final.tolist(), t_step=self.t_step)
        return d


def _time(name, v, *, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) or (v <= 0 if positive else v < 0):
        raise ValueError(f"{name} must be a finite time {'>' if positive else '>='} 0 s, got {v!r}")
    return float(v)


# ============================================================================ quintic
@kernel(refcount=False)
def quintic_reference(p, t, out):
    """Quintic point-to-point move per joint with zero velocity and acceleration at both ends.

    Layout :data:`QUINTIC_PARAMS` (T = duration).  With ``u = (t - t_start)/T`` clipped to
    [0, 1] and ``D = final - initial``::

        q_d   = initial + D (10 u^3 - 15 u^4 + 6 u^5)
        qd_d  = D (30 u^2 - 60 u^3 + 30 u^4) / T
        qdd_d = D (60 u - 180 u^2 + 120 u^3) / T^2

    (the minimum-jerk profile; peak speed 1.875 |D|/T at u = 1/2, peak acceleration
    5.7735 |D|/T^2 at u = 1/2 -+ sqrt(3)/6).
    """
    n = out.shape[1]
    ts = p[QUINTIC_PARAMS.t_start]
    T = p[QUINTIC_PARAMS.duration]
    initial = row(p, QUINTIC_PARAMS.initial, n)
    final = row(p, QUINTIC_PARAMS.final, n)
    u = (t - ts) / T
    if u < 0.0:
        u = 0.0
    elif u > 1.0:
        u = 1.0
    u2 = u * u
    u3 = u2 * u
    pos = u3 * (10.0 - 15.0 * u + 6.0 * u2)
    vel = u2 * (30.0 - 60.0 * u + 30.0 * u2) / T
    # divided by T twice: T * T underflows to 0 for T < 1e-154 s (then an overflow gives inf, not a ZeroDivisionError)
    acc = u * (60.0 - 180.0 * u + 120.0 * u2) / T / T
    for i in range(n):
        a = initial[i]
        d = final[i] - a
        out[REF_Q, i] = a + d * pos
        out[REF_QD, i] = d * vel
        out[REF_QDD, i] = d * acc
    return 0


_quintic_c = component(REFERENCE_SIG)(quintic_reference)


@register("reference", "quintic", QuinticReferenceConfig)
class Quintic(Block):
    """Quintic (minimum-jerk) point-to-point reference.

    Parameters
    ----------
    initial, final : float or (n,) array
        Start and end positions [rad].
    t_start : float
        Start of the move [s] (before it the reference holds ``initial``).
    duration : float
        Move duration [s] > 0 (after ``t_start + duration`` it holds ``final``).
    """

    kind = "reference"
    name = "quintic"
    PARAMS = QUINTIC_PARAMS
    STATE = NO_STATE
    step = _quintic_c
    kernel = staticmethod(quintic_reference)

    def __init__(self, n: int, initial, final, t_start: float = 0.0, duration: float = 1.0):
        self.n = _n(n)
        self.initial = _vec("reference.initial", initial, self.n)
        self.final = _vec("reference.final", final, self.n)
        self.t_start = _time("reference.t_start", t_start)
        self.duration = _time("reference.duration", duration, positive=True)

    def params(self):
        return QUINTIC_PARAMS.pack(self.n, t_start=self.t_start, duration=self.duration, initial=self.initial,
                                   final=self.final)

    def initial_state(self, q0, t0=0.0):
        return NO_STATE.pack(self.n)

    def evaluate(self, t) -> np.ndarray:
        """(3, n) reference at time ``t`` (Python convenience, same kernel)."""
        out = np.zeros((3, self.n))
        quintic_reference(self.params(), float(t), out)
        return out

    def describe(self):
        d = super().describe()
        d.update(initial=self.initial.tolist(), final=self.final.tolist(), t_start=self.t_start,
                 duration=self.duration)
        return d


# ============================================================================ sinusoid
@kernel(refcount=False)
def sine_reference(p, t, out):
    """``q_d = offset + A sin(2 pi f t + phase)`` per joint, with its exact derivatives.

    Layout :data:`SINE_PARAMS` (frequency f [Hz], phase [rad]).
    """
    n = out.shape[1]
    offset = row(p, SINE_PARAMS.offset, n)
    amplitude = row(p, SINE_PARAMS.amplitude, n)
    frequency = row(p, SINE_PARAMS.frequency, n)
    phase = row(p, SINE_PARAMS.phase, n)
    for i in range(n):
        off = offset[i]
        a = amplitude[i]
        w = 2.0 * math.pi * frequency[i]
        x = w * t + phase[i]
        sx = math.sin(x)
        out[REF_Q, i] = off + a * sx
        out[REF_QD, i] = a * w * math.cos(x)
        out[REF_QDD, i] = -a * w * w * sx
    return 0


_sine_c = component(REFERENCE_SIG)(sine_reference)


@register("reference", "sine", SineReferenceConfig)
class Sine(Block):
    """Sinusoidal reference ``offset + amplitude sin(2 pi frequency t + phase)``.

    Parameters
    ----------
    offset, amplitude : float or (n,)
        [rad].
    frequency : float or (n,)
        [Hz] >= 0.
    phase : float or (n,)
        [rad].
    """

    kind = "reference"
    name = "sine"
    PARAMS = SINE_PARAMS
    STATE = NO_STATE
    step = _sine_c
    kernel = staticmethod(sine_reference)

    def __init__(self, n: int, offset=0.0, amplitude=0.0, frequency=0.0, phase=0.0):
        self.n = _n(n)
        self.offset = _vec("reference.offset", offset, self.n)
        self.amplitude = _vec("reference.amplitude", amplitude, self.n)
        self.frequency = _vec("reference.frequency", frequency, self.n)
        self.phase = _vec("reference.phase", phase, self.n)
        if np.any(self.frequency < 0):
            raise ValueError(f"reference.frequency must be >= 0 Hz, got {self.frequency.tolist()}")

    def params(self):
        return SINE_PARAMS.pack(self.n, offset=self.offset, amplitude=self.amplitude, frequency=self.frequency,
                                phase=self.phase)

    def initial_state(self, q0, t0=0.0):
        return NO_STATE.pack(self.n)

    def evaluate(self, t) -> np.ndarray:
        """(3, n) reference at time ``t`` (Python convenience, same kernel)."""
        out = np.zeros((3, self.n))
        sine_reference(self.params(), float(t), out)
        return out

    def describe(self):
        d = super().describe()
        d.update(offset=self.offset.tolist(), amplitude=self.amplitude.tolist(),
                 frequency=self.frequency.tolist(), phase=self.phase.tolist())
        return d

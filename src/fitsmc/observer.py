"""Observer block of Fig. 2: joint-velocity estimation from measured positions (Section III-A).

Implementations (all per joint, all fed only the measured position unless they say otherwise):

* :class:`RED` - the paper's variable-gain robust exact differentiator, Eqs. 15-18, with the
  Eq. 19 slip fixed (the *velocity* estimate drives the position estimate, as in Eqs. 20-22);
* :class:`Levant` - the fixed-gain Levant (super-twisting) differentiator, k1 = 1.5 L^1/2,
  k2 = 1.1 L (Levant, "Higher-order sliding modes, differentiation and output-feedback
  control", Int. J. Control 76(9-10), 2003);
* :class:`BackwardDifference` - the "without RED" reading: (q_k - q_{k-1}) / Ts with an optional
  first-order low-pass;
* :class:`TrueState` - passes the plant's true position and velocity (reads plant truth; the
  report flags it).

Paper symbols -> names: r_1 -> ``q``, r_hat_1 -> ``x1`` (q_hat), r_hat_2 -> ``x2`` (qd_hat),
psi_1 -> ``psi``; chi_i (written delta_i in Eqs. 19-22) -> ``offset``, epsilon_i -> ``eps``,
beta_i -> ``beta``, V(t, r) -> ``accel_bound`` (+ ``accel_bound_velocity`` |qd_hat| for a
state-dependent bound); gamma_1, gamma_2 -> :func:`red_gains`.

Structure (Eqs. 15-16): ``psi = x1 - q``, ``dx1 = -k1 |psi|^1/2 sign(psi) + x2``,
``dx2 = -k2 sign(psi)`` with ``k1 = gamma_1`` and ``k2 = gamma_2 / 2``.

Discretisations (``method``):

* ``"euler"`` - explicit (forward) Euler at the sample period, a Simulink Forward-Euler
  discrete integrator: the estimate at sample k uses measurements up to k-1.  It chatters
  with amplitude ~ k2 Ts in the velocity estimate.
* ``"implicit"`` - implicit (backward) Euler with the set-valued sign, solved in closed form
  per sample (Brogliato, Polyakov & Efimov, "The implicit discretization of the super-twisting
  sliding-mode control algorithm", IEEE TAC 65(8), 2020; compared for differentiators by
  Mojallizadeh, Brogliato & Acary, Int. J. Robust Nonlinear Control, 2021).  Writing
  ``w = x1_k - q_{k+1} + Ts x2_k``, the new error ``psi`` solves
  ``psi + Ts k1 |psi|^1/2 sign psi + Ts^2 k2 sign psi = w``: if ``|w| <= Ts^2 k2`` then
  ``psi = 0`` and ``sign psi = w / (Ts^2 k2)``, else ``|psi|^1/2`` is the positive root of
  ``r^2 + Ts k1 r + Ts^2 k2 - |w| = 0``.  No chattering at any Ts; exact for constant signals.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import component, kernel
from .blocks import OBSERVER_SIG, OBS_Q, OBS_QD, TRUTH_Q, TRUTH_QD, Block, per_joint, register
from .layout import Layout, row
from .config.observer import BackwardDifferenceConfig, LevantConfig, REDConfig, TrueStateConfig

METHODS = {"euler": 0, "implicit": 1}


#: largest RED gain (Eqs. 17-18) accepted (= fitsmc.config.MAX_RED_GAIN)
RED_GAIN_MAX = 1e12


def red_gains(offset, eps, beta, accel_bound):
    """RED gains (gamma_1, gamma_2) of Eqs. 17-18.

    ``gamma_1 = chi + (1/beta) [V^2 / (2 eps) + 2 eps (beta + 4 eps^2) + 4 eps V]`` and
    ``gamma_2 = 2 eps gamma_1 + beta + 4 eps^2``, elementwise.

    Notes
    -----
    Eq. 17 is implemented verbatim.  It resembles, but is not a special case of, the
    variable-gain super-twisting gains of Gonzalez, Moreno & Fridman (IEEE TAC 2012); see
    docs/paper-notes.md.
    """
    chi = np.asarray(offset, dtype=float)
    e = np.asarray(eps, dtype=float)
    b = np.asarray(beta, dtype=float)
    V = np.asarray(accel_bound, dtype=float)
    g1 = chi + (V * V / (2.0 * e) + 2.0 * e * (b + 4.0 * e * e) + 4.0 * e * V) / b
    g2 = 2.0 * e * g1 + b + 4.0 * e * e
    return g1, g2


@kernel(refcount=False)
def _red_gain_scalar(chi, e, b, V):
    g1 = chi + (V * V / (2.0 * e) + 2.0 * e * (b + 4.0 * e * e) + 4.0 * e * V) / b
    g2 = 2.0 * e * g1 + b + 4.0 * e * e
    return g1, g2


@kernel(refcount=False)
def sta_update(x1, x2, q, k1, k2, h, method):
    """One super-twisting differentiator update over ``h`` seconds; returns (x1, x2).

    ``method`` 0 = explicit Euler (``q`` is the previous sample), 1 = implicit Euler (``q`` is
    the new sample).  See the module docstring for both schemes.
    """
    if h <= 0.0:
        return x1, x2
    if method == 0:
        psi = x1 - q
        sg = 1.0 if psi > 0.0 else (-1.0 if psi < 0.0 else 0.0)
        nx1 = x1 + h * (-k1 * math.sqrt(abs(psi)) * sg + x2)
        nx2 = x2 - h * k2 * sg
        return nx1, nx2
    w = x1 - q + h * x2
    thr = h * h * k2
    aw = abs(w)
    if aw <= thr:
        # psi = 0: the sign takes the value that makes the inclusion hold
        sg = w / thr if thr > 0.0 else 0.0
        return q, x2 - h * k2 * sg
    sw = 1.0 if w > 0.0 else -1.0
    a = h * k1
    r = 0.5 * (-a + math.sqrt(a * a + 4.0 * (aw - thr)))
    psi = sw * r * r
    return q + psi, x2 - h * k2 * sw


RED_PARAMS = Layout("observer 'red' params", scalars=("method",),
                    rows=("offset", "eps", "beta", "accel_bound", "accel_bound_velocity"))
LEVANT_PARAMS = Layout("observer 'levant' params", scalars=("method",), rows=("lipschitz",))
#: state of both super-twisting observers: q_prev (the previous measurement), x1 = q_hat, x2 = qd_hat
STA_STATE = Layout("observer (super-twisting) state", scalars=("t_prev", "started"), rows=("q_prev", "x1", "x2"))


@kernel(refcount=False)
def _sta_observer(p, st, t, q_meas, est, levant):
    """Common step of RED (levant = 0, params :data:`RED_PARAMS`) and Levant (levant = 1,
    :data:`LEVANT_PARAMS`) differentiators; state :data:`STA_STATE`.

    RED: V = accel_bound + accel_bound_velocity |x2| in Eqs. 17-18; Levant: k1 = 1.5 L^1/2,
    k2 = 1.1 L with L = lipschitz.
    """
    n = est.shape[1]
    method = int(p[LEVANT_PARAMS.method]) if levant == 1 else int(p[RED_PARAMS.method])
    started = st[STA_STATE.started] != 0.0
    h = t - st[STA_STATE.t_prev] if started else 0.0
    q_prev = row(st, STA_STATE.q_prev, n)
    x1s = row(st, STA_STATE.x1, n)
    x2s = row(st, STA_STATE.x2, n)
    # views of both layouts: only those of the running observer (levant) are read
    lipschitz = row(p, LEVANT_PARAMS.lipschitz, n)
    chi = row(p, RED_PARAMS.offset, n)
    eps = row(p, RED_PARAMS.eps, n)
    beta = row(p, RED_PARAMS.beta, n)
    v0 = row(p, RED_PARAMS.accel_bound, n)
    v1 = row(p, RED_PARAMS.accel_bound_velocity, n)
    for i in range(n):
        x1 = x1s[i]
        x2 = x2s[i]
        if levant == 1:
            L = lipschitz[i]
            k1 = 1.5 * math.sqrt(L)
            k2 = 1.1 * L
        else:
            V = v0[i] + v1[i] * abs(x2)
            g1, g2 = _red_gain_scalar(chi[i], eps[i], beta[i], V)
            k1 = g1
            k2 = 0.5 * g2
        if not started:
            x1 = q_meas[i]
            x2 = 0.0
        else:
            qin = q_prev[i] if method == 0 else q_meas[i]
            x1, x2 = sta_update(x1, x2, qin, k1, k2, h, method)
        q_prev[i] = q_meas[i]
        x1s[i] = x1
        x2s[i] = x2
        est[OBS_Q, i] = x1
        est[OBS_QD, i] = x2
        if not (abs(x2) < 1e12):
            return 1
    st[STA_STATE.t_prev] = t
    st[STA_STATE.started] = 1.0
    return 0


@kernel(refcount=False)
def red_step(p, st, t, q_meas, truth, est):
    """RED block step (``OBSERVER_SIG``)."""
    return _sta_observer(p, st, t, q_meas, est, 0)


@kernel(refcount=False)
def levant_step(p, st, t, q_meas, truth, est):
    """Levant block step (``OBSERVER_SIG``)."""
    return _sta_observer(p, st, t, q_meas, est, 1)


@component(OBSERVER_SIG)
def _red_c(p, st, t, q_meas, truth, est):
    # the working kernel itself, not the block-signature wrapper: each compiled level links and
    # re-optimises everything below it (measured with numba's compile events, issue 14)
    return _sta_observer(p, st, t, q_meas, est, 0)


@component(OBSERVER_SIG)
def _levant_c(p, st, t, q_meas, truth, est):
    return _sta_observer(p, st, t, q_meas, est, 1)


BD_PARAMS = Layout("observer 'backward_difference' params", scalars=("filter_time_constant",))
BD_STATE = Layout("observer 'backward_difference' state", scalars=("t_prev", "started"), rows=("q_prev", "y"))


@kernel(refcount=False)
def backward_difference(p, st, t, q_meas, est):
    """``v_k = (q_k - q_{k-1}) / Ts``, then ``y_k = y_{k-1} + Ts/(tau + Ts) (v_k - y_{k-1})``.

    Layouts :data:`BD_PARAMS` (tau = filter_time_constant, 0: no filter) and :data:`BD_STATE`.
    The first sample gives velocity 0.
    """
    n = est.shape[1]
    tau = p[BD_PARAMS.filter_time_constant]
    started = st[BD_STATE.started] != 0.0
    h = t - st[BD_STATE.t_prev] if started else 0.0
    q_prev = row(st, BD_STATE.q_prev, n)
    ys = row(st, BD_STATE.y, n)
    for i in range(n):
        if started and h > 0.0:
            v = (q_meas[i] - q_prev[i]) / h
            y = ys[i]
            y = y + h / (tau + h) * (v - y)
        else:
            y = ys[i] if started else 0.0
        q_prev[i] = q_meas[i]
        ys[i] = y
        est[OBS_Q, i] = q_meas[i]
        est[OBS_QD, i] = y
    st[BD_STATE.t_prev] = t
    st[BD_STATE.started] = 1.0
    return 0


@kernel(refcount=False)
def backward_difference_step(p, st, t, q_meas, truth, est):
    """Backward-difference block step (``OBSERVER_SIG``)."""
    return backward_difference(p, st, t, q_meas, est)


@component(OBSERVER_SIG)
def _bd_c(p, st, t, q_meas, truth, est):
    return backward_difference(p, st, t, q_meas, est)


@kernel(refcount=False)
def true_state_step(p, st, t, q_meas, truth, est):
    """True-state block step (``OBSERVER_SIG``): copies the plant's q, qd."""
    n = est.shape[1]
    for i in range(n):
        est[OBS_Q, i] = truth[TRUTH_Q, i]
        est[OBS_QD, i] = truth[TRUTH_QD, i]
    return 0


_true_c = component(OBSERVER_SIG)(true_state_step)


# ============================================================================ Python blocks
def _joint_count(n) -> int:
    # int(2.5) or int(True) would silently build a block of the wrong size
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"observer n (number of joints) must be an integer >= 1, got {n!r}")
    return int(n)


_per_joint = per_joint


def _method(m):
    if not isinstance(m, str) or m not in METHODS:
        raise ValueError(f"observer.method must be one of {sorted(METHODS)}, got {m!r}")
    return METHODS[m]


@register("observer", "red", REDConfig)
class RED(Block):
    """Variable-gain robust exact differentiator (Eqs. 15-18, Eq. 19 slip fixed).

    Parameters
    ----------
    n : int
    offset, eps, beta : float or (n,)
        chi_i (> 0; written delta_i in Eqs. 19-22), epsilon_i (> 0), beta_i (> 0).
    accel_bound : float or (n,)
        V: bound on |qdd| of the measured signal [rad/s^2] (>= 0).
    accel_bound_velocity : float or (n,)
        Optional state dependence V = accel_bound + accel_bound_velocity |qd_hat| [1/s].
    method : {"implicit", "euler"}
    """

    kind = "observer"
    name = "red"
    step = _red_c
    kernel = staticmethod(red_step)
    PARAMS = RED_PARAMS
    STATE = STA_STATE

    def __init__(self, n, offset=1.0, eps=10.0, beta=1000.0, accel_bound=100.0,
                 accel_bound_velocity=0.0, method="implicit"):
        self.n = _joint_count(n)
        # ranges of fitsmc.config.REDConfig: they keep the Eq. 17-18 gains finite
        self.offset = _per_joint("observer.offset", offset, self.n, lo=0.0, hi=1e6)
        self.eps = _per_joint("observer.eps", eps, self.n, lo=0.0, hi=1e3)
        self.beta = _per_joint("observer.beta", beta, self.n, lo=0.0, hi=1e9)
        self.accel_bound = _per_joint("observer.accel_bound", accel_bound, self.n, lo=0.0, lo_open=False, hi=1e8)
        self.accel_bound_velocity = _per_joint("observer.accel_bound_velocity", accel_bound_velocity, self.n, lo=0.0,
                                               lo_open=False, hi=1e4)
        g1, g2 = red_gains(self.offset, self.eps, self.beta, self.accel_bound)
        if not np.all(np.maximum(g1, g2) <= RED_GAIN_MAX):
            raise ValueError(f"observer: the Eq. 17-18 gains gamma_1 = {g1.tolist()}, gamma_2 = {g2.tolist()} exceed "
                             f"{RED_GAIN_MAX:g}; lower observer.eps or observer.accel_bound, or raise observer.beta")
        self.method = method
        self._m = _method(method)

    @property
    def gains(self):
        """(gamma_1, gamma_2) at V = accel_bound (Eqs. 17-18)."""
        return red_gains(self.offset, self.eps, self.beta, self.accel_bound)

    def params(self):
        return RED_PARAMS.pack(self.n, method=self._m, offset=self.offset, eps=self.eps, beta=self.beta,
                               accel_bound=self.accel_bound, accel_bound_velocity=self.accel_bound_velocity)

    def initial_state(self, q0, t0=0.0):
        return STA_STATE.pack(self.n, fill=0.0)

    def describe(self):
        g1, g2 = self.gains
        d = super().describe()
        d.update(method=self.method, offset=self.offset.tolist(), eps=self.eps.tolist(),
                 beta=self.beta.tolist(), accel_bound=self.accel_bound.tolist(),
                 accel_bound_velocity=self.accel_bound_velocity.tolist(),
                 gamma1=g1.tolist(), gamma2=g2.tolist())
        return d


@register("observer", "levant", LevantConfig)
class Levant(Block):
    """Fixed-gain Levant differentiator, k1 = 1.5 L^1/2, k2 = 1.1 L (Levant 2003).

    ``lipschitz`` L bounds |qdd| [rad/s^2].
    """

    kind = "observer"
    name = "levant"
    step = _levant_c
    kernel = staticmethod(levant_step)
    PARAMS = LEVANT_PARAMS
    STATE = STA_STATE

    def __init__(self, n, lipschitz=500.0, method="implicit"):
        self.n = _joint_count(n)
        self.lipschitz = _per_joint("observer.lipschitz", lipschitz, self.n, lo=0.0, hi=1e8)
        self.method = method
        self._m = _method(method)

    def params(self):
        return LEVANT_PARAMS.pack(self.n, method=self._m, lipschitz=self.lipschitz)

    def initial_state(self, q0, t0=0.0):
        return STA_STATE.pack(self.n, fill=0.0)

    def describe(self):
        d = super().describe()
        d.update(method=self.method, lipschitz=self.lipschitz.tolist())
        return d


@register("observer", "backward_difference", BackwardDifferenceConfig)
class BackwardDifference(Block):
    """Differenced encoder position, optionally low-pass filtered (the "without RED" reading).

    ``filter_time_constant`` tau [s] >= 0; 0 = raw difference.
    """

    kind = "observer"
    name = "backward_difference"
    step = _bd_c
    kernel = staticmethod(backward_difference_step)
    PARAMS = BD_PARAMS
    STATE = BD_STATE

    def __init__(self, n, filter_time_constant=0.0):
        self.n = _joint_count(n)
        tau = filter_time_constant
        if isinstance(tau, bool) or not isinstance(tau, (int, float, np.integer, np.floating)) or not math.isfinite(tau) or not 0 <= tau <= 10.0:
            # a filter slower than 10 s passes no motion of a servo task
            raise ValueError(f"observer.filter_time_constant must be a finite time in [0, 10] s, got {filter_time_constant!r}")
        self.filter_time_constant = float(tau)

    def params(self):
        return BD_PARAMS.pack(self.n, filter_time_constant=self.filter_time_constant)

    def initial_state(self, q0, t0=0.0):
        return BD_STATE.pack(self.n, fill=0.0)

    def describe(self):
        d = super().describe()
        d.update(filter_time_constant=self.filter_time_constant)
        return d


@register("observer", "true_state", TrueStateConfig)
class TrueState(Block):
    """Passes the plant's true q and qd (an oracle: the controller then has exact velocity)."""

    kind = "observer"
    name = "true_state"
    step = _true_c
    kernel = staticmethod(true_state_step)
    reads_truth = True
    truth_rows = 2        # q, qd
    PARAMS = Layout("observer 'true_state' params")
    STATE = Layout("observer 'true_state' state")

    def __init__(self, n):
        self.n = _joint_count(n)

    def params(self):
        return self.PARAMS.pack(self.n)

    def initial_state(self, q0, t0=0.0):
        return self.STATE.pack(self.n)

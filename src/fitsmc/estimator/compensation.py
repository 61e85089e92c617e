"""Estimator blocks of Fig. 2: friction-torque estimates T_F_hat for the controller.

* :class:`NoCompensation` - T_F_hat = 0;
* :class:`IdealCompensation` - T_F_hat = the plant's instantaneous LuGre torque (an upper
  bound; reads plant truth, flagged in every report);
* :class:`LuGreObserver` - model-based: a nominal LuGre copy driven by the observer's velocity,
  T_F_hat = sigma0 z_hat + sigma1 dz_hat + sigma2 qd_hat;
* :class:`NNCompensation` - the paper's 3-10-1 FFNN per joint (Eq. 23) with the online
  output-weight adaptation of Eq. 56, sign corrected (docs/paper-notes.md):
  ``dQ/dt = -zeta1 (P w + leakage (Q - Q0))``, ``w`` = the controller's feedback (M^-1 s).
  Inputs ``"observer"`` (default): [z_hat, dz_hat, qd_hat] from the nominal LuGre copy;
  ``"paper"``: [z, dz, qd_hat] with z, dz read from the plant, as the paper did (z is not
  measurable; the report flags it).

The nominal LuGre copy advances ``z_hat`` exactly over the sample period with the previous
velocity estimate held (the same exact update as the plant, :func:`fitsmc.friction.lugre_step`).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import component, kernel
from ..blocks import ESTIMATOR_SIG, OBS_QD, TRUTH_TF, TRUTH_Z, TRUTH_ZDOT, Block, register
from ..layout import Layout, blob, part, row
from ..friction import LuGre, LuGreModel, _phi12, bristle_rate_g, stribeck
from ..config.estimator import IdealEstimatorConfig, LuGreObserverConfig, NNEstimatorConfig, NoEstimatorConfig
from . import nn as _nn

MODES = {"paper": 0, "observer": 1}


@kernel(refcount=False)
def none_step(p, st, t, q_meas, est, fb, truth, tf_hat):
    """No compensation (``ESTIMATOR_SIG``)."""
    for i in range(tf_hat.shape[0]):
        tf_hat[i] = 0.0
    return 0


_none_c = component(ESTIMATOR_SIG)(none_step)


@kernel(refcount=False)
def ideal_step(p, st, t, q_meas, est, fb, truth, tf_hat):
    """Ideal compensation (``ESTIMATOR_SIG``): the plant's friction torque."""
    for i in range(tf_hat.shape[0]):
        tf_hat[i] = truth[TRUTH_TF, i]
    return 0


_ideal_c = component(ESTIMATOR_SIG)(ideal_step)


#: the nominal LuGre copy's per-joint rows (fields of :class:`fitsmc.friction.LuGreModel`)
LUGRE_ROWS = ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck", "exponent", "enabled")

LUGRE_PARAMS = Layout("estimator 'lugre_observer' params", rows=LUGRE_ROWS)
#: ``g_prev`` is g(v_prev) (Eq. 9), computed for dz/dt at the previous update and reused by the
#: bristle update of this one (:func:`_lugre_copy`)
LUGRE_STATE = Layout("estimator 'lugre_observer' state", scalars=("t_prev", "started"),
                     rows=("z_hat", "v_prev", "g_prev"))
#: ``inputs`` 0 = paper (z, dz from the plant), 1 = observer; ``nets`` holds one packed net
#: (:meth:`FrictionNN.pack`, ``net_size`` values) per joint
NN_PARAMS = Layout("estimator 'nn' params", scalars=("inputs", "adapt_rate", "leakage", "net_size", "hidden_units"),
                   rows=LUGRE_ROWS, blobs=("nets",))
#: ``c`` and ``Q`` (hidden_units per joint) are the adapted output layer, ``c0`` and ``Q0`` the
#: offline one, ``hidden_prev`` the previous hidden-layer output P (Eq. 23), ``features`` the
#: net input (3)
NN_STATE = Layout("estimator 'nn' state", scalars=("t_prev", "started"), rows=("z_hat", "v_prev", "g_prev", "c", "c0"),
                  blobs=("features", "Q", "Q0", "hidden_prev"))


@kernel(inline="always")
def _lugre_rows(p, layout, n):
    """The :class:`LuGreModel` of views of the :data:`LUGRE_ROWS` of ``p`` (in ``layout``)."""
    return LuGreModel(row(p, layout.sigma0, n), row(p, layout.sigma1, n), row(p, layout.sigma2, n),
                      row(p, layout.tau_coulomb, n), row(p, layout.tau_static, n),
                      row(p, layout.omega_stribeck, n), row(p, layout.exponent, n), row(p, layout.enabled, n))


def _lugre_values(f: LuGre) -> dict:
    return {name: getattr(f, name) for name in LUGRE_ROWS}


@kernel(forceinline=True, refcount=False)
def _lugre_copy(m, i, z_hat, v_prev, g_prev, started, v, h):
    """One update of joint ``i``'s nominal LuGre copy: ``z_hat`` advanced exactly over ``h`` with
    the previous velocity held (Eq. 6 as :func:`fitsmc.friction.lugre_step`), then dz/dt at the
    new velocity ``v`` (Eq. 6); returns ``(z, dz/dt)`` and keeps ``v`` and g(v) for the next update.

    g(v_prev) is the g(v) of the previous update's dz/dt (``g_prev``), not computed again: one
    ``exp`` per joint and update fewer, the same numbers bit for bit (measured, the paper run's
    estimator update: 378 -> 338 ns; the paper run 0.982 of its time, ``benchmarks/ab_trees.py``)."""
    g = stribeck(m, i, v)
    gp = g_prev[i] if started else g
    vp = v_prev[i] if started else v
    z = z_hat[i]
    if m.enabled[i] != 0.0:
        a = m.sigma0[i] * abs(vp) / gp
        if h > 0.0:
            phi1, _ = _phi12(a * h)
            z = z + (vp - a * z) * h * phi1
    zd = bristle_rate_g(m, i, v, z, g)
    z_hat[i] = z
    v_prev[i] = v
    g_prev[i] = g
    return z, zd


@kernel(refcount=False)
def lugre_observer_step(p, st, t, est, tf_hat):
    """LuGre-observer update (layouts :data:`LUGRE_PARAMS`, :data:`LUGRE_STATE`)."""
    n = tf_hat.shape[0]
    m = _lugre_rows(p, LUGRE_PARAMS, n)
    started = st[LUGRE_STATE.started] != 0.0
    h = t - st[LUGRE_STATE.t_prev] if started else 0.0
    z_hat = row(st, LUGRE_STATE.z_hat, n)
    v_prev = row(st, LUGRE_STATE.v_prev, n)
    g_prev = row(st, LUGRE_STATE.g_prev, n)
    for i in range(n):
        v = est[OBS_QD, i]
        z, zd = _lugre_copy(m, i, z_hat, v_prev, g_prev, started, v, h)
        tf_hat[i] = (m.sigma0[i] * z + m.sigma1[i] * zd + m.sigma2[i] * v) * m.enabled[i]
    st[LUGRE_STATE.t_prev] = t
    st[LUGRE_STATE.started] = 1.0
    return 0


@kernel(refcount=False)
def lugre_observer_block_step(p, st, t, q_meas, est, fb, truth, tf_hat):
    """LuGre-observer block step (``ESTIMATOR_SIG``)."""
    return lugre_observer_step(p, st, t, est, tf_hat)


@component(ESTIMATOR_SIG)
def _lugre_obs_c(p, st, t, q_meas, est, fb, truth, tf_hat):
    # the working kernel itself, not the block-signature wrapper: each compiled level links and
    # re-optimises everything below it (measured with numba's compile events, issue 14)
    return lugre_observer_step(p, st, t, est, tf_hat)


@kernel(refcount=False)
def nn_block_step(p, st, t, q_meas, est, fb, truth, tf_hat):
    """FFNN friction estimate with online output-layer adaptation (``ESTIMATOR_SIG``; the
    measured angles ``q_meas`` are not read).

    Layouts :data:`NN_PARAMS`, :data:`NN_STATE`.  The block's cfunc is compiled from this very
    function (one compiled level, see :class:`fitsmc._jit.LazyComponent`).  Every joint's
    observer state advances before the outputs are formed, so a non-finite estimate (code 1)
    leaves the later joints' states advanced too (the run stops there either way).
    """
    n = tf_hat.shape[0]
    mode = int(p[NN_PARAMS.inputs])
    zeta = p[NN_PARAMS.adapt_rate]
    leak = p[NN_PARAMS.leakage]
    net_len = int(p[NN_PARAMS.net_size])
    H = int(p[NN_PARAMS.hidden_units])
    m = _lugre_rows(p, NN_PARAMS, n)
    nets = blob(p, NN_PARAMS.nets)
    started = st[NN_STATE.started] != 0.0
    h = t - st[NN_STATE.t_prev] if started else 0.0
    z_hat = row(st, NN_STATE.z_hat, n)
    v_prev = row(st, NN_STATE.v_prev, n)
    g_prev = row(st, NN_STATE.g_prev, n)
    c = row(st, NN_STATE.c, n)
    c0 = row(st, NN_STATE.c0, n)
    x = blob(st, NN_STATE.features)
    Qs = blob(st, NN_STATE.Q)
    Q0s = blob(st, NN_STATE.Q0)
    hidden_prev = blob(st, NN_STATE.hidden_prev)
    adapt = started and zeta > 0.0 and h > 0.0
    hz = h * zeta          # the step of Eq. 56, as (h zeta) (...) was evaluated inline
    for i in range(n):
        net = part(nets, i, net_len)
        Q = part(Qs, i, H)
        Q0 = part(Q0s, i, H)
        hid = part(hidden_prev, i, H)     # P of Eq. 23 (hidden-layer output) of the previous update
        # Eq. 56 (sign corrected) by forward Euler with the previous P and feedback w
        if adapt:
            w = fb[i]
            for j in range(H):
                Q[j] -= hz * (hid[j] * w + leak * (Q[j] - Q0[j]))
            c[i] -= hz * (w + leak * (c[i] - c0[i]))
        v = est[OBS_QD, i]
        if mode == 0:
            z = truth[TRUTH_Z, i]
            zd = truth[TRUTH_ZDOT, i]
            v_prev[i] = v
        else:
            z, zd = _lugre_copy(m, i, z_hat, v_prev, g_prev, started, v, h)
        x[0] = z
        x[1] = zd
        x[2] = v
        _nn.nn_preactivation_packed(net, x, hid)
    # Eq. 23's activation of every joint's hidden layer in one vectorised loop (the numbers of
    # nn_forward_with_weights joint by joint, bit for bit; forward's module docstring)
    _nn.tansig_layer(hidden_prev)
    for i in range(n):
        val = _nn.nn_output(part(Qs, i, H), c[i], part(hidden_prev, i, H))
        tf_hat[i] = val * m.enabled[i]
        if not (abs(val) < 1e12):
            return 1
    st[NN_STATE.t_prev] = t
    st[NN_STATE.started] = 1.0
    return 0


@kernel(refcount=False)
def nn_step(p, st, t, est, fb, truth, tf_hat):
    """:func:`nn_block_step` without the measured angles it does not read."""
    return nn_block_step(p, st, t, est[0], est, fb, truth, tf_hat)


_nn_c = component(ESTIMATOR_SIG)(nn_block_step)


# ============================================================================ Python blocks
class _Simple(Block):
    kind = "estimator"

    def __init__(self, n):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"estimator n (number of joints) must be an integer >= 1, got {n!r}")
        self.n = int(n)

    PARAMS = Layout("estimator params (none)")
    STATE = Layout("estimator state (none)")

    def params(self):
        return self.PARAMS.pack(self.n)

    def initial_state(self, q0, t0=0.0):
        return self.STATE.pack(self.n)


@register("estimator", "none", NoEstimatorConfig)
class NoCompensation(_Simple):
    """No friction compensation (T_F_hat = 0)."""

    name = "none"
    step = _none_c
    kernel = staticmethod(none_step)


@register("estimator", "ideal", IdealEstimatorConfig)
class IdealCompensation(_Simple):
    """T_F_hat = the plant's true instantaneous friction torque (upper bound; reads truth)."""

    name = "ideal"
    step = _ideal_c
    kernel = staticmethod(ideal_step)
    reads_truth = True


@register("estimator", "lugre_observer", LuGreObserverConfig)
class LuGreObserver(Block):
    """Model-based compensation from a nominal LuGre copy driven by the velocity estimate."""

    kind = "estimator"
    name = "lugre_observer"
    step = _lugre_obs_c
    kernel = staticmethod(lugre_observer_block_step)
    PARAMS = LUGRE_PARAMS
    STATE = LUGRE_STATE

    def __init__(self, nominal_friction: LuGre):
        if not isinstance(nominal_friction, LuGre):
            raise TypeError(f"estimator nominal friction must be a LuGre, got {type(nominal_friction).__name__}")
        self.friction = nominal_friction
        self.n = nominal_friction.n

    def params(self):
        return LUGRE_PARAMS.pack(self.n, **_lugre_values(self.friction))

    def initial_state(self, q0, t0=0.0):
        return LUGRE_STATE.pack(self.n, fill=0.0)


@register("estimator", "nn", NNEstimatorConfig)
class NNCompensation(Block):
    """The paper's FFNN friction estimator (Eq. 23) with online adaptation (Eq. 56 corrected).

    Parameters
    ----------
    nets : list of FrictionNN
        One fitted net per joint (the same object may repeat).
    nominal_friction : LuGre
        The LuGre copy used for the ``"observer"`` inputs (and the joints' enabled flags).
    inputs : {"observer", "paper"}
    adapt_rate : float
        zeta1 >= 0 (0 = frozen offline net).
    leakage : float
        sigma >= 0 of the leakage term pulling Q back to the offline weights [1/s per zeta].
    """

    kind = "estimator"
    name = "nn"
    step = _nn_c
    kernel = staticmethod(nn_block_step)
    PARAMS = NN_PARAMS
    STATE = NN_STATE

    def __init__(self, nets, nominal_friction: LuGre, inputs="observer", adapt_rate=0.0, leakage=0.0):
        if not isinstance(nominal_friction, LuGre):
            raise TypeError(f"estimator nominal friction must be a LuGre, got {type(nominal_friction).__name__}")
        self.n = nominal_friction.n
        if not isinstance(nets, (list, tuple)):
            raise TypeError(f"estimator nets must be a list of {self.n} FrictionNN (one per joint), got {type(nets).__name__}")
        nets = list(nets)
        if len(nets) != self.n:
            raise ValueError(f"estimator needs one net per joint ({self.n}), got {len(nets)}")
        for j, net in enumerate(nets):
            if not isinstance(net, _nn.FrictionNN):
                raise TypeError(f"estimator nets[{j}] must be a fitted FrictionNN, got {type(net).__name__}")
        packed = [np.asarray(net.pack(), dtype=float) for net in nets]
        if len({p.size for p in packed}) != 1:
            raise ValueError("all nets must have the same size (hidden_units)")
        if not isinstance(inputs, str) or inputs not in MODES:
            raise ValueError(f"estimator.inputs must be one of {sorted(MODES)}, got {inputs!r}")
        for name, val in (("estimator.adapt_rate", adapt_rate), ("estimator.leakage", leakage)):
            # range of fitsmc.config.NNEstimatorConfig: beyond 1e3 the forward-Euler update of
            # Eq. 56 is unstable at any control period for unit-size features
            if isinstance(val, bool) or not (isinstance(val, (int, float, np.integer, np.floating)) and math.isfinite(val) and 0 <= val <= 1e3):
                raise ValueError(f"{name} must be a finite number in [0, 1000], got {val!r}")
        self.nets = nets
        self.packed = packed
        self.friction = nominal_friction
        self.inputs = inputs
        self.adapt_rate = float(adapt_rate)
        self.leakage = float(leakage)
        self.reads_truth = inputs == "paper"
        # the paper's inputs are the plant's z and dz/dt (truth rows 2 and 3)
        self.truth_rows = TRUTH_ZDOT + 1 if self.reads_truth else 1
        self.H = int(packed[0][0])

    def params(self):
        return NN_PARAMS.pack(self.n, inputs=MODES[self.inputs], adapt_rate=self.adapt_rate, leakage=self.leakage,
                              net_size=self.packed[0].size, hidden_units=self.H, **_lugre_values(self.friction),
                              nets=np.concatenate(self.packed))

    def initial_state(self, q0, t0=0.0):
        Q0 = np.concatenate([_nn.packed_output_layer(p)[0] for p in self.packed])
        c0 = np.array([_nn.packed_output_layer(p)[1] for p in self.packed])
        return NN_STATE.pack(self.n, fill=0.0, c=c0, c0=c0, features=np.zeros(3), Q=Q0, Q0=Q0,
                             hidden_prev=np.zeros(self.n * self.H))

    def describe(self):
        d = super().describe()
        d.update(inputs=self.inputs, adapt_rate=self.adapt_rate, leakage=self.leakage,
                 hidden_units=self.H, reads_truth=self.reads_truth)
        return d

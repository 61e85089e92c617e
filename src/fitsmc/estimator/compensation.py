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
from ..blocks import ESTIMATOR_SIG, Block, register
from ..config.estimator import IdealEstimatorConfig, LuGreObserverConfig, NNEstimatorConfig, NoEstimatorConfig
from ..friction import LuGre, LuGreModel, _phi12, stribeck
from . import nn as _nn

MODES = {"paper": 0, "observer": 1}


@kernel(refcount=False)
def none_step(p, s, t, q_meas, est, fb, truth, tf_hat):
    """No compensation (``ESTIMATOR_SIG``)."""
    for i in range(tf_hat.shape[0]):
        tf_hat[i] = 0.0
    return 0


@component(ESTIMATOR_SIG)
def _none_c(p, s, t, q_meas, est, fb, truth, tf_hat):
    return none_step(p, s, t, q_meas, est, fb, truth, tf_hat)


@kernel(refcount=False)
def ideal_step(p, s, t, q_meas, est, fb, truth, tf_hat):
    """Ideal compensation (``ESTIMATOR_SIG``): the plant's friction torque."""
    for i in range(tf_hat.shape[0]):
        tf_hat[i] = truth[4, i]
    return 0


@component(ESTIMATOR_SIG)
def _ideal_c(p, s, t, q_meas, est, fb, truth, tf_hat):
    return ideal_step(p, s, t, q_meas, est, fb, truth, tf_hat)


@kernel(inline="always")
def _unpack_lugre(p, off, n):
    """LuGreModel views of ``7 n`` values from ``p[off]`` (enabled rows = the 7th block)."""
    m = LuGreModel(p[off:off + n], p[off + n:off + 2 * n], p[off + 2 * n:off + 3 * n],
                   p[off + 3 * n:off + 4 * n], p[off + 4 * n:off + 5 * n], p[off + 5 * n:off + 6 * n],
                   p[off + 6 * n:off + 7 * n], p[off + 7 * n:off + 8 * n])
    return m, off + 8 * n


def _pack_lugre(f: LuGre) -> np.ndarray:
    return np.concatenate([f.sigma0, f.sigma1, f.sigma2, f.tau_coulomb, f.tau_static,
                           f.omega_stribeck, f.exponent, f.enabled])


@kernel(refcount=False)
def _advance_zhat(m, i, z, v, h):
    """Exact bristle update of the nominal copy; returns (z_new, dz at (v, z_new))."""
    if m.enabled[i] == 0.0:
        return z, 0.0
    g = stribeck(m, i, v)
    a = m.sigma0[i] * abs(v) / g
    if h > 0.0:
        phi1, _ = _phi12(a * h)
        z = z + (v - a * z) * h * phi1
    return z, v - a * z


@kernel(refcount=False)
def lugre_observer_step(p, s, t, est, tf_hat):
    """Params ``[n, lugre (8n)]``; state ``[t_prev, started, z_hat (n), v_prev (n)]``."""
    n = int(p[0])
    m, _ = _unpack_lugre(p, 1, n)
    started = s[1] != 0.0
    h = t - s[0] if started else 0.0
    for i in range(n):
        v = est[1, i]
        zp = s[2 + i]
        vp = s[2 + n + i] if started else v
        z, _ = _advance_zhat(m, i, zp, vp, h)
        g = stribeck(m, i, v)
        zd = v - m.sigma0[i] * abs(v) * z / g
        s[2 + i] = z
        s[2 + n + i] = v
        tf_hat[i] = (m.sigma0[i] * z + m.sigma1[i] * zd + m.sigma2[i] * v) * m.enabled[i]
    s[0] = t
    s[1] = 1.0
    return 0


@kernel(refcount=False)
def lugre_observer_block_step(p, s, t, q_meas, est, fb, truth, tf_hat):
    """LuGre-observer block step (``ESTIMATOR_SIG``)."""
    return lugre_observer_step(p, s, t, est, tf_hat)


@component(ESTIMATOR_SIG)
def _lugre_obs_c(p, s, t, q_meas, est, fb, truth, tf_hat):
    return lugre_observer_block_step(p, s, t, q_meas, est, fb, truth, tf_hat)


@kernel(refcount=False)
def nn_step(p, s, t, est, fb, truth, tf_hat):
    """FFNN friction estimate with online output-layer adaptation.

    Params ``[n, mode, zeta, leakage, L, lugre (8n), nets (n * L)]`` (L = packed net length);
    state ``[t_prev, started, z_hat (n), v_prev (n), c (n), x (3), Q (n H), Q0 (n H), c0 (n),
    P_prev (n H)]``.
    """
    n = int(p[0])
    mode = int(p[1])
    zeta = p[2]
    leak = p[3]
    L = int(p[4])
    m, o = _unpack_lugre(p, 5, n)
    H = int(p[o])
    started = s[1] != 0.0
    h = t - s[0] if started else 0.0
    oz = 2
    ov = oz + n
    oc = ov + n
    ox = oc + n
    oQ = ox + 3
    oQ0 = oQ + n * H
    oc0 = oQ0 + n * H
    oP = oc0 + n
    x = s[ox:ox + 3]
    for i in range(n):
        net = p[o + i * L:o + (i + 1) * L]
        Q = s[oQ + i * H:oQ + (i + 1) * H]
        Q0 = s[oQ0 + i * H:oQ0 + (i + 1) * H]
        P = s[oP + i * H:oP + (i + 1) * H]
        # Eq. 56 (sign corrected) by forward Euler with the previous P and feedback w
        if started and zeta > 0.0 and h > 0.0:
            w = fb[i]
            for j in range(H):
                Q[j] -= h * zeta * (P[j] * w + leak * (Q[j] - Q0[j]))
            s[oc + i] -= h * zeta * (w + leak * (s[oc + i] - s[oc0 + i]))
        v = est[1, i]
        if mode == 0:
            z = truth[2, i]
            zd = truth[3, i]
        else:
            zp = s[oz + i]
            vp = s[ov + i] if started else v
            z, _ = _advance_zhat(m, i, zp, vp, h)
            g = stribeck(m, i, v)
            zd = v - m.sigma0[i] * abs(v) * z / g
            s[oz + i] = z
        s[ov + i] = v
        x[0] = z
        x[1] = zd
        x[2] = v
        val = _nn.nn_forward_with_weights(net, x, Q, s[oc + i], P)
        tf_hat[i] = val * m.enabled[i]
        if not (abs(val) < 1e12):
            return 1
    s[0] = t
    s[1] = 1.0
    return 0


@kernel(refcount=False)
def nn_block_step(p, s, t, q_meas, est, fb, truth, tf_hat):
    """FFNN block step (``ESTIMATOR_SIG``)."""
    return nn_step(p, s, t, est, fb, truth, tf_hat)


@component(ESTIMATOR_SIG)
def _nn_c(p, s, t, q_meas, est, fb, truth, tf_hat):
    return nn_block_step(p, s, t, q_meas, est, fb, truth, tf_hat)


# ============================================================================ Python blocks
class _Simple(Block):
    kind = "estimator"

    def __init__(self, n):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"estimator n (number of joints) must be an integer >= 1, got {n!r}")
        self.n = int(n)

    def params(self):
        return np.zeros(1)

    def initial_state(self, q0, t0=0.0):
        return np.zeros(1)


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

    def __init__(self, nominal_friction: LuGre):
        if not isinstance(nominal_friction, LuGre):
            raise TypeError(f"estimator nominal friction must be a LuGre, got {type(nominal_friction).__name__}")
        self.friction = nominal_friction
        self.n = nominal_friction.n

    def params(self):
        return np.concatenate([[self.n], _pack_lugre(self.friction)])

    def initial_state(self, q0, t0=0.0):
        return np.zeros(2 + 2 * self.n)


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
        self.H = int(packed[0][0])

    def params(self):
        L = self.packed[0].size
        return np.concatenate([[self.n, MODES[self.inputs], self.adapt_rate, self.leakage, L],
                               _pack_lugre(self.friction), *self.packed])

    def initial_state(self, q0, t0=0.0):
        n, H = self.n, self.H
        Q0 = np.concatenate([_nn.packed_output_layer(p)[0] for p in self.packed])
        c0 = np.array([_nn.packed_output_layer(p)[1] for p in self.packed])
        return np.concatenate([np.zeros(2 + 2 * n), c0, np.zeros(3), Q0, Q0, c0, np.zeros(n * H)])

    def describe(self):
        d = super().describe()
        d.update(inputs=self.inputs, adapt_rate=self.adapt_rate, leakage=self.leakage,
                 hidden_units=self.H, reads_truth=self.reads_truth)
        return d

"""Fast integral terminal sliding-mode control, FIT-SMC (Section III-C, Eqs. 27-38, corrected).

Paper symbols -> names: e_eta -> ``e`` = q - q_d (Eq. 27, q from the encoder), e_dot ->
``e_dot`` = qd_hat - qd_d (RED estimate), delta_eta -> ``s`` (sliding variable, Eq. 28; the
signal ``s``, ``sv`` in the kernel, whose block state is ``st``), alpha_eta -> ``alpha``
[1/s], beta_eta -> ``beta`` [rad^(1-gamma)/s^2], gamma_eta -> ``exponent`` (0 < gamma < 1),
Upsilon_1 -> ``reaching_linear`` [1/s], Upsilon_2 ->
``reaching_switch`` [rad/s^2] (in N m when the reaching terms are outside M), T_F_hat ->
``tf_hat`` (estimator output).

Law (Eqs. 28, 35-38 with the corrections of docs/paper-notes.md)::

    s     = e_dot + alpha e + beta I,      dI/dt = |e|^gamma sign(e)                  (28)
    v_eq  = qdd_d - alpha e_dot - beta |e|^gamma sign(e)                              (37)
    inside M (default):  tau = M(q)[v_eq - U1 s - U2 sw(s)] + C(q, qd_hat) qd_hat + G(q) + T_F_hat
    outside M (Eq. 38):  tau = M(q) v_eq + C(q, qd_hat) qd_hat + G(q) + T_F_hat - U1 s - U2 sw(s)

with the controller's *nominal* M, C, G.  Inside M and with an exact model, ds/dt =
-U1 s - U2 sw(s) + M^-1 (T_F_hat - T_F), so Eq. 42 holds as written; outside M it holds only
for M = I (Eq. 42 then has M^-1 in front of the reaching terms).  ``sw`` is sign (as printed),
sat(s/phi) or tanh(s/phi) (the paper says its law has "no switch function", Section IV).

Corrections: Eq. 29 prints ``beta |e_dot|^gamma sign(e)``; the exact derivative of Eq. 28 has
``|e|^gamma`` (used here and in Eq. 37).  Eqs. 34 and 37-38 print ``alpha (r_1 - r_dot_d)`` and
``|r_1 - r_dot_d|^gamma``; dimensionally they are ``alpha e_dot`` and ``|e|^gamma``.

Adaptation feedback to the estimator: ``fb = M^-1 s`` (the signal that multiplies the
friction error in ds/dt; ``feedback = "minv_s"``), or ``s`` (the paper's M = I reading).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import component, kernel
from ..arm import dynamics as dyn
from ..blocks import CONTROLLER_SIG, OBS_QD, OTHER_JOINTS, REF_Q, REF_QD, REF_QDD, register
from ..layout import Layout, blob, row
from ..config.controller import FITSMCConfig
from ..config.types import validated
from .base import ModelBasedController

SWITCHES = {"sign": 0, "sat": 1, "tanh": 2}
FEEDBACK = {"none": 0, "s": 1, "minv_s": 2}


@kernel(refcount=False)
def switch_fn(x, phi, kind):
    """sign(x), sat(x/phi) or tanh(x/phi)."""
    if kind == 0:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
    if kind == 1:
        y = x / phi
        return 1.0 if y > 1.0 else (-1.0 if y < -1.0 else y)
    return math.tanh(x / phi)


PARAMS = Layout("controller 'fitsmc' params", scalars=("switch", "reaching_inside_mass", "feedback"),
                rows=("alpha", "beta", "exponent", "reaching_linear", "reaching_switch", "boundary_layer"),
                blobs=("model",))
STATE = Layout("controller 'fitsmc' state", scalars=("t_prev", "started"),
               rows=("integral", "integrand_prev"), blobs=("scratch",))


@kernel(refcount=False)
def fitsmc_step(p, st, t, q_meas, est, ref, tf_hat, tau, fb, sig):
    """One FIT-SMC update (see the module docstring; layouts :data:`PARAMS`, :data:`STATE`).

    ``st`` is the block's state, ``sv`` the sliding variable of Eq. 28 (one joint) and
    ``sliding`` its row of signals; signal rows ``s, e, e_dot, integral``.
    """
    n = tau.shape[0]
    arm, ok = dyn.nominal_model(blob(p, PARAMS.model), n)
    if not ok:
        return OTHER_JOINTS
    sw_kind = int(p[PARAMS.switch])
    inside = p[PARAMS.reaching_inside_mass] != 0.0
    fb_mode = int(p[PARAMS.feedback])
    alpha = row(p, PARAMS.alpha, n)
    beta = row(p, PARAMS.beta, n)
    gam = row(p, PARAMS.exponent, n)
    u1 = row(p, PARAMS.reaching_linear, n)
    u2 = row(p, PARAMS.reaching_switch, n)
    phi = row(p, PARAMS.boundary_layer, n)
    started = st[STATE.started] != 0.0
    h = t - st[STATE.t_prev] if started else 0.0
    integ = row(st, STATE.integral, n)
    gprev = row(st, STATE.integrand_prev, n)
    work, _ = dyn.work_from_buffer(blob(st, STATE.scratch), 0, n)
    sliding = sig[0]
    acc = work.h
    for i in range(n):
        e = q_meas[i] - ref[REF_Q, i]
        ed = est[OBS_QD, i] - ref[REF_QD, i]
        ae = abs(e)
        # sqrt is exact-rounded and ~5x cheaper than pow for the common gamma = 1/2
        pe = math.sqrt(ae) if gam[i] == 0.5 else ae ** gam[i]
        ge = pe * (1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0))
        # integral term of Eq. 28 by forward Euler (the integrand of the previous sample)
        if started:
            integ[i] += h * gprev[i]
        gprev[i] = ge
        sv = ed + alpha[i] * e + beta[i] * integ[i]
        sliding[i] = sv
        sig[1, i] = e
        sig[2, i] = ed
        sig[3, i] = integ[i]
        a = ref[REF_QDD, i] - alpha[i] * ed - beta[i] * ge
        if inside:
            a += -u1[i] * sv - u2[i] * switch_fn(sv, phi[i], sw_kind)
        acc[i] = a
    dyn.forward_kinematics(arm, work, q_meas)
    # tau = M a + C qd_hat qd_hat + G (one nominal RNEA call); rnea writes tau before acc is reused
    dyn.rnea(arm, work, est[OBS_QD], acc, 1.0, tau, True)
    for i in range(n):
        tau[i] += tf_hat[i]
        if not inside:
            tau[i] += -u1[i] * sliding[i] - u2[i] * switch_fn(sliding[i], phi[i], sw_kind)
        if not (abs(tau[i]) < 1e15):
            return 1
    if fb_mode == 2:
        dyn.crba(arm, work, work.M, True)
        if dyn.ldl_solve(work.M, sliding, work.L, fb) != 0:
            return 2
    elif fb_mode == 1:
        for i in range(n):
            fb[i] = sliding[i]
    else:
        for i in range(n):
            fb[i] = 0.0
    st[STATE.t_prev] = t
    st[STATE.started] = 1.0
    return 0


_fitsmc_c = component(CONTROLLER_SIG)(fitsmc_step)


def reaching_time_bound(s0, reaching_linear, reaching_switch):
    """Corrected Eq. 45: ``T <= (1/U1) ln(1 + U1 |s(0)| / U2)`` [s] for ds/dt = -U1 s - U2 sign s.

    Notes
    -----
    Eq. 45 as printed, ``T <= 1/(2 U1~) ln((U1~ sqrt(L(0)) + U2~)/U2~)`` with U1~ = 2 U1,
    U2~ = sqrt(2) U2, misplaces a factor: integrating dL/dt <= -a L - b sqrt(L) from L(0) =
    s(0)^2 / 2 gives T <= (2/a) ln((a sqrt(L(0)) + b)/b), which equals the expression above.
    For ``sw = sat`` or ``tanh`` it bounds the time to reach the boundary layer |s| <= phi
    from outside only when ``U2`` is replaced by its value there; see docs/paper-notes.md.
    """
    s0 = np.abs(np.asarray(s0, dtype=float))
    u1 = np.asarray(reaching_linear, dtype=float)
    u2 = np.asarray(reaching_switch, dtype=float)
    if np.any(u1 <= 0) or np.any(u2 <= 0):
        raise ValueError("reaching_linear and reaching_switch must be > 0")
    return np.log1p(u1 * s0 / u2) / u1


@register("controller", "fitsmc", FITSMCConfig)
class FITSMC(ModelBasedController):
    """The paper's FIT-SMC on a nominal arm (Eqs. 27-38 corrected).

    Parameters
    ----------
    nominal_arm : Arm
        The controller's model (never the plant's).
    alpha : float or (n,)
        Linear surface gain [1/s] > 0 (Eq. 28).
    beta : float or (n,)
        Integral terminal gain > 0 (Eq. 28).
    exponent : float or (n,)
        gamma, 0 < gamma < 1 (Eq. 28).
    reaching_linear, reaching_switch : float or (n,)
        Upsilon_1 > 0 [1/s] and Upsilon_2 >= 0 [rad/s^2 inside M; N m outside] (Eq. 36).
    switch : {"sat", "tanh", "sign"}
        Switching function of Eq. 36; ``boundary_layer`` phi > 0 [rad/s] for sat/tanh.
    reaching_inside_mass : bool
        True (default): reaching terms premultiplied by M, so Eq. 42 holds; False: Eq. 38 as
        printed.
    feedback : {"minv_s", "s", "none"}
        Adaptation signal sent to the estimator.
    """

    name = "fitsmc"
    step = _fitsmc_c
    kernel = staticmethod(fitsmc_step)
    signal_names = ("s", "e", "e_dot", "integral")
    PARAMS = PARAMS
    STATE = STATE

    def __init__(self, nominal_arm, alpha=25.0, beta=2.0, exponent=0.5, reaching_linear=25.0,
                 reaching_switch=1.0, switch="sat", boundary_layer=0.05, reaching_inside_mass=True,
                 feedback="minv_s"):
        # the Python API builds the config table, so that it is validated once, by the same
        # pydantic model (and with the same error text) as a config file's [controller]
        self._setup(nominal_arm, validated(FITSMCConfig, "controller", getattr(nominal_arm, "n", None),
                                           alpha=alpha, beta=beta, exponent=exponent,
                                           reaching_linear=reaching_linear, reaching_switch=reaching_switch,
                                           switch=switch, boundary_layer=boundary_layer,
                                           reaching_inside_mass=reaching_inside_mass, feedback=feedback))

    @classmethod
    def from_model(cls, nominal_arm, config: FITSMCConfig) -> "FITSMC":
        """The controller of an already validated ``[controller]`` table (no second validation)."""
        self = cls.__new__(cls)
        self._setup(nominal_arm, config)
        return self

    def _setup(self, nominal_arm, config):
        super().__init__(nominal_arm)
        for key, val in config:
            if isinstance(val, list) and len(val) != self.n:
                raise ValueError(f"controller.{key} must have length {self.n} (the arm's joints), got {len(val)}")
        #: the validated table this controller was built from (its one source of values)
        self.config = config
        # packed once, straight from the table through the declared layout (scalars broadcast)
        self._params = PARAMS.pack(self.n, switch=SWITCHES[config.switch],
                                   reaching_inside_mass=float(config.reaching_inside_mass),
                                   feedback=FEEDBACK[config.feedback], alpha=config.alpha, beta=config.beta,
                                   exponent=config.exponent, reaching_linear=config.reaching_linear,
                                   reaching_switch=config.reaching_switch, boundary_layer=config.boundary_layer,
                                   model=self._packed_model())
        self._params.setflags(write=False)

    def _row(self, name):
        return PARAMS.view(self._params, name, self.n).copy()

    # per-joint gains (n,) as the kernel reads them
    alpha = property(lambda self: self._row("alpha"), doc="alpha (n,) [1/s]")
    beta = property(lambda self: self._row("beta"), doc="beta (n,)")
    exponent = property(lambda self: self._row("exponent"), doc="gamma (n,)")
    reaching_linear = property(lambda self: self._row("reaching_linear"), doc="Upsilon_1 (n,) [1/s]")
    reaching_switch = property(lambda self: self._row("reaching_switch"), doc="Upsilon_2 (n,)")
    boundary_layer = property(lambda self: self._row("boundary_layer"), doc="phi (n,)")
    switch = property(lambda self: self.config.switch)
    feedback = property(lambda self: self.config.feedback)
    reaching_inside_mass = property(lambda self: self.config.reaching_inside_mass)

    def params(self):
        return self._params.copy()

    def initial_state(self, q0, t0=0.0):
        return STATE.pack(self.n, fill=0.0, scratch=self._scratch())

    def sliding_variable(self, e, e_dot, integral):
        """s = e_dot + alpha e + beta I (Eq. 28)."""
        return np.asarray(e_dot) + self.alpha * np.asarray(e) + self.beta * np.asarray(integral)

    def error_message(self, code):
        return {1: "commanded torque is not finite",
                2: "nominal mass matrix not positive definite"}.get(code, f"code {code}")

    def describe(self):
        d = super().describe()
        d.update(alpha=self.alpha.tolist(), beta=self.beta.tolist(), exponent=self.exponent.tolist(),
                 reaching_linear=self.reaching_linear.tolist(), reaching_switch=self.reaching_switch.tolist(),
                 switch=self.switch, boundary_layer=self.boundary_layer.tolist(),
                 reaching_inside_mass=self.reaching_inside_mass, feedback=self.feedback)
        return d

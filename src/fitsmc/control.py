"""One control update of Fig. 2: every block once, in order, for one sample.

:func:`control_update` is the only place where the blocks are chained.  The simulation loop
(:func:`fitsmc.loop.run_loop`, after sampling the plant into ``bus.truth``) and the deployment
step (:class:`fitsmc.deploy.DeployedController`, with the measured angles in ``bus.truth``) both
call it, so a deployed controller computes what the simulated one does by construction.

The bus
-------
:class:`Bus` holds the signals between the blocks (n = joints), allocated once per run by
:func:`make_bus`.  Its field names say whose output a signal is:

``ref``      (3, n)  reference: q_d, qd_d, qdd_d [rad, rad/s, rad/s^2]
``truth``    (5, n)  the loop: plant q, qd, z, dz/dt, T_F at the sample (deployment: the
                     measured angles in row ``TRUTH_Q``, NaN elsewhere) [SI]
``q_meas``   (n,)    sensor: measured joint angles [rad]
``obs``      (2, n)  observer: q_hat, qd_hat (rows ``OBS_Q``, ``OBS_QD`` of
                     :mod:`fitsmc.blocks`) [rad, rad/s]
``tf_hat``   (n,)    estimator: friction estimate T_F_hat [N m]
``tau_cmd``  (n,)    controller: commanded torque [N m]
``fb_new``   (n,)    controller: adaptation feedback (FIT-SMC: M^-1 s) for the next update
``sig``      (k, n)  controller: named signals for logging (k >= 1 rows)
``tau``      (n,)    actuator: torque applied to the plant, held until the next update [N m]
``fb``       (n,)    ``fb_new`` of the previous update, read by the estimator
``friction`` (n,)    the loop: plant friction over the current plant step [N m]

"observer" and "estimator" are different blocks: the observer estimates the *state*
(``obs``), the estimator the *friction* (``tf_hat``).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ._jit import kernel
from .blocks import BLOCK_ORDER, N_TRUTH
from .estimator.compensation import ideal_step, none_step
from .observer import true_state_step
from .reference import step_reference
from .sensors import ideal_actuator, ideal_encoder

#: the signals between the blocks; see the module docstring
Bus = namedtuple("Bus", ("ref", "truth", "q_meas", "obs", "tf_hat", "tau_cmd", "fb_new", "sig", "tau", "fb",
                         "friction"))


def make_bus(n: int, n_signals: int) -> Bus:
    """A zeroed :class:`Bus` for ``n`` joints and ``n_signals`` controller signals (at least one
    row is allocated, so a controller without signals still gets a valid array)."""
    k = max(int(n_signals), 1)
    return Bus(ref=np.zeros((3, n)), truth=np.zeros((N_TRUTH, n)), q_meas=np.zeros(n), obs=np.zeros((2, n)),
               tf_hat=np.zeros(n), tau_cmd=np.zeros(n), fb_new=np.zeros(n), sig=np.zeros((k, n)),
               tau=np.zeros(n), fb=np.zeros(n), friction=np.zeros(n))


#: the built-in blocks whose step :func:`control_update` runs inline, by kind: ``INLINE[kind][c - 1]``
#: is the kernel of inline code ``c`` (0 = call the block's step through its pointer).  They are
#: the steps of the ideal blocks every default run has (their kernels are a loop of copies), so
#: the call through a function pointer with its five or more array arguments was most of their
#: cost: measured 3.3 ms of the kernel scenario's 126 ms for five such calls per update.  The
#: numbers are the same: the same kernel runs, compiled into the loop instead of beside it.
INLINE = {"reference": (step_reference,), "sensor": (ideal_encoder,), "observer": (true_state_step,),
          "estimator": (none_step, ideal_step), "actuator": (ideal_actuator,)}
#: no block inline (the deployment step and the MuJoCo loop call every step)
NO_INLINE = np.zeros(len(BLOCK_ORDER), dtype=np.int64)


def _ir_inline(k):
    # the same Python function, inlined at numba-IR level: typed inside the loop, not compiled as
    # a unit of its own beside it (six such units cost 1-4 s of the first JIT on the critical
    # path, where their cfuncs compile in the compile child).  Not cached: numba's cache key has
    # no compile options, so this copy would read the kernel's wrapper-less entry of the same
    # function (a Python call of it crashed); inside the loop it is never compiled on its own
    return kernel(inline="always", refcount=False, cache=False)(getattr(k, "py_func", k))


_step_reference = _ir_inline(step_reference)
_ideal_encoder = _ir_inline(ideal_encoder)
_true_state = _ir_inline(true_state_step)
_none = _ir_inline(none_step)
_ideal = _ir_inline(ideal_step)
_ideal_actuator = _ir_inline(ideal_actuator)


def inline_codes(blocks) -> np.ndarray:
    """The inline code of each of ``blocks`` (in :data:`~fitsmc.blocks.BLOCK_ORDER`): the position
    in :data:`INLINE` (from 1) of the kernel its class's ``step`` was declared from, else 0.  A
    subclass or user block with a step of its own gets 0 and is called through its pointer."""
    import inspect

    out = np.zeros(len(BLOCK_ORDER), dtype=np.int64)
    for k, (kind, b) in enumerate(zip(BLOCK_ORDER, blocks)):
        comp = inspect.getattr_static(b, "step", None)
        fn = getattr(comp, "fn", None)           # a LazyComponent's Python function
        for c, kern in enumerate(INLINE.get(kind, ()), start=1):
            if fn is not None and fn is getattr(kern, "py_func", kern):
                out[k] = c
    return out


# inlined into its callers at numba IR level: as a call it passes ~25 array structs by value
# (measured: the loop 6 % slower, the deployment step 0.3 us slower)
@kernel(inline="always", refcount=False)
def control_update(t, steps, params, states, bus, inline):
    """Run reference, sensor, observer, estimator, controller and actuator once at time ``t`` [s].

    Parameters
    ----------
    t : float
        The sampling instant [s].
    steps, params, states : 6-tuples in :data:`fitsmc.blocks.BLOCK_ORDER`
        The blocks' step functions (cfuncs in the loop, njit kernels in deployment: the same
        Python source), their parameter vectors and their states (updated in place).
    bus : Bus
        ``bus.truth`` must hold the current sample; every other field is written here
        (``bus.fb`` is the previous update's ``fb_new``).
    inline : (6,) int64
        :func:`inline_codes` of the blocks (:data:`NO_INLINE`: call every step).

    Returns
    -------
    (int, int)
        ``(-1, 0)`` when every block succeeded; else the index in ``BLOCK_ORDER`` of the first
        block that failed and its non-zero code (the blocks after it did not run, ``bus.fb``
        is not advanced).
    """
    ref_f, sen_f, obs_f, est_f, ctl_f, act_f = steps
    ref_p, sen_p, obs_p, est_p, ctl_p, act_p = params
    _ref_s, sen_s, obs_s, est_s, ctl_s, act_s = states
    if inline[0] == 1:
        c = _step_reference(ref_p, t, bus.ref)
    else:
        c = ref_f(ref_p, t, bus.ref)
    if c != 0:
        return 0, c
    if inline[1] == 1:
        c = _ideal_encoder(sen_p, sen_s, t, bus.truth, bus.q_meas)
    else:
        c = sen_f(sen_p, sen_s, t, bus.truth, bus.q_meas)
    if c != 0:
        return 1, c
    if inline[2] == 1:
        c = _true_state(obs_p, obs_s, t, bus.q_meas, bus.truth, bus.obs)
    else:
        c = obs_f(obs_p, obs_s, t, bus.q_meas, bus.truth, bus.obs)
    if c != 0:
        return 2, c
    if inline[3] == 1:
        c = _none(est_p, est_s, t, bus.q_meas, bus.obs, bus.fb, bus.truth, bus.tf_hat)
    elif inline[3] == 2:
        c = _ideal(est_p, est_s, t, bus.q_meas, bus.obs, bus.fb, bus.truth, bus.tf_hat)
    else:
        c = est_f(est_p, est_s, t, bus.q_meas, bus.obs, bus.fb, bus.truth, bus.tf_hat)
    if c != 0:
        return 3, c
    c = ctl_f(ctl_p, ctl_s, t, bus.q_meas, bus.obs, bus.ref, bus.tf_hat, bus.tau_cmd, bus.fb_new, bus.sig)
    if c != 0:
        return 4, c
    if inline[5] == 1:
        c = _ideal_actuator(act_p, act_s, t, bus.tau_cmd, bus.tau)
    else:
        c = act_f(act_p, act_s, t, bus.tau_cmd, bus.tau)
    if c != 0:
        return 5, c
    # the estimator adapts on this update's controller feedback at the next update (explicit
    # Euler in time, as a discrete controller)
    fb = bus.fb
    fb_new = bus.fb_new
    for i in range(fb.shape[0]):
        fb[i] = fb_new[i]
    return -1, 0


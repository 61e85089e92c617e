"""Deployment API: the controller stack as one call per sample, fed measured positions only.

``DeployedController(controller, observer, estimator, reference).step(t, q_measured) -> tau``
runs :func:`fitsmc.control.control_update` - the very function the simulation loop calls at
each control instant - with the measured angles in place of the plant sample, for use on a
real arm or in another simulator.  The sensor is the ideal encoder (the measurement *is* the
angle) and the actuator the ideal one (the torque returned is the command).  There is no plant
here, so blocks that read plant internals (``reads_truth``) are refused.

All block parameters, states and bus signals live in one flat buffer, so a step is a single
compiled call with five arguments (the per-argument unboxing of a numba call dominates at this
size: measured ~0.15 us per array argument).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import JIT_DISABLED
from .blocks import BLOCK_ORDER, N_TRUTH, TRUTH_Q, error_text
from .control import NO_INLINE, Bus, control_update
from .sensors import ideal_actuator, ideal_encoder

_STEP_CACHE: dict = {}

#: the step's return value for a failing block: BLOCK_CODE_BASE * code + index in BLOCK_ORDER + 1
BLOCK_CODE_BASE = 8
#: flat-buffer slots, in order: (name, rows per joint); block parameters and states come first
_BUS_LAYOUT = (("ref", 3), ("truth", N_TRUTH), ("q_meas", 1), ("obs", 2), ("tf_hat", 1), ("tau_cmd", 1),
               ("fb_new", 1), ("sig", None), ("fb", 1), ("friction", 1))
#: the offsets vector ``off``: the boundaries of the 12 block parts (params, state per block in
#: BLOCK_ORDER), then of the bus slots (slot k is ``buf[off[_OFF_BUS + k]:off[_OFF_BUS + k + 1]]``),
#: then the number of controller signal rows
_N_PARTS = 12
_OFF_BUS = _N_PARTS
_OFF_NSIG = _OFF_BUS + len(_BUS_LAYOUT) + 1


def _time_arg(name: str, t) -> float:
    """A finite time [s] as a float, or a TypeError/ValueError naming ``name``."""
    if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number [s], got {type(t).__name__} {t!r}")
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"{name} must be a finite time [s], got {t!r}")
    return t


def _make_step(steps):
    """Compile (once per block-kernel combination and process) the deployment step around
    :func:`fitsmc.control.control_update`; ``steps`` are the six njit kernels in BLOCK_ORDER."""
    if steps in _STEP_CACHE:
        return _STEP_CACHE[steps]

    def step(t, q_meas, buf, off, tau):
        n = q_meas.shape[0]
        for i in range(n):
            if not (abs(q_meas[i]) < 1e10):
                return -1
        # block k's parameters are buf[off[2k]:off[2k+1]], its state buf[off[2k+1]:off[2k+2]]
        params = (buf[off[0]:off[1]], buf[off[2]:off[3]], buf[off[4]:off[5]], buf[off[6]:off[7]],
                  buf[off[8]:off[9]], buf[off[10]:off[11]])
        states = (buf[off[1]:off[2]], buf[off[3]:off[4]], buf[off[5]:off[6]], buf[off[7]:off[8]],
                  buf[off[9]:off[10]], buf[off[11]:off[12]])
        o = _OFF_BUS
        nsig = off[_OFF_NSIG]
        bus = Bus(ref=buf[off[o]:off[o + 1]].reshape((3, n)),
                  truth=buf[off[o + 1]:off[o + 2]].reshape((N_TRUTH, n)),
                  q_meas=buf[off[o + 2]:off[o + 3]],
                  obs=buf[off[o + 3]:off[o + 4]].reshape((2, n)),
                  tf_hat=buf[off[o + 4]:off[o + 5]],
                  tau_cmd=buf[off[o + 5]:off[o + 6]],
                  fb_new=buf[off[o + 6]:off[o + 7]],
                  sig=buf[off[o + 7]:off[o + 8]].reshape((nsig, n)),
                  tau=tau,
                  fb=buf[off[o + 8]:off[o + 9]],
                  friction=buf[off[o + 9]:off[o + 10]])
        # the measurement stands where the loop puts the plant sample (the ideal encoder reads it)
        truth = bus.truth
        for i in range(n):
            truth[TRUTH_Q, i] = q_meas[i]
        # the steps are njit kernels here, compiled into this step: none is called through a pointer
        blk, c = control_update(t, steps, params, states, bus, NO_INLINE)
        if blk >= 0:
            return BLOCK_CODE_BASE * c + blk + 1
        return 0

    if not JIT_DISABLED:
        import numba

        # no reference counting: the ~25 views below would each cost an atomic incref/decref pair
        # (the step neither allocates nor returns an array)
        step = numba.njit(nogil=True, _nrt=False, error_model="numpy")(step)
    _STEP_CACHE[steps] = step
    return step


class DeployedController:
    """The paper's stack (or any blocks) as ``step(t, q_measured) -> tau``.

    Parameters
    ----------
    controller, observer : Block
    estimator : Block, optional
        Default: no friction compensation.
    reference : Block, optional
        Default: hold the first measured position (a step of zero).
    q0 : array, optional
        Initial position for the blocks' states (default: the first measurement).

    Notes
    -----
    Calls must come with increasing ``t`` [s]; the blocks integrate over ``t - t_prev`` like the
    simulation loop does.  A non-finite ``t`` or one earlier than the previous call raises
    ``ValueError`` (a repeated ``t`` is a zero-length step).  Error codes from the blocks raise
    ``RuntimeError`` naming the block.
    """

    def __init__(self, controller, observer, estimator=None, reference=None):
        from .estimator import NoCompensation
        from .reference import Step

        if getattr(controller, "kind", None) != "controller":
            raise TypeError(f"controller must be a controller block, got {type(controller).__name__}")
        n = controller.n
        estimator = estimator if estimator is not None else NoCompensation(n)
        self._hold_reference = reference is None
        reference = reference if reference is not None else Step(n, 0.0, 0.0)
        blocks = {"reference": reference, "observer": observer, "estimator": estimator, "controller": controller}
        for kind, b in blocks.items():
            if getattr(b, "kind", None) != kind:
                raise TypeError(f"{kind} must be a {kind} block, got {type(b).__name__}")
            if getattr(b, "n", n) != n:
                raise ValueError(f"{kind} {b.name!r} is built for {b.n} joints, the controller for {n}")
            if b.reads_truth:
                raise ValueError(f"{kind} {b.name!r} reads plant internals and cannot be deployed (there is no plant)")
            if b.kernel is None:
                raise TypeError(f"{kind} {b.name!r} has no njit kernel to deploy")
        self.n = n
        self.blocks = blocks
        self.signal_names = tuple(controller.signal_names)
        self._fn = _make_step((reference.kernel, ideal_encoder, observer.kernel, estimator.kernel, controller.kernel,
                               ideal_actuator))
        self._tau = np.zeros(n)
        self._started = False
        self._t_prev = -math.inf

    def _angles(self, name, q) -> np.ndarray:
        a = np.asarray(q)
        if a.dtype.kind not in "iuf":
            raise TypeError(f"{name} must be real joint angles [rad], got {type(q).__name__} of dtype {a.dtype}")
        a = np.ascontiguousarray(a, dtype=np.float64)
        if a.shape != (self.n,):
            raise ValueError(f"{name} must have length {self.n}, got shape {a.shape}")
        return a

    def reset(self, q0, t0: float = 0.0):
        """(Re)initialise every block state at position ``q0`` [rad] and time ``t0`` [s]."""
        q0 = self._angles("q0", q0)
        if not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be finite angles [rad], got {q0.tolist()}")
        t0 = _time_arg("t0", t0)
        b = self.blocks
        if self._hold_reference:
            from .reference import Step

            b["reference"] = Step(self.n, q0, q0)
        from .sensors import IdealActuator, IdealEncoder

        n = self.n
        stack = (b["reference"], IdealEncoder(n), b["observer"], b["estimator"], b["controller"], IdealActuator(n))
        parts = []
        for blk in stack:
            parts += [np.ascontiguousarray(blk.params(), dtype=np.float64).ravel(),
                      np.ascontiguousarray(blk.initial_state(q0.copy(), t0), dtype=np.float64).ravel()]
        nsig = max(len(self.signal_names), 1)
        parts += [np.zeros(n * (nsig if rows is None else rows)) for _name, rows in _BUS_LAYOUT]
        off = np.concatenate([[0], np.cumsum([p.size for p in parts]), [nsig]]).astype(np.int64)
        assert off.size == _OFF_NSIG + 1
        buf = np.concatenate(parts)
        o = off[_OFF_BUS + 1]                     # the truth slot
        buf[o:o + N_TRUTH * n] = np.nan           # no plant: a block reading truth gets NaN
        self._buf = buf
        self._off = off
        self._started = True
        self._t_prev = t0

    def step(self, t: float, q_measured) -> np.ndarray:
        """One control update at time ``t`` [s] from measured joint angles [rad]; returns tau [N m]."""
        q = q_measured
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.n,) and q.flags.c_contiguous):
            q = self._angles("q_measured", q)
        # fast path: a float that does not go back in time; anything else is checked in full
        if not (type(t) is float and self._t_prev <= t < math.inf):
            t = _time_arg("t", t)
            if self._started and t < self._t_prev:
                raise ValueError(f"t must not decrease between calls: got t = {t!r} s after t = {self._t_prev!r} s "
                                 "(call reset() to start again)")
        if not self._started:
            if not np.all(np.abs(q) < 1e10):
                raise ValueError(f"q_measured must be finite with |q| < 1e10 rad, got {q.tolist()}")
            self.reset(q, t)
        code = self._fn(t, q, self._buf, self._off, self._tau)
        if code != 0:
            if code == -1:
                raise ValueError(f"q_measured must be finite with |q| < 1e10 rad, got {np.asarray(q).tolist()}")
            idx, bcode = code % BLOCK_CODE_BASE - 1, code // BLOCK_CODE_BASE
            kind = BLOCK_ORDER[idx]
            blk = self.blocks.get(kind)
            name = blk.name if blk is not None else "ideal"
            detail = error_text(blk, bcode)
            raise RuntimeError(f"{kind} block {name!r} failed at t = {t:g} s: {detail}")
        self._t_prev = t
        return self._tau.copy()

    @property
    def velocity_estimate(self) -> np.ndarray:
        """The observer's current qd_hat [rad/s]."""
        o = self._off[_OFF_BUS + 3]               # the obs slot: q_hat, qd_hat
        return self._buf[o + self.n:o + 2 * self.n].copy()

    @property
    def friction_estimate(self) -> np.ndarray:
        """The estimator's current T_F_hat [N m]."""
        o = self._off[_OFF_BUS + 4]               # the tf_hat slot
        return self._buf[o:o + self.n].copy()

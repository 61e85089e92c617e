"""A block's step compiled for one joint count, as the simulation loop is.

The loop is compiled once per joint count with the count a constant (:func:`fitsmc.loop.joint_count`);
a block's cfunc (:class:`fitsmc._jit.LazyComponent`) was compiled once for every count, so the
controller, which runs the nominal model's kinematics, RNEA and CRBA on every update, read its loop
bounds and index strides from the arrays.  :func:`make_step` builds the block's step for ``n`` joints:
the same kernel, inlined at numba-IR level into a small wrapper of the block kind's signature that
pins the joint axis (the last axis) of every bus array it gets to ``n``
(:func:`fitsmc._view.pin_shapes`) and returns :data:`OTHER_JOINTS` when one has another count.
A kernel that reads its joint count from a bus array (``n = tau.shape[0]``) then has it as a
constant; the model-based controllers pin their nominal model to it as well
(:func:`fitsmc.arm.chain.nominal_model`).  The numbers are the same: the same kernel runs,
compiled with more known.

Each ``(block, count)`` compiles its own cfunc, cached on disk in an index of its own
(:class:`fitsmc._jit.TwinCache`, keyed on the kernel's source and compile key and the count).
"""

from __future__ import annotations

from .blocks import ACTUATOR_SIG, CONTROLLER_SIG, ESTIMATOR_SIG, OBSERVER_SIG, OTHER_JOINTS, REFERENCE_SIG, SENSOR_SIG
from ._view import pin_shapes


# One wrapper per block kind: the kernel ``k`` (inlined) and the count ``n`` are its closure
# variables.  Each pins every bus array's last axis to ``n`` and keeps its leading axes.
def _reference(k, n):
    def step(p, t, ref):
        (ref,), bad = pin_shapes((ref,), ((ref.shape[0], n),))
        if bad:
            return OTHER_JOINTS
        return k(p, t, ref)
    return step


def _sensor(k, n):
    def step(p, s, t, truth, q_meas):
        (truth, q_meas), bad = pin_shapes((truth, q_meas), ((truth.shape[0], n), (n,)))
        if bad:
            return OTHER_JOINTS
        return k(p, s, t, truth, q_meas)
    return step


def _observer(k, n):
    def step(p, s, t, q_meas, truth, obs):
        (q_meas, truth, obs), bad = pin_shapes((q_meas, truth, obs), ((n,), (truth.shape[0], n), (obs.shape[0], n)))
        if bad:
            return OTHER_JOINTS
        return k(p, s, t, q_meas, truth, obs)
    return step


def _estimator(k, n):
    def step(p, s, t, q_meas, obs, fb, truth, tf_hat):
        (q_meas, obs, fb, truth, tf_hat), bad = pin_shapes(
            (q_meas, obs, fb, truth, tf_hat), ((n,), (obs.shape[0], n), (n,), (truth.shape[0], n), (n,)))
        if bad:
            return OTHER_JOINTS
        return k(p, s, t, q_meas, obs, fb, truth, tf_hat)
    return step


def _controller(k, n):
    def step(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig):
        (q_meas, obs, ref, tf_hat, tau, fb, sig), bad = pin_shapes(
            (q_meas, obs, ref, tf_hat, tau, fb, sig),
            ((n,), (obs.shape[0], n), (ref.shape[0], n), (n,), (n,), (n,), (sig.shape[0], n)))
        if bad:
            return OTHER_JOINTS
        return k(p, s, t, q_meas, obs, ref, tf_hat, tau, fb, sig)
    return step


def _actuator(k, n):
    def step(p, s, t, tau_cmd, tau):
        (tau_cmd, tau), bad = pin_shapes((tau_cmd, tau), ((n,), (n,)))
        if bad:
            return OTHER_JOINTS
        return k(p, s, t, tau_cmd, tau)
    return step


#: the wrapper factory of each block kind's signature
WRAPPERS = ((REFERENCE_SIG, _reference), (SENSOR_SIG, _sensor), (OBSERVER_SIG, _observer),
            (ESTIMATOR_SIG, _estimator), (CONTROLLER_SIG, _controller), (ACTUATOR_SIG, _actuator))


def wrapper_for(signature):
    """The wrapper factory of a block kind's ``signature`` (a :mod:`fitsmc.blocks` ``*_SIG``),
    or None for another signature (such a step is compiled once for every count)."""
    for sig, factory in WRAPPERS:
        if sig == signature:
            return factory
    return None


def make_step(fn, signature, n: int):
    """The Python function of ``fn``'s step for ``n`` joints (compile it as a cfunc of
    ``signature``), or None when ``signature`` is no block kind's."""
    import numba

    from ._jit import CFUNC_OPTIONS

    factory = wrapper_for(signature)
    if factory is None:
        return None
    # the kernel's own source, inlined at numba-IR level with the cfunc's options (no compile unit
    # of its own; not cached: numba's cache key has no compile options, see fitsmc.control._ir_inline)
    opts = {k: v for k, v in CFUNC_OPTIONS.items() if k != "nopython"}
    inner = numba.njit(inline="always", no_cpython_wrapper=True, **opts)(fn)
    step = factory(inner, int(n))
    # numba names a cache index after the qualname: one index per (block, count), so that two
    # processes saving two counts of one block never write one index
    step.__qualname__ = f"joints{int(n)}.{fn.__module__}.{fn.__qualname__}"
    step.__name__ = getattr(fn, "__name__", "step")
    step.__doc__ = fn.__doc__
    return step

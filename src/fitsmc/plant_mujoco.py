"""MuJoCo as a second plant: the same blocks of Fig. 2 against MuJoCo's integrator.

``[plant] engine = "mujoco"`` (or ``simulate(..., engine="mujoco")``) replaces fitsmc's plant
(:mod:`fitsmc.plant`) by MuJoCo while everything else stays: the sensor, observer, estimator,
controller and actuator run through the one control update (:func:`fitsmc.control.control_update`,
the function the numba loop and the deployment step call), the log has the same series, the
result is the same :class:`fitsmc.result.SimResult` with the same statuses.

The model
---------
MuJoCo loads the arm's exported URDF (:meth:`fitsmc.arm.Arm.to_urdf`; fixed joints fused), then
:func:`mujoco_model` sets what URDF cannot carry: the rotor inertia as joint ``armature``
(``arm.armature``), the gravity vector ``arm.gravity_vector``, contacts off (``mjDSBL_CONTACT``:
the links have no collision partners in the paper's model), joint limits off unless asked for
(the paper's plant has none; MuJoCo's URDF import would enforce the URDF ``<limit>``), and the
step ``dt_plant``.  Whatever ``<dynamics damping friction>`` the URDF carries is kept as MuJoCo
loads it (the ED-7220C export has none).

Integrator and friction coupling
--------------------------------
MuJoCo steps with ``implicitfast`` (semi-implicit Euler with the velocity derivative of the
passive forces taken implicitly).  LuGre (Eqs. 6-10) enters per joint as a generalised force,
linearised about the step's start velocity ``v0``::

    T(v) ~ T(v0) + T'(v0) (v - v0),     T'(v0) = max(dT_held/dv, 0)

with ``T(v0)``, ``T'(v0)`` the held torque of fitsmc's exact bristle update over the step
(:func:`fitsmc.friction.lugre_held`).  The constant part goes into ``qfrc_applied`` (``tau -
T(v0) + T'(v0) v0``), the slope into the joint ``damping``, which ``implicitfast`` treats
implicitly: ``(M + h T') dv = h (tau - c(q, v0) - T(v0))``, the linearly implicit friction step
that fitsmc's plant uses as its predictor (so the stiff pre-sliding mode stays stable at any
step, like fitsmc's).  After MuJoCo's step the bristle state ``z`` advances by the same exact
update with the end-of-step velocity held (as :mod:`fitsmc.plant` does), and the friction logged
for the step is the torque MuJoCo applied, ``T(v0) + T'(v0) (v1 - v0)``.

Differences from fitsmc's plant, which set the residual between the two: the rigid body is
first order (semi-implicit Euler) here against RK4 there, and the friction is one linearly
implicit step here against a Newton-converged implicit step there; both vanish as ``dt -> 0``
(tests/test_mujoco_plant.py measures the agreement at two steps).

MuJoCo is an optional extra (``pip install 'fitsmc[mujoco]'``); without it a MuJoCo run raises
:class:`MissingExtraError` (an ``ImportError`` and a ``ValueError``: one line at the CLI).
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
import time as _time

import numpy as np

from ._jit import JIT_DISABLED, kernel
from .control import NO_INLINE, control_update
from .friction import lugre_held
from .loop import (DIVERGENCE_LIMIT, ST_BCODE, ST_BLOCK, ST_CODE, ST_JOINT, ST_NLOG, ST_STEP, STATUS_BLOCK_ERROR,
                   STATUS_DIVERGED, _check_state, _log_sample)
from .plant import plant_truth

#: the plant engines ``[plant] engine`` selects
ENGINES = ("fitsmc", "mujoco")
#: MuJoCo's integrator for the plant (see the module docstring)
INTEGRATOR = "implicitfast"
INSTALL_HINT = "pip install 'fitsmc[mujoco]'"


class MissingExtraError(ImportError, ValueError):
    """An optional dependency that a requested feature needs is not installed (one line)."""


def import_mujoco():
    """The ``mujoco`` module, or :class:`MissingExtraError` naming the extra to install."""
    try:
        import mujoco
    except ImportError as exc:
        raise MissingExtraError(f"plant.engine = \"mujoco\" needs the MuJoCo package, which is not installed "
                                f"({exc}); install it with {INSTALL_HINT}, or use plant.engine = \"fitsmc\"") from None
    return mujoco


def mujoco_model(arm, *, dt: float, joint_limits: bool = False):
    """The MuJoCo ``MjModel`` of ``arm`` for a plant step ``dt`` [s] (module docstring).

    The joints must come out of the URDF in ``arm.joint_names`` order, one degree of freedom
    each; anything else is an error naming what MuJoCo built.
    """
    mj = import_mujoco()
    m = mj.MjModel.from_xml_string(arm.to_urdf())
    names = tuple(m.joint(i).name for i in range(m.njnt))
    if m.nv != arm.n or names != tuple(arm.joint_names):
        raise ValueError(f"MuJoCo built {m.nv} degrees of freedom with joints {list(names)} from the arm's URDF; "
                         f"expected {arm.n} joints {list(arm.joint_names)}")
    m.dof_armature[:] = np.asarray(arm.armature, dtype=np.float64)
    m.opt.gravity[:] = np.asarray(arm.gravity_vector, dtype=np.float64)
    m.opt.timestep = float(dt)
    m.opt.integrator = int(getattr(mj.mjtIntegrator, "mjINT_" + INTEGRATOR.upper()))
    m.opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
    if not joint_limits:
        m.jnt_limited[:] = 0
    return m


# rows of the per-step scratch: the start-of-step state and the friction linearisation
_Q0, _V0, _Z0, _T0, _SLOPE, _ZNEW = range(6)
_WORK_ROWS = 6


@kernel(refcount=False)
def _friction_linear(fric, qd, z, dt, work, qfrc, damping, damping0, tau):
    """Linearise the held LuGre torque about the current velocity; write MuJoCo's inputs."""
    for i in range(qd.shape[0]):
        v = qd[i]
        _zn, t0, s = lugre_held(fric, i, v, z[i], dt)
        # the Stribeck slope is negative: left explicit, as in fitsmc's plant, so M + h T' > 0
        if not (s > 0.0):
            s = 0.0
        work[_T0, i] = t0
        work[_SLOPE, i] = s
        qfrc[i] = tau[i] - t0 + s * v
        damping[i] = damping0[i] + s


@kernel(refcount=False)
def mj_begin(fric, q, qd, z, steps, params, states, bus, t, update, dt, work, qfrc, damping, damping0, status):
    """Start a plant step at time ``t`` [s]: the control update when ``update`` (sample the
    plant, every block once), then MuJoCo's force and damping inputs for the step.

    Returns 0, or 2 when a block failed (``status`` says which)."""
    n = q.shape[0]
    if update:
        plant_truth(fric, q, qd, z, bus.truth)
        # every step through its pointer: MuJoCo's step dominates this loop
        blk, bc = control_update(t, steps, params, states, bus, NO_INLINE)
        if blk >= 0:
            status[ST_CODE] = STATUS_BLOCK_ERROR
            status[ST_BLOCK] = blk
            status[ST_BCODE] = bc
            return 2
    for i in range(n):
        work[_Q0, i] = q[i]
        work[_V0, i] = qd[i]
        work[_Z0, i] = z[i]
    _friction_linear(fric, qd, z, dt, work, qfrc, damping, damping0, bus.tau)
    return 0


@kernel(refcount=False)
def mj_end(fric, q, qd, z, qacc, ref_f, ref_p, bus, t, sub, dt, do_log, work, log, status, limit):
    """Finish the plant step that started at ``t`` [s] after MuJoCo's step: the friction it
    applied, the log sample (the start state with the torques acting over the step), the exact
    bristle update at the end-of-step velocity, the divergence check.

    Returns 0, or 1 when the state is non-finite or beyond ``limit``, or MuJoCo's acceleration
    ``qacc`` is (MuJoCo's own instability test, mjMAXVAL = 1e10) (``status`` says where)."""
    n = q.shape[0]
    tf = bus.friction
    for i in range(n):
        v1 = qd[i]
        tf[i] = work[_T0, i] + work[_SLOPE, i] * (v1 - work[_V0, i])
        zn, _t, _s = lugre_held(fric, i, v1, work[_Z0, i], dt)
        work[_ZNEW, i] = zn
    if do_log:
        k = status[ST_NLOG]
        if k < log.time.shape[0]:
            # between control updates the controller holds its sample, the reference is the
            # trajectory at this very instant (as in fitsmc.loop.run_loop)
            if sub > 0:
                ref_f(ref_p, t, bus.ref)
            _log_sample(k, t, work[_Q0], work[_V0], work[_Z0], bus, log)
            status[ST_NLOG] = k + 1
    for i in range(n):
        z[i] = work[_ZNEW, i]
    bad = _check_state(q, qd, z, limit)
    if bad < 0:
        bad = _check_state(qacc, qacc, z, limit)
    if bad >= 0:
        status[ST_CODE] = STATUS_DIVERGED
        status[ST_JOINT] = bad
        return 1
    return 0


@kernel(refcount=False)
def mj_final(fric, q, qd, z, ref_f, ref_p, bus, t, dt, work, qfrc, damping, damping0, log, status):
    """The final sample at ``t`` [s] (after the last step): the state, the reference at ``t``,
    the friction a next step would start with; the blocks' outputs stay the last update's."""
    k = status[ST_NLOG]
    if k >= log.time.shape[0]:
        return
    _friction_linear(fric, qd, z, dt, work, qfrc, damping, damping0, bus.tau)
    for i in range(q.shape[0]):
        bus.friction[i] = work[_T0, i]
    ref_f(ref_p, t, bus.ref)
    _log_sample(k, t, q, qd, z, bus, log)
    status[ST_NLOG] = k + 1


# the GIL is kept (nogil=False): MuJoCo's warnings reach the Python handler run_mujoco installs
@kernel(refcount=False, nogil=False, python=True)
def run_loop_mujoco(fric, mj_step, m_addr, d_addr, q, qd, z, qacc, qfrc, damping, damping0, work, steps, params,
                    states, bus, iconf, fconf, log, status):
    """Run ``iconf[1]`` control periods with MuJoCo's ``mj_step`` as the plant, in place.

    As :func:`fitsmc.loop.run_loop` (same ``iconf``, ``fconf``, ``log``, ``status``, chunk by
    chunk), with ``q``, ``qd``, ``qacc`` MuJoCo's ``qpos``, ``qvel``, ``qacc``, ``qfrc``, ``damping`` its
    ``qfrc_applied`` and ``dof_damping`` (views, written here and read by ``mj_step(m_addr,
    d_addr)``, a first-class function on MuJoCo's C entry point).  Returns 0, 1 (diverged), 2
    (a block failed)."""
    ref_f = steps[0]
    ref_p = params[0]
    n_sub = iconf[0]
    n_ctl = iconf[1]
    log_every = iconf[2]
    step = iconf[3]
    dt = fconf[0]
    t0 = fconf[1]
    limit = fconf[2]
    code = 0
    for _kc in range(n_ctl):
        for j in range(n_sub):
            t = t0 + step * dt
            code = mj_begin(fric, q, qd, z, steps, params, states, bus, t, j == 0, dt, work, qfrc, damping, damping0,
                            status)
            if code != 0:
                break
            mj_step(m_addr, d_addr)
            code = mj_end(fric, q, qd, z, qacc, ref_f, ref_p, bus, t, j, dt, step % log_every == 0, work, log,
                          status, limit)
            step += 1
            if code != 0:
                break
        if code != 0:
            break
    status[ST_STEP] = step
    if code == 0 and iconf[4] != 0 and step % log_every == 0:
        mj_final(fric, q, qd, z, ref_f, ref_p, bus, t0 + step * dt, dt, work, qfrc, damping, damping0, log, status)
    return code


def _library_step(mj):
    """``mj_step`` of MuJoCo's shared library as a numba first-class function (a wrapper-address
    object), or None where the library is not found (then the Python loop runs)."""
    if JIT_DISABLED:
        return None
    lib = sorted(glob.glob(os.path.join(os.path.dirname(mj.__file__), "libmujoco.so*"))
                 + glob.glob(os.path.join(os.path.dirname(mj.__file__), "libmujoco*.dylib")))
    if not lib:
        return None
    try:
        addr = ctypes.cast(ctypes.CDLL(lib[0]).mj_step, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None
    import numba.experimental.function_type  # noqa: F401  (registers typeof for wrapper-address objects)
    from numba import types

    class _MjStep(types.WrapperAddressProtocol):
        # void mj_step(const mjModel* m, mjData* d): pointers passed as integers (x86-64 / arm64 ABI)
        def __wrapper_address__(self):
            return addr

        def signature(self):
            return types.void(types.intp, types.intp)

    return _MjStep()


def run_mujoco(arm, friction, q, qd, z, steps, params, states, bus, *, n_sub: int, n_ctl: int, log_every: int,
               dt: float, t0: float, log, status, bar=None, joint_limits: bool = False,
               chunk_wall_time: float = 0.2, compiled: bool = True, warnings: list | None = None) -> int:
    """The closed loop of :func:`fitsmc.loop.run_loop` with MuJoCo as the plant (module docstring).

    Same arguments and outputs as the loop kernel: ``q``, ``qd``, ``z`` are the initial state and
    receive the final one, ``log`` and ``status`` are filled in place.  The loop is the compiled
    :func:`run_loop_mujoco` calling MuJoCo's C ``mj_step`` directly, in chunks of about
    ``chunk_wall_time`` seconds (Ctrl-C is seen between them); where the library cannot be
    called from numba (or ``compiled=False``, or ``NUMBA_DISABLE_JIT=1``), a Python loop around
    ``mujoco.mj_step`` with the same kernels on either side computes the same numbers.
    MuJoCo's warnings (e.g. an unstable acceleration) are collected into ``warnings`` instead of
    being printed and appended to ``MUJOCO_LOG.TXT`` in the working directory (fitsmc writes only
    under ``--out``).  Returns 0 (finished), 1 (diverged) or 2 (a block failed).
    """
    mj = import_mujoco()
    sink = warnings if warnings is not None else []
    previous = mj.get_mju_user_warning()
    mj.set_mju_user_warning(lambda msg: sink.append(" ".join(str(msg).split())) if len(sink) < 20 else None)
    try:
        return _run(mj, arm, friction, q, qd, z, steps, params, states, bus, n_sub=n_sub, n_ctl=n_ctl,
                    log_every=log_every, dt=dt, t0=t0, log=log, status=status, bar=bar, joint_limits=joint_limits,
                    chunk_wall_time=chunk_wall_time, compiled=compiled)
    finally:
        mj.set_mju_user_warning(previous)


def _run(mj, arm, friction, q, qd, z, steps, params, states, bus, *, n_sub, n_ctl, log_every, dt, t0, log, status,
         bar, joint_limits, chunk_wall_time, compiled):
    from .loop import drive_chunks

    m = mujoco_model(arm, dt=dt, joint_limits=joint_limits)
    # a non-finite acceleration must reach the divergence check, not reset the state silently
    m.opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_AUTORESET)
    d = mj.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = qd
    qpos, qvel = d.qpos, d.qvel            # views into MuJoCo's state, read and written by the kernels
    qfrc, damping = d.qfrc_applied, m.dof_damping
    damping0 = damping.copy()
    work = np.zeros((_WORK_ROWS, arm.n))
    fric = friction.model
    fn = _library_step(mj) if compiled else None
    code = 0
    if fn is not None:
        fconf = np.array([dt, float(t0), DIVERGENCE_LIMIT])
        code, _calls = drive_chunks(
            lambda iconf: run_loop_mujoco(fric, fn, m._address, d._address, qpos, qvel, z, d.qacc, qfrc, damping,
                                          damping0, work, steps, params, states, bus, iconf, fconf, log, status),
            n_ctl=n_ctl, n_sub=n_sub, log_every=log_every, status=status, bar=bar, chunk_wall_time=chunk_wall_time)
    else:
        code = _python_loop(mj, m, d, fric, qpos, qvel, z, qfrc, damping, damping0, work, steps, params, states, bus,
                            n_sub=n_sub, n_ctl=n_ctl, log_every=log_every, dt=dt, t0=t0, log=log, status=status,
                            bar=bar)
    q[:] = qpos
    qd[:] = qvel
    return code


def _python_loop(mj, m, d, fric, qpos, qvel, z, qfrc, damping, damping0, work, steps, params, states, bus, *, n_sub,
                 n_ctl, log_every, dt, t0, log, status, bar):
    """:func:`run_loop_mujoco` as a Python loop around ``mujoco.mj_step`` (the fallback)."""
    ref_f, ref_p = steps[0], params[0]
    step = 0
    code = 0
    tick = max(1, (n_ctl * n_sub) // 200)
    for _kc in range(n_ctl):
        for j in range(n_sub):
            t = t0 + step * dt
            code = mj_begin(fric, qpos, qvel, z, steps, params, states, bus, t, j == 0, dt, work, qfrc, damping,
                            damping0, status)
            if code:
                break
            mj.mj_step(m, d)
            code = mj_end(fric, qpos, qvel, z, d.qacc, ref_f, ref_p, bus, t, j, dt, step % log_every == 0, work,
                          log, status, DIVERGENCE_LIMIT)
            step += 1
            if bar is not None and step % tick == 0:
                bar.update(tick)
            if code:
                break
        if code:
            break
    status[ST_STEP] = step
    if code == 0 and step % log_every == 0:
        mj_final(fric, qpos, qvel, z, ref_f, ref_p, bus, t0 + step * dt, dt, work, qfrc, damping, damping0, log,
                 status)
    if bar is not None:
        bar.update(step % tick)
    return code

"""The hall of Fig. 2: the sampled-data closed loop as one numba kernel.

Timing (a Simulink fixed-step model with a discrete controller): the plant is integrated at
``dt_plant`` (implicit friction around RK4, :mod:`fitsmc.plant`); every
``control_period = n_sub * dt_plant`` the plant is sampled into ``bus.truth`` and
:func:`fitsmc.control.control_update` runs every block once; the actuator torque is held
(zero-order hold) until the next update.  Samples are logged every ``log_every`` plant steps
into a :class:`Log`.  A state that turns NaN/inf or exceeds the limit stops the run with a
status (:data:`ST_CODE` ...) that says at which step and joint.

:func:`fitsmc.simulation.simulate` is the Python front that validates, allocates and calls
:func:`run_loop` chunk by chunk through :func:`drive_chunks` (at the end of this module, shared
with the MuJoCo engine's loop).
"""

from __future__ import annotations

import math
import time as _time
from collections import namedtuple

import numpy as np

from ._jit import kernel
from .blocks import BLOCK_ORDER, N_TRUTH, TRUTH_Q, TRUTH_QD, TRUTH_TF, TRUTH_Z, TRUTH_ZDOT
from .control import control_update
from . import _scratch
from ._view import pin_shapes
from .arm import dynamics as dyn
from .plant import PLANT_CACHE, PLANT_ROWS, PlantWork, plant_commit, plant_solve, plant_truth
from .result import RunStatus

DIVERGENCE_LIMIT = 1e10

# run codes (RunStatus carries their labels and meanings)
STATUS_OK = RunStatus.OK.code
STATUS_DIVERGED = RunStatus.DIVERGED.code
STATUS_BLOCK_ERROR = RunStatus.BLOCK_ERROR.code
STATUS_SINGULAR = RunStatus.SINGULAR.code

#: status vector layout: [code, plant step, joint, block index, block code, samples logged,
#: logged values finite]; the last is :data:`LOG_UNCHECKED` until a loop has logged, then
#: :data:`LOG_FINITE` or, once any logged value was NaN or infinite, :data:`LOG_NONFINITE`
ST_CODE, ST_STEP, ST_JOINT, ST_BLOCK, ST_BCODE, ST_NLOG, ST_FINITE = range(7)
STATUS_SIZE = 7
LOG_UNCHECKED, LOG_FINITE, LOG_NONFINITE = 0, 1, 2
#: where the blocks' inline codes start in :func:`run_loop`'s ``iconf`` (one code per block after it)
ICONF_INLINE = 5
ICONF_SIZE = ICONF_INLINE + len(BLOCK_ORDER)
#: ``fconf = [dt_plant, t0, limit, truth_rows]``: the leading rows of ``truth`` that blocks read
#: (:func:`fitsmc.blocks.truth_rows_read`); dz/dt and T_F are sampled only when they are among
#: them, and a 3-entry fconf samples every row
FCONF_TRUTH = 3
# numba checks no bounds: vectors of the layouts before ST_FINITE and the inline codes (6 and 5
# entries) would be written and read past their ends, so run_loop refuses them
_SHORT_STATUS = f"run_loop: status must have STATUS_SIZE = {STATUS_SIZE} entries (layout ST_CODE ... ST_FINITE)"
_SHORT_ICONF = (f"run_loop: iconf must have ICONF_INLINE + len(BLOCK_ORDER) = {ICONF_SIZE} entries "
                "([n_sub, n_control_steps, log_every, start_step, last_chunk] and the blocks' inline codes)")
_NO_SCRATCH = "run_loop: out of memory for the plant step's scratch (fitsmc.loop.local_plant_work)"

#: the logged series, one row per sample (K samples, n joints, k controller signals)
#: (``tau_cmd`` is the controller's commanded torque, before the actuator's limits: ``tau`` is applied)
Log = namedtuple("Log", ("time", "q", "qd", "z", "tau", "friction", "ref", "q_meas", "obs", "tf_hat", "sig",
                         "tau_cmd"))


def make_log(n_samples: int, n: int, n_signals: int, fill: float = 0.0) -> Log:
    """:class:`Log` buffers filled with ``fill``: ``time`` (K,), ``ref`` (K, 3, n), ``obs`` (K, 2,
    n), ``sig`` (K, max(k, 1), n), every other series (K, n).

    The series are C-contiguous views of one allocation.  One buffer of the paper run's size
    (29 MB) gets transparent huge pages from NumPy (``madvise`` above 4 MB), twelve separate
    1.6 MB arrays do not: their first writes in the loop took one page fault per 4 kB (measured:
    14 ms against 1.1 ms to touch 29 MB on this VM, most of the paper run's logging cost).
    A result holds only samples the loop wrote whole (``tests/test_simulation.py`` runs it on a
    NaN-filled log); an uninitialised buffer (``np.empty``) was not faster: the paper run read
    1.015 of the zeroed one's time (``benchmarks/ab_trees.py``)."""
    K = int(n_samples)
    k = max(int(n_signals), 1)
    shapes = {f: (K, n) for f in Log._fields}
    shapes.update(time=(K,), ref=(K, 3, n), obs=(K, 2, n), sig=(K, k, n))
    sizes = [int(np.prod(shapes[f])) for f in Log._fields]
    buf = np.zeros(sum(sizes)) if fill == 0.0 else np.full(sum(sizes), float(fill))
    out, o = [], 0
    for f, size in zip(Log._fields, sizes):
        out.append(buf[o:o + size].reshape(shapes[f]))
        o += size
    return Log(*out)


# the loop's small helpers are inlined at numba-IR level: one call site each, so they are typed
# once either way, without a compile unit of their own (measured: ~0.4 s of the first JIT)
@kernel(inline="always", refcount=False)
def _check_state(q, qd, z, limit):
    """Index of the first joint whose state is non-finite or beyond ``limit``, or -1."""
    for i in range(q.shape[0]):
        a = q[i]
        b = qd[i]
        c = z[i]
        # written so that NaN fails every comparison
        if not (abs(a) <= limit and abs(b) <= limit and abs(c) <= limit):
            return i
    return -1


@kernel(inline="always", refcount=False)
def _log_sample(k, t, q, qd, z, bus, log):
    """Write sample ``k``: the plant state, the bus signals and the time ``t`` [s]; returns True
    when every value written is finite (the check costs a compare per value, where the values
    are in registers; :func:`fitsmc.result.sanity_checks` then skips its NumPy pass over the
    log, measured at 5 ms of the paper run's 21 ms after the kernel)."""
    n = q.shape[0]
    log.time[k] = t
    ok = abs(t) < np.inf
    for i in range(n):
        a = q[i]
        b = qd[i]
        c = z[i]
        d = bus.tau[i]
        e = bus.tau_cmd[i]
        f = bus.friction[i]
        g = bus.q_meas[i]
        h = bus.tf_hat[i]
        log.q[k, i] = a
        log.qd[k, i] = b
        log.z[k, i] = c
        log.tau[k, i] = d
        log.tau_cmd[k, i] = e
        log.friction[k, i] = f
        log.q_meas[k, i] = g
        log.tf_hat[k, i] = h
        # NaN fails every comparison; |x| < inf is False for NaN and +-inf alike
        ok = ok and (abs(a) < np.inf and abs(b) < np.inf and abs(c) < np.inf and abs(d) < np.inf
                     and abs(e) < np.inf and abs(f) < np.inf and abs(g) < np.inf and abs(h) < np.inf)
        for r in range(3):
            x = bus.ref[r, i]
            log.ref[k, r, i] = x
            ok = ok and abs(x) < np.inf
        for r in range(2):
            x = bus.obs[r, i]
            log.obs[k, r, i] = x
            ok = ok and abs(x) < np.inf
        for r in range(bus.sig.shape[0]):
            x = bus.sig[r, i]
            log.sig[k, r, i] = x
            ok = ok and abs(x) < np.inf
    return ok


# ------------------------------------------------------------------ the joint count as a constant
def joint_count(n: int) -> tuple:
    """:func:`run_loop`'s ``joints`` for an ``n``-joint arm: ``n`` zeros, whose numba type
    (``UniTuple(int64, n)``) carries ``n``.  The loop is compiled once per joint count, with
    ``n = len(joints)`` a constant: every argument's shape is pinned to it (:func:`pin_arguments`),
    so that LLVM knows each loop bound and index stride of the plant step, the dynamics inlined
    into it and the logging (``benchmarks/ab_trees.py`` against the same loop with ``n`` read
    from the arrays: kernel scenario 0.84-0.90 and paper run 0.87-0.91 of the time, bit for bit
    the same trajectories; the hand-fused kernel with ``n = 4`` written in ran in 0.83 of its
    time).  The price is one loop compile per joint count (``fitsmc warmup`` compiles 1 to 7)."""
    n = int(n)
    if n < 1:
        raise ValueError(f"run_loop: an arm has at least 1 joint, got {n}")
    return (0,) * n


#: the message when an array of the loop has another number of joints than ``joints``
_OTHER_JOINTS = "run_loop: every array must have the len(joints) joints the loop is compiled for (joint_count)"


@kernel(inline="always", refcount=False)
def pin_arguments(n, arm, fric, stop, q, qd, z, bus, log):
    """The loop's arrays with their joint axis pinned to ``n`` (:func:`fitsmc._view.pin_shapes`:
    the same arrays; ValueError when one has another number of joints): the arm model
    (:class:`fitsmc.arm.chain.ArmModel`, its fields in order), the friction model (eight (n,)
    rows), the end stops (4, n), the state, the bus (:func:`fitsmc.control.make_bus`) and the log
    (:func:`make_log`)."""
    K = log.time.shape[0]
    k = bus.sig.shape[0]
    arm, bad_arm = pin_shapes(arm, dyn.model_shapes(n))
    fric, bad_fric = pin_shapes(fric, ((n,), (n,), (n,), (n,), (n,), (n,), (n,), (n,)))
    state, bad_state = pin_shapes((stop, q, qd, z), ((4, n), (n,), (n,), (n,)))
    # Bus: ref, truth, q_meas, obs, tf_hat, tau_cmd, fb_new, sig, tau, fb, friction
    bus, bad_bus = pin_shapes(bus, ((3, n), (N_TRUTH, n), (n,), (2, n), (n,), (n,), (n,), (k, n), (n,), (n,), (n,)))
    # Log: time, q, qd, z, tau, friction, ref, q_meas, obs, tf_hat, sig, tau_cmd
    log, bad_log = pin_shapes(log, ((K,), (K, n), (K, n), (K, n), (K, n), (K, n), (K, 3, n), (K, n), (K, 2, n),
                                    (K, n), (K, log.sig.shape[1], n), (K, n)))
    if bad_arm or bad_fric or bad_state or bad_bus or bad_log:
        raise ValueError(_OTHER_JOINTS)
    return arm, fric, state[0], state[1], state[2], state[3], bus, log


@kernel(inline="always", refcount=False)
def local_plant_work(stop, n):
    """A :class:`PlantWork` for ``n`` joints with the end stops ``stop`` (borrowed) whose scratch
    the calling kernel owns: zeroed arrays from :mod:`fitsmc._scratch`, which LLVM knows overlap nothing else
    (callgrind, kernel scenario: 25,374 -> 24,502 instructions of the loop's code per plant
    step, bit for bit the same trajectory).  Release it with
    :func:`free_plant_work` before returning; returns ``(work, ok)``, ``ok`` False when an
    allocation failed (every array is then released already)."""
    arm = dyn.ArmWork(_scratch.zeros3(n + 1, 3, 3), _scratch.zeros2(n + 1, 3), _scratch.zeros2(n, 3),
                      _scratch.zeros3(n, 3, 3), _scratch.zeros2(n, 3), _scratch.zeros2(n, 3),
                      _scratch.zeros2(n, 3), _scratch.zeros2(n, 3), _scratch.zeros2(n, n),
                      _scratch.zeros2(n, n), _scratch.zeros1(n), _scratch.zeros2(8, 3))
    lw = PlantWork(arm, _scratch.zeros2(PLANT_ROWS, n), _scratch.zeros3(3, n, n), stop)
    ok = not _scratch.any_null((arm.R, arm.o, arm.c, arm.Iw, arm.om, arm.al, arm.F, arm.N, arm.M, arm.L, arm.h,
                                arm.v3, lw.buf, lw.mat))
    if not ok:
        free_plant_work(lw)
    else:
        # the friction cache starts empty (plant_solve)
        for i in range(n):
            lw.buf[PLANT_CACHE, i] = np.nan
    return lw, ok


@kernel(inline="always", refcount=False)
def free_plant_work(lw):
    """Release the scratch of :func:`local_plant_work` (not its end stops, which it borrowed)."""
    a = lw.arm
    _scratch.free_all((a.R, a.o, a.c, a.Iw, a.om, a.al, a.F, a.N, a.M, a.L, a.h, a.v3, lw.buf, lw.mat))


@kernel(refcount=False, python=True)
def run_loop(arm, fric, pw, q, qd, z, steps, params, states, bus, iconf, fconf, log, status, joints):
    """Run ``iconf[1]`` control periods of the closed loop in place; see the module docstring.

    ``pw`` a :class:`fitsmc.plant.PlantWork` that lends its end stops (the loop steps the plant
    on scratch of its own, :func:`local_plant_work`, allocated per call and zeroed, so nothing
    carries over between calls but ``q, qd, z``, the states and the bus).
    ``steps``/``params``/``states`` are 6-tuples in :data:`fitsmc.blocks.BLOCK_ORDER` (as
    :func:`fitsmc.control.control_update` takes them); ``bus`` a :class:`fitsmc.control.Bus`
    that persists between calls; ``iconf = [n_sub, n_control_steps, log_every, start_step,
    last_chunk, inline codes of the six blocks]`` (:data:`ICONF_INLINE`,
    :func:`fitsmc.control.inline_codes`), ``fconf = [dt_plant, t0, limit, truth_rows]``
    (:data:`FCONF_TRUTH`: rows dz/dt and T_F of ``bus.truth`` are NaN unless they are read); ``log`` a preallocated :class:`Log`;
    ``status`` in/out (layout :data:`ST_CODE` ..., ``status[ST_NLOG]`` = samples logged so far,
    ``status[ST_FINITE]`` whether every logged value so far was finite); ``joints``
    :func:`joint_count` of the arm (ValueError when an array has another number of joints).
    Calling it chunk by chunk gives bitwise the same result as one call.
    """
    if status.shape[0] < STATUS_SIZE:
        raise ValueError(_SHORT_STATUS)
    if iconf.shape[0] < ICONF_SIZE:
        raise ValueError(_SHORT_ICONF)
    # n a compile-time constant, and every joint axis pinned to it (joint_count)
    n = len(joints)
    arm, fric, stop, q, qd, z, bus, log = pin_arguments(n, arm, fric, pw.stop, q, qd, z, bus, log)
    # the plant's scratch is this call's own (local_plant_work): LLVM then knows it
    # overlaps no argument; ``pw`` lends its end stops.  Every path below ends at its release
    lw, ok = local_plant_work(stop, n)
    if not ok:
        raise MemoryError(_NO_SCRATCH)
    truth = bus.truth
    tau = bus.tau
    tf = bus.friction
    ref_f = steps[0]
    ref_p = params[0]
    n_sub = iconf[0]
    n_ctl = iconf[1]
    log_every = iconf[2]
    step = iconf[3]
    dt = fconf[0]
    t0 = fconf[1]
    limit = fconf[2]
    # the friction rows of the truth only when a block reads them (fconf[3], see below)
    full_truth = fconf.shape[0] <= FCONF_TRUTH or fconf[FCONF_TRUTH] > TRUTH_ZDOT
    inline = iconf[ICONF_INLINE:]
    n_log_max = log.time.shape[0]
    k_log = status[ST_NLOG]
    finite = status[ST_FINITE] != LOG_NONFINITE
    code = 0
    # one call site per kernel (each site of a kernel taking model tuples costs compile time,
    # measured with numba's compile events): the final sample is the extra pass kc == n_ctl,
    # which solves one plant step for its friction, logs and commits nothing
    for kc in range(n_ctl + 1):
        final = kc == n_ctl
        if final:
            # final sample (state after the last step) when it falls on the log grid
            if not (iconf[4] != 0 and step % log_every == 0 and k_log < n_log_max):
                break
        else:
            t = t0 + step * dt
            # sample the plant, then one control update: every block once, in Fig. 2's order
            if full_truth or step == 0:
                plant_truth(fric, q, qd, z, truth)
            else:
                # the state rows; dz/dt and T_F stay NaN (below)
                for i in range(n):
                    truth[TRUTH_Q, i] = q[i]
                    truth[TRUTH_QD, i] = qd[i]
                    truth[TRUTH_Z, i] = z[i]
            if step == 0:
                # the friction signal starts as the plant's friction at t0
                for i in range(n):
                    tf[i] = truth[TRUTH_TF, i]
                if not full_truth:
                    # no block reads them (Block.truth_rows): not sampled (an exp and a power per
                    # joint, 2 % of the kernel scenario's instructions), and NaN
                    for r in range(TRUTH_ZDOT, truth.shape[0]):
                        for i in range(n):
                            truth[r, i] = np.nan
            blk, bc = control_update(t, steps, params, states, bus, inline)
            if blk >= 0:
                status[ST_CODE] = STATUS_BLOCK_ERROR
                status[ST_STEP] = step
                status[ST_BLOCK] = blk
                status[ST_BCODE] = bc
                code = 2
                break
        for j in range(1 if final else n_sub):
            # solve the step first, so the friction over it is known when logging
            sing = plant_solve(arm, fric, lw, q, qd, z, tau, dt, tf)
            if final or (step % log_every == 0 and k_log < n_log_max):
                # the state at the start of this plant step with the torques acting over it; the
                # reference at this very instant (between control updates the controller holds its
                # sample, but tracking errors are against the trajectory; at t_final itself, a
                # final error against the last control update's sample was wrong on every moving
                # reference); q_meas, estimates and torque stay those of the last control update
                if final or j > 0:
                    ref_f(ref_p, t0 + step * dt, bus.ref)
                if not _log_sample(k_log, t0 + step * dt, q, qd, z, bus, log):
                    finite = False
                k_log += 1
            if final:
                break
            plant_commit(lw, q, qd, z)
            step += 1
            bad = _check_state(q, qd, z, limit)
            if bad >= 0 or sing != 0:
                status[ST_CODE] = STATUS_DIVERGED if bad >= 0 else STATUS_SINGULAR
                status[ST_JOINT] = bad if bad >= 0 else 0
                code = 1
                break
        if code != 0 or final:
            break
    status[ST_STEP] = step
    status[ST_NLOG] = k_log
    status[ST_FINITE] = LOG_FINITE if finite else LOG_NONFINITE
    free_plant_work(lw)
    return code


# ============================================================================ the chunked driver
#: wall time one kernel call aims at, so that Ctrl-C is honoured between calls
CHUNK_WALL_TIME = 0.2


def _next_chunk(prev_k: int, prev_wall: float, target: float, remaining: int) -> int:
    """Control updates in the next kernel call: ``target`` seconds at the last call's rate,
    at most 8x the last call (a first call that compiled, or a fast transient, must not make
    the next one huge), at least 1."""
    if not math.isfinite(target):
        return remaining
    k = 8 * prev_k if prev_wall <= 0 else int(prev_k * target / prev_wall)
    return max(1, min(k, 8 * prev_k, remaining))


def drive_chunks(call, *, n_ctl: int, n_sub: int, log_every: int, status, bar=None,
                 chunk_wall_time: float = CHUNK_WALL_TIME, extra=()) -> tuple[int, int]:
    """Run ``n_ctl`` control updates as successive kernel calls ``call(iconf) -> code`` (both
    engines' loops take ``iconf = [n_sub, k, log_every, start_step, last_chunk, *extra]``; the
    loop's ``extra`` are the blocks' inline codes), so that Python
    sees a KeyboardInterrupt between two calls; the first call is one update (it may include
    loading the compiled kernel), later ones aim at ``chunk_wall_time`` seconds (all at once when
    it is not finite).  Returns ``(code of the last call, number of calls)``."""
    target = chunk_wall_time if math.isfinite(chunk_wall_time) else math.inf
    done, step0, calls, code = 0, 0, 0, 0
    k = 1 if math.isfinite(target) else n_ctl
    while done < n_ctl:
        last = done + k >= n_ctl
        iconf = np.array([n_sub, k, log_every, step0, 1 if last else 0, *extra], dtype=np.int64)
        c0 = _time.perf_counter()
        code = call(iconf)
        calls += 1
        done += k
        if bar is not None:
            bar.update(int(status[ST_STEP]) - step0)
        step0 = int(status[ST_STEP])
        if code != 0:
            break
        k = _next_chunk(k, _time.perf_counter() - c0, target, n_ctl - done)
    return code, calls

"""The Python front of the closed loop: :func:`simulate` validates, sizes, allocates and calls
the loop kernel (:func:`fitsmc.loop.run_loop`) chunk by chunk, then wraps the log in a
:class:`fitsmc.result.SimResult`.

Where things live (one reason to change each): the loop kernel in :mod:`fitsmc.loop`, the one
control update it shares with deployment in :mod:`fitsmc.control`, the result object, its I/O
and the JSON helpers in :mod:`fitsmc.result` (re-exported here, so ``from fitsmc.simulation
import SimResult, to_jsonable, config_hash`` keeps working), the memory estimate below.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from . import jit_parallel
from ._jit import block_step, resolved_entry
from .blocks import BLOCK_ORDER, error_text, truth_rows_read
from .control import inline_codes, make_bus
from .loop import (CHUNK_WALL_TIME, DIVERGENCE_LIMIT, ICONF_SIZE, LOG_FINITE, ST_BCODE, ST_BLOCK, ST_CODE, ST_FINITE,
                   ST_JOINT, ST_NLOG, ST_STEP, STATUS_SIZE, _check_state, _log_sample, drive_chunks, joint_count, make_log,
                   run_loop)
from .plant import check_step, kernel_model, make_plant_work
from .result import (ESTIMATE_RATIO, FRICTION_FLOOR, RANGE_MARGIN, STATUS_BLOCK_ERROR, STATUS_DIVERGED,
                     STATUS_NAMES, STATUS_OK, STATUS_SINGULAR, VELOCITY_FLOOR, RunStatus, SanityCheck, SimResult,
                     _json_default, config_hash, environment_meta, sanity_checks, to_jsonable)

__all__ = [
    "simulate", "SimulationError", "MemoryBudgetError", "estimate_memory", "check_memory", "memory_budget_mb",
    "SimResult", "RunStatus", "SanityCheck", "sanity_checks", "to_jsonable", "config_hash", "environment_meta",
    "run_loop", "DIVERGENCE_LIMIT", "STATUS_OK", "STATUS_DIVERGED", "STATUS_BLOCK_ERROR", "STATUS_SINGULAR",
    "STATUS_NAMES", "RANGE_MARGIN", "ESTIMATE_RATIO", "VELOCITY_FLOOR", "FRICTION_FLOOR",
]
_REEXPORTED = (_check_state, _log_sample, _json_default)   # kept importable from here for old callers


#: where :func:`fitsmc.loop.run_loop` takes the blocks' step functions
LOOP_STEPS_ARG = 6


def loop_probe(model, fmodel, pw, q, qd, z, fconf, status) -> tuple:
    """Arguments of :func:`fitsmc.loop.run_loop` with the types of a run's, before its blocks'
    parameters, states, bus and log exist (numba types carry no shapes): what
    :mod:`fitsmc.jit_parallel` compiles the loop for.  ``None`` stands for the blocks' steps."""
    n = q.shape[0]
    k = len(BLOCK_ORDER)
    return (model, fmodel, pw, q, qd, z, None, (np.zeros(1),) * k, (np.zeros(1),) * k, make_bus(n, 1),
            np.zeros(ICONF_SIZE, dtype=np.int64), fconf, make_log(1, n, 1), status, joint_count(n))


# ============================================================================ Python front
class SimulationError(RuntimeError):
    """A run that did not finish; ``.result`` holds the computed prefix."""

    def __init__(self, message: str, result: "SimResult"):
        super().__init__(message)
        self.result = result


def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


# ============================================================================ memory
#: default memory budget: min(this, MEMORY_FRACTION x MemAvailable)
MEMORY_BUDGET_CAP_MB = 4096.0
MEMORY_FRACTION = 0.5
MEMORY_BUDGET_ENV = "FITSMC_MEMORY_BUDGET_MB"
#: float64 (samples, joints) series the loop logs besides time and the controller signals: q, qd,
#: z, tau, friction, q_ref/qd_ref/qdd_ref (3), q_meas, q_hat/qd_hat (2), friction_hat, tau_cmd
_LOG_SERIES = 13
#: peak bytes per sample of the NN training record (fitsmc.estimator.nn.lugre_training_data:
#: excitation, bristle integration and X, y), measured with tracemalloc: 57-68 B -> 9 float64
_TRAIN_BYTES_PER_SAMPLE = 9 * 8


class MemoryBudgetError(ValueError):
    """A run whose estimated memory exceeds the budget (raised before anything is allocated)."""


def _mem_available_mb() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    try:
        import os

        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (AttributeError, ValueError, OSError):
        return None


def memory_budget_mb(budget: float | None = None) -> tuple[float, str]:
    """The memory budget [MiB] and where it came from.

    Order: the explicit ``budget`` (``[sim] memory_budget_mb``), then the environment variable
    ``FITSMC_MEMORY_BUDGET_MB``, then ``min(4096 MiB, 50 % of MemAvailable)``.
    """
    import os

    if budget is not None:
        return float(budget), "sim.memory_budget_mb"
    env = os.environ.get(MEMORY_BUDGET_ENV)
    if env is not None and env.strip():
        try:
            val = float(env)
        except ValueError:
            val = float("nan")
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{MEMORY_BUDGET_ENV} = {env[:40]!r} must be a number of MiB > 0")
        return val, MEMORY_BUDGET_ENV
    avail = _mem_available_mb()
    if avail is None:
        return MEMORY_BUDGET_CAP_MB, f"default {MEMORY_BUDGET_CAP_MB:g} MiB"
    return min(MEMORY_BUDGET_CAP_MB, MEMORY_FRACTION * avail), (
        f"default min({MEMORY_BUDGET_CAP_MB:g} MiB, {MEMORY_FRACTION:.0%} of {avail:.0f} MiB available)")


def _timing(t_final, dt_plant, control_period, log_period):
    """(n_sub, n_control_updates, log_every, n_plant_steps, n_log_samples) of a run; checks
    that the periods are whole multiples of ``dt_plant``."""
    t_final = _positive("sim.t_final", t_final)
    dt_plant = _positive("sim.dt_plant", dt_plant)
    control_period = dt_plant if control_period is None else _positive("sim.control_period", control_period)
    log_period = control_period if log_period is None else _positive("sim.log_period", log_period)
    for name, val in (("sim.t_final", t_final), ("sim.control_period", control_period), ("sim.log_period", log_period)):
        # also catches an inf ratio (subnormal dt_plant), which round() below cannot take
        if not val / dt_plant <= 2e9:
            raise ValueError(f"{name} / sim.dt_plant = {val / dt_plant:.3g} steps is beyond the 2e9 limit")
    n_sub = round(control_period / dt_plant)
    if n_sub < 1 or abs(n_sub * dt_plant - control_period) > 1e-9 * control_period:
        raise ValueError(
            f"sim.control_period must be a positive integer multiple of sim.dt_plant = {dt_plant:g} s, got {control_period:g} s")
    log_every = round(log_period / dt_plant)
    if log_every < 1 or abs(log_every * dt_plant - log_period) > 1e-9 * log_period:
        raise ValueError(f"sim.log_period must be a positive integer multiple of sim.dt_plant = {dt_plant:g} s, got {log_period:g} s")
    from .config import horizon_error

    # the loop runs whole control periods and the log ends on its grid: any other horizon would be
    # simulated to a different end than the one asked for (and reported)
    for period, key, what in ((control_period, "sim.control_period", "control periods"),
                              (log_period, "sim.log_period", "log periods")):
        why = horizon_error(t_final, period, key, what)
        if why:
            raise ValueError(why)
    n_ctl = round(t_final / control_period)
    n_steps_total = n_ctl * n_sub
    if n_steps_total > 2_000_000_000:
        raise ValueError(f"sim.t_final / sim.dt_plant = {n_steps_total} steps is beyond the 2e9 limit")
    return n_sub, n_ctl, log_every, n_steps_total, n_steps_total // log_every + 1


def estimate_memory(n: int, *, t_final: float, dt_plant: float, control_period: float | None = None,
                    log_period: float | None = None, n_signals: int = 1, noise_joints: int = 0,
                    training_samples: int = 0) -> dict:
    """Bytes a run preallocates, by item, before it is allocated.

    Parameters
    ----------
    n : int
        Joints.  ``t_final``, ``dt_plant``, ``control_period``, ``log_period`` as for
        :func:`simulate`.
    n_signals : int
        Controller signals logged per joint (``len(controller.signal_names)``).
    noise_joints : int
        Joints of a noisy encoder: its seeded (updates, joints) noise table is drawn before the
        run (counted twice: the draw and its scaled copy in the block's parameters).
    training_samples : int
        Samples of the NN estimator's offline training records (``train_duration / 1e-4`` per
        distinct joint friction), at the measured peak of the record's working arrays.

    Returns
    -------
    dict
        ``logs``, ``noise``, ``training`` and ``total`` [bytes] (the :class:`SimResult` arrays
        are views of the logs), plus ``samples`` (log samples) and ``updates`` (control updates).
    """
    _, n_ctl, _, _, n_log = _timing(t_final, dt_plant, control_period, log_period)
    per_sample = 8 * (1 + n * (_LOG_SERIES + max(int(n_signals), 1)))
    out = {
        "samples": n_log, "updates": n_ctl,
        "logs": n_log * per_sample,
        "noise": 2 * 8 * n_ctl * int(noise_joints),
        "training": _TRAIN_BYTES_PER_SAMPLE * int(training_samples),
    }
    out["total"] = out["logs"] + out["noise"] + out["training"]
    return out


def check_memory(estimate: dict, budget: float | None = None) -> None:
    """Raise :class:`MemoryBudgetError` when ``estimate["total"]`` exceeds the budget
    (:func:`memory_budget_mb`); the message gives the estimate, its parts and the knobs."""
    limit, source = memory_budget_mb(budget)
    total = estimate["total"] / 2**20
    if total <= limit:
        return
    parts = ", ".join(f"{k} {estimate[k] / 2**20:.4g} MiB" for k in ("logs", "noise", "training") if estimate[k])
    raise MemoryBudgetError(
        f"the run needs about {total:.4g} MiB ({parts}; {estimate['samples']} log samples) but the memory budget "
        f"is {limit:.4g} MiB ({source}); raise sim.log_period or lower sim.t_final (or raise the budget: "
        f"sim.memory_budget_mb or {MEMORY_BUDGET_ENV})")


def simulate(arm, friction, *, reference, controller, observer=None, estimator=None, sensor=None,
             actuator=None, t_final: float, dt_plant: float, control_period: float | None = None,
             log_period: float | None = None, q0=None, qd0=None, z0=None, t0: float = 0.0,
             throw: bool = True, config: dict | None = None, seed: int | None = None,
             progress: bool = False, memory_budget_mb: float | None = None,
             chunk_wall_time: float = CHUNK_WALL_TIME, engine: str = "fitsmc",
             joint_stops=None) -> SimResult:
    """Simulate the sampled-data closed loop of Fig. 2.

    Parameters
    ----------
    arm : fitsmc.Arm
        The *true* plant arm.
    friction : fitsmc.friction.LuGre
        The plant friction (``enabled=False`` for a frictionless arm).
    reference, controller, observer, estimator, sensor, actuator : Block
        Block instances (see :mod:`fitsmc.blocks`); observer/estimator/sensor/actuator default
        to the true-state observer, no friction compensation, an ideal encoder and an ideal
        actuator.
    t_final : float
        Duration [s]. ``dt_plant`` plant step [s]; ``control_period`` [s] an integer multiple
        of ``dt_plant`` (default ``dt_plant``); ``log_period`` [s] multiple of ``dt_plant``
        (default ``control_period``).
    q0, qd0, z0 : array, optional
        Initial plant state (default zeros).
    throw : bool
        Raise :class:`SimulationError` (with ``.result``) when the run fails; ``False`` returns
        the result with ``success == False``.
    progress : bool
        Show a progress bar with an ETA.
    memory_budget_mb : float, optional
        Refuse (:class:`MemoryBudgetError`, before allocating) a run whose
        :func:`estimate_memory` exceeds this many MiB; default :func:`memory_budget_mb`
        (``FITSMC_MEMORY_BUDGET_MB`` or min(4096 MiB, 50 % of the available memory)).
    chunk_wall_time : float
        Wall time [s] each kernel call aims at (sized from the measured rate), so that Ctrl-C
        is honoured between calls; ``math.inf`` runs the loop in one call.  Chunked and single
        calls give bitwise identical results.
    engine : {"fitsmc", "mujoco"}
        The plant: fitsmc's (:mod:`fitsmc.plant`) or MuJoCo's integrator on the arm's URDF with
        LuGre as a generalised force (:mod:`fitsmc.plant_mujoco`; the optional ``[mujoco]`` extra).
    joint_stops : (4, n) array, optional
        End stops of the plant (:func:`fitsmc.arm.stops.end_stops`: lower, upper, stiffness,
        damping); None = the limits are not enforced.

    Notes
    -----
    Before reading parameters, every block's ``prepare(n_control_updates, control_period)``
    (:meth:`fitsmc.blocks.Block.prepare`, a no-op by default) is called, so a block can build
    run-length data in Python, e.g. the encoder's seeded noise table.
    """
    from .arm import Arm
    from .estimator import NoCompensation
    from .friction import LuGre
    from .observer import TrueState
    from .sensors import IdealActuator, IdealEncoder

    if not isinstance(arm, Arm):
        raise TypeError(f"arm must be a fitsmc.Arm, got {type(arm).__name__}")
    if not isinstance(friction, LuGre):
        raise TypeError(f"friction must be a fitsmc.friction.LuGre, got {type(friction).__name__}")
    if isinstance(t0, bool) or not isinstance(t0, (int, float, np.integer, np.floating)) or not math.isfinite(t0):
        raise ValueError(f"t0 must be a finite time [s], got {t0!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise TypeError(f"seed must be None or an integer >= 0, got {seed!r}")
    if seed is not None and seed < 0:
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    if engine not in ("fitsmc", "mujoco"):
        raise ValueError(f"plant.engine must be \"fitsmc\" or \"mujoco\", got {engine!r}")
    n = arm.n
    if friction.n != n:
        raise ValueError(f"friction has {friction.n} joints but the arm has {n}")
    n_sub, n_ctl, log_every, n_steps_total, n_log = _timing(t_final, dt_plant, control_period, log_period)
    t_final = float(t_final)
    dt_plant = float(dt_plant)
    control_period = dt_plant * n_sub if control_period is None else float(control_period)
    log_period = control_period if log_period is None else float(log_period)
    if memory_budget_mb is not None:
        memory_budget_mb = _positive("sim.memory_budget_mb", memory_budget_mb)
    if isinstance(chunk_wall_time, bool) or not isinstance(chunk_wall_time, (int, float)) or not chunk_wall_time > 0:
        raise ValueError(f"chunk_wall_time must be > 0 s (math.inf: one kernel call), got {chunk_wall_time!r}")

    def vec(name, v):
        if v is None:
            return np.zeros(n)
        if np.iscomplexobj(v):
            raise TypeError(f"{name} must be real angles/rates, got complex values")
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be {n} finite numbers, got {v!r}") from None
        if a.shape != (n,):
            raise ValueError(f"{name} must have length {n}, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a.tolist()}")
        return np.ascontiguousarray(a.copy())

    q = vec("q0", q0)
    qd = vec("qd0", qd0)
    if joint_stops is not None:
        joint_stops = np.asarray(joint_stops, dtype=np.float64)
        if joint_stops.shape != (4, n) or np.any(np.isnan(joint_stops)) or np.any(joint_stops[2:] < 0):
            raise ValueError(f"joint_stops must be fitsmc.arm.stops.end_stops rows (4, {n}) with k, c >= 0")
    check_step(arm, friction, dt_plant, q, joint_stops)     # the plant's accuracy bound, from the model
    z = vec("z0", z0)
    zb = friction.z_bound()
    if np.any(np.abs(z) > zb * (1 + 1e-12)):
        raise ValueError(f"z0 must satisfy |z0| <= tau_static/sigma0 = {zb.tolist()} rad, got {z.tolist()}")
    observer = observer if observer is not None else TrueState(n)
    estimator = estimator if estimator is not None else NoCompensation(n)
    sensor = sensor if sensor is not None else IdealEncoder(n)
    actuator = actuator if actuator is not None else IdealActuator(n)
    blocks = (reference, sensor, observer, estimator, controller, actuator)
    for b, kind in zip(blocks, BLOCK_ORDER):
        if getattr(b, "kind", None) != kind:
            raise TypeError(f"{kind} must be a {kind} block, got {type(b).__name__}")
        if getattr(b, "n", n) != n:
            raise ValueError(f"{kind} {b.name!r} is built for {b.n} joints, the arm has {n}")
    # estimate what this run preallocates before any of it is allocated (a block such as the
    # encoder reports its run-length data through an optional memory_bytes(n_updates) hook)
    sig_names = tuple(controller.signal_names)
    est_mem = estimate_memory(n, t_final=t_final, dt_plant=dt_plant, control_period=control_period,
                              log_period=log_period, n_signals=len(sig_names))
    for b in blocks:
        hook = getattr(b, "memory_bytes", None)
        if hook is not None:
            est_mem["noise"] += int(hook(n_ctl))
    est_mem["total"] = est_mem["logs"] + est_mem["noise"] + est_mem["training"]
    check_memory(est_mem, memory_budget_mb)
    # on an empty cache and an idle second core, the blocks' cfuncs compile in a child process
    # from here on, while this one compiles the plant and the loop (fitsmc.jit_parallel); the
    # loop's argument types do not depend on the run's values, so placeholders give them now
    # the truth rows dz/dt and T_F are sampled only when a block reads them (Block.truth_rows)
    fconf = np.array([dt_plant, float(t0), DIVERGENCE_LIMIT, float(truth_rows_read(blocks))])
    status = np.zeros(STATUS_SIZE, dtype=np.int64)
    pw = make_plant_work(n, joint_stops)
    # writable copies, so that the plant shares the blocks' compiled kernels (kernel_model)
    model = kernel_model(arm.model)
    fmodel = kernel_model(friction.model)
    probe = loop_probe(model, fmodel, pw, q, qd, z, fconf, status)
    parallel = jit_parallel.start(blocks, run_loop, probe, LOOP_STEPS_ARG, n, engine=engine)
    try:
        # hook: blocks that need the run length (a sensor's pre-drawn, seeded noise table) build
        # it in Python before their parameters are read; Block.prepare is a no-op by default
        for b in blocks:
            prepare = getattr(b, "prepare", None)
            if prepare is not None:
                prepare(n_ctl, control_period)
        if parallel is not None:
            jit_parallel.compile_loop(run_loop, probe, LOOP_STEPS_ARG, blocks, parallel)
            parallel.join()
    finally:
        if parallel is not None:
            parallel.cancel()
    params = tuple(np.ascontiguousarray(b.params(), dtype=np.float64) for b in blocks)
    states = tuple(np.ascontiguousarray(b.initial_state(q.copy(), t0), dtype=np.float64) for b in blocks)
    log = make_log(n_log, n, len(sig_names))
    bus = make_bus(n, len(sig_names))
    # each block's step compiled for this joint count, as the loop is (fitsmc._per_count)
    steps = tuple(block_step(b, n) for b in blocks)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_steps_total, unit="step", unit_scale=True, desc="simulate", leave=False,
                   disable=None, dynamic_ncols=True)
    # the loop runs in chunks of about chunk_wall_time seconds, sized from the measured rate, so
    # that Python sees a KeyboardInterrupt between two kernel calls (numba code cannot be
    # interrupted); chunked and single calls are bitwise identical
    wall0 = _time.perf_counter()
    if engine == "mujoco":
        from .plant_mujoco import run_mujoco

        # the same blocks against MuJoCo's mj_step, in chunks; fills log and status alike
        mj_warnings: list = []
        run_mujoco(arm, friction, q, qd, z, steps, params, states, bus, n_sub=n_sub, n_ctl=n_ctl,
                   log_every=log_every, dt=dt_plant, t0=float(t0), log=log, status=status, bar=bar,
                   chunk_wall_time=chunk_wall_time, warnings=mj_warnings,
                   # [plant] joint_limits on MuJoCo: MuJoCo's own limit constraint (default solref/solimp),
                   # not fitsmc's end stops (docs/robots.md compares the two)
                   joint_limits=joint_stops is not None)
        n_calls = 1
    else:
        entry = []
        joints = joint_count(n)

        def call(iconf):
            # the first chunk through the dispatcher, the later ones (the same argument types)
            # through the overload it resolved to (_jit.resolved_entry)
            if entry:
                return entry[0](model, fmodel, pw, q, qd, z, steps, params, states, bus, iconf, fconf, log, status,
                                joints)
            args = (model, fmodel, pw, q, qd, z, steps, params, states, bus, iconf, fconf, log, status, joints)
            code = run_loop(*args)
            fast = resolved_entry(run_loop, args)
            if fast is not None:
                entry.append(fast)
            return code

        _code, n_calls = drive_chunks(call, n_ctl=n_ctl, n_sub=n_sub, log_every=log_every, status=status, bar=bar,
                                      chunk_wall_time=chunk_wall_time, extra=inline_codes(blocks))
    if bar is not None:
        bar.close()
    wall = _time.perf_counter() - wall0
    k = int(status[ST_NLOG])
    code = int(status[ST_CODE])
    names = BLOCK_ORDER
    if code == STATUS_OK:
        msg = f"finished {n_steps_total} plant steps ({n_steps_total * dt_plant:.12g} s) in {wall:.3f} s"
    elif code in (STATUS_DIVERGED, STATUS_SINGULAR):
        stp = int(status[ST_STEP])
        j = int(status[ST_JOINT])
        what = "state became non-finite or exceeded 1e10" if code == STATUS_DIVERGED else "mass matrix lost positive definiteness"
        state_ok = all(math.isfinite(float(x[j])) and abs(float(x[j])) <= DIVERGENCE_LIMIT for x in (q, qd, z))
        if code == STATUS_DIVERGED and engine == "mujoco" and state_ok:
            # mj_end's second test: the state is still bounded, MuJoCo's acceleration is not
            what = ("MuJoCo's acceleration qacc became non-finite or exceeded 1e10 (its instability test"
                    + (f": {mj_warnings[0]}" if mj_warnings else "") + ")")
        msg = (f"diverged at plant step {stp} (t = {t0 + stp * dt_plant:.6g} s), joint {j} "
               f"({arm.joint_names[j]}): {what}; q = {q[j]:.6g} rad, qd = {qd[j]:.6g} rad/s, z = {z[j]:.6g} rad")
    else:
        bi = int(status[ST_BLOCK])
        stp = int(status[ST_STEP])
        blk = blocks[bi]
        msg = (f"{names[bi]} block {blk.name!r} returned error code {int(status[ST_BCODE])} at plant step {stp} "
               f"(t = {t0 + stp * dt_plant:.6g} s): {error_text(blk, status[ST_BCODE])}")
    lg = type(log)(*(a[:k] for a in log))
    cfg = dict(config) if config is not None else {}
    meta = environment_meta()
    meta.update({
        "config_hash": config_hash(cfg), "seed": seed, "wall_time_s": wall,
        "plant_steps": int(status[ST_STEP]) if code else n_steps_total, "kernel_calls": n_calls,
        "engine": engine, **({"mujoco_warnings": mj_warnings} if engine == "mujoco" else {}),
        "memory_estimate_bytes": int(est_mem["total"]),
        "dt_plant": dt_plant, "control_period": control_period, "log_period": log_period,
        "blocks": {nm: b.describe() for nm, b in zip(names, blocks)},
        "reads_truth": [nm for nm, b in zip(names, blocks) if b.reads_truth],
    })
    res = SimResult(
        time=lg.time, q=lg.q, qd=lg.qd, z=lg.z, tau=lg.tau, friction=lg.friction, q_ref=lg.ref[:, 0],
        qd_ref=lg.ref[:, 1], qdd_ref=lg.ref[:, 2], q_meas=lg.q_meas, q_hat=lg.obs[:, 0], qd_hat=lg.obs[:, 1],
        friction_hat=lg.tf_hat, signals={nm: lg.sig[:, i] for i, nm in enumerate(sig_names)}, joint_names=arm.joint_names,
        status=STATUS_NAMES[code], message=msg, config=cfg, meta=meta,
    )
    # the controller's command before the actuator's limits, beside the applied res.tau
    res.signals["tau_command"] = lg.tau_cmd
    if getattr(actuator, "has_disturbance", False):
        # res.tau is the drive torque plus the external disturbance; keep the disturbance beside
        # it on every path (the API too), so the metrics of the drive never count it
        res.signals["disturbance"] = actuator.logged_disturbance(res)
    res.meta["sanity"] = []
    if code == STATUS_OK:
        # monitors on the finished log (Drake style: checks outside the components)
        # the loop checked every value it logged (status[ST_FINITE]); the series computed here
        # after it (an actuator's disturbance) are scanned
        logged = set()
        if int(status[ST_FINITE]) == LOG_FINITE:
            logged = {*SimResult.ARRAYS, *(f"signal {nm}" for nm in sig_names), "signal tau_command"}
            if getattr(actuator, "has_disturbance", False):
                logged.discard("signal disturbance")
        fails = sanity_checks(res, arm, known_finite=logged)
        res.meta["sanity"] = fails
        if fails:
            res.status = RunStatus.SUSPECT.label
            res.message = (f"{RunStatus.SUSPECT.label}: " + "; ".join(f["message"] for f in fails[:4])
                           + (f"; and {len(fails) - 4} more" if len(fails) > 4 else "") + f" ({msg})")
            code = RunStatus.SUSPECT.code
    if code != STATUS_OK and throw:
        raise SimulationError(res.message, res)
    return res

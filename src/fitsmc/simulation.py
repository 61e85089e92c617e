"""The hall of Fig. 2: the sampled-data closed loop as one numba kernel, and its Python front.

Timing (a Simulink fixed-step model with a discrete controller): the plant is integrated at
``dt_plant`` (implicit friction around RK4, :mod:`fitsmc.plant`, up to its accurate step); every ``control_period = n_sub * dt_plant`` the blocks run once, in the order
reference -> sensor -> observer -> estimator -> controller -> actuator, and the actuator torque
is held (zero-order hold) until the next update.  Samples are logged every ``log_every`` plant
steps.  A state that turns NaN/inf or exceeds ``1e10`` stops the run; the result keeps the prefix
and says at which step, time and joint it happened.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time as _time
import types
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from . import __version__
from ._jit import kernel
from .blocks import N_TRUTH
from .plant import check_step, make_plant_work, plant_commit, plant_solve, plant_truth

DIVERGENCE_LIMIT = 1e10



class RunStatus(Enum):
    """The status of a run (``SimResult.status`` holds the ``label``); diffrax ``RESULTS`` style:
    each member carries its kernel code, its label and what it means."""

    OK = (0, "ok", "finished; every sanity check passed")
    DIVERGED = (1, "diverged", "a state became non-finite or exceeded the divergence limit")
    BLOCK_ERROR = (2, "block error", "a block returned an error code")
    SINGULAR = (3, "singular mass matrix", "the mass matrix lost positive definiteness")
    SUSPECT = (4, "suspect", "finished, but a sanity check failed: the numbers do not mean what they say")

    def __init__(self, code: int, label: str, text: str):
        self.code = code
        self.label = label
        self.text = text

    @classmethod
    def from_code(cls, code: int) -> "RunStatus":
        return next(s for s in cls if s.code == code)


STATUS_OK = RunStatus.OK.code
STATUS_DIVERGED = RunStatus.DIVERGED.code
STATUS_BLOCK_ERROR = RunStatus.BLOCK_ERROR.code
STATUS_SINGULAR = RunStatus.SINGULAR.code
STATUS_NAMES = {s.code: s.label for s in RunStatus}


class SanityCheck(Enum):
    """Checks run on a finished run's log (:func:`sanity_checks`); any failure makes the run
    :attr:`RunStatus.SUSPECT`.  Each member carries its name and what it tests.

    Thresholds (why these numbers):

    * ``joint_range``: |q| beyond ``arm.limits`` by more than :data:`RANGE_MARGIN` = 0.5 rad
      (29 deg).  The plant has no joint stops, so a controller may overshoot a limit a little
      in a legitimate run; half a radian past a mechanical stop is no longer the modelled arm.
    * ``velocity_estimate``: RMS(qd_hat - qd) > max(:data:`ESTIMATE_RATIO` RMS(qd),
      :data:`VELOCITY_FLOOR`) on a joint.  An estimate of zero has an error equal to the signal;
      twice the signal means the estimate adds more wrong motion than there is motion, i.e. it
      carries no information.  The factor is 2, not 1, because an estimate merely as poor as zero
      is legitimate in a short transient (the first milliseconds of a run, before an observer has
      converged: measured up to 1.12x on 5 ms to 0.2 s test runs that are otherwise fine).  The
      floor, 0.1 rad/s, keeps a joint at rest behind a quantised encoder from failing on
      count-edge spikes (configs/realistic.toml: 0.03 to 0.2 rad/s RMS).
    * ``friction_estimate``: RMS(T_F_hat - T_F) > max(:data:`ESTIMATE_RATIO` RMS(T_F),
      :data:`FRICTION_FLOOR`) on a joint with a nonzero estimate (no compensation, T_F_hat = 0,
      is a choice, not an error); the factor as for the velocity.  The floor, 1 N m, is about
      1/7 of the Table 2 Coulomb level (6.98 N m): an error below it is small against the
      friction the controller must overcome anyway (realistic.toml: 0.9 to 1.5 N m on 6.3 to
      6.5 N m of friction).
    * ``non_finite``: a logged signal (state, torque, reference, estimates, controller
      signals) is NaN or infinite.
    """

    JOINT_RANGE = ("joint_range", "q stays within the joint range (+ 0.5 rad)")
    VELOCITY_ESTIMATE = ("velocity_estimate", "the velocity-estimate error is at most twice the velocity")
    FRICTION_ESTIMATE = ("friction_estimate", "the friction-estimate error is at most twice the friction")
    NON_FINITE = ("non_finite", "every logged signal is finite")

    def __init__(self, label: str, text: str):
        self.label = label
        self.text = text


RANGE_MARGIN = 0.5       # rad, see SanityCheck
ESTIMATE_RATIO = 2.0     # estimate error / signal, see SanityCheck
VELOCITY_FLOOR = 0.1     # rad/s, see SanityCheck
FRICTION_FLOOR = 1.0     # N m, see SanityCheck


def _rms_cols(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x * x, axis=0)) if x.shape[0] else np.zeros(x.shape[1] if x.ndim == 2 else 0)


def sanity_checks(res: "SimResult", arm) -> list:
    """The failed :class:`SanityCheck` s of a finished run, as JSON-ready dicts
    ``{"check", "joint", "value", "bound", "message"}`` (an empty list when it passes)."""
    fails = []
    names = list(res.joint_names)

    def fail(check, j, value, bound, msg):
        fails.append({"check": check.label, "joint": names[j] if j is not None else None,
                      "value": float(value), "bound": float(bound), "message": f"{check.label}: {msg}"})

    series = {k: getattr(res, k) for k in SimResult.ARRAYS}
    series.update({f"signal {k}": v for k, v in res.signals.items()})
    for k, v in series.items():
        bad = ~np.isfinite(np.asarray(v, dtype=float))
        if bad.any():
            idx = np.argwhere(bad)[0]
            j = int(idx[1]) if bad.ndim == 2 else None
            fail(SanityCheck.NON_FINITE, j, math.nan, 0.0, f"logged {k} is not finite from t = {res.time[idx[0]]:.6g} s"
                 + (f" on {names[j]}" if j is not None else ""))
    if fails:
        return fails  # the checks below would compare NaNs
    if len(res.time) == 0:
        return fails
    lim = np.asarray(arm.limits, dtype=float)
    for j in range(res.n):
        lo, hi = lim[j]
        below, above = lo - np.min(res.q[:, j]), np.max(res.q[:, j]) - hi
        excess = max(below, above)
        if excess > RANGE_MARGIN:
            qx = np.min(res.q[:, j]) if below >= above else np.max(res.q[:, j])
            fail(SanityCheck.JOINT_RANGE, j, excess, RANGE_MARGIN,
                 f"{names[j]} reached q = {qx:.4g} rad, {excess:.3g} rad beyond its range [{lo:.4g}, {hi:.4g}] rad "
                 f"(allowed margin {RANGE_MARGIN:g} rad)")
    v_err, v_sig = _rms_cols(res.qd_hat - res.qd), _rms_cols(res.qd)
    for j in range(res.n):
        bound = max(ESTIMATE_RATIO * v_sig[j], VELOCITY_FLOOR)
        if v_err[j] > bound:
            fail(SanityCheck.VELOCITY_ESTIMATE, j, v_err[j], bound,
                 f"{names[j]} RMS(qd_hat - qd) = {v_err[j]:.4g} rad/s > max({ESTIMATE_RATIO:g} x RMS(qd) = "
                 f"{ESTIMATE_RATIO * v_sig[j]:.4g}, floor {VELOCITY_FLOOR:g}) rad/s")
    f_err, f_sig = _rms_cols(res.friction_hat - res.friction), _rms_cols(res.friction)
    for j in range(res.n):
        if not np.any(res.friction_hat[:, j]):
            continue
        bound = max(ESTIMATE_RATIO * f_sig[j], FRICTION_FLOOR)
        if f_err[j] > bound:
            fail(SanityCheck.FRICTION_ESTIMATE, j, f_err[j], bound,
                 f"{names[j]} RMS(T_F_hat - T_F) = {f_err[j]:.4g} N m > max({ESTIMATE_RATIO:g} x RMS(T_F) = "
                 f"{ESTIMATE_RATIO * f_sig[j]:.4g}, floor {FRICTION_FLOOR:g}) N m")
    return fails

# status vector layout: [code, plant step, joint, block index, block code, samples logged]
_ST_CODE, _ST_STEP, _ST_JOINT, _ST_BLOCK, _ST_BCODE, _ST_NLOG = range(6)


@kernel(refcount=False)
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


@kernel(refcount=False)
def _log_sample(k, t, q, qd, z, bus, logs):
    ref, est, truth, qm, tfh, tau_cmd, tau, fb, fb_new, sig, tf = bus
    lt, lq, lqd, lz, ltau, ltf, lref, lqm, lest, ltfh, lsig = logs
    n = q.shape[0]
    lt[k] = t
    for i in range(n):
        lq[k, i] = q[i]
        lqd[k, i] = qd[i]
        lz[k, i] = z[i]
        ltau[k, i] = tau[i]
        ltf[k, i] = tf[i]
        lqm[k, i] = qm[i]
        ltfh[k, i] = tfh[i]
        for r in range(3):
            lref[k, r, i] = ref[r, i]
        for r in range(2):
            lest[k, r, i] = est[r, i]
        for r in range(sig.shape[0]):
            lsig[k, r, i] = sig[r, i]


@kernel(refcount=False)
def run_loop(arm, fric, pw, q, qd, z, blocks, bparams, bstates, bus, iconf, fconf, logs, status):
    """Run ``iconf[1]`` control periods of the closed loop in place; see the module docstring.

    ``blocks``/``bparams``/``bstates`` are 6-tuples in :data:`fitsmc.blocks.BLOCK_ORDER`;
    ``bus`` the persistent loop signals (ref, est, truth, q_meas, tf_hat, tau_cmd, tau, fb,
    fb_new, sig, tf); ``iconf = [n_sub, n_control_steps, log_every, start_step, last_chunk]``,
    ``fconf = [dt_plant, t0, limit]``; ``logs = (t, q, qd, z, tau, tf, ref, q_meas, est, tf_hat,
    sig)`` preallocated; ``status`` in/out (``status[5]`` = samples logged so far).  Calling it
    chunk by chunk gives bitwise the same result as one call.
    """
    ref_f, sen_f, obs_f, est_f, ctl_f, act_f = blocks
    ref_p, sen_p, obs_p, est_p, ctl_p, act_p = bparams
    ref_s, sen_s, obs_s, est_s, ctl_s, act_s = bstates
    ref, est, truth, qm, tfh, tau_cmd, tau, fb, fb_new, sig, tf = bus
    n = q.shape[0]
    n_sub = iconf[0]
    n_ctl = iconf[1]
    log_every = iconf[2]
    step = iconf[3]
    dt = fconf[0]
    t0 = fconf[1]
    limit = fconf[2]
    n_log_max = logs[0].shape[0]
    k_log = status[_ST_NLOG]
    if step == 0:
        plant_truth(fric, q, qd, z, truth)
        for i in range(n):
            tf[i] = truth[4, i]
    code = 0
    for kc in range(n_ctl):
        t = t0 + step * dt
        # one control update: every block once, in Fig. 2's order
        plant_truth(fric, q, qd, z, truth)
        bc = ref_f(ref_p, t, ref)
        blk = 0
        if bc == 0:
            blk = 1
            bc = sen_f(sen_p, sen_s, t, truth, qm)
        if bc == 0:
            blk = 2
            bc = obs_f(obs_p, obs_s, t, qm, truth, est)
        if bc == 0:
            blk = 3
            bc = est_f(est_p, est_s, t, qm, est, fb, truth, tfh)
        if bc == 0:
            blk = 4
            bc = ctl_f(ctl_p, ctl_s, t, qm, est, ref, tfh, tau_cmd, fb_new, sig)
        if bc == 0:
            blk = 5
            bc = act_f(act_p, act_s, t, tau_cmd, tau)
        if bc != 0:
            status[_ST_CODE] = STATUS_BLOCK_ERROR
            status[_ST_STEP] = step
            status[_ST_BLOCK] = blk
            status[_ST_BCODE] = bc
            code = 2
            break
        for i in range(n):
            fb[i] = fb_new[i]
        for j in range(n_sub):
            # solve the step first, so the friction over it is known when logging
            sing = plant_solve(arm, fric, pw, q, qd, z, tau, dt, tf)
            if step % log_every == 0 and k_log < n_log_max:
                # the state at the start of this plant step with the torques acting over it
                _log_sample(k_log, t0 + step * dt, q, qd, z, bus, logs)
                k_log += 1
            plant_commit(pw, q, qd, z)
            step += 1
            bad = _check_state(q, qd, z, limit)
            if bad >= 0 or sing != 0:
                status[_ST_CODE] = STATUS_DIVERGED if bad >= 0 else STATUS_SINGULAR
                status[_ST_JOINT] = bad if bad >= 0 else 0
                code = 1
                break
        if code != 0:
            break
    status[_ST_STEP] = step
    # final sample (state after the last step) when it falls on the log grid
    if code == 0 and iconf[4] != 0 and step % log_every == 0 and k_log < n_log_max:
        plant_solve(arm, fric, pw, q, qd, z, tau, dt, tf)
        _log_sample(k_log, t0 + step * dt, q, qd, z, bus, logs)
        k_log += 1
    status[_ST_NLOG] = k_log
    return code


# ============================================================================ result object
@dataclass
class SimResult:
    """Result of one closed-loop run (python-control ``TimeResponseData`` style).

    Arrays are (samples, joints) unless noted; SI units (s, rad, rad/s, N m).

    Attributes
    ----------
    time : (K,)
    q, qd, z : true plant position, velocity, bristle state
    tau, friction : joint torque and friction torque acting over the plant step that starts at
        each sample (both held over that step)
    q_ref, qd_ref, qdd_ref : reference; q_meas : sensor output
    q_hat, qd_hat : observer output; friction_hat : estimator output
    signals : dict name -> (K, n) controller signals
    status : a :class:`RunStatus` label: "ok", "suspect" (finished, a :class:`SanityCheck`
        failed; ``meta["sanity"]`` lists which), "diverged", "block error", "singular mass matrix"
    message : str; success : bool
    config : dict that produced the run; meta : versions, config hash, seed, timings
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    z: np.ndarray
    tau: np.ndarray
    friction: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    q_meas: np.ndarray
    q_hat: np.ndarray
    qd_hat: np.ndarray
    friction_hat: np.ndarray
    signals: dict
    joint_names: tuple
    status: str = "ok"
    message: str = ""
    config: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    ARRAYS = ("time", "q", "qd", "z", "tau", "friction", "q_ref", "qd_ref", "qdd_ref", "q_meas",
              "q_hat", "qd_hat", "friction_hat")

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def __repr__(self) -> str:
        t_end = float(self.time[-1]) if len(self.time) else 0.0
        return (f"SimResult(status={self.status!r}, samples={len(self.time)}, t_end={t_end:.6g} s, "
                f"joints={list(self.joint_names)})")

    # ------------------------------------------------------------------ I/O
    def save_npz(self, path) -> Path:
        """Write every array plus JSON metadata to ``path`` (loadable with allow_pickle=False)."""
        path = Path(path)
        payload = {k: np.asarray(getattr(self, k), dtype=np.float64) for k in self.ARRAYS}
        for name, arr in self.signals.items():
            payload[f"signal__{name}"] = np.asarray(arr, dtype=np.float64)
        header = {
            "format": "fitsmc-result", "version": 1, "joint_names": list(self.joint_names),
            "status": self.status, "message": self.message, "config": self.config, "meta": self.meta,
            "signals": list(self.signals),
        }
        payload["header"] = np.array(json.dumps(header, default=_json_default))
        from .io import atomic_open

        if path.suffix != ".npz":            # as np.savez_compressed names it
            path = path.with_name(path.name + ".npz")
        with atomic_open(path, "wb") as fh:  # never a torn .npz under the final name
            np.savez_compressed(fh, **payload)
        return path

    @classmethod
    def load_npz(cls, path) -> "SimResult":
        """Read a result written by :meth:`save_npz`; refuses pickled/object content."""
        from .io import load_npz_safe

        data = load_npz_safe(path, required=("header",) + cls.ARRAYS)
        try:
            header = json.loads(str(data["header"][()]))
        except (json.JSONDecodeError, TypeError, ValueError, RecursionError) as exc:
            raise ValueError(f"{path}: header is not valid JSON ({str(exc)[:200]})") from None
        if not isinstance(header, dict):
            raise ValueError(f"{path}: header must be a JSON object, got {type(header).__name__}")
        from .io import _check_nesting

        _check_nesting(header, f"{path}: header")
        def short(v):
            r = repr(v)
            return r if len(r) <= 80 else r[:80] + "..."

        if header.get("format") != "fitsmc-result":
            raise ValueError(f"{path}: not a fitsmc result file (format={short(header.get('format'))})")
        for key, typ in (("joint_names", list), ("status", str), ("message", str), ("signals", list)):
            if not isinstance(header.get(key), typ):
                raise ValueError(f"{path}: header.{key} must be a {typ.__name__}, got {short(header.get(key))}")
        if not all(isinstance(x, str) for x in header["joint_names"] + header["signals"]):
            raise ValueError(f"{path}: header.joint_names and header.signals must be lists of strings")
        if header.get("version") != 1:
            raise ValueError(f"{path}: unsupported result version {short(header.get('version'))} (this code reads 1)")
        for k, v in data.items():
            if k != "header" and v.dtype.kind not in "fiu":
                raise ValueError(f"{path}: {k} must be a real number array, got dtype {v.dtype}")
        names = tuple(header["joint_names"])
        kw = {k: data[k].astype(np.float64, copy=False) for k in cls.ARRAYS}
        K, n = kw["time"].shape[0] if kw["time"].ndim == 1 else -1, len(names)
        if K < 0:
            raise ValueError(f"{path}: time must be 1-D, got shape {kw['time'].shape}")
        for k in cls.ARRAYS[1:]:
            if kw[k].shape != (K, n):
                raise ValueError(f"{path}: {k} must have shape ({K}, {n}) (samples, joints), got {kw[k].shape}")
        sig = {}
        for name in header["signals"]:
            key = f"signal__{name}"
            if key not in data:
                raise ValueError(f"{path}: signal {name!r} is listed in the header but missing")
            if data[key].shape != (K, n):
                raise ValueError(f"{path}: {key} must have shape ({K}, {n}), got {data[key].shape}")
            sig[name] = data[key].astype(np.float64, copy=False)
        config = header.get("config", {})
        meta = header.get("meta", {})
        return cls(signals=sig, joint_names=names, status=header["status"], message=header["message"],
                   config=config if isinstance(config, dict) else {}, meta=meta if isinstance(meta, dict) else {}, **kw)

    def save_csv(self, path) -> Path:
        """One row per sample: time, then every per-joint series as ``<series>.<joint>`` columns."""
        path = Path(path)
        cols = ["time"]
        data = [self.time[:, None]]
        series = [(k, getattr(self, k)) for k in self.ARRAYS if k != "time"]
        series += [(f"signal.{k}", v) for k, v in self.signals.items()]
        units = {"q": "rad", "qd": "rad/s", "z": "rad", "tau": "Nm", "friction": "Nm", "q_ref": "rad",
                 "qd_ref": "rad/s", "qdd_ref": "rad/s2", "q_meas": "rad", "q_hat": "rad",
                 "qd_hat": "rad/s", "friction_hat": "Nm"}
        for name, arr in series:
            for j, jn in enumerate(self.joint_names):
                u = units.get(name)
                cols.append(f"{name}.{jn}" + (f" [{u}]" if u else ""))
            data.append(np.asarray(arr))
        table = np.hstack(data) if len(self.time) else np.zeros((0, len(cols)))
        header = "time [s]," + ",".join(cols[1:])
        from .io import atomic_open

        with atomic_open(path, "w", newline="") as fh:
            np.savetxt(fh, table, delimiter=",", header=header, comments="", fmt="%.10g")
        return path


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_jsonable(obj):
    """Plain-JSON copy of ``obj``: arrays to lists, NaN/inf to None (strict JSON for other tools)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def config_hash(config: dict) -> str:
    """SHA-256 of the canonical JSON of a config (first 16 hex digits)."""
    text = json.dumps(config, sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def environment_meta() -> dict:
    import numba
    import scipy

    return {
        "fitsmc": __version__, "numpy": np.__version__, "numba": numba.__version__,
        "scipy": scipy.__version__, "python": platform.python_version(),
        "machine": platform.machine(),
    }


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
#: z, tau, friction, q_ref/qd_ref/qdd_ref (3), q_meas, q_hat/qd_hat (2), friction_hat
_LOG_SERIES = 12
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


def simulate(arm, friction, *, reference, controller, observer=None, estimator=None, sensor=None,
             actuator=None, t_final: float, dt_plant: float, control_period: float | None = None,
             log_period: float | None = None, q0=None, qd0=None, z0=None, t0: float = 0.0,
             throw: bool = True, config: dict | None = None, seed: int | None = None,
             progress: bool = False, memory_budget_mb: float | None = None,
             chunk_wall_time: float = CHUNK_WALL_TIME) -> SimResult:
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
    check_step(arm, friction, dt_plant, q)     # the plant's accuracy bound, from the model
    z = vec("z0", z0)
    zb = friction.z_bound()
    if np.any(np.abs(z) > zb * (1 + 1e-12)):
        raise ValueError(f"z0 must satisfy |z0| <= tau_static/sigma0 = {zb.tolist()} rad, got {z.tolist()}")
    observer = observer if observer is not None else TrueState(n)
    estimator = estimator if estimator is not None else NoCompensation(n)
    sensor = sensor if sensor is not None else IdealEncoder(n)
    actuator = actuator if actuator is not None else IdealActuator(n)
    blocks = (reference, sensor, observer, estimator, controller, actuator)
    for b, kind in zip(blocks, ("reference", "sensor", "observer", "estimator", "controller", "actuator")):
        if getattr(b, "kind", None) != kind:
            raise TypeError(f"{kind} must be a {kind} block, got {type(b).__name__}")
        if getattr(b, "n", n) != n:
            raise ValueError(f"{kind} {b.name!r} is built for {b.n} joints, the arm has {n}")
    # under NUMBA_DISABLE_JIT a block's step is a plain function, which binds to the instance
    # when read through it; pass the function itself, as the cfunc would be
    funcs = tuple(b.step.__func__ if isinstance(b.step, types.MethodType) else b.step for b in blocks)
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
    # hook: blocks that need the run length (a sensor's pre-drawn, seeded noise table) build it
    # in Python before their parameters are read; Block.prepare is a no-op by default
    for b in blocks:
        prepare = getattr(b, "prepare", None)
        if prepare is not None:
            prepare(n_ctl, control_period)
    params = tuple(np.ascontiguousarray(b.params(), dtype=np.float64) for b in blocks)
    states = tuple(np.ascontiguousarray(b.initial_state(q.copy(), t0), dtype=np.float64) for b in blocks)
    logs = (
        np.zeros(n_log), np.zeros((n_log, n)), np.zeros((n_log, n)), np.zeros((n_log, n)),
        np.zeros((n_log, n)), np.zeros((n_log, n)), np.zeros((n_log, 3, n)), np.zeros((n_log, n)),
        np.zeros((n_log, 2, n)), np.zeros((n_log, n)), np.zeros((n_log, max(len(sig_names), 1), n)),
    )
    bus = (np.zeros((3, n)), np.zeros((2, n)), np.zeros((N_TRUTH, n)), np.zeros(n), np.zeros(n),
           np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((max(len(sig_names), 1), n)),
           np.zeros(n))
    fconf = np.array([dt_plant, float(t0), DIVERGENCE_LIMIT])
    status = np.zeros(6, dtype=np.int64)
    pw = make_plant_work(n)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_steps_total, unit="step", unit_scale=True, desc="simulate", leave=False,
                   disable=None, dynamic_ncols=True)
    # the loop runs in chunks of about chunk_wall_time seconds, sized from the measured rate, so
    # that Python sees a KeyboardInterrupt between two kernel calls (numba code cannot be
    # interrupted); chunked and single calls are bitwise identical
    wall0 = _time.perf_counter()
    step0 = 0
    done = 0
    # the first call is one update (it may include loading the compiled kernel); later calls grow
    k = 1 if math.isfinite(chunk_wall_time) else n_ctl
    n_calls = 0
    while done < n_ctl:
        last = done + k >= n_ctl
        iconf = np.array([n_sub, k, log_every, step0, 1 if last else 0], dtype=np.int64)
        c0 = _time.perf_counter()
        code = run_loop(arm.model, friction.model, pw, q, qd, z, funcs, params, states, bus, iconf,
                        fconf, logs, status)
        n_calls += 1
        done += k
        if bar is not None:
            bar.update(int(status[_ST_STEP]) - step0)
        step0 = int(status[_ST_STEP])
        if code != 0:
            break
        k = _next_chunk(k, _time.perf_counter() - c0, chunk_wall_time, n_ctl - done)
    if bar is not None:
        bar.close()
    wall = _time.perf_counter() - wall0
    k = int(status[_ST_NLOG])
    code = int(status[_ST_CODE])
    names = ("reference", "sensor", "observer", "estimator", "controller", "actuator")
    if code == STATUS_OK:
        msg = f"finished {n_steps_total} plant steps ({n_steps_total * dt_plant:.12g} s) in {wall:.3f} s"
    elif code in (STATUS_DIVERGED, STATUS_SINGULAR):
        stp = int(status[_ST_STEP])
        j = int(status[_ST_JOINT])
        what = "state became non-finite or exceeded 1e10" if code == STATUS_DIVERGED else "mass matrix lost positive definiteness"
        msg = (f"diverged at plant step {stp} (t = {t0 + stp * dt_plant:.6g} s), joint {j} "
               f"({arm.joint_names[j]}): {what}; q = {q[j]:.6g} rad, qd = {qd[j]:.6g} rad/s, z = {z[j]:.6g} rad")
    else:
        bi = int(status[_ST_BLOCK])
        stp = int(status[_ST_STEP])
        blk = blocks[bi]
        msg = (f"{names[bi]} block {blk.name!r} returned error code {int(status[_ST_BCODE])} at plant step {stp} "
               f"(t = {t0 + stp * dt_plant:.6g} s): {blk.error_message(int(status[_ST_BCODE])) if hasattr(blk, 'error_message') else 'see block docs'}")
    lt, lq, lqd, lz, ltau, ltf, lref, lqm, lest, ltfh, lsig = (a[:k] for a in logs)
    cfg = dict(config) if config is not None else {}
    meta = environment_meta()
    meta.update({
        "config_hash": config_hash(cfg), "seed": seed, "wall_time_s": wall,
        "plant_steps": int(status[_ST_STEP]) if code else n_steps_total, "kernel_calls": n_calls,
        "memory_estimate_bytes": int(est_mem["total"]),
        "dt_plant": dt_plant, "control_period": control_period, "log_period": log_period,
        "blocks": {nm: b.describe() for nm, b in zip(names, blocks)},
        "reads_truth": [nm for nm, b in zip(names, blocks) if b.reads_truth],
    })
    res = SimResult(
        time=lt, q=lq, qd=lqd, z=lz, tau=ltau, friction=ltf, q_ref=lref[:, 0], qd_ref=lref[:, 1],
        qdd_ref=lref[:, 2], q_meas=lqm, q_hat=lest[:, 0], qd_hat=lest[:, 1], friction_hat=ltfh,
        signals={nm: lsig[:, i] for i, nm in enumerate(sig_names)}, joint_names=arm.joint_names,
        status=STATUS_NAMES[code], message=msg, config=cfg, meta=meta,
    )
    res.meta["sanity"] = []
    if code == STATUS_OK:
        # monitors on the finished log (Drake style: checks outside the components)
        fails = sanity_checks(res, arm)
        res.meta["sanity"] = fails
        if fails:
            res.status = RunStatus.SUSPECT.label
            res.message = (f"{RunStatus.SUSPECT.label}: " + "; ".join(f["message"] for f in fails[:4])
                           + (f"; and {len(fails) - 4} more" if len(fails) > 4 else "") + f" ({msg})")
            code = RunStatus.SUSPECT.code
    if code != STATUS_OK and throw:
        raise SimulationError(res.message, res)
    return res

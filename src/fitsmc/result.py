"""A run's result: :class:`SimResult` (time, signals by name, status, message, the config that made
it), its statuses and sanity checks, its files (``.npz``, ``.csv``, ``.mat``), its notebook summary
(:meth:`SimResult.summary`, ``_repr_html_``, :meth:`SimResult.plot`) and the JSON helpers.

Kept apart from the loop (:mod:`fitsmc.loop`) and its front (:mod:`fitsmc.simulation`), which
re-exports every name here: a new output format or check changes this file only.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from . import __version__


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
    * ``joint_speed``: max |qd| beyond the arm's ``velocity_limit`` (URDF ``<limit velocity>``;
      the presets have none) on a joint, no margin: the drive cannot do that motion
      (:func:`fitsmc.arm.stops.speed_excess` says why this is a check, not a torque-speed model).
    * ``non_finite``: a logged signal (state, torque, reference, estimates, controller
      signals) is NaN or infinite.
    """

    JOINT_RANGE = ("joint_range", "q stays within the joint range (+ 0.5 rad)")
    VELOCITY_ESTIMATE = ("velocity_estimate", "the velocity-estimate error is at most twice the velocity")
    FRICTION_ESTIMATE = ("friction_estimate", "the friction-estimate error is at most twice the friction")
    JOINT_SPEED = ("joint_speed", "|qd| stays within the arm's velocity limit (URDF <limit velocity>)")
    NON_FINITE = ("non_finite", "every logged signal is finite")

    def __init__(self, label: str, text: str):
        self.label = label
        self.text = text


RANGE_MARGIN = 0.5       # rad, see SanityCheck
ESTIMATE_RATIO = 2.0     # estimate error / signal, see SanityCheck
VELOCITY_FLOOR = 0.1     # rad/s, see SanityCheck
FRICTION_FLOOR = 1.0     # N m, see SanityCheck


def _rms_cols(x: np.ndarray) -> np.ndarray:
    """RMS of each column of ``x`` (K, n); zeros without rows.  ``einsum`` sums the squares in one
    pass without the (K, n) temporary of ``x * x`` (measured: 1.6 ms against 6.2 ms for the
    paper run's four columns sets of 50,001 samples)."""
    if not x.shape[0]:
        return np.zeros(x.shape[1] if x.ndim == 2 else 0)
    return np.sqrt(np.einsum("ij,ij->j", x, x) / x.shape[0])


def sanity_checks(res: "SimResult", arm, known_finite=()) -> list:
    """The failed :class:`SanityCheck` s of a finished run, as JSON-ready dicts
    ``{"check", "joint", "value", "bound", "message"}`` (an empty list when it passes).

    ``known_finite`` names series (keys of :attr:`SimResult.ARRAYS`, ``"signal <name>"``) that
    need no ``non_finite`` scan: the loop checks every value it logs as it writes it
    (``status[ST_FINITE]`` of :mod:`fitsmc.loop`), and :func:`fitsmc.simulation.simulate` names
    the series it logged when that check passed."""
    fails = []
    names = list(res.joint_names)

    def fail(check, j, value, bound, msg):
        fails.append({"check": check.label, "joint": names[j] if j is not None else None,
                      "value": float(value), "bound": float(bound), "message": f"{check.label}: {msg}"})

    series = {k: getattr(res, k) for k in SimResult.ARRAYS}
    series.update({f"signal {k}": v for k, v in res.signals.items()})
    for k, v in series.items():
        if k in known_finite:
            continue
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
    # over the rows of a transposed copy: NumPy's axis-0 min of a (K, n) array with small n is
    # ~8x slower (measured: 2.0 ms against 0.24 ms for the paper run's 50,001 x 4 log)
    qt = np.ascontiguousarray(res.q.T)
    q_min, q_max = qt.min(axis=1), qt.max(axis=1)
    # released before the RMS temporaries below are made, so malloc hands them this block again:
    # alive, each (K, n) temporary was fresh memory whose first touch faulted page by page
    # (measured: the paper run's checks 3.3 -> 1.9 ms, the paper run 1.1 % faster, ab_trees)
    del qt
    for j in range(res.n):
        lo, hi = lim[j]
        below, above = lo - q_min[j], q_max[j] - hi
        excess = max(below, above)
        if excess > RANGE_MARGIN:
            qx = q_min[j] if below >= above else q_max[j]
            fail(SanityCheck.JOINT_RANGE, j, excess, RANGE_MARGIN,
                 f"{names[j]} reached q = {qx:.4g} rad, {excess:.3g} rad beyond its range [{lo:.4g}, {hi:.4g}] rad "
                 f"(allowed margin {RANGE_MARGIN:g} rad)")
    from .arm.stops import speed_excess

    for j, peak, limit, first in speed_excess(arm, res.qd):
        fail(SanityCheck.JOINT_SPEED, j, peak, limit,
             f"{names[j]} reached |qd| = {peak:.4g}, beyond its velocity limit {limit:.4g} (rad/s or m/s) "
             f"from t = {res.time[int(first)]:.6g} s")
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

# the loop's status vector layout: fitsmc.loop.ST_CODE ... ST_FINITE (STATUS_SIZE entries)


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
    q_ref, qd_ref, qdd_ref : reference at each sample's own time (also between control updates and
        at t_final); q_meas, q_hat, qd_hat, friction_hat, tau and signals are those of the last
        control update (held; no update runs at t_final itself); q_meas : sensor output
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

    # ------------------------------------------------------------------ summaries (notebooks)
    def _summary_rows(self) -> list:
        """``[(joint, final |e| [deg], max |e| [deg], peak |tau| [N m])]`` of the logged run."""
        rows: list = []
        if not len(self.time):
            return rows
        e = np.abs(self.q - self.q_ref) * (180.0 / math.pi)
        for j, jn in enumerate(self.joint_names):
            rows.append((jn, float(e[-1, j]), float(np.max(e[:, j])), float(np.max(np.abs(self.tau[:, j])))))
        return rows

    def summary(self) -> str:
        """A short text summary: the run, its status and message, and per joint the final and
        largest tracking error and the peak torque (for the full metrics, see
        :func:`fitsmc.metrics.evaluate_run`)."""
        t_start, t_end = (float(self.time[0]), float(self.time[-1])) if len(self.time) else (0.0, 0.0)
        name = self.config.get("name", "run") if isinstance(self.config, dict) else "run"
        lines = [f"{name}: {self.status} ({len(self.time)} samples, {t_start:.6g} .. {t_end:.6g} s, {self.n} joints)"]
        if self.message and self.status != "ok":
            lines.append(f"  {self.message[:300]}")
        lines.append(f"  {'joint':12s} {'final |e| [deg]':>16s} {'max |e| [deg]':>14s} {'peak |tau| [N m]':>17s}")
        for jn, ef, em, tp in self._summary_rows():
            lines.append(f"  {jn:12s} {ef:16.4g} {em:14.4g} {tp:17.4g}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        """The :meth:`summary` as an HTML table (Jupyter shows it as the cell's value)."""
        import html

        t_start, t_end = (float(self.time[0]), float(self.time[-1])) if len(self.time) else (0.0, 0.0)
        name = self.config.get("name", "run") if isinstance(self.config, dict) else "run"
        colour = "#009E73" if self.status == "ok" else "#D55E00"
        head = (f"<p><b>SimResult</b> {html.escape(str(name))}: <b style='color:{colour}'>{html.escape(self.status)}</b>"
                f", {len(self.time)} samples, {t_start:.6g} .. {t_end:.6g} s, {self.n} joints</p>")
        if self.message and self.status != "ok":
            head += f"<p>{html.escape(self.message[:300])}</p>"
        rows = "".join(f"<tr><td>{html.escape(jn)}</td><td>{ef:.4g}</td><td>{em:.4g}</td><td>{tp:.4g}</td></tr>"
                       for jn, ef, em, tp in self._summary_rows())
        return (head + "<table><thead><tr><th>joint</th><th>final |e| [deg]</th><th>max |e| [deg]</th>"
                f"<th>peak |tau| [N m]</th></tr></thead><tbody>{rows}</tbody></table>")

    def plot(self, path: "str | Path | None" = None, **kwargs):
        """:func:`fitsmc.plots.plot_result` of this run: a :class:`matplotlib.figure.Figure`
        (saved when ``path`` is given); the backend and global rcParams are left alone."""
        from .plots import plot_result

        return plot_result(self, path, **kwargs)

    # ------------------------------------------------------------------ I/O
    def save_npz(self, path) -> Path:
        """Write every array plus JSON metadata to ``path`` (loadable with allow_pickle=False)."""
        path = Path(path)
        payload = self._payload()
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

    def _payload(self) -> dict:
        """The arrays of :meth:`save_npz` by name (``header`` is the JSON metadata string)."""
        payload = {k: np.asarray(getattr(self, k), dtype=np.float64) for k in self.ARRAYS}
        for name, arr in self.signals.items():
            payload[f"signal__{name}"] = np.asarray(arr, dtype=np.float64)
        header = {
            "format": "fitsmc-result", "version": 1, "joint_names": list(self.joint_names),
            "status": self.status, "message": self.message, "config": self.config, "meta": self.meta,
            "signals": list(self.signals),
        }
        # strict JSON (NaN/inf -> null, e.g. a non-finite sanity value): MATLAB's jsondecode and
        # other tools refuse the NaN literal that json.dumps writes by default
        payload["header"] = np.array(json.dumps(to_jsonable(header), default=_json_default, allow_nan=False))
        return payload

    def save_mat(self, path: "str | Path") -> Path:
        """Write the arrays of :meth:`save_npz`, under the same names, as a MATLAB ``.mat`` file
        (scipy.io.savemat, format 5): ``load('result.mat')`` gives ``time`` (K x 1), ``q`` ...
        (K x n), ``signal__<name>`` and ``header`` (the JSON metadata; ``jsondecode(header)``)
        plus ``joint_names`` (a cell array of strings).  A name MATLAB cannot use (over 63
        characters, not starting with a letter, other than letters, digits and ``_``) is an error
        naming it."""
        import scipy.io

        path = Path(path)
        if path.suffix != ".mat":
            path = path.with_name(path.name + ".mat")
        payload = self._payload()
        payload["header"] = str(payload["header"][()])
        for name in payload:
            if not matlab_name_ok(name):
                raise ValueError(f"{path}: {name!r} is not a valid MATLAB variable name (at most 63 letters, digits "
                                 "or '_', starting with a letter); rename the signal")
        payload["time"] = payload["time"].reshape(-1, 1)
        payload["joint_names"] = np.array(list(self.joint_names), dtype=object)
        from .io import atomic_open

        with atomic_open(path, "wb") as fh:
            scipy.io.savemat(fh, payload, do_compression=True, oned_as="column")
        return path

    def save(self, out: "str | Path", formats: "tuple[str, ...] | list[str]" = ("npz", "csv"),
             stem: str = "result") -> list[Path]:
        """Write ``out/<stem>.<fmt>`` for each of ``formats`` (``npz``, ``csv``, ``mat``); returns the paths."""
        out = Path(out)
        writers = {"npz": self.save_npz, "csv": self.save_csv, "mat": self.save_mat}
        paths = []
        for fmt in formats:
            if fmt not in writers:
                raise ValueError(f"--format: {fmt!r} is not one of {', '.join(writers)}")
            paths.append(writers[fmt](out / f"{stem}.{fmt}"))
        return paths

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


def matlab_name_ok(name: str) -> bool:
    """Whether ``name`` is a valid MATLAB variable name (``isvarname``): at most 63 characters,
    a letter first, then letters, digits or underscores (ASCII)."""
    return (0 < len(name) <= 63 and name.isascii() and name[0].isalpha()
            and all(c.isalnum() or c == "_" for c in name))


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

"""The metrics of one simulation result (:func:`evaluate_run`), the one definition every command reports.

:func:`evaluate_run` is the one definition that ``fitsmc simulate`` (``metrics.json``),
``compare`` (``compare.json``), ``montecarlo`` (``runs.jsonl``) and ``reproduce`` (Table 3)
report: the error is ``e = q - q_ref`` (:data:`ERROR_CONVENTION`) against the reference
trajectory; step metrics (``step_info``) only on joints whose reference is a nonzero step; a
metric that does not apply is ``None`` with a reason, never a number.  Names carry their units
(``settling_time_s``, ``overshoot_pct``, ``itae_rad_s2``, ``rms_error_rad``, ...).

"""

from __future__ import annotations

import math

import numpy as np

from .. import checks
from .step import step_info
from .tracking import chattering_index, iae, itae, peak_abs, rms_error

__all__ = ["ERROR_CONVENTION", "STEP_METRICS", "TRACKING_METRICS", "EFFORT_METRICS", "JOINT_METRICS",
           "AGGREGATE_METRICS", "SETTLING_BAND", "RISE_LIMITS", "evaluate_run", "unavailable"]

#: the sign convention of every error fitsmc reports
ERROR_CONVENTION = "e = q - q_ref [rad]: positive when the joint is past (above) its reference"
#: the step metrics' settling band (fraction of the step) and rise limits (MATLAB stepinfo defaults)
SETTLING_BAND = 0.02
RISE_LIMITS = (0.1, 0.9)

#: step metrics (MATLAB stepinfo) -> the :func:`step_info` key they come from
_STEP_KEYS = {"rise_time_s": "rise_time", "settling_time_s": "settling_time", "overshoot_pct": "overshoot",
              "undershoot_pct": "undershoot", "peak_time_s": "peak_time"}
STEP_METRICS: tuple[str, ...] = tuple(_STEP_KEYS)
TRACKING_METRICS: tuple[str, ...] = ("iae_rad_s", "itae_rad_s2", "rms_error_rad", "max_error_rad",
                                     "final_error_rad", "final_error_counts")
EFFORT_METRICS: tuple[str, ...] = ("peak_torque_Nm", "chattering_Nm_per_s", "peak_speed_rad_per_s")
#: per-joint metrics of :func:`evaluate_run`, in a stable order
JOINT_METRICS: tuple[str, ...] = STEP_METRICS + TRACKING_METRICS + EFFORT_METRICS
#: aggregated metrics of :func:`evaluate_run` (also the metrics a Monte Carlo target may bound)
AGGREGATE_METRICS: tuple[str, ...] = (
    "settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s", "iae_rad_s", "itae_rad_s2",
    "rms_error_rad", "max_error_rad", "max_final_error_rad", "max_final_error_counts", "final_tool_error_mm", "peak_torque_Nm",
    "chattering_Nm_per_s", "peak_speed_rad_per_s")

_NAN_REASON = {
    "rise_time_s": "the response never reached {hi:.0%} of the step within the window",
    "settling_time_s": "not settled: the last sample is outside the {st:.0%} band around the final reference",
    "overshoot_pct": "the step amplitude is too small to normalise by",
    "undershoot_pct": "the step amplitude is too small to normalise by",
    "peak_time_s": "no peak (empty window)",
}


def unavailable(reason: str, joint_names=()) -> dict:
    """An :func:`evaluate_run` answer in which no metric applies, each null with ``reason``
    (a failed run, a result without samples)."""
    names = [str(n) for n in joint_names]
    return {
        "convention": ERROR_CONVENTION,
        "step_joints": [],
        "joints": {n: {k: None for k in JOINT_METRICS} for n in names},
        "joint_reasons": {n: {k: reason for k in JOINT_METRICS} for n in names},
        "aggregate": {k: None for k in AGGREGATE_METRICS},
        "aggregate_reasons": {k: reason for k in AGGREGATE_METRICS},
    }


#: run statuses whose log covers the whole horizon (a ``suspect`` run finished; its metrics are
#: reported with its status beside them)
FINISHED_STATUSES = ("ok", "suspect")

#: fewest log samples per 10-90 % rise for sampled step metrics to mean something
MIN_SAMPLES_PER_RISE = 10


def _step_joints(ref: dict | None, t: np.ndarray, n: int) -> tuple[list, list]:
    """(t_step or None per joint, reason per non-step joint) from a result's reference block."""
    if not isinstance(ref, dict) or "name" not in ref:
        return [None] * n, ["the result does not say which reference made it (meta.blocks.reference)"] * n
    kind = ref["name"]
    if kind != "step":
        return [None] * n, [f"the reference is a {kind!r}, not a step (step metrics need a step reference)"] * n
    ts = float(ref.get("t_step", 0.0))
    initial = np.broadcast_to(np.asarray(ref.get("initial", 0.0), float), (n,))
    final = np.broadcast_to(np.asarray(ref.get("final", 0.0), float), (n,))
    steps, reasons = [], []
    for j in range(n):
        if final[j] == initial[j]:
            steps.append(None)
            reasons.append("this joint's step has zero amplitude (reference.initial = reference.final)")
        elif ts > t[-1]:
            steps.append(None)
            reasons.append(f"the step (reference.t_step = {ts:g} s) comes after the last sample ({t[-1]:g} s)")
        else:
            steps.append(ts)
            reasons.append("")
    return steps, reasons


def _counts_per_rev(meta: dict, n: int) -> tuple[np.ndarray, str | None]:
    """(counts per joint revolution of the run's encoder, 0 where none; the reason when there is
    no quantising sensor at all) from ``meta.blocks.sensor``."""
    sensor = (meta.get("blocks") or {}).get("sensor")
    if not isinstance(sensor, dict) or "name" not in sensor:
        return np.zeros(n), "the result does not say which sensor made it (meta.blocks.sensor)"
    cpr = sensor.get("counts_per_rev")
    if cpr is None:
        return np.zeros(n), f"the sensor is {sensor['name']!r}, not a quantising encoder: no counts"
    cpr = np.broadcast_to(np.asarray(cpr, dtype=float), (n,))
    return cpr, None


def _finite_or_reason(value: float, reason: str) -> tuple[float | None, str | None]:
    return (float(value), None) if math.isfinite(value) else (None, reason)


def evaluate_run(result, arm=None, *, drive_torque=None, settling_threshold: float = SETTLING_BAND,
                 rise_limits: tuple[float, float] = RISE_LIMITS) -> dict:
    r"""The metrics of one simulation result: what ``fitsmc simulate``, ``compare``, ``montecarlo``
    and ``reproduce`` all report.

    Tracking metrics, for every joint and every reference, of the error
    ``e = q - q_ref`` (:data:`ERROR_CONVENTION`) against the reference *trajectory*:
    ``iae_rad_s`` = int |e| dt, ``itae_rad_s2`` = int (t - t0) |e| dt (t0 and the lower limit: the
    step instant on a step joint, else the first sample), ``rms_error_rad``
    (over samples), ``max_error_rad`` = max |e|, ``final_error_rad`` = e(T) (signed); effort:
    ``peak_torque_Nm`` and ``chattering_Nm_per_s`` of the drive torque, ``peak_speed_rad_per_s`` = max |qd|.

    Step metrics (MATLAB ``stepinfo`` through :func:`step_info`, 2 % band, 10-90 % rise):
    ``rise_time_s``, ``settling_time_s``, ``overshoot_pct``, ``undershoot_pct``,
    ``peak_time_s`` - only for joints whose reference *is* a step (``meta.blocks.reference``
    is a ``step`` with ``initial != final`` on that joint, at a time inside the window), with
    y_final = the final reference and y_initial = the step's initial value, times measured from
    the step instant (for ``t_step = 0``: from t = 0, as the paper's Table 3).  A quintic move or
    a sine is not a step: its joints have no step metrics.  Step metrics are also null, with the
    reason, when there is no log sample at the step instant, when the joint is not at the step's
    initial value there (more than the settling band away: not a step response), or when the log
    is too coarse for the response (fewer than :data:`MIN_SAMPLES_PER_RISE` samples per rise).
    ``chattering_Nm_per_s`` is null when the log is coarser than the control period (it would
    miss torque changes).

    Aggregates: settling, rise: the largest over the step joints; overshoot, undershoot: the
    largest; IAE, ITAE, chattering: sums over joints; RMS: over all joints and samples;
    ``max_error_rad``, ``peak_torque_Nm``, ``peak_speed_rad_per_s``: the largest;
    ``max_final_error_rad`` = max_j |e_j(T)|; ``max_final_error_counts`` = max_j of the joints'
    ``final_error_counts`` = |e_j(T)| c_j / (2 pi) in counts of the run's encoder (``c_j`` =
    ``counts_per_rev`` of ``meta.blocks.sensor``, joint side; null with the reason when the sensor
    does not quantise that joint: an ideal sensor, ``counts_per_rev = 0``); ``final_tool_error_mm`` = |p(q(T)) - p(q_ref(T))|
    of the tool point (``arm.tool_position``) [mm].

    A metric that does not apply or does not exist (no step on the joint, not settled in the
    window, no arm given for the tool error) is ``None`` and its reason is in
    ``joint_reasons[joint][metric]`` / ``aggregate_reasons[metric]``; it is never a number.

    Parameters
    ----------
    result : fitsmc.simulation.SimResult
        A run with at least 2 samples (otherwise every metric is null with that reason).
    arm : fitsmc.Arm, optional
        The plant arm, for ``final_tool_error_mm``.
    drive_torque : (K, n) array, optional
        The actuator's own torque; default ``result.tau`` minus ``result.signals["disturbance"]``
        when the run logged an external disturbance, else ``result.tau``.

    Returns
    -------
    dict
        ``{"convention", "step_joints", "joints": {joint: {metric: float | None}},
        "joint_reasons": {joint: {metric: reason}}, "aggregate": {metric: float | None},
        "aggregate_reasons": {metric: reason}}`` (JSON-ready: plain floats, None, str).
    """
    st = checks.open_fraction("settling_threshold", settling_threshold)
    lo, hi = checks.fraction_pair("rise_limits", rise_limits)
    names = [str(n) for n in result.joint_names]
    status = str(getattr(result, "status", "ok"))
    if status not in FINISHED_STATUSES:
        # a run that stopped early (diverged, a block error): its prefix is kept for inspection,
        # but a final error or an RMS over it is not a metric of the run
        msg = " ".join(str(getattr(result, "message", "")).split())[:200]
        return {**unavailable(f"the run did not finish ({status}): {msg}", names), "status": status}
    t = np.asarray(result.time, dtype=float)
    if t.ndim != 1 or t.size < 2:
        return {**unavailable(f"the result has {t.size} sample(s); metrics need at least 2", names), "status": status}
    q, q_ref, qd = (np.asarray(a, dtype=float) for a in (result.q, result.q_ref, result.qd))
    if drive_torque is None:
        d = result.signals.get("disturbance")
        drive_torque = result.tau if d is None else np.asarray(result.tau) - np.asarray(d)
    tau = np.asarray(drive_torque, dtype=float)
    for label, arr in (("q", q), ("q_ref", q_ref), ("qd", qd), ("drive torque", tau)):
        checks.shape(f"evaluate_run: {label}", arr, (t.size, len(names)))
        if not np.all(np.isfinite(arr)):
            return {**unavailable(f"the logged {label} is not finite", names), "status": status}
    checks.time_vector(t)
    n = len(names)
    e = q - q_ref
    ref = (result.meta.get("blocks") or {}).get("reference") if isinstance(result.meta, dict) else None
    steps, step_reasons = _step_joints(ref, t, n)
    initial = (np.broadcast_to(np.asarray(ref.get("initial", 0.0), float), (n,)) if isinstance(ref, dict)
               else np.zeros(n))
    meta = result.meta if isinstance(result.meta, dict) else {}
    dt_log = float(meta.get("log_period") or np.max(np.diff(t)))
    dt_ctl = meta.get("control_period")
    # the torque is held over a control period: a log coarser than that skips changes, so the
    # total variation it sees is not the controller's chattering
    chatter_reason = None
    if dt_ctl is not None and dt_log > float(dt_ctl) * (1 + 1e-9):
        chatter_reason = (f"chattering needs the torque at every control update, and the log holds it every "
                          f"{dt_log:g} s (sim.log_period > sim.control_period = {float(dt_ctl):g} s)")
    counts, counts_reason = _counts_per_rev(meta, n)
    joints, reasons = {}, {}
    for j, name in enumerate(names):
        row, why = {}, {}
        i_start = 0          # step joints: IAE/ITAE from the step instant (its time origin)
        if steps[j] is None:
            for k in STEP_METRICS:
                row[k], why[k] = None, step_reasons[j]
        else:
            w = np.flatnonzero(t >= steps[j] - 1e-9 * max(1.0, abs(steps[j])))
            i0 = int(w[0])
            if t.size - i0 >= 2:
                i_start = i0
            y_init = float(initial[j])
            y_final = float(q_ref[-1, j])
            amp = abs(y_final - y_init)
            msg = None
            if t.size - i0 < 2:
                msg = "fewer than 2 samples after the step"
            elif abs(t[i0] - steps[j]) > 1e-9 * max(1.0, abs(steps[j])):
                # the first logged sample after the step would become its start: a coarse log
                # turns the approach into a fake step (issue 9: 185 % undershoot at log 0.1 s)
                msg = (f"no log sample at the step instant (reference.t_step = {steps[j]:g} s, first sample "
                       f"after it at {t[i0]:g} s): make reference.t_step a multiple of sim.log_period")
            elif abs(q[i0, j] - y_init) > st * amp:
                # a joint that does not start at the step's initial value does not make a step
                # response from initial to final; normalising by the actual (tiny or different)
                # motion gave overshoots of 60,000 %
                msg = (f"the joint is at q = {q[i0, j]:.6g} rad at the step instant, not at the step's initial "
                       f"value {y_init:.6g} rad (more than {st:.0%} of the step away): not a step response "
                       "(set sim.q0 to reference.initial)")
            if msg is not None:
                for k in STEP_METRICS:
                    row[k], why[k] = None, msg
            else:
                si = step_info(t[i0:], q[i0:, j], y_final=y_final, y_initial=y_init,
                               settling_threshold=st, rise_limits=(lo, hi))
                rise = si["rise_time"]
                if math.isfinite(rise) and rise < MIN_SAMPLES_PER_RISE * dt_log:
                    # sampled stepinfo is only as fine as its grid: below ~10 samples per rise the
                    # interpolated crossings, overshoot and settling instant are artefacts of the log
                    msg = (f"the log is too coarse for this response: the 10-90 % rise ({rise:.3g} s) spans fewer "
                           f"than {MIN_SAMPLES_PER_RISE} log samples (sim.log_period = {dt_log:g} s); set "
                           f"sim.log_period <= {rise / MIN_SAMPLES_PER_RISE:.2g} s")
                    for k in STEP_METRICS:
                        row[k], why[k] = None, msg
                else:
                    for k, key in _STEP_KEYS.items():
                        row[k], r = _finite_or_reason(si[key], _NAN_REASON[k].format(hi=hi, st=st))
                        if r:
                            why[k] = r
        ej = e[:, j]
        # a step's integrals start at the step (as Table 3's times do): before it the joint holds
        # still, and ITAE's weight t - t[0] must be the time since the step
        row["iae_rad_s"] = float(iae(t[i_start:], ej[i_start:]))
        row["itae_rad_s2"] = float(itae(t[i_start:], ej[i_start:]))
        row["rms_error_rad"] = float(rms_error(ej))
        row["max_error_rad"] = float(np.max(np.abs(ej)))
        row["final_error_rad"] = float(ej[-1])
        if counts[j] > 0:
            # the final error as the encoder sees it: how many of its counts the joint is off
            row["final_error_counts"] = float(abs(ej[-1]) * counts[j] / (2 * math.pi))
        else:
            row["final_error_counts"] = None
            why["final_error_counts"] = counts_reason or "the encoder does not quantise this joint (sensor.counts_per_rev = 0)"
        row["peak_torque_Nm"] = float(peak_abs(tau[:, j]))
        if chatter_reason is None:
            row["chattering_Nm_per_s"] = float(chattering_index(t, tau[:, j]))
        else:
            row["chattering_Nm_per_s"], why["chattering_Nm_per_s"] = None, chatter_reason
        row["peak_speed_rad_per_s"] = float(np.max(np.abs(qd[:, j])))
        joints[name] = {k: row[k] for k in JOINT_METRICS}
        reasons[name] = why

    agg, agg_why = {}, {}
    step_names = [nm for j, nm in enumerate(names) if steps[j] is not None]
    for k in ("settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s"):
        if not step_names:
            agg[k], agg_why[k] = None, "no joint has a step reference: " + step_reasons[0]
            continue
        missing = [nm for nm in step_names if joints[nm][k] is None]
        if missing:
            agg[k] = None
            agg_why[k] = f"{missing[0]}: {reasons[missing[0]][k]}"
        else:
            agg[k] = float(max(joints[nm][k] for nm in step_names))
    col = {k: np.array([joints[nm][k] for nm in names], dtype=float) for k in TRACKING_METRICS + EFFORT_METRICS}
    agg["iae_rad_s"] = float(np.sum(col["iae_rad_s"]))
    agg["itae_rad_s2"] = float(np.sum(col["itae_rad_s2"]))
    agg["rms_error_rad"] = float(np.sqrt(np.mean(col["rms_error_rad"] ** 2)))
    agg["max_error_rad"] = float(np.max(col["max_error_rad"]))
    agg["max_final_error_rad"] = float(np.max(np.abs(col["final_error_rad"])))
    fc = [joints[nm]["final_error_counts"] for nm in names]
    if any(v is None for v in fc):
        j = fc.index(None)
        agg["max_final_error_counts"] = None
        agg_why["max_final_error_counts"] = f"{names[j]}: {reasons[names[j]]['final_error_counts']}"
    else:
        agg["max_final_error_counts"] = float(max(fc))
    if arm is None:
        agg["final_tool_error_mm"] = None
        agg_why["final_tool_error_mm"] = "no arm given (the tool position needs the plant's kinematics)"
    else:
        dp = arm.tool_position(q[-1]) - arm.tool_position(q_ref[-1])
        agg["final_tool_error_mm"] = float(np.linalg.norm(dp) * 1e3)
    agg["peak_torque_Nm"] = float(np.max(col["peak_torque_Nm"]))
    if chatter_reason is None:
        agg["chattering_Nm_per_s"] = float(np.sum(col["chattering_Nm_per_s"]))
    else:
        agg["chattering_Nm_per_s"], agg_why["chattering_Nm_per_s"] = None, chatter_reason
    agg["peak_speed_rad_per_s"] = float(np.max(col["peak_speed_rad_per_s"]))
    return {"convention": ERROR_CONVENTION, "status": status, "step_joints": step_names, "joints": joints,
            "joint_reasons": reasons, "aggregate": {k: agg[k] for k in AGGREGATE_METRICS},
            "aggregate_reasons": agg_why}

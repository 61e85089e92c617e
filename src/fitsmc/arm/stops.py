"""Joint end stops of the plant (issue 11 item 4): the arm's position limits as stiff, damped,
one-sided springs.

Model (per joint, applied by :func:`fitsmc.plant.stop_torque` inside every RK4 stage)::

    p = lower - q  (below)  or  q - upper  (above),   tau_stop = -+ max(0, k p + c dp/dt)

zero inside the range and never pulling (a stop pushes, it does not hold the joint).  Defaults:
time constant ``T`` = 0.01 s on the joint's effective inertia ``1 / (M^-1)_jj`` (what the stop
pushes against while the other joints move freely; MuJoCo's constraint mass ``1 / A_jj``), with
``m_lo``/``m_hi`` its smallest/largest value over q0 and the poses :func:`fitsmc.plant.max_step`
samples::

    k_j = m_lo / T^2,   c_j = 2 zeta sqrt(m_lo m_hi) / T,   zeta = 1

so one stop rings at most at 1/T and is at least critically damped at the sampled poses (at
other poses the effective inertia can leave that range a little: docs/robots.md, "Accuracy of
fixed stiffness", gives the measured margins; MuJoCo recomputes it at every step).

MuJoCo's joint limit is the same kind of one-sided, damped spring, written as a reference
acceleration ``a_ref = -b v - k' p`` with ``solref = (timeconst, dampratio)`` (default 0.02 s, 1),
``b = 2 / (d_max timeconst)``, ``k' = 1 / (d_max^2 timeconst^2 dampratio^2)`` and an impedance
``d`` in ``solimp`` (default 0.9..0.95) that blends it with the unconstrained motion; in joint
space that is ``k = m_eff k'``, ``c = m_eff b`` with the constraint's effective inertia.  So
fitsmc's default ``T = 0.01`` s is about twice as stiff as MuJoCo's default, and
``stop_time_constant = 0.02 * 0.95`` reproduces MuJoCo's spring (docs/robots.md gives the
measured difference).
"""

from __future__ import annotations

import math

import numpy as np

#: default end-stop time constant [s] and damping ratio
STOP_TIME_CONSTANT = 0.01
STOP_DAMPING_RATIO = 1.0
#: poses sampled for each joint's largest diagonal inertia
STOP_POSES = 16


def end_stops(arm, time_constant: float = STOP_TIME_CONSTANT, damping_ratio: float = STOP_DAMPING_RATIO,
              q=None) -> np.ndarray:
    """(4, n) rows lower, upper, stiffness k [N m/rad], damping c [N m s/rad] of the arm's stops.

    A joint with no finite limit (continuous) gets ``k = c = 0`` (no stop)."""
    if not (isinstance(time_constant, (int, float)) and math.isfinite(time_constant) and time_constant > 0):
        raise ValueError(f"plant.stop_time_constant must be a finite time > 0 s, got {time_constant!r}")
    if not (isinstance(damping_ratio, (int, float)) and math.isfinite(damping_ratio) and damping_ratio >= 0):
        raise ValueError(f"plant.stop_damping_ratio must be a finite value >= 0, got {damping_ratio!r}")
    n = arm.n
    lo, hi = np.asarray(arm.limits, dtype=np.float64).T
    finite_lo = np.where(np.isfinite(lo), lo, -np.pi)
    finite_hi = np.where(np.isfinite(hi), hi, np.pi)
    rng = np.random.default_rng(0)
    poses = [np.zeros(n) if q is None else np.asarray(q, dtype=np.float64)]
    poses += [finite_lo + (finite_hi - finite_lo) * rng.random(n) for _ in range(STOP_POSES)]
    # the stop's effective inertia, as MuJoCo's constraint mass 1 / A_jj with A = M^-1: the
    # smallest over the poses, so that a stop alone rings at most at 1 / T
    meff = np.array([1.0 / np.diag(np.linalg.inv(arm.mass_matrix(p))) for p in poses])
    m, m_hi = meff.min(axis=0), meff.max(axis=0)
    out = np.zeros((4, n))
    out[0], out[1] = lo, hi
    has = np.isfinite(lo) | np.isfinite(hi)
    out[2] = np.where(has, m / time_constant**2, 0.0)
    # damping for the heaviest pose: the stop is at least damping_ratio-damped at every pose
    out[3] = np.where(has, 2.0 * damping_ratio * np.sqrt(m * m_hi) / time_constant, 0.0)
    return out


def reference_outside(arm, points: dict) -> list[str]:
    """Problems of reference/initial positions outside the arm's limits: ``points`` maps a
    config key (``reference.final``) to an (n,) array; one message per joint outside."""
    out = []
    lo, hi = np.asarray(arm.limits, dtype=np.float64).T
    for key, val in points.items():
        v = np.broadcast_to(np.asarray(val, dtype=np.float64), (arm.n,))
        for j in range(arm.n):
            if not (lo[j] <= v[j] <= hi[j]):
                out.append(f"{key}[{j}] = {v[j]:.6g} ({arm.joint_names[j]}) is outside the joint range "
                           f"[{lo[j]:.6g}, {hi[j]:.6g}]")
    return out


def speed_excess(arm, qd) -> list[tuple[int, float, float, float]]:
    """Joints whose speed went beyond the arm's ``velocity_limit`` (URDF ``<limit velocity>``).

    ``qd`` (K, n) [rad/s or m/s] is a run's logged joint velocity.  Returns one
    ``(joint, peak |qd|, limit, first time index beyond it)`` per joint with ``max |qd| > limit``
    (a joint without a limit, ``inf``, never appears).

    Notes
    -----
    The URDF's velocity is the drive's top speed; it carries no torque-speed curve (no no-load
    speed, no back-EMF slope, no current limit at speed), so fitsmc does not invent one: the
    plant's drive torque does not depend on the speed, and a run that goes beyond the limit is
    marked ``suspect`` by :func:`fitsmc.result.sanity_checks` (``joint_speed``), naming the
    joint, its peak speed, the limit and when it was first exceeded.  That is what the real arm
    does with such a command too: a UR controller, for one, stops the arm (protective stop) when
    a joint exceeds its speed limit rather than drive on at reduced torque.  No margin: the limit
    is the drive's rating.
    """
    v = np.asarray(qd, dtype=np.float64)
    v = v.reshape(-1, 1) if v.ndim == 1 else v
    n = v.shape[1]
    lim = getattr(arm, "velocity_limit", None)
    lim = np.broadcast_to(np.asarray(np.inf if lim is None else lim, dtype=np.float64), (n,))
    out = []
    # nothing exceeds an infinite limit (NaN is the non-finite check's): skip the pass over the log
    if v.shape[0] == 0 or not np.any(np.isfinite(lim)):
        return out
    v = np.abs(v)
    peak = v.max(axis=0)
    for j in range(n):
        if peak[j] > lim[j]:
            out.append((j, float(peak[j]), float(lim[j]), int(np.flatnonzero(v[:, j] > lim[j])[0])))
    return out


#: peak speed of the minimum-jerk quintic per unit amplitude and duration: max ds/dtau of
#: s = 10 tau^3 - 15 tau^4 + 6 tau^5, at tau = 1/2
QUINTIC_PEAK_SPEED = 1.875


def reference_too_fast(arm, ref) -> list[str]:
    """Problems of a ``[reference]`` whose own peak speed exceeds the arm's ``velocity_limit``.

    Closed forms: quintic ``1.875 |final - initial| / duration``, sine ``2 pi frequency
    |amplitude|``; a step has no speed of its own (the controller sets it) and is not checked.
    One message per joint, naming the key, the joint, the peak speed and the limit."""
    n = arm.n
    lim = getattr(arm, "velocity_limit", None)
    lim = np.broadcast_to(np.asarray(np.inf if lim is None else lim, dtype=np.float64), (n,))
    vec = lambda v: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))  # noqa: E731
    if ref.kind == "quintic":
        peak = QUINTIC_PEAK_SPEED * np.abs(vec(ref.final) - vec(ref.initial)) / float(ref.duration)
        how = "1.875 |reference.final - reference.initial| / reference.duration"
    elif ref.kind == "sine":
        peak = 2.0 * math.pi * vec(ref.frequency) * np.abs(vec(ref.amplitude))
        how = "2 pi reference.frequency |reference.amplitude|"
    else:
        return []
    return [f"the reference's peak speed {how} = {peak[j]:.4g} on joint {j} ({arm.joint_names[j]}) exceeds its "
            f"velocity limit {lim[j]:.4g} (URDF <limit velocity>)" for j in range(n) if peak[j] > lim[j]]

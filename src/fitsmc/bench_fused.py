"""The bench's kernel scenario written by hand as one numba function: the ceiling fitsmc is held to.

:func:`fitsmc.bench.kernel_scenario` (4 joints of the ED-7220C, LuGre on every joint, FIT-SMC
with ``feedback = "none"`` on the true state, plant step 0.1 ms, one control update per plant
step) is coded here the way a competent numba programmer would write that one closed loop:
one ``@njit`` function (:func:`fitsmc.bench_fused_kernel.fused_run`) whose body holds the step reference, FIT-SMC (Eqs. 27-37 as corrected
in :mod:`fitsmc.controller.fitsmc`), the forward kinematics, CRBA and RNEA of the chain
(Eq. 1), the L D L^T solves, the implicit LuGre friction solve (Eqs. 6-9, exact bristle
update, :mod:`fitsmc.friction`) and RK4 (:mod:`fitsmc.plant`), as loops over plain float64
arrays: no tuples, no cfuncs, no function pointers, no calls, scratch allocated once per run.

It computes the same map as fitsmc's kernel, operation for operation (the same expressions in
the same order, no ``fastmath``), so its trajectory is bitwise fitsmc's; the test
``tests/test_bench_fused.py`` checks the agreement at every plant step.  What it does not do
that fitsmc does: it knows the blocks at compile time (no block dispatch), skips the RNEA's
``qdd`` terms in the plant's bias (they are products with an exact 0), logs only ``q, qd, z,
tau``, and has no end stops, no frictionless joints, no prismatic joints (the scenario has
none; :func:`pack_scenario` refuses them).  The controller's kinematics at ``q`` are not shared
with the plant's, although the scenario's nominal model equals the plant's: fitsmc's controller
only knows the nominal model, so sharing them would measure a shortcut no fitsmc run may take.

:func:`bench_fused` times both kernels in alternating pairs (each first in half) in several fresh
processes (:data:`FUSED_PROCESSES`), and reports ``kernel_vs_hand_fused`` = fitsmc steps/s over fused
steps/s, the median of every pair's ratio (``fitsmc bench --json``).
"""

from __future__ import annotations

import time

import numpy as np


from .bench_fused_kernel import (L_OFFSET, L_ROT, L_POS, L_MASS, L_COM, L_INERTIA, L_ARMATURE, LINK_COLS, W_BASE_ROT, W_BASE_POS, W_GRAVITY, F_S0, F_S1, F_S2, F_TC, F_TS, F_WS, F_K, G_ALPHA, G_BETA, G_GAMMA, G_U1, G_U2, G_PHI, X_Q, X_QD, X_Z, X_TAU, FUSED_OK, FUSED_DIVERGED, FUSED_SINGULAR, FUSED_TORQUE, fused_run)  # noqa: F401


def pack_scenario(arm, friction, controller, q_final):
    """The arrays :func:`fused_run` takes, from the scenario's objects: ``(link, world, fric, gains,
    q_final)``.  Refuses what the hand-fused kernel does not code (one-line ValueError)."""
    from .controller import FITSMC

    m = arm.model
    n = arm.n
    if np.any(np.asarray(m.jtype) != 0.0):
        raise ValueError(f"bench_fused: arm.jtype must be all revolute (0), got {np.asarray(m.jtype).tolist()}")
    if np.any(np.asarray(friction.enabled) != 1.0):
        raise ValueError(f"bench_fused: friction.enabled must be true on every joint, got {friction.enabled.tolist()}")
    if not isinstance(controller, FITSMC):
        raise ValueError(f"bench_fused: controller must be FITSMC, got {type(controller).__name__}")
    for key, want in (("switch", "sat"), ("feedback", "none"), ("reaching_inside_mass", True)):
        if getattr(controller, key) != want:
            raise ValueError(f"bench_fused: controller.{key} must be {want!r}, got {getattr(controller, key)!r}")
    if controller.n != n or friction.n != n:
        raise ValueError(f"bench_fused: controller and friction must have {n} joints, got {controller.n}, {friction.n}")
    link = np.zeros((n, LINK_COLS))
    link[:, L_OFFSET] = m.offset
    link[:, L_ROT:L_ROT + 9] = np.asarray(m.rot).reshape(n, 9)
    link[:, L_POS:L_POS + 3] = m.pos
    link[:, L_MASS] = m.mass
    link[:, L_COM:L_COM + 3] = m.com
    link[:, L_INERTIA:L_INERTIA + 9] = np.asarray(m.inertia).reshape(n, 9)
    link[:, L_ARMATURE] = m.armature
    world = np.concatenate([np.asarray(m.base_rot).ravel(), m.base_pos, m.gravity]).astype(np.float64)
    fric = np.stack([friction.sigma0, friction.sigma1, friction.sigma2, friction.tau_coulomb, friction.tau_static,
                     friction.omega_stribeck, friction.exponent], axis=1).astype(np.float64)
    gains = np.stack([controller.alpha, controller.beta, controller.exponent, controller.reaching_linear,
                      controller.reaching_switch, controller.boundary_layer], axis=1).astype(np.float64)
    qf = np.ascontiguousarray(np.broadcast_to(np.asarray(q_final, dtype=np.float64), (n,)))
    return (np.ascontiguousarray(link), world, np.ascontiguousarray(fric), np.ascontiguousarray(gains), qf)


def run_fused(t_final: float = 5.0, dt: float = 1e-4, log_period: float | None = None, packed=None) -> dict:
    """The hand-fused kernel on :func:`fitsmc.bench.kernel_scenario`: logs ``t`` (K,) and ``q, qd,
    z, tau`` (K, n) every ``log_period`` (default: the scenario's, 1 ms), the final state included.

    ``packed`` replaces :func:`pack_scenario`'s arrays (a test perturbs them)."""
    from .bench_scenarios import Q_FINAL, kernel_scenario

    for name, val in (("t_final", t_final), ("dt", dt), ("log_period", 1.0 if log_period is None else log_period)):
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not (np.isfinite(val) and val > 0):
            raise ValueError(f"bench_fused: {name} must be a finite number > 0 s, got {val!r}")
    arm, fr, kw = kernel_scenario(t_final, dt)
    log_period = kw["log_period"] if log_period is None else log_period
    log_every = max(1, int(round(log_period / dt)))
    if packed is None:
        packed = pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    n_steps = int(round(t_final / dt))
    n_log = n_steps // log_every + 1
    log_t = np.zeros(n_log)
    log_x = np.zeros((n_log, 4, arm.n))
    status = np.zeros(3, dtype=np.int64)
    x0 = np.zeros((3, arm.n))
    fused_run(*packed, x0, float(dt), n_steps, log_every, log_t, log_x, status)
    k = int(status[2])
    return {"time": log_t[:k], "q": log_x[:k, X_Q], "qd": log_x[:k, X_QD], "z": log_x[:k, X_Z],
            "tau": log_x[:k, X_TAU], "code": int(status[0]), "steps": int(status[1])}


#: the fewest alternating pairs :func:`bench_fused` times (an even number: A B, B A, ...)
MIN_PAIRS = 8

#: the largest |q_fitsmc - q_fused| [rad] at any plant step for the two kernels to count as the same map
AGREEMENT_LIMIT_RAD = 1e-12


def agreement(fitsmc_q, fused_q) -> float:
    """max |q_fitsmc - q_fused| [rad] over every logged sample and joint; inf when the two logs
    differ in length or hold a non-finite value (NaN never passes)."""
    a = np.asarray(fitsmc_q, dtype=np.float64)
    b = np.asarray(fused_q, dtype=np.float64)
    if a.shape != b.shape or a.size == 0:
        return float("inf")
    d = np.abs(a - b)
    if not np.all(np.isfinite(d)):
        return float("inf")
    return float(d.max())


def check_agreement(t_final: float = 5.0, dt: float = 1e-4, packed=None) -> dict:
    """Both kernels with a log at every plant step: ``{"agreement_rad", "bitwise", "steps", "agrees"}``."""
    from .simulation import simulate
    from .bench_scenarios import kernel_scenario

    arm, fr, kw = kernel_scenario(t_final, dt)
    kw["log_period"] = dt
    res = simulate(arm, fr, **kw)
    fz = run_fused(t_final, dt, log_period=dt, packed=packed)
    d = agreement(res.q, fz["q"])
    bitwise = bool(d == 0.0 and all(np.array_equal(getattr(res, k), fz[k]) for k in ("qd", "z", "tau")))
    return {"agreement_rad": d, "bitwise": bitwise, "steps": int(res.meta["plant_steps"]),
            "agrees": bool(d <= AGREEMENT_LIMIT_RAD), "limit_rad": AGREEMENT_LIMIT_RAD}


#: separate processes the pairs are spread over (each times ``max(MIN_PAIRS, repeats)`` pairs):
#: each process places both kernels' code and data anew, and one placement can favour one kernel
#: in all of its pairs.  Measured (kernel scenario, 8 pairs per process, this VM): process medians
#: 0.92, 1.00, 0.99, 1.00, 0.98 and 1.06, one process's pairs all within 1.04-1.08, and one
#: bench's single process read 0.86 while every other run of that hour read 0.92-1.06.
FUSED_PROCESSES = 4
#: the longest one timing process may take [s] (8 pairs of the bench's 5 s runs take about 4 s)
PAIRS_TIMEOUT_S = 600.0

#: the program of one timing process: ``pairs t_final fitsmc_first`` -> JSON of :func:`time_pairs`
_PAIRS_CHILD = r"""
import json, sys
from fitsmc.bench_fused import time_pairs
print(json.dumps(time_pairs(int(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1")))
"""


def time_pairs(pairs: int, t_final: float = 5.0, fitsmc_first: bool = True) -> dict:
    """Time ``pairs`` alternating pairs of fitsmc's kernel scenario (``simulate``) and the hand-fused
    kernel in this process, after one warm-up run of each: CPU seconds (``time.process_time``)
    per run, ``{"fitsmc_cpu_s": [...], "fused_cpu_s": [...]}``.  The pairs run in A B, B A order,
    each kernel first in half of them (``fitsmc_first``: fitsmc in the first pair), so that a drift
    of the machine's speed within a pair favours neither."""
    from .simulation import simulate
    from .bench_scenarios import Q_FINAL, kernel_scenario

    arm, fr, kw = kernel_scenario(t_final)
    packed = pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    simulate(arm, fr, **kw)
    run_fused(t_final, packed=packed)
    t_fit, t_fus = [], []

    def fitsmc_run():
        c0 = time.process_time()
        simulate(arm, fr, **kw)
        t_fit.append(time.process_time() - c0)

    def fused_run_timed():
        c0 = time.process_time()
        run_fused(t_final, packed=packed)
        t_fus.append(time.process_time() - c0)

    for k in range(int(pairs)):
        first, second = (fitsmc_run, fused_run_timed) if (k % 2 == 0) == fitsmc_first else (fused_run_timed, fitsmc_run)
        first()
        second()
    return {"fitsmc_cpu_s": t_fit, "fused_cpu_s": t_fus}


def _pairs_in_process(pairs: int, t_final: float, fitsmc_first: bool) -> dict:
    """:func:`time_pairs` in a fresh Python process that imports this very fitsmc."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    src = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    try:
        out = subprocess.run([sys.executable, "-c", _PAIRS_CHILD, str(int(pairs)), repr(float(t_final)),
                              "1" if fitsmc_first else "0"], env=env, capture_output=True, text=True,
                             timeout=PAIRS_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"bench_fused: a timing process did not finish in {PAIRS_TIMEOUT_S:g} s "
                           f"({int(pairs)} pairs of {float(t_final):g} s simulated)") from None
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"bench_fused: a timing process failed (exit {out.returncode}): {tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def pooled_ratio(per_process) -> dict | None:
    """fitsmc steps/s over fused steps/s from the pairs of every process (``[(fitsmc_cpu_s,
    fused_cpu_s), ...]``): the median of the per-pair ratios (fused time over fitsmc time, each
    pair from one process), its 95 % interval (``scipy.stats.bootstrap`` over the pooled pairs,
    percentile method, a fixed seed), the extreme pairs and each process's median."""
    with np.errstate(divide="ignore", invalid="ignore"):      # a zero or NaN time is refused below
        ratios = [np.asarray(fus, dtype=float) / np.asarray(fit, dtype=float) for fit, fus in per_process]
    pooled = np.concatenate(ratios) if ratios else np.zeros(0)
    if pooled.size == 0 or not np.all(np.isfinite(pooled)) or np.any(pooled <= 0):
        return None
    med = float(np.median(pooled))
    if pooled.size >= 2 and np.ptp(pooled) > 0:
        from scipy.stats import bootstrap

        ci = bootstrap((pooled,), np.median, confidence_level=0.95, n_resamples=2000, method="percentile",
                       random_state=np.random.default_rng(0)).confidence_interval
        lo, hi = float(ci.low), float(ci.high)
    else:
        lo = hi = med
    return {"median": med, "ci95": [lo, hi], "min": float(pooled.min()), "max": float(pooled.max()),
            "n": int(pooled.size), "processes": [float(np.median(r)) for r in ratios]}


def bench_fused(repeats: int = 5, t_final: float = 5.0, log=None, processes: int = FUSED_PROCESSES) -> dict:
    """fitsmc's kernel scenario (``simulate``, as ``fitsmc bench``'s kernel figure) and the hand-fused
    kernel timed alternately, ``max(MIN_PAIRS, repeats)`` pairs (rounded up to even, A B, B A:
    :func:`time_pairs`) in each of ``processes`` fresh processes, one after the other; odd
    processes start with the hand-fused kernel.

    ``kernel_vs_hand_fused`` is the median of all the pairs' ratios (:func:`pooled_ratio`).  Times
    are CPU seconds of each timing process, so other load on a shared machine inflates neither
    side; the ratio counts only when the trajectories agree (checked here, at every plant step).
    """
    if isinstance(processes, bool) or not isinstance(processes, int) or not 1 <= processes <= 64:
        raise ValueError(f"bench_fused: processes must be an integer in 1..64, got {processes!r}")
    repeats = max(MIN_PAIRS, int(repeats))
    repeats += repeats % 2
    check = check_agreement(t_final)
    if log:
        log(f"hand-fused kernel agrees with fitsmc's to {check['agreement_rad']:.1e} rad "
            f"({'bitwise' if check['bitwise'] else 'not bitwise'}) over {check['steps']:,} steps; "
            f"timing {repeats} pairs in each of {processes} processes")
    per = []
    for k in range(processes):
        r = _pairs_in_process(repeats, t_final, fitsmc_first=k % 2 == 0)
        per.append((r["fitsmc_cpu_s"], r["fused_cpu_s"]))
    t_fit = [x for fit, _ in per for x in fit]
    t_fus = [x for _, fus in per for x in fus]
    steps = int(round(t_final / 1e-4))
    stats = pooled_ratio(per) if check["agrees"] else None
    ratio = stats["median"] if stats is not None else None
    return {"ratio": stats, "steps": steps, "repeats": repeats, "processes": processes, "clock": "process_time",
            "fitsmc_steps_per_s": float(steps / np.median(t_fit)), "fused_steps_per_s": float(steps / np.median(t_fus)),
            "fitsmc_cpu_s": [float(x) for x in t_fit], "fused_cpu_s": [float(x) for x in t_fus],
            "kernel_vs_hand_fused": ratio, "agreement_rad": check["agreement_rad"], "bitwise": check["bitwise"],
            "agrees": check["agrees"]}


def fused_lines(fused: dict) -> str:
    """The sentence under fitsmc's own figures (docs/benchmarks.md) on the hand-fused ceiling."""
    agree = (f"its trajectory equals fitsmc's {'bitwise' if fused['bitwise'] else 'to ' + format(fused['agreement_rad'], '.1e') + ' rad'} "
             f"at every one of the {fused['steps']:,} plant steps")
    if fused["kernel_vs_hand_fused"] is None:
        verdict = (f"it disagrees with fitsmc's ({fused['agreement_rad']:.1e} rad > {AGREEMENT_LIMIT_RAD:g} rad), "
                   "so no ratio is reported")
    else:
        r = fused["ratio"]
        procs = r.get("processes") or []
        spread = (f"; the processes' medians {min(procs):.2f}-{max(procs):.2f}" if len(procs) > 1 else "")
        verdict = (f"fitsmc's kernel runs at {fused['kernel_vs_hand_fused']:.2f}x of it, the median of "
                   f"{r['n']} alternating pairs (95 % interval {r['ci95'][0]:.2f}-{r['ci95'][1]:.2f}{spread}; "
                   f"{fused['repeats']} pairs in each of {fused.get('processes', 1)} fresh processes, each kernel "
                   f"first in half of them; {fused['fitsmc_steps_per_s']:,.0f} against "
                   f"{fused['fused_steps_per_s']:,.0f} steps/s, CPU time)")
    return ("Hand-fused ceiling (`fitsmc.bench_fused`): the kernel scenario written by hand as one numba function "
            "(every block, the dynamics, the friction solve and RK4 inlined into loops over plain arrays, no "
            f"tuples or cfuncs); {agree}; {verdict}.")

"""Tests of fitsmc.plant: the implicit friction step against a stiff reference solver, the
step bound, the issue-9 examples, and the paper's Table 3 pinned as a regression.

Independent checks: scipy's LSODA at rtol 1e-10 on the full, smooth LuGre ODE (Eqs. 1, 6-10),
the z_ss-form derivative of ``tests/reference/lugre_ref.py`` and central differences.
(Radau's finite-difference Jacobian overflows on this ODE: a perturbed bristle state makes
``|v| z`` blow up in one column, so LSODA is the stiff reference.)
"""

from __future__ import annotations

import json
import re
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fitsmc
import fitsmc.plant as pl
from fitsmc.build import build
from fitsmc.config import parse_config
from fitsmc.friction import LuGre, lugre_held
from fitsmc.paper import METRICS, joint_metrics, paper_config_path, paper_values

try:
    from reference import lugre_ref
except ImportError:  # tests/ importable as a package
    from tests.reference import lugre_ref

GOLDEN_TABLE3 = Path(__file__).parent / "golden" / "table3.json"
LOAD_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0])


# ============================================================================ helpers
def light_arm():
    """The 5-joint preset without rotor inertia: the roll joint has M55 ~ 8e-4 kg m^2."""
    return fitsmc.ed7220c(joints=5).replace(armature=np.zeros(5))


def lsoda(arm, fric, q0, tau, t_final):
    """The full LuGre ODE (q, qd, z), Eqs. 1 and 6-10, by LSODA at tight tolerances."""
    n = arm.n

    def f(t, x):
        q, v, z = x[:n], x[n:2 * n], x[2 * n:]
        zd = fric.zdot(v, z)
        tf = (fric.sigma0 * z + fric.sigma1 * zd + fric.sigma2 * v) * fric.enabled
        return np.concatenate([v, arm.forward_dynamics(q, v, tau - tf), zd])

    x0 = np.concatenate([q0, np.zeros(2 * n)])
    sol = solve_ivp(f, (0.0, t_final), x0, method="LSODA", rtol=1e-10, atol=1e-12, dense_output=True)
    assert sol.success, sol.message
    return sol


def plant_run(arm, fric, q0, tau, t_final, h):
    """The plant kernel stepped at h under a constant torque; returns (t, q, qd)."""
    n = arm.n
    pw = pl.make_plant_work(n)
    q, qd, z, tf = q0.copy(), np.zeros(n), np.zeros(n), np.zeros(n)
    ts, qs, vs = [0.0], [q.copy()], [qd.copy()]
    for k in range(int(round(t_final / h))):
        assert pl.plant_step(arm.model, fric.model, pw, q, qd, z, tau, h, tf) == 0
        ts.append((k + 1) * h)
        qs.append(q.copy())
        vs.append(qd.copy())
    return np.array(ts), np.array(qs), np.array(vs)


def loaded_case(load):
    """Light arm at q0 under gravity compensation plus ``load * tau_s`` on every joint."""
    arm, fric = light_arm(), LuGre(5)
    q0 = np.array([0.0, -0.5, 0.8, 0.2, 0.0])
    tau = arm.inverse_dynamics(q0, np.zeros(5), np.zeros(5)) + load * fric.tau_static * LOAD_SIGNS
    return arm, fric, q0, tau


@pytest.fixture(scope="module")
def stuck_reference():
    arm, fric, q0, tau = loaded_case(0.5)
    return arm, fric, q0, tau, lsoda(arm, fric, q0, tau, 0.5)


@pytest.fixture(scope="module")
def sliding_reference():
    arm, fric, q0, tau = loaded_case(1.3)
    return arm, fric, q0, tau, lsoda(arm, fric, q0, tau, 0.5)


def paper_dict():
    return tomllib.loads(paper_config_path().read_text())


def paper_small_steps(dt, t_final=2.0):
    """The paper arm and controller with 2 mrad steps (all joints below stiction) at dt."""
    d = paper_dict()
    d["reference"]["final"] = [0.002, -0.002, 0.002, 0.002]
    # a whole number of control periods (the horizon rule of simulate), the nearest to t_final
    d["sim"].update(dt_plant=dt, control_period=dt, log_period=dt, t_final=max(1, round(t_final / dt)) * dt)
    return d


# ============================================================================ held friction
@pytest.mark.parametrize("exponent", [1.0, 2.0, 1.5])
def test_held_friction_and_slope_match_reference(exponent):
    """lugre_held: value equal to the exact update, slope equal to the z_ss-form derivative and
    to central differences (away from the kink at v = 0)."""
    fric = LuGre(1, exponent=exponent)
    p = dict(sigma0=2750.0, sigma1=45.2, sigma2=1.819, tau_c=6.975275, tau_s=8.875, omega_s=6.109e-2, k=exponent)
    zb = float(fric.z_bound()[0])
    for dt in (1e-5, 1e-4, 4e-3):
        for z0 in (0.0, 0.7 * zb, -zb):
            for v in (0.0, 1e-9, -3e-4, 0.02, -0.2, 1.5, -12.0):
                zn, t, d = lugre_held(fric.model, 0, v, z0, dt)
                zr, tr, dr = lugre_ref.held(v, z0, dt, **p)
                assert zn == pytest.approx(zr, rel=1e-12, abs=1e-15)
                assert t == pytest.approx(tr, rel=1e-10, abs=1e-10)
                assert d == pytest.approx(dr, rel=1e-7, abs=1e-9), (v, z0, dt)
                if abs(v) > 1e-6:
                    e = 1e-6 * max(abs(v), 1e-3)
                    fd = (lugre_held(fric.model, 0, v + e, z0, dt)[1] - lugre_held(fric.model, 0, v - e, z0, dt)[1]) / (2 * e)
                    assert d == pytest.approx(fd, rel=1e-5, abs=1e-5 * (1 + abs(d)))


def test_stick_slope_at_rest():
    """At v = 0 the slope is the step's pre-sliding stiffness-damping sigma0 h/2 + sigma1 + sigma2."""
    fric = LuGre(1)
    _, _, d = lugre_held(fric.model, 0, 0.0, 0.3 * fric.z_bound()[0], 1e-3)
    assert d == pytest.approx(2750.0 * 1e-3 / 2 + 45.2 + 1.819, rel=1e-14)


# ============================================================================ against LSODA
def test_max_step_from_the_model():
    arm = light_arm()
    c, s0 = 45.2 + 1.819, 2750.0
    # the light arm presents inertias on both sides of critical damping m* = c^2 / (4 sigma0):
    # there the slow pre-sliding root is fastest, 2 sigma0 / c, and h = 1/(4 |lambda|) = c / (8 sigma0)
    lo, hi = pl._inertia_range(arm, np.zeros(5))
    assert lo < c * c / (4 * s0) < hi
    assert pl.max_step(arm, LuGre(5)) == pytest.approx(c / (8 * s0), rel=1e-12)
    assert pl.max_step(arm, LuGre(5, enabled=False)) == float("inf")
    # undamped bristles (zeta = 0): implicit Euler's numerical damping must stay small, omega h <= 0.01
    # at the lightest inertia the arm presents
    assert pl.max_step(arm, LuGre(5, sigma1=0.0, sigma2=0.0)) == pytest.approx(0.01 * np.sqrt(lo / s0), rel=1e-12)
    # a heavy one-joint arm with weak damping (underdamped): the rule min(1/(4 omega), 2 zeta / omega)
    heavy = fitsmc.ed7220c(joints=1)
    m = pl._inertia_range(heavy, np.zeros(1))[0]
    omega, zeta = np.sqrt(s0 / m), 1.0 / (2 * np.sqrt(s0 * m))
    assert pl.max_step(heavy, LuGre(1, sigma1=1.0, sigma2=0.0)) == pytest.approx(
        min(1 / (4 * omega), max(2 * zeta, 0.01) / omega), rel=1e-12)


@pytest.mark.parametrize("h", ["largest accepted", 1e-4])
def test_stuck_light_joints_match_stiff_reference(stuck_reference, h):
    """Torque 0.5 tau_s on every joint of the light arm: each joint sticks after a pre-sliding
    deflection of ~2.4 mrad.  The old explicit split made the roll joint run away at 1e-4."""
    arm, fric, q0, tau, sol = stuck_reference
    h = pl.max_step(arm, fric, q0) if h == "largest accepted" else h
    t, q, qd = plant_run(arm, fric, q0, tau, 0.5, h)
    q_ref = sol.sol(t)[:5].T
    err = np.abs(q - q_ref)
    # measured: 1.9e-4 rad at 4.3 ms, 5.6e-6 rad at 0.1 ms (first order in h)
    tol = 5e-4 if h > 1e-3 else 1.5e-5
    assert np.max(err) <= tol, np.max(err, axis=0)
    assert np.max(np.abs(q[-1] - q_ref[-1])) <= tol / 2
    # stuck: no drift, no oscillation over the last 0.2 s
    late = t >= 0.3
    assert np.max(np.abs(qd[late])) <= 2e-3
    assert np.max(np.ptp(q[late], axis=0)) <= 2e-4
    assert np.max(np.abs(q[-1] - q0)) <= 4e-3


def test_sliding_joints_match_stiff_reference_to_first_order(sliding_reference):
    """Torque 1.3 tau_s: every joint slides (0.8-1.5 rad in 0.5 s).  Error within 2.5 % of the
    travel at the largest accepted step and falling linearly with h."""
    arm, fric, q0, tau, sol = sliding_reference
    h = pl.max_step(arm, fric, q0)
    errs = []
    for hh in (h, h / 4):
        t, q, _ = plant_run(arm, fric, q0, tau, 0.5, hh)
        errs.append(np.max(np.abs(q - sol.sol(t)[:5].T), axis=0))
    travel = np.abs(sol.y[:5, -1] - q0)
    assert np.all(travel > 0.5)
    assert np.all(errs[0] <= 0.025 * travel), errs[0] / travel
    ratio = errs[0] / errs[1]
    assert np.all((ratio > 3.0) & (ratio < 5.0)), ratio


# ============================================================================ issue-9 examples
def arm_file_without_armature(tmp_path) -> str:
    """The ED-7220C preset with armature = 0 on every joint (plant and nominal model)."""
    src = Path(fitsmc.arm.__file__).parent / "presets" / "ed7220c.toml"
    text, k = re.subn(r"^armature = 0\.05$", "armature = 0.0", src.read_text(), flags=re.M)
    assert k == 5
    path = tmp_path / "ed7220c_no_armature.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("roll_step", [0.0, 1.0])
def test_roll_joint_without_armature(tmp_path, roll_step):
    """Issue 9 A2: the 5-joint paper run without armature at dt 1e-4.  With the roll joint held
    at 0 (coupling torques below stiction) it reached 0.32 rad at 143 rad/s; physically it
    sticks within ~2.8e-4 rad.  With a 1 rad step it now settles (measured 13.5 % overshoot,
    t_s 0.14 s: poor on a joint of 8e-4 kg m^2, but no stick-slip and no divergence)."""
    d = paper_dict()
    d["arm"] = {"joints": 5, "file": arm_file_without_armature(tmp_path), "payload": 1.0}
    d["reference"]["final"] = [1.0, -1.0, 1.0, 1.0, roll_step]
    run = build(parse_config(d))
    assert np.all(run.arm.armature == 0) and np.all(run.nominal_arm.armature == 0)
    res = run.simulate()
    assert res.success, res.message
    late = res.time >= 1.0
    if roll_step == 0.0:
        assert np.max(np.abs(res.q[:, 4])) <= 5e-4       # measured 2.4e-4 rad
        assert np.max(np.abs(res.qd[:, 4])) <= 0.05      # was 143 rad/s
    else:
        assert abs(res.q[-1, 4] - 1.0) <= 1e-5           # measured 7.7e-8 rad
        assert np.max(np.abs(res.q[:, 4] - 1.0)) <= 1.0 + 1e-9
        assert np.max(res.q[:, 4]) <= 1.2                # measured 13.5 % overshoot
    assert np.max(np.abs(res.qd[late])) <= 0.01


@pytest.mark.parametrize("dt", [4e-3, 6e-3])
def test_paper_arm_small_steps_refused_beyond_the_bound(dt):
    """2 mrad steps at dt_plant 4e-3 / 6e-3: beyond the plant's accurate step for this arm
    (3.9 ms), so refused with the bound in a one-line message (they oscillated at 2.4 rad/s)."""
    run = build(parse_config(paper_small_steps(dt)))
    with pytest.raises(ValueError) as ei:
        run.simulate()
    msg = str(ei.value)
    h = pl.max_step(run.arm, run.friction)
    assert "\n" not in msg and f"sim.dt_plant = {dt:g} s" in msg and f"{h:.3g} s" in msg, msg


@pytest.mark.parametrize("dt", ["largest accepted", 6e-3])
def test_paper_arm_small_steps_do_not_oscillate(dt, monkeypatch):
    """The same 2 mrad steps at the largest accepted step, and (guard lifted) at 6e-3: the joints
    stay stuck near 0 as at dt = 1e-4, without the old oscillation and drift of up to 130 mrad."""
    if dt != "largest accepted":
        monkeypatch.setattr(fitsmc.simulation, "check_step", lambda *a, **k: None)
    h0 = pl.max_step(fitsmc.ed7220c(joints=4), LuGre(4)) if dt == "largest accepted" else dt
    run = build(parse_config(paper_small_steps(1e-4)))
    h = pl.max_step(run.arm, run.friction) if dt == "largest accepted" else dt
    assert h == pytest.approx(h0, rel=0.2)
    fine = run.simulate()
    res = build(parse_config(paper_small_steps(h))).simulate()
    assert res.success, res.message
    e = np.abs(res.q - res.q_ref)
    assert np.max(e) <= 2.0e-3 * (1 + 1e-6)         # never beyond the initial 2 mrad error
    late = res.time >= 1.0
    assert np.max(np.abs(res.qd[late])) <= 1e-3
    assert np.max(np.abs(res.q[-1] - fine.q[-1])) <= 1e-4


# ============================================================================ Table 3 pinned
def paper_table3() -> dict:
    res = build(parse_config(paper_dict())).simulate()
    assert res.success, res.message
    return {j: {k: row[k] for k in METRICS} for j, row in joint_metrics(res).items()}


def test_table3_pinned():
    """The paper run's Table 3 against tests/golden/table3.json (tolerances in the file), and
    still better than the paper's on every joint: settling below the paper's, overshoot <= 1 %."""
    golden = json.loads(GOLDEN_TABLE3.read_text())
    ours = paper_table3()
    assert ours.keys() == golden["table3"].keys()
    bad = []
    for j, row in golden["table3"].items():
        for k, want in row.items():
            tol = golden["tolerance"][k]["abs"]
            if not abs(ours[j][k] - want) <= tol:
                bad.append(f"{j}.{k}: {ours[j][k]:.7g} vs pinned {want:.7g} (tolerance {tol:g})")
    assert not bad, "Table 3 changed; explain it in the commit and update the golden file:\n" + "\n".join(bad)
    paper = paper_values()["table3"]
    for j, row in ours.items():
        assert row["settling_time_s"] < paper[j]["settling_time_s"], j
        assert row["overshoot_pct"] <= 1.0, j


if __name__ == "__main__" and "--update-table3" in sys.argv:
    data = json.loads(GOLDEN_TABLE3.read_text())
    data["table3"] = {j: {k: round(v, 6) for k, v in row.items()} for j, row in paper_table3().items()}
    GOLDEN_TABLE3.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {GOLDEN_TABLE3}; add a 'history' line saying why it changed")


# ============================================================================ the friction cache
def test_cached_held_friction_is_lugre_held_bit_for_bit():
    """lugre_held_cached: a miss computes and keeps the velocity terms, a hit (the same velocity,
    +0 after -0) reuses them; either way lugre_held's numbers exactly; NaN never hits."""
    from fitsmc.friction import LUGRE_CACHE_ROWS, lugre_held_cached

    fric = LuGre(3, exponent=[1.0, 2.0, 1.5], enabled=[True, True, False])
    zb = fric.z_bound()
    cache = np.full((LUGRE_CACHE_ROWS, 3), np.nan)
    for v in (0.3, 0.3, -0.0, 0.0, -2.5, -2.5, 1e-12, np.nan, np.nan, 0.3):
        for i in range(3):
            for z0 in (0.0, 0.6 * zb[i], -zb[i]):
                got = lugre_held_cached(fric.model, i, v, z0, 1e-4, cache)
                want = lugre_held(fric.model, i, v, z0, 1e-4)
                np.testing.assert_array_equal(got, want)
        assert cache[0, 2] != cache[0, 2]            # the disabled joint caches nothing
        if v == v:
            assert np.all(cache[0, :2] == v)


def test_the_plant_step_leaves_its_final_velocity_cached_and_plant_step_starts_empty():
    """After a step the cache holds the friction terms at the new qd (the next predictor's
    velocity); plant_step empties it first, so a work area used with another friction model or
    step gives what a fresh one gives."""
    arm = fitsmc.ed7220c(joints=4)
    fa, fb = LuGre(4), LuGre(4, tau_coulomb=3.0, tau_static=4.0)
    tau = np.array([3.0, -8.0, 2.0, 0.5])

    def steps(pw, fric, dt, k):
        q, qd, z, tf = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
        for _ in range(k):
            assert pl.plant_step(arm.model, fric.model, pw, q, qd, z, tau, dt, tf) == 0
        return q, qd, z, tf

    pw = pl.make_plant_work(4)
    assert np.all(np.isnan(pw.buf[pl.PLANT_CACHE]))
    _, qd, _, _ = steps(pw, fa, 1e-4, 30)
    np.testing.assert_array_equal(pw.buf[pl.PLANT_CACHE], qd)
    for fric, dt in ((fb, 1e-4), (fa, 2e-4)):
        reused = steps(pw, fric, dt, 30)
        fresh = steps(pl.make_plant_work(4), fric, dt, 30)
        for a, b in zip(reused, fresh):
            np.testing.assert_array_equal(a, b)

"""Tests of fitsmc.friction: the LuGre model of Eqs. 6-9 with the paper's Table 2.

Independent checks: closed forms (steady state, Stribeck curve), ``scipy.integrate.solve_ivp``
of Eq. 6 with ``v`` held, the NumPy reference in ``tests/reference/lugre_ref.py``, and the
invariant |z| <= tau_s / sigma0 over generated velocity sequences.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from fitsmc.friction import (
    TABLE2, LuGre, PassivityWarning, bristle_torque, lugre_step, lugre_zdot, stribeck,
)

try:
    from reference import lugre_ref as ref
except ImportError:  # tests/ importable as a package
    from tests.reference import lugre_ref as ref

TC = TABLE2["tau_coulomb"]
TS = TABLE2["tau_static"]
WS = TABLE2["omega_stribeck"]
S0, S1, S2 = TABLE2["sigma0"], TABLE2["sigma1"], TABLE2["sigma2"]
BOUND = TS / S0
EXTREME_V = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e10, -1e10]


def params(k=1.0):
    return dict(sigma0=S0, tau_c=TC, tau_s=TS, omega_s=WS, k=k)


def step1(f: LuGre, v: float, z: float, dt: float):
    zn, zm, zd = f.step(np.array([v]), np.array([z]), dt)
    return float(zn[0]), float(zm[0]), float(zd[0])


def rate(f: LuGre, v: float) -> float:
    """a = sigma0 |v| / g(v) [1/s]."""
    return S0 * abs(v) / float(f.g(np.array([v]))[0])


# ============================================================================ closed forms
@pytest.mark.parametrize("exponent", [1.0, 2.0])
@pytest.mark.parametrize("v", [1e-6, -1e-6, 0.01, WS, -0.3, 1.0, -2.5, 10.0, -10.0])
def test_steady_state_at_constant_velocity(v, exponent):
    f = LuGre(1, exponent=exponent)
    a = rate(f, v)
    dt = 2.0 / a                       # each exact step contracts the error by e^-2
    z = 0.0
    for _ in range(40):
        z, zm, zd = step1(f, v, z, dt)
    z_ss = float(f.z_steady(np.array([v]))[0])
    assert z_ss == pytest.approx(math.copysign(1.0, v) * ref.g(v, TC, TS, WS, exponent) / S0, rel=1e-14)
    assert z == pytest.approx(z_ss, rel=1e-9)
    assert zm == pytest.approx(z_ss, rel=1e-9)
    torque = S0 * zm + S1 * zd + S2 * v
    ss = float(f.steady_state(np.array([v]))[0])
    assert ss == pytest.approx(ref.steady_state(v, S2, TC, TS, WS, exponent), rel=1e-14)
    assert torque == pytest.approx(ss, rel=1e-9)
    # the same through the kernels used by the plant
    out = np.zeros(1)
    bristle_torque(f.model, np.array([zm]), np.array([zd]), out)
    assert out[0] + S2 * v == pytest.approx(ss, rel=1e-9)
    # a practical step (1 ms) converges to the same point
    z = 0.0
    n = int(math.ceil(60.0 / (a * 1e-3)))
    if n <= 200:
        for _ in range(n):
            z, zm, zd = step1(f, v, z, 1e-3)
        assert z == pytest.approx(z_ss, rel=1e-9)


def test_steady_state_limits():
    f = LuGre(1)
    # |v| -> 0+: stiction level; |v| >> omega_s: Coulomb plus viscous
    assert f.steady_state(np.array([1e-12]))[0] == pytest.approx(TS, rel=1e-9)
    assert f.steady_state(np.array([-1e-12]))[0] == pytest.approx(-TS, rel=1e-9)
    assert f.steady_state(np.array([10.0]))[0] == pytest.approx(TC + 10.0 * S2, rel=1e-14)
    assert f.steady_state(np.array([0.0]))[0] == 0.0
    assert f.z_bound()[0] == pytest.approx(BOUND, rel=1e-15)


@pytest.mark.parametrize("v", [-3.0, -WS, -1e-3, 1e-3, WS / 2, WS, 0.2, 5.0])
def test_stribeck_printed_formula(v):
    f1 = LuGre(1, exponent=1.0)
    f2 = LuGre(1, exponent=2.0)
    f15 = LuGre(1, exponent=1.5)
    x = abs(v) / WS
    g1 = TC + (TS - TC) * math.exp(-x)
    g2 = TC + (TS - TC) * math.exp(-(v / WS) ** 2)
    g15 = TC + (TS - TC) * math.exp(-(x ** 1.5))
    for f, expect in ((f1, g1), (f2, g2), (f15, g15)):
        assert f.g(np.array([v]))[0] == pytest.approx(expect, rel=1e-14)
        assert stribeck(f.model, 0, v) == pytest.approx(expect, rel=1e-14)
    if abs(v) == WS:  # both forms give tau_c + (tau_s - tau_c) / e at the Stribeck velocity
        assert g1 == pytest.approx(TC + (TS - TC) / math.e, rel=1e-15) and g2 == pytest.approx(g1, rel=1e-15)
    else:
        assert (g2 > g1) == (x < 1.0)
    assert TC <= g1 <= TS and TC <= g2 <= TS


# ============================================================================ exact step vs ODE solver
def _gauss_mean(sol, t_end):
    """Exact time average over [0, t_end] of the piecewise-polynomial dense output (order <= 15)."""
    xg, wg = np.polynomial.legendre.leggauss(8)
    ts = sol.t
    lo, hi = ts[:-1], ts[1:]
    half = 0.5 * (hi - lo)
    t = (0.5 * (hi + lo))[:, None] + half[:, None] * xg[None, :]
    y = sol.sol(t.ravel())[0].reshape(t.shape)
    return float(np.sum(half[:, None] * wg[None, :] * y)) / t_end


@pytest.mark.parametrize("exponent", [1.0, 2.0])
@pytest.mark.parametrize("dt", [1e-6, 1e-4, 1e-2, 1.0])
def test_exact_step_matches_solve_ivp(dt, exponent):
    """Eq. 6 with v held, integrated for the deflection change y = z - z0 (so rtol applies to it)."""
    f = LuGre(1, exponent=exponent)
    rng = np.random.default_rng(int(1e6 * dt) + int(exponent))
    for v in (0.0, 1e-6, -0.03, WS, 0.5, -2.0, 10.0):
        z0 = float(rng.uniform(-BOUND, BOUND))
        a = rate(f, v)

        def rhs(t, y, v=v, z0=z0, a=a):
            return [v - a * (z0 + y[0])]

        sol = solve_ivp(rhs, (0.0, dt), [0.0], method="DOP853", rtol=1e-12, atol=1e-30, dense_output=True)
        assert sol.success
        dz_ivp = float(sol.y[0, -1])
        dzm_ivp = _gauss_mean(sol, dt)
        zn, zm, zd = step1(f, v, z0, dt)
        tol = 1e-14 * BOUND
        assert zn - z0 == pytest.approx(dz_ivp, rel=1e-9, abs=tol)
        assert zm - z0 == pytest.approx(dzm_ivp, rel=1e-9, abs=tol)
        assert zd * dt == pytest.approx(dz_ivp, rel=1e-9, abs=tol)
        r = ref.step(v, z0, dt, **params(exponent))
        assert zn == pytest.approx(r[0], rel=1e-13, abs=1e-15 * BOUND)
        assert zm - z0 == pytest.approx(r[1] - z0, rel=1e-11, abs=1e-15 * BOUND)
        assert zd == pytest.approx(r[2], rel=1e-12, abs=1e-15 * BOUND / dt)


def test_stiff_step_radau():
    """The stiffest case (10 rad/s, 1 s: a dt ~ 4e3) also agrees with an implicit solver."""
    f = LuGre(1)
    v, z0, dt = 10.0, -0.9 * BOUND, 1.0
    a = rate(f, v)
    assert a * dt > 3e3
    sol = solve_ivp(lambda t, y: [v - a * (z0 + y[0])], (0.0, dt), [0.0], method="Radau",
                    rtol=1e-12, atol=1e-20, jac=lambda t, y: [[-a]])
    zn, _, _ = step1(f, v, z0, dt)
    assert zn - z0 == pytest.approx(sol.y[0, -1], rel=1e-9)
    assert zn == pytest.approx(float(f.z_steady(np.array([v]))[0]), rel=1e-14)


@pytest.mark.parametrize("exponent", [1.0, 2.0, 1.5])
def test_kernels_match_reference(exponent):
    rng = np.random.default_rng(42 + int(10 * exponent))
    n = 64
    f = LuGre(n, exponent=exponent)
    for _ in range(10):
        v = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-7, 1.3, n)
        v[:4] = [0.0, 1e-300, -1e10, 1e10]
        z = rng.uniform(-BOUND, BOUND, n)
        dt = float(10.0 ** rng.uniform(-6, 0))
        zn, zm, zd = f.step(v, z, dt)
        zdk = np.zeros(n)
        lugre_zdot(f.model, v, z, zdk)
        zdp = f.zdot(v, z)
        tq = f.torque(v, z)
        for i in range(n):
            r = ref.step(v[i], z[i], dt, **params(exponent))
            assert zn[i] == pytest.approx(r[0], rel=1e-13, abs=1e-15 * BOUND)
            # the kernel's phi2 = (x - (1 - e^-x)) / x^2 cancels for x just above its series
            # range (1e-4): ~2e-12 relative error in the mean's increment, hence 1e-11 here
            assert zm[i] - z[i] == pytest.approx(r[1] - z[i], rel=1e-11, abs=1e-15 * BOUND)
            assert zd[i] * dt == pytest.approx(r[2] * dt, rel=1e-12, abs=1e-15 * BOUND)
            zdr = ref.zdot(v[i], z[i], **params(exponent))
            assert zdk[i] == pytest.approx(zdr, rel=1e-13, abs=1e-300)
            assert zdp[i] == pytest.approx(zdr, rel=1e-13, abs=1e-300)
            assert tq[i] == pytest.approx(ref.torque(v[i], z[i], S0, S1, S2, TC, TS, WS, exponent), rel=1e-12)
            assert f.g(v)[i] == pytest.approx(ref.g(v[i], TC, TS, WS, exponent), rel=1e-14)
            assert f.steady_state(v)[i] == pytest.approx(ref.steady_state(v[i], S2, TC, TS, WS, exponent), rel=1e-14)
        # the vector wrapper and the kernel are the same computation
        zn2, zm2, zd2 = np.empty(n), np.empty(n), np.empty(n)
        lugre_step(f.model, v, z, dt, zn2, zm2, zd2)
        np.testing.assert_array_equal(zn, zn2)
        np.testing.assert_array_equal(zm, zm2)
        np.testing.assert_array_equal(zd, zd2)


# ============================================================================ invariants
velocity = st.one_of(
    st.floats(-20.0, 20.0, allow_nan=False),
    st.sampled_from(EXTREME_V),
)
pairs = st.lists(st.tuples(velocity, st.floats(1e-6, 1.0, allow_nan=False)), min_size=1, max_size=40)


@settings(derandomize=True, deadline=None, max_examples=200)
@given(seq=pairs, u0=st.floats(-1.0, 1.0, allow_nan=False), exponent=st.sampled_from([1.0, 2.0]))
def test_bristle_bound_invariant(seq, u0, exponent):
    f = LuGre(1, exponent=exponent)
    bound = float(f.z_bound()[0])
    tol = bound * (1.0 + 4e-16 * 4)
    z = u0 * bound
    for v, dt in seq:
        zn, zm, zd = step1(f, v, z, dt)
        assert math.isfinite(zn) and math.isfinite(zm) and math.isfinite(zd)
        assert abs(zn) <= tol and abs(zm) <= tol
        # exponential relaxation: the mean lies between the end points
        lo, hi = min(z, zn), max(z, zn)
        assert lo - 1e-15 * bound <= zm <= hi + 1e-15 * bound
        z = zn


@settings(derandomize=True, deadline=None, max_examples=150)
@given(seq=pairs, u0=st.floats(-1.0, 1.0, allow_nan=False), exponent=st.sampled_from([1.0, 2.0, 1.5]),
       v_end=st.one_of(st.floats(1e-2, 20.0), st.floats(-20.0, -1e-2)))
def test_steady_state_is_reached_from_any_history(seq, u0, exponent, v_end):
    """After any velocity history, holding v for 20 s lands on the closed-form steady state.

    The exact update makes one 20 s step legitimate: the remaining transient is
    |z - z_ss| e^(-a 20 s) with a = sigma0 |v| / g(v) >= 3.1 1/s here, i.e. below 1e-27.
    """
    f = LuGre(1, exponent=exponent)
    bound = float(f.z_bound()[0])
    z = u0 * bound
    for v, dt in seq:
        z = step1(f, v, z, dt)[0]
    zn, zm, zd = step1(f, v_end, z, 20.0)
    z_ss = float(f.z_steady(np.array([v_end]))[0])
    assert abs(zn - z_ss) <= 1e-12 * bound
    # at the steady state dz/dt = 0 and T_F = sign(v) g(v) + sigma2 v (Eq. 8 with Eq. 6 at rest)
    V, Z = np.array([v_end]), np.array([zn])
    assert abs(float(f.zdot(V, Z)[0])) <= 1e-9 * abs(v_end)
    assert float(f.torque(V, Z)[0]) == pytest.approx(float(f.steady_state(V)[0]), rel=0, abs=1e-9)
    assert abs(zn) <= bound


@pytest.mark.parametrize("v", EXTREME_V)
def test_extreme_velocities_finite(v):
    f = LuGre(1)
    V = np.array([v])
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        for z0 in (-BOUND, 0.0, 0.3 * BOUND, BOUND):
            for dt in (1e-6, 1e-3, 1.0):
                out = step1(f, v, z0, dt)
                assert all(math.isfinite(x) for x in out), out
                assert abs(out[0]) <= BOUND * (1 + 1e-15)
            Z = np.array([z0])
            for val in (f.g(V), f.zdot(V, Z), f.torque(V, Z), f.steady_state(V), f.z_steady(V)):
                assert np.all(np.isfinite(val))
            out = np.zeros(1)
            lugre_zdot(f.model, V, Z, out)
            assert np.isfinite(out[0])
    if abs(v) >= 1e10:  # sliding: one step lands on the steady deflection
        assert step1(f, v, 0.0, 1e-6)[0] == pytest.approx(math.copysign(TC, v) / S0, rel=1e-12)


@pytest.mark.parametrize("dt", [1e-6, 1e-3, 1.0])
def test_zero_velocity_leaves_z_unchanged(dt):
    f = LuGre(3, exponent=[1.0, 2.0, 1.5])
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = rng.uniform(-BOUND, BOUND, 3)
        for zero in (0.0, -0.0):
            zn, zm, zd = f.step(np.full(3, zero), z, dt)
            np.testing.assert_array_equal(zn, z)
            np.testing.assert_array_equal(zm, z)
            np.testing.assert_array_equal(zd, 0.0)
        # at rest the friction is just the bristle spring
        np.testing.assert_allclose(f.torque(np.zeros(3), z), S0 * z, rtol=1e-15)


def test_disabled_joint_is_frictionless():
    f = LuGre(2, enabled=[True, False])
    v = np.array([0.5, 0.5])
    z = np.array([0.5 * BOUND, 0.5 * BOUND])
    zn, zm, zd = f.step(v, z, 1e-3)
    assert zn[1] == z[1] and zm[1] == z[1] and zd[1] == 0.0
    assert zn[0] != z[0]
    assert f.torque(v, z)[1] == 0.0 and f.steady_state(v)[1] == 0.0
    out = np.zeros(2)
    bristle_torque(f.model, zm, zd, out)
    assert out[1] == 0.0


# ============================================================================ passivity
def test_table2_not_passive_warns():
    f = LuGre(4)
    need = S1 * (TS - TC) / TC
    assert need == pytest.approx(12.31, abs=5e-3)
    np.testing.assert_allclose(f.passivity_margin(), S2 - need, rtol=1e-14)
    with pytest.warns(PassivityWarning, match=r"12\.31") as rec:
        assert f.check_passivity() is False
    msg = str(rec[0].message)
    assert "1.819" in msg and "[0, 1, 2, 3]" in msg
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert f.check_passivity(warn=False) is False


def test_passive_set_no_warning():
    f = LuGre(4, sigma2=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert f.check_passivity() is True
    assert np.all(f.passivity_margin() > 0)
    # a non-passive joint that is disabled does not count
    g = LuGre(2, sigma2=[20.0, 1.0], enabled=[True, False])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert g.check_passivity() is True


# ============================================================================ validation
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(sigma0=0.0), "sigma0"),
        (dict(sigma0=-1.0), "sigma0"),
        (dict(sigma0=[2750.0, 0.0]), "sigma0"),
        (dict(sigma1=-0.1), "sigma1"),
        (dict(sigma2=-0.1), "sigma2"),
        (dict(tau_coulomb=0.0), "tau_coulomb"),
        (dict(tau_coulomb=1e-310, tau_static=1e-310), "tau_coulomb"),  # subnormal: 1 / g overflows
        (dict(omega_stribeck=0.0), "omega_stribeck"),
        (dict(exponent=0.0), "exponent"),
        (dict(tau_static=5.0), "tau_static"),
        (dict(tau_static=[8.875, 6.0]), "tau_static"),
        (dict(sigma0=float("nan")), "sigma0"),
        (dict(sigma1=float("nan")), "sigma1"),
        (dict(sigma2=float("inf")), "sigma2"),
        (dict(tau_coulomb=float("nan")), "tau_coulomb"),
        (dict(tau_static=float("nan")), "tau_static"),
        (dict(omega_stribeck=float("nan")), "omega_stribeck"),
        (dict(exponent=float("nan")), "exponent"),
    ],
)
def test_bad_parameters_rejected(kwargs, field):
    with pytest.raises(ValueError, match=rf"friction\.{field}"):
        LuGre(2, **kwargs)


def test_bad_arguments_rejected():
    for n in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="friction n"):
            LuGre(n)
    f = LuGre(2)
    for dt in (0.0, -1e-3, float("nan"), float("inf"), None):
        with pytest.raises(ValueError, match="dt"):
            f.step(np.zeros(2), np.zeros(2), dt)
    with pytest.raises(ValueError, match="v must have last dimension 2"):
        f.step(np.zeros(3), np.zeros(2), 1e-3)
    with pytest.raises(ValueError, match="z must have last dimension 2"):
        f.step(np.zeros(2), np.zeros(1), 1e-3)
    with pytest.raises(ValueError, match="v must have last dimension 2"):
        f.g(np.zeros(5))


# ============================================================================ Eq. 6 in one place
def test_bristle_rate_is_eq6_and_every_copy_calls_it():
    """friction.bristle_rate is the one statement of Eq. 6; LuGre.zdot and lugre_zdot go through it."""
    from pathlib import Path

    from fitsmc.friction import bristle_rate

    f = LuGre(3, exponent=[1.0, 2.0, 1.5], enabled=[True, True, False])
    v = np.array([0.3, -1e-3, 2.0])
    z = np.array([1e-3, -2e-3, 5e-4])
    for i, k in enumerate((1.0, 2.0)):
        assert bristle_rate(f.model, i, v[i], z[i]) == pytest.approx(ref.zdot(v[i], z[i], **params(k)), rel=1e-14)
    out = np.empty(3)
    lugre_zdot(f.model, v, z, out)
    np.testing.assert_array_equal(f.zdot(v, z), out)
    assert out[2] == 0.0                                     # frictionless joint: no bristle dynamics
    np.testing.assert_array_equal(f.zdot(np.tile(v, (4, 1)), z), np.tile(out, (4, 1)))
    # no other module writes Eq. 6 out (v - sigma0 |v| z / g)
    src = Path(__file__).resolve().parents[1] / "src" / "fitsmc"
    import re

    eq6 = re.compile(r"-\s*[\w.]*sigma0(\[\w+\])?\s*\*\s*(np\.)?abs\([^)]*\)\s*\*\s*z")
    hits = [(p.relative_to(src).as_posix(), n) for p in sorted(src.rglob("*.py"))
            for n, line in enumerate(p.read_text().splitlines(), 1) if eq6.search(line) and not line.lstrip().startswith("#")]
    assert [h[0] for h in hits] == ["friction.py"], hits


def test_held_friction_at_tiny_coulomb_levels():
    """lugre_held multiplies by 1 / g (g >= tau_coulomb): at the smallest accepted tau_coulomb
    (the smallest normal float) the state and torque stay finite at rest, and at 1e-200 N m the
    slope too (the division by g * g it replaced underflowed to 0 / 0 there)."""
    from fitsmc.friction import lugre_held

    tiny = float(np.finfo(np.float64).tiny)
    zn, t, d = lugre_held(LuGre(1, tau_coulomb=tiny, tau_static=tiny).model, 0, 0.0, 0.0, 1e-4)
    assert (zn, t) == (0.0, 0.0) and d == pytest.approx(2750.0 * 1e-4 / 2 + 45.2 + 1.819, rel=1e-14)
    for v in (0.0, 1e-3, -2.0):
        out = lugre_held(LuGre(1, tau_coulomb=1e-200, tau_static=1e-200).model, 0, v, 0.0, 1e-4)
        assert all(math.isfinite(o) for o in out), (v, out)

"""Tests of fitsmc.arm: the rigid-body dynamics of Eq. 1 and its properties.

Independent checks: the pure-NumPy Euler-Lagrange reference in ``tests/reference/dynamics_ref.py``,
Pinocchio (``pin``) and, when installed, MuJoCo; hand statics; the invariants of Property I
(M symmetric positive definite) and Property IV / Eq. 5 (dM/dt = C + C^T, x^T (dM/dt - 2C) x = 0).

``FITSMC_TEST_NCONF`` overrides the number of random configurations per variant of the SPD sweep
(default 1000; about 0.5 s per variant even under ``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import functools
import math
import os
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fitsmc
from fitsmc.arm import Arm, preset_path
from fitsmc.arm import dynamics as dyn

try:
    from reference import dynamics_ref as ref
except ImportError:  # tests/ importable as a package
    from tests.reference import dynamics_ref as ref

VARIANTS = [(5, 0.0), (5, 1.0), (4, 0.0), (4, 1.0)]
VARIANT_IDS = [f"{j}dof-{p:g}kg" for j, p in VARIANTS]
N_CONF = int(os.environ.get("FITSMC_TEST_NCONF", "1000"))


@functools.cache
def make_arm(joints: int, payload: float) -> Arm:
    return fitsmc.ed7220c(joints=joints, payload=payload)


@pytest.fixture(params=VARIANTS, ids=VARIANT_IDS)
def arm(request) -> Arm:
    return make_arm(*request.param)


def random_q(arm: Arm, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(arm.limits[:, 0], arm.limits[:, 1])


def random_state(arm: Arm, rng: np.random.Generator):
    q = random_q(arm, rng)
    qd = rng.normal(scale=2.0, size=arm.n)
    qdd = rng.normal(scale=5.0, size=arm.n)
    return q, qd, qdd


def sym(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + A.T)


def rel_err(a, b) -> float:
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    scale = max(np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


# ============================================================================ Property I
def test_mass_matrix_spd_seeded(arm):
    """M symmetric positive definite on N_CONF seeded configurations within the joint limits."""
    rng = np.random.default_rng(20240611 + arm.n + int(10 * arm.payload))
    for _ in range(N_CONF):
        q = random_q(arm, rng)
        for act in (False, True):
            M = arm.mass_matrix(q, include_actuator=act)
            assert np.array_equal(M, M.T)
            ev = np.linalg.eigvalsh(M)
            assert ev.min() > 0.0, (q, act, ev)
            np.linalg.cholesky(M)


@settings(derandomize=True, deadline=None, max_examples=150)
@given(
    joints=st.sampled_from([4, 5]),
    payload=st.floats(0.0, 5.0, allow_nan=False),
    u=st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=5, max_size=5),
)
def test_mass_matrix_spd_property(joints, payload, u):
    arm = fitsmc.ed7220c(joints=joints, payload=payload)
    lo, hi = arm.limits[:, 0], arm.limits[:, 1]
    q = lo + np.asarray(u[: arm.n]) * (hi - lo)
    for act in (False, True):
        M = arm.mass_matrix(q, include_actuator=act)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0


# ============================================================================ Property IV / Eq. 5
def mdot_fd(arm: Arm, q, qd, h: float = 1e-3) -> np.ndarray:
    """dM/dt along qd: (M(q + h qd) - M(q - h qd)) / 2h, Richardson-extrapolated (error ~1e-12)."""

    def cd(hh):
        return (arm.mass_matrix(q + hh * qd) - arm.mass_matrix(q - hh * qd)) / (2 * hh)

    return (4.0 * cd(h / 2) - cd(h)) / 3.0


def test_mdot_equals_c_plus_ct(arm):
    rng = np.random.default_rng(5)
    for _ in range(25):
        q, qd, _ = random_state(arm, rng)
        Md = mdot_fd(arm, q, qd)
        C = arm.coriolis(q, qd)
        scale = np.max(np.abs(Md)) + np.max(np.abs(C))
        assert np.max(np.abs(Md - (C + C.T))) <= 1e-9 * scale
        # Eq. 5: x^T (dM/dt - 2C) x = 0 for every x
        S = Md - 2.0 * C
        for _ in range(5):
            x = rng.normal(size=arm.n)
            assert abs(x @ S @ x) <= 1e-9 * scale * (x @ x)
        # C qd is the velocity part of the inverse dynamics
        np.testing.assert_allclose(C @ qd, arm.bias(q, qd) - arm.gravity(q),
                                   rtol=0, atol=1e-12 * (1 + np.abs(C @ qd).max()))


def test_mass_matrix_columns_from_inverse_dynamics(arm):
    rng = np.random.default_rng(6)
    z = np.zeros(arm.n)
    for _ in range(25):
        q = random_q(arm, rng)
        for act in (False, True):
            M = arm.mass_matrix(q, include_actuator=act)
            base = arm.inverse_dynamics(q, z, z, include_actuator=act)
            for j in range(arm.n):
                e = np.zeros(arm.n)
                e[j] = 1.0
                col = arm.inverse_dynamics(q, z, e, include_actuator=act) - base
                np.testing.assert_allclose(col, M[:, j], rtol=0, atol=1e-12 * np.abs(M).max())


# ============================================================================ Pinocchio
def _pin():
    return pytest.importorskip("pinocchio")


@pytest.mark.parametrize("with_armature", [False, True], ids=["rigid", "armature"])
def test_matches_pinocchio(arm, with_armature):
    pin = _pin()
    model = pin.buildModelFromXML(arm.to_urdf())
    assert model.nq == arm.n and model.nv == arm.n
    np.testing.assert_allclose(model.gravity.linear, arm.gravity_vector, rtol=0, atol=0)
    if with_armature:
        assert hasattr(model, "armature"), "Pinocchio >= 3 exposes Model.armature"
        model.armature[:] = arm.armature
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(30):
        q, qd, qdd = random_state(arm, rng)
        Mp = pin.crba(model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        Gp = pin.computeGeneralizedGravity(model, data, q)
        nle = pin.nonLinearEffects(model, data, q, qd)
        taup = pin.rnea(model, data, q, qd, qdd)
        M = arm.mass_matrix(q, include_actuator=with_armature)
        G = arm.gravity(q)
        Cqd = arm.coriolis(q, qd) @ qd
        assert rel_err(M, Mp) <= 1e-10
        assert rel_err(G, Gp) <= 1e-10
        assert rel_err(Cqd, nle - Gp) <= 1e-10
        assert rel_err(arm.bias(q, qd), nle) <= 1e-10
        assert rel_err(arm.inverse_dynamics(q, qd, qdd, include_actuator=with_armature), taup) <= 1e-10
        # Pinocchio's C is another valid factorisation: C - C_pin must be skew-symmetric
        Cp = pin.computeCoriolisMatrix(model, data, q, qd)
        D = arm.coriolis(q, qd) - Cp
        assert np.max(np.abs(D + D.T)) <= 1e-10 * (np.abs(Cp).max() + 1e-12)


# ============================================================================ MuJoCo
def _mj_full_m(mujoco, m, d):
    out = np.zeros((m.nv, m.nv))
    try:
        mujoco.mj_fullM(m, d, out)          # mujoco >= 4: (model, data, dst)
    except TypeError:
        mujoco.mj_fullM(m, out, d.qM)       # mujoco 2.x / 3.x: (model, dst, qM)
    return out


@pytest.mark.parametrize("with_armature", [False, True], ids=["rigid", "armature"])
def test_matches_mujoco(arm, with_armature):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(arm.to_urdf())
    assert m.nq == arm.n and m.nv == arm.n
    np.testing.assert_allclose(m.opt.gravity, arm.gravity_vector, rtol=0, atol=0)
    # the massless rotor bodies are fused away by the URDF importer; the total mass must survive
    assert math.isclose(float(np.sum(m.body_mass)), float(np.sum(arm.mass)), rel_tol=1e-12)
    if with_armature:
        m.dof_armature[:] = arm.armature
    d = mujoco.MjData(m)
    rng = np.random.default_rng(8)
    for _ in range(30):
        q, qd, _ = random_state(arm, rng)
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        Mm = _mj_full_m(mujoco, m, d)
        assert rel_err(arm.mass_matrix(q, include_actuator=with_armature), Mm) <= 1e-8
        assert rel_err(arm.bias(q, qd), d.qfrc_bias) <= 1e-8


# ============================================================================ kernels vs reference
def _kernel_M(arm, q, act):
    w = arm.make_work()
    M = np.zeros((arm.n, arm.n))
    dyn.forward_kinematics(arm.model, w, q)
    dyn.crba(arm.model, w, M, act)
    return M


def _kernel_rnea(arm, q, qd, qdd, gscale, act):
    w = arm.make_work()
    tau = np.zeros(arm.n)
    dyn.forward_kinematics(arm.model, w, q)
    dyn.rnea(arm.model, w, qd, qdd, gscale, tau, act)
    return tau


def _kernel_C(arm, q, qd):
    n = arm.n
    w = arm.make_work()
    C = np.zeros((n, n))
    dyn.forward_kinematics(arm.model, w, q)
    dyn.coriolis_matrix(arm.model, w, qd, C, np.zeros((3, n)), np.zeros((3, n)),
                        np.zeros((3, n)), np.zeros((3, n)), np.zeros((n + 1, 3)))
    return C


def test_forward_kinematics_vs_reference(arm):
    rng = np.random.default_rng(9)
    w = arm.make_work()
    for _ in range(10):
        q = random_q(arm, rng)
        dyn.forward_kinematics(arm.model, w, q)
        T = ref.frames(arm, q)
        for i in range(arm.n + 1):
            np.testing.assert_allclose(w.R[i], T[i][:3, :3], rtol=0, atol=1e-14)
            np.testing.assert_allclose(w.o[i], T[i][:3, 3], rtol=0, atol=1e-14)
        np.testing.assert_allclose(w.c, ref.com_positions(arm, q), rtol=0, atol=1e-14)


def test_kernels_vs_reference(arm):
    rng = np.random.default_rng(10)
    for _ in range(12):
        q, qd, qdd = random_state(arm, rng)
        for act in (False, True):
            assert rel_err(_kernel_M(arm, q, act), ref.mass_matrix(arm, q, act)) <= 1e-12
        G_ref = ref.gravity(arm, q)
        np.testing.assert_allclose(ref.gravity_fd(arm, q), G_ref, rtol=0, atol=1e-9)
        z = np.zeros(arm.n)
        assert rel_err(_kernel_rnea(arm, q, z, z, 1.0, True), G_ref) <= 1e-12
        for act in (False, True):
            for gscale in (0.0, 1.0):
                tau_ref = ref.inverse_dynamics(arm, q, qd, qdd, act, gscale)
                assert rel_err(_kernel_rnea(arm, q, qd, qdd, gscale, act), tau_ref) <= 1e-9
        # Coriolis: same C qd and same symmetric part (= dM/dt) as the Christoffel matrix
        C = _kernel_C(arm, q, qd)
        C_ref = ref.coriolis(arm, q, qd)
        scale = np.abs(C_ref).max()
        np.testing.assert_allclose(C @ qd, C_ref @ qd, rtol=0, atol=1e-9 * scale * np.abs(qd).max())
        np.testing.assert_allclose(C + C.T, C_ref + C_ref.T, rtol=0, atol=1e-9 * scale)
        # forward dynamics and energy
        tau = rng.normal(scale=10.0, size=arm.n)
        out = np.zeros(arm.n)
        status = dyn.forward_dynamics(arm.model, arm.make_work(), q, qd, tau, out)
        assert status == 0
        assert rel_err(out, ref.forward_dynamics(arm, q, qd, tau)) <= 1e-9
        T, U = dyn.energy(arm.model, arm.make_work(), q, qd)
        T_ref, U_ref = ref.energy(arm, q, qd)
        assert math.isclose(T, T_ref, rel_tol=1e-12, abs_tol=1e-14)
        assert math.isclose(U, U_ref, rel_tol=1e-12, abs_tol=1e-12)
        assert arm.energy(q, qd) == pytest.approx((T, U), rel=1e-15, abs=1e-15)


def test_wrappers_vs_reference():
    arm = make_arm(5, 1.0)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, qd, qdd = random_state(arm, rng)
        assert rel_err(arm.forward_dynamics(q, qd, arm.inverse_dynamics(q, qd, qdd)), qdd) <= 1e-10
        assert rel_err(arm.gravity(q), ref.gravity(arm, q)) <= 1e-12
        R, o = arm.frames(q)
        np.testing.assert_allclose(arm.tool_position(q), o[-1] + R[-1] @ arm.tool_offset)


def test_forward_dynamics_not_spd_status():
    n = 3
    fields = dict(
        dh=np.array([[0.1, 0.0, 0.0, 0.0]] * n), mass=np.zeros(n), com=np.zeros((n, 3)),
        inertia=np.zeros((n, 3, 3)), armature=np.zeros(n), gravity=np.array([0.0, 0.0, -9.81]),
    )
    model = dyn.make_dh_model(**fields)  # read-only arrays, as Arm.model: reuses the compiled kernel
    qdd = np.zeros(n)
    assert dyn.forward_dynamics(model, dyn.make_work(n), np.zeros(n), np.zeros(n), np.ones(n), qdd) == 1


@pytest.mark.parametrize("n", [1, 2, 4, 5, 7])
def test_ldl_solve_vs_numpy(n):
    rng = np.random.default_rng(100 + n)
    L = np.zeros((n, n))
    x = np.zeros(n)
    for _ in range(20):
        B = rng.normal(size=(n, n))
        A = B @ B.T + 0.1 * np.eye(n)
        b = rng.normal(size=n)
        assert dyn.ldl_solve(A, b, L, x) == 0
        x_ref = ref.solve_spd(A, b)
        assert rel_err(x, x_ref) <= 1e-10 * np.linalg.cond(A)
        # the factor against NumPy's A = C C^T: l_ij = c_ij / c_jj and d_j = c_jj^2, stored as
        # u_ij = l_ij d_j below the diagonal and 1 / d_j on it
        C = np.linalg.cholesky(A)
        d = np.diag(C) ** 2
        np.testing.assert_allclose(np.tril(L, -1), np.tril(C * np.diag(C)[None, :], -1), rtol=0,
                                   atol=1e-12 * np.abs(A).max())
        np.testing.assert_allclose(np.diag(L) * d, 1.0, rtol=1e-12)
        # the substitution alone reuses the factor
        y = np.zeros(n)
        dyn.ldl_substitute(L, 2.0 * b, y)
        np.testing.assert_allclose(y, 2.0 * x, rtol=1e-13, atol=1e-13 * np.abs(x).max())
    # extreme but representable pivots: the reciprocal diagonal stays finite, the solve matches
    # NumPy's; entries of 1e200 do not overflow an intermediate
    for d0 in (1e-300, 1e300):
        A = np.eye(n)
        A[0, 0] = d0
        assert dyn.ldl_solve(A, np.ones(n), L, x) == 0
        np.testing.assert_allclose(x, np.linalg.solve(A, np.ones(n)), rtol=1e-15)
        assert np.all(np.isfinite(np.diag(L))) and np.diag(L)[0] == pytest.approx(1.0 / d0, rel=1e-15)
    A = 1e200 * (np.eye(n) + 0.5 * (np.ones((n, n)) - np.eye(n)) / n)
    assert dyn.ldl_solve(A, np.ones(n), L, x) == 0
    np.testing.assert_allclose(x, np.linalg.solve(A, np.ones(n)), rtol=1e-13)
    # indefinite, singular, subnormal-pivot and NaN matrices are reported, not solved
    for A in (np.diag(np.r_[np.ones(n - 1), -1.0]), np.zeros((n, n)), np.diag(np.r_[np.ones(n - 1), 5e-324])):
        assert dyn.ldl_solve(A, np.ones(n), L, x) == 1
    assert ref.solve_spd(np.diag(np.r_[np.ones(n - 1), -1.0]), np.ones(n)) is None
    assert dyn.ldl_solve(np.full((n, n), np.nan), np.ones(n), L, x) == 1
    assert dyn.LDL_MIN_PIVOT == 2.0 ** -1021 and np.isfinite(1.0 / dyn.LDL_MIN_PIVOT)


# ============================================================================ 4-joint variant, payload
@pytest.mark.parametrize("payload", [0.0, 1.0, 2.5])
def test_four_joint_is_locked_five_joint(payload):
    a5 = fitsmc.ed7220c(joints=5, payload=payload)
    a4 = fitsmc.ed7220c(joints=4, payload=payload)
    assert a4.n == 4 and a4.joint_names == a5.joint_names[:4]
    np.testing.assert_array_equal(a4.dh, a5.dh[:4])
    np.testing.assert_array_equal(a4.armature, a5.armature[:4])
    assert math.isclose(a4.mass.sum(), a5.mass.sum(), rel_tol=1e-15)
    rng = np.random.default_rng(12)
    z4 = np.zeros(4)
    for _ in range(50):
        q4 = random_q(a4, rng)
        q5 = np.r_[q4, 0.0]
        for act in (False, True):
            M5 = a5.mass_matrix(q5, include_actuator=act)
            np.testing.assert_allclose(a4.mass_matrix(q4, include_actuator=act), M5[:4, :4], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a4.gravity(q4), a5.gravity(q5)[:4], rtol=1e-12, atol=1e-12)
        qd4 = rng.normal(size=4)
        qdd4 = rng.normal(size=4)
        np.testing.assert_allclose(
            a4.inverse_dynamics(q4, qd4, qdd4), a5.inverse_dynamics(q5, np.r_[qd4, 0.0], np.r_[qdd4, 0.0])[:4],
            rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a4.tool_position(q4), a5.tool_position(q5), rtol=0, atol=1e-15)
        np.testing.assert_allclose(a4.energy(q4, z4)[1], a5.energy(q5, np.zeros(5))[1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("joints", [4, 5])
@pytest.mark.parametrize("payload", [0.25, 1.0, 3.0])
def test_payload_adds_to_last_link(joints, payload):
    a0 = fitsmc.ed7220c(joints=joints, payload=0.0)
    ap = fitsmc.ed7220c(joints=joints, payload=payload)
    assert ap.payload == payload and a0.payload == 0.0
    np.testing.assert_array_equal(ap.mass[:-1], a0.mass[:-1])
    assert ap.mass[-1] - a0.mass[-1] == pytest.approx(payload, rel=0, abs=4e-16)
    np.testing.assert_array_equal(ap.inertia[:-1], a0.inertia[:-1])
    # the payload is a point mass at the tool point: the composite COM moves towards it
    c_expected = (a0.mass[-1] * a0.com[-1] + payload * a0.tool_offset) / (a0.mass[-1] + payload)
    np.testing.assert_allclose(ap.com[-1], c_expected, rtol=0, atol=1e-15)


def test_default_payload_is_one_kg():
    assert fitsmc.ed7220c().payload == 1.0
    assert fitsmc.ed7220c().n == 5


# ============================================================================ gravity statics
def test_gravity_horizontal_hand_statics():
    """q = 0: upper arm and forearm horizontal along +x, wrist hanging down (alpha_4 = -90 deg).

    Shoulder and elbow axes are horizontal (along +y); a weight m g at horizontal distance x
    beyond the axis gives U = m g z with dz/dq = -x, so G = dU/dq = -g sum(m x).  The wrist and
    roll COMs and the payload lie on the vertical through the wrist-pitch axis: no moment there.
    The waist axis is vertical: no gravity torque.
    """
    data = tomllib.loads(preset_path("ed7220c").read_text())
    j = {row["name"]: row for row in data["joint"]}
    g = 9.81
    for payload in (0.0, 1.0, 2.0):
        a2, a3 = j["shoulder"]["a"], j["elbow"]["a"]
        m2, m3 = j["shoulder"]["mass"], j["elbow"]["mass"]
        x2 = a2 + j["shoulder"]["com"][0]         # COM of link 2 from the shoulder axis
        x3 = a2 + a3 + j["elbow"]["com"][0]       # COM of link 3 from the shoulder axis
        m_wrist = j["wrist_pitch"]["mass"] + j["wrist_roll"]["mass"] + payload
        x_wrist = a2 + a3
        G_shoulder = -g * (m2 * x2 + m3 * x3 + m_wrist * x_wrist)
        G_elbow = -g * (m3 * (x3 - a2) + m_wrist * (x_wrist - a2))
        expected = np.array([0.0, G_shoulder, G_elbow, 0.0])
        arm = fitsmc.ed7220c(joints=4, payload=payload)
        np.testing.assert_allclose(arm.gravity(np.zeros(4)), expected, rtol=0, atol=1e-9)
        assert G_shoulder < 0  # holding the arm up takes negative shoulder torque here
        np.testing.assert_allclose(fitsmc.ed7220c(5, payload).gravity(np.zeros(5))[:4], expected, rtol=0, atol=1e-9)


# ============================================================================ validation
def test_wrong_length_rejected():
    arm = make_arm(5, 1.0)
    for bad in (np.zeros(4), np.zeros(6), np.zeros((5, 1)), 0.0):
        with pytest.raises(ValueError, match="q must have length 5"):
            arm.mass_matrix(bad)
        with pytest.raises(ValueError, match="q must have length 5"):
            arm.gravity(bad)
    with pytest.raises(ValueError, match="qdot must have length 5"):
        arm.coriolis(np.zeros(5), np.zeros(3))
    with pytest.raises(ValueError, match="qddot must have length 5"):
        arm.inverse_dynamics(np.zeros(5), np.zeros(5), np.zeros(2))
    with pytest.raises(ValueError, match="tau must have length 5"):
        arm.forward_dynamics(np.zeros(5), np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError, match="q must have length 4"):
        make_arm(4, 1.0).mass_matrix(np.zeros(5))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rejected(bad):
    arm = make_arm(5, 1.0)
    x = np.array([0.1, bad, 0.0, 0.0, 0.0])
    z = np.zeros(5)
    with pytest.raises(ValueError, match="q must be finite"):
        arm.mass_matrix(x)
    with pytest.raises(ValueError, match="q must be finite"):
        arm.gravity(x)
    with pytest.raises(ValueError, match="qdot must be finite"):
        arm.bias(z, x)
    with pytest.raises(ValueError, match="qddot must be finite"):
        arm.inverse_dynamics(z, z, x)
    with pytest.raises(ValueError, match="tau must be finite"):
        arm.forward_dynamics(z, z, x)
    with pytest.raises(ValueError, match="qdot must be finite"):
        arm.energy(z, x)


PRESET_TEXT = preset_path("ed7220c").read_text()
FULL_INERTIA_OK = "inertia = [[0.0020, 0.0, 0.0], [0.0, 0.0020, 0.0], [0.0, 0.0, 0.0008]]"
ROLL_INERTIA = "inertia_diag = [0.0020, 0.0020, 0.0008]"


def _write(tmp_path, text):
    p = tmp_path / "arm.toml"
    p.write_text(text)
    return p


def test_full_inertia_table_accepted(tmp_path):
    assert PRESET_TEXT.count(ROLL_INERTIA) == 1
    p = _write(tmp_path, PRESET_TEXT.replace(ROLL_INERTIA, FULL_INERTIA_OK))
    a = Arm.from_file(p, joints=5, payload=1.0)
    np.testing.assert_array_equal(a.inertia, make_arm(5, 1.0).inertia)


@pytest.mark.parametrize("joints", [4, 5])
@pytest.mark.parametrize("payload", [0.0, 1.0])
@pytest.mark.parametrize(
    "old, new, field",
    [
        ("mass = 9.0", "mass = -9.0", "mass"),           # waist
        ("mass = 0.9", "mass = -0.9", "mass"),           # wrist_roll: merged / cancelled by payload
        ("mass = 0.8", "mass = nan", "mass"),            # wrist_pitch
        (ROLL_INERTIA, "inertia = [[0.002, 0.0001, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.0008]]", "inertia"),
        (ROLL_INERTIA, "inertia_diag = [0.0020, 0.0020, -0.0008]", "inertia"),
        ("inertia_diag = [0.0525, 0.045, 0.0525]", "inertia_diag = [0.0525, -0.045, 0.0525]", "inertia"),
    ],
    ids=["neg-mass-waist", "neg-mass-roll", "nan-mass", "asym-inertia", "neg-inertia-roll", "neg-inertia-waist"],
)
def test_bad_file_values_rejected(tmp_path, joints, payload, old, new, field):
    assert old in PRESET_TEXT
    p = _write(tmp_path, PRESET_TEXT.replace(old, new, 1))
    with pytest.raises(ValueError, match=field):
        Arm.from_file(p, joints=joints, payload=payload)


def test_bad_arguments_rejected(tmp_path):
    with pytest.raises(ValueError, match="payload"):
        fitsmc.ed7220c(payload=-1.0)
    with pytest.raises(ValueError, match="payload"):
        fitsmc.ed7220c(payload=float("nan"))
    with pytest.raises(ValueError, match="joints"):
        fitsmc.ed7220c(joints=6)
    with pytest.raises(ValueError, match="joints"):
        fitsmc.ed7220c(joints=0)
    with pytest.raises(ValueError, match="symmetric"):
        make_arm(5, 1.0).replace(inertia=np.array([np.eye(3)] * 4 + [[[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]]) * 1e-3)
    with pytest.raises(ValueError, match="arm.mass"):
        make_arm(5, 1.0).replace(mass=-make_arm(5, 1.0).mass)
    with pytest.raises(ValueError, match="arm.armature"):
        make_arm(5, 1.0).replace(armature=-np.ones(5))
    with pytest.raises(ValueError, match="arm.preset"):
        fitsmc.arm.load_preset("no-such-arm")


def test_arrays_are_read_only():
    arm = make_arm(5, 1.0)
    for name in ("dh", "mass", "com", "inertia", "armature", "limits", "gravity_vector"):
        with pytest.raises(ValueError):
            getattr(arm, name)[0] = 1.0

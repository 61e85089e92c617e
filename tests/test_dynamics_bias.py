"""rnea with qdd = None (the bias C qd + G) equals rnea with zero accelerations, on any chain."""

import numpy as np
from hypothesis import given, settings, strategies as st

import fitsmc
from fitsmc.arm import dynamics as dyn
from fitsmc.plant import kernel_model


def _chain(jtype, seed):
    """A random serial chain with the given joint types (revolute 0, prismatic 1)."""
    rng = np.random.default_rng(seed)
    n = len(jtype)
    rot = np.array([np.linalg.qr(rng.standard_normal((3, 3)))[0] for _ in range(n)])
    rot *= np.sign(np.linalg.det(rot))[:, None, None]
    A = rng.standard_normal((n, 3, 3))
    inertia = A @ A.transpose(0, 2, 1) * 0.01 + np.eye(3) * 0.01
    return kernel_model(dyn.make_model(np.array(jtype, float), rng.normal(size=n), rot, rng.normal(size=(n, 3)) * 0.2,
                                       np.eye(3), np.zeros(3), rng.uniform(0.5, 2, n), rng.normal(size=(n, 3)) * 0.1,
                                       inertia, rng.uniform(0, 0.1, n), np.array([0.0, 0.0, -9.81])))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(jtype=st.lists(st.sampled_from([0.0, 1.0]), min_size=1, max_size=6), seed=st.integers(0, 2**16),
       gscale=st.sampled_from([0.0, 1.0, 2.5]))
def test_rnea_none_is_rnea_zero(jtype, seed, gscale):
    model = _chain(jtype, seed)
    n = len(jtype)
    rng = np.random.default_rng(seed + 1)
    q, qd = rng.normal(size=n), rng.normal(size=n) * 3
    w = dyn.make_work(n)
    dyn.forward_kinematics(model, w, q)
    a, b = np.zeros(n), np.zeros(n)
    dyn.rnea(model, w, qd, np.zeros(n), gscale, a, True)
    dyn.rnea(model, w, qd, None, gscale, b, True)
    np.testing.assert_array_equal(a, b)      # equal numbers (a zero's sign may differ)


def test_forward_dynamics_on_ed7220c_unchanged_by_the_bias_path():
    """qdd = M^-1 (tau - C qd - G) with M and C qd + G from the arm's own API (zero qdd in rnea)."""
    arm = fitsmc.ed7220c(joints=5)
    model = kernel_model(arm.model)
    w = dyn.make_work(5)
    q, qd, tau = np.linspace(-0.5, 0.5, 5), np.linspace(1, -1, 5), np.linspace(-2, 2, 5)
    qdd = np.full(5, np.nan)
    assert dyn.forward_dynamics(model, w, q, qd, tau, qdd) == 0
    expect = np.linalg.solve(arm.mass_matrix(q), tau - arm.bias(q, qd))
    np.testing.assert_allclose(qdd, expect, rtol=1e-10, atol=1e-12)


def test_forward_dynamics_not_spd_leaves_zero_acceleration():
    model = kernel_model(fitsmc.ed7220c(joints=3).model)
    bad = model._replace(mass=np.array([-50.0, -50.0, -50.0]), inertia=-np.array(model.inertia) * 100,
                         armature=np.array([-1.0, -1.0, -1.0]))
    w = dyn.make_work(3)
    qdd = np.full(3, 7.0)
    assert dyn.forward_dynamics(bad, w, np.zeros(3), np.ones(3), np.zeros(3), qdd) == 1
    np.testing.assert_array_equal(qdd, 0.0)

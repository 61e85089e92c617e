"""fitsmc.arm.numpy_dynamics: the NumPy mass matrices of the plant's step check.

Oracle: the compiled CRBA (:func:`fitsmc.arm.dynamics.crba` after ``forward_kinematics``, through
``Arm.mass_matrix``), itself tested against Pinocchio in tests/test_urdf.py.  The NumPy version
does the kernel's arithmetic term by term, so the two agree to rounding (1e-14 relative to the
largest entry) on the paper arm, on random chains with prismatic joints, a tilted base and
off-diagonal inertias, and on a UR5 from example-robot-data.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fitsmc
from fitsmc.arm import Arm, dynamics as dyn
from fitsmc.arm.numpy_dynamics import mass_matrices

RTOL = 1e-12


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def random_model(n: int, seed: int, prismatic_every: int = 3) -> dyn.ArmModel:
    """A random chain: arbitrary fixed transforms, mixed joint types, full inertia tensors."""
    rng = np.random.default_rng(seed)
    jtype = np.array([1.0 if prismatic_every and i % prismatic_every == prismatic_every - 1 else 0.0
                      for i in range(n)])
    rot = np.array([_rotation(rng) for _ in range(n)])
    inertia = []
    for _ in range(n):
        a = rng.normal(size=(3, 3))
        inertia.append(a @ a.T + 0.05 * np.eye(3))
    return dyn.make_model(jtype, rng.uniform(-1, 1, n), rot, rng.uniform(-0.3, 0.3, (n, 3)), _rotation(rng),
                          rng.uniform(-0.1, 0.1, 3), rng.uniform(0.2, 3.0, n), rng.uniform(-0.1, 0.1, (n, 3)),
                          np.array(inertia), rng.uniform(0.0, 0.1, n), np.array([0.0, 0.0, -9.81]))


def kernel_mass_matrix(model, q, include_actuator=True):
    w = dyn.make_work(model.mass.shape[0])
    M = np.zeros((q.size, q.size))
    dyn.forward_kinematics(model, w, np.ascontiguousarray(q, dtype=np.float64))
    dyn.crba(model, w, M, include_actuator)
    return M


def assert_close(A, B):
    scale = np.max(np.abs(B))
    assert np.max(np.abs(A - B)) <= RTOL * scale, np.max(np.abs(A - B)) / scale


@pytest.mark.parametrize("joints", [1, 3, 5])
def test_paper_arm_equals_the_kernel(joints):
    arm = fitsmc.ed7220c(joints=joints)
    rng = np.random.default_rng(joints)
    poses = rng.uniform(-np.pi, np.pi, (9, joints))
    Ms = mass_matrices(arm.model, poses)
    assert Ms.shape == (9, joints, joints)
    for p, M in zip(poses, Ms):
        assert_close(M, arm.mass_matrix(p))
        np.testing.assert_array_equal(M, M.T)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(n=st.integers(1, 9), seed=st.integers(0, 2**16), prismatic_every=st.sampled_from([0, 1, 2, 3]),
       include_actuator=st.booleans())
def test_random_chains_equal_the_kernel(n, seed, prismatic_every, include_actuator):
    model = random_model(n, seed, prismatic_every)
    poses = np.random.default_rng(seed + 1).uniform(-3, 3, (4, n))
    Ms = mass_matrices(model, poses, include_actuator)
    for p, M in zip(poses, Ms):
        assert_close(M, kernel_mass_matrix(model, p, include_actuator))


def test_one_pose_gives_one_matrix_and_bad_sizes_are_refused():
    arm = fitsmc.ed7220c(joints=4)
    q = np.array([0.1, -0.2, 0.3, 0.4])
    M = mass_matrices(arm.model, q)
    assert M.shape == (4, 4)
    assert_close(M, arm.mass_matrix(q))
    with pytest.raises(ValueError, match="4 columns"):
        mass_matrices(arm.model, np.zeros((2, 3)))


def test_massless_tip_link_is_the_kernels_too():
    # a link of zero mass takes the composite COM branch that avoids 0/0
    arm = fitsmc.ed7220c(joints=5)
    m = arm.model._replace(mass=np.array(arm.model.mass) * np.array([1, 1, 1, 1, 0.0]))
    q = np.array([0.3, -0.4, 0.5, 0.2, -0.1])
    assert_close(mass_matrices(m, q), kernel_mass_matrix(m, q))


def test_ur5_from_example_robot_data():
    from fitsmc.arm.urdf_import import example_robot_data_dir

    try:
        example_robot_data_dir()
    except ValueError as e:
        pytest.skip(str(e))
    arm = fitsmc.arm.from_urdf("example-robot-data:ur5_robot.urdf")
    assert isinstance(arm, Arm)
    poses = np.random.default_rng(5).uniform(-np.pi, np.pi, (6, arm.n))
    for p, M in zip(poses, mass_matrices(arm.model, poses)):
        assert_close(M, arm.mass_matrix(p))

"""fitsmc._view: the reshape-free views equal NumPy's reshape and refuse to run past the buffer."""

import numba
import numpy as np
import pytest

from fitsmc._view import pin_shapes, view2, view3


@numba.njit
def _views(b, off, n):
    return view3(b, off, n, 3, 3).copy(), view2(b, off + 9 * n, n, 3).copy()


@pytest.mark.parametrize("n,off", [(1, 0), (4, 3), (5, 7)])
def test_views_equal_reshape(n, off):
    b = np.arange(off + 12 * n + 2, dtype=np.float64)
    a3, a2 = _views(b, off, n)
    np.testing.assert_array_equal(a3, b[off:off + 9 * n].reshape(n, 3, 3))
    np.testing.assert_array_equal(a2, b[off + 9 * n:off + 12 * n].reshape(n, 3))


@numba.njit
def _write_through(b):
    v = view2(b, 2, 2, 3)
    v[1, 2] = -1.0
    return v.shape[0] * 10 + v.shape[1], v.strides[0], v.strides[1]


def test_view_is_a_c_contiguous_view_not_a_copy():
    b = np.zeros(10)
    shape, s0, s1 = _write_through(b)
    assert (shape, s0, s1) == (23, 24, 8)
    assert b[2 + 5] == -1.0 and np.count_nonzero(b) == 1


@pytest.mark.parametrize("off,d0", [(0, 4), (8, 1), (-1, 1)])
def test_view_past_the_end_raises(off, d0):
    b = np.zeros(10)
    with pytest.raises(ValueError, match="past the end"):
        numba.njit(lambda b, o, d: view2(b, o, d, 3).sum())(b, off, d0)


@numba.njit
def _pinned_sum(a, b, joints):
    # n a compile-time constant, as in fitsmc.loop.run_loop
    n = len(joints)
    (p, r), differs = pin_shapes((a, b), ((n, 3), (n,)))
    if differs:
        return -1.0, 0, 0, 0
    p[n - 1, 2] = -1.0
    s = 0.0
    for i in range(p.shape[0]):
        r[i] = 2.0
        for j in range(p.shape[1]):
            s += p[i, j]
    return s, p.shape[0], p.strides[0], p.strides[1]


def test_pin_shapes_gives_the_arrays_themselves_with_their_shapes_from_the_tuple():
    a = np.arange(12.0).reshape(4, 3)
    b = np.zeros(4)
    s, d0, s0, s1 = _pinned_sum(a, b, (0,) * 4)
    assert a[3, 2] == -1.0 and s == a.sum() and (d0, s0, s1) == (4, 24, 8) and np.all(b == 2.0)


@pytest.mark.parametrize("joints,rows", [(3, 4), (5, 4), (4, 5), (4, 3)])
def test_pin_shapes_says_when_a_shape_differs(joints, rows):
    # the matrix's rows or the vector's length differ from the joints: flagged, nothing written
    a = np.zeros((4, 3))
    b = np.zeros(rows)
    assert _pinned_sum(a, b, (0,) * joints)[0] == -1.0
    assert not a.any() and not b.any()


def test_pin_shapes_without_the_jit_is_the_same_answer():
    from fitsmc._view import _pin_shapes_py

    a, b = np.zeros((4, 3)), np.zeros(4)
    assert _pin_shapes_py((a, b), ((4, 3), (4,)))[1] is False
    assert _pin_shapes_py((a, b), ((4, 3), (3,)))[1] is True


def test_the_loop_refuses_arrays_of_another_joint_count():
    # a 2-joint run's arrays given to the loop compiled for 3 joints (simulate never does that):
    # a clear error, never a read or write past the ends of the arrays
    from fitsmc.loop import joint_count, run_loop
    from tests.test_simulation import _loop_args

    args = list(_loop_args(np.zeros(7, dtype=np.int64), np.array([1, 1, 1, 0, 1, 0, 0, 0, 0, 0, 0])))
    assert run_loop(*args) == 0
    args[-1] = joint_count(3)
    with pytest.raises(ValueError, match=r"len\(joints\) joints"):
        run_loop(*args)
    with pytest.raises(ValueError, match="at least 1 joint"):
        joint_count(0)

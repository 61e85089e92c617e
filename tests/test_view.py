"""fitsmc._view: the reshape-free views equal NumPy's reshape and refuse to run past the buffer."""

import numba
import numpy as np
import pytest

from fitsmc._view import view2, view3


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

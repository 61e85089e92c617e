"""The loop-owned scratch of fitsmc._scratch and fitsmc.loop.local_plant_work (issue 14 item 4)."""

from __future__ import annotations

import numpy as np
import pytest

from fitsmc import loop as loopm
from fitsmc import plant as pl
from fitsmc._jit import JIT_DISABLED

numba = pytest.importorskip("numba")
pytestmark = pytest.mark.skipif(JIT_DISABLED, reason="the scratch is np.zeros without the JIT")


def _arm_and_friction():
    from fitsmc.bench_scenarios import kernel_scenario

    arm, fr, _ = kernel_scenario(0.001)
    return pl.kernel_model(arm.model), pl.kernel_model(fr.model)


def test_a_failed_or_overflowing_allocation_is_reported_not_used():
    from fitsmc import _scratch as S

    @numba.njit
    def try_alloc(d0, d1, d2):
        a = S.zeros3(d0, d1, d2)
        bad = S.is_null(a)
        x = -1.0
        if not bad:
            # used, so that LLVM cannot drop the allocation and assume it succeeded
            a[d0 - 1, d1 - 1, d2 - 1] = 2.0
            x = a[d0 - 1, d1 - 1, d2 - 1] + a[0, 0, 0]
        S.free(a)
        return bad, x

    assert try_alloc(3, 4, 5) == (False, 2.0)
    # 2^40 x 2^40 elements overflow intp: refused, not wrapped around to a small block
    assert try_alloc(3, 2 ** 40, 2 ** 40) == (True, -1.0)
    # representable but far beyond any memory: calloc's NULL is seen
    assert try_alloc(1, 2 ** 30, 2 ** 30) == (True, -1.0)


def test_one_failed_allocation_of_several_is_seen_and_all_are_released():
    from fitsmc import _scratch as S

    @numba.njit
    def several(big):
        a = S.zeros1(4)
        b = S.zeros2(3, big)
        c = S.zeros3(2, 2, 2)
        a[3] = 1.0
        c[1, 1, 1] = 2.0
        bad = S.any_null((a, b, c))
        each = (S.is_null(a), S.is_null(b), S.is_null(c))
        x = a[3] + c[1, 1, 1]
        if not bad:
            # used (a store, then a load it may alias), so that LLVM cannot drop the allocation
            # and assume it succeeded, which it may (and does) for memory that is never needed
            b[2, big - 1] = 4.0
            x += b[2, big - 1] + b[0, 0]
        S.free_all((a, b, c))
        return bad, each, x

    assert several(5) == (False, (False, False, False), 7.0)
    assert several(2 ** 62) == (True, (False, True, False), 3.0)


def test_the_plant_on_local_scratch_is_the_plant_on_passed_scratch_bit_for_bit_and_compiles_nothing_new():
    arm, fric = _arm_and_friction()
    n = arm.mass.shape[0]
    stop = np.zeros((4, n))
    stop[0], stop[1] = -0.5, 0.5
    stop[2], stop[3] = 2e3, 5.0

    @numba.njit
    def steps_passed(pw, q, qd, z, tau, dt, k):
        tf = np.zeros(q.shape[0])
        for _ in range(k):
            pl.plant_solve(arm, fric, pw, q, qd, z, tau, dt, tf)
            pl.plant_commit(pw, q, qd, z)
        return tf

    @numba.njit
    def steps_local(pw, q, qd, z, tau, dt, k):
        lw, ok = loopm.local_plant_work(pw.stop, pw.buf.shape[1])
        tf = np.zeros(q.shape[0])
        for _ in range(k):
            pl.plant_solve(arm, fric, lw, q, qd, z, tau, dt, tf)
            pl.plant_commit(lw, q, qd, z)
        loopm.free_plant_work(lw)
        return tf

    x0 = [np.array([0.45, -0.2, 0.3, 0.1]), np.array([2.0, -1.0, 0.5, 0.0]), np.zeros(n)]
    tau = np.array([3.0, -8.0, 2.0, 0.5])
    pw = pl.make_plant_work(n, stop)
    a = [v.copy() for v in x0]
    tf_a = steps_passed(pw, *a, tau, 1e-4, 400)
    # plant_solve is inlined at numba-IR level; its compile units below take the scratch tuple
    units = (pl._factor_solve, pl._friction_eval, pl._residual)
    overloads = [len(u.overloads) for u in units]
    assert min(overloads) >= 1
    b = [v.copy() for v in x0]
    tf_b = steps_local(pl.make_plant_work(n, stop), *b, tau, 1e-4, 400)
    # the end stops were engaged (joint 0 starts near its limit moving out)
    assert a[0][0] > stop[1, 0]
    for u, v in zip(a + [tf_a], b + [tf_b]):
        assert np.array_equal(u, v)
    # the local scratch has the argument scratch's numba types: nothing of the plant is compiled again
    assert [len(u.overloads) for u in units] == overloads


def test_the_loops_scratch_has_the_shapes_of_make_plant_work():
    @numba.njit
    def shapes(pw):
        lw, ok = loopm.local_plant_work(pw.stop, pw.buf.shape[1])
        a = lw.arm
        out = (ok, a.R.shape, a.o.shape, a.c.shape, a.Iw.shape, a.om.shape, a.al.shape, a.F.shape, a.N.shape,
               a.M.shape, a.L.shape, a.h.shape, a.v3.shape, lw.buf.shape, lw.mat.shape, lw.stop[2, lw.stop.shape[1] - 1])
        loopm.free_plant_work(lw)
        return out

    for n in (1, 4, 7):
        stop = np.zeros((4, n))
        stop[2] = 3.0
        pw = pl.make_plant_work(n, stop)
        got = shapes(pw)
        assert got[0] is True
        want = tuple(x.shape for x in pw.arm) + (pw.buf.shape, pw.mat.shape)
        assert got[1:-1] == want
        assert got[-1] == 3.0

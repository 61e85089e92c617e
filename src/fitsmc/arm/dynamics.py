"""Rigid-body dynamics kernels of a general serial chain (paper Eq. 1): kinematics, CRBA, RNEA,
the linear solves, forward dynamics and energy, for revolute and prismatic joints; the Coriolis
matrix is :mod:`fitsmc.arm.coriolis` (re-exported here).

Model/data split as in MuJoCo and Pinocchio: :class:`~fitsmc.arm.chain.ArmModel` is an immutable
tuple of arrays (never written by a kernel), :class:`~fitsmc.arm.chain.ArmWork` is the scratch data
of one evaluation (allocated once per run, overwritten by every call).  All kernels take
``(model, work, ...)`` and write their outputs into arrays passed in.  The chain convention
(frames, joint axes, where each link's inertia lives) is in :mod:`fitsmc.arm.chain`.

Paper symbols: r_1 -> ``q``, r_2 -> ``qd``, M(r) -> ``M``, C_F(r, r_dot) -> ``C``, G(r) -> ``G``.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel
from .chain import (PRISMATIC, REVOLUTE, ArmModel, ArmWork, dh_transforms, make_dh_model, make_model,  # noqa: F401
                    make_work, model_shapes, nominal_model, pack_model, packed_model_size, unpack_model,
                    work_from_buffer, work_size)
from .coriolis import _cross, coriolis_matrix  # noqa: F401  (its own module, off the hot path)


# ----------------------------------------------------------------------------- 3-vector helpers
@kernel(refcount=False)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


# ----------------------------------------------------------------------------- kinematics
@kernel(forceinline=True, refcount=False)
def forward_kinematics(model, work, q):
    """Frames, link COMs and world inertias for joint positions ``q`` (fills ``work``).

    ``T_{i+1} = T_i J_i(q_i + offset_i) [rot_i | pos_i]`` (see :mod:`fitsmc.arm.chain`).  The
    products are written so that a DH chain (``rot_i = Rx(alpha)``, ``pos_i = (a, 0, d)``) gives
    the very floating-point numbers of the former DH-only kernel (terms multiplied by an exact
    0 or 1 are exact)."""
    n = model.mass.shape[0]
    R = work.R
    o = work.o
    for r in range(3):
        for k in range(3):
            R[0, r, k] = model.base_rot[r, k]
        o[0, r] = model.base_pos[r]
    for i in range(n):
        th = q[i] + model.offset[i]
        if model.jtype[i] == 0.0:
            ct = np.cos(th)
            st = np.sin(th)
            sl = 0.0
        else:
            ct = 1.0
            st = 0.0
            sl = th
        G = model.rot[i]
        g = model.pos[i]
        # local rotation J(th) rot_i and translation J(th) pos_i (+ th z for a prismatic joint)
        A00 = ct * G[0, 0] - st * G[1, 0]
        A01 = ct * G[0, 1] - st * G[1, 1]
        A02 = ct * G[0, 2] - st * G[1, 2]
        A10 = st * G[0, 0] + ct * G[1, 0]
        A11 = st * G[0, 1] + ct * G[1, 1]
        A12 = st * G[0, 2] + ct * G[1, 2]
        A20 = G[2, 0]
        A21 = G[2, 1]
        A22 = G[2, 2]
        px = ct * g[0] - st * g[1]
        py = st * g[0] + ct * g[1]
        pz = g[2] + sl
        for r in range(3):
            Rr0 = R[i, r, 0]
            Rr1 = R[i, r, 1]
            Rr2 = R[i, r, 2]
            R[i + 1, r, 0] = Rr0 * A00 + Rr1 * A10 + Rr2 * A20
            R[i + 1, r, 1] = Rr0 * A01 + Rr1 * A11 + Rr2 * A21
            R[i + 1, r, 2] = Rr0 * A02 + Rr1 * A12 + Rr2 * A22
            o[i + 1, r] = o[i, r] + Rr0 * px + Rr1 * py + Rr2 * pz
    # link centres of mass and inertias in the base frame: Iw = R I R^T
    for i in range(n):
        Ri = R[i + 1]
        cm = model.com[i]
        for r in range(3):
            work.c[i, r] = o[i + 1, r] + Ri[r, 0] * cm[0] + Ri[r, 1] * cm[1] + Ri[r, 2] * cm[2]
        Ii = model.inertia[i]
        Iw = work.Iw[i]
        # T = I R^T (3x3), then Iw = R T, symmetric: fill the upper triangle and mirror
        T00 = Ii[0, 0] * Ri[0, 0] + Ii[0, 1] * Ri[0, 1] + Ii[0, 2] * Ri[0, 2]
        T10 = Ii[1, 0] * Ri[0, 0] + Ii[1, 1] * Ri[0, 1] + Ii[1, 2] * Ri[0, 2]
        T20 = Ii[2, 0] * Ri[0, 0] + Ii[2, 1] * Ri[0, 1] + Ii[2, 2] * Ri[0, 2]
        T01 = Ii[0, 0] * Ri[1, 0] + Ii[0, 1] * Ri[1, 1] + Ii[0, 2] * Ri[1, 2]
        T11 = Ii[1, 0] * Ri[1, 0] + Ii[1, 1] * Ri[1, 1] + Ii[1, 2] * Ri[1, 2]
        T21 = Ii[2, 0] * Ri[1, 0] + Ii[2, 1] * Ri[1, 1] + Ii[2, 2] * Ri[1, 2]
        T02 = Ii[0, 0] * Ri[2, 0] + Ii[0, 1] * Ri[2, 1] + Ii[0, 2] * Ri[2, 2]
        T12 = Ii[1, 0] * Ri[2, 0] + Ii[1, 1] * Ri[2, 1] + Ii[1, 2] * Ri[2, 2]
        T22 = Ii[2, 0] * Ri[2, 0] + Ii[2, 1] * Ri[2, 1] + Ii[2, 2] * Ri[2, 2]
        Iw[0, 0] = Ri[0, 0] * T00 + Ri[0, 1] * T10 + Ri[0, 2] * T20
        Iw[0, 1] = Ri[0, 0] * T01 + Ri[0, 1] * T11 + Ri[0, 2] * T21
        Iw[0, 2] = Ri[0, 0] * T02 + Ri[0, 1] * T12 + Ri[0, 2] * T22
        Iw[1, 1] = Ri[1, 0] * T01 + Ri[1, 1] * T11 + Ri[1, 2] * T21
        Iw[1, 2] = Ri[1, 0] * T02 + Ri[1, 1] * T12 + Ri[1, 2] * T22
        Iw[2, 2] = Ri[2, 0] * T02 + Ri[2, 1] * T12 + Ri[2, 2] * T22
        Iw[1, 0] = Iw[0, 1]
        Iw[2, 0] = Iw[0, 2]
        Iw[2, 1] = Iw[1, 2]


# ----------------------------------------------------------------------------- CRBA
@kernel(forceinline=True, refcount=False)
def crba(model, work, M, include_actuator=True):
    """Joint-space mass matrix ``M(q)`` by the composite-rigid-body algorithm (Eq. 1, Property I).

    Needs :func:`forward_kinematics` first.  Column ``i`` is the torque needed for a unit
    acceleration of joint ``i`` at rest without gravity: the composite body of links ``i..n-1``
    turning rigidly about axis ``z[i]``.
    """
    n = model.mass.shape[0]
    R = work.R
    o = work.o
    # the composite COM cc, the force f and the lever rr are scalars, not rows of work.v3: for
    # all the compiler knows a scratch row aliases M, so every store to M reloaded them and the
    # recursion's sums ran through memory (measured: forward_dynamics 259.5 -> 251.6 ns, min of
    # 7; the hand-fused kernel keeps them in registers too; the same operations, bit for bit)
    cc0 = 0.0
    cc1 = 0.0
    cc2 = 0.0
    mc = 0.0
    I00 = 0.0
    I01 = 0.0
    I02 = 0.0
    I11 = 0.0
    I12 = 0.0
    I22 = 0.0
    for i in range(n - 1, -1, -1):
        # merge link i into the composite body (parallel-axis theorem about the new COM; one
        # division, by the reciprocal of the merged mass)
        mi = model.mass[i]
        mn = mc + mi
        if mn > 0.0:
            imn = 1.0 / mn
            t0 = (mc * cc0 + mi * work.c[i, 0]) * imn
            t1 = (mc * cc1 + mi * work.c[i, 1]) * imn
            t2 = (mc * cc2 + mi * work.c[i, 2]) * imn
        else:
            t0 = work.c[i, 0]
            t1 = work.c[i, 1]
            t2 = work.c[i, 2]
        # old composite shifted to tmp
        dx = cc0 - t0
        dy = cc1 - t1
        dz = cc2 - t2
        ex = work.c[i, 0] - t0
        ey = work.c[i, 1] - t1
        ez = work.c[i, 2] - t2
        Iw = work.Iw[i]
        I00 += Iw[0, 0] + mc * (dy * dy + dz * dz) + mi * (ey * ey + ez * ez)
        I11 += Iw[1, 1] + mc * (dx * dx + dz * dz) + mi * (ex * ex + ez * ez)
        I22 += Iw[2, 2] + mc * (dx * dx + dy * dy) + mi * (ex * ex + ey * ey)
        I01 += Iw[0, 1] - mc * dx * dy - mi * ex * ey
        I02 += Iw[0, 2] - mc * dx * dz - mi * ex * ez
        I12 += Iw[1, 2] - mc * dy * dz - mi * ey * ez
        mc = mn
        cc0 = t0
        cc1 = t1
        cc2 = t2
        # unit acceleration of joint i: revolute, force f = mc z x (cc - o_i) and moment about
        # cc = Ic z; prismatic, f = mc z and no moment
        z0 = R[i, 0, 2]
        z1 = R[i, 1, 2]
        z2 = R[i, 2, 2]
        if model.jtype[i] == 0.0:
            rx = cc0 - o[i, 0]
            ry = cc1 - o[i, 1]
            rz = cc2 - o[i, 2]
            f0 = mc * (z1 * rz - z2 * ry)
            f1 = mc * (z2 * rx - z0 * rz)
            f2 = mc * (z0 * ry - z1 * rx)
            n0 = I00 * z0 + I01 * z1 + I02 * z2
            n1 = I01 * z0 + I11 * z1 + I12 * z2
            n2 = I02 * z0 + I12 * z1 + I22 * z2
        else:
            f0 = mc * z0
            f1 = mc * z1
            f2 = mc * z2
            n0 = 0.0
            n1 = 0.0
            n2 = 0.0
        for j in range(i + 1):
            if model.jtype[j] == 0.0:
                # moment about o_j, projected on joint axis j
                rr0 = cc0 - o[j, 0]
                rr1 = cc1 - o[j, 1]
                rr2 = cc2 - o[j, 2]
                m0 = n0 + rr1 * f2 - rr2 * f1
                m1 = n1 + rr2 * f0 - rr0 * f2
                m2 = n2 + rr0 * f1 - rr1 * f0
                val = R[j, 0, 2] * m0 + R[j, 1, 2] * m1 + R[j, 2, 2] * m2
            else:
                # force along prismatic axis j
                val = R[j, 0, 2] * f0 + R[j, 1, 2] * f1 + R[j, 2, 2] * f2
            M[j, i] = val
            M[i, j] = val
    if include_actuator:
        for i in range(n):
            M[i, i] += model.armature[i]


# ----------------------------------------------------------------------------- RNEA
@kernel(forceinline=True, refcount=False)
def rnea(model, work, qd, qdd, gravity_scale, tau, include_actuator=True):
    """Inverse dynamics ``tau = M qdd + C(q, qd) qd + gravity_scale * G(q)`` (Eq. 1 without T_F).

    Recursive Newton-Euler in base-frame coordinates; needs :func:`forward_kinematics` first.
    Gravity enters as an upward acceleration of the base.  ``qdd = None`` is ``qdd = 0`` (the
    bias ``C qd + gravity_scale G``): numba compiles that case without the ``qdd`` terms, which
    would only add products with an exact 0 (the same numbers up to the sign of a zero; measured
    with the plant's four calls per step, with the LLVM-inlined plant step: ~9 % of the kernel
    scenario's CPU time, issue 14 item 4).
    """
    n = model.mass.shape[0]
    R = work.R
    o = work.o
    om = work.om
    al = work.al
    # the origin acceleration ao and the transmitted force f and moment nm are scalars (see crba)
    ao0 = -gravity_scale * model.gravity[0]
    ao1 = -gravity_scale * model.gravity[1]
    ao2 = -gravity_scale * model.gravity[2]
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for i in range(n):
        z0 = R[i, 0, 2]
        z1 = R[i, 1, 2]
        z2 = R[i, 2, 2]
        qdi = qd[i]
        if model.jtype[i] == 0.0:
            # alpha_i = alpha_{i-1} + z qdd + w_{i-1} x z qd
            if qdd is None:
                a0 += (w1 * z2 - w2 * z1) * qdi
                a1 += (w2 * z0 - w0 * z2) * qdi
                a2 += (w0 * z1 - w1 * z0) * qdi
            else:
                qddi = qdd[i]
                a0 += z0 * qddi + (w1 * z2 - w2 * z1) * qdi
                a1 += z1 * qddi + (w2 * z0 - w0 * z2) * qdi
                a2 += z2 * qddi + (w0 * z1 - w1 * z0) * qdi
            w0 += z0 * qdi
            w1 += z1 * qdi
            w2 += z2 * qdi
        else:
            # the link's point at o_i slides: a += z qdd + 2 w x z qd (w, alpha unchanged)
            if qdd is None:
                ao0 += 2.0 * (w1 * z2 - w2 * z1) * qdi
                ao1 += 2.0 * (w2 * z0 - w0 * z2) * qdi
                ao2 += 2.0 * (w0 * z1 - w1 * z0) * qdi
            else:
                qddi = qdd[i]
                ao0 += z0 * qddi + 2.0 * (w1 * z2 - w2 * z1) * qdi
                ao1 += z1 * qddi + 2.0 * (w2 * z0 - w0 * z2) * qdi
                ao2 += z2 * qddi + 2.0 * (w0 * z1 - w1 * z0) * qdi
        om[i, 0] = w0
        om[i, 1] = w1
        om[i, 2] = w2
        al[i, 0] = a0
        al[i, 1] = a1
        al[i, 2] = a2
        # COM acceleration: a_o + alpha x r + w x (w x r), r = c_i - o_i
        rx = work.c[i, 0] - o[i, 0]
        ry = work.c[i, 1] - o[i, 1]
        rz = work.c[i, 2] - o[i, 2]
        vx = w1 * rz - w2 * ry
        vy = w2 * rx - w0 * rz
        vz = w0 * ry - w1 * rx
        m = model.mass[i]
        work.F[i, 0] = m * (ao0 + a1 * rz - a2 * ry + w1 * vz - w2 * vy)
        work.F[i, 1] = m * (ao1 + a2 * rx - a0 * rz + w2 * vx - w0 * vz)
        work.F[i, 2] = m * (ao2 + a0 * ry - a1 * rx + w0 * vy - w1 * vx)
        # Euler: N = I alpha + w x (I w)
        Iw = work.Iw[i]
        Iw0 = Iw[0, 0] * w0 + Iw[0, 1] * w1 + Iw[0, 2] * w2
        Iw1 = Iw[1, 0] * w0 + Iw[1, 1] * w1 + Iw[1, 2] * w2
        Iw2 = Iw[2, 0] * w0 + Iw[2, 1] * w1 + Iw[2, 2] * w2
        work.N[i, 0] = Iw[0, 0] * a0 + Iw[0, 1] * a1 + Iw[0, 2] * a2 + w1 * Iw2 - w2 * Iw1
        work.N[i, 1] = Iw[1, 0] * a0 + Iw[1, 1] * a1 + Iw[1, 2] * a2 + w2 * Iw0 - w0 * Iw2
        work.N[i, 2] = Iw[2, 0] * a0 + Iw[2, 1] * a1 + Iw[2, 2] * a2 + w0 * Iw1 - w1 * Iw0
        # origin acceleration of the next frame: a_o + alpha x p + w x (w x p), p = o_{i+1} - o_i
        px = o[i + 1, 0] - o[i, 0]
        py = o[i + 1, 1] - o[i, 1]
        pz = o[i + 1, 2] - o[i, 2]
        vx = w1 * pz - w2 * py
        vy = w2 * px - w0 * pz
        vz = w0 * py - w1 * px
        ao0 += a1 * pz - a2 * py + w1 * vz - w2 * vy
        ao1 += a2 * px - a0 * pz + w2 * vx - w0 * vz
        ao2 += a0 * py - a1 * px + w0 * vy - w1 * vx
    # backward pass: force f and moment nm (about o_{i+1}) transmitted from link i+1
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    nm0 = 0.0
    nm1 = 0.0
    nm2 = 0.0
    for i in range(n - 1, -1, -1):
        px = o[i + 1, 0] - o[i, 0]
        py = o[i + 1, 1] - o[i, 1]
        pz = o[i + 1, 2] - o[i, 2]
        rx = work.c[i, 0] - o[i, 0]
        ry = work.c[i, 1] - o[i, 1]
        rz = work.c[i, 2] - o[i, 2]
        F0 = work.F[i, 0]
        F1 = work.F[i, 1]
        F2 = work.F[i, 2]
        # moment about o_i
        n0 = work.N[i, 0] + (ry * F2 - rz * F1) + nm0 + (py * f2 - pz * f1)
        n1 = work.N[i, 1] + (rz * F0 - rx * F2) + nm1 + (pz * f0 - px * f2)
        n2 = work.N[i, 2] + (rx * F1 - ry * F0) + nm2 + (px * f1 - py * f0)
        nm0 = n0
        nm1 = n1
        nm2 = n2
        f0 += F0
        f1 += F1
        f2 += F2
        if model.jtype[i] == 0.0:
            t = R[i, 0, 2] * n0 + R[i, 1, 2] * n1 + R[i, 2, 2] * n2
        else:
            t = R[i, 0, 2] * f0 + R[i, 1, 2] * f1 + R[i, 2, 2] * f2
        if include_actuator and qdd is not None:
            t += model.armature[i] * qdd[i]
        tau[i] = t


# ----------------------------------------------------------------------------- linear solve
#: the smallest pivot :func:`ldl_solve` accepts: its reciprocal, stored in the factor, stays finite
#: (1 / 2^-1021 = 2^1021); a positive pivot below it is a numerically singular matrix
LDL_MIN_PIVOT = 2.0 ** -1021


@kernel(forceinline=True, refcount=False)
def ldl_solve(A, b, L, x):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n small); returns 0, or 1 if a
    pivot is not positive (or below :data:`LDL_MIN_PIVOT`, or NaN): ``A`` is not SPD.

    The square-root-free Cholesky factorisation ``A = L D L^T`` (Golub & Van Loan, *Matrix
    Computations*, 4th ed., Sec. 4.1), ``L`` unit lower triangular.  The factor array ``L``
    holds ``u_ij = l_ij d_j`` below the diagonal and ``1 / d_j`` on it, so the factorisation has
    one division per column and no square root, and the substitutions
    (:func:`ldl_substitute`) none at all.  Why not ``L L^T``: its ``sqrt`` per column sits on the
    plant step's critical path (each column waits for the previous one; five factorisations per
    step, 20 square roots for n = 4); without them, measured with ``benchmarks/ab_trees.py`` on
    this machine, the paper run took 2.6 % and the kernel scenario 1.9 % less time (issue 14).
    Products are ordered ``(u_ik / d_k) u_jk`` so that no intermediate overflows where ``L
    L^T``'s would not.

    Hand-written because numba's ``np.linalg.solve`` allocates and goes through LAPACK on every
    call: measured on this machine for n = 4, 0.55 us per call versus 0.06 us here, a cost paid
    four times per RK4 step.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= (L[j, k] * L[k, k]) * L[j, k]
        if not (s >= LDL_MIN_PIVOT):
            return 1
        L[j, j] = 1.0 / s
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= (L[i, k] * L[k, k]) * L[j, k]
            L[i, j] = s
    ldl_substitute(L, b, x)
    return 0


@kernel(forceinline=True, refcount=False)
def ldl_substitute(L, b, x):
    """Solve ``L D L^T x = b`` with a factor of :func:`ldl_solve` (its storage: ``u_ij = l_ij
    d_j`` below the diagonal, ``1 / d_j`` on it): ``z = D^-1 L^-1 b`` forward, then ``x = L^-T z``
    backward (the second half of :func:`ldl_solve`, reused by the plant with factors it keeps)."""
    n = b.shape[0]
    # forward: y_i = b_i - sum_k l_ik y_k with l_ik y_k = u_ik z_k, z_k = y_k / d_k kept in x
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * L[i, i]
    # backward: x_i = z_i - sum_k>i l_ki x_k, l_ki = u_ki / d_i
    for i in range(n - 1, -1, -1):
        s = 0.0
        for k in range(i + 1, n):
            s += L[k, i] * x[k]
        x[i] -= s * L[i, i]


@kernel(refcount=False, forceinline=True)
def forward_dynamics(model, work, q, qd, tau, qdd):
    """Joint accelerations ``qdd = M^-1 (tau - C qd - G)`` (Eq. 10, second row, without T_F).

    Returns 0 on success, 1 if ``M`` is not positive definite (non-physical parameters).

    Notes
    -----
    Its callees are inlined into it by LLVM (``forceinline``), and so is it into the plant step:
    as a call it passed the model and scratch tuples (~200 machine words) by value four times
    per plant step; inlined, the kernel scenario ran about 8 % faster (CPU time, issue 14
    item 4), with no longer first JIT (LLVM inlining, not numba-IR inlining, which had cost
    5 s of compile time).
    """
    forward_kinematics(model, work, q)
    crba(model, work, work.M, True)
    n = q.shape[0]
    # bias h = C qd + G via RNEA with qdd = 0
    rnea(model, work, qd, None, 1.0, work.h, True)
    for i in range(n):
        work.h[i] = tau[i] - work.h[i]
    code = ldl_solve(work.M, work.h, work.L, qdd)
    if code != 0:
        # M not positive definite: no acceleration (as before the bias skipped the zeroed qdd)
        for i in range(n):
            qdd[i] = 0.0
    return code


# ----------------------------------------------------------------------------- energy
@kernel(refcount=False)
def energy(model, work, q, qd):
    """Kinetic and potential energy ``(T, U)`` [J], including the actuator inertia."""
    forward_kinematics(model, work, q)
    crba(model, work, work.M, True)
    n = q.shape[0]
    T = 0.0
    for i in range(n):
        for k in range(n):
            T += 0.5 * qd[i] * work.M[i, k] * qd[k]
    U = 0.0
    for i in range(n):
        U -= model.mass[i] * _dot3(model.gravity, work.c[i])
    return T, U

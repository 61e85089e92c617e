"""Rigid-body dynamics kernels for a serial revolute chain in standard DH form (paper Eq. 1).

Model/data split as in MuJoCo and Pinocchio: :class:`ArmModel` is an immutable tuple of arrays
(never written by a kernel), :class:`ArmWork` is the scratch data of one evaluation (allocated
once per run, overwritten by every call).  All kernels take ``(model, work, ...)`` and write
their outputs into arrays passed in.

Conventions (Craig/Corke standard DH)
-------------------------------------
Frame ``i`` (0-based, ``i = 0..n``) has origin ``o[i]`` and rotation ``R[i]`` in the base frame;
frame 0 is the base.  Joint ``i`` (0-based) rotates about ``z[i] = R[i][:, 2]`` through ``o[i]``
and moves link ``i``, which carries frame ``i+1``::

    A_i(q_i) = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

Link ``i`` has mass ``m_i``, centre of mass ``com_i`` and inertia ``I_i`` about that centre,
both expressed in frame ``i+1``.  All quantities are SI: m, kg, kg m^2, rad, rad/s, N m.

Paper symbols: r_1 -> ``q``, r_2 -> ``qd``, M(r) -> ``M``, C_F(r, r_dot) -> ``C``, G(r) -> ``G``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import kernel


class ArmModel(NamedTuple):
    """Packed, immutable arm parameters handed to kernels.

    Attributes
    ----------
    dh : (n, 4) float64
        Standard DH rows ``[a, alpha, d, offset]`` in m, rad, m, rad.
    mass : (n,) float64
        Link masses [kg].
    com : (n, 3) float64
        Centre of mass of link i in frame i+1 [m].
    inertia : (n, 3, 3) float64
        Inertia tensor of link i about its centre of mass, in frame i+1 [kg m^2].
    armature : (n,) float64
        Reflected actuator (rotor) inertia on the joint side [kg m^2]; added to M's diagonal.
    gravity : (3,) float64
        Gravity acceleration in the base frame [m/s^2], e.g. ``(0, 0, -9.81)``.
    trig : (n, 2) float64
        ``[cos(alpha), sin(alpha)]`` per row, precomputed (``alpha`` is constant; measured: the
        two libm calls per joint were ~25 % of a forward-kinematics call).  Build models with
        :func:`make_model`, which fills it.
    """

    dh: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    trig: np.ndarray


def make_model(dh, mass, com, inertia, armature, gravity, readonly: bool = True) -> ArmModel:
    """An :class:`ArmModel` from its arrays (float64, C-contiguous, read-only by default)."""
    def arr(a):
        a = np.ascontiguousarray(np.array(a, dtype=np.float64))
        if readonly:
            a.setflags(write=False)
        return a

    dh = arr(dh)
    trig = arr(np.column_stack([np.cos(dh[:, 1]), np.sin(dh[:, 1])]))
    return ArmModel(dh, arr(mass), arr(com), arr(inertia), arr(armature), arr(gravity), trig)


class ArmWork(NamedTuple):
    """Scratch buffers for one dynamics evaluation (see :func:`make_work`)."""

    R: np.ndarray      # (n+1, 3, 3) frame rotations
    o: np.ndarray      # (n+1, 3) frame origins
    c: np.ndarray      # (n, 3) link COM in base frame
    Iw: np.ndarray     # (n, 3, 3) link inertia about COM in base frame
    om: np.ndarray     # (n, 3) link angular velocity
    al: np.ndarray     # (n, 3) link angular acceleration
    F: np.ndarray      # (n, 3) link inertial force
    N: np.ndarray      # (n, 3) link inertial moment about COM
    M: np.ndarray      # (n, n) mass matrix scratch
    L: np.ndarray      # (n, n) Cholesky factor scratch
    h: np.ndarray      # (n,) bias / rhs scratch
    v3: np.ndarray     # (8, 3) small vector scratch


def make_work(n: int) -> ArmWork:
    """Allocate the scratch buffers for an ``n``-joint arm."""
    return ArmWork(
        R=np.zeros((n + 1, 3, 3)),
        o=np.zeros((n + 1, 3)),
        c=np.zeros((n, 3)),
        Iw=np.zeros((n, 3, 3)),
        om=np.zeros((n, 3)),
        al=np.zeros((n, 3)),
        F=np.zeros((n, 3)),
        N=np.zeros((n, 3)),
        M=np.zeros((n, n)),
        L=np.zeros((n, n)),
        h=np.zeros(n),
        v3=np.zeros((8, 3)),
    )


# ----------------------------------------------------------------------------- 3-vector helpers
@kernel(refcount=False)
def _cross(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@kernel(refcount=False)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


# ----------------------------------------------------------------------------- kinematics
@kernel(forceinline=True, refcount=False)
def forward_kinematics(model, work, q):
    """Frames, link COMs and world inertias for joint angles ``q`` (fills ``work``)."""
    dh = model.dh
    n = dh.shape[0]
    R = work.R
    o = work.o
    for r in range(3):
        for k in range(3):
            R[0, r, k] = 1.0 if r == k else 0.0
        o[0, r] = 0.0
    for i in range(n):
        a = dh[i, 0]
        d = dh[i, 2]
        th = q[i] + dh[i, 3]
        ct = np.cos(th)
        st = np.sin(th)
        ca = model.trig[i, 0]
        sa = model.trig[i, 1]
        # local rotation Rz(th) Rx(alpha) and translation (a ct, a st, d)
        A00 = ct
        A01 = -st * ca
        A02 = st * sa
        A10 = st
        A11 = ct * ca
        A12 = -ct * sa
        A21 = sa
        A22 = ca
        px = a * ct
        py = a * st
        for r in range(3):
            Rr0 = R[i, r, 0]
            Rr1 = R[i, r, 1]
            Rr2 = R[i, r, 2]
            R[i + 1, r, 0] = Rr0 * A00 + Rr1 * A10
            R[i + 1, r, 1] = Rr0 * A01 + Rr1 * A11 + Rr2 * A21
            R[i + 1, r, 2] = Rr0 * A02 + Rr1 * A12 + Rr2 * A22
            o[i + 1, r] = o[i, r] + Rr0 * px + Rr1 * py + Rr2 * d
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
    n = model.dh.shape[0]
    R = work.R
    o = work.o
    cc = work.v3[0]    # composite COM
    f = work.v3[1]
    rr = work.v3[2]
    tmp = work.v3[3]
    mc = 0.0
    I00 = 0.0
    I01 = 0.0
    I02 = 0.0
    I11 = 0.0
    I12 = 0.0
    I22 = 0.0
    for r in range(3):
        cc[r] = 0.0
    for i in range(n - 1, -1, -1):
        # merge link i into the composite body (parallel-axis theorem about the new COM)
        mi = model.mass[i]
        mn = mc + mi
        if mn > 0.0:
            for r in range(3):
                tmp[r] = (mc * cc[r] + mi * work.c[i, r]) / mn
        else:
            for r in range(3):
                tmp[r] = work.c[i, r]
        # old composite shifted to tmp
        dx = cc[0] - tmp[0]
        dy = cc[1] - tmp[1]
        dz = cc[2] - tmp[2]
        ex = work.c[i, 0] - tmp[0]
        ey = work.c[i, 1] - tmp[1]
        ez = work.c[i, 2] - tmp[2]
        Iw = work.Iw[i]
        I00 += Iw[0, 0] + mc * (dy * dy + dz * dz) + mi * (ey * ey + ez * ez)
        I11 += Iw[1, 1] + mc * (dx * dx + dz * dz) + mi * (ex * ex + ez * ez)
        I22 += Iw[2, 2] + mc * (dx * dx + dy * dy) + mi * (ex * ex + ey * ey)
        I01 += Iw[0, 1] - mc * dx * dy - mi * ex * ey
        I02 += Iw[0, 2] - mc * dx * dz - mi * ex * ez
        I12 += Iw[1, 2] - mc * dy * dz - mi * ey * ez
        mc = mn
        for r in range(3):
            cc[r] = tmp[r]
        # unit acceleration of joint i: force f = mc z x (cc - o_i), moment about cc = Ic z
        z0 = R[i, 0, 2]
        z1 = R[i, 1, 2]
        z2 = R[i, 2, 2]
        rx = cc[0] - o[i, 0]
        ry = cc[1] - o[i, 1]
        rz = cc[2] - o[i, 2]
        f[0] = mc * (z1 * rz - z2 * ry)
        f[1] = mc * (z2 * rx - z0 * rz)
        f[2] = mc * (z0 * ry - z1 * rx)
        n0 = I00 * z0 + I01 * z1 + I02 * z2
        n1 = I01 * z0 + I11 * z1 + I12 * z2
        n2 = I02 * z0 + I12 * z1 + I22 * z2
        for j in range(i + 1):
            # moment about o_j, projected on joint axis j
            rr[0] = cc[0] - o[j, 0]
            rr[1] = cc[1] - o[j, 1]
            rr[2] = cc[2] - o[j, 2]
            m0 = n0 + rr[1] * f[2] - rr[2] * f[1]
            m1 = n1 + rr[2] * f[0] - rr[0] * f[2]
            m2 = n2 + rr[0] * f[1] - rr[1] * f[0]
            val = R[j, 0, 2] * m0 + R[j, 1, 2] * m1 + R[j, 2, 2] * m2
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
    Gravity enters as an upward acceleration of the base.
    """
    n = model.dh.shape[0]
    R = work.R
    o = work.o
    om = work.om
    al = work.al
    ao = work.v3[0]    # acceleration of the current frame origin
    f = work.v3[3]
    nm = work.v3[4]
    for r in range(3):
        ao[r] = -gravity_scale * model.gravity[r]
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
        qddi = qdd[i]
        # alpha_i = alpha_{i-1} + z qdd + w_{i-1} x z qd
        a0 += z0 * qddi + (w1 * z2 - w2 * z1) * qdi
        a1 += z1 * qddi + (w2 * z0 - w0 * z2) * qdi
        a2 += z2 * qddi + (w0 * z1 - w1 * z0) * qdi
        w0 += z0 * qdi
        w1 += z1 * qdi
        w2 += z2 * qdi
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
        work.F[i, 0] = m * (ao[0] + a1 * rz - a2 * ry + w1 * vz - w2 * vy)
        work.F[i, 1] = m * (ao[1] + a2 * rx - a0 * rz + w2 * vx - w0 * vz)
        work.F[i, 2] = m * (ao[2] + a0 * ry - a1 * rx + w0 * vy - w1 * vx)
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
        ao[0] += a1 * pz - a2 * py + w1 * vz - w2 * vy
        ao[1] += a2 * px - a0 * pz + w2 * vx - w0 * vz
        ao[2] += a0 * py - a1 * px + w0 * vy - w1 * vx
    # backward pass: force f and moment nm (about o_{i+1}) transmitted from link i+1
    for r in range(3):
        f[r] = 0.0
        nm[r] = 0.0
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
        n0 = work.N[i, 0] + (ry * F2 - rz * F1) + nm[0] + (py * f[2] - pz * f[1])
        n1 = work.N[i, 1] + (rz * F0 - rx * F2) + nm[1] + (pz * f[0] - px * f[2])
        n2 = work.N[i, 2] + (rx * F1 - ry * F0) + nm[2] + (px * f[1] - py * f[0])
        nm[0] = n0
        nm[1] = n1
        nm[2] = n2
        f[0] += F0
        f[1] += F1
        f[2] += F2
        t = R[i, 0, 2] * n0 + R[i, 1, 2] * n1 + R[i, 2, 2] * n2
        if include_actuator:
            t += model.armature[i] * qdd[i]
        tau[i] = t


# ----------------------------------------------------------------------------- linear solve
@kernel(forceinline=True, refcount=False)
def cholesky_solve(A, b, L, x):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n small); returns 0 or 1 if not SPD.

    Hand-written because numba's ``np.linalg.solve`` allocates and goes through LAPACK on every
    call: measured on this machine for n = 4, 0.55 us per call versus 0.06 us here, a cost paid
    four times per RK4 step.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return 1
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    cholesky_substitute(L, b, x)
    return 0


@kernel(forceinline=True, refcount=False)
def cholesky_substitute(L, b, x):
    """Solve ``L L^T x = b`` with a Cholesky factor ``L`` (lower triangle used): forward then
    backward substitution (the second half of :func:`cholesky_solve`, reused by the plant's
    Newton corrector with a factor it keeps)."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@kernel(refcount=False)
def forward_dynamics(model, work, q, qd, tau, qdd):
    """Joint accelerations ``qdd = M^-1 (tau - C qd - G)`` (Eq. 10, second row, without T_F).

    Returns 0 on success, 1 if ``M`` is not positive definite (non-physical parameters).

    Notes
    -----
    Its callees are inlined into it at numba-IR level, and it is itself a normal call: measured
    on this machine, this halves the plant step against plain calls (every call passes the
    model and scratch tuples by value) at half the compile time of inlining everything
    (6.2 s vs 11.2 s for the plant step, same speed within noise).
    """
    forward_kinematics(model, work, q)
    crba(model, work, work.M, True)
    n = q.shape[0]
    # bias h = C qd + G via RNEA with qdd = 0 (qdd buffer reused as zero input)
    for i in range(n):
        qdd[i] = 0.0
    rnea(model, work, qd, qdd, 1.0, work.h, True)
    for i in range(n):
        work.h[i] = tau[i] - work.h[i]
    return cholesky_solve(work.M, work.h, work.L, qdd)


# ----------------------------------------------------------------------------- Coriolis matrix
@kernel(refcount=False)
def coriolis_matrix(model, work, qd, C, Jv, Jw, Jvd, Jwd, vo):
    """Coriolis/centrifugal matrix ``C(q, qd)`` with ``dM/dt = C + C^T`` (Property IV, Eq. 5).

    Jacobian factorisation ``C = sum_i m_i Jv_i^T dJv_i + Jw_i^T (I_i dJw_i + [w_i]x I_i Jw_i)``;
    then ``C qd`` equals the RNEA bias without gravity and ``dM/dt - 2C`` is skew-symmetric.
    Needs :func:`forward_kinematics` first; ``Jv, Jw, Jvd, Jwd`` are (3, n) and ``vo`` (n+1, 3)
    scratch.  Not on the hot path (the controllers use :func:`rnea`).
    """
    n = model.dh.shape[0]
    R = work.R
    o = work.o
    for r in range(n):
        for k in range(n):
            C[r, k] = 0.0
    # frame angular velocities (Omega_j = w of link j-1) and origin velocities
    for r in range(3):
        vo[0, r] = 0.0
    w = work.v3[0]
    for r in range(3):
        w[r] = 0.0
    for i in range(n):
        for r in range(3):
            work.om[i, r] = w[r] + R[i, r, 2] * qd[i]
        for r in range(3):
            w[r] = work.om[i, r]
        p0 = o[i + 1, 0] - o[i, 0]
        p1 = o[i + 1, 1] - o[i, 1]
        p2 = o[i + 1, 2] - o[i, 2]
        vo[i + 1, 0] = vo[i, 0] + w[1] * p2 - w[2] * p1
        vo[i + 1, 1] = vo[i, 1] + w[2] * p0 - w[0] * p2
        vo[i + 1, 2] = vo[i, 2] + w[0] * p1 - w[1] * p0
    zj = work.v3[1]
    zdj = work.v3[2]
    Om = work.v3[3]
    vc = work.v3[4]
    rr = work.v3[5]
    t1 = work.v3[6]
    t2 = work.v3[7]
    for i in range(n):
        # velocity of COM i
        for r in range(3):
            rr[r] = work.c[i, r] - o[i, r]
        _cross(work.om[i], rr, vc)
        for r in range(3):
            vc[r] += vo[i, r]
        for j in range(n):
            for r in range(3):
                Jv[r, j] = 0.0
                Jw[r, j] = 0.0
                Jvd[r, j] = 0.0
                Jwd[r, j] = 0.0
        for j in range(i + 1):
            for r in range(3):
                zj[r] = R[j, r, 2]
                Om[r] = work.om[j - 1, r] if j > 0 else 0.0
                rr[r] = work.c[i, r] - o[j, r]
            _cross(Om, zj, zdj)
            _cross(zj, rr, t1)
            for r in range(3):
                Jv[r, j] = t1[r]
                Jw[r, j] = zj[r]
                Jwd[r, j] = zdj[r]
            # d/dt [z_j x (c_i - o_j)] = dz_j x (c_i - o_j) + z_j x (v_c - v_o_j)
            _cross(zdj, rr, t1)
            for r in range(3):
                t2[r] = vc[r] - vo[j, r]
            _cross(zj, t2, rr)
            for r in range(3):
                Jvd[r, j] = t1[r] + rr[r]
        m = model.mass[i]
        Iw = work.Iw[i]
        wi = work.om[i]
        for a in range(i + 1):
            for b in range(i + 1):
                s = 0.0
                for r in range(3):
                    s += m * Jv[r, a] * Jvd[r, b]
                # Jw_a . (I dJw_b + w x (I Jw_b))
                for r in range(3):
                    t1[r] = Iw[r, 0] * Jw[0, b] + Iw[r, 1] * Jw[1, b] + Iw[r, 2] * Jw[2, b]
                _cross(wi, t1, t2)
                for r in range(3):
                    s += Jw[r, a] * (Iw[r, 0] * Jwd[0, b] + Iw[r, 1] * Jwd[1, b] + Iw[r, 2] * Jwd[2, b] + t2[r])
                C[a, b] += s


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


# ----------------------------------------------------------------------------- flat packing
# Blocks receive their parameters as one flat float64 array (see fitsmc.blocks); a controller's
# nominal model travels inside it in this layout:
#   [n, dh (n*4), mass (n), com (n*3), inertia (n*9), armature (n), gravity (3), trig (n*2)]
def pack_model(model: ArmModel) -> np.ndarray:
    """Flatten an :class:`ArmModel` into the layout read by :func:`unpack_model`."""
    n = model.dh.shape[0]
    return np.concatenate([
        [float(n)], model.dh.ravel(), model.mass, model.com.ravel(), model.inertia.ravel(),
        model.armature, model.gravity, model.trig.ravel(),
    ]).astype(np.float64)


def packed_model_size(n: int) -> int:
    """Length of :func:`pack_model`'s output for ``n`` joints."""
    return 1 + 4 * n + n + 3 * n + 9 * n + n + 3 + 2 * n


@kernel(inline="always")
def unpack_model(p, off):
    """Views of a packed model starting at ``p[off]``; returns ``(ArmModel, next_offset)``."""
    n = int(p[off])
    o = off + 1
    dh = p[o:o + 4 * n].reshape((n, 4))
    o += 4 * n
    mass = p[o:o + n]
    o += n
    com = p[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    inertia = p[o:o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    armature = p[o:o + n]
    o += n
    gravity = p[o:o + 3]
    o += 3
    trig = p[o:o + 2 * n].reshape((n, 2))
    o += 2 * n
    return ArmModel(dh, mass, com, inertia, armature, gravity, trig), o


def work_size(n: int) -> int:
    """Length of the flat scratch buffer :func:`work_from_buffer` carves an ArmWork from."""
    return 9 * (n + 1) + 3 * (n + 1) + 3 * n + 9 * n + 4 * 3 * n + 2 * n * n + n + 24


@kernel(inline="always")
def work_from_buffer(b, off, n):
    """An :class:`ArmWork` of views into the flat buffer ``b`` from ``off``; returns (work, next)."""
    o = off
    R = b[o:o + 9 * (n + 1)].reshape((n + 1, 3, 3))
    o += 9 * (n + 1)
    og = b[o:o + 3 * (n + 1)].reshape((n + 1, 3))
    o += 3 * (n + 1)
    c = b[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    Iw = b[o:o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    om = b[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    al = b[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    F = b[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    N = b[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    M = b[o:o + n * n].reshape((n, n))
    o += n * n
    L = b[o:o + n * n].reshape((n, n))
    o += n * n
    h = b[o:o + n]
    o += n
    v3 = b[o:o + 24].reshape((8, 3))
    o += 24
    return ArmWork(R, og, c, Iw, om, al, F, N, M, L, h, v3), o

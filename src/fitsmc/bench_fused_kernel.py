"""The hand-fused kernel itself: the bench's kernel scenario as one numba function.

One ``@njit`` function on purpose (the ceiling of issue 14 item 4: every block, the dynamics, the
friction solve and RK4 inlined by hand), so this module is the one exemption of the module-size
rule (``tests/test_module_sizes.py``): splitting the function would undo what it measures.  The
packing, the agreement check and the timing are in :mod:`fitsmc.bench_fused`, which documents
the scenario and what the fused map does and does not do.
"""

from __future__ import annotations

import numba
import numpy as np

from ._jit import JIT_DISABLED
from .arm.dynamics import LDL_MIN_PIVOT

#: per-link columns of the ``link`` array (the chain of :mod:`fitsmc.arm.chain`)
L_OFFSET, L_ROT, L_POS, L_MASS, L_COM, L_INERTIA, L_ARMATURE = 0, 1, 10, 13, 14, 17, 26
LINK_COLS = 27
#: entries of the ``world`` array: base rotation (row-major), base position, gravity
W_BASE_ROT, W_BASE_POS, W_GRAVITY = 0, 9, 12
#: per-joint columns of ``fric`` (Table 2 names) and of ``gains`` (FIT-SMC)
F_S0, F_S1, F_S2, F_TC, F_TS, F_WS, F_K = range(7)
G_ALPHA, G_BETA, G_GAMMA, G_U1, G_U2, G_PHI = range(6)
#: rows of the logged state ``log_x`` (K, 4, n)
X_Q, X_QD, X_Z, X_TAU = range(4)
#: return codes of :func:`fused_run`
FUSED_OK, FUSED_DIVERGED, FUSED_SINGULAR, FUSED_TORQUE = 0, 1, 2, 3


def _njit(f):
    # plain Python under NUMBA_DISABLE_JIT (coverage and debuggers see the source)
    if JIT_DISABLED:
        return f
    # the settings of every fitsmc kernel (fitsmc._jit.kernel): IEEE NaN semantics, no fastmath
    return numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=True)(f)


@_njit
def fused_run(link, world, fric, gains, q_final, x0, dt, n_steps, log_every, log_t, log_x, status):
    """Run the kernel scenario for ``n_steps`` plant steps of ``dt`` [s] from ``x0`` = (q, qd, z).

    ``link`` (n, 27), ``world`` (15,), ``fric`` (n, 7), ``gains`` (n, 6): :func:`pack_scenario`;
    ``q_final`` (n,) the step reference [rad].  Every ``log_every`` steps, and after the last
    step when it falls on that grid, the state at the start of the step and the torque held over
    it go to ``log_t`` (K,), ``log_x`` (K, 4, n).  ``status`` (3,) int64 receives [code, plant
    steps done, samples logged]; returns the code (:data:`FUSED_OK` ...).
    """
    n = x0.shape[1]
    q = x0[0].copy()
    qd = x0[1].copy()
    z = x0[2].copy()
    # scratch, once per run: kinematics, dynamics, solves, RK4 stages, friction
    R = np.zeros((n + 1, 3, 3))
    o = np.zeros((n + 1, 3))
    c = np.zeros((n, 3))
    Iw = np.zeros((n, 3, 3))
    F = np.zeros((n, 3))
    Nm = np.zeros((n, 3))
    M = np.zeros((n, n))
    L = np.zeros((n, n))
    M0 = np.zeros((n, n))
    LA = np.zeros((n, n))
    tau = np.zeros(n)
    acc = np.zeros(n)
    integ = np.zeros(n)
    gprev = np.zeros(n)
    hb = np.zeros(n)
    h0 = np.zeros(n)
    afree = np.zeros(n)
    v = np.zeros(n)
    res = np.zeros(n)
    rhs = np.zeros(n)
    tf = np.zeros(n)
    dtdv = np.zeros(n)
    zn = np.zeros(n)
    tp = np.zeros(n)
    kv = np.zeros(n)
    sq = np.zeros(n)
    sv = np.zeros(n)
    qs = np.zeros(n)
    vs = np.zeros(n)
    qn = np.zeros(n)
    vn = np.zeros(n)
    tmp = np.zeros(n)
    # the friction cache of fitsmc.plant (fitsmc.friction.lugre_held_cached): the velocity of the
    # last held-friction call per joint (NaN: none) and its velocity terms
    cv = np.full(n, np.nan)
    cxk = np.zeros(n)
    cex = np.zeros(n)
    cig = np.zeros(n)
    cal = np.zeros(n)
    cp1 = np.zeros(n)
    cp2 = np.zeros(n)
    cd1 = np.zeros(n)
    cd2 = np.zeros(n)
    n_log_max = log_t.shape[0]
    k_log = 0
    t_prev = 0.0
    code = FUSED_OK
    step = 0
    for step_i in range(n_steps + 1):
        step = step_i
        t = step * dt
        if step == n_steps:
            # the state after the last step, when it falls on the log grid
            if step % log_every == 0 and k_log < n_log_max:
                log_t[k_log] = t
                for i in range(n):
                    log_x[k_log, X_Q, i] = q[i]
                    log_x[k_log, X_QD, i] = qd[i]
                    log_x[k_log, X_Z, i] = z[i]
                    log_x[k_log, X_TAU, i] = tau[i]
                k_log += 1
            break
        # ---------------------------------------------------------------- FIT-SMC (Eqs. 27-37)
        hI = t - t_prev if step > 0 else 0.0
        for i in range(n):
            e = q[i] - q_final[i]
            ed = qd[i] - 0.0
            ae = abs(e)
            gam = gains[i, G_GAMMA]
            pe = np.sqrt(ae) if gam == 0.5 else ae ** gam
            ge = pe * (1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0))
            if step > 0:
                integ[i] += hI * gprev[i]
            gprev[i] = ge
            s = ed + gains[i, G_ALPHA] * e + gains[i, G_BETA] * integ[i]
            a = 0.0 - gains[i, G_ALPHA] * ed - gains[i, G_BETA] * ge
            y = s / gains[i, G_PHI]
            sw = 1.0 if y > 1.0 else (-1.0 if y < -1.0 else y)
            a += -gains[i, G_U1] * s - gains[i, G_U2] * sw
            acc[i] = a
        t_prev = t
        # tau = M(q) acc + C(q, qd) qd + G(q) by the nominal RNEA, after the nominal kinematics
        # (the same model as the plant's in this scenario, computed apart as fitsmc must)
        # kinematics at q (controller)
        for r in range(3):
            for k in range(3):
                R[0, r, k] = world[W_BASE_ROT + 3 * r + k]
            o[0, r] = world[W_BASE_POS + r]
        for i in range(n):
            th = q[i] + link[i, L_OFFSET]
            ct = np.cos(th)
            st = np.sin(th)
            A00 = ct * link[i, L_ROT + 0] - st * link[i, L_ROT + 3]
            A01 = ct * link[i, L_ROT + 1] - st * link[i, L_ROT + 4]
            A02 = ct * link[i, L_ROT + 2] - st * link[i, L_ROT + 5]
            A10 = st * link[i, L_ROT + 0] + ct * link[i, L_ROT + 3]
            A11 = st * link[i, L_ROT + 1] + ct * link[i, L_ROT + 4]
            A12 = st * link[i, L_ROT + 2] + ct * link[i, L_ROT + 5]
            A20 = link[i, L_ROT + 6]
            A21 = link[i, L_ROT + 7]
            A22 = link[i, L_ROT + 8]
            px = ct * link[i, L_POS] - st * link[i, L_POS + 1]
            py = st * link[i, L_POS] + ct * link[i, L_POS + 1]
            pz = link[i, L_POS + 2] + 0.0
            for r in range(3):
                Rr0 = R[i, r, 0]
                Rr1 = R[i, r, 1]
                Rr2 = R[i, r, 2]
                R[i + 1, r, 0] = Rr0 * A00 + Rr1 * A10 + Rr2 * A20
                R[i + 1, r, 1] = Rr0 * A01 + Rr1 * A11 + Rr2 * A21
                R[i + 1, r, 2] = Rr0 * A02 + Rr1 * A12 + Rr2 * A22
                o[i + 1, r] = o[i, r] + Rr0 * px + Rr1 * py + Rr2 * pz
        for i in range(n):
            for r in range(3):
                c[i, r] = (o[i + 1, r] + R[i + 1, r, 0] * link[i, L_COM] + R[i + 1, r, 1] * link[i, L_COM + 1]
                           + R[i + 1, r, 2] * link[i, L_COM + 2])
            I00 = link[i, L_INERTIA + 0]
            I01 = link[i, L_INERTIA + 1]
            I02 = link[i, L_INERTIA + 2]
            I10 = link[i, L_INERTIA + 3]
            I11 = link[i, L_INERTIA + 4]
            I12 = link[i, L_INERTIA + 5]
            I20 = link[i, L_INERTIA + 6]
            I21 = link[i, L_INERTIA + 7]
            I22 = link[i, L_INERTIA + 8]
            R00 = R[i + 1, 0, 0]
            R01 = R[i + 1, 0, 1]
            R02 = R[i + 1, 0, 2]
            R10 = R[i + 1, 1, 0]
            R11 = R[i + 1, 1, 1]
            R12 = R[i + 1, 1, 2]
            R20 = R[i + 1, 2, 0]
            R21 = R[i + 1, 2, 1]
            R22 = R[i + 1, 2, 2]
            T00 = I00 * R00 + I01 * R01 + I02 * R02
            T10 = I10 * R00 + I11 * R01 + I12 * R02
            T20 = I20 * R00 + I21 * R01 + I22 * R02
            T01 = I00 * R10 + I01 * R11 + I02 * R12
            T11 = I10 * R10 + I11 * R11 + I12 * R12
            T21 = I20 * R10 + I21 * R11 + I22 * R12
            T02 = I00 * R20 + I01 * R21 + I02 * R22
            T12 = I10 * R20 + I11 * R21 + I12 * R22
            T22 = I20 * R20 + I21 * R21 + I22 * R22
            Iw[i, 0, 0] = R00 * T00 + R01 * T10 + R02 * T20
            Iw[i, 0, 1] = R00 * T01 + R01 * T11 + R02 * T21
            Iw[i, 0, 2] = R00 * T02 + R01 * T12 + R02 * T22
            Iw[i, 1, 1] = R10 * T01 + R11 * T11 + R12 * T21
            Iw[i, 1, 2] = R10 * T02 + R11 * T12 + R12 * T22
            Iw[i, 2, 2] = R20 * T02 + R21 * T12 + R22 * T22
            Iw[i, 1, 0] = Iw[i, 0, 1]
            Iw[i, 2, 0] = Iw[i, 0, 2]
            Iw[i, 2, 1] = Iw[i, 1, 2]
        # RNEA with qdd = acc (controller)
        ao0 = -1.0 * world[W_GRAVITY]
        ao1 = -1.0 * world[W_GRAVITY + 1]
        ao2 = -1.0 * world[W_GRAVITY + 2]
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
            qddi = acc[i]
            a0 += z0 * qddi + (w1 * z2 - w2 * z1) * qdi
            a1 += z1 * qddi + (w2 * z0 - w0 * z2) * qdi
            a2 += z2 * qddi + (w0 * z1 - w1 * z0) * qdi
            w0 += z0 * qdi
            w1 += z1 * qdi
            w2 += z2 * qdi
            rx = c[i, 0] - o[i, 0]
            ry = c[i, 1] - o[i, 1]
            rz = c[i, 2] - o[i, 2]
            vx = w1 * rz - w2 * ry
            vy = w2 * rx - w0 * rz
            vz = w0 * ry - w1 * rx
            m = link[i, L_MASS]
            F[i, 0] = m * (ao0 + a1 * rz - a2 * ry + w1 * vz - w2 * vy)
            F[i, 1] = m * (ao1 + a2 * rx - a0 * rz + w2 * vx - w0 * vz)
            F[i, 2] = m * (ao2 + a0 * ry - a1 * rx + w0 * vy - w1 * vx)
            Iw0 = Iw[i, 0, 0] * w0 + Iw[i, 0, 1] * w1 + Iw[i, 0, 2] * w2
            Iw1 = Iw[i, 1, 0] * w0 + Iw[i, 1, 1] * w1 + Iw[i, 1, 2] * w2
            Iw2 = Iw[i, 2, 0] * w0 + Iw[i, 2, 1] * w1 + Iw[i, 2, 2] * w2
            Nm[i, 0] = Iw[i, 0, 0] * a0 + Iw[i, 0, 1] * a1 + Iw[i, 0, 2] * a2 + w1 * Iw2 - w2 * Iw1
            Nm[i, 1] = Iw[i, 1, 0] * a0 + Iw[i, 1, 1] * a1 + Iw[i, 1, 2] * a2 + w2 * Iw0 - w0 * Iw2
            Nm[i, 2] = Iw[i, 2, 0] * a0 + Iw[i, 2, 1] * a1 + Iw[i, 2, 2] * a2 + w0 * Iw1 - w1 * Iw0
            px = o[i + 1, 0] - o[i, 0]
            py = o[i + 1, 1] - o[i, 1]
            pz = o[i + 1, 2] - o[i, 2]
            vx = w1 * pz - w2 * py
            vy = w2 * px - w0 * pz
            vz = w0 * py - w1 * px
            ao0 += a1 * pz - a2 * py + w1 * vz - w2 * vy
            ao1 += a2 * px - a0 * pz + w2 * vx - w0 * vz
            ao2 += a0 * py - a1 * px + w0 * vy - w1 * vx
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
            rx = c[i, 0] - o[i, 0]
            ry = c[i, 1] - o[i, 1]
            rz = c[i, 2] - o[i, 2]
            F0 = F[i, 0]
            F1 = F[i, 1]
            F2 = F[i, 2]
            n0 = Nm[i, 0] + (ry * F2 - rz * F1) + nm0 + (py * f2 - pz * f1)
            n1 = Nm[i, 1] + (rz * F0 - rx * F2) + nm1 + (pz * f0 - px * f2)
            n2 = Nm[i, 2] + (rx * F1 - ry * F0) + nm2 + (px * f1 - py * f0)
            nm0 = n0
            nm1 = n1
            nm2 = n2
            f0 += F0
            f1 += F1
            f2 += F2
            tq = R[i, 0, 2] * n0 + R[i, 1, 2] * n1 + R[i, 2, 2] * n2
            tq += link[i, L_ARMATURE] * acc[i]
            # + T_F_hat (no compensation: 0), the ideal actuator applies the command
            tq += 0.0
            tau[i] = tq
            if not (abs(tq) < 1e15):
                code = FUSED_TORQUE
        if code != FUSED_OK:
            break
        # ---------------------------------------------------------------- plant step (fitsmc.plant)
        for i in range(n):
            zn[i] = z[i]
            tp[i] = 0.0
            sq[i] = 0.0
            sv[i] = 0.0
        sing = False
        # pass -1: free acceleration at the start of the step; passes 1..3: RK4 stages 2..4
        for stage in range(-1, 4):
            if stage != 0:
                first = stage < 0
                for i in range(n):
                    qs_i = q[i] if first else qs[i]
                    # the kinematics at the stage's q
                    th = qs_i + link[i, L_OFFSET]
                    ct = np.cos(th)
                    st = np.sin(th)
                    A00 = ct * link[i, L_ROT + 0] - st * link[i, L_ROT + 3]
                    A01 = ct * link[i, L_ROT + 1] - st * link[i, L_ROT + 4]
                    A02 = ct * link[i, L_ROT + 2] - st * link[i, L_ROT + 5]
                    A10 = st * link[i, L_ROT + 0] + ct * link[i, L_ROT + 3]
                    A11 = st * link[i, L_ROT + 1] + ct * link[i, L_ROT + 4]
                    A12 = st * link[i, L_ROT + 2] + ct * link[i, L_ROT + 5]
                    A20 = link[i, L_ROT + 6]
                    A21 = link[i, L_ROT + 7]
                    A22 = link[i, L_ROT + 8]
                    px = ct * link[i, L_POS] - st * link[i, L_POS + 1]
                    py = st * link[i, L_POS] + ct * link[i, L_POS + 1]
                    pz = link[i, L_POS + 2] + 0.0
                    for r in range(3):
                        Rr0 = R[i, r, 0]
                        Rr1 = R[i, r, 1]
                        Rr2 = R[i, r, 2]
                        R[i + 1, r, 0] = Rr0 * A00 + Rr1 * A10 + Rr2 * A20
                        R[i + 1, r, 1] = Rr0 * A01 + Rr1 * A11 + Rr2 * A21
                        R[i + 1, r, 2] = Rr0 * A02 + Rr1 * A12 + Rr2 * A22
                        o[i + 1, r] = o[i, r] + Rr0 * px + Rr1 * py + Rr2 * pz
                for i in range(n):
                    for r in range(3):
                        c[i, r] = (o[i + 1, r] + R[i + 1, r, 0] * link[i, L_COM]
                                   + R[i + 1, r, 1] * link[i, L_COM + 1] + R[i + 1, r, 2] * link[i, L_COM + 2])
                    I00 = link[i, L_INERTIA + 0]
                    I01 = link[i, L_INERTIA + 1]
                    I02 = link[i, L_INERTIA + 2]
                    I10 = link[i, L_INERTIA + 3]
                    I11 = link[i, L_INERTIA + 4]
                    I12 = link[i, L_INERTIA + 5]
                    I20 = link[i, L_INERTIA + 6]
                    I21 = link[i, L_INERTIA + 7]
                    I22 = link[i, L_INERTIA + 8]
                    R00 = R[i + 1, 0, 0]
                    R01 = R[i + 1, 0, 1]
                    R02 = R[i + 1, 0, 2]
                    R10 = R[i + 1, 1, 0]
                    R11 = R[i + 1, 1, 1]
                    R12 = R[i + 1, 1, 2]
                    R20 = R[i + 1, 2, 0]
                    R21 = R[i + 1, 2, 1]
                    R22 = R[i + 1, 2, 2]
                    T00 = I00 * R00 + I01 * R01 + I02 * R02
                    T10 = I10 * R00 + I11 * R01 + I12 * R02
                    T20 = I20 * R00 + I21 * R01 + I22 * R02
                    T01 = I00 * R10 + I01 * R11 + I02 * R12
                    T11 = I10 * R10 + I11 * R11 + I12 * R12
                    T21 = I20 * R10 + I21 * R11 + I22 * R12
                    T02 = I00 * R20 + I01 * R21 + I02 * R22
                    T12 = I10 * R20 + I11 * R21 + I12 * R22
                    T22 = I20 * R20 + I21 * R21 + I22 * R22
                    Iw[i, 0, 0] = R00 * T00 + R01 * T10 + R02 * T20
                    Iw[i, 0, 1] = R00 * T01 + R01 * T11 + R02 * T21
                    Iw[i, 0, 2] = R00 * T02 + R01 * T12 + R02 * T22
                    Iw[i, 1, 1] = R10 * T01 + R11 * T11 + R12 * T21
                    Iw[i, 1, 2] = R10 * T02 + R11 * T12 + R12 * T22
                    Iw[i, 2, 2] = R20 * T02 + R21 * T12 + R22 * T22
                    Iw[i, 1, 0] = Iw[i, 0, 1]
                    Iw[i, 2, 0] = Iw[i, 0, 2]
                    Iw[i, 2, 1] = Iw[i, 1, 2]
                # M(q) by CRBA, with the rotor inertia on the diagonal
                mc = 0.0
                J00 = 0.0
                J01 = 0.0
                J02 = 0.0
                J11 = 0.0
                J12 = 0.0
                J22 = 0.0
                cc0 = 0.0
                cc1 = 0.0
                cc2 = 0.0
                for i in range(n - 1, -1, -1):
                    mi = link[i, L_MASS]
                    mnew = mc + mi
                    if mnew > 0.0:
                        imn = 1.0 / mnew
                        t0_ = (mc * cc0 + mi * c[i, 0]) * imn
                        t1_ = (mc * cc1 + mi * c[i, 1]) * imn
                        t2_ = (mc * cc2 + mi * c[i, 2]) * imn
                    else:
                        t0_ = c[i, 0]
                        t1_ = c[i, 1]
                        t2_ = c[i, 2]
                    dx = cc0 - t0_
                    dy = cc1 - t1_
                    dz = cc2 - t2_
                    ex = c[i, 0] - t0_
                    ey = c[i, 1] - t1_
                    ez = c[i, 2] - t2_
                    J00 += Iw[i, 0, 0] + mc * (dy * dy + dz * dz) + mi * (ey * ey + ez * ez)
                    J11 += Iw[i, 1, 1] + mc * (dx * dx + dz * dz) + mi * (ex * ex + ez * ez)
                    J22 += Iw[i, 2, 2] + mc * (dx * dx + dy * dy) + mi * (ex * ex + ey * ey)
                    J01 += Iw[i, 0, 1] - mc * dx * dy - mi * ex * ey
                    J02 += Iw[i, 0, 2] - mc * dx * dz - mi * ex * ez
                    J12 += Iw[i, 1, 2] - mc * dy * dz - mi * ey * ez
                    mc = mnew
                    cc0 = t0_
                    cc1 = t1_
                    cc2 = t2_
                    z0 = R[i, 0, 2]
                    z1 = R[i, 1, 2]
                    z2 = R[i, 2, 2]
                    rx = cc0 - o[i, 0]
                    ry = cc1 - o[i, 1]
                    rz = cc2 - o[i, 2]
                    fx = mc * (z1 * rz - z2 * ry)
                    fy = mc * (z2 * rx - z0 * rz)
                    fz = mc * (z0 * ry - z1 * rx)
                    n0 = J00 * z0 + J01 * z1 + J02 * z2
                    n1 = J01 * z0 + J11 * z1 + J12 * z2
                    n2 = J02 * z0 + J12 * z1 + J22 * z2
                    for j in range(i + 1):
                        rr0 = cc0 - o[j, 0]
                        rr1 = cc1 - o[j, 1]
                        rr2 = cc2 - o[j, 2]
                        m0 = n0 + rr1 * fz - rr2 * fy
                        m1 = n1 + rr2 * fx - rr0 * fz
                        m2 = n2 + rr0 * fy - rr1 * fx
                        val = R[j, 0, 2] * m0 + R[j, 1, 2] * m1 + R[j, 2, 2] * m2
                        M[j, i] = val
                        M[i, j] = val
                for i in range(n):
                    M[i, i] += link[i, L_ARMATURE]
                # bias C(q, v) v + G(q) by RNEA with qdd = 0 (its qdd terms are exact zeros)
                ao0 = -1.0 * world[W_GRAVITY]
                ao1 = -1.0 * world[W_GRAVITY + 1]
                ao2 = -1.0 * world[W_GRAVITY + 2]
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
                    qdi = qd[i] if first else vs[i]
                    a0 += (w1 * z2 - w2 * z1) * qdi
                    a1 += (w2 * z0 - w0 * z2) * qdi
                    a2 += (w0 * z1 - w1 * z0) * qdi
                    w0 += z0 * qdi
                    w1 += z1 * qdi
                    w2 += z2 * qdi
                    rx = c[i, 0] - o[i, 0]
                    ry = c[i, 1] - o[i, 1]
                    rz = c[i, 2] - o[i, 2]
                    vx = w1 * rz - w2 * ry
                    vy = w2 * rx - w0 * rz
                    vz = w0 * ry - w1 * rx
                    m = link[i, L_MASS]
                    F[i, 0] = m * (ao0 + a1 * rz - a2 * ry + w1 * vz - w2 * vy)
                    F[i, 1] = m * (ao1 + a2 * rx - a0 * rz + w2 * vx - w0 * vz)
                    F[i, 2] = m * (ao2 + a0 * ry - a1 * rx + w0 * vy - w1 * vx)
                    Iw0 = Iw[i, 0, 0] * w0 + Iw[i, 0, 1] * w1 + Iw[i, 0, 2] * w2
                    Iw1 = Iw[i, 1, 0] * w0 + Iw[i, 1, 1] * w1 + Iw[i, 1, 2] * w2
                    Iw2 = Iw[i, 2, 0] * w0 + Iw[i, 2, 1] * w1 + Iw[i, 2, 2] * w2
                    Nm[i, 0] = Iw[i, 0, 0] * a0 + Iw[i, 0, 1] * a1 + Iw[i, 0, 2] * a2 + w1 * Iw2 - w2 * Iw1
                    Nm[i, 1] = Iw[i, 1, 0] * a0 + Iw[i, 1, 1] * a1 + Iw[i, 1, 2] * a2 + w2 * Iw0 - w0 * Iw2
                    Nm[i, 2] = Iw[i, 2, 0] * a0 + Iw[i, 2, 1] * a1 + Iw[i, 2, 2] * a2 + w0 * Iw1 - w1 * Iw0
                    px = o[i + 1, 0] - o[i, 0]
                    py = o[i + 1, 1] - o[i, 1]
                    pz = o[i + 1, 2] - o[i, 2]
                    vx = w1 * pz - w2 * py
                    vy = w2 * px - w0 * pz
                    vz = w0 * py - w1 * px
                    ao0 += a1 * pz - a2 * py + w1 * vz - w2 * vy
                    ao1 += a2 * px - a0 * pz + w2 * vx - w0 * vz
                    ao2 += a0 * py - a1 * px + w0 * vy - w1 * vx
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
                    rx = c[i, 0] - o[i, 0]
                    ry = c[i, 1] - o[i, 1]
                    rz = c[i, 2] - o[i, 2]
                    F0 = F[i, 0]
                    F1 = F[i, 1]
                    F2 = F[i, 2]
                    n0 = Nm[i, 0] + (ry * F2 - rz * F1) + nm0 + (py * f2 - pz * f1)
                    n1 = Nm[i, 1] + (rz * F0 - rx * F2) + nm1 + (pz * f0 - px * f2)
                    n2 = Nm[i, 2] + (rx * F1 - ry * F0) + nm2 + (px * f1 - py * f0)
                    nm0 = n0
                    nm1 = n1
                    nm2 = n2
                    f0 += F0
                    f1 += F1
                    f2 += F2
                    # applied torque minus the held friction (pass -1: none) minus the bias
                    hb[i] = (tau[i] - tp[i] + 0.0) - (R[i, 0, 2] * n0 + R[i, 1, 2] * n1 + R[i, 2, 2] * n2)
                # M = L D L^T (fitsmc.arm.dynamics.ldl_solve: u_ij = l_ij d_j below the diagonal, 1 / d_j
                # on it) and the acceleration L^-T D^-1 L^-1 hb
                for j in range(n):
                    s = M[j, j]
                    for k in range(j):
                        s -= (L[j, k] * L[k, k]) * L[j, k]
                    if not (s >= LDL_MIN_PIVOT):
                        sing = True
                        break
                    L[j, j] = 1.0 / s
                    for i in range(j + 1, n):
                        s = M[i, j]
                        for k in range(j):
                            s -= (L[i, k] * L[k, k]) * L[j, k]
                        L[i, j] = s
                if sing:
                    break
                for i in range(n):
                    s = hb[i]
                    for k in range(i):
                        s -= L[i, k] * kv[k]
                    kv[i] = s * L[i, i]
                for i in range(n - 1, -1, -1):
                    s = 0.0
                    for k in range(i + 1, n):
                        s += L[k, i] * kv[k]
                    kv[i] -= s * L[i, i]
                if first:
                    # keep M(q0), its factor, tau - C qd0 - G and the free acceleration
                    for i in range(n):
                        afree[i] = kv[i]
                        h0[i] = hb[i]
                        v[i] = qd[i]
                        for j in range(n):
                            M0[i, j] = M[i, j]
                    # LuGre held over the step at v = qd0 (fitsmc.friction.lugre_held)
                    for i in range(n):
                        vi = v[i]
                        z0_ = z[i]
                        s0 = fric[i, F_S0]
                        s1 = fric[i, F_S1]
                        kx = fric[i, F_K]
                        dg = fric[i, F_TS] - fric[i, F_TC]
                        # the velocity terms the last corrector left (friction.lugre_held_cached)
                        if vi == cv[i]:
                            xk = cxk[i]
                            ex_ = cex[i]
                            ig = cig[i]
                            al = cal[i]
                            phi1 = cp1[i]
                            phi2 = cp2[i]
                            d1 = cd1[i]
                            d2 = cd2[i]
                        else:
                            av = abs(vi)
                            xs = av / fric[i, F_WS]
                            if kx == 1.0:
                                xk = xs
                            elif kx == 2.0:
                                xk = xs * xs
                            else:
                                xk = xs ** kx
                            ex_ = np.exp(-xk)
                            g = fric[i, F_TC] + dg * ex_
                            ig = 1.0 / g
                            al = s0 * av * ig
                            x = al * dt
                            if x < 1e-2:
                                phi1 = 1.0 - x * (1.0 / 2 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x / 720.0))))
                                phi2 = 0.5 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x * (1.0 / 720 - x / 5040.0))))
                                d1 = -0.5 + x * (1.0 / 3 - x * (1.0 / 8 - x * (1.0 / 30 - x * (1.0 / 144 - x / 840.0))))
                                d2 = -1.0 / 6 + x * (1.0 / 12 - x * (1.0 / 40 - x * (1.0 / 180 - x * (1.0 / 1008 - x / 6720.0))))
                            else:
                                em = -np.expm1(-x)
                                ix = 1.0 / x
                                phi1 = em * ix
                                phi2 = (x - em) * ix * ix
                                d1 = (1.0 - em - phi1) * ix
                                d2 = (phi1 - 2.0 * phi2) * ix
                        rr = vi - al * z0_
                        zn[i] = z0_ + rr * dt * phi1
                        tf[i] = s0 * (z0_ + rr * dt * phi2) + s1 * (rr * phi1) + fric[i, F_S2] * vi
                        if vi == 0.0:
                            da = 0.0
                        else:
                            da = s0 * ig * (1.0 + dg * kx * xk * ex_ * ig)
                            if vi < 0.0:
                                da = -da
                        S = s0 * dt * phi2 + s1 * phi1
                        dd = (1.0 - da * z0_) * S + rr * dt * da * (s0 * dt * d2 + s1 * d1) + fric[i, F_S2]
                        dtdv[i] = dd if dd > 0.0 else 0.0
                    # predictor: (M0 + h T') dv = h (tau - C qd - G - T(qd0))
                    for i in range(n):
                        rhs[i] = dt * (h0[i] - tf[i])
                    for i in range(n):
                        for j in range(n):
                            M[i, j] = M0[i, j]
                        M[i, i] += dt * dtdv[i]
                    for j in range(n):
                        s = M[j, j]
                        for k in range(j):
                            s -= (LA[j, k] * LA[k, k]) * LA[j, k]
                        if not (s >= LDL_MIN_PIVOT):
                            sing = True
                            break
                        LA[j, j] = 1.0 / s
                        for i in range(j + 1, n):
                            s = M[i, j]
                            for k in range(j):
                                s -= (LA[i, k] * LA[k, k]) * LA[j, k]
                            LA[i, j] = s
                    if sing:
                        break
                    for i in range(n):
                        s = rhs[i]
                        for k in range(i):
                            s -= LA[i, k] * res[k]
                        res[i] = s * LA[i, i]
                    for i in range(n - 1, -1, -1):
                        s = 0.0
                        for k in range(i + 1, n):
                            s += LA[k, i] * res[k]
                        res[i] -= s * LA[i, i]
                    for i in range(n):
                        v[i] += res[i]
                        tp[i] = tf[i] + dtdv[i] * res[i]
                    # RK4's first stage: the free acceleration less M0^-1 times the predicted
                    # friction (L is still M0's factor)
                    for i in range(n):
                        s = tp[i]
                        for k in range(i):
                            s -= L[i, k] * kv[k]
                        kv[i] = s * L[i, i]
                    for i in range(n - 1, -1, -1):
                        s = 0.0
                        for k in range(i + 1, n):
                            s += L[k, i] * kv[k]
                        kv[i] -= s * L[i, i]
                    for i in range(n):
                        kv[i] = afree[i] - kv[i]
                        qs[i] = q[i]
                        vs[i] = qd[i]
                    continue
            # classical RK4 (weights 1, 2, 2, 1; offsets 0, h/2, h/2, h)
            wgt = 1.0 if (stage == 0 or stage == 3) else 2.0
            cst = 0.5 * dt if stage < 2 else dt
            for i in range(n):
                sq[i] += wgt * vs[i]
                sv[i] += wgt * kv[i]
                nq = q[i] + cst * vs[i]
                vs[i] = qd[i] + cst * kv[i]
                qs[i] = nq
        if sing:
            code = FUSED_SINGULAR
        else:
            for i in range(n):
                qn[i] = q[i] + dt / 6.0 * sq[i]
                vn[i] = qd[i] + dt / 6.0 * sv[i]
            # corrector: M0 (v - v_rk4) + h (T(v) - T_pred) = 0, first with the predictor's factor
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += M0[i, j] * (v[j] - vn[j])
                tmp[i] = -s
            for i in range(n):
                s = tmp[i]
                for k in range(i):
                    s -= LA[i, k] * res[k]
                res[i] = s * LA[i, i]
            for i in range(n - 1, -1, -1):
                s = 0.0
                for k in range(i + 1, n):
                    s += LA[k, i] * res[k]
                res[i] -= s * LA[i, i]
            for i in range(n):
                v[i] += res[i]
            for it in range(7):
                for i in range(n):
                    vi = v[i]
                    z0_ = z[i]
                    s0 = fric[i, F_S0]
                    s1 = fric[i, F_S1]
                    kx = fric[i, F_K]
                    dg = fric[i, F_TS] - fric[i, F_TC]
                    # every evaluation keeps its velocity terms for the next step's predictor
                    av = abs(vi)
                    xs = av / fric[i, F_WS]
                    if kx == 1.0:
                        xk = xs
                    elif kx == 2.0:
                        xk = xs * xs
                    else:
                        xk = xs ** kx
                    ex_ = np.exp(-xk)
                    g = fric[i, F_TC] + dg * ex_
                    ig = 1.0 / g
                    al = s0 * av * ig
                    x = al * dt
                    if x < 1e-2:
                        phi1 = 1.0 - x * (1.0 / 2 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x / 720.0))))
                        phi2 = 0.5 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x * (1.0 / 720 - x / 5040.0))))
                        d1 = -0.5 + x * (1.0 / 3 - x * (1.0 / 8 - x * (1.0 / 30 - x * (1.0 / 144 - x / 840.0))))
                        d2 = -1.0 / 6 + x * (1.0 / 12 - x * (1.0 / 40 - x * (1.0 / 180 - x * (1.0 / 1008 - x / 6720.0))))
                    else:
                        em = -np.expm1(-x)
                        ix = 1.0 / x
                        phi1 = em * ix
                        phi2 = (x - em) * ix * ix
                        d1 = (1.0 - em - phi1) * ix
                        d2 = (phi1 - 2.0 * phi2) * ix
                    cv[i] = vi
                    cxk[i] = xk
                    cex[i] = ex_
                    cig[i] = ig
                    cal[i] = al
                    cp1[i] = phi1
                    cp2[i] = phi2
                    cd1[i] = d1
                    cd2[i] = d2
                    rr = vi - al * z0_
                    zn[i] = z0_ + rr * dt * phi1
                    tf[i] = s0 * (z0_ + rr * dt * phi2) + s1 * (rr * phi1) + fric[i, F_S2] * vi
                    if vi == 0.0:
                        da = 0.0
                    else:
                        da = s0 * ig * (1.0 + dg * kx * xk * ex_ * ig)
                        if vi < 0.0:
                            da = -da
                    S = s0 * dt * phi2 + s1 * phi1
                    dd = (1.0 - da * z0_) * S + rr * dt * da * (s0 * dt * d2 + s1 * d1) + fric[i, F_S2]
                    dtdv[i] = dd if dd > 0.0 else 0.0
                # residual -(M0 (v - v_rk4) + h (T(v) - T_pred)) and its step with the current factor
                for i in range(n):
                    s = dt * (tf[i] - tp[i])
                    for j in range(n):
                        s += M0[i, j] * (v[j] - vn[j])
                    tmp[i] = -s
                for i in range(n):
                    s = tmp[i]
                    for k in range(i):
                        s -= LA[i, k] * res[k]
                    res[i] = s * LA[i, i]
                for i in range(n - 1, -1, -1):
                    s = 0.0
                    for k in range(i + 1, n):
                        s += LA[k, i] * res[k]
                    res[i] -= s * LA[i, i]
                done = True
                for i in range(n):
                    if not (abs(res[i]) <= 1e-8 * abs(v[i]) + 1e-9):
                        done = False
                if done or it == 6:
                    break
                # Newton with the slope at this v: refactor M0 + h diag(T')
                for i in range(n):
                    for j in range(n):
                        M[i, j] = M0[i, j]
                    M[i, i] += dt * dtdv[i]
                for j in range(n):
                    s = M[j, j]
                    for k in range(j):
                        s -= (LA[j, k] * LA[k, k]) * LA[j, k]
                    if not (s >= LDL_MIN_PIVOT):
                        sing = True
                        break
                    LA[j, j] = 1.0 / s
                    for i in range(j + 1, n):
                        s = M[i, j]
                        for k in range(j):
                            s -= (LA[i, k] * LA[k, k]) * LA[j, k]
                        LA[i, j] = s
                if sing:
                    break
                for i in range(n):
                    s = tmp[i]
                    for k in range(i):
                        s -= LA[i, k] * res[k]
                    res[i] = s * LA[i, i]
                for i in range(n - 1, -1, -1):
                    s = 0.0
                    for k in range(i + 1, n):
                        s += LA[k, i] * res[k]
                    res[i] -= s * LA[i, i]
                for i in range(n):
                    v[i] += res[i]
            if sing:
                code = FUSED_SINGULAR
            else:
                for i in range(n):
                    qn[i] += 0.5 * dt * (v[i] - vn[i])
                    vn[i] = v[i]
        # log the state at the start of this step with the torque held over it
        if step % log_every == 0 and k_log < n_log_max:
            log_t[k_log] = t
            for i in range(n):
                log_x[k_log, X_Q, i] = q[i]
                log_x[k_log, X_QD, i] = qd[i]
                log_x[k_log, X_Z, i] = z[i]
                log_x[k_log, X_TAU, i] = tau[i]
            k_log += 1
        if code != FUSED_OK:
            break
        bad = False
        for i in range(n):
            q[i] = qn[i]
            qd[i] = vn[i]
            z[i] = zn[i]
            if not (abs(q[i]) <= 1e10 and abs(qd[i]) <= 1e10 and abs(z[i]) <= 1e10):
                bad = True
        if bad:
            code = FUSED_DIVERGED
            step += 1
            break
    status[0] = code
    status[1] = step
    status[2] = k_log
    return code


# ------------------------------------------------------------------------------ Python side

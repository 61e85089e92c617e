"""The Coriolis/centrifugal matrix ``C(q, qd)`` of a serial chain (paper Eq. 1, Property IV /
Eq. 5) and its 3-vector cross product: the kernels of :mod:`fitsmc.arm.dynamics` that are
off the simulation's hot path (the controllers and the plant use the RNEA's ``C(q, qd) qd``).

Changes here when the Coriolis matrix's factorisation changes; it reads the frames, COMs and
world inertias that :func:`fitsmc.arm.dynamics.forward_kinematics` wrote into ``work`` and
imports nothing from the dynamics kernels (they re-export it as ``dynamics.coriolis_matrix``).

Paper symbols: r_2 -> ``qd``, C_F(r, r_dot) -> ``C``.
"""

from __future__ import annotations

from .._jit import kernel


# ----------------------------------------------------------------------------- 3-vector helpers
@kernel(refcount=False)
def _cross(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


# ----------------------------------------------------------------------------- Coriolis matrix
@kernel(refcount=False)
def coriolis_matrix(model, work, qd, C, Jv, Jw, Jvd, Jwd, vo):
    """Coriolis/centrifugal matrix ``C(q, qd)`` with ``dM/dt = C + C^T`` (Property IV, Eq. 5).

    Jacobian factorisation ``C = sum_i m_i Jv_i^T dJv_i + Jw_i^T (I_i dJw_i + [w_i]x I_i Jw_i)``;
    then ``C qd`` equals the RNEA bias without gravity and ``dM/dt - 2C`` is skew-symmetric.
    Needs :func:`fitsmc.arm.dynamics.forward_kinematics` first; ``Jv, Jw, Jvd, Jwd`` are (3, n)
    and ``vo`` (n+1, 3) scratch.  Not on the hot path (the controllers use
    :func:`fitsmc.arm.dynamics.rnea`).
    """
    n = model.mass.shape[0]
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
        rev = model.jtype[i] == 0.0
        sl = 0.0 if rev else qd[i]
        for r in range(3):
            work.om[i, r] = w[r] + (R[i, r, 2] * qd[i] if rev else 0.0)
        for r in range(3):
            w[r] = work.om[i, r]
        p0 = o[i + 1, 0] - o[i, 0]
        p1 = o[i + 1, 1] - o[i, 1]
        p2 = o[i + 1, 2] - o[i, 2]
        # vo[i] is the velocity of the point o_i fixed in link i-1; link i's point there moves
        # with vo[i] + z_i qd_i when joint i is prismatic
        vo[i + 1, 0] = vo[i, 0] + R[i, 0, 2] * sl + w[1] * p2 - w[2] * p1
        vo[i + 1, 1] = vo[i, 1] + R[i, 1, 2] * sl + w[2] * p0 - w[0] * p2
        vo[i + 1, 2] = vo[i, 2] + R[i, 2, 2] * sl + w[0] * p1 - w[1] * p0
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
        sl = 0.0 if model.jtype[i] == 0.0 else qd[i]
        for r in range(3):
            vc[r] += vo[i, r] + R[i, r, 2] * sl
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
            if model.jtype[j] != 0.0:
                # prismatic: Jv = z_j, dJv = dz_j, no angular part
                for r in range(3):
                    Jv[r, j] = zj[r]
                    Jvd[r, j] = zdj[r]
                continue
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

"""NumPy mass matrices of the serial chain for many poses at once (paper Eq. 1, Property I).

:func:`mass_matrices` is the composite-rigid-body algorithm of :func:`fitsmc.arm.dynamics.crba`
after :func:`~fitsmc.arm.dynamics.forward_kinematics`, written over a leading pose axis: the same
products in the same order on every element, so each matrix equals the kernel's to rounding
(tests/test_numpy_dynamics.py: 1e-14 relative; the two differ at most where NumPy's and libm's
``cos``/``sin`` round differently).

Why it exists: the plant's step checks (:func:`fitsmc.plant.max_step`, :func:`~fitsmc.plant.stop_step`)
need ``M`` at a handful of poses before every run.  Computing them with the compiled kernel made
the first run on an empty cache compile the forward dynamics once more as a Python entry point
(with the unboxing of the model and scratch tuples); NumPy needs no compilation, and one pass over
all poses costs about the same as the kernel calls did.
"""

from __future__ import annotations

import numpy as np

from .chain import ArmModel


def mass_matrices(model: ArmModel, q, include_actuator: bool = True) -> np.ndarray:
    """``M(q)`` [kg m^2 or kg] for every row of ``q`` (P, n): an array (P, n, n).

    Parameters
    ----------
    model : ArmModel
        The chain (read only).
    q : array (P, n) or (n,)
        Joint positions [rad or m], one pose per row.
    include_actuator : bool
        Add the reflected rotor inertia ``model.armature`` to the diagonal, as the plant does.
    """
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    n = model.mass.shape[0]
    if q.shape[1] != n:
        raise ValueError(f"q must have {n} columns (one per joint), got shape {q.shape}")
    P = q.shape[0]
    R, o = _frames(model, q)
    c, Iw = _com_inertia(model, R, o)
    M = np.zeros((P, n, n))
    # composite body of links i..n-1: mass, COM, inertia about its COM (upper triangle)
    mc = np.zeros(P)
    cc = np.zeros((P, 3))
    I00, I01, I02, I11, I12, I22 = (np.zeros(P) for _ in range(6))
    for i in range(n - 1, -1, -1):
        # merge link i (parallel-axis theorem about the new COM)
        mi = model.mass[i]
        mn = mc + mi
        ci = c[:, i]
        with np.errstate(invalid="ignore", divide="ignore"):
            merged = (mc[:, None] * cc + mi * ci) * (1.0 / mn)[:, None]
        tmp = np.where((mn > 0.0)[:, None], merged, ci)
        dx, dy, dz = (cc - tmp).T
        ex, ey, ez = (ci - tmp).T
        W = Iw[:, i]
        I00 = I00 + (W[:, 0, 0] + mc * (dy * dy + dz * dz) + mi * (ey * ey + ez * ez))
        I11 = I11 + (W[:, 1, 1] + mc * (dx * dx + dz * dz) + mi * (ex * ex + ez * ez))
        I22 = I22 + (W[:, 2, 2] + mc * (dx * dx + dy * dy) + mi * (ex * ex + ey * ey))
        I01 = I01 + (W[:, 0, 1] - mc * dx * dy - mi * ex * ey)
        I02 = I02 + (W[:, 0, 2] - mc * dx * dz - mi * ex * ez)
        I12 = I12 + (W[:, 1, 2] - mc * dy * dz - mi * ey * ez)
        mc = mn
        cc = tmp
        # unit acceleration of joint i: revolute, force mc z x (cc - o_i) and moment Ic z about
        # cc; prismatic, force mc z and no moment
        z0, z1, z2 = R[:, i, 0, 2], R[:, i, 1, 2], R[:, i, 2, 2]
        if model.jtype[i] == 0.0:
            rx, ry, rz = (cc - o[:, i]).T
            f0 = mc * (z1 * rz - z2 * ry)
            f1 = mc * (z2 * rx - z0 * rz)
            f2 = mc * (z0 * ry - z1 * rx)
            n0 = I00 * z0 + I01 * z1 + I02 * z2
            n1 = I01 * z0 + I11 * z1 + I12 * z2
            n2 = I02 * z0 + I12 * z1 + I22 * z2
        else:
            f0, f1, f2 = mc * z0, mc * z1, mc * z2
            n0 = n1 = n2 = np.zeros(P)
        # column i for every j <= i at once: revolute j, the moment about o_j projected on axis
        # j; prismatic j, the force along axis j
        zj = R[:, :i + 1, :, 2]                      # (P, i+1, 3) joint axes
        rr = cc[:, None, :] - o[:, :i + 1]
        m0 = n0[:, None] + rr[..., 1] * f2[:, None] - rr[..., 2] * f1[:, None]
        m1 = n1[:, None] + rr[..., 2] * f0[:, None] - rr[..., 0] * f2[:, None]
        m2 = n2[:, None] + rr[..., 0] * f1[:, None] - rr[..., 1] * f0[:, None]
        rev = zj[..., 0] * m0 + zj[..., 1] * m1 + zj[..., 2] * m2
        pri = zj[..., 0] * f0[:, None] + zj[..., 1] * f1[:, None] + zj[..., 2] * f2[:, None]
        val = np.where(model.jtype[:i + 1] == 0.0, rev, pri)
        M[:, :i + 1, i] = val
        M[:, i, :i + 1] = val
    if include_actuator:
        idx = np.arange(n)
        M[:, idx, idx] += model.armature
    return M[0] if single else M


def _frames(model: ArmModel, q):
    """Frame rotations (P, n+1, 3, 3) and origins (P, n+1, 3): ``T_{i+1} = T_i J_i(q_i + offset_i)
    [rot_i | pos_i]`` as in :func:`fitsmc.arm.dynamics.forward_kinematics`, term by term."""
    P, n = q.shape
    R = np.zeros((P, n + 1, 3, 3))
    o = np.zeros((P, n + 1, 3))
    R[:, 0] = model.base_rot
    o[:, 0] = model.base_pos
    for i in range(n):
        th = q[:, i] + model.offset[i]
        if model.jtype[i] == 0.0:
            ct, st, sl = np.cos(th), np.sin(th), 0.0
        else:
            ct, st, sl = np.ones(P), np.zeros(P), th
        G = model.rot[i]
        g = model.pos[i]
        A00 = ct * G[0, 0] - st * G[1, 0]
        A01 = ct * G[0, 1] - st * G[1, 1]
        A02 = ct * G[0, 2] - st * G[1, 2]
        A10 = st * G[0, 0] + ct * G[1, 0]
        A11 = st * G[0, 1] + ct * G[1, 1]
        A12 = st * G[0, 2] + ct * G[1, 2]
        A20, A21, A22 = G[2, 0], G[2, 1], G[2, 2]
        px = ct * g[0] - st * g[1]
        py = st * g[0] + ct * g[1]
        pz = g[2] + sl
        # all three rows r at once: (P, 3) columns of R_i times the (P,) entries of J rot_i
        Rr0, Rr1, Rr2 = R[:, i, :, 0], R[:, i, :, 1], R[:, i, :, 2]
        A00, A01, A02, A10, A11, A12, px, py = (x[:, None] for x in (A00, A01, A02, A10, A11, A12, px, py))
        pz = np.asarray(pz)[..., None] if np.ndim(pz) else pz
        R[:, i + 1, :, 0] = Rr0 * A00 + Rr1 * A10 + Rr2 * A20
        R[:, i + 1, :, 1] = Rr0 * A01 + Rr1 * A11 + Rr2 * A21
        R[:, i + 1, :, 2] = Rr0 * A02 + Rr1 * A12 + Rr2 * A22
        o[:, i + 1] = o[:, i] + Rr0 * px + Rr1 * py + Rr2 * pz
    return R, o


def _com_inertia(model: ArmModel, R, o):
    """Link COMs (P, n, 3) and inertias about them (P, n, 3, 3) in the base frame, ``Iw = R I R^T``
    written as the kernel writes it (``T = I R^T``, then the upper triangle of ``R T``), for all
    links at once."""
    Ri = R[:, 1:]                      # (P, n, 3, 3): the frame each link's COM and inertia live in
    cm = model.com                     # (n, 3)
    I = model.inertia                  # (n, 3, 3)
    c = np.empty(Ri.shape[:3])
    for r in range(3):
        c[:, :, r] = o[:, 1:, r] + Ri[:, :, r, 0] * cm[:, 0] + Ri[:, :, r, 1] * cm[:, 1] + Ri[:, :, r, 2] * cm[:, 2]
    # T[a][b] = sum_k I[a, k] R[b, k]
    T = [[I[:, a, 0] * Ri[:, :, b, 0] + I[:, a, 1] * Ri[:, :, b, 1] + I[:, a, 2] * Ri[:, :, b, 2] for b in range(3)]
         for a in range(3)]
    Iw = np.empty(Ri.shape)
    for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        Iw[:, :, a, b] = Ri[:, :, a, 0] * T[0][b] + Ri[:, :, a, 1] * T[1][b] + Ri[:, :, a, 2] * T[2][b]
        Iw[:, :, b, a] = Iw[:, :, a, b]
    return c, Iw

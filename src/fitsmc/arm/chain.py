"""Data of the dynamics kernels: the general serial chain (:class:`ArmModel`), its scratch
(:class:`ArmWork`) and the flat packing the blocks carry (paper Eq. 1's M, C, G of any chain).

The chain (Craig's "distal" convention, of which standard DH is one instance)
------------------------------------------------------------------------------
Frame ``i`` (0-based, ``i = 0..n``) has origin ``o[i]`` and rotation ``R[i]`` in the base frame.
Frame 0 is the base transform ``(base_rot, base_pos)``; joint ``i`` moves along or about the
local ``z`` axis of frame ``i`` through ``o[i]``, then a fixed transform ``(rot[i], pos[i])``
carries frame ``i+1``::

    T_{i+1} = T_i  J_i(q_i + offset_i)  [rot_i | pos_i]
    J_i = Rz(.)  (revolute, jtype 0)   or   Tz(.)  (prismatic, jtype 1)

Link ``i`` (moved by joint ``i``) has mass ``m_i``, centre of mass ``com_i`` and inertia ``I_i``
about that centre, expressed in frame ``i+1``.  A standard DH row ``[a, alpha, d, offset]``
(``A_i = Rz(q + offset) Tz(d) Tx(a) Rx(alpha)``) is ``rot_i = Rx(alpha)``, ``pos_i = (a, 0,
d)`` with an identity base (:func:`dh_transforms`); a URDF joint with any axis is brought to
this form by rotating its joint frame so that the axis is ``z`` (:mod:`fitsmc.arm.urdf_import`).
All quantities are SI: m, kg, kg m^2, rad, rad/s, N m (N for prismatic joints).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import kernel
from .._view import pin_shapes, view2, view3

REVOLUTE = 0.0
PRISMATIC = 1.0


class ArmModel(NamedTuple):
    """Packed, immutable chain parameters handed to kernels (all float64).

    Attributes
    ----------
    jtype : (n,)
        0 = revolute about z of frame i, 1 = prismatic along it.
    offset : (n,)
        Joint-coordinate offset [rad or m] (DH ``offset``).
    rot, pos : (n, 3, 3), (n, 3)
        Fixed transform from the moved joint frame to frame ``i+1``.
    base_rot, base_pos : (3, 3), (3,)
        Frame 0 in the base (world) frame.
    mass, com, inertia : (n,), (n, 3), (n, 3, 3)
        Link masses [kg], COM in frame i+1 [m], inertia about the COM in frame i+1 [kg m^2].
    armature : (n,)
        Reflected actuator (rotor) inertia on the joint side [kg m^2]; added to M's diagonal.
    gravity : (3,)
        Gravity acceleration in the base frame [m/s^2], e.g. ``(0, 0, -9.81)``.
    """

    jtype: np.ndarray
    offset: np.ndarray
    rot: np.ndarray
    pos: np.ndarray
    base_rot: np.ndarray
    base_pos: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray


def dh_transforms(dh) -> tuple[np.ndarray, np.ndarray]:
    """``(rot, pos)`` of standard DH rows ``[a, alpha, d, offset]``: ``Rx(alpha)``, ``(a, 0, d)``.

    ``cos``/``sin`` are taken over the whole column (as the DH kernels always did), so the
    ED-7220C's frames are bit-for-bit those of the former DH-only kernels."""
    dh = np.asarray(dh, dtype=np.float64)
    n = dh.shape[0]
    ca, sa = np.cos(dh[:, 1]), np.sin(dh[:, 1])
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1] = ca
    rot[:, 1, 2] = -sa
    rot[:, 2, 1] = sa
    rot[:, 2, 2] = ca
    pos = np.zeros((n, 3))
    pos[:, 0] = dh[:, 0]
    pos[:, 2] = dh[:, 2]
    return rot, pos


def make_model(jtype, offset, rot, pos, base_rot, base_pos, mass, com, inertia, armature, gravity,
               readonly: bool = True) -> ArmModel:
    """An :class:`ArmModel` from its arrays (float64, C-contiguous, read-only by default)."""
    def arr(a):
        a = np.ascontiguousarray(np.array(a, dtype=np.float64))
        if readonly:
            a.setflags(write=False)
        return a

    return ArmModel(arr(jtype), arr(offset), arr(rot), arr(pos), arr(base_rot), arr(base_pos), arr(mass),
                    arr(com), arr(inertia), arr(armature), arr(gravity))


def make_dh_model(dh, mass, com, inertia, armature, gravity, readonly: bool = True) -> ArmModel:
    """The :class:`ArmModel` of an all-revolute standard-DH arm (identity base)."""
    dh = np.asarray(dh, dtype=np.float64)
    n = dh.shape[0]
    rot, pos = dh_transforms(dh)
    return make_model(np.zeros(n), dh[:, 3], rot, pos, np.eye(3), np.zeros(3), mass, com, inertia, armature,
                      gravity, readonly)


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
    L: np.ndarray      # (n, n) L D L^T factor scratch (1 / d_j on the diagonal, see dynamics.ldl_solve)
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


# ----------------------------------------------------------------------------- flat packing
# Blocks receive their parameters as one flat float64 array (see fitsmc.blocks); a controller's
# nominal model travels inside it in this layout:
#   [n, jtype (n), offset (n), rot (9n), pos (3n), base_rot (9), base_pos (3),
#    mass (n), com (3n), inertia (9n), armature (n), gravity (3)]
def pack_model(model: ArmModel) -> np.ndarray:
    """Flatten an :class:`ArmModel` into the layout read by :func:`unpack_model`."""
    n = model.mass.shape[0]
    return np.concatenate([
        [float(n)], model.jtype, model.offset, model.rot.ravel(), model.pos.ravel(), model.base_rot.ravel(),
        model.base_pos, model.mass, model.com.ravel(), model.inertia.ravel(), model.armature, model.gravity,
    ]).astype(np.float64)


def packed_model_size(n: int) -> int:
    """Length of :func:`pack_model`'s output for ``n`` joints."""
    return 1 + n + n + 9 * n + 3 * n + 9 + 3 + n + 3 * n + 9 * n + n + 3


@kernel(inline="always")
def unpack_model(p, off):
    """Views of a packed model starting at ``p[off]``; returns ``(ArmModel, next_offset)``."""
    n = int(p[off])
    o = off + 1
    jtype = p[o:o + n]
    o += n
    offset = p[o:o + n]
    o += n
    rot = view3(p, o, n, 3, 3)
    o += 9 * n
    pos = view2(p, o, n, 3)
    o += 3 * n
    base_rot = view2(p, o, 3, 3)
    o += 9
    base_pos = p[o:o + 3]
    o += 3
    mass = p[o:o + n]
    o += n
    com = view2(p, o, n, 3)
    o += 3 * n
    inertia = view3(p, o, n, 3, 3)
    o += 9 * n
    armature = p[o:o + n]
    o += n
    gravity = p[o:o + 3]
    o += 3
    return ArmModel(jtype, offset, rot, pos, base_rot, base_pos, mass, com, inertia, armature, gravity), o


@kernel(inline="always")
def model_shapes(n):
    """The shapes of an ``n``-joint :class:`ArmModel`'s fields, in order (for
    :func:`fitsmc._view.pin_shapes`)."""
    return ((n,), (n,), (n, 3, 3), (n, 3), (3, 3), (3,), (n,), (n, 3), (n, 3, 3), (n,), (3,))


@kernel(inline="always")
def nominal_model(p, n):
    """The packed model ``p`` (:func:`pack_model`) as an :class:`ArmModel` with its joint axis
    pinned to ``n`` (:func:`fitsmc._view.pin_shapes`: where ``n`` is a compile-time constant, as in
    a block step compiled for one joint count, LLVM knows every loop bound and stride of the
    dynamics over it); returns ``(model, ok)``, ``ok`` False when the model has another number of
    joints (then the model must not be used)."""
    arm, _ = unpack_model(p, 0)
    arm, bad = pin_shapes(arm, model_shapes(n))
    return arm, not bad


def work_size(n: int) -> int:
    """Length of the flat scratch buffer :func:`work_from_buffer` carves an ArmWork from."""
    return 9 * (n + 1) + 3 * (n + 1) + 3 * n + 9 * n + 4 * 3 * n + 2 * n * n + n + 24


@kernel(inline="always")
def work_from_buffer(b, off, n):
    """An :class:`ArmWork` of views into the flat buffer ``b`` from ``off``; returns (work, next)."""
    o = off
    R = view3(b, o, n + 1, 3, 3)
    o += 9 * (n + 1)
    og = view2(b, o, n + 1, 3)
    o += 3 * (n + 1)
    c = view2(b, o, n, 3)
    o += 3 * n
    Iw = view3(b, o, n, 3, 3)
    o += 9 * n
    om = view2(b, o, n, 3)
    o += 3 * n
    al = view2(b, o, n, 3)
    o += 3 * n
    F = view2(b, o, n, 3)
    o += 3 * n
    N = view2(b, o, n, 3)
    o += 3 * n
    M = view2(b, o, n, n)
    o += n * n
    L = view2(b, o, n, n)
    o += n * n
    h = b[o:o + n]
    o += n
    v3 = view2(b, o, 8, 3)
    o += 24
    return ArmWork(R, og, c, Iw, om, al, F, N, M, L, h, v3), o

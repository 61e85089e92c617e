"""URDF export of an :class:`~fitsmc.arm.model.Arm` (any chain; loads in Pinocchio, MuJoCo and
:func:`fitsmc.arm.from_urdf`, which gives the same dynamics back to round-off).

Joint ``i`` of the chain (:mod:`fitsmc.arm.chain`) becomes a URDF joint about (along) the local z
axis whose ``<origin>`` is ``J_i(offset_i)`` (after the base transform for joint 0), moving a
massless ``<name>_rotor`` link; a fixed joint ``<name>_dh`` carries the fixed transform into
the link's own frame ``i+1``, where its inertial block lives.  Reflected actuator inertia
(``arm.armature``) is *excluded*: URDF has no standard rotor-inertia tag, so the URDF
reproduces ``arm.mass_matrix(q, include_actuator=False)``; add ``diag(arm.armature)``
(Pinocchio: ``model.armature``, MuJoCo: joint ``armature``) to compare with the full model.
Gravity is not part of URDF; both tools default to (0, 0, -9.81) m/s^2, as the presets do.

Visual geometry (for viewers and MuJoCo's renderer; it has no say in the dynamics): each link
is a cylinder from its joint to the next joint (radius from the link's size, see
:func:`link_radius`), each joint a short cylinder along its axis, and a link whose joints
coincide (a wrist) a sphere at its centre of mass.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np

#: visual radius bounds [m] and the radius per metre of link length
MIN_RADIUS = 0.01
MAX_RADIUS = 0.08
RADIUS_PER_LENGTH = 0.12
#: placeholder <limit effort velocity> of a joint without limits (URDF requires both)
EFFORT_NONE = 1e6
VELOCITY_NONE = 1e3


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    sp = -R[2, 0]
    sp = max(-1.0, min(1.0, sp))
    p = math.asin(sp)
    if abs(math.cos(p)) > 1e-9:
        r = math.atan2(R[2, 1], R[2, 2])
        y = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything into yaw
        r = 0.0
        y = math.atan2(-R[0, 1], R[1, 1])
    return float(r), float(p), float(y)


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _origin(T: np.ndarray) -> str:
    r, p, y = _rpy(T[:3, :3])
    return f'<origin xyz="{_fmt(T[:3, 3])}" rpy="{r!r} {p!r} {y!r}"/>'


def _z_to(v: np.ndarray) -> np.ndarray:
    """A rotation taking z onto the unit vector ``v``."""
    v = v / np.linalg.norm(v)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ v)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(z, v)
    s = np.linalg.norm(k)
    k /= s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def link_radius(length: float) -> float:
    """Visual radius [m] of a link of ``length`` [m]: 12 % of it, within 1-8 cm."""
    return float(min(MAX_RADIUS, max(MIN_RADIUS, RADIUS_PER_LENGTH * length)))


def _visuals(arm, i: int) -> list[str]:
    """Visual blocks of link ``i`` in its own frame ``i+1``."""
    T = arm.link_transforms[i]
    R, p = T[:3, :3], T[:3, 3]
    joint = -R.T @ p          # joint i's origin (on its axis) in frame i+1
    axis = R.T[:, 2]          # joint i's axis in frame i+1
    L = float(np.linalg.norm(joint))
    r = link_radius(L)
    out = []
    if L > 1e-6:
        Tv = np.eye(4)
        Tv[:3, :3] = _z_to(joint)
        Tv[:3, 3] = joint / 2
        out.append(f'    <visual>{_origin(Tv)}<geometry><cylinder radius="{r!r}" length="{L!r}"/></geometry></visual>')
    else:
        # a link whose joints coincide: a sphere of aluminium density at its COM (>= 2 cm)
        rs = max(0.02, min(MAX_RADIUS, (3 * float(arm.mass[i]) / (4 * math.pi * 2700.0)) ** (1 / 3)))
        Tv = np.eye(4)
        Tv[:3, 3] = arm.com[i]
        out.append(f'    <visual>{_origin(Tv)}<geometry><sphere radius="{rs!r}"/></geometry></visual>')
    Tj = np.eye(4)
    Tj[:3, :3] = _z_to(axis)
    Tj[:3, 3] = joint
    out.append(f'    <visual>{_origin(Tj)}<geometry><cylinder radius="{1.3 * r!r}" length="{2.5 * r!r}"/>'
               '</geometry></visual>')
    return out


def to_urdf(arm) -> str:
    """Return the URDF text of ``arm`` (SI units; limits in rad or m).

    Infinite effort/velocity limits are written as the placeholders :data:`EFFORT_NONE` /
    :data:`VELOCITY_NONE` (URDF requires both); a continuous joint has no position limits.
    """
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(arm.name)}>", '  <link name="base_link"/>']
    parent = "base_link"
    for i in range(arm.n):
        jn = arm.joint_names[i]
        kind = arm.joint_types[i]
        rot = f"{jn}_rotor"
        link = f"{jn}_link"
        off = float(arm.joint_offset[i])
        J = np.eye(4)
        if kind == "prismatic":
            J[2, 3] = off
        else:
            c, s = math.cos(off), math.sin(off)
            J[:2, :2] = [[c, -s], [s, c]]
        origin = (arm.base_transform @ J) if i == 0 else J
        e = float(arm.effort_limit[i])
        v = float(arm.velocity_limit[i])
        e = e if math.isfinite(e) else EFFORT_NONE
        v = v if math.isfinite(v) else VELOCITY_NONE
        lo, hi = (float(x) for x in arm.limits[i])
        limit = f'<limit effort="{e!r}" velocity="{v!r}"/>' if kind == "continuous" else \
            f'<limit lower="{lo!r}" upper="{hi!r}" effort="{e!r}" velocity="{v!r}"/>'
        dyn = ""
        if arm.damping[i] > 0 or arm.friction[i] > 0:
            dyn = f'\n    <dynamics damping="{float(arm.damping[i])!r}" friction="{float(arm.friction[i])!r}"/>'
        lines += [
            f'  <link name="{rot}"/>',
            f'  <joint name="{jn}" type="{kind}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{rot}"/>',
            f"    {_origin(origin)}",
            '    <axis xyz="0 0 1"/>',
            f"    {limit}{dyn}",
            "  </joint>",
        ]
        m = float(arm.mass[i])
        I = [[float(x) for x in row] for row in arm.inertia[i]]
        lines += [
            f'  <link name="{link}">',
            "    <inertial>",
            f'      <origin xyz="{_fmt(arm.com[i])}" rpy="0 0 0"/>',
            f'      <mass value="{m!r}"/>',
            f'      <inertia ixx="{I[0][0]!r}" ixy="{I[0][1]!r}" ixz="{I[0][2]!r}" '
            f'iyy="{I[1][1]!r}" iyz="{I[1][2]!r}" izz="{I[2][2]!r}"/>',
            "    </inertial>",
            *_visuals(arm, i),
            "  </link>",
            f'  <joint name="{jn}_dh" type="fixed">',
            f'    <parent link="{rot}"/>',
            f'    <child link="{link}"/>',
            f"    {_origin(arm.link_transforms[i])}",
            "  </joint>",
        ]
        parent = link
    lines.append("</robot>")
    return "\n".join(lines) + "\n"

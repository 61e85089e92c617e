"""The arm block of Fig. 2: a serial revolute chain and its Euler-Lagrange dynamics (Eq. 1).

:class:`Arm` is the immutable, validated description (kinematics, mass properties, limits,
actuator inertia, gravity).  Its methods are thin wrappers over the numba kernels of
:mod:`fitsmc.arm.dynamics`: they check shapes and finiteness, allocate, call the kernel, and
return new arrays.  Inside the simulation the kernels are called directly on :attr:`Arm.model`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from . import dynamics as dyn

PRESET_DIR = "presets"


def _readonly(a) -> np.ndarray:
    a = np.ascontiguousarray(np.array(a, dtype=np.float64))
    a.setflags(write=False)
    return a


def _real_array(name: str, x) -> np.ndarray:
    """``x`` as a float64 array, or a TypeError naming ``name`` (strings, objects, complex)."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be real numbers, got {type(x).__name__} of dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def _check_vec(name: str, x, n: int) -> np.ndarray:
    arr = _real_array(name, x)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"{name} must have length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


def _skew_sq(r: np.ndarray) -> np.ndarray:
    """Parallel-axis matrix ``(r.r) I - r r^T``."""
    return float(r @ r) * np.eye(3) - np.outer(r, r)


#: joints of the largest chain fitsmc takes (``arm.joints`` and per-joint config lists have the
#: same bound); a bigger file is refused with the count, never cut
MAX_JOINTS = 32
#: largest arm data file read [bytes]
MAX_ARM_FILE_BYTES = 1 << 20
#: physical magnitude bounds of an arm (see Arm.__post_init__)
MAX_LENGTH_M = 100.0
MAX_MASS_KG = 1e5
MAX_INERTIA = 1e5
MAX_GRAVITY = 1e3

def combine_bodies(m1, c1, I1, m2, c2, I2):
    """Mass, COM and inertia about the COM of two rigid bodies in one frame."""
    m = m1 + m2
    if m <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = (m1 * np.asarray(c1) + m2 * np.asarray(c2)) / m
    I = np.asarray(I1) + m1 * _skew_sq(np.asarray(c1) - c) + np.asarray(I2) + m2 * _skew_sq(np.asarray(c2) - c)
    return m, c, I


#: joint kinds of a chain; "continuous" is a revolute joint without position limits
JOINT_TYPES = ("revolute", "continuous", "prismatic")


def _transform_check(name: str, T) -> np.ndarray:
    """A rigid 4x4 transform, or a ValueError naming ``name``."""
    T = _real_array(name, T)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"{name} must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


@dataclass(frozen=True, eq=False)
class Arm:
    """A serial chain of n revolute/prismatic joints with rigid-body dynamics.

    Build it with :func:`fitsmc.ed7220c`, :meth:`Arm.from_file` (DH TOML) or
    :func:`fitsmc.arm.from_urdf`; all arrays are read-only.  The chain convention (frames, the
    local z joint axis, where each link's inertia lives) is in :mod:`fitsmc.arm.chain`.

    Parameters
    ----------
    name : str
    joint_names : tuple of str
    dh : (n, 4) array or None
        Standard DH ``[a, alpha, d, offset]`` per joint (SI: m, rad) for a DH arm; it then
        defines ``link_transforms`` (``Rx(alpha)``, ``(a, 0, d)``), ``joint_offset`` and an
        identity ``base_transform``.  None for a general chain.
    mass, com, inertia, armature : arrays
        Per-link mass [kg], COM in frame i+1 [m], inertia about the COM in frame i+1 [kg m^2],
        reflected actuator inertia [kg m^2] (kg for a prismatic joint).
    limits : (n, 2) array
        Joint ranges [rad or m]; +-inf for a continuous joint.  Enforced by the plant's end
        stops (``[plant] joint_limits``), used for validation and sampling.
    gravity_vector : (3,) array
        Gravity acceleration [m/s^2] in the base frame (``arm.gravity(q)`` is the torque).
    tool_offset : (3,) array
        Tool point in the last frame [m].
    payload : float
        Payload mass already merged into the last link [kg] (recorded for reports).
    joint_types : tuple of str
        ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per joint (default all revolute).
    link_transforms : (n, 4, 4) array
        General chain: fixed transform from the moved frame of joint i to frame i+1.
    base_transform : (4, 4) array
        Frame 0 in the base frame (identity by default).
    joint_offset : (n,) array
        Offset added to q before the joint transform (DH ``offset``).
    effort_limit, velocity_limit : (n,) arrays
        URDF ``<limit effort velocity>`` [N m or N, rad/s or m/s]; inf = none.
    damping, friction : (n,) arrays
        URDF ``<dynamics damping friction>``: viscous [N m s/rad] and Coulomb [N m] joint
        friction of the physical arm (0 = none).
    """

    name: str
    joint_names: tuple
    dh: np.ndarray | None
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    limits: np.ndarray
    gravity_vector: np.ndarray
    tool_offset: np.ndarray = field(default_factory=lambda: _readonly(np.zeros(3)))
    payload: float = 0.0
    provenance: dict = field(default_factory=dict)
    joint_types: tuple = ()
    link_transforms: np.ndarray | None = None
    base_transform: np.ndarray | None = None
    joint_offset: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    velocity_limit: np.ndarray | None = None
    damping: np.ndarray | None = None
    friction: np.ndarray | None = None

    def __post_init__(self):
        names = self.joint_names
        if isinstance(names, str) or not all(isinstance(s, str) for s in np.atleast_1d(np.asarray(names, dtype=object))):
            raise TypeError(f"arm.joint_names must be a sequence of strings, got {names!r}")
        n = len(names)
        if n < 1:
            raise ValueError("an arm needs at least one joint, got 0")
        if n > MAX_JOINTS:
            raise ValueError(f"an arm has at most {MAX_JOINTS} joints, got {n}")
        types = tuple(self.joint_types) if self.joint_types else ("revolute",) * n
        if len(types) != n or any(t not in JOINT_TYPES for t in types):
            raise ValueError(f"arm.joint_types must be {n} of {list(JOINT_TYPES)}, got {list(types)}")
        object.__setattr__(self, "joint_types", types)
        fill = {"effort_limit": np.full(n, np.inf), "velocity_limit": np.full(n, np.inf),
                "damping": np.zeros(n), "friction": np.zeros(n)}
        if self.dh is not None:
            dh = _readonly(_real_array("arm.dh", self.dh))
            if dh.shape != (n, 4):
                raise ValueError(f"arm.dh must have shape {(n, 4)}, got {dh.shape}")
            if not np.all(np.isfinite(dh)):
                raise ValueError("arm.dh must be finite")
            rot, pos = dyn.dh_transforms(dh)
            T = np.tile(np.eye(4), (n, 1, 1))
            T[:, :3, :3], T[:, :3, 3] = rot, pos
            object.__setattr__(self, "dh", dh)
            object.__setattr__(self, "link_transforms", T)
            object.__setattr__(self, "base_transform", np.eye(4))
            object.__setattr__(self, "joint_offset", dh[:, 3])
        else:
            if self.link_transforms is None:
                raise ValueError("an arm needs dh rows or link_transforms")
            fill.update(base_transform=np.eye(4), joint_offset=np.zeros(n))
        for key, val in fill.items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, val)
        shapes = {
            "mass": (n,), "com": (n, 3), "inertia": (n, 3, 3), "armature": (n,), "limits": (n, 2),
            "gravity_vector": (3,), "tool_offset": (3,), "link_transforms": (n, 4, 4), "base_transform": (4, 4),
            "joint_offset": (n,), "effort_limit": (n,), "velocity_limit": (n,), "damping": (n,), "friction": (n,),
        }
        for key, shape in shapes.items():
            arr = _readonly(_real_array(f"arm.{key}", getattr(self, key)))
            if arr.shape != shape:
                raise ValueError(f"arm.{key} must have shape {shape}, got {arr.shape}")
            ok = ~np.isnan(arr) if key in ("limits", "effort_limit", "velocity_limit") else np.isfinite(arr)
            if not np.all(ok):
                raise ValueError(f"arm.{key} must be finite" + (" or +-inf" if key == "limits" else
                                                                 " or inf" if key.endswith("_limit") else ""))
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "joint_names", tuple(str(s) for s in self.joint_names))
        for i in range(n):
            _transform_check(f"arm.link_transforms[{i}] ({self.joint_names[i]})", self.link_transforms[i])
        _transform_check("arm.base_transform", self.base_transform)
        # physical magnitudes: far beyond any serial arm, and small enough that products in the
        # dynamics (m l^2, I omega^2) stay finite in float64 (a hostile arm file with a = 1e200
        # ended in "Eigenvalues did not converge" without naming a key)
        lengths = np.abs(self.dh[:, [0, 2]]) if self.dh is not None else np.abs(self.link_transforms[:, :3, 3])
        for key, arr, bound, unit in (("a/d" if self.dh is not None else "link_transforms", lengths, MAX_LENGTH_M, "m"),
                                      ("base_transform", self.base_transform[:3, 3], MAX_LENGTH_M, "m"),
                                      ("com", self.com, MAX_LENGTH_M, "m"),
                                      ("tool_offset", self.tool_offset, MAX_LENGTH_M, "m"),
                                      ("mass", self.mass, MAX_MASS_KG, "kg"),
                                      ("inertia", self.inertia, MAX_INERTIA, "kg m^2"),
                                      ("armature", self.armature, MAX_INERTIA, "kg m^2"),
                                      ("gravity", self.gravity_vector, MAX_GRAVITY, "m/s^2")):
            big = np.abs(np.asarray(arr))
            if np.any(big > bound):
                raise ValueError(f"arm.{key} must be within +-{bound:g} {unit}, got a value of {float(big.max()):.3g} {unit}")
        for key, unit in (("mass", " kg"), ("armature", " kg m^2"), ("damping", " N m s/rad"), ("friction", " N m")):
            if np.any(getattr(self, key) < 0):
                raise ValueError(f"arm.{key} must be >= 0{unit}, got {getattr(self, key).tolist()}")
        for key in ("effort_limit", "velocity_limit"):
            if np.any(~(getattr(self, key) > 0)):
                raise ValueError(f"arm.{key} must be > 0 (inf = none), got {getattr(self, key).tolist()}")
        for i in range(n):
            I = self.inertia[i]
            if not np.allclose(I, I.T, atol=1e-12):
                raise ValueError(f"arm.inertia[{i}] ({self.joint_names[i]}) must be symmetric")
            ev = np.linalg.eigvalsh(I)
            if ev.min() < -1e-12:
                raise ValueError(f"arm.inertia[{i}] ({self.joint_names[i]}) must be positive semi-definite, eigenvalues {ev.tolist()}")
            # triangle inequality of principal moments (physical realisability)
            if ev.max() > ev.sum() - ev.max() + 1e-9:
                raise ValueError(f"arm.inertia[{i}] ({self.joint_names[i]}) violates the triangle inequality of principal moments {ev.tolist()}")
        for i in range(n):
            if not self.limits[i, 0] < self.limits[i, 1]:
                raise ValueError(f"arm.limits[{i}] ({self.joint_names[i]}) must have lower < upper, got "
                                 f"{self.limits[i].tolist()} {'m' if types[i] == 'prismatic' else 'rad'}")
        jtype = np.array([dyn.PRISMATIC if t == "prismatic" else dyn.REVOLUTE for t in types])
        T = self.link_transforms
        object.__setattr__(
            self, "_model",
            dyn.make_model(jtype, self.joint_offset, T[:, :3, :3], T[:, :3, 3], self.base_transform[:3, :3],
                           self.base_transform[:3, 3], self.mass, self.com, self.inertia, self.armature,
                           self.gravity_vector),
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path, *, joints: int | None = None, payload: float | None = None) -> "Arm":
        """Load an arm from a TOML data file (see ``arm/presets/ed7220c.toml`` for the format).

        Parameters
        ----------
        joints : int, optional
            Number of joints to keep (default: all of the file's); fewer than in the file locks
            the trailing joints at q = 0 and merges their links into the last kept link.  More
            than the file has, or a file with more than :data:`MAX_JOINTS` joints, is refused.
        payload : float, optional
            Point mass at the tool point [kg]; default from the file (``payload_default``).
        """
        from .arm_file import _ARM_CACHE, _ARM_FILE_CACHE_SIZE, _file_key, _read_arm_file, arm_from_toml

        # an Arm is immutable (frozen, read-only arrays): one built from an unchanged file is reused
        # (a Monte Carlo run builds the plant's and the nominal arm for each of its controllers)
        fk = _file_key(path)
        # keyed with the argument types: 4.0 == 4 and True == 1 hash alike, but are refused by the
        # validation a hit would skip
        key = None if fk is None or cls is not Arm else (fk, type(joints), joints, type(payload), payload)
        if key is not None:
            try:
                hit = _ARM_CACHE.get(key)
            except TypeError:                   # an unhashable joints/payload: arm_from_toml names it
                key, hit = None, None
            if hit is not None:
                return hit

        arm = arm_from_toml(cls, _read_arm_file(path), joints=joints, payload=payload, source=str(path))
        if key is not None:
            if len(_ARM_CACHE) >= _ARM_FILE_CACHE_SIZE:
                _ARM_CACHE.pop(next(iter(_ARM_CACHE)))
            _ARM_CACHE[key] = arm
        return arm

    def replace(self, **changes) -> "Arm":
        """A copy with some fields changed (e.g. a nominal model that differs from the plant).

        On a DH arm the chain follows ``dh`` (a new ``dh`` redefines it)."""
        kw = {f: getattr(self, f) for f in _FIELDS}
        if self.dh is not None:
            for key in ("link_transforms", "base_transform", "joint_offset"):
                kw.pop(key)
        kw.update(changes)
        return Arm(**kw)

    @property
    def is_prismatic(self) -> np.ndarray:
        """(n,) bool: which joints slide."""
        return np.array([t == "prismatic" for t in self.joint_types])

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def model(self) -> dyn.ArmModel:
        """The packed immutable tuple the kernels take."""
        return self._model

    def make_work(self) -> dyn.ArmWork:
        """Fresh scratch buffers for kernel calls."""
        return dyn.make_work(self.n)

    # ------------------------------------------------------------------ dynamics API
    def mass_matrix(self, q, include_actuator: bool = True) -> np.ndarray:
        """M(q) [kg m^2] (Eq. 1, Property I); ``include_actuator`` adds the reflected rotor inertia."""
        q = _check_vec("q", q, self.n)
        w = self.make_work()
        M = np.zeros((self.n, self.n))
        dyn.forward_kinematics(self.model, w, q)
        dyn.crba(self.model, w, M, bool(include_actuator))
        return M

    def coriolis(self, q, qdot) -> np.ndarray:
        """C(q, qdot) [kg m^2/s] with dM/dt - 2C skew-symmetric (Property IV, Eq. 5)."""
        q = _check_vec("q", q, self.n)
        qdot = _check_vec("qdot", qdot, self.n)
        n = self.n
        w = self.make_work()
        C = np.zeros((n, n))
        dyn.forward_kinematics(self.model, w, q)
        dyn.coriolis_matrix(self.model, w, qdot, C, np.zeros((3, n)), np.zeros((3, n)),
                            np.zeros((3, n)), np.zeros((3, n)), np.zeros((n + 1, 3)))
        return C

    def gravity(self, q) -> np.ndarray:
        """G(q) [N m] (Eq. 1)."""
        q = _check_vec("q", q, self.n)
        return self._rnea(q, np.zeros(self.n), np.zeros(self.n), 1.0)

    def bias(self, q, qdot) -> np.ndarray:
        """C(q, qdot) qdot + G(q) [N m]."""
        q = _check_vec("q", q, self.n)
        qdot = _check_vec("qdot", qdot, self.n)
        return self._rnea(q, qdot, np.zeros(self.n), 1.0)

    def inverse_dynamics(self, q, qdot, qddot, include_actuator: bool = True) -> np.ndarray:
        """tau = M qddot + C qdot + G [N m] (Eq. 1 without friction)."""
        q = _check_vec("q", q, self.n)
        qdot = _check_vec("qdot", qdot, self.n)
        qddot = _check_vec("qddot", qddot, self.n)
        return self._rnea(q, qdot, qddot, 1.0, include_actuator)

    def forward_dynamics(self, q, qdot, tau) -> np.ndarray:
        """qddot = M^-1 (tau - C qdot - G) [rad/s^2] (Eq. 10 without friction)."""
        q = _check_vec("q", q, self.n)
        qdot = _check_vec("qdot", qdot, self.n)
        tau = _check_vec("tau", tau, self.n)
        w = self.make_work()
        qdd = np.zeros(self.n)
        status = dyn.forward_dynamics(self.model, w, q, qdot, tau, qdd)
        if status != 0:
            raise ValueError("mass matrix is not positive definite: check the arm's masses and inertias")
        return qdd

    def energy(self, q, qdot) -> tuple[float, float]:
        """Kinetic and potential energy (T, U) [J]."""
        q = _check_vec("q", q, self.n)
        qdot = _check_vec("qdot", qdot, self.n)
        T, U = dyn.energy(self.model, self.make_work(), q, qdot)
        return float(T), float(U)

    def frames(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Frame rotations (n+1, 3, 3) and origins (n+1, 3) in the base frame [m]."""
        q = _check_vec("q", q, self.n)
        w = self.make_work()
        dyn.forward_kinematics(self.model, w, q)
        return w.R.copy(), w.o.copy()

    def tool_position(self, q) -> np.ndarray:
        """Tool-point position in the base frame [m]."""
        R, o = self.frames(q)
        return o[-1] + R[-1] @ self.tool_offset

    def _rnea(self, q, qd, qdd, gscale, include_actuator=True):
        w = self.make_work()
        tau = np.zeros(self.n)
        dyn.forward_kinematics(self.model, w, q)
        dyn.rnea(self.model, w, qd, qdd, float(gscale), tau, bool(include_actuator))
        return tau

    def to_urdf(self) -> str:
        """URDF of this arm (see :func:`fitsmc.arm.urdf.to_urdf`)."""
        from .urdf import to_urdf

        return to_urdf(self)

    def __repr__(self) -> str:
        return f"Arm(name={self.name!r}, n={self.n}, joints={list(self.joint_names)}, payload={self.payload} kg)"


_FIELDS = ("name", "joint_names", "dh", "mass", "com", "inertia", "armature", "limits", "gravity_vector",
           "tool_offset", "payload", "provenance", "joint_types", "link_transforms", "base_transform",
           "joint_offset", "effort_limit", "velocity_limit", "damping", "friction")


def preset_path(name: str):
    """Path of a bundled arm preset data file."""
    p = resources.files("fitsmc.arm").joinpath(PRESET_DIR, f"{name}.toml")
    if not p.is_file():
        avail = sorted(x.name[:-5] for x in resources.files("fitsmc.arm").joinpath(PRESET_DIR).iterdir() if x.name.endswith(".toml"))
        raise ValueError(f"arm.preset must be one of {avail}, got {name!r}")
    return p


def load_preset(name: str, *, joints: int | None = None, payload: float | None = None) -> Arm:
    """Load a bundled preset by name."""
    return Arm.from_file(preset_path(name), joints=joints, payload=payload)


def ed7220c(joints: int = 5, payload: float = 1.0) -> Arm:
    """The ED-7220C (AUTAREP) arm of the paper.

    Parameters
    ----------
    joints : {5, 4, ...}
        5 = full arm (waist, shoulder, elbow, wrist_pitch, wrist_roll); 4 = roll locked at 0
        and merged into the pitch link, the joints of the paper's Tables 3-4.
    payload : float
        Point mass at the tool point [kg]; Table 1's load capacity of 1 kg by default.
    """
    return load_preset("ed7220c", joints=joints, payload=payload)

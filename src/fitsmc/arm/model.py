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


def _dh_transform(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _check_file_links(source: str, names, mass, inertia, armature) -> None:
    """Reject non-physical per-link values of an arm file, naming the joint and the field."""
    for i, name in enumerate(names):
        where = f"{source}: joint[{i}] ({name})"
        if not (math.isfinite(mass[i]) and mass[i] >= 0):
            raise ValueError(f"{where}: mass must be a finite value >= 0 kg, got {float(mass[i])!r}")
        arm_i = float(armature[i])
        if not (math.isfinite(arm_i) and arm_i >= 0):
            raise ValueError(f"{where}: armature must be a finite value >= 0 kg m^2, got {arm_i!r}")
        I = inertia[i]
        if I.shape != (3, 3) or not np.all(np.isfinite(I)):
            raise ValueError(f"{where}: inertia must be a finite 3x3 matrix, got {I.tolist()}")
        if not np.allclose(I, I.T, atol=1e-12):
            raise ValueError(f"{where}: inertia must be symmetric, got {I.tolist()}")
        ev = np.linalg.eigvalsh(I)
        if ev.min() < -1e-12:
            raise ValueError(f"{where}: inertia must be positive semi-definite, eigenvalues {ev.tolist()}")


MAX_ARM_FILE_BYTES = 1 << 20
#: joints of the largest chain fitsmc supports (the 5-DoF ED-7220C; ``arm.joints`` has the same
#: bound).  A file with more joints is refused rather than cut: a general chain is future work.
MAX_JOINTS = 5
#: physical magnitude bounds of an arm (see Arm.__post_init__)
MAX_LENGTH_M = 100.0
MAX_MASS_KG = 1e5
MAX_INERTIA = 1e5
MAX_GRAVITY = 1e3

# arm data file schema: key -> (shape or kind, unit); shapes are nested lists of finite numbers
_ARM_KEYS = {"name": ("string", ""), "description": ("string", ""), "gravity": ((3,), "m/s^2"),
             "tool_offset": ((3,), "m"), "payload_default": ("number", "kg"), "lock_for_4dof": ("string", "")}
_JOINT_REQUIRED = {"name": ("string", ""), "a": ("number", "m"), "alpha_deg": ("number", "deg"), "d": ("number", "m"),
                   "limits_deg": ((2,), "deg"), "mass": ("number", "kg"), "com": ((3,), "m")}
_JOINT_OPTIONAL = {"offset_deg": ("number", "deg"), "armature": ("number", "kg m^2"), "inertia": ((3, 3), "kg m^2"),
                   "inertia_diag": ((3,), "kg m^2"), "provenance": ("table", "")}


_ARM_FILE_CACHE: dict = {}
_ARM_CACHE: dict = {}
_ARM_FILE_CACHE_SIZE = 16


def _file_key(path):
    """(absolute path, mtime, size) of a file on disk, or None (not a path, or unreadable)."""
    if not isinstance(path, (str, os.PathLike)):
        return None
    try:
        st = os.stat(path)
        return (os.path.abspath(os.fspath(path)), st.st_mtime_ns, st.st_size)
    except (OSError, ValueError, TypeError):
        return None


def _read_arm_file(path) -> dict:
    """Read and parse an arm TOML file; every failure is a ValueError naming the file.

    A parse is kept per (path, mtime, size) and handed out as a deep copy: a Monte Carlo run
    builds the true and the nominal arm for each controller, and parsing the preset was ~7 % of
    its CPU time; a changed file has a new mtime or size and is parsed again.
    """
    import copy

    from ..io import read_toml

    key = _file_key(path)                   # None: read_toml names the problem
    if key is not None and key in _ARM_FILE_CACHE:
        return copy.deepcopy(_ARM_FILE_CACHE[key])
    data = read_toml(path, kind="arm", limit=MAX_ARM_FILE_BYTES)
    if key is not None:
        if len(_ARM_FILE_CACHE) >= _ARM_FILE_CACHE_SIZE:
            _ARM_FILE_CACHE.pop(next(iter(_ARM_FILE_CACHE)))
        _ARM_FILE_CACHE[key] = copy.deepcopy(data)
    return data


def _finite_number(v) -> bool:
    """A real number that is finite as a float (an integer of 400 digits is not: OverflowError)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _check_entry(where: str, key: str, value, kind, unit: str) -> None:
    """One arm-file value against its declared kind: "string", "number", "table" or a shape."""
    u = f" [{unit}]" if unit else ""
    if kind == "string":
        ok = isinstance(value, str)
        what = "a string"
    elif kind == "table":
        ok = isinstance(value, dict)
        what = "a table"
    elif kind == "number":
        ok = _finite_number(value)
        what = f"a finite number{u}"
    else:
        def fits(v, shape):
            if not shape:
                return _finite_number(v)
            return isinstance(v, list) and len(v) == shape[0] and all(fits(x, shape[1:]) for x in v)

        ok = fits(value, kind)
        if len(kind) == 1:
            what = f"a list of {kind[0]} finite numbers{u}"
        else:
            what = f"a {'x'.join(map(str, kind))} nested list of finite numbers{u}"
    if not ok:
        r = repr(value)
        raise ValueError(f"{where}: {key} must be {what}, got {r if len(r) <= 80 else r[:80] + '...'}")


def _check_arm_data(data: dict, source: str) -> None:
    """Structure and types of a parsed arm file (values are range-checked later, per link)."""
    unknown = sorted(set(data) - {"arm", "joint"})
    if unknown:
        raise ValueError(f"{source}: unknown top-level key(s) {unknown} (allowed: [arm] and [[joint]])")
    meta = data.get("arm", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{source}: arm must be a table ([arm]), got {meta!r}")
    for key, value in meta.items():
        if key.endswith("_provenance"):
            _check_entry(f"{source}: [arm]", key, value, "string", "")
        elif key in _ARM_KEYS:
            _check_entry(f"{source}: [arm]", key, value, *_ARM_KEYS[key])
        else:
            raise ValueError(f"{source}: [arm]: unknown key {key!r} (allowed: {', '.join(sorted(_ARM_KEYS))}, *_provenance)")
    rows = data.get("joint", [])
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ValueError(f"{source}: joint must be an array of tables ([[joint]]), got {rows!r}")
    if not rows:
        raise ValueError(f"{source}: no [[joint]] tables")
    seen = set()
    for i, r in enumerate(rows):
        name = r.get("name")
        where = f"{source}: joint[{i}]" + (f" ({name})" if isinstance(name, str) else "")
        for key, spec in _JOINT_REQUIRED.items():
            if key not in r:
                raise ValueError(f"{where}: missing key {key!r}")
            _check_entry(where, key, r[key], *spec)
        for key, value in r.items():
            if key in _JOINT_OPTIONAL:
                _check_entry(where, key, value, *_JOINT_OPTIONAL[key])
            elif key not in _JOINT_REQUIRED:
                allowed = ", ".join(list(_JOINT_REQUIRED) + list(_JOINT_OPTIONAL))
                raise ValueError(f"{where}: unknown key {key!r} (allowed: {allowed})")
        if ("inertia" in r) == ("inertia_diag" in r):
            raise ValueError(f"{where}: give exactly one of inertia (3x3) and inertia_diag (3)")
        if name in seen:
            raise ValueError(f"{where}: duplicate joint name {name!r}")
        seen.add(name)


def combine_bodies(m1, c1, I1, m2, c2, I2):
    """Mass, COM and inertia about the COM of two rigid bodies in one frame."""
    m = m1 + m2
    if m <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = (m1 * np.asarray(c1) + m2 * np.asarray(c2)) / m
    I = np.asarray(I1) + m1 * _skew_sq(np.asarray(c1) - c) + np.asarray(I2) + m2 * _skew_sq(np.asarray(c2) - c)
    return m, c, I


@dataclass(frozen=True, eq=False)
class Arm:
    """An n-joint revolute serial arm (standard DH) with rigid-body dynamics.

    Build it with :func:`fitsmc.ed7220c` or :meth:`Arm.from_file`; all arrays are read-only.

    Parameters
    ----------
    name : str
    joint_names : tuple of str
    dh : (n, 4) array
        ``[a, alpha, d, offset]`` per joint, SI (m, rad).
    mass, com, inertia, armature : arrays
        Per-link mass [kg], COM in the link frame [m], inertia about the COM [kg m^2],
        reflected actuator inertia [kg m^2].
    limits : (n, 2) array
        Joint ranges [rad]; used for validation and sampling, never enforced by the plant
        (the paper has none).
    gravity_vector : (3,) array
        Gravity acceleration [m/s^2] in the base frame (``arm.gravity(q)`` is the torque).
    tool_offset : (3,) array
        Tool point in the last frame [m].
    payload : float
        Payload mass already merged into the last link [kg] (recorded for reports).
    """

    name: str
    joint_names: tuple
    dh: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    limits: np.ndarray
    gravity_vector: np.ndarray
    tool_offset: np.ndarray = field(default_factory=lambda: _readonly(np.zeros(3)))
    payload: float = 0.0
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        names = self.joint_names
        if isinstance(names, str) or not all(isinstance(s, str) for s in np.atleast_1d(np.asarray(names, dtype=object))):
            raise TypeError(f"arm.joint_names must be a sequence of strings, got {names!r}")
        n = len(names)
        if n < 1:
            raise ValueError("an arm needs at least one joint, got 0")
        shapes = {
            "dh": (n, 4), "mass": (n,), "com": (n, 3), "inertia": (n, 3, 3),
            "armature": (n,), "limits": (n, 2), "gravity_vector": (3,), "tool_offset": (3,),
        }
        for key, shape in shapes.items():
            arr = _readonly(_real_array(f"arm.{key}", getattr(self, key)))
            if arr.shape != shape:
                raise ValueError(f"arm.{key} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"arm.{key} must be finite")
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "joint_names", tuple(str(s) for s in self.joint_names))
        # physical magnitudes: far beyond any serial arm, and small enough that products in the
        # dynamics (m l^2, I omega^2) stay finite in float64 (a hostile arm file with a = 1e200
        # ended in "Eigenvalues did not converge" without naming a key)
        lengths = np.abs(self.dh[:, [0, 2]])
        for key, arr, bound, unit in (("a/d", lengths, MAX_LENGTH_M, "m"), ("com", self.com, MAX_LENGTH_M, "m"),
                                      ("tool_offset", self.tool_offset, MAX_LENGTH_M, "m"),
                                      ("mass", self.mass, MAX_MASS_KG, "kg"),
                                      ("inertia", self.inertia, MAX_INERTIA, "kg m^2"),
                                      ("armature", self.armature, MAX_INERTIA, "kg m^2"),
                                      ("gravity", self.gravity_vector, MAX_GRAVITY, "m/s^2")):
            big = np.abs(np.asarray(arr))
            if np.any(big > bound):
                raise ValueError(f"arm.{key} must be within +-{bound:g} {unit}, got a value of {float(big.max()):.3g} {unit}")
        if np.any(self.mass < 0):
            raise ValueError(f"arm.mass must be >= 0 kg, got {self.mass.tolist()}")
        if np.any(self.armature < 0):
            raise ValueError(f"arm.armature must be >= 0 kg m^2, got {self.armature.tolist()}")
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
                                 f"{self.limits[i].tolist()} rad")
        object.__setattr__(
            self, "_model",
            dyn.make_model(self.dh, self.mass, self.com, self.inertia, self.armature, self.gravity_vector),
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
        # an Arm is immutable (frozen, read-only arrays): one built from an unchanged file is reused
        # (a Monte Carlo run builds the plant's and the nominal arm for each of its controllers)
        fk = _file_key(path)
        key = None if fk is None or cls is not Arm else (fk, joints, payload)
        if key is not None:
            try:
                hit = _ARM_CACHE.get(key)
            except TypeError:                   # an unhashable joints/payload: _from_toml names it
                key, hit = None, None
            if hit is not None:
                return hit
        arm = cls._from_toml(_read_arm_file(path), joints=joints, payload=payload, source=str(path))
        if key is not None:
            if len(_ARM_CACHE) >= _ARM_FILE_CACHE_SIZE:
                _ARM_CACHE.pop(next(iter(_ARM_CACHE)))
            _ARM_CACHE[key] = arm
        return arm

    @classmethod
    def _from_toml(cls, data: dict, *, joints, payload, source: str) -> "Arm":
        _check_arm_data(data, source)
        meta = data.get("arm", {})
        rows = data.get("joint", [])
        n_all = len(rows)
        if n_all > MAX_JOINTS:
            raise ValueError(f"{source}: the arm file has {n_all} joints; fitsmc supports at most {MAX_JOINTS} "
                             "(a file is never cut to fewer joints silently)")
        if joints is None:
            joints = n_all
        if isinstance(joints, bool) or not isinstance(joints, (int, np.integer)) or not (1 <= joints <= n_all):
            raise ValueError(f"joints must be an integer in [1, {n_all}] (the joints of {source}), got {joints!r}")
        pd_ = meta.get("payload_default", 0.0)
        if isinstance(pd_, bool) or not isinstance(pd_, (int, float)) or not (0.0 <= pd_ <= MAX_MASS_KG):
            raise ValueError(f"{source}: payload_default must be a mass in [0, {MAX_MASS_KG:g}] kg, got {repr(pd_)[:80]}")
        if payload is None:
            payload = float(pd_)
        if isinstance(payload, bool) or not isinstance(payload, (int, float, np.floating)) or not math.isfinite(payload) or payload < 0:
            raise ValueError(f"payload must be a finite mass >= 0 kg, got {payload!r}")
        names, dh, mass, com, inertia, arm_, lim, prov = [], [], [], [], [], [], [], {}
        for r in rows:
            names.append(r["name"])
            dh.append([r["a"], math.radians(r["alpha_deg"]), r["d"], math.radians(r.get("offset_deg", 0.0))])
            mass.append(r["mass"])
            com.append(r["com"])
            if "inertia" in r:
                inertia.append(r["inertia"])
            else:
                inertia.append(np.diag(r["inertia_diag"]))
            arm_.append(r.get("armature", 0.0))
            lim.append([math.radians(v) for v in r["limits_deg"]])
            prov[r["name"]] = dict(r.get("provenance", {}))
        dh = np.array(dh, float)
        mass = np.array(mass, float)
        com = np.array(com, float)
        inertia = np.array(inertia, float)
        # validate the file's own per-link values before locking/payload merging can mask them
        # (e.g. a negative mass cancelled by the payload or merged into a neighbouring link)
        _check_file_links(source, names, mass, inertia, arm_)
        tool = np.array(meta.get("tool_offset", [0.0, 0.0, 0.0]), float)
        # lock trailing joints at q = 0: express their links in the last kept frame
        k = joints
        if k < n_all:
            T = np.eye(4)
            m_k, c_k, I_k = mass[k - 1], com[k - 1].copy(), inertia[k - 1].copy()
            for j in range(k, n_all):
                T = T @ _dh_transform(dh[j, 0], dh[j, 1], dh[j, 2], dh[j, 3])
                Rj, pj = T[:3, :3], T[:3, 3]
                m_k, c_k, I_k = combine_bodies(m_k, c_k, I_k, mass[j], Rj @ com[j] + pj, Rj @ inertia[j] @ Rj.T)
            tool = T[:3, :3] @ tool + T[:3, 3]
            mass, com, inertia = mass[:k].copy(), com[:k].copy(), inertia[:k].copy()
            mass[k - 1], com[k - 1], inertia[k - 1] = m_k, c_k, I_k
            dh = dh[:k]
            names = names[:k]
            arm_ = arm_[:k]
            lim = lim[:k]
        if payload > 0:
            m_k, c_k, I_k = combine_bodies(mass[-1], com[-1], inertia[-1], payload, tool, np.zeros((3, 3)))
            mass[-1], com[-1], inertia[-1] = m_k, c_k, I_k
        return cls(
            name=str(meta.get("name", Path(source).stem)) + ("" if k == n_all else f"-{k}dof"),
            joint_names=tuple(names), dh=dh, mass=mass, com=com, inertia=inertia,
            armature=np.array(arm_, float), limits=np.array(lim, float),
            gravity_vector=np.array(meta.get("gravity", [0.0, 0.0, -9.81]), float),
            tool_offset=tool, payload=float(payload), provenance=prov,
        )

    def replace(self, **changes) -> "Arm":
        """A copy with some fields changed (e.g. a nominal model that differs from the plant)."""
        kw = {f: getattr(self, f) for f in (
            "name", "joint_names", "dh", "mass", "com", "inertia", "armature", "limits",
            "gravity_vector", "tool_offset", "payload", "provenance")}
        kw.update(changes)
        return Arm(**kw)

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

"""The arm data file (TOML, standard DH rows): schema, checks and the :class:`Arm` it describes.

Format: ``arm/presets/ed7220c.toml``.  Any number of joints up to :data:`MAX_JOINTS`; fewer kept
joints (``joints=k``) lock the trailing ones at q = 0 and merge their links into the last kept one.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .model import MAX_ARM_FILE_BYTES, MAX_JOINTS, MAX_MASS_KG, combine_bodies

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


def arm_from_toml(cls, data: dict, *, joints, payload, source: str):
    """The :class:`Arm` (``cls``) of a parsed arm file; every failure is a ValueError naming the file."""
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


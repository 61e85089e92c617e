"""URDF import: a serial chain of a URDF file as an :class:`~fitsmc.arm.model.Arm`.

The file is parsed with yourdfpy (no meshes loaded); the chain is then reduced to the kernel form
of :mod:`fitsmc.arm.chain`:

* every movable joint's frame is rotated so that its axis is the local ``z`` (``Q e_z = axis``),
  so the kernels need only ``Rz``/``Tz`` joints;
* fixed joints are merged: the links they attach (on the chain, or in a branch with no movable
  joint, e.g. ``tool0``) are combined into the moving body by the parallel-axis theorem;
* links fixed to the base (before the first movable joint) never move and are left out;
* links below ``tip_link`` are not part of the arm (add a carried mass as ``payload``);
* a branch with movable joints before the tip (a second finger), mimic joints, closed loops and
  floating/planar joints are refused with the element named.

``<limit lower upper effort velocity>`` become ``Arm.limits`` / ``effort_limit`` /
``velocity_limit`` and ``<dynamics damping friction>`` ``Arm.damping`` / ``Arm.friction``
(:mod:`fitsmc.build` says how the plant, actuator and friction blocks use them).  URDF has no
rotor inertia: ``armature`` is 0.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from .model import MAX_JOINTS, Arm, combine_bodies

MAX_URDF_BYTES = 16 << 20
#: scheme of a URDF shipped by the example-robot-data package: ``example-robot-data:ur5_robot.urdf``
ERD_SCHEME = "example-robot-data:"
AXIS_TOL = 1e-6


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package, or a ValueError."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ValueError("the example-robot-data package is not installed (pip install example-robot-data)") from None
    d = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not d.is_dir():
        raise ValueError(f"example-robot-data is installed but has no robots folder at {d}")
    return d


def resolve_urdf_path(value: str) -> Path:
    """A URDF path, with ``example-robot-data:NAME`` looked up in that package (NAME is a file
    name such as ``ur5_robot.urdf`` or a path below ``robots/``)."""
    if not value.startswith(ERD_SCHEME):
        return Path(value)
    name = value[len(ERD_SCHEME):]
    root = example_robot_data_dir()
    p = root / name
    if p.is_file():
        return p
    hits = sorted(root.rglob(Path(name).name)) if name and "/" not in name else []
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise ValueError(f"{value}: several files match in {root}: {[str(h.relative_to(root)) for h in hits[:5]]}")
    raise ValueError(f"{value}: no such URDF in {root}")


def _rot_to_z(axis: np.ndarray) -> np.ndarray:
    """A rotation Q with Q e_z = axis (identity for +z, Rx(pi) for -z)."""
    a = axis / np.linalg.norm(axis)
    if np.allclose(a, [0, 0, 1], atol=0, rtol=0):
        return np.eye(3)
    if np.allclose(a, [0, 0, -1], atol=0, rtol=0):
        return np.diag([1.0, -1.0, -1.0])
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, a)
    x /= np.linalg.norm(x)
    y = np.cross(a, x)
    return np.column_stack([x, y, a])


def _T(R=None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return _T(R.T, -R.T @ p)


def _num(src: str, where: str, key: str, v, default=None) -> float:
    """A URDF attribute as a float (yourdfpy keeps some as strings), or a ValueError naming it."""
    if v is None:
        if default is None:
            raise ValueError(f"{src}: {where}: missing {key}")
        return default
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{src}: {where}: {key} must be a number, got {str(v)[:40]!r}") from None
    if math.isnan(x):
        raise ValueError(f"{src}: {where}: {key} must be a number, got nan")
    return x


def _load(path: Path, src: str):
    import yourdfpy

    if not path.is_file():
        raise ValueError(f"{src}: no such file")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise ValueError(f"{src}: {size} bytes is larger than the {MAX_URDF_BYTES >> 20} MiB a URDF may have")
    # yourdfpy logs parse problems (and mesh paths it cannot resolve) itself: fitsmc's error is the
    # one line below, so its logger is quiet while it parses
    log = logging.getLogger("yourdfpy.urdf")
    level, log.disabled = log.disabled, True
    try:
        u = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                               build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:  # lxml, KeyError, ValueError...: one line naming the file
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{src}: not a readable URDF ({type(exc).__name__}: {msg[:160]})") from None
    finally:
        log.disabled = level
    return u.robot


def _inertial(src: str, link) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, COM, inertia about the COM) of a link in its own frame."""
    it = link.inertial
    if it is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    where = f"link {link.name!r} <inertial>"
    m = _num(src, where, "mass", it.mass, 0.0)
    if not (math.isfinite(m) and m >= 0):
        raise ValueError(f"{src}: {where}: mass must be a finite value >= 0 kg, got {m!r}")
    T = np.asarray(it.origin if it.origin is not None else np.eye(4), dtype=float)
    I = np.asarray(it.inertia if it.inertia is not None else np.zeros((3, 3)), dtype=float)
    if I.shape != (3, 3) or not np.all(np.isfinite(I)) or not np.all(np.isfinite(T)):
        raise ValueError(f"{src}: {where}: inertia and origin must be finite")
    ev = np.linalg.eigvalsh(0.5 * (I + I.T))
    if ev.min() < -1e-12 * max(1.0, abs(ev.max())):
        raise ValueError(f"{src}: {where}: inertia must be positive semi-definite, eigenvalues {ev.tolist()}")
    R = T[:3, :3]
    return m, T[:3, 3].copy(), R @ I @ R.T


def _movable(j) -> bool:
    return j.type != "fixed"


def from_urdf(path, *, base_link: str | None = None, tip_link: str | None = None, payload: float = 0.0,
              name: str | None = None) -> Arm:
    """The serial chain of a URDF file from ``base_link`` (default: the root) to ``tip_link``.

    Parameters
    ----------
    path : str or Path
        The URDF file, or ``example-robot-data:FILE`` (a URDF of that package).
    base_link : str, optional
        The link fixed to the world (default: the tree's root).
    tip_link : str, optional
        The last link of the chain (default: follow the tree while it has one movable branch;
        a second movable branch is refused, naming it).
    payload : float
        Point mass [kg] at the origin of ``tip_link``, merged into the last moving body.

    Every failure is a ValueError naming the file and the element.
    """
    path = resolve_urdf_path(str(path))
    src = str(path)
    if isinstance(payload, bool) or not isinstance(payload, (int, float)) or not (0.0 <= payload <= 1e5):
        raise ValueError(f"payload must be a mass in [0, 1e5] kg, got {payload!r}")
    robot = _load(path, src)
    links = {lk.name: lk for lk in robot.links}
    child_of: dict = {}
    children: dict = {}
    for j in robot.joints:
        for role, ln in (("parent", j.parent), ("child", j.child)):
            if ln not in links:
                raise ValueError(f"{src}: joint {j.name!r}: {role} link {ln!r} is not a <link> of the file")
        if j.child in child_of:
            raise ValueError(f"{src}: link {j.child!r} is the child of joints {child_of[j.child].name!r} and "
                             f"{j.name!r}: closed kinematic loops are not supported")
        child_of[j.child] = j
        children.setdefault(j.parent, []).append(j)
    roots = [ln for ln in links if ln not in child_of]
    if len(roots) != 1:
        raise ValueError(f"{src}: the links must form one tree, found {len(roots)} roots {roots[:6]}"
                         + (" (a closed loop)" if not roots else ""))
    for key, val in (("base_link", base_link), ("tip_link", tip_link)):
        if val is not None and val not in links:
            raise ValueError(f"{src}: {key} = {val!r} is not a link of the file (links: {sorted(links)[:12]})")
    base = base_link or roots[0]

    def subtree_movable(ln: str) -> list:
        out, stack = [], [ln]
        while stack:
            for j in children.get(stack.pop(), []):
                if _movable(j):
                    out.append(j.name)
                stack.append(j.child)
        return out

    # the chain: joints from base to tip
    if tip_link is not None:
        chain, ln = [], tip_link
        while ln != base:
            if ln not in child_of:
                raise ValueError(f"{src}: tip_link {tip_link!r} is not below base_link {base!r}")
            chain.append(child_of[ln])
            ln = child_of[ln].parent
        chain.reverse()
        tip = tip_link
    else:
        chain, ln = [], base
        while True:
            branches = [j for j in children.get(ln, []) if _movable(j) or subtree_movable(j.child)]
            if len(branches) > 1:
                raise ValueError(f"{src}: link {ln!r} branches into joints {[j.name for j in branches]}; "
                                 "give tip_link to pick the chain")
            if not branches:
                # past the last movable joint, a single line of fixed joints (a flange, a tool
                # frame) is followed to its end: that link is the tip
                only = children.get(ln, [])
                if len(only) == 1:
                    chain.append(only[0])
                    ln = only[0].child
                    continue
                break
            chain.append(branches[0])
            ln = branches[0].child
        tip = ln
    on_chain = {j.name for j in chain}
    for j in chain:
        where = f"joint {j.name!r}"
        if j.type in ("floating", "planar"):
            raise ValueError(f"{src}: {where} is {j.type}: floating and planar bases/joints are not supported "
                             "(give base_link below it)")
        if j.type not in ("fixed", "revolute", "continuous", "prismatic"):
            raise ValueError(f"{src}: {where}: unknown joint type {j.type!r}")
        if j.mimic is not None:
            raise ValueError(f"{src}: {where} is a mimic joint (of {j.mimic.joint!r}): mimic joints are not supported")
    # walk: bodies[k] = list of (m, c, I) in the moved frame of joint k
    n_mov = sum(1 for j in chain if _movable(j))
    if n_mov == 0:
        raise ValueError(f"{src}: no movable joint between {base!r} and {tip!r}")
    if n_mov > MAX_JOINTS:
        raise ValueError(f"{src}: the chain has {n_mov} movable joints; fitsmc supports at most {MAX_JOINTS}")
    names, types, lim, eff, vel, damp, fric, G = [], [], [], [], [], [], [], []
    bodies: list = []
    base_T = None
    k = -1

    def add_link(ln: str, T: np.ndarray) -> None:
        """Add ``ln`` (pose T in the current frame) and its fixed, off-chain subtrees to body k."""
        if k >= 0:
            m, c, I = _inertial(src, links[ln])
            R = T[:3, :3]
            bodies[k].append((m, R @ c + T[:3, 3], R @ I @ R.T))
        if ln == tip and tip_link is not None:
            return  # below the tip is not part of the arm
        for j in children.get(ln, []):
            if j.name in on_chain:
                continue
            if _movable(j) or subtree_movable(j.child):
                moving = [j.name] if _movable(j) else subtree_movable(j.child)
                raise ValueError(f"{src}: link {ln!r} has a second movable branch (joint(s) {moving[:4]}) besides "
                                 f"the chain; give tip_link to pick the chain")
            if k >= 0:
                add_link(j.child, T @ np.asarray(j.origin, float))

    T = np.eye(4)
    add_link(base, T)
    for j in chain:
        origin = np.asarray(j.origin if j.origin is not None else np.eye(4), dtype=float)
        if not np.all(np.isfinite(origin)):
            raise ValueError(f"{src}: joint {j.name!r}: <origin> must be finite")
        if not _movable(j):
            T = T @ origin
            add_link(j.child, T)
            continue
        where = f"joint {j.name!r}"
        axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
        nrm = float(np.linalg.norm(axis)) if np.all(np.isfinite(axis)) else math.nan
        if not abs(nrm - 1.0) <= AXIS_TOL:
            raise ValueError(f"{src}: {where}: <axis xyz> must be a unit vector, got {axis.tolist()} (norm {nrm:.6g})")
        Q = _rot_to_z(axis)
        K = T @ origin @ _T(Q)
        if k < 0:
            base_T = K
        else:
            G.append(K)
        k += 1
        bodies.append([])
        names.append(j.name)
        types.append(j.type)
        lm = j.limit
        lo, hi, e, v = -math.inf, math.inf, math.inf, math.inf
        if lm is None and j.type != "continuous":
            raise ValueError(f"{src}: {where}: a {j.type} joint needs <limit lower upper effort velocity> "
                             "(type continuous for an unlimited revolute joint)")
        if lm is not None:
            e = _num(src, where + " <limit>", "effort", lm.effort, math.inf)
            v = _num(src, where + " <limit>", "velocity", lm.velocity, math.inf)
            for key, x in (("effort", e), ("velocity", v)):
                if x < 0:
                    raise ValueError(f"{src}: {where} <limit>: {key} must be >= 0, got {x!r}")
            e = math.inf if e == 0 else e  # 0 = not given (placeholder of many files)
            v = math.inf if v == 0 else v
            if j.type != "continuous":
                lo = _num(src, where + " <limit>", "lower", lm.lower, 0.0)
                hi = _num(src, where + " <limit>", "upper", lm.upper, 0.0)
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise ValueError(f"{src}: {where} <limit>: need finite lower < upper, got lower={lo!r} upper={hi!r}")
        dy = j.dynamics
        dmp = _num(src, where + " <dynamics>", "damping", getattr(dy, "damping", None), 0.0) if dy else 0.0
        frc = _num(src, where + " <dynamics>", "friction", getattr(dy, "friction", None), 0.0) if dy else 0.0
        for key, x in (("damping", dmp), ("friction", frc)):
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{src}: {where} <dynamics>: {key} must be a finite value >= 0, got {x!r}")
        lim.append((lo, hi))
        eff.append(e)
        vel.append(v)
        damp.append(dmp)
        fric.append(frc)
        T = _T(Q.T)
        add_link(j.child, T)
    G.append(T)  # last moved frame -> tip link frame
    n = len(names)
    mass, com, inertia = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
    for i in range(n):
        m, c, I = 0.0, np.zeros(3), np.zeros((3, 3))
        for (mb, cb, Ib) in bodies[i]:
            if mb > 0 or np.any(Ib):
                if mb > 0:
                    m, c, I = combine_bodies(m, c, I, mb, cb, Ib)
                else:
                    I = I + Ib
        Gi = G[i]
        R, p = Gi[:3, :3], Gi[:3, 3]
        mass[i], com[i], inertia[i] = m, R.T @ (c - p), R.T @ I @ R
    if payload > 0:
        mass[-1], com[-1], inertia[-1] = combine_bodies(mass[-1], com[-1], inertia[-1], payload, np.zeros(3),
                                                        np.zeros((3, 3)))
    inertia = 0.5 * (inertia + np.transpose(inertia, (0, 2, 1)))
    prov = {"source": src, "base_link": base, "tip_link": tip}
    try:
        arm = Arm(name=name or robot.name or path.stem, joint_names=tuple(names), dh=None, mass=mass, com=com,
                  inertia=inertia, armature=np.zeros(n), limits=np.array(lim, float),
                  gravity_vector=np.array([0.0, 0.0, -9.81]), tool_offset=np.zeros(3), payload=float(payload),
                  provenance=prov, joint_types=tuple(types), link_transforms=np.array(G), base_transform=base_T,
                  joint_offset=np.zeros(n), effort_limit=np.array(eff), velocity_limit=np.array(vel),
                  damping=np.array(damp), friction=np.array(fric))
    except ValueError as exc:
        raise ValueError(f"{src}: {exc}") from None
    M = arm.mass_matrix(np.zeros(n))
    ev = np.linalg.eigvalsh(M)
    if not ev.min() > 1e-12 * max(ev.max(), 1e-300):
        lightest = int(np.argmin(np.diag(M)))
        raise ValueError(f"{src}: the mass matrix is singular (eigenvalues {ev.min():.3g}..{ev.max():.3g}): the body "
                         f"moved by joint {names[lightest]!r} has no mass or inertia about its axis")
    return arm

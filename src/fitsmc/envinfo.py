"""What ``fitsmc info`` reports: the arm preset, the versions, numba's on-disk cache; and the
cores this process may use (:func:`usable_cpus`).

Also the cheap cold-cache test behind the one-time "compiling kernels" notice: a fresh
``pip install`` has no numba cache, and its first run spends ~25 s compiling in silence.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import platform
import sys
from pathlib import Path

#: CPU seconds a cold cache costs the first run (measured: ``fitsmc warmup`` after deleting the
#: cache, 20-30 s on a 2-core machine); shown in the notice
COLD_COMPILE_S = 25
#: the optional packages whose presence ``fitsmc info`` reports (import name, distribution name)
OPTIONAL = (("distributed", "distributed"), ("mujoco", "mujoco"), ("pinocchio", "pin"),
            ("optuna", "optuna"), ("yourdfpy", "yourdfpy"), ("imageio", "imageio"), ("mypy", "mypy"),
            ("nbclient", "nbclient"))
_REQUIRED = ("numpy", "numba", "scipy", "matplotlib", "pydantic", "tqdm")


#: cgroup v2's CPU quota of this process's container ("max" or "<quota> <period>" in microseconds)
CPU_MAX = "/sys/fs/cgroup/cpu.max"


#: cgroup v1's quota and period [us] (quota -1: unlimited)
CFS_QUOTA = ("/sys/fs/cgroup/cpu/cpu.cfs_quota_us", "/sys/fs/cgroup/cpu/cpu.cfs_period_us")


def cpu_quota(path: str = CPU_MAX, v1: tuple = CFS_QUOTA) -> float | None:
    """Cores' worth of CPU time the container may use (cgroup v2 ``cpu.max``, else v1's CFS
    quota), None if unlimited or unknown."""
    try:
        with open(path, encoding="ascii") as f:
            quota, period = f.read().split()[:2]
    except (OSError, ValueError):
        try:
            with open(v1[0], encoding="ascii") as fq, open(v1[1], encoding="ascii") as fp:
                quota, period = fq.read().strip(), fp.read().strip()
        except (OSError, ValueError):
            return None
    if quota in ("max", "-1"):
        return None
    try:
        q, p = float(quota), float(period)
    except ValueError:
        return None
    return q / p if q > 0 and p > 0 else None


def usable_cpus(quota_path: str = CPU_MAX, v1: tuple = CFS_QUOTA, whole=math.floor) -> int:
    """The CPU cores this process may run on: its affinity mask (``os.cpu_count`` where there is
    none), capped by a container's CPU quota rounded by ``whole`` (``math.floor`` by default: 1.5
    cores' worth is 1 for a second process that would share the last core; a worker pool rounds
    up, ``math.ceil``, so that 1.9 cores' worth runs 2 workers)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    q = cpu_quota(quota_path, v1)
    return max(1, min(n, int(whole(q)))) if q is not None else n


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def versions() -> dict:
    """``{"fitsmc", "python", <required packages>, "optional": {name: version or None}}``
    (read from the installed metadata: nothing is imported)."""
    from . import __version__

    out: dict = {"fitsmc": __version__, "python": platform.python_version(), "machine": platform.machine()}
    for name in _REQUIRED:
        out[name] = _version(name)
    out["optional"] = {name: _version(dist) for name, dist in OPTIONAL}
    return out


def _loop_cache():
    """numba's cache object of the simulation loop, or None (JIT disabled, no cache support)."""
    from . import loop

    return getattr(loop.run_loop, "_cache", None)


def cache_state() -> dict:
    """Where numba keeps fitsmc's compiled kernels and how many there are.

    ``dir``: the loop's cache folder (``__pycache__`` beside the sources, or under
    ``NUMBA_CACHE_DIR``); ``kernels``: compiled-kernel index files (``*.nbi``) of fitsmc in that
    tree; ``loop_cached``: whether the simulation loop's current source has a cached build (the
    cold-cache test) and ``loop_joints`` the joint counts it has one for (the loop is compiled
    per count, :func:`fitsmc.loop.joint_count`); ``None`` where numba does not say (JIT disabled).  ``numba_flags``: whether
    the faster comparison of numba's compile flags is in use (:mod:`fitsmc._numba_flags`);
    ``numba_inline``: whether numba inlines without its callee copies (:mod:`fitsmc._numba_inline`)."""
    from ._jit import JIT_DISABLED
    from . import _numba_flags, _numba_inline

    state: dict = {"jit_disabled": JIT_DISABLED, "dir": None, "kernels": None, "loop_cached": None, "loop_joints": None,
                   "numba_cache_dir_env": os.environ.get("NUMBA_CACHE_DIR") or None,
                   "numba_flags": _numba_flags.STATE, "numba_inline": _numba_inline.STATE}
    cache = None if JIT_DISABLED else _loop_cache()
    if cache is None:
        return state
    try:
        folder = Path(cache._cache_path)
        state["dir"] = str(folder)
        index = cache._cache_file._load_index()
        state["loop_cached"] = bool(index)
        # the loop is compiled per joint count (fitsmc.loop.joint_count, its signature's last type)
        state["loop_joints"] = sorted({len(key[0][-1]) for key in index
                                       if isinstance(key, tuple) and key and isinstance(key[0], tuple) and key[0]
                                       and type(key[0][-1]).__name__ == "UniTuple"})
    except Exception:                   # a private numba detail moved: say nothing rather than fail
        return state
    state["kernels"] = sum(len(list(d.glob("*.nbi"))) for d in _package_cache_dirs(folder) if d.is_dir())
    return state


def _package_cache_dirs(loop_dir: Path) -> list:
    """numba's cache folder of every folder of the fitsmc package, given the loop's.

    Beside the sources each package folder has its ``__pycache__``; under ``NUMBA_CACHE_DIR``
    numba names each folder's cache ``<folder name>_<sha1 of its absolute path>`` side by side
    (``numba.core.caching._CacheLocator.get_suitable_cache_subpath``), so counting the loop's
    folder alone missed ``arm/``, ``controller/`` ... ."""
    import hashlib

    pkg = Path(__file__).resolve().parent
    folders = [pkg] + sorted(d for d in pkg.rglob("*") if d.is_dir() and d.name != "__pycache__"
                             and "__pycache__" not in d.parts and any(d.glob("*.py")))
    if loop_dir.name == "__pycache__":
        return [d / "__pycache__" for d in folders]
    base = loop_dir.parent
    return [base / f"{d.name}_{hashlib.sha1(str(os.path.abspath(d)).encode()).hexdigest()}" for d in folders]


def cache_is_cold() -> bool:
    """True when the simulation loop has no cached build for its current source (a first run
    after ``pip install`` or an upgrade): one index read, no compilation."""
    try:
        return cache_state()["loop_cached"] is False
    except Exception:
        return False


def compile_notice(quiet: bool = False, stream=None) -> bool:
    """Print the one-time "compiling kernels" notice when the cache is cold (never with
    ``quiet``, never on later runs: the first run fills the cache).  Returns whether it printed."""
    if quiet or not cache_is_cold():
        return False
    print(f"fitsmc: compiling kernels (first run only, ~{COLD_COMPILE_S} s; 'fitsmc warmup' does it ahead)...",
          file=stream or sys.stderr, flush=True)
    return True


def arm_info(arm, friction=None) -> dict:
    """The arm as plain numbers (SI, JSON-ready): per joint the DH geometry, link mass, centre of
    mass, inertia about it, reflected actuator inertia and range; the tool offset, gravity,
    payload, and the LuGre friction parameters (``friction``: a ``[friction]`` config table; the
    paper's Table 2 defaults when omitted)."""
    import numpy as np

    from .config import FrictionConfig

    def lst(x):
        return np.asarray(x, dtype=float).tolist()

    fr = friction if friction is not None else FrictionConfig()
    joints = []
    for j, jn in enumerate(arm.joint_names):
        a, alpha, d, offset = (float(x) for x in arm.dh[j])
        joints.append({"name": jn, "dh": {"a_m": a, "alpha_rad": alpha, "d_m": d, "offset_rad": offset},
                       "mass_kg": float(arm.mass[j]), "com_m": lst(arm.com[j]), "inertia_kg_m2": lst(arm.inertia[j]),
                       "armature_kg_m2": float(arm.armature[j]),
                       "limits_rad": lst(arm.limits[j])})
    return {"name": arm.name, "joints": joints, "payload_kg": float(arm.payload), "tool_offset_m": lst(arm.tool_offset),
            "gravity_m_s2": lst(arm.gravity_vector),
            "friction": {k: (v if not isinstance(v, float) else float(v)) for k, v in fr.model_dump(mode="json").items()},
            "provenance": {str(k): str(v) for k, v in dict(arm.provenance).items()}}


def info(joints: int = 5, payload: float = 1.0) -> dict:
    """Everything ``fitsmc info --json`` prints: ``arm``, ``versions``, ``cache``."""
    from .arm import ed7220c

    return {"arm": arm_info(ed7220c(joints=joints, payload=payload)), "versions": versions(), "cache": cache_state()}


def info_text(doc: dict) -> str:
    """The human-readable ``fitsmc info`` (angles in degrees, the rest SI)."""
    import math

    arm = doc["arm"]
    L = [f"arm {arm['name']}: {len(arm['joints'])} joints, payload {arm['payload_kg']:g} kg, "
         f"tool offset {arm['tool_offset_m']} m, gravity {arm['gravity_m_s2']} m/s^2"]
    L.append(f"  {'joint':10s} {'mass [kg]':>9s} {'armature':>9s} {'a [m]':>7s} {'alpha[deg]':>10s} {'d [m]':>7s} "
             f"{'limits [deg]':>16s}  inertia diag [kg m^2]")
    for jt in arm["joints"]:
        dh = jt["dh"]
        lo, hi = jt["limits_rad"]
        I = jt["inertia_kg_m2"]
        diag = [I[k][k] for k in range(3)] if isinstance(I[0], list) else I
        L.append(f"  {jt['name']:10s} {jt['mass_kg']:9.4g} {jt['armature_kg_m2']:9.4g} {dh['a_m']:7.4g} "
                 f"{math.degrees(dh['alpha_rad']):10.4g} {dh['d_m']:7.4g} [{math.degrees(lo):6.1f}, {math.degrees(hi):6.1f}]  "
                 + ", ".join(f"{x:.4g}" for x in diag))
    fr = arm["friction"]
    L.append("friction (LuGre, Table 2 defaults): " + ", ".join(f"{k} = {v}" for k, v in fr.items()))
    v = doc["versions"]
    L.append("versions: " + ", ".join(f"{k} {v[k]}" for k in v if k != "optional"))
    L.append("optional: " + ", ".join(f"{k} {ver}" if ver else f"{k} (not installed)" for k, ver in v["optional"].items()))
    c = doc["cache"]
    if c["jit_disabled"]:
        L.append("numba cache: JIT disabled (NUMBA_DISABLE_JIT)")
    else:
        state = {True: "warm", False: "cold: the next run compiles (or run 'fitsmc warmup')", None: "unknown"}[c["loop_cached"]]
        if c["loop_cached"] and c.get("loop_joints"):
            state += f" for {', '.join(map(str, c['loop_joints']))} joints (another count compiles on its first run)"
        L.append(f"numba cache: {c['dir']}; {c['kernels']} compiled kernel indexes; simulation loop {state}")
        L.append(f"numba compile flags: fast comparison {c.get('numba_flags', 'not tried')} "
                 "(fitsmc._numba_flags; FITSMC_NUMBA_FLAGS=numba leaves numba's own)")
        L.append(f"numba inlining: without the callee copies {c.get('numba_inline', 'not tried')} "
                 "(fitsmc._numba_inline; FITSMC_NUMBA_INLINE=numba leaves numba's own)")
    return "\n".join(L)

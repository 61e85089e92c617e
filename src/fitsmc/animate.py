"""Something to look at: the arm moving (``fitsmc animate``) and the 3-D tool path.

:func:`animate` draws a saved run (``result.npz`` of ``fitsmc simulate``, or
:meth:`fitsmc.result.SimResult.save_npz`) as a 3-D matplotlib stick figure: the links from the
arm's forward kinematics (:meth:`fitsmc.arm.Arm.frames`, base to tool point), the reference
pose as a grey ghost, the tool path so far as a trail and the time as text; frames are written
with imageio (GIF through Pillow; MP4 through imageio-ffmpeg, the ``[video]`` extra).

The arm is rebuilt from the config stored in the result (``res.config``: ``[arm]`` is the plant
arm, preset or file, with its payload), so a result file is all it needs; the joint names must
match the result's.  :func:`plot_tool_path` is the static figure of the actual against the
reference tool path (``tool_path.png`` of ``fitsmc simulate`` and the paper report).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: what ``--out`` may end in, and the writer each needs
FORMATS = {".gif": "GIF (Pillow)", ".mp4": "MP4 (imageio-ffmpeg)"}
#: frames per animation at most (fps x duration / speed): beyond it, lower --fps or raise --speed
MAX_FRAMES = 5000
DPI_RANGE = (20, 400)
FPS_MAX = 120.0


class AnimateError(ValueError):
    """Bad input to :func:`animate` (one line naming the argument, the value and the range)."""


def load_result(path):
    """The :class:`~fitsmc.result.SimResult` in ``path`` (an ``.npz``, or a ``fitsmc simulate``
    folder holding ``result.npz``); every failure a one-line ``ValueError`` naming the file."""
    from .result import SimResult

    p = Path(path)
    if p.is_dir():
        if not (p / "result.npz").is_file():
            raise AnimateError(f"{p}: a folder without result.npz (give the result file of 'fitsmc simulate')")
        p = p / "result.npz"
    return SimResult.load_npz(p)


def arm_of_result(res, source: str = "the result"):
    """Rebuild the plant arm of ``res`` from its stored config (``res.config["arm"]``)."""
    from . import config as C
    from .build import build_arm

    if not res.config:
        raise AnimateError(f"{source} carries no config to rebuild the arm from (a result of fitsmc.simulate without "
                           "config=...); pass arm= to fitsmc.animate.animate")
    try:
        cfg = C.parse_config(res.config, source=f"{source} (stored config)")
    except ValueError as exc:
        raise AnimateError(f"{source}: its stored config is not valid here: {exc}") from None
    arm = build_arm(cfg.arm)
    _check_arm(arm, res, source)
    return arm


def _check_arm(arm, res, source):
    if tuple(arm.joint_names) != tuple(res.joint_names):
        raise AnimateError(f"{source} has joints {list(res.joint_names)} but the arm has {list(arm.joint_names)}")


def skeleton(arm, q) -> np.ndarray:
    """The stick figure at ``q`` [rad]: (n + 2, 3) points [m], base, every joint frame origin,
    the tool point (one frame-kinematics call)."""
    R, o = arm.frames(q)
    tool = o[-1] + R[-1] @ np.asarray(arm.tool_offset, dtype=np.float64)
    return np.vstack([o, tool[None]])


def tool_paths(arm, res, idx=None) -> tuple[np.ndarray, np.ndarray]:
    """Actual and reference tool positions (K, 3) [m] at the samples ``idx`` (default all)."""
    idx = np.arange(len(res.time)) if idx is None else np.asarray(idx)
    act = np.array([arm.tool_position(res.q[k]) for k in idx]).reshape(-1, 3)
    ref = np.array([arm.tool_position(res.q_ref[k]) for k in idx]).reshape(-1, 3)
    return act, ref


def _finite_positive(name, value, hi=None):
    ok = (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
          and math.isfinite(value) and value > 0 and (hi is None or value <= hi))
    if not ok:
        rng = f"in (0, {hi:g}]" if hi is not None else "> 0"
        raise AnimateError(f"{name} must be a finite number {rng}, got {value!r}")
    return float(value)


def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """Simulation times of the frames [s]: ``fps`` frames per second of video, ``speed``
    seconds of simulation per second of video, the first at ``t0``, the last at ``t1``."""
    n = int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    if n > MAX_FRAMES:
        raise AnimateError(f"the animation would have {n} frames (fps {fps:g} x {t1 - t0:g} s / speed {speed:g}); the "
                           f"limit is {MAX_FRAMES}: lower --fps or raise --speed")
    t = t0 + np.arange(n) * speed / fps
    if t[-1] < t1 - 1e-12:
        t = np.append(t, t1)
    return t


def _axes_box(points: np.ndarray):
    """Equal-aspect cube [m] around every point of the animation."""
    lo, hi = points.min(0), points.max(0)
    c = 0.5 * (lo + hi)
    r = 0.55 * max(float((hi - lo).max()), 1e-3)
    return [(c[i] - r, c[i] + r) for i in range(3)]


def _writer_check(out: Path):
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise AnimateError(f"--out {out}: unknown extension {out.suffix or '(none)'!r}; use one of "
                           f"{', '.join(FORMATS)}")
    try:
        import imageio  # noqa: F401
    except ImportError:
        from .plant_mujoco import MissingExtraError

        raise MissingExtraError("fitsmc animate needs imageio: pip install imageio") from None
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            from .plant_mujoco import MissingExtraError

            raise MissingExtraError("--out .mp4 needs ffmpeg for imageio, which is not installed: "
                                    "pip install 'fitsmc[video]' (or write a .gif)") from None
    return suffix


def animate(result, out, *, fps: float = 25.0, speed: float = 1.0, dpi: float = 80.0, arm=None,
            t_start: float | None = None, t_end: float | None = None, progress: bool = False) -> dict:
    """Write the animation of a run to ``out`` (``.gif`` or ``.mp4``).

    Parameters
    ----------
    result : SimResult or path
        The run (a path: :func:`load_result`).
    fps : float
        Video frames per second (0, 120].  ``speed``: simulated seconds per video second.
    dpi : float
        Figure resolution [dots per inch], in :data:`DPI_RANGE` (6.4 x 4.8 in figure).
    arm : fitsmc.Arm, optional
        The arm to draw (default: rebuilt from the result's config, :func:`arm_of_result`).
    t_start, t_end : float, optional
        The window of the run to show [s] (default: all of it).

    Returns
    -------
    dict
        ``path``, ``frames`` (count), ``size`` (width, height in pixels), ``fps``, ``t`` (frame times).
    """
    out = Path(out)
    suffix = _writer_check(out)
    fps = _finite_positive("--fps", fps, FPS_MAX)
    speed = _finite_positive("--speed", speed, 1e6)
    dpi = _finite_positive("--dpi", dpi, DPI_RANGE[1])
    if dpi < DPI_RANGE[0]:
        raise AnimateError(f"--dpi must be in [{DPI_RANGE[0]}, {DPI_RANGE[1]}], got {dpi:g}")
    source = "the result"
    if not hasattr(result, "q"):
        source = str(result)
        result = load_result(result)
    res = result
    if len(res.time) < 1:
        raise AnimateError(f"{source} has no samples to draw")
    for key in ("time", "q", "q_ref"):
        bad = ~np.isfinite(np.asarray(getattr(res, key)))
        if np.any(bad):
            k = int(np.argwhere(bad)[0][0])
            raise AnimateError(f"{source}: {key} is not finite at sample {k} (t = {res.time[k]:g} s); nothing to draw there")
    if arm is None:
        arm = arm_of_result(res, source)
    else:
        _check_arm(arm, res, source)
    t0 = float(res.time[0]) if t_start is None else float(t_start)
    t1 = float(res.time[-1]) if t_end is None else float(t_end)
    if not (res.time[0] <= t0 <= t1 <= res.time[-1]) or not (math.isfinite(t0) and math.isfinite(t1)):
        raise AnimateError(f"the window [{t0:g}, {t1:g}] s must lie inside the run [{res.time[0]:g}, {res.time[-1]:g}] s")
    times = frame_times(t0, t1, fps, speed)
    # the sample at or before each frame time (the log is on a uniform grid)
    idx = np.clip(np.searchsorted(res.time, times + 1e-12, side="right") - 1, 0, len(res.time) - 1)
    if not out.parent.is_dir():
        raise AnimateError(f"--out {out}: the folder {out.parent} does not exist")
    if out.is_dir():
        raise AnimateError(f"--out {out}: is a directory; give a file name ending in .gif or .mp4")
    # the trail is drawn at every sample between frames, so a fast move leaves no gaps
    trail_idx = np.arange(idx[0], idx[-1] + 1, max(1, (idx[-1] - idx[0]) // 2000 or 1))
    trail, trail_ref = tool_paths(arm, res, trail_idx)
    bodies = np.array([skeleton(arm, res.q[k]) for k in idx])
    ghosts = np.array([skeleton(arm, res.q_ref[k]) for k in idx])
    box = _axes_box(np.vstack([bodies.reshape(-1, 3), ghosts.reshape(-1, 3), trail, trail_ref]))

    from .plots import PALETTE, _plt

    plt = _plt()
    fig = plt.figure(figsize=(6.4, 4.8), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_zlim(*box[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    name = res.config.get("name", "run") if isinstance(res.config, dict) else "run"
    ax.set_title(f"{name}: {arm.name} ({res.status})", fontsize=9)
    ax.plot(*trail_ref.T, color="0.6", lw=0.8, ls="--", label="reference tool path")
    ghost, = ax.plot([], [], [], color="0.55", lw=3, alpha=0.45, marker="o", ms=4, label="reference pose")
    body, = ax.plot([], [], [], color=PALETTE[0], lw=3.5, marker="o", ms=5, mfc="k", label="arm")
    path_line, = ax.plot([], [], [], color=PALETTE[1], lw=1.4, label="tool path")
    stamp = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()

    from tqdm.auto import tqdm

    import imageio.v2 as iio

    from .io import atomic_path

    kw = {"fps": fps, "macro_block_size": 2, "codec": "libx264", "quality": 7} if suffix == ".mp4" else \
        {"duration": 1.0 / fps, "loop": 0}
    size = None
    with atomic_path(out) as tmp:
        with iio.get_writer(tmp, format=suffix[1:].upper() if suffix == ".gif" else "FFMPEG", mode="I", **kw) as w:
            for f in tqdm(range(len(times)), desc="animate", unit="frame", disable=not progress, leave=False):
                body.set_data_3d(*bodies[f].T)
                ghost.set_data_3d(*ghosts[f].T)
                upto = trail_idx <= idx[f]
                path_line.set_data_3d(*trail[upto].T)
                stamp.set_text(f"t = {times[f]:.3f} s")
                fig.canvas.draw()
                img = np.asarray(fig.canvas.buffer_rgba())[..., :3]
                # even sizes for yuv420p video
                img = img[: img.shape[0] // 2 * 2, : img.shape[1] // 2 * 2]
                size = (img.shape[1], img.shape[0])
                w.append_data(np.ascontiguousarray(img))  # type: ignore[attr-defined]
    plt.close(fig)
    return {"path": out, "frames": len(times), "size": size, "fps": fps, "t": times}


def plot_tool_path(res, arm, path, *, title=None):
    """The tool path in 3-D, actual against reference [mm], and the tool error over time."""
    from .plots import PALETTE, _finish, _plt

    _check_arm(arm, res, "the result")
    plt = _plt()
    K = len(res.time)
    # at most ~2000 points per curve (forward kinematics per sample is a Python call)
    idx = np.unique(np.linspace(0, max(K - 1, 0), min(K, 2000)).astype(int)) if K else np.zeros(0, dtype=int)
    act, ref = tool_paths(arm, res, idx)
    fig = plt.figure(figsize=(10, 4.4))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    a, r = act * 1e3, ref * 1e3
    ax.plot(*r.T, color="0.45", ls="--", lw=1.1, label="reference")
    ax.plot(*a.T, color=PALETTE[0], lw=1.5, label="actual")
    if len(a):
        ax.scatter(*a[0], color="k", s=14, label="start")
        ax.scatter(*a[-1], color=PALETTE[1], s=18, label="end")
        # a step reference is one point: mark where the reference ends
        ax.scatter(*r[-1], color="0.3", marker="x", s=30, label="reference end")
    box = _axes_box(np.vstack([a, r]) if len(a) else np.zeros((1, 3)))
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_zlim(*box[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title("tool path")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    err = np.linalg.norm(act - ref, axis=1) * 1e3
    ax2.plot(res.time[idx], err, color=PALETTE[0], lw=1.3)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("|p(q) - p(q_d)| [mm]")
    ax2.set_title("tool position error")
    return _finish(fig, path, title or f"{res.config.get('name', 'run') if isinstance(res.config, dict) else 'run'}: "
                   "tool path (forward kinematics of q and q_d)")


def cmd_animate(args) -> int:
    """``fitsmc animate RESULT --out FILE [--fps --speed --dpi]`` (the CLI's dispatch target)."""
    info = animate(args.result, args.out, fps=args.fps, speed=args.speed, dpi=args.dpi, progress=not args.quiet)
    w, h = info["size"]
    print(f"wrote {info['path']} ({info['frames']} frames, {w}x{h} px, {info['fps']:g} fps, "
          f"t = {info['t'][0]:.3f}..{info['t'][-1]:.3f} s)")
    return 0

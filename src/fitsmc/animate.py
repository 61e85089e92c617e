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
import os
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
            # a compare folder holds result_<controller>.npz, a reproduce folder with_red.npz
            others = sorted(x.name for x in p.glob("*.npz"))
            hint = f"; it holds {', '.join(others[:6])}{' ...' if len(others) > 6 else ''}: give one" if others else ""
            raise AnimateError(f"{p}: a folder without result.npz (give the result file of 'fitsmc simulate'){hint}")
        p = p / "result.npz"
    return SimResult.load_npz(p)


def arm_of_result(res, source: str = "the result"):
    """Rebuild the plant arm of ``res`` from its stored config (``res.config["arm"]``)."""
    from . import config as C
    from .build import build_arm

    if not res.config:
        raise AnimateError(f"{source} carries no config to rebuild the arm from (a result of fitsmc.simulate without "
                           "config=...); pass arm= to fitsmc.animate.animate")
    arm_table = res.config.get("arm", {})
    try:
        # only the arm is drawn: a stored config whose other tables an older or newer fitsmc
        # wrote differently (a renamed key, a new table) still animates
        cfg = C.parse_config({"arm": arm_table}, source=f"{source} (stored config)")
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


#: frame renderers: the 3-D matplotlib stick figure, or MuJoCo's offscreen OpenGL renderer (headless
#: through EGL: MUJOCO_GL=egl, set here when unset and there is no display)
RENDERERS = ("matplotlib", "mujoco")


def animate(result, out, *, fps: float = 25.0, speed: float = 1.0, dpi: float = 80.0, arm=None,
            t_start: float | None = None, t_end: float | None = None, progress: bool = False,
            renderer: str = "matplotlib") -> dict:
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
    renderer : {"matplotlib", "mujoco"}
        The stick figure drawn by matplotlib (default), or the same figure as shaded capsules
        over a floor by MuJoCo's offscreen renderer (needs MuJoCo and an OpenGL context: EGL
        headless).

    Returns
    -------
    dict
        ``path``, ``frames`` (count), ``size`` (width, height in pixels), ``fps``, ``t`` (frame times).
    """
    out = Path(out)
    # where the file would go, before what it is: a folder or a path through a file is no .gif
    if out.is_dir():
        raise AnimateError(f"--out {out}: is a directory; give a file name ending in .gif or .mp4")
    if out.parent.exists() and not out.parent.is_dir():
        raise AnimateError(f"--out {out}: {out.parent} is a file, not a folder")
    suffix = _writer_check(out)
    if renderer not in RENDERERS:
        raise AnimateError(f"--renderer must be one of {', '.join(RENDERERS)}, got {renderer!r}")
    fps = _finite_positive("--fps", fps, FPS_MAX)
    speed = _finite_positive("--speed", speed, 1e6)
    # one message for every bad dpi (NaN, 0, 5 or 1e6): the range that is accepted
    ok = (not isinstance(dpi, bool) and isinstance(dpi, (int, float, np.integer, np.floating))
          and math.isfinite(dpi) and DPI_RANGE[0] <= dpi <= DPI_RANGE[1])
    if not ok:
        raise AnimateError(f"--dpi must be a finite number in [{DPI_RANGE[0]}, {DPI_RANGE[1]}], got {dpi!r}")
    dpi = float(dpi)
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

    name = res.config.get("name", "run") if isinstance(res.config, dict) else "run"
    title = f"{name}: {arm.name} ({res.status})"
    draw = _MujocoFrames if renderer == "mujoco" else _MatplotlibFrames
    frames = draw(bodies, ghosts, trail, trail_ref, trail_idx, idx, times, box, dpi, title)

    from tqdm.auto import tqdm

    import imageio.v2 as iio

    from .io import atomic_path

    kw = {"fps": fps, "macro_block_size": 2, "codec": "libx264", "quality": 7} if suffix == ".mp4" else \
        {"duration": 1.0 / fps, "loop": 0}
    size = None
    try:
        with atomic_path(out) as tmp:
            with iio.get_writer(tmp, format=suffix[1:].upper() if suffix == ".gif" else "FFMPEG", mode="I",
                                **kw) as w:
                for f in tqdm(range(len(times)), desc="animate", unit="frame", disable=not progress, leave=False):
                    img = frames.draw(f)
                    # even sizes for yuv420p video
                    img = img[: img.shape[0] // 2 * 2, : img.shape[1] // 2 * 2]
                    size = (img.shape[1], img.shape[0])
                    w.append_data(np.ascontiguousarray(img))  # type: ignore[attr-defined]
    finally:
        frames.close()
    return {"path": out, "frames": len(times), "size": size, "fps": fps, "t": times}


def _equal_3d(ax, box, unit: str) -> None:
    """A 3-D axes over ``box`` ((lo, hi) per axis) with equal scales and x/y/z labels in ``unit``."""
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_zlim(*box[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_zlabel(f"z [{unit}]")


def plot_tool_path(res, arm, path, *, title=None):
    """The tool path in 3-D, actual against reference [mm], and the tool error over time."""
    from matplotlib.figure import Figure

    from .plots import PALETTE, _finish

    _check_arm(arm, res, "the result")
    K = len(res.time)
    # at most ~2000 points per curve (forward kinematics per sample is a Python call)
    idx = np.unique(np.linspace(0, max(K - 1, 0), min(K, 2000)).astype(int)) if K else np.zeros(0, dtype=int)
    act, ref = tool_paths(arm, res, idx)
    fig = Figure(figsize=(10, 4.4))         # no pyplot: the backend and rcParams stay the user's
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    a, r = act * 1e3, ref * 1e3
    ax.plot(*r.T, color="0.45", ls="--", lw=1.1, label="reference")
    ax.plot(*a.T, color=PALETTE[0], lw=1.5, label="actual")
    if len(a):
        ax.scatter(*a[0], color="k", s=14, label="start")
        ax.scatter(*a[-1], color=PALETTE[1], s=18, label="end")
        # a step reference is one point: mark where the reference ends
        ax.scatter(*r[-1], color="0.3", marker="x", s=30, label="reference end")
    _equal_3d(ax, _axes_box(np.vstack([a, r]) if len(a) else np.zeros((1, 3))), "mm")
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
    info = animate(args.result, args.out, fps=args.fps, speed=args.speed, dpi=args.dpi, progress=not args.quiet,
                   renderer=args.renderer)
    w, h = info["size"]
    print(f"wrote {info['path']} ({info['frames']} frames, {w}x{h} px, {info['fps']:g} fps, "
          f"t = {info['t'][0]:.3f}..{info['t'][-1]:.3f} s)")
    return 0


class _MatplotlibFrames:
    """The stick figure in a 3-D matplotlib axes, one RGB frame per :meth:`draw`."""

    def __init__(self, bodies, ghosts, trail, trail_ref, trail_idx, idx, times, box, dpi, title):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from .plots import PALETTE

        self.b, self.g, self.trail, self.trail_idx, self.idx, self.times = bodies, ghosts, trail, trail_idx, idx, times
        # a plain Figure on its own Agg canvas (frames are pixels): pyplot's backend is not touched
        self.fig = fig = Figure(figsize=(6.4, 4.8), dpi=dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(projection="3d")
        _equal_3d(ax, box, "m")
        ax.set_title(title, fontsize=9)
        ax.plot(*trail_ref.T, color="0.6", lw=0.8, ls="--", label="reference tool path")
        self.ghost, = ax.plot([], [], [], color="0.55", lw=3, alpha=0.45, marker="o", ms=4, label="reference pose")
        self.body, = ax.plot([], [], [], color=PALETTE[0], lw=3.5, marker="o", ms=5, mfc="k", label="arm")
        self.path, = ax.plot([], [], [], color=PALETTE[1], lw=1.4, label="tool path")
        self.stamp = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
        fig.tight_layout()

    def draw(self, f):
        self.body.set_data_3d(*self.b[f].T)
        self.ghost.set_data_3d(*self.g[f].T)
        upto = self.trail_idx <= self.idx[f]
        self.path.set_data_3d(*self.trail[upto].T)
        self.stamp.set_text(f"t = {self.times[f]:.3f} s")
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3]

    def close(self):
        self.fig = None


class _MujocoFrames:
    """The same stick figure drawn by MuJoCo's offscreen renderer: capsules between the joint
    origins (from fitsmc's forward kinematics, added to the scene as decoration geoms), the
    reference pose translucent, the tool path as thin capsules, over a floor; the time is
    written onto the image with Pillow."""

    _ARM = np.array([0.0, 0.447, 0.698, 1.0], dtype=np.float32)       # PALETTE[0]
    _GHOST = np.array([0.75, 0.75, 0.75, 0.5], dtype=np.float32)
    _PATH = np.array([0.835, 0.369, 0.0, 1.0], dtype=np.float32)       # PALETTE[1]
    _JOINT = np.array([0.1, 0.1, 0.1, 1.0], dtype=np.float32)

    def __init__(self, bodies, ghosts, trail, trail_ref, trail_idx, idx, times, box, dpi, title):
        if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
            os.environ["MUJOCO_GL"] = "egl"       # headless; read when mujoco is first imported
        from .plant_mujoco import import_mujoco

        self.mj = mj = import_mujoco()
        self.b, self.g, self.trail, self.trail_idx, self.idx, self.times = bodies, ghosts, trail, trail_idx, idx, times
        lo = np.array([b[0] for b in box])
        hi = np.array([b[1] for b in box])
        self.span = float((hi - lo).max())
        w, h = int(round(6.4 * dpi)), int(round(4.8 * dpi))
        floor_z = float(min(bodies[..., 2].min(), ghosts[..., 2].min(), 0.0))
        xml = (f'<mujoco><visual><global offwidth="{w}" offheight="{h}"/><quality shadowsize="2048"/></visual>'
               '<asset><texture name="grid" type="2d" builtin="checker" rgb1=".92 .92 .92" rgb2=".82 .82 .82" '
               'width="256" height="256"/><material name="grid" texture="grid" texrepeat="8 8"/></asset>'
               f'<worldbody><light pos="0 0 {3 * self.span + 1:g}" dir="0 0 -1" directional="true"/>'
               f'<geom type="plane" size="{2 * self.span:g} {2 * self.span:g} 0.01" pos="0 0 {floor_z - 0.01:g}" '
               'material="grid"/></worldbody></mujoco>')
        try:
            self.model = mj.MjModel.from_xml_string(xml)
            self.data = mj.MjData(self.model)
            mj.mj_forward(self.model, self.data)
            self.r = mj.Renderer(self.model, h, w, max_geom=4000)
        except Exception as exc:                 # no OpenGL context here (EGL/OSMesa/GLFW missing)
            raise AnimateError(f"--renderer mujoco: MuJoCo's offscreen renderer is not available here "
                               f"({type(exc).__name__}: {str(exc)[:160]}); try MUJOCO_GL=egl or osmesa, or the "
                               "default --renderer matplotlib") from None
        cam = mj.MjvCamera()
        cam.lookat[:] = 0.5 * (lo + hi)
        cam.distance = 1.7 * self.span
        cam.azimuth = 135.0
        cam.elevation = -25.0
        self.cam = cam
        self.title = title
        self.radius = 0.02 * self.span

    def _capsule(self, a, b, radius, rgba):
        scn = self.r.scene
        if scn.ngeom >= scn.maxgeom or not np.linalg.norm(b - a) > 1e-9:
            return
        g = scn.geoms[scn.ngeom]
        mj = self.mj
        mj.mjv_initGeom(g, mj.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba)
        mj.mjv_connector(g, mj.mjtGeom.mjGEOM_CAPSULE, radius, np.asarray(a, float), np.asarray(b, float))
        scn.ngeom += 1

    def _sphere(self, p, radius, rgba):
        scn = self.r.scene
        if scn.ngeom >= scn.maxgeom:
            return
        mj = self.mj
        mj.mjv_initGeom(scn.geoms[scn.ngeom], mj.mjtGeom.mjGEOM_SPHERE, np.full(3, radius), np.asarray(p, float),
                        np.eye(3).ravel(), rgba)
        scn.ngeom += 1

    def draw(self, f):
        self.r.update_scene(self.data, camera=self.cam)
        for pts, rgba, rad in ((self.g[f], self._GHOST, 0.8 * self.radius), (self.b[f], self._ARM, self.radius)):
            for a, b in zip(pts[:-1], pts[1:]):
                self._capsule(a, b, rad, rgba)
            if rgba is self._ARM:
                for p in pts[:-1]:
                    self._sphere(p, 1.25 * rad, self._JOINT)
        tr = self.trail[self.trail_idx <= self.idx[f]]
        step = max(1, len(tr) // 400)
        tr = tr[::step]
        for a, b in zip(tr[:-1], tr[1:]):
            self._capsule(a, b, 0.25 * self.radius, self._PATH)
        img = self.r.render().copy()
        from PIL import Image, ImageDraw

        im = Image.fromarray(img)
        d = ImageDraw.Draw(im)
        d.text((8, 6), f"{self.title}   t = {self.times[f]:.3f} s", fill=(255, 255, 255))
        return np.asarray(im)

    def close(self):
        self.r.close()

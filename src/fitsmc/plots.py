"""Figures people would rather look at than read (matplotlib :class:`~matplotlib.figure.Figure` objects).

One consistent style: a colour per joint (colour-blind-safe Okabe-Ito palette), reference
dashed in grey, units on every axis, degrees and millimetres only here at the edge, legends below
the panels.  Notebook-safe: every function returns a :class:`matplotlib.figure.Figure` (saved only
when given a path; :func:`figure_formats` picks PNG/SVG/PDF), built without pyplot, inside a
style context: the backend and the global ``rcParams`` are never changed.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import math
from pathlib import Path

from typing import TYPE_CHECKING, Callable, Iterable, Iterator, Mapping, Sequence, TypeVar, Union

import numpy as np

from .io import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .result import SimResult

PathLike = Union[str, Path]
_F = TypeVar("_F", bound=Callable)

PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]
RAD2DEG = 180.0 / math.pi


#: the house style, applied inside :func:`style` (a ``matplotlib.rc_context``) only: the global
#: rcParams and the backend of the caller (a notebook's inline backend) are never changed
STYLE = {
    "figure.dpi": 110, "savefig.dpi": 150, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False, "font.size": 9,
    "axes.titlesize": 10, "legend.fontsize": 8, "legend.frameon": False,
}
#: the figure formats :func:`save_figure` accepts (``--figure-format``)
FIGURE_FORMATS = ("png", "svg", "pdf")
_FORMATS: contextvars.ContextVar = contextvars.ContextVar("fitsmc_figure_formats", default=None)


def style():  # -> a matplotlib rc_context
    """The house style as a context manager (``with fitsmc.plots.style(): ...``)."""
    import matplotlib

    return matplotlib.rc_context(STYLE)


def styled(fn: _F) -> _F:
    """Run a plotting function inside :func:`style` (its artists read the style when created)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with style():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def parse_figure_formats(text: str) -> tuple[str, ...]:
    """``"png,svg"`` -> ``("png", "svg")``; a ``ValueError`` naming the bad entry otherwise."""
    names = [x.strip().lower() for x in str(text).split(",") if x.strip()]
    if not names:
        raise ValueError(f"--figure-format {text!r}: give one or more of {', '.join(FIGURE_FORMATS)}, comma-separated")
    for x in names:
        if x not in FIGURE_FORMATS:
            raise ValueError(f"--figure-format: {x!r} is not one of {', '.join(FIGURE_FORMATS)}")
    return tuple(dict.fromkeys(names))


def figure_files(stems: Iterable[str], formats: Iterable[str] | None = None) -> list[str]:
    """The file names that saving the figures ``stems`` writes: ``stem.fmt`` for each of
    ``formats`` (default: the active :func:`figure_formats`, else png), for the messages and
    reports that list them."""
    fmts = tuple(formats) if formats is not None else (_FORMATS.get() or ("png",))
    return [f"{stem}.{fmt}" for stem in stems for fmt in fmts]


@contextlib.contextmanager
def figure_formats(formats: Iterable[str] | None) -> Iterator[None]:
    """Within this context, every figure saved through a path is written in each of ``formats``
    (the path's suffix replaced), e.g. ``with figure_formats(("png", "pdf")): plot_result(r, "a.png")``
    writes ``a.png`` and ``a.pdf``.  Outside it, a path's own suffix (default ``.png``) decides."""
    token = _FORMATS.set(tuple(formats) if formats is not None else None)
    try:
        yield
    finally:
        _FORMATS.reset(token)


def new_figure(figsize=(9.0, 6.0), **subplots_kw):
    """``(Figure, axes)``: a :class:`matplotlib.figure.Figure` that pyplot does not manage (no
    backend is touched, nothing to close; a notebook displays it as the cell's value)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    if subplots_kw.pop("none", False):
        return fig, None
    return fig, fig.subplots(**subplots_kw)


class _Figures:
    """What :func:`_plt` returns: the one pyplot call our figure code used, on plain Figures."""

    @staticmethod
    def subplots(nrows=1, ncols=1, *, figsize=(9.0, 6.0), **kw):
        return new_figure(figsize, nrows=nrows, ncols=ncols, **kw)


def _plt():
    return _Figures()


def save_figure(fig: "Figure", path: PathLike) -> list[Path]:
    """Save ``fig`` atomically under ``path`` in each active format (:func:`figure_formats`; else
    the path's suffix, ``.png`` without one); returns the paths written."""
    path = Path(path)
    formats = _FORMATS.get()
    own = formats is None and bool(path.suffix)
    if formats is None:
        formats = (path.suffix[1:].lower() or "png",)
    written = []
    for fmt in formats:
        # a path whose own suffix decides is written under exactly that name (plot(r, "a.JPG"))
        target = path if own else path.with_suffix(f".{fmt}") if path.suffix else path.with_name(f"{path.name}.{fmt}")
        with atomic_path(target) as tmp:      # the format is explicit: the temporary name has none
            fig.savefig(tmp, format=fmt)
        written.append(target)
    return written


def _finish(fig, path=None, title=None):
    """Title and layout of a finished figure; saved when ``path`` is given.  Returns the Figure."""
    if title:
        fig.suptitle(title, fontsize=11)
    if not fig.legends:                   # legend_below has laid the figure out around its legend
        fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def pretty(name: str) -> str:
    return name.replace("_", " ")


def joint_grid(n: int, plt=None, *, sharex=True, height=2.2, width=9.0):
    """``(Figure, axes)``: one panel per joint, two columns (unused panels hidden)."""
    cols = 2 if n > 1 else 1
    rows = int(math.ceil(n / cols))
    fig, axes = new_figure((width, height * rows + 0.8), nrows=rows, ncols=cols, sharex=sharex, squeeze=False)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def legend_below(fig, axes, *, ncol=None) -> None:
    """One legend for the whole figure, below the panels (never over the data); entries are
    collected from ``axes`` (first occurrence of each label)."""
    handles, labels = {}, []
    for ax in np.atleast_1d(axes).ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab and not lab.startswith("_") and lab not in handles:
                handles[lab] = h
                labels.append(lab)
    top = 0.95 if fig._suptitle is not None else 1.0
    if not labels:
        fig.tight_layout(rect=(0, 0, 1, top))
        return
    ncol = ncol or min(len(labels), 4)
    fig.legend([handles[k] for k in labels], labels, loc="lower center", ncol=ncol, bbox_to_anchor=(0.5, 0.0),
               frameon=False)
    # room for the legend's rows: about 0.3 in each
    rows = math.ceil(len(labels) / ncol)
    fig.tight_layout(rect=(0, min(0.3 * rows / fig.get_figheight() + 0.01, 0.3), 1, top))


def _need_samples(res, what: str) -> None:
    if len(res.time) < 2:
        raise ValueError(f"{what}: the result has {len(res.time)} samples (status {res.status!r}); a plot needs at least 2")


def drive_torque(res: "SimResult") -> np.ndarray:
    """The drive torque: ``res.tau`` without the actuator's external disturbance (logged as
    signal ``disturbance``), i.e. what the motor applies."""
    d = res.signals.get("disturbance")
    return res.tau - d if d is not None else res.tau


@styled
def plot_result(res: "SimResult", path: PathLike | None = None, *, t_max: float | None = None,
                title: str | None = None) -> "Figure":
    """Six-panel overview of a run (a :class:`matplotlib.figure.Figure`; saved when ``path`` is given).

    Position vs reference, tracking error e = q - q_d, velocity (true vs observer estimate),
    friction (true vs estimate), drive torque (applied, and commanded before the actuator's
    limits when logged as signal ``tau_command``) and the external disturbance (when the
    actuator has one).  One colour per joint; the joint legend sits below the panels."""
    _need_samples(res, "plot_result")
    t = res.time
    m = slice(None) if t_max is None else t <= t_max
    fig, axes = new_figure((10, 8.4), nrows=3, ncols=2, sharex=True, squeeze=False)
    colours = [PALETTE[j % len(PALETTE)] for j in range(res.n)]
    ax = axes[0, 0]
    for j, jn in enumerate(res.joint_names):
        ax.plot(t[m], res.q[m, j] * RAD2DEG, color=colours[j], lw=1.4, label=pretty(jn))
        ax.plot(t[m], res.q_ref[m, j] * RAD2DEG, color=colours[j], lw=0.9, ls="--", alpha=0.6)
    ax.set_ylabel("joint angle [deg]")
    ax.set_title("position (dashed: reference)")
    ax = axes[0, 1]
    for j in range(res.n):
        ax.plot(t[m], (res.q[m, j] - res.q_ref[m, j]) * RAD2DEG, color=colours[j], lw=1.2)
    ax.set_ylabel("error q - q_d [deg]")
    ax.set_title("tracking error")
    ax = axes[1, 0]
    for j in range(res.n):
        ax.plot(t[m], res.qd[m, j], color=colours[j], lw=1.4)
        ax.plot(t[m], res.qd_hat[m, j], color=colours[j], lw=0.9, ls=":", alpha=0.9)
    ax.set_ylabel("joint velocity [rad/s]")
    ax.set_title("velocity (dotted: observer estimate)")
    ax = axes[1, 1]
    for j in range(res.n):
        ax.plot(t[m], res.friction[m, j], color=colours[j], lw=1.4)
        ax.plot(t[m], res.friction_hat[m, j], color=colours[j], lw=0.9, ls=":")
    ax.set_ylabel("friction torque [N m]")
    ax.set_title("friction (dotted: estimate)")
    ax = axes[2, 0]
    drive = drive_torque(res)
    cmd = res.signals.get("tau_command")
    for j in range(res.n):
        ax.plot(t[m], drive[m, j], color=colours[j], lw=1.2)
        if cmd is not None:
            ax.plot(t[m], cmd[m, j], color=colours[j], lw=0.8, ls="--", alpha=0.8)
    ax.set_ylabel("drive torque [N m]")
    ax.set_title("applied drive torque" + (" (dashed: commanded, before the limits)" if cmd is not None else ""))
    ax = axes[2, 1]
    d = res.signals.get("disturbance")
    if d is not None:
        for j in range(res.n):
            ax.plot(t[m], d[m, j], color=colours[j], lw=1.2)
        ax.set_ylabel("disturbance [N m]")
        ax.set_title("external disturbance torque (not in the drive torque)")
    elif cmd is not None and not np.array_equal(cmd[m], drive[m]):
        for j in range(res.n):
            ax.plot(t[m], cmd[m, j] - drive[m, j], color=colours[j], lw=1.2)
        ax.set_ylabel("commanded - applied [N m]")
        ax.set_title("torque cut by the actuator's limits")
    else:
        ax.set_visible(False)
    for ax in axes[2]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title or f"{res.config.get('name', 'run')}: {res.status}", fontsize=11)
    legend_below(fig, axes[0, 0], ncol=min(res.n, 6))
    return _finish_saved(fig, path)


def _finish_saved(fig, path):
    if path is not None:
        save_figure(fig, path)
    return fig


@styled
def plot_step_responses(res: "SimResult", path: PathLike | None = None, *, joints: Sequence[str] | None = None,
                        labels: Sequence[str] | None = None, t_max: float = 1.0, metrics: Mapping | None = None,
                        title: str | None = None) -> "Figure":
    """Paper Fig. 4: each joint's position against its step, with the 2 % band and the
    settling/rise times marked when ``metrics`` ({joint: step_info dict}) is given.  Returns the
    Figure (saved when ``path`` is given)."""
    _need_samples(res, "plot_step_responses")
    idx = list(range(res.n)) if joints is None else [res.joint_names.index(j) for j in joints]
    labels = labels or [pretty(res.joint_names[j]) for j in idx]
    fig, axes = joint_grid(len(idx))
    t = res.time
    m = t <= t_max
    for ax, j, lab in zip(axes, idx, labels):
        c = PALETTE[j % len(PALETTE)]
        y0 = res.q[0, j]
        yf = res.q_ref[-1, j]
        amp = yf - y0
        ax.axhspan((yf - 0.02 * abs(amp)) * RAD2DEG, (yf + 0.02 * abs(amp)) * RAD2DEG, color="0.85", alpha=0.6, lw=0, label="±2 % band")
        ax.plot(t[m], res.q_ref[m, j] * RAD2DEG, color="0.45", ls="--", lw=1.0, label="reference")
        ax.plot(t[m], res.q[m, j] * RAD2DEG, color=c, lw=1.6, label="joint angle")
        if metrics is not None and lab in metrics:
            st = metrics[lab].get("settling_time_s")
            if st is not None and np.isfinite(st) and st <= t_max:
                ax.axvline(st, color=c, lw=0.8, ls=":")
                ax.annotate(f"t_s = {st:.3f} s", (st, (y0 + 0.5 * amp) * RAD2DEG), xytext=(6, 0),
                            textcoords="offset points", fontsize=8, color=c)
            os_ = metrics[lab].get("overshoot_pct")
            if os_ is not None and np.isfinite(os_):
                # in the corner the response leaves: bottom for a step up, top for a step down
                ax.text(0.98, 0.06 if amp >= 0 else 0.94, f"overshoot {os_:.2f} %", transform=ax.transAxes,
                        ha="right", va="bottom" if amp >= 0 else "top", fontsize=8)
        ax.set_title(lab)
        ax.set_ylabel("angle [deg]")
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=11)
    legend_below(fig, axes[:1], ncol=3)
    return _finish_saved(fig, path)


@styled
def plot_joint_series(res: "SimResult", path: PathLike | None = None, series: np.ndarray | None = None, *,
                      ylabel: str, joints: Sequence[str] | None = None, labels: Sequence[str] | None = None,
                      t_max: float | None = None, title: str | None = None, overlay: np.ndarray | None = None,
                      overlay_label: str | None = None, series_label: str | None = None, scale: float = 1.0,
                      zoom_from: float | None = None, error_label: str | None = None) -> "Figure":
    """One row per joint of ``series`` (K, n), optionally with ``overlay`` dotted on top.

    A second column (linear axes, never a symlog scale that draws a fake corner) shows either a
    zoom on ``t >= zoom_from`` (for a wide range: a large transient then a small residual) or,
    with an ``overlay``, the error ``overlay - series`` (``error_label``) where the two curves
    overlap.  Returns the Figure (saved when ``path`` is given)."""
    _need_samples(res, "plot_joint_series")
    if series is None:
        raise TypeError("plot_joint_series: give series, a (samples, joints) array")
    series = np.asarray(series, dtype=float)
    if series.shape != res.q.shape:
        raise ValueError(f"plot_joint_series: series must have shape {res.q.shape} (samples, joints), got {series.shape}")
    if overlay is not None and np.shape(overlay) != res.q.shape:
        raise ValueError(f"plot_joint_series: overlay must have shape {res.q.shape}, got {np.shape(overlay)}")
    idx = list(range(res.n)) if joints is None else [res.joint_names.index(j) for j in joints]
    labels = labels or [pretty(res.joint_names[j]) for j in idx]
    t = res.time
    m = np.ones(t.shape, bool) if t_max is None else t <= t_max
    second = "zoom" if zoom_from is not None else ("error" if overlay is not None else None)
    if second is None:
        fig, axes = joint_grid(len(idx))
        pairs: list = [(ax, None) for ax in axes]
    else:
        fig, grid = new_figure((10, 1.75 * len(idx) + 1.0), nrows=len(idx), ncols=2, sharex="col", squeeze=False)
        pairs = [(grid[i, 0], grid[i, 1]) for i in range(len(idx))]
    for (ax, ax2), j, lab in zip(pairs, idx, labels):
        c = PALETTE[j % len(PALETTE)]
        y = series[:, j] * scale
        ax.plot(t[m], y[m], color=c, lw=1.4, label=series_label)
        if overlay is not None:
            ax.plot(t[m], overlay[m, j] * scale, color="k", lw=0.9, ls=":", label=overlay_label)
        ax.set_title(lab)
        ax.set_ylabel(ylabel)
        if second == "zoom":
            z = m & (t >= zoom_from)
            ax2.plot(t[z], y[z], color=c, lw=1.2)
            ax2.set_title(f"{lab}: zoom, t >= {zoom_from:g} s")
            ax.axvspan(zoom_from, t[m][-1] if m.any() else zoom_from, color="0.95", lw=0, zorder=0)
        elif second == "error":
            ax2.plot(t[m], (np.asarray(overlay)[m, j] - series[m, j]) * scale, color=c, lw=1.0)
            ax2.axhline(0.0, color="0.5", lw=0.6)
            ax2.set_title(f"{lab}: {error_label or 'estimate - true'}")
    last = [p for p in pairs[-1] if p is not None] + ([pairs[-2][0]] if second is None and len(pairs) > 1 else [])
    for ax in last:
        ax.set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=11)
    legend_below(fig, pairs[0][0], ncol=2)
    return _finish_saved(fig, path)


@styled
def plot_compare(results: Mapping[str, "SimResult"], joint: str, path: PathLike | None = None, *, t_max: float = 1.0,
                 title: str | None = None, label: str | None = None) -> "Figure":
    """Paper Figs. 9-10: one joint's step response under several variants (dict label -> result).

    Three panels: the responses, |e| on a log scale, and each variant minus the first (the
    curves of the first panel lie on top of one another).  Returns the Figure."""
    fig, (ax, ax2, ax3) = new_figure((12, 4.2), nrows=1, ncols=3)
    styles = ["-", "--", "-.", ":"]
    first = None
    if not results:
        raise ValueError("plot_compare: give at least one result")
    for k, (name, res) in enumerate(results.items()):
        _need_samples(res, f"plot_compare ({name})")
        if joint not in res.joint_names:
            raise ValueError(f"plot_compare: joint {joint!r} is not one of {', '.join(res.joint_names)} ({name})")
        j = res.joint_names.index(joint)
        t = res.time
        m = t <= t_max
        c = PALETTE[k % len(PALETTE)]
        ax.plot(t[m], res.q[m, j] * RAD2DEG, color=c, lw=1.5, ls=styles[k % 4], label=name)
        e = np.abs(res.q[:, j] - res.q_ref[:, j]) * RAD2DEG
        ax2.semilogy(t[m], np.maximum(e[m], 1e-6), color=c, lw=1.3, ls=styles[k % 4])
        if k == 0:
            ax.plot(t[m], res.q_ref[m, j] * RAD2DEG, color="0.5", lw=0.9, ls="--", label="reference")
            first = (t, res.q[:, j])
        elif first is not None:
            # on the first variant's time grid (the runs share it in the paper experiment)
            diff = np.interp(first[0], t, res.q[:, j]) - first[1]
            m0 = first[0] <= t_max
            ax3.plot(first[0][m0], diff[m0] * RAD2DEG, color=c, lw=1.3, ls=styles[k % 4])
    ax3.axhline(0.0, color=PALETTE[0], lw=1.0, zorder=1)     # the first variant, under the others
    first_name = next(iter(results), "")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [deg]")
    ax.set_title(f"{label or pretty(joint)}: step response")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("|tracking error| [deg]")
    ax2.set_title("absolute error (log scale)")
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("difference [deg]")
    ax3.set_title(f"q - q({first_name})")
    if title:
        fig.suptitle(title, fontsize=11)
    legend_below(fig, ax, ncol=len(results) + 1)
    return _finish_saved(fig, path)

"""Figures people would rather look at than read (matplotlib, Agg backend).

One consistent style: a colour per joint (colour-blind-safe Okabe-Ito palette), reference
dashed in grey, units on every axis, degrees and millimetres only here at the edge.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .io import atomic_path

PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]
RAD2DEG = 180.0 / math.pi


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "figure.dpi": 110, "savefig.dpi": 150, "axes.grid": True, "grid.alpha": 0.3,
        "axes.spines.top": False, "axes.spines.right": False, "font.size": 9,
        "axes.titlesize": 10, "legend.fontsize": 8, "legend.frameon": False,
    })
    return plt


def pretty(name: str) -> str:
    return name.replace("_", " ")


def joint_grid(n: int, plt, *, sharex=True, height=2.2, width=9.0):
    cols = 2 if n > 1 else 1
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width, height * rows + 0.6), sharex=sharex, squeeze=False)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def plot_result(res, path, *, t_max: float | None = None, title: str | None = None):
    """Four-panel overview of a run: position vs reference, velocity (true vs estimate),
    torque and friction (true vs estimate); one colour per joint."""
    plt = _plt()
    t = res.time
    m = slice(None) if t_max is None else t <= t_max
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    ax = axes[0, 0]
    for j, jn in enumerate(res.joint_names):
        c = PALETTE[j % len(PALETTE)]
        ax.plot(t[m], res.q[m, j] * RAD2DEG, color=c, lw=1.4, label=pretty(jn))
        ax.plot(t[m], res.q_ref[m, j] * RAD2DEG, color=c, lw=0.9, ls="--", alpha=0.6)
    ax.set_ylabel("joint angle [deg]")
    ax.set_title("position (dashed: reference)")
    ax.legend(ncol=2)
    ax = axes[0, 1]
    for j in range(res.n):
        c = PALETTE[j % len(PALETTE)]
        ax.plot(t[m], res.qd[m, j], color=c, lw=1.4)
        ax.plot(t[m], res.qd_hat[m, j], color=c, lw=0.9, ls=":", alpha=0.9)
    ax.set_ylabel("joint velocity [rad/s]")
    ax.set_title("velocity (dotted: observer estimate)")
    ax = axes[1, 0]
    for j in range(res.n):
        ax.plot(t[m], res.tau[m, j], color=PALETTE[j % len(PALETTE)], lw=1.2)
    ax.set_ylabel("applied torque [N m]")
    ax.set_xlabel("time [s]")
    ax.set_title("control torque")
    ax = axes[1, 1]
    for j in range(res.n):
        c = PALETTE[j % len(PALETTE)]
        ax.plot(t[m], res.friction[m, j], color=c, lw=1.4)
        ax.plot(t[m], res.friction_hat[m, j], color=c, lw=0.9, ls=":")
    ax.set_ylabel("friction torque [N m]")
    ax.set_xlabel("time [s]")
    ax.set_title("friction (dotted: estimate)")
    fig.suptitle(title or f"{res.config.get('name', 'run')}: {res.status}", fontsize=11)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:       # the format comes from the temporary name's suffix
        fig.savefig(tmp, format=path.suffix[1:] or "png")
    plt.close(fig)
    return path


def _finish(fig, path, title=None):
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:       # the format comes from the temporary name's suffix
        fig.savefig(tmp, format=path.suffix[1:] or "png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def plot_step_responses(res, path, *, joints=None, labels=None, t_max=1.0, metrics=None, title=None):
    """Paper Fig. 4: each joint's position against its step, with the 2 % band and the
    settling/rise times marked when ``metrics`` ({joint: step_info dict}) is given."""
    plt = _plt()
    idx = list(range(res.n)) if joints is None else [res.joint_names.index(j) for j in joints]
    labels = labels or [pretty(res.joint_names[j]) for j in idx]
    fig, axes = joint_grid(len(idx), plt)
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
                ax.text(0.98, 0.06, f"overshoot {os_:.2f} %", transform=ax.transAxes, ha="right", fontsize=8)
        ax.set_title(lab)
        ax.set_ylabel("angle [deg]")
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    axes[0].legend(loc="center right")
    return _finish(fig, path, title)


def plot_joint_series(res, path, series, *, ylabel, joints=None, labels=None, t_max=None, title=None,
                      overlay=None, overlay_label=None, series_label=None, scale=1.0, symlog=None):
    """One panel per joint of ``series`` (K, n), optionally with ``overlay`` dotted on top."""
    plt = _plt()
    idx = list(range(res.n)) if joints is None else [res.joint_names.index(j) for j in joints]
    labels = labels or [pretty(res.joint_names[j]) for j in idx]
    fig, axes = joint_grid(len(idx), plt)
    t = res.time
    m = slice(None) if t_max is None else t <= t_max
    for ax, j, lab in zip(axes, idx, labels):
        c = PALETTE[j % len(PALETTE)]
        ax.plot(t[m], series[m, j] * scale, color=c, lw=1.4, label=series_label)
        if overlay is not None:
            ax.plot(t[m], overlay[m, j] * scale, color="k", lw=0.9, ls=":", label=overlay_label)
        if symlog:
            ax.set_yscale("symlog", linthresh=symlog)
        ax.set_title(lab)
        ax.set_ylabel(ylabel)
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    if series_label or overlay_label:
        axes[0].legend(loc="best")
    return _finish(fig, path, title)


def plot_compare(results: dict, joint: str, path, *, t_max=1.0, title=None, label=None):
    """Paper Figs. 9-10: one joint's step response under several variants (dict label -> result)."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    styles = ["-", "--", "-.", ":"]
    for k, (name, res) in enumerate(results.items()):
        j = res.joint_names.index(joint)
        t = res.time
        m = t <= t_max
        c = PALETTE[k % len(PALETTE)]
        ax.plot(t[m], res.q[m, j] * RAD2DEG, color=c, lw=1.5, ls=styles[k % 4], label=name)
        e = np.abs(res.q[:, j] - res.q_ref[:, j]) * RAD2DEG
        ax2.semilogy(t[m], np.maximum(e[m], 1e-6), color=c, lw=1.3, ls=styles[k % 4], label=name)
        if k == 0:
            ax.plot(t[m], res.q_ref[m, j] * RAD2DEG, color="0.5", lw=0.9, ls="--", label="reference")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [deg]")
    ax.set_title(f"{label or pretty(joint)}: step response")
    ax.legend(loc="lower right")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("|tracking error| [deg]")
    ax2.set_title("absolute error (log scale)")
    return _finish(fig, path, title)

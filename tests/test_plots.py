"""Notebook-safe figures (issue 13, items 1 and 5).

Every plotting function returns a :class:`matplotlib.figure.Figure`, saves only when given a
path, never switches the backend and never changes the global rcParams; ``--figure-format``
picks PNG/SVG/PDF; the figures the issue lists are laid out as it asks (no symlog axes, error
panels, legends outside the axes, commanded vs applied torque).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

from fitsmc import plots
from fitsmc.build import build
from fitsmc.config import parse_config
from fitsmc.simulation import SimResult

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

CONFIG = {
    "name": "plots", "arm": {"joints": 2},
    "sim": {"t_final": 0.05, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3},
    "reference": {"kind": "step", "initial": 0.0, "final": 0.3, "t_step": 0.0},
    "controller": {"kind": "ctc"},
    "actuator": {"kind": "limited", "torque_limit": 20.0,
                 "disturbance": {"kind": "step", "amplitude": 2.0, "t_start": 0.02}},
}


@pytest.fixture(scope="module")
def res() -> SimResult:
    return build(parse_config(CONFIG)).simulate(throw=False)


def _no_pyplot_figures():
    import matplotlib.pyplot as plt

    return plt.get_fignums() == []


def test_plot_result_returns_a_figure_and_saves_only_with_a_path(res, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = dict(matplotlib.rcParams)
    fig = plots.plot_result(res)
    assert isinstance(fig, Figure)
    assert list(tmp_path.iterdir()) == []                   # nothing written without a path
    assert dict(matplotlib.rcParams) == before              # the style is a context, not a global change
    assert fig.get_figwidth() == pytest.approx(10.0)
    out = tmp_path / "r.png"
    assert isinstance(plots.plot_result(res, out), Figure)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _no_pyplot_figures()                             # pyplot's registry never holds our figures


def test_the_style_is_applied_inside_the_figure(res):
    fig = plots.plot_result(res)
    ax = fig.axes[0]
    assert not ax.spines["top"].get_visible()               # STYLE: axes.spines.top False
    assert matplotlib.rcParams["axes.spines.top"] is True   # ... and not globally


def test_simresult_plot_summary_and_html(res, tmp_path):
    fig = res.plot(tmp_path / "a.svg")
    assert isinstance(fig, Figure) and (tmp_path / "a.svg").read_text().lstrip().startswith("<?xml")
    text = res.summary()
    assert text.splitlines()[0].startswith("plots: ok")
    assert len(text.splitlines()) == 2 + res.n              # header line, column line, one per joint
    for jn in res.joint_names:
        assert jn in text
    html = res._repr_html_()
    assert html.count("<tr>") == 1 + res.n and "<table>" in html and "plots" in html
    # the final error printed is the result's own
    e_final = abs(res.q[-1, 0] - res.q_ref[-1, 0]) * 180 / np.pi
    assert f"{e_final:.4g}" in text


def test_summary_of_an_empty_and_a_failed_result_does_not_raise(res):
    empty = SimResult(**{k: getattr(res, k)[:0] for k in SimResult.ARRAYS}, signals={}, joint_names=res.joint_names,
                      status="diverged", message="diverged at plant step 0 <b>", config={"name": "x"})
    assert "diverged" in empty.summary() and "&lt;b&gt;" in empty._repr_html_()   # escaped


def test_figure_formats_write_each_format(res, tmp_path):
    with plots.figure_formats(("png", "svg", "pdf")):
        plots.plot_result(res, tmp_path / "response.png")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["response.pdf", "response.png", "response.svg"]
    assert (tmp_path / "response.pdf").read_bytes()[:5] == b"%PDF-"
    # outside the context the path's suffix decides again
    plots.plot_result(res, tmp_path / "only.svg")
    assert not (tmp_path / "only.png").exists()


@pytest.mark.parametrize("text,msg", [("png,gif", "'gif' is not one of png, svg, pdf"), ("", "give one or more"),
                                      (" , ", "give one or more")])
def test_bad_figure_format_names_the_entry(text, msg):
    with pytest.raises(ValueError, match=msg):
        plots.parse_figure_formats(text)


def test_parse_figure_formats_dedups_and_lowercases():
    assert plots.parse_figure_formats("PNG, pdf,png") == ("png", "pdf")


def test_no_module_calls_matplotlib_use_or_sets_global_rcparams():
    # the classes of mistakes that switch a notebook's backend: checked over every source file
    for p in (ROOT / "src" / "fitsmc").rglob("*.py"):
        text = p.read_text()
        for bad in ("matplotlib.use(", "rcParams.update(", "rcParams[", "plt.rcParams", "import matplotlib.pyplot"):
            assert bad not in text, f"{p.relative_to(ROOT)} contains {bad}"


def test_a_non_agg_backend_and_rcparams_are_unchanged_in_a_fresh_process(tmp_path):
    """A notebook-like process: the svg backend is chosen first; every plotting entry point runs;
    the backend and every rcParam are what they were."""
    script = textwrap.dedent(f"""
        import json, sys
        import matplotlib
        matplotlib.use("svg")
        matplotlib.rcParams["lines.linewidth"] = 3.25          # a user's own setting
        before = {{k: repr(v) for k, v in matplotlib.rcParams.items()}}
        from fitsmc import plots
        from fitsmc.build import build
        from fitsmc.config import parse_config
        from fitsmc.compare import plot_comparison
        cfg = {json.dumps(CONFIG)}
        res = build(parse_config(cfg)).simulate(throw=False)
        figs = [plots.plot_result(res), res.plot(),
                plots.plot_step_responses(res, t_max=0.05),
                plots.plot_joint_series(res, None, res.tau, ylabel="tau", zoom_from=0.01),
                plots.plot_joint_series(res, None, res.qd, ylabel="qd", overlay=res.qd_hat, series_label="a",
                                        overlay_label="b"),
                plots.plot_compare({{"a": res, "b": res}}, res.joint_names[0], t_max=0.05)]
        figs += plot_comparison({{"a": res, "b": res}})
        import matplotlib.figure
        assert all(isinstance(f, matplotlib.figure.Figure) for f in figs), figs
        after = {{k: repr(v) for k, v in matplotlib.rcParams.items()}}
        changed = sorted(k for k in before if before[k] != after[k])
        print(json.dumps({{"backend": matplotlib.get_backend(), "changed": changed, "n": len(figs)}}))
    """)
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": ""}
    import os

    for k in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT"):
        if k in os.environ:
            env[k] = os.environ[k]
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    assert doc["backend"] == "svg"
    assert doc["changed"] == []
    assert doc["n"] == 9


# ------------------------------------------------------------------ the figures the issue lists
def _lines(ax):
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]


def test_response_figure_has_an_error_panel_drive_torque_and_commanded_torque(res):
    fig = plots.plot_result(res)
    titles = [ax.get_title() for ax in fig.axes]
    assert "tracking error" in titles
    err_ax = fig.axes[titles.index("tracking error")]
    np.testing.assert_allclose(_lines(err_ax)[0].get_ydata(), (res.q[:, 0] - res.q_ref[:, 0]) * 180 / np.pi)
    tq = next(ax for ax in fig.axes if ax.get_title().startswith("applied drive torque"))
    lines = _lines(tq)
    d = res.signals["disturbance"]
    assert np.any(d)                                        # the config has a disturbance
    # the drive torque (without the disturbance), and the command before the limits
    np.testing.assert_allclose(lines[0].get_ydata(), res.tau[:, 0] - d[:, 0])
    np.testing.assert_allclose(lines[1].get_ydata(), res.signals["tau_command"][:, 0])
    assert any(ax.get_title().startswith("external disturbance") for ax in fig.axes)


def test_no_axis_uses_symlog_and_every_legend_is_outside_the_axes(res):
    figs = [plots.plot_result(res), plots.plot_step_responses(res, t_max=0.05),
            plots.plot_joint_series(res, None, res.tau, ylabel="tau", zoom_from=0.01),
            plots.plot_joint_series(res, None, res.qd, ylabel="qd", overlay=res.qd_hat, series_label="true",
                                    overlay_label="estimate"),
            plots.plot_compare({"a": res, "b": res}, res.joint_names[0], t_max=0.05)]
    for k, fig in enumerate(figs):
        for ax in fig.axes:
            assert ax.get_yscale() != "symlog"
            assert ax.get_legend() is None                  # no legend drawn over the data
        if k == 2:                                          # no labelled series: no legend at all
            assert not fig.legends
            continue
        assert fig.legends, "a figure legend below the panels"
        fig.canvas.draw()
        box = fig.legends[0].get_window_extent()
        for ax in fig.axes:
            if ax.get_visible():
                assert not box.overlaps(ax.get_window_extent()), "the legend overlaps a panel"


def test_zoom_panel_shows_the_tail_only(res):
    fig = plots.plot_joint_series(res, None, res.tau, ylabel="tau", zoom_from=0.02)
    zoom = [ax for ax in fig.axes if "zoom" in ax.get_title()]
    assert len(zoom) == res.n
    x = _lines(zoom[0])[0].get_xdata()
    assert x.min() >= 0.02 and x.max() == pytest.approx(res.time[-1])


def test_overlay_gets_an_error_panel(res):
    fig = plots.plot_joint_series(res, None, res.qd, ylabel="qd", overlay=res.qd_hat, error_label="est - true")
    errs = [ax for ax in fig.axes if "est - true" in ax.get_title()]
    assert len(errs) == res.n
    np.testing.assert_allclose(_lines(errs[1])[0].get_ydata(), res.qd_hat[:, 1] - res.qd[:, 1])


def test_compare_figure_has_a_difference_panel(res):
    other = SimResult(**{k: getattr(res, k) for k in SimResult.ARRAYS if k != "q"}, q=res.q + 0.01,
                      signals=res.signals, joint_names=res.joint_names)
    fig = plots.plot_compare({"a": res, "b": other}, res.joint_names[0], t_max=1.0)
    diff = next(ax for ax in fig.axes if ax.get_title().startswith("q - q(a)"))
    np.testing.assert_allclose(_lines(diff)[0].get_ydata(), 0.01 * 180 / np.pi)


def test_compare_torque_axes_clip_to_the_central_samples(res):
    from fitsmc.compare import plot_comparison

    spiky = SimResult(**{k: getattr(res, k) for k in SimResult.ARRAYS if k != "tau"}, tau=res.tau.copy(),
                      signals={}, joint_names=res.joint_names)
    spiky.tau[5, 0] = 1e4                                   # one chattering spike
    figs = plot_comparison({"a": res, "spiky": spiky})
    assert len(figs) == 3
    panels = {ax.get_title().split()[0]: ax for ax in figs[2].axes}
    assert set(panels) == {"a", "spiky"}                    # one torque panel per controller
    ax = panels["spiky"]
    assert ax.get_ylim()[1] < 1e3                           # the spike does not flatten the rest
    assert "clipped; full range" in ax.get_title() and "10000" in ax.get_title().replace("1e+04", "10000")
    assert "clipped" not in panels["a"].get_title()
    assert len([ln for ln in ax.get_lines()]) == res.n      # a line per joint


def test_commanded_torque_is_logged_and_clipped_by_the_limit(res):
    cmd = res.signals["tau_command"]
    assert cmd.shape == res.tau.shape
    assert np.max(np.abs(cmd)) > 20.0                       # the CTC step asks for more than the limit
    drive = res.tau - res.signals["disturbance"]
    assert np.max(np.abs(drive)) <= 20.0 + 1e-9
    inside = np.abs(cmd) < 20.0
    np.testing.assert_allclose(drive[inside], cmd[inside])  # below the limit: applied = commanded


def test_too_short_or_unknown_inputs_are_one_line_errors(res):
    empty = SimResult(**{k: getattr(res, k)[:1] for k in SimResult.ARRAYS}, signals={}, joint_names=res.joint_names,
                      status="diverged")
    for fn in (lambda: plots.plot_result(empty), lambda: plots.plot_step_responses(empty),
               lambda: plots.plot_joint_series(empty, None, empty.q, ylabel="q"),
               lambda: plots.plot_compare({"x": empty}, empty.joint_names[0])):
        with pytest.raises(ValueError, match="has 1 samples .*'diverged'.*at least 2"):
            fn()
    with pytest.raises(ValueError, match="joint 'nope' is not one of waist, shoulder"):
        plots.plot_compare({"a": res}, "nope")
    with pytest.raises(ValueError, match=r"series must have shape \(51, 2\)"):
        plots.plot_joint_series(res, None, res.q[:, :1], ylabel="q")
    with pytest.raises(TypeError, match="give series"):
        plots.plot_joint_series(res, None, ylabel="q")


def test_non_finite_samples_still_plot(res):
    bad = SimResult(**{k: getattr(res, k).copy() for k in SimResult.ARRAYS}, signals={}, joint_names=res.joint_names)
    bad.q[10:, 0] = np.nan
    bad.tau[5, 1] = np.inf
    assert isinstance(plots.plot_result(bad), Figure)
    from fitsmc.compare import plot_comparison

    assert len(plot_comparison({"bad": bad, "ok": res})) == 3

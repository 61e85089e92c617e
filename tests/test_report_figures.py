"""report.md embeds its figures (issue 13, item 2): Markdown images with relative links."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fitsmc import plots
from fitsmc.paper.report import FIGURES, figures_markdown

ROOT = Path(__file__).resolve().parents[1]


def _links(md: str) -> list:
    return re.findall(r"!\[[^\]]+\]\(([^)]+)\)", md)


def test_every_figure_is_an_image_link_to_its_png():
    assert _links(figures_markdown()) == [f"{s}.png" for s in FIGURES]


def test_svg_only_and_pdf_only_runs():
    assert _links(figures_markdown(("svg", "pdf"))) == [f"{s}.svg" for s in FIGURES]
    md = figures_markdown(("pdf",))
    assert _links(md) == [] and all(f"]({s}.pdf)" in md for s in FIGURES)


def test_the_active_figure_formats_decide():
    with plots.figure_formats(("pdf", "svg")):
        md = figures_markdown()
    assert _links(md) == [f"{s}.svg" for s in FIGURES] and "[PDF](fig04_step_response.pdf)" in md


def test_the_experiment_writes_every_figure_the_report_names():
    src = (ROOT / "src" / "fitsmc" / "paper" / "experiment.py").read_text()
    written = re.findall(r'out / "(fig\d\d_[a-z_]+|tool_path)\.png"', src)
    assert written == list(FIGURES)


@pytest.mark.slow
def test_reproduce_report_links_resolve(tmp_path):
    from fitsmc.cli import main

    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out), "--quiet", "--figure-format", "svg"]) == 0
    md = (out / "report.md").read_text()
    links = _links(md)
    assert links == [f"{s}.svg" for s in FIGURES]
    for link in links:
        assert not Path(link).is_absolute() and (out / link).is_file()
    assert not list(out.glob("*.png"))
    # the one set of metric names (fitsmc.metrics.evaluate_run) in reproduce's metrics.json too
    import json

    from fitsmc.metrics import AGGREGATE_METRICS, JOINT_METRICS

    m = json.loads((out / "metrics.json").read_text())
    for run in m["runs"].values():
        assert list(run["metrics"]["aggregate"]) == list(AGGREGATE_METRICS)
    for row in m["table3"].values():
        assert set(row) <= set(JOINT_METRICS)

"""``fitsmc study`` (issue 12, item 4): the sensing sweep's cases are plain configs, and the smallest
case's numbers are those of a direct ``fitsmc simulate`` of it."""

from __future__ import annotations

import csv
import json
import tomllib

import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.study import OBSERVERS, run_sweep, sweep_cases, write_report
from fitsmc.tune.toml import dumps

from helpers import ROOT

GRID = {"counts_per_rev": [51200.0], "noise_std": [0.0], "delay": [0]}


def _short_realistic():
    d = tomllib.loads((ROOT / "configs" / "realistic.toml").read_text())
    d["sim"]["t_final"] = 0.05
    d["reference"]["duration"] = 0.04
    d["actuator"]["disturbance"]["t_start"] = 0.02
    d["estimator"] = {"kind": "none"}            # no network training in a unit test
    d["montecarlo"]["controllers"] = ["fitsmc", "pid"]
    return C.parse_config(d)


def test_sweep_cases_cover_the_grid_smallest_first():
    cfg = _short_realistic()
    cases = sweep_cases(cfg, {"counts_per_rev": [51200.0, 6400.0], "noise_std": [0.0, 1e-4], "delay": [0, 2]})
    assert len(cases) == 2 * 2 * 2 * len(OBSERVERS)
    first = cases[0]
    assert (first["counts_per_rev"], first["noise_std"], first["delay"], first["observer"]) == (51200.0, 0.0, 0, "red")
    kinds = {c["observer"]: C.parse_config(c["config"]).observer.kind for c in cases[:len(OBSERVERS)]}
    assert kinds == {"red": "red", "backward_difference": "backward_difference",
                     "filtered_difference": "backward_difference", "true_velocity": "true_state"}
    assert C.parse_config(cases[2]["config"]).observer.filter_time_constant == 0.005


def test_sweep_smallest_case_equals_a_direct_simulate(tmp_path):
    cfg = _short_realistic()
    rows = run_sweep(cfg, tmp_path / "s", GRID, progress=False)
    assert [r["observer"] for r in rows] == list(OBSERVERS)
    with open(tmp_path / "s" / "sweep.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == len(rows)
    r0 = rows[0]
    out = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "s" / r0["config_file"]), "--out", str(out), "--quiet", "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())["aggregate"]
    for k in ("rms_error_rad", "itae_rad_s2", "final_tool_error_mm", "max_final_error_counts"):
        assert m[k] == pytest.approx(r0[k], rel=1e-12), k
    rep = write_report(cfg, tmp_path / "s", None, rows)
    text = rep.read_text()
    assert "where does the RED earn its keep" in text and "| 51200 | 0 | 0 |" in text
    # final errors in mm and in counts of the case's encoder
    assert "tool mm red" in text and "counts red" in text
    assert f"{r0['max_final_error_counts']:.3g}" in text.split("| 51200 | 0 | 0 |")[1].splitlines()[0]


def test_report_monte_carlo_table_has_mm_and_counts(tmp_path):
    cfg = _short_realistic()
    stats = lambda p50, p95: {"n": 3, "p50": p50, "p95": p95}
    mc = {"runs": 3, "seed": 0, "controllers": {
        "fitsmc": {"targets": {"final_tool_error_mm": {"fraction": 1.0}}, "failed_runs": 0,
                   "metrics": {"itae_rad_s2": stats(0.002, 0.003), "final_tool_error_mm": stats(0.0412, 0.09),
                               "max_final_error_counts": stats(1.234, 2.5)}},
        "pid": {"targets": {"final_tool_error_mm": {"fraction": 0.5}}, "failed_runs": 0,
                "metrics": {"itae_rad_s2": stats(0.004, 0.005), "final_tool_error_mm": stats(0.3, 0.6),
                            "max_final_error_counts": {"n": 0}}}}}
    rows = run_sweep(cfg, tmp_path / "s", GRID, progress=False)
    text = write_report(cfg, tmp_path, mc, rows).read_text()
    assert "max final joint error p50 [counts]" in text
    fit = next(l for l in text.splitlines() if l.startswith("| fitsmc |"))
    assert "0.0412" in fit and "1.234" in fit and "2.5" in fit
    pid = next(l for l in text.splitlines() if l.startswith("| pid |"))
    assert "n/a" in pid
    assert "ITAE p50 <= 0.5 x PID's: **met** (0.50 x)" in text


def test_study_cli_bad_input_is_one_line(tmp_path, capsys):
    assert main(["study", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.toml" in err[0]


@pytest.mark.parametrize("argv, expect", [(["--runs", "-1"], "--runs must be an integer in [0, 1000000], got -1"),
                                          (["--runs", "1", "--workers", "0"], "--workers must be an integer in [1, 1024]")])
def test_study_cli_bad_counts_are_one_line_exit_2(tmp_path, capsys, argv, expect):
    p = tmp_path / "c.toml"
    p.write_text(dumps(C.config_to_dict(_short_realistic())))
    assert main(["study", str(p), "--out", str(tmp_path / "o"), "--quiet"] + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not (tmp_path / "o" / "report.md").exists()


def test_study_out_is_a_file_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text(dumps(C.config_to_dict(_short_realistic())))
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["study", str(p), "--out", str(f), "--quiet", "--runs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists and is not a directory" in err[0], err
    assert f.read_text() == "x"

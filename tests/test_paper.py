"""`fitsmc reproduce` end to end: every file, finite values, the targets of the paper issue."""

import json
import math

import pytest

from fitsmc.cli import main

TABLE3_KEYS = ("settling_time_s", "overshoot_pct", "undershoot_pct", "rise_time_s", "peak_time_s")
FIGS = ("fig04_step_response.png", "fig05_control_torque.png", "fig06_tracking_error.png", "fig07_friction.png",
        "fig08_velocity_estimate.png", "fig09_waist_red.png", "fig10_shoulder_red.png", "tool_path.png")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["reproduce", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_reproduce_writes_every_file(reproduced):
    for name in ("metrics.json", "table3.csv", "table4.csv", "report.md", "with_red.npz") + FIGS:
        p = reproduced / name
        assert p.is_file() and p.stat().st_size > 0, name
    assert (reproduced / "fig04_step_response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_metrics_json_is_complete_and_finite(reproduced):
    m = json.loads((reproduced / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    for j in ("waist", "shoulder", "elbow", "wrist"):
        for k in TABLE3_KEYS + ("peak_torque_Nm", "peak_speed_rad_per_s"):
            v = m["table3"][j][k]
            assert v is not None and math.isfinite(v), (j, k)
        for k in TABLE3_KEYS:
            assert m["paper"]["table3"][j][k] is not None
    for case in ("with_red", "without_red", "without_red_differenced"):
        for j in ("waist", "shoulder"):
            for k in TABLE3_KEYS:
                assert math.isfinite(m["table4"][case][j][k])
    for j in ("waist", "shoulder"):
        assert m["paper"]["table4"]["without_red"][j]["settling_time_s"] > 0


@pytest.mark.slow
def test_targets_and_convergence(reproduced):
    """Issue targets: settling below the paper's Table 3 and overshoot <= 1 % on every joint;
    the run is converged in its step size."""
    m = json.loads((reproduced / "metrics.json").read_text())
    for j in ("waist", "shoulder", "elbow", "wrist"):
        assert m["table3"][j]["settling_time_s"] < m["paper"]["table3"][j]["settling_time_s"], j
        assert m["table3"][j]["overshoot_pct"] <= 1.0, j
    assert m["targets"]["all_met"]
    assert m["convergence"]["converged"], m["convergence"]["max_relative_change"]
    assert m["runs"]["with_red"]["reads_truth"] == []


@pytest.mark.slow
def test_report_flags_oracles_and_defines_without_red(reproduced):
    text = (reproduced / "report.md").read_text()
    assert "true joint velocity" in text and "backward difference" in text
    assert "not measurable" in text
    assert "Table 3" in text and "Table 4" in text
    assert "np.float64" not in text


@pytest.mark.slow
def test_runs_are_labelled_by_their_sanity_status(reproduced):
    """The report's labels come from each run's status: the Eq. 38 ablation, whose joints leave
    their ranges (1,594 % overshoot), is not listed "ok", and no numbers stand next to it."""
    m = json.loads((reproduced / "metrics.json").read_text())
    text = (reproduced / "report.md").read_text()
    for name in ("with_red", "without_red", "without_red_differenced", "converged", "nn_frozen"):
        assert m["runs"][name]["status"] == "ok", (name, m["runs"][name]["message"])
    rom = m["runs"]["reaching_outside_mass"]
    assert rom["status"] == "suspect" and any(f["check"] == "joint_range" for f in rom["sanity"])
    assert m["ablations"]["reaching_outside_mass"]["status"] == "suspect"
    row = next(line for line in text.splitlines() if line.startswith("| reaching_outside_mass |"))
    assert "| suspect |  |  |  |" in row
    assert "`reaching_outside_mass` (suspect): suspect: joint_range:" in text


@pytest.mark.slow
def test_adaptation_effect_is_stated_with_the_runs_numbers(reproduced):
    m = json.loads((reproduced / "metrics.json").read_text())
    text = (reproduced / "report.md").read_text()
    assert "barely acts" not in text
    ad = m["adaptation"]
    assert ad["adapt_rate"] == 1e-3 and ad["split_s"] == 0.3
    line = next(s for s in text.splitlines() if "Online adaptation (Eq. 56)" in s)
    for j, row in ad["joints"].items():
        for k in ("frozen_rms_after_Nm", "adaptive_rms_after_Nm", "frozen_overshoot_pct", "adaptive_overshoot_pct"):
            assert row[k] is not None and math.isfinite(row[k]), (j, k)
        assert row["adaptive_overshoot_pct"] == m["table3"][j]["overshoot_pct"]
        assert f"{j} {row['frozen_overshoot_pct']:.4f} -> {row['adaptive_overshoot_pct']:.4f}" in line
    worse = sum(r["after_ratio"] > 1 for r in ad["joints"].values())
    assert f"worse than the frozen one on {worse} of 4 joints" in line


@pytest.mark.slow
def test_table3_comes_from_the_one_metrics_entry_point(reproduced):
    m = json.loads((reproduced / "metrics.json").read_text())
    ev = m["runs"]["with_red"]["metrics"]
    for tj, aj in {"waist": "waist", "shoulder": "shoulder", "elbow": "elbow", "wrist": "wrist_pitch"}.items():
        for k in TABLE3_KEYS + ("peak_torque_Nm", "peak_speed_rad_per_s", "final_error_rad"):
            assert m["table3"][tj][k] == ev["joints"][aj][k], (tj, k)

"""``final_error_counts`` (per joint) and ``max_final_error_counts`` of :func:`fitsmc.metrics.evaluate_run`
(issue 12): the final error in counts of the run's encoder, null with the reason without quantisation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.build import build
from fitsmc.compare import markdown_table, evaluate
from fitsmc.metrics import AGGREGATE_METRICS, evaluate_run

from helpers import short_config_text


def _cfg(sensor: str | None):
    text = short_config_text(t_final=0.05)
    if sensor:
        text += "\n[sensor]\n" + sensor + "\n"
    import tomllib

    return C.parse_config(tomllib.loads(text))


def _evaluate(cfg):
    run = build(cfg)
    res = run.simulate()
    return res, evaluate_run(res, run.arm, drive_torque=run.drive_torque(res))


def test_counts_are_the_final_error_over_one_count():
    cpr = [51200.0, 3000.0, 10000.0, 4096.0, 100000.0]
    res, ev = _evaluate(_cfg(f'kind = "encoder"\ncounts_per_rev = {cpr}'))
    e_final = np.asarray(res.q)[-1] - np.asarray(res.q_ref)[-1]
    counts = np.abs(e_final) / (2 * math.pi / np.asarray(cpr))
    got = [ev["joints"][nm]["final_error_counts"] for nm in map(str, res.joint_names)]
    np.testing.assert_allclose(got, counts, rtol=1e-12)
    assert ev["aggregate"]["max_final_error_counts"] == pytest.approx(float(counts.max()), rel=1e-12)
    # the counts and the radians agree: the same final error, two units
    j = int(np.argmax(np.abs(e_final)))
    assert ev["joints"][str(res.joint_names[j])]["final_error_rad"] == pytest.approx(e_final[j])
    assert "max_final_error_counts" in AGGREGATE_METRICS


def test_motor_side_encoder_counts_are_joint_counts():
    res, ev = _evaluate(_cfg('kind = "encoder"\nmotor_counts_per_rev = 512.0\ngear_ratio = 100.0'))
    e = abs(float(np.asarray(res.q)[-1, 0] - np.asarray(res.q_ref)[-1, 0]))
    assert ev["joints"][str(res.joint_names[0])]["final_error_counts"] == pytest.approx(e * 51200 / (2 * math.pi), rel=1e-12)


def test_no_encoder_means_null_counts_with_the_reason():
    res, ev = _evaluate(_cfg(None))
    assert ev["aggregate"]["max_final_error_counts"] is None
    assert "not a quantising encoder" in ev["aggregate_reasons"]["max_final_error_counts"]
    for nm in map(str, res.joint_names):
        assert ev["joints"][nm]["final_error_counts"] is None
        assert "ideal" in ev["joint_reasons"][nm]["final_error_counts"]
    # the other final errors are still numbers
    assert ev["aggregate"]["max_final_error_rad"] is not None


def test_an_unquantised_joint_is_null_and_the_aggregate_names_it():
    res, ev = _evaluate(_cfg('kind = "encoder"\ncounts_per_rev = [51200.0, 0.0, 51200.0, 51200.0, 51200.0]'))
    names = [str(n) for n in res.joint_names]
    assert ev["joints"][names[0]]["final_error_counts"] is not None
    assert ev["joints"][names[1]]["final_error_counts"] is None
    assert "counts_per_rev = 0" in ev["joint_reasons"][names[1]]["final_error_counts"]
    assert ev["aggregate"]["max_final_error_counts"] is None
    assert ev["aggregate_reasons"]["max_final_error_counts"].startswith(names[1])
    json.dumps(ev)


def test_compare_table_reports_mm_and_counts():
    cfg = _cfg('kind = "encoder"\ncounts_per_rev = 51200.0')
    rec = evaluate(cfg, "ctc")["record"]
    assert rec["metrics"]["max_final_error_counts"] is not None
    table = markdown_table({"ctc": rec})
    assert "final tool error [mm]" in table and "max final joint error [counts]" in table

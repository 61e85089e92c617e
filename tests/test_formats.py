"""Result formats (issue 13, item 2): ``--format npz,csv,mat``, MATLAB-valid names, one set of
metric names in every command's JSON and CSV."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import scipy.io

from fitsmc.build import build
from fitsmc.cli import main
from fitsmc.config import parse_config
from fitsmc.metrics import AGGREGATE_METRICS, JOINT_METRICS
from fitsmc.result import matlab_name_ok
from fitsmc.simulation import SimResult

try:
    from helpers import short_config
except ImportError:  # tests/ importable as a package
    from tests.helpers import short_config

CONFIG = {"name": "fmt", "arm": {"joints": 2},
          "sim": {"t_final": 0.01, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3},
          "reference": {"kind": "step", "initial": 0.0, "final": 0.2}}


@pytest.fixture(scope="module")
def res() -> SimResult:
    return build(parse_config(CONFIG)).simulate()


def test_mat_has_the_npz_names_and_values(res, tmp_path):
    npz = np.load(res.save_npz(tmp_path / "r.npz"), allow_pickle=False)
    mat = scipy.io.loadmat(res.save_mat(tmp_path / "r.mat"))
    names = {k for k in mat if not k.startswith("__")}
    assert names == set(npz.files) | {"joint_names"}
    for k in npz.files:
        if k == "header":
            assert json.loads(str(mat["header"][0])) == json.loads(str(npz["header"][()]))
            continue
        want = npz[k].reshape(-1, 1) if npz[k].ndim == 1 else npz[k]
        np.testing.assert_array_equal(mat[k], want, err_msg=k)
    assert [str(x[0]) for x in mat["joint_names"].ravel()] == list(res.joint_names)
    assert all(matlab_name_ok(k) for k in names)


@pytest.mark.parametrize("name,ok", [("q", True), ("signal__tau_command", True), ("a" * 63, True),
                                     ("a" * 64, False), ("_x", False), ("1x", False), ("x-y", False),
                                     ("", False), ("é", False), ("x y", False)])
def test_matlab_names(name, ok):
    assert matlab_name_ok(name) is ok


def test_a_signal_matlab_cannot_name_is_an_error_naming_it(res, tmp_path):
    bad = SimResult(**{k: getattr(res, k) for k in SimResult.ARRAYS}, signals={"e-dot": res.q},
                    joint_names=res.joint_names)
    with pytest.raises(ValueError, match=r"'signal__e-dot' is not a valid MATLAB variable name"):
        bad.save_mat(tmp_path / "b.mat")
    assert not (tmp_path / "b.mat").exists()


def test_save_writes_each_format_and_refuses_unknown(res, tmp_path):
    paths = res.save(tmp_path, ("npz", "csv", "mat"))
    assert [p.name for p in paths] == ["result.npz", "result.csv", "result.mat"]
    with pytest.raises(ValueError, match="'hdf5' is not one of npz, csv, mat"):
        res.save(tmp_path, ("hdf5",))


def test_simulate_format_flag(tmp_path, capsys):
    cfg = short_config(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--no-plots", "--format", "mat,npz"]) == 0
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert names == ["manifest.json", "metrics.json", "result.mat", "result.npz"]
    man = json.loads((out / "manifest.json").read_text())
    assert {f["name"] for f in man["files"]} >= {"result.mat", "result.npz", "metrics.json"}
    assert "result.mat" in capsys.readouterr().out


@pytest.mark.parametrize("flag,value,msg", [("--format", "npz,xlsx", "--format: 'xlsx' is not one of npz, csv, mat"),
                                            ("--figure-format", "png,jpg", "'jpg' is not one of png, svg, pdf"),
                                            ("--figure-format", ",", "give one or more")])
def test_bad_format_flags_exit_2_with_one_line(tmp_path, capsys, flag, value, msg):
    cfg = short_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "o"), "--quiet", flag, value]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_simulate_figure_formats(tmp_path):
    cfg = short_config(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--figure-format", "svg,pdf"]) == 0
    assert (out / "response.svg").is_file() and (out / "response.pdf").is_file()
    assert not (out / "response.png").exists()


def test_one_set_of_metric_names_in_simulate_and_compare(tmp_path):
    """simulate's metrics.json, compare.json and compare.csv name the metrics as
    fitsmc.metrics.evaluate_run does (AGGREGATE_METRICS, JOINT_METRICS)."""
    cfg = short_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "s"), "--quiet", "--no-plots"]) == 0
    m = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert list(m["aggregate"]) == list(AGGREGATE_METRICS)
    for row in m["joints"].values():
        assert list(row) == list(JOINT_METRICS)
    assert main(["compare", str(cfg), "--out", str(tmp_path / "c"), "--quiet", "--no-plots",
                 "--controllers", "pid,ctc", "--format", "mat"]) == 0
    c = json.loads((tmp_path / "c" / "compare.json").read_text())
    for rec in c["controllers"].values():
        assert list(rec["metrics"]) == list(AGGREGATE_METRICS)
        for row in rec["joints"].values():
            assert list(row) == list(JOINT_METRICS)
    with open(tmp_path / "c" / "compare.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header[2:2 + len(AGGREGATE_METRICS)] == list(AGGREGATE_METRICS)
    with open(tmp_path / "c" / "compare_joints.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header[3:] == list(JOINT_METRICS)
    # --format writes each controller's run beside the tables
    assert (tmp_path / "c" / "result_pid.mat").is_file() and (tmp_path / "c" / "result_ctc.mat").is_file()


def test_montecarlo_records_and_summary_use_the_same_metric_names(tmp_path):
    from pathlib import Path

    realistic = Path(__file__).resolve().parents[1] / "configs" / "realistic.toml"
    out = tmp_path / "mc"
    assert main(["montecarlo", str(realistic), "--runs", "1", "--workers", "1", "--out", str(out), "--quiet",
                 "--no-plots", "--set", "montecarlo.controllers=[\"pid\"]"]) in (0, 1)
    rec = json.loads((out / "runs.jsonl").read_text().splitlines()[0])
    for c in rec["controllers"].values():
        assert set(c["metrics"]) == set(AGGREGATE_METRICS)
    summary = json.loads((out / "summary.json").read_text())
    for c in summary["controllers"].values():
        assert list(c["metrics"]) == list(AGGREGATE_METRICS)

"""Tests of ``fitsmc compare`` (fitsmc.compare and the CLI): variants, metrics, files, errors."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.compare import METRIC_KEYS, compare, run_metrics

ROOT = Path(__file__).resolve().parents[1]
REALISTIC = ROOT / "configs" / "realistic.toml"


def strict_json(text):
    def bad(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=bad)


def short_realistic(tmp_path, t_final=0.3, **extra) -> Path:
    """configs/realistic.toml cut to ``t_final`` s (a 0.2 s move) with a 3-controller default list."""
    import tomllib

    d = tomllib.loads(REALISTIC.read_text())
    d["sim"]["t_final"] = t_final
    d["reference"]["duration"] = 0.2
    d["actuator"]["disturbance"]["t_start"] = 0.1
    d["compare"]["controllers"] = ["pid", "smc", "fitsmc_nocomp"]
    for k, v in extra.items():
        d[k] = v
    p = tmp_path / "short.toml"
    p.write_text(_toml(d))
    return p


def _toml(d, prefix=""):
    """Minimal TOML writer for the config dicts of these tests (tables, scalars, lists, inline tables)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k) if '.' in k else k} = {val(x)}" for k, x in v.items()) + " }"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) and not (prefix.endswith("sample") or prefix.endswith("sample.")):
            tables.append((k, v))
        else:
            lines.append(f"{json.dumps(k) if '.' in k else k} = {val(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + _toml(v, name + ".")
    return out


def test_realistic_config_loads_and_documents_its_choices():
    cfg = C.load_config(REALISTIC)
    assert cfg.sim.control_period == 1e-3 and cfg.sensor.kind == "encoder" and cfg.actuator.kind == "limited"
    assert cfg.reference.kind == "quintic" and cfg.arm.payload == 1.0 and cfg.nominal.mass_scale == 0.8
    assert cfg.montecarlo.targets == {"final_tool_error_mm": 0.5}
    text = REALISTIC.read_text()
    for word in ("ASSUMED", "counts", "gravity", "Table 1", "stiction"):
        assert word in text


def test_run_metrics_tool_error_in_millimetres(tmp_path):
    from fitsmc.build import build

    cfg = C.parse_config({"arm": {"joints": 4}, "friction": {"model": "none"}, "sim": {"t_final": 0.02},
                          "reference": {"final": 0.0}})
    run = build(cfg)
    res = run.simulate()
    res.q[-1, 0] += 1e-3                      # 1 mrad of waist at the tool's ~0.46 m radius
    ev = run_metrics(res, run.arm, res.tau)
    m, joints = ev["aggregate"], ev["joints"]
    r = np.hypot(*run.arm.tool_position(res.q_ref[-1])[:2])
    assert m["final_tool_error_mm"] == pytest.approx(2 * r * math.sin(5e-4) * 1e3, rel=1e-6)
    assert set(m) == set(METRIC_KEYS) and set(joints) == set(res.joint_names)


def test_compare_writes_every_file(tmp_path):
    cfg = C.load_config(short_realistic(tmp_path))
    out = tmp_path / "out"
    r = compare(cfg, out=out)
    assert list(r["records"]) == ["pid", "smc", "fitsmc_nocomp"]
    for name in ("compare.csv", "compare_joints.csv", "compare.json", "compare.md", "compare_position.png",
                 "compare_error.png", "compare_torque.png"):
        assert (out / name).stat().st_size > 0, name
    doc = strict_json((out / "compare.json").read_text())
    assert doc["format"] == "fitsmc-compare"
    for name, rec in doc["controllers"].items():
        assert rec["status"] == "ok"
        for k in METRIC_KEYS:
            assert k in rec["metrics"]
        assert rec["metrics"]["peak_torque_Nm"] <= 55.0 + 1e-9          # the drive torque respects the limits
    rows = list(csv.DictReader((out / "compare.csv").open()))
    assert [r["controller"] for r in rows] == ["pid", "smc", "fitsmc_nocomp"]
    # the per-joint file carries each run's status beside its numbers (a suspect run had none)
    jrows = list(csv.DictReader((out / "compare_joints.csv").open()))
    assert jrows and all(r["status"] == doc["controllers"][r["controller"]]["status"] for r in jrows)
    md = (out / "compare.md").read_text()
    assert "| pid |" in md and "final tool error [mm]" in md


def test_cli_compare_subset_and_errors(tmp_path, capsys):
    p = short_realistic(tmp_path)
    out = tmp_path / "cli"
    assert main(["compare", str(p), "--controllers", "pid,fitsmc_ideal", "--out", str(out), "--quiet", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "| fitsmc_ideal | ok |" in text and "| yes |" in text       # the oracle is flagged
    assert not (out / "compare_position.png").exists()
    for argv, needle in ((["--controllers", "pid,lqr"], "'lqr' is not one of"), (["--controllers", ","], "--controllers"),
                         (["--controllers", "pid,pid"], "each controller once")):
        assert main(["compare", str(p), "--out", str(out), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("fitsmc: error:") and needle in err[0], err
    bad = tmp_path / "bad.toml"
    bad.write_text('[compare]\ncontrollers = ["pid", "lqr"]\n')
    assert main(["compare", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compare.controllers.1" in err[0]


def test_compare_is_deterministic(tmp_path):
    cfg = C.load_config(short_realistic(tmp_path))
    a = compare(cfg, controllers=["pid"])["records"]["pid"]["metrics"]
    b = compare(cfg, controllers=["pid"])["records"]["pid"]["metrics"]
    assert json.dumps(a) == json.dumps(b)            # NaN-aware (an unsettled joint is NaN)

"""Tests of the distribution-level plant-step check (``fitsmc montecarlo --check-step``,
:mod:`fitsmc.montecarlo.stepcheck`): the comparison on synthetic records whose answer is known
(identical, permuted, biased, failed), and the command end to end on a short batch."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.cli import main
from fitsmc.montecarlo import stepcheck as S

try:
    from test_montecarlo import mc_dict, write_cfg
except ImportError:  # pragma: no cover
    from tests.test_montecarlo import mc_dict, write_cfg


def _cfg(controllers=("pid",)):
    return C.parse_config(mc_dict(controllers=controllers))


def _records(values: dict, status=None) -> dict:
    """{run: record} with ``values`` {metric: array over runs} for controller pid."""
    n = len(next(iter(values.values())))
    out = {}
    for i in range(n):
        m = {k: float(v[i]) for k, v in values.items()}
        st = "ok" if status is None or status[i] else "failed"
        out[i] = {"run": i, "status": st, "controllers": {"pid": {"status": st, "message": "", "metrics": m}}}
    return out


def _metrics(rng, n=100):
    return {"final_tool_error_mm": rng.lognormal(-2.0, 0.6, n), "itae_rad_s2": rng.uniform(0.008, 0.012, n),
            "rms_error_rad": rng.uniform(1e-3, 1.4e-3, n), "max_error_rad": rng.uniform(6e-3, 1e-2, n),
            "peak_torque_Nm": np.minimum(rng.uniform(40.0, 60.0, n), 55.0)}


def test_step_levels_halve_exactly():
    assert S.step_levels(1e-3) == [1e-3, 5e-4, 2.5e-4]
    assert S.step_levels(1e-3, 4)[-1] == 1.25e-4
    assert S.step_dir("out", 2.5e-4).name == "dt_0.00025"


def test_identical_batches_pass_with_zero_differences():
    m = _metrics(np.random.default_rng(1))
    rep = S.compare_steps(_cfg(), {1e-3: _records(m), 5e-4: _records(m), 2.5e-4: _records(m)})
    assert rep["passed"] and rep["failed_comparisons"] == 0
    # 5 metrics x 2 statistics + 1 target fraction, against each of the 2 finer steps
    assert len(rep["comparisons"]) == 2 * (5 * 2 + 1)
    assert all(c["diff"] == 0.0 and c["lo"] == c["hi"] == 0.0 for c in rep["comparisons"])


def test_per_run_changes_with_the_same_distribution_pass():
    # every run's value changes (permuted among the runs: per-run "non-convergence" of any size),
    # the distribution does not: the check must pass, which a per-run check never would
    rng = np.random.default_rng(2)
    m = _metrics(rng)
    perm = {k: v[rng.permutation(v.size)] for k, v in m.items()}
    assert max(np.max(np.abs(perm[k] / m[k] - 1)) for k in m) > 1.0
    rep = S.compare_steps(_cfg(), {1e-3: _records(m), 5e-4: _records(perm)})
    assert rep["passed"], [c for c in rep["comparisons"] if not c["passed"]]
    assert all(c["diff"] == 0.0 for c in rep["comparisons"])


def test_a_systematic_shift_fails_and_names_the_quantity():
    rng = np.random.default_rng(3)
    m = _metrics(rng)
    fine = dict(m, itae_rad_s2=m["itae_rad_s2"] * 0.9)         # the coarse step is 11 % worse
    rep = S.compare_steps(_cfg(), {1e-3: _records(m), 5e-4: _records(fine)})
    assert not rep["passed"]
    bad = {c["quantity"] for c in rep["comparisons"] if not c["passed"]}
    assert bad == {"itae_rad_s2 median", "itae_rad_s2 p95"}
    row = next(c for c in rep["comparisons"] if c["quantity"] == "itae_rad_s2 median")
    assert row["lo"] > 0 and row["diff"] > row["tol"] and row["why"] == "step effect beyond tolerance"
    lines = S.check_lines({**rep, "plant_max_step": {"max_step_s": 2e-3, "run": 0}})
    assert "FAIL" in lines[0] and any("pid itae_rad_s2 median" in ln for ln in lines[1:])


def test_a_shift_within_tolerance_passes_even_when_resolved():
    rng = np.random.default_rng(4)
    m = _metrics(rng)
    fine = dict(m, rms_error_rad=m["rms_error_rad"] * 0.98)      # resolved (every run moves) but 2 % < 5 %
    rep = S.compare_steps(_cfg(), {1e-3: _records(m), 5e-4: _records(fine)})
    row = next(c for c in rep["comparisons"] if c["quantity"] == "rms_error_rad median")
    assert row["lo"] > 0 and row["passed"] and row["why"] == "within tolerance"
    rep = S.compare_steps(_cfg(), {1e-3: _records(m), 5e-4: _records(fine)}, rel_tol=0.01)
    assert not rep["passed"]


def test_a_pass_fraction_shift_fails():
    rng = np.random.default_rng(5)
    m = _metrics(rng)
    coarse = dict(m, final_tool_error_mm=np.full(100, 0.1))
    fine = dict(m, final_tool_error_mm=np.where(np.arange(100) < 20, 0.9, 0.1))   # 80 % meet 0.5 mm
    rep = S.compare_steps(_cfg(), {1e-3: _records(coarse), 5e-4: _records(fine)})
    row = next(c for c in rep["comparisons"] if c["quantity"].startswith("fraction"))
    assert row["coarse"] == 1.0 and row["fine"] == 0.8 and not row["passed"]


def test_a_failed_run_fails_the_check():
    m = _metrics(np.random.default_rng(6))
    ok = np.ones(100, dtype=bool)
    ok[7] = False
    rep = S.compare_steps(_cfg(), {1e-3: _records(m, ok), 5e-4: _records(m)})
    assert not rep["passed"] and rep["failed_runs"]["0.001"] == [7]
    assert rep["runs"] == 100 and all(c["n"] == 99 for c in rep["comparisons"])


def test_the_report_is_deterministic():
    rng = np.random.default_rng(7)
    a, b = _metrics(rng), _metrics(rng)
    r1 = S.compare_steps(_cfg(), {1e-3: _records(a), 5e-4: _records(b)})
    r2 = S.compare_steps(_cfg(), {1e-3: _records(a), 5e-4: _records(b)})
    assert json.dumps(r1, sort_keys=True) == json.dumps(r2, sort_keys=True)
    # independent samples of one distribution: the intervals contain 0 for most quantities
    assert sum(c["lo"] <= 0 <= c["hi"] for c in r1["comparisons"]) >= 9


def test_bad_inputs_are_one_line_errors(tmp_path):
    cfg = _cfg()
    with pytest.raises(ValueError, match=r"--runs 5: --check-step needs at least 20 runs.*\[20, 1000000\]"):
        S.check_step(cfg, 5, tmp_path)
    with pytest.raises(C.ConfigError, match="dt_plant"):
        S.step_config(cfg, 3e-4)                     # not a divisor of the 1 ms control period
    d = mc_dict(**{"sim.dt_plant": {"dist": "choice", "values": [1e-3, 5e-4]}})
    with pytest.raises(ValueError, match="varies sim.dt_plant"):
        S.check_step(C.parse_config(d), 20, tmp_path)
    assert not any(tmp_path.iterdir())


def test_plant_max_step_is_the_smallest_over_the_sampled_plants():
    from fitsmc.build import build_arm, build_friction, build_plant_friction
    from fitsmc.plant import max_step

    d = mc_dict(**{"plant.friction_scale.sigma0": {"dist": "uniform", "low": 1.0, "high": 3.0, "per_joint": True}})
    cfg = C.parse_config(d)
    ms = S.plant_max_step(cfg, 6, 0)
    rc = C.parse_config(mc_dict())
    arm = build_arm(rc.arm)
    unsampled = max_step(arm, build_plant_friction(build_friction(rc.friction, arm.n, arm), rc.plant.friction_scale),
                         np.asarray(rc.sim.q0, dtype=float))
    # a stiffer bristle (sigma0 x up to 3) shortens the pre-sliding time constant: a smaller bound
    assert 0 < ms["max_step_s"] < unsampled and 0 <= ms["run"] < 6


def test_cli_check_step_end_to_end(tmp_path, capsys):
    d = mc_dict(t_final=0.2)
    d["sim"]["dt_plant"] = 1e-3
    p = write_cfg(tmp_path, d)
    out = tmp_path / "chk"
    code = main(["montecarlo", str(p), "--runs", "20", "--check-step", "--workers", "1", "--quiet", "--out", str(out)])
    text = capsys.readouterr().out
    rep = json.loads((out / S.CHECK_FILE).read_text())
    assert code == (0 if rep["passed"] else 1)
    assert rep["steps"] == [1e-3, 5e-4, 2.5e-4] and rep["runs"] == 20
    assert "plant-step check of sim.dt_plant = 0.001 s against 0.0005, 0.00025 s on 20 runs" in text
    assert (out / "step_check.md").exists() and (out / "step_check.png").stat().st_size > 0
    for h in rep["steps"]:
        assert sum(1 for _ in open(S.step_dir(out, h) / "runs.jsonl")) == 20
    assert math.isfinite(rep["plant_max_step"]["max_step_s"]) and rep["inside_max_step"]
    # run again: every folder is resumed, nothing recomputed, the same report
    before = (out / S.CHECK_FILE).read_text()
    assert main(["montecarlo", str(p), "--runs", "20", "--check-step", "--workers", "1", "--quiet", "--no-plots",
                 "--out", str(out)]) == code
    after = json.loads((out / S.CHECK_FILE).read_text())
    assert {k: v for k, v in after.items() if k != "wall_time_s"} == {k: v for k, v in json.loads(before).items()
                                                                     if k != "wall_time_s"}


def test_cli_check_step_fails_beyond_the_plant_max_step(tmp_path, capsys):
    # stiff sampled bristles put 1 ms beyond the plant's accuracy bound: the runs are refused and the check fails
    d = mc_dict(**{"plant.friction_scale.sigma0": {"dist": "uniform", "low": 2.6, "high": 3.0, "per_joint": True}})
    d["sim"]["dt_plant"] = 1e-3
    p = write_cfg(tmp_path, d)
    out = tmp_path / "chk"
    code = main(["montecarlo", str(p), "--runs", "20", "--check-step", "--workers", "1", "--quiet", "--no-plots",
                 "--out", str(out)])
    text = capsys.readouterr().out
    rep = json.loads((out / S.CHECK_FILE).read_text())
    assert code == 1 and not rep["passed"] and not rep["inside_max_step"]
    assert rep["plant_max_step"]["max_step_s"] < 1e-3
    assert "FAIL" in text and "run(s) failed at 0.001 s" in text


def test_cli_check_step_refuses_a_scheduler(tmp_path, capsys):
    d = mc_dict()
    d["sim"]["dt_plant"] = 1e-3
    p = write_cfg(tmp_path, d)
    code = main(["montecarlo", str(p), "--runs", "20", "--check-step", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "--check-step" in err and "Traceback" not in err


def test_intervals_are_simultaneous_so_a_null_step_passes():
    # independent batches of one distribution ("a step without effect"): with 11 differences at
    # 95 % each about 0.55 would exclude 0 by chance per check; the Bonferroni intervals keep the
    # family's false alarms at <= 5 %
    passed = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        rep = S.compare_steps(_cfg(), {1e-3: _records(_metrics(rng, 40)), 5e-4: _records(_metrics(rng, 40))},
                              rel_tol=0.0, fraction_tol=0.0)
        assert rep["interval_confidence"] == pytest.approx(1 - 0.05 / 11)
        passed += rep["passed"]
    assert passed >= 7


def test_a_folder_of_another_experiment_is_refused_before_anything_runs(tmp_path):
    d = mc_dict(t_final=0.05)
    d["sim"]["dt_plant"] = 1e-3
    cfg = C.parse_config(d)
    out = tmp_path / "chk"
    fine = S.step_dir(out, 2.5e-4)
    fine.mkdir(parents=True)
    (fine / "runs.jsonl").write_text('{"run": 0}\n')
    (fine / "experiment.json").write_text('{"id": "someone-else"}')
    with pytest.raises(ValueError, match=r"dt_0.00025 holds runs of another experiment .*'someone-else'.*choose another --out"):
        S.check_step(cfg, 20, out, workers=1, progress=False)
    assert not S.step_dir(out, 1e-3).exists()          # nothing ran

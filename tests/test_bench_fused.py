"""The hand-fused kernel (fitsmc.bench_fused) computes fitsmc's map, and its agreement check can fail."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import fitsmc
from fitsmc import bench_fused as bf
from fitsmc.bench_scenarios import Q_FINAL, kernel_scenario
from fitsmc.controller import FITSMC
from fitsmc.friction import LuGre
from fitsmc.simulation import simulate


def test_fused_trajectory_is_fitsmcs_at_every_step():
    """The whole bench horizon (5 s, 50,000 plant steps), both logged at every step: bitwise equal."""
    chk = bf.check_agreement(5.0)
    assert chk["steps"] == 50_000
    assert chk["agreement_rad"] <= bf.AGREEMENT_LIMIT_RAD and chk["agrees"]
    assert chk["bitwise"], chk


def test_fused_log_grid_matches_simulate():
    """At the scenario's own log period (1 ms) the fused log holds the same samples as simulate's."""
    arm, fr, kw = kernel_scenario(0.05)
    res = simulate(arm, fr, **kw)
    fz = bf.run_fused(0.05)
    assert fz["code"] == bf.FUSED_OK and fz["steps"] == 500
    np.testing.assert_array_equal(fz["time"], res.time)
    for key in ("q", "qd", "z", "tau"):
        np.testing.assert_array_equal(fz[key], getattr(res, key), err_msg=key)


@pytest.mark.parametrize("col", [bf.G_ALPHA, bf.G_U2])
def test_agreement_check_fails_on_a_perturbed_map(col):
    """One gain moved by one part in 1e6 is a different map: the check must say so."""
    arm, fr, kw = kernel_scenario(0.2)
    link, world, fric, gains, qf = bf.pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    gains = gains.copy()
    gains[:, col] *= 1.0 + 1e-6
    chk = bf.check_agreement(0.2, packed=(link, world, fric, gains, qf))
    assert not chk["agrees"] and not chk["bitwise"]
    assert chk["agreement_rad"] > bf.AGREEMENT_LIMIT_RAD


def test_agreement_nan_and_shape_never_pass():
    a = np.zeros((5, 4))
    assert bf.agreement(a, a) == 0.0
    b = a.copy()
    b[2, 1] = np.nan
    assert bf.agreement(a, b) == np.inf
    assert bf.agreement(a, a[:4]) == np.inf
    assert bf.agreement(a[:0], a[:0]) == np.inf
    b = a.copy()
    b[3, 3] = 2e-12
    assert bf.agreement(a, b) == pytest.approx(2e-12)


def test_bench_fused_reports_no_ratio_when_the_maps_disagree(monkeypatch):
    monkeypatch.setattr(bf, "check_agreement", lambda t_final: {"agreement_rad": 1e-3, "bitwise": False,
                                                                 "steps": 10, "agrees": False})
    out = bf.bench_fused(repeats=1, t_final=0.002, processes=1)
    assert out["kernel_vs_hand_fused"] is None and out["ratio"] is None
    assert out["repeats"] == bf.MIN_PAIRS == 8 and len(out["fused_cpu_s"]) == 8      # at least 8, alternating
    assert "no ratio" in bf.fused_lines(out)


def test_bench_fused_keys_and_sentence():
    out = bf.bench_fused(repeats=9, t_final=0.01, processes=2)
    assert out["agrees"] and out["bitwise"]
    # 10 pairs (even: A B, B A) in each of 2 processes
    assert out["repeats"] == 10 and out["processes"] == 2
    assert len(out["fitsmc_cpu_s"]) == len(out["fused_cpu_s"]) == 20
    assert out["kernel_vs_hand_fused"] > 0 and out["fitsmc_steps_per_s"] > 0 and out["fused_steps_per_s"] > 0
    r = out["ratio"]
    assert r["min"] <= r["ci95"][0] <= r["median"] <= r["ci95"][1] <= r["max"] and r["n"] == 20
    assert len(r["processes"]) == 2
    # the figure is the median of the pairs' ratios, each pair's two runs from one process
    pairs = np.array(out["fused_cpu_s"]) / np.array(out["fitsmc_cpu_s"])
    assert out["kernel_vs_hand_fused"] == pytest.approx(float(np.median(pairs)))
    json.dumps(out)
    line = bf.fused_lines(out)
    assert "bitwise" in line and "x of it" in line


def test_pooled_ratio_is_the_median_of_every_pair_with_its_interval():
    # process 1: fitsmc twice as fast in every pair; process 2: equal
    per = [([1.0, 1.0, 1.0], [2.0, 2.0, 2.0]), ([1.0, 1.0], [1.0, 1.0])]
    r = bf.pooled_ratio(per)
    assert r["median"] == 2.0 and r["n"] == 5 and r["min"] == 1.0 and r["max"] == 2.0
    assert r["processes"] == [2.0, 1.0]
    assert 1.0 <= r["ci95"][0] <= r["ci95"][1] <= 2.0
    assert bf.pooled_ratio(per) == r                       # a fixed seed: the same interval every time
    same = bf.pooled_ratio([([1.0, 2.0], [1.0, 2.0])])
    assert same["median"] == 1.0 and same["ci95"] == [1.0, 1.0]
    # nothing timed, or a time that is no time, gives no ratio
    assert bf.pooled_ratio([]) is None
    assert bf.pooled_ratio([([1.0, 0.0], [1.0, 1.0])]) is None
    assert bf.pooled_ratio([([1.0, np.nan], [1.0, 1.0])]) is None


@pytest.mark.parametrize("bad", [0, 65, 1.5, True, "2"])
def test_bench_fused_refuses_a_bad_process_count(bad):
    with pytest.raises(ValueError, match=r"processes must be an integer in 1\.\.64"):
        bf.bench_fused(processes=bad)


def test_a_timing_process_that_fails_is_reported_with_its_last_line(monkeypatch):
    monkeypatch.setattr(bf, "_PAIRS_CHILD", "raise SystemExit('no kernels here')")
    with pytest.raises(RuntimeError, match=r"a timing process failed \(exit 1\): no kernels here"):
        bf._pairs_in_process(2, 0.002, True)


def test_a_timing_process_that_hangs_is_stopped_and_reported(monkeypatch):
    monkeypatch.setattr(bf, "_PAIRS_CHILD", "import time; time.sleep(30)")
    monkeypatch.setattr(bf, "PAIRS_TIMEOUT_S", 0.5)
    with pytest.raises(RuntimeError, match=r"did not finish in 0.5 s \(2 pairs of 0.002 s simulated\)"):
        bf._pairs_in_process(2, 0.002, True)


@pytest.mark.parametrize("fitsmc_first", [True, False])
def test_time_pairs_alternates_which_kernel_runs_first(monkeypatch, fitsmc_first):
    import fitsmc.simulation as sim

    order = []
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: order.append("fitsmc"))
    monkeypatch.setattr(bf, "run_fused", lambda *a, **k: order.append("fused"))
    out = bf.time_pairs(4, 0.002, fitsmc_first=fitsmc_first)
    assert len(out["fitsmc_cpu_s"]) == len(out["fused_cpu_s"]) == 4
    a, b = ("fitsmc", "fused") if fitsmc_first else ("fused", "fitsmc")
    # a warm-up run of each, then A B, B A, A B, B A
    assert order == ["fitsmc", "fused", a, b, b, a, a, b, b, a]


def test_pack_scenario_refuses_what_it_does_not_code():
    arm, fr, kw = kernel_scenario(0.01)
    with pytest.raises(ValueError, match=r"friction.enabled must be true on every joint"):
        bf.pack_scenario(arm, LuGre(4, enabled=[True, False, True, True]), kw["controller"], Q_FINAL)
    for key, val in (("switch", "tanh"), ("feedback", "s"), ("reaching_inside_mass", False)):
        ctl = FITSMC(arm, **{**dict(feedback="none"), key: val})
        with pytest.raises(ValueError, match=rf"controller.{key} must be"):
            bf.pack_scenario(arm, fr, ctl, Q_FINAL)
    with pytest.raises(ValueError, match=r"controller must be FITSMC"):
        bf.pack_scenario(arm, fr, object(), Q_FINAL)
    with pytest.raises(ValueError, match=r"must have 4 joints"):
        bf.pack_scenario(arm, LuGre(3), kw["controller"], Q_FINAL)
    pris = fitsmc.ed7220c(joints=4)
    m = pris.model
    jt = np.array(m.jtype)
    jt[1] = 1.0
    fake = type("A", (), {"model": m._replace(jtype=jt), "n": 4})()
    with pytest.raises(ValueError, match=r"arm.jtype must be all revolute"):
        bf.pack_scenario(fake, fr, kw["controller"], Q_FINAL)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "1"])
def test_run_fused_refuses_bad_times(bad):
    with pytest.raises(ValueError, match=r"t_final must be a finite number > 0 s"):
        bf.run_fused(bad)
    with pytest.raises(ValueError, match=r"dt must be a finite number > 0 s"):
        bf.run_fused(0.01, dt=bad)
    with pytest.raises(ValueError, match=r"log_period must be a finite number > 0 s"):
        bf.run_fused(0.01, log_period=bad)


def test_fused_reports_a_non_finite_torque():
    """A NaN in the model reaches the torque first: the run stops with a code, as fitsmc's block error."""
    arm, fr, kw = kernel_scenario(0.01)
    link, world, fric, gains, qf = bf.pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    link = link.copy()
    link[2, bf.L_MASS] = np.nan
    out = bf.run_fused(0.01, packed=(link, world, fric, gains, qf))
    assert out["code"] == bf.FUSED_TORQUE and out["steps"] == 0


def test_fused_reports_divergence():
    """A violent reaching gain diverges within the run: code and step reported, never a silent finish."""
    arm, fr, kw = kernel_scenario(1.0)
    link, world, fric, gains, qf = bf.pack_scenario(arm, fr, kw["controller"], Q_FINAL)
    gains = gains.copy()
    gains[:, bf.G_U1] = 1e12
    out = bf.run_fused(1.0, packed=(link, world, fric, gains, qf))
    assert out["code"] in (bf.FUSED_DIVERGED, bf.FUSED_SINGULAR, bf.FUSED_TORQUE)
    assert out["steps"] < 10_000


def test_fused_source_runs_without_jit():
    """Under NUMBA_DISABLE_JIT the same source (plain Python) gives the jitted trajectory on a short run."""
    code = ("import json; from fitsmc.bench_fused import run_fused; r = run_fused(0.002, log_period=1e-4); "
            "print(json.dumps(r['q'].tolist()))")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    q_py = np.array(json.loads(out.stdout))
    q_jit = bf.run_fused(0.002, log_period=1e-4)["q"]
    assert q_py.shape == q_jit.shape == (21, 4)
    assert np.max(np.abs(q_py - q_jit)) <= 1e-12

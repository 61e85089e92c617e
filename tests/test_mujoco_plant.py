"""MuJoCo as a second plant (fitsmc.plant_mujoco, issue 11 item 5).

Oracles: MuJoCo's own mass matrix and bias forces against the arm's (the model it loads is the
arm), fitsmc's plant on the same closed loop (the two integrators agree to first order in the
step), the Python fallback loop against the compiled one (bitwise), and the fitsmc loop's
statuses (divergence, block errors) on the same failures.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import fitsmc  # noqa: E402
from fitsmc import config as C  # noqa: E402
from fitsmc import plant_mujoco as P  # noqa: E402
from fitsmc.build import build  # noqa: E402
from fitsmc.friction import LuGre  # noqa: E402
from fitsmc.metrics import evaluate_run  # noqa: E402
from fitsmc.reference import Step  # noqa: E402
from fitsmc.simulation import SimResult, simulate  # noqa: E402

from helpers import ROOT, short_config_text  # noqa: E402
from test_simulation import (DIVERGED_MSG, FailingController, ZeroTorque, all_arrays,  # noqa: E402
                             assert_bitwise_equal, ctc_run)

PAPER = ROOT / "configs" / "paper.toml"


@pytest.fixture(scope="module")
def arm4():
    return fitsmc.ed7220c(joints=4)


def _cfg(engine="mujoco", **sim):
    d = C.config_to_dict(C.parse_config(__import__("tomllib").loads(short_config_text(**sim))))
    d["plant"] = {"engine": engine}
    return C.parse_config(d)


# ============================================================================ the model
@pytest.mark.parametrize("joints, payload", [(4, 1.0), (5, 0.0)])
def test_mujoco_model_is_the_arm(joints, payload):
    """M(q) and c(q, qd) + g(q) of the loaded URDF with armature equal the arm's to 1e-12."""
    arm = fitsmc.ed7220c(joints=joints, payload=payload)
    m = P.mujoco_model(arm, dt=1e-4)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for _ in range(8):
        q, v = rng.uniform(-2, 2, arm.n), rng.uniform(-3, 3, arm.n)
        d.qpos[:] = q
        d.qvel[:] = v
        mujoco.mj_forward(m, d)
        M = np.zeros((arm.n, arm.n))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(M, arm.mass_matrix(q), rtol=0, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(d.qfrc_bias, arm.bias(q, v), rtol=0, atol=1e-11 * (1 + np.abs(d.qfrc_bias).max()))
    assert m.opt.timestep == 1e-4
    assert m.opt.integrator == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    np.testing.assert_array_equal(m.opt.gravity, arm.gravity_vector)


def test_joint_limits_are_off_unless_asked_for(arm4):
    assert not np.any(P.mujoco_model(arm4, dt=1e-4).jnt_limited)
    m = P.mujoco_model(arm4, dt=1e-4, joint_limits=True)
    assert np.all(m.jnt_limited)
    np.testing.assert_allclose(m.jnt_range, arm4.limits)


# ============================================================================ the same loop
def test_same_result_shape_signals_and_metrics_as_fitsmc(arm4):
    a = build(_cfg("fitsmc", t_final=0.2)).simulate()
    run = build(_cfg("mujoco", t_final=0.2))
    b = run.simulate()
    assert a.status == b.status == "ok"
    assert b.meta["engine"] == "mujoco" and a.meta["engine"] == "fitsmc"
    aa, bb = all_arrays(a), all_arrays(b)
    assert aa.keys() == bb.keys()
    for k in aa:
        assert aa[k].shape == bb[k].shape, k
        assert np.all(np.isfinite(bb[k])), k
    # the controller's own outputs on the same samples: reference identical, torques close
    np.testing.assert_array_equal(a.q_ref, b.q_ref)
    np.testing.assert_array_equal(a.time, b.time)
    # measured: 3.4e-4 rad (ctc, 1 rad steps, dt 1e-4); first order in dt, see the paper test
    assert np.abs(a.q - b.q).max() < 1e-3
    ev = evaluate_run(b, run.arm, drive_torque=run.drive_torque(b))
    ea = evaluate_run(a, run.arm)
    assert ev["aggregate"].keys() == ea["aggregate"].keys()
    assert ev["aggregate"]["rms_error_rad"] == pytest.approx(ea["aggregate"]["rms_error_rad"], rel=1e-2)


def test_friction_logged_is_the_torque_mujoco_applied(arm4):
    """A passive arm on the fitsmc plant vs MuJoCo: z, friction and the motion match, and the
    bristle state stays inside its bound |z| <= tau_s / sigma0 (the exact update)."""
    kw = dict(reference=Step(4, 0.0, 0.0), controller=ZeroTorque(4), t_final=0.3, dt_plant=1e-4,
              q0=[0.0, -0.5, 0.5, 0.3], throw=False)
    fr = LuGre(4)
    a = simulate(arm4, fr, **kw)
    b = simulate(arm4, fr, engine="mujoco", **kw)
    assert a.success and b.success, (a.message, b.message)
    assert np.all(np.abs(b.z) <= fr.z_bound() * (1 + 1e-12))
    assert np.abs(a.q - b.q).max() < 2e-3
    assert np.abs(a.friction - b.friction).max() < 0.05 * np.abs(a.friction).max()


def test_compiled_loop_equals_the_python_loop(arm4, monkeypatch):
    cfg = _cfg("mujoco", t_final=0.02, control_period=5e-4, log_period=2e-4)
    run = build(cfg)
    assert P._library_step(mujoco) is not None       # the compiled loop really runs here
    fast = run.simulate()
    monkeypatch.setattr(P, "_library_step", lambda mj: None)
    slow = run.simulate()
    assert_bitwise_equal(fast, slow)


def test_chunked_equals_one_call(arm4):
    run = build(_cfg("mujoco", t_final=0.05))
    a = run.simulate(chunk_wall_time=float("inf"))
    b = run.simulate(chunk_wall_time=1e-9)
    assert_bitwise_equal(a, b)


# ============================================================================ failures
def test_divergence_stops_with_the_prefix(arm4):
    # omega h = 5 > 2: the semi-implicit Euler step is unstable on the closed loop (the fitsmc
    # loop's test uses omega = 1500, which implicitfast still integrates stably)
    res = ctc_run(arm4, omega=5000.0, zeta=0.05, q_final=0.1, t_final=1.0, dt_plant=1e-3, throw=False,
                  engine="mujoco")
    assert res.status == "diverged", res.message
    m = DIVERGED_MSG.match(res.message)
    assert m, res.message
    step = int(m[1])
    assert 2 <= step < 200 and res.meta["plant_steps"] == step == len(res.time)
    for k, v in all_arrays(res).items():
        assert np.all(np.isfinite(v)), k


def test_mujoco_warnings_go_to_the_result_not_the_working_directory(arm4, tmp_path, monkeypatch, capfd):
    """MuJoCo prints its warnings and appends them to ./MUJOCO_LOG.TXT by default; fitsmc writes
    only under --out, so they are collected into res.meta["mujoco_warnings"]."""
    monkeypatch.chdir(tmp_path)
    previous = mujoco.get_mju_user_warning()
    res = ctc_run(arm4, omega=5000.0, zeta=0.05, q_final=0.1, t_final=1.0, dt_plant=1e-3, throw=False,
                  engine="mujoco")
    assert res.status == "diverged"
    assert any("QACC" in w for w in res.meta["mujoco_warnings"]), res.meta["mujoco_warnings"]
    assert list(tmp_path.iterdir()) == []
    assert "WARNING" not in capfd.readouterr().err
    assert mujoco.get_mju_user_warning() is previous       # the handler is restored


def test_huge_velocity_diverges_instead_of_resetting(arm4):
    """MuJoCo would reset its state on a bad acceleration; the run must say diverged."""
    res = simulate(arm4, LuGre(4, enabled=False), reference=Step(4, 0.0, 0.0), controller=ZeroTorque(4),
                   t_final=1.0, dt_plant=1e-3, qd0=[0.0, 0.0, 3e6, 0.0], throw=False, engine="mujoco")
    assert res.status == "diverged", res.message
    assert DIVERGED_MSG.match(res.message)
    assert res.meta["plant_steps"] < 1000


def test_block_error_names_the_block(arm4):
    res = simulate(arm4, LuGre(4), reference=Step(4, 0.0, 0.0), controller=FailingController(4, t_fail=0.0025),
                   t_final=0.01, dt_plant=1e-4, control_period=5e-4, throw=False, engine="mujoco")
    assert res.status == "block error"
    assert res.message.startswith("controller block 'failing' returned error code 7 at plant step 25 (t = 0.0025 s)")
    assert len(res.time) == 5


def test_unknown_engine_is_refused(arm4, tmp_path):
    with pytest.raises(ValueError, match=r'plant.engine must be "fitsmc" or "mujoco", got \'bullet\''):
        ctc_run(arm4, engine="bullet")
    p = tmp_path / "bad.toml"
    p.write_text(short_config_text() + '\n[plant]\nengine = "bullet"\n')
    with pytest.raises(C.ConfigError, match=r"plant\.engine"):
        C.load_config(p)


# ============================================================================ MuJoCo missing
def test_missing_mujoco_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)      # `import mujoco` raises ImportError
    with pytest.raises(P.MissingExtraError) as ei:
        build(_cfg("mujoco"))
    msg = str(ei.value)
    assert "\n" not in msg and "pip install 'fitsmc[mujoco]'" in msg and 'plant.engine = "mujoco"' in msg
    assert isinstance(ei.value, ValueError) and isinstance(ei.value, ImportError)


def test_missing_mujoco_cli_exit_2(tmp_path):
    cfg = tmp_path / "mj.toml"
    cfg.write_text(short_config_text() + '\n[plant]\nengine = "mujoco"\n')
    code = ("import sys; sys.modules['mujoco'] = None; from fitsmc.cli import main; "
            f"sys.exit(main(['simulate', {str(cfg)!r}, '--out', {str(tmp_path / 'out')!r}, '--quiet']))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fitsmc: error: plant.engine = \"mujoco\" needs the MuJoCo package")
    assert "Traceback" not in p.stderr


def test_numba_disable_jit_runs_the_python_loop(tmp_path):
    out = tmp_path / "nojit.npz"
    code = ("import sys, tomllib; sys.path.insert(0, %r); from helpers import short_config_text; "
            "from fitsmc import config as C; from fitsmc.build import build; "
            "d = C.config_to_dict(C.parse_config(tomllib.loads(short_config_text(t_final=0.005)))); "
            "d['plant'] = {'engine': 'mujoco'}; build(C.parse_config(d)).simulate().save_npz(%r)"
            % (str(ROOT / "tests"), str(out)))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert p.returncode == 0, p.stderr[-2000:]
    py = SimResult.load_npz(out)
    jit = build(_cfg("mujoco", t_final=0.005)).simulate()
    for k, v in all_arrays(jit).items():
        np.testing.assert_allclose(all_arrays(py)[k], v, rtol=1e-12, atol=1e-12, err_msg=k)


# ============================================================================ the paper scenario
#: max |q_fitsmc - q_mujoco| per joint over the paper run [rad], measured (waist, shoulder, elbow,
#: wrist): dt 1e-4: 2.55e-4, 3.45e-4, 4.66e-4, 5.06e-4; dt 5e-5: 1.27e-4, 1.72e-4, 2.33e-4, 2.53e-4
PAPER_AGREEMENT = {1e-4: [2.55e-4, 3.45e-4, 4.66e-4, 5.06e-4], 5e-5: [1.27e-4, 1.72e-4, 2.33e-4, 2.53e-4]}
MARGIN = 1.5


@pytest.mark.slow
def test_paper_scenario_plants_agree_to_first_order():
    """FIT-SMC + RED + FFNN on the paper scenario, on both plants at two steps.

    The residual is the integrators': MuJoCo's implicitfast is semi-implicit Euler with one
    linearly implicit friction step, fitsmc's plant RK4 with a Newton-converged implicit
    friction step, so the difference is O(dt): halving the step halves it (measured ratio 2.00).
    """
    run = build(C.load_config(PAPER))
    dq = {}
    for dt in PAPER_AGREEMENT:
        kw = dict(dt_plant=dt, control_period=dt, log_period=1e-4)
        a = run.simulate(**kw)
        b = run.simulate(engine="mujoco", **kw)
        assert a.status == b.status == "ok", (a.message, b.message)
        dq[dt] = np.abs(a.q - b.q).max(axis=0)
        assert np.all(dq[dt] <= MARGIN * np.asarray(PAPER_AGREEMENT[dt])), (dt, dq[dt].tolist())
        # both settle on the same steps: the final errors agree to 1e-6 rad
        assert np.abs(a.q[-1] - b.q[-1]).max() < 1e-6
    ratio = dq[1e-4] / dq[5e-5]
    assert np.all((ratio > 1.7) & (ratio < 2.3)), ratio.tolist()


# ============================================================================ compare --engines
def test_compare_puts_the_plants_side_by_side(tmp_path):
    import csv

    from fitsmc.compare import compare

    res = compare(_cfg("fitsmc", t_final=0.1), controllers=["ctc", "pid"], engines=["fitsmc", "mujoco"],
                  out=tmp_path, plots=False)
    assert list(res["records"]) == ["ctc@fitsmc", "ctc@mujoco", "pid@fitsmc", "pid@mujoco"]
    assert [r["engine"] for r in res["records"].values()] == ["fitsmc", "mujoco"] * 2
    assert [r.meta["engine"] for r in res["results"].values()] == ["fitsmc", "mujoco"] * 2
    rows = list(csv.DictReader((tmp_path / "compare.csv").open()))
    assert [r["controller"] for r in rows] == list(res["records"])
    a, b = (float(rows[i]["rms_error_rad"]) for i in (0, 1))
    assert b == pytest.approx(a, rel=1e-2)
    assert "plant fitsmc, mujoco" in (tmp_path / "compare.md").read_text()
    # one engine: plain names, the config's engine
    one = compare(_cfg("mujoco", t_final=0.02), controllers=["ctc"])
    assert list(one["records"]) == ["ctc"] and one["records"]["ctc"]["engine"] == "mujoco"


@pytest.mark.parametrize("flag, want", [("fitsmc,bullet", "--engines: 'bullet' is not one of fitsmc, mujoco"),
                                        ("mujoco,mujoco", "--engines must name each plant engine once")])
def test_compare_engines_flag_errors(tmp_path, capsys, flag, want):
    from fitsmc.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text(short_config_text())
    code = main(["compare", str(cfg), "--engines", flag, "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and want in err[0]


# ============================================================================ the coupling, against a NumPy twin
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _held_torque(fr, v, z, dt):
    zn, zm, zd = fr.step(v, z, dt)
    return fr.sigma0 * zm + fr.sigma1 * zd + fr.sigma2 * v


@settings(derandomize=True, deadline=None, max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), speed=st.sampled_from([0.0, 1e-3, 0.05, 1.0, 8.0]),
       dt=st.sampled_from([1e-4, 5e-5, 1e-3]))
def test_one_mujoco_step_is_the_linearly_implicit_friction_step(seed, speed, dt):
    """What the module docstring claims MuJoCo solves, computed with NumPy:
    (M + h T') dv = h (tau - c - g - T(v0)), q1 = q0 + h v1 (semi-implicit Euler), with T(v0) the
    held torque of the exact bristle update (LuGre.step) and T' its central-difference slope
    clamped at 0; then z1 = the exact update at v1."""
    arm = fitsmc.ed7220c(joints=4)
    fr = LuGre(4)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, 4)
    v = speed * rng.uniform(-1, 1, 4)
    z = fr.z_bound() * rng.uniform(-0.9, 0.9, 4)
    tau = rng.uniform(-20, 20, 4)
    m = P.mujoco_model(arm, dt=dt)
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = v
    work = np.zeros((6, 4))
    damping0 = np.zeros(4)
    P._friction_linear(fr.model, d.qvel, z, dt, work, d.qfrc_applied, m.dof_damping, damping0, tau)
    mujoco.mj_step(m, d)
    # the NumPy twin
    T0 = _held_torque(fr, v, z, dt)
    eps = 1e-7 * np.maximum(np.abs(v), 1e-3)
    slope = np.empty(4)
    for i in range(4):
        vp, vm = v.copy(), v.copy()
        vp[i] += eps[i]
        vm[i] -= eps[i]
        slope[i] = (_held_torque(fr, vp, z, dt)[i] - _held_torque(fr, vm, z, dt)[i]) / (2 * eps[i])
    # at v = 0 the slope has a kink (|v|): the kernel takes sign(0) = 0, the one-sided mean
    slope = np.where(v == 0.0, work[4], np.maximum(slope, 0.0))
    np.testing.assert_allclose(work[4], slope, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(work[3], T0, rtol=1e-12, atol=1e-12)
    A = arm.mass_matrix(q) + dt * np.diag(slope)
    v1 = v + np.linalg.solve(A, dt * (tau - arm.bias(q, v) - T0))
    np.testing.assert_allclose(d.qvel, v1, rtol=1e-6, atol=1e-9 * (1 + np.abs(v1).max()))
    np.testing.assert_allclose(d.qpos, q + dt * d.qvel, rtol=0, atol=1e-14)

"""The shipped URDF-arm configs (issue 11, "Done when"): the UR5 and the Panda inside their
drives' limits, the joint speed check against the URDF's ``<limit velocity>``, and the README's
UR5 path (simulate -> animate -> MuJoCo plant -> compare) end to end."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.arm import ed7220c, from_urdf
from fitsmc.arm.stops import speed_excess
from fitsmc.arm.urdf_import import example_robot_data_dir
from fitsmc.build import build
from fitsmc.cli import main

from helpers import example_robot_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UR5 = "ur_description/urdf/ur5_robot.urdf"
PANDA = "panda_description/urdf/panda.urdf"


def _erd(rel: str) -> Path:
    return example_robot_file(rel)


# ============================================================================ speed check
def test_speed_excess_closed_form():
    arm = from_urdf(_erd(UR5))          # velocity limits 3.15 (joints 0-2), 3.2 (3-5) rad/s
    qd = np.zeros((5, 6))
    qd[3, 2] = -3.2                     # beyond 3.15, negative direction counts
    qd[4, 2] = 3.3                      # the peak comes later than the first excess
    qd[1, 4] = 3.2                      # exactly at the limit: the drive can do it
    qd[2, 0] = 3.1499                   # just inside
    assert speed_excess(arm, qd) == [(2, 3.3, 3.15, 3)]
    assert speed_excess(arm, np.zeros((0, 6))) == []
    # no limit: the presets (inf), and any object without one
    assert speed_excess(ed7220c(joints=4), np.full((3, 4), 1e6)) == []
    assert speed_excess(object(), np.full((3, 2), 1e6)) == []


def test_speed_excess_nan_is_not_hidden():
    # a NaN speed is the non_finite check's business: speed_excess neither raises nor flags it
    arm = from_urdf(_erd(UR5))
    qd = np.zeros((3, 6))
    qd[1, 0] = np.nan
    qd[2, 1] = 10.0
    assert [e[0] for e in speed_excess(arm, qd)] == [1]


def test_run_beyond_the_speed_limit_is_suspect():
    # the paper's 0.5 rad steps through the paper's gains on an ideal actuator: the joints pass
    # 3.15 rad/s within a few ms; the run finishes but says the drive could not have done it
    _erd(UR5)
    step = ('reference={kind = "step", initial = [0.0, -1.5707963267948966, 0.0, -1.5707963267948966, 0.0, 0.0], '
            'final = [0.5, -1.0707963267948966, 0.5, -1.0707963267948966, 0.5, 0.5]}')
    cfg = C.load_config(ROOT / "configs" / "ur5.toml", overrides=[
        step, 'actuator={kind = "ideal"}', 'estimator={kind = "none"}', "sim.t_final=0.05"])
    res = build(cfg).simulate(throw=False)
    assert res.status == "suspect"
    fails = [f for f in res.meta["sanity"] if f["check"] == "joint_speed"]
    assert fails, res.meta["sanity"]
    for f in fails:
        j = res.joint_names.index(f["joint"])
        assert f["value"] == pytest.approx(np.abs(res.qd[:, j]).max()) and f["value"] > f["bound"]
        assert f["bound"] in (3.15, 3.2) and "velocity limit" in f["message"] and f["joint"] in f["message"]
    assert "joint_speed" in res.message


# ============================================================================ shipped configs
#: (config, URDF, largest final joint error [rad], largest final tool error [mm], largest
#: commanded torque as a share of the effort limit): measured 1.6e-5 rad, 0.03 mm, 0.48 (UR5);
#: 3.8e-4 rad, 0.003 mm, 0.79 (Panda: Table 2's stiction on 12 N m wrists)
SHIPPED = [("ur5.toml", UR5, 1e-4, 0.1, 0.6), ("panda.toml", PANDA, 1e-3, 0.5, 0.9)]


@pytest.mark.slow
@pytest.mark.parametrize("name, urdf, err, tool_mm, share", SHIPPED, ids=[s[0] for s in SHIPPED])
def test_shipped_urdf_config_stays_inside_the_drive_limits(name, urdf, err, tool_mm, share):
    from fitsmc.metrics import evaluate_run

    _erd(urdf)
    run = build(C.load_config(ROOT / "configs" / name))
    res = run.simulate(throw=False)
    assert res.status == "ok" and res.meta["sanity"] == [], res.message
    effort = np.asarray(run.arm.effort_limit)
    assert np.all(np.isfinite(effort))                   # the URDF's limits reached the actuator
    np.testing.assert_array_equal(run.blocks["actuator"].torque_limit, effort)
    # the controller's command never asks for more than `share` of a limit: no saturation
    cmd = np.abs(res.signals["tau_command"]).max(axis=0)
    assert np.all(cmd <= share * effort), (cmd / effort).round(2).tolist()
    assert np.all(np.abs(res.qd).max(axis=0) < run.arm.velocity_limit)
    m = evaluate_run(res, run.arm, drive_torque=run.drive_torque(res))
    assert m["aggregate"]["max_final_error_rad"] < err
    assert m["aggregate"]["final_tool_error_mm"] < tool_mm


# ============================================================================ README path
def _readme_commands(heading: str) -> list[str]:
    """The ``fitsmc`` command lines of the README section under ``heading``, in order (up to
    the next heading of the same or a higher level; ``#`` lines inside code blocks are no
    headings)."""
    lines = (ROOT / "README.md").read_text().splitlines()
    level = len(heading.split()[0])
    i = lines.index(heading)
    out, code = [], False
    for ln in lines[i + 1:]:
        if ln.startswith("```"):
            code = not code
            continue
        m = re.match(r"(#+) ", ln)
        if not code and m and len(m.group(1)) <= level:
            break
        if code and ln.startswith("fitsmc "):
            out.append(ln.split("  #")[0].strip())
    return out


#: the recipes, as the README prints them (the test below runs exactly these, on a short horizon)
RECIPES = [
    "fitsmc simulate configs/ur5.toml --out out/ur5",
    "fitsmc animate out/ur5/result.npz --out out/ur5/ur5.gif",
    "fitsmc simulate configs/ur5.toml --set plant.engine=mujoco --out out/ur5-mujoco",
    "fitsmc compare configs/ur5.toml --engines fitsmc,mujoco --out out/ur5-compare",
]


#: the README's "Running the controllers on MuJoCo" commands (the paper one was run by hand
#: for the issue-11 report: both rows ok, the same metrics to 3 digits)
MUJOCO_RECIPES = [
    "fitsmc simulate configs/ur5.toml --set plant.engine=mujoco --out out/ur5-mujoco",
    "fitsmc compare configs/paper.toml --controllers fitsmc --engines fitsmc,mujoco --out results/engines",
]


def test_readme_ur5_recipes_are_the_tested_ones():
    assert _readme_commands("## Your own robot") == RECIPES
    assert _readme_commands("### Running the controllers on MuJoCo") == MUJOCO_RECIPES
    assert MUJOCO_RECIPES[0] in RECIPES


@pytest.mark.slow
def test_readme_ur5_path_end_to_end(tmp_path, monkeypatch):
    """The README's UR5 commands, verbatim but for a 0.3 s horizon, a 2 s training set and
    (for compare) the FIT-SMC rows only: metrics, an animation, the MuJoCo plant agreeing with
    fitsmc's, and compare on both engines."""
    import imageio.v3 as iio

    pytest.importorskip("mujoco")
    _erd(UR5)
    text = (ROOT / "configs" / "ur5.toml").read_text()
    for key, val in {"t_final": 0.3, "train_duration": 2.0}.items():
        text, k = re.subn(rf"(?m)^{key} = \S+", f"{key} = {val!r}", text)
        assert k == 1, key
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "ur5.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    extra = {"simulate": ["--quiet"], "animate": ["--quiet"],
             "compare": ["--quiet", "--no-plots", "--controllers", "fitsmc"]}
    for cmd in RECIPES:
        argv = shlex.split(cmd)[1:]
        assert main(argv + extra[argv[0]]) == 0, cmd
    out = tmp_path / "out"
    m = json.loads((out / "ur5" / "metrics.json").read_text())
    assert m["status"] == "ok" and len(m["joints"]) == 6
    assert (out / "ur5" / "response.png").stat().st_size > 0 and (out / "ur5" / "tool_path.png").stat().st_size > 0
    frames = iio.imread(out / "ur5" / "ur5.gif", index=None)
    assert frames.shape[0] == round(0.3 * 25) + 1
    # the arm moves between the first and the last frame, and is drawn (not a blank figure)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0
    assert (frames[0] < 128).any()
    a, b = np.load(out / "ur5" / "result.npz"), np.load(out / "ur5-mujoco" / "result.npz")
    assert json.loads((out / "ur5-mujoco" / "metrics.json").read_text())["status"] == "ok"
    # the two plants agree (full 2 s run: 3.2e-4 rad on wrist 3, 1.3e-5 rad elsewhere)
    assert np.abs(a["q"] - b["q"]).max() < 1e-3
    rows = json.loads((out / "ur5-compare" / "compare.json").read_text())["controllers"]
    assert {k: v["status"] for k, v in rows.items()} == {"fitsmc@fitsmc": "ok", "fitsmc@mujoco": "ok"}


# ============================================================================ reference speed
def test_reference_too_fast_closed_forms():
    from types import SimpleNamespace as NS

    from fitsmc.arm.stops import reference_too_fast

    arm = from_urdf(_erd(UR5))
    q0 = np.zeros(6)
    # quintic: 1.875 A / D; joint 1 at 3.15 * 1.0 / 1.875 rad in 1 s is exactly at the limit
    a = np.zeros(6)
    a[1], a[4] = 3.15 / 1.875, 2.0
    bad = reference_too_fast(arm, NS(kind="quintic", initial=q0, final=a, duration=1.0))
    assert len(bad) == 1 and "joint 4 (wrist_2_joint)" in bad[0] and "3.75" in bad[0] and "3.2" in bad[0]
    assert reference_too_fast(arm, NS(kind="quintic", initial=a, final=q0, duration=2.0)) == []
    # sine: 2 pi f A
    bad = reference_too_fast(arm, NS(kind="sine", offset=0.0, amplitude=-0.6, frequency=1.0, phase=0.0))
    assert [b.split(" (")[0][-7:] for b in bad] == ["joint 0", "joint 1", "joint 2", "joint 3", "joint 4", "joint 5"]
    assert reference_too_fast(arm, NS(kind="sine", offset=0.0, amplitude=0.5, frequency=1.0, phase=0.0)) == []
    # a step has no speed of its own; an arm without limits is never too fast
    assert reference_too_fast(arm, NS(kind="step", initial=0.0, final=10.0, t_step=0.0)) == []
    assert reference_too_fast(ed7220c(joints=4), NS(kind="quintic", initial=0.0, final=100.0, duration=0.1)) == []


def test_too_fast_reference_is_warned_about_before_the_run():
    _erd(UR5)
    fast = ["reference.duration=0.5", 'estimator={kind = "none"}', "sim.t_final=0.01"]
    with pytest.warns(UserWarning, match=r"peak speed .* = 3\.75 on joint 0 \(shoulder_pan_joint\) exceeds its "
                                         r"velocity limit 3\.15 .*\(and 5 more\)"):
        build(C.load_config(ROOT / "configs" / "ur5.toml", overrides=fast))

"""fitsmc animate and the 3-D tool-path figure (fitsmc.animate, issue 11 item 6)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import fitsmc
from fitsmc import animate as A
from fitsmc.build import build
from fitsmc.cli import main
from fitsmc.simulation import SimResult

from helpers import short_config, short_config_text

imageio = pytest.importorskip("imageio")


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A 0.2 s ctc-step run saved by 'fitsmc simulate' (result folder)."""
    d = tmp_path_factory.mktemp("anim")
    cfg = short_config(d, t_final=0.2, log_period=1e-3)
    out = d / "run"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 0
    return out


def _frames(path):
    import imageio.v3 as iio

    return iio.imread(path, index=None)


def test_gif_frame_count_size_and_content(saved, tmp_path):
    out = tmp_path / "arm.gif"
    info = A.animate(saved / "result.npz", out, fps=20, speed=0.5, dpi=50)
    # 0.2 s at half speed is 0.4 s of video: 0, 0.025, ..., 0.2 s -> 9 frames
    assert info["frames"] == 9
    np.testing.assert_allclose(info["t"], np.linspace(0, 0.2, 9), atol=1e-12)
    fr = _frames(out)
    assert fr.shape[0] == 9 and fr.shape[1:3] == (info["size"][1], info["size"][0])
    assert info["size"] == (320, 240)
    first = fr[0].astype(float)
    # the first frame is not blank: many colours, and the arm's blue is drawn
    assert first.std() > 5 and len(np.unique(fr[0].reshape(-1, 3), axis=0)) > 20
    blue = (np.abs(first - [0, 114, 178]).sum(axis=2) < 60).sum()
    assert blue > 50
    # the arm moves: the frames differ
    assert np.abs(fr[-1].astype(float) - first).mean() > 0.5


def test_skeleton_is_the_forward_kinematics():
    arm = fitsmc.ed7220c(joints=4)
    q = np.array([0.3, -0.7, 0.4, 0.2])
    pts = A.skeleton(arm, q)
    R, o = arm.frames(q)
    assert pts.shape == (arm.n + 2, 3)
    np.testing.assert_allclose(pts[:-1], o)
    np.testing.assert_allclose(pts[-1], arm.tool_position(q))


def test_arm_is_rebuilt_from_the_stored_config(saved):
    res = SimResult.load_npz(saved / "result.npz")
    arm = A.arm_of_result(res)
    ref = build(fitsmc.config.parse_config(res.config)).arm
    assert arm.joint_names == res.joint_names
    np.testing.assert_array_equal(arm.mass, ref.mass)
    res.config = {}
    with pytest.raises(ValueError, match="carries no config to rebuild the arm"):
        A.arm_of_result(res)


def test_frame_times_and_limits():
    np.testing.assert_allclose(A.frame_times(0.0, 1.0, 10, 1.0), np.linspace(0, 1, 11), atol=1e-12)
    # the end is always shown
    t = A.frame_times(0.0, 1.05, 10, 1.0)
    assert t[-1] == 1.05 and len(t) == 12
    with pytest.raises(ValueError, match="lower --fps or raise --speed"):
        A.frame_times(0.0, 3600.0, 25, 1.0)


@pytest.mark.parametrize("kw, match", [
    (dict(fps=0), r"--fps must be a finite number in \(0, 120\], got 0"),
    (dict(fps=-5), r"--fps must be"),
    (dict(fps=math.nan), r"--fps must be"),
    (dict(speed=0.0), r"--speed must be a finite number"),
    (dict(dpi=5), r"--dpi must be a finite number in \[20, 400\], got 5"),
    (dict(dpi=1e6), r"--dpi must be a finite number in \[20, 400\], got 1000000"),
    # one range in every --dpi message (0 and NaN used to say "(0, 400]")
    (dict(dpi=0), r"--dpi must be a finite number in \[20, 400\], got 0"),
    (dict(dpi=math.nan), r"--dpi must be a finite number in \[20, 400\], got nan"),
])
def test_bad_arguments_are_one_line_errors(saved, tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        A.animate(saved / "result.npz", tmp_path / "a.gif", **kw)
    assert not (tmp_path / "a.gif").exists()


def test_non_finite_angles_and_directory_out_are_refused(saved, tmp_path):
    res = SimResult.load_npz(saved / "result.npz")
    res.q = res.q.copy()
    res.q[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"q is not finite at sample 3"):
        A.animate(res, tmp_path / "a.gif")
    (tmp_path / "d.gif").mkdir()
    with pytest.raises(ValueError, match=r"is a directory"):
        A.animate(saved, tmp_path / "d.gif")


def test_one_sample_result_is_one_still(saved, tmp_path):
    res = SimResult.load_npz(saved / "result.npz")
    for k in SimResult.ARRAYS:
        setattr(res, k, getattr(res, k)[:1])
    res.signals = {k: v[:1] for k, v in res.signals.items()}
    info = A.animate(res, tmp_path / "one.gif", dpi=30)
    assert info["frames"] == 1 and _frames(tmp_path / "one.gif").shape[0] == 1


def test_window_outside_the_run(saved, tmp_path):
    with pytest.raises(ValueError, match=r"must lie inside the run"):
        A.animate(saved, tmp_path / "a.gif", t_start=0.1, t_end=5.0)


def _cli(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("case", ["missing", "not npz", "other npz", "unknown ext", "fps<=0", "no out folder",
                                  "folder without result"])
def test_cli_bad_input_exit_2_one_line(saved, tmp_path, capsys, case):
    res = str(saved / "result.npz")
    out = str(tmp_path / "arm.gif")
    argv = ["animate", res, "--out", out]
    if case == "missing":
        argv[1] = str(tmp_path / "nope.npz")
        want = "no such file"
    elif case == "not npz":
        p = tmp_path / "text.npz"
        p.write_text("hello")
        argv[1] = str(p)
        want = "not an .npz archive"
    elif case == "other npz":
        p = tmp_path / "other.npz"
        np.savez(p, x=np.arange(3.0))
        argv[1] = str(p)
        want = "missing keys"
    elif case == "unknown ext":
        argv[3] = str(tmp_path / "arm.avi")
        want = "unknown extension '.avi'; use one of .gif, .mp4"
    elif case == "fps<=0":
        argv += ["--fps", "0"]
        want = "--fps must be a finite number in (0, 120], got 0.0"
    elif case == "no out folder":
        argv[3] = str(tmp_path / "no" / "such" / "arm.gif")
        want = "does not exist"
    else:
        argv[1] = str(tmp_path)
        want = "a folder without result.npz"
    code, err = _cli(argv, capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fitsmc: error: ") and want in lines[0], err
    assert "Traceback" not in err


def test_another_tools_npz_with_our_keys_is_refused(saved, tmp_path, capsys):
    """An npz with every key but a foreign header format."""
    src = dict(np.load(saved / "result.npz"))
    hdr = json.loads(str(src["header"][()]))
    hdr["format"] = "someone-else"
    src["header"] = np.array(json.dumps(hdr))
    p = tmp_path / "foreign.npz"
    np.savez(p, **src)
    code, err = _cli(["animate", str(p), "--out", str(tmp_path / "a.gif")], capsys)
    assert code == 2 and "not a fitsmc result file" in err


def test_cli_writes_the_gif(saved, tmp_path, capsys):
    out = tmp_path / "arm.gif"
    code = main(["animate", str(saved), "--out", str(out), "--fps", "10", "--dpi", "40", "--quiet"])
    assert code == 0
    assert "wrote" in capsys.readouterr().out
    assert _frames(out).shape[0] == 3          # 0, 0.1, 0.2 s


@pytest.mark.slow
def test_mp4(saved, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "arm.mp4"
    info = A.animate(saved, out, fps=25, dpi=50)
    assert out.stat().st_size > 1000
    reader = imageio.v2.get_reader(out, format="FFMPEG")
    n = sum(1 for _ in reader)
    reader.close()
    assert n == info["frames"] == 6


def test_mp4_without_ffmpeg_is_one_line(saved, tmp_path, capsys):
    code = ("import sys; sys.modules['imageio_ffmpeg'] = None; from fitsmc.cli import main; "
            f"sys.exit(main(['animate', {str(saved)!r}, '--out', {str(tmp_path / 'a.mp4')!r}]))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'fitsmc[video]'" in lines[0]


def test_simulate_writes_the_tool_path_figure(saved):
    assert (saved / "tool_path.png").stat().st_size > 10_000
    files = {f["name"] for f in json.loads((saved / "manifest.json").read_text())["files"]}
    assert "tool_path.png" in files


def test_tool_path_figure_on_a_result(tmp_path):
    run = build(fitsmc.config.parse_config(tomllib.loads(short_config_text(t_final=0.05))))
    res = run.simulate()
    fig = A.plot_tool_path(res, run.arm, tmp_path / "tp.png")
    assert type(fig).__name__ == "Figure"           # notebook-friendly: the Figure, saved only with a path
    assert (tmp_path / "tp.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="has joints"):
        A.plot_tool_path(res, fitsmc.ed7220c(joints=4), tmp_path / "tp4.png")


def _mujoco_renders() -> bool:
    code = ("import os; os.environ.setdefault('MUJOCO_GL', 'egl'); import mujoco; "
            "m = mujoco.MjModel.from_xml_string('<mujoco/>'); r = mujoco.Renderer(m, 16, 16); r.close()")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def test_mujoco_renderer(saved, tmp_path):
    pytest.importorskip("mujoco")
    if not _mujoco_renders():
        pytest.skip("no headless OpenGL context for MuJoCo here")
    # its own process: MUJOCO_GL is read when mujoco is first imported
    out = tmp_path / "mj.gif"
    p = subprocess.run([sys.executable, "-m", "fitsmc.cli", "animate", str(saved), "--out", str(out),
                        "--renderer", "mujoco", "--fps", "10", "--dpi", "40", "--quiet"],
                       capture_output=True, text=True, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 0, p.stderr
    fr = _frames(out)
    assert fr.shape == (3, 192, 256, 3)
    assert fr[0].astype(float).std() > 20 and np.abs(fr[-1].astype(float) - fr[0]).mean() > 0.2
    # the arm's blue capsules are in the picture
    assert (np.abs(fr[0].astype(float) - [0, 114, 178]).sum(axis=2) < 90).sum() > 30


def test_unknown_renderer(saved, tmp_path):
    with pytest.raises(ValueError, match=r"--renderer must be one of matplotlib, mujoco, got 'vtk'"):
        A.animate(saved, tmp_path / "a.gif", renderer="vtk")

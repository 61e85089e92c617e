"""Issue 9, A4 (ranges), A6 and C2: degenerate block parameters are refused with their bound,
arm files are never cut silently and resolve against the config's folder, and a huge bad value
is reported in bounded time with a short message."""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

import fitsmc.config as C
from fitsmc.arm import Arm
from fitsmc.arm.model import MAX_JOINTS, preset_path
from fitsmc.build import build
from fitsmc.config import ConfigError, load_config, parse_config

PRESET = Path(str(preset_path("ed7220c")))


def _refused(data, *needles):
    with pytest.raises(ConfigError) as exc:
        parse_config(data)
    msg = str(exc.value)
    for needle in needles:
        assert needle in msg, msg
    return msg


# ============================================================================ A4 ranges
@pytest.mark.parametrize("data, needles", [
    # a sensor that cannot resolve the motion
    ({"sensor": {"kind": "encoder", "counts_per_rev": 8.0}}, ["sensor.counts_per_rev = 8", ">= 64"]),
    ({"reference": {"final": 0.002}, "sensor": {"kind": "encoder", "counts_per_rev": 1000.0}},
     ["sensor.counts_per_rev = 1000 on joint 0", "one count (0.00628 rad)", "motion (0.002 rad)", ">= 3142"]),
    ({"sensor": {"kind": "encoder", "noise_std": 0.5}}, ["sensor.noise_std", "less than or equal to 0.1"]),
    ({"reference": {"final": 0.01}, "sensor": {"kind": "encoder", "noise_std": 0.05}},
     ["sensor.noise_std = 0.05 rad on joint 0", "smaller than the reference's motion (0.01 rad)"]),
    ({"sim": {"t_final": 0.5, "control_period": 1e-3}, "sensor": {"kind": "encoder", "delay": 1000}},
     ["sensor.delay = 1000 samples (1 s)", "at most half the run", "<= 250 samples"]),
    ({"sim": {"t_final": 0.2, "control_period": 1e-3}, "sensor": {"kind": "encoder", "delay": 199}},
     ["sensor.delay = 199 samples", "at most half the run", "<= 100 samples"]),
    ({"estimator": {"kind": "nn", "hidden_units": 200}}, ["estimator.hidden_units", "less than or equal to 32"]),
    # gains that overflow
    ({"controller": {"kind": "fitsmc", "alpha": 1e300}}, ["controller.alpha", "less than or equal to 100000"]),
    ({"controller": {"kind": "fitsmc", "alpha": 2.89e13}}, ["controller.alpha"]),
    ({"controller": {"kind": "smc", "switch_gain": 1e300}}, ["controller.switch_gain", "1e+08"]),
    ({"controller": {"kind": "pid", "kp": 1e300, "ki": 1.0, "kd": 1.0}}, ["controller.kp", "1e+12"]),
    ({"controller": {"kind": "ctc", "zeta": 1e300}}, ["controller.zeta", "100"]),
    ({"observer": {"kind": "red", "eps": 1e6}}, ["observer.eps", "1000"]),
    ({"observer": {"kind": "red", "eps": 1000.0, "beta": 1e-3}},
     ["observer.accel_bound = ", "on joint 0: the Eq. 17-18 gains", "exceed 1e+12", "observer.beta"]),
    ({"observer": {"kind": "levant", "lipschitz": 1e300}}, ["observer.lipschitz"]),
    ({"observer": {"kind": "backward_difference", "filter_time_constant": 1e300}}, ["observer.filter_time_constant"]),
    ({"estimator": {"kind": "nn", "adapt_rate": 1e300}}, ["estimator.adapt_rate"]),
    ({"reference": {"kind": "quintic", "duration": 1e-300}},
     ["reference.duration = 1e-300 s must be at least one control period (0.0001 s)"]),
    # signals that overflow or alias
    ({"reference": {"final": 1e300}}, ["reference.final", "less than or equal to 100"]),
    ({"sim": {"q0": 1e300}}, ["sim.q0"]),
    ({"reference": {"kind": "sine", "frequency": 600.0}, "sim": {"control_period": 1e-3}},
     ["reference.frequency = 600 Hz on joint 0", "Nyquist rate 0.5 / control_period = 500 Hz"]),
    ({"actuator": {"kind": "limited", "disturbance": {"kind": "sine", "amplitude": 1.0, "frequency": 6000.0}}},
     ["actuator.disturbance.frequency = 6000 Hz", "Nyquist rate 0.5 / sim.dt_plant = 5000 Hz"]),
    ({"actuator": {"kind": "limited", "disturbance": {"kind": "constant", "amplitude": 1e300}}},
     ["actuator.disturbance.amplitude"]),
])
def test_degenerate_block_parameters_are_refused_with_their_bound(data, needles):
    msg = _refused(data, *needles)
    assert len(msg) < 400, msg


def test_the_paper_scale_values_stay_accepted():
    # an encoder fine enough for a 2 mrad step, noise below it, a 50 Hz sine at 1 kHz
    parse_config({"reference": {"final": 0.002}, "sensor": {"kind": "encoder", "counts_per_rev": 4096 * 50.0,
                                                            "noise_std": 1e-4}})
    parse_config({"reference": {"kind": "sine", "frequency": 50.0}, "sim": {"control_period": 1e-3}})
    parse_config({"observer": {"kind": "red"}, "controller": {"kind": "fitsmc"}})


@pytest.mark.parametrize("make, pattern", [
    (lambda a: __import__("fitsmc").observer.RED(2, eps=1e6), r"observer\.eps must be > 0\.0 and <= 1000\.0"),
    (lambda a: __import__("fitsmc").observer.RED(2, eps=1000.0, beta=1e-3), r"Eq\. 17-18 gains"),
    (lambda a: __import__("fitsmc").controller.FITSMC(a, alpha=1e300), r"controller\.alpha: must be less than or equal to 100000"),
    (lambda a: __import__("fitsmc").controller.SMC(a, switch_gain=1e300), r"controller\.switch_gain"),
    (lambda a: __import__("fitsmc").controller.PID(a, kp=1e300, ki=0.0, kd=0.0), r"controller\.kp"),
    (lambda a: __import__("fitsmc").controller.ComputedTorque(a, zeta=1e300), r"controller\.zeta"),
    (lambda a: __import__("fitsmc").sensors.Encoder(a.n, counts_per_rev=8.0), r"sensor\.counts_per_rev must be 0"),
    (lambda a: __import__("fitsmc").sensors.Encoder(a.n, noise_std=0.5), r"sensor\.noise_std must be <= 0\.1 rad"),
])
def test_block_constructors_check_the_same_bounds(make, pattern):
    import fitsmc

    with pytest.raises(ValueError, match=pattern):
        make(fitsmc.ed7220c(joints=2))


# ============================================================================ A6 arm files
def _arm_text(joints: int) -> str:
    one = PRESET.read_text().split("[[joint]]")
    head, rows = one[0], one[1:]
    rows = (rows * (joints // len(rows) + 1))[:joints]
    return head + "".join("[[joint]]" + r.replace('name = "', f'name = "j{i}_', 1) for i, r in enumerate(rows))


def test_max_joints_agree():
    from typing import get_args

    # joints is Optional (None = all joints of the arm): the bound sits on the int branch
    inner = get_args(C.ArmConfig.model_fields["joints"].annotation)[0]
    le = [m.le for m in get_args(inner)[1:] if hasattr(m, "le")] + \
        [m.le for m in getattr(get_args(inner)[1], "metadata", []) if hasattr(m, "le")]
    assert C.MAX_JOINTS == MAX_JOINTS == le[0]


def test_a_six_joint_arm_file_loads_whole_and_a_huge_one_is_refused(tmp_path):
    # issue 11: the DH file was capped at 5 joints; a 6-joint file now loads with all 6
    (tmp_path / "arm6.toml").write_text(_arm_text(6))
    assert Arm.from_file(tmp_path / "arm6.toml").n == 6
    cfg = tmp_path / "c.toml"
    cfg.write_text('[arm]\nfile = "arm6.toml"\n[reference]\nfinal = 0.5\n')
    assert load_config(cfg).arm.joints == 6
    assert build(load_config(cfg)).arm.n == 6
    (tmp_path / "big.toml").write_text(_arm_text(MAX_JOINTS + 1))
    with pytest.raises(ValueError, match=rf"big\.toml: the arm file has {MAX_JOINTS + 1} joints; fitsmc supports at most {MAX_JOINTS}"):
        Arm.from_file(tmp_path / "big.toml")


def test_joints_beyond_the_file_are_refused(tmp_path):
    (tmp_path / "arm3.toml").write_text(_arm_text(3))
    cfg = tmp_path / "c.toml"
    cfg.write_text('[arm]\nfile = "arm3.toml"\n')
    assert build(load_config(cfg)).arm.n == 3      # the default: all joints of the file
    cfg.write_text('[arm]\nfile = "arm3.toml"\njoints = 4\n')
    with pytest.raises(ValueError, match=r"^arm\.joints = 4 is more than the 3 joints"):
        build(load_config(cfg))
    cfg.write_text('[arm]\nfile = "arm3.toml"\njoints = 3\n')
    assert build(load_config(cfg)).arm.n == 3
    cfg.write_text('[arm]\nfile = "arm3.toml"\njoints = 2\n')     # fewer: locked, as documented
    assert build(load_config(cfg)).arm.n == 2


def test_relative_files_resolve_against_the_config_folder(tmp_path, monkeypatch):
    (tmp_path / "arms").mkdir()
    (tmp_path / "arms" / "arm.toml").write_text(_arm_text(5))
    (tmp_path / "cfg").mkdir()
    cfg = tmp_path / "cfg" / "c.toml"
    cfg.write_text('[arm]\nfile = "../arms/arm.toml"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded = load_config(cfg)
    assert Path(loaded.arm.file) == (tmp_path / "cfg" / "../arms/arm.toml")
    assert Path(loaded.arm.file).is_absolute()
    run = build(loaded)
    ref = Arm.from_file(tmp_path / "arms" / "arm.toml", joints=5, payload=1.0)
    assert np.array_equal(run.arm.mass, ref.mass)
    # a relative config path works too, and an absolute file path is kept
    monkeypatch.chdir(tmp_path)
    assert Path(load_config(Path("cfg") / "c.toml").arm.file).resolve() == (tmp_path / "arms" / "arm.toml")
    cfg.write_text(f'[arm]\nfile = "{(tmp_path / "arms" / "arm.toml").as_posix()}"\n')
    assert load_config(cfg).arm.file == str(tmp_path / "arms" / "arm.toml")


def test_a_missing_file_names_the_key_and_the_resolved_path(tmp_path, monkeypatch):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[estimator]\nkind = "nn"\nfile = "nets/w.npz"\n')
    monkeypatch.chdir("/")
    with pytest.raises(ConfigError) as exc:
        load_config(cfg)
    msg = str(exc.value)
    assert "estimator.file = 'nets/w.npz'" in msg and str(tmp_path / "nets" / "w.npz") in msg
    assert f"relative to the config's folder {tmp_path}" in msg and "\n" not in msg
    # a config built from a dict has no folder: the working directory, said so
    with pytest.raises(ValueError, match=r"arm\.file = 'nope\.toml': no such file /nope\.toml \(relative to the "
                                         r"working directory\)"):
        build(parse_config({"arm": {"file": "nope.toml"}}))


def test_a_bundled_config_without_a_folder_resolves_against_the_cwd(tmp_path, monkeypatch):
    class Bundled:                      # an importlib.resources Traversable inside a zip
        def read_bytes(self):
            return b'[arm]\nfile = "arm.toml"\n'

        def __str__(self):
            return "fitsmc/configs/x.toml"

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"relative to the working directory: the config has no folder"):
        load_config(Bundled())
    (tmp_path / "arm.toml").write_text(_arm_text(5))
    assert load_config(Bundled()).arm.file == str(tmp_path / "arm.toml")


# ============================================================================ C2 bounded validation
def test_a_huge_bad_list_is_refused_fast_with_a_short_message(tmp_path):
    items = ",".join(["-1"] * 300_000)
    p = tmp_path / "big.toml"
    p.write_text(f'[controller]\nkind = "fitsmc"\nalpha = [{items}]\n')
    assert p.stat().st_size < C.MAX_CONFIG_BYTES
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    elapsed = time.perf_counter() - t0
    msg = str(exc.value)
    assert len(msg) - len(str(p)) < 300, msg
    assert "controller.alpha" in msg and "300000 items" in msg
    assert elapsed < 30   # generous: the bound is the pre-pass, not the machine (was 715 s)


@pytest.mark.parametrize("data, key", [
    ({"controller": {"kind": "fitsmc", "alpha": [-1.0] * 900}}, f"controller.alpha: must have at most {MAX_JOINTS} items (one per joint), got 900"),
    ({"controller": {"kind": "fitsmc", "alpha": "x" * 100_000}}, "controller.alpha"),
    ({"controller": {"kind": "f" * 100_000}}, "controller.kind: must be one of"),
    ({"controller": {"kind": "fitsmc", "k" * 100_000: 1}}, "unknown key"),
    ({"compare": {"controllers": ["pid"] * 50}}, f"compare.controllers: must have at most {len(C.COMPARE_CONTROLLERS)} items"),
    ({"name": "x", "description": {str(i): i for i in range(5000)}}, "description: a table of 5000 items"),
])
def test_bad_values_are_echoed_truncated(data, key):
    msg = _refused(data, key)
    assert all(len(line) < 420 for line in msg.splitlines()), msg
    assert "..." in msg or len(msg) < 200


def test_errors_are_listed_up_to_a_limit():
    data = {"controller": {"kind": "fitsmc", **{k: -1.0 for k in ("alpha", "beta", "reaching_linear", "boundary_layer")}},
            "sim": {"t_final": -1.0, "dt_plant": -1.0}, "arm": {"payload": -1.0, "joints": 0},
            "friction": {"sigma0": -1.0, "sigma1": -1.0}}
    msg = _refused(data)
    lines = msg.splitlines()
    assert len(lines) == C.MAX_ERRORS_SHOWN + 1 and re.match(r"^\.\.\. and \d+ more$", lines[-1]), msg


@pytest.mark.parametrize("old,new,needle", [
    ("a = 0.220", "a = 1e200", "arm.a/d must be within +-100 m"),
    ("payload_default = 1.0", "payload_default = -1.0", "payload_default must be a mass in [0, 100000] kg"),
])
def test_arm_file_values_beyond_physical_magnitudes_name_the_key(tmp_path, old, new, needle):
    """Hostile test: a = 1e200 gave 'Eigenvalues did not converge' naming no key; a negative
    payload_default was never checked."""
    from fitsmc.arm import Arm

    src = (Path(__file__).resolve().parents[1] / "src/fitsmc/arm/presets/ed7220c.toml").read_text()
    assert old in src
    p = tmp_path / "arm.toml"
    p.write_text(src.replace(old, new, 1))
    with pytest.raises(ValueError, match=re.escape(needle)):
        Arm.from_file(p)

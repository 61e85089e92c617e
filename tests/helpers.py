"""Small builders shared by several test files (one definition each)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CTC = ROOT / "configs" / "ctc-step.toml"


def short_config_text(**sim) -> str:
    """ctc-step.toml shortened to 0.05 s at dt = 1e-4 (500 plant steps); ``sim`` overrides [sim] keys."""
    values = {"t_final": 0.05, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3, **sim}
    text = CTC.read_text()
    for key, val in values.items():
        text, k = re.subn(rf"(?m)^{key} = .*$", f"{key} = {val!r}", text)
        assert k == 1, key
    return text


def short_config(tmp_path: Path, name="short.toml", **sim) -> Path:
    """:func:`short_config_text` written to ``tmp_path / name``."""
    p = tmp_path / name
    p.write_text(short_config_text(**sim))
    return p


def example_robot_file(rel: str):
    """A URDF of the example-robot-data package (``rel`` under its robots/ folder); the test is
    skipped when the package (a test extra) or the file is missing."""
    import pytest

    from fitsmc.arm.urdf_import import example_robot_data_dir

    try:
        p = example_robot_data_dir() / rel
    except ValueError:
        pytest.skip("example-robot-data is not installed")
    if not p.is_file():
        pytest.skip(f"{rel} not in example-robot-data")
    return p


#: a block module in a file of its own (``.format(gain=...)``): an actuator whose step scales the
#: command by ``GAIN``, to edit between two imports or two processes (the compile child's and the
#: per-count cache's tests)
GAIN_ACTUATOR_BLOCK = """
from fitsmc._jit import component
from fitsmc.blocks import ACTUATOR_SIG

GAIN = {gain}


def gain_actuator(p, st, t, tau_cmd, tau):
    for i in range(tau.shape[0]):
        tau[i] = GAIN * tau_cmd[i]
    return 0


class Block:
    step = component(ACTUATOR_SIG)(gain_actuator)
"""

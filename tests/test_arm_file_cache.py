"""The parsed-arm-file cache (fitsmc.arm.arm_file._read_arm_file): a changed file is read again."""

import os

import numpy as np

from fitsmc.arm import arm_file as af
from fitsmc.arm import model as am


def test_changed_file_is_parsed_again(tmp_path):
    src = am.preset_path("ed7220c")
    p = tmp_path / "arm.toml"
    text = src.read_text()
    p.write_text(text)
    a = am.Arm.from_file(p, joints=4)
    assert "mass = " in text
    first = next(line for line in text.splitlines() if line.strip().startswith("mass = "))
    p.write_text(text.replace(first, first.split("=")[0] + "= 9.5", 1))
    st = os.stat(p)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1))   # even within one clock tick
    b = am.Arm.from_file(p, joints=4)
    assert 9.5 in np.asarray(b.mass) or not np.array_equal(a.mass, b.mass)


def test_callers_cannot_corrupt_the_cache(tmp_path):
    p = tmp_path / "arm.toml"
    p.write_text(am.preset_path("ed7220c").read_text())
    d = af._read_arm_file(p)
    d["joint"].clear()
    assert af._read_arm_file(p)["joint"]
    np.testing.assert_array_equal(am.Arm.from_file(p).mass, am.Arm.from_file(am.preset_path("ed7220c")).mass)


def test_unchanged_file_gives_the_same_immutable_arm(tmp_path):
    p = tmp_path / "arm.toml"
    p.write_text(am.preset_path("ed7220c").read_text())
    a, b = am.Arm.from_file(p, joints=4, payload=1.0), am.Arm.from_file(p, joints=4, payload=1.0)
    assert a is b
    assert not a.mass.flags.writeable                      # shared, so it must be read-only
    assert am.Arm.from_file(p, joints=4, payload=0.5) is not a
    assert am.Arm.from_file(p, joints=3, payload=1.0).n == 3


def test_a_cache_hit_does_not_skip_the_argument_checks(tmp_path):
    # 4.0 == 4 and True == 1 hash alike: a warm cache must still refuse them (found merging issue 14)
    import pytest

    p = tmp_path / "arm.toml"
    p.write_text(am.preset_path("ed7220c").read_text())
    am.Arm.from_file(p, joints=4)
    am.Arm.from_file(p, joints=1)
    for bad in (4.0, True):
        with pytest.raises(ValueError, match=r"^joints must be an integer"):
            am.Arm.from_file(p, joints=bad)

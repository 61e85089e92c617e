"""``fitsmc info`` (issue 13, item 3): the arm, the versions, the numba cache; ``--json`` too."""

from __future__ import annotations

import importlib.metadata
import json
import math

import numpy as np
import pytest

import fitsmc
from fitsmc import envinfo
from fitsmc.cli import main


def test_info_json_holds_the_arm_versions_and_cache(capsys):
    assert main(["info", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    arm = fitsmc.ed7220c(joints=5, payload=1.0)
    assert [j["name"] for j in doc["arm"]["joints"]] == list(arm.joint_names)
    for j, jt in enumerate(doc["arm"]["joints"]):
        assert jt["mass_kg"] == pytest.approx(arm.mass[j])
        np.testing.assert_allclose(jt["inertia_kg_m2"], arm.inertia[j])
        np.testing.assert_allclose(jt["limits_rad"], arm.limits[j])
        assert jt["dh"]["a_m"] == pytest.approx(arm.dh[j, 0]) and jt["dh"]["d_m"] == pytest.approx(arm.dh[j, 2])
    assert doc["arm"]["friction"]["tau_coulomb"] == pytest.approx(6.975275)      # Table 2
    assert doc["versions"]["fitsmc"] == fitsmc.__version__
    assert doc["versions"]["numpy"] == np.__version__
    assert doc["versions"]["numba"] == importlib.metadata.version("numba")
    assert set(doc["versions"]["optional"]) == {name for name, _ in envinfo.OPTIONAL}
    cache = doc["cache"]
    assert set(cache) >= {"dir", "kernels", "loop_cached", "loop_joints", "jit_disabled"}
    if not cache["jit_disabled"]:
        assert isinstance(cache["kernels"], int) and cache["kernels"] >= 0
        # the faster numba flag comparison is in use and fitsmc info says so (fitsmc._numba_flags)
        assert cache["numba_flags"] == "installed"
        assert "numba compile flags: fast comparison installed" in envinfo.info_text(doc)
        # and numba inlines without its callee copies (fitsmc._numba_inline)
        assert cache["numba_inline"] == "installed"
        assert "numba inlining: without the callee copies installed" in envinfo.info_text(doc)


def test_an_absent_optional_package_is_reported_absent(monkeypatch):
    monkeypatch.setattr(envinfo, "OPTIONAL", (("nope", "surely-not-a-package-xyz"),))
    assert envinfo.versions()["optional"] == {"nope": None}
    doc = {"arm": envinfo.arm_info(fitsmc.ed7220c()), "versions": envinfo.versions(), "cache": envinfo.cache_state()}
    assert "nope (not installed)" in envinfo.info_text(doc)


def test_info_text_shows_degrees_and_the_cache(capsys):
    assert main(["info", "--joints", "4", "--payload", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "4 joints, payload 0.5 kg" in out
    assert "[-155.0,  155.0]" in out                          # waist range in degrees
    assert "friction (LuGre" in out and "numba cache:" in out and "versions: fitsmc" in out


@pytest.mark.parametrize("payload", ["nan", "inf", "-1", "11"])
def test_info_bad_payload_exits_2(capsys, payload):
    assert main(["info", "--payload", payload]) == 2
    err = capsys.readouterr().err
    assert "--payload" in err and err.count("\n") == 1


def test_cache_state_after_a_run_in_this_process_is_warm():
    from fitsmc.build import build
    from fitsmc.config import parse_config

    build(parse_config({"arm": {"joints": 2}, "sim": {"t_final": 0.001, "dt_plant": 1e-4}})).simulate()
    st = envinfo.cache_state()
    if st["jit_disabled"]:
        pytest.skip("NUMBA_DISABLE_JIT")
    assert st["loop_cached"] is True and st["kernels"] >= 1
    assert 2 in st["loop_joints"] and all(isinstance(n, int) and n >= 1 for n in st["loop_joints"])
    assert envinfo.cache_is_cold() is False

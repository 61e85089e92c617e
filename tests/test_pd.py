"""PD + gravity compensation (fitsmc.controller.pd), the worked example of docs/extending.md:
its kernel against the NumPy twin, its config table, a closed loop that converges with an exact
model, and its appearance in ``fitsmc compare`` without any edit outside its module."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fitsmc
from fitsmc import config as C
from fitsmc.build import build
from fitsmc.cli import main
from fitsmc.controller.pd import PD, PDConfig, pd_step

try:
    from reference import pd_ref as ref
except ImportError:  # pragma: no cover
    from tests.reference import pd_ref as ref

N = 4


@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=N, payload=1.0)


def test_pd_step_matches_reference(arm):
    rng = np.random.default_rng(5)
    ctl = PD(arm, kp=[300.0, 400.0, 100.0, 30.0], kd=[40.0, 38.0, 11.0, 0.0])
    p, s = ctl.params(), ctl.initial_state(np.zeros(N))
    for k in range(6):
        q, qd = rng.uniform(-1, 1, N), rng.uniform(-2, 2, N)
        refv = rng.uniform(-1, 1, (3, N))
        tf = rng.uniform(-5, 5, N)
        est = np.vstack([q, qd])
        tau, fb, sig = np.zeros(N), np.ones(N), np.zeros((2, N))
        assert pd_step(p, s, 0.01 * k, q, est, refv, tf, tau, fb, sig) == 0
        exp_tau, exp_sig = ref.pd_ref(arm, ctl.kp, ctl.kd, q, qd, refv, tf)
        np.testing.assert_allclose(tau, exp_tau, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(sig, exp_sig, rtol=0, atol=0)
        assert not fb.any()          # no adaptation feedback


def test_pd_config_defaults_and_ranges(arm):
    cfg = C.parse_config({"controller": {"kind": "pd"}})
    assert cfg.controller == PDConfig(kind="pd")
    ctl = build(cfg).blocks["controller"]
    assert isinstance(ctl, PD)
    np.testing.assert_array_equal(ctl.kp, PDConfig.model_fields["kp"].default)
    np.testing.assert_array_equal(PD(arm).kd, PDConfig.model_fields["kd"].default)   # defaults live once
    with pytest.raises(C.ConfigError, match=r"controller\.kp: must be greater than 0 \(got -1\.0\)"):
        C.parse_config({"controller": {"kind": "pd", "kp": -1.0}})
    with pytest.raises(C.ConfigError, match=r"controller\.kind: must be one of 'ctc', .*'pd'"):
        C.parse_config({"controller": {"kind": "pdd"}})
    assert "PDConfig" in C.Config.model_json_schema()["$defs"]


def test_pd_converges_with_an_exact_model():
    # no friction, exact nominal model: PD + G is globally asymptotically stable (Takegaki-Arimoto)
    cfg = C.parse_config({"arm": {"joints": N}, "friction": {"model": "none"},
                          "sim": {"t_final": 4.0, "dt_plant": 1e-3},
                          "reference": {"kind": "step", "final": 0.3},
                          "controller": {"kind": "pd", "kp": 200.0, "kd": 20.0}})
    res = build(cfg).simulate()
    assert res.success
    assert np.max(np.abs(res.q[-1] - 0.3)) < 1e-3


def test_pd_is_in_compare_without_an_edit(tmp_path, capsys):
    cfg_path = tmp_path / "pd.toml"
    cfg_path.write_text('[arm]\njoints = 2\n[friction]\nmodel = "none"\n[sim]\nt_final = 0.5\ndt_plant = 1e-3\n'
                        '[compare.pd]\nkp = 50.0\n')
    assert "pd" in C.COMPARE_CONTROLLERS
    assert main(["compare", str(cfg_path), "--controllers", "pd,ctc", "--out", str(tmp_path / "out"), "--quiet",
                 "--no-plots"]) == 0
    doc = json.loads((tmp_path / "out" / "compare.json").read_text())
    rec = doc["controllers"]["pd"]
    assert rec["status"] == "ok" and rec["blocks"]["controller"]["name"] == "pd"
    assert rec["blocks"]["controller"]["kp"] == [50.0, 50.0]
    assert rec["description"] == PDConfig.description

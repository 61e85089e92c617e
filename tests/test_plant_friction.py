"""``[plant.friction_scale]``: the plant's true friction around the identified (nominal) one (issue 12).

The controller and the friction network keep the identified ``[friction]`` model (times the
``[nominal]`` factors); sampling the plant's factors in a Monte Carlo changes the plant only, so the
network is trained once per process.
"""

from __future__ import annotations

import numpy as np
import pytest

from fitsmc import config as C
from fitsmc.build import FRICTION_PARAMS, build, build_friction
from fitsmc.montecarlo.experiment import run_one
from fitsmc.montecarlo.sampling import sample_run, validate_batch

from helpers import ROOT

REALISTIC = ROOT / "configs" / "realistic.toml"


def _realistic(t_final=0.2, sample=None, controllers=("fitsmc",)) -> dict:
    d = C.config_to_dict(C.load_config(REALISTIC))
    d["sim"]["t_final"] = t_final
    d["reference"]["duration"] = t_final / 2
    d["actuator"]["disturbance"]["t_start"] = t_final / 2
    d["tune"]["t_final"] = None
    d["montecarlo"]["controllers"] = list(controllers)
    if sample is not None:
        d["montecarlo"]["sample"] = sample
    return d


def test_plant_scale_changes_the_plant_not_the_nominal_model():
    d = _realistic()
    scale = {"sigma0": [0.7, 1.0, 1.2, 1.3], "sigma1": 0.9, "sigma2": 1.3, "tau_coulomb": [1.1, 0.9, 1.0, 1.05],
             "tau_static": 0.95, "omega_stribeck": 1.2}
    d["plant"]["friction_scale"] = scale
    cfg = C.parse_config(d)
    run = build(cfg)
    identified = build_friction(cfg.friction, cfg.arm.joints)
    for k in FRICTION_PARAMS:
        np.testing.assert_array_equal(getattr(run.friction, k), getattr(identified, k) * np.broadcast_to(scale[k], (4,)))
        # the controller's model is the identification ([nominal] has no friction factors here)
        np.testing.assert_array_equal(getattr(run.nominal_friction, k), getattr(identified, k))
    np.testing.assert_array_equal(run.blocks["estimator"].friction.tau_coulomb, identified.tau_coulomb)
    # without the table the plant is the identification itself, and so is the nominal model (the paper)
    base = build(C.parse_config(_realistic()))
    assert base.friction is base.nominal_friction


def test_nominal_friction_factors_apply_to_the_identification_not_the_plant():
    d = _realistic()
    d["plant"]["friction_scale"]["tau_coulomb"] = 1.1
    d["nominal"]["tau_coulomb_scale"] = 0.9
    run = build(C.parse_config(d))
    identified = build_friction(C.parse_config(d).friction, 4)
    np.testing.assert_allclose(run.friction.tau_coulomb, identified.tau_coulomb * 1.1)
    np.testing.assert_allclose(run.nominal_friction.tau_coulomb, identified.tau_coulomb * 0.9)


@pytest.mark.parametrize("table, message", [
    ({"tau_coulomb": 1.3}, "plant.friction_scale.tau_static: the plant's tau_static (8.875 N m) must be >= its tau_coulomb"),
    ({"tau_static": 0.7}, "plant.friction_scale.tau_static: the plant's tau_static"),
    ({"sigma0": 0.0}, "plant.friction_scale.sigma0: must be greater than or equal to 0.001"),
    ({"sigma2": float("nan")}, "plant.friction_scale.sigma2"),
    ({"sigma1": [1.0, 1.0]}, "plant.friction_scale.sigma1 must have length 4 (arm.joints), got 2"),
    ({"viscous": 1.0}, "plant.friction_scale.viscous: unknown key"),
])
def test_bad_plant_friction_scale_is_one_line_naming_the_key(table, message):
    d = _realistic()
    d["plant"]["friction_scale"].update(table)
    with pytest.raises(C.ConfigError) as err:
        C.parse_config(d)
    assert message in str(err.value)
    assert "\n" not in str(err.value).strip()


def test_sampled_range_that_breaks_static_above_coulomb_is_refused_before_the_batch():
    d = _realistic(sample={
        "plant.friction_scale.tau_coulomb": {"dist": "uniform", "low": 0.8, "high": 1.2},
        "plant.friction_scale.tau_static": {"dist": "uniform", "low": 0.8, "high": 1.2}})
    with pytest.raises(C.ConfigError, match="tau_static"):
        validate_batch(C.parse_config(d))


def test_realistic_preset_samples_plant_friction():
    cfg = C.load_config(REALISTIC)
    keys = [k for k in cfg.montecarlo.sample if k.startswith("plant.friction_scale.")]
    assert {k.rsplit(".", 1)[1] for k in keys} >= {"sigma2", "tau_coulomb", "tau_static"}
    assert validate_batch(cfg) > 0


def test_monte_carlo_over_plant_friction_trains_the_network_once(monkeypatch):
    """Sampled plant friction: the plant changes (different results), the nominal model and the
    network do not (one training per process, counted)."""
    import fitsmc.config.estimator as E
    import fitsmc.estimator.nn as NN

    sample = {f"plant.friction_scale.{k}": {"dist": "uniform", "low": lo, "high": hi, "per_joint": True}
              for k, lo, hi in (("sigma2", 0.7, 1.3), ("tau_coulomb", 0.9, 1.1), ("tau_static", 0.9, 1.1))}
    base = _realistic(t_final=0.2, sample=sample)
    base["estimator"]["train_duration"] = 2.0   # a short training record: the count matters, not the fit
    trainings, keys = [], set()
    real_train, real_net = NN.train_default, E._trained_net
    real_net.cache_clear()
    monkeypatch.setattr(NN, "train_default", lambda *a, **k: trainings.append(1) or real_train(*a, **k))

    def counted_net(key, *a):
        keys.add(key)
        return real_net(key, *a)

    monkeypatch.setattr(E, "_trained_net", counted_net)
    records = [run_one(base, i, 0) for i in range(3)]
    assert all(r["status"] == "ok" for r in records), [r["message"] for r in records]
    # one nominal friction model (every joint is Table 2), so one network trained for 3 runs x 4 joints
    assert len(keys) == 1
    assert len(trainings) <= 1
    # the plant did change: different samples, different trajectories
    itae = [r["controllers"]["fitsmc"]["metrics"]["itae_rad_s2"] for r in records]
    assert len(set(itae)) == 3, itae
    cfg = C.parse_config(base)
    runs = []
    for i in range(3):
        from fitsmc.montecarlo.sampling import apply_sample

        runs.append(build(C.parse_config(apply_sample(base, sample_run(cfg, 0, i), None))))
    for r in runs[1:]:
        assert not np.array_equal(r.friction.tau_coulomb, runs[0].friction.tau_coulomb)
        for k in FRICTION_PARAMS:
            np.testing.assert_array_equal(getattr(r.nominal_friction, k), getattr(runs[0].nominal_friction, k))

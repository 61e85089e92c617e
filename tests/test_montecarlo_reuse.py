"""What a Monte Carlo worker reuses between runs and controllers (issue 14 item 2), and that reuse
never changes a number: the base config parsed once, input files hashed once per content, the
nominal arm built once per content, the plant's inertia range (max_step) computed once per arm."""

from __future__ import annotations

import os

import numpy as np
import pytest

from fitsmc import build as B
from fitsmc import config as C
from fitsmc import plant
from fitsmc.montecarlo import experiment as E

try:
    from test_montecarlo import REALISTIC, comparable, mc_dict
except ImportError:  # pragma: no cover
    from tests.test_montecarlo import REALISTIC, comparable, mc_dict


def test_base_config_is_parsed_once_per_content():
    d = mc_dict()
    a = E.base_config(d)
    assert E.base_config(mc_dict()) is a                 # an equal dict (another pickle) hits
    d2 = mc_dict(t_final=0.3)
    b = E.base_config(d2)
    assert b is not a and b.sim.t_final == 0.3
    assert C.config_to_dict(a) == C.config_to_dict(C.parse_config(d))


def test_file_hash_follows_the_file_content(tmp_path):
    p = tmp_path / "w.bin"
    p.write_bytes(b"one")
    h1 = E.file_sha256("estimator.file", p)
    assert E.file_sha256("estimator.file", p) == h1
    p.write_bytes(b"other content")                     # rewritten: new size and mtime, hashed again
    h2 = E.file_sha256("estimator.file", p)
    assert h2 != h1
    import hashlib

    assert h2 == hashlib.sha256(b"other content").hexdigest()
    os.unlink(p)
    try:
        E.file_sha256("estimator.file", p)
    except ValueError as exc:
        assert "estimator.file" in str(exc) and "cannot read" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("a missing file must be refused")


def _fresh_nominal(cfg):
    B._NOMINAL_CACHE.clear()
    return B.build_nominal_arm(cfg.arm, cfg.nominal)


def test_nominal_arm_reuse_is_bitwise_the_fresh_build():
    cfg = C.parse_config(mc_dict())
    fresh = _fresh_nominal(cfg)
    again = B.build_nominal_arm(cfg.arm, cfg.nominal)
    assert again is fresh
    d = mc_dict()
    d["nominal"]["mass_scale"] = [0.8, 0.9, 1.0, 1.1]
    other = B.build_nominal_arm(C.parse_config(d).arm, C.parse_config(d).nominal)
    assert other is not fresh and not np.array_equal(other.mass, fresh.mass)
    ref = _fresh_nominal(C.parse_config(d))
    for f in ("mass", "com", "inertia", "armature"):
        assert np.array_equal(getattr(other, f), getattr(ref, f))
    d["nominal"]["payload"] = 0.5                         # the payload is part of the key
    p = B.build_nominal_arm(C.parse_config(d).arm, C.parse_config(d).nominal)
    assert p.payload == 0.5 and p is not other
    assert not p.mass.flags.writeable                     # shared objects must stay immutable


def test_nominal_arm_follows_an_arm_file_rewrite(tmp_path):
    from fitsmc.arm import preset_path

    src = preset_path("ed7220c").read_text()
    assert "\nmass = 9.0\n" in src
    f = tmp_path / "arm.toml"
    f.write_text(src)
    d = mc_dict()
    d["arm"] = {"file": str(f), "joints": 4, "payload": 1.0}
    cfg = C.parse_config(d)
    a = B.build_nominal_arm(cfg.arm, cfg.nominal)
    st = f.stat()
    f.write_text(src.replace("\nmass = 9.0\n", "\nmass = 9.5\n", 1))
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))     # a new mtime even on a coarse clock
    b = B.build_nominal_arm(cfg.arm, cfg.nominal)
    assert b is not a and b.mass[0] != a.mass[0]
    assert b.mass[0] == B.build_arm(cfg.arm, payload=0.0).mass[0] * cfg.nominal.mass_scale


def test_arm_key_sees_every_dynamic_field():
    cfg = C.parse_config(mc_dict())
    arm = B.build_arm(cfg.arm)
    k = plant.arm_key(arm)
    assert plant.arm_key(B.build_arm(cfg.arm)) == k
    for f in ("mass", "com", "inertia", "armature", "limits", "gravity_vector", "tool_offset"):
        v = np.array(getattr(arm, f), dtype=float)
        v.flat[-1] += 1e-12 * max(1.0, abs(v.flat[-1]))
        assert plant.arm_key(arm.replace(**{f: v})) != k, f
    assert plant.arm_key(arm, np.zeros(arm.n)) != plant.arm_key(arm, np.full(arm.n, 1e-9))


def test_max_step_cached_equals_computed():
    cfg = C.parse_config(mc_dict())
    arm = B.build_arm(cfg.arm)
    fr = B.build_friction(cfg.friction, arm.n, arm)
    q = np.asarray(cfg.sim.q0, dtype=float)
    plant._INERTIA_CACHE.clear()
    h1 = plant.max_step(arm, fr, q)
    assert len(plant._INERTIA_CACHE) == 1
    h2 = plant.max_step(arm, fr, q)
    assert h1 == h2 and len(plant._INERTIA_CACHE) == 1
    heavy = arm.replace(inertia=np.asarray(arm.inertia) * 4.0)
    plant.max_step(heavy, fr, q)
    assert len(plant._INERTIA_CACHE) == 2
    assert plant._inertia_range(heavy, q) != plant._inertia_range(arm, q)


def test_run_records_are_the_same_with_warm_and_cold_caches():
    # a worker's later runs (every cache warm) equal the same runs computed with every cache cold
    d = mc_dict(t_final=0.2)
    d["sim"]["dt_plant"] = 1e-3
    base = C.config_to_dict(C.parse_config(d))
    warm = [E.run_one(base, i, 0) for i in range(3)]
    cold = []
    for i in range(3):
        for cache in (E._BASE_CACHE, E._SHA_CACHE, B._NOMINAL_CACHE, plant._INERTIA_CACHE):
            cache.clear()
        cold.append(E.run_one(base, i, 0))
    assert [comparable(r) for r in warm] == [comparable(r) for r in cold]
    assert all(r["status"] == "ok" for r in warm)


def test_workers_that_die_at_start_stop_the_batch_with_one_line(tmp_path, monkeypatch):
    # before: a pool whose workers die before any run started was resubmitted for ever
    from fitsmc.montecarlo import CRASH_ENV, run_montecarlo

    cfg = C.parse_config(mc_dict(t_final=0.05))
    monkeypatch.setenv(CRASH_ENV, "start")
    with pytest.raises(ValueError, match=r"worker processes exited before running anything \(2 pools in a row\); "
                                         r"run with --workers 1"):
        run_montecarlo(cfg, 3, tmp_path / "x", workers=2, progress=False, plots=False, report=lambda m: None)

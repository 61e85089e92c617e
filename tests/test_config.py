"""Tests of fitsmc.config: TOML loading, validation messages, and a bounded generated-input fuzz.

Every rejected config must raise :class:`ConfigError` (never another exception) with one line
per problem naming the dotted key and the allowed range or values; every accepted config must
build.  The large fuzz lives elsewhere (marker ``fuzz``); this one is kept to ~200 examples.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Literal, get_args, get_origin

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from fitsmc import config as C
from fitsmc.build import build
from fitsmc.blocks import available
from fitsmc.config import ConfigError, load_config, parse_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [ROOT / "configs" / "ctc-step.toml", ROOT / "configs" / "paper.toml"]
BUNDLED = sorted((ROOT / "src" / "fitsmc" / "configs").glob("*.toml"))


def write(tmp_path: Path, text, name="c.toml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


# ============================================================================ shipped configs
@pytest.mark.parametrize("path", CONFIGS + BUNDLED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_configs_load(path):
    cfg = load_config(path)
    assert isinstance(cfg, C.Config)
    assert cfg.name in ("ctc-step", "panda", "paper", "realistic", "ur5")
    if cfg.name == "paper":
        assert (cfg.arm.joints, cfg.controller.kind, cfg.observer.kind, cfg.estimator.kind) == (4, "fitsmc", "red", "nn")
        # the paper's setting: exact sensors and actuators, nominal model = plant
        assert (cfg.sensor.kind, cfg.actuator.kind, cfg.nominal) == ("ideal", "ideal", C.NominalConfig())
    elif cfg.name == "realistic":
        assert (cfg.arm.joints, cfg.controller.kind, cfg.sensor.kind, cfg.actuator.kind, cfg.reference.kind) == (
            4, "fitsmc", "encoder", "limited", "quintic")
    elif cfg.name in ("ur5", "panda"):
        # issue 11: the paper's stack on a URDF arm with its end stops and its effort limits
        assert (cfg.arm.joints, cfg.controller.kind, cfg.observer.kind, cfg.estimator.kind, cfg.plant.joint_limits,
                cfg.actuator.kind, cfg.actuator.torque_limit) == (
            6 if cfg.name == "ur5" else 7, "fitsmc", "red", "nn", True, "limited", None)
    else:
        assert (cfg.arm.joints, cfg.controller.kind, cfg.observer.kind) == (5, "ctc", "true_state")
    # a validated config survives its JSON dump unchanged
    assert parse_config(C.config_to_dict(cfg)) == cfg


def test_defaults_are_a_valid_run():
    cfg = parse_config({})
    assert cfg.controller.kind == "ctc" and cfg.observer.kind == "true_state" and cfg.estimator.kind == "none"
    assert cfg.friction.sigma0 == 2750.0 and cfg.sim.dt_plant == 1e-4


# ============================================================================ error messages
BAD = [
    # (TOML text, dotted key, allowed range / value that must appear)
    ('[arm]\njoints = "five"\n', "arm.joints", "valid integer"),
    ("[arm]\njoints = true\n", "arm.joints", "valid integer"),
    ("[arm]\njoints = 33\n", "arm.joints", "less than or equal to 32"),
    ("[arm]\npayload = -1.0\n", "arm.payload", "greater than or equal to 0"),
    ('[controller]\nkind = "fitsmc"\nexponent = 1.5\n', "controller.exponent", "less than 1"),
    ('[controller]\nkind = "fitsmc"\nexponent = [0.5, 0.5, 1.5, 0.5, 0.5]\n', "controller.exponent.2", "less than 1"),
    ('[controller]\nkind = "fitsmc"\nswitch = "bang"\n', "controller.switch", "'sat', 'tanh' or 'sign'"),
    ("[sim]\ndt_plant = -1\n", "sim.dt_plant", "greater than 0"),
    ("[sim]\ndt_plant = 0.5\n", "sim.dt_plant", "less than or equal to 0.1"),
    ("[friction]\ntau_static = 5.0\n", "friction.tau_static", ">= friction.tau_coulomb (6.975275)"),
    ("[friction]\ntau_static = [9.0, 9.0, 5.0, 9.0, 9.0]\n", "friction.tau_static", "on joint 2"),
    ("[sim]\nfoo = 1\n", "sim.foo", "unknown key"),
    ("[bar]\nx = 1\n", "bar", "unknown key"),
    ("sigma0 = 1.0\n", "sigma0", "unknown key"),
    ('[controller]\nkind = "ctc"\nomega = nan\n', "controller.omega", "finite number"),
    ("[sim]\nt_final = inf\n", "sim.t_final", "finite number"),
    ("[friction]\nsigma0 = -nan\n", "friction.sigma0", "finite number"),
    ('[controller]\nkind = "ctc"\nomega = [1.0, 2.0]\n', "controller.omega", "must have length 5 (arm.joints), got 2"),
    ("[arm]\njoints = 4\n[reference]\nfinal = [1.0, 1.0, 1.0, 1.0, 1.0]\n", "reference.final", "must have length 4"),
    ("[sim]\ndt_plant = 1e-4\ncontrol_period = 1.5e-4\n", "sim.control_period",
     "positive integer multiple of sim.dt_plant = 0.0001 s"),
    ("[sim]\ndt_plant = 1e-4\nlog_period = 2.5e-4\n", "sim.log_period", "integer multiple of sim.dt_plant"),
    ("[sim]\nt_final = 3600.0\ndt_plant = 1e-9\n", "sim.t_final / sim.dt_plant", "exceeds 2e9"),
    ('[observer]\nkind = "kalman"\n', "observer.kind",
     "must be one of 'true_state', 'red', 'levant', 'backward_difference' (got 'kalman')"),
    ('[estimator]\nkind = "magic"\n', "estimator.kind", "'none', 'ideal', 'lugre_observer', 'nn'"),
    ("[controller]\nomega = 3.0\n", "controller.kind",
     "must be one of " + ", ".join(repr(k) for k in available()["controller"]) + " (missing)"),
    ('[observer]\nkind = "red"\nmethod = "rk4"\n', "observer.method", "'implicit' or 'euler'"),
    ('[estimator]\nkind = "nn"\nhidden_units = 0\n', "estimator.hidden_units", "greater than or equal to 1"),
    ('[estimator]\nkind = "nn"\nhidden_units = 10.5\n', "estimator.hidden_units", "valid integer"),
    ("[sim]\nseed = -1\n", "sim.seed", "greater than or equal to 0"),
    ('[friction]\nmodel = "coulomb"\n', "friction.model", "'lugre' or 'none'"),
    ("name = 3\n", "name", "valid string"),
    ("sim = 3\n", "sim", "valid dictionary"),
]


@pytest.mark.parametrize("text, key, allowed", BAD, ids=[b[1] + ":" + b[0].split("\n")[-2] for b in BAD])
def test_bad_values_name_the_key_and_the_allowed_range(tmp_path, text, key, allowed):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    lines = msg.splitlines()
    assert all(ln.startswith(f"{p}: ") for ln in lines), msg
    # one line names the key and the allowed range/value
    assert any(f"{p}: {key}" in ln and allowed in ln for ln in lines), msg
    assert isinstance(ei.value, ValueError)


def test_several_problems_are_all_reported(tmp_path):
    p = write(tmp_path, '[arm]\njoints = "five"\n[sim]\ndt_plant = -1\nfoo = 2\n')
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    for key in ("arm.joints", "sim.dt_plant", "sim.foo"):
        assert f": {key}: " in msg, msg


def test_file_larger_than_one_mib_is_refused_before_parsing(tmp_path):
    # invalid TOML after the size limit: a parser would report the syntax error instead
    body = "# " + "x" * (C.MAX_CONFIG_BYTES - 2) + "\n[[[ not toml\n"
    p = write(tmp_path, body)
    assert p.stat().st_size > C.MAX_CONFIG_BYTES
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert "1 MiB" in str(ei.value) and "invalid TOML" not in str(ei.value)
    # exactly 1 MiB is allowed
    head = 'name = "big"\n'
    p2 = write(tmp_path, head + "#" * (C.MAX_CONFIG_BYTES - len(head) - 1) + "\n", "ok.toml")
    assert p2.stat().st_size == C.MAX_CONFIG_BYTES
    assert load_config(p2).name == "big"


@pytest.mark.parametrize("data, needle", [
    ("[sim\nt_final = 1\n", "invalid TOML"),
    ("[sim]\nt_final = \n", "invalid TOML"),
    ("[sim]\nt_final = 1.0\n[sim]\nt_final = 2.0\n", "invalid TOML"),
    (b'name = "caf\xe9"\n', "not UTF-8"),
    (b"\xff\xfe[\x00s\x00", "not UTF-8"),
])
def test_syntax_and_encoding_errors(tmp_path, data, needle):
    p = write(tmp_path, data)
    with pytest.raises(ConfigError, match=needle):
        load_config(p)


def test_missing_file_and_non_table_top_level(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path)               # a directory
    with pytest.raises(ConfigError, match="top level must be a table, got list"):
        parse_config([1, 2])


# ============================================================================ generated inputs
def _members(table):
    field = C.Config.model_fields.get(table)
    if field is None:
        return ()
    return get_args(field.annotation) or (field.annotation,)


# every key of every table, from the models (union members pooled); name/description: none
TABLE_KEYS = {t: sorted({k for m in _members(t) for k in getattr(m, "model_fields", {})})
              for t in C.Config.model_fields}
KINDS = {t: C._kinds(t) for t in ("controller", "observer", "estimator")}
BUILD_KINDS = {"estimator": ["none", "ideal", "lugre_observer"]}   # no nets trained in this fuzz

wild_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, -1.0, 1e-300, 5e-324, 1e308, -1e308, 1.5, 2.0]),
)
plausible_float = st.one_of(
    st.floats(min_value=1e-3, max_value=0.9),
    st.sampled_from([1e-4, 2e-4, 1e-3, 0.01, 0.05, 0.5, 0.9, 1.0, 2.0, 10.0, 25.0]),
)
plausible_number = st.one_of(
    plausible_float, plausible_float, st.lists(plausible_float, min_size=5, max_size=5),
    st.lists(plausible_float, min_size=0, max_size=6), st.integers(min_value=0, max_value=6),
)
wild = st.one_of(
    wild_float, st.integers(), st.just(10**400), st.booleans(), st.text(max_size=8),
    st.lists(st.one_of(wild_float, st.text(max_size=3), st.booleans()), max_size=5),
    st.dictionaries(st.text(max_size=4), wild_float, max_size=2),
)


def weighted(*pairs):
    """One of the strategies, chosen with the given integer weights (one_of would dedupe repeats)."""
    return st.sampled_from([s for s, w in pairs for _ in range(w)]).flatmap(lambda s: s)


def _typed(table, key):
    """Values of the declared type of ``table.key`` (range not respected)."""
    for m in _members(table):
        f = getattr(m, "model_fields", {}).get(key)
        if f is None:
            continue
        ann = f.annotation
        if get_origin(ann) is Literal:
            return st.sampled_from(get_args(ann))
        if ann is bool:
            return st.booleans()
        if ann is int:
            return st.integers(min_value=-1, max_value=12)
        if ann is str or str in get_args(ann):
            return st.text(max_size=8)
    return plausible_number


def _value(table, key):
    typed = _typed(table, key)
    return weighted((typed, 6), (plausible_number, 1), (wild, 1))


def _member_keys(table, kind):
    for m in _members(table):
        f = getattr(m, "model_fields", {})
        if "kind" in f and kind in get_args(f["kind"].annotation):
            return sorted(f)
    return TABLE_KEYS.get(table, ["x"])        # pooled (an invalid kind, or no union)


@st.composite
def configs(draw):
    data = {}
    table = weighted((st.sampled_from(sorted(TABLE_KEYS)), 12), (st.just("bogus"), 1))
    for t in draw(st.lists(table, unique=True, max_size=4)):
        if t in ("name", "description"):
            data[t] = draw(weighted((st.text(max_size=8), 8), (wild, 1)))
            continue
        if not draw(st.sampled_from([True] * 12 + [False])):
            data[t] = draw(wild)                # a table that is not a table
            continue
        tab = {}
        kind = None
        if t in KINDS:
            kind = draw(weighted((st.sampled_from(BUILD_KINDS.get(t, KINDS[t])), 16), (st.sampled_from(KINDS[t]), 1),
                                 (st.text(max_size=6), 1), (wild, 1), (st.none(), 1)))
            if kind is not None:
                tab["kind"] = kind
        keys = _member_keys(t, kind) if t in KINDS else TABLE_KEYS.get(t, ["x"])
        others = [k for k in keys if k not in ("kind", "file")]
        key = weighted((st.sampled_from(others), 12), (st.just("unknown_key"), 1)) if others else st.just("unknown_key")
        for k in draw(st.lists(key, unique=True, max_size=3)):
            tab[k] = draw(_value(t, k))
        if "file" in keys and not draw(st.sampled_from([True] * 30 + [False])):
            tab["file"] = draw(st.text(max_size=10))
        data[t] = tab
    return data


@settings(derandomize=True, deadline=None, max_examples=200,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(configs())
def test_generated_configs_raise_only_config_error_and_accepted_ones_build(data):
    try:
        cfg = parse_config(data)
    except ConfigError as exc:
        event("rejected")
        msg = str(exc)
        assert msg and all(ln.startswith("config: ") or ln.startswith("... and") for ln in msg.splitlines()), msg
        return
    if cfg.estimator.kind == "nn":
        event("accepted: nn (not built)")
        return                                # training a net per example is the big fuzz's job
    files = [(k, f) for k, f in (("arm.file", cfg.arm.file), ("arm.urdf", cfg.arm.urdf),
                                 ("estimator.file", getattr(cfg.estimator, "file", None)))
             if f is not None]
    if files:
        event("accepted: missing file")
        # a config cannot know the file system: a missing file is a ValueError naming its key
        with pytest.raises(ValueError, match=files[0][0]):
            build(cfg)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = build(cfg)
    assert run.arm.n == cfg.arm.joints
    # the kernel front accepts what the config accepted: one control period runs without an
    # exception (the state may diverge for wild values; that is a status, not an error)
    s = cfg.sim
    period = s.control_period or s.dt_plant
    if period / s.dt_plant <= 1000:
        res = run.simulate(throw=False, t_final=period)
        event(f"accepted: built and simulated ({res.status})")
        assert res.status in ("ok", "diverged", "block error", "singular mass matrix")
        assert len(res.time) >= 1 and math.isfinite(res.time[0])

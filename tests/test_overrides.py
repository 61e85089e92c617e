"""``--set KEY=VALUE`` (issue 13, item 3): dotted keys, TOML values, validated exactly as the
same key written in the file, on every command that loads a config."""

from __future__ import annotations

import json
import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fitsmc import config as C
from fitsmc.cli import main

try:
    from helpers import short_config, short_config_text
except ImportError:  # tests/ importable as a package
    from tests.helpers import short_config, short_config_text


@pytest.mark.parametrize("text,want", [
    ("sim.dt_plant=1e-4", (("sim", "dt_plant"), 1e-4)),
    ("controller.alpha = 0.6", (("controller", "alpha"), 0.6)),
    ("observer.kind=red", (("observer", "kind"), "red")),
    ('observer.kind="red"', (("observer", "kind"), "red")),
    ("reference.final=[0.1, 0.2]", (("reference", "final"), [0.1, 0.2])),
    ("estimator.online=false", (("estimator", "online"), False)),
    ('name="a=b"', (("name",), "a=b")),
])
def test_parse_override(text, want):
    assert C.parse_override(text) == want


@pytest.mark.parametrize("text,msg", [
    ("sim.t_final", "give KEY=VALUE"), ("=1", "dotted names"), ("a..b=1", "dotted names"),
    ("sim.t_final=", "give a value"), ("sim.t_final=[1,", "not a TOML value"), ("s im=1", "dotted names"),
    ("name=a=b", "not a TOML value"),
])
def test_bad_override_text(text, msg):
    with pytest.raises(C.ConfigError, match=msg):
        C.parse_override(text)


def _errors(fn):
    try:
        return fn(), None
    except ValueError as exc:
        return None, str(exc)


@pytest.mark.parametrize("key,raw", [("sim.t_final", "-1"), ("sim.t_final", "nan"), ("sim.nope", "1"),
                                     ("controller.kind", '"warp"'), ("observer.eps", "[1, 2]"),
                                     ("sim.t_final", '"abc"'), ("sim.t_final", "0.02"), ("arm.joints", "9")])
def test_an_override_is_validated_as_the_file_is(tmp_path, key, raw):
    """The same problem as the key written in the file: the same message after the source."""
    path = short_config(tmp_path)
    data = tomllib.loads(path.read_text())
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = tomllib.loads(f"v = {raw}")["v"]
    cfg_file, err_file = _errors(lambda: C.parse_config(data, source="SRC"))
    cfg_set, err_set = _errors(lambda: C.load_config(path, overrides=[f"{key}={raw}"]))
    if err_file is None:
        assert err_set is None and C.config_to_dict(cfg_set) == C.config_to_dict(C.resolve_files(cfg_file, path.parent))
    else:
        assert err_set is not None
        assert err_set.split(": ", 1)[1] == err_file.split(": ", 1)[1]   # same message, other source
        assert "--set" in err_set and key.split(".")[0] in err_set


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_override_of_t_final_is_accepted_iff_the_file_accepts_it(x):
    from pathlib import Path
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = short_config(Path(d))
        data = tomllib.loads(path.read_text())
        data["sim"]["t_final"] = x
        ok_file = _errors(lambda: C.parse_config(data))[1] is None
        ok_set = _errors(lambda: C.load_config(path, overrides=[f"sim.t_final={x!r}".replace("inf", "inf")]))[1] is None
        assert ok_file == ok_set


def test_later_overrides_win_and_missing_tables_are_created(tmp_path):
    path = short_config(tmp_path)
    cfg = C.load_config(path, overrides=["sim.t_final=0.02", "sim.t_final=0.03", "observer.kind=red",
                                         "compare.fitsmc.alpha=0.6"])
    assert cfg.sim.t_final == 0.03 and cfg.observer.kind == "red" and cfg.compare.fitsmc.alpha == 0.6


def test_an_override_through_a_value_names_the_key(tmp_path):
    with pytest.raises(C.ConfigError, match=r"--set sim.t_final.x: sim.t_final is not a table"):
        C.load_config(short_config(tmp_path), overrides=["sim.t_final.x=1"])


def test_the_file_is_not_changed(tmp_path):
    path = short_config(tmp_path)
    text = path.read_text()
    C.load_config(path, overrides=["sim.t_final=0.02"])
    assert path.read_text() == text


def test_cli_set_on_simulate_changes_the_run_and_is_in_the_manifest(tmp_path, capsys):
    path = short_config(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--out", str(out), "--quiet", "--no-plots", "--set", "sim.t_final=0.02",
                 "--set", "controller.omega=30"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    man = json.loads((out / "manifest.json").read_text())
    assert man["overrides"] == ["sim.t_final=0.02", "controller.omega=30"]
    from fitsmc.simulation import SimResult

    res = SimResult.load_npz(out / "result.npz")
    assert res.time[-1] == pytest.approx(0.02) and res.config["controller"]["omega"] == 30
    assert m["status"] == "ok"


@pytest.mark.parametrize("cmd", [["simulate", "CFG"], ["compare", "CFG", "--controllers", "pid"],
                                 ["montecarlo", "CFG", "--runs", "1"], ["reproduce"], ["reproduce", "--config", "CFG"]])
def test_cli_bad_set_exits_2_naming_the_dotted_key(tmp_path, capsys, cmd):
    path = short_config(tmp_path)
    argv = [str(path) if a == "CFG" else a for a in cmd]
    code = main([*argv, "--out", str(tmp_path / "o"), "--quiet", "--set", "sim.t_final=-2"])
    err = capsys.readouterr().err
    assert code == 2 and "sim.t_final" in err and "greater than 0" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_every_config_command_takes_set():
    from fitsmc.cli import make_parser

    p = make_parser()
    sub = p._subparsers._group_actions[0].choices
    takes_config = [name for name, sp in sub.items() if any(a.dest == "config" for a in sp._actions)
                    and name != "config"]
    assert {"simulate", "compare", "montecarlo", "reproduce"} <= set(takes_config)
    for name in takes_config:
        assert any("--set" in a.option_strings for a in sub[name]._actions), name

"""The generated-input fuzz (marker ``fuzz``): configs through the loader, argument lists through the CLI.

Configs (:func:`test_config_fuzz`): 1,200 cases from :mod:`schema_fuzz` - the shipped configs
(``configs/*.toml``) and ``{}``, each with up to four mutations drawn from the pydantic schema
(valid, boundary and hostile values: NaN, inf, 1e308, 10**400, subnormals, negatives, wrong
types, wrong list lengths, missing and unknown keys and tables, wrong ``kind``).  About a
third go through a TOML file and :func:`load_config`, the rest through :func:`parse_config`.
Each case must end in one of two ways:

* :class:`ConfigError` (a ``ValueError``) whose every line is ``<source>: <key>...`` naming
  a key of the input (a dotted key, a table, or the unknown key itself) - or, from a file, a
  TOML syntax error;
* an accepted config that survives its JSON round trip, lies inside the bounds the schema
  declares (checked by an independent validator on the dumped values), holds finite numbers
  only, keeps tau_s >= tau_c and the integer-multiple timing rules, builds, and runs one
  control period (status ok or a failure status; no exception, none swallowed in a block).

CLI (:func:`test_cli_fuzz`): 400 generated argument lists (every subcommand and option from
the argparse parser, values valid and not, garbage tokens, config files valid, mutated,
missing, binary, oversized) through ``fitsmc.cli.main`` in process, and a few through the
console script: exit code in {0, 1, 2}, no "Traceback", and exit 2 prints exactly one line
starting with ``fitsmc: error:``.  ``simulate`` and ``info`` run for real (configs capped at
2 ms); ``compare``, ``montecarlo``, ``reproduce`` and ``bench`` would train nets or run long, so
there only the parsing and the config loading are real (their command is stubbed).

Each test prints a one-line summary (``pytest -s``) with the inputs tried and the tracebacks
seen, and asserts that no traceback and no accepted invalid value occurred.  Inputs that hit a
bug already pinned by an ``xfail(strict=True)`` test are counted as "known" in the summary.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
import subprocess
import sys
import tomllib
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from fitsmc import cli
from fitsmc import config as C
from fitsmc.build import build
from fitsmc.simulation import MemoryBudgetError
from fitsmc.config import ConfigError, config_to_dict, load_config, parse_config

try:
    import schema_fuzz as S
except ImportError:  # tests/ importable as a package
    from tests import schema_fuzz as S

# hypothesis examples drawn; weighted choices make some of them repeat an earlier input, and a
# repeat is skipped (not counted), so the distinct inputs tried are fewer (asserted >= 1000 / 400)
N_CONFIGS = 2300
N_ARGV = 1200
ROOT = Path(__file__).resolve().parents[1]
SCRIPT = Path(sys.executable).with_name("fitsmc")
TOP_KEYS = set(C.Config.model_fields)
FUZZ_SETTINGS = dict(derandomize=True, deadline=None, database=None, phases=[Phase.explicit, Phase.generate],
                     suppress_health_check=list(HealthCheck))


def _net_file(tmp: Path) -> str:
    from fitsmc.estimator import FrictionNN
    from fitsmc.estimator.nn import packed_layout, packed_size

    p = np.random.default_rng(0).uniform(-1.0, 1.0, packed_size(10))
    p[:2] = [10, 3]
    lay = packed_layout(10)
    p[lay["x_min"]] = [-3e-3, -10.0, -10.0]
    p[lay["x_max"]] = [3e-3, 10.0, 10.0]
    return str(FrictionNN.from_packed(p).save(tmp / "net.npz"))


# ============================================================================ config checks
def _names_a_key(rest: str, data) -> bool:
    """Does an error line (after ``<source>: ``) start with a key of the config or of the input?"""
    if rest.startswith(("invalid TOML", "not UTF-8", "config file is", "top level must be a table")):
        return True
    given_keys = {str(k) for k in data} if isinstance(data, dict) else set()
    heads = TOP_KEYS | given_keys | {f'"{k}"' for k in given_keys}
    return any(rest.startswith(h) and rest[len(h):len(h) + 1] in (".", ":", " ", "[", "") for h in heads)


def _broadcast(v, n):
    return v if isinstance(v, list) else [v] * n


def _cross_field_problems(cfg) -> list:
    """The rules the schema cannot express, checked on an accepted config."""
    out = []
    # None: the arm's joint count is in an arm file that is not there (arm.urdf = "" on a base
    # without arm.joints, e.g. ur5.toml); parse_config leaves that to resolve_files and build,
    # which name the key, so the per-joint lengths cannot be checked here
    n = cfg.arm.joints
    f = cfg.friction
    for a, b in zip(*(_broadcast(v, n or 1) for v in (f.tau_static, f.tau_coulomb))):
        if not a >= b > 0:
            out.append(f"friction: tau_static {a} >= tau_coulomb {b} > 0 violated")
    s = cfg.sim
    for key in ("control_period", "log_period"):
        v = getattr(s, key)
        if v is not None:
            k = round(v / s.dt_plant)
            if k < 1 or abs(k * s.dt_plant - v) > 1e-9 * v:
                out.append(f"sim.{key} = {v} is not an integer multiple of dt_plant = {s.dt_plant}")
    if s.t_final / s.dt_plant > 2e9:
        out.append("sim.t_final / dt_plant > 2e9")
    for table in ("friction", "sim", "reference", "sensor", "controller", "observer", "estimator", "actuator", "nominal"):
        for key, val in getattr(cfg, table):
            if isinstance(val, list) and table != "compare" and n is not None and len(val) != n:
                out.append(f"{table}.{key} has {len(val)} values for {n} joints")
    return out


def _coercions(given, parsed, where="config") -> list:
    """Input values the loader accepted only by converting their type ("20" -> 20.0, True -> 1.0)."""
    if isinstance(given, dict) and isinstance(parsed, dict):
        return [c for k, v in given.items() if k in parsed for c in _coercions(v, parsed[k], f"{where}.{k}")]
    if isinstance(given, (list, tuple)) and isinstance(parsed, (list, tuple)):
        return [c for i, (a, b) in enumerate(zip(given, parsed)) for c in _coercions(a, b, f"{where}[{i}]")]
    if given is None:
        # None is the Python API's "unset" (TOML has no null): an optional key then takes its default
        ok = True
    elif isinstance(parsed, bool):
        ok = isinstance(given, bool)
    elif isinstance(parsed, (int, float)):
        ok = isinstance(given, (int, float)) and not isinstance(given, bool)
    elif isinstance(parsed, str):
        ok = isinstance(given, str)
    else:
        ok = True
    return [] if ok else [f"type coercion: {where} = {given!r} accepted as {parsed!r}"]


def _known_bug_of_accepted(cfg, problem: str):
    """An accepted config that trips a bug pinned by a strict xfail elsewhere (id), or None."""
    ref = cfg.reference
    if ref.kind == "quintic" and ref.duration * ref.duration == 0.0:
        return "quintic-duration-underflow (test_kernel_edges, reference.py)"
    return None


def _run_accepted(cfg, net: str, stats: Counter) -> str | None:
    """Build and run one control period; returns a problem description or None."""
    unraisable = []
    hook = sys.unraisablehook
    sys.unraisablehook = lambda u: unraisable.append(f"{type(u.exc_value).__name__}: {u.exc_value}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                run = build(cfg)
            except MemoryBudgetError:
                # a valid config whose run does not fit the memory budget is refused, not run
                stats["accepted: refused by the memory budget"] += 1
                return None
            except ValueError as exc:
                files = [k for k in ("arm.file", "arm.urdf", "estimator.file") if k in str(exc)]
                if files:
                    stats["accepted: missing file named (ValueError)"] += 1
                    return None
                if "is outside the joint range" in str(exc):
                    # the joint limits come with the arm (a URDF's <limit>): checked at build
                    stats["accepted: refused at build (outside the joint limits)"] += 1
                    return None
                return f"build raised ValueError: {exc}"
            s = cfg.sim
            period = s.control_period or s.dt_plant
            if period / s.dt_plant > 1000:
                stats["accepted: built (period too long to run here)"] += 1
                return None
            try:
                res = run.simulate(throw=False, t_final=period, log_period=None, control_period=period)
            except ValueError as exc:
                if "is beyond the largest accurate plant step" in str(exc) or "that resolves the joint end stops" in str(exc):
                    # the bound needs the built arm's mass matrix (fitsmc.plant.max_step)
                    stats["accepted: dt_plant refused at build time (plant accuracy bound)"] += 1
                    return None
                return f"simulate raised ValueError for an accepted config: {exc}"
            if res.status not in ("ok", "suspect", "diverged", "block error", "singular mass matrix"):
                return f"unknown status {res.status!r}"
            stats[f"accepted: ran one control period ({res.status})"] += 1
    finally:
        sys.unraisablehook = hook
    if unraisable:
        return f"exception swallowed inside a block: {unraisable[0]}"
    return None


def _check_config_case(data, via_file: bool, tmp: Path, net: str, stats: Counter, failures: list, known: Counter):
    stats["configs tried"] += 1
    p = tmp / "fuzz.toml"
    source = str(p) if via_file else "config"
    try:
        if via_file:
            stats["through a TOML file"] += 1
            p.write_text(S.to_toml(data) if isinstance(data, dict) else json.dumps(data))
            cfg = load_config(p)
        else:
            cfg = parse_config(data)
    except ConfigError as exc:
        stats["rejected (ConfigError)"] += 1
        lines = str(exc).splitlines()
        bad = [ln for ln in lines if not (ln.startswith(f"{source}: ") and _names_a_key(ln[len(source) + 2:], data))
               and not ln.startswith("... and ")]
        if bad and all(ln.startswith(f"{source}: (root): unknown key") for ln in bad) and "" in data:
            raise AssertionError("an empty key was reported as (root)")
        elif not lines or bad:
            failures.append(("error line names no key", data, bad or lines))
        return
    except Exception as exc:   # noqa: BLE001 - anything else is a traceback for the user
        stats["tracebacks"] += 1
        failures.append((f"traceback: {type(exc).__name__}: {exc}", data, None))
        return
    stats["accepted"] += 1
    problems = []
    try:
        again = parse_config(config_to_dict(cfg))
        if again != cfg:
            problems.append("JSON round trip changed the config")
    except ConfigError as exc:
        problems.append(f"JSON round trip rejected: {exc}")
    dumped = cfg.model_dump()
    # compare with what the loader actually read: through a file, keys whose value has no TOML
    # spelling (None) were left out of the text
    given = tomllib.loads(p.read_text()) if via_file and isinstance(data, dict) else data
    problems += _coercions(given, dumped)
    problems += [f"non-finite value at {w}" for w in S.nonfinite(dumped)]
    problems += S.violations(dumped, S.SCHEMA, "config")
    problems += _cross_field_problems(cfg)
    if not problems:
        if cfg.estimator.kind == "nn" and cfg.estimator.file is None:
            # training a net per case is not the fuzz's job: the same config with a saved net
            d = config_to_dict(cfg)
            d["estimator"]["file"] = net
            cfg = parse_config(d)
        p = _run_accepted(cfg, net, stats)
        if p is not None:
            problems.append(p)
    if problems:
        bug = _known_bug_of_accepted(cfg, problems[0])
        if bug:
            known[bug] += 1
        else:
            stats["accepted invalid"] += 1
            failures.append(("accepted an invalid value", data, problems[:3]))


@pytest.mark.fuzz
def test_config_fuzz(tmp_path):
    net = _net_file(tmp_path)
    stats, known, failures = Counter(), Counter(), []

    seen = set()

    @settings(max_examples=N_CONFIGS, **FUZZ_SETTINGS)
    @given(S.mutated_configs(), st.integers(0, 2))
    def one(case, route):
        _, data, _ = case
        key = json.dumps([data, route == 0], sort_keys=True, default=repr)
        if key in seen:
            stats["repeats skipped"] += 1
            return
        seen.add(key)
        _check_config_case(data, route == 0, tmp_path, net, stats, failures, known)

    one()
    summary = (f"config fuzz: {stats['configs tried']} distinct configs tried ({stats['through a TOML file']} via TOML "
               f"files; {stats['repeats skipped']} repeated draws skipped), "
               f"{stats['rejected (ConfigError)']} rejected with a key-naming ConfigError, {stats['accepted']} accepted "
               f"({sum(v for k, v in stats.items() if k.startswith('accepted: ran'))} ran a control period); "
               f"tracebacks seen: {stats['tracebacks']}; accepted invalid: {stats['accepted invalid']}; "
               f"known (xfailed) bugs hit: {dict(known) or 0}")
    print("\n" + summary)
    for f in failures[:20]:
        print("FAILURE", f[0], repr(f[2])[:400])
    assert stats["configs tried"] >= 1000
    assert stats["rejected (ConfigError)"] >= 300 and stats["accepted"] >= 200, stats
    assert stats["tracebacks"] == 0 and stats["accepted invalid"] == 0, failures[:5]
    assert not failures, failures[:5]


# ============================================================================ CLI
def _subparsers():
    p = cli.make_parser()
    action = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def _tiny_ctc(tmp: Path) -> Path:
    text = (ROOT / "configs" / "ctc-step.toml").read_text()
    for key, val in {"t_final": 0.002, "dt_plant": 1e-4, "control_period": 1e-4, "log_period": 1e-3}.items():
        text, k = re.subn(rf"(?m)^{key} = .*$", f"{key} = {val!r}", text)
        assert k == 1, key
    p = tmp / "good.toml"
    p.write_text(text)
    return p


def _cap(data, net: str):
    """A mutated config made cheap to run: t_final <= 2 ms, a saved net instead of training."""
    if not isinstance(data, dict):
        return data
    try:
        cfg = parse_config(data)
    except ConfigError:
        return data
    d = copy.deepcopy(data)
    sim = d.setdefault("sim", {})
    if cfg.sim.t_final > 0.002:
        sim["t_final"] = 0.002
    if cfg.estimator.kind == "nn" and cfg.estimator.file is None:
        d["estimator"]["file"] = net
    return d


PATHS = ["good"] * 4 + ["mutated"] * 4 + ["missing", "directory", "big", "binary", "npz", "syntax", "", "nul", "spaces"]
# simulate runs for real, so it is drawn most; the stubbed commands only need their parsing covered
COMMAND_WEIGHT = {"simulate": 8, "info": 3}
NUMBERS = ["0", "1", "-1", "4", "5", "7", "1.5", "nan", "inf", "-inf", "1e308", "1e-300", "x", "", "10" * 30, "0x10"]
GARBAGE = ["--", "-", "--bogus", "-x", "--out=", "--quiet=1", "\x00", "é", "--help", "-h", "--version", "simulate"]
NUMBER_TEXT = st.one_of(st.sampled_from(NUMBERS), st.integers(-10 ** 6, 10 ** 6).map(str), st.floats().map(repr))


@st.composite
def argv_lists(draw, subs):
    if draw(st.integers(0, 3)) == 0:
        # a well-formed simulate call, so that generated and mutated configs run end to end
        argv = ["simulate", ("PATH", draw(st.sampled_from(["good", "mutated", "mutated", "mutated"]))), "--out",
                ("OUT", "fresh")]
        argv += draw(st.sampled_from([["--no-plots"], ["--no-plots", "--quiet"], ["--quiet", "--no-plots"], []]))
        return argv, draw(S.mutated_configs())
    argv = []
    if draw(st.integers(0, 29)) == 0:
        argv.append(draw(st.sampled_from(["--version", "-h", "--bogus"])))
    cmd = draw(st.sampled_from([c for c in sorted(subs) for _ in range(COMMAND_WEIGHT.get(c, 2))]
                               + ["", "simulat", "SIMULATE", "help"]))
    argv.append(cmd)
    parser = subs.get(cmd)
    if parser is not None:
        for a in parser._actions:
            if a.dest == "help":
                continue
            if not a.option_strings:                       # positional
                if draw(st.integers(0, 9)) > 0:
                    argv.append(("PATH", draw(st.sampled_from(PATHS))))
                continue
            if draw(st.integers(0, 9)) < (8 if a.required else 4):
                argv.append(draw(st.sampled_from(a.option_strings)))
                if a.nargs == 0:
                    continue
                if a.dest == "out":
                    argv.append(("OUT", draw(st.sampled_from(["fresh"] * 8 + ["file", "devnull", "nested"]))))
                elif a.choices:
                    argv.append(draw(st.sampled_from([str(c) for c in a.choices] + ["7", "x"])))
                elif a.type in (int, float):
                    argv.append(draw(NUMBER_TEXT))
                elif a.dest in ("config", "markdown"):
                    argv.append(("PATH", draw(st.sampled_from(PATHS))))
                else:
                    argv.append(draw(st.sampled_from(["pid,ctc", "fitsmc", ",", "bogus", "tcp://127.0.0.1:1", "", "x"])))
        if draw(st.integers(0, 3)) == 0:
            argv.append("--no-plots")
    for _ in range(draw(st.sampled_from([0] * 6 + [1, 2]))):
        argv.insert(draw(st.integers(0, len(argv))), draw(st.one_of(st.sampled_from(GARBAGE), NUMBER_TEXT, st.text(max_size=6))))
    if draw(st.integers(0, 9)) == 0:
        argv = draw(st.permutations(argv))
    return argv, draw(S.mutated_configs())


class _Files:
    """The input files of the CLI fuzz, and fresh --out names, under one working directory."""

    def __init__(self, work: Path, net: str):
        self.work = work
        self.net = net
        inp = work / "inputs"
        inp.mkdir()
        self.inp = inp
        self.good = _tiny_ctc(inp)
        (inp / "big.toml").write_text("# " + "x" * C.MAX_CONFIG_BYTES + "\n")
        (inp / "binary.toml").write_bytes(b"\xff\xfe\x00\x01[sim]")
        (inp / "syntax.toml").write_text("[sim\nt_final = \n")
        (inp / "adir").mkdir()
        (inp / "afile").write_text("not a directory\n")
        self.n = 0

    def path(self, kind: str, mutated) -> str:
        if kind == "good":
            return str(self.good)
        if kind == "mutated":
            self.n += 1
            _, data, _ = mutated
            p = self.inp / f"m{self.n}.toml"
            data = _cap(data, self.net)
            p.write_text(S.to_toml(data) if isinstance(data, dict) else json.dumps(data))
            return str(p)
        return {"missing": str(self.inp / "missing.toml"), "directory": str(self.inp / "adir"),
                "big": str(self.inp / "big.toml"), "binary": str(self.inp / "binary.toml"), "npz": self.net,
                "syntax": str(self.inp / "syntax.toml"), "": "", "nul": "a\x00b.toml",
                "spaces": "  "}[kind]

    def out(self, kind: str) -> str:
        self.n += 1
        return {"fresh": f"out/o{self.n}", "file": str(self.inp / "afile"), "devnull": "/dev/null/sub",
                "nested": f"out/n{self.n}/a/b"}[kind]

    def resolve(self, argv, mutated) -> list:
        out = []
        for a in argv:
            if isinstance(a, tuple):
                out.append(self.path(a[1], mutated) if a[0] == "PATH" else self.out(a[1]))
            else:
                out.append(a)
        return out


def _stub(args):
    # commands that would train nets or run long: parse and load the config for real, nothing more
    if getattr(args, "config", None) is not None:
        C.load_config(args.config)
    return cli.EXIT_OK


def _known_cli_bug(argv, code, out, err, exc):
    """A CLI outcome pinned by a strict xfail test (id), or None (none are open today)."""
    return None


def _run_main(argv):
    out, err = io.StringIO(), io.StringIO()
    exc = None
    code = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            code = cli.main(argv)
        except SystemExit as e:                        # argparse --help / --version
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        except BaseException as e:                     # noqa: BLE001 - a traceback for the user
            exc = e
    return code, out.getvalue(), err.getvalue(), exc


def _judge(argv, code, out, err, exc, stats, known, failures):
    bug = _known_cli_bug(argv, code, out, err, exc)
    if bug:
        known[bug] += 1
        return
    if exc is not None or "Traceback" in out + err:
        stats["tracebacks"] += 1
        failures.append((argv, code, f"{type(exc).__name__}: {exc}" if exc else (out + err)[-500:]))
        return
    stats[f"exit {code}"] += 1
    if "plant steps simulated" in out:
        stats["simulations run"] += 1
    if code not in (0, 1, 2):
        failures.append((argv, code, "exit code not in {0, 1, 2}"))
    elif code == 2:
        lines = err.splitlines()
        if len(lines) != 1 or not lines[0].startswith("fitsmc: error:"):
            failures.append((argv, code, f"exit 2 must print one 'fitsmc: error:' line, got {err!r}"))


@pytest.mark.fuzz
def test_cli_fuzz(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    subs = _subparsers()
    for name, sp in subs.items():
        func = sp.get_default("func")
        if func.__name__ not in ("cmd_simulate", "cmd_info"):
            monkeypatch.setattr(cli, func.__name__, _stub)
    files = _Files(work, _net_file(tmp_path))
    stats, known, failures = Counter(), Counter(), []

    seen = set()

    @settings(max_examples=N_ARGV, **FUZZ_SETTINGS)
    @given(argv_lists(subs))
    def one(case):
        raw, mutated = case
        key = repr(raw) + (json.dumps(mutated[1], sort_keys=True, default=repr) if ("PATH", "mutated") in raw else "")
        if key in seen:
            stats["repeats skipped"] += 1
            return
        seen.add(key)
        argv = files.resolve(raw, mutated)
        stats["argument lists tried"] += 1
        code, out, err, exc = _run_main(argv)
        _judge(argv, code, out, err, exc, stats, known, failures)

    one()
    # a few through the installed console script: the real entry point and interpreter exit
    sub_cases = [[], ["simulate"], ["simulat"], ["--bogus"], ["info", "--joints", "7"], ["info", "--payload", "nan"],
                 ["simulate", str(files.path("binary", None)), "--out", "out/s1"],
                 ["simulate", files.path("mutated", ("", {"sim": {"dt_plant": -1.0}}, [])), "--out", "out/s2"],
                 ["simulate", str(files.good), "--out", "out/s3", "--no-plots", "--quiet"]]
    for argv in sub_cases:
        stats["argument lists tried"] += 1
        stats["via the console script"] += 1
        proc = subprocess.run([str(SCRIPT), *argv], capture_output=True, text=True, timeout=300, cwd=work)
        _judge(argv, proc.returncode, proc.stdout, proc.stderr, None, stats, known, failures)
    # everything the CLI wrote is under the --out directories (or the inputs made above)
    assert {p.name for p in work.iterdir()} <= {"inputs", "out"}, sorted(p.name for p in work.iterdir())
    exits = {k: v for k, v in sorted(stats.items()) if k.startswith("exit")}
    summary = (f"CLI fuzz: {stats['argument lists tried']} distinct argument lists tried "
               f"({stats['via the console script']} via the console script; {stats['repeats skipped']} repeated draws "
               f"skipped), exits {exits}, "
               f"{stats['simulations run']} simulations run; tracebacks seen: "
               f"{stats['tracebacks']}; known (xfailed) bugs hit: {dict(known) or 0}")
    print("\n" + summary)
    assert stats["argument lists tried"] >= 400
    assert stats["exit 0"] >= 20 and stats["exit 2"] >= 100 and stats["simulations run"] >= 10, stats
    assert stats["tracebacks"] == 0, failures[:5]
    for f in failures[:20]:
        print("FAILURE", f[0], repr(f[2])[:400])
    assert not failures, failures[:5]


# ============================================================================ bugs the fuzz found (cli.py, issue 5)
def test_unwritable_out_is_a_one_line_error(tmp_path, capsys):
    good = _tiny_ctc(tmp_path)
    code = cli.main(["simulate", str(good), "--out", "/dev/null/sub", "--no-plots", "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("fitsmc: error: ") and "/dev/null/sub" in err[0]


def test_no_command_is_a_one_line_error(capsys):
    code = cli.main([])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("fitsmc: error: ")


def test_an_empty_key_is_named():
    with pytest.raises(ConfigError) as ei:
        parse_config({"": 1})
    assert str(ei.value).startswith('config: "": unknown key'), str(ei.value)


def test_pid_bandwidth_gains_never_underflow():
    try:
        cfg = parse_config({"controller": {"kind": "pid", "omega": 5e-324}})
    except ConfigError as exc:
        assert "controller.omega" in str(exc)
        return
    build(cfg)


@pytest.mark.parametrize("data", [{"controller": {"kind": "ctc", "omega": "20"}},
                                  {"controller": {"kind": "ctc", "omega": True}},
                                  {"sim": {"q0": ["0.1", 0, 0, 0, 0]}},
                                  {"controller": {"kind": "fitsmc", "reaching_inside_mass": 1}}],
                         ids=["float from str", "float from bool", "list item from str", "bool from int"])
def test_wrong_types_are_errors(data):
    with pytest.raises(ConfigError):
        parse_config(data)

"""Hostile input files (issue 9, D): every file fitsmc reads answers a truncated, corrupted,
deeply nested, wrongly typed, wrong-version or decompression-bomb input with one line and exit 2,
never a traceback, in bounded time and memory.

The corpus is generated here from good files, one generator per loader:

* config TOML and arm-file TOML (:func:`fitsmc.io.read_toml`, then the schemas), through
  ``fitsmc simulate``;
* network weights ``.npz`` (:meth:`FrictionNN.load`), through ``estimator.file`` of a config;
* result ``.npz`` (:meth:`SimResult.load_npz`; no command reads one, so the API: one-line
  ``ValueError``);
* ``runs.jsonl`` through ``fitsmc montecarlo --resume`` (the generic corpus; the record rules
  themselves belong to the Monte Carlo module).

Each case runs under a 60 s alarm: a hang fails the test instead of stalling the suite.
"""

from __future__ import annotations

import contextlib
import io as pyio
import json
import re
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fitsmc import io, readers
from fitsmc.cli import main
from fitsmc.estimator.nn import FrictionNN
from fitsmc.simulation import SimResult

ROOT = Path(__file__).resolve().parents[1]
CTC = ROOT / "configs" / "ctc-step.toml"
ARM = ROOT / "src" / "fitsmc" / "arm" / "presets" / "ed7220c.toml"
SCRIPT = Path(sys.executable).with_name("fitsmc")


try:
    from helpers import short_config, short_config_text  # noqa: F401
except ImportError:  # tests/ importable as a package
    from tests.helpers import short_config, short_config_text  # noqa: F401


@contextlib.contextmanager
def alarm(seconds=60):
    def fire(*_):
        raise TimeoutError(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_cli(argv, capsys) -> tuple[int, list[str]]:
    with alarm():
        code = main(argv)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.out + cap.err
    return code, cap.err.splitlines()


def assert_one_line_exit_2(code, err, needle=None):
    assert code == 2 and len(err) == 1 and err[0].startswith("fitsmc: error: "), (code, err)
    assert len(err[0]) <= 2100, len(err[0])          # the value is echoed truncated
    if needle:
        assert re.search(needle, err[0]), err[0]


# ============================================================================ TOML corpus
def toml_corpus(good: str, *, value_line: str) -> dict[str, bytes]:
    """Bad variants of a good TOML file; ``value_line`` (``key = value``) is one of its numbers."""
    key = value_line.split("=")[0].strip()
    head = good.index("[")
    bad = {
        "empty-table-name": good[: head + 1],                            # truncated in a header
        "truncated-in-a-string": good[: good.index('name = "') + 10],
        "not-utf8": good.encode()[:40] + b"\xff\xfe\x00" + good.encode()[40:],
        "nul-bytes": b"\x00" * 64,
        "binary-zip": b"PK\x03\x04" + bytes(range(256)) * 4,
        "arrays-5000-deep": "x = " + "[" * 5000 + "]" * 5000 + "\n" + good,
        "inline-tables-5000-deep": "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n" + good,
        "dotted-keys-5000-deep": "a" + ".a" * 5000 + " = 1\n" + good,
        "arrays-40-deep": "x = " + "[" * 40 + "]" * 40 + "\n" + good,
        "integer-of-5000-digits": good.replace(value_line, f"{key} = {'9' * 5000}", 1),
        "integer-beyond-float": good.replace(value_line, f"{key} = 1{'0' * 400}", 1),
        "inf": good.replace(value_line, f"{key} = inf", 1),
        "nan": good.replace(value_line, f"{key} = nan", 1),
        "string-for-number": good.replace(value_line, f'{key} = "1.0"', 1),
        "bool-for-number": good.replace(value_line, f"{key} = true", 1),
        "date-for-number": good.replace(value_line, f"{key} = 1979-05-27T07:32:00Z", 1),
        "list-for-number": good.replace(value_line, f"{key} = [1.0, 2.0]", 1),
        "table-for-number": good.replace(value_line, f"{key} = {{ a = 1 }}", 1),
        "long-bad-list": good.replace(value_line, f"{key} = [" + ", ".join(['"x"'] * 50_000) + "]", 1),
        "duplicate-key": good.replace(value_line, value_line + "\n" + value_line, 1),
        "over-1-MiB": good + "\n# " + "x" * (1 << 20) + "\n",
        "wrong-version": "version = 99\n" + good,
    }
    return {k: v.encode() if isinstance(v, str) else v for k, v in bad.items()}


CONFIG_CASES = toml_corpus(short_config_text(), value_line="t_final = 0.05")


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_hostile_config(tmp_path, capsys, case):
    p = tmp_path / "c.toml"
    p.write_bytes(CONFIG_CASES[case])
    code, err = run_cli(["simulate", str(p), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], capsys)
    assert_one_line_exit_2(code, err, "c.toml")


def _arm_corpus() -> dict[str, bytes]:
    good = ARM.read_text()
    first_mass = re.search(r"(?m)^mass = .*$", good).group(0)
    cases = toml_corpus(good, value_line=first_mass)
    del cases["wrong-version"]
    j = good.index("[[joint]]")
    extra = {
        "truncated-mid-joint": good[: good.index("mass", j)],
        "joint-is-a-number": good[:j] + "joint = 1\n",
        "joint-list-of-numbers": good[:j] + "joint = [1, 2]\n",
        "no-joints": good[:j],
        "limits-nested": good.replace("limits_deg = [", "limits_deg = [[1.0, 2.0], [", 1),
        "com-of-strings": re.sub(r"(?m)^com = .*$", 'com = ["a", "b", "c"]', good, count=1),
        "unknown-top-table": good + "\n[extra]\nx = 1\n",
        "arm-is-a-string": good.replace("[arm]", 'arm = "x"\n[armx]', 1),
    }
    cases.update({k: v.encode() for k, v in extra.items()})
    return cases


ARM_CASES = _arm_corpus()


@pytest.mark.parametrize("case", sorted(ARM_CASES))
def test_hostile_arm_file(tmp_path, capsys, case):
    arm = tmp_path / "arm.toml"
    arm.write_bytes(ARM_CASES[case])
    cfg = tmp_path / "c.toml"
    cfg.write_text(short_config_text().replace('preset = "ed7220c"', f'file = "{arm}"'))
    code, err = run_cli(["simulate", str(cfg), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], capsys)
    assert_one_line_exit_2(code, err, "arm")


def test_the_good_arm_file_runs(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(short_config_text().replace('preset = "ed7220c"', f'file = "{ARM}"'))
    code, err = run_cli(["simulate", str(cfg), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], capsys)
    assert code == 0, err


# ============================================================================ .npz corpus
def _zip_bomb(path: Path, member: str, nbytes: int) -> Path:
    """A small file whose member inflates to ``nbytes`` zero bytes (a valid .npy header first)."""
    hdr = pyio.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False, "shape": (0,)})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open(member, "w", force_zip64=True) as fh:
            fh.write(hdr.getvalue())
            chunk = b"\0" * (1 << 20)
            for _ in range(nbytes >> 20):
                fh.write(chunk)
    return path


def _lying_header(path: Path, member: str) -> Path:
    """A member whose .npy header claims 8 TB of data (numpy would allocate it before reading)."""
    hdr = pyio.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(member, hdr.getvalue() + b"\0" * 16)
    return path


def npz_corpus(good: Path, tmp: Path, *, bomb_member: str, bomb_bytes: int) -> dict[str, Path]:
    """Bad variants of a good ``.npz`` written by fitsmc: truncations, flipped bytes (a CRC or a
    zip structure breaks), a bomb, a lying header, pickled/object content, a raw .npy."""
    raw = good.read_bytes()
    out = {}

    def put(name, data: bytes):
        p = tmp / f"{name}.npz"
        p.write_bytes(data)
        out[name] = p

    for frac in (0.0, 0.1, 0.5, 0.9, 0.999):
        put(f"truncated-{frac:g}", raw[: int(len(raw) * frac)])
    with zipfile.ZipFile(good) as zf:
        infos = zf.infolist()
    # flip a byte inside every member's data (caught by its CRC or the inflater) and in the directory
    for info in infos:
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
        b = bytearray(raw)
        b[start + max(0, info.compress_size // 2)] ^= 0xFF
        put(f"flip-in-{info.filename}", bytes(b))
    cd = raw.rfind(b"PK\x01\x02")
    b = bytearray(raw)
    b[cd + 16] ^= 0xFF                 # the central directory's CRC-32 of the last member
    put("flip-in-directory", bytes(b))
    out["bomb"] = _zip_bomb(tmp / "bomb.npz", bomb_member, bomb_bytes)
    out["lying-header"] = _lying_header(tmp / "lie.npz", bomb_member)
    p = tmp / "object.npz"
    np.savez(p, **{bomb_member[:-4]: np.array([{"a": 1}], dtype=object)})
    out["object-array"] = p
    put("pickle", b"\x80\x04\x95\x05\x00\x00\x00\x00\x00\x00\x00K\x01.")
    p = tmp / "single.npy"
    np.save(p, np.zeros(3))
    out["single-npy"] = p
    p = tmp / "many.npz"
    with zipfile.ZipFile(p, "w") as zf:
        for k in range(io.MAX_NPZ_MEMBERS + 1):
            zf.writestr(f"a{k}.npy", b"")
    out["too-many-members"] = p
    return out


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 3))
    net = FrictionNN(hidden_units=4, max_iter=20, random_state=0).fit(X, X @ [1.0, 0.5, 0.2])
    return net.save(tmp_path_factory.mktemp("w") / "good.npz")


def weights_corpus(good: Path, tmp: Path) -> dict[str, Path]:
    cases = npz_corpus(good, tmp, bomb_member="coefs_hidden.npy", bomb_bytes=128 << 20)   # limit: 64 MiB
    d = dict(np.load(good))
    meta = json.loads(str(d["meta"]))

    def variant(name, **arrays):
        p = tmp / f"{name}.npz"
        np.savez(p, **{**d, **arrays})
        cases[name] = p

    def with_meta(name, change):
        m = json.loads(json.dumps(meta))
        change(m)
        variant(name, meta=np.array(json.dumps(m)))

    variant("meta-5000-deep", meta=np.array("[" * 100_000 + "]" * 100_000))
    variant("meta-not-json", meta=np.array("{"))
    variant("meta-a-number", meta=np.array(3.0))
    with_meta("wrong-version", lambda m: m.update(version=2))
    with_meta("wrong-format", lambda m: m.update(format="other"))
    with_meta("n-iter-infinity", lambda m: m.update(n_iter=float("inf")))
    with_meta("hidden-units-a-string", lambda m: m["params"].update(hidden_units="4"))
    with_meta("hidden-units-disagree", lambda m: m["params"].update(hidden_units=7))
    with_meta("random-state-huge", lambda m: m["params"].update(random_state=1e300))
    with_meta("unknown-param", lambda m: m["params"].update(bogus=1))
    variant("weights-strings", coefs_out=np.array(["a"] * 4))
    variant("weights-nan", coefs_out=np.full(4, np.nan))
    variant("weights-wrong-shape", coefs_out=np.zeros((4, 2)))
    variant("weights-complex", coefs_out=np.zeros(4, complex))
    return cases


def test_weights_corpus_is_complete(weights, tmp_path):
    assert len(weights_corpus(weights, tmp_path)) >= 30


def test_hostile_weights(weights, tmp_path, capsys):
    """Every weights variant through ``estimator.file`` of a config: exit 2, one line."""
    cases = weights_corpus(weights, tmp_path)
    cfg = tmp_path / "c.toml"
    failures = []
    for name, p in sorted(cases.items()):
        cfg.write_text(short_config_text().replace('[estimator]\nkind = "none"',
                                                   f'[estimator]\nkind = "nn"\nfile = "{p}"'))
        code, err = run_cli(["simulate", str(cfg), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], capsys)
        ok = code == 2 and len(err) == 1 and err[0].startswith("fitsmc: error: FrictionNN.load") and len(err[0]) < 2100
        if not ok:
            failures.append((name, code, err))
    assert not failures, failures
    # the good file runs
    cfg.write_text(short_config_text().replace('[estimator]\nkind = "none"',
                                               f'[estimator]\nkind = "nn"\nfile = "{weights}"'))
    assert run_cli(["simulate", str(cfg), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], capsys)[0] == 0


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    from fitsmc import config as C
    from fitsmc.build import build

    d = tmp_path_factory.mktemp("r")
    (d / "c.toml").write_text(short_config_text(t_final=0.01))
    res = build(C.load_config(d / "c.toml")).simulate()
    return res.save_npz(d / "good.npz")


def test_hostile_result_npz(result_file, tmp_path, monkeypatch):
    """SimResult.load_npz (no command reads a result): a one-line ValueError for every variant."""
    monkeypatch.setattr(readers, "MAX_NPZ_BYTES", 64 << 20)  # a bomb over the limit stays cheap to make
    cases = npz_corpus(result_file, tmp_path, bomb_member="q.npy", bomb_bytes=96 << 20)
    good = dict(np.load(result_file))
    header = json.loads(str(good["header"]))

    def variant(name, **arrays):
        p = tmp_path / f"v-{name}.npz"
        np.savez(p, **{**good, **arrays})
        cases[name] = p

    def with_header(name, change):
        h = json.loads(json.dumps(header))
        change(h)
        variant(name, header=np.array(json.dumps(h)))

    variant("header-5000-deep", header=np.array("[" * 100_000 + "]" * 100_000))
    variant("header-a-number", header=np.array(1.0))
    with_header("wrong-version", lambda h: h.update(version=7))
    with_header("wrong-format", lambda h: h.update(format="x" * 10_000))
    with_header("joint-names-numbers", lambda h: h.update(joint_names=[1, 2, 3, 4, 5]))
    with_header("signal-missing", lambda h: h.update(signals=["nope"]))
    variant("q-strings", q=np.full(good["q"].shape, "a"))
    variant("q-wrong-shape", q=np.zeros((2, 2)))
    failures = []
    for name, p in sorted(cases.items()):
        try:
            with alarm():
                SimResult.load_npz(p)
        except ValueError as exc:
            if len(str(exc).splitlines()) != 1 or len(str(exc)) > 2000:
                failures.append((name, str(exc)[:300]))
        except Exception as exc:       # noqa: BLE001 - the point of the test
            failures.append((name, f"{type(exc).__name__}: {exc}"[:300]))
        else:
            failures.append((name, "accepted"))
    assert not failures, failures
    assert len(cases) >= 25
    SimResult.load_npz(result_file)


def test_safe_reader_round_trips_what_numpy_writes(tmp_path):
    """load_npz_safe's own .npy reader gives what np.load gives (dtypes, 0-d, Fortran order, empty)."""
    rng = np.random.default_rng(1)
    arrays = {"f8": rng.normal(size=(3, 4)), "fortran": np.asfortranarray(rng.normal(size=(3, 5))),
              "i4": np.arange(7, dtype=np.int32), "big_endian": np.arange(4, dtype=">f8"),
              "u0": np.array("text é"), "b": np.array([True, False]), "empty": np.zeros((0, 3)),
              "scalar": np.float64(2.5)}
    for writer in (np.savez, np.savez_compressed):
        p = tmp_path / f"{writer.__name__}.npz"
        writer(p, **arrays)
        got = io.load_npz_safe(p)
        with np.load(p) as ref:
            assert sorted(got) == sorted(ref.files)
            for k in ref.files:
                assert got[k].dtype == ref[k].dtype and got[k].shape == ref[k].shape, k
                np.testing.assert_array_equal(got[k], ref[k])


def test_bomb_is_refused_before_inflating(tmp_path, monkeypatch):
    """The directory's sizes are checked first: inflating is never attempted."""
    bomb = _zip_bomb(tmp_path / "b.npz", "q.npy", 80 << 20)
    opened = []
    real = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open", lambda self, *a, **k: opened.append(a) or real(self, *a, **k))
    with pytest.raises(ValueError, match=r"inflate to \d+ bytes; the limit is 67108864 bytes"):
        io.load_npz_safe(bomb, max_bytes=64 << 20)
    assert opened == []


# ============================================================================ runs.jsonl
MC_TABLE = '\n[montecarlo]\nseed = 0\ncontrollers = ["ctc"]\n'


@pytest.fixture(scope="module")
def mc_done(tmp_path_factory):
    """A finished 1-run batch (its runs.jsonl is the good file the corpus mutates)."""
    d = tmp_path_factory.mktemp("mc")
    cfg = d / "mc.toml"
    cfg.write_text(short_config_text() + MC_TABLE)
    assert main(["montecarlo", str(cfg), "--runs", "1", "--workers", "1", "--out", str(d / "good"), "--quiet",
                 "--no-plots"]) == 0
    return cfg, d / "good"


def runs_corpus(line: str) -> dict[str, bytes]:
    rec = json.loads(line)

    def mut(change):
        r = json.loads(line)
        change(r)
        return (json.dumps(r) + "\n").encode()

    ctl = next(iter(rec["controllers"]))
    return {
        "garbage": b"not json\n",
        "binary": b"\x00\xff\xfe\n",
        "a-list": b"[1, 2]\n",
        "a-number": b"3\n",
        "run-Infinity": line.replace('"run": 0', '"run": Infinity', 1).encode() + b"\n",
        "run-1e400": line.replace('"run": 0', '"run": 1e400', 1).encode() + b"\n",
        "run-NaN": line.replace('"run": 0', '"run": NaN', 1).encode() + b"\n",
        "run-a-string": mut(lambda r: r.update(run="0")),
        "run-a-float": mut(lambda r: r.update(run=0.5)),
        "run-true": mut(lambda r: r.update(run=True)),
        "run-missing": mut(lambda r: r.pop("run")),
        "controllers-null": mut(lambda r: r.update(controllers=None)),
        "metrics-null": mut(lambda r: r["controllers"][ctl].update(metrics=None)),
        "metric-a-string": mut(lambda r: r["controllers"][ctl]["metrics"].update(itae="x")),
        "nested-100000-deep": b'{"run": 0, "x": ' + b"[" * 100_000 + b"]" * 100_000 + b"}\n",
    }


# record rules that the Monte Carlo module enforces (issue 9, B3, another change): until then
# these give exit 3 (an internal error, one line, no traceback) or are accepted
_B3 = {"run-Infinity", "run-1e400", "run-NaN", "run-a-string", "run-a-float", "run-true", "controllers-null",
       "metrics-null", "metric-a-string", "nested-100000-deep"}


@pytest.mark.parametrize("case", sorted(runs_corpus(json.dumps(
    {"run": 0, "controllers": {"c": {"metrics": {}}}}))))
def test_hostile_runs_jsonl(mc_done, tmp_path, capsys, case):
    cfg, good = mc_done
    out = tmp_path / "out"
    shutil.copytree(good, out)
    line = (good / "runs.jsonl").read_text().splitlines()[0]
    (out / "runs.jsonl").write_bytes(runs_corpus(line)[case])
    code, err = run_cli(["montecarlo", str(cfg), "--runs", "1", "--workers", "1", "--out", str(out), "--resume",
                         "--quiet", "--no-plots"], capsys)
    assert code == 0 or len(err) == 1, err         # one line, never a traceback
    if case in _B3 and not (code == 2 and "runs.jsonl" in err[0]):
        for m in re.finditer(r"full traceback in (\S+)", " ".join(err)):
            Path(m.group(1)).unlink(missing_ok=True)
        pytest.xfail(f"runs.jsonl record validation (issue 9 B3): exit {code}, {err}")
    assert_one_line_exit_2(code, err, "runs.jsonl")


# ============================================================================ the console script
def test_console_script_answers_hostile_files_in_one_line(tmp_path, weights):
    """The installed entry point: a 5000-deep config and a flipped byte in a weights file."""
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    raw = bytearray(weights.read_bytes())
    raw[len(raw) // 3] ^= 0xFF
    flipped = tmp_path / "w.npz"
    flipped.write_bytes(bytes(raw))
    cfg = tmp_path / "c.toml"
    cfg.write_text(short_config_text().replace('[estimator]\nkind = "none"', f'[estimator]\nkind = "nn"\nfile = "{flipped}"'))
    for c in (deep, cfg):
        proc = subprocess.run([str(SCRIPT), "simulate", str(c), "--out", str(tmp_path / "o"), "--quiet"],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr


# ============================================================================ byte-level fuzz of every loader
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_edits = st.lists(st.tuples(st.sampled_from(["flip", "delete", "insert", "truncate"]),
                            st.floats(0.0, 1.0, allow_nan=False), st.integers(0, 255)), min_size=1, max_size=4)


def _mutate(raw: bytes, edits) -> bytes:
    b = bytearray(raw)
    for op, where, byte in edits:
        if not b:
            break
        i = min(int(where * len(b)), len(b) - 1)
        if op == "flip":
            b[i] ^= byte or 1
        elif op == "delete":
            del b[i]
        elif op == "insert":
            b.insert(i, byte)
        else:
            del b[i:]
    return bytes(b)


def _loads_or_one_line_error(load, path):
    """The loader returns, or raises ValueError/TypeError with a bounded message (a config lists
    one line per bad field; the CLI joins them into one); nothing else."""
    try:
        with alarm(30):
            load(path)
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        assert msg and len(msg) < 20_000 and all(len(line) < 2000 for line in msg.splitlines()), msg[:300]


def _loader_cases(tmp, weights, result_file):
    from fitsmc import config as C
    from fitsmc.arm.model import Arm

    cfg = tmp / "good.toml"
    cfg.write_text(short_config_text())
    return {"config": (C.load_config, cfg), "arm": (Arm.from_file, ARM),
            "weights": (FrictionNN.load, weights), "result": (SimResult.load_npz, result_file)}


@pytest.mark.parametrize("loader", ["config", "arm", "weights", "result"])
def test_byte_fuzz_of_every_loader(loader, weights, result_file, tmp_path_factory):
    """Random flips, insertions, deletions and truncations of a good file (200 per loader)."""
    tmp = tmp_path_factory.mktemp(f"fuzz-{loader}")
    load, good = _loader_cases(tmp, weights, result_file)[loader]
    raw = Path(good).read_bytes()
    target = tmp / ("f" + Path(good).suffix)

    @settings(max_examples=200, suppress_health_check=list(HealthCheck))
    @given(_edits)
    def check(edits):
        target.write_bytes(_mutate(raw, edits))
        _loads_or_one_line_error(load, target)

    check()

"""The records file ``runs.jsonl``: strict reading, repair of a torn tail, durable appends.

Records: each finished run is appended to ``DIR/runs.jsonl`` as one JSON line
``{"run", "experiment", "seed", "sample", "noise_seed", "status", "message", "controllers":
{name: {"status", "message", "metrics"}}, "wall_time_s", "finished_at", "worker"}``, then
flushed and ``os.fsync``'d; everything but the last three keys is a function of (config,
seed, i).  Reading is strict (:func:`scan_runs`): every key present with its type, ``run`` an
integer (not a bool, not 1.7, not "3") in [0, runs), metrics numbers or null, no NaN/Infinity;
a duplicate run identical but for the last three keys is tolerated, a conflicting one is an
error naming the run and both lines.  ``--resume`` decides the file is this experiment's before
it changes anything, then repairs and reports each repair on stderr: a torn last line (a kill
mid-write) is dropped ("runs.jsonl: dropped a torn last line of N bytes"), a complete last
record that only lacks its newline gets it.  Only missing runs are computed (a failed run is
finished, not retried).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from .sampling import _short

RUNS_FILE = "runs.jsonl"
#: record keys that depend on where and when a run was computed, not on (config, seed, i)
VOLATILE_KEYS = ("wall_time_s", "finished_at", "worker")


# ============================================================================ the records file
_REC_TYPES = {"run": "int", "experiment": "str", "seed": "int", "sample": "dict", "noise_seed": "int?",
              "status": "status", "message": "str", "controllers": "controllers", "wall_time_s": "num?",
              "finished_at": "num", "worker": "str"}


def _is_int(x):
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x):
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


def _record_problem(rec, runs) -> str | None:
    """Why ``rec`` is not a valid run record (None when it is)."""
    if not isinstance(rec, dict):
        return f"not a JSON object ({type(rec).__name__})"
    missing = [k for k in _REC_TYPES if k not in rec]
    if missing:
        return "missing key(s) " + ", ".join(missing)
    extra = [k for k in rec if k not in _REC_TYPES]
    if extra:
        return "unknown key(s) " + ", ".join(_short(k, 40) for k in extra[:5])
    r = rec["run"]
    if not _is_int(r) or r < 0 or (runs is not None and r >= runs):
        rng = f"[0, {runs})" if runs is not None else ">= 0"
        return (f"run = {_short(json.dumps(r), 40)} is not an integer in {rng}"
                + (" (a larger --runs continues it)" if _is_int(r) and runs is not None and r >= runs else ""))
    for k, t in _REC_TYPES.items():
        v = rec[k]
        ok = {"int": _is_int(v), "str": isinstance(v, str), "dict": isinstance(v, dict),
              "int?": v is None or _is_int(v), "num": _is_num(v), "num?": v is None or _is_num(v),
              "status": v in ("ok", "failed"), "controllers": isinstance(v, dict)}[t]
        if not ok:
            return f"{k} = {_short(json.dumps(v), 40)} has the wrong type or value"
    for name, c in rec["controllers"].items():
        if not isinstance(c, dict) or set(c) != {"status", "message", "metrics"}:
            return f"controllers.{_short(name, 40)} must be an object with status, message, metrics"
        if not isinstance(c["status"], str) or not isinstance(c["message"], str) or not isinstance(c["metrics"], dict):
            return f"controllers.{_short(name, 40)}: status and message must be strings, metrics an object"
        for m, x in c["metrics"].items():
            if x is not None and not _is_num(x):
                return f"controllers.{_short(name, 40)}.metrics.{_short(m, 40)} = {_short(json.dumps(x), 40)} is not a number or null"
    return None


def _reject_constant(c):
    raise ValueError(f"{c} is not JSON")


class RunsFile:
    """A scanned ``runs.jsonl``: ``records`` {run: record}, ``lines`` {run: line number}, and the
    state of its tail: ``end`` (bytes up to the last newline), ``torn`` (bytes after it that do not
    form a record), ``unterminated`` (a valid last record lacking its newline)."""

    def __init__(self, path, records, lines, end, torn, unterminated):
        self.path, self.records, self.lines = path, records, lines
        self.end, self.torn, self.unterminated = end, torn, unterminated


def scan_runs(path, runs: int | None = None) -> RunsFile:
    """Read and validate a ``runs.jsonl`` without changing it (see the module docstring).

    Raises ``ValueError`` naming the file, the line and the problem."""
    path = Path(path)
    if not path.exists():
        return RunsFile(path, {}, {}, 0, 0, None)
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    out, where = {}, {}

    def parse(line, k):
        try:
            rec = json.loads(line, parse_constant=_reject_constant)
        except (ValueError, RecursionError) as exc:
            return None, f"not JSON ({_short(exc, 80)})"
        return rec, _record_problem(rec, runs)

    def add(rec, k):
        i = rec["run"]
        if i in out:
            a = {x: v for x, v in out[i].items() if x not in VOLATILE_KEYS}
            b = {x: v for x, v in rec.items() if x not in VOLATILE_KEYS}
            if a != b:
                diff = sorted(x for x in set(a) | set(b) if a.get(x) != b.get(x))
                raise ValueError(f"{path}: line {k} holds run {i} again with other content than line {where[i]} "
                                 f"(differs in {', '.join(diff)}); remove one of them")
            return
        out[i], where[i] = rec, k

    k = 0
    for k, line in enumerate(data[:end].split(b"\n")[:-1], 1):
        if not line.strip():
            continue
        rec, problem = parse(line, k)
        if problem is not None:
            raise ValueError(f"{path}: line {k} is not a run record: {problem}")
        add(rec, k)
    tail = data[end:]
    torn, unterminated = 0, None
    if tail.strip():
        rec, problem = parse(tail, k + 1)
        if problem is None:
            add(rec, k + 1)
            unterminated = rec["run"]
        else:
            torn = len(tail)
    elif tail:
        torn = len(tail)
    return RunsFile(path, out, where, end, torn, unterminated)


def read_runs(path, *, truncate_torn: bool = False, runs: int | None = None, report=None) -> dict:
    """{run: record} of a valid ``runs.jsonl`` (:func:`scan_runs`); with ``truncate_torn`` the
    tail is repaired (:func:`repair_tail`), each repair passed to ``report``."""
    rf = scan_runs(path, runs)
    if truncate_torn:
        repair_tail(rf, report)
    return rf.records


def repair_tail(rf: RunsFile, report=None) -> list:
    """Drop a torn last line or complete an unterminated last record; returns the repair messages."""
    notes = []
    if rf.torn:
        with rf.path.open("r+b") as fh:
            fh.truncate(rf.end)
            fh.flush()
            os.fsync(fh.fileno())
        notes.append(f"{rf.path.name}: dropped a torn last line of {rf.torn} bytes")
    elif rf.unterminated is not None:
        with rf.path.open("ab") as fh:
            fh.write(b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        notes.append(f"{rf.path.name}: completed the last record (run {rf.unterminated}) with its missing newline")
    for n in notes:
        if report is not None:
            report(n)
    return notes


class _Appender:
    """Append one JSON line per record, flushed and fsync'd before the next."""

    def __init__(self, path: Path):
        self.fh = path.open("a", encoding="utf-8")

    def write(self, rec: dict):
        self.fh.write(json.dumps(rec, allow_nan=False, sort_keys=True) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


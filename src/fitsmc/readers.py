"""Bounded readers of input files nobody vouches for (issue 9, D): TOML (:func:`read_toml`),
strict JSON (:func:`read_json_bounded`) and ``.npz`` archives without pickle
(:func:`load_npz_safe`, its own ``.npy`` reader).  A truncated, corrupted, deeply nested or
decompression-bomb file is one ``ValueError`` line naming the file, in bounded time and memory.

Changes here when an input format or one of its limits changes; writing outputs is
:mod:`fitsmc.io`, which re-exports these names.
"""

from __future__ import annotations

import json
import os
import tomllib
import zipfile
import zlib
from pathlib import Path

import numpy as np

MAX_NESTING = 32                  # tables/arrays inside one another in a TOML or JSON input
MAX_NPZ_BYTES = 1 << 30           # uncompressed bytes of all members of an .npz (a result, a network)
MAX_NPZ_MEMBERS = 4096
MAX_MANIFEST_BYTES = 1 << 20


def _check_nesting(obj, where, limit: int = MAX_NESTING, error=ValueError) -> None:
    """Refuse containers nested deeper than ``limit`` (iterative: no recursion on hostile input)."""
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            items: list = list(o.values())
        elif isinstance(o, list):
            items = o
        else:
            continue
        if d > limit:
            raise error(f"{where}: nested more than {limit} levels deep (tables/arrays inside one another)")
        stack.extend((v, d + 1) for v in items if isinstance(v, (dict, list)))


def read_json_bounded(path, *, kind: str, limit: int = MAX_MANIFEST_BYTES):
    """A size-checked strict JSON file (no NaN/Infinity, bounded nesting); ValueError otherwise."""
    p = Path(path)
    try:
        if not p.is_file():
            raise ValueError(f"{p}: no such {kind} file")
        if p.stat().st_size > limit:
            raise ValueError(f"{p}: {kind} file is over {limit} bytes")
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read {kind} file ({exc.strerror or exc})") from None

    def no_constant(c):
        raise ValueError(f"{c} is not a number in strict JSON")

    try:
        doc = json.loads(raw.decode("utf-8"), parse_constant=no_constant)
    except RecursionError:
        raise ValueError(f"{p}: {kind} file nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{p}: invalid {kind} file ({str(exc)[:200]})") from None
    _check_nesting(doc, p)
    return doc


def load_npz_safe(path, required=(), *, max_bytes: int | None = None, kind: str = ".npz") -> dict:
    """Load every array of an ``.npz`` without pickle, in bounded memory.

    The zip directory is checked before anything is decompressed: at most ``MAX_NPZ_MEMBERS``
    members of at most ``max_bytes`` uncompressed bytes together (a decompression bomb is refused);
    each ``.npy`` header must declare plain (non-object) data whose size matches its member.  Every
    failure (not a zip, a flipped byte, a bad CRC, truncation, object/pickled data, missing keys) is
    a :class:`ValueError` of one line naming the file.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a file path (str or os.PathLike), got {type(path).__name__}")
    max_bytes = MAX_NPZ_BYTES if max_bytes is None else max_bytes
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: " + ("not a file" if path.exists() else "no such file"))
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ValueError(f"{path}: {kind} file is {size} bytes; the limit is {max_bytes} bytes")
        if not zipfile.is_zipfile(path):
            with open(path, "rb") as fh:
                if fh.read(6) == b"\x93NUMPY":
                    raise ValueError(f"{path}: a single .npy array, not an .npz archive")
            raise ValueError(f"{path}: not an .npz archive (refusing to unpickle anything)")
        out = {}
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_NPZ_MEMBERS:
                raise ValueError(f"{path}: {len(infos)} members; the limit is {MAX_NPZ_MEMBERS}")
            total = sum(i.file_size for i in infos)
            if total > max_bytes:
                raise ValueError(f"{path}: members inflate to {total} bytes; the limit is {max_bytes} bytes "
                                 "(refused before decompressing)")
            for info in infos:
                name = info.filename
                if not name.endswith(".npy"):
                    raise ValueError(f"{path}: member {name[:80]!r} is not an .npy array")
                out[name[:-4]] = _read_member(zf, info, path)
    except ValueError:
        raise
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError, NotImplementedError, RuntimeError,
            OverflowError, MemoryError, SyntaxError, TypeError, IndexError) as exc:
        # a flipped byte, a bad CRC, truncation, an unsupported or encrypted member
        raise ValueError(f"{path}: unreadable {kind} ({type(exc).__name__}: {str(exc)[:200]})") from None
    missing = [k for k in required if k not in out]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}")
    return out


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path) -> np.ndarray:
    fmt = np.lib.format
    with zf.open(info) as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh, max_header_size=10000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh, max_header_size=10000)
        else:
            raise ValueError(f"{path}: member {info.filename!r} has unsupported .npy version {version}")
        if dtype.hasobject:
            raise ValueError(f"{path}: refused, it holds object/pickled data in {info.filename!r} (needs pickle)")
        count = 1
        for s in shape:
            count *= int(s)
        nbytes = count * dtype.itemsize
        header = fh.tell()
        if nbytes != info.file_size - header:
            raise ValueError(f"{path}: member {info.filename!r} declares shape {shape} ({nbytes} bytes) but holds "
                             f"{info.file_size - header} bytes")
        buf = bytearray(nbytes)               # read in place: one copy of the data in memory
        view, got = memoryview(buf), 0
        while got < nbytes:
            k = fh.readinto(view[got:])  # type: ignore[attr-defined]  # ZipExtFile has readinto
            if not k:
                raise ValueError(f"{path}: member {info.filename!r} is truncated")
            got += k
        if fh.read(1):
            raise ValueError(f"{path}: member {info.filename!r} holds more data than its header declares")
    arr = np.frombuffer(buf, dtype=dtype, count=count)
    return arr.reshape(shape, order="F" if fortran else "C")


def read_toml(path, *, kind: str, limit: int = 1 << 20, error=ValueError) -> dict:
    """Read a size-checked, UTF-8 TOML file into a dict.

    Every failure (missing, over ``limit`` bytes, unreadable, not UTF-8, invalid TOML, nested
    more than ``MAX_NESTING`` levels) raises ``error`` with one line naming the file and the
    ``kind`` of file.  ``path`` may also be an :mod:`importlib.resources` Traversable (a bundled file).
    """
    if isinstance(path, (str, bytes)) or hasattr(path, "__fspath__"):
        p = Path(os.fsdecode(path) if isinstance(path, bytes) else path)
        try:
            if not p.is_file():
                raise error(f"{p}: no such {kind} file")
            size = p.stat().st_size
            if size > limit:
                raise error(f"{p}: {kind} file is {size} bytes; the limit is {limit} bytes ({limit / 2**20:g} MiB)")
            raw = p.read_bytes()
        except OSError as exc:
            raise error(f"{p}: cannot read {kind} file ({exc.strerror or exc})") from None
    elif hasattr(path, "read_bytes"):
        p = path
        raw = path.read_bytes()
    else:
        raise TypeError(f"{kind} file path must be a str or os.PathLike, got {type(path).__name__}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{p}: {kind} file is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: invalid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{p}: {kind} file nested too deeply (more than {MAX_NESTING} levels allowed)") from None
    except (ValueError, OverflowError, MemoryError) as exc:   # e.g. an integer literal of 10^6 digits
        raise error(f"{p}: invalid TOML: {str(exc)[:200]}") from None
    _check_nesting(data, f"{p}: {kind} file", error=error)
    return data

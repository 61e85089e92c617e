"""Safe file I/O and output formatting shared by configs, arm files, results and reports.

No pickle, ever.

Writing (issue 9, B2): every output goes through :func:`atomic_path` (or :func:`atomic_open`,
:func:`write_text_atomic`): it is written under a temporary name in its final directory,
fsync'd and ``os.replace``\\ d onto its name, so a reader sees the old file or the new one, never
a torn one.  A command that writes into ``--out`` holds an :class:`OutputSession`: a non-blocking
``flock`` on ``--out/.fitsmc.lock`` (a second writer is refused naming the holder's pid), the old
``manifest.json`` removed before anything is written, and a new manifest written last, listing
only this run's files with their sizes and SHA-256.  A folder without a manifest holds no
complete set.

Reading (issue 9, D): :func:`read_toml` and :func:`load_npz_safe` answer a truncated, corrupted,
deeply nested or decompression-bomb file with one ``ValueError`` line, in bounded time and memory.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import tempfile
import time
import tomllib
import zipfile
import zlib
from pathlib import Path

import numpy as np

TMP_TAG = ".fitsmc-tmp-"
LOCK_NAME = ".fitsmc.lock"
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "fitsmc-manifest"
MANIFEST_VERSION = 1
MAX_NESTING = 32                  # tables/arrays inside one another in a TOML or JSON input
MAX_NPZ_BYTES = 1 << 30           # uncompressed bytes of all members of an .npz (a result, a network)
MAX_NPZ_MEMBERS = 4096
MAX_MANIFEST_BYTES = 1 << 20


# ============================================================================ writing
class OutputError(OSError):
    """An output file could not be written (a full disk, permissions); nothing torn is left."""


class OutputBusy(Exception):
    """Another process holds the ``--out`` lock."""


_ACTIVE: "OutputSession | None" = None
_UMASK = os.umask(0)
os.umask(_UMASK)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def record_output(path) -> None:
    """Tell the active :class:`OutputSession` (if ``path`` is in its folder) that this run wrote ``path``."""
    if _ACTIVE is not None:
        _ACTIVE.add(path)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (same suffix, so writers that pick the format from it
    work); when the block ends without error the file is fsync'd and renamed onto ``path``.

    On any error the temporary file is removed and ``path`` is untouched; an ``OSError`` (a full
    disk) becomes an :class:`OutputError` naming ``path``.
    """
    path = Path(os.fspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_TAG}", suffix=path.suffix or ".tmp", dir=path.parent)
        os.chmod(tmp, 0o666 & ~_UMASK)       # mkstemp makes 0600; outputs get the usual mode
        os.close(fd)
    except OSError as exc:
        raise OutputError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
    tmp = Path(tmp)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if _ACTIVE is not None and _ACTIVE.owns(path):
            _ACTIVE.start_writing()
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(exc.errno, f"cannot write {path}: {exc.strerror or exc}; "
                                         "the file was not replaced") from None
        raise
    _fsync_dir(path.parent)
    record_output(path)


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", **kw):
    """``open`` for writing through :func:`atomic_path` (text modes default to UTF-8)."""
    if "b" not in mode:
        kw.setdefault("encoding", "utf-8")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kw) as fh:
            yield fh
            fh.flush()


def write_text_atomic(path, text: str) -> Path:
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_json_atomic(path, obj) -> Path:
    """Strict JSON (no NaN), indented, through :func:`atomic_path`."""
    return write_text_atomic(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _plain_name(name) -> bool:
    return isinstance(name, str) and name not in ("", ".", "..") and "/" not in name and "\\" not in name \
        and "\0" not in name


def previous_command(out) -> str | None:
    """The command named by the manifest in ``out`` (None when there is none or it is unreadable)."""
    try:
        doc = read_json_bounded(Path(out) / MANIFEST_NAME, kind="manifest", limit=MAX_MANIFEST_BYTES)
    except ValueError:
        return None
    cmd = doc.get("command") if isinstance(doc, dict) else None
    return cmd if isinstance(cmd, str) else None


class OutputSession:
    """The exclusive writer of one output folder for one command.

    Opening takes a non-blocking ``flock`` on ``<out>/.fitsmc.lock`` (:class:`OutputBusy` names the
    holder's pid) and removes the temporary files of a killed run; the old manifest is removed just
    before the first file of this run replaces anything (:meth:`start_writing`).  Files written
    through :func:`atomic_path` while the session is active are recorded; :meth:`commit` removes the
    files that the previous manifest listed and this run did not rewrite, then writes the manifest
    last.  :meth:`close` removes the lock file while holding it, then releases it (an opener
that locked the removed file sees that and retries).
    """

    def __init__(self, out, *, command: str, info: dict | None = None):
        self.out = Path(out)
        self.command = command
        self.info = dict(info or {})
        self.written: dict[str, Path] = {}
        self.started = time.time()
        self._fd = None
        self._lock = self.out / LOCK_NAME
        for _ in range(20):
            fd = os.open(self._lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = ""
                with contextlib.suppress(OSError, ValueError):
                    holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputBusy(f"--out {out}: in use by another fitsmc process (pid {holder or 'unknown'}); "
                                     "wait for it to finish or choose another --out") from None
                raise
            # the holder removes the lock file when it finishes: a lock on a removed file is no lock
            try:
                same = os.fstat(fd).st_ino == os.stat(self._lock).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        else:
            raise OutputBusy(f"--out {out}: the lock file {LOCK_NAME} keeps changing; another fitsmc process is "
                             "starting and finishing in this folder")
        self._fd = fd
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.previous: list[str] | None = None
        for p in self.out.iterdir():      # we hold the lock: any temporary file is an orphan
            if TMP_TAG in p.name and p.is_file():
                with contextlib.suppress(OSError):
                    p.unlink()

    def start_writing(self) -> None:
        """Before this run's first file replaces anything: remove the old manifest (remembering
        what it listed), so a killed run never leaves a manifest that lists a mixture.  A command
        refused before it writes leaves the earlier complete set as it was."""
        if self.previous is not None:
            return
        self.previous = self._previous_files()
        with contextlib.suppress(FileNotFoundError):
            (self.out / MANIFEST_NAME).unlink()
        _fsync_dir(self.out)

    def _previous_files(self) -> list[str]:
        try:
            doc = read_json_bounded(self.out / MANIFEST_NAME, kind="manifest", limit=MAX_MANIFEST_BYTES)
        except ValueError:
            return []
        files = doc.get("files") if isinstance(doc, dict) else None
        if not isinstance(files, list):
            return []
        return [f["name"] for f in files if isinstance(f, dict) and _plain_name(f.get("name"))]

    def __enter__(self):
        global _ACTIVE
        _ACTIVE = self
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def owns(self, path) -> bool:
        path = Path(os.fspath(path))
        return path.parent.resolve() == self.out.resolve() and path.name not in (MANIFEST_NAME, LOCK_NAME)

    def add(self, path) -> None:
        if self.owns(path):
            self.start_writing()
            self.written[Path(path).name] = Path(path)

    def commit(self, **info) -> Path:
        """Remove the previous run's leftovers, then write ``manifest.json`` (last)."""
        self.start_writing()
        for name in self.previous or ():
            if name not in self.written and name not in (MANIFEST_NAME, LOCK_NAME):
                p = self.out / name
                if p.is_file() and not p.is_symlink():
                    with contextlib.suppress(OSError):
                        p.unlink()
        from . import __version__

        files = []
        for name in sorted(self.written):
            p = self.out / name
            if p.is_file():
                files.append({"name": name, "bytes": p.stat().st_size, "sha256": sha256_file(p)})
        doc = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "command": self.command,
               "fitsmc_version": __version__, "pid": os.getpid(),
               "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.started)),
               "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               **self.info, **info, "files": files}
        global _ACTIVE
        active, _ACTIVE = _ACTIVE, None      # the manifest does not list itself
        try:
            return write_json_atomic(self.out / MANIFEST_NAME, doc)
        finally:
            _ACTIVE = active

    def close(self) -> None:
        global _ACTIVE
        if _ACTIVE is self:
            _ACTIVE = None
        if self._fd is not None:
            with contextlib.suppress(OSError):
                self._lock.unlink()          # while still held (see __init__)
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def check_output_set(out) -> dict:
    """The manifest of a complete output set in ``out``; ValueError if there is none or a listed
    file is missing or differs from its recorded size and SHA-256."""
    out = Path(out)
    doc = read_json_bounded(out / MANIFEST_NAME, kind="manifest", limit=MAX_MANIFEST_BYTES)
    if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT or not isinstance(doc.get("files"), list):
        raise ValueError(f"{out / MANIFEST_NAME}: not a fitsmc manifest")
    for f in doc["files"]:
        if not isinstance(f, dict) or not _plain_name(f.get("name")):
            raise ValueError(f"{out / MANIFEST_NAME}: bad file entry {str(f)[:80]}")
        p = out / f["name"]
        if not p.is_file():
            raise ValueError(f"{p}: listed in the manifest but missing")
        if p.stat().st_size != f.get("bytes") or sha256_file(p) != f.get("sha256"):
            raise ValueError(f"{p}: differs from the manifest (size or SHA-256)")
    return doc


# ============================================================================ reading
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


def fmt_number(x, digits: int = 4, *, decimals: bool = False) -> str:
    """A number for a table or a report sentence, the one number formatter of every command.

    ``n/a`` for None/NaN/inf and ``0`` for zero; otherwise ``digits`` significant digits, in
    scientific notation (4 significant) below 1e-3 and from 1e4 (tables of mixed magnitudes:
    ``compare``, ``montecarlo``); or, with ``decimals=True``, ``digits`` digits after the point,
    scientific (3 significant) below 1e-3 (the paper report: Table 3 prints fixed decimals).
    """
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if x == 0:
        return "0"
    if decimals:
        return f"{x:.2e}" if abs(x) < 1e-3 else f"{x:.{digits}f}"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.3e}"
    return f"{x:.{digits}g}"


def md_table(header, rows) -> str:
    """A Markdown table from a header row and data rows (cells through ``str``)."""
    out = ["| " + " | ".join(str(c) for c in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


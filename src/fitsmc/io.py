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
deeply nested or decompression-bomb file with one ``ValueError`` line, in bounded time and memory;
they live in :mod:`fitsmc.readers` (re-exported here).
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
from pathlib import Path

from .readers import (MAX_MANIFEST_BYTES, MAX_NESTING, MAX_NPZ_BYTES, MAX_NPZ_MEMBERS,  # noqa: F401
                      _check_nesting, _read_member, load_npz_safe, read_json_bounded, read_toml)

TMP_TAG = ".fitsmc-tmp-"
LOCK_NAME = ".fitsmc.lock"
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "fitsmc-manifest"
MANIFEST_VERSION = 1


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


# ============================================================================ formatting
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


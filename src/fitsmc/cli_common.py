"""What every ``fitsmc`` command shares: the exit codes, the usage error, the record of the
running command and its ``--out`` session, and the options common to the config commands
(``--set``, ``--format``, ``--figure-format``).

Changes here when a convention of the command line changes (a new exit code, how ``--out`` is
opened and locked, how a shared option is parsed); the parser is :mod:`fitsmc.cli_parser`, the
commands :mod:`fitsmc.cli_commands`, the entry point and the error handling :mod:`fitsmc.cli`.
"""

from __future__ import annotations

from pathlib import Path

EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_TERMINATED = 143   # 128 + SIGTERM

# the command being run by main(): _out_dir opens its output session with it
_RUN: dict = {}


class UsageError(Exception):
    """A bad command line or input file (exit code 2)."""


def _out_dir(path: str) -> Path:
    if not str(path).strip():
        raise UsageError("--out: give a directory (an empty path would write into the current directory)")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path}: exists and is not a directory")
    if not p.exists() and "created_out" not in _RUN:
        # the folders this command creates: removed again if it is refused (exit 2) and left them empty
        top = p.absolute()
        while not top.parent.exists():
            top = top.parent
        _RUN["created_out"] = (p.absolute(), top)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the directory ({exc.strerror or exc})") from None
    from . import io

    if _RUN.get("command") and io._ACTIVE is None:
        # one writer per --out: the lock is held until main() has written the manifest
        try:
            io.OutputSession(p, command=_RUN["command"], info={"argv": _RUN.get("argv", [])}).__enter__()
        except io.OutputBusy as exc:
            raise UsageError(str(exc)) from None
        except OSError as exc:
            raise UsageError(f"--out {path}: cannot lock the directory ({exc.strerror or exc})") from None
        # a folder holds one command's outputs: replacing a Monte Carlo batch's runs.jsonl with a
        # simulate run's files would silently delete the batch
        prev = io.previous_command(p)
        if prev is not None and prev != _RUN["command"]:
            if io._ACTIVE is not None:
                io._ACTIVE.close()
            raise UsageError(f"--out {path}: holds the outputs of 'fitsmc {prev}' (see its manifest.json); "
                             f"'fitsmc {_RUN['command']}' would replace them: choose another --out")
    return p


def _note(**info) -> None:
    """Add facts (e.g. the config hash) to the manifest of the running command."""
    from . import io

    if io._ACTIVE is not None:
        io._ACTIVE.info.update(info)


def _json_dump(obj, path: Path):
    from .io import write_json_atomic
    from .simulation import to_jsonable

    write_json_atomic(path, to_jsonable(obj))


# ------------------------------------------------------------------ options shared by config commands
RESULT_FORMATS = ("npz", "csv", "mat")


def _formats(text: str, flag: str = "--format") -> tuple:
    names = [x.strip().lower() for x in str(text).split(",") if x.strip()]
    for x in names:
        if x not in RESULT_FORMATS:
            raise UsageError(f"{flag}: {x!r} is not one of {', '.join(RESULT_FORMATS)} (comma-separated, e.g. npz,mat)")
    return tuple(dict.fromkeys(names))


def _figure_formats(args):
    """The ``figure_formats`` context of ``--figure-format`` (a no-op context when absent)."""
    import contextlib

    text = getattr(args, "figure_format", None)
    if text is None:
        return contextlib.nullcontext()
    from .plots import figure_formats, parse_figure_formats

    try:
        return figure_formats(parse_figure_formats(text))
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _load_config(args):
    """The config of ``args.config`` with ``--set`` applied (validated as the file is); notes the
    overrides in the manifest."""
    from . import config as C

    overrides = list(getattr(args, "overrides", None) or [])
    cfg = C.load_config(args.config, overrides=overrides)
    _RUN["overrides"] = overrides
    return cfg


def _compile_notice(args) -> None:
    from .envinfo import compile_notice

    compile_notice(quiet=getattr(args, "quiet", False))

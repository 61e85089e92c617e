"""Command-line interface: ``fitsmc simulate | compare | montecarlo | reproduce | bench | animate | info``.

Exit codes: 0 ok; 1 a run failed (or its outputs could not be written: a full disk); 2 bad input
(a config, a file, a flag: one line ``fitsmc: error: ...`` naming the field, the value and the
allowed range); 3 an internal error (one line naming the file the full traceback was written to).
No traceback is ever printed.

Files are written only under ``--out``, each atomically (temporary name, fsync, rename).  The
commands that write ``--out`` (simulate, compare, montecarlo, reproduce) hold a lock on it (a second
writer is refused, exit 2, naming the holder's pid) and write ``manifest.json`` last: the command,
the config's SHA-256, the fitsmc version and every file of this run with its size and SHA-256.  A
folder without a manifest holds no complete set (the old manifest is removed before anything is
written); files of an earlier run that this run did not rewrite are removed.

Every command that loads a config takes ``--set KEY=VALUE`` (validated as the file is; recorded
in the manifest) and ``--figure-format png,svg,pdf``; simulate and compare take ``--format
npz,csv,mat``.  A cold numba cache (a fresh install) prints a one-time "compiling kernels" notice
on stderr (not with ``--quiet``).

This module is the entry point (``fitsmc.cli:main``) and turns every exception into its exit
code and one line; the parser is :mod:`fitsmc.cli_parser`, the commands
:mod:`fitsmc.cli_commands`, the conventions they share :mod:`fitsmc.cli_common`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli_commands import (_bundled, _bundled_configs, _controllers, cmd_animate, cmd_bench,  # noqa: F401
                           cmd_compare, cmd_config, cmd_info, cmd_montecarlo, cmd_reproduce, cmd_simulate,
                           cmd_study, cmd_tune, cmd_warmup, warmup_modules)
from .cli_common import (EXIT_INTERNAL, EXIT_OK, EXIT_RUN_FAILED, EXIT_TERMINATED, EXIT_USAGE,  # noqa: F401
                         RESULT_FORMATS, UsageError, _RUN, _compile_notice, _figure_formats, _formats,
                         _json_dump, _load_config, _note, _out_dir)
from .cli_parser import _add_config_options, _Parser, build_parser  # noqa: F401


def make_parser() -> argparse.ArgumentParser:
    """The ``fitsmc`` parser (:func:`fitsmc.cli_parser.build_parser`), each command bound to this
    module's ``cmd_<name>`` when the parser is made (so a test may replace a command here)."""
    return build_parser(sys.modules[__name__])


def main(argv=None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = make_parser()
    code = EXIT_INTERNAL
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            cmds = ", ".join(sorted(parser._subparsers._group_actions[0].choices))  # type: ignore[union-attr,arg-type]
            raise UsageError(f"a COMMAND is required, one of {cmds} (see 'fitsmc --help')")
        _RUN.clear()
        _RUN.update(command=args.command, argv=list(sys.argv[1:] if argv is None else argv),
                    config=getattr(args, "config", None))
        code = args.func(args)
    except KeyboardInterrupt:
        code = _interrupted()
    except Exception as exc:
        code = _interrupted() if _after_interrupt(exc) else _classify(exc)
    finally:
        code = _finish_outputs(code)
        if code == EXIT_USAGE:
            _remove_created_out(_RUN.get("created_out"))
        _RUN.clear()
    return code


def _classify(exc: Exception) -> int:
    """The exit code (and the one line) of an exception that reached :func:`main`."""
    if isinstance(exc, UsageError):
        return _error(str(exc), EXIT_USAGE)
    if isinstance(exc, (ValueError, TypeError)):
        # config/file/argument validation errors from the API carry a one-line message
        return _error(str(exc), EXIT_USAGE)
    if isinstance(exc, OSError):
        from .io import OutputError

        if isinstance(exc, OutputError):     # a full disk while writing: the run's outputs are incomplete
            _RUN["incomplete"] = True
            return _error(exc.strerror or str(exc), EXIT_RUN_FAILED)
        # a file that cannot be read or written (permissions, a path through a file)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _error(f"{where}{exc.strerror or exc}", EXIT_USAGE)
    return _internal(exc)               # a bug: one line, the traceback goes to a file


def _after_interrupt(exc: BaseException) -> bool:
    """Was ``exc`` raised while a Ctrl-C was being handled?  A SIGINT inside numba's compiler
    surfaces as whatever the half-finished compilation raises next (seen in CI: a TypeError from
    numba's dispatcher, reported as a usage error); its context chain still holds the
    KeyboardInterrupt."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _interrupted() -> int:
    print("fitsmc: interrupted", file=sys.stderr)
    return 130


def _remove_created_out(created) -> None:
    """A command refused with exit 2 after it created ``--out`` (a bad ``--engines``, a missing
    optional package found while building) leaves no empty folders behind: each folder it
    created, from ``--out`` up, is removed while it is empty (a folder holding anything stays)."""
    if not created:
        return
    p, top = created
    while True:
        try:
            p.rmdir()               # only an empty folder
        except OSError:
            return
        if p == top:
            return
        p = p.parent


def _error(msg: str, code: int) -> int:
    msg = " | ".join(str(msg).splitlines())
    if len(msg) > 2000:
        msg = msg[:2000] + f"... ({len(msg)} chars)"
    print(f"fitsmc: error: {msg}", file=sys.stderr)
    return code


def _internal(exc: BaseException) -> int:
    """Exit 3: one line naming the exception and the file holding the full traceback."""
    import tempfile
    import traceback

    text = "".join(traceback.format_exception(exc))
    where = "(the traceback could not be written)"
    try:
        fd, trace = tempfile.mkstemp(prefix="fitsmc-trace-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"fitsmc {' '.join(_RUN.get('argv', []))}\n{text}")
        where = f"full traceback in {trace}"
    except Exception:                   # a full temp dir must not turn this into a traceback
        pass
    msg = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
    print(f"fitsmc: internal error: {msg}; {where} (please report it)", file=sys.stderr)
    return EXIT_INTERNAL


def _finish_outputs(code: int) -> int:
    """Write the manifest (last) if the command ran to its end (exit 0 or 1); release the lock."""
    from . import io

    session = io._ACTIVE
    if session is None:
        return code
    try:
        if code in (EXIT_OK, EXIT_RUN_FAILED) and not _RUN.get("incomplete"):
            info: dict = {"exit_code": code}
            if _RUN.get("overrides"):
                info["overrides"] = list(_RUN["overrides"])
            cfg = _RUN.get("config")
            if cfg is None and _RUN.get("command") == "reproduce":
                from .paper import paper_config_path

                cfg = paper_config_path()
            if cfg is not None and Path(str(cfg)).is_file():
                cfg = Path(str(cfg))
                info["config"] = {"path": str(cfg.resolve()), "sha256": io.sha256_file(cfg)}
            session.commit(**info)
    except OSError as exc:
        code = _error(f"cannot write {session.out / io.MANIFEST_NAME}: {exc.strerror or exc}; "
                      "the outputs are not a complete set", EXIT_RUN_FAILED)
    finally:
        session.close()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

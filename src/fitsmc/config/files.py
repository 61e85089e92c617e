"""The files a config names (``arm.file``, ``arm.urdf``, ``estimator.file``): :data:`FILE_KEYS` and
:func:`resolve_files`, which makes them absolute against the config's folder and checks that
they exist.

Changes here when a config key that names a file is added or the resolution rule changes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..arm.urdf_import import ERD_SCHEME, resolve_urdf_path
from .errors import _shown
from .types import ConfigError

if TYPE_CHECKING:
    from . import Config

#: config keys that name files; relative paths resolve against the folder of the config file
FILE_KEYS = (("arm", "file"), ("arm", "urdf"), ("estimator", "file"))


def resolve_files(cfg: Config, folder: Path | None, source: str = "config") -> Config:
    """``cfg`` with every file key (:data:`FILE_KEYS`) made absolute and checked to exist.

    A relative path resolves against ``folder`` (the folder of the config file that names it);
    ``folder=None`` (a bundled config, or one built from a dict) resolves against the working
    directory.  A missing file is a :class:`ConfigError` naming the key, the value written and
    the resolved path."""
    for table, key in FILE_KEYS:
        sub = getattr(cfg, table)
        val = getattr(sub, key, None)
        if val is None:
            continue
        p = Path(val)
        where = ""
        if table == "arm" and key == "urdf" and val.startswith(ERD_SCHEME):
            try:
                p = resolve_urdf_path(val)
            except ValueError as exc:
                raise ConfigError(f"{source}: arm.urdf = {_shown(val)}: {exc}") from None
        elif not p.is_absolute():
            if folder is None:
                where = " (relative to the working directory: the config has no folder)"
                p = Path.cwd() / p
            else:
                where = f" (relative to the config's folder {folder})"
                p = folder / p
        try:
            found = p.is_file()
        except OSError as exc:  # a name too long for the file system, a loop of links
            raise ConfigError(f"{source}: {table}.{key} = {_shown(val)}: cannot be a file ({exc.strerror})") from None
        if not found:
            raise ConfigError(f"{source}: {table}.{key} = {_shown(val)}: no such file {p}{where}")
        cfg = cfg.model_copy(update={table: sub.model_copy(update={key: str(p)})})
    return cfg

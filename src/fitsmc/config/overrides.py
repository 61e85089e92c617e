"""``--set KEY=VALUE`` on the command line: parsed as TOML literals (:func:`parse_override`) and
applied to a config's mapping before it is validated (:func:`apply_overrides`), so an override
is checked exactly as the same key written in the file; a relative file path typed on the
command line names a file in the working directory; ``--set <table>.kind`` gets a hint when the
table's other keys belong to the old kind.

Changes here when the override syntax or its messages change.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from .errors import _shown
from .files import FILE_KEYS
from .types import ConfigError

#: most ``--set`` overrides on one command line (each is one key)
MAX_OVERRIDES = 256


def parse_override(text: str) -> tuple:
    """``"controller.alpha=0.6"`` -> ``(("controller", "alpha"), 0.6)``.

    The value is a TOML literal (``0.6``, ``1e-4``, ``[1, 2, 3]``, ``true``, ``"red"``,
    ``{kind = "step"}``); a bare word that is no TOML literal (``red``) is taken as a string.
    A ``ConfigError`` names the override when the key is not dotted names or the value is empty."""
    import tomllib

    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--set {_shown(text)}: give KEY=VALUE, e.g. --set controller.alpha=0.6")
    key, _, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    parts = key.split(".")
    if not key or not all(p.strip() and p.replace("_", "").replace("-", "").isalnum() and p.isascii() for p in parts):
        raise ConfigError(f"--set {_shown(text)}: the key must be dotted names (letters, digits, '_'), "
                          "e.g. sim.dt_plant or controller.alpha")
    if not raw:
        raise ConfigError(f"--set {key}=: give a value (a TOML literal: 0.6, 1e-4, [1, 2], true, \"red\")")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        # a bare word is a string: kind names (red, quintic) and file paths (my_arm.toml,
        # ../robots/ur5.urdf); what starts like a number, a list, a table or a quoted string is
        # a broken literal, not a word (1.5s, [1, 2, "abc)
        if (raw[0] in "0123456789+-[{\"'" or raw in ("inf", "nan") or any(c in raw for c in "[]{}\"'=,#")
                or any(ord(c) < 32 or ord(c) == 127 for c in raw)):
            raise ConfigError(f"--set {key}={_shown(raw)}: not a TOML value (a number, a string in quotes, "
                              "a [list], true/false; quote a string that starts with a digit or a sign)") from None
        value = raw
    return tuple(parts), value


def apply_overrides(data: dict, overrides, source: str = "config") -> dict:
    """A copy of the parsed TOML mapping ``data`` with each ``--set KEY=VALUE`` of ``overrides``
    applied (later ones win); missing tables on the way are created.  The result is then
    validated exactly as a file is (:func:`parse_config`): an unknown key or a value out of range
    is an error naming the dotted key."""
    import copy

    overrides = list(overrides or ())
    if len(overrides) > MAX_OVERRIDES:
        raise ConfigError(f"--set: at most {MAX_OVERRIDES} overrides, got {len(overrides)}")
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for k, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            elif not isinstance(nxt, dict):
                where = ".".join(parts[:k + 1])
                raise ConfigError(f"--set {'.'.join(parts)}: {where} is not a table in {source} "
                                  f"(it is {_shown(nxt)}); set {where} itself")
            node = nxt
        node[parts[-1]] = value
    return out


def _overridden_files_from_cwd(data: dict, overrides) -> dict:
    """A relative file path typed on the command line (``--set arm.file=my_arm.toml``) names a
    file in the working directory, as every other path on a command line does; only paths
    written in the config file resolve against the config's folder."""
    hit = set()
    for text in overrides:
        parts, value = parse_override(text)
        for table, key in FILE_KEYS:
            if parts == (table, key) or (parts == (table,) and isinstance(value, dict) and key in value):
                hit.add((table, key))
    for table, key in hit:
        sub = data.get(table)
        if not isinstance(sub, dict):
            continue
        val = sub.get(key)
        if isinstance(val, str) and val and not Path(val).is_absolute():
            sub[key] = str(Path.cwd() / val)
    return data


def _kind_hint(message: str, overrides) -> str:
    """``--set estimator.kind=none`` keeps the file's other ``[estimator]`` keys, which belong to
    the old kind and are now unknown: say how to replace the whole table instead."""
    for text in overrides or ():
        try:
            parts, value = parse_override(text)
        except ConfigError:
            continue
        if len(parts) == 2 and parts[1] == "kind" and re.search(rf"(^|[ :|]){re.escape(parts[0])}\.\w+: unknown key",
                                                               message):
            # first: a long list of unknown keys is cut at the end by the CLI
            return (f"--set {parts[0]}.kind changes only the kind; the file's other {parts[0]} keys are the old "
                    f"kind's: replace the table instead, e.g. --set '{parts[0]}={{kind = {json.dumps(value)}}}': ")
    return ""

"""A config dict as TOML text, read back identically by ``tomllib`` (the trial and best configs).

The venv has no TOML writer (``tomllib`` only reads), and the configs are plain: tables, numbers,
booleans, strings and lists of those.  ``None`` means "the default" in a dumped config and TOML has
no null, so ``None`` keys are left out; non-finite floats are refused (configs forbid them).
"""

from __future__ import annotations

import json
import math
import re

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def _value(v, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{where} = {v}: a config holds no NaN or infinity")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, where) for x in v if x is not None) + "]"
    raise TypeError(f"{where}: cannot write a {type(v).__name__} as TOML")


def dumps(d: dict, header: str = "") -> str:
    """TOML text of ``d`` (nested dicts become tables), with ``header`` as leading comment lines."""
    lines = [f"# {ln}".rstrip() for ln in header.splitlines()] if header else []

    def table(obj: dict, path: list):
        scalars = [(k, v) for k, v in obj.items() if v is not None and not isinstance(v, dict)]
        subs = [(k, v) for k, v in obj.items() if isinstance(v, dict)]
        if path and (scalars or not subs):
            lines.append("")
            lines.append("[" + ".".join(_key(p) for p in path) + "]")
        for k, v in scalars:
            lines.append(f"{_key(k)} = {_value(v, '.'.join(path + [k]))}")
        for k, v in subs:
            table(v, path + [k])

    table(d, [])
    return "\n".join(lines).lstrip("\n") + "\n"

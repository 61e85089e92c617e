"""Config errors people can act on: one line per problem naming the key, the value and the range.

pydantic reports locations with the union tags it inserts (``controller.fitsmc.alpha``) and one
error per member of a "scalar or per-joint list" union; :func:`format_errors` rewrites them
against the schema (``controller.alpha``), keeps the member that matches what was written and
bounds the message's length, so that a huge bad value costs bounded time and text.
"""

from __future__ import annotations

from typing import get_args, get_origin

from pydantic import BaseModel, ValidationError

from .types import ECHO_CHARS, MAX_ERRORS_SHOWN, MAX_ITEMS, MAX_JOINTS, ConfigError

def _union_members(annotation) -> list:
    """The pydantic model classes an annotation admits (through Annotated, Optional, Union)."""
    out = []
    stack = [annotation]
    while stack:
        a = stack.pop(0)
        if isinstance(a, type) and issubclass(a, BaseModel):
            out.append(a)
            continue
        stack.extend(get_args(a))
    return out


def _tag_field(members) -> str | None:
    """The discriminator shared by a union's members ("kind" or "dist"), or None."""
    for name in ("kind", "dist"):
        if members and all(name in m.model_fields for m in members):
            return name
    return None


def _tags(members, disc) -> list:
    out = []
    for m in members:
        out += list(get_args(m.model_fields[disc].annotation))
    return out


def _key(part: str) -> str:
    """A user's key as shown in a message: quoted when it holds a dot, escaped when it holds a
    character that is not printable (a line break inside a key would split the one-line error)."""
    if not part.isprintable():
        return repr(part)
    return f'"{part}"' if "." in part else part


def _walk(loc, root):
    """Clean an error location: drop the union tags pydantic inserts after a discriminated
    table (``controller.fitsmc.alpha`` -> ``controller.alpha``), quote dict keys with dots,
    and return the union (allowed tags, discriminator) found at the end of the path."""
    out = []
    cls = root
    members, disc = [], None
    i = 0
    while i < len(loc):
        part = str(loc[i])
        i += 1
        if part.startswith(("float", "list[", "constrained", "function-", "int", "str", "bool", "dict[", "none")) and cls is None:
            continue
        fields = getattr(cls, "model_fields", None) if cls is not None else None
        if fields is None or part not in fields:
            if part.startswith(("float", "list[", "constrained", "function-")):
                continue
            out.append(_key(part))
            cls, members, disc = None, [], None
            continue
        out.append(part)
        ann = fields[part].annotation
        if get_origin(ann) is dict or any(get_origin(x) is dict for x in get_args(ann)):
            # dict[str, X]: the next element is the user's key, then X
            dict_ann = ann if get_origin(ann) is dict else next(x for x in get_args(ann) if get_origin(x) is dict)
            if i < len(loc):
                key = str(loc[i])
                i += 1
                out.append(_key(key))
            ann = get_args(dict_ann)[1]
        members = _union_members(ann)
        disc = _tag_field(members) if len(members) > 1 else None
        if disc is not None and i < len(loc) and loc[i] in _tags(members, disc):
            tag = loc[i]
            i += 1
            cls = next(m for m in members if tag in get_args(m.model_fields[disc].annotation))
            members, disc = [], None
        elif len(members) == 1:
            cls = members[0]
            members, disc = ([], None)
        else:
            cls = None
    return out, members, disc


def _kinds(table: str, root) -> list:
    """The ``kind`` values a table of ``root`` (the Config model) accepts (the tags of its discriminated union)."""
    field = root.model_fields.get(table)
    if field is None:
        return []
    members = _union_members(field.annotation)
    disc = _tag_field(members)
    return _tags(members, disc) if disc else []


_BOUNDS = {"greater_than": ("greater than", "gt"), "greater_than_equal": ("greater than or equal to", "ge"),
           "less_than": ("less than", "lt"), "less_than_equal": ("less than or equal to", "le")}


def _shown(val, limit: int = ECHO_CHARS) -> str:
    """``repr(val)`` cut to ``limit`` characters with "..."; long lists and tables are summarised
    from their first items, so the cost does not grow with the value's size."""
    if isinstance(val, (list, tuple)) and len(val) > 8:
        text = "[" + ", ".join(_shown(v, 20) for v in val[:4]) + f", ... ({len(val)} items)]"
    elif isinstance(val, dict) and len(val) > 8:
        text = "{" + ", ".join(f"{_shown(k, 20)}: {_shown(v, 20)}" for k, v in list(val.items())[:4]) + f", ... ({len(val)} keys)}}"
    elif isinstance(val, str) and len(val) > limit:
        text = repr(val[:limit])
    else:
        text = repr(val)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _check_sizes(data: dict, source: str) -> None:
    """Refuse a list or table longer than :data:`MAX_ITEMS` anywhere in ``data`` before
    validation (one pass, no recursion), so a huge bad value is reported in bounded time."""
    stack = [((), data)]
    while stack:
        path, obj = stack.pop()
        if isinstance(obj, dict):
            items = obj.items()
        elif isinstance(obj, list):
            items = enumerate(obj)
        else:
            continue
        if len(obj) > MAX_ITEMS:
            key = ".".join(_shown(str(p), 40).strip("'") for p in path) or "(root)"
            what = "list" if isinstance(obj, list) else "table"
            raise ConfigError(f"{source}: {key}: a {what} of {len(obj)} items; a config holds at most {MAX_ITEMS} "
                              f"(per-joint lists at most {MAX_JOINTS}) (got {_shown(obj)})")
        for k, v in items:
            if isinstance(v, (dict, list)):
                stack.append((path + (k,), v))


def format_errors(err: ValidationError, source: str, root) -> str:
    """The one-line-per-problem message of ``err`` (raised validating ``root``, the Config model)."""
    entries = []
    for e in err.errors(include_url=False):
        loc, members, disc = _walk(list(e["loc"]), root)
        key = ".".join('""' if x == "" else x for x in loc) or "(root)"
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (not allowed)"
        if e["type"] in _BOUNDS and "ctx" in e:
            op, name = _BOUNDS[e["type"]]
            bound = e["ctx"].get(name)
            if isinstance(bound, (int, float)):
                msg = f"must be {op} {bound:g}"
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            # the discriminator is the key at fault: name it and list the implementations
            disc = disc or "kind"
            key += f".{disc}"
            allowed = ", ".join(repr(k) for k in (_tags(members, disc) if members else []))
            tag = (e.get("ctx") or {}).get("tag")
            msg = (f"must be one of {allowed}" + (f" (got {_shown(tag)})" if tag is not None else " (missing)"))
        if e["type"] == "too_long" and "ctx" in e:
            mx = e["ctx"].get("max_length")
            msg = (f"must have at most {mx} items" + (" (one per joint)" if mx == MAX_JOINTS else "")
                   + f", got {e['ctx'].get('actual_length')}")
        val = e.get("input")
        shown = "" if e["type"] in ("missing", "too_long") or isinstance(val, dict) else f" (got {_shown(val)})"
        key = key if len(key) <= 2 * ECHO_CHARS else key[:2 * ECHO_CHARS - 3] + "..."
        if e["type"] == "value_error" and (msg.startswith(key + ".") or (key == "(root)" and "." in msg.split(" ", 1)[0])):
            # validators of a table name the dotted keys themselves
            entries.append((key, e["type"], val, f"{source}: {msg}"))
            continue
        entries.append((key, e["type"], val, f"{source}: {key}: {msg}{shown}"))
    # a "scalar or per-joint list" field reports one error per union member: keep the one that
    # matches what was written (a list's error for a list, the scalar's for a scalar)
    keys_with_more = {}
    for key, typ, val, _ in entries:
        keys_with_more[key] = keys_with_more.get(key, 0) + 1
        # an error inside a list item (key.2) also counts against the list's key
        parent = key.rsplit(".", 1)[0] if "." in key and key.rsplit(".", 1)[1].isdigit() else None
        if parent is not None:
            keys_with_more[parent] = keys_with_more.get(parent, 0) + 1
    lines, seen = [], set()
    for key, typ, val, line in entries:
        if keys_with_more.get(key, 0) > 1:
            if typ == "list_type" and not isinstance(val, list):
                continue
            if typ in ("float_type", "int_type", "bool_type") and isinstance(val, list):
                continue
        if len(line) > 4 * ECHO_CHARS:
            # a validator's message that quotes a long user key or value
            line = line[:4 * ECHO_CHARS - 3] + "..."
        if line not in seen:
            seen.add(line)
            lines.append(line)
    k = MAX_ERRORS_SHOWN
    return "\n".join(lines[:k]) + (f"\n... and {len(lines) - k} more" if len(lines) > k else "")

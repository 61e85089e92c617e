"""Config fuzzing driven by the pydantic schema (helper of tests/test_fuzz.py).

Everything here is read from ``fitsmc.config.Config.model_json_schema()`` at import, so tables
and fields added later are fuzzed (and checked) without editing this file:

* :data:`TABLES` - every table path (``("controller",)``, ``("actuator", "disturbance")``,
  ``("compare", "pid")``) with the object schemas it admits (one per ``kind``/``dist``);
* :data:`LEAVES` - every scalar or list field of every table member;
* :func:`violations` - a small JSON-schema validator for the keywords pydantic emits here
  (``$ref``, ``oneOf`` + ``discriminator``, ``anyOf``, ``const``, ``enum``, ``type``,
  ``minimum``/``maximum``/``exclusive*``, ``items``, ``min/maxItems``, ``properties``,
  ``additionalProperties``, ``required``), used to check that an *accepted* config lies within
  the declared bounds;
* :func:`mutated_configs` - a hypothesis strategy: a shipped config (or ``{}``) with one to four
  mutations (a field set to a valid, boundary or hostile value; a key or table deleted; an
  unknown key added; a table replaced by a scalar; a ``kind`` changed);
* :func:`to_toml` - a TOML writer for these dicts, so a share of the cases go through the
  file loader (size check, UTF-8, ``tomllib``) too.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path

from hypothesis import strategies as st

from fitsmc.config import Config

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = Config.model_json_schema()
DEFS = SCHEMA.get("$defs", {})
# every shipped config (ur5.toml was left out once: see HOSTILE_VALUES for why test_cli_fuzz then
# failed with Hypothesis' FlakyStrategyDefinition)
BASE_FILES = sorted(p for p in (ROOT / "configs").glob("*.toml"))
BASES = {p.name: tomllib.loads(p.read_text()) for p in BASE_FILES}
BASES["{}"] = {}


# ============================================================================ schema walking
def resolve(s: dict) -> dict:
    while "$ref" in s:
        extra = {k: v for k, v in s.items() if k != "$ref"}
        s = {**DEFS[s["$ref"].rsplit("/", 1)[-1]], **extra}
    return s


def members(s: dict) -> list:
    """Object schemas a field admits, each as (schema, discriminator field, tag) or (schema, None, None)."""
    s = resolve(s)
    if s.get("type") == "object" and "properties" in s:
        return [(s, None, None)]
    out = []
    for key in ("oneOf", "anyOf"):
        for sub in s.get(key, []):
            out += members(sub)
    disc = s.get("discriminator", {}).get("propertyName")
    if disc:
        out = [(m, disc, m["properties"][disc].get("const")) for m, _, _ in out]
    return out


def is_map(s: dict) -> bool:
    s = resolve(s)
    return s.get("type") == "object" and "properties" not in s and isinstance(s.get("additionalProperties"), dict)


TABLES: dict = {}      # path -> [(member schema, disc, tag)]
MAPS: dict = {}        # path -> value schema (dict[str, X] fields)
LEAVES: list = []      # (table path, disc, tag, key, property schema)


def _walk(path, s):
    ms = members(s)
    TABLES[path] = ms
    for m, disc, tag in ms:
        for key, ps in m["properties"].items():
            if members(ps):
                _walk(path + (key,), ps)
            elif is_map(ps):
                MAPS[path + (key,)] = resolve(ps)["additionalProperties"]
            else:
                LEAVES.append((path, disc, tag, key, ps))


for _key, _ps in SCHEMA["properties"].items():
    if members(_ps):
        _walk((_key,), _ps)
    else:
        LEAVES.append(((), None, None, _key, _ps))


# ============================================================================ validation
def _type_ok(x, t) -> bool:
    if t == "number":
        return isinstance(x, (int, float)) and not isinstance(x, bool)
    if t == "integer":
        return isinstance(x, int) and not isinstance(x, bool)
    return {"string": str, "boolean": bool, "array": list, "object": dict, "null": type(None)}[t] is type(x) or (
        t == "array" and isinstance(x, (list, tuple)))


def violations(x, s: dict, where: str = "") -> list:
    """Why ``x`` is not an instance of schema ``s`` (empty list: it is)."""
    s = resolve(s)
    out = []
    if "oneOf" in s and "discriminator" in s:
        disc = s["discriminator"]["propertyName"]
        tag = x.get(disc) if isinstance(x, dict) else None
        ref = s["discriminator"]["mapping"].get(tag)
        if ref is None:
            return [f"{where}: {disc} = {tag!r} is none of {sorted(s['discriminator']['mapping'])}"]
        return violations(x, {"$ref": ref}, where)
    for key in ("anyOf", "oneOf"):
        if key in s:
            errs = [violations(x, sub, where) for sub in s[key]]
            if all(errs):
                out.append(f"{where}: matches no branch of {key} ({'; '.join(e[0] for e in errs)})")
            return out
    if "const" in s and x != s["const"]:
        out.append(f"{where}: {x!r} != const {s['const']!r}")
    if "enum" in s and x not in s["enum"]:
        out.append(f"{where}: {x!r} not in {s['enum']}")
    t = s.get("type")
    if t is not None and not _type_ok(x, t):
        return out + [f"{where}: {type(x).__name__} is not {t}"]
    if t in ("number", "integer"):
        if isinstance(x, float) and not math.isfinite(x):
            out.append(f"{where}: {x!r} is not finite")
        for kw, bad in (("minimum", lambda v, b: v < b), ("maximum", lambda v, b: v > b),
                        ("exclusiveMinimum", lambda v, b: v <= b), ("exclusiveMaximum", lambda v, b: v >= b)):
            if kw in s and bad(x, s[kw]):
                out.append(f"{where}: {x!r} violates {kw} {s[kw]}")
    if t == "array":
        if "minItems" in s and len(x) < s["minItems"]:
            out.append(f"{where}: {len(x)} items < minItems {s['minItems']}")
        if "maxItems" in s and len(x) > s["maxItems"]:
            out.append(f"{where}: {len(x)} items > maxItems {s['maxItems']}")
        for i, v in enumerate(x):
            out += violations(v, s.get("items", {}), f"{where}[{i}]")
    if t == "object":
        props = s.get("properties", {})
        for k in s.get("required", []):
            if k not in x:
                out.append(f"{where}.{k}: required")
        for k, v in x.items():
            if k in props:
                out += violations(v, props[k], f"{where}.{k}")
            elif isinstance(s.get("additionalProperties"), dict):
                out += violations(v, s["additionalProperties"], f"{where}.{k}")
            elif s.get("additionalProperties") is False:
                out.append(f"{where}.{k}: not allowed")
    return out


def nonfinite(x, where="") -> list:
    if isinstance(x, float):
        return [] if math.isfinite(x) else [where]
    if isinstance(x, dict):
        return [w for k, v in x.items() for w in nonfinite(v, f"{where}.{k}")]
    if isinstance(x, (list, tuple)):
        return [w for i, v in enumerate(x) for w in nonfinite(v, f"{where}[{i}]")]
    return []


# ============================================================================ values
HOSTILE = [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 0.0, -0.0,
           -1, -1.0, 10 ** 400, -(10 ** 400), 2 ** 63, 2 ** 64, "", "1.0", "nan", "inf", True, False, None, [], [math.nan],
           [[1.0]], {}, {"a": 1}, "\x00", "é" * 3, [1.0] * 200, "a" * 300]
#: a fresh copy of a HOSTILE value on every draw.  ``st.sampled_from(HOSTILE)`` hands out the
#: list's own objects: a mutation that made a table the shared ``{}`` and a later one that set a
#: key in that table wrote into HOSTILE itself (``{}`` became ``{"urdf": 5e-324}``), so the same
#: choices drew different data in later examples - Hypothesis' FlakyStrategyDefinition
#: ("Inconsistent data generation! ... depending on external state?").  Any base could hit it;
#: adding ur5.toml changed the derandomised sequence so that test_cli_fuzz did.
HOSTILE_VALUES = st.sampled_from(HOSTILE).map(copy.deepcopy)


def _bounds(s):
    lo = s.get("minimum", s.get("exclusiveMinimum"))
    hi = s.get("maximum", s.get("exclusiveMaximum"))
    return lo, hi


@st.composite
def number(draw, s, integer=False):
    """A value inside the bounds of a number/integer schema (edges included)."""
    lo, hi = _bounds(s)
    if integer:
        a = int(lo) if lo is not None else -10
        b = int(hi) if hi is not None else 10
        if "exclusiveMinimum" in s:
            a += 1
        if "exclusiveMaximum" in s:
            b -= 1
        return draw(st.one_of(st.sampled_from(sorted({a, b, min(a + 1, b), max(b - 1, a)})),
                              st.integers(a, min(b, a + 1000))))
    a = float(lo) if lo is not None else -1e3
    b = float(hi) if hi is not None else 1e3
    edges = []
    if "exclusiveMinimum" in s:
        a = math.nextafter(a, math.inf)
        edges += [a, 5e-324 if lo == 0 else a, 1e-300 if lo == 0 else a]
    else:
        edges.append(a)
    if "exclusiveMaximum" in s:
        b = math.nextafter(b, -math.inf)
    edges.append(b)
    mid_hi = min(b, a + 1e3) if math.isfinite(a) else b
    return draw(st.one_of(st.sampled_from(edges), st.floats(a, max(a, mid_hi), allow_nan=False, allow_infinity=False)))


@st.composite
def outside(draw, s, integer=False):
    """A value that violates a bound of a number schema, or the integer type."""
    lo, hi = _bounds(s)
    opts = []
    if "minimum" in s:
        opts += [math.nextafter(float(s["minimum"]), -math.inf), s["minimum"] - 1]
    if "exclusiveMinimum" in s:
        opts += [s["exclusiveMinimum"], float(s["exclusiveMinimum"]) - 1e-300]
    if "maximum" in s:
        opts += [math.nextafter(float(s["maximum"]), math.inf), s["maximum"] * 2 + 1]
    if "exclusiveMaximum" in s:
        opts += [s["exclusiveMaximum"], float(s["exclusiveMaximum"]) + 1.0]
    if integer:
        opts += [1.5, 4.0, "4", True]
    opts += [math.nan, math.inf, -math.inf]
    return draw(st.sampled_from(opts))


@st.composite
def value(draw, ps, n_joints, hostile_share=3):
    """A value for the leaf schema ``ps``: valid most of the time, hostile otherwise."""
    ps = resolve(ps)
    if draw(st.integers(0, 9)) < hostile_share:
        kind = draw(st.integers(0, 2))
        if kind == 0:
            return draw(HOSTILE_VALUES)
        branches = ps.get("anyOf", [ps])
        b = resolve(draw(st.sampled_from(branches)))
        if b.get("type") in ("number", "integer"):
            return draw(outside(b, b.get("type") == "integer"))
        if b.get("type") == "array":
            item = b.get("items", {})
            good = draw(number(item)) if resolve(item).get("type") in ("number", "integer") else "x"
            k = draw(st.sampled_from([0, 1, max(n_joints - 1, 0), n_joints + 1, 7]))
            return [good] * k if kind == 1 else [good] * max(n_joints - 1, 0) + [draw(HOSTILE_VALUES)]
        if "enum" in b or "const" in b:
            good = b.get("enum", [b.get("const")])[0]
            return draw(st.sampled_from([str(good).upper(), str(good) + " ", "", 1, None, [good]]))
        return draw(HOSTILE_VALUES)
    branches = [resolve(b) for b in ps.get("anyOf", [ps])]
    b = draw(st.sampled_from(branches))
    t = b.get("type")
    if "const" in b:
        return b["const"]
    if "enum" in b:
        return draw(st.sampled_from(b["enum"]))
    if t == "boolean":
        return draw(st.booleans())
    if t == "null":
        return None
    if t == "string":
        return draw(st.text(max_size=12))
    if t in ("number", "integer"):
        return draw(number(b, t == "integer"))
    if t == "array":
        item = resolve(b.get("items", {}))
        lo, hi = b.get("minItems", 0), b.get("maxItems", None)
        if "enum" in item:
            return draw(st.lists(st.sampled_from(item["enum"]), min_size=max(lo, 1), max_size=len(item["enum"]), unique=True))
        k = n_joints if item.get("type") in ("number", "integer") and hi is None else draw(st.integers(max(lo, 1), min(hi or 5, 5)))
        return [draw(number(item, item.get("type") == "integer")) for _ in range(k)]
    return draw(HOSTILE_VALUES)


# ============================================================================ mutations
def _joints(data) -> int:
    arm = data.get("arm")
    j = arm.get("joints") if isinstance(arm, dict) else None
    return j if isinstance(j, int) and not isinstance(j, bool) and 1 <= j <= 5 else 5


def _table(data, path, disc=None, tag=None, set_tag=True):
    """The dict at ``path`` in ``data`` (created or replaced when it is not a dict)."""
    d = data
    for part in path:
        if not isinstance(d.get(part), dict):
            d[part] = {}
        d = d[part]
    if disc is not None and set_tag:
        d[disc] = tag
    return d


def _paths(x, prefix=()):
    if isinstance(x, dict):
        for k, v in x.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))


UNKNOWN_KEYS = ["bogus", "sigma_0", "Alpha", "kind ", "t_final_s", "", "é", "a.b", "123"]


@st.composite
def mutation(draw, data):
    op = draw(st.sampled_from(["set"] * 10 + ["delete"] * 2 + ["unknown", "retable", "kind", "joints", "map"]))
    n = _joints(data)
    if op == "set":
        path, disc, tag, key, ps = draw(st.sampled_from(LEAVES))
        d = _table(data, path, disc, tag, set_tag=draw(st.integers(0, 9)) < 8)
        d[key] = draw(value(ps, n))
    elif op == "delete":
        paths = list(_paths(data))
        if paths:
            p = draw(st.sampled_from(paths))
            d = data
            for part in p[:-1]:
                d = d[part]
            del d[p[-1]]
    elif op == "unknown":
        paths = [()] + [p for p in _paths(data) if isinstance(_get(data, p), dict)]
        p = draw(st.sampled_from(paths))
        _get(data, p)[draw(st.sampled_from(UNKNOWN_KEYS))] = draw(st.sampled_from([1, 1.0, "x", True, [1], {}]).map(copy.deepcopy))
    elif op == "retable":
        p = draw(st.sampled_from(sorted(TABLES)))
        parent = _table(data, p[:-1]) if len(p) > 1 else data
        parent[p[-1]] = draw(HOSTILE_VALUES)
    elif op == "kind":
        p = draw(st.sampled_from([p for p, ms in sorted(TABLES.items()) if ms and ms[0][1]]))
        disc = TABLES[p][0][1]
        tags = [t for _, _, t in TABLES[p]]
        d = _table(data, p)
        choice = draw(st.sampled_from(["valid"] * 4 + ["invalid", "delete"]))
        if choice == "valid":
            d[disc] = draw(st.sampled_from(tags))
        elif choice == "invalid":
            d[disc] = draw(st.sampled_from(["", "Kalman", tags[0].upper(), 3, None, [tags[0]]]))
        else:
            d.pop(disc, None)
    elif op == "joints":
        _table(data, ("arm",))["joints"] = draw(st.integers(1, 5))
    else:   # a dict[str, X] table: montecarlo.sample, montecarlo.targets
        p = draw(st.sampled_from(sorted(MAPS)))
        d = _table(data, p)
        vs = MAPS[p]
        ms = members(vs)
        key = draw(st.sampled_from(["sim.t_final", "nominal.mass_scale", "controller.alpha", "sim.seed", "name", "x.y",
                                    "final_tool_error_mm", "itae_rad_s2", "bogus", ""]))
        if ms:
            m, disc, tag = draw(st.sampled_from(ms))
            entry = {disc: tag} if disc else {}
            for k, ps in m["properties"].items():
                if k != disc and draw(st.booleans()):
                    entry[k] = draw(value(ps, n, hostile_share=2))
            d[key] = entry
        else:
            d[key] = draw(value(vs, n))
    return op


def _get(data, path):
    d = data
    for part in path:
        d = d[part]
    return d


@st.composite
def mutated_configs(draw):
    """(base name, config dict, list of mutation ops)."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    ops = []
    for _ in range(draw(st.sampled_from([0] + [1] * 4 + [2] * 3 + [3, 4]))):
        ops.append(draw(mutation(data)))
    if draw(st.integers(0, 39)) == 0:
        data = draw(st.sampled_from([[], "config", 1, [data], None]))     # not a table at all
        ops.append("toplevel")
    return name, data, ops


# ============================================================================ TOML
def _toml_value(v) -> str | None:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        items = [_toml_value(x) for x in v]
        return None if any(i is None for i in items) else "[" + ", ".join(items) + "]"
    if isinstance(v, dict):
        items = [(json.dumps(str(k)), _toml_value(x)) for k, x in v.items()]
        return "{" + ", ".join(f"{k} = {x}" for k, x in items if x is not None) + "}"
    return None                                   # None has no TOML spelling: the key is left out


def to_toml(data: dict) -> str:
    """TOML text for a config dict (tables inline; keys quoted; None values dropped)."""
    lines = []
    for k, v in data.items():
        t = _toml_value(v)
        if t is not None:
            lines.append(f"{json.dumps(str(k))} = {t}")
    return "\n".join(lines) + "\n"

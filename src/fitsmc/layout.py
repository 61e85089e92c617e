"""Declared layouts of the flat parameter and state arrays of a block (issue 10, item 2).

A block declares each of its arrays once, as named fields::

    PARAMS = Layout("controller 'fitsmc' params", scalars=("switch", "inside_mass", "feedback"),
                    rows=("alpha", "beta", "exponent", ...), blobs=("model",))

and both sides read that one declaration: the Python class packs with
``PARAMS.pack(n, switch=..., alpha=..., model=...)`` (which checks every field and the total
size, with a one-line error naming the block), and the kernel reads ``p[PARAMS.switch]``,
``row(p, PARAMS.alpha, n)`` and ``blob(p, PARAMS.model)``.  No offset is written by hand.

How it stays numba-friendly: a layout *is* a namedtuple of integer offsets (one class per
layout, created once at import).  numba freezes a global namedtuple as a compile-time constant,
so ``PARAMS.alpha`` in a kernel costs nothing and the kernel is cached on disk as before.

Packed order: ``[scalars][blob table][rows][blobs]``.

* a **scalar** ``x`` is ``a[x]`` (its field is its offset);
* a **row** (one value per joint) is ``a[base + k n : base + (k + 1) n]``; its field is the pair
  ``(base, k)`` and :func:`row` forms the view;
* a **blob** (variable size: a packed model, network weights, scratch memory) is
  ``a[int(a[b]) : int(a[b + 1])]``: its field ``b`` points into a table of ``blobs + 1``
  offsets stored in the array itself, so the array is self-describing and :meth:`check`
  can verify it against ``n``.

The number of joints ``n`` is not stored: every block port carries it (``tau.shape[0]``,
``est.shape[1]``, ...).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ._jit import kernel

_RESERVED = frozenset({"pack", "size", "check", "view", "describe", "owner", "scalars", "rows", "blobs",
                       "count", "index"})


class _LayoutMethods:
    """Python side of a layout (mixed into each generated namedtuple class)."""

    __slots__ = ()
    owner: str = ""
    scalars: tuple = ()
    rows: tuple = ()
    blobs: tuple = ()

    # -------------------------------------------------------------------- sizes
    @property
    def _table(self) -> int:
        return len(self.scalars)

    @property
    def _rows_base(self) -> int:
        return len(self.scalars) + (len(self.blobs) + 1 if self.blobs else 0)

    def size(self, n: int, **blob_sizes) -> int:
        """Length of the packed array for ``n`` joints and the given blob sizes."""
        missing = [b for b in self.blobs if b not in blob_sizes]
        if missing:
            raise ValueError(f"{self.owner}: size needs the sizes of blobs {missing}")
        return self._rows_base + len(self.rows) * int(n) + sum(int(blob_sizes[b]) for b in self.blobs)

    # -------------------------------------------------------------------- packing
    def pack(self, n: int, *, fill=None, **values) -> np.ndarray:
        """The flat float64 array of this layout for ``n`` joints.

        Scalars take a number, rows a number (broadcast) or ``n`` numbers, blobs a 1-D array.
        ``fill`` (e.g. 0.0 for a fresh state) is used for scalars and rows not given; without
        it every field must be given.  Raises ValueError naming the block and the field.
        """
        unknown = sorted(set(values) - set(self._fields))
        if unknown:
            raise ValueError(f"{self.owner}: unknown field(s) {unknown}; the layout has {list(self._fields)}")
        n = int(n)
        parts_blobs = []
        for b in self.blobs:
            if b not in values:
                raise ValueError(f"{self.owner}: blob {b!r} is missing")
            v = np.asarray(values[b], dtype=np.float64)
            if v.ndim != 1:
                raise ValueError(f"{self.owner}: blob {b!r} must be a 1-D array, got shape {v.shape}")
            parts_blobs.append(v)
        sizes = {b: v.size for b, v in zip(self.blobs, parts_blobs)}
        out = np.zeros(self.size(n, **sizes))
        for name in self.scalars:
            v = self._given(name, values, fill)
            a = np.asarray(v, dtype=np.float64)
            if a.ndim != 0:
                raise ValueError(f"{self.owner}: scalar {name!r} must be one number, got shape {a.shape}")
            out[getattr(self, name)] = a
        for name in self.rows:
            a = np.asarray(self._given(name, values, fill), dtype=np.float64)
            if a.ndim == 0:
                a = np.full(n, float(a))
            if a.shape != (n,):
                raise ValueError(f"{self.owner}: row {name!r} must have n = {n} values, got shape {a.shape}")
            base, k = getattr(self, name)
            out[base + k * n:base + (k + 1) * n] = a
        o = self._rows_base + len(self.rows) * n
        for j, (name, v) in enumerate(zip(self.blobs, parts_blobs)):
            out[self._table + j] = o
            out[o:o + v.size] = v
            o += v.size
        if self.blobs:
            out[self._table + len(self.blobs)] = o
        self.check(out, n)
        return out

    def _given(self, name, values, fill):
        if name in values:
            return values[name]
        if fill is None:
            raise ValueError(f"{self.owner}: field {name!r} is missing")
        return fill

    def check(self, a, n: int) -> None:
        """Raise ValueError (one line, naming the block) unless ``a`` is this layout for ``n`` joints."""
        a = np.asarray(a)
        n = int(n)
        head = self._rows_base + len(self.rows) * n
        if a.ndim != 1 or a.size < head:
            raise ValueError(f"{self.owner}: packed array of shape {a.shape} is not this layout for n = {n} "
                             f"(needs at least {head} values)")
        if not self.blobs:
            if a.size != head:
                raise ValueError(f"{self.owner}: packed array has {a.size} values, the layout for n = {n} has {head}")
            return
        table = a[self._table:self._table + len(self.blobs) + 1]
        if table[0] != head or table[-1] != a.size or np.any(np.diff(table) < 0):
            raise ValueError(f"{self.owner}: packed array of {a.size} values does not match the layout for n = {n} "
                             f"(blob table {table.tolist()}, rows end at {head})")

    # -------------------------------------------------------------------- reading (Python)
    def view(self, a, name: str, n: int):
        """The field ``name`` of the packed array ``a`` (a number or a view)."""
        if name in self.scalars:
            return a[getattr(self, name)]
        if name in self.rows:
            base, k = getattr(self, name)
            return a[base + k * n:base + (k + 1) * n]
        if name in self.blobs:
            b = getattr(self, name)
            return a[int(a[b]):int(a[b + 1])]
        raise KeyError(f"{self.owner}: no field {name!r}; the layout has {list(self._fields)}")

    def describe(self, n=None, a=None) -> str:
        """The layout as text: one line per field with its slot (for ``n`` joints if given)."""
        lines = [f"{self.owner}:" + ("" if n is None else f" (n = {n})")]
        if not self._fields:
            lines.append("  (empty)")
        for name in self.scalars:
            lines.append(f"  {name:<24} scalar  [{getattr(self, name)}]")
        for name in self.rows:
            base, k = getattr(self, name)
            where = f"[{base} + {k} n : {base} + {k + 1} n]" if n is None else f"[{base + k * n}:{base + (k + 1) * n}]"
            lines.append(f"  {name:<24} row     {where}")
        for name in self.blobs:
            b = getattr(self, name)
            where = f"[a[{b}]:a[{b + 1}]]"
            if a is not None:
                where += f" = [{int(a[b])}:{int(a[b + 1])}]"
            lines.append(f"  {name:<24} blob    {where}")
        return "\n".join(lines)


def Layout(owner: str, *, scalars=(), rows=(), blobs=()):
    """Declare a packed array: named ``scalars``, per-joint ``rows`` and variable-size ``blobs``.

    ``owner`` names the block in errors, e.g. ``"controller 'fitsmc' params"``.  Returns a
    namedtuple of offsets (usable as a constant inside numba kernels) with the methods of
    :class:`_LayoutMethods`.
    """
    scalars, rows, blobs = tuple(scalars), tuple(rows), tuple(blobs)
    names = scalars + rows + blobs
    for name in names:
        if not isinstance(name, str) or not name.isidentifier() or name.startswith("_") or name in _RESERVED:
            raise ValueError(f"{owner}: field name {name!r} must be an identifier, not start with '_' and not be "
                             f"one of {sorted(_RESERVED)}")
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise ValueError(f"{owner}: field names {dup} are declared twice")
    nt = namedtuple("LayoutFields", names)
    cls = type("Layout", (_LayoutMethods, nt), {"__slots__": (), "owner": owner, "scalars": scalars,
                                                "rows": rows, "blobs": blobs})
    table = len(scalars)
    base = table + (len(blobs) + 1 if blobs else 0)
    offsets = list(range(len(scalars))) + [(base, k) for k in range(len(rows))] + [table + j for j in range(len(blobs))]
    return cls(*offsets)


# ============================================================================ kernel accessors
@kernel(inline="always")
def row(a, field, n):
    """The per-joint row ``field`` (a ``(base, k)`` pair of a layout) of ``a``: a view of n values."""
    o = field[0] + field[1] * n
    return a[o:o + n]


@kernel(inline="always")
def blob(a, field):
    """The blob ``field`` of ``a`` (its start and end are in the array's blob table): a view."""
    return a[int(a[field]):int(a[field + 1])]


@kernel(inline="always")
def part(a, i, width):
    """The ``i``-th of consecutive equal parts of ``width`` values of ``a`` (a joint's slice of a blob)."""
    return a[i * width:(i + 1) * width]

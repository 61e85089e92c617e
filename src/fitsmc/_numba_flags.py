"""numba's compile ``Flags`` compared without rebuilding their values: a quarter of the loop's JIT.

numba (0.68) keeps, per typing template, a cache of implementations keyed on the argument types
*and the compile's* ``Flags`` (``numba.core.targetconfig.TargetConfig``).  Type inference looks
that cache up for every template it tries for every call it types, and most tries fail: each
``a[i, 0]`` of an array first tries the ``getitem`` overloads of strings, typed dicts, typed
lists, char sequences and literal tuples.  ``TargetConfig.__hash__`` and ``__eq__`` rebuild
``values()``, a dict of all ~40 options read through their properties, on every lookup (the
hash once, the comparison twice).  In the simulation loop's first compile (kernel scenario,
empty cache, one process, the controller compiled before) that was 16,632 template lookups;
measured here, with numba's own methods and with these, fresh cache each run:

=====================  ==========  ==========
                        numba's     these
=====================  ==========  ==========
loop compile [s]        10.75 10.77  7.74 8.30
controller cfunc [s]     3.69  3.43  3.43 3.31
=====================  ==========  ==========

The compiled code is the same: only the cost of the comparisons changes, not their answers.
By construction:

* ``__hash__`` is ``hash(tuple(sorted(self.values())))`` in numba, and iterating a dict gives
  its keys: the hash of the sorted option *names*, a constant of the class, here computed once
  per class;
* ``values()`` reads each option from ``_values`` with the option's default, as the property
  the metaclass made for each option does;
* ``__eq__`` is ``values() == values()``, and True at once for the very same object (dict
  equality takes identical values as equal, so numba answers True there too); for two flags of
  one class only the options set in either are compared (every other one is the same default
  object in both), each as dict equality compares values.

They apply to every numba compile in the process, fitsmc's or not; the answers are numba's.
:func:`install` puts them on ``TargetConfig`` only after checking, on flag sets it builds, that
they give numba's answers; it leaves numba as it is when a check fails, when numba's class
lacks what they read, or when ``FITSMC_NUMBA_FLAGS=numba`` (any value but ``numba``, ``fitsmc``
or empty is refused with a warning that names the two, and numba's own methods are kept).  :data:`STATE` says which.
"""

from __future__ import annotations

import os
import warnings

#: ``"installed"``, ``"off"`` (``FITSMC_NUMBA_FLAGS=numba``), ``"not installed: <reason>"``, or
#: ``"not tried"`` before :func:`install` ran
STATE = "not tried"
#: numba's own methods, kept for the checks and for :func:`uninstall`
ORIGINAL: dict = {}

_HASHES: dict = {}
#: the values of ``FITSMC_NUMBA_FLAGS`` (lower case): unset or ``fitsmc`` installs, ``numba`` does not
SETTINGS = ("", "fitsmc", "numba")


def fast_values(self) -> dict:
    """``TargetConfig.values()``: every option's value, its default where it is not set."""
    vals = self._values
    return {k: vals.get(k, opt._default) for k, opt in type(self).options.items()}


def fast_hash(self) -> int:
    """``TargetConfig.__hash__``: the hash of the sorted option names, once per class."""
    cls = type(self)
    h = _HASHES.get(cls)
    if h is None:
        h = _HASHES[cls] = hash(tuple(sorted(cls.options)))
    return h


def fast_eq(self, other):
    """``TargetConfig.__eq__``: equal option values (the same object is equal to itself)."""
    from numba.core.targetconfig import TargetConfig

    if self is other:
        return True
    if isinstance(other, TargetConfig):
        if type(self) is type(other):
            # options set in neither are the same default object in both: compare the others as
            # dict equality compares values (identical, else ==)
            a, b = self._values, other._values
            opts = type(self).options
            for k in a.keys() | b.keys():
                opt = opts.get(k)
                if opt is None:             # not an option of the class: numba's own way
                    return fast_values(self) == fast_values(other)
                x = a.get(k, opt._default)
                y = b.get(k, opt._default)
                if not (x is y or x == y):
                    return False
            return True
        return fast_values(self) == fast_values(other)
    return NotImplemented


def sample_flags() -> list:
    """numba ``Flags`` to check the methods on: the default, options set to their defaults and
    to other values (those fitsmc's kernels set: nrt, no_cpython_wrapper, error_model), fastmath
    sets and copies."""
    from numba.core.compiler import Flags
    from numba.core.cpu import FastMathOptions

    out = [Flags()]
    f = Flags()
    f.nrt = True
    f.no_cpython_wrapper = True
    out.append(f)
    g = Flags()
    g.nrt = False           # set, to its default
    out.append(g)
    h = Flags(copy_from=f)
    h.fastmath = FastMathOptions({"nnan", "ninf"})
    out.append(h)
    out.append(Flags(copy_from=h))
    e = Flags()
    e.error_model = "numpy"
    e.boundscheck = True
    out.append(e)
    return out


def check(values, hash_, eq, original=None) -> str | None:
    """Why ``values``/``hash_``/``eq`` do not answer as numba's methods on :func:`sample_flags`,
    or None when they do (every pair compared, and each flag with ``None`` and an object)."""
    orig = original if original is not None else ORIGINAL
    flags = sample_flags()
    for a in flags:
        if values(a) != orig["values"](a):
            return f"values() differs for {a!r}"
        if hash_(a) != orig["__hash__"](a):
            return f"hash differs for {a!r}"
        for other in (None, object(), 1):
            if eq(a, other) is not orig["__eq__"](a, other):
                return f"== {other!r} differs for {a!r}"
        for b in flags:
            if eq(a, b) != orig["__eq__"](a, b):
                return f"== differs for {a!r} and {b!r}"
    return None


def env_choice(var: str, ours: str, stacklevel: int = 3) -> str | None:
    """What the environment variable ``var`` (one of :data:`SETTINGS`, any case) says of a numba
    speed-up of fitsmc's (``ours`` names it): None to install it, ``"off"`` for numba's own, and
    for any other value ``"not installed: ..."`` with a RuntimeWarning that names the two choices
    (a typo must not pass for either: numba's own is kept), pointing ``stacklevel`` frames up
    (3: the caller of the ``install`` that calls this)."""
    setting = os.environ.get(var, "").strip().lower()
    if setting in ("", "fitsmc"):
        return None
    if setting == "numba":
        return "off"
    warnings.warn(f"fitsmc: {var} must be 'fitsmc' ({ours}, also when unset) or 'numba' (numba's own), "
                  f"got {setting!r}; numba's own is used", RuntimeWarning, stacklevel=stacklevel)
    return f"not installed: {var}={setting!r} is neither 'fitsmc' nor 'numba'"


def reason(check_fn, *args) -> str | None:
    """``check_fn(*args)``: why not to install a speed-up (None: nothing against it); an exception
    it raises is the reason too (numba's internals moved: leave them alone)."""
    try:
        return check_fn(*args)
    except Exception as e:
        return f"{type(e).__name__}: {e}"


def swap(cls, methods: dict, original: dict) -> None:
    """Put ``methods`` (name: function) on numba's ``cls``, keeping the ones they replace in ``original``."""
    original.update({name: getattr(cls, name) for name in methods})
    for name, fn in methods.items():
        setattr(cls, name, fn)


def swap_back(cls, original: dict) -> None:
    """numba's own methods kept by :func:`swap` back on ``cls``; ``original`` is emptied."""
    for name, fn in original.items():
        setattr(cls, name, fn)
    original.clear()


def install() -> str:
    """Put the fast methods on numba's ``TargetConfig`` when they check out; returns :data:`STATE`."""
    global STATE
    refused = env_choice("FITSMC_NUMBA_FLAGS", "the fast comparison")
    if refused is not None:
        STATE = refused
        return STATE
    try:
        from numba.core.targetconfig import TargetConfig
    except ImportError as e:            # a numba without this module: nothing to speed up
        STATE = f"not installed: {e}"
        return STATE
    if ORIGINAL:
        return STATE
    if not hasattr(TargetConfig, "options") or not hasattr(TargetConfig, "values"):
        STATE = "not installed: numba's TargetConfig has no options or values"
        return STATE
    original = {"values": TargetConfig.values, "__hash__": TargetConfig.__hash__,
                "__eq__": TargetConfig.__eq__}
    why = reason(check, fast_values, fast_hash, fast_eq, original)
    if why is not None:
        STATE = f"not installed: {why}"
        return STATE
    swap(TargetConfig, {"values": fast_values, "__hash__": fast_hash, "__eq__": fast_eq}, ORIGINAL)
    STATE = "installed"
    return STATE


def uninstall() -> None:
    """numba's own methods back (tests)."""
    global STATE
    if not ORIGINAL:
        return
    from numba.core.targetconfig import TargetConfig

    swap_back(TargetConfig, ORIGINAL)
    STATE = "not tried"

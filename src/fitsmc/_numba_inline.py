"""numba's IR inlining without its two defensive copies of a callee it has just built.

Every fitsmc kernel decorated ``inline="always"`` is inlined by numba's ``InlineInlinables`` pass
through ``InlineWorker.inline_function``: it runs the untyped passes on the callee's source
(``run_untyped_passes``: a fresh ``FunctionIR`` that nothing else holds) and hands it to
``inline_ir``, which first deep-copies it block by block ("it gets mutated") and then deep-copies
that copy once more, to return an unmutated original that ``InlineInlinables`` throws away.  Each
block's deep copy starts a fresh memo, so it copies the callee's whole scope (every variable) once
per block again.  numba's maintainers took the second copy out once (numba PR 8990) and it came
back; numba-cuda has the same change under review (NVIDIA/numba-cuda PR 689, "Reduce copy
overhead in inline passes").

Measured here (kernel scenario, empty cache, one process: the six block steps for 4 joints, then
the loop; 58 ``inline_ir`` calls, 3 alternating pairs): the time inside ``inline_ir`` 0.99-1.41 s
with the copies, 0.06-0.07 s without; ``run_untyped_passes`` (nested inlining included) 1.06-1.44
s against 0.78-0.89 s.  The compiled code is the same: the loop's LLVM IR and every block's machine
code are identical text, except the bytes of the pickled function-type constants, in which numba's
per-process type numbers differ (their contents unpickle equal; ``tests/test_numba_inline.py``).

How, without copying numba's code: :func:`inline_function` is numba's method as it is (the callee's
untyped passes, then ``inline_ir``), and while ``inline_ir`` runs, a deep copy of one of the blocks
it was just given is that block itself (``ir.Block.__deepcopy__``, set for that call only; every
other block is deep-copied as Python always does).  The "unmutated original" that ``inline_ir``
returns is then the inlined IR itself; numba's only caller of ``inline_function`` ignores it.
``inline_ir`` called directly (numba's typed ``InlineOverloads`` pass, whose callee IR may be
cached) still copies.

:func:`install` sets it only when numba's ``InlineWorker`` has the methods with the parameters
this relies on and ``ir.Block`` has no ``__deepcopy__`` of its own; ``FITSMC_NUMBA_INLINE=numba``
leaves numba as it is (any value but ``numba``, ``fitsmc`` or empty is refused with a warning and
numba's own is kept).  :data:`STATE` says which.  It applies to every numba compile in the process,
fitsmc's or not.
"""

from __future__ import annotations

import copy
import inspect

from ._numba_flags import env_choice, reason, swap, swap_back

#: ``"installed"``, ``"off"`` (``FITSMC_NUMBA_INLINE=numba``), ``"not installed: <reason>"``, or
#: ``"not tried"`` before :func:`install` ran
STATE = "not tried"
#: numba's own ``InlineWorker.inline_function``, kept for :func:`uninstall`
ORIGINAL: dict = {}
#: ``id`` of every block of the callee IRs being inlined now (nested inlining adds its own)
_FRESH: set = set()


def _block_deepcopy(self, memo):
    """``ir.Block.__deepcopy__`` while :data:`_FRESH` is not empty: a fresh callee's block is
    itself; any other block is copied as ``copy.deepcopy`` copies an object without the method
    (a new instance, then its ``__dict__`` deep-copied with the same memo)."""
    if id(self) in _FRESH:
        return self
    new = type(self).__new__(type(self))
    memo[id(self)] = new
    new.__dict__.update(copy.deepcopy(self.__dict__, memo))
    return new


def inline_function(self, caller_ir, block, i, function, arg_typs=None):
    """``InlineWorker.inline_function``: inline ``function`` at statement ``i`` of ``block`` of
    ``caller_ir``, with ``inline_ir``'s copies of the callee's fresh IR left out (module docstring)."""
    from numba.core import ir

    callee_ir = self.run_untyped_passes(function)
    ids = {id(b) for b in callee_ir.blocks.values()}
    _FRESH.update(ids)
    ir.Block.__deepcopy__ = _block_deepcopy
    try:
        return self.inline_ir(caller_ir, block, i, callee_ir, function.__code__.co_freevars, arg_typs=arg_typs)
    finally:
        _FRESH.difference_update(ids)
        if not _FRESH:
            del ir.Block.__deepcopy__


#: the parameters this module calls numba's methods with
_PARAMS = {"inline_function": ["self", "caller_ir", "block", "i", "function", "arg_typs"],
           "inline_ir": ["self", "caller_ir", "block", "i", "callee_ir", "callee_freevars", "arg_typs"],
           "run_untyped_passes": ["self", "func", "enable_ssa"]}


def check(worker_cls, block_cls) -> str | None:
    """Why :func:`inline_function` cannot stand in for ``worker_cls.inline_function``, or None."""
    for name, want in _PARAMS.items():
        meth = getattr(worker_cls, name, None)
        if meth is None:
            return f"numba's InlineWorker has no {name}"
        have = list(inspect.signature(meth).parameters)
        if have != want:
            return f"numba's InlineWorker.{name} takes {have}, not {want}"
    if "__deepcopy__" in vars(block_cls):
        return "numba's ir.Block has a __deepcopy__ of its own"
    # _block_deepcopy copies any other block's __dict__, as Python does for a class without these
    for cls in block_cls.__mro__[:-1]:
        own = {"__slots__", "__getstate__", "__setstate__", "__reduce__", "__reduce_ex__", "__copy__"} & set(vars(cls))
        if own:
            return f"numba's ir.Block ({cls.__name__}) defines {sorted(own)}"
    return None


def _check_numba() -> str | None:
    from numba.core import ir
    from numba.core.inline_closurecall import InlineWorker

    return check(InlineWorker, ir.Block)


def install() -> str:
    """Put :func:`inline_function` on numba's ``InlineWorker`` when it checks out; returns :data:`STATE`."""
    global STATE
    STATE = _install()
    return STATE


def _install() -> str:
    """:func:`install`'s new :data:`STATE`."""
    refused = env_choice("FITSMC_NUMBA_INLINE", "inlining without the copies", stacklevel=4)
    if refused is not None or ORIGINAL:
        return refused if refused is not None else STATE
    why = reason(_check_numba)
    if why is not None:
        return f"not installed: {why}"
    from numba.core.inline_closurecall import InlineWorker

    swap(InlineWorker, {"inline_function": inline_function}, ORIGINAL)
    return "installed"


def uninstall() -> None:
    """numba's own method back (tests)."""
    global STATE
    if ORIGINAL:
        from numba.core.inline_closurecall import InlineWorker

        swap_back(InlineWorker, ORIGINAL)
        STATE = "not tried"

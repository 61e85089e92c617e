"""fitsmc._numba_inline: numba's IR inlining without its copies of a callee it has just built
gives the same compiled code, and copies every other block as Python does."""

import copy
import json
import os
import subprocess
import sys

import pytest

from fitsmc import _jit
from fitsmc import _numba_inline as ni

pytestmark = pytest.mark.skipif(_jit.JIT_DISABLED, reason="inlining is numba's (NUMBA_DISABLE_JIT)")

# a kernel inlining a multi-block callee twice, which inlines another (nested inlining), one with
# a closure variable; and a fitsmc block step for 2 joints (its kernel inlined into the wrapper
# of fitsmc._per_count), each compiled on an empty cache in a fresh process
_COMPILE = r"""
import json, re, sys
import numba
import numpy as np
import fitsmc._jit
from fitsmc import _numba_inline


def make(scale):
    @numba.njit(inline="always")
    def inner(a, k):
        s = 0.0
        for i in range(a.shape[0]):
            if a[i] > k:
                s += a[i] * scale
            else:
                s -= 1.0
        return s
    return inner


inner = make(2.0)


@numba.njit(inline="always")
def middle(a):
    return inner(a, 0.5) + inner(a, -0.5)


@numba.njit
def outer(a):
    t = 0.0
    for j in range(3):
        t += middle(a) * j
    return t


def norm(text):
    # numba's per-process type numbers live in the bytes of pickled constants: name them by order
    names = {}
    text = re.sub(r"pickledata\.([0-9a-f]{40})", lambda m: "PK%d" % names.setdefault(m.group(1), len(names)), text)
    return re.sub(r'(@"?\.const\.PK\d+"? = internal constant \[\d+ x i8\] )c"[^"]*"', r"\1c...", text)


from fitsmc.controller.fitsmc import FITSMC

x = np.linspace(-1.0, 1.0, 7)
value = outer(x)
cf = FITSMC.__dict__["step"].for_count(2)
print(json.dumps({"state": _numba_inline.STATE, "value": value,
                  "outer": norm(outer.inspect_llvm(outer.signatures[0])), "fitsmc": norm(cf._library.get_llvm_str()),
                  "block_deepcopy_left": "__deepcopy__" in vars(numba.core.ir.Block)}))
"""


def _compiled(tmp_path, setting):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / setting), FITSMC_NUMBA_INLINE=setting, FITSMC_JIT_PARALLEL="0")
    out = subprocess.run([sys.executable, "-c", _COMPILE], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_compiled_code_is_numbas_own(tmp_path):
    ours = _compiled(tmp_path, "fitsmc")
    numbas = _compiled(tmp_path, "numba")
    assert ours["state"] == "installed" and numbas["state"] == "off"
    assert ours["value"] == numbas["value"]
    # the same LLVM IR, text for text (pickled constants' bytes aside)
    assert ours["outer"] == numbas["outer"]
    assert ours["fitsmc"] == numbas["fitsmc"]
    # both are whole modules, and the block step's carries pickled constants, named by order
    assert len(ours["outer"]) > 10_000 and len(ours["fitsmc"]) > 10_000 and "PK0" in ours["fitsmc"]
    assert not ours["block_deepcopy_left"]


def test_it_is_installed_when_fitsmc_imports():
    assert ni.STATE == "installed"
    from numba.core.inline_closurecall import InlineWorker

    assert InlineWorker.inline_function is ni.inline_function
    assert "__deepcopy__" not in vars(__import__("numba").core.ir.Block)


def _blocks():
    from numba.core import ir

    scope = ir.Scope(None, ir.Loc("f.py", 1))
    a, b = ir.Block(scope, ir.Loc("f.py", 1)), ir.Block(scope, ir.Loc("f.py", 2))
    for blk in (a, b):
        blk.append(ir.Assign(ir.Const(1.0, blk.loc), scope.redefine("x", blk.loc), blk.loc))
        blk.append(ir.Return(scope.get("x"), blk.loc))
    return ir, a, b


def test_a_fresh_block_is_itself_and_any_other_a_deep_copy(monkeypatch):
    ir, a, b = _blocks()
    monkeypatch.setattr(ir.Block, "__deepcopy__", ni._block_deepcopy, raising=False)
    monkeypatch.setattr(ni, "_FRESH", {id(a)})
    assert copy.deepcopy(a) is a
    c = copy.deepcopy(b)
    assert c is not b and c == b and c.body[0] is not b.body[0]
    # one memo: what the block shares with itself stays shared in the copy
    assert c.body[0].target.scope is c.body[1].value.scope
    assert c.body[0].target.scope is not b.scope


def test_nothing_is_left_when_inlining_fails(monkeypatch):
    from numba.core import ir
    from numba.core.inline_closurecall import InlineWorker

    _, a, _ = _blocks()

    class Fake:
        blocks = {0: a}

    def fail(self, *args, **kw):
        assert "__deepcopy__" in vars(ir.Block) and id(a) in ni._FRESH
        raise RuntimeError("boom")

    monkeypatch.setattr(InlineWorker, "run_untyped_passes", lambda self, func: Fake())
    monkeypatch.setattr(InlineWorker, "inline_ir", fail)
    worker = InlineWorker.__new__(InlineWorker)
    with pytest.raises(RuntimeError, match="boom"):
        ni.inline_function(worker, None, None, 0, lambda: None)
    assert "__deepcopy__" not in vars(ir.Block) and not ni._FRESH


def test_check_refuses_what_it_does_not_rely_on():
    from numba.core import ir
    from numba.core.inline_closurecall import InlineWorker

    assert ni.check(InlineWorker, ir.Block) is None

    class NoMethod:
        pass

    assert "no inline_function" in ni.check(NoMethod, ir.Block)

    class OtherParams(InlineWorker):
        def inline_ir(self, caller_ir, block, i, callee_ir):
            pass

    assert "inline_ir takes" in ni.check(OtherParams, ir.Block)

    class OwnCopy(ir.Block):
        def __deepcopy__(self, memo):
            return self

    assert "__deepcopy__ of its own" in ni.check(InlineWorker, OwnCopy)

    class OwnState(ir.Block):
        def __getstate__(self):
            return {}

    assert "defines ['__getstate__']" in ni.check(InlineWorker, OwnState)


def test_the_setting_turns_it_off_and_a_typo_keeps_numbas_own(monkeypatch):
    from numba.core.inline_closurecall import InlineWorker

    try:
        ni.uninstall()
        assert InlineWorker.inline_function is not ni.inline_function and ni.STATE == "not tried"
        monkeypatch.setenv("FITSMC_NUMBA_INLINE", "numba")
        assert ni.install() == "off" and InlineWorker.inline_function is not ni.inline_function
        monkeypatch.setenv("FITSMC_NUMBA_INLINE", "fitsmcc")
        with pytest.warns(RuntimeWarning, match="FITSMC_NUMBA_INLINE must be 'fitsmc'"):
            state = ni.install()
        assert state.startswith("not installed") and InlineWorker.inline_function is not ni.inline_function
        monkeypatch.setenv("FITSMC_NUMBA_INLINE", "FitSMC ")
        assert ni.install() == "installed" and InlineWorker.inline_function is ni.inline_function
    finally:
        monkeypatch.delenv("FITSMC_NUMBA_INLINE")
        if not ni.ORIGINAL:
            ni.install()
    assert ni.STATE == "installed" and InlineWorker.inline_function is ni.inline_function

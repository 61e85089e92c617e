"""fitsmc._numba_flags: numba's Flags hash, compare and list their values as numba's own methods do."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fitsmc import _numba_flags as nf
from fitsmc._jit import JIT_DISABLED

pytestmark = pytest.mark.skipif(JIT_DISABLED, reason="installed only with the JIT")


def _flags_strategy():
    from numba.core.compiler import Flags
    from numba.core.cpu import FastMathOptions

    bools = [k for k, o in Flags.options.items() if o.type is bool]
    # each option either left unset, set to its default, or set to another value
    choice = st.dictionaries(st.sampled_from(bools), st.booleans(), max_size=len(bools))

    @st.composite
    def build(draw):
        f = Flags()
        for k, v in draw(choice).items():
            setattr(f, k, v)
        em = draw(st.sampled_from([None, "python", "numpy"]))
        if em is not None:
            f.error_model = em
        fm = draw(st.sampled_from([None, set(), {"nnan"}, {"nnan", "ninf"}, True]))
        if fm is not None:
            f.fastmath = FastMathOptions(fm)
        return f

    return build()


def test_installed_with_the_jit():
    from numba.core.targetconfig import TargetConfig

    assert nf.STATE == "installed"
    assert TargetConfig.__hash__ is nf.fast_hash and TargetConfig.__eq__ is nf.fast_eq
    assert TargetConfig.values is nf.fast_values
    assert set(nf.ORIGINAL) == {"values", "__hash__", "__eq__"}


@settings(max_examples=200, deadline=None)
@given(a=_flags_strategy(), b=_flags_strategy())
def test_the_fast_methods_give_numbas_answers(a, b):
    o = nf.ORIGINAL
    assert nf.fast_values(a) == o["values"](a)
    assert nf.fast_hash(a) == o["__hash__"](a)
    assert nf.fast_eq(a, b) == o["__eq__"](a, b) == nf.fast_eq(b, a)
    assert nf.fast_eq(a, a) is o["__eq__"](a, a) is True
    assert nf.fast_eq(a, None) is o["__eq__"](a, None) is NotImplemented
    # as dictionary keys (numba's use: template caches keyed on (types, flags))
    from numba.core.compiler import Flags

    c = Flags(copy_from=a)
    assert ({a: 1}.get(c) == 1) == o["__eq__"](a, c) is True


def test_a_wrong_method_is_refused_and_numba_left_alone():
    def no_default(self):
        return dict(self._values)

    assert "values() differs" in nf.check(no_default, nf.fast_hash, nf.fast_eq)
    assert "hash differs" in nf.check(nf.fast_values, lambda self: 0, nf.fast_eq)
    assert "differs" in nf.check(nf.fast_values, nf.fast_hash, lambda a, b: True)
    assert nf.check(nf.fast_values, nf.fast_hash, nf.fast_eq) is None


def test_uninstall_and_install_again():
    from numba.core.targetconfig import TargetConfig

    orig_hash = nf.ORIGINAL["__hash__"]
    nf.uninstall()
    try:
        assert TargetConfig.__hash__ is orig_hash and nf.STATE == "not tried"
    finally:
        assert nf.install() == "installed"
    assert TargetConfig.__hash__ is nf.fast_hash


@pytest.mark.parametrize("setting, state", [("numba", "off"), ("", "installed"), ("FitSMC", "installed"),
                                            ("off", "not")])
def test_the_environment_switch(setting, state):
    code = ("import fitsmc._jit, fitsmc._numba_flags as f; from numba.core.targetconfig import TargetConfig as T; "
            "print(f.STATE.split(':')[0].split()[0], T.__hash__ is f.fast_hash)")
    env = dict(os.environ, FITSMC_NUMBA_FLAGS=setting)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [state, str(state == "installed")]
    # a value that is neither choice is said, with the two it may be, and numba's own is kept
    assert ("FITSMC_NUMBA_FLAGS must be 'fitsmc'" in out.stderr and "'numba'" in out.stderr) == (state == "not")

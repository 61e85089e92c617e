"""No kernel raises on edge inputs, with or without the JIT, and both modes agree to 1e-12.

The table of calls lives in ``tests/kernel_edges.py`` (one case per group of kernels: velocities
0, +-1e-300, subnormal, +-1e10, the bristle state at its bound, zero and subnormal steps,
repeated sample times, zero masses, a subnormal boundary layer).  It runs here in-process with
numba, and once per test process in a subprocess with ``NUMBA_DISABLE_JIT=1`` (JIT state is
process wide).  Each case must

* raise nothing (``ZeroDivisionError`` in particular, which a float division by zero raises
  without the JIT; under it, ``error_model="numpy"`` gives inf or NaN instead, caught by the next
  point), and report no exception swallowed inside a ``cfunc`` block (numba prints those as
  "Exception ignored" and the loop carries on);
* return finite numbers, unless the case documents why NaN/inf are correct (``nonfinite``);
* give the same numbers with and without the JIT to 1e-12 relative (NaN where NaN).

``test_every_kernel_has_an_edge_case`` finds every njit dispatcher and block cfunc of the
package and fails when one is not named by a case, so a new kernel comes with its edge inputs.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

try:
    import kernel_edges as K
except ImportError:  # tests/ importable as a package
    from tests import kernel_edges as K

HERE = Path(__file__).resolve().parent

# case -> reason, for bugs in modules owned by other work (a strict xfail: it flips when fixed).
# Found and since fixed by the issue-5 owner: reference_quintic_tiny_duration (qdd divided by
# T * T, which underflows to 0 for a valid duration of 1e-300 s: ZeroDivisionError in the kernel,
# swallowed inside the loop's cfunc while the run reported status ok).
KNOWN_BUGS: dict = {}

PARAMS = [pytest.param(n, id=n, marks=[pytest.mark.xfail(strict=True, reason=KNOWN_BUGS[n])] if n in KNOWN_BUGS else [])
          for n in K.CASES]

NOJIT_SCRIPT = """
import json, sys
sys.path.insert(0, sys.argv[1])
import fitsmc._jit
import kernel_edges
out = kernel_edges.run_all()
json.dump({"jit_disabled": fitsmc._jit.JIT_DISABLED, "results": out}, sys.stdout)
"""


@pytest.fixture(scope="module")
def jitted():
    return K.run_all()


@pytest.fixture(scope="module")
def without_jit():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", NOJIT_SCRIPT, str(HERE)], capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(proc.stdout)
    assert data["jit_disabled"] is True
    return data["results"]


def _check(result, name):
    assert result["error"] is None, f"{name}: {result['error']}"
    out = np.asarray(result["out"], dtype=float)
    assert out.size > 0, name
    if K.CASES[name]["nonfinite"] is None:
        bad = np.flatnonzero(~np.isfinite(out))
        assert bad.size == 0, f"{name}: {bad.size} non-finite outputs, first at {bad[:5].tolist()}"


@pytest.mark.parametrize("name", PARAMS)
def test_kernel_edge_inputs_jitted(jitted, name):
    _check(jitted[name], name)


@pytest.mark.parametrize("name", PARAMS)
def test_kernel_edge_inputs_without_jit(without_jit, name):
    _check(without_jit[name], name)


@pytest.mark.parametrize("name", PARAMS)
def test_kernel_edge_outputs_agree_with_and_without_jit(jitted, without_jit, name):
    a, b = jitted[name], without_jit[name]
    assert a["error"] is None and b["error"] is None, (a["error"], b["error"])
    x, y = np.asarray(a["out"], dtype=float), np.asarray(b["out"], dtype=float)
    assert x.shape == y.shape
    same = (x == y) | (np.isnan(x) & np.isnan(y)) | np.isclose(x, y, rtol=1e-12, atol=0.0)
    k = np.flatnonzero(~same)
    assert k.size == 0, f"{k.size} values differ, first {x[k[:3]].tolist()} (jit) vs {y[k[:3]].tolist()} (no jit)"


def _package_kernels() -> set:
    """``module.function`` of every njit dispatcher and block cfunc defined in the package."""
    import numba

    import fitsmc
    from fitsmc._jit import LazyComponent

    found = set()
    for info in pkgutil.walk_packages(fitsmc.__path__, "fitsmc."):
        mod = importlib.import_module(info.name)
        short = info.name.rsplit(".", 1)[-1]
        for attr, obj in vars(mod).items():
            if isinstance(obj, numba.core.dispatcher.Dispatcher):
                home = obj.py_func.__module__
            elif isinstance(obj, LazyComponent):
                home = obj.fn.__module__
            else:
                continue
            if home == info.name:
                found.add(f"{short}.{attr}")
    return found


def test_every_kernel_has_an_edge_case():
    from fitsmc._jit import JIT_DISABLED

    if JIT_DISABLED:
        pytest.skip("kernels are plain functions without the JIT")
    kernels = _package_kernels()
    covered = {k for c in K.CASES.values() for k in c["covers"]}
    assert len(kernels) >= 70, sorted(kernels)
    assert not covered - kernels, f"cases name kernels that do not exist: {sorted(covered - kernels)}"
    missing = sorted(kernels - covered)
    assert not missing, f"kernels without an edge case in tests/kernel_edges.py: {missing}"


def test_edge_table_covers_the_listed_inputs():
    # the inputs the issue names are all in the table
    assert {0.0, 1e-300, -1e-300, 1e10, -1e10} <= set(K.V_EDGE)
    assert 0.0 in K.H_EDGE and 5e-324 in K.H_EDGE
    assert K.SEQ_T[0] == K.SEQ_T[1] and K.CTL_T[0] == K.CTL_T[1]          # repeated sample time
    assert math.isnan(K.V_NONFINITE[0])

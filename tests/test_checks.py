"""Tests of the shared argument checks (fitsmc.checks): each rule once, its one-line message."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from fitsmc import checks

SRC = Path(__file__).resolve().parents[1] / "src" / "fitsmc"


@pytest.mark.parametrize("call, exc, message", [
    (lambda: checks.real_array("y", "abc"), TypeError, "y must be a real numeric array, got a string 'abc'"),
    (lambda: checks.real_array("y", [1j]), TypeError, "y must be real-valued, got complex dtype complex128"),
    (lambda: checks.time_vector([0.0, 0.0]), ValueError,
     "t must be strictly increasing (t[k+1] > t[k] for all k), got t[0] = 0.0 and t[1] = 0.0"),
    (lambda: checks.time_vector([0.0]), ValueError, "t must have at least 2 samples, got 1"),
    (lambda: checks.time_vector([0.0, np.inf]), ValueError, "t must be finite, got t[1] = inf"),
    (lambda: checks.samples("e", [[1.0, np.nan]], None), ValueError, "e must be finite, got e[0, 1] = nan"),
    (lambda: checks.samples("e", [1.0, 2.0], 3), ValueError,
     "e must have as many samples (rows) as t: expected 3, got 2 (shape (2,))"),
    (lambda: checks.level("y_final", [1.0, 2.0], 3), ValueError,
     "y_final must be a scalar or have one value per channel (shape (3,)), got shape (2,)"),
    (lambda: checks.real_scalar("k", True), TypeError, "k must be a real number, got True (bool)"),
    (lambda: checks.open_fraction("settling_threshold", 1.0), ValueError,
     "settling_threshold must be in the open interval (0, 1), got 1.0"),
    (lambda: checks.fraction_pair("rise_limits", (0.9, 0.1)), ValueError,
     "rise_limits must satisfy 0 <= rise_limits[0] < rise_limits[1] <= 1, got (0.9, 0.1)"),
    (lambda: checks.fraction_pair("rise_limits", (0.1,)), ValueError,
     "rise_limits must be a pair (low, high) with 0 <= low < high <= 1, got 1 values: (0.1,)"),
    (lambda: checks.integer("n", 2.5, 1), ValueError, "n must be an integer >= 1, got 2.5"),
    (lambda: checks.integer("n", True, 0), ValueError, "n must be an integer >= 0, got True"),
    (lambda: checks.integer("--runs", 0, 1, 1_000_000), ValueError, "--runs must be an integer in [1, 1000000], got 0"),
    (lambda: checks.integer("--seed", -1, 0, 2**63 - 1, hi_text="2**63 - 1"), ValueError,
     "--seed must be an integer in [0, 2**63 - 1], got -1"),
    (lambda: checks.positive_number("dt", 0.0, "s"), ValueError, "dt must be a finite number > 0 s, got 0.0"),
    (lambda: checks.positive_number("dt", "1e-4"), ValueError, "dt must be a finite number > 0, got '1e-4'"),
    (lambda: checks.shape("q", np.zeros((2, 3)), (2, 2)), ValueError, "q must have shape (2, 2), got (2, 3)"),
])
def test_each_rule_raises_one_line_naming_argument_value_and_range(call, exc, message):
    with pytest.raises(exc) as info:
        call()
    assert str(info.value) == message
    assert "\n" not in str(info.value)


def test_valid_values_come_back_converted():
    assert checks.time_vector([0, 1, 3]).dtype == np.float64
    assert checks.level("y_final", 2, 3).tolist() == [2.0, 2.0, 2.0]
    assert checks.integer("n", np.int64(3), 1) == 3 and type(checks.integer("n", np.int64(3), 1)) is int
    assert checks.fraction_pair("rise_limits", np.array([0.1, 0.9])) == (0.1, 0.9)
    assert checks.positive_number("dt", np.float32(0.5)) == 0.5


def test_metrics_holds_no_argument_checks_of_its_own():
    """Issue 10: the ~110 lines of checks that metrics.py carried live in fitsmc.checks only."""
    for path in sorted((SRC / "metrics").glob("*.py")):
        tree = ast.parse(path.read_text())
        own = [n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)
               and (n.name.startswith("_check") or n.name == "_as_real_array")]
        raises = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Raise)]
        assert not own, f"{path.name} defines argument checks {own}; use fitsmc.checks"
        assert not raises, f"{path.name} raises at lines {raises}; argument errors come from fitsmc.checks"

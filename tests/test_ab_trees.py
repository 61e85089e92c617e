"""benchmarks/ab_trees.py, the same-process A/B of two fitsmc trees: its package renaming (every
absolute reference to the package, no other string), its order correction and its input checks.
The timing itself compiles two packages (minutes) and is not run here."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = importlib.util.spec_from_file_location("ab_trees", ROOT / "benchmarks" / "ab_trees.py")
ab = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(ab)


def test_rename_covers_imports_and_module_strings_only():
    src = ("import fitsmc\n"
           "from fitsmc.controller import FITSMC\n"
           "    from fitsmc import jit_parallel\n"
           "import fitsmcx\n"
           'MODS = ("fitsmc.reference", "fitsmc.arm")\n'
           'p = resources.files("fitsmc.arm")\n'
           'FORMAT_NAME = "fitsmc.FrictionNN"\n'
           'create_model("X", __module__="fitsmc.config")\n'
           'kind = "fitsmc"  # the controller kind\n'
           'msg = "see fitsmc.plant for the step"\n')
    out = ab.rename_package(src, "fitsmc_b").splitlines()
    assert out[0] == "import fitsmc_b as fitsmc"
    assert out[1] == "from fitsmc_b.controller import FITSMC"
    assert out[2] == "    from fitsmc_b import jit_parallel"
    assert out[3] == "import fitsmcx"
    assert out[4] == 'MODS = ("fitsmc_b.reference", "fitsmc_b.arm")'
    assert out[5] == 'p = resources.files("fitsmc_b.arm")'
    assert out[6:] == src.splitlines()[6:]


def test_every_absolute_reference_of_the_package_source_is_renamed():
    # no module of the real package keeps an absolute import of fitsmc after renaming (an import
    # left behind would load the installed fitsmc into the "B" side)
    import re

    left = []
    for f in (ROOT / "src" / "fitsmc").rglob("*.py"):
        out = ab.rename_package(f.read_text(encoding="utf-8"), "fitsmc_b")
        left += [f"{f.name}: {ln.strip()}" for ln in out.splitlines()
                 if re.match(r"\s*(from|import) fitsmc(\.|\s|$)", ln)]
    assert not left, left


def test_combine_cancels_a_constant_penalty_of_importing_second():
    # true ratio 1.03, the package imported second 8 % slower
    t, p = 1.03, 1.08
    one = lambda r: {"kernel": {"b_over_a": r, "bitwise": True, "max_dq_rad": 0.0}}  # noqa: E731
    out = ab.combine(one(t * p), one(t / p))["kernel"]
    assert out["b_over_a"] == pytest.approx(t) and out["second_import"] == pytest.approx(p)


@pytest.mark.parametrize("args, msg", [(["HEAD", "HEAD", "--pairs", "0"], "--pairs must be in 1..200"),
                                       (["HEAD", "HEAD", "--scenario", "fast"], "--scenario must name some of")])
def test_bad_flags_name_the_flag_and_the_range(args, msg):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ab_trees.py"), *args], capture_output=True, text=True)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr


def test_a_side_that_is_neither_a_tree_nor_a_revision_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="neither a directory holding src/fitsmc nor a git revision"):
        ab.prepare(str(tmp_path / "nowhere"), "fitsmc_a", tmp_path)

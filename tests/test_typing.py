"""The public API's type hints are checked (issue 13, item 4): mypy on the modules listed in
pyproject ``[tool.mypy] files`` (the kernels are followed silently: numba has no stubs)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow                        # ~10 s of mypy on a cold cache; make test runs it, test-fast not
def test_mypy_passes_on_the_public_api(tmp_path):
    pytest.importorskip("mypy")          # in the test extra
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    files = conf["files"]
    assert files and all((ROOT / f).is_file() for f in files), files
    r = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
                        "--cache-dir", str(tmp_path / "cache")], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "Success" in r.stdout


def test_py_typed_is_shipped():
    assert (ROOT / "src" / "fitsmc" / "py.typed").is_file()
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in conf["tool"]["setuptools"]["package-data"]["fitsmc"]

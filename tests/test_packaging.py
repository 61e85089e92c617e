"""Packaging (issue 13, items 3-4): constraints.txt pins every dependency and extra and the
Makefile installs with it; the package works from a copy outside the repository holding only what
a wheel ships (no repository ``configs/``, a cold numba cache: the one-time compile notice)."""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _pins() -> dict:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, ver = line.partition("==")
            assert ver, f"constraints.txt: {line!r} is not pinned with =="
            pins[re.sub(r"[-_.]+", "-", name).lower()] = Version(ver)
    return pins


def test_constraints_pin_every_dependency_and_extra_within_its_bounds():
    pins = _pins()
    reqs = list(PYPROJECT["project"]["dependencies"])
    for extra in PYPROJECT["project"]["optional-dependencies"].values():
        reqs += extra
    for text in reqs:
        req = Requirement(text)
        key = re.sub(r"[-_.]+", "-", req.name).lower()
        assert key in pins, f"{req.name} is not pinned in constraints.txt"
        assert req.specifier.contains(pins[key], prereleases=True), f"{req.name}=={pins[key]} violates {req.specifier}"


def test_the_makefile_installs_with_the_constraints():
    text = (ROOT / "Makefile").read_text()
    installs = [ln for ln in text.splitlines() if "pip install" in ln and " -e " in ln]
    assert installs and all("$(PIN)" in ln for ln in installs), installs
    assert re.search(r"^CONSTRAINTS \?= constraints\.txt$", text, re.M)
    assert "PIN    := $(if $(CONSTRAINTS),-c $(CONSTRAINTS))" in text


def _installed_copy(tmp_path: Path) -> Path:
    """``src/fitsmc`` as a wheel would ship it: the .py files and the package-data patterns."""
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["fitsmc"]
    src = ROOT / "src" / "fitsmc"
    site = tmp_path / "site"
    for p in src.rglob("*"):
        if not p.is_file() or "__pycache__" in p.parts:
            continue
        rel = p.relative_to(src).as_posix()
        if p.suffix == ".py" or any(fnmatch.fnmatch(rel, pat) for pat in patterns):
            dest = site / "fitsmc" / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, dest)
    return site


def _run(site: Path, cwd: Path, *args, timeout=900):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env.update(PYTHONPATH=str(site), MPLBACKEND="Agg", HOME=str(cwd))
    return subprocess.run([sys.executable, "-m", "fitsmc.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture
def site(tmp_path):
    return _installed_copy(tmp_path)


def test_outside_the_repository_config_list_and_info_work(site, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    r = _run(site, work, "config", "list")
    assert r.returncode == 0, r.stderr
    bundled = {p.stem for p in (ROOT / "src" / "fitsmc" / "configs").glob("*.toml")}
    assert {"paper", "ctc-step", "realistic", "ur5"} <= bundled
    assert {ln.split()[0] for ln in r.stdout.splitlines()} == bundled
    r = _run(site, work, "info", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["cache"]["loop_cached"] is False              # a fresh install: nothing compiled
    assert doc["cache"]["kernels"] == 0
    assert Path(doc["cache"]["dir"]).is_relative_to(site)
    assert [j["name"] for j in doc["arm"]["joints"]][:2] == ["waist", "shoulder"]
    assert list(work.iterdir()) == []                        # info writes nothing


@pytest.mark.slow
def test_a_fresh_install_prints_the_compile_notice_once(site, tmp_path):
    """Cold cache: one notice on stderr; the second run finds the kernels cached and is silent;
    --quiet never prints it."""
    work = tmp_path / "work"
    work.mkdir()
    assert _run(site, work, "config", "copy", "ctc-step", "c.toml").returncode == 0
    args = ["simulate", "c.toml", "--set", "sim.t_final=0.01", "--no-plots"]
    first = _run(site, work, *args, "--out", "a")
    assert first.returncode == 0, first.stderr
    assert first.stderr.count("compiling kernels (first run only") == 1
    second = _run(site, work, *args, "--out", "b")
    assert second.returncode == 0 and "compiling kernels" not in second.stderr
    info = json.loads(_run(site, work, "info", "--json").stdout)
    assert info["cache"]["loop_cached"] is True and info["cache"]["kernels"] > 0


def test_the_notice_is_silent_with_quiet_and_on_a_warm_cache(monkeypatch, capsys):
    from fitsmc import envinfo

    monkeypatch.setattr(envinfo, "cache_is_cold", lambda: True)
    assert envinfo.compile_notice(quiet=True) is False
    assert capsys.readouterr().err == ""
    assert envinfo.compile_notice() is True
    assert "compiling kernels (first run only, ~" in capsys.readouterr().err
    monkeypatch.setattr(envinfo, "cache_is_cold", lambda: False)
    assert envinfo.compile_notice() is False


def test_no_source_reads_the_repository_layout():
    """Bundled files are read through importlib.resources / the package folder, never through a
    repository path (configs/, the repo root); bench's optional NumPy twin (bench_scenarios.py) is the
    one exception and returns None outside the repository; bench_montecarlo.py names
    "configs/realistic.toml" only as a label (it reads the bundled copy)."""
    for p in (ROOT / "src" / "fitsmc").rglob("*.py"):
        text = p.read_text()
        if p.name in ("bench_scenarios.py", "bench_montecarlo.py"):
            continue
        assert "parents[2]" not in text and "parents[3]" not in text, p
        assert not re.search(r"""["']configs/""", text), p

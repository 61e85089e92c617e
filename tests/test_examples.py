"""The example in docs/examples runs (issue 13, item 1): the API as a notebook uses it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import scipy.io

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "examples" / "quickstart.py"


def test_quickstart_runs_and_writes_its_figure_and_mat_file(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, str(SCRIPT), "--t-final", "0.4", "--out", str(tmp_path / "o")],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "waist settling time, LuGre compensation" in r.stdout
    assert "ctc-step with overrides: ok" in r.stdout
    assert (tmp_path / "o" / "quickstart.png").read_bytes()[:4] == b"\x89PNG"
    mat = scipy.io.loadmat(tmp_path / "o" / "quickstart.mat")
    assert mat["q"].shape[1] == 4 and mat["time"].shape == (mat["q"].shape[0], 1)


def test_quickstart_in_process_returns_a_figure_and_html(tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import quickstart
    finally:
        sys.path.pop(0)
    from matplotlib.figure import Figure

    out = quickstart.main(["--t-final", "0.4", "--out", str(tmp_path)])
    assert isinstance(out["figure"], Figure) and "<table>" in out["html"]
    # with compensation the waist settles within the 0.4 s window (0.21 s over 5 s)
    assert out["settling_time_s"]["LuGre compensation"] < 0.3

"""`fitsmc bench --quick` as a smoke test: it runs and prints every key (speed is never asserted)."""

import json
import subprocess
import sys

import pytest

KEYS = ("kernel_steps_per_s", "numpy_ratio", "paper_run_s", "paper_converged", "jit_first_s", "cold_start_s",
        "batch_speedup", "step_latency_us", "kernel_vs_hand_fused", "machine")


@pytest.mark.slow
def test_bench_quick_json(tmp_path):
    md = tmp_path / "bench.md"
    out = subprocess.run([sys.executable, "-m", "fitsmc.cli", "bench", "--quick", "--json", "--markdown", str(md)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads(out.stdout)
    for k in KEYS:
        assert k in data, k
    assert data["kernel_steps_per_s"] > 0 and data["step_latency_us"] > 0
    assert data["details"]["batch"]["serial_equals_parallel"]
    assert md.read_text().startswith("# Benchmarks")

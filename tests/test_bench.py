"""`fitsmc bench --quick` as a smoke test: it runs and prints every key (speed is never asserted)."""

import json
import subprocess
import sys

import pytest

from fitsmc.bench_report import TARGET_SOURCE, TARGETS, _met, target_text, verdict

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
    # the paper run timed at least PAPER_REPEATS times; the fused ratio from 2 processes in quick mode
    from fitsmc.bench_scenarios import PAPER_REPEATS

    assert data["details"]["paper"]["wall_s"]["n"] >= PAPER_REPEATS == 15
    assert data["details"]["fused"]["processes"] == 2 and len(data["details"]["fused"]["ratio"]["processes"]) == 2
    text = md.read_text()
    assert text.startswith("# Benchmarks")
    # every target with the issue that set it, and "met" computed against that very target
    assert set(data["targets"]) == set(TARGETS)
    for k, t in data["targets"].items():
        assert (t["op"], t["value"], t["source"]) == (*TARGETS[k], TARGET_SOURCE[k]), k
        assert t["met"] == _met(k, data[k]), k
    paper_row = next(ln for ln in text.splitlines() if ln.startswith("| paper run after JIT"))
    assert f"| {target_text('paper_run_s', 's')} | {'yes' if _met('paper_run_s', data['paper_run_s']) else 'no'} |" in paper_row


def test_every_target_names_its_issue():
    assert set(TARGET_SOURCE) == set(TARGETS)
    assert all(src.startswith("issue") for src in TARGET_SOURCE.values())
    assert target_text("paper_run_s", "s") == "<= 0.15 s (issue 14; issue 4: <= 0.5 s)"


@pytest.mark.parametrize("key, value, met", [
    # the paper run against issue 14's 0.15 s: 0.2 s is a miss (issue 4's 0.5 s called it met)
    ("paper_run_s", 0.2, False), ("paper_run_s", 0.15, True), ("paper_run_s", 0.149, True),
    ("jit_first_s", 10.01, False), ("kernel_vs_hand_fused", 0.85, False), ("kernel_vs_hand_fused", 1.0, True),
    ("paper_run_s", None, None),
])
def test_met_compares_with_the_open_target(key, value, met):
    assert _met(key, value) is met


@pytest.mark.skipif(__import__("shutil").which("objdump") is None, reason="needs binutils' objdump")
def test_perf_profile_annotates_dumped_machine_code_with_sample_counts(tmp_path):
    # benchmarks/perf_profile.py --annotate: the samples of each instruction of a dumped function
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "perf_profile", Path(__file__).resolve().parents[1] / "benchmarks" / "perf_profile.py")
    pp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pp)
    base = 0x7F0000001000
    (tmp_path / f"{base:x}.bin").write_bytes(bytes([0x90, 0x90, 0xC3]))      # nop; nop; ret
    (tmp_path / "index.txt").write_text(f"{base:x} 3 run_loop:demo\n")
    ips = tmp_path / "ips.txt"
    ips.write_text(f"{base + 1:x}\n{base + 1:x}\n{base + 2:x}\n{base + 99:x}\n")
    lines = pp.annotate(str(ips), str(tmp_path), "run_loop").splitlines()
    assert lines[0] == "# run_loop:demo: 3 samples"
    body = [ln.split() for ln in lines if ln.strip().endswith(("nop", "ret"))]
    assert [(int(b[0]), b[-1]) for b in body] == [(0, "nop"), (2, "nop"), (1, "ret")]
    with pytest.raises(SystemExit, match="no dumped function"):
        pp.annotate(str(ips), str(tmp_path), "fused")


def test_an_unmeasured_figure_is_neither_met_nor_missed():
    # a quick run without the fused ratio (None) printed "NOT met" before
    assert [verdict(_met("kernel_vs_hand_fused", v)) for v in (None, 0.85, 1.2)] == ["n/a", "NOT met", "met"]

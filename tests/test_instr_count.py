"""benchmarks/instr_count.py: its reading of callgrind's output (name compression, relative
positions, call costs left out) and its classification of executed instructions.  The counting
itself runs valgrind for minutes and is not run here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = importlib.util.spec_from_file_location("instr_count", ROOT / "benchmarks" / "instr_count.py")
ic = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(ic)

# a callgrind file with --dump-instr=yes: JIT code (no object, named by address), a library
# function, a call whose inclusive cost must not count as the caller's, names defined in cfn=
CALLGRIND = """\
# callgrind format
version: 1
positions: instr line
events: Ir
summary: 1000

ob=(1) ???
fl=(1) ???
fn=(1) 0x0000000023ed2000
0x23ed2000 0 5
+4 0 7
cob=(2) /usr/lib/x86_64-linux-gnu/libm.so.6
cfl=(2) ???
cfn=(2) __sincos_fma
calls=3 0x7000
+2 0 300
* 0 1
ob=(2)
fl=(2)
fn=(2)
0x7000 0 100
-16 0 20
ob=(1)
fl=(1)
fn=(3) 0x1cff9000
0x1cff9000 0 40
+1 0 2
"""


def test_self_costs_per_function_and_per_address():
    per_fn, per_addr = ic.parse_callgrind(CALLGRIND.splitlines(True))
    assert per_fn[("???", "0x0000000023ed2000")] == 5 + 7 + 1          # not the call's 300
    assert per_fn[("/usr/lib/x86_64-linux-gnu/libm.so.6", "__sincos_fma")] == 120
    assert per_fn[("???", "0x1cff9000")] == 42
    assert per_addr[0x23ED2000] == 5 and per_addr[0x23ED2004] == 7
    # "+2" moved the position to the call site (its cost skipped), "*" stays there
    assert per_addr[0x23ED2006] == 1
    assert per_addr[0x7000] == 100 and per_addr[0x7000 - 16] == 20
    assert per_addr[0x1CFF9001] == 2
    assert ic.jit_instructions(per_fn) == 13 + 42


def test_a_line_only_file_and_a_reference_before_definition_is_kept_apart():
    per_fn, per_addr = ic.parse_callgrind(["positions: line\n", "events: Ir\n", "ob=(4)\n", "fn=(9)\n", "12 3\n",
                                           "+1 4\n"])
    assert per_fn[("(4)", "(9)")] == 7 and not per_addr
    assert ic.jit_instructions(per_fn) == 0


DISASSEMBLY = """\
0000000000000100 <f>:
 100:	mov    0x28(%rsp),%rax
 105:	vmovsd %xmm0,0x10(%rsp)
 10b:	vmulsd %xmm1,%xmm0,%xmm0
 10f:	mov    (%rax),%rcx
 112:	ret
"""


def test_classify_counts_mnemonics_and_the_stack_traffic():
    base, offset = 0x7F00_0000_0000, 0x100
    counts = {base + 0x0: 3, base + 0x5: 2, base + 0xB: 4, base + 0xF: 1, base + 0x12: 0}
    out = ic.classify(DISASSEMBLY, counts, base, offset)
    assert out["by_mnemonic"] == {"mov": 4, "vmovsd": 2, "vmulsd": 4}
    assert (out["stack_loads"], out["stack_stores"], out["total"]) == (3, 2, 10)


def test_main_refuses_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        ic.main(["--which", "numpy"])
    assert "--which must name some of fitsmc, fused" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ic.main(["--t-short", "1.0", "--t-long", "0.5"])
    assert "need 0 < --t-short < --t-long" in capsys.readouterr().err


def test_the_warm_up_marker_follows_the_sources(tmp_path, monkeypatch):
    import fitsmc

    pkg = tmp_path / "fitsmc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "loop.py").write_text("x = 1\n")
    monkeypatch.setattr(fitsmc, "__file__", str(pkg / "__init__.py"))
    a = ic._tree_stamp()
    assert ic._tree_stamp() == a
    (pkg / "loop.py").write_text("x = 22\n")
    assert ic._tree_stamp() != a

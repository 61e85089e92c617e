"""Modules split by reason to change (issue 10, item 4): none over 500 lines, each with a
docstring saying what it holds, no import cycle between them, and the old import paths of the
names that moved out of cli.py, bench.py, tune/__init__.py, config/__init__.py, io.py and
arm/dynamics.py still working."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from helpers import ROOT

SRC = ROOT / "src" / "fitsmc"
#: the most lines a module may have (the issue's "about 500"; aim for ~450 to leave room for hooks)
MAX_LINES = 500
#: modules allowed past it, each with its reason (a test below checks they still need it)
EXEMPT = {
    "bench_fused_kernel.py": "one hand-fused numba function on purpose (issue 14's ceiling): splitting it would undo what it measures",
}


def _modules() -> dict:
    """{dotted name: (path, is_package)} of every module under src/fitsmc."""
    out = {}
    for p in sorted(SRC.rglob("*.py")):
        parts = list(p.relative_to(SRC.parent).with_suffix("").parts)
        pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if pkg else parts)] = (p, pkg)
    return out


def oversized(limit: int = MAX_LINES, root: Path = SRC) -> list:
    """``[(lines, path relative to src/fitsmc)]`` of the modules over ``limit`` lines, largest first."""
    sizes = [(len(p.read_text(encoding="utf-8").splitlines()), p.relative_to(root).as_posix())
             for p in root.rglob("*.py")]
    return sorted((s for s in sizes if s[0] > limit), reverse=True)


def test_no_module_is_over_500_lines():
    big = [(n, p) for n, p in oversized() if p not in EXEMPT]
    assert not big, "modules over %d lines (split them by reason to change): %s" % (
        MAX_LINES, ", ".join(f"{p} ({n})" for n, p in big))


def test_every_exemption_is_still_needed():
    # an exempt module that shrank below the limit loses its exemption
    big = {p for _, p in oversized()}
    assert set(EXEMPT) <= big, f"exempt but no longer over {MAX_LINES} lines: {sorted(set(EXEMPT) - big)}"


def test_the_size_check_names_the_offenders(tmp_path):
    # the check itself: a 501-line module is listed with its count, a 500-line one is not
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "big.py").write_text("x = 1\n" * 501)
    (tmp_path / "pkg" / "ok.py").write_text("x = 1\n" * 500)
    assert oversized(root=tmp_path) == [(501, "pkg/big.py")]


def test_every_module_says_what_it_holds():
    missing = [p.relative_to(SRC).as_posix() for p, _ in _modules().values()
               if not ast.get_docstring(ast.parse(p.read_text(encoding="utf-8")))]
    assert not missing, f"modules without a docstring: {missing}"


def _import_graph() -> dict:
    """{module: modules of fitsmc it imports when it is imported} (module-level imports, also
    inside ``if``/``try`` at module level; ``if TYPE_CHECKING:`` and imports inside functions,
    which run later, excluded)."""
    mods = _modules()
    graph = {}
    for name, (path, pkg) in mods.items():
        here = name.split(".") if pkg else name.split(".")[:-1]
        found = set()

        def visit(body):
            for node in body:
                if isinstance(node, ast.ImportFrom):
                    if node.level:
                        base = here[:len(here) - (node.level - 1)] + (node.module.split(".") if node.module else [])
                    else:
                        base = (node.module or "").split(".")
                    target = ".".join(base)
                    for a in node.names:
                        sub = f"{target}.{a.name}"
                        found.add(sub if sub in mods else target)
                elif isinstance(node, ast.Import):
                    found.update(a.name for a in node.names)
                elif isinstance(node, ast.If):
                    if not (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
                        visit(node.body)
                        visit(node.orelse)
                elif isinstance(node, ast.Try):
                    visit(node.body)
                    for h in node.handlers:
                        visit(h.body)

        visit(ast.parse(path.read_text(encoding="utf-8")).body)
        graph[name] = {m for m in found if m in mods and m != name}
    return graph


def _cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_import_cycle_between_modules():
    assert _cycles(_import_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


# the names that moved to a new module in the split: still importable from where they were
MOVED = [
    ("fitsmc.cli", "fitsmc.cli_parser", ["_Parser", "_add_config_options"]),
    ("fitsmc.cli", "fitsmc.cli_common", ["UsageError", "EXIT_OK", "EXIT_RUN_FAILED", "EXIT_USAGE", "EXIT_INTERNAL",
                                         "EXIT_TERMINATED", "RESULT_FORMATS", "_RUN", "_out_dir", "_note", "_formats",
                                         "_load_config"]),
    ("fitsmc.cli", "fitsmc.cli_commands", ["cmd_simulate", "cmd_compare", "cmd_montecarlo", "cmd_tune", "cmd_study",
                                           "cmd_reproduce", "cmd_bench", "cmd_warmup", "cmd_config", "cmd_animate",
                                           "cmd_info", "warmup_modules"]),
    ("fitsmc.bench", "fitsmc.bench_scenarios", ["KERNEL_GAINS", "Q_FINAL", "kernel_scenario", "_stats", "_log",
                                                "bench_kernel", "bench_numpy", "bench_paper", "bench_batch",
                                                "bench_step", "bench_peer_section"]),
    ("fitsmc.bench", "fitsmc.bench_jit", ["bench_jit", "_FIRST_RESULT"]),
    ("fitsmc.bench", "fitsmc.bench_montecarlo", ["bench_montecarlo", "montecarlo_profile", "montecarlo_lines",
                                                 "MONTECARLO_NOTE", "_MC_PARTS", "_cpu_s"]),
    ("fitsmc.bench", "fitsmc.bench_report", ["TARGETS", "markdown_table", "peer_keys", "peer_table", "_met"]),
    ("fitsmc.tune", "fitsmc.tune.space", ["TuneError", "trial_config", "start_params", "_param_names", "_space"]),
    ("fitsmc.tune", "fitsmc.tune.objective", ["evaluate_trial", "evaluate_scenarios", "scenario_configs", "_score",
                                              "BAD_STATUSES"]),
    ("fitsmc.tune", "fitsmc.tune.storage", ["study_name", "default_storage", "SQLITE_MAGIC", "_check_storage"]),
    ("fitsmc.tune", "fitsmc.tune.runner", ["run_tune", "_run_trials", "_worker", "_sampler", "_seed_of"]),
    ("fitsmc.tune", "fitsmc.tune.outputs", ["write_outputs", "_best", "_importances"]),
    ("fitsmc.config", "fitsmc.config.files", ["FILE_KEYS", "resolve_files"]),
    ("fitsmc.config", "fitsmc.config.overrides", ["MAX_OVERRIDES", "parse_override", "apply_overrides"]),
    ("fitsmc.io", "fitsmc.readers", ["read_toml", "read_json_bounded", "load_npz_safe", "MAX_NESTING",
                                     "MAX_NPZ_BYTES", "MAX_NPZ_MEMBERS", "MAX_MANIFEST_BYTES"]),
    ("fitsmc.arm.dynamics", "fitsmc.arm.coriolis", ["coriolis_matrix", "_cross"]),
]


@pytest.mark.parametrize("old, new, names", MOVED, ids=[f"{o}<-{n}" for o, n, _ in MOVED])
def test_moved_names_keep_their_old_import_path(old, new, names):
    a, b = importlib.import_module(old), importlib.import_module(new)
    missing = [k for k in names if getattr(a, k, None) is not getattr(b, k)]
    assert not missing, f"{old} no longer gives {missing} (now in {new})"

"""Command-line interface: ``fitsmc simulate | compare | montecarlo | reproduce | bench | animate | info``.

Exit codes: 0 ok; 1 a run failed (or its outputs could not be written: a full disk); 2 bad input
(a config, a file, a flag: one line ``fitsmc: error: ...`` naming the field, the value and the
allowed range); 3 an internal error (one line naming the file the full traceback was written to).
No traceback is ever printed.

Files are written only under ``--out``, each atomically (temporary name, fsync, rename).  The
commands that write ``--out`` (simulate, compare, montecarlo, reproduce) hold a lock on it (a second
writer is refused, exit 2, naming the holder's pid) and write ``manifest.json`` last: the command,
the config's SHA-256, the fitsmc version and every file of this run with its size and SHA-256.  A
folder without a manifest holds no complete set (the old manifest is removed before anything is
written); files of an earlier run that this run did not rewrite are removed.

Every command that loads a config takes ``--set KEY=VALUE`` (validated as the file is; recorded
in the manifest) and ``--figure-format png,svg,pdf``; simulate and compare take ``--format
npz,csv,mat``.  A cold numba cache (a fresh install) prints a one-time "compiling kernels" notice
on stderr (not with ``--quiet``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_TERMINATED = 143   # 128 + SIGTERM

# the command being run by main(): _out_dir opens its output session with it
_RUN: dict = {}


class UsageError(Exception):
    """A bad command line or input file (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message otherwise)
        raise UsageError(f"{self.prog}: {message} (see '{self.prog} --help')")


def _out_dir(path: str) -> Path:
    if not str(path).strip():
        raise UsageError("--out: give a directory (an empty path would write into the current directory)")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path}: exists and is not a directory")
    if not p.exists() and "created_out" not in _RUN:
        # the folders this command creates: removed again if it is refused (exit 2) and left them empty
        top = p.absolute()
        while not top.parent.exists():
            top = top.parent
        _RUN["created_out"] = (p.absolute(), top)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the directory ({exc.strerror or exc})") from None
    from . import io

    if _RUN.get("command") and io._ACTIVE is None:
        # one writer per --out: the lock is held until main() has written the manifest
        try:
            io.OutputSession(p, command=_RUN["command"], info={"argv": _RUN.get("argv", [])}).__enter__()
        except io.OutputBusy as exc:
            raise UsageError(str(exc)) from None
        except OSError as exc:
            raise UsageError(f"--out {path}: cannot lock the directory ({exc.strerror or exc})") from None
        # a folder holds one command's outputs: replacing a Monte Carlo batch's runs.jsonl with a
        # simulate run's files would silently delete the batch
        prev = io.previous_command(p)
        if prev is not None and prev != _RUN["command"]:
            if io._ACTIVE is not None:
                io._ACTIVE.close()
            raise UsageError(f"--out {path}: holds the outputs of 'fitsmc {prev}' (see its manifest.json); "
                             f"'fitsmc {_RUN['command']}' would replace them: choose another --out")
    return p


def _note(**info) -> None:
    """Add facts (e.g. the config hash) to the manifest of the running command."""
    from . import io

    if io._ACTIVE is not None:
        io._ACTIVE.info.update(info)


def _json_dump(obj, path: Path):
    from .io import write_json_atomic
    from .simulation import to_jsonable

    write_json_atomic(path, to_jsonable(obj))


# ------------------------------------------------------------------ options shared by config commands
RESULT_FORMATS = ("npz", "csv", "mat")


def _add_config_options(p, *, formats: str | None = None, figures: bool = True) -> None:
    """``--set`` (every command that loads a config), ``--format`` (commands that write a
    result; ``formats`` is the default) and ``--figure-format``."""
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a config key (repeatable; dotted key, TOML value), e.g. --set sim.t_final=2 "
                        "--set observer.kind=red; validated as if written in the file")
    if formats is not None:
        p.add_argument("--format", default=formats, metavar="LIST",
                       help=f"result file formats, comma-separated, of {', '.join(RESULT_FORMATS)} "
                            f"(default: {formats or 'none'}); mat is for MATLAB (scipy.io.savemat)")
    if figures:
        p.add_argument("--figure-format", default="png", metavar="LIST",
                       help="figure formats, comma-separated, of png, svg, pdf (default: png)")


def _formats(text: str, flag: str = "--format") -> tuple:
    names = [x.strip().lower() for x in str(text).split(",") if x.strip()]
    for x in names:
        if x not in RESULT_FORMATS:
            raise UsageError(f"{flag}: {x!r} is not one of {', '.join(RESULT_FORMATS)} (comma-separated, e.g. npz,mat)")
    return tuple(dict.fromkeys(names))


def _figure_formats(args):
    """The ``figure_formats`` context of ``--figure-format`` (a no-op context when absent)."""
    import contextlib

    text = getattr(args, "figure_format", None)
    if text is None:
        return contextlib.nullcontext()
    from .plots import figure_formats, parse_figure_formats

    try:
        return figure_formats(parse_figure_formats(text))
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _load_config(args):
    """The config of ``args.config`` with ``--set`` applied (validated as the file is); notes the
    overrides in the manifest."""
    from . import config as C

    overrides = list(getattr(args, "overrides", None) or [])
    cfg = C.load_config(args.config, overrides=overrides)
    _RUN["overrides"] = overrides
    return cfg


def _compile_notice(args) -> None:
    from .envinfo import compile_notice

    compile_notice(quiet=getattr(args, "quiet", False))


def cmd_simulate(args) -> int:
    t0 = time.perf_counter()
    # importing the blocks compiles their kernels (or loads them from numba's cache): counted as JIT
    from .build import build
    from .compare import run_metrics

    cfg = _load_config(args)
    formats = _formats(args.format)
    figs = _figure_formats(args)
    out = _out_dir(args.out)
    _compile_notice(args)
    run = build(cfg)
    t_build = time.perf_counter() - t0
    # one control period first: compiles (or loads from numba's cache) the loop for these block
    # types, so the reported simulation time excludes JIT
    dt_c = cfg.sim.control_period or cfg.sim.dt_plant
    t1 = time.perf_counter()
    run.simulate(throw=False, t_final=dt_c, log_period=None, control_period=dt_c)
    t_jit = time.perf_counter() - t1
    res = run.simulate(throw=False, progress=not args.quiet)
    t_total = time.perf_counter() - t0
    written = [p.name for p in res.save(out, formats)]
    # the one metrics definition of every command (fitsmc.metrics.evaluate_run)
    metrics = {"status": res.status, "message": res.message, **run_metrics(res, run.arm, run.drive_torque(res))}
    metrics["wall_time_s"] = {"simulation": res.meta["wall_time_s"], "build": t_build, "jit_warmup": t_jit,
                              "total": t_total}
    metrics["meta"] = res.meta
    _json_dump(metrics, out / "metrics.json")
    _note(config_hash=res.meta.get("config_hash"), status=res.status)
    if not args.no_plots and len(res.time) > 1:
        from .plots import plot_result

        from .animate import plot_tool_path

        with figs:
            plot_result(res, out / "response.png")
            plot_tool_path(res, run.arm, out / "tool_path.png")
    steps = res.meta["plant_steps"]
    print(f"{cfg.name}: {res.status}; {steps} plant steps simulated in {res.meta['wall_time_s']:.3f} s "
          f"({steps / max(res.meta['wall_time_s'], 1e-12):,.0f} steps/s, JIT excluded); "
          f"{t_total:.2f} s including build and JIT ({t_build + t_jit:.2f} s)")
    from .plots import parse_figure_formats

    from .plots import figure_files

    figures = "" if args.no_plots or len(res.time) < 2 else ", " + ", ".join(
        figure_files(("response", "tool_path"), parse_figure_formats(args.figure_format)))
    print(f"wrote {out}/" + ", ".join(written + ["metrics.json"]) + figures)
    if not res.success:
        print(f"fitsmc: run failed: {res.message}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_animate(args) -> int:
    from .animate import cmd_animate as run

    return run(args)


def cmd_reproduce(args) -> int:
    from .paper import reproduce

    figs = _figure_formats(args)
    overrides = list(args.overrides or [])
    if overrides:
        # validated before --out is touched, exactly as the config file is
        from . import config as C
        from .paper import paper_config_path

        C.load_config(args.config or paper_config_path(), overrides=overrides)
        _RUN["overrides"] = overrides
    out = _out_dir(args.out)
    _compile_notice(args)
    with figs:
        summary = reproduce(out, config_path=args.config, quiet=args.quiet, overrides=overrides or None)
    print(summary)
    return EXIT_OK


def _controllers(text):
    if text is None:
        return None
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        raise UsageError("--controllers: give a comma-separated list, e.g. pid,smc,fitsmc")
    return names


def cmd_compare(args) -> int:
    from .compare import compare

    cfg = _load_config(args)
    names = _controllers(args.controllers)
    formats = _formats(args.format)
    figs = _figure_formats(args)
    out = _out_dir(args.out)
    engines = None if args.engines is None else [x.strip() for x in args.engines.split(",") if x.strip()]
    _compile_notice(args)
    with figs:
        res = compare(cfg, controllers=names, engines=engines, out=out, plots=not args.no_plots,
                      progress=not args.quiet, source=str(args.config))
    for nm, r in res["results"].items():      # each controller's run, as simulate writes it
        r.save(out, formats, stem=f"result_{nm}".replace("@", "_"))
    print(res["markdown"])
    from .plots import figure_files, parse_figure_formats

    written = ["compare.csv", "compare.json", "compare.md", "compare_joints.csv"]
    written += [f"result_{nm}.{x}".replace("@", "_") for nm in res["results"] for x in formats]
    if not args.no_plots:
        written += figure_files(("compare_position", "compare_error", "compare_torque"),
                                parse_figure_formats(args.figure_format))
    print(f"{len(res['records'])} runs in {res['wall_time_s']:.1f} s; wrote {out}/" + ", ".join(written))
    failed = [k for k, r in res["records"].items() if r["status"] != "ok"]
    if failed:
        print(f"fitsmc: run failed: {', '.join(failed)} (see compare.md)", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_montecarlo(args) -> int:
    from .montecarlo import Terminated, run_montecarlo

    cfg = _load_config(args)
    figs = _figure_formats(args)
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers and --scheduler exclude each other (the cluster has its own workers)")
    out = _out_dir(args.out)
    from .io import _ACTIVE, record_output

    # runs.jsonl is appended in place, not replaced: drop the old manifest once the batch is
    # known to be ours, just before its first change
    on_write = _ACTIVE.start_writing if _ACTIVE is not None else None
    _compile_notice(args)
    if args.check_step:
        from .montecarlo.stepcheck import cli_check_step

        with figs:
            return cli_check_step(args, cfg, out, on_write)
    try:
        with figs:
            s = run_montecarlo(cfg, args.runs, out, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, progress=not args.quiet, plots=not args.no_plots,
                               source=str(args.config), on_write=on_write)
    except Terminated:
        print(f"fitsmc: terminated (SIGTERM): workers stopped; finished runs are in {out}/runs.jsonl, "
              "--resume continues", file=sys.stderr)
        return EXIT_TERMINATED
    record_output(out / "runs.jsonl")     # appended record by record, fsync'd; listed in the manifest
    record_output(out / "experiment.json")
    ex = s["execution"]
    print(f"{cfg.name}: {s['recorded']} runs ({ex['computed_runs']} computed, {ex['resumed_runs']} resumed) in "
          f"{ex['wall_time_s']:.1f} s ({ex['mode']}); {len(s['failed_runs'])} failed")
    for ctl, c in s["controllers"].items():
        parts = [f"{m} <= {t['bound']:g}: " + ("n/a (does not apply)" if t["fraction"] is None else f"{t['fraction']:.1%}")
                 for m, t in c["targets"].items()]
        itae = c["metrics"]["itae_rad_s2"]
        if itae.get("n"):
            parts.append(f"ITAE p5/p50/p95 {itae['p5']:.4g}/{itae['p50']:.4g}/{itae['p95']:.4g} rad s^2")
        print(f"  {ctl}: " + "; ".join(parts))
    from .plots import figure_files, parse_figure_formats

    print(f"wrote {out}/experiment.json, runs.jsonl, summary.json, summary.md"
          + ("" if args.no_plots else ", " + ", ".join(figure_files(("mc_hist", "mc_box"),
                                                                    parse_figure_formats(args.figure_format)))))
    if s["failed_count"]:
        first = "; ".join(f"run {f['run']}: {f['message']}" for f in s["first_failures"][:3])
        print(f"fitsmc: run failed: {s['failed_count']} of {s['recorded']} runs failed (first: {first}); "
              f"see {out}/runs.jsonl", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(json_out=args.json, markdown=args.markdown, quick=args.quick, repeats=args.repeats,
                     peers=args.peers, montecarlo=args.montecarlo)


def warmup_modules() -> list:
    """The modules whose compiled components ``fitsmc warmup`` compiles: every registered
    block's module (:func:`fitsmc.blocks.registrations`), in block order, each once."""
    from .blocks import registrations

    out = []
    for reg in registrations():
        if reg.cls.__module__ not in out:
            out.append(reg.cls.__module__)
    return out


def cmd_warmup(args) -> int:
    """Compile every registered block and the simulation loop into numba's on-disk cache."""
    import importlib

    from ._jit import LazyComponent
    from .bench import kernel_scenario
    from .simulation import simulate

    t0 = time.perf_counter()
    count = 0
    for modname in warmup_modules():
        mod = importlib.import_module(modname)
        for obj in list(vars(mod).values()):
            if isinstance(obj, LazyComponent):
                obj.compile()
                count += 1
        if not args.quiet:
            print(f"warm: {modname} ({time.perf_counter() - t0:.1f} s)")
    arm, fr, kw = kernel_scenario(t_final=1e-4)
    simulate(arm, fr, **kw)              # the loop (one compiled version serves every block set)
    print(f"numba cache warm: {count} blocks and the simulation loop in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_info(args) -> int:
    """The ED-7220C preset (masses, inertias, geometry, friction, limits), the versions of
    fitsmc and its dependencies (optional ones: present or not) and numba's cache state."""
    from .envinfo import info, info_text
    from .simulation import to_jsonable

    if not math.isfinite(args.payload) or not 0 <= args.payload <= 10:
        raise UsageError(f"--payload {args.payload:g}: must be a finite mass in [0, 10] kg")
    doc = info(joints=args.joints, payload=args.payload)
    print(json.dumps(to_jsonable(doc), indent=2) if args.json else info_text(doc))
    return EXIT_OK


def _bundled_configs() -> dict:
    """{name: Traversable} of the configs shipped inside the package (``fitsmc/configs/*.toml``)."""
    from importlib import resources

    root = resources.files("fitsmc").joinpath("configs")
    return {p.name[:-5]: p for p in sorted(root.iterdir(), key=lambda p: p.name) if p.name.endswith(".toml")}


def _bundled(name: str):
    configs = _bundled_configs()
    key = name[:-5] if name.endswith(".toml") else name
    if key not in configs:
        raise UsageError(f"config {name!r}: not a bundled config; one of {', '.join(configs)} (see 'fitsmc config list')")
    return key, configs[key]


def cmd_config(args) -> int:
    """``fitsmc config list | show NAME | copy NAME FILE``: the configs shipped with the package,
    for users who installed fitsmc with pip and have no repository ``configs/`` folder."""
    from .io import read_toml

    if args.action == "list":
        for name, path in _bundled_configs().items():
            doc = read_toml(path, kind="config")
            print(f"{name:12s} {str(doc.get('description', '')).strip()}")
        return EXIT_OK
    if args.name is None:
        raise UsageError(f"config {args.action}: give a NAME (see 'fitsmc config list')")
    key, path = _bundled(args.name)
    if args.action == "show":
        sys.stdout.write(path.read_text(encoding="utf-8"))
        return EXIT_OK
    if args.file is None:
        raise UsageError("config copy: give the FILE to write, e.g. 'fitsmc config copy paper my-paper.toml'")
    dest = Path(args.file)
    if dest.exists() and not args.force:
        raise UsageError(f"config copy: {dest} exists; pass --force to replace it")
    if dest.exists() and dest.is_dir():
        raise UsageError(f"config copy: {dest} is a directory; give a file name")
    from .io import write_text_atomic

    write_text_atomic(dest, path.read_text(encoding="utf-8"))
    print(f"wrote {dest} (bundled config {key!r}); run it with 'fitsmc simulate {dest} --out DIR'")
    return EXIT_OK


def cmd_tune(args) -> int:
    from .tune.cli import run
    return run(args, _out_dir, _note, UsageError)


def cmd_study(args) -> int:
    from .study import run_study

    cfg = _load_config(args)
    out = _out_dir(args.out)
    s = run_study(cfg, out, runs=args.runs, workers=args.workers, progress=not args.quiet)
    print(f"wrote {s['report']} (+ sweep.csv, sweep.json, sweep.png, study.json, montecarlo/)")
    return EXIT_OK


def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fitsmc", description=(
        "FIT-SMC lab: simulate n-DoF arms with LuGre friction under sliding-mode control with "
        "robust exact differentiators and neural friction estimators (Ali et al., IEEE Access 2021)."),
        epilog="Run 'fitsmc COMMAND --help' for a command's options.")
    from . import __version__

    p.add_argument("--version", action="version", version=f"fitsmc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("simulate", help="simulate one TOML config",
                       description="Simulate the closed loop described by a TOML config; write result.npz, "
                                   "result.csv, metrics.json, response.png and tool_path.png into --out.")
    s.add_argument("config", help="TOML config file (see configs/)")
    s.add_argument("--out", required=True, help="output directory (created if missing)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--no-plots", action="store_true", help="skip the figure")
    _add_config_options(s, formats="npz,csv")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("compare", help="run every controller on one scenario and tabulate the metrics",
                       description="Run the controllers (pid, ctc, smc, fitsmc, fitsmc_nocomp, fitsmc_ideal) on the "
                                   "scenario of a TOML config with the same sensors, limits and plant; write "
                                   "compare.csv, compare.json, compare.md, compare_joints.csv and overlaid plots "
                                   "into --out.  Gains: [compare.<kind>] tables, else [controller], else defaults.")
    c.add_argument("config", help="TOML config file (e.g. configs/realistic.toml)")
    c.add_argument("--controllers", default=None,
                   help="comma-separated subset, e.g. pid,smc,fitsmc (default: compare.controllers, i.e. all)")
    c.add_argument("--engines", default=None,
                   help="comma-separated plant engines, e.g. fitsmc,mujoco: every controller on each, rows "
                        "labelled controller@engine (default: the config's plant.engine)")
    c.add_argument("--out", default="results/compare", help="output directory (default: results/compare)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--no-plots", action="store_true", help="skip the figures")
    _add_config_options(c, formats="")
    c.set_defaults(func=cmd_compare)

    m = sub.add_parser("montecarlo", help="sample parameters and noise, run N times, summarise",
                       description="Monte Carlo over the distributions of [montecarlo.sample]: run i is seeded by "
                                   "(seed, i), each finished run is appended to --out/runs.jsonl (fsync'd), "
                                   "--resume computes only the missing runs of the same experiment (experiment.json: config, "
                                   "seed, input-file hashes, versions); writes summary.json, summary.md, "
                                   "mc_hist.png and mc_box.png.  Gains are sampled per controller kind "
                                   "(\"compare.fitsmc.alpha\").  Exit 1 when a run failed.")
    m.add_argument("config", help="TOML config file with a [montecarlo] table (e.g. configs/realistic.toml)")
    m.add_argument("--runs", type=int, required=True, help="number of runs N (runs 0..N-1)")
    m.add_argument("--seed", type=int, default=None, help="base seed (default: montecarlo.seed)")
    m.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the CPU count; 1 runs in this process)")
    m.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster, e.g. tcp://127.0.0.1:8786")
    m.add_argument("--resume", action="store_true", help="continue an interrupted batch in --out")
    m.add_argument("--out", default="results/montecarlo", help="output directory (default: results/montecarlo)")
    m.add_argument("--quiet", action="store_true", help="no progress bar")
    m.add_argument("--no-plots", action="store_true", help="skip the figures")
    m.add_argument("--check-step", action="store_true",
                   help="plant-step check: the batch at sim.dt_plant, /2 and /4 (in --out/dt_<step>, resumed), "
                        "medians, p95 and target fractions compared with bootstrap intervals; exit 1 when it fails")
    _add_config_options(m)
    m.set_defaults(func=cmd_montecarlo)

    t = sub.add_parser("tune", help="tune a controller's gains with Optuna on a config's scenario",
                       description="Optuna study over [tune.space.<kind>] of the config; SQLite storage in --out "
                                   "(or --storage URL), --resume continues it; writes trials/, trials.csv, trials.json, "
                                   "best.toml, best.json, history.png, importances.png (pareto.png).  See docs/tuning.md.")
    t.add_argument("config", help="TOML config file with a [tune] table (e.g. configs/realistic.toml)")
    t.add_argument("--controller", required=True, help="controller variant to tune (pid, ctc, smc, fitsmc, ...)")
    t.add_argument("--trials", type=int, required=True, help="finished trials the study must hold (budget)")
    t.add_argument("--out", required=True, help="output directory (holds study.db by default)")
    t.add_argument("--storage", default=None, help="Optuna RDB URL, e.g. postgresql://user@host/db (default: sqlite in --out)")
    t.add_argument("--resume", action="store_true", help="continue the study in --out / --storage")
    t.add_argument("--workers", type=int, default=1, help="worker processes (default 1: deterministic)")
    t.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_options(t, figures=False)
    t.set_defaults(func=cmd_tune)

    y = sub.add_parser("study", help="Monte Carlo of the tuned controllers + a sensing sweep, as report.md",
                       description="Issue 12's study: montecarlo/ (the config's [montecarlo] batch) and a sensing sweep "
                                   "(encoder resolution x noise x delay, RED vs differences vs true velocity); writes "
                                   "report.md, sweep.csv, sweep.json, sweep.png, study.json into --out.")
    y.add_argument("config", help="TOML config (e.g. configs/realistic.toml)")
    y.add_argument("--out", required=True, help="output directory")
    y.add_argument("--runs", type=int, default=40, help="Monte Carlo runs (0: sweep only; default 40)")
    y.add_argument("--workers", type=int, default=None, help="Monte Carlo worker processes")
    y.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_options(y, figures=False)
    y.set_defaults(func=cmd_study)

    r = sub.add_parser("reproduce", help="reproduce the paper's Tables 3-4 and Figs. 4-10",
                       description="Run the paper's experiment (configs/paper.toml): FIT-SMC + RED + FFNN on the "
                                   "ED-7220C, with and without RED; write metrics.json, table3.csv, table4.csv, "
                                   "report.md and fig04..fig10 PNGs into --out.")
    r.add_argument("--out", default="results/paper", help="output directory (default: results/paper)")
    r.add_argument("--config", default=None, help="override the paper config (default: the bundled configs/paper.toml)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    _add_config_options(r)
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="measure fitsmc's speed (against NumPy, Pinocchio, MuJoCo, solve_ivp with --peers)",
                       description="Benchmark the simulation kernel, the NumPy reference loop, the paper run, JIT and "
                                   "cold-start times, batch scaling and the deployment step latency (median of >= 5 runs "
                                   "after a warm-up, with min and max).")
    b.add_argument("--json", action="store_true", help="print one JSON object with every figure and the machine")
    b.add_argument("--markdown", metavar="FILE", default=None, help="write the Markdown table (docs/benchmarks.md)")
    b.add_argument("--quick", action="store_true", help="short horizons and few repeats (smoke test)")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (default 5, at least 1)")
    b.add_argument("--peers", action="store_true", help="also step the kernel scenario with NumPy, Pinocchio, MuJoCo and "
                                                        "solve_ivp and report fitsmc / peer (peer_ratios in --json)")
    b.add_argument("--montecarlo", action="store_true", help="also time fitsmc montecarlo on configs/realistic.toml "
                                                             "(200 and 1,000 runs; --quick: 8 and 16)")
    b.set_defaults(func=cmd_bench)

    w = sub.add_parser("warmup", help="compile the kernels of the bundled configs into numba's cache",
                       description="Compile every kernel the bundled configs use into numba's on-disk cache, so "
                                   "the first real run does not pay the JIT (make install runs it).")
    w.add_argument("--quiet", action="store_true", help="only the summary line")
    w.set_defaults(func=cmd_warmup)

    g = sub.add_parser("config", help="list, show or copy the configs bundled with fitsmc",
                       description="The configs shipped inside the package (paper, ctc-step, realistic): "
                                   "'fitsmc config list', 'fitsmc config show NAME', 'fitsmc config copy NAME FILE'.")
    g.add_argument("action", choices=["list", "show", "copy"], help="what to do")
    g.add_argument("name", nargs="?", default=None, help="bundled config name (see 'fitsmc config list')")
    g.add_argument("file", nargs="?", default=None, help="for copy: the file to write")
    g.add_argument("--force", action="store_true", help="for copy: replace an existing FILE")
    g.set_defaults(func=cmd_config)

    a = sub.add_parser("animate", help="draw a saved run's arm moving into a GIF or MP4",
                       description="Animate result.npz of 'fitsmc simulate' (or its folder): the arm as a 3-D stick "
                                   "figure, the reference pose as a ghost, the tool path and the time.  MP4 needs "
                                   "the [video] extra (imageio-ffmpeg).")
    a.add_argument("result", help="result.npz of 'fitsmc simulate', or the folder holding it")
    a.add_argument("--out", required=True, help="output file: .gif or .mp4")
    a.add_argument("--fps", type=float, default=25.0, help="video frames per second (default 25)")
    a.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second (default 1)")
    a.add_argument("--dpi", type=float, default=80.0, help="resolution of the 6.4 x 4.8 in figure (default 80)")
    a.add_argument("--renderer", choices=["matplotlib", "mujoco"], default="matplotlib",
                   help="matplotlib stick figure (default) or MuJoCo's offscreen renderer (headless via EGL)")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=cmd_animate)

    i = sub.add_parser("info", help="show the ED-7220C preset, the versions and numba's cache",
                       description="The ED-7220C preset (per joint mass, inertia, DH geometry, armature, limits; "
                                   "LuGre friction), the versions of fitsmc and its dependencies (optional packages: "
                                   "present or not) and numba's cache (folder, compiled kernels, warm or cold).")
    i.add_argument("--joints", type=int, default=5, choices=[4, 5])
    i.add_argument("--payload", type=float, default=1.0, help="payload mass [kg] (default 1)")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=cmd_info)
    return p


def main(argv=None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = make_parser()
    code = EXIT_INTERNAL
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            cmds = ", ".join(sorted(parser._subparsers._group_actions[0].choices))  # type: ignore[union-attr,arg-type]
            raise UsageError(f"a COMMAND is required, one of {cmds} (see 'fitsmc --help')")
        _RUN.clear()
        _RUN.update(command=args.command, argv=list(sys.argv[1:] if argv is None else argv),
                    config=getattr(args, "config", None))
        code = args.func(args)
    except KeyboardInterrupt:
        code = _interrupted()
    except Exception as exc:
        code = _interrupted() if _after_interrupt(exc) else _classify(exc)
    finally:
        code = _finish_outputs(code)
        if code == EXIT_USAGE:
            _remove_created_out(_RUN.get("created_out"))
        _RUN.clear()
    return code


def _classify(exc: Exception) -> int:
    """The exit code (and the one line) of an exception that reached :func:`main`."""
    if isinstance(exc, UsageError):
        return _error(str(exc), EXIT_USAGE)
    if isinstance(exc, (ValueError, TypeError)):
        # config/file/argument validation errors from the API carry a one-line message
        return _error(str(exc), EXIT_USAGE)
    if isinstance(exc, OSError):
        from .io import OutputError

        if isinstance(exc, OutputError):     # a full disk while writing: the run's outputs are incomplete
            _RUN["incomplete"] = True
            return _error(exc.strerror or str(exc), EXIT_RUN_FAILED)
        # a file that cannot be read or written (permissions, a path through a file)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _error(f"{where}{exc.strerror or exc}", EXIT_USAGE)
    return _internal(exc)               # a bug: one line, the traceback goes to a file


def _after_interrupt(exc: BaseException) -> bool:
    """Was ``exc`` raised while a Ctrl-C was being handled?  A SIGINT inside numba's compiler
    surfaces as whatever the half-finished compilation raises next (seen in CI: a TypeError from
    numba's dispatcher, reported as a usage error); its context chain still holds the
    KeyboardInterrupt."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _interrupted() -> int:
    print("fitsmc: interrupted", file=sys.stderr)
    return 130


def _remove_created_out(created) -> None:
    """A command refused with exit 2 after it created ``--out`` (a bad ``--engines``, a missing
    optional package found while building) leaves no empty folders behind: each folder it
    created, from ``--out`` up, is removed while it is empty (a folder holding anything stays)."""
    if not created:
        return
    p, top = created
    while True:
        try:
            p.rmdir()               # only an empty folder
        except OSError:
            return
        if p == top:
            return
        p = p.parent


def _error(msg: str, code: int) -> int:
    msg = " | ".join(str(msg).splitlines())
    if len(msg) > 2000:
        msg = msg[:2000] + f"... ({len(msg)} chars)"
    print(f"fitsmc: error: {msg}", file=sys.stderr)
    return code


def _internal(exc: BaseException) -> int:
    """Exit 3: one line naming the exception and the file holding the full traceback."""
    import tempfile
    import traceback

    text = "".join(traceback.format_exception(exc))
    where = "(the traceback could not be written)"
    try:
        fd, trace = tempfile.mkstemp(prefix="fitsmc-trace-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"fitsmc {' '.join(_RUN.get('argv', []))}\n{text}")
        where = f"full traceback in {trace}"
    except Exception:                   # a full temp dir must not turn this into a traceback
        pass
    msg = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
    print(f"fitsmc: internal error: {msg}; {where} (please report it)", file=sys.stderr)
    return EXIT_INTERNAL


def _finish_outputs(code: int) -> int:
    """Write the manifest (last) if the command ran to its end (exit 0 or 1); release the lock."""
    from . import io

    session = io._ACTIVE
    if session is None:
        return code
    try:
        if code in (EXIT_OK, EXIT_RUN_FAILED) and not _RUN.get("incomplete"):
            info: dict = {"exit_code": code}
            if _RUN.get("overrides"):
                info["overrides"] = list(_RUN["overrides"])
            cfg = _RUN.get("config")
            if cfg is None and _RUN.get("command") == "reproduce":
                from .paper import paper_config_path

                cfg = paper_config_path()
            if cfg is not None and Path(str(cfg)).is_file():
                cfg = Path(str(cfg))
                info["config"] = {"path": str(cfg.resolve()), "sha256": io.sha256_file(cfg)}
            session.commit(**info)
    except OSError as exc:
        code = _error(f"cannot write {session.out / io.MANIFEST_NAME}: {exc.strerror or exc}; "
                      "the outputs are not a complete set", EXIT_RUN_FAILED)
    finally:
        session.close()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

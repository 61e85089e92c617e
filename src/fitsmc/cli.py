"""Command-line interface: ``fitsmc simulate | compare | montecarlo | reproduce | bench | info``.

Every input error (a config, a file, a flag) prints one line ``fitsmc: error: ...`` naming the
field, the value and the allowed range, and exits with code 2; no traceback.  Files are written
only under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_USAGE = 2
EXIT_TERMINATED = 143   # 128 + SIGTERM


class UsageError(Exception):
    """A bad command line or input file (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message otherwise)
        raise UsageError(f"{self.prog}: {message} (see '{self.prog} --help')")


def _out_dir(path: str) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the directory ({exc.strerror or exc})") from None
    return p


def _json_dump(obj, path: Path):
    from .simulation import to_jsonable

    path.write_text(json.dumps(to_jsonable(obj), indent=2, allow_nan=False) + "\n")


def cmd_simulate(args) -> int:
    t0 = time.perf_counter()
    # importing the blocks compiles their kernels (or loads them from numba's cache): counted as JIT
    from . import config as C
    from .build import build
    from .metrics import performance_table

    cfg = C.load_config(args.config)
    out = _out_dir(args.out)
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
    res.save_npz(out / "result.npz")
    res.save_csv(out / "result.csv")
    metrics = {"status": res.status, "message": res.message, "joints": {}}
    if len(res.time) > 1:
        perf = performance_table(res.time, res.q, res.q_ref[-1], res.tau, y_initial=res.q[0],
                                 joint_names=list(res.joint_names))
        metrics["joints"] = perf
    metrics["wall_time_s"] = {"simulation": res.meta["wall_time_s"], "build": t_build, "jit_warmup": t_jit,
                              "total": t_total}
    metrics["meta"] = res.meta
    _json_dump(metrics, out / "metrics.json")
    if not args.no_plots and len(res.time) > 1:
        from .plots import plot_result

        plot_result(res, out / "response.png")
    steps = res.meta["plant_steps"]
    print(f"{cfg.name}: {res.status}; {steps} plant steps simulated in {res.meta['wall_time_s']:.3f} s "
          f"({steps / max(res.meta['wall_time_s'], 1e-12):,.0f} steps/s, JIT excluded); "
          f"{t_total:.2f} s including build and JIT ({t_build + t_jit:.2f} s)")
    print(f"wrote {out}/result.npz, result.csv, metrics.json" + ("" if args.no_plots else ", response.png"))
    if not res.success:
        print(f"fitsmc: run failed: {res.message}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from .paper import reproduce

    out = _out_dir(args.out)
    summary = reproduce(out, config_path=args.config, quiet=args.quiet)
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
    from . import config as C
    from .compare import compare

    cfg = C.load_config(args.config)
    names = _controllers(args.controllers)
    out = _out_dir(args.out)
    res = compare(cfg, controllers=names, out=out, plots=not args.no_plots, progress=not args.quiet,
                  source=str(args.config))
    print(res["markdown"])
    print(f"{len(res['records'])} controllers in {res['wall_time_s']:.1f} s; wrote {out}/compare.csv, compare.json, "
          "compare.md, compare_joints.csv" + ("" if args.no_plots else ", compare_position.png, compare_error.png, "
                                               "compare_torque.png"))
    failed = [k for k, r in res["records"].items() if r["status"] != "ok"]
    if failed:
        print(f"fitsmc: run failed: {', '.join(failed)} (see compare.md)", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_montecarlo(args) -> int:
    from . import config as C
    from .montecarlo import Terminated, run_montecarlo

    cfg = C.load_config(args.config)
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers and --scheduler exclude each other (the cluster has its own workers)")
    out = _out_dir(args.out)
    try:
        s = run_montecarlo(cfg, args.runs, out, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, progress=not args.quiet, plots=not args.no_plots,
                           source=str(args.config))
    except Terminated:
        print(f"fitsmc: terminated (SIGTERM): workers stopped; finished runs are in {out}/runs.jsonl, "
              "--resume continues", file=sys.stderr)
        return EXIT_TERMINATED
    ex = s["execution"]
    print(f"{cfg.name}: {s['recorded']} runs ({ex['computed_runs']} computed, {ex['resumed_runs']} resumed) in "
          f"{ex['wall_time_s']:.1f} s ({ex['mode']}); {len(s['failed_runs'])} failed")
    for ctl, c in s["controllers"].items():
        parts = [f"{m} <= {t['bound']:g}: {t['fraction']:.1%}" for m, t in c["targets"].items()]
        itae = c["metrics"]["itae"]
        if itae.get("n"):
            parts.append(f"ITAE p5/p50/p95 {itae['p5']:.4g}/{itae['p50']:.4g}/{itae['p95']:.4g} rad s^2")
        print(f"  {ctl}: " + "; ".join(parts))
    print(f"wrote {out}/experiment.json, runs.jsonl, summary.json, summary.md"
          + ("" if args.no_plots else ", mc_hist.png, mc_box.png"))
    if s["failed_count"]:
        first = "; ".join(f"run {f['run']}: {f['message']}" for f in s["first_failures"][:3])
        print(f"fitsmc: run failed: {s['failed_count']} of {s['recorded']} runs failed (first: {first}); "
              f"see {out}/runs.jsonl", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(json_out=args.json, markdown=args.markdown, quick=args.quick, repeats=args.repeats)


def cmd_warmup(args) -> int:
    """Compile every block and the simulation loop into numba's on-disk cache."""
    import importlib

    from ._jit import LazyComponent
    from .bench import kernel_scenario
    from .simulation import simulate

    t0 = time.perf_counter()
    count = 0
    for modname in ("reference", "sensors", "observer", "estimator.compensation", "controller.ctc",
                    "controller.fitsmc", "controller.pid", "controller.smc"):
        mod = importlib.import_module(f"fitsmc.{modname}")
        for obj in list(vars(mod).values()):
            if isinstance(obj, LazyComponent):
                obj.compile()
                count += 1
        if not args.quiet:
            print(f"warm: fitsmc.{modname} ({time.perf_counter() - t0:.1f} s)")
    arm, fr, kw = kernel_scenario(t_final=1e-4)
    simulate(arm, fr, **kw)              # the loop (one compiled version serves every block set)
    print(f"numba cache warm: {count} blocks and the simulation loop in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_info(args) -> int:
    import fitsmc

    from .simulation import environment_meta

    arm = fitsmc.ed7220c(joints=args.joints, payload=args.payload)
    print(repr(arm))
    for name, (lo, hi) in zip(arm.joint_names, arm.limits):
        print(f"  {name:12s} limits [{lo * 57.29577951308232:7.1f}, {hi * 57.29577951308232:7.1f}] deg")
    print(json.dumps(environment_meta()))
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
                                   "result.csv, metrics.json and response.png into --out.")
    s.add_argument("config", help="TOML config file (see configs/)")
    s.add_argument("--out", required=True, help="output directory (created if missing)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG figure")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("compare", help="run every controller on one scenario and tabulate the metrics",
                       description="Run the controllers (pid, ctc, smc, fitsmc, fitsmc_nocomp, fitsmc_ideal) on the "
                                   "scenario of a TOML config with the same sensors, limits and plant; write "
                                   "compare.csv, compare.json, compare.md, compare_joints.csv and overlaid plots "
                                   "into --out.  Gains: [compare.<kind>] tables, else [controller], else defaults.")
    c.add_argument("config", help="TOML config file (e.g. configs/realistic.toml)")
    c.add_argument("--controllers", default=None,
                   help="comma-separated subset, e.g. pid,smc,fitsmc (default: compare.controllers, i.e. all)")
    c.add_argument("--out", default="results/compare", help="output directory (default: results/compare)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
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
    m.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    m.set_defaults(func=cmd_montecarlo)

    r = sub.add_parser("reproduce", help="reproduce the paper's Tables 3-4 and Figs. 4-10",
                       description="Run the paper's experiment (configs/paper.toml): FIT-SMC + RED + FFNN on the "
                                   "ED-7220C, with and without RED; write metrics.json, table3.csv, table4.csv, "
                                   "report.md and fig04..fig10 PNGs into --out.")
    r.add_argument("--out", default="results/paper", help="output directory (default: results/paper)")
    r.add_argument("--config", default=None, help="override the paper config (default: the bundled configs/paper.toml)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="measure fitsmc's speed against a plain NumPy loop",
                       description="Benchmark the simulation kernel, the NumPy reference loop, the paper run, JIT and "
                                   "cold-start times, batch scaling and the deployment step latency (median of >= 5 runs "
                                   "after a warm-up, with min and max).")
    b.add_argument("--json", action="store_true", help="print one JSON object with every figure and the machine")
    b.add_argument("--markdown", metavar="FILE", default=None, help="write the Markdown table (docs/benchmarks.md)")
    b.add_argument("--quick", action="store_true", help="short horizons and few repeats (smoke test)")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (default 5, at least 1)")
    b.set_defaults(func=cmd_bench)

    w = sub.add_parser("warmup", help="compile the kernels of the bundled configs into numba's cache",
                       description="Compile every kernel the bundled configs use into numba's on-disk cache, so "
                                   "the first real run does not pay the JIT (make install runs it).")
    w.add_argument("--quiet", action="store_true", help="only the summary line")
    w.set_defaults(func=cmd_warmup)

    i = sub.add_parser("info", help="show the ED-7220C preset and the environment")
    i.add_argument("--joints", type=int, default=5, choices=[4, 5])
    i.add_argument("--payload", type=float, default=1.0)
    i.set_defaults(func=cmd_info)
    return p


def main(argv=None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            cmds = ", ".join(sorted(parser._subparsers._group_actions[0].choices))
            raise UsageError(f"a COMMAND is required, one of {cmds} (see 'fitsmc --help')")
        return args.func(args)
    except UsageError as exc:
        print(f"fitsmc: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, TypeError) as exc:
        # config/file/argument validation errors from the API carry a one-line message
        msg = " | ".join(str(exc).splitlines())
        print(f"fitsmc: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        # a file that cannot be read or written (permissions, a full disk, a path through a file)
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"fitsmc: error:{where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fitsmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

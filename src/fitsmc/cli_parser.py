"""The ``fitsmc`` argument parser: one block per command (its options, help and description).

Changes here when a command's options or help text change; what a command does is in
:mod:`fitsmc.cli_commands`.  :func:`build_parser` binds each command to ``commands.cmd_<name>``
of the namespace it is given (:func:`fitsmc.cli.make_parser` passes :mod:`fitsmc.cli`, so a
test may replace a command there).  A usage error is one line, exit 2 (:class:`_Parser`).
"""

from __future__ import annotations

import argparse

from .cli_common import RESULT_FORMATS, UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message otherwise)
        raise UsageError(f"{self.prog}: {message} (see '{self.prog} --help')")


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


def _add_run_outputs(p, out_default, out_help=None, plots_help="skip the figures") -> None:
    """``--out`` (required when ``out_default`` is None), ``--quiet`` and ``--no-plots`` of the
    commands that simulate and plot (simulate, compare, montecarlo)."""
    if out_default is None:
        p.add_argument("--out", required=True, help=out_help)
    else:
        p.add_argument("--out", default=out_default, help=out_help or f"output directory (default: {out_default})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help=plots_help)


def build_parser(commands) -> argparse.ArgumentParser:
    """The parser of every command; ``commands`` holds ``cmd_<name>`` for each (a module)."""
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
    _add_run_outputs(s, None, "output directory (created if missing)", "skip the figure")
    _add_config_options(s, formats="npz,csv")
    s.set_defaults(func=commands.cmd_simulate)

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
    _add_run_outputs(c, "results/compare")
    _add_config_options(c, formats="")
    c.set_defaults(func=commands.cmd_compare)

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
    _add_run_outputs(m, "results/montecarlo")
    m.add_argument("--check-step", action="store_true",
                   help="plant-step check: the batch at sim.dt_plant, /2 and /4 (in --out/dt_<step>, resumed), "
                        "medians, p95 and target fractions compared with bootstrap intervals; exit 1 when it fails")
    _add_config_options(m)
    m.set_defaults(func=commands.cmd_montecarlo)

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
    t.set_defaults(func=commands.cmd_tune)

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
    y.set_defaults(func=commands.cmd_study)

    r = sub.add_parser("reproduce", help="reproduce the paper's Tables 3-4 and Figs. 4-10",
                       description="Run the paper's experiment (configs/paper.toml): FIT-SMC + RED + FFNN on the "
                                   "ED-7220C, with and without RED; write metrics.json, table3.csv, table4.csv, "
                                   "report.md and fig04..fig10 PNGs into --out.")
    r.add_argument("--out", default="results/paper", help="output directory (default: results/paper)")
    r.add_argument("--config", default=None, help="override the paper config (default: the bundled configs/paper.toml)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    _add_config_options(r)
    r.set_defaults(func=commands.cmd_reproduce)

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
    b.set_defaults(func=commands.cmd_bench)

    w = sub.add_parser("warmup", help="compile the kernels of the bundled configs into numba's cache",
                       description="Compile every kernel the bundled configs use into numba's on-disk cache, so "
                                   "the first real run does not pay the JIT (make install runs it).")
    w.add_argument("--quiet", action="store_true", help="only the summary line")
    w.set_defaults(func=commands.cmd_warmup)

    g = sub.add_parser("config", help="list, show or copy the configs bundled with fitsmc",
                       description="The configs shipped inside the package (paper, ctc-step, realistic): "
                                   "'fitsmc config list', 'fitsmc config show NAME', 'fitsmc config copy NAME FILE'.")
    g.add_argument("action", choices=["list", "show", "copy"], help="what to do")
    g.add_argument("name", nargs="?", default=None, help="bundled config name (see 'fitsmc config list')")
    g.add_argument("file", nargs="?", default=None, help="for copy: the file to write")
    g.add_argument("--force", action="store_true", help="for copy: replace an existing FILE")
    g.set_defaults(func=commands.cmd_config)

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
    a.set_defaults(func=commands.cmd_animate)

    i = sub.add_parser("info", help="show the ED-7220C preset, the versions and numba's cache",
                       description="The ED-7220C preset (per joint mass, inertia, DH geometry, armature, limits; "
                                   "LuGre friction), the versions of fitsmc and its dependencies (optional packages: "
                                   "present or not) and numba's cache (folder, compiled kernels, warm or cold).")
    i.add_argument("--joints", type=int, default=5, choices=[4, 5])
    i.add_argument("--payload", type=float, default=1.0, help="payload mass [kg] (default 1)")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=commands.cmd_info)
    return p


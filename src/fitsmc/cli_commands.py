"""What each ``fitsmc`` command does: ``cmd_<name>(args) -> exit code`` for simulate, compare,
montecarlo, tune, study, reproduce, bench, warmup, config, animate and info.

Changes here when a command's behaviour or its printed summary changes; its options are in
:mod:`fitsmc.cli_parser`, the conventions every command shares (exit codes, ``--out``,
``--set``) in :mod:`fitsmc.cli_common`.  Each command imports what it runs when it runs, so
``fitsmc --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from .cli_common import (EXIT_OK, EXIT_RUN_FAILED, EXIT_TERMINATED, UsageError, _RUN, _compile_notice,
                         _figure_formats, _formats, _json_dump, _load_config, _note, _out_dir)
from .warmup import WARM_JOINTS, warmup_modules  # noqa: F401  (fitsmc.cli re-exports warmup_modules)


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


def cmd_warmup(args) -> int:
    """Compile every registered block's step and the simulation loop, for each joint count of
    :data:`fitsmc.warmup.WARM_JOINTS`, into numba's on-disk cache (:func:`fitsmc.warmup.warmup`)."""
    from .warmup import warmup

    rep = warmup(say=None if args.quiet else print)
    child = f"; {rep['child_steps']} of them in a compile child" if rep["child_steps"] else ""
    print(f"numba cache warm: {rep['blocks']} blocks for {', '.join(map(str, WARM_JOINTS))} joints "
          f"({rep['steps']} steps{child}) and the simulation loop for each, in {rep['seconds']:.1f} s")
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

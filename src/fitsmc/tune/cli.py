"""The ``fitsmc tune`` command (parser block and dispatch in :mod:`fitsmc.cli`)."""

from __future__ import annotations

from pathlib import Path


def run(args, out_dir, note, usage_error) -> int:
    from .. import config as C
    from . import TuneError, run_tune

    cfg = C.load_config(args.config, overrides=list(getattr(args, "overrides", None) or []))
    out = out_dir(args.out)
    try:
        s = run_tune(cfg, args.controller, args.trials, out, storage=args.storage, resume=args.resume,
                     workers=args.workers, seed=args.seed, progress=not args.quiet)
    except TuneError as exc:
        raise usage_error(str(exc)) from None
    from .. import io

    # study.db and the trial configs belong to this output set (a later run keeps them)
    for p in [out / "study.db"] + sorted(Path(out).glob("*.png")):
        if p.is_file():
            io.record_output(p)
    note(study=s["study"], storage=s["storage"], budget=s["budget"], seed=s["seed"])
    st = s["trial_states"]
    print(f"tune {args.controller}: {s['budget']} trials budget; states {st}")
    if s["best"] is not None:
        vals = ", ".join(f"{v:.6g}" for v in s["best"]["values"])
        print(f"best trial {s['best']['number']}: objective {vals}; params "
              + ", ".join(f"{k}={v:.6g}" for k, v in s["best"]["params"].items()))
        print(f"wrote {out}/best.toml (re-run: fitsmc simulate {out}/best.toml --out DIR), trials.csv, trials.json, "
              + ", ".join(s["plots"]))
    else:
        print(f"no trial completed ({s['note']}); wrote {out}/trials.csv, trials.json")
        return 1
    return 0

"""fitsmc quickstart: the Python API as a notebook would use it (run as a script or paste the
cells into Jupyter; tests/test_examples.py runs it).

    python docs/examples/quickstart.py [--t-final 5] [--out quickstart-out]

1. FIT-SMC + RED on the 4-joint ED-7220C, without and with friction compensation (a LuGre
   observer on the nominal friction model), and why the first settles slower;
2. the result's summary, HTML view and figure (a matplotlib Figure: Jupyter shows it, nothing
   switches the backend);
3. MATLAB output (``.mat``) and a bundled config with overrides (what ``--set`` does).
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import fitsmc
from fitsmc.config import load_config
from fitsmc.controller import FITSMC
from fitsmc.estimator import LuGreObserver
from fitsmc.friction import LuGre
from fitsmc.metrics import step_info
from fitsmc.observer import RED
from fitsmc.reference import Step
from fitsmc.simulation import simulate


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=5.0, help="horizon [s] (default 5)")
    ap.add_argument("--out", default="quickstart-out", help="folder for the figure and the .mat file")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # %% 1. the same loop without and with friction compensation
    arm = fitsmc.ed7220c(joints=4, payload=1.0)          # waist, shoulder, elbow, wrist_pitch
    common = dict(reference=Step(arm.n, 0.0, 1.0), t_final=args.t_final, dt_plant=1e-4, control_period=1e-4)
    plain = simulate(arm, LuGre(arm.n), controller=FITSMC(arm), observer=RED(arm.n), **common)
    # the estimator only knows the nominal friction model (here equal to the plant's, Table 2)
    comp = simulate(arm, LuGre(arm.n), controller=FITSMC(arm), observer=RED(arm.n),
                    estimator=LuGreObserver(LuGre(arm.n)), **common)
    settle = {}
    for name, res in (("no compensation", plain), ("LuGre compensation", comp)):
        info = step_info(res.time, res.q[:, 0], y_final=1.0, y_initial=0.0)
        settle[name] = info["settling_time"]
        print(f"waist settling time, {name}: {info['settling_time']:.4g} s")
    # without compensation the sliding-mode terms alone must overcome ~7 N m of Coulomb friction
    # near the target: the joint creeps in on the integral action instead of settling in 0.2 s

    # %% 2. notebook views: text, HTML (Jupyter renders _repr_html_), a Figure
    print(comp.summary())
    html = comp._repr_html_()
    fig = comp.plot()                                  # matplotlib.figure.Figure; no pyplot, no backend switch
    fig.savefig(out / "quickstart.png")

    # %% 3. MATLAB: load('quickstart.mat') gives time, q, q_ref, ... under the .npz names
    comp.save_mat(out / "quickstart.mat")

    # a bundled config (works from a pip install: no repository configs/ folder) with overrides
    cfg = load_config(resources.files("fitsmc") / "configs" / "ctc-step.toml",
                      overrides=[f"sim.t_final={min(args.t_final, 0.2)!r}", "controller.omega=25"])
    res = fitsmc.build.run_config(cfg)
    print(f"{cfg.name} with overrides: {res.status}, {len(res.time)} samples")
    return {"settling_time_s": settle, "html": html, "figure": fig, "config_run": res}


if __name__ == "__main__":
    main()

"""The prose of ``report.md``: every number comes from the runs, the paper's tables or the config.

Numbers: the run's metrics (what ``metrics.json`` holds), ``data/paper_results.toml`` (Tables 1,
3 and 4 of the paper) and the scenario facts of the config (payload, steps, friction, actuator,
arm) - none is written into the prose.  Only the paper's equation numbers and the reasoning are.
"""

from __future__ import annotations

import math

import numpy as np

from ..friction import TABLE2
from ..io import md_table
from ..metrics import RISE_LIMITS, SETTLING_BAND
from .experiment import (METRIC_LABELS, OVERSHOOT_TARGET_PCT, TABLE4_JOINTS, TABLE_JOINTS, VELOCITY_LATE_S, _fmt,
                         _num)

__all__ = ["report_markdown", "FIGURES", "figures_markdown"]

#: the figures of ``fitsmc reproduce`` (file stem -> caption), embedded in report.md in this order
FIGURES = {
    "fig04_step_response": "Fig. 4 - step responses with the settling band and the settling times",
    "fig05_control_torque": "Fig. 5 - control torque; right: zoom on the tail after the initial peak (linear axes)",
    "fig06_tracking_error": "Fig. 6 - tracking error; right: zoom on the residual error (linear axes)",
    "fig07_friction": "Fig. 7 - plant LuGre friction vs the FFNN estimate; right: estimate - plant",
    "fig08_velocity_estimate": "Fig. 8 - true velocity vs the RED estimate; right: estimate - true",
    "fig09_waist_red": "Fig. 9 - waist with and without RED; right: difference from the run with RED",
    "fig10_shoulder_red": "Fig. 10 - shoulder with and without RED; right: difference from the run with RED",
    "tool_path": "Not in the paper - the main run's tool path in 3-D (actual against reference) and the tool error",
}


def figures_markdown(formats=None) -> str:
    """The report's figure section: a Markdown image per figure, linked by its relative file name
    (report.md sits beside the figures), in the first format a Markdown viewer shows (png, then
    svg); a PDF-only run links the PDFs instead.  ``formats``: the active figure formats
    (:func:`fitsmc.plots.figure_formats`; default png)."""
    from ..plots import _FORMATS

    formats = tuple(formats or _FORMATS.get() or ("png",))
    shown = next((f for f in ("png", "svg") if f in formats), None)
    L = ["## Figures\n"]
    for stem, caption in FIGURES.items():
        if shown is not None:
            L.append(f"![{caption}]({stem}.{shown})\n")
        else:
            L.append(f"* [{caption}]({stem}.{formats[0]})")
        others = [f for f in formats if f != shown]
        if others and shown is not None:
            L.append("Also: " + ", ".join(f"[{f.upper()}]({stem}.{f})" for f in others) + "\n")
    return "\n".join(L) + "\n"

#: a paper peak time this close to the window's end is the end of the window (a monotone response)
LATE_PEAK_FRACTION = 0.99


def _fl(v) -> str:
    """A scalar or list as plain text (no numpy reprs)."""
    return "[" + ", ".join(f"{float(x):g}" for x in np.atleast_1d(v)) + "]"


def _count(n: int) -> str:
    return {2: "two", 3: "three", 4: "four", 5: "five"}.get(n, str(n))


def _same(values) -> bool:
    a = np.atleast_1d(np.asarray(values, float))
    return bool(np.all(a == a[0]))


def _scenario(cfg, arm) -> dict:
    """The scenario facts the prose states, read from the config and the built arm."""
    n = cfg.arm.joints
    f = cfg.friction
    fields = {"sigma0": f.sigma0, "sigma1": f.sigma1, "sigma2": f.sigma2, "tau_static": f.tau_static,
              "tau_coulomb": f.tau_coulomb, "omega_stribeck": f.omega_stribeck, "exponent": f.stribeck_exponent}
    table2 = f.model == "lugre" and all(np.all(np.atleast_1d(np.asarray(v, float)) == TABLE2[k]) for k, v in fields.items())
    tc = np.atleast_1d(np.asarray(f.tau_coulomb, float))
    if f.model != "lugre":
        friction, coulomb = "no friction", "no friction model"
    elif table2:
        friction, coulomb = "LuGre friction of Table 2 on every joint", f"Table 2 Coulomb level of {tc[0]:.2f} N m"
    else:
        friction, coulomb = "LuGre friction (not Table 2's values)", f"Coulomb level of {_fl(tc)} N m"
    amp = np.abs(np.broadcast_to(np.asarray(cfg.reference.final, float), (n,))
                 - np.broadcast_to(np.asarray(cfg.reference.initial, float), (n,)))
    steps = f"{amp[0]:g} rad steps" if _same(amp) else f"steps of {_fl(amp)} rad"
    armature = (f"{arm.armature[0]:g} kg m^2 per joint" if _same(arm.armature) else f"{_fl(arm.armature)} kg m^2")
    q0 = np.broadcast_to(np.asarray(cfg.sim.q0, float), (arm.n,))
    M = np.diag(arm.mass_matrix(q0))
    light = np.sort(M[M <= np.median(M)])
    light_inertia = f"{light[0]:.1f}-{light[-1]:.1f}" if light.size else "n/a"
    actuator = ("no actuator limits (as in the paper)" if getattr(cfg.actuator, "kind", "ideal") == "ideal"
                else f"a {cfg.actuator.kind} actuator (the paper has no actuator limits)")
    joints = f"{n} reported joints of the ED-7220C" + (" (roll locked)" if n == len(TABLE_JOINTS) else "")
    # where the plant starts (sim.q0), which need not be the step's initial value
    q_start = np.atleast_1d(np.asarray(cfg.sim.q0, float))
    start = "q = 0" if not np.any(q_start) else f"q = {_fl(q_start)} rad"

    def k2(g2):
        return f" = {g2[0] / 2:g} rad/s^2" if g2 else ""

    return {"friction": friction, "coulomb": coulomb, "steps": steps, "armature": armature, "start": start,
            "light_inertia": light_inertia, "actuator": actuator, "joints": joints, "k2": k2,
            "preset": cfg.arm.preset or arm.name}


def report_markdown(cfg, cfg_path, metrics, ours, paper, results, arms, ablations, wall, total) -> str:
    """``report.md``: every number from ``metrics`` / ``ours`` (what ``metrics.json`` holds),
    ``paper`` (``data/paper_results.toml``), the runs' meta and arms, or the config ``cfg``."""
    t3, p3, p4 = ours["with_red"], paper["table3"], paper["table4"]
    main = results["with_red"]
    arm = arms["with_red"]
    obs = main.meta["blocks"]["observer"]
    g1, g2 = obs.get("gamma1"), obs.get("gamma2")
    table1 = paper.get("table1", {})
    facts = _scenario(cfg, arm)
    late_peaks = [j for j in TABLE_JOINTS if p3[j]["peak_time_s"] >= LATE_PEAK_FRACTION * cfg.sim.t_final]
    late_text = " and ".join(f"{p3[j]['peak_time_s']:g}" for j in late_peaks)
    L = []
    L.append("# fitsmc reproduction of Ali et al. (IEEE Access 2021), Section IV\n")
    L.append(f"Generated by `fitsmc reproduce` from `{cfg_path.name}` (config hash `{main.meta['config_hash']}`) "
             f"with fitsmc {main.meta['fitsmc']}, numpy {main.meta['numpy']}, numba {main.meta['numba']}; "
             f"all {len(results)} runs took {total:.1f} s including JIT.\n")
    tg = metrics["targets"]
    conv = metrics["convergence"]
    L.append("## Summary\n")
    L.append(f"* Scenario: the {facts['joints']}, {cfg.arm.payload:g} kg payload, {facts['friction']}, "
             f"steps at t = {cfg.reference.t_step:g} s from reference {_fl(cfg.reference.initial)} rad to {_fl(cfg.reference.final)} rad, "
             f"plant starting at {facts['start']}, "
             f"{cfg.sim.t_final:g} s, implicit-friction RK4 plant at {cfg.sim.dt_plant:g} s, controller every {cfg.sim.control_period or cfg.sim.dt_plant:g} s, "
             f"{facts['actuator']}.")
    L.append(f"* Targets (every joint settles faster than Table 3 and overshoots at most {OVERSHOOT_TARGET_PCT:.1f} %): "
             f"**{'met' if tg['all_met'] else 'NOT met'}**.")
    L.append(f"* Numerical convergence (same run at a quarter of the plant step and control period): "
             f"**{'converged' if conv['converged'] else 'NOT converged'}**, largest relative change of a Table 3 metric "
             f"{conv['max_relative_change']:.2%} ({conv['criterion']}).")
    L.append(f"* The main run's blocks reading plant internals: {main.meta['reads_truth'] or 'none'} "
             "(the plant's true state reaches the controller only through the observer and estimator, and only where the "
             "config says so; see 'Oracle runs' below).\n")

    L.append("## Table 3 - performance of the four joints (FIT-SMC + RED + FFNN)\n")
    L.append("Our value first, the paper's in parentheses.  Metrics follow MATLAB `stepinfo` with y_final = the "
             f"reference and y_initial = the initial angle ({SETTLING_BAND * 100:g} % settling band, "
             f"{RISE_LIMITS[0] * 100:g}-{RISE_LIMITS[1] * 100:g} % rise).\n")
    rows = []
    for k, lab in METRIC_LABELS.items():
        rows.append([lab] + [f"{_fmt(t3[j][k])} ({_fmt(p3[j][k])})" for j in TABLE_JOINTS])
    rows.append(["Peak torque [N m]"] + [f"{t3[j]['peak_torque_Nm']:.0f}" for j in TABLE_JOINTS])
    rows.append(["Peak speed [rad/s]"] + [f"{t3[j]['peak_speed_rad_per_s']:.2f}" for j in TABLE_JOINTS])
    L.append(md_table(["metric"] + list(TABLE_JOINTS), rows) + "\n")

    L.append("## Table 4 - with and without RED (waist, shoulder)\n")
    L.append("\"Without RED\" has two readings, both shown: the paper compares with the case \"when velocities of waist "
             "and shoulder joints are available for control design\", i.e. the controller is fed the **true joint "
             "velocity** (`without_red`); the practical alternative is the **backward difference of the encoder "
             "position**, (q_k - q_(k-1))/Ts (`without_red_differenced`). Everything else is identical.\n")
    rows = []
    for k, lab in METRIC_LABELS.items():
        row = [lab]
        for j in TABLE4_JOINTS:
            row.append(f"{_fmt(metrics['table4']['with_red'][j][k])} ({_fmt(p4['with_red'][j][k])})")
            row.append(f"{_fmt(metrics['table4']['without_red'][j][k])} ({_fmt(p4['without_red'][j][k])})")
            row.append(f"{_fmt(metrics['table4']['without_red_differenced'][j][k])}")
        rows.append(row)
    hdr = ["metric"]
    for j in TABLE4_JOINTS:
        hdr += [f"{j} with RED", f"{j} true velocity", f"{j} differenced"]
    L.append(md_table(hdr, rows) + "\n")

    # ------------------------------------------------------------- discussion
    L.append(figures_markdown())
    L.append("## Discussion of every difference\n")
    slowest = max(TABLE_JOINTS, key=lambda j: p3[j]["settling_time_s"])
    most_os = max(TABLE_JOINTS, key=lambda j: p3[j]["overshoot_pct"])
    for j in TABLE_JOINTS:
        a, b = t3[j], p3[j]
        L.append(f"* **{j}**: settling {_fmt(a['settling_time_s'])} s vs {_fmt(b['settling_time_s'])} s, overshoot "
                 f"{_fmt(a['overshoot_pct'], 3)} % vs {_fmt(b['overshoot_pct'], 3)} %, rise {_fmt(a['rise_time_s'])} s vs "
                 f"{_fmt(b['rise_time_s'])} s, peak time {_fmt(a['peak_time_s'])} s vs {_fmt(b['peak_time_s'])} s.")
    L.append("")
    L.append("* **Why the shapes differ.** The paper gives no controller, observer or network gains, no masses or inertias "
             "and no step amplitudes (docs/paper-notes.md). Our gains were chosen once, the same on every joint, so that the "
             "linear part of the sliding dynamics has a double pole at -alpha = -Upsilon_1 (critically damped) and the "
             "integral terminal term adds a small overshoot; with reaching terms inside M and exact friction compensation the "
             f"closed loop is nearly decoupled, so all {_count(len(TABLE_JOINTS))} joints respond almost identically. The paper's joints differ "
             f"({slowest} slowest, {most_os} with {_fmt(p3[most_os]['overshoot_pct'], 1)} % overshoot), which points to per-joint gains, a different mass model or "
             "reaching terms outside M (Eq. 38), none of which can be recovered from the text.")
    L.append(f"* **Peak times.** The paper's {' and '.join(late_peaks)} peak at {late_text.replace(' and ', ' s and ')} s, i.e. at the end of the window: "
             "MATLAB's stepinfo reports the time of the largest |y|, and a monotone response that creeps towards its "
             "final value peaks at the last sample. Our responses overshoot slightly on every joint, so the peak time is "
             "the time of that overshoot. This is a property of the metric, not of the control.")
    under = [j for j in TABLE_JOINTS if p3[j]["undershoot_pct"] > 0.0]
    under.sort(key=lambda j: -p3[j]["undershoot_pct"])
    reported = " and ".join(f"{p3[j]['undershoot_pct']:g} % on the {j}" for j in under)
    L.append(f"* **Undershoot.** Table 3 reports {reported}, ours are "
             f"{' and '.join(_fmt(t3[j]['undershoot_pct'], 3) + ' %' for j in under)}: with exact "
             "inverse dynamics there is no initial motion against the step. An undershoot needs a model or friction error "
             "at t = 0 (the research note's prototype produced one only with the reaching terms outside M).")
    wr, wo, wd = (metrics["table4"][c] for c in ("with_red", "without_red", "without_red_differenced"))
    worse = all(_num(wo[j]["settling_time_s"]) > _num(wr[j]["settling_time_s"]) + 1e-3 for j in TABLE4_JOINTS)
    L.append(f"* **Table 4: without RED is {'worse' if worse else 'NOT worse'} than with RED here.** With the true "
             f"velocity the waist settles in {_fmt(wo['waist']['settling_time_s'])} s (with RED "
             f"{_fmt(wr['waist']['settling_time_s'])} s) and overshoots {_fmt(wo['waist']['overshoot_pct'], 3)} % "
             f"({_fmt(wr['waist']['overshoot_pct'], 3)} %); the paper reports {_fmt(p4['without_red']['waist']['settling_time_s'])} s / "
             f"{_fmt(p4['without_red']['waist']['overshoot_pct'], 2)} % without RED against "
             f"{_fmt(p4['with_red']['waist']['settling_time_s'])} s / {_fmt(p4['with_red']['waist']['overshoot_pct'], 2)} % with it. "
             "A differentiator cannot give the controller better information than the exact "
             "derivative, so in this noise-free simulation the RED can at best match the true velocity; it does so "
             f"within {metrics['velocity_estimate']['waist']['max_abs_after_50ms_rad_s']:.3f} rad/s after {VELOCITY_LATE_S * 1e3:g} ms "
             "(Fig. 8). The paper's gap must come from something it does not describe (e.g. a different controller tuning "
             "in its without-RED run, or a filtered or noisy velocity signal).")
    L.append(f"* **Differenced encoder position.** The backward difference gives "
             f"{_fmt(wd['waist']['settling_time_s'])} s / {_fmt(wd['waist']['overshoot_pct'], 3)} % on the waist - the same as the "
             "RED. This is exact, not a coincidence: with noise-free samples the implicit-Euler RED stays in its discrete "
             "sliding mode (|q_(k+1) - q_k - Ts x2_k| <= Ts^2 k2), where its update reduces to x1 = q_k and "
             "x2 = (q_k - q_(k-1))/Ts. The RED earns its keep only with measurement noise or quantisation, which the paper's "
             "simulation does not have.")
    ad = metrics["adaptation"]
    aj = ad["joints"]

    def arrow(key):
        return ", ".join(f"{j} {_fmt(aj[j]['frozen_' + key])} -> {_fmt(aj[j]['adaptive_' + key])}" for j in TABLE_JOINTS)

    ratios = [aj[j]["after_ratio"] for j in TABLE_JOINTS if math.isfinite(aj[j]["after_ratio"])]
    worse = sum(r > 1.0 for r in ratios)
    verdict = (f"after {ad['split_s']:g} s the adaptive estimate is worse than the frozen one on {worse} of {len(ratios)} "
               f"joints (adaptive / frozen RMS error {min(ratios):.3g} to {max(ratios):.3g})" if ratios else
               f"no samples after {ad['split_s']:g} s")
    L.append(f"* **Online adaptation (Eq. 56), zeta1 = {ad['adapt_rate']}, against the frozen offline net (zeta1 = 0)** "
             f"(`nn_frozen`; frozen -> adaptive): friction-estimate RMS error before {ad['split_s']:g} s [N m]: "
             f"{arrow('rms_before_Nm')}; after {ad['split_s']:g} s [N m]: {arrow('rms_after_Nm')}; overshoot [%]: "
             f"{arrow('overshoot_pct')}.  So {verdict}.  Adaptation from a wrong offline net is exercised in "
             "`tests/test_estimator_closed_loop.py` (a perturbed net; the printed (+) sign of Eq. 56 diverges there).")
    L.append(f"* **Torques and speed.** The {facts['steps']} demand peak torques of "
             + ", ".join(f"{j} {t3[j]['peak_torque_Nm']:.0f} N m" for j in TABLE_JOINTS)
             + " and joint speeds up to "
             + f"{max(t3[j]['peak_speed_rad_per_s'] for j in TABLE_JOINTS):.1f} rad/s at t = 0, far beyond a "
             f"{table1.get('weight_kg', math.nan):g} kg educational arm whose Table 1 tool speed is about "
             f"{table1.get('tool_speed_mm_s', math.nan):g} mm/s; {max(_num(t3[j]['settling_time_s']) for j in TABLE_JOINTS):.1f} s "
             "settling is a property of the paper's idealised setting (no torque limits), not of the real ED-7220C.\n")

    L.append("## Ablations (same scenario, one change each)\n")
    rows = []
    suspect = []
    for k, (desc, _) in ablations.items():
        m = ours[k]
        r = results[k]
        # the label is the run's own status, with its sanity checks (fitsmc.simulation.SanityCheck)
        if r.status != "ok" or not m:
            rows.append([k, desc, r.status, "", "", ""])
            suspect.append(f"* `{k}` ({r.status}): {r.message}")
            continue
        rows.append([k, desc, r.status,
                     " / ".join(_fmt(m[j]["settling_time_s"], 3) for j in TABLE_JOINTS),
                     " / ".join(_fmt(m[j]["overshoot_pct"], 2) for j in TABLE_JOINTS),
                     "yes" if r.meta["reads_truth"] else "no"])
    L.append(md_table(["run", "change", "status", "t_s [s] waist/shoulder/elbow/wrist", "OS [%]", "reads plant truth"], rows) + "\n")
    if suspect:
        L.append("Runs without numbers above did not pass the run's checks; their metrics are not reported:\n")
        L.extend(suspect)
        L.append("")
    if "reaching_outside_mass" in results:
        L.append(f"The Eq. 38 variant (reaching terms outside M) ended `{results['reaching_outside_mass'].status}`. With the "
                 "same Upsilon values it acts through M^-1: on the light "
                 f"joints (M_ii ~ {facts['light_inertia']} kg m^2) the initial reaching acceleration Upsilon_1 |s(0)| / M_ii reaches several "
                 f"thousand rad/s^2, above the RED's gain k2 = gamma_2/2{facts['k2'](g2)} (the bound on |qdd| it can follow exactly), so the "
                 "velocity estimate loses its sliding mode and the loop goes unstable. With the true velocity the same variant "
                 "is stable (and faster on the light joints); Eq. 38 therefore needs per-joint Upsilon scaled to each joint's "
                 "inertia, or the reaching terms inside M as fitsmc does by default.\n")
    fe = metrics["friction_estimate"]
    L.append("Friction estimate of the main run (FFNN, observer inputs): RMS error "
             + ", ".join(f"{j} {fe[j]['rms_Nm']:.3f} N m" for j in TABLE_JOINTS)
             + f" against a {facts['coulomb']}.\n")

    L.append("## Oracle runs\n")
    L.append("Blocks that read plant internals, per run (`meta.reads_truth` in the results): "
             + "; ".join(f"`{k}`: {r.meta['reads_truth'] or 'none'}" for k, r in results.items())
             + ". `true_state` is the observer of the 'without RED (true velocity)' reading; `ideal` and the `paper` input "
             "mode of the FFNN read the plant's friction state, which no real sensor measures.\n")

    L.append("## Assumptions (values the paper does not give)\n")
    c = main.meta["blocks"]["controller"]
    e = main.meta["blocks"]["estimator"]
    L.append(md_table(["quantity", "value", "reason"], [
        ["link masses, COMs, inertias", f"{facts['preset']} preset", f"not published; {table1.get('weight_kg', math.nan):g} kg total "
         f"split by link size, rods/cylinders (arm/presets/{facts['preset']}.toml)"],
        ["reflected actuator inertia", facts["armature"], "geared DC servo N^2 J_m; keeps the light wrist from stick-slip"],
        ["payload", f"{cfg.arm.payload:g} kg at the tool point", "Table 1 load capacity"],
        ["step amplitudes", f"{_fl(cfg.reference.final)} rad", "shoulder upwards to stay inside its range; metrics are relative"],
        ["horizon", f"{cfg.sim.t_final:g} s", f"Table 3 peak times {late_text} s"],
        ["plant step / control period", f"{cfg.sim.dt_plant:g} s / {cfg.sim.control_period or cfg.sim.dt_plant:g} s", "converged (see above)"],
        ["FIT-SMC alpha, beta, gamma", f"{c['alpha'][0]:g}, {c['beta'][0]:g}, {c['exponent'][0]:g}", "double pole at -alpha with Upsilon_1 = alpha"],
        ["Upsilon_1, Upsilon_2, switch", f"{c['reaching_linear'][0]:g}, {c['reaching_switch'][0]:g}, {c['switch']} (phi = {c['boundary_layer'][0]:g})", "paper: 'no switch function'"],
        ["RED chi, eps, beta, V", f"{obs.get('offset', ['-'])[0]}, {obs.get('eps', ['-'])[0]}, {obs.get('beta', ['-'])[0]}, {obs.get('accel_bound', ['-'])[0]} -> gamma1 = {g1[0] if g1 else '-'}, gamma2 = {g2[0] if g2 else '-'}", "Eqs. 17-18; research note 2d"],
        ["RED discretisation", obs.get("method", "-"), "implicit Euler: no discretisation chattering"],
        ["FFNN", f"3-{e.get('hidden_units', 10)}-1, inputs '{e.get('inputs')}', zeta1 = {e.get('adapt_rate')}", "LM training on LuGre data; sign of Eq. 56 corrected"],
    ]) + "\n")
    L.append("The full list with sources is `docs/paper-notes.md`.\n")
    L.append("## Corrections to the printed equations used here\n")
    L.append("* Eq. 29 (and 30-33, 41, 46, 49-52): `beta |e|^gamma sign(e)` instead of `beta |e_dot|^gamma sign(e)` (exact derivative of Eq. 28).")
    L.append("* Eqs. 34, 37, 38, 51: `alpha e_dot` and `|e|^gamma` instead of `alpha (r_1 - r_dot_d)` and `|r_1 - r_dot_d|^gamma`.")
    L.append("* Eq. 19: the velocity estimate drives the position estimate (`+ r_hat_2b`, as in Eqs. 20-22).")
    L.append("* Eq. 36/42: reaching terms premultiplied by M so that Eq. 42 holds; `sat(s/phi)` for `sign(s)` (the paper claims no switching function).")
    L.append("* Eq. 45: T <= (1/Upsilon_1) ln(1 + Upsilon_1 |s(0)| / Upsilon_2).")
    L.append("* Eq. 56: dQ/dt = -zeta1 P (M^-1 s) (the printed + sign makes V_dot grow).")
    L.append("* FFNN inputs: [z_hat, dz_hat, qd_hat] from a LuGre observer; the plant's z is not measurable.\n")
    L.append("## Files\n")
    L.append("`metrics.json` (all numbers, machine-readable), `table3.csv`, `table4.csv`, `with_red.npz` (the main run, "
             "loadable with `fitsmc.simulation.SimResult.load_npz`), the figures " + ", ".join(f"`{s}`" for s in FIGURES)
             + " (see Figures above).\n")
    from ..plots import figure_files

    L.append(", ".join(f"`{x}`" for x in figure_files(["tool_path"])) + " (not in the paper): the tool path of the main run in 3-D, actual against reference, "
             "and the tool position error over time; `fitsmc animate with_red.npz --out arm.gif` draws the arm moving.\n")
    L.append("Run wall times [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in wall.items()) + ".\n")
    return "\n".join(L)

"""The report's section on the method itself (issue 12): Psi, Monte Carlo, the rho trade.

:func:`method_study` computes it inside ``qlqg run`` (a short Monte Carlo
version, in-process); :func:`method_lines` renders it as Markdown for
:mod:`cosim.report`. Every sentence that judges a result is computed from the
numbers it judges.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["method_study", "method_lines"]


def method_study(d, build_dir, out_dir, *, progress=None):
    """The short validation, the Psi table and the rho trade of a built design.

    Returns a dict ``{"validation": validation.json data, "validation_dir", "figures",
    "rho_trade": rows, "thresholds": {...}, "full": data of OUT/validation/validation.json
    if a full ``qlqg validate`` left one there, "timings"}``.
    """
    from .rho_trade import rho_trade, spec_thresholds
    from .validation import SHORT, ValidationError, plant_parameters, run_validation

    say = progress or (lambda m: None)
    try:
        plant_parameters(d)
    except ValidationError as exc:
        say(f"method: no Monte Carlo validation or rho trade: {exc}")
        return {"unavailable": str(exc)}
    timings = {}
    t0 = time.perf_counter()
    kw = {k: v for k, v in SHORT.items()}
    s = run_validation(Path(out_dir) / "design.json", build_dir, Path(out_dir) / "validation_short",
                       serial=True, progress=False, psi_R=[op.R for op in d.operating_points], **kw)
    timings["validation"] = time.perf_counter() - t0
    say(f"method: Monte Carlo (short: {kw['seeds']} seeds x {kw['duration']:g} s at R = "
        f"{', '.join(f'{r:g}' for r in kw['R'])}) and the Psi table at every operating point "
        f"({timings['validation']:.1f} s)")
    t0 = time.perf_counter()
    trade = rho_trade(d, build_dir)
    thresholds = spec_thresholds(d)
    timings["rho_trade"] = time.perf_counter() - t0
    say(f"method: rho trade, rho = 1e-1 ... 1e-4 ({timings['rho_trade']:.1f} s)")
    full = None
    fp = Path(out_dir) / "validation" / "validation.json"
    if fp.is_file():
        try:
            full = json.loads(fp.read_text(encoding="utf-8"))
        except ValueError:
            full = None
    return {"validation": s.data, "validation_dir": s.out_dir, "figures": s.figures, "rho_trade": trade,
            "thresholds": thresholds, "full": full, "timings": timings}


def _slope(x, y):
    """Least-squares slope of log y against log x."""
    x, y = np.log(np.asarray(x, dtype=float)), np.log(np.abs(np.asarray(y, dtype=float)))
    return float(np.polyfit(x, y, 1)[0])


def _psi_lines(rows):
    L = ["### 6.1 Exact QLQR: the correction term Psi (Eq. 16-17)", "",
         "Eq. (16) with Psi from Eq. (17) (for the Coulomb RIDF, Psi has one entry, "
         "Psi_22 = (X S)_22 N_c / (J_L sigma_x2^2)), solved together with Eq. (35) by Newton's method "
         "(`design.psi`, relative residuals <= 1e-10; `[design] psi = true` selects it). "
         "||Psi|| / ||C^T C||, the relative change of G and of sigma_x2 against the paper's Psi = 0:", "",
         "| rho | R | ‖Psi‖/‖CᵀC‖ | ΔG/G | Δsigma_x2/sigma_x2 |", "|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['rho']:g} | {r['R']:.0e} | {r['psi_ratio']:.2e} | {r['dG_rel']:.2e} | "
                 f"{r['dsigma_rel']:+.2e} |")
    if rows and all(r["psi_ratio"] == 0.0 for r in rows):
        return L + ["", "Psi = 0 exactly at every point: N does not depend on X (no element's describing gain "
                    "depends on sigma, e.g. T_c = 0), so the exact QLQR is the paper's CARE "
                    f"(largest ΔG/G {max(r['dG_rel'] for r in rows):.1e}).", ""]
    rhos = sorted({r["rho"] for r in rows}, reverse=True)
    Rs = sorted({r["R"] for r in rows}, reverse=True)
    by = {(r["rho"], r["R"]): r for r in rows}
    sl_psi = [_slope(rhos, [by[(q, R)]["psi_ratio"] for q in rhos]) for R in Rs]
    sl_G = [_slope(rhos, [by[(q, R)]["dG_rel"] for q in rhos]) for R in Rs]
    worst = max((r for r in rows if r["rho"] == 0.01), key=lambda r: r["dG_rel"], default=None)
    # a verdict per quantity: a slope <= 0 at some R means it does not vanish there
    psi_verdict = ("Psi does vanish as rho -> 0: ‖Psi‖/‖CᵀC‖ falls" if min(sl_psi) > 0
                   else "‖Psi‖/‖CᵀC‖ does not fall with rho at every R: it goes")
    falls = [s for s in sl_G if s > 0]
    dG = [f"ΔG/G as rho^{min(falls):.2f} ... rho^{max(falls):.2f}" if falls else "ΔG/G at no R", ""]
    if len(falls) < len(sl_G):
        flat = [R for R, s in zip(Rs, sl_G) if s <= 0]
        dG[1] = "; but ΔG/G does not fall with rho at " + "; ".join(
            f"R = {R:.0e} ({100 * by[(rhos[0], R)]['dG_rel']:.1f} % at rho = {rhos[0]:g}, "
            f"{100 * by[(rhos[-1], R)]['dG_rel']:.1f} % at rho = {rhos[-1]:g})" for R in flat)
    L += ["", f"{psi_verdict} as rho^{min(sl_psi):.2f} ... rho^{max(sl_psi):.2f} "
          f"and {dG[0]} over rho = {rhos[0]:g} ... {rhos[-1]:g} "
          f"(least-squares slopes, per R){dG[1]}. Psi itself is small against CᵀC everywhere "
          f"(at most {max(r['psi_ratio'] for r in rows):.1e}), but it acts on the x2 direction, "
          f"which CᵀC does not weight, so its effect on G is not small at small R:"]
    if worst is not None:
        at = sorted((r for r in rows if r["rho"] == 0.01), key=lambda r: -r["R"])
        fall0 = at[0]["G_psi0"][2] - at[-1]["G_psi0"][2]
        fall1 = at[0]["G_exact"][2] - at[-1]["G_exact"][2]
        L += [f"at the paper's rho = 0.01 the largest change is ΔG/G = {100 * worst['dG_rel']:.1f} % at "
              f"R = {worst['R']:.0e} (G_3 {worst['G_psi0'][2]:.3g} with Psi = 0, {worst['G_exact'][2]:.3g} "
              f"exact). From R = {at[0]['R']:.0e} to {at[-1]['R']:.0e}, G_3 falls by {fall0:.3g} with Psi = 0 "
              f"(Table 1) and by {fall1:.3g} with Psi: {100 * (1 - fall1 / fall0):.0f} % of Table 1's fall of G_3 "
              f"at small R comes from neglecting Psi."]
    return L + [""]


def _mc_table(points):
    L = ["| compensator | R | sigma_x2 predicted | simulated [95 % CI] | error | N_c predicted | "
         "N_c simulated [95 % CI] | P(x2 = 0) |", "|---|---|---|---|---|---|---|---|"]
    for p in points:
        s, n = p["simulated"]["sigma_x2"], p["simulated"]["describing_gain"]
        mark = "" if p["within_ci"]["sigma_x2"] else " (outside CI)"
        L.append(f"| {'QLQG/LTR' if p['controller'] == 'qlqg' else 'LQG/LTR'} | {p['R']:.0e} | "
                 f"{p['predicted']['sigma_x2']:.4g} | {s['mean']:.4g} [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}] | "
                 f"{100 * p['rel_error']['sigma_x2']:+.1f} %{mark} | {p['predicted']['describing_gain']:.4g} | "
                 f"{n['mean']:.4g} [{n['ci95'][0]:.4g}, {n['ci95'][1]:.4g}] | {100 * p['zero_fraction']:.1f} % |")
    return L


def _mc_verdict(points):
    stick = [p for p in points if p["zero_fraction"] >= 0.01]
    free = [p for p in points if p["zero_fraction"] < 0.01]
    L = []
    if free:
        e = max(abs(p["rel_error"]["sigma_x2"]) for p in free)
        errN = [abs(p["rel_error"]["describing_gain"]) for p in free if p["rel_error"]["describing_gain"] is not None]
        inside = sum(p["within_ci"]["sigma_x2"] for p in free)
        insideN = sum(p["within_ci"]["describing_gain"] for p in free)
        gain = (f"of the friction's describing gain within {100 * max(errN):.1f} % ({insideN} of {len(free)} "
                f"inside the CI)" if errN else
                f"the friction's describing gain is 0 as predicted ({insideN} of {len(free)} inside the CI)")
        L.append(f"Where the load (almost) never rests (P(x2 = 0) < 1 %, {len(free)} points), the prediction "
                 f"of sigma_x2 is within {100 * e:.1f} % ({inside} of {len(free)} predictions inside the 95 % CI) "
                 f"and {gain}.")
    if stick:
        per = "; ".join(
            f"{'QLQG/LTR' if p['controller'] == 'qlqg' else 'LQG/LTR'} R = {p['R']:.0e}, P(x2 = 0) = "
            f"{100 * p['zero_fraction']:.0f} %: sigma_x2 {100 * p['rel_error']['sigma_x2']:+.1f} %"
            f"{'' if p['within_ci']['sigma_x2'] else ' (outside CI)'}, describing gain "
            + (f"{100 * p['rel_error']['describing_gain']:+.0f} %"
               if p["rel_error"]["describing_gain"] is not None else "n/a")
            for p in sorted(stick, key=lambda q: q["zero_fraction"]))
        L.append(f"Where the load sticks (P(x2 = 0) >= 1 %, {len(stick)} points) the prediction degrades with the "
                 f"stuck share, the describing gain first: {per}. The Gaussian RIDF sqrt(2/pi) T_c/sigma assumes "
                 f"a speed that never rests; the measured x2 has an atom at 0 and heavier tails (histograms).")
    return L


def _trade_lines(rows, thr):
    L = ["### 6.3 The rho trade (spec 3 after recovery)", "",
         "The LTR gain at each rho (CARE on the section 4.1 plant, the design's H), the recovered loop "
         "(Fig. 6) from the design library, and the peak torque of a 50 deg step co-simulated with the "
         "built LQG/LTR compensator FMU (its tunable G set to that rho's gain) and the stick-slip plant:", "",
         "| rho | G | crossover [rad/s] | max\\|S\\| (w <= 1) [dB] (spec 3 < -20) | max\\|T\\| (w >= 100) [dB] "
         "(spec 4 < -20) | peak \\|u\\| 50 deg [N.m] | overshoot [%] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        G = ", ".join(f"{g:.4g}" for g in r["G"])
        L.append(f"| {r['rho']:g} | [{G}] | {r['crossover_rad_s']:.3g} | {r['S_1_db']:.2f} "
                 f"{'pass' if r['spec3_pass'] else 'FAIL'} | {r['T_100_db']:.2f} {'pass' if r['spec4_pass'] else 'FAIL'} "
                 f"| {r['peak_u_Nm']:.3g} | {r['overshoot_pct']:.1f} |")
    a, b = thr.get("spec3_rho_max"), thr.get("spec4_rho_min")
    ref = next((r for r in rows if r["rho"] == 0.01), rows[0])
    meet = next((r for r in rows if r["spec3_pass"]), None)
    L.append("")
    if a is not None and b is not None:
        both = a >= b
        L.append(f"Spec 3 holds after recovery for rho <= {a:.4g}, spec 4 for rho >= {b:.4g} "
                 + (f"(Brent's method on the specs' margins): both hold only for rho in [{b:.4g}, {a:.4g}], a window "
                    f"{100 * (a / b - 1):.2f} % wide in rho with both margins near 0 dB: no rho meets both with "
                    f"a margin. " if both else "(Brent's method on the specs' margins): no rho meets both. ")
                 + (f"Meeting spec 3 costs roll-off and torque: at rho = {meet['rho']:g} spec 3 passes, spec 4 "
                    f"{'passes' if meet['spec4_pass'] else 'fails'} ({meet['T_100_db']:.2f} dB), and the peak torque "
                    f"of a 50 deg step is {meet['peak_u_Nm'] / ref['peak_u_Nm']:.1f} times that of rho = {ref['rho']:g} "
                    f"({meet['peak_u_Nm']:.3g} against {ref['peak_u_Nm']:.3g} N.m)." if meet else ""))
    return L + [""]


def method_lines(m, base=None):
    """Markdown lines of the method section (``m`` from :func:`method_study`)."""
    L = ["## 6. The method, validated", ""]
    if "unavailable" in m:
        return L + [f"Not run for this design: {m['unavailable']}.", ""]
    v = m["validation"]
    st = v["settings"]
    L += _psi_lines(v.get("psi", []))
    L += ["### 6.2 Statistical linearization against Monte Carlo", "",
          f"The built FMUs (stick-slip plant, QLQG/LTR compensator with its final G and IRIDF function; "
          f"LQG/LTR compensator) driven by white noise of intensity R: {st['command']}, h = "
          f"{st['step_size_s']:g} s. Predicted: the statistically linearized loop of the same compensator "
          f"(`design.prediction`, Eq. 35). Simulated: batch means with 95 % CIs (Student t). "
          f"This is the short version inside `qlqg run` ({st['seeds']} seeds x {st['duration_s']:g} s after "
          f"{st['warmup_s']:g} s warm-up, {st['batches_per_run']} batches per run): its CIs are wide; "
          f"`qlqg validate` runs the full study on Dask.", ""]
    L += _mc_table(v["points"]) + [""]
    L += _mc_verdict(v["points"]) + [""]
    full = m.get("full")
    if full and full.get("points") and full.get("design_sha256") != v.get("design_sha256"):
        L += ["A `validation/validation.json` in this directory was made for another design.json than this "
              "run's; it is not shown (run `qlqg validate` again).", ""]
    elif full and full.get("points"):
        fs = full["settings"]
        L += [f"Full `qlqg validate` found in this directory ({fs['seeds']} seeds x {fs['duration_s']:g} s per "
              f"point, {fs['batches_per_run']} batches per run):", ""]
        L += _mc_table(full["points"]) + [""] + _mc_verdict(full["points"]) + [""]
        for name in ("validation_sigma.png", "validation_hist.png"):
            fp = Path(m["validation_dir"]).parent / "validation" / name
            if fp.is_file():
                L.append(f"* figure (full): [{name}]({'validation/' + name})")
    for name, p in (m.get("figures") or {}).items():
        rel = p if base is None else Path(p).relative_to(base) if Path(p).is_relative_to(base) else p
        L.append(f"* figure (short): [{Path(p).name}]({rel})")
    L.append("")
    L += _trade_lines(m["rho_trade"], m["thresholds"])
    return L

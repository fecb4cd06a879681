"""The report's section 6 on the method itself (Psi, Monte Carlo, the rho trade), as Markdown.

:func:`method_lines` renders the result of :func:`studies.method.method_study`
(a dict of plain data) for :mod:`report.markdown`; :func:`status_lines` names a
failed or skipped study at the top of the report. Every sentence that judges a
result is computed from the numbers it judges; rows beyond the design's rho or
operating points are marked as such.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["method_lines", "status_lines"]

def status_lines(m):
    """Markdown lines naming the failed and the skipped studies (none if all ran); for the top of
    the report and for section 6."""
    L = []
    studies = (m or {}).get("studies", {})
    for name, v in studies.items():
        if v["status"] == "failed":
            L.append(f"**Study failed: {v['title']}** (`{name}`): {v['error']}. The design, FMUs, experiments "
                     f"and figures are complete; `qlqg run` exits with 1.")
    skipped = [(k, v) for k, v in studies.items() if v["status"] == "skipped"]
    if skipped:
        L.append("Skipped: " + "; ".join(f"{v['title']} (" + (v["reason"] if v.get("reason") else f"`--skip {k}`")
                                          + ")" for k, v in skipped) + ".")
    return L + [""] if L else []


def _slope(x, y):
    """Least-squares slope of log y against log x (0 where a y is 0: nothing falls there)."""
    y = np.abs(np.asarray(y, dtype=float))
    if np.any(y == 0.0):
        return 0.0
    x, y = np.log(np.asarray(x, dtype=float)), np.log(y)
    return float(np.polyfit(x, y, 1)[0])


def _beyond(marks, design_rho):
    """The table cell saying what of a row is beyond the design ("" for the design's own point)."""
    if not marks:
        return "design's"
    what = {"rho": "rho", "R": "operating points"}
    return "extrapolated beyond the design's " + " and ".join(what[k] for k in marks)


def _psi_lines(rows, design_rho=0.01, meta=None):
    """Section 6.1 from the Psi table ``rows`` (:func:`studies.validation.psi_table`) of a design of
    control weight ``design_rho``; ``meta`` its record (failed rho values)."""
    meta = meta or {}
    L = ["### 6.1 Exact QLQR: the correction term Psi (Eq. 16-17)", "",
         "Eq. (16) with Psi from Eq. (17) (for the Coulomb RIDF, Psi has one entry, "
         "Psi_22 = (X S)_22 N_c / (J_L sigma_x2^2)), solved together with Eq. (35) as a fixed point in the "
         "sigmas and Psi's factor (X S)_22, with a continuation in the size of Psi "
         "(`design.psi`, backward errors <= 1e-10 in the scaled states, or the rounding floor the loop's "
         "conditioning explains; `[design] psi = true` selects it). "
         "||Psi|| / ||C^T C||, the relative change of G and of sigma_x2 against the paper's Psi = 0, "
         f"at the design's operating points and its rho = {design_rho:g}; the rows at other rho values "
         "(for the slope over rho) are extrapolated beyond the design's rho: the LTR and the operating points "
         "redesigned at that rho, which the shipped compensator does not use:", "",
         "| rho | R | ‖Psi‖/‖CᵀC‖ | ΔG/G | Δsigma_x2/sigma_x2 | point |", "|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['rho']:g} | {r['R']:.0e} | {r['psi_ratio']:.2e} | {r['dG_rel']:.2e} | "
                 f"{r['dsigma_rel']:+.2e} | {_beyond(r.get('extrapolated', []), design_rho)} |")
    for f in meta.get("failed_rhos", []):
        L += ["", f"At rho = {f['rho']:g} (extrapolated beyond the design's rho = {design_rho:g}) the table "
                  f"has no rows: {f['error']}."]
    for f in meta.get("failed_points", []):         # one point's exact solve failed; its row says why
        L += ["", f"No row at rho = {f['rho']:g}, R = {f['R']:.0e}: {f['error']}."]
    if not rows:
        return L + [""]
    if all(r["psi_ratio"] == 0.0 for r in rows):
        return L + ["", "Psi = 0 exactly at every point: N does not depend on X (no element's describing gain "
                    "depends on sigma, e.g. T_c = 0), so the exact QLQR is the paper's CARE "
                    f"(largest ΔG/G {max(r['dG_rel'] for r in rows):.1e}).", ""]
    rhos = sorted({r["rho"] for r in rows}, reverse=True)
    Rs = sorted({r["R"] for r in rows}, reverse=True)
    by = {(r["rho"], r["R"]): r for r in rows}
    own = [r for r in rows if math.isclose(r["rho"], design_rho, rel_tol=1e-12)]
    worst = max(own, key=lambda r: r["dG_rel"], default=None)
    missing = [(q, R) for q in rhos for R in Rs if (q, R) not in by]
    if missing:
        L += ["", "No row at " + "; ".join(f"rho = {q:g}, R = {R:.0e}" for q, R in missing)
              + ": the redesign at that rho has no (admissible) fixed point there, or its exact solve failed; "
              "the slopes below use the R that every rho has."]
    Rs = [R for R in Rs if all((q, R) in by for q in rhos)]
    if len(rhos) >= 2 and Rs:
        sl_psi = [_slope(rhos, [by[(q, R)]["psi_ratio"] for q in rhos]) for R in Rs]
        sl_G = [_slope(rhos, [by[(q, R)]["dG_rel"] for q in rhos]) for R in Rs]
        # a verdict per quantity: a slope <= 0 at some R means it does not vanish there
        psi_verdict = ("Psi does vanish as rho -> 0: ‖Psi‖/‖CᵀC‖ falls" if min(sl_psi) > 0
                       else "‖Psi‖/‖CᵀC‖ does not fall with rho at every R: it goes")
        falls = [s for s in sl_G if s > 0]
        dG = [f"ΔG/G as rho^{min(falls):.2f} ... rho^{max(falls):.2f}" if falls else "ΔG/G at no R", ""]
        dG_max = max(r["dG_rel"] for r in rows)
        if dG_max < 1e-6:
            dG = ["ΔG/G stays below 1e-6 at every R and rho (Psi moves G by less than the design's tolerances)",
                  ""]
        elif len(falls) < len(sl_G):
            flat = [R for R, s in zip(Rs, sl_G) if s <= 0]
            dG[1] = "; but ΔG/G does not fall with rho at " + "; ".join(
                f"R = {R:.0e} ({100 * by[(rhos[0], R)]['dG_rel']:.1f} % at rho = {rhos[0]:g}, "
                f"{100 * by[(rhos[-1], R)]['dG_rel']:.1f} % at rho = {rhos[-1]:g})" for R in flat)
        L += ["", f"{psi_verdict} as rho^{min(sl_psi):.2f} ... rho^{max(sl_psi):.2f} "
              f"and {dG[0]} over rho = {rhos[0]:g} ... {rhos[-1]:g} "
              f"(least-squares slopes, per R; extrapolated beyond the design's rho = {design_rho:g}){dG[1]}. "
              f"Psi itself is small against CᵀC everywhere "
              f"(at most {max(r['psi_ratio'] for r in rows):.1e})"
              + (", but it acts on the x2 direction, which CᵀC does not weight, so its effect on G is not small "
                 "at small R:" if dG_max >= 1e-3 else
                 f", and so is its effect on G (ΔG/G at most {dG_max:.1e}).")]
    else:
        why = "the table has one rho only" if len(rhos) < 2 else "no R has a row at every rho"
        L += ["", f"Psi is at most {max(r['psi_ratio'] for r in rows):.1e} of CᵀC (no slope over rho: {why})."]
    if worst is not None:
        at = sorted(own, key=lambda r: -r["R"])
        fall0 = at[0]["G_psi0"][2] - at[-1]["G_psi0"][2]
        fall1 = at[0]["G_exact"][2] - at[-1]["G_exact"][2]
        L += [f"At the design's rho = {design_rho:g} the largest change is ΔG/G = {100 * worst['dG_rel']:.1f} % at "
              f"R = {worst['R']:.0e} (G_3 {worst['G_psi0'][2]:.3g} with Psi = 0, {worst['G_exact'][2]:.3g} "
              f"exact)."]
        if len(at) >= 2 and fall0 != 0:
            L[-1] += (f" From R = {at[0]['R']:.0e} to {at[-1]['R']:.0e}, G_3 falls by {fall0:.3g} with Psi = 0 "
                      f"(the design's gains, Table 1) and by {fall1:.3g} with Psi: {100 * (1 - fall1 / fall0):.0f} % "
                      f"of that fall of G_3 at small R comes from neglecting Psi.")
    return L + [""]


def _v(x):
    """A table value as ``.4g``, or ``none`` where it is missing (null in validation.json)."""
    return "none" if x is None else f"{x:.4g}"


def _ci(q):
    return f"{_v(q['mean'])} [{_v(q['ci95'][0])}, {_v(q['ci95'][1])}]"


def _error_cell(p):
    """The error column: a number only where a prediction and a finite estimate both exist."""
    if p.get("prediction", "ok") != "ok":
        return "not judged (no stationary prediction)"
    e = p["rel_error"]["sigma_x2"]
    if e is None:
        return "not judged"
    return f"{100 * e:+.1f} %" + ("" if p["within_ci"]["sigma_x2"] else " (outside CI)")


def _mc_table(points):
    L = ["| compensator | R | sigma_x2 predicted | simulated [95 % CI] | error | N_c predicted | "
         "N_c simulated [95 % CI] | P(x2 = 0) |", "|---|---|---|---|---|---|---|---|"]
    for p in points:
        beyond = " (not one of the design's operating points)" if p.get("extrapolated") else ""
        stuck = p.get("prediction", "ok") == "stuck"
        pred = "none: the linearized load sticks" if stuck else _v(p["predicted"]["sigma_x2"])
        L.append(f"| {'QLQG/LTR' if p['controller'] == 'qlqg' else 'LQG/LTR'} | {p['R']:.0e}{beyond} | "
                 f"{pred} | {_ci(p['simulated']['sigma_x2'])} | {_error_cell(p)} | "
                 f"{_v(p['predicted']['describing_gain'])} | {_ci(p['simulated']['describing_gain'])} | "
                 f"{100 * p['zero_fraction']:.1f} % |")
    for p in points:
        if p.get("prediction", "ok") != "ok":
            why = p["prediction_reason"]
            L += ["", f"{why[:1].upper()}{why[1:]}; the row shows what the co-simulation does, and nothing is "
                      "judged from it."]
    return L


def _by_controller(left_out):
    """``[(controller, ([R, ...], the first reason))]`` of the points left out of a validation."""
    out = {}
    for x in left_out:
        Rs, _ = out.setdefault(x["controller"], ([], x["reason"]))
        Rs.append(x["R"])
    return list(out.items())


def _mc_verdict(points):
    # only points with a prediction and finite estimates are judged (the table says why the others are not)
    points = [p for p in points if p.get("prediction", "ok") == "ok" and p["rel_error"]["sigma_x2"] is not None]
    stick = [p for p in points if p["zero_fraction"] >= 0.01]
    free = [p for p in points if p["zero_fraction"] < 0.01]
    L = []
    if free:
        e = max(abs(p["rel_error"]["sigma_x2"]) for p in free)
        errN = [abs(p["rel_error"]["describing_gain"]) for p in free if p["rel_error"]["describing_gain"] is not None]
        inside = sum(p["within_ci"]["sigma_x2"] for p in free)
        insideN = sum(bool(p["within_ci"]["describing_gain"]) for p in free)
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


def _trade_lines(rows, thr, design_rho=0.01, bounds=None):
    from design.specs import SpecBounds

    b = SpecBounds.from_dict(bounds) if bounds is not None else SpecBounds()
    thr = thr or {}
    L = ["### 6.3 The rho trade (spec 3 after recovery)", "",
         "The LTR gain at each rho (CARE on the section 4.1 plant, the design's H), the recovered loop "
         "(Fig. 6) from the design library, and the peak torque of a 50 deg step co-simulated with the "
         "built LQG/LTR compensator FMU (its tunable G set to that rho's gain) and the stick-slip plant. "
         f"The design's rho is {design_rho:g}; the other rows are extrapolated beyond the design's rho "
         "(the shipped compensators keep the design's gain):", "",
         f"| rho | G | crossover [rad/s] | max\\|S\\| (w <= {b.sensitivity_up_to_rad_s:g}) [dB] (spec 3 < "
         f"{b.sensitivity_bound_dB:g}) | max\\|T/(1+T)\\| (w >= {b.complementary_sensitivity_from_rad_s:g}) [dB] "
         f"(spec 4 < {b.complementary_sensitivity_bound_dB:g}) | peak \\|u\\| 50 deg [N.m] | overshoot [%] |",
         "|---|---|---|---|---|---|---|"]
    for r in rows:
        label = f"{r['rho']:g}" + (" (extrapolated)" if r.get("extrapolated") else " (the design's)")
        if "error" in r:
            L.append(f"| {label} | failed: {r['error']} | | | | | |")
            continue
        G = ", ".join(f"{g:.4g}" for g in r["G"])
        L.append(f"| {label} | [{G}] | {r['crossover_rad_s']:.3g} | {r['S_1_db']:.2f} "
                 f"{'pass' if r['spec3_pass'] else 'FAIL'} | {r['T_100_db']:.2f} {'pass' if r['spec4_pass'] else 'FAIL'} "
                 f"| {_step_cells(r)} |")
    ok = [r for r in rows if "error" not in r]
    a, b = thr.get("spec3_rho_max"), thr.get("spec4_rho_min")
    ref = next((r for r in ok if not r.get("extrapolated")), ok[0] if ok else None)
    meet = next((r for r in ok if r["spec3_pass"]), None)
    if _diverged(meet) or _diverged(ref):
        meet = None                         # no torque to compare with a diverged step's
    L.append("")
    where = (f" (Brent's method on the specs' margins over rho = {thr['lo']:g} ... {thr['hi']:g}, extrapolated "
             f"beyond the design's rho = {design_rho:g})" if "lo" in thr else " (Brent's method on the specs' margins)")
    if "error" in thr:
        L.append(f"The rho bounds of specs 3 and 4 could not be found: {thr['error']}.")
    elif a is not None and b is not None:
        both = a >= b
        L.append(f"Spec 3 holds after recovery for rho <= {a:.4g}, spec 4 for rho >= {b:.4g}{where}"
                 + (f": both hold only for rho in [{b:.4g}, {a:.4g}], a window "
                    f"{100 * (a / b - 1):.2f} % wide in rho with both margins near 0 dB: no rho meets both with "
                    f"a margin. " if both else ": no rho meets both. ")
                 + (f"Meeting spec 3 costs roll-off and torque: at rho = {meet['rho']:g} spec 3 passes, spec 4 "
                    f"{'passes' if meet['spec4_pass'] else 'fails'} ({meet['T_100_db']:.2f} dB), and the peak torque "
                    f"of a 50 deg step is {meet['peak_u_Nm'] / ref['peak_u_Nm']:.1f} times that of rho = {ref['rho']:g} "
                    f"({meet['peak_u_Nm']:.3g} against {ref['peak_u_Nm']:.3g} N.m)." if meet and ref else ""))
    else:
        def bound(v, spec, side):
            return f"spec {spec} for rho {side} {v:.4g}" if v is not None else f"spec {spec}'s bound is not crossed"
        L.append(f"Searched by Brent's method on the specs' margins over rho = {thr.get('lo', 0):g} ... "
                 f"{thr.get('hi', 0):g}, a wider range than the table's (extrapolated beyond the design's rho = "
                 f"{design_rho:g}): {bound(a, 3, '<=')}, {bound(b, 4, '>=')}.")
    return L + [""]


def _diverged(row):
    return row is not None and row.get("status") == "diverged"


def _step_cells(r):
    """The peak-torque and overshoot cells of a rho-trade row: ``diverged`` (with the sliding plant's
    largest real part, the reason) for a step that diverged, never its numbers."""
    if _diverged(r):
        s = r.get("sliding_max_real")
        why = f" (the loop on the sliding plant: largest real part {s:+.3g} 1/s)" if s is not None and s > 0 else ""
        return f"diverged{why} | diverged"
    return f"{r['peak_u_Nm']:.3g} | {r['overshoot_pct']:.1f}"


def _not_run(m, name, heading):
    """The heading and one line for a study that was skipped or failed, else None."""
    st = m.get("studies", {}).get(name, {"status": "done"})
    if st["status"] == "skipped":
        if st.get("reason"):
            return [heading, "", f"Skipped: {st['reason']}.", ""]
        return [heading, "", f"Skipped (`qlqg run --skip {name}`).", ""]
    if st["status"] == "failed":
        return [heading, "", f"**This study failed**: {st['error']}.", ""]
    return None


def _mc_lines(m, base):
    v = m["validation"]
    st = v["settings"]
    L = ["### 6.2 Statistical linearization against Monte Carlo", ""]
    status = m.get("studies", {}).get("montecarlo", {"status": "done"})
    if status["status"] == "failed":
        L += [f"**This study failed**: {status['error']}. The runs that finished:", ""]
    Rs = sorted({p["R"] for p in v["points"]}, reverse=True)
    own = all(not p.get("extrapolated") for p in v["points"])
    L += [f"The built FMUs (stick-slip plant, QLQG/LTR compensator with its final G and IRIDF function; "
          f"LQG/LTR compensator) driven by white noise of intensity R: {st['command']}, h = "
          f"{st['step_size_s']:g} s, at R = {', '.join(f'{r:.0e}' for r in Rs)}"
          + (" (the design's largest, middle and smallest operating points)" if own else "")
          + ". Predicted: the statistically linearized loop of the same compensator "
          f"(`design.prediction`, Eq. 35). Simulated: batch means with 95 % CIs (Student t). "
          f"This is the short version inside `qlqg run` ({st['seeds']} seeds x {st['duration_s']:g} s after "
          f"{st['warmup_s']:g} s warm-up, {st['batches_per_run']} batches per run): its CIs are wide; "
          f"`qlqg validate` runs the full study on Dask.", ""]
    L += _mc_table(v["points"]) + [""]
    for c, xs in _by_controller(v.get("left_out", [])):     # not run: no stationary prediction to check
        L += [f"Left out: {'QLQG/LTR' if c == 'qlqg' else 'LQG/LTR'} at R = {', '.join(f'{x:.0e}' for x in xs[0])}; "
              f"the first: {xs[1]}.", ""]
    L += _mc_verdict(v["points"]) + [""]
    for name, p in (m.get("figures") or {}).items():
        rel = p if base is None else Path(p).relative_to(base) if Path(p).is_relative_to(base) else p
        L.append(f"* figure (short): [{Path(p).name}]({rel})")
    return L + [""]


def _full_lines(m):
    full = m.get("full")
    sha = m.get("design_sha256") or (m.get("validation") or {}).get("design_sha256")
    if not (full and full.get("points")):
        return []
    if full.get("design_sha256") != sha:
        return ["A `validation/validation.json` in this directory was made for another design.json than this "
                "run's; it is not shown (run `qlqg validate` again).", ""]
    fs = full["settings"]
    L = [f"Full `qlqg validate` found in this directory ({fs['seeds']} seeds x {fs['duration_s']:g} s per "
         f"point, {fs['batches_per_run']} batches per run):", ""]
    L += _mc_table(full["points"]) + [""] + _mc_verdict(full["points"]) + [""]
    for name in ("validation_sigma.png", "validation_hist.png"):
        fp = Path(m.get("full_dir") or "validation") / name
        if fp.is_file():
            L.append(f"* figure (full): [{name}]({'validation/' + name})")
    return L + ([""] if L[-1] else [])


def method_lines(m, base=None):
    """Markdown lines of the method section (``m`` from :func:`method_study`)."""
    L = ["## 6. The method, validated", ""]
    if "unavailable" in m:
        return L + [f"Not run for this design: {m['unavailable']}.", ""]
    L += status_lines(m)
    rho0 = m.get("design_rho", 0.01)
    h61 = "### 6.1 Exact QLQR: the correction term Psi (Eq. 16-17)"
    L += _not_run(m, "psi", h61) or _psi_lines(m.get("psi") or [], rho0, m.get("psi_study"))
    if m.get("validation") is not None:
        L += _mc_lines(m, base)
    else:
        L += _not_run(m, "montecarlo", "### 6.2 Statistical linearization against Monte Carlo") or []
    L += _full_lines(m)
    h63 = "### 6.3 The rho trade (spec 3 after recovery)"
    if m.get("rho_trade") is not None:
        st = m.get("studies", {}).get("rho-trade", {"status": "done"})
        L += _trade_lines(m["rho_trade"], m.get("thresholds"), rho0, m.get("spec_bounds"))
        if st["status"] == "failed":
            L += [f"**This study failed**: {st['error']}.", ""]
    else:
        L += _not_run(m, "rho-trade", h63) or []
    return L

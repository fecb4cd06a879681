"""The report's section 6 on the method itself (Psi, Monte Carlo, the rho trade), as Markdown.

:func:`method_lines` renders the result of :func:`qlqg.studies.method.method_study`
(a dict of plain data) for :mod:`qlqg.report.markdown`; :func:`status_lines` names a
failed or skipped study at the top of the report. Every sentence that judges a
result is computed from the numbers it judges; rows beyond the design's rho or
operating points are marked as such.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["method_lines", "status_lines", "DG_FLOOR", "SMALL", "fall_with_rho", "psi_trend_sentence",
           "psi_size_sentence", "fall_sentence", "stuck_share_sentence", "spec3_cost_sentence", "trade_sentence",
           "which_points_text"]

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


#: ΔG/G at or below this is zero to the design's tolerances (Psi moves G by less than the
#: iterations resolve): no fall or rise with rho is read from such values.
DG_FLOOR = 1e-6
#: The floor as the text prints it ("1e-6": not to be read as an R such as 1e-06).
_FLOOR_TEXT = f"{DG_FLOOR:.0e}".replace("e-0", "e-")
#: "Small" in section 6.1's verdicts: below 1 % (of CᵀC for Psi, of G or any of its components for ΔG).
SMALL = 0.01


def _slope(x, y):
    """Least-squares slope of log y against log x (NaN with fewer than two positive y)."""
    x, y = np.asarray(x, dtype=float), np.abs(np.asarray(y, dtype=float))
    keep = y > 0.0
    if np.count_nonzero(keep) < 2:
        return math.nan
    return float(np.polyfit(np.log(x[keep]), np.log(y[keep]), 1)[0])


def fall_with_rho(rhos, values, floor=0.0):
    """How ``values`` (at ``rhos``, descending) change as rho -> 0: ``(kind, slope)``.

    ``kind`` is ``"falls"`` (the value at the smallest rho is below the one at the largest, and
    the least-squares slope of log value over log rho through the values above ``floor`` is
    positive; a value at or below ``floor`` counts as zero, so a fall to it is a fall),
    ``"rises"`` (it does not fall), or ``"floor"`` (every value is at or below ``floor``:
    nothing to read). ``slope`` is that least-squares exponent (NaN with fewer than two
    values above the floor).
    """
    v = np.abs(np.asarray(values, dtype=float))
    above = v > floor
    if not np.any(above):
        return "floor", math.nan
    slope = _slope(np.asarray(rhos, dtype=float)[above], v[above])
    first, last = v[0] if above[0] else 0.0, v[-1] if above[-1] else 0.0
    falls = last < first and (math.isnan(slope) or slope > 0)
    return ("falls" if falls else "rises"), slope


def _exponents(slopes) -> str:
    fin = [q for q in slopes if not math.isnan(q)]
    if not fin:
        return "rho^n (too few values above the floor for n)"
    lo, hi = f"rho^{min(fin):.2f}", f"rho^{max(fin):.2f}"
    return lo if lo == hi else f"{lo} ... {hi}"


def psi_trend_sentence(rhos, by, Rs, design_rho) -> str:
    """The slopes of ‖Psi‖/‖CᵀC‖ and ΔG/G over rho at each R, in words (``by[(rho, R)]`` a Psi row)."""
    psi = {R: fall_with_rho(rhos, [by[(q, R)]["psi_ratio"] for q in rhos]) for R in Rs}
    dG = {R: fall_with_rho(rhos, [by[(q, R)]["dG_rel"] for q in rhos], DG_FLOOR) for R in Rs}
    where = lambda sel: ", ".join(f"{R:.0e}" for R in sel)  # noqa: E731
    down = [R for R in Rs if psi[R][0] == "falls"]
    text = ("Psi does vanish as rho -> 0: ‖Psi‖/‖CᵀC‖ falls at every R" if len(down) == len(Rs) else
            f"‖Psi‖/‖CᵀC‖ does not fall with rho at R = {where([R for R in Rs if R not in down])}"
            + (f"; it falls at R = {where(down)}" if down else ""))
    if down:
        text += f", as {_exponents([psi[R][1] for R in down])}"
    parts = []
    falls = [R for R in Rs if dG[R][0] == "falls"]
    if falls:
        parts.append(f"ΔG/G falls at R = {where(falls)} (as {_exponents([dG[R][1] for R in falls])}, fitted through "
                     f"the values above {_FLOOR_TEXT})")
    rises = [R for R in Rs if dG[R][0] == "rises"]
    if rises:
        parts.append("ΔG/G does not fall with rho at " + "; ".join(
            f"R = {R:.0e} ({100 * by[(rhos[0], R)]['dG_rel']:.3g} % at rho = {rhos[0]:g}, "
            f"{100 * by[(rhos[-1], R)]['dG_rel']:.3g} % at rho = {rhos[-1]:g})" for R in rises))
    flat = [R for R in Rs if dG[R][0] == "floor"]
    if flat:
        parts.append(f"ΔG/G is at most {_FLOOR_TEXT} (zero to the design's tolerances) at every rho at "
                     f"R = {where(flat)}")
    return (f"{text}; " + "; ".join(parts) + f" (over rho = {rhos[0]:g} ... {rhos[-1]:g}, least-squares slopes per R; "
            f"extrapolated beyond the design's rho = {design_rho:g}).")


def psi_size_sentence(rows, own, design_rho=0.01) -> str:
    """How large Psi and its effect on G are, judged against :data:`SMALL`.

    ``rows``: every row of the Psi table; ``own``: those at the design's rho. The effect on G
    is small only if ΔG/G and the largest relative change of one component of G stay below
    :data:`SMALL` at the design's rho (a norm can hide a large change of a small component).
    """
    big = max(rows, key=lambda r: r["psi_ratio"])
    text = f"Psi is at most {big['psi_ratio']:.1e} of CᵀC (at rho = {big['rho']:g}, R = {big['R']:.0e}"
    if own and big not in own:
        text += f"; at the design's rho at most {max(r['psi_ratio'] for r in own):.1e}"
    text += "): " + ("small" if big["psi_ratio"] < SMALL else "not small") + f" (small: below {100 * SMALL:g} %)"
    if not own:
        return text + "."
    worst = max(own, key=lambda r: r["dG_rel"])
    comp = [(abs(e - g) / abs(g) if g != 0 else (0.0 if e == g else math.inf), i)
            for i, (g, e) in enumerate(zip(worst["G_psi0"], worst["G_exact"]))]
    c, i = max(comp)
    small = worst["dG_rel"] < SMALL and c < SMALL
    text += (f". At the design's rho = {design_rho:g} the largest change is ΔG/G = {100 * worst['dG_rel']:.3g} % "
             f"at R = {worst['R']:.0e}, and its largest in one component is G_{i + 1}'s: {worst['G_psi0'][i]:.3g} with "
             f"Psi = 0, {worst['G_exact'][i]:.3g} exact ({100 * c:.3g} %): its effect on G is "
             + ("small" if small else "not small") + f" (small: both below {100 * SMALL:g} %)")
    if not small and big["psi_ratio"] < SMALL:
        text += "; Psi acts on the x2 direction, which CᵀC does not weight"
    return text + "."


def fall_sentence(R_hi, R_lo, g0_hi, g0_lo, g1_hi, g1_lo, index=2) -> str:
    """How much of the fall of G_i from ``R_hi`` to ``R_lo`` (Table 1's, Psi = 0) neglecting Psi makes.

    ``g0_*`` with Psi = 0, ``g1_*`` exact. A fall with Psi = 0 that is a rise with Psi comes
    from neglecting Psi entirely; a larger fall with Psi is one that Psi = 0 understates.
    """
    n = f"G_{index + 1}"
    fall0, fall1 = g0_hi - g0_lo, g1_hi - g1_lo
    def moves(f):
        return f"falls by {f:.3g}" if f > 0 else f"rises by {-f:.3g}" if f < 0 else "does not change"
    head = (f"From R = {R_hi:.0e} to {R_lo:.0e}, {n} {moves(fall0)} with Psi = 0 (the design's gains, Table 1) and "
            f"{moves(fall1)} with Psi")
    if fall0 <= 0:
        return head + "."
    if fall1 <= 0:
        return head + f": the whole fall of {n} at small R comes from neglecting Psi."
    share = 1.0 - fall1 / fall0
    if share >= 0:
        return head + f": {100 * share:.0f} % of that fall of {n} at small R comes from neglecting Psi."
    return head + f": neglecting Psi understates the fall of {n} by {-100 * share:.0f} %."


def _beyond(marks, design_rho):
    """The table cell saying what of a row is beyond the design ("" for the design's own point)."""
    if not marks:
        return "design's"
    what = {"rho": "rho", "R": "operating points"}
    return "extrapolated beyond the design's " + " and ".join(what[k] for k in marks)


def _psi_lines(rows, design_rho=0.01, meta=None):
    """Section 6.1 from the Psi table ``rows`` (:func:`qlqg.studies.validation.psi_table`) of a design of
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
    missing = [(q, R) for q in rhos for R in Rs if (q, R) not in by]
    if missing:
        L += ["", "No row at " + "; ".join(f"rho = {q:g}, R = {R:.0e}" for q, R in missing)
              + ": the redesign at that rho has no (admissible) fixed point there, or its exact solve failed; "
              "the slopes below use the R that every rho has."]
    Rs = [R for R in Rs if all((q, R) in by for q in rhos)]
    if len(rhos) >= 2 and Rs:
        L += ["", psi_trend_sentence(rhos, by, Rs, design_rho) + " " + psi_size_sentence(rows, own, design_rho)]
    else:
        why = "the table has one rho only" if len(rhos) < 2 else "no R has a row at every rho"
        L += ["", f"No slope over rho: {why}. " + psi_size_sentence(rows, own, design_rho)]
    if len(own) >= 2:
        at = sorted(own, key=lambda r: -r["R"])
        L[-1] += " " + fall_sentence(at[0]["R"], at[-1]["R"], at[0]["G_psi0"][2], at[-1]["G_psi0"][2],
                                     at[0]["G_exact"][2], at[-1]["G_exact"][2])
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


def _num(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _by_controller(left_out):
    """``[(controller, ([R, ...], the first reason))]`` of the points left out of a validation."""
    out = {}
    for x in left_out:
        Rs, _ = out.setdefault(x["controller"], ([], x["reason"]))
        Rs.append(x["R"])
    return list(out.items())


def _mc_verdict(points):
    """The sentences under the Monte Carlo table: how close the prediction is where the load slides,
    and how it degrades where it sticks, each computed from the points it speaks of (a relative
    error that is None or not finite, a failed or degenerate prediction, is left out and named)."""
    points = [p for p in points if p.get("prediction", "ok") == "ok"]   # the table says why the others are not
    stick = [p for p in points if p["zero_fraction"] >= 0.01]
    free = [p for p in points if p["zero_fraction"] < 0.01]
    name = lambda p: f"{'QLQG/LTR' if p['controller'] == 'qlqg' else 'LQG/LTR'} R = {p['R']:.0e}"  # noqa: E731
    L = []
    if free:
        errS = [abs(p["rel_error"]["sigma_x2"]) for p in free if _num(p["rel_error"]["sigma_x2"])]
        errN = [abs(p["rel_error"]["describing_gain"]) for p in free if _num(p["rel_error"]["describing_gain"])]
        inside = sum(bool(p["within_ci"]["sigma_x2"]) for p in free)
        insideN = sum(bool(p["within_ci"]["describing_gain"]) for p in free)
        sigma = (f"of sigma_x2 is within {100 * max(errS):.1f} % ({inside} of {len(free)} predictions inside the "
                 f"95 % CI)" if errS else "of sigma_x2 has no finite error to show")
        gain = (f"of the friction's describing gain within {100 * max(errN):.1f} % ({insideN} of {len(free)} "
                f"inside the CI)" if errN else
                f"the friction's describing gain is 0 as predicted ({insideN} of {len(free)} inside the CI)")
        L.append(f"Where the load (almost) never rests (P(x2 = 0) < 1 %, {_points(len(free))}), the prediction "
                 f"{sigma} and {gain}.")
    if stick:
        pts = sorted(stick, key=lambda q: q["zero_fraction"])
        per = "; ".join(
            f"{name(p)}, P(x2 = 0) = {100 * p['zero_fraction']:.0f} %: sigma_x2 "
            + (f"{100 * p['rel_error']['sigma_x2']:+.1f} %" if _num(p["rel_error"]["sigma_x2"]) else "n/a")
            + f"{'' if p['within_ci']['sigma_x2'] else ' (outside CI)'}, describing gain "
            + (f"{100 * p['rel_error']['describing_gain']:+.0f} %" if _num(p["rel_error"]["describing_gain"])
               else "n/a") for p in pts)
        L.append(f"Where the load sticks (P(x2 = 0) >= 1 %, {_points(len(stick))}): {per}. "
                 + stuck_share_sentence(pts) + " The Gaussian RIDF sqrt(2/pi) T_c/sigma assumes a speed that "
                 f"never rests; the measured x2 has an atom at 0 (P(x2 = 0) = "
                 f"{_pct_span(100 * pts[0]['zero_fraction'], 100 * pts[-1]['zero_fraction'])} %).")
    return L


def _points(n) -> str:
    """``"1 point"``, ``"4 points"``."""
    return f"{n} point" + ("" if n == 1 else "s")


def _pct_span(lo, hi, spec=".0f") -> str:
    """``"90 ... 91"``, or one number where both print alike."""
    a, b = format(lo, spec), format(hi, spec)
    return a if a == b else f"{a} ... {b}"


def stuck_share_sentence(points) -> str:
    """Whether the prediction's errors grow with the stuck share, and which degrades more.

    ``points`` sorted by ``zero_fraction``; only the points with both errors finite speak.
    "Grows with the stuck share": each |error| at least the one before it (two points or
    more; with one there is no trend); "the describing gain first": its |error| the larger
    at every point.
    """
    both = [p for p in points if _num(p["rel_error"]["sigma_x2"]) and _num(p["rel_error"]["describing_gain"])]
    if not both:
        return "The errors are not judged (no point has both a finite sigma_x2 and describing-gain error)."
    eS = [abs(p["rel_error"]["sigma_x2"]) for p in both]
    eN = [abs(p["rel_error"]["describing_gain"]) for p in both]
    if len(both) < 2:
        trend = "One point: no trend with the stuck share is judged"
    elif all(b >= a for a, b in zip(eS, eS[1:])) and all(b >= a for a, b in zip(eN, eN[1:])):
        trend = "Both errors grow with the stuck share"
    else:
        trend = "The errors do not grow monotonically with the stuck share"
    where = "at that point" if len(both) == 1 else "at every point"
    first = (f"the describing gain's is the larger {where}" if all(n > s for s, n in zip(eS, eN)) else
             f"sigma_x2's is the larger {where}" if all(s > n for s, n in zip(eS, eN)) else
             "the two errors are equal there" if len(both) == 1 else "neither error is the larger at every point")
    return f"{trend}; {first}."


def _trade_lines(rows, thr, design_rho=0.01, bounds=None, integral=False):
    from design.specs import SpecBounds
    from qlqg.report.format import compensator_label

    b = SpecBounds.from_dict(bounds) if bounds is not None else SpecBounds()
    thr = thr or {}
    L = ["### 6.3 The rho trade (spec 3 after recovery)", "",
         "The LTR gain at each rho (CARE on the section 4.1 plant, the design's H), the recovered loop "
         "(Fig. 6) from the design library, and the peak torque of a 50 deg step co-simulated with the "
         f"built {compensator_label('lqg', integral)} compensator FMU (its tunable G set to that rho's gain) and "
         "the stick-slip plant. "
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
    L += ["", trade_sentence(rows, thr, design_rho), ""]
    return L


def _trade_diverged(r) -> bool:
    """A rho-trade row whose 50 deg step diverged (``qlqg.studies.rho_trade`` marks it so, with no
    torque or overshoot), or has no torque or overshoot to price."""
    return r.get("status") == "diverged" or not _num(r.get("peak_u_Nm")) or not _num(r.get("overshoot_pct"))


def spec3_cost_sentence(meet, ref) -> str:
    """What meeting spec 3 costs: ``meet`` the first row (largest rho) where spec 3 passes, ``ref``
    the design's own row. Roll-off is lost if spec 4 passes at ``ref`` and fails at ``meet``;
    torque costs if the peak torque at ``meet`` is the larger. A diverged step is no torque."""
    if meet is ref:
        return f"Spec 3 already holds at the design's rho = {ref['rho']:g}."
    bad = [r for r in (meet, ref) if _trade_diverged(r)]
    spec4 = (f"spec 4 {'passes' if meet['spec4_pass'] else 'fails'} there ({meet['T_100_db']:.2f} dB; "
             f"{'passes' if ref['spec4_pass'] else 'fails'} at rho = {ref['rho']:g}, {ref['T_100_db']:.2f} dB)")
    text = f"At rho = {meet['rho']:g} spec 3 passes and {spec4}"
    lost = ref["spec4_pass"] and not meet["spec4_pass"]
    if bad:
        return (text + "; the torque it costs is not judged (the 50 deg step at rho = "
                + " and ".join(f"{r['rho']:g}" for r in bad) + " diverged)"
                + (": meeting spec 3 costs roll-off (spec 4)." if lost else "."))
    ratio = meet["peak_u_Nm"] / ref["peak_u_Nm"]
    text += (f"; the peak torque of a 50 deg step is {ratio:.3g} times that of rho = {ref['rho']:g} "
             f"({meet['peak_u_Nm']:.3g} against {ref['peak_u_Nm']:.3g} N.m)")
    costs = [c for c, yes in (("roll-off (spec 4)", lost), ("torque", ratio > 1.0)) if yes]
    return text + (": meeting spec 3 costs " + " and ".join(costs) + "." if costs else
                   ": meeting spec 3 costs neither roll-off nor torque here.")


def trade_sentence(rows, thr, design_rho=0.01) -> str:
    """The rho bounds of specs 3 and 4 (Brent's method) and what meeting spec 3 costs, in words."""
    thr = thr or {}
    ok = [r for r in rows if "error" not in r]
    a, b = thr.get("spec3_rho_max"), thr.get("spec4_rho_min")
    ref = next((r for r in ok if not r.get("extrapolated")), ok[0] if ok else None)
    meet = next((r for r in ok if r["spec3_pass"]), None)
    where = (f" (Brent's method on the specs' margins over rho = {thr['lo']:g} ... {thr['hi']:g}, extrapolated "
             f"beyond the design's rho = {design_rho:g})" if "lo" in thr else " (Brent's method on the specs' margins)")
    if "error" in thr:
        return f"The rho bounds of specs 3 and 4 could not be found: {thr['error']}."
    if a is not None and b is not None:
        text = (f"Spec 3 holds after recovery for rho <= {a:.4g}, spec 4 for rho >= {b:.4g}{where}"
                + (f": both hold only for rho in [{b:.4g}, {a:.4g}], a factor {a / b:.4g} in rho "
                   f"({100 * (a / b - 1):.3g} % wide)." if a >= b else
                   ": no rho meets both."))
        return text + (" " + spec3_cost_sentence(meet, ref) if meet and ref else "")

    def bound(v, spec, side, key):
        if v is not None:
            return f"spec {spec} holds for rho {side} {v:.4g}"
        states = {bool(r[key]) for r in ok}
        state = ("holds" if states == {True} else "fails" if states == {False} else "passes and fails")
        return f"spec {spec} {state} at every rho of the table (its bound is not crossed in the range)"
    return (f"Searched by Brent's method on the specs' margins over rho = {thr.get('lo', 0):g} ... "
            f"{thr.get('hi', 0):g}, a wider range than the table's (extrapolated beyond the design's rho = "
            f"{design_rho:g}): {bound(a, 3, '<=', 'spec3_pass')}, {bound(b, 4, '>=', 'spec4_pass')}.")


def which_points_text(Rs, design_R) -> str:
    """``" (the design's largest, middle and smallest operating points)"`` if ``Rs`` (descending) are
    those of ``design_R``; else what they are among the design's points ("" without ``design_R``)."""
    if not design_R:
        return ""
    dR = sorted((float(r) for r in design_R), reverse=True)
    middle = {dR[(len(dR) - 1) // 2], dR[len(dR) // 2]}
    if len(Rs) == 3 and Rs[0] == dR[0] and Rs[-1] == dR[-1] and Rs[1] in middle:
        return " (the design's largest, middle and smallest operating points)"
    return f" ({len(Rs)} of the design's {len(dR)} operating points)"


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
    which = which_points_text(Rs, m.get("design_R")) if own else ""
    kind = {"native": "native FMUs (the C twins in `native/`: ", "pythonfmu": "pythonfmu FMUs ("}.get(m.get("fmus"),
                                                                                                "FMUs (")
    L += [f"The built {kind}stick-slip plant, QLQG/LTR compensator with its final G and IRIDF function; "
          f"LQG/LTR compensator) driven by white noise of intensity R: {st['command']}, h = "
          f"{st['step_size_s']:g} s, at R = {', '.join(f'{r:.0e}' for r in Rs)}"
          + which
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


def method_lines(m, base=None, integral=False):
    """Markdown lines of the method section (``m`` from :func:`qlqg.studies.method.method_study`); ``integral``:
    the design has integral action (its compensators are named "... + integral")."""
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
        L += _trade_lines(m["rho_trade"], m.get("thresholds"), rho0, m.get("spec_bounds"), integral)
        if st["status"] == "failed":
            L += [f"**This study failed**: {st['error']}.", ""]
    else:
        L += _not_run(m, "rho-trade", h63) or []
    return L

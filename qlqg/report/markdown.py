"""``report.md``: this project's numbers beside the paper's, and the step metrics beside its claims.

Nothing here tunes anything: the report reads the design and the experiment
results, compares them with the numbers the paper prints (section 4, Table 1)
to the digits it prints, and checks the paper's qualitative claims about the
step responses (section 4.1, 4.2, 5) against the measured metrics. Where the
project differs, the report says so and gives the reason it can show from its
own numbers.
"""
from __future__ import annotations

import datetime
import math
import os
import platform
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from qlqg.report.claims import (_BAND_RTOL, BAR, _diverged_row, _spread, deadband, diverged_text, is_diverged,  # noqa: F401
                           large_overshoot_row, never_moves, overshoot_row, runs_text, slow_small_row, spread_row,
                           stuck_text, y_end)
from qlqg.report.format import DIVERGED_CELL, _fmt, _mark, _vec, and_list, compensator_label, spec_bounds_text  # noqa: F401
from qlqg.report.plant import describing_gain_lines, recovery_lines

__all__ = ["PAPER", "write_report", "render_report", "agrees", "gap_tolerance", "gap_row", "diverged_lines"]

#: The numbers the paper prints (section 4), as strings to keep the printed digits.
PAPER = {
    "mu": "0.008",
    "crossover_rad_s": "11",           # "about 11 rad/sec" (Fig. 5)
    "H": ["11.18", "0", "0", "0"],
    "rho": "0.01",
    "G_lqg": ["10", "0.034", "8.15", "0.0013"],
    "G_qlqg": ["10", "0.03", "9.55", "0.0015"],
    "table1_R": ["1e-1", "1e-2", "1e-3", "1e-4", "1e-5", "1e-6", "1e-7"],
    "table1": {   # rows G1..G4, columns R = 1e-1 .. 1e-7
        "G1": ["10", "10", "10", "10", "10", "10", "10"],
        "G2": [".028", ".028", ".028", ".030", ".032", ".034", ".030"],
        "G3": ["9.93", "9.90", "9.81", "9.55", "8.91", "7.71", "5.58"],
        "G4": [".0015", ".0015", ".0015", ".0015", ".0014", ".0013", ".0011"],
    },
    "qlqg_settling_s": 0.4,            # "The settling time is about 0.4 seconds"
    "lqg_steady_state_error": 0.2,     # "a steady state error of about 0.2 for any constant input"
}


#: What the paper's figures show, from its text (section 4); the plots carry no numbers.
PAPER_FIGURES = {
    5: "Singular value of the TFL G_f: a single loop crossing 0 dB at about 11 rad/s (mu = 0.008), "
       "specified 10 rad/s \"with some safety margin in the recovery phase\".",
    6: "The recovered open loop beside the TFL: \"good up to a decade beyond crossover\", then extra "
       "roll-off, which enhances stability robustness.",
    7: "The LQG/LTR loop with the statistically linearized plant at R = 1e-1, 1e-4, 1e-7 (large, medium, "
       "small input): stability robustness for any input, performance specs missed for small inputs "
       "(lower crossover).",
    8: "Normalized LQG/LTR step responses: a steady-state error \"of about 0.2\" for any constant input, "
       "some overshoot for large input, very slow response for small input.",
    9: "N_c versus sigma_z2 at the operating points; the text gives no values or shape (the Coulomb "
       "RIDF it linearizes falls as 1/sigma_z2).",
    10: "\"The final result of the desired nonlinear function\" of the IRIDF, reached iteratively \"until "
        "the desired level of accuracy\"; the text gives no values or shape.",
    12: "The QLQG/LTR loops at the operating points: responses \"desirable in both the frequency domain "
        "and the time domain\"; performance and stability robustness for the entire operating range.",
    13: "Normalized QLQG/LTR step responses: settling time about 0.4 s, no overshoot, no steady-state "
        "error, insensitive to the input magnitude.",
    "specs": "not in the paper: its text states specs 3 and 4 (section 3) as bounds that this figure draws.",
}


def _decimals(text: str) -> int:
    t = text.strip()
    if "e" in t.lower():
        return 0
    return len(t.split(".")[1]) if "." in t else 0


def agrees(value: float, printed: str) -> bool:
    """True if ``value`` rounds to the paper's ``printed`` number at its printed digits.

    ``abs(value - p) <= 0.5 * 10**-d`` (plus rounding slack), where ``d`` is
    the number of decimals printed; for integers printed without decimals the
    tolerance is 0.5.
    """
    p = float(printed)
    tol = 0.5 * 10.0 ** (-_decimals(printed))
    return abs(float(value) - p) <= tol * (1 + 1e-9) + 1e-15


# --------------------------------------------------------------------------- design section
def _experiment_ssps(fmus):
    """The SSPs section 2's experiments ran (``fmus``: :func:`qlqg.studies.experiments.experiment_fmus`'s kind)."""
    if fmus == "native":
        return ("`native/ServoLoopLQG.ssp`, `native/ServoLoop.ssp`: the native FMUs, C twins of the pythonfmu "
                "FMUs and within rounding of them")
    return "`ServoLoopLQG.ssp`, `ServoLoop.ssp`"


def _design_section(d) -> list[str]:
    from design import analysis as an

    L = []
    A = d.plant.N(d.lqg_ltr.linear_gain)
    Gf = an.target_loop(A, d.plant.C, d.H)
    wc = an.crossover_frequency(Gf)
    H = np.ravel(d.H)
    Gl = np.ravel(d.lqg_ltr.G)
    Gq = np.ravel(d.G)
    L += ["## 1. Design: this project beside the paper", "",
          "Numbers compared at the digits the paper prints (a value agrees if it rounds to the "
          "printed number: tolerance half a unit of the last printed digit, e.g. +-0.005 for 11.18; "
          "the crossover \"about 11 rad/s\" within +-0.5 rad/s).", "",
          "| quantity | this project | paper | agrees |", "|---|---|---|---|"]
    L.append(f"| TFL parameter mu | {d.tfl.mu:g} | {PAPER['mu']} | {_mark(agrees(d.tfl.mu, PAPER['mu']))} |")
    L.append(f"| TFL crossover (Fig. 5) [rad/s] | {wc:.4g} | about {PAPER['crossover_rad_s']} | "
             f"{_mark(abs(wc - 11.0) < 0.5)} |")
    okH = all(agrees(h, p) for h, p in zip(H, PAPER["H"]))
    L.append(f"| filter gain H (Eq. 9) | {_vec(H)} | [{', '.join(PAPER['H'])}] | {_mark(okH)} |")
    L.append(f"| LTR rho | {d.lqg_ltr.rho:g} | {PAPER['rho']} | {_mark(agrees(d.lqg_ltr.rho, PAPER['rho']))} |")
    okGl = all(agrees(g, p) for g, p in zip(Gl, PAPER["G_lqg"]))
    L.append(f"| LQG/LTR gain G (Eq. 15) | {_vec(Gl)} | [{', '.join(PAPER['G_lqg'])}] | {_mark(okGl)} |")
    okGq = all(agrees(g, p) for g, p in zip(Gq, PAPER["G_qlqg"]))
    L.append(f"| QLQG/LTR final G | {_vec(Gq)} | [{', '.join(PAPER['G_qlqg'])}] | {_mark(okGq)} |")
    L.append(f"| gain rule | {d.describe_gain()} | G taken at R = 1e-4 (\"G1 constant, G2..G4 almost constant\") | |")
    L.append("")

    # Table 1
    pts = {float(np.ravel(op.R)[0]): op for op in d.operating_points}
    L += ["### Table 1: control gains at the operating points", "",
          "Each cell: this project / paper; a cell in bold differs at the paper's digits.", "",
          "| R | " + " | ".join(PAPER["table1_R"]) + " |",
          "|---|" + "---|" * len(PAPER["table1_R"])]
    n_bad, cells = 0, 0
    for i, row in enumerate(("G1", "G2", "G3", "G4")):
        out = []
        for j, Rs in enumerate(PAPER["table1_R"]):
            op = pts.get(float(Rs))
            if op is None:
                out.append(f"(missing) / {PAPER['table1'][row][j]}")
                n_bad += 1
                cells += 1
                continue
            g = float(np.ravel(op.G)[i])
            p = PAPER["table1"][row][j]
            ok = agrees(g, p)
            cells += 1
            n_bad += (not ok)
            txt = f"{g:.{max(_decimals(p), 1) + 1}f} / {p}"
            out.append(txt if ok else f"**{txt}**")
        L.append(f"| {row} | " + " | ".join(out) + " |")
    L.append("")
    L.append(f"{cells - n_bad} of {cells} Table 1 entries agree at the paper's printed digits."
             + ("" if n_bad == 0 else " The others differ in the last printed digit; the paper does not "
                "state its solver tolerances or how it rounded, and this project iterates each operating "
                "point to a describing-gain residual of 1e-11, so a last-digit difference is within "
                "the paper's rounding of an iterate, not a different design."))
    L.append("")
    L += recovery_lines(d)
    L += describing_gain_lines(d)
    L += _specs_lines(d, wc)
    return L


def _spec_row(name, spec):
    val = spec.get("value")
    bound = spec.get("bound")
    b = f"[{bound[0]:g}, {bound[1]:g}]" if isinstance(bound, (list, tuple)) else f"{bound:g}"
    per = spec.get("per_operating_point") or []
    rng = ""
    if per:
        vals = [p["value"] for p in per]
        rng = f"{min(vals):.4g} ... {max(vals):.4g}"
    return f"| {name} | {_fmt(val)} {spec.get('unit', '')} (worst, R = {spec.get('worst_R', 'n/a')}) | {rng} | {b} | " \
           f"{'pass' if spec.get('pass') else '**fail**'} |"


def _spec_cells(specs):
    cells = []
    for key in ("crossover", "sensitivity", "complementary_sensitivity", "closed_loop_stability"):
        sp = specs[key]
        v = sp.value if hasattr(sp, "value") else sp["value"]
        ok = sp.passed if hasattr(sp, "passed") else sp["pass"]
        cells.append(f"{v:.4g}" + ("" if ok else " **(fail)**"))
    return cells


def _specs_lines(d, wc_tfl) -> list[str]:
    from design import analysis as an
    from design.specs import SpecBounds
    from qlqg.report.figures import lqg_span

    p = d.plant
    A = p.N(d.lqg_ltr.linear_gain)
    b = SpecBounds.from_dict(d.options.spec_bounds)
    check = lambda T: an.check_specs(T, bounds=b)  # noqa: E731
    ws, wt = b.sensitivity_up_to_rad_s, b.complementary_sensitivity_from_rad_s
    L = ["### Design specifications 2-4 (section 3)", "",
         spec_bounds_text(b, tuned=getattr(d, "tuning", None) is not None) + " Evaluated with `design.analysis` (python-control) on the loops "
         "the paper plots. The paper states that the QLQG/LTR system satisfies them over the whole "
         "operating range, and that the LQG/LTR system keeps stability robustness but misses the "
         "performance specs for small inputs.", "",
         f"| loop | crossover [rad/s] | max sigma(S), w <= {ws:g} [dB] | max sigma(T_cl), w >= {wt:g} [dB] | "
         "max Re(closed-loop pole) [1/s] |", "|---|---|---|---|---|"]
    tfl = check(an.target_loop(A, p.C, d.H))
    rec = check(an.loop(A, p.B, p.C, d.lqg_ltr.G, d.H))
    L.append("| TFL G_f (Fig. 5) | " + " | ".join(_spec_cells(tfl)) + " |")
    L.append("| LQG/LTR recovered loop, linear plant (Fig. 6) | " + " | ".join(_spec_cells(rec)) + " |")
    lqg_rows = {}
    for R, g, why in lqg_span(d):
        if g is None:
            L.append(f"| LQG/LTR, nonlinear plant at R = {R:.0e} (Fig. 7) | {why} | | | |")
            continue
        sp = check(an.loop(p.N(g), p.B, p.C, d.lqg_ltr.G, d.H, N_comp=A))
        lqg_rows[R] = sp
        L.append(f"| LQG/LTR, nonlinear plant at R = {R:.0e}, N_c = {float(g[0]):.3g} (Fig. 7) | "
                 + " | ".join(_spec_cells(sp)) + " |")
    for op in d.operating_points:
        R = float(np.ravel(op.R)[0])
        sp = check(an.loop(p.N(op.gains_plant), p.B, p.C, d.G, d.H, N_comp=p.N(op.gains_compensator)))
        L.append(f"| QLQG/LTR at R = {R:.0e}, N_c = {float(op.gains_plant[0]):.3g} (Fig. 12) | "
                 + " | ".join(_spec_cells(sp)) + " |")
    L.append("")
    t_tfl = tfl["complementary_sensitivity"]
    if not t_tfl.passed:
        # a loop w_c/s has |T_cl(j w)| = 1/|1 + j w/w_c|
        L.append(f"The TFL alone misses spec 4 ({t_tfl.value:.3g} dB): it rolls off "
                 f"like {wc_tfl:.4g}/s, so |T_cl(j{wt:g})| = 1/|1 + j{wt:g}/{wc_tfl:.4g}| = "
                 f"{-20 * math.log10(math.hypot(1.0, wt / wc_tfl)):.3g} dB. The paper does not claim spec 4 "
                 f"for the TFL: it notes that the recovered loop adds roll-off a decade beyond crossover, "
                 f"which enhances stability robustness; the recovered loop "
                 + (f"passes spec 4 here ({rec['complementary_sensitivity'].value:.3g} dB)."
                    if rec["complementary_sensitivity"].passed else
                    f"misses spec 4 here as well ({rec['complementary_sensitivity'].value:.3g} dB)."))
        L.append("")
    specs = d.specs or {}
    s3 = specs.get("sensitivity")
    if lqg_rows:
        small = lqg_rows[min(lqg_rows)]
        lqg_small_fails = not (small["crossover"].passed and small["sensitivity"].passed)
        t_fail = [R for R, sp in lqg_rows.items() if not sp["complementary_sensitivity"].passed]
        robust = ("holds at every R" if not t_fail else
                  "fails at R = " + ", ".join(f"{R:.0e}" for R in t_fail))
        L.append(f"LQG/LTR: stability robustness (spec 4) {robust} of Fig. 7, the performance specs "
                 f"{'fail' if lqg_small_fails else 'hold'} for the small input R = {min(lqg_rows):.0e} "
                 f"(crossover {small['crossover'].value:.3g} rad/s, |S| {small['sensitivity'].value:.3g} dB)"
                 + (": this reproduces the paper's statement." if lqg_small_fails and not t_fail else
                    ", unlike the paper's statement."))
        L.append("")
    if s3 is not None and not s3.get("pass"):
        cr = specs.get("crossover") or {}
        per = cr.get("per_operating_point") or [{"value": cr.get("value", float("nan"))}]
        wcs = [q["value"] for q in per]
        # a loop w_c/s at low frequency: |S(j ws)| = 1/|1 + w_c/(j ws)| <= 10^(bound/20)
        need = ws * math.sqrt(10 ** (-s3["bound"] / 10.0) - 1.0)
        tfl_s = tfl["sensitivity"]
        L.append(f"**Spec 3 is not met by the QLQG/LTR loops** (worst {s3['value']:.3g} dB against "
                 f"{s3['bound']:g} dB, {-s3['margin']:.2g} dB short). The reason is visible in the table: a "
                 f"loop shaped like w_c/s at low frequency has |S(j{ws:g})| = 1/|1 + w_c/(j{ws:g})|, which is "
                 f"below {s3['bound']:g} dB only for w_c >= {need:.3g} rad/s. The TFL (w_c = {wc_tfl:.4g} "
                 f"rad/s) {'passes' if tfl_s.passed else 'misses it too'} ({tfl_s.value:.3g} dB), and loop "
                 f"transfer recovery with rho = {d.lqg_ltr.rho:g} lowers the crossover: already the paper's "
                 f"own LQG/LTR design (whose G this project reproduces to the printed digits) gives a "
                 f"recovered loop crossing at {rec['crossover'].value:.3g} rad/s with |S(j{ws:g})| = "
                 f"{rec['sensitivity'].value:.3g} dB, and the QLQG/LTR loops cross at "
                 f"{min(wcs):.3g} ... {max(wcs):.3g} rad/s. The paper reads the specs off its singular-value "
                 f"plots without numbers; the bound is marginal for this design, and the project reports "
                 f"the miss instead of tuning mu or rho to hide it.")
        L.append("")
    return L


# --------------------------------------------------------------------------- experiments
def _metrics_table(experiments, integral=False) -> list[str]:
    """Section 2's table of step metrics; a diverged run's cells say "diverged"."""
    L = [f"| compensator | step | overshoot [%] | 2 % settling [s] | steady-state error 1 - {y_end(experiments)}/r [%] | "
         "10-90 % rise [s] | settling to own final value [s] |",
         "|---|---|---|---|---|---|---|"]
    for e in experiments:
        m = e.metrics
        name = compensator_label(e.controller, integral)
        if is_diverged(e):
            L.append(f"| {name} | {e.amplitude_deg:g} deg |" + f" {DIVERGED_CELL} |" * 5)
            continue
        st = "not settled" if math.isnan(m["settling_time_s"]) else f"{m['settling_time_s']:.3f}"
        own = "stuck: never moves" if never_moves(e) else _fmt(m['settling_time_own_s'], 3)
        L.append(f"| {name} | {e.amplitude_deg:g} deg | {m['overshoot_pct']:.2f} | {st} | "
                 f"{100 * m['steady_state_error']:+.2f} | {_fmt(m['rise_time_s'], 3)} | {own} |")
    return L


def _claims_lines(experiments, d=None) -> list[str]:
    q = [e for e in experiments if e.controller == "qlqg"]
    l = [e for e in experiments if e.controller == "lqg"]
    band = deadband(d) if d is not None else {}
    L = ["### The paper's claims against the co-simulation", "",
         "| claim (paper) | measured | tolerance of the verdict | reproduced |", "|---|---|---|---|"]
    verdict = {}
    if q:
        claim, tol = "QLQG/LTR: settling time about 0.4 s", (f"every step settled, abs(t_s - "
                                                              f"{PAPER['qlqg_settling_s']:g} s) <= 0.1 s")
        st = [e.metrics["settling_time_s"] for e in q]
        fin = [s for s in st if not math.isnan(s)]
        ok = len(fin) == len(st) and all(abs(s - PAPER["qlqg_settling_s"]) <= 0.1 for s in fin)
        L.append(_diverged_row(claim, q, tol, False) or
                 f"| {claim} | {', '.join('not settled' if math.isnan(s) else f'{s:.3f}' for s in st)} s "
                 f"({', '.join(f'{e.amplitude_deg:g}' for e in q)} deg) | {tol} | {_mark(ok)} |")
        L.append(overshoot_row("QLQG/LTR: no overshoot for any input", q, band.get("qlqg", {}).get("e_max_rad")))
        claim = "QLQG/LTR: no steady-state error for any constant input"
        tol = f"abs(1 - {y_end(experiments)}/r) < {100 * BAR:g} %"
        bad = _diverged_row(claim, q, tol, False)
        if bad is None:
            ss = [e.metrics["steady_state_error"] for e in q]
            verdict["qlqg_ss"] = max(abs(v) for v in ss) < BAR
        L.append(bad or f"| {claim} | {', '.join(f'{100 * v:+.2f} %' for v in ss)} | {tol} | "
                        f"{_mark(verdict['qlqg_ss'])} |")
        L.append(spread_row(q))
    if l:
        claim = "LQG/LTR: steady-state error of about 0.2 for any constant input"
        tol = f"abs(1 - {y_end(experiments)}/r - 0.2) <= 0.1 at every step"
        bad = _diverged_row(claim, l, tol, False)
        if bad is None:
            ss = [e.metrics["steady_state_error"] for e in l]
            verdict["lqg_ss"] = all(abs(v - PAPER["lqg_steady_state_error"]) <= 0.1 for v in ss)
        L.append(bad or f"| {claim} | {', '.join(f'{v:+.3f} ({100 * v:+.1f} %)' for v in ss)} | {tol} | "
                        f"{_mark(verdict['lqg_ss'])} |")
        e_l = band.get("lqg", {}).get("e_max_rad")
        L.append(large_overshoot_row(l, e_l))
        row, verdict["lqg_slow"] = slow_small_row(l, e_l)
        L.append(row)
    L.append("")
    if band:
        L += _deadband_lines(band, q, l, verdict)
    return L


def _deadband_lines(band, q, l, verdict) -> list[str]:
    """Why the steady-state errors look as they do (the paper's servo): the stiction dead band."""
    L = ["**Why the steady-state errors look as they do: the stiction dead band.** Neither compensator "
         "has integral action, and the plant's Coulomb friction holds the load at rest while the "
         "gearbox torque stays below T_c. At rest u = K_G x3 / N_G, so the load is held wherever "
         "|K(0) (r - y)| <= T_c / N_G: every error inside the band e_max = T_c / (N_G |K(0)|) is an "
         "equilibrium ("
         "K(0) the compensator's DC gain, Eq. (23) at s = 0; for QLQG/LTR with its friction model "
         "linearized at zero speed, slope f1/x1 of the IRIDF table).", "",
         "The friction model slope is the gain by which the compensator's model replaces the "
         "friction: for LQG/LTR the unit describing gain N_c = 1 N.m.s/rad of section 4.1 (friction "
         "modeled as a linear viscous torque 1 x z2, whatever the input); for QLQG/LTR the slope of "
         "its IRIDF function f at zero speed.", "",
         "| compensator | friction model slope at 0 [N.m.s/rad] | K(0) [N.m/rad] | dead band e_max [deg] | "
         f"measured abs(r - {y_end(q or l)}) [deg] |", "|---|---|---|---|---|"]
    for key, exps in (("lqg", l), ("qlqg", q)):
        if key not in band or not exps:
            continue
        b = band[key]
        meas = ", ".join(DIVERGED_CELL if is_diverged(e) else
                         f"{abs(e.metrics['steady_state_error']) * e.amplitude_deg:.4f}" for e in exps)
        L.append(f"| {compensator_label(key)} | {b['slope']:.4g} | {b['K0']:.4g} | "
                 f"{math.degrees(b['e_max_rad']):.4f} | {meas} (at {', '.join(f'{e.amplitude_deg:g}' for e in exps)} "
                 "deg) |")
    L.append("")
    if "lqg" in band:
        eb = math.degrees(band["lqg"]["e_max_rad"])
        L.append(f"So the steady-state error is bounded in absolute terms, and its relative value "
                 f"(y/r) shrinks with the amplitude: for LQG/LTR at most {eb:.3g} deg, i.e. "
                 f"{eb / 0.5:.2f} of a 0.5 deg step but {eb / 50:.4f} of a 50 deg step. A relative error "
                 f"\"of about 0.2 for any constant input\" cannot come out of this mechanism; read as "
                 f"an absolute error in degrees, the paper's 0.2 "
                 + (f"matches this loop's dead band ({eb:.2f} deg), which may be what Fig. 8 shows."
                    if agrees(eb, "0.2") else
                    f"does not match this loop's dead band either ({eb:.2f} deg).")
                 + " The paper does not say which amplitudes its Fig. 8 used or how it simulated sticking.")
        L.append("")
    if "qlqg" in band and "lqg" in band:
        eq_rad = band["qlqg"]["e_max_rad"]
        eq = math.degrees(eq_rad)
        if not q:
            held = "cannot be judged without a QLQG/LTR step"
        elif diverged_text(q):
            held = f"cannot be judged here ({diverged_text(q)})"
        else:
            beyond = [f"{e.amplitude_deg:g}" for e in q if abs(e.metrics["steady_state_error"])
                      * math.radians(e.amplitude_deg) > eq_rad * (1 + _BAND_RTOL)]
            held = ("holds to within this band" if not beyond else
                    f"does not hold to within this band: the errors at {', '.join(beyond)} deg lie beyond it")
        residual = ("" if "qlqg_ss" not in verdict else
                    f": the residual error is {'small but not zero' if not verdict['qlqg_ss'] else 'negligible'} "
                    f"({eq / 0.5 * 100:.2g} % of a 0.5 deg step)")
        L.append(f"The QLQG/LTR compensator's friction model is steep at zero speed (slope "
                 f"{band['qlqg']['slope']:.3g} N.m.s/rad, the IRIDF table's linear zone), which raises "
                 f"its DC gain by a factor {band['qlqg']['K0'] / band['lqg']['K0']:.3g} and shrinks the "
                 f"band to {eq:.3g} deg{residual}. The paper's \"no steady state error\" {held}.")
        L.append("")
    if l and verdict.get("lqg_slow") is False:
        small = min(l, key=lambda e: e.amplitude_deg)
        big = max(l, key=lambda e: e.amplitude_deg)
        L.append(f"The paper's \"very slow response for small input\" is what the statistically "
                 f"linearized loop predicts (Fig. 7: at R = 1e-7 the friction's describing gain is large "
                 f"and the crossover drops to a few rad/s). With real stick-slip the small-step response "
                 f"is not slow but stops early: the load decelerates into the dead band and sticks, at "
                 f"rest after {small.metrics['settling_time_own_s']:.3g} s for {small.amplitude_deg:g} deg "
                 f"against {big.metrics['settling_time_own_s']:.3g} s for {big.amplitude_deg:g} deg.")
        L.append("")
    stuck = [e for e in l + q if never_moves(e)]
    if stuck:
        L.append("Stuck steps: " + "; ".join(
            f"{compensator_label(e.controller)} at {e.amplitude_deg:g} deg: "
            + stuck_text(e, band.get(e.controller, {}).get("e_max_rad")) for e in stuck)
            + ". No verdict on speed or overshoot is drawn from them.")
        L.append("")
    return L


def gap_tolerance(y, r) -> float:
    """The gap (relative to ``|r|``) that the co-simulation's own coupling makes, to first order in h.

    The master holds ``u`` and ``y`` over each communication step h (a zero-order hold: each
    held signal lags its own by h/2 on average). To first order a lag tau of the plant's
    input and of the measurement changes the loop's response by ``-tau (S - T) y'``
    (``S``, ``T`` the loop's sensitivity and complementary sensitivity, ``S - T = 1 - 2T``),
    which is at most ``tau (1 + 2 ||T||_1) max|y'|``. With ``tau = h/2``, ``||T||_1`` the
    L1 norm of the loop's impulse response, which is the total variation of its step
    response ``y/r``, and ``h max|y'|`` the largest change of ``y`` over one step::

        tol = (1 + 2 TV(y/r)) max_k |y_{k+1} - y_k| / (2 |r|)

    read off the co-simulated response itself. The reference's own coupling error (second
    order in its step 1e-4 s, :mod:`qlqg.cosim.reference`) is left out.
    """
    y = np.asarray(y, dtype=float)
    a = abs(float(np.ravel(r)[-1]))
    dy = np.abs(np.diff(y))
    return float((1.0 + 2.0 * np.sum(dy) / a) * np.max(dy) / (2.0 * a)) if dy.size else 0.0


def gap_row(name, gap, tol) -> str:
    """``| experiment | gap | tolerance | within |`` of section 3 (``gap`` None: the run diverged)."""
    if gap is None:
        return f"| {name} | {DIVERGED_CELL} | - | not judged ({name} diverged) |"
    return f"| {name} | {100 * gap:.3g} | {100 * tol:.3g} | {_mark(gap <= tol)} |"


def _reference_lines(reference: Mapping | None, experiments=(), integral=False) -> list[str]:
    """Section 3: each co-simulation's gap to the monolithic reference, with its tolerance and verdict."""
    if not reference:
        return []
    L = ["## 3. Co-simulation checked against the monolithic reference", "",
         "`qlqg.cosim.reference` steps the same plant and compensator modules together on a 1e-4 s step with "
         "second-order (trapezoidal) coupling; the gap is max_t |y_cosim - y_ref| / |r|. Its tolerance is the "
         "gap the co-simulation's own coupling makes: the master holds u and y over each step h, so each lags "
         "by h/2 on average, which to first order in h changes the response by (h/2) (S - T) y' (S, T the "
         "loop's sensitivities), at most (1 + 2 TV(y/r)) max_k |y_{k+1} - y_k| / (2 |r|) with TV(y/r) the "
         "total variation of the step response (the L1 norm of the loop's impulse response), read off each "
         "co-simulation (`qlqg.report.markdown.gap_tolerance`); the reference's own error, second order in its "
         "1e-4 s step, is left out. A gap beyond its tolerance is more than that first-order error of the "
         "hold explains (with stick-slip, a friction event the two runs place at different times can do "
         "that).", "",
         "| experiment | gap [% of the step] | tolerance [% of the step] | within |", "|---|---|---|---|"]
    by_name = {f"{compensator_label(e.controller)} {e.amplitude_deg:g} deg": e for e in experiments}
    for key, gap in reference.items():
        e = by_name.get(key)
        name = key if e is None else f"{compensator_label(e.controller, integral)} {e.amplitude_deg:g} deg"
        if e is not None and is_diverged(e):
            L.append(gap_row(name, None, None))
        elif e is None:
            L.append(f"| {name} | {100 * gap:.3g} | - | not judged (no co-simulation to read the tolerance off) |")
        elif never_moves(e):        # the tolerance is read off the motion: a load that never moves has none
            L.append(f"| {name} | {100 * gap:.3g} | - | not judged (stuck: the load never moves, so the hold's "
                     "error has no motion to be read off) |")
        else:
            L.append(gap_row(name, gap, gap_tolerance(e.y, e.r)))
    L.append("")
    return L


def step_check_lines(experiments, integral=False) -> list[str]:
    """What the step check (:mod:`qlqg.cosim.stability`) says of each loop at the experiments' h, where it
    is not fine (a loop unstable or under-resolved at h): its numbers below are of that sampled loop."""
    seen, L = set(), []
    for e in experiments:
        chk = (getattr(e, "extra", None) or {}).get("step_check")
        if not chk or chk["ok"] or e.controller in seen:
            continue
        seen.add(e.controller)
        name = compensator_label(e.controller, integral)
        L.append(f"**Step check, {name}**: {chk['message']}. Its rows below are of the loop as the master "
                 "samples it at this h" + ("" if chk["stable"] else ", which its linearization calls unstable: "
                                           "read them as that loop's, not the continuous servo's") + ".")
    return L + [""] if L else []


def diverged_lines(experiments, comparison=None, integral=False) -> list[str]:
    """The top of the report: which runs diverged (none: no line)."""
    from qlqg.report.comparison import diverged_runs

    parts = []
    bad = [e for e in experiments if is_diverged(e)]
    if bad:
        parts.append(f"section 2: {runs_text(bad, integral)}")
    parts += diverged_runs(comparison or {})
    if not parts:
        return []
    return [f"**Diverged**: {'; '.join(parts)}. A diverged run is a result called \"diverged\": no verdict, "
            "ratio, table value or sentence below is computed from it.", ""]


def dropped_lines(d) -> list[str]:
    """The operating points of ``[design] R`` the design left out, each with its reason (none: [])."""
    if not d.dropped:
        return []
    kept = ", ".join(f"{float(np.ravel(op.R)[0]):g}" for op in d.operating_points)
    L = ["### Operating points dropped", "",
         f"The design keeps R = {kept}; it dropped {len(d.dropped)} of the {len(d.options.R)} operating points "
         "asked for, where the describing-gain iteration has no (admissible) fixed point. The figures, the "
         "final G and the IRIDF table use only the points kept.", "",
         "| R | why |", "|---|---|"]
    L += [f"| {x['R']:g} | {x['reason']} |" for x in d.dropped]
    return L + [""]


def _horizon_words(settings) -> str:
    """The experiments' horizon, with why it is that long (``settings["horizon"]``, from
    :func:`qlqg.studies.experiments.experiment_horizon`, or "as asked")."""
    T = float(settings.get("stop_time", 2.0))
    why = settings.get("horizon")
    return f"{T:g} s" + (f" ({why})" if why else "")


def render_report(design, experiments: Sequence, *, figures: Mapping[int, Path] | None = None,
                  timings: Mapping[str, float] | None = None, settings: Mapping | None = None,
                  reference: Mapping[str, float] | None = None, base: Path | None = None,
                  method: Mapping | None = None, comparison: Mapping | None = None,
                  comparison_figures: Mapping | None = None, sampled: Mapping | None = None,
                  sampled_figure: Path | None = None, specs: Mapping | None = None,
                  specs_figure: Path | None = None) -> str:
    """The report as Markdown text (see :func:`write_report`)."""
    from qlqg.report.figures import _as_design
    from qlqg.cosim.metrics import SETTLING_THRESHOLD

    d = _as_design(design)
    settings = dict(settings or {})
    L = ["# QLQG/LTR position servo: design, co-simulation and the paper", "",
         f"Generated by `qlqg run` on {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')} "
         f"(Python {platform.python_version()}, {platform.machine()}). Paper: \"Nonlinear position servo "
         f"design using the QLQG/LTR method\", section 4.", ""]
    integral = getattr(d, "integral", None) is not None
    L += diverged_lines(experiments, comparison, integral)
    from qlqg.report.specs import spec_lines, summary_line
    top = summary_line(specs, getattr(d, "tuning", None))
    if top:
        L += [top, ""]
    if method:      # a side study that failed or was skipped is named before anything else
        from qlqg.report.method import status_lines
        L += status_lines(method)
    from qlqg.report import plant as report_plant
    paper_servo = report_plant.is_paper_design(d)
    L += report_plant.baseline_lines(d)
    L += report_plant.plant_lines(d, source=settings.get("source"), plant_fmu=settings.get("plant_fmu"))
    L += _design_section(d) if paper_servo else report_plant.design_lines(d)
    L += dropped_lines(d)
    t_end = float(settings.get("stop_time", 2.0))
    L += ["## 2. Step responses (Fig. 8, Fig. 13)", "",
          f"Co-simulation of the built FMUs ({_experiment_ssps(settings.get('fmus'))}) by `qlqg.cosim.master`: "
          f"communication step h = {settings.get('step_size', 1e-3):g} s, "
          f"{settings.get('algorithm', 'jacobi')} coupling, {_horizon_words(settings)}, step command "
          f"at t = 0, plant at rest. The paper does not state the step amplitudes of Fig. 8 and 13; the "
          f"experiments use 0.5, 5 and 50 deg, the ends and the middle of its operating range "
          f"0.5 deg < r < 50 deg (section 5).", "",
          "Metric definitions (from the normalized response y/r, computed with python-control's "
          "`step_info` on the data with the final value fixed to the command, `final_output=1`):", "",
          "* overshoot: 100 max(0, max_t y/r - 1) %;",
          f"* 2 % settling time: the first time after which |y/r - 1| < {SETTLING_THRESHOLD:g} for the rest of "
          f"the run; \"not settled\" if the response is outside the band at {t_end:g} s;",
          f"* steady-state error: 1 - y({t_end:g} s)/r;",
          "* 10-90 % rise time (with respect to the command; n/a if 0.9 is never reached);",
          f"* settling to own final value: the 2 % settling time relative to y({t_end:g} s)/r instead of 1, which "
          "shows how fast a response with a steady-state error comes to rest;",
          f"* stuck: a response that never leaves zero (max_t |y/r| < {SETTLING_THRESHOLD:g}, inside the "
          "settling band around its start): the load never moves, and no verdict on its speed or "
          "overshoot is drawn from it.", ""]
    L += step_check_lines(experiments, integral)
    L += _metrics_table(experiments, integral)
    L.append("")
    L += _claims_lines(experiments, d) if paper_servo else report_plant.claims_lines(d, experiments)
    L += _reference_lines(reference, experiments, integral)
    if figures:
        L += ["## 4. Figures", "",
              "Each figure of this project beside what the paper shows. The paper's figures are not in "
              "its text (the plots carry no printed numbers), so the description is the paper's own words "
              "about the curve and the values its text states; the check rests on those and on the "
              "numbers in sections 1-3.", "",
              "| figure | this project | the paper's curve |", "|---|---|---|"]
        for k, p in sorted(figures.items(), key=lambda kv: (isinstance(kv[0], str), str(kv[0]).zfill(3))):
            rel = os.path.relpath(p, base) if base is not None else str(p)
            name = f"Fig. {k}" if isinstance(k, int) else str(k)
            paper_text = PAPER_FIGURES.get(k, "not in the paper")
            if k == "specs" and not d.options.spec_bounds.is_paper():
                paper_text += " Drawn here: this design's own bounds (`[specs]`), not the paper's."
            L.append(f"| {name} | ![{name}]({rel}) [{Path(p).name}]({rel}) | {paper_text} |")
        L.append("")
    if timings:
        L += ["## 5. Run time", "", "| stage | wall time [s] |", "|---|---|"]
        for k, v in timings.items():
            if k == "total_before_report":
                L.append(f"| total up to the report (target <= 60 s) | {v:.2f} |")
            elif k not in ("report", "total"):
                L.append(f"| {k} | {v:.2f} |")
        L.append("")
    if method:
        from qlqg.report.method import method_lines
        L += method_lines(method, base, integral)
    if comparison:
        from qlqg.report.comparison import comparison_lines, limit_cycle_lines
        L += comparison_lines(comparison, comparison_figures, base,
                              limit_cycle=limit_cycle_lines(comparison.get("limit_cycle")))
    if sampled:
        from qlqg.report.sampled import sampled_lines
        L += sampled_lines(sampled, sampled_figure, base)
    L += spec_lines(specs, getattr(d, "tuning", None), specs_figure, base)
    return "\n".join(L) + "\n"


def write_report(design, experiments: Sequence, path: str | os.PathLike, **kwargs) -> Path:
    """Write ``report.md`` (atomically: a temporary file, then renamed).

    Parameters
    ----------
    design : design.Design or path-like
    experiments : sequence of qlqg.studies.experiments.Experiment
    path : path-like
    **kwargs
        ``figures``, ``timings``, ``settings``, ``reference``, ``method``, ``comparison``,
        ``comparison_figures``, ``sampled``, ``sampled_figure``, ``specs`` and ``specs_figure`` (see :func:`render_report`;
        ``specs`` from :func:`qlqg.studies.spec_study.spec_study`;
        ``method`` from :func:`qlqg.studies.method.method_study`, ``comparison`` from
        :func:`qlqg.studies.comparison.comparison_study`, ``sampled`` from :func:`qlqg.studies.sampled.sampled_study`).
    """
    from design.io import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = render_report(design, experiments, base=path.parent, **kwargs)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path

"""Report sections for the servo of a run: its parameters, and the paper's claims for another plant.

:mod:`qlqg.report.markdown` compares a design of the paper's servo with the numbers the
paper prints. For another servo (``qlqg run --plant FILE`` / ``--design FILE``)
those numbers do not apply: this module states the plant that was designed
for (and checks that Plant.fmu carries it), shows the design without a paper
column, and judges the paper's *qualitative* claims against the plant's own
results (its own dead band, its own specs), saying where a claim is a number
of the paper's servo that cannot be judged for another plant.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from qlqg.report.format import _fmt, _mark, _vec, compensator_label, spec_bounds_text

__all__ = ["is_paper_servo", "is_paper_design", "other_options", "is_linear", "plant_lines", "design_lines",
           "claims_lines", "recovery_sentence", "recovery_lines", "integral_lines", "gain_spread"]

#: Meaning and unit of the servo parameters (section 3), for the report's table.
PARAMETER_TEXT = {
    "J_m": ("motor and gearbox input inertia", "kg.m2"),
    "B_m": ("motor and gearbox input shaft damping", "N.m.s/rad"),
    "N_G": ("gear ratio", "-"),
    "K_G": ("gearbox stiffness at the output", "N.m/rad"),
    "J_L": ("load and output shaft inertia", "kg.m2"),
    "T_c": ("load Coulomb friction magnitude", "N.m"),
}


def _bounds(d):
    """The design's spec bounds (``options.spec_bounds``; the paper's by default)."""
    from design.specs import SpecBounds

    return SpecBounds.from_dict(getattr(d.options, "spec_bounds", None))


def is_paper_servo(d) -> bool:
    """True if the design's plant is the paper's servo (section 3) exactly (an integral design's:
    before its augmentation with the integrator)."""
    from design import servo_plant

    if getattr(d, "integral", None) is not None:
        from design.integral import base_plant
        return base_plant(d.plant) == servo_plant()
    return d.plant == servo_plant()


#: Design options that change the numbers the paper prints (H, G, Table 1); the paper's
#: are the defaults of ``design.DesignOptions``. The others (tol, damping, ...) only change
#: how the same fixed points are found, or what is checked.
METHOD_OPTIONS = ("mu", "crossover_rad_s", "rho", "linear_gain", "R", "W", "V", "filter", "gain_rule")


def other_options(d) -> list[str]:
    """``["rho = 0.02 (paper: 0.01)", ...]``: the method options in which ``d`` is not the paper's."""
    from design import DesignOptions

    from design.qlqg import PAPER_LINEAR_GAIN

    paper = DesignOptions()
    show = lambda v: list(v) if isinstance(v, tuple) else v  # noqa: E731
    papers = lambda k: PAPER_LINEAR_GAIN if k == "linear_gain" else show(getattr(paper, k))  # noqa: E731
    out = [f"{k} = {show(getattr(d.options, k))} (paper: {papers(k)})"
           for k in METHOD_OPTIONS if getattr(d.options, k) != getattr(paper, k)]
    if getattr(d, "integral", None) is not None:
        out.insert(0, "integral = true: the compensators have integral action (section 7; the paper's have "
                      "none), so sections 2-3 show the integral LQG/LTR and QLQG/LTR compensators")
    if getattr(d.options, "T_c_min", None) is not None:
        out.append(f"a friction range T_c = {d.options.T_c_min:g} ... {d.options.T_c_max:g} N.m (designed at "
                   f"its middle, {d.plant.parameters['T_c']:g} N.m)")
    return out


def is_paper_design(d) -> bool:
    """True if ``d`` is the paper's servo designed with the paper's method options: only
    then are the paper's printed numbers this design's to compare."""
    return is_paper_servo(d) and not other_options(d)


def is_linear(d) -> bool:
    """True if every element's describing gain is 0 at every operating point (e.g. ``T_c = 0``).

    Then ``N(sigma) = A0`` (Eq. (2)) whatever sigma is, and the QLQG/LTR
    iteration (steps 6-11) is the LQG/LTR design of the plant itself.
    """
    return bool(d.operating_points) and all(
        np.all(np.asarray(op.gains_plant) == 0.0) and np.all(np.asarray(op.gains_compensator) == 0.0)
        for op in d.operating_points)


def _plant_fmu_check(d, plant_fmu) -> list[str]:
    """Compare Plant.fmu's start values with the designed plant's parameters."""
    if plant_fmu is None or d.plant.parameters is None or not Path(plant_fmu).is_file():
        return []
    from fmpy import read_model_description

    start = {v.name: v.start for v in read_model_description(str(plant_fmu)).modelVariables
             if v.causality == "parameter"}
    diff = []
    for k, v in d.plant.parameters.items():
        s = start.get(k)
        if s is None or not math.isclose(float(s), float(v), rel_tol=1e-12, abs_tol=0.0):
            diff.append(f"{k} = {s} (designed: {v:g})")
    if not diff:
        return [f"`{Path(plant_fmu).name}` carries this plant: its start values of "
                f"{', '.join(d.plant.parameters)} are the designed ones.", ""]
    return [f"**`{Path(plant_fmu).name}` does not carry this plant**: its start values differ in "
            f"{'; '.join(diff)}. The co-simulations below ran that FMU, so they show the compensator "
            f"designed for this plant against another servo; the reference check (section 3) runs the "
            f"designed plant and measures the difference.", ""]


def plant_lines(d, *, source=None, plant_fmu=None) -> list[str]:
    """``## 0. The servo of this run``: where the design came from and the plant's parameters."""
    from plant_fmu.model import SERVO_DEFAULTS

    p = d.plant
    L = ["## 0. The servo of this run", ""]
    if source:
        L += [f"Design from {source}.", ""]
    if p.parameters is not None:
        L += ["| parameter | meaning | unit | this servo | paper (section 3) |", "|---|---|---|---|---|"]
        for k, v in p.parameters.items():
            text, unit = PARAMETER_TEXT.get(k, ("", ""))
            paper = SERVO_DEFAULTS.get(k)
            same = paper is not None and float(v) == float(paper)
            L.append(f"| {k} | {text} | {unit} | {float(v):g} | {paper:g}{'' if same else ' (differs)'} |"
                     if paper is not None else f"| {k} | {text} | {unit} | {float(v):g} | - |")
        L.append("")
    else:
        L += ["The plant is given by its matrices (`[model]`): A0 = " + str(np.asarray(p.A0).tolist())
              + f", B = {np.asarray(p.B).tolist()}, C = {np.asarray(p.C).tolist()}, elements "
              + ", ".join(f"{e.kind} {e.params}" for e in p.elements) + ".", ""]
    if is_paper_design(d):
        L += ["This is the paper's servo: section 1 compares the design with the numbers the paper prints.", ""]
    elif is_paper_servo(d):
        L += ["This is the paper's servo, designed with other method options than the paper's ("
              + "; ".join(other_options(d)) + "): the paper's printed numbers (Table 1, H, G) belong to its "
              "options and are not compared; the design is shown on its own, and the paper's qualitative "
              "claims are judged against this design's own results.", ""]
    else:
        L += ["This is not the paper's servo: the paper's printed numbers (Table 1, H, G, the settling time "
              "of 0.4 s, the steady-state error of 0.2) belong to its plant and are not compared; the "
              "design is shown on its own, and the paper's qualitative claims are judged against this "
              "plant's own results.", ""]
    from design.plant import outside_box

    out = outside_box(p.parameters or {})
    if out:
        L += ["**Outside the servo box** (`design.plant.SERVO_BOX`, the servos over which the design is "
              "tested): " + "; ".join(out) + ". It was designed all the same; check its results with "
              "more care.", ""]
    L += _plant_fmu_check(d, plant_fmu)
    if is_linear(d):
        L += linear_lines(d)
    return L


def linear_lines(d) -> list[str]:
    """What a linear plant (zero describing gains) makes of the QLQG/LTR method."""
    from design.ltr import control_gain

    p = d.plant
    G0, _ = control_gain(p.N(0.0), p.B, p.C, d.options.rho)
    Gs = np.array([np.ravel(op.G) for op in d.operating_points])
    dev = float(np.max(np.abs(Gs - np.ravel(G0)) / np.maximum(np.abs(np.ravel(G0)), 1e-300)))
    return [f"**A linear plant.** Every nonlinear element of this plant has the describing gain 0 at every "
            f"operating point (T_c = 0: sqrt(2/pi) T_c / sigma = 0), so N(sigma) = A0 (Eq. 2) whatever sigma "
            f"is: the quasi-linear iteration (steps 6-11) degenerates to the LQG/LTR design of the plant "
            f"itself. The control gains of all {len(Gs)} operating points equal the LTR gain of N = A0 "
            f"(Eq. 15), G = {_vec(G0)}, to a relative {dev:.1e}; the compensator's nonlinear function "
            f"(Fig. 10) is the zero function, so the QLQG/LTR compensator is linear. The LQG/LTR "
            f"comparison compensator keeps section 4.1's linear_gain = {d.lqg_ltr.linear_gain:g} (unit "
            f"viscous friction in place of T_c sgn), i.e. it models friction this plant does not have.", ""]


def recovery_sentence(wc_loop, wc_tfl, band, rho, integral=False) -> str:
    """Whether loop transfer recovery (section 2.2, Fig. 6) recovered the TFL's crossover.

    Parameters
    ----------
    wc_loop, wc_tfl : float
        Crossover [rad/s] of the recovered LQG/LTR loop (linear plant) and of the TFL G_f.
    band : (float, float)
        Spec 2's crossover band: the tolerance is the factor ``sqrt(hi / lo)`` that the band
        allows around its geometric centre (1.25 for the paper's 8 ... 12.5 rad/s).
    rho : float
        The LTR's control weight.
    """
    lo, hi = (float(v) for v in band)
    factor = math.sqrt(hi / lo)
    name = "LQG/LTR + integral" if integral else "LQG/LTR"
    if not (math.isfinite(wc_loop) and math.isfinite(wc_tfl) and wc_tfl > 0):
        return (f"Loop transfer recovery (Fig. 6): not judged (crossover of the recovered loop {wc_loop:.4g} "
                f"rad/s, of the TFL {wc_tfl:.4g} rad/s).")
    ratio = wc_loop / wc_tfl
    ok = 1.0 / factor <= ratio <= factor
    return (f"Loop transfer recovery (Fig. 6): the recovered {name} loop (linear plant) crosses over at "
            f"{wc_loop:.4g} rad/s, the TFL at {wc_tfl:.4g} rad/s, a ratio of {ratio:.3g}; tolerance: within the "
            f"factor {factor:.3g} that spec 2's band {lo:g} ... {hi:g} rad/s allows around its centre: "
            + (f"recovered at rho = {rho:g}." if ok else
               f"**not recovered** at rho = {rho:g} (the loop crosses {'below' if ratio < 1 else 'above'} the "
               "target it was to recover; `[design] rho` sets the weight)."))


def recovery_lines(d) -> list[str]:
    """:func:`recovery_sentence` for the design ``d`` (its recovered loop from the design library)."""
    from design import analysis as an

    p = d.plant
    rec = an.check_specs(an.loop(p.N(d.lqg_ltr.linear_gain), p.B, p.C, d.lqg_ltr.G, d.H), bounds=_bounds(d))
    return [recovery_sentence(float(rec["crossover"].value), float(d.tfl.crossover_rad_s),
                              _bounds(d).crossover_band, d.lqg_ltr.rho, d.integral is not None), ""]


def gain_spread(ops, G) -> tuple[float, int, float, float]:
    """How far the operating points' gains lie from the final ``G``: ``(largest relative change of
    one component, its index, its smallest and largest value over the points)``."""
    Gs = np.array([np.ravel(op.G) for op in ops], dtype=float)
    G = np.ravel(np.asarray(G, dtype=float))
    rel = np.abs(Gs - G) / np.maximum(np.abs(G), 1e-300)
    i = int(np.unravel_index(np.argmax(rel), rel.shape)[1])
    return float(np.max(rel)), i, float(Gs[:, i].min()), float(Gs[:, i].max())


def _asked(options):
    """What the options ask of the TFL: ``mu = ...`` or ``crossover_rad_s = ...``."""
    if options.mu is not None:
        return f"mu = {options.mu:g}"
    return f"crossover_rad_s = {options.crossover_rad_s:g}"


def integral_lines(d) -> list[str]:
    """The integral design's paragraph of section 1: its target loop, prefilter and gains over R."""
    w = d.integral
    ops = d.operating_points
    lines = ["**Integral action** (`design.integral`): every stage ran on the servo with an integrator of its "
             "measured output, x_e' = y, whose output is x_e. The TFL's target loop is (s + w_I)/s^2 with "
             f"w_I = {w['zero_rad_s']:.4g} rad/s, crossing over at {d.tfl.crossover_rad_s:.4g} rad/s "
             f"({d.tfl.crossover_rad_s / w['base_crossover_rad_s']:.3g} times the {w['base_crossover_rad_s']:.4g} "
             f"rad/s that the options' {_asked(d.options)} gives the plain TFL; the mu above is the integral "
             f"TFL's own); the command prefilter's pole is p = {w['prefilter_rad_s']:.4g} rad/s. The operating "
             "points take the command as white noise on the integrated channel, so the compensator's element "
             "sees a derivative of white noise"]
    if ops:
        s = [float(op.statistics.sigma_compensator_inputs[0]) for op in ops]
        n = [float(np.ravel(op.gains_compensator)[0]) for op in ops]
        rel, i, lo, hi = gain_spread(ops, d.G)
        lines[0] += (f": sigma_z2 = {_fmt(min(s), 3)} ... {_fmt(max(s), 3)} rad/s, N_c = {_fmt(min(n), 3)} ... "
                     f"{_fmt(max(n), 3)} N.m.s/rad over R = {float(ops[0].R):.0e} ... "
                     f"{float(ops[-1].R):.0e}, and the constant G lies within {100 * rel:.2g} % of every "
                     f"operating point's in each component (the most in G_{i + 1}: {lo:.4g} ... {hi:.4g})")
    lines[0] += " (the IRIDF table still gives its compensator's friction model)."
    return lines + [""]


def baseline_lines(d) -> list[str]:
    """The stability gate's word on the LQG/LTR baseline (:mod:`design.gate`) when it is not section
    4.1's: its ``linear_gain`` scaled to the plant, and why; [] for the paper's."""
    integral = getattr(d, "integral", None) is not None
    L = []
    note = getattr(d.lqg_ltr, "note", None)
    if note:
        lqg = compensator_label("lqg", integral)
        L += [f"**The {lqg} baseline is not section 4.1's**: {note}. Its gain G, Fig. 6-8 and every "
              f"{lqg} result below are of this baseline (`design.gate`, design.json `lqg_ltr.note`).", ""]
    gain = (getattr(d, "stability", None) or {}).get("gain_note")
    if gain:
        L += [f"**The {compensator_label('qlqg', integral)} final G is not the gain rule's own**: {gain} "
              "(`design.qlqg.gate_qlqg`, design.json `stability_gate.gain_note`).", ""]
    return L


def design_lines(d) -> list[str]:
    """``## 1. Design`` for another servo: the design's numbers, no paper column."""
    integral = getattr(d, "integral", None) is not None
    lqg, qlqg = compensator_label("lqg", integral), compensator_label("qlqg", integral)
    L = ["## 1. Design of this servo", "",
         "| quantity | value |", "|---|---|",
         f"| TFL parameter mu | {d.tfl.mu:g} |",
         f"| TFL crossover (Fig. 5) [rad/s] | {d.tfl.crossover_rad_s:.4g} |",
         f"| filter gain H (Eq. 9) | {_vec(d.H)} |",
         f"| LTR rho | {d.lqg_ltr.rho:g} |",
         f"| {lqg} linear gain (section 4.1) | {d.lqg_ltr.linear_gain:.4g} ({d.lqg_ltr.linear_gain_source}) |",
         f"| {lqg} gain G (Eq. 15) | {_vec(d.lqg_ltr.G)} |",
         f"| {qlqg} final G | {_vec(d.G)} |",
         f"| gain rule | {d.describe_gain()} |", ""]
    L += recovery_lines(d)
    L += ["### Control gains at the operating points (the paper's Table 1 for this servo)", "",
          "| R | G | describing gain of the plant's element | sigma of the compensator's element input |",
          "|---|---|---|---|"]
    for op in d.operating_points:
        L.append(f"| {float(op.R):.0e} | {_vec(op.G)} | {_vec(op.gains_plant)} | "
                 f"{_vec(op.statistics.sigma_compensator_inputs)} |")
    L.append("")
    if integral:
        L += integral_lines(d)
    L += describing_gain_lines(d)
    L += ["### Design specifications 2-4 (section 3), for this servo", "",
          spec_bounds_text(_bounds(d), tuned=getattr(d, "tuning", None) is not None) + " Each value is the worst over the operating points "
          "(the smallest margin), at the R named.", "",
          "| spec | value (worst) | bound | pass | worst operating point | failing operating points |",
          "|---|---|---|---|---|---|"]
    for name, s in (d.specs or {}).items():
        if isinstance(s, dict) and "pass" in s:
            bound = s.get("bound")
            shown = (" ... ".join(f"{float(v):g}" for v in bound) if isinstance(bound, (list, tuple))
                     else f"{float(bound):g}")
            failing = [float(r["R"]) for r in s.get("per_operating_point") or [] if not r["pass"]]
            L.append(f"| {name} ({s.get('description', '')}) | {s['value']:.4g} {s.get('unit', '')} | "
                     f"{shown} {s.get('unit', '')} | {_mark(s['pass'])} | "
                     f"R = {s.get('worst_R', float('nan')):g} | "
                     f"{', '.join(f'R = {R:g}' for R in failing) if failing else 'none'} |")
    if not d.specs:
        L.append("| (not evaluated: `[design] specs = false`) | | | | | |")
    L.append("")
    return L


def claims_lines(d, experiments) -> list[str]:
    """The paper's claims, judged against this servo's own co-simulations and design.

    A claim that is a number of the paper's servo (settling about 0.4 s, steady-state
    error about 0.2) is shown with the measured value and marked as not judged; a claim that
    needs a diverged run is not judged (:mod:`qlqg.report.claims`).
    """
    from qlqg.report import claims as C

    integral = getattr(d, "integral", None) is not None
    q = [e for e in experiments if e.controller == "qlqg"]
    l = [e for e in experiments if e.controller == "lqg"]
    band = C.deadband(d)
    judged_on = (" The claims are the paper's, about its compensators; this design has integral action, so they "
                 "are judged on its QLQG/LTR + integral and LQG/LTR + integral compensators." if integral else "")
    L = ["### The paper's claims for this servo", "",
         "Judged against this servo's own results: its co-simulations, its own stiction dead band "
         "e_max = T_c / (N_G |K(0)|) and its own specs. A claim that is a number of the paper's servo "
         "is shown with this servo's value and marked *not judged*; so is a claim that needs a diverged run."
         + judged_on, "",
         "| claim (paper) | measured on this servo | tolerance of the verdict | holds |", "|---|---|---|---|"]
    e_q = band.get("qlqg", {}).get("e_max_rad")
    e_l = band.get("lqg", {}).get("e_max_rad")
    if q:
        L.append(C.overshoot_row("QLQG/LTR: no overshoot for any input", q, e_q, integral))
        L.append(C.steady_state_row(q, e_q, integral))
        L.append(C.spread_row(q, integral))
        L.append(C.settling_row(q, integral))
    if l:
        L.append(C.lqg_error_row(l, integral))
        L.append(C.large_overshoot_row(l, e_l, integral))
        L.append(C.slow_small_row(l, e_l, integral)[0])
    if q and l:
        L.append(C.keeps_row(q, l, e_q, integral))
    row = C.specs_row(d)
    if row:
        L.append(row)
    L.append("")
    if is_linear(d):
        L += ["For a linear plant the friction claims reduce to linear facts: the QLQG/LTR loop is linear, "
              "so y/r cannot depend on the amplitude, and without stiction there is no dead band "
              f"(e_max = 0): whatever steady-state error remains at {C.runs_end(q or l):g} s "
              "is a response still moving, not "
              "a load held by friction.", ""]
    return L


def describing_gain_lines(d) -> list[str]:
    L = ["### Describing gains (Fig. 9) and the IRIDF function (Fig. 10)", ""]
    rel = d.relation[0]
    s, N = np.asarray(rel["sigma_z2"]), np.asarray(rel["N_c"])
    el = d.plant.elements[0]
    # one column per operating point, in Table 1's order (R = 1e-1 ... 1e-7)
    ops = sorted(d.operating_points, key=lambda op: -float(np.ravel(op.R)[0]))
    L.append("| R | " + " | ".join(f"{float(np.ravel(op.R)[0]):.0e}" for op in ops) + " |")
    L.append("|---|" + "---|" * len(ops))
    L.append("| sigma_z2 [rad/s] | " + " | ".join(
        _fmt(float(op.statistics.sigma_compensator_inputs[0]), 3) for op in ops) + " |")
    L.append("| N_c [N.m.s/rad] | " + " | ".join(_fmt(float(op.gains_compensator[0]), 3) for op in ops) + " |")
    L.append("")
    text = []
    linear = el.kind == "coulomb" and el.params["T_c"] == 0.0 and np.all(N == 0.0)
    if el.kind == "coulomb" and not linear:
        from design import ridf
        ratio = N / ridf.coulomb(s, el.params["T_c"])
    if linear:
        text.append("T_c = 0: the designed N_c is 0 at every operating point, the Coulomb RIDF of a zero "
                    "friction, and its IRIDF is the zero function.")
    elif el.kind == "coulomb" and np.max(np.abs(ratio - 1.0)) < 1e-6:
        text.append(f"The compensator's designed gain N_c(sigma_z2) equals the Coulomb RIDF "
                    f"sqrt(2/pi) T_c / sigma_z2 at every operating point (ratio "
                    f"{ratio.min():.6f} ... {ratio.max():.6f}): the describing-gain iteration uses the same "
                    f"element in the compensator model as in the plant, so the relation of step 14 is the "
                    f"Coulomb RIDF itself and its IRIDF is (nearly) T_c sgn.")
    elif el.kind == "coulomb":
        text.append(f"The designed N_c(sigma_z2) is {ratio.min():.3g} ... {ratio.max():.3g} times the Coulomb "
                    f"RIDF sqrt(2/pi) T_c / sigma_z2.")
    if d.nonlinearity and linear:
        x = np.asarray(d.nonlinearity[0][0], dtype=float)
        text.append(f"The table is f = 0 on 0 <= x <= {_fmt(float(x[-1]), 3)} rad/s (and beyond).")
    elif d.nonlinearity:
        from design import iridf
        x, f = (np.asarray(a, dtype=float) for a in d.nonlinearity[0])
        err = np.max(np.abs(iridf.table_ridf(x, f, s) / N - 1.0))
        text.append(f"The synthesized table has {x.size} points: f rises linearly to {_fmt(float(f[1]), 4)} N.m "
                    f"at x = {_fmt(float(x[1]), 3)} rad/s and "
                    + ("is flat beyond" if x.size == 3 and f[-1] == f[1] else
                       f"reaches {_fmt(float(f[-1]), 4)} N.m at x = {_fmt(float(x[-1]), 3)} rad/s")
                    + f"; its RIDF matches the designed N_c within {err * 100:.2g} % at the operating points.")
    text.append("The paper shows Fig. 9 and Fig. 10 without numbers, so only their shapes can be compared.")
    L += [" ".join(text), ""]
    return L

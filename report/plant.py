"""Report sections for the servo of a run: its parameters, and the paper's claims for another plant.

:mod:`report.markdown` compares a design of the paper's servo with the numbers the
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

from report.format import _fmt, _mark, _vec, spec_bounds_text

__all__ = ["is_paper_servo", "is_paper_design", "other_options", "is_linear", "plant_lines", "design_lines", "claims_lines"]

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

    paper = DesignOptions()
    show = lambda v: list(v) if isinstance(v, tuple) else v  # noqa: E731
    out = [f"{k} = {show(getattr(d.options, k))} (paper: {show(getattr(paper, k))})"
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


def design_lines(d) -> list[str]:
    """``## 1. Design`` for another servo: the design's numbers, no paper column."""


    L = ["## 1. Design of this servo", "",
         "| quantity | value |", "|---|---|",
         f"| TFL parameter mu | {d.tfl.mu:g} |",
         f"| TFL crossover (Fig. 5) [rad/s] | {d.tfl.crossover_rad_s:.4g} |",
         f"| filter gain H (Eq. 9) | {_vec(d.H)} |",
         f"| LTR rho | {d.lqg_ltr.rho:g} |",
         f"| LQG/LTR gain G (Eq. 15) | {_vec(d.lqg_ltr.G)} |",
         f"| QLQG/LTR final G | {_vec(d.G)} |",
         f"| gain rule | {d.describe_gain()} |", "",
         "### Control gains at the operating points (the paper's Table 1 for this servo)", "",
         "| R | G | describing gain of the plant's element | sigma of the compensator's element input |",
         "|---|---|---|---|"]
    for op in d.operating_points:
        L.append(f"| {float(op.R):.0e} | {_vec(op.G)} | {_vec(op.gains_plant)} | "
                 f"{_vec(op.statistics.sigma_compensator_inputs)} |")
    L.append("")
    if getattr(d, "integral", None) is not None:
        w = d.integral
        L += ["**Integral action** (`design.integral`): every stage ran on the servo with an integrator of its "
              "measured output, x_e' = y, whose output is x_e. The TFL's target loop is (s + w_I)/s^2 with "
              f"w_I = {w['zero_rad_s']:.4g} rad/s, crossing over at {d.tfl.crossover_rad_s:.4g} rad/s (1.35 times "
              f"the {w['base_crossover_rad_s']:.4g} rad/s that the options' mu = {d.options.mu:g} gives the "
              f"plain TFL; the mu above is the integral TFL's own); the command prefilter's pole is "
              f"p = {w['prefilter_rad_s']:.4g} rad/s. The operating points take the command as white noise on "
              "the integrated channel, so the compensator's element sees a derivative of white noise: its "
              "sigma is large and its describing gain small at every R, G barely moves over R, and the "
              "quasi-linearization matters little for this design (the IRIDF table still gives its "
              "compensator's friction model).", ""]
    L += describing_gain_lines(d)
    L += ["### Design specifications 2-4 (section 3), for this servo", "",
          spec_bounds_text(_bounds(d)) + " Each value is the worst over the operating points "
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


def still_moving(experiments, share=0.9):
    """Which of the step responses are still moving at the end of the run, in words ("" if none).

    A response is at rest when it has come within the 2 % band of its own final value before
    ``share`` of the run: its "steady-state error" at the end is then an error, not a snapshot
    of a slow response (a servo whose crossover lies well below 1/(run length)).
    """
    out = []
    for e in experiments:
        t_own = e.metrics.get("settling_time_own_s", float("nan"))
        t_end = float(e.time[-1]) if getattr(e, "time", None) is not None and len(e.time) else 2.0
        if math.isnan(t_own) or t_own > share * t_end:
            out.append(f"{'QLQG/LTR' if e.controller == 'qlqg' else 'LQG/LTR'} {e.amplitude_deg:g} deg")
    return (", ".join(out) + f" still moving at {t_end:g} s, not at rest") if out else ""


def claims_lines(d, experiments) -> list[str]:
    """The paper's claims, judged against this servo's own co-simulations and design.

    A claim that is a number of the paper's servo (settling about 0.4 s, steady-state
    error about 0.2) is shown with the measured value and marked as not judged.
    """
    from report.claims import (_spread, deadband, large_overshoot_row, never_moves, overshoot_row,
                         slow_small_row, stuck_text)

    q = [e for e in experiments if e.controller == "qlqg"]
    l = [e for e in experiments if e.controller == "lqg"]
    band = deadband(d)
    L = ["### The paper's claims for this servo", "",
         "Judged against this servo's own results: its co-simulations, its own stiction dead band "
         "e_max = T_c / (N_G |K(0)|) and its own specs. A claim that is a number of the paper's servo "
         "is shown with this servo's value and marked *not judged*.", "",
         "| claim (paper) | measured on this servo | tolerance of the verdict | holds |", "|---|---|---|---|"]
    pct = lambda vs: ", ".join(f"{100 * v:+.2f} %" for v in vs)  # noqa: E731
    e_q = band.get("qlqg", {}).get("e_max_rad")
    e_l = band.get("lqg", {}).get("e_max_rad")
    if q:
        L.append(overshoot_row("QLQG/LTR: no overshoot for any input", q, e_q))
        ss = [e.metrics["steady_state_error"] for e in q]
        if e_q is None:
            within = ""
        elif e_q == 0.0:          # T_c = 0: no load is held by friction, nothing to be within
            within = "; no stiction dead band (T_c = 0)"
        else:
            within = (f"; abs(r - y) {'within' if all(abs(v) * math.radians(e.amplitude_deg) <= e_q * 1.01 + 1e-12 for v, e in zip(ss, q)) else 'beyond'}"
                      f" the dead band {math.degrees(e_q):.3g} deg")
        moving = still_moving(q)
        L.append(f"| QLQG/LTR: no steady-state error for any constant input | "
                 f"{pct(ss)}{within} | abs(1 - y(2 s)/r) < 0.5 % at every step | "
                 + (f"not judged ({moving}) |" if moving else f"{_mark(max(abs(v) for v in ss) < 0.005)} |"))
        sp = _spread(q)
        L.append(f"| QLQG/LTR: responses insensitive to the input magnitude | max over t of abs(y/r(a) - "
                 f"y/r(b)) = {sp:.3g} | < 0.1 | {_mark(sp < 0.1)} |")
        st = [e.metrics["settling_time_s"] for e in q]
        L.append(f"| QLQG/LTR: settling time about 0.4 s | "
                 f"{', '.join('not settled' if math.isnan(s) else f'{s:.3f} s' for s in st)} | - | not judged "
                 f"(0.4 s is the paper's servo's) |")
    if l:
        ss = [e.metrics["steady_state_error"] for e in l]
        rest = [v for v, e in zip(ss, l) if not still_moving([e])]     # an error of a load at rest
        L.append(f"| LQG/LTR: a steady-state error for constant inputs | {pct(ss)} | "
                 f"abs(1 - y(2 s)/r) >= 0.5 % at some step at rest | "
                 + (f"{_mark(max(abs(v) for v in rest) >= 0.005)} (its size, about 0.2 in the paper, is not judged)"
                    if rest else f"not judged ({still_moving(l)})") + " |")
        L.append(large_overshoot_row(l, e_l))
        L.append(slow_small_row(l, e_l)[0])
    if q and l:
        sq = min(q, key=lambda e: e.amplitude_deg)
        sl = min(l, key=lambda e: e.amplitude_deg)
        eq, el = abs(sq.metrics["steady_state_error"]), abs(sl.metrics["steady_state_error"])
        # the claim contrasts the two loops: where LQG/LTR loses nothing there is nothing to keep,
        # and a QLQG/LTR load that never moves keeps nothing, however its error compares
        if never_moves(sq):
            verdict = f"**no** (QLQG/LTR at {sq.amplitude_deg:g} deg: {stuck_text(sq, e_q)})"
        elif still_moving([sq, sl]):
            verdict = f"not judged ({still_moving([sq, sl])})"
        elif el < 0.005:
            verdict = "not judged (LQG/LTR loses no performance at small input on this servo)"
        else:
            verdict = _mark(eq < el)
        L.append(f"| QLQG/LTR keeps the performance where LQG/LTR loses it (small input) | steady-state "
                 f"error at {sq.amplitude_deg:g} deg: QLQG/LTR {100 * eq:.2f} %, LQG/LTR {100 * el:.2f} % | "
                 f"QLQG/LTR's smaller | {verdict} |")
    specs = {k: s for k, s in (d.specs or {}).items() if isinstance(s, dict) and "pass" in s}
    if specs:
        failed = [k for k, s in specs.items() if not s["pass"]]
        b = _bounds(d)
        words = {"crossover": "spec 2 (crossover)",
                 "sensitivity": f"spec 3 (sigma(S) for w <= {b.sensitivity_up_to_rad_s:g} rad/s)",
                 "complementary_sensitivity":
                     f"spec 4 (sigma(T_cl) for w >= {b.complementary_sensitivity_from_rad_s:g} rad/s)",
                 "closed_loop_stability": "closed-loop stability"}
        failed = [words.get(k, k.replace("_", " ")) for k in failed]
        whose = "the bounds of section 3" if b.is_paper() else "this design's own bounds (`[specs]`)"
        L.append(f"| QLQG/LTR meets specs 2-4 over the whole operating range | "
                 f"{'all pass' if not failed else 'misses ' + ', '.join(failed)} | {whose} at "
                 f"every operating point | {_mark(not failed)} |")
    L.append("")
    if is_linear(d):
        L += ["For a linear plant the friction claims reduce to linear facts: the QLQG/LTR loop is linear, "
              "so y/r cannot depend on the amplitude, and without stiction there is no dead band "
              "(e_max = 0): whatever steady-state error remains at 2 s is a response still moving, not "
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

"""The paper's figures (section 4, Fig. 5-10, 12, 13) from this project's numbers.

PNG files written with matplotlib's Agg backend (no display needed), each to a
temporary name and then moved into place:

========  ==========================================================================
Fig. 5    singular value of the target filter loop ``G_f(s) = C (sI - A)^{-1} H`` (Eq. 7)
Fig. 6    the recovered loop ``T(s) = P(s) K(s)`` (LQG/LTR, Eq. 23-25) beside ``G_f``
Fig. 7    the LQG/LTR compensator with the statistically linearized plant at
          R = 1e-1, 1e-4, 1e-7 (the plant's describing gain from the LQG/LTR loop's
          own stationary statistics, Eq. (35))
Fig. 8    normalized step responses y/r of the LQG/LTR loop (co-simulation)
Fig. 9    quasi-linear gain ``N_c`` versus ``sigma_z2`` (procedure step 14)
Fig. 10   the IRIDF function f of the compensator beside ``T_c sgn(x)`` (step 15)
Fig. 12   the QLQG/LTR loop at every operating point (plant and compensator
          statistically linearized, final constant G)
Fig. 13   normalized step responses y/r of the QLQG/LTR loop (co-simulation)
specs     sigma_max of S and of T_cl = T (I + T)^-1 of both compensators' loops with
          the bounds of spec 3 (paper: -20 dB for w <= 1 rad/s) and spec 4 (paper:
          -20 dB for w >= 100 rad/s) drawn
========  ==========================================================================

The spec bounds drawn are the design's own (``design.options.spec_bounds``, a plant
file's ``[specs]``; the paper's by default): the specs figure draws those of specs 3
and 4, Fig. 5, 7 and 12 shade the crossover band of spec 2.

The step figures show the control signal u(t) beside y(t)/r.

The frequency-domain figures use :mod:`design.analysis` (python-control); the
time responses are the co-simulation results of :mod:`qlqg.studies.experiments`.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["FIGURES", "EXTRA_FIGURES", "make_figures", "lqg_operating_gains", "coinciding", "step_title"]

#: Figure number -> file name.
FIGURES = {
    5: "fig05_target_filter_loop.png",
    6: "fig06_recovered_loop.png",
    7: "fig07_lqg_ltr_nonlinear_plant.png",
    8: "fig08_lqg_ltr_steps.png",
    9: "fig09_describing_gain.png",
    10: "fig10_iridf_nonlinearity.png",
    12: "fig12_qlqg_ltr_loops.png",
    13: "fig13_qlqg_ltr_steps.png",
}

#: Figures of this project beyond the paper's: name -> file name.
EXTRA_FIGURES = {
    "specs": "specs_sensitivity_bounds.png",
}

#: Two singular-value curves closer than this everywhere [dB] coincide to the eye (a line width
#: spans about 1 dB on a 100 dB axis); the caption says so.
COINCIDE_DB = 2.0



def _plt():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _name(design, controller):
    """The compensator's name in a title: "LQG/LTR", or "LQG/LTR + integral" for a design with
    integral action (:func:`qlqg.report.format.compensator_label`)."""
    from qlqg.report.format import compensator_label

    return compensator_label(controller, getattr(design, "integral", None) is not None)


def step_title(design, controller):
    """The title of Fig. 8 (``"lqg"``) or Fig. 13 (``"qlqg"``), the compensator named as in the report."""
    number = {"lqg": 8, "qlqg": 13}[controller]
    return f"Fig. {number}: step responses, {_name(design, controller)} (co-simulation)"


def _save(fig, path, rect=None, layout=True):
    """Lay out ``fig``, write it as PNG atomically (:func:`design.io.atomic_path`), close it.

    ``rect`` keeps a margin for a caption (figure coordinates); ``layout=False`` for a
    figure with a colorbar spanning axes (placed by matplotlib's own layout).
    """
    from design.io import atomic_path

    try:
        # laid out at the resolution it is drawn at: the layout's text metrics (and mathtext's
        # parses) are then the drawing's, cached, not computed again at another dpi (a fifth of
        # the figures' time)
        fig.set_dpi(DPI)
        _lean_log_ticks(fig)
        if layout:
            fig.tight_layout(rect=rect)
        with atomic_path(path, suffix=".png") as tmp:   # savefig picks the format from the suffix
            fig.savefig(tmp, dpi=DPI)
    finally:
        _plt().close(fig)


#: The figures' resolution [dots per inch].
DPI = 120


#: A log axis spanning more decades than this gets minor ticks at 2 and 5 of each decade only.
LEAN_LOG_DECADES = 3.0


def _lean_log_ticks(fig):
    """Minor ticks (and grid lines) at 1-2-5 on each log axis of ``fig`` spanning more than
    :data:`LEAN_LOG_DECADES`: matplotlib's 2..9 there are hundreds of tick artists per axis,
    which took two thirds of the time a Bode figure took to lay out and write."""
    from matplotlib.ticker import LogLocator

    for ax in fig.axes:
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = sorted(lim)
            if axis.get_scale() == "log" and lo > 0 and np.log10(hi / lo) > LEAN_LOG_DECADES:
                axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))


def _as_design(d):
    from design import Design, read_design

    if isinstance(d, Design):
        return d
    return read_design(d)


def lqg_operating_gains(design, R, tol: float = 1e-12, max_iter: int = 200) -> np.ndarray:
    """Describing gains of the plant's elements in the LQG/LTR loop at command intensity R.

    The LQG/LTR compensator is linear (its element replaced by ``linear_gain``,
    section 4.1); the plant's Coulomb friction is statistically linearized with
    the standard deviation of its input from the compensated plant's Lyapunov
    equation, Eq. (35), with the LQG/LTR gain G. The fixed point
    ``N_x = N(sigma_x(N_x))`` is found by bisection on ``log N_x`` (one
    element, among the gains at which the loop is stable, :func:`_stable_from`) or by
    damped iteration in ``log`` (several).

    Parameters
    ----------
    design : design.Design
    R : float
        Command intensity (> 0).

    Returns
    -------
    ndarray, (k,)

    Raises
    ------
    design.NoFixedPointError
        Where the loop has no fixed point, with the reason computed: unstable while the load
        slides and pushed there by its own statistics, or a load that sticks.
    """
    from design import stationary_statistics

    if not (isinstance(R, (int, float)) and math.isfinite(R) and R > 0):
        raise ValueError(f"R must be a positive number, got {R!r}")
    plant, lqg, H = design.plant, design.lqg_ltr, design.H
    k = plant.n_elements
    if all(np.all(plant.describing_gains(np.full(k, s)) == 0.0) for s in (1e-3, 1.0, 1e3)):
        return np.zeros(k)          # a linear plant (T_c = 0): N_x = 0 at every sigma

    def F(logg):
        g = np.exp(logg)
        st = stationary_statistics(plant, g, lqg.linear_gain, lqg.G, H, R)
        return np.log(plant.describing_gains(st.sigma_plant_inputs)) - logg

    if k == 1:
        return np.array([_single_fixed_point(design, R, lambda s: float(F(np.array([s]))[0]), tol)])
    logg = np.zeros(k)
    for _ in range(max_iter):
        step = F(logg)
        logg = logg + 0.5 * step
        if np.max(np.abs(step)) < tol:
            return np.exp(logg)
    from design import ConvergenceError

    raise ConvergenceError(f"the LQG/LTR describing-gain iteration did not converge at R={R!r}")


#: The describing gains [N.m.s/rad] the LQG/LTR fixed point is searched among: from a load
#: sliding freely to one nearly stuck (where the Lyapunov solve still resolves it).
GAIN_SPAN = (1e-6, 1e6, 1e12)


def _lqg_rate(design, g):
    """Largest real part [1/s] of the LQG/LTR loop's poles with the plant's describing gain ``g``
    (the compensated plant of Eq. (35))."""
    from design.statistics import compensated_plant_matrix

    p, lqg = design.plant, design.lqg_ltr
    A = compensated_plant_matrix(p.N(np.atleast_1d(g)), p.N(lqg.linear_gain), p.B, p.C, lqg.G, design.H)
    return float(np.max(np.linalg.eigvals(A).real))


def _stable_from(design):
    """The smallest describing gain of :data:`GAIN_SPAN` at which the LQG/LTR loop is stable
    (bisection in log; its lower end if stable there), or None if it is stable nowhere up to
    the span's top."""
    lo, hi = math.log(GAIN_SPAN[0]), math.log(GAIN_SPAN[1])
    if _lqg_rate(design, GAIN_SPAN[0]) < 0.0:
        return GAIN_SPAN[0]
    if _lqg_rate(design, GAIN_SPAN[1]) >= 0.0:
        return None
    for _ in range(60):           # to 1e-8 of a decade
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _lqg_rate(design, math.exp(mid)) >= 0.0 else (lo, mid)
    return math.exp(hi)


def _single_fixed_point(design, R, f, tol):
    """The fixed point of one element's describing gain, ``f(log N) = log N(sigma(N)) - log N = 0``,
    among the gains at which the LQG/LTR loop is stable; NoFixedPointError naming why not."""
    from scipy.optimize import brentq

    from design import DesignError, NoFixedPointError

    where = f"the LQG/LTR loop has no describing-gain fixed point at R = {R:g}"
    g_s = _stable_from(design)
    if g_s is None:
        raise NoFixedPointError(f"{where}: it is unstable at every N_c in {GAIN_SPAN[0]:g} ... {GAIN_SPAN[1]:g} "
                                f"N.m.s/rad (largest real part {_lqg_rate(design, 0.0):+.3g} 1/s at N_c = 0)")
    # N_c -> 0 makes the loop marginally stable (or unstable, below g_s); from 1e6 up a decade at a
    # time to the first sign change (a nearly stuck load's gain), while the Lyapunov solve resolves it
    lo, hi = math.log(g_s) + (1e-6 if g_s > GAIN_SPAN[0] else 0.0), math.log(GAIN_SPAN[1])
    f_lo, f_hi = f(lo), f(hi)
    while f_lo * f_hi > 0 and f_hi > 0 and hi < math.log(GAIN_SPAN[2]):
        try:
            f_next = f(hi + math.log(10.0))
        except DesignError:
            break
        lo, f_lo, hi, f_hi = hi, f_hi, hi + math.log(10.0), f_next
    if f_lo * f_hi <= 0:
        return float(np.exp(brentq(f, lo, hi, xtol=tol)))
    if f_hi < 0 and g_s > GAIN_SPAN[0]:
        raise NoFixedPointError(
            f"{where}: the loop is unstable while the load slides (for N_c below {g_s:.3g} N.m.s/rad; "
            f"largest real part {_lqg_rate(design, 0.0):+.3g} 1/s at N_c = 0), and at every stable N_c "
            f"its own statistics (Eq. (35)) give a smaller one: no stationary operating point")
    if f_hi < 0:
        raise NoFixedPointError(f"{where}: at every N_c in {GAIN_SPAN[0]:g} ... {GAIN_SPAN[1]:g} N.m.s/rad its "
                                f"own statistics give a smaller one (the load slides as if without friction)")
    raise NoFixedPointError(
        f"{where} for N_c in {math.exp(lo):.0e} ... {math.exp(hi):.0e} (its command is too weak to keep "
        "the load moving: the load sticks)")


def lqg_span(design):
    """``[(R, gains or None, why)]`` of the LQG/LTR loop at the design's :meth:`~design.Design.span_R`:
    the describing gains of its fixed point, or None and the reason where it has none."""
    from design import DesignError

    out = []
    for R in design.span_R():
        try:
            out.append((R, lqg_operating_gains(design, R), None))
        except DesignError as exc:
            out.append((R, None, str(exc)))
    return out


def _no_fixed_point_lines(span):
    """Lines naming the R of Fig. 7's set where the LQG/LTR loop has no fixed point, each with its
    reason as computed (R that share a reason are named together)."""
    why = {}
    for R, g, reason in span:
        if g is None:
            # the reason without its "... at R = x" head: the line names the R itself
            why.setdefault(reason.split(": ", 1)[-1], []).append(R)
    return [f"LQG/LTR loop at R = {', '.join(f'{R:.0e}' for R in Rs)}: not drawn, no describing-gain "
            f"fixed point: {reason}" for reason, Rs in why.items()]


#: Footnotes of the figures: font size [pt] and line height [pt].
NOTE_PT, NOTE_LINE_PT = 7.0, 9.0


def _footnote(fig, lines):
    """``lines`` wrapped to the figure's width at its bottom; returns the figure fraction they take
    (the panels' layout keeps clear of it: ``_save(rect=...)`` or a constrained layout's rect)."""
    import textwrap

    if not lines:
        return 0.0
    width = int(fig.get_figwidth() * 72.0 / (0.56 * NOTE_PT))      # characters of a line
    text = "\n".join(textwrap.fill(ln, width) for ln in lines)
    fig.text(0.5, 0.01, text, ha="center", va="bottom", fontsize=NOTE_PT)
    return (len(text.splitlines()) * NOTE_LINE_PT + 8.0) / (fig.get_figheight() * 72.0)


def _sv_axes(ax, title):
    ax.set_xscale("log")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("frequency $\\omega$ [rad/s]")
    ax.set_ylabel("singular value [dB]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)


def _linear_N(design):
    return design.plant.N(design.lqg_ltr.linear_gain)


def _bounds(design):
    """The design's spec bounds (``options.spec_bounds``; the paper's by default)."""
    from design.specs import SpecBounds

    return SpecBounds.from_dict(getattr(design.options, "spec_bounds", None))


def _crossover_band(ax, design):
    """Shade spec 2's crossover band of the design on a frequency axis."""
    lo, hi = _bounds(design).crossover_band
    ax.axvspan(lo, hi, color="C2", alpha=0.12, lw=0,
               label=f"spec 2: crossover in {lo:g} ... {hi:g} rad/s")


def fig05(design, path, omega):
    from design import analysis as an

    plt = _plt()
    A = _linear_N(design)
    Gf = an.target_loop(A, design.plant.C, design.H)
    wc = an.crossover_frequency(Gf)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(omega, an.singular_values_db(Gf, omega)[0], label="$G_f(s)=C(sI-A)^{-1}H$")
    ax.axvline(wc, color="C3", ls="--", lw=0.8, label=f"crossover {wc:.2f} rad/s")
    _crossover_band(ax, design)
    _sv_axes(ax, f"Fig. 5: target filter loop ($\\mu$ = {design.tfl.mu:g})")
    ax.legend()
    _save(fig, path)
    return fig


def fig06(design, path, omega):
    from design import analysis as an

    plt = _plt()
    A = _linear_N(design)
    p = design.plant
    Gf = an.target_loop(A, p.C, design.H)
    T = an.loop(A, p.B, p.C, design.lqg_ltr.G, design.H)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(omega, an.singular_values_db(Gf, omega)[0], "--", label="target $G_f(s)$")
    ax.plot(omega, an.singular_values_db(T, omega)[0],
            label=f"recovered $P(s)K(s)$, $\\rho$ = {design.lqg_ltr.rho:g}")
    _sv_axes(ax, f"Fig. 6: recovered open-loop TF ({_name(design, 'lqg')})")
    ax.legend()
    _save(fig, path)
    return fig


def coinciding(curves, tol_db=COINCIDE_DB):
    """Pairs ``(i, j, max |difference| [dB])`` of curves that agree within ``tol_db`` everywhere."""
    out = []
    for i in range(len(curves)):
        for j in range(i + 1, len(curves)):
            gap = float(np.max(np.abs(np.asarray(curves[i]) - np.asarray(curves[j]))))
            if gap < tol_db:
                out.append((i, j, gap))
    return out


_STYLES = ("-", "--", ":", "-.")
_MARKERS = ("o", "s", "^", "D", "v", "x", "+")


def fig07(design, path, omega, R_values=None):
    """Fig. 7: the LQG/LTR loops at the plant's describing gains of their own fixed points; a
    footnote names the R without one and why (computed: :func:`lqg_operating_gains`).
    Returns the (closed) figure."""
    from design import analysis as an

    plt = _plt()
    p = design.plant
    A = _linear_N(design)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    curves, labels = [], []
    span = lqg_span(design) if R_values is None else [(R, lqg_operating_gains(design, R), None)
                                                       for R in R_values]
    R_values = [R for R, g, _ in span if g is not None]
    for k, (R, g) in enumerate((R, g) for R, g, _ in span if g is not None):
        T = an.loop(p.N(g), p.B, p.C, design.lqg_ltr.G, design.H, N_comp=A)
        sv = an.singular_values_db(T, omega)[0]
        labels.append(f"R = {R:.0e}")
        curves.append(sv)
        # distinct style and sparse markers: curves that coincide stay visible
        ax.plot(omega, sv, ls=_STYLES[k % 4], marker=_MARKERS[k % 7], markevery=(k * 13, 40 + 7 * k),
                ms=5, mfc="none", lw=1.4 + 0.6 * (len(R_values) - 1 - k) / max(1, len(R_values) - 1),
                label=f"{labels[-1]} ($N_c$ = {float(g[0]):.3g} N.m.s/rad)")
    same = coinciding(curves)
    _crossover_band(ax, design)
    _sv_axes(ax, f"Fig. 7: {_name(design, 'lqg')} compensator, statistically linearized plant")
    if not curves:          # the frequency axis of the other figures, and why it is empty
        ax.set_xlim(omega[0], omega[-1])
        ax.text(0.5, 0.5, "no LQG/LTR operating point to draw (see below)", transform=ax.transAxes,
                ha="center", va="center")
    ax.legend()
    notes = ["; ".join(f"{labels[i]} and {labels[j]} coincide to the eye (max difference {gap:.2g} dB)"
                       for i, j, gap in same)] if same else []
    bottom = _footnote(fig, notes + _no_fixed_point_lines(span))
    _save(fig, path, rect=(0, bottom, 1, 1) if bottom else None)
    return fig


def _steps(experiments, controller, title, path):
    """y(t)/r and, beside it, the control signal u(t) of each step experiment; a diverged one
    (``Experiment.status``) does not set the axes: it is clipped and labelled (:mod:`qlqg.report.axes`)."""
    from qlqg.cosim.metrics import DIVERGED
    from qlqg.report.axes import Curve, draw, onset

    plt = _plt()
    fig, (ax, axu) = plt.subplots(1, 2, figsize=(10.4, 4.2))
    runs = [e for e in experiments if e.controller == controller]
    if not runs:
        plt.close(fig)
        raise ValueError(f"no experiment of controller {controller!r} to plot")
    ys, us = [], []
    for k, e in enumerate(runs):
        gone = e.status == DIVERGED
        end = slice(0, onset(e.r, e.y)) if gone else slice(None)
        label, style = f"r = {e.amplitude_deg:g} deg", {"color": f"C{k}"}
        ys.append(Curve(e.time, e.y / e.r[-1], label, label, gone, end, style))
        us.append(Curve(e.time, e.u, label, label, gone, end, style))
    draw(ax, ys)
    axu.set_yscale("symlog", linthresh=1e-3)      # 0.5 and 50 deg differ by 100x in u
    draw(axu, us, unit="N.m")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.axhspan(0.98, 1.02, color="0.85", alpha=0.5, label="2 % band")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("normalized output $y/r$ [-]")
    ax.set_title("output")
    ax.grid(True, alpha=0.3)
    gone = any(c.diverged for c in ys)      # cut where they left the axes: the right side is free
    ax.legend(loc="center right" if gone else "lower right")
    axu.set_xlabel("time t [s]")
    axu.set_ylabel("control signal u [N.m]")
    axu.set_title("control signal (symmetric log scale)")
    axu.grid(True, which="both", alpha=0.3)
    axu.legend(loc="center right" if gone else "upper right")
    fig.suptitle(title)
    _save(fig, path)
    return fig


def fig09(design, path):
    plt = _plt()
    from design import ridf

    rel = design.relation[0]
    s, N = np.asarray(rel["sigma_z2"]), np.asarray(rel["N_c"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    if np.all(N == 0.0):           # a linear plant (T_c = 0): N_c = 0, no log axis for it
        ax.semilogx(s, N, "o-", label="designed $N_c(\\sigma_{z2})$ = 0 (linear plant, $T_c$ = 0)")
        ax.set_ylim(-1.0, 1.0)
        ax.set_xlabel("$\\sigma_{z2}$ [rad/s]")
        ax.set_ylabel("$N_c$ [N.m/(rad/s)]")
        ax.set_title("Fig. 9: quasi-linear gain $N_c$ versus $\\sigma_{z2}$")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        _save(fig, path)
        return
    ax.loglog(s, N, "o-", label="designed $N_c(\\sigma_{z2})$ (operating points)")
    el = design.plant.elements[0]
    gaps = []                       # max relative gap of each other curve to N_c at the points
    if el.kind == "coulomb":
        ss = np.logspace(np.log10(s.min()) - 0.5, np.log10(s.max()) + 0.5, 200)
        ax.loglog(ss, ridf.coulomb(ss, el.params["T_c"]), ":",
                  label="RIDF of $T_c$ sgn, $\\sqrt{2/\\pi}\\,T_c/\\sigma$")
        gaps.append(("the Coulomb RIDF", float(np.max(np.abs(ridf.coulomb(s, el.params["T_c"]) / N - 1)))))
    if design.nonlinearity:
        from design import iridf

        x, f = design.nonlinearity[0]
        ss = np.logspace(np.log10(s.min()) - 0.5, np.log10(s.max()) + 0.5, 200)
        ax.loglog(ss, iridf.table_ridf(x, f, ss), "--", label="RIDF of the synthesized f (check)")
        gaps.append(("the synthesized f's RIDF", float(np.max(np.abs(iridf.table_ridf(x, f, s) / N - 1)))))
    ax.set_xlabel("$\\sigma_{z2}$ [rad/s]")
    ax.set_ylabel("$N_c$ [N.m/(rad/s)]")
    ax.set_title("Fig. 9: quasi-linear gain $N_c$ versus $\\sigma_{z2}$")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    same = [(name, g) for name, g in gaps if g < 0.01]     # 1 %: closer than a line width here
    if same:
        fig.text(0.5, 0.01, "The curves coincide at the operating points:\nN_c equals " + " and ".join(
            f"{name} within {100 * g:.2g} %" for name, g in same), ha="center", va="bottom", fontsize=8)
    _save(fig, path, rect=(0, 0.08, 1, 1) if same else None)
    return fig


def fig10(design, path):
    plt = _plt()
    if not design.nonlinearity:
        raise ValueError("the design has no synthesized nonlinearity (IRIDF table) to plot")
    from design import iridf

    x, f = (np.asarray(a, dtype=float) for a in design.nonlinearity[0])
    el = design.plant.elements[0]
    T_c = el.params.get("T_c") if el.kind == "coulomb" else None
    rel = design.relation[0]
    xmax = 3.0 * float(np.max(rel["sigma_z2"]))
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, 2, figsize=(10.4, 4.2))
    for ax, span, title in ((axes[0], xmax, "operating range"),
                            (axes[1], max(4.0 * x[1], 1e-9) if x.size > 2 else xmax / 100, "near zero")):
        v = np.linspace(-span, span, 2001)
        ax.plot(v, iridf.table_eval(x, f, v), label="synthesized f(x) (IRIDF)")
        if T_c is not None:
            ax.plot(v, T_c * np.sign(v), ":", label="$T_c$ sgn(x)")
        ax.set_xlabel("x = $z_2$ [rad/s]")
        ax.set_ylabel("f(x) [N.m]")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        # few ticks, the power of ten once at the axis end: labels like 0.0008 do not run together
        ax.xaxis.set_major_locator(MaxNLocator(5, symmetric=True))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
    # one legend below both panels: inside a panel, a legend wider than half of it covers
    # the step of f at x = 0 wherever it is placed
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=2)
    fig.suptitle("Fig. 10: desired nonlinear function for the Coulomb friction")
    _save(fig, path, rect=(0, 0.07, 1, 1))
    return fig


def _groups(pairs, n):
    """Connected groups (size > 1) of indices from coinciding pairs."""
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i
    for i, j, _ in pairs:
        parent[root(j)] = root(i)
    groups = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return [g for g in groups.values() if len(g) > 1]


def fig12(design, path, omega):
    """The QLQG/LTR loops, colored by R on a sequential colormap (with a colorbar), the target
    loop overlaid, and a second panel near crossover showing each loop's deviation from the
    target loop, where the operating points differ. Returns the groups of R whose curves
    coincide there (within 0.05 dB) in its title. Returns the (closed) figure."""
    from design import analysis as an
    import matplotlib as mpl
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    plt = _plt()
    p = design.plant
    fig, (ax, axz) = plt.subplots(1, 2, figsize=(11.0, 4.6), layout="constrained",
                                  gridspec_kw={"width_ratios": [1.3, 1]})
    Rs = [float(np.ravel(op.R)[0]) for op in design.operating_points]
    norm = mpl.colors.LogNorm(vmin=min(Rs), vmax=max(Rs))
    cmap = mpl.colormaps["viridis"]
    Gf = an.target_loop(_linear_N(design), p.C, design.H)
    gf = an.singular_values_db(Gf, omega)[0]
    lo, hi = _bounds(design).crossover_band        # 1 ... 100 rad/s around the paper's band, wider
    wz = np.logspace(math.log10(min(1.0, lo / 3.0)), math.log10(max(100.0, 3.0 * hi)), 200)  # for another
    gfz = an.singular_values_db(Gf, wz)[0]
    devs = []
    for k, (op, R) in enumerate(zip(design.operating_points, Rs)):
        T = an.loop(p.N(op.gains_plant), p.B, p.C, design.G, design.H, N_comp=p.N(op.gains_compensator))
        style = dict(color=cmap(norm(R)), ls=_STYLES[k % 4], lw=1.4)
        ax.plot(omega, an.singular_values_db(T, omega)[0], **style)
        devs.append(an.singular_values_db(T, wz)[0] - gfz)
        axz.plot(wz, devs[-1], label=f"R = {R:.0e}", **style)
    ax.plot(omega, gf, "k--", lw=1.0, label="target loop $G_f$")
    _crossover_band(ax, design)
    _crossover_band(axz, design)
    _sv_axes(ax, "all frequencies")
    ax.legend(loc="upper right")
    axz.axhline(0.0, color="k", ls="--", lw=1.0, label="target loop $G_f$")
    axz.set_xscale("log")
    axz.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axz.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    axz.xaxis.set_minor_formatter(NullFormatter())
    axz.set_xlabel("frequency $\\omega$ [rad/s]")
    axz.set_ylabel("$\\sigma(T) - \\sigma(G_f)$ [dB]")
    axz.set_title("near crossover: deviation from the target loop")
    axz.grid(True, which="both", alpha=0.3)
    axz.legend(fontsize=7, ncol=2, loc="lower left")
    cb = fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=[ax, axz], pad=0.01)
    cb.set_label("command intensity R (operating point)")
    groups = _groups(coinciding(devs, tol_db=0.05), len(devs))
    title = f"Fig. 12: {_name(design, 'qlqg')} loop at the operating points R = {min(Rs):.0e} ... {max(Rs):.0e}"
    if groups:
        title += "\n" + "; ".join(
            f"R = {', '.join(f'{Rs[i]:.0e}' for i in g)} coincide within 0.05 dB" for g in groups)
    fig.suptitle(title, fontsize=10)
    _save(fig, path, layout=False)
    return fig


def fig_specs(design, path, omega):
    """sigma_max(S) and sigma_max(T_cl) of the LQG/LTR loop (Fig. 7's R) and the QLQG/LTR
    loops (Fig. 12's R) with the bounds of spec 3 and spec 4 that the design and the report
    check (the design's ``options.spec_bounds``). Returns the (closed) figure."""
    from design import analysis as an
    import matplotlib as mpl

    plt = _plt()
    p = design.plant
    A = _linear_N(design)
    fig, (axS, axT) = plt.subplots(1, 2, figsize=(11.0, 4.6), layout="constrained")
    Rs = [float(np.ravel(op.R)[0]) for op in design.operating_points]
    norm = mpl.colors.LogNorm(vmin=min(Rs), vmax=max(Rs))
    cmap = mpl.colormaps["viridis"]
    loops = []
    for op, R in zip(design.operating_points, Rs):
        loops.append((an.loop(p.N(op.gains_plant), p.B, p.C, design.G, design.H,
                              N_comp=p.N(op.gains_compensator)),
                      dict(color=cmap(norm(R)), lw=1.2), None))
    span = lqg_span(design)
    n_lqg = 0
    for k, (R, g) in enumerate((R, g) for R, g, _ in span if g is not None):
        loops.append((an.loop(p.N(g), p.B, p.C, design.lqg_ltr.G, design.H, N_comp=A),
                      dict(color="C3", ls=_STYLES[(k + 1) % 4], lw=1.0), f"{_name(design, 'lqg')}, R = {R:.0e}"))
        n_lqg += 1
    for T, style, label in loops:
        axS.plot(omega, an.singular_values_db(an.sensitivity(T), omega)[0], label=label, **style)
        axT.plot(omega, an.singular_values_db(an.complementary_sensitivity(T), omega)[0], label=label, **style)
    wl, wr = omega[0], omega[-1]
    b = _bounds(design)
    ws, bs = b.sensitivity_up_to_rad_s, b.sensitivity_bound_dB
    wt, bt = b.complementary_sensitivity_from_rad_s, b.complementary_sensitivity_bound_dB
    axS.plot([wl, ws], [bs, bs], color="k", lw=2.5,
             label=f"spec 3: < {bs:g} dB for $\\omega$ <= {ws:g} rad/s")
    axT.plot([wt, wr], [bt, bt], color="k", lw=2.5,
             label=f"spec 4: < {bt:g} dB for $\\omega$ >= {wt:g} rad/s")
    for a, title in ((axS, "sensitivity $\\sigma_{max}(S)$, $S = (I + T)^{-1}$"),
                     (axT, "closed loop $\\sigma_{max}(T (I + T)^{-1})$")):
        _sv_axes(a, title)
        a.set_ylim(min(-80.0, bs - 20.0, bt - 20.0), 15)
        a.legend(loc="lower right" if a is axS else "lower left", fontsize=8)
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=[axS, axT], pad=0.02)
    cb.set_label(f"{_name(design, 'qlqg')} operating point R")
    lqg = f"{_name(design, 'lqg')} red" if n_lqg else f"no {_name(design, 'lqg')} loop: see below"
    fig.suptitle(f"Specs 3 and 4: sensitivity and closed loop with their bounds ({_name(design, 'qlqg')} colored by "
                 f"R, {lqg})"
                 + ("" if b.is_paper() else "\nthe design's own bounds ([specs]), not the paper's"))
    bottom = _footnote(fig, _no_fixed_point_lines(span))
    if bottom:          # the constrained layout keeps the panels (and their x labels) above it
        fig.get_layout_engine().set(rect=(0, bottom, 1, 1 - bottom))
    _save(fig, path, layout=False)
    return fig


def make_figures(design, experiments: Sequence, out_dir: str | os.PathLike,
                 omega: np.ndarray | None = None) -> dict[int, Path]:
    """Write Fig. 5, 6, 7, 8, 9, 10, 12, 13 and the specs figure as PNG files into ``out_dir``.

    Parameters
    ----------
    design : design.Design or path-like
        The design (or its ``design.json``).
    experiments : sequence of qlqg.studies.experiments.Experiment
        The step experiments (both controllers) for Fig. 8 and 13.
    out_dir : path-like
        Target directory (created).
    omega : ndarray, optional
        Frequency grid [rad/s]; default 1e-2 ... 1e4.

    Returns
    -------
    dict
        Figure number (or :data:`EXTRA_FIGURES` name) -> path.
    """
    d = _as_design(design)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w = np.logspace(-2, 4, 600) if omega is None else np.asarray(omega, dtype=float)
    paths = {k: out / v for k, v in FIGURES.items()}
    paths.update({k: out / v for k, v in EXTRA_FIGURES.items()})
    fig05(d, paths[5], w)
    fig06(d, paths[6], w)
    fig07(d, paths[7], w)
    _steps(experiments, "lqg", step_title(d, "lqg"), paths[8])
    fig09(d, paths[9])
    fig10(d, paths[10])
    fig12(d, paths[12], w)
    _steps(experiments, "qlqg", step_title(d, "qlqg"), paths[13])
    fig_specs(d, paths["specs"], w)
    return paths

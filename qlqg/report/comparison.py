"""Section 7 of the report: integral action, friction you do not know, the practitioner's baseline.

Renders the data of :func:`qlqg.studies.comparison.comparison_study` (and the limit-cycle
prediction beside the co-simulated check): one table and one figure per experiment, and
the paper's "no steady-state error" claim judged again for the integral design.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["COMPARISON_FIGURES", "comparison_figures", "comparison_lines", "limit_cycle_lines", "SSE_BAR_PCT",
           "diverged_runs", "integral_claim_sentence", "prefilter_lag_sentence", "prefilter_overshoot_sentence",
           "hunting_cells", "left_out_lines", "steps_figure", "disturbance_figure", "sine_figure", "mismatch_figure"]

#: The figures of section 7, by name: their files in figures/.
COMPARISON_FIGURES = {name: f"{name}.png" for name in ("compare_steps", "compare_disturbance", "compare_sine",
                                                        "compare_mismatch")}

#: The claim "no steady-state error" holds for a design whose |steady-state error| stays within
#: this at every step (the bar the integral design is held to).
SSE_BAR_PCT = 0.2
_ORDER = ("lqg", "qlqg", "qlqg_integral", "pid")
_STYLE = {"lqg": ("tab:blue", "--"), "qlqg": ("tab:orange", "-"), "qlqg_integral": ("tab:green", "-"),
          "pid": ("tab:red", ":")}


def _models_words(settings):
    """What the loops stepped (the study's ``settings["models"]``; a study of before it says nothing)."""
    return {"c": "the native FMUs' models, the C twins of the controller's and the plant's (within rounding "
                 "of the Python models the pythonfmu FMUs run)",
            "python": "the controller's and the plant's Python models (the code the pythonfmu FMUs run)"}.get(
        settings.get("models"), "the controller's and the plant's models")


def _keys(data):
    return [k for k in _ORDER if k in data["steps"]]


#: Height [in] the legend below a figure's panels takes (:func:`qlqg.report.axes.figure_legend`).
LEGEND_IN = 0.35


def _traced(data):
    """The controllers with traces, in the figures' order."""
    return [k for k in _ORDER if k in data["traces"]]


def comparison_figures(data, out_dir):
    """One PNG per experiment: ``{"compare_steps": path, ...}`` (written atomically).

    Every panel's limits are set by the runs that did not diverge; a diverged run is drawn
    clipped, labelled "diverged" in the legend and on the panel (:mod:`qlqg.report.axes`); the
    torque panels clip a short spike (a PID's derivative kick) and write its peak.
    """
    from qlqg.report.figures import _save

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, draw in (("compare_steps", steps_figure), ("compare_disturbance", disturbance_figure),
                       ("compare_sine", sine_figure), ("compare_mismatch", mismatch_figure)):
        paths[name] = out_dir / COMPARISON_FIGURES[name]
        fig = draw(data)
        _save(fig, paths[name], rect=(0, LEGEND_IN / fig.get_figheight(), 1, 1))   # the legend below
    return paths


def _curve(data, key, res, v, keep=None):
    """The :class:`qlqg.report.axes.Curve` of controller ``key``'s run ``res`` with values ``v``
    (the samples of ``keep`` only, if given)."""
    from qlqg.report.axes import curve

    color, ls = _STYLE[key]
    label = data["controllers"][key]
    return curve(res.t, v, res.r, res.y, label, label, keep=keep, color=color, ls=ls, lw=1.2)


def drawn_text(data) -> str:
    """``"the four controllers"``, or ``"3 controllers (PID + Coulomb feed-forward left out)"``: the
    controllers a figure of section 7 draws, counted from its traces."""
    from qlqg.report.format import and_list

    n, labels = len(_traced(data)), data.get("controllers") or {}
    out = [labels.get(k, k) for k in _ORDER if k in (data.get("left_out") or {}) and k not in data["traces"]]
    head = "the four controllers" if n == 4 else f"{n} controller{'s' if n != 1 else ''}"
    return head + (f" ({and_list(out)} left out)" if out else "")


def _step_degs(data):
    traces = data["traces"][_traced(data)[0]]
    return sorted({float(k.split("_")[1]) for k in traces if k.startswith("step_")})


def _panels(data, nrows, ncols, **kw):
    """``(traces, controllers, fig, axes)`` of a figure of section 7 with nrows x ncols panels."""
    from qlqg.report.figures import _plt

    fig, axes = _plt().subplots(nrows, ncols, **kw)
    return data["traces"], _traced(data), fig, axes


def _finished(fig, axes, title):
    """The figure with its legend below the panels and its title."""
    from qlqg.report.axes import figure_legend

    figure_legend(fig, axes)
    fig.suptitle(title)
    return fig


def steps_figure(data):
    """y/r (top) and the torque u (bottom) of each controller's steps."""
    from qlqg.report.axes import draw

    degs = _step_degs(data)
    traces, keys, fig, axes = _panels(data, 2, len(degs), figsize=(4.2 * len(degs), 6.2), squeeze=False)
    for j, deg in enumerate(degs):
        runs = [(key, traces[key][f"step_{deg:g}"]) for key in keys]
        draw(axes[0, j], [_curve(data, k, res, res.y / math.radians(deg)) for k, res in runs])
        draw(axes[1, j], [_curve(data, k, res, res.u) for k, res in runs], unit="N.m", clip_spikes=True)
        axes[0, j].axhspan(0.98, 1.02, color="0.9", zorder=0)
        axes[0, j].set_title(f"{deg:g} deg step")
        axes[0, j].set_ylabel("y / r")
        axes[1, j].set_ylabel("u [N.m]")
        axes[1, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    return _finished(fig, axes, f"Steps: {drawn_text(data)} on the same stick-slip plant (grey: the 2 % band)")


def disturbance_figure(data):
    """r - y of each controller, from the load at rest at the command through the torque step."""
    from qlqg.report.axes import draw, limits

    st = data["settings"]["disturbance"]
    traces, keys, fig, axes = _panels(data, 1, 2, figsize=(11, 4.2), sharey=True)
    panels = []
    for name in ("plus", "minus"):
        curves = []
        for key in keys:
            res = traces[key][f"disturbance_{name}"]
            w = res.t >= st["t_s"] - 0.5              # the load at rest at the command, then the torque
            curves.append(_curve(data, key, res, np.degrees(res.r - res.y), keep=w))
        panels.append(curves)
    lim = limits([c for curves in panels for c in curves])       # the panels share their y axis
    for ax, curves, sign in zip(axes, panels, ("+", "-")):
        draw(ax, curves, lim, unit="deg")
        ax.axvline(st["t_s"], color="0.5", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_title(f"tau_d = {sign}{st['tau_d_Nm']:g} N.m from t = {st['t_s']:g} s")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("r - y [deg]")
    return _finished(fig, axes, f"Load disturbance, load held at {st['deg']:g} deg: {drawn_text(data)}")


def sine_figure(data):
    """y and r - y of each controller through the slow sine's velocity reversals."""
    from qlqg.report.axes import Curve, draw, figure_legend

    s = data["settings"]["sine"]
    traces, keys, fig, axes = _panels(data, 2, 1, figsize=(7.5, 6.0), sharex=True)
    runs = [(key, traces[key]["sine"]) for key in keys]
    res = runs[0][1]
    command = Curve(res.t, np.degrees(res.r), "command r", "r", style={"color": "k", "lw": 0.8})
    draw(axes[0], [*(_curve(data, k, r, np.degrees(r.y)) for k, r in runs), command], unit="deg")
    draw(axes[1], [_curve(data, k, r, np.degrees(r.r - r.y)) for k, r in runs], unit="deg")
    figure_legend(fig, axes)
    period = 1.0 / s["hz"]
    for t_rev in np.arange(0.25 * period, s["stop_s"] - 0.25 * period + 1e-9, 0.5 * period):
        for ax in axes:                            # r = A sin(w t): its velocity reverses there
            ax.axvline(t_rev, color="0.6", lw=0.6)
    axes[0].set_ylabel("y [deg]")
    axes[1].set_ylabel("r - y [deg]")
    axes[1].set_xlabel("t [s] (grey: the command's velocity reversals)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Slow sine: {s['deg']:g} deg at {s['hz']:g} Hz, {drawn_text(data)}")
    return fig


def mismatch_figure(data):
    """y/r of each controller's steps with the plant's T_c below and above the designed one."""
    from qlqg.report.axes import draw

    degs, scales = _step_degs(data), data["settings"]["mismatch"]
    traces, keys, fig, axes = _panels(data, len(scales), len(degs),
                                      figsize=(4.2 * len(degs), 3.1 * len(scales)), squeeze=False)
    for i, sc in enumerate(scales):
        for j, deg in enumerate(degs):
            runs = [(key, traces[key][f"mismatch_{sc:g}_{deg:g}"]) for key in keys]
            draw(axes[i, j], [_curve(data, k, res, res.y / math.radians(deg)) for k, res in runs])
            axes[i, j].axhspan(0.98, 1.02, color="0.9", zorder=0)
            axes[i, j].set_title(f"plant T_c x {sc:g}, {deg:g} deg")
            axes[i, j].grid(True, alpha=0.3)
            axes[i, j].set_ylabel("y / r")
    for j in range(len(degs)):
        axes[-1, j].set_xlabel("t [s]")
    return _finished(fig, axes, "Friction mismatch: the plant's T_c x " + " and x ".join(f"{x:g}" for x in scales)
                     + f" of the designed one, {drawn_text(data)}")


def _f(x, spec=".2f", unit=""):
    return "not settled" if isinstance(x, float) and math.isnan(x) else format(x, spec) + unit


def _rel(p, base):
    return os.path.relpath(p, base) if base is not None else str(p)


def _diverged(m) -> bool:
    """True for a run of the comparison whose ``status`` is "diverged" (:mod:`qlqg.cosim.metrics`)."""
    from qlqg.cosim.metrics import DIVERGED

    return (m or {}).get("status") == DIVERGED


def _cells(m, cells):
    """The table cells of one run: ``cells`` (formatted), or "diverged" in each for a diverged run."""
    from qlqg.report.format import DIVERGED_CELL

    return [DIVERGED_CELL] * len(cells) if _diverged(m) else cells


def _span(values, spec) -> str:
    """``"7.93 ... 8.88"`` (one number if they print alike)."""
    lo, hi = format(min(values), spec), format(max(values), spec)
    return lo if lo == hi else f"{lo} ... {hi}"


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def diverged_runs(data) -> list[str]:
    """``["section 7: LQG/LTR steps 0.5, 5 and 50 deg, ...", "section 7.5: ..."]``: the comparison's
    diverged runs, for the top of the report (none: [])."""
    from qlqg.report.format import and_list

    if not data or "error" in data:
        return []
    labels = data.get("controllers", {})
    per = []
    for key in _keys(data):
        what = []
        steps = [f"{float(deg):g}" for deg, m in data["steps"][key].items() if _diverged(m)]
        if steps:
            what.append(f"steps {and_list(steps)} deg")
        dist = [f"{m['tau_d_Nm']:+g} N.m" for m in data.get("disturbance", {}).get(key, {}).values() if _diverged(m)]
        if dist:
            what.append(f"disturbance {and_list(dist)}")
        if _diverged(data.get("sine", {}).get(key)):
            what.append("slow sine")
        for sc, row in data.get("mismatch", {}).get(key, {}).items():
            bad = [f"{float(deg):g}" for deg, m in row.items() if _diverged(m)]
            if bad:
                what.append(f"T_c x {float(sc):g} at {and_list(bad)} deg")
        if what:
            per.append(f"{labels.get(key, key)} ({'; '.join(what)})")
    out = [f"section 7: {', '.join(per)}"] if per else []
    lc = data.get("limit_cycle") or {}
    hunt = [labels.get(k, k) for k in _ORDER if k in lc and _diverged(lc[k].get("simulated"))]
    if hunt:
        out.append(f"section 7.5's hunting check: {and_list(hunt)}")
    return out


def integral_claim_sentence(integral_steps, plain_steps, t_end, bar=SSE_BAR_PCT) -> str:
    """The paper's "no steady-state error for any constant input", judged again with integral action.

    Parameters
    ----------
    integral_steps, plain_steps : dict
        ``{deg: step metrics}`` of :mod:`qlqg.studies.comparison` with and without integral action.
    t_end : float
        The run's length [s]: the error is ``1 - y(t_end)/r``.
    bar : float
        The bar of the verdict [%].
    """
    from qlqg.report.format import and_list

    def errors(steps):
        return ", ".join("diverged" if _diverged(m) else _sse_cell(m) for m in steps.values())

    degs = and_list([f"{float(deg):g}" for deg in integral_steps])
    text = (f"The paper's claim \"no steady-state error for any constant input\", judged again: QLQG/LTR "
            f"without integral action leaves {errors(plain_steps)}; with integral action {errors(integral_steps)} "
            f"at {degs} deg after {t_end:g} s. With the bar abs(error) <= {bar:g} %: ")
    bad = [f"{float(deg):g}" for deg, m in integral_steps.items() if _diverged(m)]
    if bad:
        return text + f"not judged (QLQG/LTR + integral {and_list(bad)} deg diverged)."
    miss = [f"{float(deg):g} deg ({_miss_reason(m, t_end)})" for deg, m in integral_steps.items()
            if m.get("oscillation") or abs(m["steady_state_error_pct"]) > bar]
    if not miss:
        return text + "**reproduced by the integral design**."
    return (text + f"**not reproduced within {t_end:g} s, even with integral action**: {and_list(miss)} "
            + ("misses" if len(miss) == 1 else "miss") + " the bar.")


def _miss_reason(m, t_end) -> str:
    """Why a step of the integral design misses the bar of :func:`integral_claim_sentence`, from its metrics:
    a cycle (no steady state), a load stuck off target through the last second, or one still moving."""
    if m.get("oscillation"):
        return (f"{m['oscillation']} at {m['oscillation_hz']:.3g} Hz in the last second: no steady state, its "
                f"error at {t_end:g} s a snapshot")
    settled = math.isfinite(m["settling_time_s"])
    err = f"{m['steady_state_error_pct']:+.3f} %"
    late = f"not settled in the 2 % band at {t_end:g} s"
    stuck = m.get("stuck_last_s_pct")
    if stuck is None or not math.isfinite(stuck):
        return err + ("" if settled else f", {late}")
    state = ("the load stuck off target through the last second" if stuck >= 100.0 else
             f"the load still moving in the last second, stuck {stuck:.2g} % of it")
    if settled:
        return f"{err}: settled in the 2 % band at {m['settling_time_s']:.3f} s, then {state}"
    return f"{err}: {state}, {late}"


def prefilter_lag_sentence(p, freq, reversals, share=0.5) -> str:
    """Whether the integral design's command prefilter ``p/(s + p)``, not friction, makes most of its
    tracking error on the slow sine, the lag and the error compared at the same instants.

    Parameters
    ----------
    p : float
        The prefilter's pole [rad/s].
    freq : float
        The sine's frequency [Hz].
    reversals : list of dict
        :func:`qlqg.studies.comparison.reversal_errors` of the integral design: ``peak_error_deg``,
        ``peak_after_s``, ``stuck_s``, ``prefilter_lag_deg``, ``prefilter_lag_at_peak_pct`` and
        ``prefilter_lag_energy_pct`` per reversal (:func:`qlqg.studies.comparison.lag_shares`).
    share : float
        "Most": the lag's share above this at every reversal, both at the instant of the peak
        error and of the error's energy over the quarter period.
    """
    w = 2.0 * math.pi * freq
    head = (f"The integral design's command prefilter p/(s + p) (p = {p:.4g} rad/s) lags the sine (2 pi f = "
            f"{w:.3g} rad/s)")
    keys = ("peak_error_deg", "peak_after_s", "prefilter_lag_at_peak_pct", "prefilter_lag_energy_pct")
    if not reversals or any(not math.isfinite(r.get("peak_error_deg", math.nan)) for r in reversals):
        return head + ": not judged (its run diverged)."
    if any(not math.isfinite(r.get(k, math.nan)) for r in reversals for k in keys):
        return head + ": not judged (no tracking error to share out: r - y is 0 after a reversal)."
    at_peak = [r["prefilter_lag_at_peak_pct"] for r in reversals]
    energy = [r["prefilter_lag_energy_pct"] for r in reversals]
    bar = 100.0 * share
    by_peak, by_energy = all(a > bar for a in at_peak), all(e > bar for e in energy)
    text = (f"{head} by up to {max(r['prefilter_lag_deg'] for r in reversals):.3g} deg in the quarter period "
            f"after a reversal. Compared at the same instants: at the peak error ("
            f"{_span([r['peak_error_deg'] for r in reversals], '.3g')} deg, "
            f"{_span([r['peak_after_s'] for r in reversals], '.3g')} s after each reversal) the lag r - r_f is "
            f"{_span(at_peak, '.0f')} % of the error r - y, and over the quarter period it explains "
            f"{_span(energy, '.0f')} % of the error's energy (1 - int (r_f - y)^2 dt / int (r - y)^2 dt); "
            f"\"most\" needs more than {bar:.0f} % of both at every reversal")
    stuck = (f"; its load is stuck {_span([r.get('stuck_s', 0.0) for r in reversals], '.3g')} s of the "
             f"{0.25 / freq:g} s after each reversal")
    if by_peak and by_energy:
        return text + ", so that lag, not friction, is most of its tracking error here."
    if by_energy:
        return (text + ", so the lag is most of the error over the quarter period but not of its peak, where "
                "r_f - y (what the loop leaves: friction, its own lag) is the larger part" + stuck + ".")
    if by_peak:
        return text + ", so the lag is most of the peak error but not of the error over the quarter period" + stuck + "."
    return text + ", so the lag is not most of its tracking error here" + stuck + "."


def prefilter_overshoot_sentence(integral_steps, bar_pct=0.5) -> str:
    """What the prefilter is for (steps: taking off the overshoot of the integrator's zero), judged on
    the integral design's steps (:mod:`qlqg.studies.comparison` metrics) with the overshoot claim's bar."""
    head = "The prefilter is there for steps, to take off the overshoot of the integrator's zero"
    if any(_diverged(m) for m in integral_steps.values()):
        return head + ": not judged (a step of the integral design diverged)."
    os_ = [m["overshoot_pct"] for m in integral_steps.values()]
    return (head + f": the integral design's steps overshoot by {_span(os_, '.2f')} % "
            f"(section 7.1), so it " + ("does" if max(os_) < bar_pct else "does not")
            + f" (bar: overshoot < {bar_pct:g} %).")


def left_out_lines(data, labels=None):
    """``**Left out** ...`` for the controllers the comparison could not run on this servo (the method
    refuses the counterpart design, no PID of the rule fits), each with its reason; [] for none."""
    labels = labels or data.get("controllers") or {}
    out = data.get("left_out") or {}
    if not out:
        return []
    return ["**Left out on this servo** (no row, curve or verdict of them below): "
            + "; ".join(f"{labels.get(k, k)}: {why}" for k, why in out.items()) + ".", ""]


def comparison_lines(data, figures=None, base=None, limit_cycle=None):
    """The report's section 7 (Markdown lines)."""
    if "error" in data:
        return ["## 7. Beyond the paper: integral action, unknown friction, and the practitioner's baseline",
                "", f"**This study failed**: {data['error']}. `qlqg run` exits with 1.", ""]
    labels, keys = data["controllers"], _keys(data)
    fig = dict(figures or {})
    st = data["settings"]
    L = ["## 7. Beyond the paper: integral action, unknown friction, and the practitioner's baseline", "",
         "Up to four controllers of the same servo on the same stick-slip plant: the paper's LQG/LTR and "
         "QLQG/LTR compensators, QLQG/LTR with integral action (`[design] integral = true`, `design.integral`: "
         "the plant augmented with an integrator of its measured output, the TFL's target loop (s + w_I)/s^2, "
         "a command prefilter), and the practitioner's PID with Coulomb friction feed-forward "
         "(`design.pid`, tuned to the QLQG/LTR loop's crossover). "
         f"Each loop couples {_models_words(st)} "
         f"as the master couples the FMUs: Jacobi, inputs held over h = {st['h_s']:g} s. A run that diverged "
         "(`qlqg.cosim.metrics`) says \"diverged\" in every cell and sentence.", "",
         "Where the integrator goes: on the tracking-error side. LQG/LTR practice puts it at the plant "
         "input, but there the compensator's own friction model (the IRIDF function, nearly a relay) holds "
         "the integrator in a false equilibrium with the load off target; on the error side the "
         "integrator's rest is y = r itself.", ""]
    L += left_out_lines(data, labels)
    L += _steps_lines(data, labels, keys, st)
    if "compare_steps" in fig:
        L += [f"![steps]({_rel(fig['compare_steps'], base)})", ""]
    if "qlqg_integral" in data["steps"]:
        L += [integral_claim_sentence(data["steps"]["qlqg_integral"], data["steps"].get("qlqg", {}),
                                      st["step_time_s"]), ""]
    L += _disturbance_lines(data, labels, keys, st)
    if "compare_disturbance" in fig:
        L += [f"![disturbance]({_rel(fig['compare_disturbance'], base)})", ""]
    L += _sine_lines(data, labels, keys, st)
    if "compare_sine" in fig:
        L += [f"![sine]({_rel(fig['compare_sine'], base)})", ""]
    L += _mismatch_lines(data, labels, keys, st)
    if "compare_mismatch" in fig:
        L += [f"![mismatch]({_rel(fig['compare_mismatch'], base)})", ""]
    if limit_cycle:
        L += limit_cycle + other_runs_lines(data, (data.get("limit_cycle") or {}).get("settings"))
    return L


def other_runs_lines(data, lc_settings=None) -> list[str]:
    """Under 7.5: what the load reversals of 7.1's and 7.4's runs are (a stick-slip cycle or an
    oscillation of the loop, at the frequency measured), and that 7.5 judges its own experiment;
    [] where no run of 7.1 or 7.4 reverses :data:`qlqg.studies.comparison.OSCILLATION_REVERSALS` times.
    """
    labels, runs = data["controllers"], []
    for key in _keys(data):
        rows = [("7.1", "", deg, m) for deg, m in data["steps"][key].items()]
        rows += [("7.4", f" at T_c x {float(sc):g}", deg, m) for sc, row in data.get("mismatch", {}).get(key, {}).items()
                 for deg, m in row.items()]
        for sec, where, deg, m in rows:
            if not _diverged(m) and m.get("oscillation"):
                what = (f"the load stuck {m['stuck_last_s_pct']:.2g} % of it: a stick-slip cycle (hunting)"
                        if m["oscillation"] == "hunting" else
                        "the load never stuck: an oscillation of the loop, not a stick-slip cycle")
                runs.append(f"{labels[key]} {float(deg):g} deg{where} ({sec}): {m['reversals_last_s']} reversals "
                            f"at {m['oscillation_hz']:.3g} Hz, {what}")
    if not runs:
        return []
    step = (f" (the {lc_settings['step_deg']:g} deg step for {lc_settings['stop_time_s']:g} s)"
            if lc_settings else "")
    return [f"7.5's verdicts are on its own experiment{step}, not on the runs of 7.1 and 7.4. Of those, these "
            f"reverse in their last second: {'; '.join(runs)}.", ""]


def _sse_cell(m) -> str:
    """The steady-state error of a step, or what the load does instead of resting ("hunting",
    "oscillating": the error at the end of the run is then a snapshot of the cycle, not a rest)."""
    return m["oscillation"] if m.get("oscillation") else f"{m['steady_state_error_pct']:+.3f} %"


def _motion_cell(m):
    """The load's velocity reversals in the last second and, from :data:`qlqg.studies.comparison.OSCILLATION_REVERSALS`
    on, what they are: ``"15: hunting at 7.49 Hz, stuck 0.9 % of it"`` or ``"8: oscillating at 4.34 Hz, never stuck"``."""
    kind, n = m.get("oscillation"), m.get("reversals_last_s", "n/a")
    if not kind:
        return n
    return (f"{n}: {kind} at {m['oscillation_hz']:.3g} Hz, "
            + (f"stuck {m['stuck_last_s_pct']:.2g} % of it" if kind == "hunting" else "never stuck"))


def _motion_words(st) -> str:
    """How section 7's tables read the load's reversals (the last second of a step)."""
    n = st.get("oscillation_reversals", 2)
    return (f"A load that reverses its velocity {n} times or more in the last second has no steady state: its "
            f"error at {st['step_time_s']:g} s is a snapshot of the cycle, and the cell says \"hunting\" (the load "
            "sticks part of that second: a stick-slip cycle) or \"oscillating\" (it never sticks: an oscillation "
            "of the loop, not a stick-slip cycle) instead, its frequency beside the reversals. A load still "
            "creeping to rest does not reverse, but leaves max abs(y/r - 1) large.")


def _steps_lines(data, labels, keys, st):
    L = [f"### 7.1 Steps ({st['step_time_s']:g} s)", "",
         f"Steady-state error 1 - y({st['step_time_s']:g} s)/r (the sign of section 2). " + _motion_words(st), "",
         "| controller | step | steady-state error | overshoot | 2 % settling | peak torque | "
         "max abs(y/r - 1), last 1 s | load reversals, last 1 s |", "|---|---|---|---|---|---|---|---|"]
    for key in keys:
        for deg, m in data["steps"][key].items():
            cells = ([None] * 6 if _diverged(m) else
                     [_sse_cell(m), f"{m['overshoot_pct']:.2f} %",
                      _f(m['settling_time_s'], '.3f', ' s'), f"{m['peak_torque_Nm']:.4g} N.m",
                      f"{m['last_second_pct']:.3f} %", _motion_cell(m)])
            L.append(_row(labels[key], f"{float(deg):g} deg", *_cells(m, cells)))
    return L + [""]


def _disturbance_lines(data, labels, keys, st):
    d = st["disturbance"]
    L = [f"### 7.2 Load disturbance (tau_d = +-{d['tau_d_Nm']:g} N.m = 2 T_c from t = {d['t_s']:g} s, load "
         f"held at {d['deg']:g} deg)", "",
         "Both signs: a controller whose integrator has wound up against the stuck load before the torque "
         "comes meets one sign with the torque it already holds, the other against it. Errors r - y.", "",
         "| controller | tau_d | error before | peak abs(r - y) after | error at the end |",
         "|---|---|---|---|---|"]
    for key in keys:
        for name in ("plus", "minus"):
            m = data["disturbance"][key][name]
            cells = ([None] * 3 if _diverged(m) else
                     [f"{m['error_before_deg']:+.4f} deg", f"{m['peak_deviation_deg']:.4f} deg",
                      f"{m['final_error_deg']:+.4f} deg"])
            L.append(_row(labels[key], f"{m['tau_d_Nm']:+g} N.m", *_cells(m, cells)))
    return L + [""]


def _sine_lines(data, labels, keys, st):
    s = st["sine"]
    revs = data["sine"][keys[0]]["reversals"]
    L = [f"### 7.3 Slow sine through velocity reversals ({s['deg']:g} deg at {s['hz']:g} Hz)", "",
         "Peak abs(r - y) in the quarter period after each reversal of the command's velocity, and how long "
         "the load is stuck in it.", "",
         "| controller | " + " | ".join(f"reversal at {r['t_s']:g} s" for r in revs) + " |",
         "|---|" + "---|" * len(revs)]
    for key in keys:
        m = data["sine"][key]
        cells = [f"{r['peak_error_deg']:.3f} deg (stuck {r['stuck_s']:.3g} s)" if "stuck_s" in r else
                 f"{r['peak_error_deg']:.3f} deg" for r in m["reversals"]] if not _diverged(m) else [None] * len(revs)
        L.append(_row(labels[key], *_cells(m, cells)))
    L.append("")
    if "qlqg_integral" in data["sine"] and "integral" in data:
        ri = data["sine"]["qlqg_integral"]
        L += [prefilter_lag_sentence(data["integral"]["prefilter_rad_s"], s["hz"],
                                     [] if _diverged(ri) else ri["reversals"])
              + " " + prefilter_overshoot_sentence(data["steps"]["qlqg_integral"]), ""]
    return L


def _mismatch_lines(data, labels, keys, st):
    L = ["### 7.4 Friction mismatch (plant T_c x " + " and x ".join(f"{x:g}" for x in st["mismatch"]) + ")", "",
         "The steps of 7.1 on a plant whose friction is not the designed one, read as in 7.1. "
         + _motion_words(st), "",
         "| controller | plant T_c | step | steady-state error | overshoot | max abs(y/r - 1), last 1 s | "
         "load reversals, last 1 s |", "|---|---|---|---|---|---|---|"]
    for key in keys:
        for sc, row in data["mismatch"][key].items():
            for deg, m in row.items():
                cells = ([None] * 4 if _diverged(m) else
                         [_sse_cell(m), f"{m['overshoot_pct']:.2f} %", f"{m['last_second_pct']:.3f} %",
                          _motion_cell(m)])
                L.append(_row(labels[key], f"x {float(sc):g}", f"{float(deg):g} deg", *_cells(m, cells)))
    return L + [""]


def hunting_cells(predicted, simulated, step_deg=None) -> tuple[str, str, str]:
    """``(predicted, simulated, agreement)`` of one controller of section 7.5.

    A diverged simulation is neither hunting nor at rest: it says "diverged" and the agreement
    with the prediction is not judged. ``step_deg``: the check's step, named in its cell (the
    verdict is on that experiment, not on section 7.1's).
    """
    stable = [c for c in predicted["cycles"] if c["stable"]]
    if stable:
        pred = "hunting: " + "; ".join(f"x1 amplitude {c['amplitude_x1_rad']:.3g} rad at {c['omega_rad_s']:.3g} "
                                      f"rad/s (period {c['period_s']:.3g} s)" for c in stable)
    else:
        reason = predicted["reason"]
        pred = f"no hunting ({reason[len('none: '):] if reason.startswith('none: ') else reason})"
    if _diverged(simulated):
        return pred, "diverged", "not judged (the simulation diverged)"
    after = "" if step_deg is None else f" after its {step_deg:g} deg step"
    if simulated["hunting"]:
        sim = (f"hunting{after}: x1 fundamental {simulated['fundamental_x1_rad']:.3g} rad, period "
               f"{simulated['period_s']:.3g} s (stuck {100 * simulated['stuck_fraction']:.0f} % of the time)")
    else:
        sim = f"no hunting{after} (x1 moves by {simulated['amplitude_x1_rad']:.2g} rad in the window)"
    return pred, sim, "agrees" if bool(stable) == simulated["hunting"] else "**disagrees**"


def limit_cycle_lines(lc, labels=None):
    """Section 7.5: hunting predicted (harmonic balance) beside the simulated check."""
    if not lc:
        return []
    labels = labels or {"lqg": "LQG/LTR", "qlqg": "QLQG/LTR", "qlqg_integral": "QLQG/LTR + integral",
                        "pid": "PID + Coulomb feed-forward"}
    st = lc["settings"]
    L = ["### 7.5 Hunting: predicted by the describing-function method, checked by simulation", "",
         "Harmonic balance (`design.limit_cycle`): the sinusoidal-input describing functions of the plant's "
         "Coulomb friction (4 T_c / (pi a) at a load-speed amplitude a) and of the compensator's own "
         "nonlinearity, in the loop with the compensator, give the amplitude and frequency of every limit "
         "cycle, or show there is none; Loeb's criterion says which cycles the loop settles into. The "
         f"check: the loop with exact stick-slip from a {st['step_deg']:g} deg step for {st['stop_time_s']:g} s, "
         f"its last {st['window_s']:g} s measured (`qlqg.studies.hunting`). The method assumes a load that "
         "slides most of the cycle; a cycle in which the load sticks most of the time is outside it.", "",
         "| controller | predicted | simulated |", "|---|---|---|"]
    for key in _ORDER:
        if key not in lc:
            continue
        pred, sim, agree = hunting_cells(lc[key]["predicted"], lc[key]["simulated"], st["step_deg"])
        L.append(f"| {labels[key]} | {pred} | {sim}; {agree} |")
    L.append("")
    return L

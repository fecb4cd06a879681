"""Section 8 of the report: the compensator as the drive runs it, sampled at 20 kHz down to 500 Hz.

Renders the data of :func:`qlqg.studies.sampled.sampled_study`: the method in two sentences, one table
per compensator (spectral radius, step metrics, ripple at rest, the claims kept), the largest
sample time that keeps the paper's step claims, and what the computation delay and the encoder
cost; one figure (:data:`SAMPLED_FIGURE`).

Every sentence is a function of the values it speaks of: a diverged run is "diverged" in every
cell and sentence, never a number or a verdict; a stuck run (its load never moves) is "stuck",
never a settling time; the claims are section 2's (:mod:`qlqg.report.sampled_claims`), and with none
judged no row is kept or lost and there is no largest TS keeping them ("not judged", and why); a
spectral radius within rounding of 1 is not judged stable or unstable, a continuous regime whose
largest real part is within rounding of 0 is marginal, and a case whose linearization is not told
stable keeps and loses no claim; the ripple at rest is measured only on a run at rest.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from qlqg.cosim.stability import format_radius, rounding_side
from qlqg.report.format import compensator_label

__all__ = ["SAMPLED_FIGURE", "sampled_figure", "sampled_axes", "sampled_lines", "judged_sentence", "stability_sentence",
           "largest_ts_sentence", "radius_verdict", "delay_cost", "encoder_cost"]

#: The section's figure, its file in figures/.
SAMPLED_FIGURE = "sampled.png"
_COLOR = {"qlqg": "tab:orange", "lqg": "tab:blue"}
_TITLE = "## 8. The compensator on the drive: the sampled-data loop"
DIVERGED = "diverged"
#: Line styles of the figure: (delay, encoder) -> (style, label).
_STYLES = {(0, False): ("o-", "no delay"), (1, False): ("s--", "one sample of delay"),
           (0, True): ("^:", "no delay, encoder"), (1, True): ("v-.", "one sample of delay, encoder")}
#: A radius against 1 (qlqg.cosim.stability.rounding_side).
_STABILITY = {-1: "stable", 0: "not judged", 1: "unstable"}
#: What a case's claims cell says where its linearization is not told stable.
_NOT_STABLE = {"unstable": "not judged (unstable in its linearization at this TS)",
               "not judged": "not judged (its spectral radius is 1 within rounding)"}


def rows_of(data, kind, delay, encoder=False):
    """The cases of one compensator, delay and sensor, fastest rate first."""
    return sorted((c for c in data["cases"] if c["controller"] == kind and c["delay"] == delay
                   and c["encoder"] == encoder), key=lambda c: -c["rate_hz"])


def num(x):
    """A number of the data as float (JSON's null, the "not settled" or diverged value: NaN)."""
    return math.nan if x is None else float(x)


def diverged(m):
    return m is None or m.get("status") == DIVERGED


def stuck(m):
    """The run's load never moved (section 2's "stuck"): it has no settling time."""
    return m is not None and not diverged(m) and bool(m.get("stuck"))


def case_diverged(c):
    return c.get("status") == DIVERGED or any(diverged(m) for m in c["metrics"].values())


def metric(case, deg, key):
    m = case["metrics"].get(deg)
    return math.nan if diverged(m) else num(m[key])


def stability(c):
    """A case's linearized stability from its radius and rounding: "stable", "unstable", or "not judged"
    (1 within rounding, or the rounding unknown)."""
    return _STABILITY[rounding_side(c["spectral_radius"], 1.0, c.get("radius_rounding"))]


def label(data, kind):
    """The compensator's name, "+ integral" for a design with integral action."""
    return compensator_label(kind, bool(data.get("integral")))


# ----------------------------------------------------------------------------- figure
def _marks(ax, f, y, color, marker, text):
    """Cases without a point on this panel, as marks at height ``y`` of the axes (off scale: they set no axis)."""
    from matplotlib.transforms import blended_transform_factory

    ax.plot(f, [y] * len(f), marker, color=color, ms=7, mew=1.5, label=text,
            transform=blended_transform_factory(ax.transData, ax.transAxes))


def _panel(ax, data, key, deg):
    """One panel: a curve per (compensator, delay, sensor); diverged cases drawn as "x" on the top
    edge and stuck ones (no settling time, no overshoot to show) as "v" on the bottom edge, off
    scale: they do not set the axes; the continuous loop as a line unless it diverged or is stuck."""
    marked = False
    for kind in data["continuous"]:
        name = label(data, kind)
        gone, held = [], []
        for (delay, enc), (style, words) in _STYLES.items():
            rows = rows_of(data, kind, delay, enc)
            if not rows or (key == "radius" and enc):      # the linearization does not see the encoder
                continue
            f = [c["rate_hz"] for c in rows]
            if key == "radius":
                v = [-math.log(c["spectral_radius"]) / c["TS"] for c in rows]
            else:
                v = [math.nan if stuck(c["metrics"].get(deg)) else metric(c, deg, key) for c in rows]
                gone += [c["rate_hz"] for c in rows if diverged(c["metrics"].get(deg))]
                held += [c["rate_hz"] for c in rows if stuck(c["metrics"].get(deg))]
            ax.plot(f, v, style, color=_COLOR[kind], ms=4, label=f"{name}, {words}")
        if gone:
            _marks(ax, gone, 0.96, _COLOR[kind], "x", f"{name}: diverged (off scale)")
        if held:
            _marks(ax, held, 0.04, _COLOR[kind], "v", f"{name}: stuck, never moves (no value)")
        marked |= bool(gone or held)
        if key == "radius":
            rows = rows_of(data, kind, 0)
            if rows and not data.get("divergent", {}).get(kind):
                ax.axhline(-math.log(rows[0]["continuous_radius"]) / rows[0]["TS"], color=_COLOR[kind],
                           lw=0.8, label=f"{name} continuous")
            continue
        cont = data["continuous"][kind]["metrics"][deg]
        if diverged(cont) or stuck(cont):       # a proxy: named in the legend, drawn nowhere
            ax.plot([], [], color=_COLOR[kind], lw=0.8, ls=":",
                    label=f"{name} continuous: {'diverged' if diverged(cont) else 'stuck'}")
        elif math.isfinite(num(cont[key])):
            ax.axhline(num(cont[key]), color=_COLOR[kind], lw=0.8, label=f"{name} continuous")
    if marked:                     # bands on top and bottom for the marks, beyond every drawn point
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo - 0.15 * (hi - lo), hi + 0.15 * (hi - lo))


def sampled_axes(data):
    """The figure of :func:`sampled_figure`, drawn and not saved (the caller closes it):
    ``(fig, axes)`` with ``axes`` the 2 x 2 array of panels."""
    from qlqg.report.figures import _plt

    plt = _plt()
    big, small = f"{max(data['amplitudes_deg']):g}", f"{min(data['amplitudes_deg']):g}"
    panels = [("overshoot_pct", big, f"overshoot at {big} deg [%]"),
              ("settling_time_s", big, f"2 % settling time at {big} deg [s]"),
              ("settling_time_own_s", small, f"settling to its own final value at {small} deg [s]"),
              ("radius", None, "worst linearization: -ln(spectral radius) / TS [1/s] (< 0: unstable)")]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for ax, (key, deg, title) in zip(axes.ravel(), panels):
        _panel(ax, data, key, deg)
        ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("sample rate [Hz]")
    handles = {}
    for ax in axes.ravel():              # one legend of every curve and mark, whichever panel drew it
        for h, text in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(text, h)
    axes[0, 0].legend(list(handles.values()), list(handles), fontsize=6)
    fig.suptitle("The exported sampled compensator in closed loop with the stick-slip plant", fontsize=11)
    return fig, axes


def sampled_figure(data, out_dir):
    """Overshoot and settling time at 50 and 0.5 deg, and the slowest decay of the linearized loop,
    against the sample rate, with and without delay (and with the encoder when the study has it),
    both compensators; the continuous values as lines. A diverged case is an "x" on the panel's top
    edge, a stuck one a "v" on its bottom edge, never a point that sets the axes. Returns the path."""
    from qlqg.report.figures import _save

    out = Path(out_dir) / SAMPLED_FIGURE
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, _ = sampled_axes(data)
    _save(fig, out)
    return out


def _fmt(x, spec):
    x = num(x)
    return "not settled" if math.isnan(x) else format(x, spec)


def _regime_stability(r):
    """A regime's continuous stability from its numbers: "stable", "unstable" or "marginal"."""
    return {-1: "stable", 0: "marginal", 1: "unstable"}[rounding_side(r["alpha"], 0.0, r.get("alpha_rounding"))]


def _marginal_words(r):
    """``"marginal: an undamped mode at 223 rad/s, largest real part -7.1e-14 1/s within rounding (3e-09)"``."""
    rnd, omega = r.get("alpha_rounding"), num(r.get("omega", math.nan))
    mode = (f"an undamped mode at {omega:.3g} rad/s" if math.isfinite(omega) and omega > (rnd or 0.0)
            else "an undamped pole at 0")
    within = "rounding unknown" if rnd is None else f"within rounding ({rnd:.2g})"
    return f"marginal: {mode}, largest real part {r['alpha']:+.2g} 1/s {within}"


def _regime_state(r):
    """A regime's continuous loop in words: "stable (largest real part -0.15 1/s)", "marginal: ..."."""
    st = _regime_stability(r)
    if st == "marginal":
        return _marginal_words(r)
    return f"{st} (largest real part {r['alpha']:+.3g} 1/s)"


# ----------------------------------------------------------------------------- sentences
def judged_sentence(cont):
    """Which of the paper's claims the continuous loop reproduces by section 2's criteria, and so are
    judged here; the others with section 2's verdict on this loop (why they are not judged)."""
    if cont.get("status") == DIVERGED or any(diverged(m) for m in cont["metrics"].values()):
        amps = [a for a, m in cont["metrics"].items() if diverged(m)]
        return (f"The continuous loop diverged (at {', '.join(amps)} deg), so none of the paper's step "
                "claims is judged here, and no row below keeps or loses one.")
    why = cont.get("why") or {}
    judged = [c for c, v in cont["claims"].items() if v]
    others = [f"\"{c}\"" + (f": {why[c]}" if c in why else "") for c, v in cont["claims"].items() if not v]
    return ("The paper's step claims this loop reproduces in continuous time, by section 2's criteria on its "
            "own runs, and so are judged here: "
            + (", ".join(f"\"{c}\"" for c in judged) if judged else "none") + ". Not reproduced by the "
            f"continuous loop, so not judged (with section 2's verdict on it): {'; '.join(others) or 'none'}.")


def _metric_cells(m):
    if diverged(m):
        return DIVERGED
    settle = "stuck" if stuck(m) else _fmt(m["settling_time_s"], ".3f")
    return f"{num(m['overshoot_pct']):.2f} / {settle} / {100 * num(m['steady_state_error']):+.2f}"


def _claims_cell(c, judged):
    if case_diverged(c):
        return DIVERGED
    st = stability(c)
    if st != "stable":
        return _NOT_STABLE[st]
    if not judged:
        return "not judged"
    if all(c["claims"].get(k) is True for k in judged):
        return "yes"
    lost = [k for k in judged if c["claims"].get(k) is False]
    if lost:
        return "**no**: " + ", ".join(lost)
    why = c.get("why") or {}
    return "not judged (" + "; ".join(f"{k}: {why.get(k, 'no verdict')}" for k in judged
                                      if c["claims"].get(k) is None) + ")"


def _radius_cell(c):
    text = format_radius(c["spectral_radius"], digits=6)
    return text + " (1 within rounding)" if stability(c) == "not judged" else text


def _marginal_of(data, kind):
    """The marginal regime a TS is judged on (the study's ``marginal``; else an outer regime whose
    largest real part is within rounding of 0), or None."""
    found = (data.get("marginal") or {}).get(kind)
    return found or next((r for r in (data.get("regimes") or {}).get(kind) or []
                          if r["outer"] and _regime_stability(r) == "marginal"), None)


def _margin_cell(c, lim, marginal=None):
    if marginal or lim["TS"] is None:
        return "not judged (marginal)"
    if lim["TS"] == 0.0:
        return "unstable at every TS"
    return (">= " if lim["friction_gains"] is None else "") + f"{c['margin']:.4g}"


def _ripple_cell(c):
    if case_diverged(c) and math.isnan(num(c["ripple"])):
        return DIVERGED
    rest = c.get("rest")
    if rest is not None and not rest["at_rest"]:
        return "not at rest: " + _unrest(rest)
    r = num(c["ripple"])
    return "-" if math.isnan(r) else f"{100 * r:.3g}"


def _unrest(rest):
    """Why a run is not at rest over the ripple window (:func:`qlqg.studies.sampled.rest_state`)."""
    from qlqg.cosim.metrics import SETTLING_THRESHOLD

    parts = []
    if rest["load_span"] > SETTLING_THRESHOLD:
        parts.append(f"the load moves by {100 * rest['load_span']:.3g} % of the step")
    if rest["torque_drift"] > max(SETTLING_THRESHOLD, rest["torque_scatter"]):
        parts.append(f"u drifts by {100 * rest['torque_drift']:.3g} % of T_c/N_G")
    return " and ".join(parts) or "not at rest"


def _table(data, kind):
    """The compensator's table: the continuous row and one row per case."""
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    cont = data["continuous"][kind]
    judged = [c for c, v in cont["claims"].items() if v]
    L = ["| rate | delay | sensor | spectral radius | stable up to TS x | "
         + " | ".join(f"{a} deg: overshoot % / settling s / error %" for a in amps)
         + " | ripple at rest [% T_c/N_G] | claims kept |",
         "|---|---|---|---|---|" + "---|" * len(amps) + "---|---|"]
    cont_claims = (DIVERGED if any(diverged(m) for m in cont["metrics"].values())
                   else "all judged" if judged else "not judged")
    L.append("| continuous | - | exact | - | - | " + " | ".join(_metric_cells(cont["metrics"][a]) for a in amps)
             + f" | - | {cont_claims} |")
    lim_d, marginal = data["stability_limit"][kind], _marginal_of(data, kind)
    for enc in sorted({c["encoder"] for c in data["cases"]}):
        for delay in data["delays"]:
            for c in rows_of(data, kind, delay, enc):
                L.append(f"| {c['rate_hz'] / 1e3:g} kHz | {c['delay']} | {'encoder' if c['encoder'] else 'exact'} | "
                         f"{_radius_cell(c)} | {_margin_cell(c, lim_d[f'delay {delay}'], marginal)} | "
                         + " | ".join(_metric_cells(c["metrics"].get(a)) for a in amps)
                         + f" | {_ripple_cell(c)} | {_claims_cell(c, judged)} |")
    return L


def _limit(v):
    if v["friction_gains"] is None:
        return f"at every TS up to the export's largest ({v['TS'] * 1e3:g} ms)"
    g = v["friction_gains"]
    return (f"at every TS below {v['TS'] * 1e3:.3g} ms (the limit, set by the slopes s_c = {g['s_c']:.4g}, "
            f"s_p = {g['s_p']:.4g} N.m.s/rad)")


def _count(n, total, what):
    return f"{'every one' if n == total else n} of the {total} {what}"


def _is(n, total):
    """The verb after :func:`_count`: "every one of the 4 cases is", "2 of the 4 cases are"."""
    return "is" if n == 1 or n == total else "are"


def _where_rows(rows):
    """``"1 kHz and 0.5 kHz with one sample of delay"``: the rates of ``rows``, grouped by delay."""
    parts = []
    for delay, words in ((0, "without delay"), (1, "with one sample of delay")):
        rates = [f"{c['rate_hz'] / 1e3:g} kHz" + (" (encoder)" if c["encoder"] else "")
                 for c in rows if c["delay"] == delay]
        if rates:
            parts.append(", ".join(rates) + f" {words}")
    return "; ".join(parts)


def _by_stability(rows):
    """The rows' linearized stability in words: how many are stable, within rounding, unstable (and where)."""
    n = len(rows)
    groups = {st: [c for c in rows if stability(c) == st] for st in ("stable", "not judged", "unstable")}
    words = {"stable": "stable", "not judged": "1 within rounding (not judged)",
             "unstable": "above 1 beyond rounding (unstable in the linearization)"}
    parts = []
    for st, cs in groups.items():
        if cs:
            where = f": {_where_rows(cs)}" if st == "unstable" and len(cs) < n else ""
            parts.append(f"{_count(len(cs), n, 'cases')} {_is(len(cs), n)} {words[st]}{where}")
    return "; ".join(parts)


def stability_sentence(data, kind):
    """What the linearized loop's stability says of this compensator's cases."""
    rows = [c for c in data["cases"] if c["controller"] == kind]
    div = data.get("divergent", {}).get(kind)
    marginal = _marginal_of(data, kind)
    n_div = sum(case_diverged(c) for c in rows)
    if div:
        above = sum(c["spectral_radius"] > 1.0 and stability(c) == "unstable" for c in rows)
        return (f"The linearized loop is unstable at every TS: its continuous loop is unstable {div['where']} "
                f"(s_c = {div['s_c']:.4g}, s_p = {div['s_p']:.4g} N.m.s/rad: largest real part "
                f"{div['alpha']:+.3g} 1/s), and no sample rate makes it stable; the sampled loop's spectral "
                f"radius is above 1 in {_count(above, len(rows), 'cases')}, and "
                f"{_count(n_div, len(rows), 'cases') if n_div else 'none of the cases'} diverged in "
                "the simulation.")
    if marginal:
        text = (f"The linearized sampled loop's stability is not judged: a regime it is judged on, "
                f"{marginal['where']} (s_c = {marginal['s_c']:.4g}, s_p = {marginal['s_p']:.4g} N.m.s/rad), is "
                f"{_marginal_words(marginal)}, so there is no stability limit and no TS is told stable by it; "
                f"of the sampled cases, {_by_stability(rows)}")
    else:
        text = _limit_text(data, kind, rows)
    if n_div:
        text += (f"; yet {_count(n_div, len(rows), 'cases')} diverged in the simulation, which this "
                 "linearization does not describe")
    return text + "."


def _limit_text(data, kind, rows):
    """The stability limits against the grid, and what the rows at and beyond an inside limit say."""
    lim = data["stability_limit"][kind]
    longest = max(c["TS"] for c in rows) if rows else math.nan
    text = ("The linearized sampled loop is stable, "
            + "; ".join(f"{'with one sample of delay' if k == 'delay 1' else 'without delay'}, {_limit(v)}"
                        for k, v in lim.items()))
    inside = {k: v["TS"] for k, v in lim.items() if v["TS"] <= longest}
    if not inside:
        lost = any(c["keeps"] is False for c in rows)
        return text + f": beyond the grid's longest TS ({longest * 1e3:g} ms)" + (
            ", so where a claim is lost below, the linear loop's stability is not the cause" if lost else "")
    beyond = [c for c in rows if f"delay {c['delay']}" in inside and c["TS"] >= inside[f"delay {c['delay']}"]]
    return text + (f": inside the grid (its longest TS is {longest * 1e3:g} ms); of the "
                   f"{len(beyond)} cases at or beyond the limit, {_by_stability(beyond)}"
                   if beyond else f": inside the grid (its longest TS is {longest * 1e3:g} ms), between its rates")


def _local_sentence(data, kind):
    """The bounded regimes whose continuous loop is unstable (qlqg.cosim.stability: left, not diverged in)."""
    regimes = data.get("regimes", {}).get(kind) or []
    local = [r for r in regimes if not r["outer"] and _regime_stability(r) == "unstable"]
    outer = [r for r in regimes if r["outer"]]
    if not local or data.get("divergent", {}).get(kind) or not outer:
        return []
    parts = "; ".join(f"{r['where']} (s_c = {r['s_c']:.4g}, s_p = {r['s_p']:.4g} N.m.s/rad) the continuous loop "
                      f"itself is unstable (largest real part {r['alpha']:+.3g} 1/s)" for r in local)
    o = max(outer, key=lambda r: r["alpha"])
    if _regime_stability(o) == "stable":
        why = (f"and cannot diverge in, since the regime that decides boundedness, {o['where']}, is "
               f"{_regime_state(o)}")
    else:
        why = (f"and cannot diverge in; whether the loop stays bounded is decided by the regime {o['where']}, "
               f"which is {_regime_state(o)}, so boundedness is not judged by the linearization")
    return [f"Not in the radii above: {parts}, a regime the loop leaves (the speed grows out of the segment) "
            f"{why} (see `qlqg.cosim.stability`).", ""]


def _ended(end):
    """What ended the largest TS: the case's divergence, its linearization, or the claims it loses."""
    at = f"at {end['TS'] * 1e3:g} ms"
    if end["status"] == DIVERGED:
        return f"{at} the loop diverged"
    st = end.get("stability", "stable")
    if st == "unstable":
        return f"{at} its linearization is unstable, so it keeps no claim"
    if st == "not judged":
        return f"{at} its spectral radius is 1 within rounding, so its claims are not judged"
    if end["lost"]:
        return f"{at} it loses " + ", ".join(f"\"{k}\"" for k in end["lost"])
    why = end.get("why") or {}
    return f"{at} " + ", ".join(f"\"{k}\" is not judged ({why.get(k, 'no verdict')})"
                                for k in end.get("not_judged", []))


def largest_ts_sentence(data, kind):
    """The largest TS of the grid that keeps the judged claims, per delay and sensor, and what ended it
    (``largest_TS`` and ``largest_TS_end`` of the study)."""
    cont = data["continuous"][kind]
    head = "The largest TS of the grid (the rates above, not a bisection) up to which every TS keeps these claims: "
    if any(diverged(m) for m in cont["metrics"].values()):
        return head + "not judged (the continuous loop diverged, so no claim is judged)."
    if not any(cont["claims"].values()):
        return head + ("not judged (the continuous loop reproduces none of the paper's step claims, so there is "
                       "none to keep).")
    words = {"delay 0": "no delay", "delay 1": "one sample of delay"}
    ends = data.get("largest_TS_end", {}).get(kind, {})
    parts = []
    for key, best in data["largest_TS"][kind].items():
        shown = "none of the grid" if best is None else f"{best * 1e3:g} ms ({1.0 / best:g} Hz)"
        end = ends.get(key)
        why = "" if end is None else f" ({_ended(end)})"
        parts.append(f"{words[key[:7]]}{', with the encoder' if key.endswith('encoder') else ''}: {shown}{why}")
    return head + "; ".join(parts) + "."


def _kind_lines(data, kind):
    cont = data["continuous"][kind]
    judged = [c for c, v in cont["claims"].items() if v]
    settling = any(c.startswith("settling") for c in judged)
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    L = [f"### 8.{list(data['continuous']).index(kind) + 1} {label(data, kind)}", "",
         judged_sentence(cont), ""]
    L += _table(data, kind)
    L.append("")
    ss = metric({"metrics": cont["metrics"]}, amps[0], "steady_state_error")
    if settling and abs(abs(ss) - 0.02) < 0.001:
        L += [f"The {amps[0]} deg step's steady-state error ({100 * ss:+.2f} % continuously) lies at the "
              f"edge of the 2 % settling band, so its settling verdict turns on a few hundredths of a "
              f"percent of final error, not on the transient.", ""]
    enc = data["encoder_counts"]
    if enc and settling:
        count, band = 360.0 / enc, 0.02 * float(data["amplitudes_deg"][0])
        if band < count:
            L += [f"With the encoder, the 2 % settling band of the {amps[0]} deg step ({band:.3g} deg) is "
                  f"narrower than one count ({count:.3g} deg): no loop closed on that encoder can show it, "
                  "so the encoder rows' settling verdict at that step says more of the criterion than of "
                  "the loop.", ""]
    L += [stability_sentence(data, kind), ""]
    L += _local_sentence(data, kind)
    L += [largest_ts_sentence(data, kind), ""]
    return L


def sampled_lines(data, figure=None, base=None):
    """The report's section 8 (Markdown lines)."""
    if "error" in data:
        return [_TITLE, "", f"**This study failed**: {data['error']}. `qlqg run` exits with 1.", ""]
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    hold = data["holding_torque"]
    enc = data["encoder_counts"]
    L = [_TITLE, "",
         "Method: the exported C step (`qlqg export --format c`: the exact piecewise-affine flow of each "
         "table segment over TS, the segment taken at the start of the sample), compiled and run in closed "
         "loop with the plant's C model with real Coulomb friction; y(t_k) is read at each sample, and the "
         "torque computed from it is applied over [t_k, t_k + TS] (no delay) or over [t_k + TS, t_k + 2 TS] "
         "(one sample of computation delay)"
         + (f"; with the encoder, y is rounded to the nearest of {enc} counts per load revolution "
            f"({360.0 / enc:.4g} deg)" if enc else "")
         + ". The stability margin is the spectral radius of the sampled loop linearized as `qlqg.cosim.stability` "
         "linearizes the coupled loop (the plant's friction by its slope s_p: 0 while the load slides, its "
         "describing gain at the design's operating points; the compensator's by its segment's slope, or its "
         "describing gain; its exact map over TS; with delay the held torque is a state), worst case over "
         "these, and the factor by which TS could grow before that loop turns unstable (its stability limit, "
         "by a log grid and bisection); a radius within rounding of 1, or a continuous regime whose largest "
         "real part is within rounding of 0 (marginal), is not judged stable. A run that diverged is "
         "\"diverged\" in every cell, never a number; a run whose load never moves (max abs(y/r) below the 2 % "
         "band, section 2's \"stuck\") is \"stuck\", with no settling time. The claims are section 2's, by its "
         "own criteria on each case's runs; a case whose linearization is unstable or 1 within rounding "
         f"keeps and loses none. The continuous compensator is its FMU co-simulated at h = "
         f"{data['continuous_step']:g} s. The ripple is the standard deviation of u over the last second of a "
         f"3 s run at {amps[0]} deg, in % of the holding torque T_c / N_G = {hold:.3g} N.m, measured only where "
         "that second is at rest: the load within the 2 % band of its final position, and u without a drift "
         "(its least-squares line over the second changes it by no more than 2 % of T_c / N_G, or than its "
         "scatter about that line); a load held by the friction while the torque still ramps is not at rest.",
         ""]
    if figure is not None:
        rel = os.path.relpath(figure, base) if base is not None else str(figure)
        L += [f"![sampled-data loop]({rel})", ""]
    for kind in data["continuous"]:
        L += _kind_lines(data, kind)
    L += _costs(data)
    return L


# ----------------------------------------------------------------------------- 8.3
def _regime_words(data, kind, gains):
    for r in data.get("regimes", {}).get(kind) or []:
        if (r["s_c"], r["s_p"]) == (gains["s_c"], gains["s_p"]):
            return r["where"]
    return f"s_c = {gains['s_c']:.4g}, s_p = {gains['s_p']:.4g} N.m.s/rad"


def _step_value(c, deg, key, spec, unit):
    """One step metric of a case in words: the number with its unit, "stuck", or "not settled"."""
    m = c["metrics"].get(deg)
    if stuck(m):
        return "stuck"
    x = metric(c, deg, key)
    return "not settled" if math.isnan(x) else f"{x:{spec}} {unit}"


def delay_cost(data, kind):
    """What one sample of delay costs at the slowest rate: the numbers of both rows, or why not."""
    d0, d1 = rows_of(data, kind, 0), rows_of(data, kind, 1)
    if not d0 or not d1:
        return None
    a, b = d0[-1], d1[-1]
    big = f"{max(data['amplitudes_deg']):g}"
    head = f"* {label(data, kind)}, delay at {a['rate_hz']:g} Hz: "
    radius = (f"spectral radius {format_radius(a['spectral_radius'], digits=6)} -> "
              f"{format_radius(b['spectral_radius'], digits=6)} (the worst linearization without delay: "
              f"{_regime_words(data, kind, a['friction_gains'])}, where the continuous loop's own factor over TS, "
              f"e^(alpha TS), is {format_radius(a['continuous_radius'], digits=6)})")
    gone = [w for w, c in (("without delay", a), ("with the delay", b)) if case_diverged(c)]
    if gone:
        return head + f"not judged: the loop diverged {' and '.join(gone)}; " + radius + "."
    os_a, os_b = (_step_value(c, big, "overshoot_pct", ".2f", "%") for c in (a, b))
    ts_a, ts_b = (_step_value(c, big, "settling_time_s", ".3f", "s") for c in (a, b))
    return head + f"overshoot at {big} deg {os_a} -> {os_b}, settling {ts_a} -> {ts_b}, " + radius + "."


def encoder_cost(data, kind):
    """What the encoder costs at the fastest rate, against the exact y, or why not."""
    enc = rows_of(data, kind, 0, True)
    exact = rows_of(data, kind, 0)
    if not enc or not exact:
        return None
    fast, d0 = enc[0], exact[0]
    small = f"{min(data['amplitudes_deg']):g}"
    n = data["encoder_counts"]
    head = f"* {label(data, kind)}, encoder of {n} counts at {fast['rate_hz'] / 1e3:g} kHz: "
    gone = [w for w, c in (("with the encoder", fast), ("with the exact y", d0)) if case_diverged(c)]
    if gone:
        return head + f"not judged: the loop diverged {' and '.join(gone)}."
    sse = (f"steady-state error at {small} deg {100 * metric(fast, small, 'steady_state_error'):+.2f} % (exact y: "
           f"{100 * metric(d0, small, 'steady_state_error'):+.2f} %)")
    moving = [w for w, c in (("with the encoder", fast), ("with the exact y", d0))
              if c.get("rest") is not None and not c["rest"]["at_rest"]]
    if moving:
        return (head + sse + f"; no ripple at rest: the loop is not at rest over the last second "
                f"{' and '.join(moving)} (" + "; ".join(_unrest(c["rest"]) for c in (fast, d0)
                                                        if c.get("rest") and not c["rest"]["at_rest"]) + ").")
    counts = lambda c: num(c["rest_peak_to_peak"]) * n / (2 * math.pi)  # noqa: E731
    return (head + f"ripple at rest {100 * num(fast['ripple']):.3g} % of the holding torque (exact y: "
            f"{100 * num(d0['ripple']):.3g} %), " + sse + f"; at rest the load moves by "
            f"{counts(fast):.3g} counts peak to peak (exact y: {counts(d0):.3g}): "
            + ("it rests at a count's edge, and the torque follows the count back and forth."
               if num(fast["ripple"]) > 1e-3 else "the count does not move the torque."))


def radius_verdict(cases, left_out=()):
    """The one sentence on every case's linearized stability, from the radii, their rounding and
    the simulated outcome: a diverged case is never called stable. ``left_out``: the regimes no
    radius covers (a bounded segment whose continuous loop is unstable, which the loop passes
    through), in words; a case is called stable only in the regimes it is judged on."""
    if not cases:
        return "No case was run."
    n = len(cases)
    diverged_ = [c for c in cases if case_diverged(c)]
    within = [c for c in cases if stability(c) == "not judged"]
    unstable = [c for c in cases if stability(c) == "unstable"]
    stable = [c for c in cases if stability(c) == "stable" and c not in diverged_]
    contradicted = [c for c in cases if stability(c) == "stable" and c in diverged_]
    parts = []
    if stable:
        worst = format_radius(max(c["spectral_radius"] for c in stable), digits=6)
        parts.append(("Every case is" if len(stable) == n else f"{len(stable)} of the {n} cases {_is(len(stable), n)}")
                     + " stable in the linearization" + (" of the regimes the loop can stay in" if left_out else "")
                     + f" (largest spectral radius {worst} < 1)")
    if unstable:
        worst = format_radius(max(c["spectral_radius"] for c in unstable), digits=6)
        parts.append(f"{_count(len(unstable), n, 'cases')} {_is(len(unstable), n)} unstable in "
                     f"the linearization (largest spectral radius {worst} > 1)")
    if within:
        c = max(within, key=lambda c: abs(c["spectral_radius"] - 1.0))
        r = c.get("radius_rounding")
        parts.append(f"{_count(len(within), n, 'cases')} {_is(len(within), n)} not judged: "
                     f"the spectral radius is 1 within rounding ({format_radius(c['spectral_radius'], digits=6)}, "
                     + ("rounding unknown" if r is None else f"rounding {r:.2g}") + ")")
    if diverged_:
        text = f"{_count(len(diverged_), n, 'cases')} diverged in the simulation"
        if contradicted:
            worst = format_radius(max(c["spectral_radius"] for c in contradicted), digits=6)
            text += (f", {len(contradicted)} of them although their linearization is stable (spectral radius "
                     f"up to {worst} < 1): it does not describe those runs")
        parts.append(text)
    if left_out:
        parts.append("not in these radii: " + "; ".join(left_out) + ", a regime the loop passes through and "
                     "leaves, whose instability these radii do not judge")
    text = "; ".join(parts)
    return text[0].upper() + text[1:] + "."


def _left_out(data):
    """The regimes no radius covers: bounded segments whose continuous loop is unstable, in words."""
    out = []
    for kind in data["continuous"]:
        if data.get("divergent", {}).get(kind):
            continue
        for r in data.get("regimes", {}).get(kind) or []:
            if not r["outer"] and _regime_stability(r) == "unstable":
                out.append(f"{label(data, kind)} {r['where']}, where the continuous loop is unstable "
                           f"(largest real part {r['alpha']:+.3g} 1/s)")
    return out


def _costs(data):
    """What the delay and the encoder cost, in numbers of the table."""
    L = ["### 8.3 What the delay and the encoder cost", ""]
    for kind in data["continuous"]:
        L += [line for line in (delay_cost(data, kind), encoder_cost(data, kind)) if line]
    L += ["", radius_verdict(data["cases"], _left_out(data)), ""]
    return L



"""Section 8 of the report: the compensator as the drive runs it, sampled at 20 kHz down to 500 Hz.

Renders the data of :func:`studies.sampled.sampled_study`: the method in two sentences, one table
per compensator (spectral radius, step metrics, ripple at rest, the claims kept), the largest
sample time that keeps the paper's step claims, and what the computation delay and the encoder
cost; one figure (:data:`SAMPLED_FIGURE`).

Every sentence is a function of the values it speaks of: a diverged run is "diverged" in every
cell and sentence, never a number or a verdict; with no claim judged no row is kept or lost and
there is no largest TS keeping them ("not judged", and why); a spectral radius within rounding
of 1 is not judged stable or unstable.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from cosim.stability import format_radius

__all__ = ["SAMPLED_FIGURE", "sampled_figure", "sampled_axes", "sampled_lines", "judged_sentence", "stability_sentence",
           "largest_ts_sentence", "radius_verdict", "delay_cost", "encoder_cost"]

#: The section's figure, its file in figures/.
SAMPLED_FIGURE = "sampled.png"
_LABELS = {"qlqg": "QLQG/LTR", "lqg": "LQG/LTR"}
_COLOR = {"qlqg": "tab:orange", "lqg": "tab:blue"}
_TITLE = "## 8. The compensator on the drive: the sampled-data loop"
_DIVERGED = "diverged"
#: Line styles of the figure: (delay, encoder) -> (style, label).
_STYLES = {(0, False): ("o-", "no delay"), (1, False): ("s--", "one sample of delay"),
           (0, True): ("^:", "no delay, encoder"), (1, True): ("v-.", "one sample of delay, encoder")}


def _rows(data, kind, delay, encoder=False):
    return sorted((c for c in data["cases"] if c["controller"] == kind and c["delay"] == delay
                   and c["encoder"] == encoder), key=lambda c: -c["rate_hz"])


def _num(x):
    """A number of the data as float (JSON's null, the "not settled" or diverged value: NaN)."""
    return math.nan if x is None else float(x)


def _diverged(m):
    return m is None or m.get("status") == _DIVERGED


def _case_diverged(c):
    return c.get("status") == _DIVERGED or any(_diverged(m) for m in c["metrics"].values())


def _m(case, deg, key):
    m = case["metrics"].get(deg)
    return math.nan if _diverged(m) else _num(m[key])


def _fmt(x, spec):
    x = _num(x)
    return "not settled" if math.isnan(x) else format(x, spec)


def _within_rounding(c):
    """The case's spectral radius is 1 within rounding (no rounding bound: it cannot be told)."""
    r = c.get("radius_rounding")
    return r is None or abs(c["spectral_radius"] - 1.0) <= r


# ----------------------------------------------------------------------------- figure
def _panel(ax, data, key, deg):
    """One panel: a curve per (compensator, delay, sensor); diverged cases drawn as "x" on the top
    edge (off scale: they do not set the axes), the continuous loop as a line unless it diverged."""
    from matplotlib.transforms import blended_transform_factory

    top = blended_transform_factory(ax.transData, ax.transAxes)
    marked = False
    for kind in data["continuous"]:
        off_scale = []
        for (delay, enc), (style, words) in _STYLES.items():
            rows = _rows(data, kind, delay, enc)
            if not rows or (key == "radius" and enc):      # the linearization does not see the encoder
                continue
            f = [c["rate_hz"] for c in rows]
            if key == "radius":
                v = [-math.log(c["spectral_radius"]) / c["TS"] for c in rows]
            else:
                v = [_m(c, deg, key) for c in rows]
                off_scale += [c["rate_hz"] for c in rows if _diverged(c["metrics"].get(deg))]
            ax.plot(f, v, style, color=_COLOR[kind], ms=4, label=f"{_LABELS[kind]}, {words}")
        if off_scale:
            marked = True
            ax.plot(off_scale, [0.96] * len(off_scale), "x", color=_COLOR[kind], ms=7, mew=1.5, transform=top,
                    label=f"{_LABELS[kind]}: diverged (off scale)")
        if key == "radius":
            rows = _rows(data, kind, 0)
            if rows and not data.get("divergent", {}).get(kind):
                ax.axhline(-math.log(rows[0]["continuous_radius"]) / rows[0]["TS"], color=_COLOR[kind],
                           lw=0.8, label=f"{_LABELS[kind]} continuous loop")
            continue
        cont = data["continuous"][kind]["metrics"][deg]
        if _diverged(cont):        # a proxy: named in the legend, drawn nowhere
            ax.plot([], [], color=_COLOR[kind], lw=0.8, ls=":", label=f"{_LABELS[kind]} continuous: diverged")
        elif math.isfinite(_num(cont[key])):
            ax.axhline(_num(cont[key]), color=_COLOR[kind], lw=0.8, label=f"{_LABELS[kind]} continuous")
    if marked:                     # a band on top for the marks, above every drawn point
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.15 * (hi - lo))


def sampled_axes(data):
    """The figure of :func:`sampled_figure`, drawn and not saved (the caller closes it):
    ``(fig, axes)`` with ``axes`` the 2 x 2 array of panels."""
    from report.figures import _plt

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
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("The exported sampled compensator in closed loop with the stick-slip plant", fontsize=11)
    return fig, axes


def sampled_figure(data, out_dir):
    """Overshoot and settling time at 50 and 0.5 deg, and the slowest decay of the linearized loop,
    against the sample rate, with and without delay (and with the encoder when the study has it),
    both compensators; the continuous values as lines. A diverged case is an "x" on the panel's top
    edge, never a point that sets the axes. Returns the path."""
    from report.figures import _save

    out = Path(out_dir) / SAMPLED_FIGURE
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, _ = sampled_axes(data)
    _save(fig, out)
    return out


# ----------------------------------------------------------------------------- sentences
def judged_sentence(cont, names):
    """Which of the paper's claims the continuous loop reproduces, and so are judged here."""
    if cont.get("status") == _DIVERGED or any(_diverged(m) for m in cont["metrics"].values()):
        amps = [a for a, m in cont["metrics"].items() if _diverged(m)]
        return (f"The continuous loop diverged (at {', '.join(amps)} deg), so none of the paper's step "
                "claims is judged here, and no row below keeps or loses one.")
    judged = [c for c, v in cont["claims"].items() if v]
    not_judged = ", ".join(f"\"{names[c]}\"" for c, v in cont["claims"].items() if not v) or "none"
    return ("The paper's step claims this loop reproduces in continuous time, and so are judged here: "
            + (", ".join(f"\"{names[c]}\"" for c in judged) if judged else "none") + ". Not reproduced by "
            f"the continuous loop, so not judged: {not_judged}.")


def _metric_cells(m):
    if _diverged(m):
        return _DIVERGED
    return (f"{_num(m['overshoot_pct']):.2f} / {_fmt(m['settling_time_s'], '.3f')} / "
            f"{100 * _num(m['steady_state_error']):+.2f}")


def _claims_cell(c, judged, names):
    if _case_diverged(c):
        return _DIVERGED
    if not judged:
        return "not judged"
    if c["keeps"]:
        return "yes"
    lost = [names[k] for k in judged if not c["claims"][k]]
    return "**no**: " + ", ".join(lost) if lost else "**no**"


def _radius_cell(c):
    text = format_radius(c["spectral_radius"], digits=6)
    return text + " (1 within rounding)" if _within_rounding(c) else text


def _margin_cell(c, lim):
    if lim["TS"] == 0.0:
        return "unstable at every TS"
    return (">= " if lim["friction_gains"] is None else "") + f"{c['margin']:.4g}"


def _ripple_cell(c):
    r = _num(c["ripple"])
    if math.isnan(r):
        return _DIVERGED if _case_diverged(c) else "-"
    return f"{100 * r:.3g}"


def _table(data, kind):
    """The compensator's table: the continuous row and one row per case."""
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    cont = data["continuous"][kind]
    judged = [c for c, v in cont["claims"].items() if v]
    names = data["claims"][kind]
    L = ["| rate | delay | sensor | spectral radius | stable up to TS x | "
         + " | ".join(f"{a} deg: overshoot % / settling s / error %" for a in amps)
         + " | ripple at rest [% T_c/N_G] | claims kept |",
         "|---|---|---|---|---|" + "---|" * len(amps) + "---|---|"]
    cont_claims = (_DIVERGED if any(_diverged(m) for m in cont["metrics"].values())
                   else "all judged" if judged else "not judged")
    L.append("| continuous | - | exact | - | - | " + " | ".join(_metric_cells(cont["metrics"][a]) for a in amps)
             + f" | - | {cont_claims} |")
    lim_d = data["stability_limit"][kind]
    for enc in sorted({c["encoder"] for c in data["cases"]}):
        for delay in data["delays"]:
            for c in _rows(data, kind, delay, enc):
                L.append(f"| {c['rate_hz'] / 1e3:g} kHz | {c['delay']} | {'encoder' if c['encoder'] else 'exact'} | "
                         f"{_radius_cell(c)} | {_margin_cell(c, lim_d[f'delay {delay}'])} | "
                         + " | ".join(_metric_cells(c["metrics"].get(a)) for a in amps)
                         + f" | {_ripple_cell(c)} | {_claims_cell(c, judged, names)} |")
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


def stability_sentence(data, kind):
    """What the linearized loop's stability says of this compensator's cases."""
    rows = [c for c in data["cases"] if c["controller"] == kind]
    div = data.get("divergent", {}).get(kind)
    diverged = sum(_case_diverged(c) for c in rows)
    if div:
        above = sum(c["spectral_radius"] > 1.0 and not _within_rounding(c) for c in rows)
        return (f"The linearized loop is unstable at every TS: its continuous loop is unstable {div['where']} "
                f"(s_c = {div['s_c']:.4g}, s_p = {div['s_p']:.4g} N.m.s/rad: largest real part "
                f"{div['alpha']:+.3g} 1/s), and no sample rate makes it stable; the sampled loop's spectral "
                f"radius is above 1 in {_count(above, len(rows), 'cases')}, and "
                f"{_count(diverged, len(rows), 'cases') if diverged else 'none of the cases'} diverged in "
                "the simulation.")
    lim = data["stability_limit"][kind]
    longest = max(c["TS"] for c in rows) if rows else math.nan
    text = ("The linearized sampled loop is stable, "
            + "; ".join(f"{'with one sample of delay' if k == 'delay 1' else 'without delay'}, {_limit(v)}"
                        for k, v in lim.items()))
    inside = [k for k, v in lim.items() if v["TS"] <= longest]
    lost = any(c["keeps"] is False for c in rows)
    if not inside:
        text += f": beyond the grid's longest TS ({longest * 1e3:g} ms)" + (
            ", so where a claim is lost below, the linear loop's stability is not the cause" if lost else "")
    else:
        text += (f": inside the grid (its longest TS is {longest * 1e3:g} ms), so the rows at and beyond the "
                 "limit are unstable in their linearization")
    if diverged:
        text += (f"; yet {_count(diverged, len(rows), 'cases')} diverged in the simulation, which this "
                 "linearization does not describe")
    return text + "."


def _local_sentence(data, kind):
    """The bounded regimes whose continuous loop is unstable (cosim.stability: left, not diverged in)."""
    regimes = data.get("regimes", {}).get(kind) or []
    local = [r for r in regimes if not r["outer"] and r["alpha"] >= 0.0]
    outer = [r for r in regimes if r["outer"]]
    if not local or data.get("divergent", {}).get(kind):
        return []
    parts = "; ".join(f"{r['where']} (s_c = {r['s_c']:.4g}, s_p = {r['s_p']:.4g} N.m.s/rad) the continuous loop "
                      f"itself is unstable (largest real part {r['alpha']:+.3g} 1/s)" for r in local)
    o = max(outer, key=lambda r: r["alpha"])
    return [f"Not in the radii above: {parts}, a regime the loop leaves (the speed grows out of the segment) "
            f"and cannot diverge in, since the regime that decides boundedness, {o['where']}, is stable "
            f"(largest real part {o['alpha']:+.3g} 1/s; see `cosim.stability`).", ""]


def _ended(end, names):
    """What ended the largest TS: the case's divergence or the claims it loses."""
    if end["status"] == _DIVERGED:
        return f"at {end['TS'] * 1e3:g} ms the loop diverged"
    return f"at {end['TS'] * 1e3:g} ms it loses " + ", ".join(f"\"{names[k]}\"" for k in end["lost"])


def largest_ts_sentence(data, kind):
    """The largest TS of the grid that keeps the judged claims, per delay and sensor, and what ended it
    (``largest_TS`` and ``largest_TS_end`` of the study)."""
    cont = data["continuous"][kind]
    head = "The largest TS of the grid (the rates above, not a bisection) up to which every TS keeps these claims: "
    if any(_diverged(m) for m in cont["metrics"].values()):
        return head + "not judged (the continuous loop diverged, so no claim is judged)."
    if not any(cont["claims"].values()):
        return head + ("not judged (the continuous loop reproduces none of the paper's step claims, so there is "
                       "none to keep).")
    names = data["claims"][kind]
    words = {"delay 0": "no delay", "delay 1": "one sample of delay"}
    ends = data.get("largest_TS_end", {}).get(kind, {})
    parts = []
    for key, best in data["largest_TS"][kind].items():
        shown = "none of the grid" if best is None else f"{best * 1e3:g} ms ({1.0 / best:g} Hz)"
        end = ends.get(key)
        why = "" if end is None else f" ({_ended(end, names)})"
        parts.append(f"{words[key[:7]]}{', with the encoder' if key.endswith('encoder') else ''}: {shown}{why}")
    return head + "; ".join(parts) + "."


def _kind_lines(data, kind):
    cont = data["continuous"][kind]
    judged = [c for c, v in cont["claims"].items() if v]
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    L = [f"### 8.{list(data['continuous']).index(kind) + 1} {_LABELS[kind]}", "",
         judged_sentence(cont, data["claims"][kind]), ""]
    L += _table(data, kind)
    L.append("")
    ss = _m({"metrics": cont["metrics"]}, amps[0], "steady_state_error")
    if "settling" in judged and abs(abs(ss) - 0.02) < 0.001:
        L += [f"The {amps[0]} deg step's steady-state error ({100 * ss:+.2f} % continuously) lies at the "
              f"edge of the 2 % settling band, so its settling verdict turns on a few hundredths of a "
              f"percent of final error, not on the transient.", ""]
    enc = data["encoder_counts"]
    if enc and "settling" in judged:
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
         + ". The stability margin is the spectral radius of the sampled loop linearized as `cosim.stability` "
         "linearizes the coupled loop (the plant's friction by its slope s_p: 0 while the load slides, its "
         "describing gain at the design's operating points; the compensator's by its segment's slope, or its "
         "describing gain; its exact map over TS; with delay the held torque is a state), worst case over "
         "these, and the factor by which TS could grow before that loop turns unstable (its stability limit, "
         "by a log grid and bisection). A run that diverged is \"diverged\" in every cell, never a number. "
         f"The continuous compensator is its FMU co-simulated at h = {data['continuous_step']:g} s. The "
         f"ripple is the standard deviation of u over the last second of a 3 s run at rest at {amps[0]} deg, "
         f"in % of the holding torque T_c / N_G = {hold:.3g} N.m.", ""]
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


def delay_cost(data, kind):
    """What one sample of delay costs at the slowest rate: the numbers of both rows, or why not."""
    d0, d1 = _rows(data, kind, 0), _rows(data, kind, 1)
    if not d0 or not d1:
        return None
    a, b = d0[-1], d1[-1]
    big = f"{max(data['amplitudes_deg']):g}"
    head = f"* {_LABELS[kind]}, delay at {a['rate_hz']:g} Hz: "
    radius = (f"spectral radius {format_radius(a['spectral_radius'], digits=6)} -> "
              f"{format_radius(b['spectral_radius'], digits=6)} (the worst linearization without delay: "
              f"{_regime_words(data, kind, a['friction_gains'])}, where the continuous loop's own factor over TS, "
              f"e^(alpha TS), is {format_radius(a['continuous_radius'], digits=6)})")
    gone = [w for w, c in (("without delay", a), ("with the delay", b)) if _case_diverged(c)]
    if gone:
        return head + f"not judged: the loop diverged {' and '.join(gone)}; " + radius + "."
    os_a, os_b = _m(a, big, "overshoot_pct"), _m(b, big, "overshoot_pct")
    ts_a, ts_b = (_fmt(_m(c, big, "settling_time_s"), ".3f") for c in (a, b))
    return (head + f"overshoot at {big} deg {os_a:.2f} % -> {os_b:.2f} %, settling {ts_a} s -> {ts_b} s, "
            + radius + ".")


def encoder_cost(data, kind):
    """What the encoder costs at the fastest rate, against the exact y, or why not."""
    enc = _rows(data, kind, 0, True)
    exact = _rows(data, kind, 0)
    if not enc or not exact:
        return None
    fast, d0 = enc[0], exact[0]
    small = f"{min(data['amplitudes_deg']):g}"
    n = data["encoder_counts"]
    head = f"* {_LABELS[kind]}, encoder of {n} counts at {fast['rate_hz'] / 1e3:g} kHz: "
    gone = [w for w, c in (("with the encoder", fast), ("with the exact y", d0)) if _case_diverged(c)]
    if gone:
        return head + f"not judged: the loop diverged {' and '.join(gone)}."
    counts = lambda c: _num(c["rest_peak_to_peak"]) * n / (2 * math.pi)  # noqa: E731
    return (head + f"ripple at rest {100 * _num(fast['ripple']):.3g} % of the holding torque (exact y: "
            f"{100 * _num(d0['ripple']):.3g} %), steady-state error at {small} deg "
            f"{100 * _m(fast, small, 'steady_state_error'):+.2f} % (exact y: "
            f"{100 * _m(d0, small, 'steady_state_error'):+.2f} %); at rest the load moves by "
            f"{counts(fast):.3g} counts peak to peak (exact y: {counts(d0):.3g}): "
            + ("it rests at a count's edge, and the torque follows the count back and forth."
               if _num(fast["ripple"]) > 1e-3 else "the count does not move the torque."))


def radius_verdict(cases):
    """The one sentence on every case's linearized stability, from the radii, their rounding and
    the simulated outcome: a diverged case is never called stable."""
    if not cases:
        return "No case was run."
    n = len(cases)
    diverged = [c for c in cases if _case_diverged(c)]
    within = [c for c in cases if _within_rounding(c)]
    judged = [c for c in cases if not _within_rounding(c)]
    unstable = [c for c in judged if c["spectral_radius"] > 1.0]
    stable = [c for c in judged if c["spectral_radius"] < 1.0 and c not in diverged]
    contradicted = [c for c in judged if c["spectral_radius"] < 1.0 and c in diverged]
    parts = []
    if stable:
        worst = format_radius(max(c["spectral_radius"] for c in stable), digits=6)
        parts.append(("Every case is" if len(stable) == n else f"{len(stable)} of the {n} cases {_is(len(stable), n)}")
                     + f" stable in the linearization (largest spectral radius {worst} < 1)")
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
    if diverged:
        text = f"{_count(len(diverged), n, 'cases')} diverged in the simulation"
        if contradicted:
            worst = format_radius(max(c["spectral_radius"] for c in contradicted), digits=6)
            text += (f", {len(contradicted)} of them although their linearization is stable (spectral radius "
                     f"up to {worst} < 1): it does not describe those runs")
        parts.append(text)
    text = "; ".join(parts)
    return text[0].upper() + text[1:] + "."


def _costs(data):
    """What the delay and the encoder cost, in numbers of the table."""
    L = ["### 8.3 What the delay and the encoder cost", ""]
    for kind in data["continuous"]:
        L += [line for line in (delay_cost(data, kind), encoder_cost(data, kind)) if line]
    L += ["", radius_verdict(data["cases"]), ""]
    return L

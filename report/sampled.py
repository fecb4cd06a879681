"""Section 8 of the report: the compensator as the drive runs it, sampled at 20 kHz down to 500 Hz.

Renders the data of :func:`studies.sampled.sampled_study`: the method in two sentences, one table
per compensator (spectral radius, step metrics, ripple at rest, the claims kept), the largest
sample time that keeps the paper's step claims, and what the computation delay and the encoder
cost; one figure (:data:`SAMPLED_FIGURE`).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

__all__ = ["SAMPLED_FIGURE", "sampled_figure", "sampled_lines"]

#: The section's figure, its file in figures/.
SAMPLED_FIGURE = "sampled.png"
_LABELS = {"qlqg": "QLQG/LTR", "lqg": "LQG/LTR"}
_COLOR = {"qlqg": "tab:orange", "lqg": "tab:blue"}
_TITLE = "## 8. The compensator on the drive: the sampled-data loop"


def _rows(data, kind, delay, encoder=False):
    return sorted((c for c in data["cases"] if c["controller"] == kind and c["delay"] == delay
                   and c["encoder"] == encoder), key=lambda c: -c["rate_hz"])


def _m(case, deg, key):
    m = case["metrics"].get(deg)
    return math.nan if m is None else m[key]


def sampled_figure(data, out_dir):
    """Overshoot and settling time at 50 and 0.5 deg, and 1 - spectral radius, against the sample
    rate, with and without delay, both compensators; the continuous values as lines. Returns the path."""
    from report.figures import _plt, _save

    plt = _plt()
    out = Path(out_dir) / SAMPLED_FIGURE
    out.parent.mkdir(parents=True, exist_ok=True)
    big, small = f"{max(data['amplitudes_deg']):g}", f"{min(data['amplitudes_deg']):g}"
    panels = [("overshoot_pct", big, f"overshoot at {big} deg [%]"),
              ("settling_time_s", big, f"2 % settling time at {big} deg [s]"),
              ("settling_time_own_s", small, f"settling to its own final value at {small} deg [s]"),
              ("radius", None, "slowest decay -ln(spectral radius) / TS [1/s], worst linearization")]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for ax, (key, deg, title) in zip(axes.ravel(), panels):
        for kind in data["continuous"]:
            for delay, style in ((0, "o-"), (1, "s--")):
                rows = _rows(data, kind, delay)
                f = [c["rate_hz"] for c in rows]
                if key == "radius":
                    v = [-math.log(c["spectral_radius"]) / c["TS"] for c in rows]
                    if delay == 0:
                        ax.axhline(-math.log(rows[0]["continuous_radius"]) / rows[0]["TS"], color=_COLOR[kind],
                                   lw=0.8, label=f"{_LABELS[kind]} continuous loop")
                else:
                    v = [_m(c, deg, key) for c in rows]
                    if delay == 0:
                        ax.axhline(data["continuous"][kind]["metrics"][deg][key], color=_COLOR[kind],
                                   lw=0.8, label=f"{_LABELS[kind]} continuous")
                ax.plot(f, v, style, color=_COLOR[kind], ms=4,
                        label=f"{_LABELS[kind]}, {'one sample of delay' if delay else 'no delay'}")
        ax.set_xscale("log")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("sample rate [Hz]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("The exported sampled compensator in closed loop with the stick-slip plant", fontsize=11)
    _save(fig, out)
    return out


def _fmt(x, spec):
    return "not settled" if isinstance(x, float) and math.isnan(x) else format(x, spec)


def _limit(v):
    if v["friction_gains"] is None:
        return f"at every TS up to the export's largest ({v['TS'] * 1e3:g} ms)"
    g = v["friction_gains"]
    return f"at every TS below {v['TS'] * 1e3:.3g} ms (the limit, set by the slopes s_c = {g['s_c']:.4g}, s_p = {g['s_p']:.4g} N.m.s/rad)"


def _ts(x):
    return "none of the grid" if x is None else f"{x * 1e3:g} ms ({1.0 / x:g} Hz)"


def sampled_lines(data, figure=None, base=None):
    """The report's section 8 (Markdown lines)."""
    if "error" in data:
        return [_TITLE, "", f"**This study failed**: {data['error']}. `qlqg run` exits with 1.", ""]
    amps = [f"{a:g}" for a in data["amplitudes_deg"]]
    amps_f = [float(a) for a in data["amplitudes_deg"]]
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
         "linearizes the coupled loop (the plant's friction by a slope s_p, the compensator's segment by its "
         "own, its exact map over TS; with delay the held torque is a state), worst case over the slopes, "
         "and the factor by which TS could grow before that loop turns unstable (its stability limit, by a "
         "log grid and bisection). "
         f"The continuous compensator is its FMU co-simulated at h = {data['continuous_step']:g} s. The "
         f"ripple is the standard deviation of u over the last second of a 3 s run at rest at {amps[0]} deg, "
         f"in % of the holding torque T_c / N_G = {hold:.3g} N.m.", ""]
    if figure is not None:
        rel = os.path.relpath(figure, base) if base is not None else str(figure)
        L += [f"![sampled-data loop]({rel})", ""]
    for kind, cont in data["continuous"].items():
        judged = [c for c, v in cont["claims"].items() if v]
        names = data["claims"][kind]
        not_judged = ", ".join(f"\"{names[c]}\"" for c, v in cont["claims"].items() if not v) or "none"
        L += [f"### 8.{list(data['continuous']).index(kind) + 1} {_LABELS[kind]}", "",
              "The paper's step claims this loop reproduces in continuous time, and so are judged here: "
              + (", ".join(f"\"{names[c]}\"" for c in judged) if judged else "none") + ". Not reproduced by "
              f"the continuous loop, so not judged: {not_judged}.", "",
              "| rate | delay | sensor | spectral radius | stable up to TS x | "
              + " | ".join(f"{a} deg: overshoot % / settling s / error %" for a in amps)
              + " | ripple at rest [% T_c/N_G] | claims kept |",
              "|---|---|---|---|---|" + "---|" * len(amps) + "---|---|"]
        cm = cont["metrics"]
        L.append("| continuous | - | exact | - | - | " + " | ".join(
            f"{cm[a]['overshoot_pct']:.2f} / {_fmt(cm[a]['settling_time_s'], '.3f')} / "
            f"{100 * cm[a]['steady_state_error']:+.2f}" for a in amps) + " | - | "
            + ("all" if judged else "-") + " |")
        lim_d = data["stability_limit"][kind]      # ">=": no unstable TS up to the export's largest
        for enc_rows in sorted({c["encoder"] for c in data["cases"]}):
            for delay in data["delays"]:
                for c in _rows(data, kind, delay, enc_rows):
                    cells = []
                    for a in amps:
                        m = c["metrics"].get(a)
                        cells.append("diverged" if m is None else
                                     f"{m['overshoot_pct']:.2f} / {_fmt(m['settling_time_s'], '.3f')} / "
                                     f"{100 * m['steady_state_error']:+.2f}")
                    lost = [names[k] for k in judged if not c["claims"][k]]
                    L.append(f"| {c['rate_hz'] / 1e3:g} kHz | {c['delay']} | "
                             f"{'encoder' if c['encoder'] else 'exact'} | {c['spectral_radius']:.6f} | "
                             + (">= " if lim_d[f"delay {c['delay']}"]["friction_gains"] is None else "")
                             + f"{c['margin']:.4g} | "
                             + " | ".join(cells) + f" | {100 * c['ripple']:.3g} | "
                             + ("yes" if c["keeps"] else "**no**: " + ", ".join(lost) if lost else "**no**")
                             + " |")
        L.append("")
        ss = cm[amps[0]]["steady_state_error"]
        if "settling" in judged and abs(abs(ss) - 0.02) < 0.001:
            L.append(f"The {amps[0]} deg step's steady-state error ({100 * ss:+.2f} % continuously) lies at the "
                     f"edge of the 2 % settling band, so its settling verdict turns on a few hundredths of a "
                     f"percent of final error, not on the transient.")
            L.append("")
        enc = data["encoder_counts"]
        if enc and "settling" in judged:
            count = 360.0 / enc
            band = 0.02 * amps_f[0]
            if band < count:
                L.append(f"With the encoder, the 2 % settling band of the {amps[0]} deg step ({band:.3g} deg) is "
                         f"narrower than one count ({count:.3g} deg): no loop closed on that encoder can show it, "
                         "so the encoder rows' settling verdict at that step says more of the criterion than of "
                         "the loop.")
                L.append("")
        lim = data["stability_limit"][kind]
        L.append("The linearized sampled loop is stable, "
                 + "; ".join(f"{'with one sample of delay' if k == 'delay 1' else 'without delay'}, {_limit(v)}"
                             for k, v in lim.items())
                 + ": far beyond the grid, so where a claim is lost below, the linear loop's stability is "
                 "not the cause.")
        L.append("")
        lt = data["largest_TS"][kind]
        words = {"delay 0": "no delay", "delay 1": "one sample of delay"}
        L.append("The largest TS of the grid (the rates above, not a bisection) up to which every TS keeps "
                 "these claims: " + "; ".join(f"{words[k[:7]]}{k[7:] and ', with the encoder'}: {_ts(v)}"
                                               for k, v in lt.items()) + ".")
        L.append("")
    L += _costs(data)
    return L


def _costs(data):
    """What the delay and the encoder cost, in numbers of the table."""
    L = ["### 8.3 What the delay and the encoder cost", ""]
    big = f"{max(data['amplitudes_deg']):g}"
    small = f"{min(data['amplitudes_deg']):g}"
    for kind in data["continuous"]:
        d0, d1 = _rows(data, kind, 0), _rows(data, kind, 1)
        slow = d0[-1]["rate_hz"]
        os0, os1 = _m(d0[-1], big, "overshoot_pct"), _m(d1[-1], big, "overshoot_pct")
        ts0, ts1 = _m(d0[-1], big, "settling_time_s"), _m(d1[-1], big, "settling_time_s")
        r0, r1 = d0[-1]["spectral_radius"], d1[-1]["spectral_radius"]
        L.append(f"* {_LABELS[kind]}, delay at {slow:g} Hz: overshoot at {big} deg {os0:.2f} % -> {os1:.2f} %, "
                 f"settling {_fmt(ts0, '.3f')} s -> {_fmt(ts1, '.3f')} s, spectral radius {r0:.6f} -> {r1:.6f} "
                 f"(the worst case is the slow mode of the loop near rest: the continuous loop's own "
                 f"e^(alpha TS) = {d0[-1]['continuous_radius']:.6f}).")
        enc = _rows(data, kind, 0, True)
        if enc:
            fast = enc[0]
            L.append(f"* {_LABELS[kind]}, encoder of {data['encoder_counts']} counts at "
                     f"{fast['rate_hz'] / 1e3:g} kHz: ripple at rest {100 * fast['ripple']:.3g} % of the holding "
                     f"torque (exact y: {100 * d0[0]['ripple']:.3g} %), steady-state error at {small} deg "
                     f"{100 * _m(fast, small, 'steady_state_error'):+.2f} % (exact y: "
                     f"{100 * _m(d0[0], small, 'steady_state_error'):+.2f} %); at rest the load moves by "
                     f"{fast['rest_peak_to_peak'] * data['encoder_counts'] / (2 * math.pi):.3g} counts peak to peak "
                     f"(exact y: {d0[0]['rest_peak_to_peak'] * data['encoder_counts'] / (2 * math.pi):.3g}): "
                     + ("it rests at a count's edge, and the torque follows the count back and forth."
                        if fast["ripple"] > 1e-3 else "the count does not move the torque."))
    worst = max(c["spectral_radius"] for c in data["cases"])
    # 1 - (1 - rho): a radius of 0.9999996 must not print as "1.000000 < 1"
    shown = f"1 - {1.0 - worst:.2g}" if 0.9999 < worst < 1.0 else f"{worst:.6f}"
    L += ["", f"Every case is stable (largest spectral radius {shown} < 1)."
          if worst < 1 else f"Some cases are unstable (largest spectral radius {worst:.6f} >= 1).", ""]
    return L

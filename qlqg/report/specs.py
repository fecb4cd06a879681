"""Section 9 of the report: the user's time-domain specs, judged; and the tuner's search.

Renders :func:`qlqg.studies.spec_study.spec_study` (each spec's bound, achieved value and margin at
each step for QLQG/LTR, LQG/LTR and the PID baseline) and, for a tuned design, its search
(design.json's ``tuning``, :mod:`qlqg.studies.tune`) with :func:`search_figure`: the candidates'
worst settling time, overshoot and peak torque against their crossover, the chosen one marked. Every verdict is
computed from the margins the table shows; a diverged run or a step that does not settle misses
and shows no number.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SEARCH_FIGURE", "spec_lines", "search_figure", "summary_line"]

#: The search figure's file in figures/.
SEARCH_FIGURE = "tune_search.png"


def _words(key):
    from design.step_specs import SPEC_WORDS

    return SPEC_WORDS[key]


def _bound(key, bound):
    unit = _words(key)[1]
    return "no limit cycle" if key == "hunting" else f"{bound:g} {unit}".rstrip()


def _achieved(key, row):
    from design.step_specs import ACHIEVED

    if row["status"] != "ok":
        return row["status"]
    v = row[ACHIEVED[key]]
    if key == "hunting":
        return "hunts" if v else "no limit cycle"
    return "not settled" if v is None else f"{v:.3g} {_words(key)[1]}".rstrip()


def _misses(c):
    """The specs a controller misses, with their steps, from its margins (empty: it meets them all)."""
    out = []
    for key, per in c["margins"].items():
        steps = [deg for deg, m in per.items() if m is None or m < 0.0]
        if steps:
            out.append(f"{key} at {', '.join(steps)} deg")
    return "; ".join(out)


def summary_line(data, tuning=None):
    """One line for the top of the report: whether QLQG/LTR meets the user's specs (None without specs)."""
    if not data:
        return None
    c = data["controllers"].get("qlqg")
    if c is None:
        return None
    best = "" if not tuning or tuning.get("met") else " (a best-effort design: the tuner found none that meets them)"
    if c["meets"]:
        return f"**Your specs**: {c['label']} meets every one at every step (section 9){best}."
    return f"**Your specs**: {c['label']} **misses** {_misses(c)} (section 9){best}."


def _search_lines(t, figure, base):
    c = t["chosen"]
    fams = sorted({(x["integral"], x["rho"]) for x in t["candidates"]})
    lo, hi = t["searched_rad_s"]
    verdict = ("met" if t["met"] else "**not met**: the nearest design is written anyway (`--best-effort`)"
               if t.get("best_effort") else "**not met**")
    refused = sum(x["error"] is not None for x in t["candidates"])
    stopped = sum(bool(x.get("pruned")) for x in t["candidates"])
    L = [f"Tuned (`qlqg design --tune`, `qlqg.studies.tune`): {len(t['candidates'])} designs searched ({refused} "
         f"refused by the method or failed, {stopped} stopped after a step that already lost to the best), crossovers "
         f"asked {lo:.3g} ... {hi:.4g} rad/s (up to a quarter of the first resonance {t['resonance_rad_s']:.4g} rad/s) "
         f"at rho {', '.join(sorted({f'{r:g}' for _, r in fams}, key=float))}"
         f"{', with and without integral action' if len({i for i, _ in fams}) > 1 else ''}, each judged on "
         f"co-simulated steps of the stick-slip servo (the native FMUs' C models). The chosen design: crossover "
         f"asked {c['crossover_rad_s']:.4g} rad/s" + (f" (its loop's own, at G's operating point: "
                                                       f"{t['loop_crossover_rad_s']:.4g} rad/s)"
                                                       if t.get("loop_crossover_rad_s") else "")
         + f", rho {c['rho']:g}, integral action {'on' if c['integral'] else 'off'}"
         + (f" ({t['integral_reason']})" if t.get("integral_reason") else "")
         + f"; least margin {_margin(c['margin'])}" + _native_words(t) + f"; the specs {verdict}.", ""]
    for line in t.get("misses") or ():
        L.append(f"* missed: {line}")
    if t.get("misses"):
        L.append("")
    if figure is not None:
        rel = os.path.relpath(figure, base) if base is not None else str(figure)
        L += [f"![the tuner's search]({rel})", "",
              f"[{Path(figure).name}]({rel}): each candidate's worst 2 % settling time, overshoot and peak torque "
              "over the steps against the crossover asked of it; the chosen one ringed, a step that does not settle "
              "drawn at the panel's top, a candidate stopped after a step that already lost to the best grey "
              "(its values those of the steps run), a candidate the method refused not drawn.", ""]
    return L


def _torque_words(c):
    """The peak motor torque over the steps that did not diverge (a spec or not: what the motor must give)."""
    peaks = [(row["peak_torque_Nm"], deg) for deg, row in c["rows"].items()
             if row["status"] == "ok" and row["peak_torque_Nm"] is not None]
    if not peaks:
        return ""
    peak, deg = max(peaks)
    return f" (peak motor torque {peak:.3g} N.m, at the {deg} deg step)"


def _native_words(t):
    native = t.get("native")
    if native is None:
        return f" ({t['native_note']})" if t.get("native_note") else ""
    return (f"; built as native FMUs ({native['platform']}) and co-simulated at each step, it "
            + ("meets every spec there too" if native["meets"] else "**misses** a spec there"))


def _margin(m):
    return "-inf (a step misses outright)" if m is None else f"{m:+.3g}"


def spec_lines(data, tuning=None, figure=None, base=None):
    """Section 9's lines (empty without time-domain specs)."""
    if not data:
        return []
    specs = data["specs"]
    steps = ", ".join(f"{a:g}" for a in specs["amplitudes_deg"])
    L = ["## 9. Your specs (the plant file's `[specs]`)", "",
         f"Each step of {steps} deg co-simulated with the built {data.get('fmus', 'native')} SSP of each "
         f"controller over {data['horizon_s']:g} s (the experiments' horizon); margin = 1 - achieved / bound "
         "(a step that does not settle, hunts where `hunting = false`, diverges or never moves, stuck, misses outright).", ""]
    if tuning:
        L += _search_lines(tuning, figure, base)
    for key, why in data.get("left_out", {}).items():
        L.append(f"* {key}: left out ({why}).")
    L += ["| controller | step [deg] | spec | bound | achieved | margin | verdict |", "|---|---|---|---|---|---|---|"]
    for key, c in data["controllers"].items():
        for deg, row in c["rows"].items():
            for spec, m in c["margins"].items():
                ok = m[deg] is not None and m[deg] >= 0.0
                L.append(f"| {c['label']} | {deg} | {spec} | {_bound(spec, specs[spec])} | {_achieved(spec, row)} | "
                         f"{'n/a' if m[deg] is None else format(m[deg], '+.3g')} | {'meets' if ok else '**misses**'} |")
    L.append("")
    for key, c in data["controllers"].items():
        missed = _misses(c)
        L.append(f"* {c['label']}: " + (f"misses {missed}" if missed else "meets every spec at every step")
                 + _torque_words(c) + ".")
    return L + [""]


def search_figure(tuning, path, specs):
    """The tuner's search as a PNG (see the module docstring); returns ``path``."""
    from qlqg.report.figures import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    shown = [c for c in tuning["candidates"] if c.get("error") is None and not c.get("pruned")]
    stopped = [c for c in tuning["candidates"] if c.get("pruned")]
    rhos = sorted({c["rho"] for c in shown})
    markers = dict(zip(rhos, "osD^v"))
    xs = [c["crossover_rad_s"] for c in tuning["candidates"]]
    for ax, key, label, bound in ((axes[0], "settling_time_s", "worst 2 % settling time [s]", "settling_time_max_s"),
                                  (axes[1], "overshoot_pct", "worst overshoot [%]", "overshoot_max_pct"),
                                  (axes[2], "peak_torque_Nm", "peak motor torque [N.m]", "u_max_N_m")):
        for integral, color in ((False, "tab:blue"), (True, "tab:green")):
            for rho in rhos:
                pts = [c for c in shown if c["integral"] == integral and c["rho"] == rho]
                if not pts:
                    continue
                done = [c for c in pts if c.get(key) is not None]
                ax.scatter([c["crossover_rad_s"] for c in done], [c.get(key) for c in done], color=color,
                           marker=markers[rho], s=22, label=f"integral {'on' if integral else 'off'}, rho {rho:g}")
                never = [c["crossover_rad_s"] for c in pts if c.get(key) is None]
                if never:       # not settled: at the panel's top, in axes coordinates (no made-up value)
                    ax.scatter(never, [0.97] * len(never), transform=ax.get_xaxis_transform(), marker=markers[rho],
                               s=22, facecolors="none", edgecolors=color, label="no value: not settled or diverged (at the top)")
        if stopped:         # their values are those of the steps run: a bound from below, drawn apart
            ax.scatter([c["crossover_rad_s"] for c in stopped if c.get(key) is not None],
                       [c.get(key) for c in stopped if c.get(key) is not None], marker=".", s=14, color="0.6",
                       label="stopped early (the steps run)")
        c = tuning["chosen"]
        if c.get(key) is not None:
            ax.scatter([c["crossover_rad_s"]], [c[key]], s=160, facecolors="none", edgecolors="k", linewidths=1.5,
                       label="chosen")
        if specs.get(bound) is not None:
            ax.axhline(specs[bound], color="k", ls="--", lw=0.8, label="the spec's bound")
        ax.set_xscale("log")
        ax.set_xlim(min(xs) / 1.5, max(xs) * 1.5)       # every candidate asked, the chosen one included
        ax.set_xlabel("crossover asked of the design [rad/s]")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_yscale("log")
    axes[2].set_yscale("log")
    from qlqg.report.axes import figure_legend

    figure_legend(fig, axes)
    fig.suptitle("The tuner's search: each candidate design's steps, co-simulated")
    _save(fig, Path(path), rect=(0, 0.12, 1, 1))
    return Path(path)

"""Figures of ``qlqg validate`` (from ``validation.json`` data).

* ``validation_sigma.png``: predicted (lines) against simulated (points with
  95 % CI bars) sigma_x2, sigma_z2 and the plant friction's describing gain
  over R, log axes, both compensators; below, the ratio simulated/predicted, its axis set
  by the bulk of the ratios (:func:`qlqg.report.axes.robust_limits`: a prediction that failed by
  five decades does not flatten the others) and a ratio beyond it marked at the edge
  with its value;
* ``validation_hist.png``: the simulated distribution of x2 (in units of the
  predicted sigma_x2) against the Gaussian the statistical linearization
  assumes, per R and compensator, with the stuck share P(x2 = 0).
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from qlqg.report.figures import _plt, _save

__all__ = ["make_validation_figures"]

_STYLE = {"qlqg": ("QLQG/LTR", "C0", "o"), "lqg": ("LQG/LTR", "C3", "s")}


def _drawable(p, key):
    """Whether point ``p`` has a prediction and a finite estimate with its CI of ``key``."""
    sim = p["simulated"][key]
    vals = [p["predicted"].get(key), sim.get("mean"), *(sim.get("ci95") or [None, None])]
    return all(v is not None and np.isfinite(v) for v in vals)


def _sigma_figure(points, path):
    plt = _plt()
    from matplotlib.ticker import NullFormatter
    from qlqg.report.axes import mark_beyond, robust_limits

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.2), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for j, (key, label) in enumerate(zip(
            ("sigma_x2", "sigma_z2", "describing_gain"),
            ("sigma_x2 (load speed) [rad/s]", "sigma_z2 (compensator element input) [rad/s]",
             "plant friction describing gain N_c [N.m.s/rad]"))):
        ax, rx = axes[0, j], axes[1, j]
        ratios = []                 # (R drawn, ratio, color) of the bottom panel
        for c, (name, color, marker) in _STYLE.items():
            # a point drawn needs a number on both sides: a load stuck all run has no measured
            # describing gain (its estimate is null), which no curve can show
            pts = sorted((p for p in points if p["controller"] == c and _drawable(p, key)), key=lambda p: p["R"])
            if not pts:
                continue
            R = np.array([p["R"] for p in pts])
            pred = np.array([p["predicted"][key] for p in pts])
            m = np.array([p["simulated"][key]["mean"] for p in pts])
            lo = np.array([p["simulated"][key]["ci95"][0] for p in pts])
            hi = np.array([p["simulated"][key]["ci95"][1] for p in pts])
            ok = pred > 0              # a describing gain of 0 (T_c = 0) has no log or ratio
            if not np.any(ok):
                continue
            R, pred, m, lo, hi = R[ok], pred[ok], m[ok], lo[ok], hi[ok]
            err = [np.maximum(m - lo, 0), np.maximum(hi - m, 0)]
            # a dash at each R: one operating point alone is visible too
            ax.plot(R, pred, "-", marker="_", ms=10, color=color, lw=1.2, label=f"{name} predicted (Eq. 35)")
            ax.errorbar(R, m, yerr=err, fmt=marker, color=color, ms=4, capsize=3, mfc="none",
                        label=f"{name} co-simulated, 95 % CI")
            shift = 1.08 if c == "lqg" else 1 / 1.08        # side by side, not on top of each other
            rx.errorbar(R * shift, m / pred, yerr=[e / pred for e in err], fmt=marker, color=color, ms=4,
                        capsize=3, mfc="none")
            ratios += [(x, q, color) for x, q in zip(R * shift, m / pred)]
        if ratios:
            lim = robust_limits([q for _, q, _ in ratios], include=(1.0,), floor=0.0)
            rx.set_ylim(*lim)
            mark_beyond(rx, ratios, lim)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        rx.axhline(1.0, color="k", lw=0.8)
        rx.set_ylabel("co-simulated / predicted", fontsize=8)
        rx.set_xlabel("command intensity R [rad^2 s]")
        for a in (ax, rx):
            a.set_xscale("log")
            a.xaxis.set_minor_formatter(NullFormatter())
            a.grid(True, which="both", alpha=0.3)
    Rs = [p["R"] for p in points]
    if Rs:      # more than a decade around the points: log ticks at powers of ten only, never crowded
        axes[0, 0].set_xlim(min(Rs) / 5, max(Rs) * 5)
    # one legend below the panels: inside one, it covered a lone operating point's bar
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=8)
    fig.suptitle("Statistical linearization against Monte Carlo co-simulation of the built FMUs", fontsize=10)
    _save(fig, path, rect=(0, 0.05, 1, 1))
    return fig


def _hist_figure(points, path, not_drawn=()):
    plt = _plt()
    Rs = sorted({p["R"] for p in [*points, *not_drawn]}, reverse=True)
    ctrls = [c for c in _STYLE if any(p["controller"] == c for p in [*points, *not_drawn])]
    # at least 6.5 in wide: the two-line title does not fit above one or two panels
    fig, axes = plt.subplots(len(ctrls), len(Rs), figsize=(max(2.1 * len(Rs) + 1, 6.5), 2.3 * len(ctrls) + 0.6),
                             squeeze=False, sharex=True)
    for i, c in enumerate(ctrls):
        for j, R in enumerate(Rs):
            ax = axes[i, j]
            p = next((q for q in points if q["controller"] == c and q["R"] == R), None)
            if p is None:
                gone = next((q for q in not_drawn if q["controller"] == c and q["R"] == R), None)
                if gone is None:
                    ax.set_visible(False)
                else:           # a panel that says why it is empty, never a blank one
                    ax.set_title(f"{_STYLE[c][0]}, R = {R:.0e}", fontsize=8)
                    ax.text(0.5, 0.5, "not drawn:\n" + textwrap.fill(textwrap.shorten(str(gone["reason"]), 260, placeholder=" ..."), 34),
                            transform=ax.transAxes, ha="center", va="center", fontsize=6.5)
                    ax.set_yticks([])
                continue
            h = p["hist"]
            edges = np.asarray(h["edges_over_sigma_pred"])
            counts = np.asarray(h["counts_nonzero"][1:-1], dtype=float)
            total = sum(h["counts_nonzero"]) / max(1e-300, 1 - h["zero_fraction"])
            # density of the continuous part (none of a load stuck all run: no bars)
            dens = counts / (total * np.diff(edges)) if total > 0 else np.zeros_like(counts)
            ax.stairs(dens, edges, fill=True, alpha=0.45, color=_STYLE[c][1], label="co-simulated")
            x = np.linspace(edges[0], edges[-1], 400)
            ax.plot(x, np.exp(-x * x / 2) / np.sqrt(2 * np.pi), "k-", lw=1.0, label="Gaussian, predicted sigma")
            ratio = p["simulated"]["sigma_x2"]["mean"] / p["predicted"]["sigma_x2"]
            ax.set_title(f"{_STYLE[c][0]}, R = {R:.0e}", fontsize=8)
            ax.text(0.02, 0.97, f"P(x2 = 0) = {100 * h['zero_fraction']:.0f} %\nsim/pred sigma = {ratio:.2f}",
                    transform=ax.transAxes, va="top", fontsize=7)
            ax.set_yscale("log")
            ax.set_ylim(1e-4, 10)
            if i == len(ctrls) - 1:
                ax.set_xlabel("x2 / predicted sigma_x2", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle("Load speed x2: co-simulated density of its nonzero part (bars) against the Gaussian\n"
                 "of the statistical linearization with the predicted sigma_x2 (black line)", fontsize=9)
    _save(fig, path)
    return fig


def make_validation_figures(data, out_dir):
    """Write both figures into ``out_dir``; returns ``{name: path}``."""
    out_dir = Path(out_dir)
    points = data["points"]
    figs = {"sigma": out_dir / "validation_sigma.png", "hist": out_dir / "validation_hist.png"}
    _sigma_figure(points, figs["sigma"])
    _hist_figure(points, figs["hist"], data.get("not_drawn") or ())
    return figs

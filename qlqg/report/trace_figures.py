"""Percentile bands of a sweep's trajectories y(t)/r and u(t) over the plant samples.

Drawn from the traces a Parquet sweep keeps with ``--save-traces N``
(:func:`qlqg.studies.sweep.parquet.read_traces`), for the rows of one design
(:func:`qlqg.report.sweep_figures.one_design`), cases of status ok only (the title counts the
diverged ones left out: their trajectories would set the axes). The companion of :func:`qlqg.report.sweep_figures.draw_monte_carlo_spread`, which draws
the same bands of the step metrics.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from qlqg.artefacts.names import COMPENSATORS as CONTROLLERS
from qlqg.cosim.metrics import DIVERGED, OK
from qlqg.report.sweep_figures import MIN_SAMPLES_FOR_BANDS, _COLORS, _check_table, _save, _titled, one_design

#: Percentiles of the bands: min-max (light) and 10-90 % (darker), median line.
BANDS = ((0, 100, 0.15), (10, 90, 0.3))


def _pick_amplitudes(amps, n):
    amps = sorted(set(float(a) for a in amps))
    if len(amps) <= n:
        return amps
    return [amps[int(round(i * (len(amps) - 1) / (n - 1)))] for i in range(n)]


def draw_trajectory_bands(table, traces, design=None, amplitudes=None, max_amplitudes=3):
    """y(t)/r and u(t) of each controller: median and percentile bands over the plant samples.

    Parameters
    ----------
    table : numpy structured array
        :func:`qlqg.studies.sweep.sweep.read_results` of the sweep.
    traces : dict
        ``{case_id: (t, y, u)}`` (:func:`qlqg.studies.sweep.parquet.read_traces`).
    design : str, optional
        Design hash of the rows to draw (default: that of the last row).
    amplitudes : sequence of float, optional
        Step amplitudes [deg] to draw (default: up to ``max_amplitudes`` spread over the
        sweep's, smallest and largest included).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If no successful case of the design has a trace.
    """
    from matplotlib.figure import Figure

    table, n_other = one_design(_check_table(table), design)
    ok = table[(table["status"] == OK) & np.isin(table["case_id"], list(traces))]
    if not len(ok):
        raise ValueError("no successful case of the design has a trace (run the sweep with "
                         "--save-traces N and a .parquet --out)")
    amps = _pick_amplitudes(ok["amplitude_deg"], max_amplitudes) if amplitudes is None \
        else [float(a) for a in amplitudes]
    fig = Figure(figsize=(11, 2.9 * len(amps) + 0.8), layout="constrained")
    axes = fig.subplots(len(amps), 2, squeeze=False, sharex=True)
    n_samples = len(np.unique(ok["sample"]))
    for i, a in enumerate(amps):
        r = np.radians(a)
        for c in sorted(set(ok["controller"]), key=list(CONTROLLERS).index):
            rows = ok[(ok["controller"] == c) & (ok["amplitude_deg"] == a)]
            tr = [traces[cid] for cid in rows["case_id"]]
            if not tr:
                continue
            n = Counter(len(t) for t, _, _ in tr).most_common(1)[0][0]   # one time grid
            tr = [x for x in tr if len(x[0]) == n]
            t = tr[0][0]
            color, name = _COLORS.get(c), CONTROLLERS[c][0]
            for ax, data in ((axes[i, 0], np.array([y / r for _, y, _ in tr])),
                             (axes[i, 1], np.array([u for _, _, u in tr]))):
                if len(tr) >= MIN_SAMPLES_FOR_BANDS:     # as the metric figures: bands need samples
                    for lo, hi, alpha in BANDS:
                        ax.fill_between(t, np.percentile(data, lo, axis=0), np.percentile(data, hi, axis=0),
                                        color=color, alpha=alpha, lw=0,
                                        label=f"{name} {'min-max' if lo == 0 else f'{lo}-{hi} %'}")
                    ax.plot(t, np.median(data, axis=0), "-", color=color, lw=1.2,
                            label=f"{name} median ({len(tr)} samples)")
                else:                                    # few samples: each one, no percentiles
                    for k, row in enumerate(data):
                        ax.plot(t, row, "-", color=color, lw=0.9, alpha=0.8,
                                label=f"{name}, each of {len(tr)} samples" if k == 0 else None)
        axes[i, 0].axhline(1.0, color="0.5", lw=0.7, ls=":")
        axes[i, 0].set_ylabel(f"y/r, step {a:g} deg")
        axes[i, 1].set_ylabel(f"u [N.m], step {a:g} deg")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    title = (f"Trajectories over {n_samples} plant sample(s): median, 10-90 % and min-max bands"
             if n_samples >= MIN_SAMPLES_FOR_BANDS else
             f"Trajectories of each of {n_samples} plant sample(s) (bands from {MIN_SAMPLES_FOR_BANDS} samples on)")
    n_diverged = int(np.count_nonzero(table["status"] == DIVERGED))
    if n_diverged:
        title += f"; {n_diverged} {DIVERGED} case(s) not drawn"
    return _titled(fig, title, table, n_other)


def plot_trajectory_bands(table, traces, path, design=None, amplitudes=None):
    """Write :func:`draw_trajectory_bands` to ``path`` (PNG); returns the path."""
    return _save(draw_trajectory_bands(table, traces, design, amplitudes), path)

"""Figures of a sweep: step metrics against amplitude, and the Monte Carlo spread.

Both read the result table of :func:`qlqg.studies.sweep.sweep.read_results` (a NumPy
structured array, one record per case). A diverged case has no metric: it never sets an
axis; it is marked at the top edge of each panel at its amplitude ("diverged" in the
legend) and counted in the title. Failed cases are left out and counted in the title. A figure shows the rows of one design only (the
``design`` column; by default the design of the table's last row): rows of
another design stay in the CSV but are never mixed into a figure, and the
title says how many were left out. Matplotlib's object API with the Agg canvas (no pyplot
state, so safe in any thread), PNG written to a temporary name and moved into
place.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from qlqg.artefacts.names import COMPENSATORS as CONTROLLERS
from qlqg.cosim.metrics import DIVERGED, OK
from qlqg.report.axes import mark_top

#: (column, axis label, scale) of the four metric panels.
PANELS = (
    ("overshoot_pct", "overshoot [%]", 1.0),
    ("settling_time_s", "2% settling time [s] (not settled: x at T)", 1.0),
    ("steady_state_error", "steady-state error 1 - y(T)/r [%]", 100.0),
    ("iae_s", "IAE of y/r, int |1 - y/r| dt [s]", 1.0),
)

_COLORS = {"qlqg": "tab:blue", "lqg": "tab:red"}


def _save(fig, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from design.io import atomic_path
    from qlqg.report.figures import DPI

    path = Path(path)
    FigureCanvasAgg(fig)
    with atomic_path(path, suffix=".png") as tmp:      # savefig picks the format from the suffix
        fig.savefig(tmp, dpi=DPI)
    return path


def _check_table(table):
    names = getattr(getattr(table, "dtype", None), "names", None) or ()
    need = {"controller", "amplitude_deg", "sample", "status", *(p[0] for p in PANELS)}
    missing = sorted(need - set(names))
    if missing:
        raise ValueError(f"table is not a sweep result table (missing fields {missing})")
    return table


def one_design(table, design=None):
    """The rows of one design and the number of rows of other designs left out.

    Parameters
    ----------
    table : numpy structured array
    design : str, optional
        The design hash to keep; default: that of the last row (the latest run).
    """
    if "design" not in table.dtype.names or not len(table):
        return table, 0
    if design is None:
        design = str(table["design"][-1])
    keep = table["design"] == design
    return table[keep], int(np.count_nonzero(~keep))


def _design_note(table, n_other):
    d = str(table["design"][0]) if "design" in table.dtype.names and len(table) else ""
    text = f"design {d}" if d else ""
    if n_other:
        text += f"{'; ' if text else ''}{n_other} row(s) of other designs not shown"
    return text


def _amplitude_ticks(ax):
    """Readable amplitude ticks on a log axis: 0.5, 1, 2, 5, 10, 20, 50 (no 10^x labels)."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _controllers(table):
    present = set(table["controller"].tolist())
    return [c for c in CONTROLLERS if c in present]


def _finite(x):
    x = np.asarray(x, dtype=float)
    return np.isfinite(x)


def _panels():
    """A figure with the 2 x 2 metric panels (one per entry of :data:`PANELS`)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7.5), layout="constrained")
    return fig, fig.subplots(2, 2).ravel()


def _amplitude_axes(ax, label):
    """A metric panel's axes: log step amplitude against the metric ``label``."""
    ax.set_xscale("log")
    _amplitude_ticks(ax)
    ax.set_xlabel("step amplitude [deg]")
    ax.set_ylabel(label)
    ax.grid(True, which="both", alpha=0.3)


def _unsettled(sel):
    """The cases of ``sel`` (status ok) whose response did not settle within the run: settling
    time NaN (the convention; ``inf`` in results written before it)."""
    v = np.asarray(sel["settling_time_s"], dtype=float)
    return np.isnan(v) | np.isposinf(v)


def _values(sel, col, scale):
    """Metric values to plot of cases of status ok; a settling time of a response not settled
    within the run of length T is drawn at T, so such cases stay visible."""
    v = np.array(sel[col], dtype=float) * scale
    if col == "settling_time_s":
        unsettled = _unsettled(sel)
        v[unsettled] = sel["stop_time"][unsettled]
    return v


def _by_status(table):
    """``(ok, diverged, n_failed)`` rows of ``table``."""
    ok = table[table["status"] == OK]
    diverged = table[table["status"] == DIVERGED]
    return ok, diverged, len(table) - len(ok) - len(diverged)


def _mark_diverged(ax, diverged):
    """Each controller's diverged amplitudes as markers along the top edge, in a strip added above
    the values drawn (they have no value); call it after the values are drawn."""
    if not len(diverged):
        return
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.1 * (hi - lo))
    for c in _controllers(diverged):
        a = np.unique(np.abs(diverged["amplitude_deg"][diverged["controller"] == c]))
        mark_top(ax, a, f"{CONTROLLERS[c][0]} {DIVERGED} (no metric)", color=_COLORS.get(c), ms=7)


def _titled(fig, title, table, n_other):
    """``fig`` with ``title`` and, below it, the note on the rows of other designs left out."""
    note = _design_note(table, n_other)
    fig.suptitle(title + (f"\n{note}" if note else ""))
    return fig


def _status_note(n_diverged, n_failed):
    """The title's count of the cases without a metric."""
    parts = []
    if n_diverged:
        parts.append(f"{n_diverged} {DIVERGED} case(s) marked v at the top, no metric")
    if n_failed:
        parts.append(f"{n_failed} failed case(s) not shown")
    return "; ".join(parts)


def plot_metrics_vs_amplitude(table, path, design=None):
    """Write :func:`draw_metrics_vs_amplitude` to ``path`` (PNG); returns the path."""
    return _save(draw_metrics_vs_amplitude(table, design), path)


def draw_metrics_vs_amplitude(table, design=None):
    """Each metric against step amplitude for both controllers, nominal plant (sample 0).

    This is the paper's claim over the whole range: QLQG/LTR keeps its step
    response shape (settling, no overshoot, no steady-state error) for every
    amplitude, LQG/LTR does not.

    Parameters
    ----------
    table : numpy structured array
        From :func:`qlqg.studies.sweep.sweep.read_results`.
    design : str, optional
        Design hash of the rows to draw (see :func:`one_design`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    table, n_other = one_design(_check_table(table), design)
    nominal = table[table["sample"] == 0]
    ok, diverged, n_failed = _by_status(nominal)
    fig, axes = _panels()
    for ax, (col, label, scale) in zip(axes, PANELS):
        for c in _controllers(ok):
            sel = ok[ok["controller"] == c]
            sel = sel[np.argsort(sel["amplitude_deg"])]
            a = np.abs(sel["amplitude_deg"])
            v = _values(sel, col, scale)
            m = _finite(v)
            ax.plot(a[m], v[m], "o-", ms=3.5, color=_COLORS.get(c), label=CONTROLLERS[c][0])
            if col == "settling_time_s":
                u = _unsettled(sel)
                if u.any():
                    ax.plot(a[u], v[u], "x", ms=8, color=_COLORS.get(c),
                            label=f"{CONTROLLERS[c][0]} not settled")
        _amplitude_axes(ax, label)
        _mark_diverged(ax, diverged)
        if not len(ok):
            ax.text(0.5, 0.5, "no case with a metric" + (f" ({len(diverged)} {DIVERGED})" if len(diverged) else ""),
                    ha="center", va="center", transform=ax.transAxes)
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    title = "Step metrics against amplitude, nominal plant"
    status = _status_note(len(diverged), n_failed)
    if status:
        title += f" ({status})"
    return _titled(fig, title, table, n_other)


#: Fewest plant samples at an amplitude for a median and 10-90 % band (fewer: the samples
#: themselves and their min-max range; a percentile of three samples says nothing).
MIN_SAMPLES_FOR_BANDS = 10


def plot_monte_carlo_spread(table, path, bounds=None, design=None):
    """Write :func:`draw_monte_carlo_spread` to ``path`` (PNG); returns the path."""
    return _save(draw_monte_carlo_spread(table, bounds, design), path)


def draw_monte_carlo_spread(table, bounds=None, design=None):
    """Spread of each metric over the plant samples, against amplitude, per controller.

    For each controller and amplitude: with at least :data:`MIN_SAMPLES_FOR_BANDS`
    samples of status ok the median (line), the 10-90 % range (darker band) and
    the min-max range (light band); with fewer, the samples as points and their
    min-max range. The nominal plant dashed. The title states the bounds asked
    for and, separately, the largest deviation drawn.

    Parameters
    ----------
    table : numpy structured array
        From :func:`qlqg.studies.sweep.sweep.read_results`, with more than one plant sample.
    bounds : mapping, optional
        The relative bounds the sweep asked for (``--bounds``), for the title.
    design : str, optional
        Design hash of the rows to draw (see :func:`one_design`).

    Returns
    -------
    matplotlib.figure.Figure
        One panel per metric (not saved: :func:`plot_monte_carlo_spread` writes it).

    Raises
    ------
    ValueError
        If the table has a single plant sample (no spread to show).
    """
    table, n_other = one_design(_check_table(table), design)
    samples = np.unique(table["sample"])
    if len(samples) < 2:
        raise ValueError(f"the table has {len(samples)} plant sample(s); the Monte Carlo "
                         f"spread needs at least 2 (give samples > 1)")
    ok, diverged, n_failed = _by_status(table)
    fig, axes = _panels()
    for ax, (col, label, scale) in zip(axes, PANELS):
        for c in _controllers(ok):
            sel = ok[ok["controller"] == c]
            amps = np.unique(sel["amplitude_deg"])
            stats, points = [], []
            for a in amps:
                v = _values(sel[sel["amplitude_deg"] == a], col, scale)
                v = v[_finite(v)]
                if len(v):
                    stats.append((abs(a), len(v), *np.percentile(v, [0, 10, 50, 90, 100])))
                    points += [(abs(a), x) for x in v]
            if not stats:
                continue
            s = np.array(stats)
            s = s[np.argsort(s[:, 0])]
            color = _COLORS.get(c)
            name = CONTROLLERS[c][0]
            ax.fill_between(s[:, 0], s[:, 2], s[:, 6], color=color, alpha=0.15, lw=0,
                            label=f"{name} min-max")
            many = s[:, 1] >= MIN_SAMPLES_FOR_BANDS
            if many.any():
                ax.fill_between(s[:, 0], s[:, 3], s[:, 5], where=many, color=color, alpha=0.3, lw=0,
                                label=f"{name} 10-90 %")
                ax.plot(s[many, 0], s[many, 4], "-", color=color, label=f"{name} median")
            few = {a for a, n in s[:, :2] if n < MIN_SAMPLES_FOR_BANDS}
            pts = np.array([p for p in points if p[0] in few])
            if len(pts):
                ax.plot(pts[:, 0], pts[:, 1], ".", color=color, ms=4,
                        label=f"{name} samples (< {MIN_SAMPLES_FOR_BANDS} per amplitude: no bands)")
            nom = sel[sel["sample"] == 0]
            nom = nom[np.argsort(nom["amplitude_deg"])]
            v = _values(nom, col, scale)
            m = _finite(v)
            if m.any():
                ax.plot(np.abs(nom["amplitude_deg"])[m], v[m], "--", color=color, lw=1,
                        label=f"{name} nominal plant")
        _amplitude_axes(ax, label)
        _mark_diverged(ax, diverged)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        axes[0].legend(handles, labels, fontsize=7)
    title = f"Monte Carlo spread over {len(samples)} plant samples"
    if bounds:
        title += "; asked: " + ", ".join(f"{n} ±{100 * float(v):.3g} %" for n, v in dict(bounds).items())
    spread = _observed_spread(table)
    if spread:
        title += "\ndrawn (largest deviation from nominal): " + ", ".join(
            f"{n} ±{100 * v:.3g} %" for n, v in spread.items())
    status = _status_note(len(diverged), n_failed)
    if status:
        title += f"\n{status}"
    return _titled(fig, title, table, n_other)


def _observed_spread(table):
    """Largest relative deviation of each plant parameter from the nominal sample 0."""
    from qlqg.artefacts.names import PLANT_PARAMETERS

    nominal = table[table["sample"] == 0]
    out = {}
    for name in PLANT_PARAMETERS:
        if name not in table.dtype.names or not len(nominal):
            continue
        p0 = float(nominal[name][0])
        dev = float(np.nanmax(np.abs(table[name] / p0 - 1.0))) if p0 else 0.0
        if dev > 0:
            out[name] = dev
    return out


def plot_sweep(table, out_dir, prefix="sweep", bounds=None, design=None):
    """All sweep figures into ``out_dir``; returns the paths written.

    ``<prefix>_metrics_vs_amplitude.png`` always; ``<prefix>_monte_carlo.png``
    when the rows of the design drawn have more than one plant sample.
    ``bounds`` (asked for) goes into the Monte Carlo title; ``design`` selects
    the rows (default: the design of the last row, see :func:`one_design`).
    """
    table = _check_table(table)
    mine, _ = one_design(table, design)
    design = str(mine["design"][0]) if "design" in mine.dtype.names and len(mine) else design
    out_dir = Path(out_dir)
    paths = [plot_metrics_vs_amplitude(table, out_dir / f"{prefix}_metrics_vs_amplitude.png", design)]
    if len(np.unique(mine["sample"])) > 1:
        paths.append(plot_monte_carlo_spread(table, out_dir / f"{prefix}_monte_carlo.png", bounds, design))
    return paths

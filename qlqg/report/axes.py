"""Axis limits set by the curves that stayed bounded; diverged curves and short spikes clipped and labelled.

A run that diverged (:func:`qlqg.cosim.metrics.diverged`) reaches values (1e13 ... 1e23 on a servo
whose baseline is unstable) that would flatten every other curve of its panel to a line. The
figures of section 7 and of the sweeps therefore:

* set each panel's limits from the curves that did not diverge (:func:`limits`), and draw a
  diverged curve afterwards, clipped by the axes, with "(diverged)" in its legend label and a
  line of text on the panel giving how far it went (:func:`draw`);
* optionally clip a short spike (a PID's derivative kick: 41 N.m for 10 ms against 3 N.m for
  the rest of the run): a curve's extreme that lies beyond the bulk of the bounded curves
  (their :data:`SPIKE_QUANTILE` quantiles) by more than :data:`SPIKE_FACTOR` times the bulk's
  range sets the limits only up to the bulk, and the clipped peak is marked at the edge with
  its value and time.

Where every curve of a panel diverged, the limits come from the diverged curves before their
response left the command's scale (:func:`onset`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qlqg.cosim.metrics import diverged

__all__ = ["DIVERGED", "SPIKE_FACTOR", "SPIKE_QUANTILE", "Curve", "curve", "onset", "limits", "draw",
           "figure_legend", "mark_top", "mark_beyond", "robust_limits"]

#: The word the figures write where a run diverged.
DIVERGED = "diverged"

#: A curve's extreme beyond the bulk of a panel's curves (their quantiles of
#: :data:`SPIKE_QUANTILE`) by more than this many times the bulk's range is a spike, and is
#: clipped: the peak rises further above the rest than the rest spans.
SPIKE_FACTOR = 1.0
#: The share of a run's samples a spike may take on each side and still be clipped (2 %: 60
#: samples of a 3 s run at h = 1 ms; a PID's derivative kick is above half its peak for about
#: 10 and above a tenth for about 30; a curve's peak that lasts longer is its bulk, never clipped).
SPIKE_QUANTILE = 0.02
#: Margin of the limits, as a share of their range.
MARGIN = 0.05


@dataclass
class Curve:
    """One curve of a panel.

    Attributes
    ----------
    x, v : ndarray
        The abscissa and the values drawn.
    label : str
        Legend label (None: not in the legend); "(diverged)" is added to a diverged curve's.
    name : str
        The curve's name in a panel's text ("LQG/LTR").
    diverged : bool
        The run diverged (:func:`qlqg.cosim.metrics.diverged` of its command and response).
    bounded : slice
        The part of the run drawn before it diverged (:func:`onset`); the whole run otherwise.
    style : dict
        Keywords of ``Axes.plot``.
    """

    x: np.ndarray
    v: np.ndarray
    label: str | None
    name: str
    diverged: bool = False
    bounded: slice = field(default_factory=lambda: slice(None))
    style: dict = field(default_factory=dict)


def onset(r, y, factor=2.0):
    """The index where a response stops being one: its first sample that is not finite or
    whose error ``|y - r|`` exceeds ``factor`` times the command's largest ``|r|``
    (``len(y)`` if none)."""
    r, y = np.broadcast_arrays(np.asarray(r, float), np.asarray(y, float))
    scale = max(float(np.max(np.abs(r))), 1e-300)
    bad = ~np.isfinite(y) | (np.abs(y - r) > factor * scale)
    return int(np.argmax(bad)) if bad.any() else len(y)


def curve(x, v, r, y, label, name, keep=None, **style):
    """A :class:`Curve` of values ``v`` of a run with command ``r`` and response ``y``, diverged
    or not by :func:`qlqg.cosim.metrics.diverged` of the whole run; ``keep`` (a boolean mask of the
    samples, optional) selects the samples drawn."""
    x, v = np.asarray(x, float), np.asarray(v, float)
    gone = bool(diverged(r, y))
    end = onset(r, y) if gone else len(v)
    if keep is not None:
        keep = np.asarray(keep, bool)
        end = int(np.count_nonzero(keep[:end]))
        x, v = x[keep], v[keep]
    return Curve(x, v, label, name, gone, slice(0, end) if gone else slice(None), style)


def _finite(v):
    v = np.asarray(v, float)
    return v[np.isfinite(v)]


def limits(curves, clip_spikes=False):
    """The value limits ``(lo, hi)`` of a panel (or of panels sharing an axis).

    From the curves that did not diverge (the bounded part of the diverged ones if every
    curve diverged), with a margin. With ``clip_spikes``, a curve whose extreme lies more than
    :data:`SPIKE_FACTOR` times the bulk's range beyond the bulk (the curves' quantiles of
    :data:`SPIKE_QUANTILE`) has a spike there: that side of it counts up to the bulk only.
    None if there is no finite value.
    """
    kept = [_finite(c.v) for c in curves if not c.diverged]
    if not any(len(v) for v in kept):
        kept = [_finite(c.v[c.bounded]) for c in curves]
    kept = [v for v in kept if len(v)]
    if not kept:
        return None
    lows, highs = [float(v.min()) for v in kept], [float(v.max()) for v in kept]
    if clip_spikes:
        blo = min(float(np.quantile(v, SPIKE_QUANTILE)) for v in kept)
        bhi = max(float(np.quantile(v, 1.0 - SPIKE_QUANTILE)) for v in kept)
        reach = SPIKE_FACTOR * (bhi - blo)
        if reach > 0.0:
            lows = [lo if blo - lo <= reach else blo for lo in lows]
            highs = [hi if hi - bhi <= reach else bhi for hi in highs]
    lo, hi = min(lows), max(highs)
    pad = MARGIN * (hi - lo) if hi > lo else max(abs(hi), 1.0) * MARGIN
    return lo - pad, hi + pad


def draw(ax, curves, lim=None, unit="", clip_spikes=False):
    """Draw ``curves`` on ``ax`` within limits set by the bounded ones (:func:`limits`).

    A diverged curve is drawn last, up to where it leaves the axes, marked x there with the
    text "<name> diverged" (and "(diverged)" in its legend label); a bounded curve clipped by
    the limits (a spike) gets a marker at the edge where its peak is and the peak's value.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    curves : list of Curve
    lim : (float, float), optional
        The limits (default :func:`limits` of ``curves``): give the same to panels that share
        an axis.
    unit : str
        The values' unit, for the texts.
    clip_spikes : bool
        See :func:`limits`.

    Returns
    -------
    list of str
        The texts written on the panel (diverged curves, clipped peaks), top to bottom.
    """
    shared = lim is not None
    lim = limits(curves, clip_spikes) if lim is None else lim
    for c in curves:
        if not c.diverged:
            ax.plot(c.x, c.v, label=c.label, **c.style)
    if lim is not None and (shared or any(c.diverged for c in curves) or _beyond(curves, lim)):
        ax.set_ylim(*lim)
    else:                       # every curve bounded and in view: matplotlib's own limits
        lim = None
    marks = []                  # (x, edge, top, color, marker, text)
    for c in curves:
        if c.diverged:
            marks.append(_draw_diverged(ax, c, lim, unit))
        elif lim is not None:
            marks += _clipped_peaks(c, lim, unit)
    if any(c.diverged for c in curves):     # the whole run's time, not up to where it left the axes
        spans = [(float(np.min(c.x)), float(np.max(c.x))) for c in curves if len(c.x)]
        ax.set_xlim(min(a for a, _ in spans), max(b for _, b in spans))
    return [_note(ax, k, *m) for k, m in enumerate(marks)]


def _beyond(curves, lim):
    """Whether a bounded curve has values outside ``lim`` (a spike to clip)."""
    return any(np.any((v < lim[0]) | (v > lim[1])) for v in (_finite(c.v) for c in curves if not c.diverged))


def _size(x, unit):
    return f"{x:.3g}{' ' + unit if unit else ''}"


def _draw_diverged(ax, c, lim, unit):
    """Draw a diverged curve up to where it leaves ``lim``; the mark of that point (None: it
    never leaves them, or there are no limits) with its text."""
    v = np.where(np.isfinite(c.v), c.v, np.nan)
    finite = v[np.isfinite(v)]
    out = np.zeros(len(v), bool) if lim is None else ~((v >= lim[0]) & (v <= lim[1]))
    k = int(np.argmax(out)) if out.any() else len(v)
    ax.plot(c.x[:k + 1], v[:k + 1], label=None if c.label is None else f"{c.label} ({DIVERGED})", **c.style)
    far = f" (to {_size(float(np.max(np.abs(finite))), unit)})" if len(finite) else ""
    x = c.x[min(k, len(v) - 1)]
    top = k >= len(v) or not np.isfinite(v[k]) or v[k] > lim[1]
    edge = None if lim is None else (lim[1] if top else lim[0])
    return x, edge, top, c.style.get("color", "k"), "x", f"{c.name} {DIVERGED}{far}"


def _clipped_peaks(c, lim, unit):
    """The marks of a bounded curve's peaks beyond the limits, on each side it leaves them."""
    out = []
    v = np.where(np.isfinite(c.v), c.v, np.nan)
    if not np.isfinite(v).any():
        return out
    for i, edge, top in ((int(np.nanargmax(v)), lim[1], True), (int(np.nanargmin(v)), lim[0], False)):
        if (v[i] > edge) if top else (v[i] < edge):
            out.append((c.x[i], edge, top, c.style.get("color", "k"), "^" if top else "v",
                        f"{c.name}: peak {_size(float(v[i]), unit)} at t = {c.x[i]:.2g} s"))
    return out


def _note(ax, k, x, edge, top, color, marker, text):
    """A marker at the edge where a curve leaves the axes and its text beside it (the k-th of the
    panel, stacked below the others); returns the text."""
    if edge is None:            # no limits, or never left them: the text at the panel's corner
        ax.text(0.02, 0.97 - 0.08 * k, text, transform=ax.transAxes, va="top", fontsize=7, color=color)
        return text
    ax.plot([x], [edge], ls="none", marker=marker, ms=7, mew=1.5, color=color, clip_on=False)
    lo, hi = ax.get_xlim()
    right = (x - lo) > 0.5 * (hi - lo)       # in the right half: the text to the left of the mark
    ax.annotate(text, xy=(x, edge), xytext=(-6 if right else 6, (-4 - 10 * k) if top else (4 + 10 * k)),
                textcoords="offset points", va="top" if top else "bottom", ha="right" if right else "left",
                fontsize=7, color=color, bbox={"facecolor": "white", "alpha": 0.75, "lw": 0, "pad": 0.5})
    return text


def figure_legend(fig, axes, fontsize=8):
    """One legend below the panels of ``fig`` with every label of ``axes`` once (a curve that
    diverged in some panels only appears as itself and as "(diverged)"); off every panel, so it
    covers no curve and no text. Returns the legend (None if nothing is labelled)."""
    seen = {}
    for ax in np.ravel(axes):
        for h, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, h)
    if not seen:
        return None
    return fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=min(len(seen), 5),
                      fontsize=fontsize, frameon=False)


#: Points further than this many robust standard deviations (1.4826 MAD) from their median lie
#: beyond :func:`robust_limits`; the limits span at least :data:`ROBUST_MIN_HALF` either side.
ROBUST_K, ROBUST_MIN_HALF = 5.0, 0.5


def robust_limits(values, include=(), floor=None):
    """Limits of a panel of a few points, set by their bulk: the median +- :data:`ROBUST_K`
    robust standard deviations (at least +- :data:`ROBUST_MIN_HALF`), widened to hold
    ``include`` (a reference line) and cut at ``floor``; two outliers of six points do not set
    them. Returns ``(lo, hi)`` with a margin (None: no finite value)."""
    v = _finite(values)
    if not len(v):
        return None
    med = float(np.median(v))
    half = max(ROBUST_K * 1.4826 * float(np.median(np.abs(v - med))), ROBUST_MIN_HALF)
    inside = v[np.abs(v - med) <= half]
    lo = min(med - half, float(inside.min()), *include)
    hi = max(med + half, float(inside.max()), *include)
    pad = MARGIN * (hi - lo)
    return (max(lo - pad, floor) if floor is not None else lo - pad), hi + pad


def mark_beyond(ax, points, lim, fmt=".3g"):
    """Points beyond the limits ``lim``: a marker at the edge and the value beside it (stacked, the
    k-th below the others); ``points`` are ``(x, value, color)``. Returns the texts written."""
    texts = []
    for x, v, color in points:
        if not np.isfinite(v) or lim[0] <= v <= lim[1]:
            continue
        top = v > lim[1]
        edge = lim[1] if top else lim[0]
        ax.plot([x], [edge], ls="none", marker="^" if top else "v", ms=7, color=color, clip_on=False)
        text = f"{v:{fmt}}"
        k = len(texts)
        ax.annotate(text, xy=(x, edge), xytext=(6, -4 - 10 * k if top else 4 + 10 * k), textcoords="offset points",
                    va="top" if top else "bottom", fontsize=7, color=color,
                    bbox={"facecolor": "white", "alpha": 0.75, "lw": 0, "pad": 0.5})
        texts.append(text)
    return texts


def mark_top(ax, x, label, **style):
    """Markers along the top edge of ``ax`` at the data abscissae ``x`` (cases with no value, such as
    diverged ones, shown where they are without setting the value axis); returns the line."""
    line, = ax.plot(np.asarray(x, float), np.full(len(x), 0.96), ls="none", marker="v",
                    transform=ax.get_xaxis_transform(), label=label, **style)
    return line

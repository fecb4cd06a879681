"""The report's formatting helpers: numbers, vectors, verdict marks, names and the spec bounds in words."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["_fmt", "_vec", "_mark", "spec_bounds_text", "and_list", "compensator_label", "DIVERGED_CELL",
           "is_finite", "cell"]

#: What a table cell of a diverged run says instead of a number.
DIVERGED_CELL = "diverged"

#: The compensators' names (section 2's keys); an integral design's carry "+ integral".
_LABELS = {"lqg": "LQG/LTR", "qlqg": "QLQG/LTR"}


def _fmt(v, digits=4):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _vec(values, digits=4):
    return "[" + ", ".join(_fmt(float(v), digits) for v in np.ravel(values)) + "]"


def _mark(ok: bool) -> str:
    return "yes" if ok else "**no**"


def and_list(items) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    items = [str(x) for x in items]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1] if items else ""


def compensator_label(controller: str, integral: bool = False) -> str:
    """``"QLQG/LTR"``, ``"LQG/LTR"``, or with ``" + integral"`` for a design with integral action."""
    return _LABELS.get(controller, controller) + (" + integral" if integral else "")


def is_finite(v) -> bool:
    """True for a finite real number (not None, NaN or inf)."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def cell(v, spec, unit="", nan="n/a") -> str:
    """``format(v, spec) + unit``, or ``nan`` for None/NaN (a cell of a run that did not give the number)."""
    return format(v, spec) + unit if is_finite(v) else nan


def spec_bounds_text(b, tuned=False) -> str:
    """The bounds of specs 2-4 in words, and whose they are (the paper's, a ``[specs]`` table's, or
    for a ``tuned`` design the tuner's about its crossover, :func:`qlqg.studies.tune.followed_bounds`)."""
    lo, hi = b.crossover_band
    own = ("the tuner's about the tuned loop's crossover, where `[specs]` gave none (`qlqg.studies.tune`)"
           if tuned else "this design's own (`[specs]` of its plant file)")
    whose = ("the paper's (section 3; spec 2's \"about 10 rad/s\" read as 8 ... 12.5 rad/s)" if b.is_paper()
             else f"{own}, not the paper's (crossover 8 ... 12.5 "
                  "rad/s, -20 dB for w <= 1 rad/s, -20 dB for w >= 100 rad/s)")
    return (f"Spec 2: gain crossover in {lo:g} ... {hi:g} rad/s; spec 3: sigma_max(S) < "
            f"{b.sensitivity_bound_dB:g} dB for w <= {b.sensitivity_up_to_rad_s:g} rad/s; spec 4: "
            f"sigma_max(T/(1+T)) < {b.complementary_sensitivity_bound_dB:g} dB for w >= "
            f"{b.complementary_sensitivity_from_rad_s:g} rad/s; plus closed-loop stability. "
            f"The bounds are {whose}.")

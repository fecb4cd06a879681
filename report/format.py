"""The report's formatting helpers: numbers, vectors, verdict marks and the spec bounds in words."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["_fmt", "_vec", "_mark", "spec_bounds_text"]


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


def spec_bounds_text(b) -> str:
    """The bounds of specs 2-4 in words, and whose they are (the paper's or a ``[specs]`` table)."""
    lo, hi = b.crossover_band
    whose = ("the paper's (section 3; spec 2's \"about 10 rad/s\" read as 8 ... 12.5 rad/s)" if b.is_paper()
             else "this design's own (`[specs]` of its plant file), not the paper's (crossover 8 ... 12.5 "
                  "rad/s, -20 dB for w <= 1 rad/s, -20 dB for w >= 100 rad/s)")
    return (f"Spec 2: gain crossover in {lo:g} ... {hi:g} rad/s; spec 3: sigma_max(S) < "
            f"{b.sensitivity_bound_dB:g} dB for w <= {b.sensitivity_up_to_rad_s:g} rad/s; spec 4: "
            f"sigma_max(T/(1+T)) < {b.complementary_sensitivity_bound_dB:g} dB for w >= "
            f"{b.complementary_sensitivity_from_rad_s:g} rad/s; plus closed-loop stability. "
            f"The bounds are {whose}.")

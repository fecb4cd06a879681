"""The design's operating range as command amplitudes, and whether a command stays inside it.

The QLQG/LTR design linearizes the loop at its operating points: command
intensities ``R`` (``design.json``: ``qlqg_ltr.operating_points[*].R``), each with
the standard deviation of the load angle ``y = theta_L`` it predicts
(``sigma.x1``, the state ``C`` reads). The amplitudes those ``R`` span are
taken as the load-angle amplitudes of that Gaussian spread: from the smallest
standard deviation (the smallest ``R``) to three of the largest (the reach of
99.7 % of a Gaussian at the largest ``R``). For the paper's servo (``R`` =
1e-7 ... 0.1) that is 0.040 ... 122 deg, which holds the paper's operating range
0.5 ... 50 deg. A command outside it runs the loop where the design linearized
nothing (the IRIDF table is constant beyond its last breakpoint): the result is
still a co-simulation, but not one the design says anything about.
"""
from __future__ import annotations

import json
import math
import zipfile

__all__ = ["REACH", "design_range", "range_from_fmu", "range_from_system", "check_amplitude", "range_warning"]

#: Multiple of the largest operating point's load-angle standard deviation taken as its reach.
REACH = 3.0


def design_range(data):
    """The operating range of a ``design.json`` dict, or ``None`` (no operating points with a
    load-angle standard deviation, or an output that is not one state).

    Returns
    -------
    dict or None
        ``{"amplitude_deg": [lo, hi], "R": [R_min, R_max], "sigma_theta_L_deg": [s_lo, s_hi],
        "reach": REACH}``.
    """
    try:
        points = data["qlqg_ltr"]["operating_points"] or []
        (row,) = data["model"]["C"]
        nonzero = [i for i, c in enumerate(row) if float(c) != 0.0]
        if len(nonzero) != 1:
            return None
        k, gain = nonzero[0], abs(float(row[nonzero[0]]))
        pairs = sorted((float(p["R"]), gain * float(p["sigma"][f"x{k + 1}"])) for p in points)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    pairs = [(R, s) for R, s in pairs if math.isfinite(R) and math.isfinite(s) and s > 0]
    if not pairs:
        return None
    s_lo, s_hi = min(s for _, s in pairs), max(s for _, s in pairs)
    return {"amplitude_deg": [math.degrees(s_lo), math.degrees(REACH * s_hi)],
            "R": [pairs[0][0], pairs[-1][0]],
            "sigma_theta_L_deg": [math.degrees(s_lo), math.degrees(s_hi)], "reach": REACH}


def range_from_fmu(path):
    """The operating range of the design a compensator FMU carries (``resources/design.json``),
    or ``None`` (not one of this project's compensators, or no usable operating points)."""
    try:
        with zipfile.ZipFile(path) as zf:
            if "resources/design.json" not in zf.namelist():
                return None
            return design_range(json.loads(zf.read("resources/design.json")))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError):
        return None


def range_from_system(system):
    """The operating range of the first component of a :class:`qlqg.cosim.ssp.SystemDescription`
    whose FMU carries a design, or ``None``."""
    for path in system.components.values():
        found = range_from_fmu(path)
        if found is not None:
            return found
    return None


def check_amplitude(op_range, amplitude_deg, what, note=None):
    """Whether the command amplitude ``amplitude_deg`` (|.| is taken) leaves ``op_range``.

    Parameters
    ----------
    op_range : dict or None
        :func:`design_range`; ``None``: nothing to check.
    amplitude_deg : float
        The command's amplitude [deg] (a step's size, a reference's largest |r|).
    what : str
        How the warning names the command (``--step-deg 1e6``).
    note : str, optional
        Appended to the warning (where the command records it).

    Returns
    -------
    (dict or None, str or None)
        The record for ``meta.json`` (``None`` without a range) and the warning's text
        (``None`` inside the range).
    """
    if op_range is None:
        return None, None
    a = abs(float(amplitude_deg))
    lo, hi = op_range["amplitude_deg"]
    beyond = not (lo <= a <= hi)
    record = {"beyond_operating_range": beyond, "command_amplitude_deg": a, **op_range}
    if not beyond:
        return record, None
    return record, range_warning(op_range, f"{what}: a command amplitude of {a:.4g} deg is",
                                 "above" if a > hi else "below", note)


def range_warning(op_range, subject, side, note=None):
    """The warning's sentence: ``subject`` (``... is``) ``side`` (above, below, outside) the range."""
    lo, hi = op_range["amplitude_deg"]
    R_lo, R_hi = op_range["R"]
    return (f"{subject} {side} the design's operating range {lo:.3g} ... {hi:.3g} deg (the load-angle "
            f"amplitudes its R = {R_lo:g} ... {R_hi:g} span): the design linearized the loop nowhere "
            f"there, and the result says nothing about the design" + (f" ({note})" if note else ""))

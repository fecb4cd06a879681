"""The one validator of the co-simulation options shared by ``qlqg cosim`` and ``qlqg sweep``.

Both commands take ``--stop-time`` and ``--step-size`` (and cosim ``--step-deg``,
``--algorithm``); a value one refuses the other must refuse too, with the same
message, before any work starts. The grid rule itself is the master's
(:func:`qlqg.cosim.stepping._grid`: ``stop_time`` an integer multiple of ``h``, at most
5e7 steps); this module only parses the strings and names the flags.
"""
from __future__ import annotations

import math

__all__ = ["number", "check_run_options"]


def number(flag, text, positive=False):
    """A finite float from an option string; ``ValueError`` naming ``flag`` and the value."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{flag} must be a number, got {text!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{flag} must be a finite number{' > 0' if positive else ''}, got {text!r}")
    return v


def check_run_options(stop_time, step_size, algorithm="jacobi"):
    """Validate ``--stop-time``, ``--step-size`` and ``--algorithm`` of a co-simulation.

    Parameters
    ----------
    stop_time, step_size : str or float
        As given on the command line (strings) or as numbers.
    algorithm : str

    Returns
    -------
    tuple of (float, float, str)
        ``stop_time``, ``step_size``, ``algorithm``.

    Raises
    ------
    ValueError
        Naming the flag and the bad value, e.g. ``--step-size 0.003 does not divide
        --stop-time 2 into whole steps``.
    """
    stop = number("--stop-time", stop_time, positive=True)
    h = number("--step-size", step_size, positive=True)
    from .stepping import ALGORITHMS, _grid   # the master's own rules: the two never disagree
    if algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    n = stop / h
    try:
        _grid(0.0, stop, h)
    except ValueError:
        if n < 1:
            raise ValueError(f"--step-size {h:g} is longer than --stop-time {stop:g}") from None
        if n > 50_000_000:
            raise ValueError(f"--step-size {h:g} gives {n:.3g} steps over --stop-time {stop:g}; "
                             f"at most 5e7 are allowed") from None
        lo, hi = stop / math.ceil(n), stop / math.floor(n)
        raise ValueError(f"--step-size {h:g} does not divide --stop-time {stop:g} into whole steps "
                         f"({n:.6g} steps); e.g. --step-size {lo:.6g} or {hi:.6g}") from None
    return stop, h, algorithm

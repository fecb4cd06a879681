"""The registry of the benchmarks: :class:`Measurement` and :func:`register`, which every measurement module uses."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Measurement", "MEASUREMENTS", "register"]


@dataclass(frozen=True)
class Measurement:
    """One named benchmark.

    Attributes
    ----------
    name : str
        Dotted name, e.g. ``"design.full_7"``.
    func : callable
        ``func() -> dict | None``: the timed work; an optional dict of details
        (e.g. iteration counts) is reported with the timing.
    bar_s : float or None
        Target time in seconds (reported as ok / over, not asserted).
    description : str
    max_repeat : int or None
        At most this many timed runs, whatever ``repeat`` asks (for long
        measurements such as a sweep of 40 co-simulations).
    """

    name: str
    func: object
    bar_s: float | None = None
    description: str = ""
    max_repeat: int | None = None


#: The registered measurements, in report order.
MEASUREMENTS: list[Measurement] = []


def register(name, bar_s=None, description="", max_repeat=None):
    """Decorator adding ``func`` to :data:`MEASUREMENTS` under ``name``."""
    def deco(func):
        if any(m.name == name for m in MEASUREMENTS):
            raise ValueError(f"benchmark {name!r} is already registered")
        MEASUREMENTS.append(Measurement(name, func, bar_s, description, max_repeat))
        return func
    return deco

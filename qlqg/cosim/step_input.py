"""The step command ``StepInput``: the one system input both the master and its C loop evaluate.

It is its own module because two sides read it: the master's stepping loop calls it as
a function of time, and :mod:`qlqg.cosim.lean_loop` reads its fields to tabulate the same
doubles for the C loop. Both import it; it imports neither.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["StepInput"]


@dataclass(frozen=True)
class StepInput:
    """A step command: ``amplitude`` for ``t >= t_step``, else ``initial``."""

    amplitude: float
    t_step: float = 0.0
    initial: float = 0.0

    def __post_init__(self):
        for k in ("amplitude", "t_step", "initial"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{k} must be a finite number, got {v!r}")

    def __call__(self, t: float) -> float:
        return float(self.amplitude) if t >= self.t_step else float(self.initial)

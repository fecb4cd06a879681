"""Errors of the design library."""
from __future__ import annotations

__all__ = ["DesignError", "ConvergenceError"]


class DesignError(ValueError):
    """A design input or intermediate result is not admissible.

    The message names what is wrong (the argument, the value, the stage).
    Subclasses :class:`ValueError`, so generic callers may catch either.
    """


class ConvergenceError(DesignError):
    """The describing-gain iteration (procedure steps 6-11) did not converge.

    Attributes
    ----------
    record : list of dict
        The iterates reached (see :func:`design.iteration.solve_operating_point`).
    """

    def __init__(self, message, record=None):
        super().__init__(message)
        self.record = list(record or [])

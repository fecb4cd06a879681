"""Errors of the design library."""
from __future__ import annotations

__all__ = ["DesignError", "ConvergenceError", "NoFixedPointError", "DesignWarning"]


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


class NoFixedPointError(ConvergenceError):
    """The describing-gain iteration ran away: at this operating point there is no fixed point.

    The elements' describing gains moved monotonically, by orders of magnitude,
    until the linearized loop could no longer be solved. For Coulomb friction
    this is a command too weak to keep the load moving against ``T_c``: the
    fixed point needs ``N_c sigma_x2 = sqrt(2/pi) T_c``, and once the
    friction's gain is so large that the load barely moves, a larger gain no
    longer lowers ``sigma_x2`` in proportion (the linearized load is stuck).

    Attributes
    ----------
    record : list of dict
        The iterates reached.
    drift : float
        The largest change of a log describing gain from the start.
    """

    def __init__(self, message, record=None, drift=0.0):
        super().__init__(message, record)
        self.drift = float(drift)


class DesignWarning(UserWarning):
    """A design input the library accepts but has not been shown to handle (e.g. a servo
    outside :data:`design.plant.SERVO_BOX`); the design still runs."""

"""The user's time-domain specifications of the servo's steps (a plant file's ``[specs]``).

Beside the frequency bounds of specs 2-4 (:mod:`design.specs`), a control engineer states what
the steps must do. :class:`StepSpecs` holds those keys; each bound is optional, the steps default
to the paper's experiments' (0.5, 5 and 50 deg):

==============================  ==========================================================
key (``[specs]``)               meaning
==============================  ==========================================================
``overshoot_max_pct``           overshoot ``100 max(0, max y/r - 1)`` at most this [%]
``settling_time_max_s``         settled into the 2 % band of the command within this [s]
``steady_state_error_max_pct``  ``|1 - y(T)/r|`` at the run's end ``T`` at most this [%]
``amplitudes_deg``              the steps [deg] the specs hold for (a list)
``u_max_N_m``                   the peak motor torque a step may ask for [N.m]
``hunting``                     ``false``: no limit cycle allowed (default ``true``: not judged)
==============================  ==========================================================

They are judged on a co-simulation of the stick-slip servo (``qlqg design --tune``,
:mod:`qlqg.studies.tune`, and the report of ``qlqg run``), never on a linear prediction; a
design without them is the paper's (none of these keys reaches design.json).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from .errors import DesignError
from .specs import checked_table

__all__ = ["StepSpecs", "STEP_SPEC_KEYS", "DEFAULT_AMPLITUDES_DEG", "SPEC_WORDS", "ACHIEVED"]

#: The steps of the paper's experiments (Fig. 12-14) [deg], the default ``amplitudes_deg``.
DEFAULT_AMPLITUDES_DEG = (0.5, 5.0, 50.0)
#: The spec keys in words, with their units (for the console, the log and the report).
SPEC_WORDS = {"overshoot_max_pct": ("overshoot", "%"), "settling_time_max_s": ("2 % settling", "s"),
              "steady_state_error_max_pct": ("steady-state error", "%"), "u_max_N_m": ("peak torque", "N.m"),
              "hunting": ("hunting", "")}
#: Spec key -> the achieved value's key in a step's row (:func:`qlqg.studies.tune.spec_row`).
ACHIEVED = {"overshoot_max_pct": "overshoot_pct", "settling_time_max_s": "settling_time_s",
            "steady_state_error_max_pct": "steady_state_error_pct", "u_max_N_m": "peak_torque_Nm",
            "hunting": "hunting"}


#: Limits that catch a unit slip (a settling time in ms, a step in rad), not physics.
_MAX_SETTLING_S, _MAX_AMPLITUDE_DEG, _MAX_STEPS = 60.0, 360.0, 12


def _number(key, value, lo, hi, *, lo_open=True):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DesignError(f"[specs] {key} must be a number, got {key} = {value!r}")
    v = float(value)
    low_ok = v > lo if lo_open else v >= lo
    if not (math.isfinite(v) and low_ok and v <= hi):
        raise DesignError(f"[specs] {key} must be a number in {'(' if lo_open else '['}{lo:g}, {hi:g}], "
                          f"got {key} = {value!r}")
    return v


@dataclass(frozen=True)
class StepSpecs:
    """Time-domain specifications of the steps (see the module docstring); None: not specified.

    Raises
    ------
    DesignError
        For a bad value, naming its key, or for steps with no bound to hold.

    Examples
    --------
    >>> s = StepSpecs.from_dict({"overshoot_max_pct": 5, "settling_time_max_s": 0.3})
    >>> s.amplitudes_deg, s.bounds()
    ((0.5, 5.0, 50.0), {'overshoot_max_pct': 5.0, 'settling_time_max_s': 0.3})
    """

    overshoot_max_pct: float | None = None
    settling_time_max_s: float | None = None
    steady_state_error_max_pct: float | None = None
    amplitudes_deg: tuple = DEFAULT_AMPLITUDES_DEG
    u_max_N_m: float | None = None
    hunting: bool = True

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        for key, hi in (("overshoot_max_pct", 100.0), ("settling_time_max_s", _MAX_SETTLING_S),
                        ("steady_state_error_max_pct", 100.0), ("u_max_N_m", math.inf)):
            if getattr(self, key) is not None:
                set_(key, _number(key, getattr(self, key), 0.0, hi))
        if not isinstance(self.hunting, bool):
            raise DesignError(f"[specs] hunting must be true or false, got hunting = {self.hunting!r}")
        amps = self.amplitudes_deg
        if isinstance(amps, (str, bytes)) or not isinstance(amps, Sequence) or not 1 <= len(amps) <= _MAX_STEPS:
            raise DesignError(f"[specs] amplitudes_deg must be a list of 1 to {_MAX_STEPS} step sizes in deg, "
                              f"got amplitudes_deg = {amps!r}")
        values = [_number(f"amplitudes_deg[{i}]", a, 0.0, _MAX_AMPLITUDE_DEG) for i, a in enumerate(amps)]
        if len(set(values)) != len(values):
            raise DesignError(f"[specs] amplitudes_deg must not repeat a step, got amplitudes_deg = {list(amps)}")
        set_("amplitudes_deg", tuple(sorted(values)))
        if not self.bounds():
            raise DesignError(f"[specs] amplitudes_deg = {list(amps)} names steps but no bound for them: give at "
                              f"least one of overshoot_max_pct, settling_time_max_s, steady_state_error_max_pct, "
                              f"u_max_N_m, hunting = false")

    def bounds(self) -> dict:
        """The bounds given, ``{key: value}`` (``hunting`` as ``False`` where a limit cycle is refused)."""
        out = {k: getattr(self, k) for k in ("overshoot_max_pct", "settling_time_max_s",
                                              "steady_state_error_max_pct", "u_max_N_m")
               if getattr(self, k) is not None}
        if not self.hunting:
            out["hunting"] = False
        return out

    def to_dict(self) -> dict:
        """JSON-ready ``{key: value}`` of the given keys and the steps (the ``[specs]`` keys)."""
        return {**self.bounds(), "amplitudes_deg": list(self.amplitudes_deg)}

    @classmethod
    def from_dict(cls, data):
        """Specs from a mapping of their keys (refused as :func:`design.specs.checked_table` and
        ``__post_init__`` say); ``None`` or an empty mapping: ``None``, no specs."""
        if data is None or isinstance(data, StepSpecs):
            return data
        table = checked_table(data, cls.keys(), "time-domain specs")
        return cls(**table) if table else None

    @classmethod
    def keys(cls):
        """The time-domain keys of a ``[specs]`` table, in order."""
        return [f.name for f in fields(cls)]


#: The time-domain keys of ``[specs]`` (the others are :class:`design.specs.SpecBounds`').
STEP_SPEC_KEYS = tuple(StepSpecs.keys())

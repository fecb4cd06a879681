"""The bounds of the design specifications 2-4 (paper section 3), the paper's or a user's own.

:class:`SpecBounds` holds the numbers that :func:`design.analysis.check_specs`
checks a loop against; its defaults are the paper's (section 3):

========================================  ==========  ==========================================
key (plant file ``[specs]``, design.json)  paper       meaning
========================================  ==========  ==========================================
``crossover_min_rad_s``                   8           spec 2: the gain crossover lies in
``crossover_max_rad_s``                   12.5        [min, max] rad/s ("about 10 rad/s")
``sensitivity_bound_dB``                  -20         spec 3: max sigma_max(S(jw)) below this
``sensitivity_up_to_rad_s``               1           ... for w <= this frequency
``complementary_sensitivity_bound_dB``    -20         spec 4: max sigma_max(T(jw)(I+T(jw))^-1)
``complementary_sensitivity_from_rad_s``  100         below the bound for w >= this frequency
========================================  ==========  ==========================================

The paper's "about 10 rad/s" is read as 10 rad/s within a factor 1.25
(8 ... 12.5 rad/s), which holds the paper's TFL crossover of 11.18 rad/s.

:meth:`SpecBounds.from_dict` refuses a bound of the wrong sign or unit with a
message naming the key: a dB bound on S or T must be negative (a bound
above 0 dB allows amplification; a positive number is most likely a
magnitude such as 0.1 given instead of -20 dB), frequencies must be > 0, the
crossover band must have 0 < min < max, and every value must be a number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from collections.abc import Mapping

import numpy as np

from .errors import DesignError

__all__ = ["SpecBounds", "PAPER_SPEC_BOUNDS", "OMEGA_RANGE", "checked_table"]

#: Frequencies [rad/s] the spec checks can evaluate: the analysis grid of
#: :data:`design.analysis.DEFAULT_OMEGA` (1e-2 ... 1e4 rad/s).
OMEGA_RANGE = (1e-2, 1e4)


def _value(key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DesignError(f"[specs] {key} must be a number, got {key} = {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise DesignError(f"[specs] {key} must be a finite number, got {key} = {value!r}")
    return v


def checked_table(data, names, what):
    """``dict(data)`` of a ``[specs]`` table of ``what`` with keys among ``names`` only.

    Raises
    ------
    DesignError
        For a non-mapping or an unknown key (named, with the known ones).
    """
    if not isinstance(data, Mapping):
        raise DesignError(f"[specs] must be a table of {what}, got {data!r}")
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise DesignError(f"[specs]: unknown key(s) {unknown} of {what}; known: {list(names)}")
    return dict(data)


@dataclass(frozen=True)
class SpecBounds:
    """Bounds of specs 2-4 (section 3); the defaults are the paper's.

    Attributes
    ----------
    crossover_min_rad_s, crossover_max_rad_s : float
        Spec 2: the gain crossover of the loop lies in this band [rad/s]
        (paper: "about 10 rad/s", read as 8 ... 12.5).
    sensitivity_bound_dB : float
        Spec 3: ``max sigma_max(S(jw))`` for ``w <= sensitivity_up_to_rad_s``
        stays below this bound [dB], < 0 (paper: -20 dB).
    sensitivity_up_to_rad_s : float
        Upper end of spec 3's band [rad/s] (paper: 1 rad/s).
    complementary_sensitivity_bound_dB : float
        Spec 4: ``max sigma_max(T_cl(jw))`` for ``w >= complementary_sensitivity_from_rad_s``
        stays below this bound [dB], < 0 (paper: -20 dB).
    complementary_sensitivity_from_rad_s : float
        Lower end of spec 4's band [rad/s] (paper: 100 rad/s).

    Raises
    ------
    DesignError
        For a bad value, naming its key (see the module docstring).

    Examples
    --------
    >>> SpecBounds.from_dict({"crossover_min_rad_s": 20, "crossover_max_rad_s": 50}).crossover_band
    (20.0, 50.0)
    """

    crossover_min_rad_s: float = 8.0
    crossover_max_rad_s: float = 12.5
    sensitivity_bound_dB: float = -20.0
    sensitivity_up_to_rad_s: float = 1.0
    complementary_sensitivity_bound_dB: float = -20.0
    complementary_sensitivity_from_rad_s: float = 100.0

    def __post_init__(self):
        lo_w, hi_w = OMEGA_RANGE
        for f in fields(self):
            v = _value(f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, v)
            if f.name.endswith("_dB"):
                if v >= 0.0:
                    raise DesignError(
                        f"[specs] {f.name} must be a bound in dB below 0 (e.g. -20 for a magnitude "
                        f"of 0.1), got {f.name} = {v:g}: a bound >= 0 dB allows amplification, and "
                        f"a magnitude must be given in dB (20 log10 of it)")
            elif v <= 0.0:
                raise DesignError(f"[specs] {f.name} must be a frequency > 0 in rad/s, got {f.name} = {v:g}")
            elif not lo_w <= v <= hi_w:
                raise DesignError(f"[specs] {f.name} must lie in the analysed band {lo_w:g} ... {hi_w:g} "
                                  f"rad/s, got {f.name} = {v:g}")
        if self.crossover_min_rad_s >= self.crossover_max_rad_s:
            raise DesignError(
                f"[specs] crossover_min_rad_s must be below crossover_max_rad_s, got crossover_min_rad_s = "
                f"{self.crossover_min_rad_s:g} >= crossover_max_rad_s = {self.crossover_max_rad_s:g}")

    @property
    def crossover_band(self):
        """``(crossover_min_rad_s, crossover_max_rad_s)``."""
        return (self.crossover_min_rad_s, self.crossover_max_rad_s)

    def is_paper(self):
        """True if these are the paper's bounds (the defaults)."""
        return self == PAPER_SPEC_BOUNDS

    def to_dict(self):
        """JSON-ready ``{key: value}`` (the plant file's ``[specs]`` keys)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def keys(cls):
        """The keys of a ``[specs]`` table, in order."""
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, data):
        """Bounds from a mapping (a plant file's ``[specs]`` table); missing keys take the paper's value.

        Raises
        ------
        DesignError
            For a non-mapping, an unknown key or a bad value (the message names the key).
        """
        if data is None:
            return cls()
        if isinstance(data, SpecBounds):
            return data
        return cls(**checked_table(data, cls.keys(), "spec bounds"))

    def describe(self, name):
        """The spec ``name`` ("crossover", "sensitivity", "complementary_sensitivity") in words."""
        if name == "crossover":
            return f"spec 2: gain crossover in {self.crossover_min_rad_s:g} ... {self.crossover_max_rad_s:g} rad/s"
        if name == "sensitivity":
            return (f"spec 3: max sigma(S) < {self.sensitivity_bound_dB:g} dB for w <= "
                    f"{self.sensitivity_up_to_rad_s:g} rad/s")
        if name == "complementary_sensitivity":
            return (f"spec 4: max sigma(T_cl) < {self.complementary_sensitivity_bound_dB:g} dB for w >= "
                    f"{self.complementary_sensitivity_from_rad_s:g} rad/s")
        if name == "closed_loop_stability":
            return "closed-loop stability"
        raise KeyError(name)

    def check_options(self):
        """The keywords of :func:`design.analysis.check_specs` for these bounds."""
        return {"crossover_band": self.crossover_band,
                "s_bound_db": self.sensitivity_bound_dB, "s_band": self.sensitivity_up_to_rad_s,
                "t_bound_db": self.complementary_sensitivity_bound_dB,
                "t_band": self.complementary_sensitivity_from_rad_s}


#: The paper's bounds (section 3).
PAPER_SPEC_BOUNDS = SpecBounds()

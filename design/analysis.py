"""Frequency-domain analysis of TFL, LTR and statistically linearized loops, and their spec checks.

The face of two modules, so that ``design.analysis.X`` names all of them:

* :mod:`design.loops`: the loops of the design and their frequency responses
  (:func:`plant`, :func:`target_loop` Eq. (7), :func:`compensator` Eq. (23),
  :func:`loop`, :func:`sensitivity`, :func:`complementary_sensitivity`,
  :func:`singular_values`, :func:`singular_values_db`,
  :func:`crossover_frequency`) on the grid :data:`DEFAULT_OMEGA`;
* :mod:`design.spec_checks`: the paper's specifications 2-4 (section 3) on a
  loop (:func:`check_specs`, each a :class:`SpecResult`, :func:`specs_to_dict`),
  at every operating point (:func:`operating_point_specs`) and for a complete
  design (:func:`design_specs`, Fig. 12; Fig. 7 optionally).

Sign convention: the compensator of Eq. (37)-(38) gives ``u = K(s) (r - y)``
(``z' = ... + H (y - Cz - r)``, ``u = -Gz``), a negative-feedback loop with
loop transfer ``T = P K``.
"""
from __future__ import annotations

from . import loops as _loops, spec_checks as _spec_checks
from .loops import (DEFAULT_OMEGA, compensator, complementary_sensitivity, crossover_frequency, loop, plant,
                    sensitivity, singular_values, singular_values_db, target_loop)
from .spec_checks import (DEFAULT_COARSE_PER_DECADE, SpecResult, check_specs, design_specs,
                          operating_point_specs, specs_to_dict)

# The names of both modules, listed once, where they are defined.
__all__ = [*_loops.__all__, *_spec_checks.__all__]

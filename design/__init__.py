"""QLQG/LTR design library (paper: "Nonlinear position servo design using the QLQG/LTR method").

NumPy/SciPy only, no FMI. This module is the public face: the names below are
imported from here (``design.design()``, ``design.compensator_ss(...)``), so a
module behind it may move without breaking a user's import. The room, by
stage (paper sections 2-4), each module importing only modules listed above it:

* :mod:`design.errors`: the errors and warnings of the package;
* :mod:`design.ridf`, :mod:`design.iridf`: random-input describing functions and their inverse;
* :mod:`design.scaling`, :mod:`design.solvers`: state scaling, the checked CARE and Lyapunov solvers;
* :mod:`design.plant`: plant description (linear part + nonlinear elements), the servo;
* :mod:`design.tfl`: target filter loop, Eq. (41), (9), (10);
* :mod:`design.ltr`: loop transfer recovery, Eq. (15)-(16);
* :mod:`design.statistics`: compensated-plant Lyapunov equation, Eq. (35);
* :mod:`design.iteration`: describing-gain iteration, procedure steps 6-11;
* :mod:`design.exact_qlqr`: exact QLQR at one operating point, Eq. (16) with Psi of Eq. (17)
  coupled to Eq. (35);
* :mod:`design.specs`: the bounds of specs 2-4 (the paper's, or a plant file's ``[specs]``);
* :mod:`design.loops`: the loops (``G_f``, ``K``, ``P K``, ``S``, ``T``) and their frequency
  responses (singular values, crossover);
* :mod:`design.spec_checks`: specs 2-4 checked on a loop, at the operating points, for a design;
* :mod:`design.record`: the design as data (``DesignOptions``, ``LQGLTR``, ``Design``) and
  its design.json dictionary;
* :mod:`design.qlqg`: the whole design (operating points, final gain, IRIDF);
* :mod:`design.psi`: the effect of Psi over rho (the Psi table, which runs :mod:`design.qlqg`),
  and the names of :mod:`design.exact_qlqr`;
* :mod:`design.analysis`: the names of :mod:`design.loops` and :mod:`design.spec_checks` in one place;
* :mod:`design.prediction`: the quasi-linear statistics of a fixed (shipped) compensator;
* :mod:`design.io`: design.json and plant files on disk (atomic writes);
* :mod:`design.export`: the compensator K(s) as ``control.StateSpace`` (Eq. 23) and its export data;
* :mod:`design.loop_compensator`: the compensator form the limit-cycle analysis takes (any
  piecewise-affine compensator, a filtered PID);
* :mod:`design.limit_cycle`: hunting predicted by harmonic balance (sinusoidal describing functions of
  the friction and of the compensator's nonlinearity), for any compensator of the piecewise-affine form.
* :mod:`design.pid`: the practitioner's baseline, a PID with Coulomb feed-forward tuned to a crossover.

Example
-------
>>> import design
>>> d = design.design(specs=False)                     # doctest: +SKIP
>>> design.write_design(d, "build/design.json")       # doctest: +SKIP
"""
from .errors import ConvergenceError, DesignError, DesignWarning, NoFixedPointError
from .export import compensator_ss, export_data
from .io import SCHEMA, design_from_dict, design_to_dict, load_plant_file, read_design, write_design
from .iteration import OperatingPoint, solve_operating_point
from .limit_cycle import LimitCycle, LimitCyclePrediction, predict_limit_cycles
from .ltr import control_gain
from .pid import PIDTuning, pid_baseline
from .plant import Element, Plant, plant_from_dict, servo_plant
from .qlqg import (DEFAULT_GAIN_RULE, DEFAULT_R, LQGLTR, Design, DesignOptions, describing_relation,
                   design, lqg_ltr_design, operating_points, select_gain)
from .specs import PAPER_SPEC_BOUNDS, SpecBounds
from .step_specs import StepSpecs
from .statistics import Statistics, compensated_plant_matrix, driving_intensity, stationary_statistics
from .tfl import TFL, design_tfl, filter_gain, loop_shaping_L, mu_for_crossover, zero_polynomial_matrix

__all__ = [
    "ConvergenceError", "DesignError", "DesignWarning", "NoFixedPointError",
    "compensator_ss", "export_data",
    "SCHEMA", "design_from_dict", "design_to_dict", "load_plant_file", "read_design", "write_design",
    "OperatingPoint", "solve_operating_point",
    "LimitCycle", "LimitCyclePrediction", "predict_limit_cycles",
    "control_gain",
    "PIDTuning", "pid_baseline",
    "Element", "Plant", "plant_from_dict", "servo_plant",
    "DEFAULT_GAIN_RULE", "DEFAULT_R", "LQGLTR", "Design", "DesignOptions", "describing_relation",
    "design", "lqg_ltr_design", "operating_points", "select_gain",
    "PAPER_SPEC_BOUNDS", "SpecBounds", "StepSpecs",
    "Statistics", "compensated_plant_matrix", "driving_intensity", "stationary_statistics",
    "TFL", "design_tfl", "filter_gain", "loop_shaping_L", "mu_for_crossover", "zero_polynomial_matrix",
]

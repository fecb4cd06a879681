"""Co-simulation of the QLQG/LTR servo: build, FMPy master, SSP, reference, experiments, report.

The public API is loaded lazily (``import cosim`` imports neither FMPy nor
matplotlib; the first use of a name imports its module):

* :func:`simulate` (:mod:`cosim.master`): co-simulate the servo loop from an
  ``.ssp`` or two FMUs; :func:`run_system` for any :class:`SystemDescription`;
* :func:`build_all` (:mod:`cosim.pipeline`): ``qlqg build``, all artefacts of a
  design; :func:`run`: ``qlqg run``, design to report;
* :func:`write_ssp`, :func:`write_servo_ssp`, :func:`read_ssp`,
  :func:`servo_system`, :func:`servo_view`, :func:`fmpy_parameter_set` (:mod:`cosim.ssp`);
* :func:`simulate_reference` (:mod:`cosim.reference`): the monolithic loop;
* :func:`run_experiments`, :func:`step_metrics` (:mod:`cosim.experiments`);
* :func:`make_figures` (:mod:`cosim.figures`), :func:`write_report` (:mod:`cosim.report`).

Example
-------
>>> import cosim
>>> cosim.build_all("build/design.json", "build")             # doctest: +SKIP
>>> res = cosim.simulate("build/ServoLoop.ssp", step_deg=0.5)  # doctest: +SKIP
>>> cosim.step_metrics(res["time"], res["r"], res["y"])        # doctest: +SKIP
"""
from __future__ import annotations

import importlib

_LAZY = {
    "simulate": "master", "run_system": "master", "CosimError": "master", "CosimResult": "master",
    "StepInput": "master", "write_csv": "master",
    "build_all": "pipeline", "run": "pipeline", "BuildError": "pipeline", "ARTEFACTS": "pipeline",
    "write_ssp": "ssp", "write_servo_ssp": "ssp", "read_ssp": "ssp", "servo_system": "ssp",
    "validate_ssd": "ssp", "servo_view": "ssp", "fmpy_parameter_set": "ssp", "SystemDescription": "ssp", "Connection": "ssp", "SSPError": "ssp",
    "simulate_reference": "reference", "gap_to_reference": "reference",
    "run_experiments": "experiments", "run_experiment": "experiments", "step_metrics": "experiments",
    "make_figures": "figures",
    "write_report": "report",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

"""The co-simulation engine: the FMPy master, its lean C loop, FMU runtime, SSP files, stability, reference.

The house, from the top floor down (each package imports only from the floors below it;
``tests/test_house.py`` checks this with import-linter, as declared in ``pyproject.toml``)::

    qlqg          the command line (`qlqg ...`), the whole run (qlqg.run), the benchmarks (qlqg.bench)
    studies       experiments, Monte Carlo, validation, rho trade, side studies, sweeps (studies.sweep)
    report        the report and every figure              (studies and report do not know each other)
    artefacts     making the FMUs (pythonfmu and native C), their SSPs, build_all
    cosim         this package: the engine
    design        the QLQG/LTR method (no FMI)
    controller_fmu, plant_fmu   the models, their slaves and C twins
    fmi_common    the FMI plumbing

This room (:mod:`cosim`):

* :mod:`cosim.master`: ``simulate``, the servo loop from an SSP or two FMUs (and the master's names);
* :mod:`cosim.stepping`: ``run_system``, the fixed-step loop (Jacobi or Gauss-Seidel) on t_k = k h;
* :mod:`cosim.instances`: the FMU instances, their pool and the routing of their FMI log;
* :mod:`cosim.result`: ``CosimResult``, ``CosimError`` and the CSV (with its partial files);
* :mod:`cosim.lean_loop` (+ ``lean_loop.c``): the C stepping loop for FMUs that run no Python;
  :mod:`cosim.step_input`: the command and disturbance it and the master share;
* :mod:`cosim.fmu_runtime`: FMPy slaves with a shared function table, extraction of an FMU's runtime;
* :mod:`cosim.system`: the system in memory (components, connections, the servo's ports);
  :mod:`cosim.ssp`: SSP 1.0 files of it, written, validated and read;
* :mod:`cosim.stability`: the coupled loop's stability at a communication step;
* :mod:`cosim.reference`: the monolithic reference simulation of the loop;
* :mod:`cosim.metrics`: step-response metrics; :mod:`cosim.options`: the master's options;
* :mod:`cosim.zig_cc`: zig's C compiler with a cache of its own (the lean loop's and the native builds').

The public API is loaded lazily (``import cosim`` imports neither FMPy nor
matplotlib; the first use of a name imports its module). Besides the engine's
own names, the face keeps the names the README has always shown from the rooms
above (``cosim.build_all``, ``cosim.run``, ``cosim.run_experiments``,
``cosim.make_figures``, ``cosim.write_report``): a user's ``import cosim``
keeps working. They are looked up by name on first use, never imported by the
engine itself.

Example
-------
>>> import cosim
>>> cosim.build_all("build/design.json", "build")             # doctest: +SKIP
>>> res = cosim.simulate("build/ServoLoop.ssp", step_deg=0.5)  # doctest: +SKIP
>>> cosim.step_metrics(res["time"], res["r"], res["y"])        # doctest: +SKIP
"""
from __future__ import annotations

import importlib

#: Name -> the module that holds it (the engine's, then the README's names from the rooms above).
_LAZY = {
    "simulate": "cosim.master", "run_system": "cosim.master", "CosimError": "cosim.master",
    "CosimResult": "cosim.master", "StepInput": "cosim.master", "write_csv": "cosim.master",
    "write_ssp": "cosim.ssp", "write_servo_ssp": "cosim.ssp", "read_ssp": "cosim.ssp", "servo_system": "cosim.ssp",
    "validate_ssd": "cosim.ssp", "servo_view": "cosim.ssp", "fmpy_parameter_set": "cosim.ssp",
    "SystemDescription": "cosim.ssp", "Connection": "cosim.ssp", "SSPError": "cosim.ssp",
    "simulate_reference": "cosim.reference", "gap_to_reference": "cosim.reference",
    "step_metrics": "cosim.metrics",
    # the README's API from the rooms above (kept for `import cosim`)
    "build_all": "artefacts.pipeline", "BuildError": "artefacts.pipeline", "ARTEFACTS": "artefacts.pipeline",
    "run": "qlqg.run",
    "run_experiments": "studies.experiments", "run_experiment": "studies.experiments",
    "make_figures": "report.figures",
    "write_report": "report.markdown",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

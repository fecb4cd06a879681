"""The co-simulation engine: the FMPy master, its lean C loop, FMU runtime, SSP files, stability, reference.

The house is mapped in :mod:`qlqg` (``qlqg/__init__.py``).

This room (:mod:`qlqg.cosim`):

* :mod:`qlqg.cosim.master`: ``simulate``, the servo loop from an SSP or two FMUs (and the master's names);
* :mod:`qlqg.cosim.stepping`: ``run_system``, the fixed-step loop (Jacobi or Gauss-Seidel) on t_k = k h;
* :mod:`qlqg.cosim.instances`: the FMU instances, their pool and the routing of their FMI log;
* :mod:`qlqg.cosim.result`: ``CosimResult``, ``CosimError`` and the CSV (with its partial files);
* :mod:`qlqg.cosim.lean_loop` (+ ``lean_loop.c``): the C stepping loop for FMUs that run no Python;
  :mod:`qlqg.cosim.step_input`: the command and disturbance it and the master share;
* :mod:`qlqg.cosim.fmu_runtime`: FMPy slaves with a shared function table, extraction of an FMU's runtime;
* :mod:`qlqg.cosim.system`: the system in memory (components, connections, the servo's ports);
  :mod:`qlqg.cosim.ssp`: SSP 1.0 files of it, written, validated and read;
* :mod:`qlqg.cosim.stability`: the coupled loop's stability at a communication step;
* :mod:`qlqg.cosim.reference`: the monolithic reference simulation of the loop;
* :mod:`qlqg.cosim.closed_loop`: the one closed-loop stepper of the models (Jacobi, Gauss-Seidel, Heun),
  run by the reference, the comparison and the hunting study;
  :mod:`qlqg.cosim.c_plant` (+ ``c_plant.c``): the plant they step, through its C twin;
* :mod:`qlqg.cosim.metrics`: step-response metrics; :mod:`qlqg.cosim.options`: the master's options;
* :mod:`qlqg.cosim.zig_cc`: zig's C compiler with a cache of its own (the lean loop's and the native builds');
  :mod:`qlqg.cosim.c_library`: the engine's C libraries compiled by it once per source hash and cached.

The public API is loaded lazily (``from qlqg import cosim`` imports neither FMPy nor
matplotlib; the first use of a name imports its module). Besides the engine's
own names, the face keeps the names the README has always shown from the rooms
above (``cosim.build_all``, ``cosim.run``, ``cosim.run_experiments``,
``cosim.make_figures``, ``cosim.write_report``): a user's ``from qlqg import cosim``
works as the README shows it. They are looked up by name on first use, never imported by the
engine itself.

Example
-------
>>> from qlqg import cosim
>>> cosim.build_all("build/design.json", "build")             # doctest: +SKIP
>>> res = cosim.simulate("build/ServoLoop.ssp", step_deg=0.5)  # doctest: +SKIP
>>> cosim.step_metrics(res["time"], res["r"], res["y"])        # doctest: +SKIP
"""
from __future__ import annotations

import importlib

#: Name -> the module that holds it (the engine's, then the README's names from the rooms above).
_LAZY = {
    "simulate": "qlqg.cosim.master", "run_system": "qlqg.cosim.master", "CosimError": "qlqg.cosim.master",
    "CosimResult": "qlqg.cosim.master", "StepInput": "qlqg.cosim.master", "write_csv": "qlqg.cosim.master",
    "write_ssp": "qlqg.cosim.ssp", "write_servo_ssp": "qlqg.cosim.ssp", "read_ssp": "qlqg.cosim.ssp", "servo_system": "qlqg.cosim.ssp",
    "validate_ssd": "qlqg.cosim.ssp", "servo_view": "qlqg.cosim.ssp", "fmpy_parameter_set": "qlqg.cosim.ssp",
    "SystemDescription": "qlqg.cosim.ssp", "Connection": "qlqg.cosim.ssp", "SSPError": "qlqg.cosim.ssp",
    "simulate_reference": "qlqg.cosim.reference", "gap_to_reference": "qlqg.cosim.reference",
    "step_metrics": "qlqg.cosim.metrics",
    # the README's API from the rooms above (kept for `from qlqg import cosim`)
    "build_all": "qlqg.artefacts.pipeline", "BuildError": "qlqg.artefacts.pipeline", "ARTEFACTS": "qlqg.artefacts.pipeline",
    "run": "qlqg.run",
    "run_experiments": "qlqg.studies.experiments", "run_experiment": "qlqg.studies.experiments",
    "make_figures": "qlqg.report.figures",
    "write_report": "qlqg.report.markdown",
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

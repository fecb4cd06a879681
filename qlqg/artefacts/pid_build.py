"""The PID baseline's artefacts: ``ControllerPID.fmu``, its native twin and the two SSPs of its loop.

:func:`build_pid_artefacts` is the one call :func:`qlqg.artefacts.pipeline.build_all` makes for
the baseline: it tunes the PID with :func:`design.pid.pid_baseline` for the design's plant
and the crossover of the design's QLQG/LTR loop (:func:`design.pid.loop_crossover`), writes the tuning as
``resources/pid.json`` (schema ``qlqg-pid/1``; the parameters' start values), and builds,
into the build's staging directory:

* ``ControllerPID.fmu``: the pythonfmu FMU (:mod:`controller_fmu.pid_slave`), shipping the
  same runtime packages as the compensator FMUs (byte-identical, one process shares them);
* ``native/ControllerPID.fmu``: its C twin (``controller_fmu/pid_model.c``, ``pid_fmi.c``);
* ``ServoLoopPID.ssp`` and ``native/ServoLoopPID.ssp``: the loop with ``Plant.fmu``, the
  design's plant and the step command bound as parameters, as for the compensators.
"""
from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

from qlqg.artefacts.names import COMPENSATORS

__all__ = ["PID_FMU", "PID_SSP", "PID_ARTEFACTS", "PIDBuildError", "pid_resource", "fmu_tuning", "build_pid_fmu",
           "build_pid_artefacts"]

#: The baseline's FMU and SSP file names (:data:`qlqg.artefacts.names.COMPENSATORS` ``"pid"``).
PID_FMU, PID_SSP = COMPENSATORS["pid"][1:]
#: What :func:`build_pid_artefacts` adds to a build (besides their native twins in ``native/``).
PID_ARTEFACTS = (PID_FMU, PID_SSP)
#: Module name of the generated slave script (distinct from every other FMU's).
PID_SLAVE_MODULE = "controller_pid_slave"


def pid_resource(d):
    """The ``pid.json`` dictionary of a design: the tuning of its plant at its crossover
    (:meth:`design.pid.PIDTuning.to_dict`, the parameters rounded to 16 significant digits).

    Parameters
    ----------
    d : design.Design

    Raises
    ------
    design.DesignError
        The rule fails for this plant (the message says why).
    """
    from controller_fmu.pid import PARAMETERS as PID_PARAMETERS
    from controller_fmu.pid_slave import PID_SCHEMA
    from design.pid import pid_for_design

    tuning = pid_for_design(d).to_dict()
    # the parameters to 16 significant digits, what a modelDescription.xml start value holds
    # (pythonfmu writes %.16g): the declared start values, the pythonfmu FMU's run-time values
    # (read from pid.json) and the native FMU's (its start values) are then the same floats
    for name in PID_PARAMETERS:
        tuning[name] = float(f"{tuning[name]:.16g}")
    return {"schema": PID_SCHEMA, "tuning": tuning,
            "plant": None if d.plant.parameters is None else dict(d.plant.parameters)}


def fmu_tuning(fmu):
    """The :class:`design.pid.PIDTuning` a built ``ControllerPID.fmu`` carries (its ``resources/pid.json``)."""
    import json
    import math
    import zipfile

    from controller_fmu.pid_slave import PID_RESOURCE
    from design.pid import PIDTuning

    with zipfile.ZipFile(fmu) as zf:
        tuning = dict(json.loads(zf.read(f"resources/{PID_RESOURCE}"))["tuning"])
    tuning.pop("rule", None)
    if tuning.get("measured_gain_margin") is None:       # to_dict writes an infinite margin as null
        tuning["measured_gain_margin"] = math.inf
    return PIDTuning(**tuning)


def build_pid_fmu(design_path, out_dir):
    """Build ``ControllerPID.fmu`` for the design at ``design_path`` into ``out_dir``; return its path."""
    import design as _design
    from qlqg.artefacts.build import (CONTROLLER_MODULE, CONTROLLER_RUNTIME_FILES, PLANT_RUNTIME_FILES,
                                      PLANT_SCRIPT, build_fmu, stage_fmi_runtime, stage_package)

    data = pid_resource(_design.read_design(design_path))
    ident = Path(PID_FMU).stem
    with tempfile.TemporaryDirectory(prefix="qlqg-pid-stage-") as stage:
        stage = Path(stage)
        pkgs = [stage_fmi_runtime(stage / "pkg"),
                stage_package(PLANT_SCRIPT.parent, PLANT_RUNTIME_FILES, stage / "pkg"),
                stage_package(CONTROLLER_MODULE.parent, CONTROLLER_RUNTIME_FILES, stage / "pkg")]
        resource = stage / "pid.json"
        resource.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        script = stage / f"{PID_SLAVE_MODULE}.py"
        script.write_text(f'"""Slave script of {ident}.fmu (see controller_fmu.pid_slave)."""\n'
                          f"from qlqg.fmi.fmi_base import pin_slave_module\n"
                          f"from controller_fmu.pid_slave import {ident}\n\n"
                          f"pin_slave_module(globals())\n", encoding="utf-8")
        return build_fmu(script, out_dir, [*pkgs, resource], model_identifier=ident)


class PIDBuildError(RuntimeError):
    """One of the baseline's artefacts could not be built (the message names it)."""


def build_pid_artefacts(design_path, staging, plant, command_deg, progress=None):
    """Build the baseline's four artefacts into ``staging`` (beside the others of a build).

    ``staging`` must already hold ``Plant.fmu`` and ``native/Plant.fmu`` (the SSPs' plant);
    ``plant`` is the design's servo (the SSPs' parameter bindings), ``command_deg`` the
    step command the SSPs bind to ``Controller.r``.

    Raises
    ------
    PIDBuildError
        Naming the artefact that failed.
    """
    from qlqg.artefacts.native import build_native
    from qlqg.cosim.ssp import SSPError, write_servo_ssp

    BuildError = PIDBuildError

    t0 = time.perf_counter()
    staging = Path(staging)
    try:
        fmu = build_pid_fmu(design_path, staging)
    except Exception as exc:
        raise BuildError(f"building {PID_FMU} failed: {exc}") from exc
    try:
        build_native([fmu], staging / "native", None)
    except Exception as exc:
        raise BuildError(f"building native/{PID_FMU} failed: {exc}") from exc
    for where in (staging, staging / "native"):
        try:
            write_servo_ssp(where / PID_SSP, where / PID_FMU, where / "Plant.fmu",
                            command=math.radians(command_deg), plant_parameters=plant)
        except SSPError as exc:
            raise BuildError(f"writing {PID_SSP} failed: {exc}") from exc
    tuning = fmu_tuning(fmu)
    if tuning is not None and tuning.fallback:      # built all the same: said, not hidden
        import warnings

        from design.errors import DesignWarning
        warnings.warn(f"the PID baseline ({PID_FMU}) is tuned to {tuning.crossover_rad_s:.4g} rad/s, off its rule: "
                      f"{tuning.fallback}", DesignWarning, stacklevel=2)
    if progress is not None:
        progress(f"  built {PID_FMU}, native/{PID_FMU}, {PID_SSP}, native/{PID_SSP} (the PID baseline; "
                 f"{time.perf_counter() - t0:.1f} s)")

"""The ``build`` stage: every shippable artefact of a design (FMUs, native and FMI 3.0 twins, SSPs), replaced together.

``build_all`` turns a ``design.json`` into

* ``Plant.fmu``: the friction plant (paper Fig. 3);
* ``Controller.fmu``: the QLQG/LTR compensator (Eq. 37-38, Fig. 11);
* ``ControllerLQG.fmu``: the LQG/LTR compensator (section 4.1);
* ``ServoLoop.ssp`` / ``ServoLoopLQG.ssp``: the coupled loops as SSP 1.0;
* ``ControllerPID.fmu``, ``ServoLoopPID.ssp``: the PID baseline (:mod:`qlqg.artefacts.pid_build`);
* ``native/``: the C99 twins of the FMUs and their SSPs (FMI 2.0, :mod:`qlqg.artefacts.native`);
* ``fmi3/Plant.fmu``, ``fmi3/Controller.fmu``, ``fmi3/ControllerLQG.fmu``: the same C models as
  FMI 3.0 co-simulation FMUs (:mod:`qlqg.artefacts.native_fmi3`; the SSPs stay FMI 2.0 / SSP 1.0).

The design's plant reaches every artefact: it is the start values of
``Plant.fmu``'s parameters and the SSPs' parameter bindings of ``Plant``; the
SSPs bind the command ``Controller.r`` to a :data:`SSP_COMMAND_DEG` step.

Everything is first built in a private staging directory next to the
targets; each artefact is then moved into place with :func:`os.replace`
(atomic on one file system), so a failed build leaves no half-written file
and the previous artefacts untouched.

``qlqg run`` (the whole main job) lives in :mod:`qlqg.run`.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable

from qlqg.artefacts.pid_build import PID_ARTEFACTS, build_pid_artefacts
from qlqg.artefacts.sampled import SAMPLED, SAMPLED_DIR

__all__ = ["ARTEFACTS", "BuildError", "build_all", "pid_left_out", "PID_ALL"]

#: File names written by :func:`build_all`, in build order.
ARTEFACTS = ("Plant.fmu", "Controller.fmu", "ControllerLQG.fmu", "ServoLoop.ssp", "ServoLoopLQG.ssp",
             *PID_ARTEFACTS)
#: The native twins (C99, no Python at run time; ``qlqg.artefacts.native``), in ``native/``.
NATIVE_ARTEFACTS = tuple(f"native/{name}" for name in ARTEFACTS)
#: The FMI 3.0 FMUs of the same C models (``qlqg.artefacts.native_fmi3``), in ``fmi3/``.
FMI3_ARTEFACTS = ("fmi3/Plant.fmu", "fmi3/Controller.fmu", "fmi3/ControllerLQG.fmu")
ARTEFACTS = ARTEFACTS + NATIVE_ARTEFACTS + FMI3_ARTEFACTS
#: The PID baseline's artefacts, pythonfmu and native: left out of a build whose servo no PID of the
#: rule fits (:func:`pid_left_out`).
PID_ALL = (*PID_ARTEFACTS, *(f"native/{name}" for name in PID_ARTEFACTS))
#: The firmware FMUs (``qlqg build --sample-time TS``; ``qlqg.artefacts.sampled``), in ``sampled/``.
SAMPLED_ARTEFACTS = tuple(f"{SAMPLED_DIR}/{ident}.fmu" for ident, _, _ in SAMPLED.values())


#: The step command bound in the built SSPs (``Controller.r``), deg: the paper's middle step.
SSP_COMMAND_DEG = 5.0


#: Why a design without an IRIDF table (fewer than two operating points) has no QLQG/LTR compensator.
NO_IRIDF = ("has no IRIDF table (step 15 needs the relation N_c(sigma_z2) at two operating points or more, and "
            "it keeps one): no QLQG/LTR compensator can be built; give more command intensities in [design] R")


class BuildError(RuntimeError):
    """The build stage failed (names the artefact and the cause); nothing was replaced."""


def _say(progress, text):
    if progress is not None:
        progress(text)


def pid_left_out(d):
    """Why the PID baseline is left out of a design's build (no PID of the rule fits its servo:
    :func:`design.pid.pid_for_design` refuses it), or None when it is built."""
    from design import DesignError
    from design.pid import pid_for_design

    try:
        pid_for_design(d)
    except DesignError as exc:
        return str(exc)
    return None


def build_all(design_path: str | os.PathLike = Path("build") / "design.json",
              out_dir: str | os.PathLike = Path("build"),
              progress: Callable[[str], None] | None = None, sample_time: float | None = None,
              u_max: float | None = None) -> dict[str, Path]:
    """Build the FMUs and the SSP systems of a design (``qlqg build``).

    Parameters
    ----------
    design_path : path-like
        The ``design.json`` (schema ``qlqg-design/1``).
    out_dir : path-like
        Target directory (created if missing).
    progress : callable, optional
        Receives one line per built artefact.
    sample_time : float, optional
        Also build the firmware FMUs sampled at this TS [s] into ``sampled/``
        (:mod:`qlqg.artefacts.sampled`; :data:`SAMPLED_ARTEFACTS`), with the torque limit ``u_max``
        [N.m] if given. Without it, the ``sampled/`` FMUs of an earlier build are removed:
        they would be of another design than the build's.

    Returns
    -------
    dict
        Artefact file name -> final path (see :data:`ARTEFACTS`); without the PID baseline's
        (:data:`PID_ALL`) where no PID of the rule fits the servo (:func:`pid_left_out`, said
        in one progress line; an earlier build's PID artefacts in ``out_dir`` are removed).

    Raises
    ------
    BuildError
        If the design cannot be read or an artefact cannot be built; the
        message names the artefact. No target file is changed then.
    """
    design_path = Path(design_path)
    out_dir = Path(out_dir)
    d, plant = _checked_design(design_path, sample_time, u_max)
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".qlqg-build-", dir=out_dir))
    try:
        _build_python_fmus(design_path, staging, plant, progress)
        _build_native(design_path, staging, plant, progress)
        _build_fmi3(staging, progress)
        left_out = pid_left_out(d)
        names = ARTEFACTS
        if left_out is None:
            try:                                    # the PID baseline (qlqg.artefacts.pid_build)
                build_pid_artefacts(design_path, staging, plant, SSP_COMMAND_DEG, progress)
            except Exception as exc:
                raise BuildError(str(exc)) from exc
        else:                   # a baseline that does not fit is left out, in one named line
            _say(progress, f"  PID baseline left out (ControllerPID.fmu, ServoLoopPID.ssp not built): {left_out}")
            names = tuple(n for n in ARTEFACTS if n not in PID_ALL)
        if sample_time is not None:
            _build_sampled(design_path, staging, sample_time, u_max, progress)
            names = ARTEFACTS + SAMPLED_ARTEFACTS
        return _move_into_place(staging, out_dir, names, pid_left=left_out is not None,
                                sampled=sample_time is not None, progress=progress)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _checked_design(design_path, sample_time, u_max):
    """``(design, servo parameters)`` of a design the FMUs can be built from, with a good TS and
    u_max, before anything is built (BuildError otherwise)."""
    if not design_path.is_file():
        raise BuildError(f"design file {str(design_path)!r} does not exist (run `qlqg design` first)")
    try:
        import design as _design
        d = _design.read_design(design_path)        # a clear error for a bad design.json
    except Exception as exc:
        raise BuildError(f"cannot read design {str(design_path)!r}: {exc}") from exc
    plant = _servo_parameters(d.plant, d.integral is not None)
    if plant is None:
        raise BuildError(f"design {str(design_path)!r} {_NOT_A_SERVO}")
    if d.nonlinearity is None:
        raise BuildError(f"design {str(design_path)!r} {NO_IRIDF}")
    plant = {k: float(v) for k, v in plant.items()}
    if sample_time is None and u_max is not None:
        raise BuildError(f"a torque limit u_max = {u_max!r} is for the sampled FMUs: give the sample time too")
    if sample_time is not None:
        from qlqg.artefacts.c_export import sampled_compensator
        try:                                        # a bad TS or u_max before anything is built
            sampled_compensator(_design_dict(design_path), "lqg", sample_time, u_max)
        except ValueError as exc:
            raise BuildError(f"the sampled FMUs: {exc}") from None
    return d, plant


def _build_python_fmus(design_path, staging, plant, progress):
    """The pythonfmu FMUs (Plant.fmu with the design's servo as start values, the two compensators)
    and their SSPs."""
    from qlqg.artefacts.build import build_controllers, build_plant

    t0 = time.perf_counter()
    try:
        build_plant(staging, plant)             # the design's servo, as start values
    except Exception as exc:
        raise BuildError(f"building Plant.fmu failed: {exc}") from exc
    _say(progress, f"  built Plant.fmu ({time.perf_counter() - t0:.1f} s) for the design's plant: "
                   + ", ".join(f"{k} = {v:g}" for k, v in plant.items()))
    t0 = time.perf_counter()
    try:
        build_controllers(design_path, staging)
    except Exception as exc:
        raise BuildError(f"building Controller.fmu / ControllerLQG.fmu failed: {exc}") from exc
    _say(progress, f"  built Controller.fmu, ControllerLQG.fmu ({time.perf_counter() - t0:.1f} s)")
    for name in ARTEFACTS[:3]:
        if not (staging / name).is_file():
            raise BuildError(f"the build did not produce {name}")
    _write_ssps(staging, plant)
    _say(progress, "  wrote ServoLoop.ssp, ServoLoopLQG.ssp (SSD valid against the SSP 1.0 schema; "
                   f"the plant and a {SSP_COMMAND_DEG:g} deg command Controller.r bound as parameters)")


def _move_into_place(staging, out_dir, names, *, pid_left, sampled, progress):
    """Move the built ``names`` from ``staging`` into ``out_dir``; remove an earlier build's PID
    (``pid_left``) and sampled FMUs (not ``sampled``), which would be of another design."""
    out = {}
    (out_dir / "native").mkdir(exist_ok=True)
    (out_dir / "fmi3").mkdir(exist_ok=True)
    if sampled:
        (out_dir / SAMPLED_DIR).mkdir(exist_ok=True)
    for name in names:
        os.replace(staging / name, out_dir / name)
        out[name] = out_dir / name
    if pid_left:            # an earlier build's PID would be of another design
        for p in (out_dir / n for n in PID_ALL):
            if p.is_file():
                p.unlink()
    if not sampled:
        stale = [p for p in (out_dir / n for n in SAMPLED_ARTEFACTS) if p.is_file()]
        for p in stale:
            p.unlink()
        if stale:
            _say(progress, f"  removed {', '.join(str(p) for p in stale)}: of an earlier build, which need not "
                           "match this one (build with --sample-time TS to have them)")
        try:
            (out_dir / SAMPLED_DIR).rmdir()     # only if empty: nothing of the user's goes
        except OSError:
            pass
    return out


def _write_ssps(fmu_dir, plant, label=""):
    """``ServoLoop.ssp`` and ``ServoLoopLQG.ssp`` beside the FMUs in ``fmu_dir``: the loop with the
    design's plant and the step command bound as parameters (SSV), for any SSP engine."""
    from qlqg.cosim.ssp import SSPError, write_servo_ssp

    for ssp, ctrl in (("ServoLoop.ssp", "Controller.fmu"), ("ServoLoopLQG.ssp", "ControllerLQG.fmu")):
        try:
            write_servo_ssp(fmu_dir / ssp, fmu_dir / ctrl, fmu_dir / "Plant.fmu",
                            command=math.radians(SSP_COMMAND_DEG), plant_parameters=plant)
        except SSPError as exc:
            raise BuildError(f"writing {label}{ssp} failed: {exc}") from exc


def _build_native(design_path, staging, plant, progress):
    """native/: the C99 twins of the three FMUs (qlqg.artefacts.native) and their two SSPs."""
    import json

    from qlqg.artefacts.native import build_native

    t0 = time.perf_counter()
    native = staging / "native"
    try:
        build_native([staging / name for name in ARTEFACTS[:3]], native,
                     json.loads(Path(design_path).read_text(encoding="utf-8")))
    except Exception as exc:
        raise BuildError(f"building the native FMUs failed: {exc}") from exc
    _write_ssps(native, plant, "native/")
    _say(progress, f"  built native/ Plant.fmu, Controller.fmu, ControllerLQG.fmu (linux64, win64, universal darwin64) "
                   f"and ServoLoop.ssp, ServoLoopLQG.ssp ({time.perf_counter() - t0:.1f} s)")


def _design_dict(design_path):
    import json
    return json.loads(Path(design_path).read_text(encoding="utf-8"))


def _build_sampled(design_path, staging, sample_time, u_max, progress):
    """sampled/: the firmware FMUs of both compensators at ``sample_time`` (qlqg.artefacts.sampled)."""
    from qlqg.artefacts.sampled import build_sampled

    t0 = time.perf_counter()
    try:
        build_sampled(_design_dict(design_path), sample_time,
                      {kind: staging / twin for kind, (_, twin, _) in SAMPLED.items()}, staging / SAMPLED_DIR, u_max)
    except Exception as exc:
        raise BuildError(f"building the sampled FMUs failed: {exc}") from exc
    _say(progress, f"  built {SAMPLED_DIR}/ {', '.join(n.split('/')[1] for n in SAMPLED_ARTEFACTS)}: the firmware "
                   f"at TS = {sample_time:g} s{'' if u_max is None else f', u_max = {u_max:g} N.m'} "
                   f"({time.perf_counter() - t0:.1f} s)")


def _build_fmi3(staging, progress):
    """fmi3/: the FMI 3.0 FMUs of the native twins (qlqg.artefacts.native_fmi3)."""
    from qlqg.artefacts.native import PLATFORMS_FMI3
    from qlqg.artefacts.native_fmi3 import build_fmi3

    t0 = time.perf_counter()
    try:
        build_fmi3([staging / "native" / name for name in ARTEFACTS[:3]], staging / "fmi3")
    except Exception as exc:
        raise BuildError(f"building the FMI 3.0 FMUs failed: {exc}") from exc
    _say(progress, f"  built fmi3/ Plant.fmu, Controller.fmu, ControllerLQG.fmu (FMI 3.0: "
                   f"{', '.join(PLATFORMS_FMI3)}) ({time.perf_counter() - t0:.1f} s)")


def _servo_parameters(plant, integral=False):
    """The servo parameters of ``plant`` if it is the geared servo the FMUs model, else None.

    A numeric ``[model]`` may record a ``[plant]`` table (all or some parameters) beside
    its matrices; it is the servo only if its matrices are the servo's of those parameters.
    ``integral``: ``plant`` is an integral design's (the servo with an integrator of its
    output, :func:`design.integral.integral_plant`).
    """
    import warnings

    import design as _design
    from design.plant import SERVO_PARAMETERS

    params = plant.parameters
    if params is None or set(params) != set(SERVO_PARAMETERS):
        return None
    try:
        with warnings.catch_warnings():      # a servo outside the box was warned about at design
            warnings.simplefilter("ignore", _design.DesignWarning)
            servo = _design.servo_plant(**params)
        if integral:
            from design.integral import integral_plant
            servo = integral_plant(servo)
    except _design.DesignError:
        return None
    import numpy as np

    ours, theirs = servo.to_dict(), plant.to_dict()
    # the tolerance of the compensator FMU's own check (controller_fmu.model.design_parts)
    same = ours["elements"] == theirs["elements"] and all(
        np.shape(ours[k]) == np.shape(theirs[k]) and np.allclose(theirs[k], ours[k], rtol=1e-9, atol=0.0)
        for k in ("A0", "B", "C"))
    return dict(params) if same else None


#: Why a design of a numeric ``[model]`` has no FMUs, and what can be done with it.
_NOT_A_SERVO = ("is for a numeric [model], not the geared servo that Plant.fmu and the compensator FMUs "
                "model, so `qlqg build` and `qlqg run` need a servo [plant]; design and export a [model] "
                "with `qlqg design --plant FILE` and `qlqg export`")

"""The ``build`` stage (all shippable artefacts) and the whole ``run`` (design to report).

``build_all`` turns a ``design.json`` into

* ``Plant.fmu``: the friction plant (paper Fig. 3);
* ``Controller.fmu``: the QLQG/LTR compensator (Eq. 37-38, Fig. 11);
* ``ControllerLQG.fmu``: the LQG/LTR compensator (section 4.1);
* ``ServoLoop.ssp`` / ``ServoLoopLQG.ssp``: the coupled loops as SSP 1.0.

The design's plant reaches every artefact: it is the start values of
``Plant.fmu``'s parameters and the SSPs' parameter bindings of ``Plant``; the
SSPs bind the command ``Controller.r`` to a :data:`SSP_COMMAND_DEG` step.

Everything is first built in a private staging directory next to the
targets; each artefact is then moved into place with :func:`os.replace`
(atomic on one file system), so a failed build leaves no half-written file
and the previous artefacts untouched.

``run`` is the README's main command: design, build, the paper's six step
experiments, figures and the report, printing one progress line per stage.
It writes all of that into a staging directory inside ``out_dir`` too, and
moves its outputs (:data:`RUN_OUTPUTS`) into place only when the run got to
its report, so a failed run leaves the earlier run's folder as it was. A
failed side study (the Psi table, the short Monte Carlo, the rho trade;
:mod:`cosim.report_method`) is not a failed run: everything is written, the
report names the study and its error, and :attr:`RunSummary.failed_studies`
lists it (``qlqg run`` then exits 1).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

__all__ = ["ARTEFACTS", "RUN_OUTPUTS", "BuildError", "build_all", "run", "RunSummary"]

#: File names written by :func:`build_all`, in build order.
ARTEFACTS = ("Plant.fmu", "Controller.fmu", "ControllerLQG.fmu", "ServoLoop.ssp", "ServoLoopLQG.ssp")
#: The native twins (C99, no Python at run time; ``cosim.native``), in ``native/``.
NATIVE_ARTEFACTS = tuple(f"native/{name}" for name in ARTEFACTS)
ARTEFACTS = ARTEFACTS + NATIVE_ARTEFACTS


#: The step command bound in the built SSPs (``Controller.r``), deg: the paper's middle step.
SSP_COMMAND_DEG = 5.0


class BuildError(RuntimeError):
    """The build stage failed (names the artefact and the cause); nothing was replaced."""


def _say(progress, text):
    if progress is not None:
        progress(text)


def build_all(design_path: str | os.PathLike = Path("build") / "design.json",
              out_dir: str | os.PathLike = Path("build"),
              progress: Callable[[str], None] | None = None) -> dict[str, Path]:
    """Build the FMUs and the SSP systems of a design (``qlqg build``).

    Parameters
    ----------
    design_path : path-like
        The ``design.json`` (schema ``qlqg-design/1``).
    out_dir : path-like
        Target directory (created if missing).
    progress : callable, optional
        Receives one line per built artefact.

    Returns
    -------
    dict
        Artefact file name -> final path (see :data:`ARTEFACTS`).

    Raises
    ------
    BuildError
        If the design cannot be read or an artefact cannot be built; the
        message names the artefact. No target file is changed then.
    """
    from .build import build_controllers, build_plant

    design_path = Path(design_path)
    out_dir = Path(out_dir)
    if not design_path.is_file():
        raise BuildError(f"design file {str(design_path)!r} does not exist (run `qlqg design` first)")
    try:
        import design as _design
        d = _design.read_design(design_path)        # a clear error for a bad design.json
    except Exception as exc:
        raise BuildError(f"cannot read design {str(design_path)!r}: {exc}") from exc
    plant = _servo_parameters(d.plant)
    if plant is None:
        raise BuildError(f"design {str(design_path)!r} {_NOT_A_SERVO}")
    plant = {k: float(v) for k, v in plant.items()}
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".qlqg-build-", dir=out_dir))
    try:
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
        _build_native(design_path, staging, plant, progress)
        out = {}
        (out_dir / "native").mkdir(exist_ok=True)
        for name in ARTEFACTS:
            os.replace(staging / name, out_dir / name)
            out[name] = out_dir / name
        return out
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _write_ssps(fmu_dir, plant, label=""):
    """``ServoLoop.ssp`` and ``ServoLoopLQG.ssp`` beside the FMUs in ``fmu_dir``: the loop with the
    design's plant and the step command bound as parameters (SSV), for any SSP engine."""
    from .ssp import SSPError, write_servo_ssp

    for ssp, ctrl in (("ServoLoop.ssp", "Controller.fmu"), ("ServoLoopLQG.ssp", "ControllerLQG.fmu")):
        try:
            write_servo_ssp(fmu_dir / ssp, fmu_dir / ctrl, fmu_dir / "Plant.fmu",
                            command=math.radians(SSP_COMMAND_DEG), plant_parameters=plant)
        except SSPError as exc:
            raise BuildError(f"writing {label}{ssp} failed: {exc}") from exc


def _build_native(design_path, staging, plant, progress):
    """native/: the C99 twins of the three FMUs (cosim.native) and their two SSPs."""
    import json

    from .native import build_native

    t0 = time.perf_counter()
    native = staging / "native"
    try:
        build_native([staging / name for name in ARTEFACTS[:3]], native,
                     json.loads(Path(design_path).read_text(encoding="utf-8")))
    except Exception as exc:
        raise BuildError(f"building the native FMUs failed: {exc}") from exc
    _write_ssps(native, plant, "native/")
    _say(progress, f"  built native/ Plant.fmu, Controller.fmu, ControllerLQG.fmu (linux64, win64, darwin64) "
                   f"and ServoLoop.ssp, ServoLoopLQG.ssp ({time.perf_counter() - t0:.1f} s)")


@dataclass
class RunSummary:
    """What :func:`run` produced, with the wall time of each stage [s]."""

    out_dir: Path
    design_path: Path
    artefacts: dict[str, Path]
    experiments: list
    figures: dict[int, Path]
    report: Path
    reference: dict[str, float] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    #: ``[(study, error)]`` of the side studies that failed (the run itself is complete).
    failed_studies: list = field(default_factory=list)
    #: The side studies left out (``skip``).
    skipped_studies: list = field(default_factory=list)


#: What ``qlqg run`` writes into its ``out_dir``, replaced together: files, each
#: replaced on its own (another command's files beside them in ``native/`` or
#: ``figures/``, e.g. ``qlqg sweep``'s figures, stay), and folders replaced whole.
#: The rest of ``out_dir`` (``validation/`` of ``qlqg validate``, ``compensator.*``
#: of ``qlqg export``, ``sweep.csv``, ...) is not the run's and stays.
RUN_OUTPUTS = {"files": ("design.json", *ARTEFACTS, "report.md"),
               "file_dirs": ("experiments", "figures"),
               "dirs": ("validation_short",)}


def _commit(staging: Path, out_dir: Path) -> None:
    """Move the run's outputs from ``staging`` into ``out_dir``: all of them or, if a move fails,
    none (the earlier ones are moved back). A run output the staging does not have (the short
    Monte Carlo's folder of a run that skipped it) is removed from ``out_dir``: it would be the
    earlier run's, beside this run's files."""
    new = [Path(n) for n in RUN_OUTPUTS["files"]]
    for folder in RUN_OUTPUTS["file_dirs"]:
        new += sorted(p.relative_to(staging) for p in (staging / folder).rglob("*") if p.is_file())
    targets = new + [Path(n) for n in RUN_OUTPUTS["dirs"]]
    old = staging / ".earlier"
    moved_old, placed = [], []
    try:
        for rel in targets:
            dst, src = out_dir / rel, staging / rel
            if dst.exists() or dst.is_symlink():
                (old / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(dst, old / rel)
                moved_old.append(rel)
            if src.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
                placed.append(rel)
    except BaseException:
        for src, dst in [*((out_dir / rel, staging / rel) for rel in reversed(placed)),
                         *((old / rel, out_dir / rel) for rel in reversed(moved_old))]:
            try:                                # back as it was, as far as the file system lets us
                os.replace(src, dst)
            except OSError:
                pass
        raise


def _start_design(plant, design_file, progress):
    """Stage 1 of :func:`run`: the design of the paper's servo, of a plant file, or an existing one.

    Returns the design and the phrase the report uses for its origin; :func:`run`
    then (re)writes it to ``out_dir/design.json``, so that the build and the
    report read the very file that sits beside the artefacts.
    """
    import design as _design

    if plant is not None and design_file is not None:
        raise _design.DesignError("give a plant file or a design file, not both")
    if design_file is not None:
        _say(progress, f"[1/6] design: read {design_file} (no new design)")
        d = _design.read_design(design_file)
        if _servo_parameters(d.plant) is None:
            raise _design.DesignError(f"design {str(design_file)!r} {_NOT_A_SERVO}")
        return d, f"the existing design `{design_file}`"
    if plant is not None:
        _say(progress, f"[1/6] design: QLQG/LTR for the plant file {plant} (TFL, LTR, operating points, "
                       f"IRIDF, specs)")
        p, options = _design.load_plant_file(plant)
        if _servo_parameters(p) is None:    # refused before anything in out_dir is replaced
            raise _design.DesignError(f"plant file {str(plant)!r} {_NOT_A_SERVO}")
        return _design.design(p, options), f"the plant file `{plant}`"
    _say(progress, "[1/6] design: QLQG/LTR (TFL, LTR, 7 operating points, IRIDF, specs)")
    return _design.design(), "the paper's servo parameters (section 3)"


def _servo_parameters(plant):
    """The servo parameters of ``plant`` if it is the geared servo the FMUs model, else None.

    A numeric ``[model]`` may record a ``[plant]`` table (all or some parameters) beside
    its matrices; it is the servo only if its matrices are the servo's of those parameters.
    """
    import design as _design
    from design.plant import SERVO_PARAMETERS

    params = plant.parameters
    if params is None or set(params) != set(SERVO_PARAMETERS):
        return None
    try:
        servo = _design.servo_plant(**params)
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


def run(out_dir: str | os.PathLike = Path("build"), *,
        progress: Callable[[str], None] | None = print,
        step_size: float = 1e-3, stop_time: float = 2.0, algorithm: str = "jacobi",
        plant: str | os.PathLike | None = None,
        design_file: str | os.PathLike | None = None,
        skip: tuple[str, ...] | list[str] = ()) -> RunSummary:
    """Design, build, the six experiments, figures and report (``qlqg run``).

    Parameters
    ----------
    out_dir : path-like
        Everything goes here: ``design.json``, the FMUs and SSPs,
        ``experiments/*.csv``, ``figures/*.png``, ``report.md``,
        ``validation_short/`` (:data:`RUN_OUTPUTS`). They are made in a staging
        directory inside ``out_dir`` and replace the earlier ones together at the
        end; a run that fails before its report changes nothing in ``out_dir``.
    plant : path-like, optional
        A plant file (``qlqg design --plant``): design for that servo instead of
        the paper's.
    design_file : path-like, optional
        An existing ``design.json`` to start from (no design stage); give at
        most one of ``plant`` and ``design_file``.
    progress : callable or None
        Receives the progress lines (default: ``print``).
    step_size, stop_time, algorithm
        Co-simulation settings of the experiments (paper: 2 s).
    skip : sequence of str
        Side studies to leave out of section 6 of the report: ``"psi"``, ``"montecarlo"``,
        ``"rho-trade"`` (:data:`cosim.report_method.STUDIES`).

    Returns
    -------
    RunSummary
        ``failed_studies`` lists the side studies that failed (named in the report too).

    Raises
    ------
    design.DesignError, BuildError, cosim.master.CosimError, ...
        If the design, the build, a co-simulation, the figures or the report fail;
        ``out_dir`` is then as before the run (no staging directory left).
    """
    import design as _design

    from .report_method import STUDIES

    bad = [k for k in skip if k not in STUDIES]
    if bad:
        raise ValueError(f"unknown study to skip: {', '.join(map(repr, bad))}; known: {', '.join(STUDIES)}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise BuildError(f"--out {str(out_dir)!r} exists and is not a directory")
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    d, source = _start_design(plant, design_file, progress)     # nothing written yet
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".qlqg-run-", dir=out_dir))
    try:
        summary = _run_staged(d, source, out_dir, staging, t_all, t0, progress=progress, step_size=step_size,
                              stop_time=stop_time, algorithm=algorithm, skip=tuple(skip))
        _commit(staging, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()                     # a failed run into a new folder leaves no folder
    failed = summary.failed_studies
    _say(progress, f"done in {time.perf_counter() - t_all:.1f} s: the outputs are in {out_dir}"
         + (f"; {len(failed)} side stud{'y' if len(failed) == 1 else 'ies'} failed: "
            + "; ".join(f"{name}: {err}" for name, err in failed) + " (see the report's section 6)"
            if failed else ""))
    return summary


def _run_staged(d, source, out_dir, staging, t_all, t0, *, progress, step_size, stop_time, algorithm, skip):
    """Stages 1 (writing) to 6 of :func:`run`, into ``staging``; the summary names the final paths."""
    import design as _design

    from .experiments import run_experiments
    from .figures import make_figures
    from .report import write_report
    from .report_method import STUDIES, method_study

    timings: dict[str, float] = {}

    def at_out(p):
        """The path a staged file will have in ``out_dir``."""
        return out_dir / Path(p).relative_to(staging)

    design_path = _design.write_design(d, staging / "design.json")
    timings["design"] = time.perf_counter() - t0
    _say(progress, f"      designed ({timings['design']:.1f} s): {len(d.operating_points)} operating points, "
                   f"final G: {d.describe_gain()}; {out_dir / 'design.json'} is written with the other "
                   "outputs at the end")
    for x in d.dropped:
        _say(progress, f"      dropped R = {x['R']:g}: {x['reason']}")

    _say(progress, "[2/6] build: Plant.fmu, Controller.fmu, ControllerLQG.fmu, ServoLoop*.ssp")
    t0 = time.perf_counter()
    artefacts = build_all(design_path, staging, progress=progress)
    timings["build"] = time.perf_counter() - t0
    _say(progress, f"      built {len(artefacts)} artefacts for {out_dir} ({timings['build']:.1f} s)")

    _say(progress, f"[3/6] co-simulate: steps of 0.5, 5, 50 deg x (LQG/LTR, QLQG/LTR), {stop_time:g} s, "
                   f"h = {step_size:g} s, {algorithm}")
    t0 = time.perf_counter()
    experiments = run_experiments(staging, stop_time=stop_time, step_size=step_size, algorithm=algorithm,
                                  out_dir=staging / "experiments",
                                  progress=(lambda s: _say(progress, "      " + s)))
    timings["cosim"] = time.perf_counter() - t0

    names = {"psi": "Psi", "montecarlo": "Monte Carlo (short)", "rho-trade": "rho trade"}
    todo = [names.get(k, k) for k in STUDIES if k not in skip]
    _say(progress, "[4/6] check: each co-simulation against the monolithic reference (cosim.reference); "
                   + (f"the method: {', '.join(todo)} (cosim.report_method)" if todo else
                      "the method's side studies all skipped"))
    t0 = time.perf_counter()
    from .reference import gap_to_reference
    reference = {}
    for e in experiments:
        gap = gap_to_reference(d, e.controller, e.time, e.y, float(e.r[-1]), step_deg=e.amplitude_deg,
                               plant_parameters=d.plant.parameters)
        reference[f"{e.label} {e.amplitude_deg:g} deg"] = gap
    timings["reference"] = time.perf_counter() - t0
    _say(progress, f"      max gap {100 * max(reference.values()):.3g} % of the step "
                   f"({timings['reference']:.1f} s)")
    t0 = time.perf_counter()
    method = method_study(d, staging, staging, skip=skip, progress=(lambda s: _say(progress, "      " + s)),
                          full_validation=out_dir / "validation" / "validation.json",
                          design_label=str(out_dir / "design.json"))
    timings["method"] = time.perf_counter() - t0
    from .report_method import failed_studies, skipped_studies

    _say(progress, "[5/6] figures: Fig. 5, 6, 7, 8, 9, 10, 12, 13 and the specs 3-4 bounds")
    t0 = time.perf_counter()
    figures = make_figures(d, experiments, staging / "figures")
    timings["figures"] = time.perf_counter() - t0
    _say(progress, f"      wrote {len(figures)} PNG files for {out_dir / 'figures'} ({timings['figures']:.1f} s)")

    _say(progress, "[6/6] report")
    t0 = time.perf_counter()
    timings["total_before_report"] = time.perf_counter() - t_all
    report = write_report(d, experiments, staging / "report.md", figures=figures, timings=timings,
                          settings={"step_size": step_size, "stop_time": stop_time, "algorithm": algorithm,
                                    "source": source, "plant_fmu": artefacts.get("Plant.fmu")},
                          reference=reference, method=method)
    timings["report"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    _say(progress, f"      wrote {at_out(report)}")
    failed = failed_studies(method)
    for e in experiments:
        if e.csv is not None:
            e.csv = at_out(e.csv)
    return RunSummary(out_dir=out_dir, design_path=at_out(design_path),
                      artefacts={k: at_out(v) for k, v in artefacts.items()},
                      experiments=experiments, figures={k: at_out(v) for k, v in figures.items()},
                      report=at_out(report), reference=reference, timings=timings,
                      failed_studies=failed, skipped_studies=skipped_studies(method))

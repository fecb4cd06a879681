"""``qlqg run``: the whole main job, design to report, with its outputs replaced together.

:func:`run` designs, builds (:func:`qlqg.artefacts.pipeline.build_all`), co-simulates
the paper's six step experiments (:mod:`qlqg.studies.experiments`), checks them
against the monolithic reference, runs the side studies (:mod:`qlqg.studies.method`),
draws the figures and writes the report (:mod:`qlqg.report`), printing one progress
line per stage. Everything is made in a staging directory inside ``--out`` and
moved into place at the end, all outputs or none (:func:`_commit`).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from qlqg.artefacts.pipeline import ARTEFACTS, BuildError, _NOT_A_SERVO, _servo_parameters, build_all

__all__ = ["RUN_OUTPUTS", "RunSummary", "run"]


def _say(progress, text):
    if progress is not None:
        progress(text)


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


def _start_design(plant, design_file, progress, tune=False, best_effort=False):
    """Stage 1 of :func:`run`: the design of the paper's servo, of a plant file, or an existing one.

    Returns the design and the phrase the report uses for its origin; :func:`run`
    then (re)writes it to ``out_dir/design.json``, so that the build and the
    report read the very file that sits beside the artefacts.
    """
    import design as _design

    from qlqg.studies.tune import design_for

    if plant is not None and design_file is not None:
        raise _design.DesignError("give a plant file or a design file, not both")
    if design_file is not None and (tune or best_effort):
        raise _design.DesignError("--tune and --best-effort design anew: give a plant file, not a design file")
    if design_file is not None:
        _say(progress, f"[1/6] design: read {design_file} (no new design)")
        d = _design.read_design(design_file)
        if _servo_parameters(d.plant, d.integral is not None) is None:
            raise _design.DesignError(f"design {str(design_file)!r} {_NOT_A_SERVO}")
        return d, f"the existing design `{design_file}`"
    if plant is not None:
        _say(progress, f"[1/6] design: QLQG/LTR for the plant file {plant} (TFL, LTR, operating points, "
                       f"IRIDF, specs)")
        p, options = _design.load_plant_file(plant)
        if _servo_parameters(p) is None:    # refused before anything in out_dir is replaced
            raise _design.DesignError(f"plant file {str(plant)!r} {_NOT_A_SERVO}")
        return (design_for(p, options, tune=tune, best_effort=best_effort, progress=lambda m: _say(progress, "      " + m)),
                f"the plant file `{plant}`")
    _say(progress, "[1/6] design: QLQG/LTR (TFL, LTR, 7 operating points, IRIDF, specs)")
    return (design_for(_design.servo_plant(), None, tune=tune, best_effort=best_effort,
                       progress=lambda m: _say(progress, "      " + m)), "the paper's servo parameters (section 3)")


def run(out_dir: str | os.PathLike = Path("build"), *,
        progress: Callable[[str], None] | None = print,
        step_size: float | None = None, stop_time: float | None = None, algorithm: str = "jacobi",
        plant: str | os.PathLike | None = None,
        design_file: str | os.PathLike | None = None,
        skip: tuple[str, ...] | list[str] = (), encoder_counts: int | None = None,
        tune: bool = False, best_effort: bool = False) -> RunSummary:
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
        Co-simulation settings of the experiments; ``stop_time`` default: sized to the servo
        (:func:`qlqg.studies.experiments.experiment_horizon`: the paper's 2 s, or 10 / the loop's
        crossover, or 5 settling specs where that is longer); ``step_size`` default: the paper's
        1 ms, or 50 steps within a shorter settling spec
        (:func:`qlqg.studies.experiments.experiment_step`).
    skip : sequence of str
        Side studies to leave out of section 6 of the report: ``"psi"``, ``"montecarlo"``,
        ``"rho-trade"``, and ``"compare"`` (section 7), ``"sampled"`` (section 8)
        (:data:`qlqg.studies.method.STUDIES`).
    encoder_counts : int, optional
        Section 8 also runs with an encoder of this many counts per load revolution (>= 4).
    tune, best_effort : bool
        Tune the design to the plant file's time-domain specs (as ``[design] tune = true``,
        :func:`qlqg.studies.tune.design_for`); specs that cannot be met stop the run before
        anything is written, unless ``best_effort``.

    Returns
    -------
    RunSummary
        ``failed_studies`` lists the side studies that failed (named in the report too).

    Raises
    ------
    design.DesignError, BuildError, qlqg.cosim.master.CosimError, ...
        If the design, the build, a co-simulation, the figures or the report fail;
        ``out_dir`` is then as before the run (no staging directory left).
    """
    import design as _design

    from qlqg.studies.method import STUDIES

    if encoder_counts is not None:
        from qlqg.studies.sampled import check_encoder_counts
        encoder_counts = check_encoder_counts(encoder_counts)      # refused before anything runs
    bad = [k for k in skip if k not in STUDIES]
    if bad:
        raise ValueError(f"unknown study to skip: {', '.join(map(repr, bad))}; known: {', '.join(STUDIES)}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise BuildError(f"--out {str(out_dir)!r} exists and is not a directory")
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    d, source = _start_design(plant, design_file, progress, tune, best_effort)     # nothing written yet
    if d.nonlinearity is None:              # refused before anything in out_dir is replaced
        from qlqg.artefacts.pipeline import NO_IRIDF
        raise _design.DesignError(f"the design {NO_IRIDF}")
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".qlqg-run-", dir=out_dir))
    try:
        summary = _run_staged(d, source, out_dir, staging, t_all, t0, progress=progress, step_size=step_size,
                              stop_time=stop_time, algorithm=algorithm, skip=tuple(skip),
                              encoder_counts=encoder_counts)
        _commit(staging, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()                     # a failed run into a new folder leaves no folder
    failed = summary.failed_studies
    _say(progress, f"done in {time.perf_counter() - t_all:.1f} s: the outputs are in {out_dir}"
         + (f"; {len(failed)} side stud{'y' if len(failed) == 1 else 'ies'} failed: "
            + "; ".join(f"{name}: {err}" for name, err in failed) + " (see the report)"
            if failed else ""))
    return summary


def _compare(d, staging, progress):
    """Section 7: the design with and without integral action and the PID baseline, compared.

    Returns ``(data, figures)`` (:func:`qlqg.studies.comparison.comparison_study`,
    :func:`qlqg.report.comparison.comparison_figures`); the counterpart design (with integral action
    for a design without, and the other way round) is made here with the design's own options.
    """
    import design as _design

    from qlqg.artefacts.pid_build import PID_FMU, fmu_tuning
    from qlqg.report.comparison import comparison_figures
    from qlqg.studies.comparison import comparison_study
    from qlqg.studies.limit_cycle import limit_cycle_study

    if d.integral is None:
        base = d.plant
    else:
        from design.integral import base_plant
        base = base_plant(d.plant)
    other = dict(d.options.to_dict(), integral=d.integral is None, rho=None, specs=d.integral is not None)
    left_out = {}
    try:            # the method may refuse the counterpart on this servo: it is then left out, said once
        counterpart = _design.design(base, _design.DesignOptions.from_dict(other))
        if counterpart.nonlinearity is None:
            from qlqg.artefacts.pipeline import NO_IRIDF
            raise _design.DesignError(f"it {NO_IRIDF}")
    except _design.DesignError as exc:
        counterpart = None
        why = f"the {'integral' if d.integral is None else 'plain'} design is refused for this servo: {exc}"
        for key in (("qlqg_integral",) if d.integral is None else ("lqg", "qlqg")):
            left_out[key] = why
        _say(progress, f"      compare: {why}")
    plain, integral = (d, counterpart) if d.integral is None else (counterpart, d)
    tuning = fmu_tuning(staging / PID_FMU) if (staging / PID_FMU).is_file() else None   # the built one's own
    if tuning is None:
        from qlqg.artefacts.pipeline import pid_left_out
        left_out["pid"] = f"no PID baseline was built: {pid_left_out(d)}"
    _say(progress, f"      compare: {'with' if d.integral is None else 'without'} integral action designed"
                   + (f", PID baseline tuned to {tuning.crossover_rad_s:.4g} rad/s (as ControllerPID.fmu; "
                      + (tuning.fallback if tuning.fallback else "the QLQG/LTR loop's crossover") + ")"
                      if tuning is not None else ", the PID baseline left out"))
    data = comparison_study(plain, integral, tuning, progress=lambda m: _say(progress, "      " + m),
                            left_out=left_out)
    data["pid"] = None if tuning is None else tuning.to_dict()
    data["limit_cycle"] = limit_cycle_study(plain, integral, tuning)
    figures = comparison_figures(data, staging / "figures")
    return data, figures


def _null_nan(v):
    """NaN (a settling time of a step that does not settle) as JSON null, in dicts and lists."""
    if isinstance(v, float) and v != v:
        return None
    if isinstance(v, dict):
        return {k: _null_nan(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_null_nan(x) for x in v]
    return v


def _sampled(d, staging, encoder_counts, progress):
    """Section 8: the exported sampled C in closed loop (:func:`qlqg.studies.sampled.sampled_study`).

    Returns ``(data, figure)``; the data also goes to ``experiments/sampled_analysis.json``.
    """
    import json

    from design.io import atomic_path
    from qlqg.report.sampled import sampled_figure
    from qlqg.report.sampled_claims import Section2Claims
    from qlqg.studies.sampled import sampled_study

    data = sampled_study(d.to_dict(), staging, judge=Section2Claims.of_design(d), encoder_counts=encoder_counts,
                         progress=lambda m: _say(progress, "      " + m))
    path = staging / "experiments" / "sampled_analysis.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".json") as tmp:
        tmp.write_text(json.dumps(_null_nan(data), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return data, sampled_figure(data, staging / "figures")


def _run_staged(d, source, out_dir, staging, t_all, t0, *, progress, step_size, stop_time, algorithm, skip,
                encoder_counts=None):
    """Stages 1 (writing) to 6 of :func:`run`, into ``staging``; the summary names the final paths."""
    from qlqg.studies.method import failed_studies, skipped_studies

    timings: dict[str, float] = {}

    def at_out(p):
        """The path a staged file will have in ``out_dir``."""
        return out_dir / Path(p).relative_to(staging)

    design_path = _write_design(d, staging, out_dir, t0, timings, progress)
    artefacts = _build_stage(design_path, staging, out_dir, timings, progress)
    if stop_time is None:                       # the horizon sized to the servo, and why
        from qlqg.studies.experiments import experiment_horizon
        stop_time, horizon = experiment_horizon(d)
    else:
        horizon = "as asked"
    if step_size is None:                       # the communication step: 1 ms, or sized to a settling spec
        from qlqg.studies.experiments import experiment_step
        step_size, step_why = experiment_step(d)
        if step_why != "the paper's":
            _say(progress, f"      communication step h = {step_size:g} s ({step_why})")
    experiments, fmus = _cosim_stage(d, staging, timings, progress, step_size=step_size, stop_time=stop_time,
                                     algorithm=algorithm, horizon=horizon)
    specs = _spec_stage(d, staging, timings, progress, step_size=step_size, stop_time=stop_time, algorithm=algorithm)
    reference, method = _check_stage(d, experiments, staging, out_dir, skip, timings, progress)
    t0 = time.perf_counter()
    comparison, comparison_figures = _side_study("compare", skip, method, progress, (None, {}),
                                                 lambda: _compare(d, staging, progress))
    timings["comparison"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sampled, sampled_figure = _side_study("sampled", skip, method, progress, (None, None),
                                          lambda: _sampled(d, staging, encoder_counts, progress))
    timings["sampled"] = time.perf_counter() - t0
    if sampled_figure is not None:
        _say(progress, f"      sampled: {len(sampled['cases'])} cases, {at_out(staging / 'experiments')}"
                       f"/sampled_analysis.json ({timings['sampled']:.1f} s)")
    figures = _figures_stage(d, experiments, staging, out_dir, timings, progress,
                             comparison_figures, sampled_figure)
    search = None
    if d.tuning is not None:
        from qlqg.report.specs import SEARCH_FIGURE, search_figure
        search = search_figure(d.tuning, staging / "figures" / SEARCH_FIGURE, d.tuning["specs"])

    _say(progress, "[6/6] report")
    from qlqg.report.markdown import write_report

    t0 = time.perf_counter()
    timings["total_before_report"] = time.perf_counter() - t_all
    report = write_report(d, experiments, staging / "report.md", figures=figures, timings=timings,
                          settings={"step_size": step_size, "stop_time": stop_time, "horizon": horizon,
                                    "algorithm": algorithm,
                                    "source": source, "plant_fmu": artefacts.get("Plant.fmu"), "fmus": fmus},
                          reference=reference, method=method, comparison=comparison,
                          comparison_figures=comparison_figures, sampled=sampled, sampled_figure=sampled_figure,
                          specs=specs, specs_figure=search)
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


def _write_design(d, staging, out_dir, t0, timings, progress):
    """Stage 1's end: ``design.json`` into the staging directory, and what the design found."""
    import design as _design

    design_path = _design.write_design(d, staging / "design.json")
    timings["design"] = time.perf_counter() - t0
    _say(progress, f"      designed ({timings['design']:.1f} s): {len(d.operating_points)} operating points, "
                   f"final G: {d.describe_gain()}; {out_dir / 'design.json'} is written with the other "
                   "outputs at the end")
    for x in d.dropped:
        _say(progress, f"      dropped R = {x['R']:g}: {x['reason']}")
    if d.lqg_ltr.note:
        _say(progress, f"      LQG/LTR baseline: {d.lqg_ltr.note}")
    if d.stability.get("gain_note"):
        _say(progress, f"      QLQG/LTR final G: {d.stability['gain_note']}")
    return design_path


def _build_stage(design_path, staging, out_dir, timings, progress):
    _say(progress, "[2/6] build: Plant.fmu, Controller.fmu, ControllerLQG.fmu, ControllerPID.fmu, ServoLoop*.ssp")
    t0 = time.perf_counter()
    artefacts = build_all(design_path, staging, progress=progress)
    timings["build"] = time.perf_counter() - t0
    _say(progress, f"      built {len(artefacts)} artefacts for {out_dir} ({timings['build']:.1f} s)")
    return artefacts


def _cosim_stage(d, staging, timings, progress, *, step_size, stop_time, algorithm, horizon):
    """The paper's step experiments, co-simulated with the built FMUs: ``(experiments, kind of FMUs)``."""
    from qlqg.studies.experiments import experiment_fmus, run_experiments

    kinds = "LQG/LTR + integral, QLQG/LTR + integral" if d.integral is not None else "LQG/LTR, QLQG/LTR"
    folder, fmus = experiment_fmus(staging)
    _say(progress, f"[3/6] co-simulate: steps of 0.5, 5, 50 deg x ({kinds}), {stop_time:g} s ({horizon}), "
                   f"h = {step_size:g} s, {algorithm}, {fmus} FMUs")
    t0 = time.perf_counter()
    experiments = run_experiments(folder, stop_time=stop_time, step_size=step_size, algorithm=algorithm,
                                  out_dir=staging / "experiments",
                                  progress=(lambda s: _say(progress, "      " + s)), integral=d.integral is not None)
    timings["cosim"] = time.perf_counter() - t0
    return experiments, fmus


def _spec_stage(d, staging, timings, progress, *, step_size, stop_time, algorithm):
    """The user's time-domain specs judged on the built loops (section 9), or None without them; the
    table also as ``experiments/step_specs.csv``."""
    if d.options.step_specs is None:
        return None
    from qlqg.report.specs import summary_line
    from qlqg.studies.spec_study import SPEC_CSV, spec_study, write_spec_csv

    t0 = time.perf_counter()
    data = spec_study(staging, d, stop_time=stop_time, step_size=step_size, algorithm=algorithm)
    write_spec_csv(data, staging / "experiments" / SPEC_CSV)
    timings["specs"] = time.perf_counter() - t0
    line = summary_line(data, d.tuning)
    _say(progress, f"      {line.replace('**', '')} ({len(data['controllers'])} controllers x "
                   f"{len(d.options.step_specs.amplitudes_deg)} steps, {timings['specs']:.1f} s)")
    return data


def _check_stage(d, experiments, staging, out_dir, skip, timings, progress):
    """Each co-simulation against the monolithic reference, and the method's side studies:
    ``(reference gaps, method data)``."""
    from qlqg.cosim.reference import gap_to_reference
    from qlqg.report.validation_figures import make_validation_figures
    from qlqg.studies.method import STUDIES, method_study

    names = {"psi": "Psi", "montecarlo": "Monte Carlo (short)", "rho-trade": "rho trade"}
    todo = [names.get(k, k) for k in STUDIES if k not in skip]
    _say(progress, "[4/6] check: each co-simulation against the monolithic reference (qlqg.cosim.reference); "
                   + (f"the method: {', '.join(todo)} (qlqg.studies.method)" if todo else
                      "the method's side studies all skipped"))
    t0 = time.perf_counter()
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
                          design_label=str(out_dir / "design.json"), figures=make_validation_figures)
    timings["method"] = time.perf_counter() - t0
    return reference, method


def _side_study(name, skip, method, progress, empty, study):
    """Section 7's or 8's study (``study()`` -> ``(data, figures)``), recorded in ``method["studies"]``
    beside the method's: ``empty`` when skipped or unavailable, ``{"error"}`` data when it failed
    (a side study never sinks the run)."""
    from qlqg.studies.method import STUDY_TITLES

    data, figures = empty
    if name in skip:
        _say(progress, f"      {name}: skipped (--skip {name})")
    elif "unavailable" not in method:
        try:
            data, figures = study()
            method["studies"][name] = {"status": "done", "error": None}
        except Exception as exc:   # noqa: BLE001 - a side study never sinks the run
            from qlqg.studies.validation import _error_text
            data = {"error": _error_text(exc)}
            method["studies"][name] = {"status": "failed", "error": data["error"]}
            _say(progress, f"      {name}: FAILED: {data['error']}")
        method["studies"][name]["title"] = STUDY_TITLES[name]
    return data, figures


def _figures_stage(d, experiments, staging, out_dir, timings, progress, comparison_figures, sampled_figure):
    """The paper's figures; the count said includes the side studies' (written with them)."""
    from qlqg.report.figures import make_figures

    _say(progress, "[5/6] figures: Fig. 5, 6, 7, 8, 9, 10, 12, 13, the specs 3-4 bounds"
                   + (" (and section 7's four, written with it)" if comparison_figures else ""))
    t0 = time.perf_counter()
    figures = make_figures(d, experiments, staging / "figures")
    timings["figures"] = time.perf_counter() - t0
    n_png = len(figures) + len(comparison_figures) + (sampled_figure is not None)
    _say(progress, f"      wrote {n_png} PNG files for {out_dir / 'figures'} "
                   f"({timings['figures']:.1f} s)")
    return figures

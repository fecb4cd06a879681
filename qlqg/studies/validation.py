"""``qlqg validate``: the statistical linearization against Monte Carlo co-simulation, on Dask.

For each compensator (QLQG/LTR with its final constant ``G`` and IRIDF
function, LQG/LTR) and each operating point ``R`` of the design (Table 1):

* the *prediction*: the statistically linearized loop of that compensator
  (:func:`design.prediction.predict_loop`, the design library's Eq. (35));
* the *simulation*: seeded runs of the built FMUs (the real stick-slip plant)
  driven by white noise of intensity ``R`` (:mod:`qlqg.studies.montecarlo`), each a
  Dask task, with batch-means 95 % confidence intervals pooled over seeds.

Runs are appended to ``runs.jsonl`` in the output directory as they finish
(one JSON line per run, keyed by a hash of everything that defines it), so an
interrupted validation resumes where it stopped. The result is
``validation.json`` (shape documented in :func:`write_validation`) with the
Psi table of :func:`design.psi.psi_study` (:func:`psi_table`: at the
design's own rho, plus the rho values of the slope, each row marked where it
goes beyond the design's rho or operating points), and two figures
(drawn by the caller's ``figures``, e.g. :mod:`qlqg.report.validation_figures`). A failing Psi table does not cost the Monte
Carlo results: they are written, the failure is recorded in
``validation.json`` (``psi_study``), and :class:`PsiTableError` says why.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qlqg.studies import montecarlo as mc
from qlqg.studies.validation_runs import (RunStore, ValidationError, _check_fmus_match,  # noqa: F401
                                          _execute, _key, _task)
from qlqg.studies.psi_table import (PSI_KEYS, _error_text, among, design_R, psi_rhos,  # noqa: F401 - named here too
                               psi_table)

_LOG = logging.getLogger(__name__)   # qlqg validate --verbose shows its DEBUG lines

__all__ = ["DEFAULTS", "SHORT", "ValidationError", "PsiTableError", "ValidationSummary", "make_specs",
           "run_validation", "RunStore", "short_R", "psi_rhos", "psi_table", "design_R", "among"]

#: Settings of ``qlqg validate``: 4 seeds x 40 s after a 2 s warm-up, batches of 2 s
#: (x2^2 decorrelates in ~0.05 s, the slowest loop mode decays in < 0.6 s).
DEFAULTS = {"seeds": 4, "duration": 40.0, "warmup": 2.0, "step_size": 1e-3, "batches": 20}
#: The short version inside ``qlqg run`` (a few seconds, in-process), at the operating
#: points :func:`short_R` picks from the design.
SHORT = {"seeds": 2, "duration": 1.0, "warmup": 0.5, "step_size": 1e-3, "batches": 4}

_CONTROLLERS = ("qlqg", "lqg")


class PsiTableError(ValidationError):
    """The Psi table failed after the Monte Carlo runs; their results were written
    (``summary``), with the failure recorded in ``validation.json`` (``psi_study``)."""


# ------------------------------------------------------------------ the design's own points
def short_R(d):
    """The operating points of the short Monte Carlo in ``qlqg run``: the design's largest, middle
    and smallest R (1e-1, 1e-4, 1e-7 for the paper's Table 1), never an R the design has not."""
    return d.span_R()                           # one or two points for a design with fewer


# ------------------------------------------------------------------ predictions, specs
def _compensator(d, controller):
    if controller == "qlqg":
        return d.G, ("table", *[np.asarray(a).tolist() for a in d.nonlinearity[0]])
    return d.lqg_ltr.G, ("linear", float(d.lqg_ltr.linear_gain))


#: What the report and the console call each compensator.
LABELS = {"qlqg": "QLQG/LTR", "lqg": "LQG/LTR"}

#: The predicted quantities of a point (None where the loop has no stationary prediction).
PREDICTED = ("sigma_x2", "sigma_z2", "describing_gain", "describing_gain_compensator")


def predictions(d, R, controllers=_CONTROLLERS, step_size=None, left_out=None):
    """Quasi-linear predictions ``{(controller, R): dict}`` of the shipped compensators.

    With ``W = V = 0`` whatever the design's options: the co-simulated loop is driven
    by the command only (no process or measurement noise), and so is the prediction.
    Each prediction depends on its own ``R`` alone (:func:`design.prediction.predict_loop`).
    A row has ``"status"``: ``"ok"``, or ``"stuck"`` where the statistically linearized load
    sticks (no fixed point with a moving load): then its predicted values are None, ``"reason"``
    says why, and ``"hist_scale"`` (the x2 histogram's unit) is the design's own sigma_x2 there.

    With a list ``left_out``, such a point is appended to it as ``{"controller", "R", "reason"}``
    and left out of the result instead (``qlqg run``'s short study validates what it can).

    Raises
    ------
    ValidationError
        Where a compensator's loop has no stationary prediction for another reason (unstable
        where a fixed point would be, no fixed point, or unstable as the co-simulation samples it
        with ``step_size``): naming the compensator, the R and what to change (``--controllers``,
        ``--R``, ``--step-size``), before any run; unless ``left_out`` is given.
    """
    from design import DesignError
    from design.prediction import NoStationaryPrediction, compensator_gain_function, predict_loop

    out, failed = {}, {}
    for c in controllers:
        G, _ = _compensator(d, c)
        gain = compensator_gain_function(d, c)
        for r in R:
            try:
                p = predict_loop(d.plant, G, d.H, r, gain, W=0.0, V=0.0, loop=LABELS[c])
            except NoStationaryPrediction as exc:
                if exc.reason != "stuck":
                    failed.setdefault(c, []).append(exc)
                    continue
                out[(c, float(r))] = {**{k: None for k in PREDICTED}, "status": "stuck", "reason": str(exc),
                                      "hist_scale": _fallback_scale(d, G, r)}
                continue
            try:
                row = _predicted(d, p, G, r, step_size)
            except DesignError as exc:      # the loop as the co-simulation samples it (Jacobi, step h)
                failed.setdefault(c, []).append(NoStationaryPrediction(
                    f"no stationary prediction of the {LABELS[c]} loop co-simulated with h = {step_size:g} s at "
                    f"R = {r:g}: {exc}", "sampled", r, LABELS[c]))
                continue
            out[(c, float(r))] = {**row, "status": "ok", "hist_scale": p.sigma_x2}
    if failed and left_out is None:
        raise ValidationError(_unpredictable_text(failed, controllers, R))
    for c, excs in failed.items():
        left_out += [{"controller": c, "R": e.R, "reason": str(e)} for e in excs]
    return out


def _predicted(d, p, G, r, step_size):
    """The predicted values of one point; with ``step_size``, also those of the sampled loop."""
    from design.prediction import sampled_loop_covariance

    row = {"sigma_x2": p.sigma_x2, "sigma_z2": p.sigma_z2, "describing_gain": p.describing_gain,
           "describing_gain_compensator": p.describing_gain_compensator}
    if step_size is not None:
        P = sampled_loop_covariance(d.plant, p.gains_plant, p.gains_compensator, G, d.H, r, step_size)
        rows, n = d.plant.input_rows(), d.plant.n
        row["sigma_x2_sampled"] = float(np.sqrt(rows[0] @ P[:n, :n] @ rows[0]))
        row["sigma_z2_sampled"] = float(np.sqrt(rows[0] @ P[n:, n:] @ rows[0]))
    return row


def _fallback_scale(d, G, r):
    """The x2 histogram's unit where there is no prediction: sigma_x2 of the design's own operating
    point at ``r`` (Eq. (35) with that point's G), else of the loop at unit describing gains, else 1."""
    from design import DesignError, stationary_statistics

    for op in d.operating_points:
        if among(op.R, [r]):
            return float(op.statistics.sigma_plant_inputs[0])
    try:
        return float(stationary_statistics(d.plant, 1.0, 1.0, G, d.H, r).sigma_plant_inputs[0]) or 1.0
    except DesignError:
        return 1.0


def _unpredictable_text(failed, controllers, R):
    """One line: the first compensator's first R without a stationary prediction, why, and what to
    change: the other compensator alone where this one fails at every R, else those R left out."""
    c, excs = next(iter(failed.items()))
    bad = [e.R for e in excs]
    if excs[0].reason == "sampled":
        advice = "choose a smaller --step-size: the co-simulation's coupling at this step is unstable"
    elif len(bad) == len(R):
        others = [o for o in controllers if o not in failed] or [o for o in _CONTROLLERS if o not in failed]
        advice = (f"the {LABELS[c]} compensator has no stationary prediction at any R of this validation: "
                  + (f"validate the {LABELS[others[0]]} compensator alone with `--controllers {others[0]}`"
                     if others else "neither compensator can be validated on this design"))
    else:
        keep = [r for r in R if not among(r, bad)]
        advice = (f"leave R = {', '.join(f'{r:g}' for r in bad)} out (`--R {','.join(f'{r:g}' for r in keep)}`)")
    return f"{excs[0]}; {advice}"


def plant_parameters(d):
    """The design's servo parameters, set on the plant FMU of every run.

    The simulation must run the plant the prediction is for, whatever start
    values the plant FMU was built with.

    Raises
    ------
    ValidationError
        For a plant given by matrices (the plant FMU models the servo of section 3 only).
    """
    from plant_fmu.model import SERVO_DEFAULTS

    params = d.plant.parameters
    if not params or not set(SERVO_DEFAULTS) <= set(params):
        raise ValidationError("the design's plant is not a servo given by its parameters "
                              f"({', '.join(SERVO_DEFAULTS)}): Plant.fmu cannot run it")
    return {k: float(params[k]) for k in SERVO_DEFAULTS}


def make_specs(d, preds, *, controllers=_CONTROLLERS, R=None, seeds=4, duration=40.0, warmup=2.0,
               step_size=1e-3, batches=20):
    """The runs of a validation: controllers x R x seeds (:class:`qlqg.studies.montecarlo.RunSpec`)."""
    R = tuple(op.R for op in d.operating_points) if R is None else tuple(R)
    plant = plant_parameters(d)
    specs = []
    for c in controllers:
        _, phi = _compensator(d, c)
        for r in R:
            if (c, float(r)) not in preds:          # left out: no stationary prediction there
                continue
            for s in range(seeds):
                specs.append(mc.RunSpec(controller=c, R=float(r), seed=s, duration=float(duration),
                                        warmup=float(warmup), step_size=float(step_size), batches=int(batches),
                                        sigma_ref=float(preds[(c, float(r))]["hist_scale"]), phi=phi,
                                        plant=dict(plant)))
    return specs


@dataclass
class ValidationSummary:
    """What :func:`run_validation` did."""

    out_dir: Path
    json_path: Path
    figures: dict
    data: dict
    n_runs: int
    n_skipped: int
    n_failed: int
    wall_time_s: float
    engine: str


def _what_to_validate(d, design_path, controllers, R, step_size, leave_out):
    """``(R, predictions, left_out)`` of a validation of ``d``, or the one-line reason it does not apply.

    Raises
    ------
    ValidationError
        For an integral design (its Eq. (35) has no counterpart through the FMU's input r), a design
        without the QLQG/LTR compensator asked for, a plant that Plant.fmu cannot run, an R that the
        design dropped, or a loop without a stationary prediction (:func:`predictions`).
    """
    if d.integral is not None:
        from design.integral import MONTE_CARLO_NOT_APPLICABLE
        raise ValidationError(f"--design {str(design_path)!r} is an integral design ([design] integral = true): "
                              f"the Monte Carlo validation is {MONTE_CARLO_NOT_APPLICABLE}")
    if d.nonlinearity is None and "qlqg" in controllers:
        raise ValidationError("the design has no IRIDF table (one operating point): no QLQG/LTR compensator")
    plant_parameters(d)                     # can Plant.fmu run this plant?
    R = tuple(float(op.R) for op in d.operating_points) if R is None else tuple(float(r) for r in R)
    for x in d.dropped:              # the design found no (admissible) fixed point there
        if among(x["R"], R):
            raise ValidationError(f"R = {x['R']:g} was dropped by the design ({x['reason']}); there is no "
                                  "quasi-linear prediction to validate: leave it out of --R")
    left_out = [] if leave_out else None
    return R, predictions(d, R, controllers, step_size=step_size, left_out=left_out), left_out


def _judged(sim, pred):
    """``(rel_error, within_ci)`` of one quantity: None where there is nothing to judge (no
    prediction, a prediction of 0 as for T_c = 0, or no finite simulated value)."""
    import math

    m, (lo, hi) = sim["mean"], sim["ci95"]
    if pred is None or m is None or not math.isfinite(m):
        return None, None
    within = bool(lo is not None and hi is not None and lo <= pred <= hi)
    return (m / pred - 1.0 if pred != 0 else None), within


def _stats_of(points_runs, preds, specs_by_point):
    points = []
    for (c, r), runs in points_runs.items():
        pred = preds[(c, r)]
        sim = _finite(mc.summarize(runs))
        pt = {"controller": c, "R": r, "predicted": {k: v for k, v in pred.items()
                                                     if k not in ("status", "reason", "hist_scale")},
              "prediction": pred["status"], "prediction_reason": pred.get("reason"),
              "simulated": {k: sim[k] for k in PREDICTED},
              "zero_fraction": sim["zero_fraction"], "batches": sim["batches"],
              "seeds": sorted(s.seed for s in specs_by_point[(c, r)]),
              "simulated_time_s": float(sum(run["simulated_time_s"] for run in runs)),
              "hist": {"edges_over_sigma_pred": mc.HIST_EDGES.tolist(), "scale_sigma_x2": pred["hist_scale"],
                       "scale": "the predicted sigma_x2" if pred["status"] == "ok" else
                       "the design's own sigma_x2 at this R (no stationary prediction of this loop)",
                       "counts_nonzero": sim["hist"], "zero_fraction": sim["zero_fraction"]}}
        judged = {k: _judged(pt["simulated"][k], pt["predicted"][k]) for k in PREDICTED}
        pt["rel_error"] = {k: v[0] for k, v in judged.items()}
        pt["within_ci"] = {k: v[1] for k, v in judged.items()}
        points.append(pt)
    points.sort(key=lambda p: (_CONTROLLERS.index(p["controller"]), -p["R"]))
    return points


def _finite(v):
    """``v`` with every NaN or infinity (a ratio over a zero mean, :func:`qlqg.studies.montecarlo.ratio_ci`)
    as None: the form of "no value" in validation.json, and so in the data beside it."""
    import math

    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def run_validation(design_path="build/design.json", build_dir="build", out_dir="build/validation", *,
                   controllers=_CONTROLLERS, R=None, seeds=DEFAULTS["seeds"], duration=DEFAULTS["duration"],
                   warmup=DEFAULTS["warmup"], step_size=DEFAULTS["step_size"], batches=DEFAULTS["batches"],
                   scheduler=None, workers=None, client=None, serial=False, psi=True, psi_R=None, figures=None,
                   progress=None, log=None, connect_timeout=30.0, design_label=None, leave_out=False):
    """Run the validation (resumable) and write ``validation.json`` and its figures.

    Parameters
    ----------
    design_path : path-like
        ``design.json`` the FMUs were built from.
    build_dir : path-like
        ``qlqg build`` output (``Plant.fmu``, ``Controller.fmu``, ``ControllerLQG.fmu``).
    out_dir : path-like
        Gets ``runs.jsonl`` (resumable record of the runs), ``validation.json`` and
        ``validation_sigma.png``, ``validation_hist.png``.
    controllers : sequence of {"qlqg", "lqg"}
    R : sequence of float, optional
        Command intensities; default the design's operating points (Table 1). A point
        whose R is not among them is marked ``"extrapolated": ["R"]`` in ``validation.json``.
    seeds, duration, warmup, step_size, batches
        Per point: ``seeds`` runs of ``warmup + duration`` seconds, step ``h``,
        ``batches`` batches of the measured time each (see :data:`DEFAULTS`).
    scheduler, workers, client, connect_timeout
        Dask engine as in :func:`qlqg.studies.sweep.sweep.run_sweep` (default: a LocalCluster).
    serial : bool
        Run in this process instead (no Dask; the short version of ``qlqg run``).
    psi : bool
        Add the Psi table (:func:`psi_table`: the design's rho and the rho values of its
        slope) to ``validation.json``; its outcome is ``psi_study`` there (``"status"``:
        ``"done"``, ``"failed"`` with the ``"error"``, or ``"skipped"``).
    psi_R : sequence of float, optional
        Operating points of the Psi table (default: ``R``).
    design_label : str, optional
        The design's name recorded in ``validation.json`` (default: ``design_path``).
    leave_out : bool
        Leave a point whose loop has no stationary prediction (unstable, no fixed point) out, recorded
        in ``validation.json``'s ``left_out`` with the reason, instead of refusing the validation
        (``qlqg run``'s short study); a point where the linearized load sticks is always run and
        shown without a prediction.
    figures : callable, optional
        ``figures(data, out_dir) -> {name: path}`` draws the figures of ``validation.json``'s data
        (``qlqg validate`` passes :func:`qlqg.report.validation_figures.make_validation_figures`: the
        study knows no drawing); none without. Its ``points`` are those with a prediction;
        ``not_drawn`` lists the others ``{"controller", "R", "reason"}``.
    progress : file-like or None or False
        Progress bar stream (default ``sys.stderr``; False: none).
    log : callable, optional
        One-line messages.

    Returns
    -------
    ValidationSummary

    Raises
    ------
    ValidationError, ValueError
        Bad inputs, FMUs not built from the design, or failed runs (after
        everything else was written: ``summary`` holds it).
    PsiTableError
        The Psi table failed (after the Monte Carlo results were written, ``summary``).
    """
    t_start = time.perf_counter()
    say = log or (lambda m: None)
    controllers = _checked_options(seeds, batches, controllers, client, scheduler, workers)
    design_path, out_dir = Path(design_path), Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValidationError(f"--out {str(out_dir)!r} exists and is not a directory")
    _LOG.debug("design %s, build %s, out %s; controllers %s", design_path, build_dir, out_dir,
               ", ".join(controllers))
    d = _read_design(design_path)
    # before the FMUs and any run: does the study apply, and is there a prediction to check?
    R, preds, left_out = _what_to_validate(d, design_path, controllers, R, step_size, leave_out)
    for x in left_out or []:
        say(f"validate: {LABELS[x['controller']]} at R = {x['R']:g} left out: {x['reason']}")
    bundle = _load_fmus(d, build_dir, controllers)
    specs = make_specs(d, preds, controllers=controllers, R=R, seeds=seeds, duration=duration,
                       warmup=warmup, step_size=step_size, batches=batches)
    store = RunStore(out_dir / "runs.jsonl")
    try:
        n_skipped, engine = _run_missing(specs, bundle, store, say, serial=serial, client=client,
                                         scheduler=scheduler, workers=workers,
                                         connect_timeout=connect_timeout, progress=progress)
    finally:
        store.close()
    complete, failed, specs_by_point = _collected(specs, store, bundle)
    points = _stats_of(complete, preds, specs_by_point)
    settings = {"seeds": seeds, "duration_s": duration, "warmup_s": warmup, "step_size_s": step_size,
                "batches_per_run": batches}
    data = _validation_data(d, design_path, design_label, bundle, settings, engine, points, failed, left_out)
    if psi:
        _add_psi_table(data, d, R if psi_R is None else tuple(psi_R), say)
    json_path = write_validation(data, out_dir / "validation.json")
    figs = _draw(figures, data, points, out_dir)
    summary = ValidationSummary(out_dir, json_path, figs, data, len(specs), n_skipped, len(failed),
                                time.perf_counter() - t_start, engine)
    _raise_failures(d, data, failed, len(specs), json_path, summary)
    return summary


def _checked_options(seeds, batches, controllers, client, scheduler, workers):
    """The controllers as a tuple, after refusing bad counts and engines (ValueError)."""
    for name, v in (("seeds", seeds), ("batches", batches)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    controllers = tuple(controllers)
    bad = [c for c in controllers if c not in _CONTROLLERS]
    if bad or not controllers:
        raise ValueError(f"controllers must be among {_CONTROLLERS}, got {list(controllers)}")
    if client is not None and (scheduler is not None or workers is not None):
        raise ValueError("give either client, or scheduler/workers, not both")
    return controllers


def _read_design(design_path):
    import design as _design

    try:
        d = _design.read_design(design_path)
    except _design.DesignError as exc:
        raise ValidationError(str(exc)) from exc
    _LOG.debug("design read: %d operating points, R = %s", len(d.operating_points),
               ", ".join(f"{op.R:g}" for op in d.operating_points))
    return d


def _load_fmus(d, build_dir, controllers):
    """The built FMUs (a sweep bundle), checked to be built from ``d``."""
    from qlqg.studies.sweep import sweep

    try:
        bundle = sweep.load_fmus(build_dir, controllers)
    except sweep.SweepError as exc:
        raise ValidationError(str(exc)) from exc
    _LOG.debug("FMUs of %s: %s", build_dir, ", ".join(f"{k} (sha256 {v[:12]})" for k, v in sorted(bundle.sha256.items())))
    _check_fmus_match(d, bundle)
    return bundle


def _run_missing(specs, bundle, store, say, *, serial, client, scheduler, workers, connect_timeout, progress):
    """Run the specs not yet (or not successfully) in ``store``; returns ``(n_skipped, engine)``."""
    from qlqg.studies.sweep import sweep

    engine = ""
    todo = [s for s in specs if _key(s, bundle) not in store.done or "error" in store.done[_key(s, bundle)]]
    n_skipped = len(specs) - len(todo)
    say(f"validate: {len(specs)} runs, {n_skipped} already in {store.path}, {len(todo)} to run")
    if todo and serial:
        engine = "in-process (serial)"
        for s in todo:
            for rec in _task([s.as_dict()], bundle):
                store.write(rec)
    elif todo and client is not None:
        engine = "given Dask client"
        _execute(client, bundle, todo, store, progress)
    elif todo:
        try:
            with sweep.dask_client(scheduler, workers, connect_timeout) as (c, engine):
                say(f"validate: engine {engine}")
                _execute(c, bundle, todo, store, progress)
        except sweep.SweepError as exc:     # no scheduler, no worker: the runs so far are kept
            raise ValidationError(str(exc)) from None
    return n_skipped, engine


def _collected(specs, store, bundle):
    """``(complete, failed, specs_by_point)``: the results of points whose runs all succeeded,
    the failed runs ``(spec, error)``, and each point's specs."""
    by_point, failed = {}, []
    specs_by_point = {}
    for s in specs:
        rec = store.done.get(_key(s, bundle))
        specs_by_point.setdefault((s.controller, s.R), []).append(s)
        if rec is None or "error" in rec:
            failed.append((s, None if rec is None else rec["error"]))
            continue
        by_point.setdefault((s.controller, s.R), []).append(rec["result"])
    complete = {k: v for k, v in by_point.items() if len(v) == len(specs_by_point[k])}
    return complete, failed, specs_by_point


def _validation_data(d, design_path, design_label, bundle, settings, engine, points, failed, left_out):
    """``validation.json``'s data before the Psi table (shape: :func:`write_validation`)."""
    import hashlib
    own_R = design_R(d)
    for p in points:
        p["extrapolated"] = [] if among(p["R"], own_R) else ["R"]
    data = {"schema": "qlqg-validation/1", "design": str(design_path) if design_label is None else design_label,
            "design_sha256": hashlib.sha256(design_path.read_bytes()).hexdigest(),
            "fmus": dict(sorted(bundle.sha256.items())),
            "plant": plant_parameters(d),
            "settings": {**settings, "command": "zero-order-held N(0, R/h) sequence, "
                         "numpy default_rng(SeedSequence([seed, bits of R]))", "engine": engine},
            "points": points,
            "failed": [{"controller": s.controller, "R": s.R, "seed": s.seed, "error": e} for s, e in failed]}
    data["operating_points_R"] = own_R
    data["left_out"] = left_out or []
    data["psi"] = []                        # --no-psi: the table's list, empty
    data["psi_study"] = {"status": "skipped", "error": None}
    return data


def _add_psi_table(data, d, psi_R, say):
    """The Psi table into ``data``; a failure is recorded there, not raised (the Monte Carlo stays)."""
    say("validate: the Psi table (exact QLQR) at rho = " + ", ".join(
        f"{q:g}" + (" (the design's)" if among(q, [d.options.rho]) else "") for q in psi_rhos(d.options.rho)))
    try:
        data["psi"], data["psi_study"] = psi_table(d, psi_R)
    except Exception as exc:   # noqa: BLE001 - a failed side study is data; the Monte Carlo stays
        _LOG.debug("the Psi table failed", exc_info=True)
        data["psi_study"] = {"status": "failed", "error": _error_text(exc),
                             "design_rho": float(d.options.rho)}


def _draw(figures, data, points, out_dir):
    """The figures compare prediction and simulation: a point without a stationary prediction is not
    drawn, and is handed over as such (not_drawn) for a figure to name."""
    judged = [p for p in points if p["prediction"] == "ok"]
    not_drawn = [{"controller": p["controller"], "R": p["R"], "reason": p["prediction_reason"]}
                 for p in points if p["prediction"] != "ok"] + data["left_out"]
    return (figures({**data, "points": judged, "not_drawn": not_drawn}, out_dir)
            if callable(figures) and judged else {})


def _raise_failures(d, data, failed, n_specs, json_path, summary):
    """Failed runs (ValidationError) or a failed Psi table (PsiTableError), everything written."""
    psi_failed = data["psi_study"]["status"] == "failed"
    psi_text = (f"the Psi table (exact QLQR, design.psi) failed at the design's rho = {float(d.options.rho):g}: "
                f"{data['psi_study']['error']}") if psi_failed else ""
    if failed:
        s, e = failed[0]
        raise ValidationError(f"{len(failed)} of {n_specs} runs failed (first: {s.controller} R={s.R:g} "
                              f"seed {s.seed}: {e}); the others are in {json_path}; run again to retry"
                              + (f"; and {psi_text}" if psi_failed else ""), summary)
    if psi_failed:
        raise PsiTableError(f"{psi_text}; the Monte Carlo results of all {n_specs} runs are written to "
                            f"{json_path} (skip the table with --skip psi)", summary)


def write_validation(data, path):
    """Write ``validation.json`` atomically.

    Shape: ``{"schema", "design", "fmus", "plant" (the parameters set on Plant.fmu), "settings", "points": [{"controller": "qlqg" | "lqg",
    "R", "prediction": "ok" | "stuck", "prediction_reason" (None, or why there is no stationary
    prediction), "predicted": {"sigma_x2", "sigma_z2", "describing_gain", "describing_gain_compensator",
    "sigma_x2_sampled", "sigma_z2_sampled"}, "simulated": {"sigma_x2": {"mean", "ci95": [lo, hi]},
    "sigma_z2": {...}, "describing_gain": {...}, "describing_gain_compensator": {...}},
    "rel_error", "within_ci", "zero_fraction", "batches", "seeds", "simulated_time_s", "hist"
    ({"edges_over_sigma_pred", "scale_sigma_x2", "scale", "counts_nonzero", "zero_fraction"}),
    "extrapolated": [] or ["R"] (R not among the design's operating points)}, ...],
    "failed": [...], "design_sha256", "operating_points_R" (the design's R), "left_out":
    [{"controller", "R", "reason"}] (points without a stationary prediction, ``leave_out=True``),
    "psi": [{"rho", "R", "psi_ratio", "dG_rel", "dsigma_rel", "G_psi0", "G_exact",
    "extrapolated": [] or a list of "rho", "R" (beyond the design's)}, ...],
    "psi_study": {"status": "done" | "failed" | "skipped", "error", "design_rho", "rhos", "R",
    "failed_rhos": [{"rho", "error"}], "failed_points": [{"rho", "R", "error"}]}}``.
    ``describing_gain`` is the plant friction's (``E[-x2 tau_f]/E[x2^2]`` simulated, ``N_c(sigma_x2)``
    predicted); ``sampled`` predictions are for the co-simulation's sampled loop (step ``h``).
    No value is ``null``: a predicted value of a point without a stationary prediction, a simulated
    ratio over a zero mean (a load that never moved), and ``rel_error`` / ``within_ci`` where either
    side is missing (nothing is judged there).
    """
    from design.io import atomic_path

    text = json.dumps(data, indent=1, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)

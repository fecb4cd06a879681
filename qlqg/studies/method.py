"""The side studies of ``qlqg run``: the Psi table, the short Monte Carlo and the rho trade.

:func:`method_study` runs them inside ``qlqg run`` (a short Monte Carlo
version, in-process) and returns plain data that :mod:`qlqg.report.method` renders.

The three studies (:data:`STUDIES`) run at the design's own rho and operating
points; where one goes beyond them on purpose (the Psi table's and the rho
trade's other rho values, for their slope and trade), those rows are marked
as extrapolated beyond the design's rho in the data. A study that fails is a
result, not the end of the run: :func:`method_study` records its error
(``qlqg.studies``), the report names it, and ``qlqg run`` still writes everything
and exits 1. ``skip`` turns studies off.
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

__all__ = ["STUDIES", "STUDY_TITLES", "method_study", "failed_studies", "skipped_studies"]

#: The side studies of ``qlqg run`` (the names of ``--skip``).
STUDIES = ("psi", "montecarlo", "rho-trade", "compare", "sampled")
#: What the report and the console call each study.
STUDY_TITLES = {"psi": "the Psi table (exact QLQR, section 6.1)",
                "montecarlo": "the short Monte Carlo (section 6.2)",
                "rho-trade": "the rho trade (section 6.3)",
                # run by qlqg.run (it needs the counterpart designs), recorded here with the others
                "compare": "the comparison with integral action and the PID baseline (section 7)",
                "sampled": "the sampled-data loop of the exported C at 20 kHz to 500 Hz (section 8)"}


def _error_text(exc):
    from qlqg.studies.validation import _error_text as text
    return text(exc)


def method_study(d, build_dir, out_dir, *, skip=(), full_validation=None, design_label=None, progress=None,
                 figures=None):
    """The short validation, the Psi table and the rho trade of a built design.

    Parameters
    ----------
    d : design.Design
        The design (its ``design.json`` is ``out_dir/design.json``).
    build_dir : path-like
        Where its FMUs are.
    out_dir : path-like
        Holds ``design.json``; gets ``validation_short/``.
    skip : iterable of str
        Studies to leave out (:data:`STUDIES`).
    full_validation : path-like, optional
        A full ``qlqg validate`` result to show beside the short one (default
        ``out_dir/validation/validation.json``), if it is there and for this design.
    design_label : str, optional
        The design's name recorded in ``validation_short/validation.json``.
    progress : callable, optional
        One line per study.
    figures : callable, optional
        ``figures(validation_data, out_dir) -> {name: path}`` draws the short validation's figures
        (``qlqg run`` passes :func:`qlqg.report.validation_figures.make_validation_figures`); none without.

    Returns
    -------
    dict
        ``{"studies": {name: {"status": "done" | "failed" | "skipped", "error"}},
        "validation": validation.json data or None, "validation_dir", "figures",
        "psi": rows or None, "psi_study": its meta, "rho_trade": rows or None,
        "thresholds", "full": data of the full validation.json or None,
        "design_rho", "design_R", "timings"}``; or ``{"unavailable": reason}`` for a design
        whose plant the plant FMU cannot run. Never raises for a failed study.
    """
    from qlqg.studies.validation import ValidationError, design_R, plant_parameters

    say = progress or (lambda m: None)
    skip = set(skip)
    unknown = skip - set(STUDIES)
    if unknown:
        raise ValueError(f"unknown studies to skip: {sorted(unknown)}; known: {', '.join(STUDIES)}")
    try:
        plant_parameters(d)
    except ValidationError as exc:
        say(f"method: no Monte Carlo validation or rho trade: {exc}")
        return {"unavailable": str(exc)}
    out_dir = Path(out_dir)
    studies = {name: {"status": "skipped", "error": None} for name in STUDIES if name in skip}
    m = {"studies": studies, "validation": None, "validation_dir": None, "figures": {}, "psi": None,
         "psi_study": None, "rho_trade": None, "thresholds": None, "full": None,
         "design_rho": float(d.options.rho), "design_R": design_R(d), "timings": {},
         "spec_bounds": d.options.spec_bounds.to_dict()}
    for name in STUDIES:
        if name in skip:
            say(f"method: {STUDY_TITLES[name]} skipped (--skip {name})")

    build_dir, m["fmus"] = method_fmus(build_dir)
    want_psi = "psi" not in skip
    if d.integral is not None and "montecarlo" not in skip:
        from design.integral import MONTE_CARLO_NOT_APPLICABLE
        studies["montecarlo"] = {"status": "skipped", "error": None, "reason": MONTE_CARLO_NOT_APPLICABLE}
        say(f"method: {STUDY_TITLES['montecarlo']} skipped: {MONTE_CARLO_NOT_APPLICABLE}")
        skip.add("montecarlo")
    if "montecarlo" not in skip:
        _short_monte_carlo(m, d, build_dir, out_dir, want_psi, design_label, figures, say)
    if want_psi:
        _psi_study(m, d, say)
    if "rho-trade" not in skip:
        _rho_trade_study(m, d, build_dir, say)
    _full_validation(m, out_dir, full_validation)
    for name, v in studies.items():
        v["title"] = STUDY_TITLES[name]
    dj = out_dir / "design.json"
    m["design_sha256"] = hashlib.sha256(dj.read_bytes()).hexdigest() if dj.is_file() else None
    return m


#: The FMUs a method study co-simulates, by :func:`method_fmus`.
METHOD_FMUS = ("Plant.fmu", "Controller.fmu", "ControllerLQG.fmu")


def method_fmus(build_dir):
    """``(folder, kind)`` of the FMUs the Monte Carlo and the rho trade co-simulate
    (:func:`qlqg.studies.experiments.native_twins` of :data:`METHOD_FMUS`: ten times faster,
    0.6 s against 5.8 s for a short Monte Carlo measured here)."""
    from qlqg.studies.experiments import native_twins

    return native_twins(build_dir, METHOD_FMUS)


def _failed(m, name, text, say):
    m["studies"][name] = {"status": "failed", "error": text}
    say(f"method: {STUDY_TITLES[name]} FAILED: {text}")


def _short_monte_carlo(m, d, build_dir, out_dir, want_psi, design_label, figures, say):
    """The short validation (in-process), with the Psi table at every operating point if wanted."""
    from qlqg.studies.validation import SHORT, PsiTableError, ValidationError, design_R, run_validation, short_R

    studies, timings = m["studies"], m["timings"]
    t0 = time.perf_counter()
    Rs = short_R(d)
    summary = None
    try:
        summary = run_validation(out_dir / "design.json", build_dir, out_dir / "validation_short",
                                 serial=True, progress=False, R=Rs, psi=want_psi, psi_R=design_R(d),
                                 design_label=design_label, figures=figures, leave_out=True, **SHORT)
        studies["montecarlo"] = {"status": "done", "error": None}
    except PsiTableError as exc:                # the Monte Carlo is whole, only the table failed
        summary = exc.summary
        studies["montecarlo"] = {"status": "done", "error": None}
    except ValidationError as exc:
        summary = exc.summary                   # failed runs: the others are there
        _failed(m, "montecarlo", str(exc), say)
    except Exception as exc:   # noqa: BLE001 - a side study never sinks the run
        _failed(m, "montecarlo", _error_text(exc), say)
    timings["validation"] = time.perf_counter() - t0
    if summary is not None:
        m.update(validation=summary.data, validation_dir=summary.out_dir, figures=summary.figures)
        if want_psi:
            m["psi"], m["psi_study"] = summary.data["psi"], summary.data["psi_study"]
    if studies["montecarlo"]["status"] == "done":
        say(f"method: Monte Carlo (short, {m['fmus']} FMUs: {SHORT['seeds']} seeds x {SHORT['duration']:g} s at "
            f"the design's R = {', '.join(f'{r:g}' for r in Rs)})"
            + (" and the Psi table at every operating point" if want_psi else "")
            + f" ({timings['validation']:.1f} s)")
    left = summary.data.get("left_out", []) if summary is not None else []
    for c in dict.fromkeys(x["controller"] for x in left):     # one line per compensator
        xs = [x for x in left if x["controller"] == c]
        Rs = ", ".join(f"{x['R']:g}" for x in xs)
        say(f"method: Monte Carlo: {'QLQG/LTR' if c == 'qlqg' else 'LQG/LTR'} left out at R = {Rs}; "
            f"the first: {xs[0]['reason']}")


def _psi_study(m, d, say):
    """The Psi table's outcome (computed here when the Monte Carlo did not bring it)."""
    from qlqg.studies.validation import psi_table

    if m["psi_study"] is None:         # no Monte Carlo (skipped, failed early): the table alone
        t0 = time.perf_counter()
        try:
            m["psi"], m["psi_study"] = psi_table(d)
        except Exception as exc:   # noqa: BLE001
            m["psi_study"] = {"status": "failed", "error": _error_text(exc), "design_rho": float(d.options.rho)}
        m["timings"]["psi"] = time.perf_counter() - t0
    if m["psi_study"]["status"] == "failed":
        _failed(m, "psi", m["psi_study"]["error"], say)
        return
    m["studies"]["psi"] = {"status": "done", "error": None}
    for f in m["psi_study"].get("failed_rhos", []):
        say(f"method: Psi table: rho = {f['rho']:g} (beyond the design's rho = {d.options.rho:g}) "
            f"left out: {f['error']}")
    for f in m["psi_study"].get("failed_points", []):
        say(f"method: Psi table: no row at rho = {f['rho']:g}, R = {f['R']:g}: {f['error']}")


def _rho_trade_study(m, d, build_dir, say):
    """The rho trade and the rho thresholds of specs 3 and 4."""
    from qlqg.studies.rho_trade import rho_trade, spec_thresholds

    t0 = time.perf_counter()
    try:
        m["rho_trade"] = rho_trade(d, build_dir)
        m["studies"]["rho-trade"] = {"status": "done", "error": None}
    except Exception as exc:   # noqa: BLE001
        _failed(m, "rho-trade", _error_text(exc), say)
    if m["rho_trade"] is not None:
        try:
            m["thresholds"] = spec_thresholds(d)
        except Exception as exc:   # noqa: BLE001
            m["thresholds"] = {"error": _error_text(exc)}
            _failed(m, "rho-trade", f"the rho thresholds of specs 3 and 4: {_error_text(exc)}", say)
    m["timings"]["rho_trade"] = time.perf_counter() - t0
    if m["rho_trade"] is None:
        return
    rhos = [r["rho"] for r in m["rho_trade"]]
    say(f"method: rho trade, rho = {', '.join(f'{q:g}' for q in rhos)} (the design's {d.options.rho:g}; "
        f"the others extrapolated beyond it) ({m['timings']['rho_trade']:.1f} s)")
    for r in m["rho_trade"]:
        if "error" in r:
            say(f"method: rho trade: rho = {r['rho']:g} (beyond the design's rho) left out: {r['error']}")
        elif r["status"] != "ok":
            say(f"method: rho trade: rho = {r['rho']:g}: the co-simulated 50 deg step {r['status']} "
                f"(the loop on the sliding plant: largest real part {r['sliding_max_real']:+.3g} 1/s); "
                "no torque or overshoot is given for it")


def _full_validation(m, out_dir, full_validation):
    """A full ``qlqg validate`` result to show beside the short one, if it is there."""
    fp = out_dir / "validation" / "validation.json" if full_validation is None else Path(full_validation)
    m["full_dir"] = fp.parent
    if fp.is_file():
        try:
            m["full"] = json.loads(fp.read_text(encoding="utf-8"))
        except ValueError:
            m["full"] = None


def failed_studies(m):
    """``[(name, error)]`` of the studies of ``m`` (from :func:`method_study`) that failed."""
    return [(k, v["error"]) for k, v in (m or {}).get("studies", {}).items() if v["status"] == "failed"]


def skipped_studies(m):
    """The names of the studies of ``m`` that were skipped."""
    return [k for k, v in (m or {}).get("studies", {}).items() if v["status"] == "skipped"]



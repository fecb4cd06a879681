"""The user's time-domain specs judged on the built loops (``qlqg run``'s section 9).

Each step of ``[specs] amplitudes_deg`` is co-simulated with the built SSP of each controller,
QLQG/LTR (``ServoLoop.ssp``), LQG/LTR (``ServoLoopLQG.ssp``) and the PID baseline
(``ServoLoopPID.ssp``, where built), the native ones where built (:func:`qlqg.studies.experiments.native_twins`),
by :mod:`qlqg.cosim.master` over the experiments' horizon; each spec's achieved value and margin
``1 - achieved / bound`` come from :func:`qlqg.studies.tune.spec_row` and
:func:`qlqg.studies.tune.spec_margins`, the same rules the tuner searched with. A diverged run is
called so: its numbers are missing and it meets nothing.
"""
from __future__ import annotations

import csv
from pathlib import Path

from qlqg.artefacts.names import COMPENSATORS, PLANT_FMU

__all__ = ["spec_study", "write_spec_csv", "SPEC_CSV"]

#: The study's table, in ``experiments/`` beside the step CSVs.
SPEC_CSV = "step_specs.csv"


def spec_study(build_dir, d, *, stop_time, step_size=1e-3, algorithm="jacobi"):
    """Judge ``d.options.step_specs`` on the built loops of ``build_dir`` (see the module docstring).

    Returns
    -------
    dict or None
        None without time-domain specs; else ``"specs"``, ``"horizon_s"``, ``"fmus"`` (native or
        pythonfmu), ``"controllers"`` (key -> ``label``, ``rows`` and ``margins`` by amplitude
        as a string, ``meets``) and ``"left_out"`` (key -> why: no SSP built).
    """
    from qlqg.studies.experiments import native_twins
    from qlqg.studies.tune import all_met, finite_or_none, spec_margins, ssp_rows

    specs = d.options.step_specs
    if specs is None:
        return None
    out = {"specs": specs.to_dict(), "horizon_s": float(stop_time), "controllers": {}, "left_out": {}}
    for key in ("qlqg", "lqg", "pid"):
        label, fmu, ssp = COMPENSATORS[key]
        folder, kind = native_twins(build_dir, {fmu, ssp, PLANT_FMU})
        if not (folder / ssp).is_file():
            out["left_out"][key] = f"{ssp} is not built"
            continue
        out.setdefault("fmus", kind)
        rows = ssp_rows(folder / ssp, specs.amplitudes_deg, stop_time, step_size, algorithm)
        margins = spec_margins(specs, rows)
        out["controllers"][key] = {
            "label": label + (" + integral" if d.integral is not None and key != "pid" else ""),
            "rows": {f"{deg:g}": {k: v if isinstance(v, (bool, str)) else finite_or_none(v) for k, v in r.items()}
                     for deg, r in rows.items()},
            "margins": {k: {f"{deg:g}": finite_or_none(m) for deg, m in per.items()} for k, per in margins.items()},
            "meets": all_met(margins)}
    return out


def write_spec_csv(data, path):
    """The study as a CSV: one row per controller, step and spec (bound, achieved, margin, verdict);
    an empty cell for a value a run has not (not settled, diverged)."""
    from design.io import atomic_path
    from design.step_specs import ACHIEVED

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bounds = {k: v for k, v in data["specs"].items() if k != "amplitudes_deg"}
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["controller", "amplitude_deg", "spec", "bound", "achieved", "margin", "verdict", "status"])
        for key, c in data["controllers"].items():
            for deg, row in c["rows"].items():
                for spec, bound in bounds.items():
                    value, margin = row[ACHIEVED[spec]], c["margins"][spec][deg]
                    verdict = "meets" if margin is not None and margin >= 0.0 else "misses"
                    w.writerow([key, deg, spec, bound, "" if value is None else value,
                                "" if margin is None else f"{margin:.6g}", verdict, row["status"]])
    return path

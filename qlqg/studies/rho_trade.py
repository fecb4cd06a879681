"""The rho trade of the LTR: recovery against control effort over the control weight rho.

For each control weight ``rho`` the LTR gain ``G = B^T S / rho`` (Eq. (15),
CARE on the section 4.1 plant, ``H`` of the design's TFL fixed) gives

* the recovered loop ``T(s) = P(s) K(s)`` (Fig. 6) and its specs from the
  design library (:func:`design.analysis.check_specs`): the crossover
  (spec 2), ``max |S|`` for ``w <= 1 rad/s`` (spec 3) and ``max |T|`` for
  ``w >= 100 rad/s`` (spec 4);
* the peak motor torque ``max |u|`` of a 50 deg step, co-simulated with the
  built LQG/LTR compensator FMU (``ControllerLQG.fmu``, its tunable ``G[i]``
  set to that ``rho``'s gain) and the stick-slip plant FMU (its parameters set
  to the design's plant). A step that diverges (:func:`qlqg.cosim.metrics.diverged`)
  is the row's result, ``"status": "diverged"``, with no torque or overshoot
  (None): a diverging loop's torque says how long the run was, not what the
  gain costs. Each row also gives the largest real part of the loop's
  eigenvalues on the sliding plant (the friction's describing gain 0), the
  limit a diverging step runs into.

The trade varies rho around the design's own (:func:`trade_rhos`: 10 rho,
rho, rho/10, rho/100); every row at another rho is marked ``"extrapolated":
True`` (beyond the design's rho: the LTR redesigned there, the shipped
compensator keeps the design's). A row beyond the design's rho that fails
(its CARE, its co-simulation) is kept as ``{"rho", "extrapolated", "error"}``;
a failure at the design's own rho is raised.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["RHOS", "trade_rhos", "rho_trade", "step_columns", "sliding_max_real", "spec_thresholds"]

#: The rho values of the trade for the paper's rho = 0.01 (:func:`trade_rhos`).
RHOS = (1e-1, 1e-2, 1e-3, 1e-4)


def trade_rhos(rho):
    """The rho values of the trade for a design of control weight ``rho``: 10 rho, rho, rho/10,
    rho/100 (:data:`RHOS` for the paper's 0.01); the design's own rho exactly."""
    from qlqg.studies.psi_table import psi_rhos

    return psi_rhos(rho)


def rho_trade(d, build_dir, rhos=None, *, step_deg=50.0, stop_time=2.0, step_size=1e-3):
    """Rows ``{"rho", "extrapolated", "G", "crossover_rad_s", "S_1_db", "T_100_db", "spec3_pass",
    "spec4_pass", "status", "peak_u_Nm", "overshoot_pct", "sliding_max_real"}`` for each ``rho``
    (default :func:`trade_rhos` of the design's rho, which is always among them), or ``{"rho",
    "extrapolated", "error"}`` for a rho beyond the design's that failed (see the module docstring).
    ``status`` is ``"ok"`` or ``"diverged"`` (then ``peak_u_Nm`` and ``overshoot_pct`` are None)."""
    from qlqg.studies.psi_table import _error_text, among

    rho0 = float(d.options.rho)
    rhos = trade_rhos(rho0) if rhos is None else tuple(float(q) for q in rhos)
    if not among(rho0, rhos):
        rhos = tuple(sorted((rho0, *rhos), reverse=True))
    rows = []
    for rho in rhos:
        own = among(rho, [rho0])
        try:
            row = _trade_row(d, build_dir, rho, step_deg, stop_time, step_size)
        except Exception as exc:   # noqa: BLE001 - beyond the design's rho: recorded, the others go on
            if own:
                raise
            rows.append({"rho": float(rho), "extrapolated": True, "error": _error_text(exc)})
            continue
        rows.append({"rho": float(rho), "extrapolated": not own, **row})
    return rows


def _trade_row(d, build_dir, rho, step_deg, stop_time, step_size):
    """One row of :func:`rho_trade` (without ``rho`` and ``extrapolated``)."""
    from design import analysis, control_gain

    from qlqg.cosim import master

    from qlqg.studies.validation import plant_parameters

    build_dir = Path(build_dir)
    p = d.plant
    plant = {f"Plant.{k}": v for k, v in plant_parameters(d).items()}   # the designed plant, not the FMU's
    g = d.lqg_ltr.linear_gain
    N1 = p.N(g)
    G, _ = control_gain(N1, p.B, p.C, float(rho))
    specs = analysis.check_specs(analysis.loop(N1, p.B, p.C, G, d.H), bounds=_bounds(d))
    res = master.simulate(controller=build_dir / "ControllerLQG.fmu", plant=build_dir / "Plant.fmu",
                          step_deg=step_deg, stop_time=stop_time, step_size=step_size,
                          parameters={**plant, **{f"Controller.G[{i + 1}]": float(v)
                                                  for i, v in enumerate(G.ravel())}})
    return {"G": G.ravel().tolist(),
            "crossover_rad_s": float(specs["crossover"].value),
            "S_1_db": float(specs["sensitivity"].value), "spec3_pass": bool(specs["sensitivity"].passed),
            "T_100_db": float(specs["complementary_sensitivity"].value),
            "spec4_pass": bool(specs["complementary_sensitivity"].passed),
            **step_columns(res["r"], res["y"], res["u"]), "sliding_max_real": sliding_max_real(d, G)}


def step_columns(r, y, u):
    """``{"status", "peak_u_Nm", "overshoot_pct"}`` of a co-simulated step: ``"ok"`` with
    ``max |u|`` and ``100 max(0, max y / r_end - 1)``, or ``"diverged"`` (:func:`qlqg.cosim.metrics.diverged`)
    with both None."""
    from qlqg.cosim.metrics import DIVERGED, OK, diverged

    r, y, u = (np.asarray(a, dtype=float) for a in (r, y, u))
    if diverged(r, y) or not np.all(np.isfinite(u)):
        return {"status": DIVERGED, "peak_u_Nm": None, "overshoot_pct": None}
    return {"status": OK, "peak_u_Nm": float(np.max(np.abs(u))),
            "overshoot_pct": float(100 * max(0.0, np.max(y / r[-1]) - 1.0))}


def sliding_max_real(d, G):
    """The largest real part [1/s] of the eigenvalues of the LQG/LTR loop with gain ``G`` on the
    sliding plant (the friction's describing gain 0; the compensator's model keeps ``linear_gain``):
    positive where the loop is unstable whenever the load slides."""
    from design import compensated_plant_matrix

    p = d.plant
    N_t = compensated_plant_matrix(p.N(0.0), p.N(d.lqg_ltr.linear_gain), p.B, p.C, G, d.H)
    return float(np.max(np.linalg.eigvals(N_t).real))


def _bounds(d):
    """The design's own spec bounds (``[specs]``; the paper's by default)."""
    from design.specs import SpecBounds

    return SpecBounds.from_dict(d.options.spec_bounds)


def spec_thresholds(d, lo=None, hi=None):
    """The ``rho`` at which spec 3 and spec 4 of the recovered loop reach the design's bounds.

    Returns ``{"spec3_rho_max": rho below which spec 3 (paper: max |S|(w <= 1) < -20 dB) holds,
    "spec4_rho_min": rho above which spec 4 (paper: max |T|(w >= 100) < -20 dB) holds, "lo", "hi"}`` (``None``
    where the bound is not crossed in ``[lo, hi]``), by Brent's method in ``log rho``.
    The search goes beyond the design's rho: ``[lo, hi]`` defaults to ``[rho/1000, 10 rho]``
    (1e-5 ... 1e-1 for the paper's rho = 0.01).
    """
    import math

    from scipy.optimize import brentq

    from design import analysis, control_gain

    rho0 = float(d.options.rho)
    lo = rho0 / 1000.0 if lo is None else float(lo)
    hi = rho0 * 10.0 if hi is None else float(hi)
    p = d.plant
    N1 = p.N(d.lqg_ltr.linear_gain)

    def margin(name):
        def f(lr):
            G, _ = control_gain(N1, p.B, p.C, math.exp(lr))
            return float(analysis.check_specs(analysis.loop(N1, p.B, p.C, G, d.H), bounds=_bounds(d))[name].margin)
        return f

    out = {"lo": lo, "hi": hi}
    for key, name in (("spec3_rho_max", "sensitivity"), ("spec4_rho_min", "complementary_sensitivity")):
        f = margin(name)
        a, b = math.log(lo), math.log(hi)
        fa, fb = f(a), f(b)
        out[key] = math.exp(brentq(f, a, b, xtol=1e-4)) if fa * fb < 0 else None
    return out

"""The design-time benchmarks: the describing-gain sweep, the full design, the solvers, IRIDF, specs, design.json I/O."""
from __future__ import annotations

import tempfile
from pathlib import Path

from qlqg.bench.registry import register

__all__ = ["setup"]


# ------------------------------------------------------------------ design-time
def _design_points(n_points, full):
    import numpy as np

    import design
    R = design.DEFAULT_R if n_points == 7 else tuple(np.logspace(-1, -7, n_points))
    if full:
        d = design.design(R=R)
        points = d.operating_points
    else:
        plant = design.servo_plant()
        options = design.DesignOptions(R=R, specs=False)
        tfl, lqg = design.lqg_ltr_design(plant, options)
        points = design.operating_points(plant, options, tfl, lqg)
    return {"operating_points": len(points),
            "evaluations": int(sum(op.iterations for op in points))}


@register("design.sweep_7", bar_s=0.2,
          description="LQG/LTR design + 7 operating points (Table 1), no IRIDF/specs")
def _sweep_7():
    return _design_points(7, full=False)


@register("design.full_7", bar_s=0.2,
          description="qlqg design: servo, 7 operating points, final G, IRIDF table, specs")
def _full_7():
    return _design_points(7, full=True)


@register("design.sweep_100", bar_s=1.0,
          description="LQG/LTR design + 100 operating points (1e-1..1e-7), no IRIDF/specs")
def _sweep_100():
    return _design_points(100, full=False)


@register("design.full_100", bar_s=1.0,
          description="full design with 100 operating points, IRIDF table, specs")
def _full_100():
    return _design_points(100, full=True)


def _solver_case():
    import design
    plant = design.servo_plant()
    tfl, lqg = design.lqg_ltr_design(plant)
    op = design.solve_operating_point(plant, 1e-4, tfl.H, 0.01)
    return plant, tfl, op


@register("design.iridf_7", description="IRIDF synthesis of the 7-point N_c(sigma_z2) (design.iridf)")
def _iridf_7():
    from design import iridf
    rel = _SWEEP["relation"]
    x, _ = iridf.synthesize(rel["sigma_z2"], rel["N_c"])
    return {"table_points": int(len(x))}


@register("design.specs_7", description="specs 2-4 at the 7 operating points (design.analysis)")
def _specs_7():
    from design import analysis
    s = _SWEEP
    analysis.design_specs(s["plant"], s["tfl"], s["lqg"], s["points"], s["points"][3].G)


@register("design.evaluation", description="one evaluation of steps 7-10 near a fixed point "
                                           "(warm CARE by Newton-Kleinman + Lyapunov Eq. (35))")
def _evaluation():
    import design
    plant, tfl, op = _CASE
    N = plant.N(op.gains_plant * (1 + 1e-6))
    G, _ = design.control_gain(N, plant.B, plant.C, 0.01, S0=op.S)
    design.stationary_statistics(plant, op.gains_plant, op.gains_compensator, G, tfl.H, 1e-4)


@register("design.care_cold", description="CARE Eq. (16) by SciPy solve_continuous_are (4 states)")
def _care_cold():
    import design
    plant, _, op = _CASE
    design.control_gain(plant.N(op.gains_plant), plant.B, plant.C, 0.01)


@register("design.lyapunov_35", description="Lyapunov equation (35), 8 states, with residual check")
def _lyap():
    import design
    plant, tfl, op = _CASE
    design.stationary_statistics(plant, op.gains_plant, op.gains_compensator, op.G, tfl.H, 1e-4)


@register("design.write_read_json", description="write build/design.json and read it back")
def _io():
    import design
    with tempfile.TemporaryDirectory() as tmp:
        path = design.write_design(_DESIGN, Path(tmp) / "design.json")
        design.read_design(path)


_CASE = None
_DESIGN = None
_SWEEP = None


def setup(names):
    """Shared fixtures for the solver and I/O measurements (not timed)."""
    global _CASE, _DESIGN, _SWEEP
    if any(n.startswith("design.") for n in names):
        import design
        _CASE = _solver_case()
        plant = design.servo_plant()
        options = design.DesignOptions(specs=False)
        tfl, lqg = design.lqg_ltr_design(plant, options)
        points = design.operating_points(plant, options, tfl, lqg)
        _SWEEP = {"plant": plant, "tfl": tfl, "lqg": lqg, "points": points,
                  "relation": design.describing_relation(points)[0]}
        if "design.write_read_json" in names:
            _DESIGN = design.design()

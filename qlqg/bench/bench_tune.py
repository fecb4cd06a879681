"""The tuner's benchmarks (the bar: at most 60 s on 2 cores for one servo): `qlqg design --tune`'s search."""
from __future__ import annotations

from qlqg.bench.registry import register

__all__ = ["TUNE_CASES"]

#: Servo parameters and time-domain specs of each case: the paper's servo with the paper's own claims
#: as specs (section 4), and the drive engineer's servo of the issue with the box's bar (settling
#: 250 / its first resonance, 5 % overshoot, 0.2 % steady-state error at 0.5, 5 and 50 deg).
TUNE_CASES = {
    "paper_claims": ({}, {"settling_time_max_s": 0.45, "overshoot_max_pct": 2.0, "steady_state_error_max_pct": 0.1}),
    "drive": ({"J_m": 1e-4, "B_m": 1e-3, "N_G": 60.0, "K_G": 8e4, "J_L": 1.5, "T_c": 1.2},
              {"settling_time_max_s": 0.476, "overshoot_max_pct": 5.0, "steady_state_error_max_pct": 0.2}),
    # the slowest of the tests' corpus (tests/tune_corpus.py, servo 5): heavy friction on a soft gearbox,
    # integral action needed, 250 / its resonance of 101 rad/s
    "box_slowest": ({"J_m": 1.39e-05, "B_m": 6.99e-05, "N_G": 100.0, "K_G": 797.0, "J_L": 0.176, "T_c": 6.77},
                    {"settling_time_max_s": 2.468, "overshoot_max_pct": 5.0, "steady_state_error_max_pct": 0.2}),
}


def _tune(case):
    import design
    from qlqg.studies.tune import tune_design

    params, specs = TUNE_CASES[case]
    d, tuning = tune_design(design.servo_plant(**params), design.DesignOptions(step_specs=specs))
    c = tuning.chosen
    return {"met": tuning.met, "candidates": len(tuning.candidates), "crossover_rad_s": round(c.crossover_rad_s, 4),
            "rho": c.rho, "integral": c.integral, "margin": round(c.margin, 4)}


@register("tune.paper_claims", bar_s=60.0, max_repeat=1,
          description="qlqg design --tune: the paper's servo to its own claims (0.45 s, 2 %, 0.1 %)")
def _paper_claims():
    return _tune("paper_claims")


@register("tune.drive", bar_s=60.0, max_repeat=1,
          description="qlqg design --tune: the issue's drive servo (J_L 1.5, T_c 1.2) to the box's bar")
def _drive():
    return _tune("drive")


@register("tune.box_slowest", bar_s=60.0, max_repeat=1,
          description="qlqg design --tune: the slowest servo of the tests' corpus (T_c 6.77, K_G 797) to the box's bar")
def _box_slowest():
    return _tune("box_slowest")

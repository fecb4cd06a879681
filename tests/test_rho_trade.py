"""The rho trade's co-simulated step (qlqg.studies.rho_trade, report section 6.3) on a diverging loop.

On the issue's precision stage the LQG/LTR loop (linear_gain = 1) is unstable when the load slides
(largest real part +14.1 1/s): its 50 deg step grew as exp(14 t) for 2 s, and the table printed
the torque at the end, 7.5e12 N.m, and overshoots of 8e14 %. A diverged step is now the row's
result, "diverged", with no number. Constructed responses, no FMUs.
"""
import dataclasses
import math

import numpy as np
import pytest

import design
from qlqg.studies.rho_trade import sliding_max_real, step_columns

STAGE = dict(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02)

T = np.arange(0.0, 2.0 + 1e-9, 1e-3)
R50 = np.full_like(T, math.radians(50.0))


def test_a_step_growing_as_exp_14t_is_diverged_with_no_torque_or_overshoot():
    y = R50 * (1 + 1e-6 * np.exp(14.1 * T) * np.sin(57.3 * T))
    u = 1e-3 * np.exp(14.1 * T)
    assert step_columns(R50, y, u) == {"status": "diverged", "peak_u_Nm": None, "overshoot_pct": None}
    y_nan = R50 * (1 - np.exp(-5 * T))
    y_nan[1500:] = np.nan
    assert step_columns(R50, y_nan, np.ones_like(T))["status"] == "diverged"


def test_a_settled_step_keeps_its_torque_and_overshoot():
    y = R50 * (1 - np.exp(-4 * T) * np.cos(8 * T))
    u = 3.0 * np.exp(-4 * T)
    got = step_columns(R50, y, u)
    assert got["status"] == "ok" and got["peak_u_Nm"] == pytest.approx(3.0)
    t_peak = (math.pi - math.atan(0.5)) / 8                # d/dt (e^-4t cos 8t) = 0 after the first crossing
    peak = -math.exp(-4 * t_peak) * math.cos(8 * t_peak)   # 23.4 %; the 1 ms grid misses it by < 1e-4 of it
    assert got["overshoot_pct"] == pytest.approx(100 * peak, rel=1e-4)


def test_the_sliding_plant_says_why_the_stage_diverged():
    """The reason the table gives beside "diverged": the loop's largest real part on the sliding plant,
    +14.1 1/s for the stage's LQG/LTR baseline of linear_gain = 1 (issue 27 item 1), < 0 once the
    baseline's linear gain is the plant's describing gain at its middle operating point."""
    d = design.design(design.servo_plant(**STAGE), specs=False)
    p = d.plant
    rates = {}
    for g in (1.0, float(d.operating_points[3].gains_plant[0])):
        G, _ = design.control_gain(p.N(g), p.B, p.C, d.options.rho)
        dg = dataclasses.replace(d, lqg_ltr=design.LQGLTR(rho=d.options.rho, linear_gain=g, G=G))
        rates[g] = sliding_max_real(dg, G)
    assert rates[1.0] == pytest.approx(14.1, abs=0.1)
    assert min(rates.values()) < 0, rates


def test_the_report_row_of_a_diverged_step_says_diverged_and_compares_no_torque():
    from qlqg.report.method import _trade_lines

    base = {"G": [10.0, 0.0185, 0.0493, 0.000152], "crossover_rad_s": 9.57, "S_1_db": -19.7, "spec3_pass": False,
            "T_100_db": -23.3, "spec4_pass": True}
    rows = [{"rho": 0.01, "extrapolated": False, **base, "status": "diverged", "peak_u_Nm": None,
             "overshoot_pct": None, "sliding_max_real": 14.1},
            {"rho": 0.001, "extrapolated": True, **base, "spec3_pass": True, "status": "ok", "peak_u_Nm": 2.5,
             "overshoot_pct": 3.0, "sliding_max_real": -0.5}]
    thr = {"spec3_rho_max": 0.005, "spec4_rho_min": 0.0014, "lo": 1e-5, "hi": 0.1}
    text = "\n".join(_trade_lines(rows, thr, 0.01))
    row = next(ln for ln in text.splitlines() if ln.startswith("| 0.01 (the design's)"))
    assert row.endswith("| diverged (the loop on the sliding plant: largest real part +14.1 1/s) | diverged |"), row
    assert "| 2.5 | 3.0 |" in text                          # the row that did not diverge keeps its numbers
    assert "times that of rho" not in text                  # no torque ratio against a diverged step

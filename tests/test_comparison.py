"""Section 7 of qlqg run's report: the comparison study (qlqg.studies.comparison, qlqg.studies.limit_cycle,
qlqg.report.comparison) on the paper's servo, its data measured against the loops' own physics."""
from __future__ import annotations

import math

import numpy as np
import pytest

import design
from design.pid import pid_for_design
from qlqg.report.comparison import comparison_figures, comparison_lines, limit_cycle_lines
from qlqg.studies.comparison import CONTROLLER_LABELS, MISMATCH, STEPS_DEG, comparison_study, reversal_errors
from qlqg.studies.limit_cycle import limit_cycle_study


@pytest.fixture(scope="module")
def study():
    d = design.design()
    di = design.design(integral=True, specs=False)
    tuning = pid_for_design(d)
    data = comparison_study(d, di, tuning)
    data["limit_cycle"] = limit_cycle_study(d, di, tuning)
    return d, di, tuning, data


def test_every_controller_runs_every_experiment(study):
    _, _, _, data = study
    assert set(data["steps"]) == set(CONTROLLER_LABELS)
    for key in CONTROLLER_LABELS:
        assert set(data["steps"][key]) == {str(d) for d in STEPS_DEG}
        assert set(data["mismatch"][key]) == {str(s) for s in MISMATCH}
        assert len(data["sine"][key]["reversals"]) == 3
        for m in data["steps"][key].values():
            assert all(math.isfinite(m[k]) for k in ("steady_state_error_pct", "overshoot_pct", "peak_torque_Nm"))


def test_the_traces_are_what_the_metrics_say(study):
    """The metrics are read off the recorded traces: recomputed here from the arrays."""
    _, _, _, data = study
    for key in CONTROLLER_LABELS:
        for deg in STEPS_DEG:
            res, m = data["traces"][key][f"step_{deg:g}"], data["steps"][key][str(deg)]
            amp = math.radians(deg)
            assert res.t[-1] == pytest.approx(3.0, abs=1e-12) and np.all(res.r == amp)
            assert m["steady_state_error_pct"] == pytest.approx(100 * (1 - res.y[-1] / amp), rel=1e-12, abs=1e-12)
            assert m["peak_torque_Nm"] == np.max(np.abs(res.u))
        res = data["traces"][key]["sine"]
        for rev in data["sine"][key]["reversals"]:
            w = (res.t >= rev["t_s"]) & (res.t <= rev["t_s"] + 2.5)      # the quarter period at 0.1 Hz
            assert rev["peak_error_deg"] == pytest.approx(math.degrees(np.max(np.abs(res.r[w] - res.y[w]))),
                                                          rel=1e-12)


def test_integral_action_removes_what_friction_leaves(study):
    """With integral action the load stops at the command (the claim the paper makes for QLQG/LTR);
    without it, inside the dead band T_c / (N_G |K(0)|) of each compensator."""
    _, _, _, data = study
    for deg in STEPS_DEG:
        assert abs(data["steps"]["qlqg_integral"][str(deg)]["steady_state_error_pct"]) <= 0.2
    assert abs(data["steps"]["qlqg"]["0.5"]["steady_state_error_pct"]) > 1.0       # +1.97 %, issue 19
    # a constant load torque: the integrators (QLQG/LTR + integral, PID) take it off, the others do not
    for sign in ("plus", "minus"):
        assert abs(data["disturbance"]["qlqg_integral"][sign]["final_error_deg"]) < 0.01
        assert abs(data["disturbance"]["lqg"][sign]["final_error_deg"]) > 0.1
    assert data["disturbance"]["lqg"]["minus"]["tau_d_Nm"] == -data["disturbance"]["lqg"]["plus"]["tau_d_Nm"]


def test_the_reversal_windows_follow_the_sine():
    class R:
        t = np.linspace(0.0, 15.0, 15001)
        r = np.sin(2 * np.pi * 0.1 * t)
        y = r - 0.01
    revs = reversal_errors(R, 1.0, 0.1)
    assert [r["t_s"] for r in revs] == [2.5, 7.5, 12.5]
    assert all(r["peak_error_deg"] == pytest.approx(math.degrees(0.01), rel=1e-12) for r in revs)


def test_hunting_predicted_and_simulated_agree(study):
    """None of the four loops hunts on the paper's servo, by harmonic balance and by simulation."""
    _, _, _, data = study
    lc = data["limit_cycle"]
    for key in CONTROLLER_LABELS:
        assert lc[key]["predicted"]["hunting"] is False and lc[key]["simulated"]["hunting"] is False, key
    lines = limit_cycle_lines(lc)
    assert sum("agrees" in line for line in lines) == 4 and not any("disagrees" in line for line in lines)


def test_section_seven_and_its_figures(study, tmp_path):
    _, _, _, data = study
    figs = comparison_figures(data, tmp_path)
    assert set(figs) == {"compare_steps", "compare_disturbance", "compare_sine", "compare_mismatch"}
    for p in figs.values():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = "\n".join(comparison_lines(data, figs, tmp_path, limit_cycle=limit_cycle_lines(data["limit_cycle"])))
    for heading in ("### 7.1 Steps", "### 7.2 Load disturbance", "### 7.3 Slow sine", "### 7.4 Friction mismatch",
                    "### 7.5 Hunting"):
        assert heading in text
    assert "**reproduced by the integral design**" in text
    assert "![steps](compare_steps.png)" in text


def test_a_controller_left_out_on_a_servo_has_no_row_and_is_said_once(study, tmp_path):
    # issue 27: on servos of the box the method refuses the integral counterpart, or no PID of the
    # rule fits (an undamped gear); the comparison runs the others and names what it left out
    d, _, _, _ = study
    why = {"qlqg_integral": "the integral design is refused for this servo: (constructed)",
           "pid": "no PID baseline was built: no PID of the rule fits this plant (constructed)"}
    data = comparison_study(d, None, None, left_out=why)
    assert set(data["steps"]) == {"lqg", "qlqg"} and "integral" not in data and data["left_out"] == why
    data["limit_cycle"] = limit_cycle_study(d, None, None)
    assert set(data["limit_cycle"]) == {"settings", "lqg", "qlqg"}
    text = "\n".join(comparison_lines(data, None, limit_cycle=limit_cycle_lines(data["limit_cycle"])))
    assert text.count("**Left out on this servo**") == 1
    assert "QLQG/LTR + integral: the integral design is refused" in text and "PID + Coulomb feed-forward: no PID" in text
    assert "| PID + Coulomb feed-forward |" not in text and "| QLQG/LTR + integral |" not in text
    figs = comparison_figures(data, tmp_path)
    assert figs and all(p.is_file() for p in figs.values())

"""The quasi-linear prediction of the shipped compensators (design.prediction, qlqg.studies.validation)
on the issue's two servos (issue 27 items 5-7): a prediction at each R that does not depend on the
other R, a stuck load said as such, errors that name the loop, the R and what to change, and a
table that prints no ratio against a missing prediction. Designs in-process, no FMUs."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import design
from design.prediction import NoStationaryPrediction, compensator_gain_function, predict_loop

#: The issue's robot joint and precision stage.
ROBOT = dict(J_m=4e-4, B_m=2e-3, N_G=120, K_G=3e5, J_L=6, T_c=5)
STAGE = dict(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02)


@pytest.fixture(scope="module")
def robot():
    return design.design(design.servo_plant(**ROBOT), specs=False)


@pytest.fixture(scope="module")
def stage_unstable_lqg():
    """The stage with the LQG/LTR baseline of linear_gain = 1 N.m.s/rad (its LTR gain computed here):
    a huge load damping on J_L = 2e-3, so the loop is unstable when the load slides (N = 0)."""
    d = design.design(design.servo_plant(**STAGE), specs=False)
    p = d.plant
    G, _ = design.control_gain(p.N(1.0), p.B, p.C, d.options.rho)
    lam = np.linalg.eigvals(design.compensated_plant_matrix(p.N(0.0), p.N(1.0), p.B, p.C, G, d.H))
    assert lam.real.max() > 0                  # the premise: unstable on the sliding plant
    return dataclasses.replace(d, lqg_ltr=design.LQGLTR(rho=d.options.rho, linear_gain=1.0, G=G))


@pytest.fixture(scope="module")
def robot_predictions(robot):
    """The predictions of both compensators at the robot's six operating points, in one list."""
    from qlqg.studies.validation import predictions

    return predictions(robot, [op.R for op in robot.operating_points])


def test_the_prediction_at_each_R_does_not_depend_on_the_other_R(robot, robot_predictions):
    """Issue 27 item 5: at R = 1e-6 the robot's prediction was 5.129e-10 with all six R, 7.886e-10
    alone, 2.446e-9 beside 1e-4 (a warm start from the previous R); now the same in every list."""
    from qlqg.studies.validation import predictions

    every = robot_predictions
    for subset in ([1e-6], [1e-4, 1e-6], [0.1, 1e-6], [0.1, 1e-4, 1e-6]):
        got = predictions(robot, subset, ("qlqg",))
        for key, row in got.items():
            assert row["status"] == every[key]["status"], key
            for k in ("sigma_x2", "sigma_z2", "describing_gain"):
                if row[k] is None:
                    assert every[key][k] is None
                else:      # the fixed point to its tolerance on log sigma (TOL = 1e-12), with room
                    assert row[k] == pytest.approx(every[key][k], rel=1e-9), (subset, key, k)
    assert every[("qlqg", 1e-6)]["status"] == "stuck" and every[("lqg", 1e-6)]["status"] == "ok"


def _ratio_with_compensator_solved(d, R, sx):
    """sigma_x2 that Eq. (35) gives for an assumed sigma_x2 = sx, over sx, with the compensator's own
    fixed point found by Brent's method (an algorithm the prediction does not use)."""
    p = d.plant
    gain = compensator_gain_function(d, "qlqg")

    def stats(sz):
        return design.stationary_statistics(p, p.describing_gains([sx]), gain([sz]), d.G, d.H, R)

    lz = brentq(lambda lz: math.log(stats(math.exp(lz)).sigma_compensator_inputs[0]) - lz,
                math.log(1e-9), math.log(1e-3))
    return stats(math.exp(lz)).sigma_plant_inputs[0] / sx


def test_a_stuck_load_is_no_stationary_prediction_with_its_reason(robot):
    """The robot's QLQG/LTR loop at R = 1e-6 (its final G is that of R = 1e-4): Eq. (35) gives less
    sigma_x2 than assumed at every sigma_x2 from 1e-9 to 1e-2 (checked here), so no fixed point has
    the load moving; the prediction had reported one at 7.9e-10 (N_c = 4.8e9) from rounding."""
    for sx in (1e-9, 1e-7, 1e-5, 1e-3, 1e-2):
        assert _ratio_with_compensator_solved(robot, 1e-6, sx) < 1.0, sx
    with pytest.raises(NoStationaryPrediction) as e:
        predict_loop(robot.plant, robot.G, robot.H, 1e-6, compensator_gain_function(robot, "qlqg"),
                     loop="QLQG/LTR")
    assert e.value.reason == "stuck"
    text = str(e.value)
    assert "the QLQG/LTR loop at R = 1e-06" in text and "load sticks" in text, text
    # the LQG/LTR loop at the same R has a fixed point: a crossing, the computed sigma above and below
    lqg = predict_loop(robot.plant, robot.lqg_ltr.G, robot.H, 1e-6, compensator_gain_function(robot, "lqg"))
    p = robot.plant
    side = [design.stationary_statistics(p, p.describing_gains([s]), robot.lqg_ltr.linear_gain, robot.lqg_ltr.G,
                                         robot.H, 1e-6).sigma_plant_inputs[0] / s
            for s in (lqg.sigma_x2 / 2, lqg.sigma_x2 * 2)]
    assert side[0] > 1 > side[1], side


def test_an_unstable_loop_is_refused_naming_the_loop_R_and_the_advice(stage_unstable_lqg):
    """Issue 27 item 7: the stage's LQG/LTR loop (linear_gain = 1) has no stationary covariance at the
    gains a fixed point would need; the error names the loop, the R, the sliding plant's eigenvalue
    and `--controllers qlqg`, where the solver's 'eigenvalue 13.9777+57.2937j' named neither."""
    from qlqg.studies.validation import ValidationError, predictions, short_R

    d = stage_unstable_lqg
    Rs = short_R(d)                             # qlqg run's: the largest, middle and smallest R
    with pytest.raises(ValidationError) as e:
        predictions(d, Rs)
    text = str(e.value)
    for part in ("the LQG/LTR loop at R = 0.1", "unstable on the sliding plant", "`--controllers qlqg`"):
        assert part in text, text
    # with left_out (qlqg run's short study) the QLQG/LTR points stay and the LQG/LTR ones are named
    left = []
    got = predictions(d, Rs, left_out=left)
    assert sorted(got) == sorted(("qlqg", r) for r in Rs)
    assert [(x["controller"], x["R"]) for x in left] == [("lqg", r) for r in Rs]
    assert all("LQG/LTR loop" in x["reason"] for x in left)
    from qlqg.report.method import _mc_lines                    # section 6.2 names them once, with the first reason
    settings = {"command": "zero-order-held", "step_size_s": 1e-3, "seeds": 2, "duration_s": 1.0, "warmup_s": 0.5,
                "batches_per_run": 4}
    lines = [ln for ln in _mc_lines({"validation": {"settings": settings, "points": [], "left_out": left}}, None)
             if ln.startswith("Left out")]
    assert lines == [f"Left out: LQG/LTR at R = 1e-01, 1e-04, 1e-07; the first: {left[0]['reason']}."], lines


def test_validate_refuses_the_unstable_loop_before_any_fmu_or_run(stage_unstable_lqg, tmp_path, capsys):
    from qlqg.cli import main

    design.write_design(stage_unstable_lqg, tmp_path / "design.json")
    out = tmp_path / "val"
    rc = main(["validate", "--design", str(tmp_path / "design.json"), "--build", str(tmp_path / "no-build"),
               "--out", str(out), "--no-progress", "--R", "1e-1,1e-7"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "LQG/LTR loop" in err and "--controllers qlqg" in err, err
    assert not out.exists()


def test_validate_refuses_an_integral_design_in_one_line_before_any_run(tmp_path, capsys):
    """Issue 27 item 6: the robot's integral design raised a ZeroDivisionError after 28 runs."""
    from qlqg.cli import main

    d = design.design(design.servo_plant(**ROBOT), integral=True, specs=False)
    design.write_design(d, tmp_path / "design.json")
    out = tmp_path / "val"
    rc = main(["validate", "--design", str(tmp_path / "design.json"), "--build", str(tmp_path / "no-build"),
               "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "is an integral design" in err and "not applicable" in err, err
    assert not out.exists()


def _runs(x2_rms, z2_rms, n=4):
    """Batch means of one run whose x2 and z2 have the given rms (constant batches: exact CIs)."""
    return {"m2_x2": [x2_rms ** 2] * n, "m2_z2": [z2_rms ** 2] * n, "a_plant": [0.3 * x2_rms ** 2] * n,
            "a_comp": [0.3 * z2_rms ** 2] * n, "zero_fraction": 0.9, "hist": [0] * 82, "n_samples": 100,
            "simulated_time_s": 1.5}


def test_a_point_without_a_prediction_prints_no_ratio(robot_predictions):
    """The robot's table printed '+252082513.4 %' against a degenerate prediction; now the point
    says why there is none and nothing is judged from it, while a predicted point keeps its number.
    A load that never moved (x2 = 0) has no simulated describing gain: null, not a division by 0."""
    from qlqg.report.method import _mc_table, _mc_verdict
    from qlqg.studies import montecarlo as mc
    from qlqg.studies.validation import _stats_of

    preds = {k: v for k, v in robot_predictions.items() if k[1] == 1e-6}
    specs = {k: [mc.RunSpec(controller=k[0], R=k[1], seed=0, duration=1.0, warmup=0.5, step_size=1e-3,
                            batches=4, sigma_ref=preds[k]["hist_scale"], phi=("linear", 1.0))] for k in preds}
    runs = {("qlqg", 1e-6): [_runs(2.3e-4, 1e-3)], ("lqg", 1e-6): [_runs(0.0, 1e-3)]}
    points = _stats_of(runs, preds, specs)
    q, l = points
    assert q["prediction"] == "stuck" and q["predicted"]["sigma_x2"] is None
    assert q["rel_error"]["sigma_x2"] is None and q["within_ci"]["sigma_x2"] is None
    assert l["simulated"]["describing_gain"]["mean"] is None        # 0/0: no gain of a load at rest
    table = "\n".join(_mc_table(points))
    row_q = next(r for r in table.splitlines() if r.startswith("| QLQG/LTR | 1e-06"))
    assert "none: the linearized load sticks" in row_q and "not judged" in row_q and "%" not in row_q.split("|")[5]
    row_l = next(r for r in table.splitlines() if r.startswith("| LQG/LTR | 1e-06"))
    assert "-100.0 %" in row_l                                      # predicted, and the load never moved
    assert "No stationary prediction of the QLQG/LTR loop at R = 1e-06: the statistically linearized load sticks" \
        in table
    assert "QLQG/LTR R = 1e-06" not in " ".join(_mc_verdict(points))


def test_a_loop_unstable_as_the_cosimulation_samples_it_asks_for_a_smaller_step(robot):
    """A servo of the box (N_G = 5.1, K_G = 2.8e4) raised 'the sampled loop with h=0.001 is unstable'
    from the short study, naming neither loop nor R; the robot at h = 0.5 s (spectral radius 1.36)
    shows the message now."""
    from qlqg.studies.validation import ValidationError, predictions

    with pytest.raises(ValidationError) as e:
        predictions(robot, [1e-4], ("qlqg",), step_size=0.5)
    text = str(e.value)
    for part in ("the QLQG/LTR loop co-simulated with h = 0.5 s at R = 0.0001", "spectral radius",
                 "choose a smaller --step-size"):
        assert part in text, text
    assert predictions(robot, [1e-4], ("qlqg",), step_size=0.2)[("qlqg", 1e-4)]["status"] == "ok"

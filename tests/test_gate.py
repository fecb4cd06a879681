"""The stability gate at design time (design.gate, design.qlqg.gate_baseline), issue 27 item 1.

The LQG/LTR baseline of a light-load servo (the issue's precision stage, J_L = 2e-3 kg.m2)
kept section 4.1's ``linear_gain = 1``: a load damping its compensator assumes but the plant
does not have while the load slides, so the loop diverged (+14.1 1/s) and the report judged
the paper's claims on 8e14 % overshoots. The checks here rebuild each loop from the plant's
matrices, independently of design.gate.
"""
import math

import numpy as np
import pytest

import design
from design import DesignError
from design.gate import GateResult, Regime, gate_model_compensator, loop_abscissa
from design.solvers import backward_error_bound

STAGE = dict(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02)
ROBOT = dict(J_m=4e-4, B_m=2e-3, N_G=120, K_G=3e5, J_L=6, T_c=5)


def sliding_loop(plant, G, H, linear_gain):
    """The LQG/LTR loop with the plant sliding (friction slope 0), written out from Eq. (36)-(38)."""
    A_p = plant.A0                                   # N(0): no incremental friction while sliding
    el = plant.elements[0]
    A_c = plant.A0 - linear_gain * np.outer(el.output_col, el.input_row) - plant.B @ G - H @ plant.C
    return np.block([[A_p, -plant.B @ G], [H @ plant.C, A_c]])


@pytest.fixture(scope="module")
def stage():
    return design.design(design.servo_plant(**STAGE), specs=False)


def test_the_paper_servo_keeps_the_papers_linear_gain():
    d = design.design(specs=False)
    assert d.lqg_ltr.linear_gain == 1.0 and d.lqg_ltr.linear_gain_source == "paper" and d.lqg_ltr.note is None
    assert d.stability["lqg"]["ok"] and d.stability["qlqg"]["ok"]


def test_the_stage_with_the_papers_gain_is_unstable_while_sliding():
    # the finding itself, from the matrices: section 4.1's gain 1 on J_L = 2e-3 diverges while sliding
    p = design.servo_plant(**STAGE)
    from design.ltr import control_gain
    G, _ = control_gain(p.N(1.0), p.B, p.C, 0.01)
    H = np.array([[1 / math.sqrt(0.008)], [0], [0], [0]])
    re = max(np.linalg.eigvals(sliding_loop(p, G, H, 1.0)).real)
    assert re == pytest.approx(14.1, abs=0.05)


def test_the_stage_baseline_is_scaled_to_the_plant_and_stable_while_sliding(stage):
    lq = stage.lqg_ltr
    assert lq.linear_gain_source == "scaled"
    mid = [op for op in stage.operating_points if float(op.R) == 1e-4][0]
    assert lq.linear_gain == float(mid.gains_plant[0])        # the describing gain at the middle R
    assert "section 4.1's 1" in lq.note and "sliding" in lq.note and "+14.1 1/s" in lq.note
    re = max(np.linalg.eigvals(sliding_loop(stage.plant, lq.G, stage.H, lq.linear_gain)).real)
    assert re < 0
    for op in stage.operating_points:                          # and at every operating point
        A = sliding_loop(stage.plant, lq.G, stage.H, lq.linear_gain)
        n = stage.plant.n
        el = stage.plant.elements[0]
        A[:n, :n] -= float(op.gains_plant[0]) * np.outer(el.output_col, el.input_row)
        assert max(np.linalg.eigvals(A).real) < 0, op.R
    assert stage.stability["lqg"]["ok"]


def test_a_given_linear_gain_that_fails_the_gate_is_refused_naming_it():
    with pytest.raises(DesignError, match=r"linear_gain = 1: the LQG/LTR loop is unstable .*sliding.*\+14\.1"):
        design.design(design.servo_plant(**STAGE), specs=False, linear_gain=1.0)


def test_a_given_linear_gain_that_passes_is_kept():
    d = design.design(design.servo_plant(**ROBOT), specs=False, linear_gain=2.0)
    assert d.lqg_ltr.linear_gain == 2.0 and d.lqg_ltr.linear_gain_source == "given"


def test_the_gate_goes_to_design_json_and_back(stage, tmp_path):
    path = design.write_design(stage, tmp_path / "d.json")
    back = design.read_design(path)
    assert back.lqg_ltr.linear_gain_source == "scaled" and back.lqg_ltr.note == stage.lqg_ltr.note
    assert back.stability == stage.stability
    names = [r["name"] for r in back.stability["lqg"]["regimes"]]
    assert names[:2] == ["sliding", "stuck"] and len(names) == 2 + len(stage.operating_points)


def test_regime_verdicts_and_tolerance():
    # a marginal mode (an integrator the loop does not move) is not unstable; a growth is
    A = np.diag([-1.0, 0.0])
    re, tol = loop_abscissa(A)
    assert re == 0.0 and tol == pytest.approx(backward_error_bound(2) * 1.0)
    marginal = Regime("stuck", re, tol, True, tol)
    assert not marginal.unstable and marginal.ok and "marginal" in marginal.text()
    bad = Regime("sliding", 14.1, 1e-12, True, 1e-12)
    assert bad.unstable and not bad.ok and "+14.1 1/s (unstable)" in bad.text()
    slow = Regime("sliding", 0.0115, 1e-12, False, math.log(2) * 11.18 / 4)   # a transit regime
    assert slow.unstable and slow.ok and "e-folds in 87 s" in slow.text()
    g = GateResult("LQG/LTR", (marginal, bad))
    assert not g.ok and g.failing == (bad,) and "1 of its 2 regimes (sliding)" in g.message()
    assert loop_abscissa(np.array([[np.nan]]))[0] == math.inf


def test_qlqg_transit_regimes_gate_only_a_fast_growth():
    # the QLQG/LTR compensator's slope follows the estimated speed: sliding fast (slope 0) is a
    # regime it passes through, gated only for a growth within the settling time 4 / w_c
    d = design.design(specs=False)
    g = gate_model_compensator(d.plant, d.G, d.H, d.operating_points, kind="qlqg", slope_at_rest=1e4,
                               crossover_rad_s=d.tfl.crossover_rad_s)
    sliding = g.regimes[0]
    assert sliding.name == "sliding" and not sliding.gates
    assert sliding.limit == pytest.approx(math.log(2) * d.tfl.crossover_rad_s / 4)
    assert all(r.gates for r in g.regimes[2:])


def test_a_design_of_one_operating_point_is_refused_by_build_and_run_in_one_line(tmp_path, capsys):
    # one R gives no relation N_c(sigma) for the IRIDF: the build failed deep in the FMU model
    # ("design.json has no 'x'"); now build and run refuse it up front, naming R
    from qlqg.cli import main
    plant = tmp_path / "p.toml"
    plant.write_text("[design]\nR = [1e-4]\n", encoding="utf-8")
    assert main(["design", "--plant", str(plant), "--out", str(tmp_path / "d.json")]) == 0
    capsys.readouterr()
    assert main(["build", "--design", str(tmp_path / "d.json"), "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no IRIDF table" in err[0] and "[design] R" in err[0], err
    assert main(["run", "--plant", str(plant), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no IRIDF table" in err[0], err
    assert not (tmp_path / "r").exists()


def test_the_report_says_the_baseline_is_scaled(stage):
    # the console and design.json said linear_gain was scaled; report.md never did (review of issue 27)
    from qlqg.report.plant import baseline_lines, design_lines, other_options

    top = "\n".join(baseline_lines(stage))
    assert "**The LQG/LTR baseline is not section 4.1's**" in top and stage.lqg_ltr.note in top
    assert f"| LQG/LTR linear gain (section 4.1) | {stage.lqg_ltr.linear_gain:.4g} (scaled) |" in design_lines(stage)
    assert baseline_lines(design.design(specs=False)) == []
    given = design.design(design.servo_plant(**ROBOT), specs=False, linear_gain=2.0)
    assert "linear_gain = 2.0 (paper: 1.0)" in other_options(given)


def test_a_soft_heavy_undamped_corner_passes_with_a_final_g_that_holds_everywhere():
    # review of issue 27: J_m 1e-3, B_m 0, N_G 300, K_G 500, J_L 10, T_c 10 (a corner of the box) was
    # refused: the LQG/LTR loop slides at +0.03 1/s for every linear_gain (an e-fold in 32 s, a regime
    # a move passes through), and the middle operating point's G is unstable at R = 0.1 (+0.65 1/s)
    from qlqg.report.plant import baseline_lines

    p = design.servo_plant(J_m=1e-3, B_m=0.0, N_G=300, K_G=500, J_L=10, T_c=10)
    d = design.design(p, specs=False)
    sliding = d.stability["lqg"]["regimes"][0]
    assert sliding["name"] == "sliding" and sliding["unstable"] and sliding["ok"]
    assert sliding["re_max"] < math.log(2) * d.tfl.crossover_rad_s / 4
    assert d.gain_rule == {"rule": "operating_point", "R": 1e-3}
    assert "instead of the rule's R = 0.0001" in d.stability["gain_note"] and "+0.646 1/s" in d.stability["gain_note"]
    # every operating point's loop with this G, rebuilt here: stable
    for op in d.operating_points:
        A = np.block([[p.N(op.gains_plant), -p.B @ d.G], [d.H @ p.C, p.N(op.gains_compensator) - p.B @ d.G - d.H @ p.C]])
        assert max(np.linalg.eigvals(A).real) < 0, op.R
    assert "final G is not the gain rule's own" in "\n".join(baseline_lines(d))

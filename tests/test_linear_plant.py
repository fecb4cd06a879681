"""A linear plant (T_c = 0) is a valid design, and a plant file's numbers must be numbers.

Issue 9, item 6: with T_c = 0 the describing gain of the Coulomb element is 0 at
every sigma, so the quasi-linear iteration degenerates to the LQG/LTR design of the
plant itself (N = A0), the compensator's element is the zero function, and both
compensator FMUs build and run it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import design
from qlqg.cli import main
from design import iridf
from design.ltr import control_gain


@pytest.fixture(scope="module")
def linear_design():
    return design.design(design.servo_plant(T_c=0.0))


def test_linear_plant_degenerates_to_lqg_ltr(linear_design):
    d = linear_design
    p = d.plant
    assert p.parameters["T_c"] == 0.0
    G_ltr, _ = control_gain(p.N(0.0), p.B, p.C, d.options.rho)      # Eq. (15) on N = A0
    assert len(d.operating_points) == 7
    for op in d.operating_points:
        assert np.all(op.gains_plant == 0.0) and np.all(op.gains_compensator == 0.0)
        np.testing.assert_allclose(op.G, G_ltr, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.G, G_ltr, rtol=1e-9, atol=1e-12)
    assert np.all(d.relation[0]["N_c"] == 0.0)
    # the IRIDF table of a zero element is the zero function, and its RIDF is 0
    (x, f), = d.nonlinearity
    assert x[0] == 0.0 and x[-1] > 0 and np.all(f == 0.0)
    assert np.all(iridf.table_ridf(x, f, d.relation[0]["sigma_z2"]) == 0.0)
    # and it round-trips through design.json
    assert design.design_from_dict(d.to_dict()) == d


def test_zero_relation_gives_the_zero_table_and_a_mixed_one_is_refused():
    x, f = iridf.synthesize([0.1, 1.0, 10.0], [0.0, 0.0, 0.0])
    assert x.tolist() == [0.0, 30.0] and f.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="N must be positive"):
        iridf.synthesize([0.1, 1.0], [0.0, 0.5])


def test_cli_designs_a_linear_plant(tmp_path, capsys):
    plant = tmp_path / "linear.toml"
    plant.write_text("[plant]\nT_c = 0\n")
    out = tmp_path / "d.json"
    assert main(["design", "--plant", str(plant), "--out", str(out)]) == 0
    assert design.read_design(out).plant.elements[0].params["T_c"] == 0.0
    assert "linear plant" in capsys.readouterr().out


@pytest.mark.parametrize("text, words", [
    ('[plant]\nT_c = "0.2"\n', ["T_c", "'0.2'", "number"]),
    ('J_L = "0.05"\n', ["J_L", "'0.05'", "number"]),
    ('[plant]\nJ_L = true\n', ["J_L", "True", "number"]),
    ('[plant]\nT_c = -0.1\n', ["T_c", ">= 0"]),
])
def test_plant_file_values_must_be_numbers(tmp_path, capsys, text, words):
    plant = tmp_path / "bad.toml"
    plant.write_text(text)
    out = tmp_path / "d.json"
    assert main(["design", "--plant", str(plant), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err
    assert not out.exists()


def test_string_in_a_numeric_model_element_is_refused(tmp_path, capsys):
    p = design.servo_plant().to_dict()
    p["elements"][0]["params"]["T_c"] = "0.1"
    import json
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"model": p}))
    assert main(["design", "--plant", str(f), "--out", str(tmp_path / "d.json")]) == 1
    err = capsys.readouterr().err
    assert "T_c" in err and "'0.1'" in err and "number" in err


def test_linear_compensators_build_and_run(linear_design, plant_fmu_path, tmp_path):
    """Both compensator FMUs of the linear design run against Plant.fmu with T_c = 0.

    The loop is linear, so y/r is the same for every step amplitude, and it equals the
    monolithic reference (qlqg.cosim.reference) of the same linear plant.
    """
    from qlqg.artefacts.build import build_controllers
    from qlqg.cosim.master import simulate
    from qlqg.cosim.reference import simulate_reference

    design.write_design(linear_design, tmp_path / "design.json")
    fmus = build_controllers(tmp_path / "design.json", tmp_path)
    for key, name in (("qlqg", "Controller"), ("lqg", "ControllerLQG")):
        ys = {}
        for deg in (0.5, 50.0):
            res = simulate(controller=fmus[name], plant=plant_fmu_path, step_deg=deg, stop_time=1.0,
                           parameters={"Plant.T_c": 0.0})
            assert np.all(np.isfinite(res["y"]))
            ys[deg] = res["y"] / math.radians(deg)
        np.testing.assert_allclose(ys[0.5], ys[50.0], rtol=0, atol=1e-9)   # a linear loop
        ref = simulate_reference(linear_design, key, step_deg=5.0, stop_time=1.0,
                                 plant_parameters={"T_c": 0.0})
        assert np.max(np.abs(ys[0.5] - ref["y"] / math.radians(5.0))) <= 0.01
        assert abs(ys[0.5][-1] - 1.0) < 0.05          # the plant's integrator: no steady-state error


def _experiment(controller, deg, ss, overshoot=0.0, settle=0.4):
    from types import SimpleNamespace

    t = np.linspace(0.0, 2.0, 2001)
    r = np.full_like(t, math.radians(deg))
    y = r * (1.0 - ss) * (1.0 - np.exp(-t / 0.1))
    # the metrics qlqg.studies.experiments computes, as the report reads them (peak: max y/r)
    return SimpleNamespace(controller=controller, amplitude_deg=deg, time=t, r=r, y=y,
                           metrics={"overshoot_pct": overshoot, "steady_state_error": ss,
                                    "settling_time_s": settle, "settling_time_own_s": settle,
                                    "peak": max(1.0 + overshoot / 100.0, float(np.max(y / r)))})


def _claim(lines, start):
    row, = [ln for ln in lines if ln.startswith(f"| {start}")]
    return row


def test_claims_for_a_linear_plant_say_what_its_responses_show(linear_design):
    """The claims table of `qlqg run --plant` for T_c = 0 (no stiction, both loops settle).

    Without a dead band the steady-state error row does not call an error of 1e-6 "beyond
    the dead band 0 deg", and "QLQG/LTR keeps the performance where LQG/LTR loses it" is not
    counted as holding when the LQG/LTR loop loses nothing at small input."""
    from qlqg.report.plant import claims_lines

    exps = [_experiment("qlqg", a, 1e-6) for a in (0.5, 5, 50)] + \
        [_experiment("lqg", a, -2e-6, overshoot=5.0) for a in (0.5, 5, 50)]
    lines = claims_lines(linear_design, exps)
    ss = _claim(lines, "QLQG/LTR: no steady-state error")
    assert "beyond" not in ss and "within" not in ss and ss.endswith("| yes |"), ss
    assert "no stiction dead band" in ss, ss
    keeps = _claim(lines, "QLQG/LTR keeps the performance")
    assert "| yes |" not in keeps and "**no**" not in keeps and "not judged" in keeps, keeps
    # with friction: the dead band is stated, and a loop that loses performance is judged
    d = design.design(design.servo_plant(T_c=0.2, J_L=0.08), design.DesignOptions(R=(1e-2, 1e-4, 1e-6)))
    exps = [_experiment("qlqg", a, 1e-4) for a in (0.5, 5, 50)] + \
        [_experiment("lqg", a, e) for a, e in ((0.5, 0.6), (5, 0.02), (50, 0.001))]
    lines = claims_lines(d, exps)
    assert "within the dead band" in _claim(lines, "QLQG/LTR: no steady-state error")
    assert _claim(lines, "QLQG/LTR keeps the performance").endswith("| yes |")
    # in percent, as the metrics table above it (issue 10's unit)
    assert "| +0.01 %, +0.01 %, +0.01 %;" in _claim(lines, "QLQG/LTR: no steady-state error")
    assert "| +60.00 %, +2.00 %, +0.10 % |" in _claim(lines, "LQG/LTR: a steady-state error")
    assert "QLQG/LTR 0.01 %, LQG/LTR 60.00 %" in _claim(lines, "QLQG/LTR keeps the performance")


@pytest.mark.parametrize("model,words", [
    ('A0 = [["0", 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, 0]]\n', ["A0", "'0'"]),
    ('A0 = [[true, 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, 0]]\n', ["A0", "True"]),
    ('A0 = [[0, 1], [0, -1]]\nB = [[0], ["1"]]\nC = [[1, 0]]\n', ["B", "'1'"]),
    ('A0 = [[0, 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, false]]\n', ["C", "False"]),
    ('A0 = [[0, 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, 0]]\nelements = [{kind = "coulomb", '
     'params = {T_c = 0.1}, input_row = ["0", 1], output_col = [0, 1]}]\n', ["input_row", "'0'"]),
])
def test_string_or_boolean_in_a_model_matrix_is_refused(tmp_path, capsys, model, words):
    """A TOML string or boolean where a number of [model] belongs is refused naming it (was read
    as the number: "0" -> 0, true -> 1), before the design runs; nothing is written."""
    f = tmp_path / "m.toml"
    f.write_text("[model]\n" + model)
    out = tmp_path / "o" / "d.json"
    assert main(["design", "--plant", str(f), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words) and "number" in err, err
    assert not out.parent.exists()


def test_string_in_a_given_gain_is_refused(tmp_path, capsys):
    f = tmp_path / "g.toml"
    f.write_text('[design]\nR = [1e-2, 1e-4]\ngain_rule = {rule = "given", G = [10, "0.03", 9.5, 0.0015]}\n')
    out = tmp_path / "o" / "d.json"
    assert main(["design", "--plant", str(f), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "G" in err and "'0.03'" in err and "number" in err, err
    assert not out.parent.exists()

"""Plant description (design.plant): the servo, N(sigma), validation, plant files."""
import json

import numpy as np
import pytest

import design
from design import DesignError, Element, Plant, servo_plant
from design.io import load_plant_file
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices


def test_servo_default_is_section_3_with_coulomb_on_x2():
    p = servo_plant()
    A0, B, C, c_f, e_f = servo_matrices(*(SERVO_DEFAULTS[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")))
    assert np.array_equal(p.A0, A0) and np.array_equal(p.B, B) and np.array_equal(p.C, C)
    (el,) = p.elements
    assert el.kind == "coulomb" and el.params == {"T_c": 0.1}
    assert np.array_equal(el.input_row, [0, 1, 0, 0])
    assert el.output_col[1] == pytest.approx(1 / 0.0426)
    assert p.parameters == SERVO_DEFAULTS


def test_N_is_eq_36():
    p = servo_plant()
    Nc = 0.37
    N = p.N(Nc)
    J_m, B_m, N_G, K_G, J_L = 1.42e-5, 2e-4, 100.0, 6000.0, 0.0426
    expected = np.array([[0, 1, 0, 0],
                         [0, -Nc / J_L, K_G / J_L, 0],
                         [0, -1, 0, 1 / N_G],
                         [0, 0, -K_G / (J_m * N_G), -B_m / J_m]])
    np.testing.assert_allclose(N, expected, rtol=1e-15)


def test_element_gain_is_coulomb_ridf():
    el = servo_plant().elements[0]
    assert el.gain(0.5) == pytest.approx(np.sqrt(2 / np.pi) * 0.1 / 0.5, rel=1e-14)


def test_parameters_change_the_plant():
    p = servo_plant(J_L=0.05, T_c=0.2)
    assert p.elements[0].params["T_c"] == 0.2
    assert p.A0[1, 2] == pytest.approx(6000.0 / 0.05)


@pytest.mark.parametrize("kw, words", [
    ({"J_m": -1e-5}, ["J_m", "> 0"]),
    ({"K_G": 0.0}, ["K_G", "> 0"]),
    ({"T_c": float("nan")}, ["T_c"]),
    ({"J_L": "heavy"}, ["J_L", "number"]),
    ({"B_m": True}, ["B_m", "number"]),
    ({"J_x": 1.0}, ["unknown", "J_x"]),
])
def test_bad_servo_parameter_is_named(kw, words):
    with pytest.raises(DesignError) as exc:
        servo_plant(**kw)
    for w in words:
        assert w in str(exc.value)


def test_bad_shapes_are_named():
    p = servo_plant()
    with pytest.raises(DesignError, match="A0 must be square"):
        Plant(np.zeros((4, 3)), p.B, p.C, p.elements)
    with pytest.raises(DesignError, match="B must have n = 4 rows"):
        Plant(p.A0, np.ones((3, 1)), p.C, p.elements)
    with pytest.raises(DesignError, match="C must have n = 4 columns"):
        Plant(p.A0, p.B, np.ones((1, 5)), p.elements)
    with pytest.raises(DesignError, match="element 0 input_row"):
        Plant(p.A0, p.B, p.C, [Element("coulomb", {"T_c": 0.1}, [0, 1, 0], [0, 1, 0, 0])])
    with pytest.raises(DesignError, match="unknown element kind"):
        Plant(p.A0, p.B, p.C, [Element("backlash", {}, [0, 1, 0, 0], [0, 1, 0, 0])])
    with pytest.raises(DesignError, match="T_c"):
        Plant(p.A0, p.B, p.C, [{"kind": "coulomb", "params": {}, "input_row": [0, 1, 0, 0],
                                "output_col": [0, 1, 0, 0]}])


def test_not_stabilizable_and_not_detectable_are_named():
    p = servo_plant()
    # An input that reaches no state leaves the free integrator (s = 0) uncontrollable.
    with pytest.raises(DesignError, match="not stabilizable.*s = 0"):
        Plant(p.A0, np.zeros((4, 1)), p.C, p.elements)
    # Measuring only the motor speed cannot see the load angle (the free integrator).
    with pytest.raises(DesignError, match="not detectable.*s = 0"):
        Plant(p.A0, p.B, [[0, 0, 0, 1.0]], p.elements)


def test_general_plant_with_saturation_element():
    A0 = [[0, 1], [0, -1.0]]
    p = Plant(A0, [[0], [1.0]], [[1.0, 0]],
              [{"kind": "saturation", "params": {"delta": 0.5}, "input_row": [0, 1], "output_col": [0, 1]}])
    np.testing.assert_allclose(p.N(0.25), [[0, 1], [0, -1.25]])


def test_plant_files_json_and_toml(tmp_path):
    j = tmp_path / "p.json"
    j.write_text(json.dumps({"plant": {"T_c": 0.3, "N_G": 50}}))
    t = tmp_path / "p.toml"
    t.write_text("J_L = 0.06\nT_c = 0.15\n\n[design]\nrho = 0.02\n")
    pj, oj = load_plant_file(j)
    pt, ot = load_plant_file(t)
    assert pj.parameters["T_c"] == 0.3 and pj.A0[2, 3] == pytest.approx(1 / 50) and oj is None
    assert pt.parameters["J_L"] == 0.06 and pt.elements[0].params["T_c"] == 0.15
    assert ot.rho == 0.02


def test_plant_file_round_trips_the_numeric_model(tmp_path):
    p = servo_plant(T_c=0.2)
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"model": p.to_dict()}))
    q, _ = load_plant_file(f)
    assert q.to_dict() == p.to_dict()


@pytest.mark.parametrize("name, text, words", [
    ("bad.toml", "T_c = -0.1\n", ["T_c", ">= 0"]),
    ("bad.json", '{"plant": {"J_mm": 1}}', ["J_mm"]),
    ("bad.json", "{not json", ["cannot be parsed"]),
    ("bad.yaml", "T_c: 1", [".json or .toml"]),
    ("bad.toml", "[design]\nrho = 0\n", ["rho", "> 0"]),
])
def test_bad_plant_files_are_named(tmp_path, name, text, words):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(DesignError) as exc:
        load_plant_file(f)
    for w in words:
        assert w in str(exc.value)


def test_missing_plant_file():
    with pytest.raises(DesignError, match="cannot read plant file"):
        load_plant_file("/nonexistent/plant.toml")


def test_public_api_exports():
    for name in ("design", "servo_plant", "Plant", "DesignError", "write_design", "read_design",
                 "solve_operating_point", "design_tfl", "control_gain", "stationary_statistics"):
        assert hasattr(design, name)

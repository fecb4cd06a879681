"""design.json (design.io): contract keys, round trip, atomic write, no NaN."""
import json
import math

import numpy as np
import pytest

import design
from design import DesignError, read_design, write_design
from design.io import design_from_dict, design_to_dict


@pytest.fixture(scope="module")
def d():
    return design.design(R=(1e-1, 1e-4, 1e-7))


def test_contract_keys(d):
    j = design_to_dict(d)
    assert j["schema"] == "qlqg-design/1"
    assert set(j["plant"]) == {"J_m", "B_m", "N_G", "K_G", "J_L", "T_c"}
    assert set(j["model"]) == {"A0", "B", "C", "elements"}
    el = j["model"]["elements"][0]
    assert el["kind"] == "coulomb" and el["params"] == {"T_c": 0.1}
    assert el["input_row"] == [0, 1, 0, 0] and el["output_col"][1] == pytest.approx(1 / 0.0426)
    assert len(j["filter_gain"]) == 4
    assert {"L", "mu", "crossover_rad_s"} <= set(j["tfl"])
    assert {"rho", "linear_gain", "control_gain"} <= set(j["lqg_ltr"]) and len(j["lqg_ltr"]["control_gain"]) == 4
    q = j["qlqg_ltr"]
    assert {"W", "V", "operating_points", "gain_rule", "control_gain", "describing_relation",
            "nonlinearity"} <= set(q)
    op = q["operating_points"][0]
    assert {"R", "control_gain", "describing_gain", "sigma", "iterations"} <= set(op)
    assert set(op["describing_gain"]) == {"plant", "compensator"}
    assert isinstance(op["describing_gain"]["plant"], float)
    assert {"x2", "z2"} <= set(op["sigma"])
    assert q["nonlinearity"]["x"][0] == 0 and len(q["nonlinearity"]["x"]) == len(q["nonlinearity"]["f"])
    for spec in j["specs"].values():
        assert {"value", "bound", "pass"} <= set(spec)
    json.dumps(j, allow_nan=False)


def test_write_read_round_trip(d, tmp_path):
    path = write_design(d, tmp_path / "sub" / "design.json")
    e = read_design(path)
    assert e == d
    assert design_to_dict(e) == design_to_dict(d)
    np.testing.assert_array_equal(e.G, d.G)
    assert e.operating_points[1].statistics.sigma_z[1] == d.operating_points[1].statistics.sigma_z[1]
    assert [p.name for p in tmp_path.joinpath("sub").iterdir()] == ["design.json"]   # no temp left


def test_a_design_that_differs_is_not_equal(d):
    j = design_to_dict(d)
    j["qlqg_ltr"]["control_gain"][1] += 1e-12
    assert design_from_dict(j) != d


def test_nan_is_never_written(d, tmp_path):
    j = design_to_dict(d)
    j["qlqg_ltr"]["control_gain"][0] = math.nan
    bad = design_from_dict(j)
    target = tmp_path / "design.json"
    target.write_text("previous")
    with pytest.raises(DesignError, match="non-finite"):
        write_design(bad, target)
    assert target.read_text() == "previous"                # old file untouched
    assert [p.name for p in tmp_path.iterdir()] == ["design.json"]


@pytest.mark.parametrize("text, word", [
    ('{"schema": "qlqg-design/0"}', "schema"),
    ("{broken", "not valid JSON"),
    ('{"schema": "qlqg-design/1", "model": {"A0": [[0]], "B": [[1]], "C": [[1]]}}', "missing key"),
    ('{"schema": "qlqg-design/1", "x": NaN}', "not valid JSON"),
])
def test_bad_design_files(tmp_path, text, word):
    f = tmp_path / "design.json"
    f.write_text(text)
    with pytest.raises(DesignError, match=word):
        read_design(f)


def test_atomic_path_replaces_on_success_and_keeps_the_old_file_on_failure(tmp_path):
    import os
    import stat

    from design.io import atomic_path

    target = tmp_path / "sub" / "out.txt"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.exists() and not target.exists()
        tmp.write_text("one", encoding="utf-8")
    assert target.read_text(encoding="utf-8") == "one"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask

    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            tmp.write_text("half", encoding="utf-8")
            raise RuntimeError("boom")
    assert target.read_text(encoding="utf-8") == "one"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.txt"]   # no temp left

    with pytest.raises(ValueError, match="must name a file"):
        with atomic_path(""):
            pass

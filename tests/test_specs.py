"""Own spec bounds: the plant file's [specs] table (design.specs.SpecBounds), design.json, the console.

The bounds of specs 2-4 default to the paper's (section 3). A [specs] table sets them; the
design checks them, design.json keeps them (an older design.json without them reads with the
paper's), and `qlqg design` says at which operating point a spec fails.
"""
from __future__ import annotations

import json
import math

import pytest

import design
from qlqg.cli import main
from design import DesignError
from design.io import design_from_dict, design_to_dict, load_plant_file, read_design, write_design
from design.specs import PAPER_SPEC_BOUNDS, SpecBounds
from plant_files import write as write_plant_file

R3 = (1e-1, 1e-4, 1e-7)
PLANT = "[plant]\nT_c = 0.1\n"


_file = write_plant_file


def test_defaults_are_the_papers_bounds():
    b = SpecBounds()
    assert b == PAPER_SPEC_BOUNDS and b.is_paper()
    assert b.crossover_band == (8.0, 12.5)
    assert (b.sensitivity_bound_dB, b.sensitivity_up_to_rad_s) == (-20.0, 1.0)
    assert (b.complementary_sensitivity_bound_dB, b.complementary_sensitivity_from_rad_s) == (-20.0, 100.0)
    assert design.DesignOptions().spec_bounds == PAPER_SPEC_BOUNDS


def test_specs_table_in_toml_and_json(tmp_path):
    toml = _file(tmp_path, PLANT + "[specs]\ncrossover_min_rad_s = 20\ncrossover_max_rad_s = 50\n"
                 "sensitivity_bound_dB = -10\n")
    _, options = load_plant_file(toml)
    b = options.spec_bounds
    assert b.crossover_band == (20.0, 50.0) and b.sensitivity_bound_dB == -10.0
    assert b.complementary_sensitivity_bound_dB == -20.0          # not given: the paper's
    js = _file(tmp_path, json.dumps({"plant": {"T_c": 0.1}, "design": {"rho": 0.02},
                                     "specs": {"complementary_sensitivity_from_rad_s": 200}}), "p.json")
    _, options = load_plant_file(js)
    assert options.rho == 0.02 and options.spec_bounds.complementary_sensitivity_from_rad_s == 200.0
    _, options = load_plant_file(_file(tmp_path, PLANT))
    assert options is None                                          # no [design], no [specs]


@pytest.mark.parametrize("line, key", [
    ("sensitivity_bound_dB = 20", "sensitivity_bound_dB"),                 # wrong sign
    ("sensitivity_bound_dB = 0.1", "sensitivity_bound_dB"),                # a magnitude, not dB
    ("complementary_sensitivity_bound_dB = 0", "complementary_sensitivity_bound_dB"),
    ("crossover_min_rad_s = 12.5", "crossover_min_rad_s"),                 # min >= max (12.5)
    ("crossover_min_rad_s = 0", "crossover_min_rad_s"),
    ("crossover_max_rad_s = -3", "crossover_max_rad_s"),
    ("sensitivity_up_to_rad_s = 0", "sensitivity_up_to_rad_s"),
    ("complementary_sensitivity_from_rad_s = -100", "complementary_sensitivity_from_rad_s"),
    ("complementary_sensitivity_from_rad_s = 1e6", "complementary_sensitivity_from_rad_s"),  # off the grid
    ('sensitivity_bound_dB = "-20"', "sensitivity_bound_dB"),              # not a number
    ("crossover_max_rad_s = true", "crossover_max_rad_s"),
    ("crossover_maximum = 12", "crossover_maximum"),                       # unknown key
    ("crossover_rad_s = 10", "crossover_rad_s"),                           # a [design] key, not a spec
])
def test_bad_specs_are_refused_naming_the_key(tmp_path, line, key):
    path = _file(tmp_path, PLANT + "[specs]\n" + line + "\n")
    with pytest.raises(DesignError, match=key) as info:
        load_plant_file(path)
    assert "[specs]" in str(info.value) and str(path) in str(info.value)


def test_specs_must_be_a_table_and_not_in_design(tmp_path):
    with pytest.raises(DesignError, match=r"\[specs\] must be a table"):
        load_plant_file(_file(tmp_path, "specs = 3\n[plant]\nT_c = 0.1\n"))
    with pytest.raises(DesignError, match=r"\[specs\] table"):
        load_plant_file(_file(tmp_path, PLANT + "[design]\nspec_bounds = {crossover_min_rad_s = 1}\n"))


def test_nan_bound_is_refused():
    with pytest.raises(DesignError, match="sensitivity_bound_dB must be a finite number"):
        SpecBounds(sensitivity_bound_dB=math.nan)


@pytest.fixture(scope="module")
def paper():
    return design.design(R=R3)


def _per(d, name):
    return {float(row["R"]): row for row in d.specs[name]["per_operating_point"]}


def test_own_specs_decide_pass_and_fail(paper):
    """Bounds placed between the paper-bounds design's own computed values pass and fail as placed."""
    cross = _per(paper, "crossover")
    w_mid, w_small = cross[1e-4]["value"], cross[1e-7]["value"]
    assert w_small < w_mid               # the friction's gain lowers the crossover at small input
    s_worst = paper.specs["sensitivity"]["value"]
    bounds = SpecBounds(crossover_min_rad_s=0.5 * (w_small + w_mid), crossover_max_rad_s=2.0 * w_mid,
                        sensitivity_bound_dB=s_worst / 2.0 if s_worst < 0 else -1e-3)
    d = design.design(R=R3, spec_bounds=bounds)
    assert d.options.spec_bounds == bounds
    c = _per(d, "crossover")
    assert c[1e-4]["pass"] and not c[1e-7]["pass"] and not d.specs["crossover"]["pass"]
    assert d.specs["crossover"]["bound"] == list(bounds.crossover_band)
    assert d.specs["crossover"]["worst_R"] == 1e-7
    assert d.specs["sensitivity"]["pass"] and d.specs["sensitivity"]["bound"] == bounds.sensitivity_bound_dB
    # a band that holds every computed crossover passes everywhere
    lo = min(r["value"] for r in c.values())
    hi = max(r["value"] for r in c.values())
    d2 = design.design(R=R3, spec_bounds={"crossover_min_rad_s": lo / 2, "crossover_max_rad_s": 2 * hi})
    assert d2.specs["crossover"]["pass"]


def test_spec_bands_move_with_the_frequencies(paper):
    """Spec 4 from a higher frequency: the band starts there, and the bound is the design's."""
    d = design.design(R=R3, spec_bounds={"complementary_sensitivity_from_rad_s": 1000.0,
                                         "complementary_sensitivity_bound_dB": -30.0})
    t = d.specs["complementary_sensitivity"]
    assert t["band_rad_s"][0] == 1000.0 and t["bound"] == -30.0
    # the maximum over a sub-band of the same grid cannot exceed the maximum over the band
    assert t["value"] <= paper.specs["complementary_sensitivity"]["value"]


def test_design_json_round_trip_keeps_the_bounds(tmp_path):
    bounds = SpecBounds(crossover_min_rad_s=5.0, crossover_max_rad_s=30.0, sensitivity_up_to_rad_s=0.5)
    d = design.design(R=(1e-2, 1e-4), spec_bounds=bounds)
    path = write_design(d, tmp_path / "design.json")
    data = json.loads(path.read_text())
    assert data["options"]["spec_bounds"] == bounds.to_dict()
    back = read_design(path)
    assert back == d and back.options.spec_bounds == bounds


def test_old_design_json_without_bounds_reads_with_the_papers(paper):
    data = design_to_dict(paper)
    del data["options"]["spec_bounds"]
    back = design_from_dict(data)
    assert back.options.spec_bounds == PAPER_SPEC_BOUNDS
    assert back.specs == paper.specs


def test_console_names_the_operating_point_of_a_failing_spec(tmp_path, capsys, paper):
    """`qlqg design` prints the value at the operating point of G (R = 1e-4) and the worst one
    with its R; the bound is placed between the two computed crossovers."""
    cross = _per(paper, "crossover")
    w_mid, w_small = cross[1e-4]["value"], cross[1e-7]["value"]
    lo = 0.5 * (w_small + w_mid)
    plant = _file(tmp_path, PLANT + "[design]\nR = [1e-1, 1e-4, 1e-7]\n"
                  f"[specs]\ncrossover_min_rad_s = {lo!r}\ncrossover_max_rad_s = {2 * w_mid!r}\n")
    assert main(["design", "--plant", str(plant), "--out", str(tmp_path / "d.json")]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "spec crossover" in ln)
    # the verdict over the operating points first, so that a pass at G's point does not read as
    # a contradiction of the FAIL (issue 27 item 17)
    assert " FAIL at 1 of 3 operating points: " in line
    assert f"at the operating point of G, R = 0.0001: {w_mid:.4g} rad/s (holds there)" in line
    assert " pass" not in line
    assert f"worst at R = 1e-07: {w_small:.4g} rad/s" in line
    assert "fails at R = 1e-07" in line and "fails at R = 0.0001" not in line
    assert f"bound {lo:.4g} ... {2 * w_mid:.4g} rad/s" in line
    assert read_design(tmp_path / "d.json").options.spec_bounds.crossover_min_rad_s == lo


def test_console_refuses_bad_specs_naming_the_key(tmp_path, capsys):
    plant = _file(tmp_path, PLANT + "[specs]\nsensitivity_bound_dB = 20\n")
    assert main(["design", "--plant", str(plant), "--out", str(tmp_path / "d.json")]) == 1
    err = capsys.readouterr().err
    assert "sensitivity_bound_dB" in err and "Traceback" not in err
    assert not (tmp_path / "d.json").exists()


# ------------------------------------------------------------------ figures and report
OWN = SpecBounds(crossover_min_rad_s=5.0, crossover_max_rad_s=30.0, sensitivity_bound_dB=-12.0,
                 sensitivity_up_to_rad_s=0.5, complementary_sensitivity_bound_dB=-30.0,
                 complementary_sensitivity_from_rad_s=300.0)


@pytest.fixture(scope="module")
def own():
    return design.design(R=R3, spec_bounds=OWN)


def test_figures_draw_the_designs_own_bounds(own, tmp_path):
    import numpy as np

    from qlqg.report import figures as F

    w = np.logspace(-2, 4, 200)
    fig = F.fig_specs(own, tmp_path / "s.png", w)
    axS, axT = fig.axes[:2]
    s3 = next(ln for ln in axS.get_lines() if ln.get_label().startswith("spec 3"))
    s4 = next(ln for ln in axT.get_lines() if ln.get_label().startswith("spec 4"))
    assert list(s3.get_ydata()) == [-12.0, -12.0] and s3.get_xdata()[-1] == 0.5
    assert list(s4.get_ydata()) == [-30.0, -30.0] and s4.get_xdata()[0] == 300.0
    assert "own bounds" in fig._suptitle.get_text()
    for fig in (F.fig05(own, tmp_path / "5.png", w), F.fig12(own, tmp_path / "12.png", w)):
        bands = [p for p in fig.axes[0].patches if p.get_label().startswith("spec 2")]
        assert len(bands) == 1
        b = bands[0]          # a Rectangle (matplotlib >= 3.9) or a Polygon
        x = [b.get_x(), b.get_x() + b.get_width()] if hasattr(b, "get_width") else np.asarray(b.get_xy())[:, 0]
        assert min(x) == 5.0 and max(x) == 30.0
    paper_fig = F.fig_specs(design.design(R=(1e-4,)), tmp_path / "p.png", w)
    assert "own bounds" not in paper_fig._suptitle.get_text()


def test_report_states_and_uses_the_own_bounds():
    """The paper's servo and method with own bounds: section 1 compares with the paper, and its
    spec table checks the own bounds."""
    from qlqg.report.markdown import render_report

    text = render_report(design.design(spec_bounds=OWN), [])
    assert "This is the paper's servo: section 1 compares" in text
    assert "this design's own (`[specs]` of its plant file), not the paper's" in text
    assert "Spec 2: gain crossover in 5 ... 30 rad/s" in text
    assert "| max sigma(S), w <= 0.5 [dB] | max sigma(T_cl), w >= 300 [dB] |" in text
    paper = render_report(design.design(R=R3), [])
    assert "The bounds are the paper's (section 3" in paper and "own (`[specs]`" not in paper


def test_report_of_another_servo_names_the_failing_operating_points(tmp_path):
    from qlqg.report.markdown import render_report

    d = design.design(design.servo_plant(T_c=0.2, J_L=0.08), R=R3)
    text = render_report(d, [])
    head = "| spec | value (worst) | bound | pass | worst operating point | failing operating points |"
    assert head in text
    rows = text.split(head)[1].split("\n\n")[0].splitlines()[2:]
    for name, s in d.specs.items():
        row = next(r for r in rows if r.startswith(f"| {name} ("))
        failing = [float(p["R"]) for p in s["per_operating_point"] if not p["pass"]]
        assert row.rstrip().endswith((", ".join(f"R = {R:g}" for R in failing) or "none") + " |"), row

"""The report of `qlqg run --plant` for the paper's servo designed with other method options.

The paper's printed numbers (H, G, Table 1) belong to its plant *and* its options (mu, rho,
R, ...): with rho = 0.02 the report must not compare them and explain the differences as
"the last printed digit"."""
from __future__ import annotations

import pytest

import design
from qlqg.report.markdown import render_report


@pytest.fixture(scope="module")
def other_options():
    return design.design(design.servo_plant(), design.DesignOptions(rho=0.02, R=(1e-2, 1e-4)))


def test_paper_servo_with_other_options_is_not_compared_with_the_paper(other_options):
    text = render_report(other_options, [])
    assert "This is the paper's servo: section 1 compares" not in text
    assert "other method options than the paper's" in text and "rho = 0.02 (paper: 0.01)" in text
    assert "R = [0.01, 0.0001] (paper: [0.1, 0.01, 0.001, 0.0001, 1e-05, 1e-06, 1e-07])" in text
    assert "differ in the last printed digit" not in text and "(missing)" not in text
    assert "## 1. Design of this servo" in text


def test_paper_design_is_compared_with_the_paper():
    text = render_report(design.design(), [])
    assert "This is the paper's servo: section 1 compares" in text
    assert "28 of 28 Table 1 entries agree" in text


def test_failed_specs_are_named_in_words_not_by_internal_key(other_options):
    """The claims table of another servo names a missed spec as the paper does ('spec 3'), not by
    design.specs' key ('sensitivity'); rho = 0.02 misses spec 3 after recovery."""
    from qlqg.report.plant import claims_lines

    missed = [k for k, s in other_options.specs.items() if isinstance(s, dict) and not s.get("pass", True)]
    assert missed                                         # the case shows the wording at all
    row = next(ln for ln in claims_lines(other_options, []) if "meets specs 2-4" in ln)
    assert "misses spec" in row or "misses closed-loop stability" in row
    for key in ("complementary_sensitivity", "closed_loop_stability", "| misses sensitivity"):
        assert key not in row
    assert row.count("|") == 5                            # four cells: no '|' inside one

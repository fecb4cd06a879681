"""The report of `qlqg run --plant` for the paper's servo designed with other method options.

The paper's printed numbers (H, G, Table 1) belong to its plant *and* its options (mu, rho,
R, ...): with rho = 0.02 the report must not compare them and explain the differences as
"the last printed digit"."""
from __future__ import annotations

import pytest

import design
from cosim.report import render_report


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

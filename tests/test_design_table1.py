"""The paper's numbers: Table 1 (28 gains), H, the LQG/LTR G and the final G, to the printed digits."""
import numpy as np
import pytest

from design import DesignOptions, lqg_ltr_design, operating_points, select_gain, servo_plant
from design.qlqg import describing_relation
from design.ridf import coulomb

#: Table 1 of the paper, as printed (columns R = 1e-1 ... 1e-7).
TABLE_1 = {
    1e-1: ["10", ".028", "9.93", ".0015"],
    1e-2: ["10", ".028", "9.90", ".0015"],
    1e-3: ["10", ".028", "9.81", ".0015"],
    1e-4: ["10", ".030", "9.55", ".0015"],
    1e-5: ["10", ".032", "8.91", ".0014"],
    1e-6: ["10", ".034", "7.71", ".0013"],
    1e-7: ["10", ".030", "5.58", ".0011"],
}
H_PRINTED = ["11.18", "0", "0", "0"]
G_LQG_PRINTED = ["10", "0.034", "8.15", "0.0013"]
G_FINAL_PRINTED = ["10", "0.03", "9.55", "0.0015"]


def _decimals(s):
    return len(s.split(".")[1]) if "." in s else 0


def _rounded(values, printed):
    return [round(float(v), _decimals(s)) for v, s in zip(np.ravel(values), printed)]


def _numbers(printed):
    return [float(s) for s in printed]


@pytest.fixture(scope="module")
def result():
    plant = servo_plant()
    options = DesignOptions(specs=False)
    tfl, lqg = lqg_ltr_design(plant, options)
    return plant, options, tfl, lqg, operating_points(plant, options, tfl, lqg)


def test_filter_gain_and_lqg_ltr_gain(result):
    _, _, tfl, lqg, _ = result
    assert _rounded(tfl.H, H_PRINTED) == _numbers(H_PRINTED)
    assert _rounded(lqg.G, G_LQG_PRINTED) == _numbers(G_LQG_PRINTED)


def test_table_1_all_28_gains(result):
    points = result[4]
    assert [op.R for op in points] == list(TABLE_1)
    got = {op.R: _rounded(op.G, TABLE_1[op.R]) for op in points}
    want = {R: _numbers(p) for R, p in TABLE_1.items()}
    assert got == want


def test_final_gain_rule_gives_the_papers_G(result):
    points = result[4]
    assert _rounded(select_gain(points), G_FINAL_PRINTED) == _numbers(G_FINAL_PRINTED)
    assert _rounded(select_gain(points, {"rule": "operating_point", "R": 1e-4}), G_FINAL_PRINTED) == \
        _numbers(G_FINAL_PRINTED)
    given = select_gain(points, {"rule": "given", "G": [10, 0.03, 9.55, 0.0015]})
    np.testing.assert_array_equal(given, [[10, 0.03, 9.55, 0.0015]])
    assert select_gain(points, {"rule": "mean"})[0, 0] == pytest.approx(10.0, rel=1e-6)


def test_describing_gains_agree_at_every_point(result):
    """At the fixed point plant and compensator gains agree and follow Fig. 9's Coulomb law."""
    for op in result[4]:
        assert op.gains_plant[0] == pytest.approx(op.gains_compensator[0], rel=1e-9)
        assert op.gains_compensator[0] == pytest.approx(
            coulomb(op.statistics.sigma_z[1], 0.1), rel=1e-10)
    rel = describing_relation(result[4])[0]
    assert np.all(np.diff(rel["sigma_z2"]) > 0) and np.all(np.diff(rel["N_c"]) < 0)


def test_filter_gain_unchanged_when_redesigned_per_iteration(result):
    """'The filter gains have the same values as the LQG/LTR case' (section 4.2)."""
    plant, _, tfl, lqg, points = result
    options = DesignOptions(specs=False, filter="per_iteration", R=(1e-1, 1e-4, 1e-7))
    redo = operating_points(plant, options, tfl, lqg)
    for op in redo:
        np.testing.assert_allclose(op.H, tfl.H, rtol=1e-9, atol=1e-9)
    by_R = {op.R: op for op in points}
    for op in redo:
        np.testing.assert_allclose(op.G, by_R[op.R].G, rtol=1e-8)


def test_warm_start_does_not_change_the_result(result):
    plant, _, tfl, lqg, points = result
    cold = operating_points(plant, DesignOptions(specs=False, warm_start=False), tfl, lqg)
    for a, b in zip(points, cold):
        np.testing.assert_allclose(a.G, b.G, rtol=1e-9)
        np.testing.assert_allclose(a.gains_compensator, b.gains_compensator, rtol=1e-9)

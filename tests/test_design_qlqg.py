"""The whole design (design.qlqg.design): final gain, N_c(sigma_z2), IRIDF table, specs, options."""
import numpy as np
import pytest

import design
from design import DesignError, DesignOptions
from design.iridf import table_ridf, validate_table


@pytest.fixture(scope="module")
def d():
    return design.design()


def test_design_pieces(d):
    assert len(d.operating_points) == 7
    np.testing.assert_array_equal(d.G, d.operating_points[3].G)      # rule: the R = 1e-4 point
    assert d.gain_rule == {"rule": "operating_point", "R": 1e-4}
    rel = d.relation[0]
    assert rel["sigma_z2"].size == 7


def test_iridf_table_matches_the_designed_relation(d):
    (x, f), = d.nonlinearity
    validate_table(x, f)                                   # odd-extended, monotone, x[0] = 0
    rel = d.relation[0]
    s = np.geomspace(rel["sigma_z2"][0], rel["sigma_z2"][-1], 50)
    # Designed relation between the points: log-log interpolation of the operating points.
    N_design = np.exp(np.interp(np.log(s), np.log(rel["sigma_z2"]), np.log(rel["N_c"])))
    assert np.max(np.abs(table_ridf(x, f, s) / N_design - 1)) <= 0.02
    # For Coulomb friction the designed relation is the friction's own law: f is a relay of T_c.
    assert f[-1] == pytest.approx(0.1, rel=0.02)


def test_specs_are_reported(d):
    for name in ("crossover", "sensitivity", "complementary_sensitivity"):
        spec = d.specs[name]
        assert {"value", "bound", "pass", "margin"} <= set(spec)
        assert isinstance(spec["pass"], bool)


def test_options_change_the_design():
    d2 = design.design(rho=0.02, R=(1e-2, 1e-5), specs=False)
    assert [op.R for op in d2.operating_points] == [1e-2, 1e-5]
    assert d2.lqg_ltr.rho == 0.02
    d3 = design.design(crossover_rad_s=10.0, R=(1e-3, 1e-4), specs=False)
    assert d3.tfl.mu == pytest.approx(0.01, rel=1e-9)      # G_f = 1/(s sqrt(mu)) for L = e1


def test_plant_parameters_change_the_design():
    a = design.design(R=(1e-3, 1e-4), specs=False)
    b = design.design(design.servo_plant(T_c=0.2), R=(1e-3, 1e-4), specs=False)
    assert not np.allclose(a.G, b.G)
    assert b.relation[0]["N_c"][0] != a.relation[0]["N_c"][0]


@pytest.mark.parametrize("kw, word", [
    ({"R": ()}, "R must list"), ({"R": (1e-3, -1.0)}, "R\\[1\\]"), ({"rho": 0}, "rho"),
    ({"gain_rule": {"rule": "max"}}, "unknown gain rule"), ({"filter": "adaptive"}, "filter"),
    ({"mu": 0.008, "crossover_rad_s": 10.0}, "not both"), ({"colour": 1}, "unknown design option"),
])
def test_bad_options_are_named(kw, word):
    with pytest.raises(DesignError, match=word):
        design.design(specs=False, **kw)


def test_options_round_trip():
    o = DesignOptions(rho=0.02, R=(1e-2, 1e-3), gain_rule={"rule": "mean"})
    assert DesignOptions.from_dict(o.to_dict()) == o

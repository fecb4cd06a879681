"""IRIDF synthesis: exact table RIDF, and recovery of known functions from their RIDF."""
import math

import numpy as np
import pytest
from scipy import integrate

from design import iridf, ridf
from plant_fmu.model import SERVO_DEFAULTS

X_T = np.array([0.0, 0.1, 0.3, 1.0, 2.5])
F_T = np.array([0.0, 0.5, 0.6, 1.2, 1.3])


def _quad_table_ridf(x, f, sigma):
    """Independent reference: scipy quad of table_eval, split at the table's nodes."""
    edges = sorted({0.0, 40.0, *[p / sigma for p in x if p / sigma < 40.0]})
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        val, _ = integrate.quad(lambda t: t * iridf.table_eval(x, f, sigma * t) * math.exp(-0.5 * t * t),
                                a, b, epsabs=0.0, epsrel=1e-13, limit=200)
        total += val
    return 2.0 * total / (math.sqrt(2.0 * math.pi) * sigma)


# ------------------------------------------------------------------ table basics
def test_table_eval_odd_interpolating_constant_beyond():
    v = np.array([-10.0, -2.5, -0.2, 0.0, 0.05, 0.2, 1.75, 2.5, 99.0])
    expect = np.array([-1.3, -1.3, -0.55, 0.0, 0.25, 0.55, 1.25, 1.3, 1.3])
    np.testing.assert_allclose(iridf.table_eval(X_T, F_T, v), expect, rtol=0, atol=1e-15)
    assert isinstance(iridf.table_eval(X_T, F_T, 0.2), float)


@pytest.mark.parametrize("sigma", [0.003, 0.05, 0.3, 1.0, 5.0, 100.0])
def test_table_ridf_against_quad_of_table_eval(sigma):
    ref = _quad_table_ridf(X_T, F_T, sigma)
    assert iridf.table_ridf(X_T, F_T, sigma) == pytest.approx(ref, rel=1e-8)


def test_table_ridf_against_split_gauss_legendre_and_vectorized():
    s = np.geomspace(1e-3, 1e3, 25)
    got = iridf.table_ridf(X_T, F_T, s)
    ref = ridf.odd_function(lambda v: iridf.table_eval(X_T, F_T, v), s, n=40, breakpoints=X_T)
    np.testing.assert_allclose(got, ref, rtol=1e-8)
    assert got.shape == s.shape


def test_table_ridf_of_exact_shapes_matches_closed_forms():
    s = np.geomspace(0.01, 100.0, 30)
    # saturation k=2, delta=0.7 is exactly a 2-point table
    np.testing.assert_allclose(iridf.table_ridf([0.0, 0.7], [0.0, 1.4], s), ridf.saturation(s, 0.7, 2.0),
                               rtol=1e-10)
    # dead zone k=1, delta=0.5, truncated far out (x = 1e4: no weight for sigma <= 100)
    np.testing.assert_allclose(iridf.table_ridf([0.0, 0.5, 1e4], [0.0, 0.0, 1e4 - 0.5], s),
                               ridf.dead_zone(s, 0.5, 1.0), rtol=1e-9)


@pytest.mark.parametrize("x,f,match", [
    ([0.1, 1.0], [0.0, 1.0], r"x\[0\]"),
    ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], r"x\[2\]"),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], r"x\[2\]"),
    ([0.0, 1.0], [0.5, 1.0], r"f\[0\]"),
    ([0.0, 1.0, 2.0], [0.0, 1.0, 0.9], r"f\[2\]"),
    ([0.0, np.nan], [0.0, 1.0], r"x\[1\]"),
    ([0.0, 1.0], [0.0, np.inf], r"f\[1\]"),
    ([0.0], [0.0], "at least 2"),
    ([0.0, 1.0], [0.0, 1.0, 2.0], "equal length"),
    ([[0.0, 1.0]], [[0.0, 1.0]], "1-D"),
])
def test_validate_table_names_offender(x, f, match):
    with pytest.raises(ValueError, match=match):
        iridf.validate_table(x, f)
    with pytest.raises(ValueError, match=match):
        iridf.table_ridf(x, f, 1.0)


def test_bad_sigma_and_v_rejected():
    with pytest.raises(ValueError, match="sigma"):
        iridf.table_ridf(X_T, F_T, [1.0, -1.0])
    with pytest.raises(ValueError, match="v must be finite"):
        iridf.table_eval(X_T, F_T, np.nan)


# ------------------------------------------------------------------- synthesis
def _max_rel_err(x, f, N_true, s_lo, s_hi):
    s = np.geomspace(s_lo, s_hi, 1500)
    return float(np.max(np.abs(iridf.table_ridf(x, f, s) / N_true(s) - 1.0)))


def test_relay_recovered_from_coulomb_ridf_servo_range():
    T_c = SERVO_DEFAULTS["T_c"]
    s = np.geomspace(0.0164, 18.7, 7)       # sigma_z2 of the R = 1e-7 .. 1e-1 design
    x, f = iridf.synthesize(s, ridf.coulomb(s, T_c))
    iridf.validate_table(x, f)
    assert len(x) <= 60
    beyond = x >= s[0] / 5
    assert np.max(np.abs(f[beyond] - T_c)) < 0.01 * T_c
    # RIDF of the table against the (independent) closed form, over and between the points
    assert _max_rel_err(x, f, lambda q: ridf.coulomb(q, T_c), s[0], s[-1]) < 0.02
    slope = f[1] / x[1]
    assert np.isfinite(slope) and slope > 0


def test_relay_recovered_on_another_scale():
    s = np.geomspace(2.0, 200.0, 5)
    x, f = iridf.synthesize(s, ridf.coulomb(s, 3.0), n_points=30)
    assert np.max(np.abs(f[x >= s[0] / 5] - 3.0)) < 0.03
    assert _max_rel_err(x, f, lambda q: ridf.coulomb(q, 3.0), s[0], s[-1]) < 0.02


def test_saturation_recovered_linear_zone_then_level():
    delta, k = 1.0, 2.0
    s = np.geomspace(0.2, 5.0, 40)      # a curved relation needs more than 7 points
    x, f = iridf.synthesize(s, ridf.saturation(s, delta, k))
    iridf.validate_table(x, f)
    assert _max_rel_err(x, f, lambda q: ridf.saturation(q, delta, k), s[0], s[-1]) < 0.02
    lin = (x >= s[0]) & (x <= 0.7 * delta)
    assert lin.sum() >= 5
    assert np.max(np.abs(f[lin] - k * x[lin])) < 0.03 * k * delta     # k x in the linear zone
    top = x >= 1.5 * delta
    assert np.max(np.abs(f[top] - k * delta)) < 0.005 * k * delta     # k delta beyond


def test_smooth_odd_function_recovered():
    s = np.geomspace(0.1, 10.0, 40)
    x, f = iridf.synthesize(s, ridf.odd_function(np.tanh, s, n=200))
    band = (x >= s[0]) & (x <= 3 * s[-1])
    assert np.max(np.abs(f[band] - np.tanh(x[band]))) < 0.03


def test_infeasible_relation_reports_error_reached():
    # E[x f(x)] = sigma^2 N is non-decreasing in sigma for monotone f >= 0, so
    # N ~ 1/sigma^3 cannot be matched.
    s = np.geomspace(0.1, 10.0, 9)
    with pytest.raises(ValueError, match=r"max relative RIDF error \d"):
        iridf.synthesize(s, 1.0 / s**3)


@pytest.mark.parametrize("kw,match", [
    (dict(sigma=[1.0], N=[1.0]), "at least 2"),
    (dict(sigma=[1.0, 2.0], N=[1.0, -1.0]), r"N\[1\]"),
    (dict(sigma=[1.0, 0.0], N=[1.0, 1.0]), "sigma"),
    (dict(sigma=[1.0, 1.0], N=[1.0, 1.0]), "distinct"),
    (dict(sigma=[1.0, 2.0], N=[1.0]), "equal length"),
    (dict(sigma=[1.0, 2.0], N=[1.0, 0.5], n_points=2), "n_points"),
    (dict(sigma=[1.0, 2.0], N=[1.0, 0.5], reg=-1.0), "reg"),
    (dict(sigma=[1.0, 2.0], N=[1.0, 0.5], tol=0.0), "tol"),
    (dict(sigma=[1.0, 2.0], N=[1.0, 0.5], x_min=10.0, x_max=1.0), "x_min"),
])
def test_synthesize_argument_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        iridf.synthesize(kw.pop("sigma"), kw.pop("N"), **kw)


@pytest.mark.parametrize("kw,name", [({"prune": "no"}, "prune"), ({"prune": 1}, "prune"),
                                     ({"reg": True}, "reg"), ({"tol": True}, "tol")])
def test_synthesize_refuses_a_non_boolean_prune_and_boolean_numbers(kw, name):
    """[design] iridf = {prune = "no"} pruned (a non-empty string is true); reg = true read as 1."""
    from design.iridf import synthesize

    s = np.geomspace(0.02, 20.0, 7)
    with pytest.raises(ValueError, match=name):
        synthesize(s, np.sqrt(2 / np.pi) * 0.1 / s, **kw)

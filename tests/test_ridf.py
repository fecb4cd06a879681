"""Random-input describing functions: closed forms against independent quadrature."""
import math

import numpy as np
import pytest
from scipy import integrate

from design import ridf

SIGMAS = np.array([1e-3, 0.0164, 0.3, 1.0, 2.5, 18.7, 300.0])


def _quad_ridf(f, sigma, points=()):
    """Independent reference: adaptive scipy quad of 2/s^2 int_0^inf x f(x) p(x) dx.

    Integrated in t = x/sigma on [0, 40] split at the breakpoints, so the
    jump of a relay at x = 0 and the kinks of saturation/dead zone sit on
    piece boundaries and quad converges to ~1e-14.
    """
    edges = sorted({0.0, 40.0, *[p / sigma for p in points if p / sigma < 40.0]})
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        val, _ = integrate.quad(lambda t: t * f(sigma * t) * math.exp(-0.5 * t * t), a, b,
                                epsabs=0.0, epsrel=1e-13, limit=200)
        total += val
    return 2.0 * total / (math.sqrt(2.0 * math.pi) * sigma)


def test_coulomb_matches_paper_formula_digits():
    # N_c = sqrt(2/pi) T_c / sigma: 0.7978845608 * 0.1 / 1; the digits are rounded, so the
    # tolerance is half a unit in the last printed digit (the formula's own rounding, ~1e-17,
    # is far below it)
    assert ridf.coulomb(1.0, 0.1) == pytest.approx(0.07978845608, abs=0.5e-11)
    assert ridf.coulomb(0.5, 0.1) == pytest.approx(0.1595769122, abs=0.5e-10)


@pytest.mark.parametrize("sigma", SIGMAS)
def test_coulomb_against_scipy_quad(sigma):
    T_c = 0.1
    ref = _quad_ridf(lambda x: T_c * np.sign(x), sigma)
    assert ridf.coulomb(sigma, T_c) == pytest.approx(ref, rel=1e-8)


def test_coulomb_against_split_domain_quadrature():
    # Plain Gauss-Hermite converges slowly for the relay (jump at 0); the
    # half-range rule of odd_function (breakpoints=[]) handles the jump exactly.
    T_c = 0.1
    relay = lambda x: T_c * np.sign(x)
    got = ridf.odd_function(relay, SIGMAS, n=64, breakpoints=[])
    np.testing.assert_allclose(ridf.coulomb(SIGMAS, T_c), got, rtol=1e-8, atol=0)
    # and show the slow plain Gauss-Hermite convergence is real (error >> 1e-8)
    gh = ridf.odd_function(relay, 1.0, n=100)
    assert abs(gh / ridf.coulomb(1.0, T_c) - 1.0) > 1e-6


@pytest.mark.parametrize("delta,k", [(0.05, 1.0), (1.0, 2.0), (7.0, 0.3)])
def test_saturation_closed_form_against_quadratures(delta, k):
    sat = lambda x: k * np.clip(x, -delta, delta)
    closed = ridf.saturation(SIGMAS, delta, k)
    split = ridf.odd_function(sat, SIGMAS, n=64, breakpoints=[delta])
    np.testing.assert_allclose(closed, split, rtol=1e-8, atol=0)
    for s, c in zip(SIGMAS, closed):
        assert c == pytest.approx(_quad_ridf(sat, s, [delta]), rel=1e-8)
    # limits: small sigma -> linear gain k, large sigma -> relay k delta
    assert ridf.saturation(delta / 100, delta, k) == pytest.approx(k, rel=1e-12)
    big = 1e4 * delta
    assert ridf.saturation(big, delta, k) == pytest.approx(ridf.coulomb(big, k * delta), rel=1e-7)


@pytest.mark.parametrize("delta,k", [(0.0, 1.0), (0.05, 1.0), (1.0, 2.0), (7.0, 0.3)])
def test_dead_zone_closed_form_against_quadratures(delta, k):
    dz = lambda x: k * np.sign(x) * np.maximum(np.abs(x) - delta, 0.0)
    closed = ridf.dead_zone(SIGMAS, delta, k)
    split = ridf.odd_function(dz, SIGMAS, n=64, breakpoints=[delta])
    # closed form underflows to 0 exactly where the quadrature gives ~1e-300
    np.testing.assert_allclose(closed, split, rtol=1e-8, atol=1e-280)
    for s, c in zip(SIGMAS, closed):
        assert c == pytest.approx(_quad_ridf(dz, s, [delta]), rel=1e-8, abs=1e-280)


def test_gauss_hermite_exact_for_polynomials_and_smooth_functions():
    s = np.array([0.1, 1.0, 3.0])
    # odd polynomials: E[x^2]/s^2 = 1, E[x^4]/s^2 = 3 s^2, E[x^6]/s^2 = 15 s^4
    np.testing.assert_allclose(ridf.odd_function(lambda x: 2.0 * x, s), 2.0, rtol=1e-13)
    np.testing.assert_allclose(ridf.odd_function(lambda x: x**3, s, n=10), 3 * s**2, rtol=1e-12)
    np.testing.assert_allclose(ridf.odd_function(lambda x: x**5, s, n=10), 15 * s**4, rtol=1e-12)
    # sin: E[x sin x] = sigma^2 exp(-sigma^2/2), an analytic reference
    np.testing.assert_allclose(ridf.odd_function(np.sin, s, n=60), np.exp(-s**2 / 2), rtol=1e-12)
    # tanh (poles at +-i pi/2 limit the convergence for large sigma): against scipy quad
    s = np.array([0.1, 0.5, 1.0])
    got = ridf.odd_function(np.tanh, s, n=150)
    ref = [_quad_ridf(np.tanh, si) for si in s]
    np.testing.assert_allclose(got, ref, rtol=1e-8)


def test_scalar_in_float_out_array_in_array_out():
    assert isinstance(ridf.coulomb(1.0, 0.1), float)
    assert isinstance(ridf.odd_function(np.tanh, 1.0), float)
    out = ridf.saturation(np.array([[1.0, 2.0], [3.0, 4.0]]), 1.0)
    assert out.shape == (2, 2)
    assert ridf.linear(np.ones(3), 1.0).tolist() == [1.0, 1.0, 1.0]


def test_dispatcher_matches_functions():
    s = np.array([0.02, 1.0, 20.0])
    np.testing.assert_array_equal(ridf.ridf_gain("coulomb", {"T_c": 0.1}, s), ridf.coulomb(s, 0.1))
    np.testing.assert_array_equal(ridf.ridf_gain("saturation", {"delta": 2.0}, s),
                                  ridf.saturation(s, 2.0, 1.0))
    np.testing.assert_array_equal(ridf.ridf_gain("dead_zone", {"delta": 2.0, "k": 3.0}, s),
                                  ridf.dead_zone(s, 2.0, 3.0))
    assert ridf.ridf_gain("linear", {"k": 1.0}, 0.7) == 1.0


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, [1.0, 0.0], "x", []])
def test_bad_sigma_named(bad):
    with pytest.raises(ValueError, match="sigma"):
        ridf.coulomb(bad, 0.1)
    with pytest.raises(ValueError, match="sigma"):
        ridf.odd_function(np.tanh, bad)


def test_bad_kind_and_params_named():
    with pytest.raises(ValueError, match="backlash"):
        ridf.ridf_gain("backlash", {}, 1.0)
    with pytest.raises(ValueError, match="Tc"):
        ridf.ridf_gain("coulomb", {"Tc": 0.1}, 1.0)
    with pytest.raises(ValueError, match="T_c"):
        ridf.ridf_gain("coulomb", {}, 1.0)
    with pytest.raises(ValueError, match="T_c"):
        ridf.coulomb(1.0, -0.1)
    with pytest.raises(ValueError, match="delta"):
        ridf.saturation(1.0, 0.0)
    with pytest.raises(ValueError, match="k"):
        ridf.dead_zone(1.0, 1.0, k=np.nan)
    with pytest.raises(ValueError, match="params"):
        ridf.ridf_gain("linear", [1.0], 1.0)


def test_odd_function_rejects_bad_f():
    with pytest.raises(ValueError, match="not odd"):
        ridf.odd_function(lambda x: x**2, 1.0)
    with pytest.raises(ValueError, match="vectorized"):
        ridf.odd_function(lambda x: 1.0, 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        ridf.odd_function(lambda x: np.full_like(x, np.nan), 1.0)
    with pytest.raises(ValueError, match="callable"):
        ridf.odd_function(3.0, 1.0)
    with pytest.raises(ValueError, match="n must"):
        ridf.odd_function(np.tanh, 1.0, n=1000)
    with pytest.raises(ValueError, match="breakpoints"):
        ridf.odd_function(np.tanh, 1.0, breakpoints=[-1.0])

"""Target filter loop (design.tfl): Eq. (41), FARE Eq. (10), H Eq. (9), mu for a crossover."""
import control
import numpy as np
import pytest

from design import DesignError, servo_plant
from design.solvers import care_residual
from design.tfl import (characteristic_coefficients, design_tfl, filter_gain, loop_shaping_L,
                        mu_for_crossover, zero_polynomial_matrix)


@pytest.fixture(scope="module")
def plant():
    return servo_plant()


def test_Zc_columns_are_zero_polynomials(plant):
    """C adj(sI-A) L = C (sI-A)^-1 L det(sI-A), checked at complex points by direct solves."""
    A, C = plant.N(1.0), plant.C
    Zc = zero_polynomial_matrix(A, C)
    rng = np.random.default_rng(1)
    L = rng.normal(size=4)
    for s in (0.3 + 2j, -5.0 + 40j, 100j):
        direct = (C @ np.linalg.solve(s * np.eye(4) - A, L))[0] * np.linalg.det(s * np.eye(4) - A)
        poly = np.polyval(Zc @ L, s)
        assert abs(poly - direct) <= 1e-9 * abs(direct)
    # Reference: det(sI - A) of the float entries of A, in exact rational arithmetic. Bound:
    # Faddeev-LeVerrier forms M_k = A M_(k-1) + c_k I, c_k = -tr(A M_(k-1))/k; a float product
    # errs by <= gamma_n |A| |M| (gamma_n ~ n u, u = eps/2), and an induction on k gives, to
    # first order, |dc_k| <= k (2n + 1) u cbar_k, where cbar_k is the same recursion run on |A|
    # (no cancellation). Here A = N(1) has entries from 1e-2 to 4e6 and det A = 0 exactly, so
    # c_4 is pure rounding (~1e-6) that a relative tolerance on np.poly could not bound.
    n = A.shape[0]
    cbar, Mbar = [1.0], np.eye(n)
    for k in range(1, n + 1):
        P = np.abs(A) @ Mbar
        cbar.append(np.trace(P) / k)
        Mbar = P + cbar[-1] * np.eye(n)
    bound = np.arange(n + 1) * (2 * n + 1) * (np.finfo(float).eps / 2) * np.array(cbar)
    err = np.abs(characteristic_coefficients(A) - _exact_characteristic_coefficients(A))
    assert np.all(err <= bound), (err, bound)


def _exact_characteristic_coefficients(A):
    """det(sI - A) for the float entries of A, exactly: Fraction determinants at s = 0..n,
    interpolated (an exact Vandermonde solve)."""
    from fractions import Fraction

    def eliminate(M, rhs=None):
        """Gaussian elimination in Fractions: det(M), or the solution of M x = rhs."""
        m = len(M)
        M = [list(r) + ([rhs[i]] if rhs is not None else []) for i, r in enumerate(M)]
        d = Fraction(1)
        for i in range(m):
            p = next((r for r in range(i, m) if M[r][i] != 0), None)
            if p is None:
                return Fraction(0)
            if p != i:
                M[i], M[p], d = M[p], M[i], -d
            d *= M[i][i]
            for r in range(m):
                if r != i and (rhs is not None or r > i) and M[r][i] != 0:
                    f = M[r][i] / M[i][i]
                    M[r] = [a - f * b for a, b in zip(M[r], M[i])]
        return d if rhs is None else [M[i][m] / M[i][i] for i in range(m)]

    n = A.shape[0]
    Af = [[Fraction(float(x)) for x in row] for row in A]
    pts = [Fraction(s) for s in range(n + 1)]
    vals = [eliminate([[(s if i == j else 0) - Af[i][j] for j in range(n)] for i in range(n)]) for s in pts]
    return np.array([float(c) for c in eliminate([[s ** (n - j) for j in range(n + 1)] for s in pts], vals)])


@pytest.mark.parametrize("Nc", [1.0, 0.0042649, 4.87])
def test_L_of_eq_41_is_e1(plant, Nc):
    L = loop_shaping_L(plant.N(Nc), plant.C)
    np.testing.assert_allclose(L, [1, 0, 0, 0], atol=1e-9)


def test_fare_residual_and_paper_H(plant):
    N, C = plant.N(1.0), plant.C
    tfl = design_tfl(N, C, mu=0.008)
    assert care_residual(N.T, C.T, np.outer(tfl.L, tfl.L), 0.008, tfl.P) <= 1e-9
    # The paper's H = [11.18, 0, 0, 0], to its printed digits.
    assert [round(float(h), d) for h, d in zip(tfl.H[:, 0], (2, 0, 0, 0))] == [11.18, 0, 0, 0]
    assert round(tfl.crossover_rad_s) == 11            # "about 11 rad/s"
    # Closed form: P = sqrt(mu) e1 e1^T solves Eq. (10) because N e1 = 0.
    assert tfl.H[0, 0] == pytest.approx(1 / np.sqrt(0.008), rel=1e-10)


def test_crossover_agrees_with_python_control(plant):
    N, C = plant.N(1.0), plant.C
    tfl = design_tfl(N, C, mu=0.008)
    Gf = control.ss(N, tfl.H, C, 0)
    mag = abs(Gf(1j * tfl.crossover_rad_s))
    assert mag == pytest.approx(1.0, abs=1e-9)


def test_mu_for_requested_crossover(plant):
    N, C = plant.N(1.0), plant.C
    L = loop_shaping_L(N, C)
    mu = mu_for_crossover(N, C, L, 10.0)
    H, _ = filter_gain(N, C, L, mu)
    assert abs(control.ss(N, H, C, 0)(10j)) == pytest.approx(1.0, abs=1e-9)
    tfl = design_tfl(N, C, crossover_rad_s=10.0)
    assert tfl.crossover_rad_s == pytest.approx(10.0, rel=1e-9)


def test_no_free_integrator_is_an_error():
    A = np.array([[-1.0, 1.0], [0.0, -2.0]])
    with pytest.raises(DesignError, match="free integrator"):
        loop_shaping_L(A, [[1.0, 0.0]])


@pytest.mark.parametrize("kw, word", [({"mu": -1.0}, "mu"), ({}, "exactly one"),
                                      ({"mu": 0.008, "crossover_rad_s": 10.0}, "exactly one")])
def test_bad_tfl_arguments(plant, kw, word):
    with pytest.raises(DesignError, match=word):
        design_tfl(plant.N(1.0), plant.C, **kw)

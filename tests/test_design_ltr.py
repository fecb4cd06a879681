"""LTR (design.ltr, design.solvers): CARE Eq. (16) without Psi, G = B^T S / rho Eq. (15)."""
import numpy as np
import pytest
import scipy.linalg as sla

from design import DesignError, control_gain, servo_plant
from design.solvers import care, care_residual


@pytest.fixture(scope="module")
def plant():
    return servo_plant()


def _paper_round(values, printed):
    """Round each value to the decimals of the paper's printed number."""
    out = []
    for v, s in zip(values, printed):
        dec = len(s.split(".")[1]) if "." in s else 0
        out.append(round(float(v), dec))
    return out


def test_lqg_ltr_gain_section_4_1(plant):
    """Friction replaced by a unit linear gain: G = [10, 0.034, 8.15, 0.0013]."""
    G, S = control_gain(plant.N(1.0), plant.B, plant.C, 0.01)
    printed = ["10", "0.034", "8.15", "0.0013"]
    assert _paper_round(G[0], printed) == [float(s) for s in printed]
    assert care_residual(plant.N(1.0), plant.B, plant.C.T @ plant.C, 0.01, S) <= 1e-9
    assert np.all(np.linalg.eigvals(plant.N(1.0) - plant.B @ G).real < 0)
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-12 * np.abs(S).max())


@pytest.mark.parametrize("Nc", [0.0042649, 0.13577, 4.87119])
def test_warm_newton_kleinman_matches_scipy(plant, Nc):
    A, B, Q = plant.N(Nc), plant.B, plant.C.T @ plant.C
    S_ref = sla.solve_continuous_are(A, B, Q, 0.01 * np.eye(1))
    S_near = sla.solve_continuous_are(plant.N(1.1 * Nc), B, Q, 0.01 * np.eye(1))
    S = care(A, B, Q, 0.01, S0=S_near)
    assert care_residual(A, B, Q, 0.01, S) <= 1e-9
    np.testing.assert_allclose(B.T @ S, B.T @ S_ref, rtol=1e-7)


def test_destabilizing_warm_start_falls_back(plant):
    A, B, Q = plant.N(1.0), plant.B, plant.C.T @ plant.C
    S = care(A, B, Q, 0.01, S0=-np.eye(4))
    assert care_residual(A, B, Q, 0.01, S) <= 1e-9


@pytest.mark.parametrize("rho", [0.0, -1.0, float("inf"), "0.01"])
def test_bad_rho(plant, rho):
    with pytest.raises(DesignError, match="rho"):
        control_gain(plant.N(1.0), plant.B, plant.C, rho)

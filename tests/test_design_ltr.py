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


def test_an_ill_conditioned_fare_reaches_the_backward_error_bound_by_defect_correction():
    """The robot joint's integral design (issue 27): its TFL's FARE at the first trial mu of the
    crossover search (the data saved in tests/data, condition 4e10). The Schur solution refined by
    Kleinman's Newton steps stalled at a backward error of 2e-11 under OPENBLAS_CORETYPE=Prescott
    (the design failed there, not under Haswell); Newton on the residual reaches the bound."""
    from pathlib import Path

    import numpy as np

    from design.scaling import state_scaling
    from design.solvers import backward_error_bound, care, care_residual

    f = np.load(Path(__file__).parent / "data" / "fare_integral_robot.npz")
    A, B, Q, r = f["A"], f["B"], f["Q"], float(f["r"])
    S = care(A, B, Q, r, what="FARE")                 # raised under Prescott before
    from design.solvers import _factor
    d = state_scaling(A, B, _factor(Q))           # the states the solver checks the residual in
    As, Bs, Qs = A / d[:, None] * d[None, :], B / d[:, None], Q * d[:, None] * d[None, :]
    assert care_residual(As, Bs, Qs, r, S * d[:, None] * d[None, :]) <= backward_error_bound(A.shape[0])

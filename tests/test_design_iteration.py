"""Describing-gain iteration (design.iteration): steps 6-11 at one operating point."""
import numpy as np
import pytest

from design import ConvergenceError, DesignError, servo_plant, solve_operating_point
from design.ridf import coulomb
from design.solvers import care_residual, lyap_residual
from design.statistics import compensated_plant_matrix, driving_intensity

H = np.array([[1 / np.sqrt(0.008)], [0.0], [0.0], [0.0]])


@pytest.fixture(scope="module")
def plant():
    return servo_plant()


@pytest.fixture(scope="module")
def op(plant):
    return solve_operating_point(plant, 1e-4, H, 0.01)


def test_fixed_point_is_consistent(plant, op):
    """The returned gains are the Coulomb RIDF of the returned statistics (step 11)."""
    st = op.statistics
    assert op.gains_plant[0] == pytest.approx(coulomb(st.sigma_x[1], 0.1), rel=1e-10)
    assert op.gains_compensator[0] == pytest.approx(coulomb(st.sigma_z[1], 0.1), rel=1e-10)
    assert op.residual <= 1e-11


def test_fixed_point_solutions_have_small_residuals(plant, op):
    N_x, N_z = plant.N(op.gains_plant), plant.N(op.gains_compensator)
    # G solves the CARE on the plant's N (Eq. (15)-(16)) ...
    B, C = plant.B, plant.C
    S = op.S
    assert care_residual(N_x, B, C.T @ C, 0.01, S) <= 1e-9
    np.testing.assert_allclose(op.G, B.T @ S / 0.01, rtol=1e-12)
    # ... and X_t solves Eq. (35).
    N_t = compensated_plant_matrix(N_x, N_z, B, C, op.G, H)
    assert lyap_residual(N_t, op.statistics.X_t, driving_intensity(H, 1e-4)) <= 1e-9


def test_record_of_iterates(op):
    rec = op.record
    assert len(rec) >= 2
    assert rec[-1]["residual"] == op.residual
    assert rec[0]["residual"] > rec[-1]["residual"]
    assert {"sigma_plant", "sigma_compensator", "gains_plant", "gains_compensator"} <= set(rec[0])
    assert op.iterations == rec[-1]["iteration"]


@pytest.mark.parametrize("damping", [1.0, 0.5])
def test_fixed_damping_reaches_the_same_fixed_point(plant, op, damping):
    other = solve_operating_point(plant, 1e-4, H, 0.01, damping=damping, max_iter=400)
    np.testing.assert_allclose(other.gains_plant, op.gains_plant, rtol=1e-9)
    np.testing.assert_allclose(other.G, op.G, rtol=1e-8)
    assert other.iterations > op.iterations            # the secant damping is the faster one


def test_start_point_does_not_change_the_result(plant, op):
    other = solve_operating_point(plant, 1e-4, H, 0.01, sigma0=[0.01, 0.02])
    np.testing.assert_allclose(other.gains_compensator, op.gains_compensator, rtol=1e-9)


def test_unstable_start_point_is_named(plant):
    # A compensator gain 1e4 times the plant's destabilizes the compensated plant.
    with pytest.raises(DesignError, match="start point.*not stable"):
        solve_operating_point(plant, 1e-4, H, 0.01, sigma0=[1.0, 1e-4])


def test_non_convergence_says_what_was_reached(plant):
    with pytest.raises(ConvergenceError) as exc:
        solve_operating_point(plant, 1e-4, H, 0.01, damping=0.5, max_iter=3)
    msg = str(exc.value)
    assert "did not converge in 3" in msg and "residual" in msg and "plant gains" in msg
    assert len(exc.value.record) >= 1


@pytest.mark.parametrize("kw, word", [({"damping": 0.0}, "damping"), ({"damping": "fast"}, "damping"),
                                      ({"tol": -1.0}, "tol"), ({"max_iter": 0}, "max_iter")])
def test_bad_iteration_options(plant, kw, word):
    with pytest.raises(DesignError, match=word):
        solve_operating_point(plant, 1e-4, H, 0.01, **kw)


def test_bad_R(plant):
    with pytest.raises(DesignError, match="R must be"):
        solve_operating_point(plant, 0.0, H, 0.01)

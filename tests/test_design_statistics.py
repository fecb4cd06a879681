"""Compensated-plant statistics (design.statistics): Lyapunov equation (35)."""
import numpy as np
import pytest
import scipy.linalg as sla

from design import DesignError, control_gain, servo_plant, stationary_statistics
from design.solvers import lyap_residual
from design.statistics import compensated_plant_matrix, driving_intensity


@pytest.fixture(scope="module")
def case():
    p = servo_plant()
    H = np.array([[1 / np.sqrt(0.008)], [0.0], [0.0], [0.0]])
    G, _ = control_gain(p.N(0.2), p.B, p.C, 0.01)
    return p, G, H


def test_residual_and_symmetry(case):
    p, G, H = case
    st = stationary_statistics(p, 0.2, 0.3, G, H, R=1e-3, W=1e-6, V=1e-5)
    N_t = compensated_plant_matrix(p.N(0.2), p.N(0.3), p.B, p.C, G, H)
    Q_t = driving_intensity(H, 1e-3, 1e-6, 1e-5)
    assert lyap_residual(N_t, st.X_t, Q_t) <= 1e-9
    np.testing.assert_array_equal(st.X_t, st.X_t.T)
    assert np.min(np.linalg.eigvalsh(st.X_t / np.sqrt(np.outer(np.diag(st.X_t), np.diag(st.X_t))))) > -1e-9


def test_estimation_error_covariance_is_eq_27(case):
    """With N(sigma_x) = N(sigma_z): X - Y - Y^T + Z solves Eq. (27)."""
    p, G, H = case
    R, W, V = 1e-3, 2e-6, 3e-5
    st = stationary_statistics(p, 0.2, 0.2, G, H, R=R, W=W, V=V)
    n = 4
    X, Y, Z = st.X_t[:n, :n], st.X_t[:n, n:], st.X_t[n:, n:]
    Xe = X - Y - Y.T + Z
    A = p.N(0.2) - H @ p.C
    ref = sla.solve_continuous_lyapunov(A, -(H * R @ H.T + W * np.eye(n) + H * V @ H.T))
    np.testing.assert_allclose(Xe, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())


def test_sigma_x2_equals_sigma_z2_when_gains_agree(case):
    """L = e1 cancels every pole but the integrator: x~2..4 are not driven by r (W = V = 0)."""
    p, G, H = case
    st = stationary_statistics(p, 0.2, 0.2, G, H, R=1e-3)
    assert st.sigma_x[1] == pytest.approx(st.sigma_z[1], rel=1e-8)
    assert st.sigma_plant_inputs[0] == pytest.approx(st.sigma_x[1], rel=1e-12)
    assert st.sigma_compensator_inputs[0] == pytest.approx(st.sigma_z[1], rel=1e-12)


def test_sigma_scales_with_sqrt_R(case):
    p, G, H = case
    a = stationary_statistics(p, 0.2, 0.3, G, H, R=1e-3)
    b = stationary_statistics(p, 0.2, 0.3, G, H, R=1e-5)
    np.testing.assert_allclose(a.sigma_x / b.sigma_x, 10.0, rtol=1e-9)


def test_V_enters_like_R(case):
    """Gamma_t W_t Gamma_t^T has H (R + V) H^T in the compensator block."""
    p, G, H = case
    a = stationary_statistics(p, 0.2, 0.3, G, H, R=1e-3, V=2e-3)
    b = stationary_statistics(p, 0.2, 0.3, G, H, R=3e-3)
    np.testing.assert_allclose(a.X_t, b.X_t, rtol=1e-12, atol=1e-300)


def test_unstable_loop_and_bad_intensity_are_errors(case):
    p, G, H = case
    with pytest.raises(DesignError, match="not stable"):
        stationary_statistics(p, 0.2, 0.2, -G, H, R=1e-3)
    with pytest.raises(DesignError, match="R must be positive semi-definite"):
        stationary_statistics(p, 0.2, 0.2, G, H, R=-1.0)
    with pytest.raises(DesignError, match="W must be"):
        stationary_statistics(p, 0.2, 0.2, G, H, R=1.0, W=np.ones((3, 3)))

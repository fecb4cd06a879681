"""Quasi-linear prediction of a fixed compensator's loop: what a Monte Carlo run should see.

The design's operating points (steps 6-11) each have their own ``G``; the
compensator that is shipped has the final constant ``G`` and, for the
QLQG/LTR compensator, the IRIDF function ``f`` (step 15) in place of
``N_c z2``. Its statistically linearized loop at a command intensity ``R`` is
Eq. (39) with

* the plant's describing gains ``N_k(sigma_k)`` of ``sigma_k^2 = c_k^T X c_k``
  (Coulomb friction: ``sqrt(2/pi) T_c / sigma_x2``),
* the compensator's describing gains: the RIDF of its element functions at
  ``sigma`` of ``c_k^T Z c_k`` (:func:`design.iridf.table_ridf` of the table,
  or a constant for the LQG/LTR compensator's linear model),

and the stationary covariance of Eq. (35) (:func:`design.statistics.stationary_statistics`).
:func:`predict_loop` solves this fixed point (in ``log sigma``, SciPy's
``root``, tolerance :data:`TOL`).

:func:`sampled_loop_covariance` gives, for the same linearized loop, the
covariance at the communication points of a co-simulation with step ``h``
(zero-order hold of ``u``, ``y`` and a command sequence of variance ``R/h``):
the exact discrete-time counterpart of Eq. (35), which separates the effect
of sampling from that of statistical linearization.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import root

from .errors import ConvergenceError, DesignError
from .statistics import Statistics, stationary_statistics

__all__ = ["TOL", "Prediction", "compensator_gain_function", "predict_loop", "sampled_loop_covariance"]

#: Tolerance of the fixed point on ``log sigma``.
TOL = 1e-12


@dataclass(frozen=True, eq=False)
class Prediction:
    """Quasi-linear prediction of a loop at one ``R``.

    Attributes
    ----------
    R : float
    sigma_x2 : float
        Standard deviation of the (first) plant element's input (the load speed x2).
    sigma_z2 : float
        Standard deviation of the (first) compensator element's input (z2).
    describing_gain : float
        Plant element's describing gain at ``sigma_x2`` (Coulomb: ``N_c``).
    describing_gain_compensator : float
        Compensator element's describing gain at ``sigma_z2``.
    gains_plant, gains_compensator : (k,) ndarray
    statistics : Statistics
        Eq. (35) at the fixed point.
    """

    R: float
    sigma_x2: float
    sigma_z2: float
    describing_gain: float
    describing_gain_compensator: float
    gains_plant: np.ndarray
    gains_compensator: np.ndarray
    statistics: Statistics


def compensator_gain_function(design, kind):
    """Describing gains of the shipped compensator's elements as a function of sigma.

    ``kind="qlqg"``: the RIDF of the IRIDF tables (:func:`design.iridf.table_ridf`);
    ``kind="lqg"``: the LQG/LTR compensator's constant ``linear_gain``.
    """
    if kind == "lqg":
        g = float(design.lqg_ltr.linear_gain)
        return lambda sigma: np.full(np.size(sigma), g)
    if kind != "qlqg":
        raise DesignError(f"kind must be 'qlqg' or 'lqg', got {kind!r}")
    if design.nonlinearity is None:
        raise DesignError("the design has no IRIDF table (one operating point): no QLQG/LTR compensator")
    from .iridf import table_ridf
    tables = design.nonlinearity
    return lambda sigma: np.array([table_ridf(x, f, float(s)) for (x, f), s in
                                   zip(tables, np.reshape(sigma, -1))])


def predict_loop(plant, G, H, R, compensator_gains, *, W=0.0, V=0.0, sigma0=None, tol=TOL):
    """The statistically linearized loop of a fixed compensator at ``R``: Eq. (39), (35).

    Parameters
    ----------
    plant : design.plant.Plant
        The plant (its elements give ``N_k(sigma)``).
    G, H : array_like
        Control and filter gain of the compensator, Eq. (38), (37).
    R : float
        Command intensity (> 0).
    compensator_gains : callable
        ``sigma (k,) -> (k,)`` describing gains of the compensator's elements
        (:func:`compensator_gain_function`).
    W, V : float
        Process and measurement noise intensities of Eq. (35).
    sigma0 : (2k,) array_like, optional
        Start (plant then compensator sigmas); default from unit gains.
    tol : float
        Tolerance on ``max |log sigma_new - log sigma|``.

    Returns
    -------
    Prediction

    Raises
    ------
    ConvergenceError
        If the fixed point is not found.
    """
    k = plant.n_elements
    if isinstance(R, bool) or not isinstance(R, (int, float)) or not math.isfinite(R) or R <= 0:
        raise DesignError(f"R must be a finite number > 0, got R={R!r}")

    def stats(s):
        sig = np.exp(s)
        return stationary_statistics(plant, plant.describing_gains(sig[:k]), compensator_gains(sig[k:]),
                                     G, H, R, W, V)

    def F(s):
        st = stats(s)
        return np.log(np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs])) - s

    if sigma0 is None:
        st = stationary_statistics(plant, 1.0, 1.0, G, H, R, W, V)
        s0 = np.log(np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs]))
    else:
        s0 = np.log(np.asarray(sigma0, dtype=float).reshape(-1))
    sol = root(F, s0, method="hybr", options={"xtol": 1e-14})
    res = float(np.max(np.abs(F(sol.x)))) if np.all(np.isfinite(sol.x)) else math.inf
    floor = _rounding_floor(plant, sol.x, compensator_gains, G, H) if math.isfinite(res) else 0.0
    if not res <= max(tol, floor):
        raise ConvergenceError(f"quasi-linear prediction at R={R!r}: no fixed point found (residual "
                               f"{res:.3g} > tol = {tol:g} and > the rounding floor {floor:.3g} that the loop's "
                               f"conditioning explains; the root finder: {sol.message})", [])
    st = stats(sol.x)
    sig = np.exp(sol.x)
    gx = plant.describing_gains(sig[:k])
    gz = np.asarray(compensator_gains(sig[k:]), dtype=float)
    return Prediction(R=float(R), sigma_x2=float(st.sigma_plant_inputs[0]),
                      sigma_z2=float(st.sigma_compensator_inputs[0]), describing_gain=float(gx[0]),
                      describing_gain_compensator=float(gz[0]), gains_plant=gx, gains_compensator=gz,
                      statistics=st)


def _rounding_floor(plant, s, compensator_gains, G, H):
    """What rounding explains of ``|F(s)|`` at ``s``: the solvers' backward-error bound times the
    condition estimate of the scaled compensated plant (as :mod:`design.psi` judges its Newton)."""
    from .solvers import rounding_floor
    from .statistics import compensated_plant_matrix

    k = plant.n_elements
    sig = np.exp(s)
    N_t = compensated_plant_matrix(plant.N(plant.describing_gains(sig[:k])),
                                   plant.N(compensator_gains(sig[k:])), plant.B, plant.C, G, H)
    return rounding_floor(N_t)


def sampled_loop_covariance(plant, gains_plant, gains_compensator, G, H, R, h):
    """Covariance of ``[x; z]`` at the communication points ``t_k = k h`` of a co-simulation.

    The linearized plant ``x' = N(N_x) x + B u`` and compensator
    ``z' = (N(N_z) - B G - H C) z + H (y - r)`` each step exactly over
    ``[t_k, t_k + h]`` with ``u = -G z_k``, ``y = C x_k`` and ``r = r_k`` held
    (Jacobi coupling), ``r_k`` white with variance ``R / h``. The stationary
    covariance solves the discrete Lyapunov equation
    ``P = Phi P Phi^T + Gamma (R / h) Gamma^T``; as ``h -> 0`` it tends to
    ``X_t`` of Eq. (35).

    Returns
    -------
    P : (2n, 2n) ndarray
    """
    n = plant.n
    B, C = plant.B, plant.C
    G = np.asarray(G, dtype=float).reshape(plant.m, n)
    H = np.asarray(H, dtype=float).reshape(n, plant.p)
    Nx = plant.N(gains_plant)
    M = plant.N(gains_compensator) - B @ G - H @ C

    def zoh(A, Bi):
        """exp(A h) and int_0^h exp(A s) ds Bi (one block exponential)."""
        m = Bi.shape[1]
        E = sla.expm(np.block([[A, Bi], [np.zeros((m, n)), np.zeros((m, m))]]) * h)
        return E[:n, :n], E[:n, n:]

    Ax, Bx = zoh(Nx, B)
    Az, Bz = zoh(M, H)
    Phi = np.block([[Ax, -Bx @ G], [Bz @ C, Az]])
    Gam = np.vstack([np.zeros((n, plant.p)), -Bz])
    Rm = np.atleast_2d(np.asarray(R, dtype=float)) / h
    if np.max(np.abs(np.linalg.eigvals(Phi))) >= 1:
        raise DesignError(f"the sampled loop with h={h!r} is unstable")
    Q = Gam @ Rm @ Gam.T
    # Balanced (diagonal similarity, powers of two) as design.solvers does for Eq. (35):
    # the states differ in scale by orders of magnitude.
    _, (d, _) = sla.matrix_balance(Phi, permute=False, separate=True)
    Pb = sla.solve_discrete_lyapunov(Phi * (1.0 / d)[:, None] * d[None, :],
                                     Q * (1.0 / d)[:, None] * (1.0 / d)[None, :])
    P = Pb * d[:, None] * d[None, :]
    P = 0.5 * (P + P.T)
    res = np.linalg.norm(Phi @ P @ Phi.T + Q - P) / (np.linalg.norm(P) + np.linalg.norm(Q))
    if not res <= 1e-9:
        raise DesignError(f"discrete Lyapunov equation of the sampled loop: residual {res:.3g}")
    return P

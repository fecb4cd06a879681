"""Stationary statistics of the compensated plant, paper section 2.3, Eq. (35).

The statistically linearized compensated plant, Eq. (4) / (39)::

    [x']   [ N(sigma_x)   -B G                 ] [x]   [ 0   Gamma  0 ] [r]
    [z'] = [ H C          N(sigma_z) - B G - H C] [z] + [-H   0      H ] [w]
                                                                        [v]

driven by white noise with intensities ``R`` (command, fictitious), ``W``
(process) and ``V`` (measurement). Its stationary covariance ``X_t`` solves
the Lyapunov equation (35)::

    N_t X_t + X_t N_t^T + Gamma_t W_t Gamma_t^T = 0,   X_t = [[X, Y], [Y^T, Z]].

The plant's describing gains come from ``sigma_x`` (the plant states ``x``),
the compensator's from ``sigma_z`` (its states ``z``), separately.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DesignError
from .solvers import lyap

__all__ = [
    "Statistics",
    "compensated_plant_matrix",
    "driving_intensity",
    "stationary_statistics",
]


def _intensity(name, value, size):
    """A scalar (times I) or a (size, size) symmetric PSD matrix."""
    if isinstance(value, bool):
        raise DesignError(f"{name} must be a number or a matrix, got {value!r}")
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = float(a) * np.eye(size)
    if a.shape != (size, size) or not np.all(np.isfinite(a)):
        raise DesignError(f"{name} must be a finite scalar or a ({size}, {size}) matrix, got {value!r}")
    if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
        raise DesignError(f"{name} must be symmetric, got {a.tolist()}")
    if np.min(np.linalg.eigvalsh(a)) < -1e-12 * max(1.0, np.abs(a).max()):
        raise DesignError(f"{name} must be positive semi-definite (an intensity), got {a.tolist()}")
    return a


def compensated_plant_matrix(N_x, N_z, B, C, G, H):
    """``N_t`` of Eq. (35): the compensated plant's system matrix, Eq. (4) / (39).

    ``N_t = [[N(sigma_x), -B G], [H C, N(sigma_z) - B G - H C]]``.

    Parameters
    ----------
    N_x, N_z : (n, n) ndarray
        Plant matrix linearized with the plant's and with the compensator's
        describing gains.
    B : (n, m) ndarray
    C : (p, n) ndarray
    G : (m, n) ndarray
        Control gain.
    H : (n, p) ndarray
        Filter gain.

    Returns
    -------
    N_t : (2n, 2n) ndarray
    """
    BG = B @ G
    HC = H @ C
    return np.block([[N_x, -BG], [HC, N_z - BG - HC]])


def driving_intensity(H, R, W=0.0, V=0.0, Gamma=None):
    """``Gamma_t W_t Gamma_t^T`` of Eq. (35).

    With ``Gamma_t = [[0, Gamma, 0], [-H, 0, H]]`` and
    ``W_t = blockdiag(R, W, V)``, this is
    ``blockdiag(Gamma W Gamma^T, H (R + V) H^T)``.

    Parameters
    ----------
    H : (n, p) ndarray
        Filter gain.
    R : float or (p, p) array_like
        Command intensity (>= 0).
    W : float or (q, q) array_like, optional
        Process-noise intensity (>= 0); default 0.
    V : float or (p, p) array_like, optional
        Measurement-noise intensity (>= 0); default 0.
    Gamma : (n, q) array_like, optional
        Process-noise input matrix; default the identity (``q = n``).

    Returns
    -------
    Q_t : (2n, 2n) ndarray
    """
    H = np.asarray(H, dtype=float)
    n, p = H.shape
    Gamma = np.eye(n) if Gamma is None else np.asarray(Gamma, dtype=float).reshape(n, -1)
    if not np.all(np.isfinite(Gamma)):
        raise DesignError(f"Gamma must be finite, got {Gamma.tolist()}")
    R = _intensity("R", R, p)
    W = _intensity("W", W, Gamma.shape[1])
    V = _intensity("V", V, p)
    Q = np.zeros((2 * n, 2 * n))
    Q[:n, :n] = Gamma @ W @ Gamma.T
    Q[n:, n:] = H @ (R + V) @ H.T
    return Q


@dataclass(frozen=True, eq=False)
class Statistics:
    """Stationary statistics of the compensated plant (Eq. (35)).

    Attributes
    ----------
    X_t : (2n, 2n) ndarray
        Covariance of ``[x; z]``.
    sigma_x : (n,) ndarray
        Standard deviations of the plant states.
    sigma_z : (n,) ndarray
        Standard deviations of the compensator states.
    sigma_plant_inputs : (k,) ndarray
        Standard deviations of the elements' inputs ``c_k . x`` in the plant.
    sigma_compensator_inputs : (k,) ndarray
        The same in the compensator, ``c_k . z``.
    """

    X_t: np.ndarray
    sigma_x: np.ndarray
    sigma_z: np.ndarray
    sigma_plant_inputs: np.ndarray
    sigma_compensator_inputs: np.ndarray


def _stats(X_t, n, rows):
    X = X_t[:n, :n]
    Z = X_t[n:, n:]
    d = np.diag(X_t)
    if np.any(d < 0) or not np.all(np.isfinite(d)):
        raise DesignError("Eq. (35) gave a covariance with negative or non-finite variances "
                          f"({', '.join(f'{v:.3g}' for v in d)}): the compensated plant is too ill-conditioned "
                          "at these describing gains for its small variances to be resolved (a nearly stuck load)")
    sp = np.sqrt(np.maximum(np.einsum("ki,ij,kj->k", rows, X, rows), 0.0))
    sc = np.sqrt(np.maximum(np.einsum("ki,ij,kj->k", rows, Z, rows), 0.0))
    return Statistics(X_t=X_t, sigma_x=np.sqrt(d[:n]), sigma_z=np.sqrt(d[n:]),
                      sigma_plant_inputs=sp, sigma_compensator_inputs=sc)


def stationary_statistics(plant, gains_plant, gains_compensator, G, H, R, W=0.0, V=0.0,
                          Gamma=None):
    """Solve the compensated-plant Lyapunov equation, Eq. (35).

    Parameters
    ----------
    plant : design.plant.Plant
        Design plant (A0, B, C and elements).
    gains_plant : float or (k,) array_like
        Describing gains in the plant, ``N(sigma_x)``.
    gains_compensator : float or (k,) array_like
        Describing gains in the compensator, ``N(sigma_z)``.
    G : (m, n) array_like
        Control gain.
    H : (n, p) array_like
        Filter gain.
    R, W, V : float or matrix
        Intensities of command, process noise and measurement noise (>= 0).
    Gamma : (n, q) array_like, optional
        Process-noise input matrix (default identity).

    Returns
    -------
    Statistics

    Raises
    ------
    DesignError
        If the compensated plant is unstable (no stationary covariance), an
        intensity is not admissible or the residual check fails.

    Examples
    --------
    >>> from design.plant import servo_plant
    >>> import numpy as np
    >>> p = servo_plant()
    >>> H = np.array([[1 / np.sqrt(0.008)], [0], [0], [0]])
    >>> G = np.array([[10.0, 0.0339, 8.149, 0.00133]])
    >>> st = stationary_statistics(p, 1.0, 1.0, G, H, R=1e-4)
    >>> bool(st.sigma_x[1] > 0)
    True
    """
    n = plant.n
    G = np.asarray(G, dtype=float).reshape(plant.m, n)
    H = np.asarray(H, dtype=float).reshape(n, plant.p)
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(H))):
        raise DesignError("G and H must be finite")
    N_t = compensated_plant_matrix(plant.N(gains_plant), plant.N(gains_compensator),
                                   plant.B, plant.C, G, H)
    Q_t = driving_intensity(H, R, W, V, Gamma)
    X_t = lyap(N_t, Q_t, what="Lyapunov equation (35) of the compensated plant", covariance=True)
    return _stats(X_t, n, plant.input_rows())

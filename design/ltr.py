"""Loop transfer recovery by the cheap-control (Q)LQR problem, paper section 2.2.

With ``Q = C^T C`` and a small control weight ``rho`` the regulator recovers
the target filter loop, Eq. (20)-(25). The correction term ``Psi`` of the
modified CARE, Eq. (16)-(17), is neglected as in the paper (it vanishes for
good recovery), so the CARE and the Lyapunov equation (35) decouple.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DesignError
from .solvers import care

__all__ = ["control_gain"]


def control_gain(N, B, C, rho, S0=None):
    """Control gain ``G = B^T S / rho``, Eq. (15), from the CARE, Eq. (16) with ``Psi = 0``.

    ``C^T C + S N + N^T S - S B B^T S / rho = 0`` (Eq. (19) without ``Psi``).

    Parameters
    ----------
    N : (n, n) array_like
        Statistically linearized plant matrix.
    B : (n, m) array_like
        Input matrix.
    C : (p, n) array_like
        Output matrix; the state weight is ``Q = C^T C``.
    rho : float
        Control weighting parameter (> 0), e.g. the paper's 0.01.
    S0 : (n, n) array_like, optional
        Warm start for the CARE (the solution at a nearby ``N``).

    Returns
    -------
    G : (m, n) ndarray
        Control gain, Eq. (15).
    S : (n, n) ndarray
        Stabilizing Riccati matrix.

    Raises
    ------
    DesignError
        If an argument is not admissible or there is no stabilizing solution.

    Examples
    --------
    >>> from design.plant import servo_plant
    >>> p = servo_plant()
    >>> G, S = control_gain(p.N(1.0), p.B, p.C, 0.01)
    >>> [round(float(g), 4) for g in G[0]]
    [10.0, 0.0339, 8.1488, 0.0013]
    """
    N = np.asarray(N, dtype=float)
    if N.ndim != 2 or N.shape[0] != N.shape[1] or not np.all(np.isfinite(N)):
        raise DesignError(f"N must be a finite square matrix, got shape {N.shape}")
    n = N.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise DesignError(f"B must be a matrix with {n} rows, got shape {B.shape}")
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if C.shape[1] != n:
        raise DesignError(f"C must be a matrix with {n} columns, got shape {C.shape}")
    if isinstance(rho, bool) or not isinstance(rho, (int, float, np.floating)) \
            or not math.isfinite(rho) or rho <= 0:
        raise DesignError(f"rho must be a finite number > 0, got rho={rho!r}")
    S = care(N, B, C.T @ C, float(rho), S0=S0, what="CARE Eq. (16) (Psi neglected)")
    return B.T @ S / rho, S

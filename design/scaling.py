"""Diagonal state scaling (balancing) of a plant before its Riccati, Lyapunov and PBH computations.

A servo's states differ in scale by many orders of magnitude (rad, rad/s of a
load, twist of a stiff gearbox, motor speed): the entries of ``N`` run from
1e-2 to 1e9 for a stiff gearbox. Computations on such a matrix lose accuracy
in the small entries, and a tolerance relative to its largest entry misjudges
the small ones. A diagonal similarity ``x = D x_s`` whose entries are powers
of two (exact in floating point) balances the system matrix

    [[N, B],
     [C, 0]]

(LAPACK ``gebal``, :func:`scipy.linalg.matrix_balance`), so that the scaled
``N_s = D^-1 N D``, ``B_s = D^-1 B``, ``C_s = C D`` have rows and columns of
comparable norms. Results map back exactly: ``S = D^-1 S_s D^-1`` for a
Riccati solution (a quadratic form of ``x``), ``X = D X_s D`` for a
covariance of ``x``.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["state_scaling"]


def state_scaling(A, B=None, C=None):
    """Diagonal ``D`` (powers of two) that balances ``[[A, B], [C, 0]]``; returned as a vector.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like, optional
        Input matrix (its column scale is balanced with the states').
    C : (p, n) array_like, optional
        Output matrix or the rows of a weight (e.g. ``Q``).

    Returns
    -------
    d : (n,) ndarray
        ``D = diag(d)``; ``D^-1 A D``, ``D^-1 B`` and ``C D`` are balanced.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.zeros((n, 0)) if B is None else np.asarray(B, dtype=float).reshape(n, -1)
    C = np.zeros((0, n)) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    k = max(B.shape[1], C.shape[0])
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n:n + B.shape[1]] = np.abs(B)
    M[n:n + C.shape[0], :n] = np.abs(C)
    if not np.all(np.isfinite(M)):
        return np.ones(n)
    _, (d, _) = sla.matrix_balance(M, permute=False, separate=True)
    # The input/output index n is balanced too; dividing by its scale keeps B_s and C_s balanced.
    return d[:n] / d[n] if k else d[:n]

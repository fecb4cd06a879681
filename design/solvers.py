"""Riccati and Lyapunov solvers (SciPy) with residual checks.

Every solution is checked by its relative residual before it is returned, so a
bad solve raises :class:`~design.errors.DesignError` instead of propagating a
wrong or NaN result. Relative residuals are the Frobenius norm of the residual
divided by the sum of the norms of the terms of the equation.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from .errors import DesignError

__all__ = [
    "care",
    "care_residual",
    "lyap",
    "lyap_residual",
    "is_hurwitz",
    "RESIDUAL_TOL",
]

#: Largest relative residual accepted from any solve.
RESIDUAL_TOL = 1e-9


def care_residual(A, B, Q, r, S):
    """Relative residual of ``Q + S A + A^T S - S B B^T S / r = 0``.

    Returns ``||res||_F / (||Q||_F + 2 ||S A||_F + ||S B B^T S||_F / r)``.
    """
    SA = S @ A
    SB = S @ B
    SBBS = SB @ SB.T / r
    res = Q + SA + SA.T - SBBS
    den = np.linalg.norm(Q) + 2.0 * np.linalg.norm(SA) + np.linalg.norm(SBBS)
    return float(np.linalg.norm(res) / den) if den > 0 else float(np.linalg.norm(res))


def lyap_residual(A, X, Q):
    """Relative residual of ``A X + X A^T + Q = 0``.

    Returns ``||res||_F / (2 ||A X||_F + ||Q||_F)``.
    """
    AX = A @ X
    res = AX + AX.T + Q
    den = 2.0 * np.linalg.norm(AX) + np.linalg.norm(Q)
    return float(np.linalg.norm(res) / den) if den > 0 else float(np.linalg.norm(res))


def is_hurwitz(A):
    """True if every eigenvalue of ``A`` has a negative real part."""
    return bool(np.all(np.linalg.eigvals(A).real < 0.0))


def _solve_lyap(A, Q):
    """``A X + X A^T + Q = 0`` by Bartels-Stewart on the balanced ``A``.

    The servo's states differ in scale by orders of magnitude; a diagonal
    similarity ``D^{-1} A D`` with powers of two (exact in floating point,
    :func:`scipy.linalg.matrix_balance`) makes the SciPy solve accurate to
    working precision in the residual of the original equation.
    """
    _, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    Ab = A * (1.0 / d)[:, None] * d[None, :]
    Qb = Q * (1.0 / d)[:, None] * (1.0 / d)[None, :]
    Xb = sla.solve_continuous_lyapunov(Ab, -Qb)
    X = Xb * d[:, None] * d[None, :]
    return 0.5 * (X + X.T)


def lyap(A, Q, what="Lyapunov equation"):
    """Solve ``A X + X A^T + Q = 0`` for a Hurwitz ``A`` (balanced Bartels-Stewart, SciPy).

    Parameters
    ----------
    A : (n, n) ndarray
        Hurwitz matrix (checked).
    Q : (n, n) ndarray
        Symmetric right-hand side.
    what : str
        Name used in error messages.

    Returns
    -------
    X : (n, n) ndarray
        Symmetric solution.

    Raises
    ------
    DesignError
        If ``A`` is not Hurwitz (no stationary solution) or the residual
        exceeds :data:`RESIDUAL_TOL`.
    """
    lam = np.linalg.eigvals(A)
    if not np.all(lam.real < 0.0):
        worst = lam[np.argmax(lam.real)]
        raise DesignError(f"{what}: the system matrix is not stable (eigenvalue {complex(worst):.6g}), "
                          "so there is no stationary covariance")
    X = _solve_lyap(A, Q)
    r = lyap_residual(A, X, Q)
    if not r <= RESIDUAL_TOL:
        raise DesignError(f"{what}: relative residual {r:.3g} exceeds {RESIDUAL_TOL:g}")
    return X


def _newton_kleinman(A, B, Q, r, S, max_steps=8, tol=1e-12):
    """Kleinman's Newton iteration for the CARE from a stabilizing guess ``S``.

    Each step solves ``(A - B K)^T S + S (A - B K) + Q + r K^T K = 0`` with
    ``K = B^T S_prev / r``. From a stabilizing ``K`` every iterate is
    stabilizing and the iterates converge quadratically to the stabilizing
    solution (Kleinman 1968), so only the first gain is checked. Stops when
    the relative residual is <= ``tol``; returns ``(S, residual)`` or
    ``(None, inf)`` if the guess does not stabilize or the steps run out.
    """
    K = B.T @ S / r
    if not is_hurwitz(A - B @ K):
        return None, math.inf
    for _ in range(max_steps):
        S = _solve_lyap((A - B @ K).T, Q + r * (K.T @ K))
        res = care_residual(A, B, Q, r, S)
        if res <= tol:
            return S, res
        K = B.T @ S / r
    return None, math.inf


def care(A, B, Q, r, S0=None, what="CARE"):
    """Stabilizing solution of ``Q + S A + A^T S - S B B^T S / r = 0``.

    Without ``S0`` SciPy's :func:`scipy.linalg.solve_continuous_are` (balanced
    Schur method) is used. With a guess ``S0`` whose gain ``B^T S0 / r``
    stabilizes ``A`` (e.g. the solution for a nearby ``A``, as in the
    describing-gain iteration) Kleinman's Newton iteration is run from it, each
    step a SciPy Lyapunov solve; it falls back to the Schur method if the guess
    does not stabilize or the residual is not met. The result is polished by
    one Newton step if its residual exceeds the tolerance.

    Parameters
    ----------
    A : (n, n) ndarray
    B : (n, m) ndarray
    Q : (n, n) ndarray
        Symmetric positive semi-definite weight.
    r : float
        Scalar control weight (> 0); the control weight matrix is ``r I``.
    S0 : (n, n) ndarray, optional
        Warm start.
    what : str
        Name used in error messages.

    Returns
    -------
    S : (n, n) ndarray
        Symmetric stabilizing solution.

    Raises
    ------
    DesignError
        If no stabilizing solution with relative residual <= :data:`RESIDUAL_TOL`
        is found.
    """
    S = None
    if S0 is not None:
        S, res = _newton_kleinman(A, B, Q, r, np.asarray(S0, dtype=float))
    if S is None:
        try:
            S = sla.solve_continuous_are(A, B, Q, r * np.eye(B.shape[1]))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"{what}: no stabilizing solution ({exc})") from exc
        S = 0.5 * (S + S.T)
        res = care_residual(A, B, Q, r, S)
        if not res <= 1e-12:            # polish by Newton steps from the Schur solution
            S_polished, res_polished = _newton_kleinman(A, B, Q, r, S, max_steps=3)
            if S_polished is not None and res_polished < res:
                S, res = S_polished, res_polished
    if not res <= RESIDUAL_TOL:
        raise DesignError(f"{what}: relative residual {res:.3g} exceeds {RESIDUAL_TOL:g}")
    if not is_hurwitz(A - B @ (B.T @ S) / r):
        raise DesignError(f"{what}: the solution found does not stabilize A - B B^T S / r")
    return S

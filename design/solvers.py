"""Riccati and Lyapunov solvers (SciPy) on the scaled system, with residual checks.

Every equation is solved in scaled states ``x = D x_s`` (:func:`design.scaling.state_scaling`:
a diagonal ``D`` of powers of two, exact in floating point) and mapped back.
Every solution is checked before it is returned, so a bad solve raises
:class:`~design.errors.DesignError` instead of propagating a wrong or NaN result.

The check is the solution's normwise backward error in the scaled states,
e.g. for the Lyapunov equation ``A X + X A^T + Q = 0``::

    eta = ||A X + X A^T + Q||_F / (2 ||A||_F ||X||_F + ||Q||_F),

the relative size of the smallest perturbation of the data for which the
computed ``X`` is exact. It is judged against what the computation can
reach, not a fixed number: a backward-stable solve (Bartels-Stewart, or a
Newton-refined Riccati solution, whose last step is such a solve) meets
``eta <= c n^2 u`` with ``u`` the unit round-off (Higham, *Accuracy and
Stability of Numerical Algorithms*, 2nd ed., section 16.2, the residual bound
of the Sylvester equation with its dimension-dependent constant). The
conditioning of the problem then decides how far the solution may be from the
exact one (its forward error is at most ``eta`` times the condition number),
which an error message states: an ill-conditioned problem is not refused for
a residual that its conditioning explains.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.linalg as sla

from .errors import DesignError
from .scaling import state_scaling

__all__ = [
    "care",
    "care_residual",
    "lyap",
    "lyap_residual",
    "backward_error_bound",
    "is_hurwitz",
    "condition_estimate",
    "rounding_floor",
]

#: The unit round-off of IEEE double precision.
EPS = float(np.finfo(float).eps)

#: The constant ``c`` of the bound ``c n^2 u`` (section 16.2 of Higham's book leaves it
#: "modest"; 64 covers the Schur reductions, the triangular solve and the back transformation).
_C = 64.0


def backward_error_bound(n):
    """The largest normwise backward error accepted from a solve with ``n`` states: ``64 n^2 u``."""
    return _C * n * n * EPS


def care_residual(A, B, Q, r, S):
    """Normwise backward error of ``Q + S A + A^T S - S B B^T S / r = 0``.

    Returns ``||res||_F / (||Q||_F + 2 ||A||_F ||S||_F + ||B^T S||_F^2 / r)``.
    """
    SA = S @ A
    SB = S @ B
    SBBS = SB @ SB.T / r
    res = Q + SA + SA.T - SBBS
    den = np.linalg.norm(Q) + 2.0 * np.linalg.norm(A) * np.linalg.norm(S) + np.linalg.norm(SB) ** 2 / r
    return float(np.linalg.norm(res) / den) if den > 0 else float(np.linalg.norm(res))


def lyap_residual(A, X, Q):
    """Normwise backward error of ``A X + X A^T + Q = 0``.

    Returns ``||res||_F / (2 ||A||_F ||X||_F + ||Q||_F)``.
    """
    AX = A @ X
    res = AX + AX.T + Q
    den = 2.0 * np.linalg.norm(A) * np.linalg.norm(X) + np.linalg.norm(Q)
    return float(np.linalg.norm(res) / den) if den > 0 else float(np.linalg.norm(res))


def is_hurwitz(A):
    """True if every eigenvalue of ``A`` has a negative real part."""
    return bool(np.all(np.linalg.eigvals(A).real < 0.0))


def condition_estimate(A):
    """``||A||_F / (2 min |Re lambda(A)|)``: a lower bound of the condition of ``X -> A X + X A^T``.

    The Lyapunov operator of a stable ``A`` has the smallest singular value at
    most ``2 min |Re lambda|`` and its norm is at least ``||A||``; the forward
    error of a Lyapunov (or Newton-Riccati) solution is up to this times its
    backward error.
    """
    lam = np.linalg.eigvals(A)
    m = float(np.min(np.abs(lam.real))) if lam.size else 0.0
    return math.inf if m == 0.0 else float(np.linalg.norm(A)) / (2.0 * m)


def rounding_floor(A, d=None):
    """What rounding explains of a solve with the matrix ``A``: :func:`backward_error_bound` times
    :func:`condition_estimate` of ``A`` in the scaled states ``x = D x_s`` (``d``, default
    :func:`design.scaling.state_scaling` of ``A``): the relative forward-error bound of the solution,
    and the floor below which a residual built from such solves cannot be pushed."""
    A = np.asarray(A, dtype=float)
    d = state_scaling(A) if d is None else np.asarray(d, dtype=float)
    return backward_error_bound(A.shape[0]) * condition_estimate(_scaled(A, d))


def _scaled(A, d):
    return A / d[:, None] * d[None, :]


def _solve_lyap_scaled(As, Qs):
    # SciPy warns (and perturbs) when lambda_i + lambda_j ~ 0; the caller's backward-error
    # check judges the result, so the warning would only repeat what it reports.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        Xs = sla.solve_continuous_lyapunov(As, -Qs)
    return 0.5 * (Xs + Xs.T)


def _check(what, eta, n, A_cl):
    bound = backward_error_bound(n)
    if not eta <= bound:
        raise DesignError(
            f"{what}: backward error {eta:.3g} of the solution exceeds {bound:.3g} (64 n^2 u for n = {n}: "
            f"what a backward-stable solve reaches); the problem's condition estimate is "
            f"{condition_estimate(A_cl):.3g}")


def lyap(A, Q, what="Lyapunov equation", covariance=False):
    """Solve ``A X + X A^T + Q = 0`` for a Hurwitz ``A`` (Bartels-Stewart on the scaled ``A``, SciPy).

    Parameters
    ----------
    A : (n, n) ndarray
        Hurwitz matrix (checked).
    Q : (n, n) ndarray
        Symmetric right-hand side.
    what : str
        Name used in error messages.
    covariance : bool
        ``X`` is a covariance (``Q`` positive semi-definite): a diagonal entry
        below zero by no more than the solve's forward-error bound (the
        condition estimate times :func:`backward_error_bound`, relative to
        ``||X||`` in the scaled states) is a zero variance and set to 0; one
        further below is an error.

    Returns
    -------
    X : (n, n) ndarray
        Symmetric solution.

    Raises
    ------
    DesignError
        If ``A`` is not Hurwitz (no stationary solution) or the backward error
        of the solution in the scaled states exceeds :func:`backward_error_bound`.
    """
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(Q))):
        raise DesignError(f"{what}: the equation's data are not finite")
    lam = np.linalg.eigvals(A)
    if not np.all(lam.real < 0.0):
        worst = lam[np.argmax(lam.real)]
        raise DesignError(f"{what}: the system matrix is not stable (eigenvalue {complex(worst):.6g}), "
                          "so there is no stationary covariance")
    d = state_scaling(A)
    As = _scaled(A, d)
    Qs = Q / d[:, None] / d[None, :]            # X = D X_s D, so Q_s = D^-1 Q D^-1
    Xs = _solve_lyap_scaled(As, Qs)
    _check(what, lyap_residual(As, Xs, Qs), A.shape[0], As)
    if covariance:
        floor = rounding_floor(A, d) * float(np.linalg.norm(Xs))
        diag = np.diag(Xs).copy()
        tiny = (diag < 0.0) & (diag >= -floor)
        if np.any(tiny):                  # zero variances that rounding put just below zero
            Xs[np.diag_indices_from(Xs)] = np.where(tiny, 0.0, diag)
    return Xs * d[:, None] * d[None, :]


def _newton_kleinman(A, B, Q, r, S, max_steps=8, tol=0.0):
    """Kleinman's Newton iteration for the CARE from a stabilizing guess ``S`` (scaled data).

    Each step solves ``(A - B K)^T S + S (A - B K) + Q + r K^T K = 0`` with
    ``K = B^T S_prev / r``. From a stabilizing ``K`` every iterate is
    stabilizing and the iterates converge quadratically to the stabilizing
    solution (Kleinman 1968), so only the first gain is checked. Stops when the
    backward error is <= ``tol`` or stops falling; returns ``(S, eta)`` of the
    best iterate, or ``(None, inf)`` if the guess does not stabilize.
    """
    K = B.T @ S / r
    if not is_hurwitz(A - B @ K):
        return None, math.inf
    best, best_eta = None, math.inf
    for _ in range(max_steps):
        if best is not None and not is_hurwitz(A - B @ K):
            break                         # rounding broke Kleinman's guarantee: keep the best iterate
        S = _solve_lyap_scaled((A - B @ K).T, Q + r * (K.T @ K))
        eta = care_residual(A, B, Q, r, S)
        if not eta < best_eta:            # rounding floor reached (or NaN)
            break
        best, best_eta = S, eta
        if eta <= tol:
            break
        K = B.T @ S / r
    return best, best_eta


def _defect_correction(A, B, Q, r, S, max_steps=6):
    """Newton's method on the CARE in residual form, from a stabilizing ``S`` (scaled data).

    Each step solves ``(A - B K)^T dS + dS (A - B K) = -Res(S)``, ``K = B^T S / r``, and sets
    ``S += dS``. The right-hand side is the small residual, so the Lyapunov solve's rounding is
    relative to it, not to ``||S||`` as in Kleinman's form (which recomputes all of ``S`` each
    step): on an ill-conditioned FARE (an integral design's, condition 4e10) Kleinman's iterates
    stall at a backward error of 2e-11, these reach the 64 n^2 u a backward-stable solve does.
    Returns ``(S, eta)`` of the best iterate.
    """
    best, best_eta = S, care_residual(A, B, Q, r, S)
    for _ in range(max_steps):
        K = B.T @ S / r
        A_cl = A - B @ K
        if not is_hurwitz(A_cl):
            break
        SA = S @ A
        res = Q + SA + SA.T - S @ B @ B.T @ S / r
        dS = _solve_lyap_scaled(A_cl.T, res)
        S = S + 0.5 * (dS + dS.T)
        eta = care_residual(A, B, Q, r, S)
        if not eta < best_eta:
            break
        best, best_eta = S, eta
    return best, best_eta


def _factor(Q):
    """Rows ``F`` with ``Q = F^T F`` for a symmetric PSD ``Q`` (eigen-decomposition)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    keep = w > 0
    return (np.sqrt(w[keep])[:, None] * V[:, keep].T) if np.any(keep) else np.zeros((0, Q.shape[0]))


def care(A, B, Q, r, S0=None, what="CARE"):
    """Stabilizing solution of ``Q + S A + A^T S - S B B^T S / r = 0``.

    Solved in scaled states (module docstring): ``A_s = D^-1 A D``,
    ``B_s = D^-1 B``, ``Q_s = D Q D``, ``S = D^-1 S_s D^-1``. Without ``S0``
    SciPy's :func:`scipy.linalg.solve_continuous_are` (balanced Schur method)
    is used. With a guess ``S0`` whose gain ``B^T S0 / r`` stabilizes ``A``
    (e.g. the solution for a nearby ``A``, as in the describing-gain
    iteration) Kleinman's Newton iteration is run from it, each step a SciPy
    Lyapunov solve; it falls back to the Schur method if the guess does not
    stabilize or the bound is not met. A Schur solution is refined by Newton
    steps until its backward error stops falling.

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
        If no stabilizing solution with a backward error within
        :func:`backward_error_bound` is found (the message gives the
        problem's condition estimate).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = A.shape[0]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(Q))):
        raise DesignError(f"{what}: the equation's data are not finite")
    d = state_scaling(A, B, _factor(Q))
    As, Bs, Qs = _scaled(A, d), B / d[:, None], Q * d[:, None] * d[None, :]
    bound = backward_error_bound(n)
    Ss, eta = None, math.inf
    if S0 is not None:
        S0s = np.asarray(S0, dtype=float) * d[:, None] * d[None, :]
        Ss, eta = _newton_kleinman(As, Bs, Qs, r, S0s, tol=bound)
    if Ss is None or not eta <= bound:
        try:
            Sch = sla.solve_continuous_are(As, Bs, Qs, r * np.eye(Bs.shape[1]))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"{what}: no stabilizing solution ({exc})") from exc
        Sch = 0.5 * (Sch + Sch.T)
        eta_sch = care_residual(As, Bs, Qs, r, Sch)
        if eta_sch < eta:
            Ss, eta = Sch, eta_sch
        if not eta <= bound:                # refine by Newton steps from the Schur solution
            Sn, eta_n = _newton_kleinman(As, Bs, Qs, r, Sch, tol=bound)
            if Sn is not None and eta_n < eta:
                Ss, eta = Sn, eta_n
    if not eta <= bound:                    # the last digits by Newton on the residual
        Sd, eta_d = _defect_correction(As, Bs, Qs, r, Ss)
        if eta_d < eta:
            Ss, eta = Sd, eta_d
    A_cl = As - Bs @ (Bs.T @ Ss) / r
    if not is_hurwitz(A_cl):
        raise DesignError(f"{what}: the solution found does not stabilize A - B B^T S / r")
    _check(what, eta, n, A_cl)
    return Ss / d[:, None] / d[None, :]

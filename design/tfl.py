"""Target filter loop (TFL) design, paper section 2.1 and section 4.1.

* :func:`zero_polynomial_matrix` and :func:`loop_shaping_L`: ``L = Z_c^{-1} z_d``,
  Eq. (41), from the plant's zero polynomials (the TFL cancels all open-loop
  poles except the free integrator, so ``G_fol(s) = C (sI - N)^{-1} L = 1/s``).
* :func:`filter_gain`: the FARE Eq. (10) and ``H = P C^T / mu``, Eq. (9).
* :func:`mu_for_crossover`: ``mu`` for a requested crossover frequency.
* :func:`design_tfl`: all of it for one plant matrix ``N``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .errors import DesignError
from .scaling import state_scaling
from .solvers import care

#: The unit round-off of IEEE double precision.
_EPS = float(np.finfo(float).eps)

__all__ = [
    "TFL",
    "characteristic_coefficients",
    "zero_polynomial_matrix",
    "loop_shaping_L",
    "filter_gain",
    "sigma_max",
    "crossover_frequency",
    "mu_for_crossover",
    "design_tfl",
]


def _square(name, A):
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or not np.all(np.isfinite(A)):
        raise DesignError(f"{name} must be a finite square matrix, got shape {A.shape}")
    return A


def _output(name, C, n):
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if C.ndim != 2 or C.shape[1] != n or not np.all(np.isfinite(C)):
        raise DesignError(f"{name} must be a finite matrix with {n} columns, got shape {C.shape}")
    return C


def _positive(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name} must be a number > 0, got {value!r}") from exc
    if isinstance(value, bool) or not math.isfinite(v) or v <= 0.0:
        raise DesignError(f"{name} must be a finite number > 0, got {name}={value!r}")
    return v


def _adjugate_coefficients(A):
    """Faddeev-LeVerrier: det(sI-A) coefficients and adj(sI-A) = sum_k s^(n-1-k) M_k.

    Returns ``(c, M)`` with ``det(sI - A) = sum_k c[k] s^(n-k)`` (``c[0] = 1``)
    and ``M`` of shape ``(n, n, n)`` (``M[0] = I``).
    """
    n = A.shape[0]
    c = np.zeros(n + 1)
    c[0] = 1.0
    M = np.zeros((n, n, n))
    M[0] = np.eye(n)
    for k in range(1, n + 1):
        AM = A @ M[k - 1]
        c[k] = -np.trace(AM) / k
        if k < n:
            M[k] = AM + c[k] * np.eye(n)
    return c, M


def characteristic_coefficients(A):
    """Coefficients of ``det(sI - A)``, highest power first (leading 1)."""
    return _adjugate_coefficients(_square("A", A))[0]


def zero_polynomial_matrix(A, C):
    """``Z_c`` of Eq. (41): columns are the zero polynomials of ``C (sI - A)^{-1}``.

    Column ``i`` holds the coefficients (highest power ``s^(n-1)`` first) of the
    numerator polynomial ``C adj(sI - A) e_i`` of the transfer function from a
    unit input through ``e_i`` to the (single) output, so that for any ``L``
    ``C adj(sI - A) L = sum_k (Z_c L)[k] s^(n-1-k)``.

    Parameters
    ----------
    A : (n, n) array_like
        Plant matrix (``N`` of the design plant).
    C : (1, n) array_like
        Single-output measurement matrix.

    Returns
    -------
    Z_c : (n, n) ndarray
    """
    A = _square("A", A)
    C = _output("C", C, A.shape[0])
    if C.shape[0] != 1:
        raise DesignError(f"Eq. (41) needs a single output (C with 1 row), got C of shape {C.shape}")
    _, M = _adjugate_coefficients(A)
    return np.vstack([C @ M[k] for k in range(A.shape[0])])


def loop_shaping_L(A, C, z_d=None):
    """``L = Z_c^{-1} z_d``, Eq. (41).

    Parameters
    ----------
    A : (n, n) array_like
        Plant matrix ``N``.
    C : (1, n) array_like
        Single-output measurement matrix.
    z_d : (n,) array_like, optional
        Desired zero polynomial (coefficients, highest power first). Default
        ``det(sI - A) / s``: the TFL cancels every open-loop pole except the
        free integrator (section 4.1), which needs ``A`` to have a pole at 0.

    Returns
    -------
    L : (n,) ndarray

    Raises
    ------
    DesignError
        If the plant has no free integrator (and ``z_d`` is not given), or
        ``Z_c`` is singular (the plant is not observable from ``y``).
    """
    A = _square("A", A)
    n = A.shape[0]
    C = _output("C", C, n)
    # Scaled states x = D x_s (design.scaling): Z_c(A, C) = Z_c(A_s, C_s) D^-1, so L = D L_s.
    d = state_scaling(A, None, C)
    As, Cs = A / d[:, None] * d[None, :], C * d[None, :]
    Z_s = zero_polynomial_matrix(As, Cs)
    if z_d is None:
        lam = np.linalg.eigvals(As)
        # an eigenvalue is exact to about n u ||A_s|| (a simple one; the free integrator is)
        if np.min(np.abs(lam)) > 8 * n * _EPS * np.linalg.norm(As, 2):
            raise DesignError("the default z_d = det(sI - N)/s needs a free integrator (a pole at s = 0); "
                              f"the plant's poles are {np.round(lam, 6).tolist()}: give z_d or L")
        # det(sI - A) = s * z_d(s): drop the (zero) constant coefficient.
        z_d = characteristic_coefficients(As)[:n]
    else:
        z_d = np.asarray(z_d, dtype=float).reshape(-1)
        if z_d.size != n or not np.all(np.isfinite(z_d)):
            raise DesignError(f"z_d must be {n} finite polynomial coefficients, got {z_d.tolist()}")
    # The rows of Z_c are coefficients of different powers of s: equilibrate rows and columns
    # (powers of two) before the rank test, which is then the numerical rank n u sigma_max.
    r = 2.0 ** -np.round(np.log2(np.maximum(np.linalg.norm(Z_s, axis=1), np.finfo(float).tiny)))
    Z_e = Z_s * r[:, None]
    c = 2.0 ** -np.round(np.log2(np.maximum(np.linalg.norm(Z_e, axis=0), np.finfo(float).tiny)))
    Z_e = Z_e * c[None, :]
    sv = np.linalg.svd(Z_e, compute_uv=False)
    if not sv[-1] > n * _EPS * sv[0]:
        raise DesignError("Z_c of Eq. (41) is singular: the plant is not observable from y (the measurement "
                          "does not see every state, so no L shapes the target loop; check C and the couplings "
                          "of A0 to the measured state)")
    return d * (c * np.linalg.solve(Z_e, r * z_d))


def filter_gain(N, C, L, mu):
    """Filter gain ``H = P C^T / mu`` (Eq. (9)) with ``P`` from the FARE, Eq. (10).

    ``N P + P N^T + L L^T - P C^T C P / mu = 0`` (solved as the dual CARE).

    Parameters
    ----------
    N : (n, n) array_like
        Statistically linearized plant matrix.
    C : (p, n) array_like
        Measurement matrix.
    L : (n,) or (n, q) array_like
        Fictitious process-noise input matrix.
    mu : float
        Fictitious measurement-noise intensity (> 0).

    Returns
    -------
    H : (n, p) ndarray
    P : (n, n) ndarray
        Stabilizing FARE solution.
    """
    N = _square("N", N)
    n = N.shape[0]
    C = _output("C", C, n)
    L = np.asarray(L, dtype=float).reshape(n, -1)
    if not np.all(np.isfinite(L)):
        raise DesignError(f"L must be finite, got {L.tolist()}")
    mu = _positive("mu", mu)
    P = care(N.T, C.T, L @ L.T, mu, what="FARE Eq. (10)")
    return P @ C.T / mu, P


def sigma_max(A, B, C, w):
    """Largest singular value of ``C (j w I - A)^{-1} B`` at the frequencies ``w``.

    A vectorized evaluation used to locate the crossover during the ``mu``
    search (the full frequency-domain analysis is in :mod:`design.analysis`).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    w = np.atleast_1d(np.asarray(w, dtype=float))
    M = 1j * w[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B, (w.size,) + B.shape))
    G = C[None] @ X
    return np.linalg.svd(G, compute_uv=False)[:, 0]


def crossover_frequency(A, B, C, w_min=1e-3, w_max=1e6):
    """Gain crossover of ``C (sI - A)^{-1} B``: the first ``w`` where sigma_max falls through 1.

    Returns
    -------
    w_c : float
        Crossover frequency in rad/s.

    Raises
    ------
    DesignError
        If the loop gain does not cross 1 between ``w_min`` and ``w_max``.
    """
    w = np.logspace(math.log10(w_min), math.log10(w_max), 601)
    lg = np.log(sigma_max(A, B, C, w))
    idx = np.nonzero((lg[:-1] > 0.0) & (lg[1:] <= 0.0))[0]
    if idx.size == 0:
        raise DesignError(f"the loop gain does not cross 0 dB between {w_min:g} and {w_max:g} rad/s")
    i = int(idx[0])

    def f(lw):
        return math.log(sigma_max(A, B, C, [math.exp(lw)])[0])

    return math.exp(brentq(f, math.log(w[i]), math.log(w[i + 1]), xtol=1e-14, rtol=1e-14))


def mu_for_crossover(N, C, L, w_c):
    """``mu`` whose TFL ``C (sI - N)^{-1} H`` crosses 0 dB at ``w_c``, Eq. (9)-(11).

    Starts from the KFDE approximation, Eq. (11):
    ``|G_f(j w_c)| ~ |C (j w_c I - N)^{-1} L| / sqrt(mu) = 1``, then solves the
    exact condition for ``log mu`` by Brent's method.

    Raises
    ------
    DesignError
        If no ``mu`` in a wide bracket around the estimate gives that crossover.
    """
    N = _square("N", N)
    w_c = _positive("crossover frequency", w_c)
    C = _output("C", C, N.shape[0])
    L = np.asarray(L, dtype=float).reshape(N.shape[0], -1)
    key = (N.shape, L.shape, N.tobytes(), C.tobytes(), L.tobytes(), w_c)
    mu = _MU_FOUND.get(key)
    if mu is None:
        mu = _MU_FOUND[key] = _solve_mu(N, C, L, w_c)
        while len(_MU_FOUND) > _MU_KEPT:
            del _MU_FOUND[next(iter(_MU_FOUND))]    # the oldest
    return mu


#: The mu of the last crossovers asked (:func:`mu_for_crossover`, a pure function of its arrays):
#: the tuner designs each crossover at several rho, whose TFL is the same.
_MU_FOUND: dict = {}
_MU_KEPT = 64


def _solve_mu(N, C, L, w_c):
    mu0 = float(sigma_max(N, L, C, [w_c])[0]) ** 2
    if not (math.isfinite(mu0) and mu0 > 0):
        raise DesignError(f"the KFDE estimate of mu at w_c = {w_c:g} rad/s is not usable (mu0 = {mu0!r})")

    def f(log_mu):
        H, _ = filter_gain(N, C, L, math.exp(log_mu))
        return math.log(sigma_max(N, H, C, [w_c])[0])   # > 0: loop still above 0 dB

    lo = hi = math.log(mu0)
    f_lo = f_hi = f(lo)
    for _ in range(40):           # a larger mu lowers the loop gain
        if f_lo > 0.0 >= f_hi or f_lo >= 0.0 > f_hi:
            break
        if f_hi > 0.0:
            lo, f_lo = hi, f_hi
            hi += 1.0
            f_hi = f(hi)
        else:
            hi, f_hi = lo, f_lo
            lo -= 1.0
            f_lo = f(lo)
    else:
        raise DesignError(f"no mu gives a target-loop crossover at {w_c:g} rad/s")
    if f_lo == 0.0:
        return math.exp(lo)
    return math.exp(brentq(f, lo, hi, xtol=1e-13, rtol=1e-13))


@dataclass(frozen=True, eq=False)
class TFL:
    """A target filter loop design (section 2.1).

    Attributes
    ----------
    L : (n,) ndarray
        Eq. (41).
    mu : float
        Fictitious measurement-noise intensity.
    P : (n, n) ndarray
        FARE solution, Eq. (10).
    H : (n, p) ndarray
        Filter gain, Eq. (9).
    crossover_rad_s : float
        Gain crossover of ``G_f(s) = C (sI - N)^{-1} H``, Eq. (7).
    """

    L: np.ndarray
    mu: float
    P: np.ndarray
    H: np.ndarray
    crossover_rad_s: float


def design_tfl(N, C, mu=None, crossover_rad_s=None, L=None, z_d=None):
    """Design the TFL for the plant matrix ``N`` (procedure step 7).

    Parameters
    ----------
    N : (n, n) array_like
        Statistically linearized plant matrix.
    C : (p, n) array_like
        Measurement matrix.
    mu : float, optional
        Fictitious measurement-noise intensity (> 0), e.g. the paper's 0.008.
    crossover_rad_s : float, optional
        Requested crossover; then ``mu`` is found by :func:`mu_for_crossover`.
        Give exactly one of ``mu`` and ``crossover_rad_s``.
    L : (n,) array_like, optional
        Fictitious noise input; default Eq. (41) by :func:`loop_shaping_L`.
    z_d : (n,) array_like, optional
        Desired zero polynomial for Eq. (41) (default ``det(sI - N)/s``).

    Returns
    -------
    TFL

    Examples
    --------
    >>> from design.plant import servo_plant
    >>> p = servo_plant()
    >>> tfl = design_tfl(p.N(1.0), p.C, mu=0.008)
    >>> round(float(tfl.H[0, 0]), 2)
    11.18
    """
    N = _square("N", N)
    C = _output("C", C, N.shape[0])
    if (mu is None) == (crossover_rad_s is None):
        raise DesignError("give exactly one of mu and crossover_rad_s, "
                          f"got mu={mu!r}, crossover_rad_s={crossover_rad_s!r}")
    if L is None:
        L = loop_shaping_L(N, C, z_d)
    else:
        L = np.asarray(L, dtype=float).reshape(-1)
        if L.size != N.shape[0] or not np.all(np.isfinite(L)):
            raise DesignError(f"L must be {N.shape[0]} finite numbers, got {L.tolist()}")
    if mu is None:
        mu = mu_for_crossover(N, C, L, crossover_rad_s)
    mu = _positive("mu", mu)
    H, P = filter_gain(N, C, L, mu)
    w_c = crossover_frequency(N, H, C)
    return TFL(L=L, mu=mu, P=P, H=H, crossover_rad_s=w_c)

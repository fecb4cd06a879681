"""Rounding-error bounds for the tests that compare matrix exponentials (not a test module).

The servo's matrices are badly scaled (entries from 1e-2 to 4e6; ||A h||_1 ~ 4e4 at h = 0.01):
an exponential taken of them as they are (scipy's ``expm``, ``qlqg.cosim.stability._zoh``) is
accurate in norm only, and its small entries carry relative errors up to ~1e-7 that change
with the BLAS kernel (OPENBLAS_CORETYPE). The FMUs take the exponential of the balanced
matrix X_b = D^-1 X D (D a diagonal of powers of two, so the similarity is exact), whose
norm is small (~7 at h = 0.01). The tests therefore compare against the exponential of the
balanced matrix too, and bound the difference by:

    eta(X, terms) = u (||X_b||_1 + terms),   u = eps / 2,

the rounding of one Pade(13) scaling-and-squaring exponential of X_b, relative to each
entry's own scale: about u kappa_exp(X_b), with kappa_exp(X_b) ~ ||X_b||_1 (Van Loan's
estimate of the exponential's condition, attained for normal matrices), plus the rounding of
applying it, an inner product of ``terms`` terms (gamma_terms ~ terms u). A result
``E v`` is then good to ``eta * (|E| |v|)`` componentwise.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

U = np.finfo(float).eps / 2          # unit roundoff of IEEE double


def balance(X):
    """(X_b, d): X_b = D^-1 X D with D = diag(d), d powers of two (exact), as LAPACK's xGEBAL
    scales (no permutation)."""
    X = np.asarray(X, dtype=float)
    _, (d, _) = sla.matrix_balance(X, permute=False, separate=True)
    return X * (d[None, :] / d[:, None]), d


def norm1(X) -> float:
    return float(np.max(np.sum(np.abs(X), axis=0)))


def eta(X, terms: int) -> float:
    """Relative rounding level of ``expm(X) @ v`` computed on the balanced X (module docstring)."""
    return U * (norm1(balance(X)[0]) + terms)


def expm_reference(X):
    """exp(X) to far below double rounding: the balanced X, a 30-term Taylor series in long
    double (64-bit mantissa, u ~ 5e-20) with scaling and squaring, scaled back exactly."""
    Xb, d = balance(X)
    A = np.array(Xb, dtype=np.longdouble)
    norm = float(np.max(np.sum(np.abs(A), axis=0)))
    s = max(0, int(np.ceil(np.log2(max(norm, 1e-300) / 0.05))))
    A = A / np.longdouble(2) ** s
    E = np.eye(A.shape[0], dtype=np.longdouble)
    T = E.copy()
    for k in range(1, 30):
        T = T @ A / np.longdouble(k)
        E = E + T
    for _ in range(s):
        E = E @ E
    return E.astype(float) * (d[:, None] / d[None, :])

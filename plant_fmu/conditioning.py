"""How far rounding can move a loop's eigenvalues: componentwise condition numbers, NumPy only.

One estimate for every verdict on a linearized loop's stability: the stability gate at design
time (:mod:`design.gate`), the step check of the coupled loop (:mod:`qlqg.cosim.stability`, whose
co-simulation process keeps SciPy out) and the sampled-data analysis (:mod:`qlqg.studies.sampled`).

A simple eigenvalue ``lambda`` of ``A`` with right and left eigenvectors ``x``, ``y`` moves under
a perturbation ``|E| <= level |A|`` (entrywise) by at most ``level kappa`` to first order, with
the componentwise condition number ``kappa = |y|^T |A| |x| / |y^H x|``. Unlike a bound from
``||A||``, it is invariant under the diagonal scalings that make a servo's matrices badly scaled
(a stiff gear's 1e9 beside a load's 1e-2), and it grows where the eigenvector basis is nearly
defective. Not shipped in the FMUs.
"""
from __future__ import annotations

import math

import numpy as np

from .flow import numpy_sum

__all__ = ["eigenvalue_condition", "abscissa_rounding", "radius_rounding", "entry_level", "UNIT_ROUNDOFF"]

#: The unit round-off u of IEEE double.
UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2


def eigenvalue_condition(A, lam, V, k):
    """The componentwise condition number of the eigenvalue ``lam[k]`` of ``A`` (``V`` its right
    eigenvectors): ``|y|^T |A| |x| / |y^H x|``; infinite where the eigenvectors do not invert."""
    try:
        W = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return math.inf
    x, y = V[:, k], W[k, :]
    kappa = float(abs(y) @ abs(A) @ abs(x)) / max(abs(complex(y @ x)), np.finfo(float).tiny)
    return kappa if math.isfinite(kappa) else math.inf


def abscissa_rounding(A):
    """``(alpha, omega, rounding)``: the largest real part of the eigenvalues of ``A``, the imaginary
    part there, and how far rounding can move it.

    ``A`` carries its entries' rounding ``u |A|`` and LAPACK's eigenvalues are those of a matrix
    within about ``n u`` of it: ``(n + 1) u kappa`` (:func:`eigenvalue_condition`), at least
    ``u |lambda|``. An ``alpha`` within it of 0 is a marginal mode (an undamped gear mode at 1870
    rad/s cannot be told from 0 better than ~2e-13 1/s), neither stable nor unstable.
    """
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return math.inf, 0.0, 0.0
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(lam.real))
    rounding = (A.shape[0] + 1) * UNIT_ROUNDOFF * eigenvalue_condition(A, lam, V, k)
    return float(lam[k].real), abs(float(lam[k].imag)), max(rounding, UNIT_ROUNDOFF * abs(complex(lam[k])))


def radius_rounding(A, level):
    """How far rounding can move the spectral radius of ``A`` when its entries carry ``level |A|``:
    ``level kappa`` for its largest eigenvalue (infinite for a nearly defective one)."""
    A = np.asarray(A, dtype=float)
    lam, V = np.linalg.eig(A)
    return level * eigenvalue_condition(A, lam, V, int(np.argmax(abs(lam))))


def _balanced(A, sweeps=8):
    """``D^-1 A D`` with ``D`` powers of two that bring each row's and column's off-diagonal norm
    together (a few sweeps of LAPACK gebal's idea, exact in floating point). On lists, the sums
    in NumPy's order (:func:`plant_fmu.flow.numpy_sum`)."""
    A = np.array(A, dtype=float)
    n = A.shape[0]
    rows = A.tolist()
    for _ in range(sweeps):
        done = True
        for i in range(n):
            d = abs(rows[i][i])
            c = numpy_sum([abs(row[i]) for row in rows]) - d
            r = numpy_sum([abs(x) for x in rows[i]]) - d
            if c == 0.0 or r == 0.0:
                continue
            f = 2.0 ** round(0.5 * math.log2(r / c))
            if f != 1.0:
                for row in rows:
                    row[i] *= f
                rows[i] = [x / f for x in rows[i]]
                done = False
        if done:
            break
    return np.array(rows, dtype=float).reshape(A.shape)


def entry_level(A):
    """The rounding level of a sampled loop matrix's entries, relative to them: each is a few
    exponentials and products of ~n terms, ``u (2 n + ||A_b||_1)`` with ``A_b`` the balanced
    matrix (the Pade exponential's error growth), LAPACK's eigenvalue backward error included."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return math.inf
    Ab = _balanced(A)
    return UNIT_ROUNDOFF * (2 * A.shape[0] + float(np.max(np.sum(np.abs(Ab), axis=0))))

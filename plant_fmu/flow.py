"""Exact propagation of linear systems with piecewise-constant inputs: matrix exponential and affine flows.

NumPy and the standard library only: this module ships inside the FMUs' ``resources/``.

Between switching events, both the friction plant (slip / stuck) and the
piecewise-affine QLQG compensator are linear time-invariant systems driven by
inputs held constant over a communication step,

    x' = M x + G v,   v constant on [0, t],

whose exact solution is x(t) = Phi(t) x0 + Gamma(t) v with

    [Phi(t)  Gamma(t)]  =  expm( [[M, G], [0, 0]] * t )[:n, :]     (augmented matrix).

This module holds the matrix exponential, the exact balancing and the flow; the
modal signals of a flow and the location of their first root (the switching
events) are in :mod:`plant_fmu.modal_signal`, whose names this module re-exports
(``SignalMap``, ``ModalSignal``, ``RootSearchError``, ``MAX_ROOT_NODES``).

Public API
----------
expm(A)
    Matrix exponential, scaling and squaring with Pade approximants (Higham 2005).
AffineFlow(M, G=None)
    The exact flow above; ``transition(t)`` returns (Phi, Gamma) and caches it
    per t (a master steps with a constant h, so Phi(h) is computed once);
    ``propagate(x0, t, v)``; ``rate(x, v)``; ``signal_map(a)`` for events
    (a :class:`plant_fmu.modal_signal.SignalMap`).

Example
-------
>>> import numpy as np
>>> flow = AffineFlow([[0.0, 1.0], [-4.0, -0.4]], [[0.0], [1.0]])
>>> x1 = flow.propagate([1.0, 0.0], 0.5, [0.0])
>>> sig = flow.signal_map([1.0, 0.0]).signal([1.0, 0.0], [0.0])   # g = x1
>>> t0 = sig.first_root(2.0)          # first zero crossing of x1
>>> bool(abs(flow.propagate([1.0, 0.0], t0, [0.0])[0]) < 1e-12)
True
"""
from __future__ import annotations

import math

import numpy as np

from .modal_signal import MAX_ROOT_NODES, ModalSignal, RootSearchError, SignalMap

__all__ = ["expm", "AffineFlow", "SignalMap", "ModalSignal", "ModalError", "RootSearchError",
           "MAX_ROOT_NODES"]

# Pade [13/13] coefficients b_k and the 1-norm threshold theta_13 of Higham (2005), Table 2.3.
_B13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
        1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
        33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152e0


class ModalError(ValueError):
    """The modal (eigenvector) form of a flow is not available or not trustworthy."""


def expm(A):
    """Matrix exponential exp(A) by scaling and squaring with Pade approximants.

    N. J. Higham, "The scaling and squaring method for the matrix exponential
    revisited", SIAM J. Matrix Anal. Appl. 26 (2005), Algorithm 2.3 with the
    degree fixed at m = 13: A is scaled by 2^-s so that ||A||_1 <= theta_13,
    r_13 is evaluated, then squared s times. Higham's lower degrees (3..9) are
    backward stable in norm but lose elementwise relative accuracy in the tiny
    entries of badly scaled matrices such as the servo's (1e-9 measured at
    degree 3); transitions are cached, so the extra cost does not matter.

    Parameters
    ----------
    A : (n, n) array_like of float
        Finite square matrix.

    Returns
    -------
    (n, n) ndarray
        exp(A).

    Raises
    ------
    ValueError
        If A is not square or not finite.
    """
    A = np.array(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm: A must be a square matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("expm: A must be finite (found NaN or inf)")
    n = A.shape[0]
    ident = np.eye(n)
    if n == 0:
        return ident
    norm = float(np.max(np.sum(np.abs(A), axis=0)))
    s = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > 0 else 0
    X = _pade13(A / (2.0 ** s), ident)
    for _ in range(s):
        X = X @ X
    return X


def _pade13(A, ident):
    """[13/13] Pade approximant r_13(A) = q_13(A)^-1 p_13(A) (Higham 2005, eq. 2.2 and Sec. 2)."""
    b = _B13
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
             + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * ident)
    V = (A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
         + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * ident)
    return np.linalg.solve(V - U, V + U)


def numpy_sum(values) -> float:
    """The sum of a list of floats in NumPy's order, so ``np.sum`` of them bit for bit.

    NumPy sums a vector pairwise: below 8 entries left to right from 0.0, up to 128 in 8
    interleaved partial sums, beyond that the two halves (a multiple of 8 first) apart. On a
    few rows of a small matrix this is many times faster than a NumPy call per sum (:func:`_balance`,
    :func:`plant_fmu.conditioning.entry_level`: thousands of small matrices per stability check).
    """
    n = len(values)
    if n < 8:
        s = 0.0
        for x in values:
            s += x
        return s
    if n <= 128:
        r = values[:8]
        i, end = 8, n - n % 8
        while i < end:
            for j in range(8):
                r[j] += values[i + j]
            i += 8
        s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for x in values[i:]:
            s += x
        return s
    half = n // 2
    half -= half % 8
    return numpy_sum(values[:half]) + numpy_sum(values[half:])


def _balance(A, iterations=20):
    """Diagonal scaling d (powers of 2, so exact) making D^-1 A D better balanced.

    Parlett-Reinsch iteration as in LAPACK's xGEBAL (scaling only, no permutation):
    balancing the badly scaled servo matrices (entries from 1 to 4e6) keeps the
    Pade approximant accurate in relative terms; D^-1 expm(A) D is exact in
    floating point because D holds powers of two. On lists, the sums in NumPy's order
    (:func:`numpy_sum`): the stability check builds thousands of flows.
    """
    n = A.shape[0]
    d = [1.0] * n
    B = np.abs(np.array(A, dtype=float))
    np.fill_diagonal(B, 0.0)
    B = B.tolist()
    for _ in range(iterations):
        changed = False
        for i in range(n):
            c = numpy_sum([row[i] for row in B])
            r = numpy_sum(B[i])
            if c == 0.0 or r == 0.0 or not math.isfinite(c + r):
                continue                 # an overflowing norm: halving inf never ends
            f = 1.0
            # powers of 2 only: exact scaling
            while c < r / 2.0:
                c *= 2.0
                r /= 2.0
                f *= 2.0
            while c >= r * 2.0:
                c /= 2.0
                r *= 2.0
                f /= 2.0
            if f != 1.0:
                d[i] *= f
                for row in B:
                    row[i] *= f
                B[i] = [x / f for x in B[i]]
                changed = True
        if not changed:
            break
    return np.array(d)


class AffineFlow:
    """Exact flow of x' = M x + G v with the input v held constant.

    Parameters
    ----------
    M : (n, n) array_like
        System matrix (finite).
    G : None, (n,) or (n, m) array_like, optional
        Input matrix. A 1-D G is a constant affine term b (then ``v`` may be
        omitted and defaults to [1.0]); None means no input (m = 0).
    cache_size : int, optional
        Number of step lengths whose transition matrices are kept (default 16).

    Notes
    -----
    ``transition(t)`` evaluates expm of the augmented matrix [[M, G], [0, 0]] t
    after an exact power-of-two balancing; results for a given t are cached,
    so repeated fixed-size steps cost one matrix-vector product each.
    """

    def __init__(self, M, G=None, *, cache_size=16):
        M = np.array(M, dtype=float)
        if M.ndim != 2 or M.shape[0] != M.shape[1]:
            raise ValueError(f"AffineFlow: M must be square, got shape {M.shape}")
        n = M.shape[0]
        self._affine = False
        if G is None:
            G = np.zeros((n, 0))
        else:
            G = np.array(G, dtype=float)
            if G.ndim == 1:
                G = G.reshape(n, 1) if G.size == n else G
                self._affine = True
            if G.ndim != 2 or G.shape[0] != n:
                raise ValueError(f"AffineFlow: G must have {n} rows, got shape {G.shape}")
        if not (np.all(np.isfinite(M)) and np.all(np.isfinite(G))):
            raise ValueError("AffineFlow: M and G must be finite (found NaN or inf)")
        if not (isinstance(cache_size, int) and cache_size >= 0):
            raise ValueError(f"AffineFlow: cache_size must be a non-negative int, got {cache_size!r}")
        self.n = n
        self.m = G.shape[1]
        self.M = M
        self.G = G
        self.M.setflags(write=False)
        self.G.setflags(write=False)
        aug = np.zeros((n + self.m, n + self.m))
        aug[:n, :n] = M
        aug[:n, n:] = G
        self._aug = aug
        self._dscale = _balance(aug)
        self._cache = {}
        self._cache_size = cache_size
        self._modal = None

    # ------------------------------------------------------------------ stepping
    def transition(self, t, *, cache=True):
        """Transition matrices of the step length t.

        Parameters
        ----------
        t : float
            Step length (finite, >= 0; negative t propagates backwards).
        cache : bool
            Keep the result for later calls with the same t (default True).
            Event-located partial steps pass False so they do not evict Phi(h).

        Returns
        -------
        Phi : (n, n) ndarray (read-only)
        Gamma : (n, m) ndarray (read-only)
            x(t) = Phi x0 + Gamma v.
        """
        hit = self._cache.get(t)
        if hit is not None:
            return hit
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"AffineFlow.transition: t must be finite, got {t!r}")
        d = self._dscale
        # exp(D^-1 A D t) = D^-1 exp(A t) D, D = diag(d) with powers of two: exact.
        Ab = self._aug * (d[None, :] / d[:, None]) * t
        E = expm(Ab) * (d[:, None] / d[None, :])
        Phi = E[:self.n, :self.n].copy()
        Gam = E[:self.n, self.n:].copy()
        Phi.setflags(write=False)
        Gam.setflags(write=False)
        out = (Phi, Gam)
        if cache and self._cache_size:
            if len(self._cache) >= self._cache_size:
                self._cache.pop(next(iter(self._cache)))   # FIFO eviction
            self._cache[t] = out
        return out

    def phi(self, t):
        """Phi(t) = expm(M t) (cached; see ``transition``)."""
        return self.transition(t)[0]

    def _v(self, v):
        if v is None:
            if self.m == 0:
                return np.zeros(0)
            if self._affine:
                return np.ones(1)
            raise ValueError(f"AffineFlow: an input v of length {self.m} is required")
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.size != self.m:
            raise ValueError(f"AffineFlow: v must have length {self.m}, got {v.size}")
        return v

    def propagate(self, x0, t, v=None, *, cache=True):
        """Exact state x(t) from x(0) = x0 with v held constant.

        Parameters
        ----------
        x0 : (n,) array_like
        t : float
        v : (m,) array_like, optional (see class docstring)
        cache : bool, optional
            Passed to ``transition``.

        Returns
        -------
        (n,) ndarray
        """
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n:
            raise ValueError(f"AffineFlow.propagate: x0 must have length {self.n}, got {x0.size}")
        Phi, Gam = self.transition(t, cache=cache)
        return Phi @ x0 + Gam @ self._v(v)

    def rate(self, x, v=None):
        """Right-hand side M x + G v."""
        x = np.asarray(x, dtype=float).reshape(-1)
        return self.M @ x + self.G @ self._v(v)

    # -------------------------------------------------------------- modal form
    def modal(self, max_cond=1e6):
        """Eigen-decomposition M = V diag(lam) W (W = V^-1), computed on the balanced M.

        Raises
        ------
        ModalError
            If the eigenvector matrix is ill-conditioned (cond > max_cond), i.e.
            M is (nearly) defective, e.g. exactly critically damped.
        """
        if self._modal is None:
            d = self._dscale[:self.n]
            Mb = self.M * (d[None, :] / d[:, None])
            lam, Vb = np.linalg.eig(Mb)
            cond = np.linalg.cond(Vb)
            if not np.isfinite(cond) or cond > max_cond:
                raise ModalError(
                    f"modal form unavailable: eigenvector condition number {cond:.3g} > {max_cond:.3g} "
                    f"(eigenvalues {np.array2string(lam, precision=6)}); the system is (nearly) defective")
            Wb = np.linalg.inv(Vb)
            V = Vb * d[:, None]
            W = Wb / d[None, :]
            self._modal = (lam, V, W)
        return self._modal

    def signal_map(self, a):
        """The map (x0, v, d) -> ModalSignal of g(t) = a . x(t) + d (see ``SignalMap``)."""
        return SignalMap(self, a)

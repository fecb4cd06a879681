"""Exact QLQR at one operating point: the modified CARE with its term Psi, paper Eq. (16)-(17).

The paper neglects ``Psi`` (section 2.3, "not dominant for the good LTR case",
citing Kim 1987) so that the CARE and the Lyapunov equation (35) decouple.
This module solves the coupled problem the paper describes but does not
solve, at one operating point ``R``:

* Eq. (16) with ``Q = C^T C`` and Eq. (15)::

      C^T C + S N + N^T S - S B B^T S / rho + Psi(S, N, X) = 0,   G = B^T S / rho;

* Eq. (17), for ``N(sigma) = A0 - sum_k N_k(sigma_k) e_k c_k^T`` whose gains
  depend on ``X`` only through ``sigma_k^2 = c_k^T X c_k``
  (``dsigma_k^2 / dX_ij = c_ki c_kj``)::

      Psi_ij = 2 tr(S dN/dX_ij X)
      Psi    = -sum_k (c_k^T X S e_k) (N_k'(sigma_k) / sigma_k) c_k c_k^T,

  for Coulomb friction ``N_c' = -N_c / sigma`` (so for the servo the only
  entry is ``Psi_22 = (X S)_22 N_c / (J_L sigma_x2^2)``);

* the Lyapunov equation (35) of the compensated plant, with ``X`` the plant
  block of ``X_t`` and the describing gains of plant and compensator taken
  from ``X_t`` itself (the fixed point of steps 6-11 is part of the system).

The unknowns are ``S`` (``n(n+1)/2``) and ``X_t`` (``n(2n+1)``), as the paper
counts them. They are found by Newton's method on the symmetric parts of both
equations, in variables scaled by the magnitudes of the start point (the
``Psi = 0`` operating point of :func:`design.iteration.solve_operating_point`),
with a forward-difference Jacobian and a backtracking line search. Stop rule:
the normwise backward errors of Eq. (16) (with ``Psi``) and of Eq. (35), each
as :func:`design.solvers.care_residual` / :func:`lyap_residual` measure them and
in the scaled states of :mod:`design.scaling`, are both ``<= tol`` (default
:data:`TOL` = 1e-10).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConvergenceError, DesignError
from .iteration import OperatingPoint
from .scaling import state_scaling
from .solvers import is_hurwitz, rounding_floor
from .statistics import _stats, compensated_plant_matrix, driving_intensity

__all__ = ["TOL", "psi", "gain_slopes", "modified_care_residual", "ExactPoint", "solve_exact"]

#: Default tolerance of :func:`solve_exact` on the relative residuals of Eq. (16) and (35).
TOL = 1e-10

#: Relative step of the central difference of N_k(sigma) for element kinds without
#: an analytic slope (truncation ~1e-10 relative for smooth RIDFs).
_DSIGMA = 1e-5


def gain_slopes(plant, sigma):
    """``dN_k / dsigma_k`` of every element at the standard deviations ``sigma``.

    Coulomb friction: ``-N_c / sigma`` (``N_c = sqrt(2/pi) T_c / sigma``);
    a linear element: exactly 0; other kinds: central difference in sigma.
    """
    s = np.asarray(sigma, dtype=float).reshape(-1)
    out = np.zeros(plant.n_elements)
    for i, (el, sk) in enumerate(zip(plant.elements, s)):
        if el.kind == "coulomb":
            out[i] = -el.gain(sk) / sk
        elif el.kind == "linear":
            out[i] = 0.0
        else:
            d = _DSIGMA * sk
            out[i] = (el.gain(sk + d) - el.gain(sk - d)) / (2.0 * d)
    return out


def psi(plant, S, X):
    """Correction term ``Psi(S, N, X)`` of the modified CARE, Eq. (17).

    ``Psi_ij = 2 tr(S dN/dX_ij X)`` with ``N = plant.N(N_k(sigma_k))`` and
    ``sigma_k^2 = c_k^T X c_k``, which gives
    ``Psi = -sum_k (c_k^T X S e_k) (N_k'(sigma_k) / sigma_k) c_k c_k^T``.

    Parameters
    ----------
    plant : design.plant.Plant
    S : (n, n) array_like
        Riccati matrix.
    X : (n, n) array_like
        Covariance of the plant states (plant block of ``X_t``, Eq. (35)).

    Returns
    -------
    Psi : (n, n) ndarray
        Symmetric; exactly zero when no gain depends on sigma (linear elements,
        Coulomb friction with ``T_c = 0``).
    """
    S = np.asarray(S, dtype=float)
    X = np.asarray(X, dtype=float)
    rows = plant.input_rows()
    sig2 = np.einsum("ki,ij,kj->k", rows, X, rows)
    if np.any(sig2 <= 0) or not np.all(np.isfinite(sig2)):
        raise DesignError(f"Psi, Eq. (17): an element's input variance is not positive: {sig2.tolist()}")
    sigma = np.sqrt(sig2)
    slopes = gain_slopes(plant, sigma)
    out = np.zeros((plant.n, plant.n))
    for k, el in enumerate(plant.elements):
        if slopes[k] == 0.0:
            continue
        c, e = el.input_row, el.output_col
        out -= float(c @ X @ S @ e) * (slopes[k] / sigma[k]) * np.outer(c, c)
    return out


def _care_backward_error(F1, terms, N, d):
    """``||D F1 D|| / (||D Q D|| + 2 ||D S D|| ||D^-1 N D|| + ||D S B B^T S D|| / rho + ||D Psi D||)``:
    the normwise backward error of Eq. (16) in the scaled states ``x = D x_s`` (design.scaling)."""
    Q, S, SBBS, P = terms
    dd = np.outer(d, d)
    q = lambda M: np.linalg.norm(M * dd)          # noqa: E731 (a quadratic form of x: D M D)
    return float(q(F1) / (q(Q) + 2 * q(S) * np.linalg.norm(N / d[:, None] * d[None, :]) + q(SBBS) + q(P)))


def _lyap_backward_error(F2, N_t, X_t, Q_t, d2):
    """The normwise backward error of Eq. (35) in the scaled states (covariances: D^-1 X D^-1)."""
    dt = np.outer(d2, d2)
    c = lambda M: np.linalg.norm(M / dt)          # noqa: E731
    return float(c(F2) / (2 * np.linalg.norm(N_t / d2[:, None] * d2[None, :]) * c(X_t) + c(Q_t)))


def modified_care_residual(plant, S, X, rho, N=None):
    """Normwise backward error of Eq. (16) with ``Psi`` and ``Q = C^T C``, in the scaled states.

    The residual ``Q + S N + N^T S - S B B^T S / rho + Psi`` and each term are
    taken to the scaled states ``x = D x_s`` of :func:`design.scaling.state_scaling`
    (of ``N``, ``B``, ``C``), as :mod:`design.solvers` measures its solutions:
    ``||res_s||_F / (||Q_s|| + 2 ||S_s|| ||N_s|| + ||S_s B_s B_s^T S_s|| / rho + ||Psi_s||)``;
    ``N = plant.N(N_k(sigma_k(X)))`` unless given.
    """
    S = np.asarray(S, dtype=float)
    if N is None:
        rows = plant.input_rows()
        N = plant.N(plant.describing_gains(np.sqrt(np.einsum("ki,ij,kj->k", rows, X, rows))))
    Q = plant.C.T @ plant.C
    SN = S @ N
    SB = S @ plant.B
    SBBS = SB @ SB.T / rho
    P = psi(plant, S, X)
    return _care_backward_error(Q + SN + SN.T - SBBS + P, (Q, S, SBBS, P), N,
                                state_scaling(N, plant.B, plant.C))


@dataclass(frozen=True, eq=False)
class ExactPoint:
    """The exact QLQR solution at one operating point (Eq. (15)-(17), (35)).

    Attributes
    ----------
    R : float
    rho : float
    G : (m, n) ndarray
        Control gain, Eq. (15).
    S : (n, n) ndarray
        Solution of the modified CARE (16).
    Psi : (n, n) ndarray
        Correction term, Eq. (17), at the solution.
    statistics : design.statistics.Statistics
        Eq. (35) at the solution.
    gains_plant, gains_compensator : (k,) ndarray
        Describing gains from ``X_t``.
    residual_care, residual_lyap : float
        Relative residuals of Eq. (16) and (35) reached (<= tol).
    iterations : int
        Newton steps.
    base : design.iteration.OperatingPoint
        The ``Psi = 0`` operating point it started from.
    psi_ratio : float
        ``||Psi||_F / ||C^T C||_F`` at the solution.
    record : list of dict
        Per Newton step: ``iteration``, ``residual_care``, ``residual_lyap``, ``step``.
    """

    R: float
    rho: float
    G: np.ndarray
    S: np.ndarray
    Psi: np.ndarray
    statistics: object
    gains_plant: np.ndarray
    gains_compensator: np.ndarray
    residual_care: float
    residual_lyap: float
    iterations: int
    base: OperatingPoint
    psi_ratio: float
    record: list = field(repr=False, default_factory=list)

    def operating_point(self, H):
        """The result as an :class:`~design.iteration.OperatingPoint` (for a :class:`Design`)."""
        b = self.base
        rec = list(b.record) + [dict(r, exact_qlqr=True) for r in self.record]
        return OperatingPoint(R=b.R, G=self.G, H=np.asarray(H, dtype=float), gains_plant=self.gains_plant,
                              gains_compensator=self.gains_compensator, statistics=self.statistics,
                              iterations=b.iterations + self.iterations,
                              residual=max(self.residual_care, self.residual_lyap), record=rec,
                              S=self.S, jacobian=b.jacobian)


def _sym_index(n):
    return np.triu_indices(n)


def solve_exact(plant, base, H, rho, *, W=0.0, V=0.0, Gamma=None, tol=TOL, max_iter=30):
    """Solve the coupled Eq. (16)-(17) and (35) at one operating point (exact QLQR).

    Parameters
    ----------
    plant : design.plant.Plant
    base : design.iteration.OperatingPoint
        The ``Psi = 0`` solution at the same ``R``, ``H`` and ``rho``
        (:func:`design.iteration.solve_operating_point`): the start point.
    H : (n, p) array_like or callable
        Filter gain, Eq. (9), or ``H(N)`` (the TFL redone on ``N(N_x)``).
    rho : float
        Control weighting parameter.
    W, V, Gamma
        As in :func:`design.statistics.driving_intensity`.
    tol : float
        Bound on both relative residuals (default 1e-10).
    max_iter : int
        Largest number of Newton steps.

    Returns
    -------
    ExactPoint

    Raises
    ------
    ConvergenceError
        If the residuals do not reach ``tol`` in ``max_iter`` steps, or the
        solution found is not stabilizing.
    DesignError
        For bad arguments.
    """
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise DesignError(f"tol must be a finite number > 0, got tol={tol!r}")
    if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not math.isfinite(rho) or rho <= 0:
        raise DesignError(f"rho must be a finite number > 0, got rho={rho!r}")
    n = plant.n
    B, C = plant.B, plant.C
    Q = C.T @ C
    rows = plant.input_rows()
    H_of_N = H if callable(H) else None
    H_fixed = None if H_of_N else np.asarray(H, dtype=float).reshape(n, plant.p)
    Q_fixed = None if H_of_N else driving_intensity(H_fixed, base.R, W, V, Gamma)
    iu_s, iu_x = _sym_index(n), _sym_index(2 * n)
    S0, X0 = np.asarray(base.S, dtype=float), np.asarray(base.statistics.X_t, dtype=float)
    # Balanced coordinates x = D x^, D = diag(sigma of x and z at the start): there
    # X^ = D^-1 X D^-1 and S^ = D S D (x^T S x invariant) are O(1), and so are the
    # equations written in them, D F1 D and D^-1 F2 D^-1 (entry-wise weights would
    # blow up entries whose terms nearly cancel).
    dx = np.sqrt(np.maximum(np.diag(X0), 1e-300))
    Dp = np.outer(dx[:n], dx[:n])
    Dx = np.outer(dx, dx)
    cs = float(np.abs(S0 * Dp).max())
    Ds = cs / Dp
    def unpack(u):
        S = np.zeros((n, n))
        S[iu_s] = u[:iu_s[0].size]
        S = S + np.triu(S, 1).T
        X = np.zeros((2 * n, 2 * n))
        X[iu_x] = u[iu_s[0].size:]
        X = X + np.triu(X, 1).T
        return S * Ds, X * Dx

    def pack(S, X):
        return np.concatenate([(S / Ds)[iu_s], (X / Dx)[iu_x]])

    def parts(S, X_t):
        Xp, Z = X_t[:n, :n], X_t[n:, n:]
        sp2 = np.einsum("ki,ij,kj->k", rows, Xp, rows)
        sz2 = np.einsum("ki,ij,kj->k", rows, Z, rows)
        if np.any(sp2 <= 0) or np.any(sz2 <= 0) or not np.all(np.isfinite(np.r_[sp2, sz2])):
            raise DesignError("an element's input variance is not positive")
        gx = plant.describing_gains(np.sqrt(sp2))
        gz = plant.describing_gains(np.sqrt(sz2))
        N = plant.N(gx)
        G = B.T @ S / rho
        H_k = H_fixed if H_of_N is None else np.asarray(H_of_N(N), dtype=float).reshape(n, plant.p)
        Qt = Q_fixed if Q_fixed is not None else driving_intensity(H_k, base.R, W, V, Gamma)
        P = psi(plant, S, Xp)
        SN, SB = S @ N, S @ B
        SBBS = SB @ SB.T / rho
        F1 = Q + SN + SN.T - SBBS + P
        Nt = compensated_plant_matrix(N, plant.N(gz), B, C, G, H_k)
        NX = Nt @ X_t
        F2 = NX + NX.T + Qt
        d = state_scaling(N, B, C)
        r1 = _care_backward_error(F1, (Q, S, SBBS, P), N, d)
        r2 = _lyap_backward_error(F2, Nt, X_t, Qt, np.r_[d, d])
        return dict(d=d, F1=F1, F2=F2, r1=float(r1), r2=float(r2), gx=gx, gz=gz, N=N, G=G, Psi=P,
                    Nt=Nt, SN=SN, SBBS=SBBS, NX=NX, Qt=Qt)

    p0 = parts(S0, X0)
    w1 = (np.linalg.norm(Q * Dp) + 2 * np.linalg.norm(p0["SN"] * Dp)
          + np.linalg.norm(p0["SBBS"] * Dp)) / Dp
    w2 = (2 * np.linalg.norm(p0["NX"] / Dx) + np.linalg.norm(p0["Qt"] / Dx)) * Dx

    def F(u):
        S, X = unpack(u)
        pr = parts(S, X)
        return np.concatenate([(pr["F1"] / w1)[iu_s], (pr["F2"] / w2)[iu_x]]), pr

    u = pack(S0, X0)
    f, pr = F(u)
    record = []
    it = 0
    while not (pr["r1"] <= tol and pr["r2"] <= tol):
        if it >= max_iter:
            floor = rounding_floor(pr["Nt"], np.r_[pr["d"], pr["d"]])
            if pr["r1"] <= floor and pr["r2"] <= floor:
                break                 # as good as rounding allows (see the no-decrease exit)
            raise ConvergenceError(
                f"exact QLQR (Eq. (16)-(17) with (35)) at R={base.R!r}, rho={rho!r} did not converge "
                f"in {max_iter} Newton steps: residuals {pr['r1']:.3g} (Eq. 16), {pr['r2']:.3g} (Eq. 35) "
                f"> tol = {tol:g} and > the rounding floor {floor:.3g} that the loop's conditioning "
                "explains", record)
        J = np.empty((f.size, u.size))
        for j in range(u.size):
            du = 1e-7 * max(1.0, abs(u[j]))
            up = u.copy()
            up[j] += du
            J[:, j] = (F(up)[0] - f) / du
        step = np.linalg.lstsq(J, -f, rcond=None)[0]
        norm0 = float(np.linalg.norm(f))
        lam = 1.0
        for _ in range(30):
            try:
                f_new, pr_new = F(u + lam * step)
                if np.linalg.norm(f_new) < norm0 or norm0 == 0.0:
                    break
            except DesignError:
                pass
            lam *= 0.5
        else:
            # No decrease: the residuals have reached the floor of their own rounding. Accept it
            # where that floor is what the conditioning of the linearized loop explains.
            floor = rounding_floor(pr["Nt"], np.r_[pr["d"], pr["d"]])
            if pr["r1"] <= floor and pr["r2"] <= floor:
                break
            raise ConvergenceError(
                f"exact QLQR at R={base.R!r}, rho={rho!r}: no decrease along the Newton step "
                f"(residuals {pr['r1']:.3g}, {pr['r2']:.3g}, above tol = {tol:g} and above the rounding "
                f"floor {floor:.3g} that the loop's conditioning explains)", record)
        u, f, pr = u + lam * step, f_new, pr_new
        it += 1
        record.append({"iteration": it, "residual_care": pr["r1"], "residual_lyap": pr["r2"],
                       "step": float(lam * np.linalg.norm(step))})
    S, X_t = unpack(u)
    if not is_hurwitz(pr["N"] - B @ pr["G"]) or not is_hurwitz(pr["Nt"]):
        raise ConvergenceError(f"exact QLQR at R={base.R!r}, rho={rho!r}: the solution found is not "
                               "stabilizing", record)
    st = _stats(X_t, n, rows)
    return ExactPoint(R=base.R, rho=float(rho), G=pr["G"], S=S, Psi=pr["Psi"], statistics=st,
                      gains_plant=pr["gx"], gains_compensator=pr["gz"], residual_care=pr["r1"],
                      residual_lyap=pr["r2"], iterations=it, base=base,
                      psi_ratio=float(np.linalg.norm(pr["Psi"]) / np.linalg.norm(Q)), record=record)

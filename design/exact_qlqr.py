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

The paper counts ``S`` (``n(n+1)/2``) and ``X_t`` (``n(2n+1)``) as the
unknowns. Newton's method on all of them (46 for the servo, with a
forward-difference Jacobian) is ill-conditioned where the loop's time scales
are far apart: on a precision stage (J_L = 2e-3, K_G = 1500) its Jacobian has a
condition number of 1e7-1e8, its steps point 15-300 scaled units away from a
solution 1e-5 away, and it did not converge in 30 steps at R <= 1e-5. But the
coupling runs through few numbers: ``N`` depends on ``X_t`` only through the
``sigma_k``, and ``Psi`` only through ``sigma_k`` and the scalars
``q_k = c_k^T X S e_k``. So the coupled problem is solved as a fixed point in
``v = (log sigma_x, log sigma_z, q)`` (``3k`` numbers, 3 for the servo): given
``v``, the CARE (16) with the weight ``C^T C + Psi(v)`` gives ``S`` and ``G``
and the Lyapunov equation (35) gives ``X_t`` (each by the checked, backward-stable
solvers of :mod:`design.solvers`), from which ``v`` is computed again
(:func:`solve_exact`, SciPy's ``root``, ``hybr``).

Start and continuation: at the ``Psi = 0`` operating point of
:func:`design.iteration.solve_operating_point` the problem with ``Psi`` scaled
by ``lambda = 0`` is solved exactly; the solver goes to ``lambda = 1`` in one
step and, where that step does not reach the bound, by a continuation in
``lambda`` (halving a step that fails, each step started from the solution of
the last). ``lambda`` fits the problem better than ``rho`` or ``R`` as the
continuation parameter: it keeps the plant, ``R``, ``rho`` and ``H`` of the
point, it starts from a point that is exact rather than a neighbour that is
not (another ``R`` moves the statistics by a factor ~3 per decade, another
``rho`` needs its own LTR gain and ``Psi = 0`` point), and ``Psi`` is the one
term that couples the two equations.

Stop rule: the normwise backward errors of Eq. (16) (with ``Psi`` computed
from the final ``S`` and ``X``) and of Eq. (35), each as
:func:`design.solvers.care_residual` / :func:`lyap_residual` measure them and
in the scaled states of :mod:`design.scaling`, are both ``<= tol`` (default
:data:`TOL` = 1e-10), or below the rounding floor the loop's conditioning
explains.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import root

from .errors import ConvergenceError, DesignError
from .iteration import OperatingPoint
from .scaling import state_scaling
from .solvers import care, is_hurwitz, lyap, rounding_floor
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
        Evaluations of the reduced map (each a CARE and a Lyapunov solve).
    base : design.iteration.OperatingPoint
        The ``Psi = 0`` operating point it started from.
    psi_ratio : float
        ``||Psi||_F / ||C^T C||_F`` at the solution.
    record : list of dict
        Per continuation step: ``iteration``, ``lambda`` (the size of Psi it went to), ``evaluations``
        (so far), ``accepted``; the last also ``residual_care``, ``residual_lyap``.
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


#: Smallest step of the continuation in lambda (the size of Psi) before it gives up: six halvings.
_MIN_STEP = 1.0 / 64

#: Largest ``max |v' - v|`` of the reduced fixed point accepted at an intermediate lambda < 1, relative
#: to ``sqrt(tol)``: half the digits of the final bound, for a start of the next step only (the map's
#: own rounding noise reaches 1e-8 on a stiff loop; the point at lambda = 1 is judged by the
#: backward errors of Eq. (16) and (35)).
_STEP_DIGITS = 0.5


class _Inadmissible(Exception):
    """A trial ``v`` where the CARE (16) with Psi or Eq. (35) has no admissible solution."""


class _Coupled:
    """The coupled Eq. (16)-(17) and (35) of one operating point as the reduced map ``v -> v'``
    of the module docstring, ``v = (log sigma_x, log sigma_z, q / q_0)``, with Psi scaled by lambda."""

    def __init__(self, plant, base, H, rho, W, V, Gamma):
        self.plant, self.base, self.rho = plant, base, float(rho)
        self.W, self.V, self.Gamma = W, V, Gamma
        n = plant.n
        self.H_of_N = H if callable(H) else None
        self.H = None if self.H_of_N else np.asarray(H, dtype=float).reshape(n, plant.p)
        self.Q = plant.C.T @ plant.C
        self.rows = plant.input_rows()
        self.cols = np.array([el.output_col for el in plant.elements], dtype=float).reshape(-1, n)
        self.S_warm = np.asarray(base.S, dtype=float)
        X0 = np.asarray(base.statistics.X_t, dtype=float)
        q0 = self._q(X0[:n, :n], self.S_warm)
        # q in units of its start value (1 where it is 0): all of v is O(1) near the start
        self.q_unit = np.where(q0 != 0.0, np.abs(q0), 1.0)
        self.evaluations = 0

    def _q(self, X, S):
        """``q_k = c_k^T X S e_k``, the factor of Psi (Eq. (17)) that depends on S."""
        return np.einsum("ki,ij,jl,kl->k", self.rows, X, S, self.cols)

    def start(self):
        """``v`` of the Psi = 0 operating point: the exact solution at lambda = 0."""
        st, n = self.base.statistics, self.plant.n
        q = self._q(np.asarray(st.X_t)[:n, :n], self.S_warm)
        return np.concatenate([np.log(st.sigma_plant_inputs), np.log(st.sigma_compensator_inputs),
                               q / self.q_unit])

    def solve(self, v, lam):
        """The CARE (16) with ``lam Psi(v)`` and Eq. (35) at ``v``: ``dict(S, X_t, G, H, Q_t, N_t, N)``."""
        p, k, n = self.plant, self.plant.n_elements, self.plant.n
        if not np.all(np.isfinite(v)):
            raise _Inadmissible("a trial point is not finite")
        sx, sz, q = np.exp(v[:k]), np.exp(v[k:2 * k]), v[2 * k:] * self.q_unit
        N = p.N(p.describing_gains(sx))
        slopes = gain_slopes(p, sx)
        P = -lam * np.einsum("k,ki,kj->ij", q * slopes / sx, self.rows, self.rows)   # Eq. (17) in q
        try:
            S = care(N, p.B, self.Q + P, self.rho, S0=self.S_warm, what="the CARE (16) with Psi")
            G = p.B.T @ S / self.rho
            H = self.H if self.H_of_N is None else np.asarray(self.H_of_N(N), dtype=float).reshape(n, p.p)
            Q_t = driving_intensity(H, self.base.R, self.W, self.V, self.Gamma)
            N_t = compensated_plant_matrix(N, p.N(p.describing_gains(sz)), p.B, p.C, G, H)
            X_t = lyap(N_t, Q_t, what="Lyapunov equation (35)", covariance=True)
        except DesignError as exc:
            raise _Inadmissible(str(exc)) from exc
        self.evaluations += 1
        return dict(S=S, X_t=X_t, G=G, H=H, Q_t=Q_t, N_t=N_t, N=N)

    def image(self, v, lam):
        """``v'``: the sigmas and q that the solution at ``v`` produces."""
        n = self.plant.n
        s = self.solve(v, lam)
        X, Z = s["X_t"][:n, :n], s["X_t"][n:, n:]
        sx2 = np.einsum("ki,ij,kj->k", self.rows, X, self.rows)
        sz2 = np.einsum("ki,ij,kj->k", self.rows, Z, self.rows)
        if np.any(sx2 <= 0) or np.any(sz2 <= 0):
            raise _Inadmissible("an element's input variance is not positive")
        return np.concatenate([0.5 * np.log(sx2), 0.5 * np.log(sz2), self._q(X, s["S"]) / self.q_unit])

    def fixed_point(self, v0, lam, max_evaluations):
        """Solve ``v' = v`` at ``lam`` from ``v0`` (SciPy ``root``, ``hybr``): ``(v, max |v' - v|)``."""
        sol = root(lambda v: self.image(v, lam) - v, v0, method="hybr",
                   options={"xtol": 1e-13, "maxfev": max(int(max_evaluations), 1)})
        gap = float(np.max(np.abs(self.image(sol.x, lam) - sol.x)))
        return sol.x, gap

    def judge(self, v):
        """Eq. (16) with Psi from the final ``S`` and ``X``, and Eq. (35) with the gains of ``X_t``
        itself: their backward errors, the rounding floor, and the parts of the solution."""
        p, n = self.plant, self.plant.n
        s = self.solve(v, 1.0)
        S, X_t = s["S"], s["X_t"]
        X = X_t[:n, :n]
        gx = p.describing_gains(np.sqrt(np.einsum("ki,ij,kj->k", self.rows, X, self.rows)))
        gz = p.describing_gains(np.sqrt(np.einsum("ki,ij,kj->k", self.rows, X_t[n:, n:], self.rows)))
        N = p.N(gx)
        P = psi(p, S, X)
        SN, SB = S @ N, S @ p.B
        SBBS = SB @ SB.T / self.rho
        d = state_scaling(N, p.B, p.C)
        r1 = _care_backward_error(self.Q + SN + SN.T - SBBS + P, (self.Q, S, SBBS, P), N, d)
        N_t = compensated_plant_matrix(N, p.N(gz), p.B, p.C, s["G"], s["H"])
        NX = N_t @ X_t
        r2 = _lyap_backward_error(NX + NX.T + s["Q_t"], N_t, X_t, s["Q_t"], np.r_[d, d])
        # what rounding explains of either residual: the Lyapunov operator of Eq. (35)'s N_t and that of
        # the CARE's closed loop N - B G (its Newton-Kleinman step is a Lyapunov solve with it)
        floor = max(rounding_floor(N_t, np.r_[d, d]), rounding_floor(N - p.B @ s["G"], d))
        return dict(s, r1=float(r1), r2=float(r2), floor=floor, gx=gx, gz=gz, N=N, N_t=N_t, Psi=P)


def _advice(R, rho):
    """What to change where the exact QLQR fails at ``R``, ``rho``."""
    return (f"For the exact QLQR leave R = {R:g} out of [design] R, or lower rho below {rho:g} (Psi vanishes as "
            f"rho -> 0); the paper's Psi = 0 point at R = {R:g} is not affected (`[design] psi = false`)")


def _step(cp, v, target, tol, max_iter):
    """One step of the continuation, to ``lambda = target`` from ``v``: ``(ok, v_new, why, judged)``.

    A step to ``target < 1`` is a start for the next one (its fixed point to ``tol ** 0.5``); the step
    to 1 is the solution, judged by the backward errors of Eq. (16) and (35) (:meth:`_Coupled.judge`).
    """
    try:
        v_new, gap = cp.fixed_point(v, target, max_iter - cp.evaluations)
        if target < 1.0:
            return gap <= tol ** _STEP_DIGITS, v_new, f"the reduced fixed point stops {gap:.3g} short", None
        j = cp.judge(v_new)
    except _Inadmissible as exc:
        return False, v, str(exc), None
    bound = max(tol, j["floor"])
    why = (f"the backward errors {j['r1']:.3g} (Eq. 16), {j['r2']:.3g} (Eq. 35) stay above tol = {tol:g} and "
           f"the rounding floor {j['floor']:.3g} that the loop's conditioning explains")
    return j["r1"] <= bound and j["r2"] <= bound, v_new, why, j


def _continuation(cp, tol, max_iter, step0, where, advice):
    """From ``lambda = 0`` (the Psi = 0 point, exact) to 1 in steps that double after a success and
    halve after a failure: the judged solution at ``lambda = 1`` and the record of the steps."""
    v, lam, step, record = cp.start(), 0.0, float(step0), []
    while True:
        target = min(1.0, lam + step)
        ok, v_new, why, judged = _step(cp, v, target, tol, max_iter)
        record.append({"iteration": len(record) + 1, "lambda": target, "evaluations": cp.evaluations,
                       "accepted": ok})
        if ok and target == 1.0:
            record[-1].update(residual_care=judged["r1"], residual_lyap=judged["r2"])
            return judged, record
        if ok:
            v, lam, step = v_new, target, 2.0 * step
        elif cp.evaluations >= max_iter or step / 2.0 < _MIN_STEP:
            spent = (f"{cp.evaluations} evaluations spend max_iter = {max_iter}: raise it, or"
                     if cp.evaluations >= max_iter else f"the step is down to {step:.3g} ({cp.evaluations} "
                     "evaluations):")
            raise ConvergenceError(
                f"{where}: the continuation in the size of Psi stalled at lambda = {lam:.3g} of 1 (the step to "
                f"lambda = {target:.3g}: {why}; {spent} {advice[0].lower()}{advice[1:]}", record)
        else:
            step /= 2.0


def solve_exact(plant, base, H, rho, *, W=0.0, V=0.0, Gamma=None, tol=TOL, max_iter=400, step0=1.0):
    """Solve the coupled Eq. (16)-(17) and (35) at one operating point (exact QLQR).

    The reduced fixed point of the module docstring, from the ``Psi = 0`` point,
    with a continuation in the size of ``Psi`` where one step does not reach the bound.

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
        Largest number of evaluations of the reduced map (each a CARE and a Lyapunov solve), in all.
    step0 : float
        First step of the continuation in the size of Psi, in (0, 1] (default 1: all of Psi at once).

    Returns
    -------
    ExactPoint

    Raises
    ------
    ConvergenceError
        Naming ``R``, ``rho``, why (the continuation stalled at a size of Psi, with the step's reason:
        the backward errors stay above ``tol`` and the rounding floor, or the CARE (16) or Eq. (35) has
        no admissible solution there; or the solution is not stabilizing) and what to change.
    DesignError
        For bad arguments.
    """
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise DesignError(f"tol must be a finite number > 0, got tol={tol!r}")
    if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not math.isfinite(rho) or rho <= 0:
        raise DesignError(f"rho must be a finite number > 0, got rho={rho!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise DesignError(f"max_iter must be an integer >= 1, got max_iter={max_iter!r}")
    if isinstance(step0, bool) or not isinstance(step0, (int, float)) or not _MIN_STEP <= step0 <= 1:
        raise DesignError(f"step0 must be a number in [{_MIN_STEP:g}, 1], got step0={step0!r}")
    R = float(np.asarray(base.R, dtype=float).reshape(-1)[0])
    where = f"exact QLQR (Eq. (16)-(17) with (35)) at R={R:g}, rho={rho:g}"
    cp = _Coupled(plant, base, H, rho, W, V, Gamma)
    j, record = _continuation(cp, tol, max_iter, step0, where, _advice(R, rho))
    if not is_hurwitz(j["N"] - plant.B @ j["G"]) or not is_hurwitz(j["N_t"]):
        raise ConvergenceError(f"{where}: the solution found is not stabilizing. {_advice(R, rho)}", record)
    st = _stats(j["X_t"], plant.n, cp.rows)
    return ExactPoint(R=base.R, rho=float(rho), G=j["G"], S=j["S"], Psi=j["Psi"], statistics=st,
                      gains_plant=j["gx"], gains_compensator=j["gz"], residual_care=j["r1"],
                      residual_lyap=j["r2"], iterations=cp.evaluations, base=base,
                      psi_ratio=float(np.linalg.norm(j["Psi"]) / np.linalg.norm(cp.Q)), record=record)

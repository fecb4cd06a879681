"""Quasi-linear prediction of a fixed compensator's loop: what a Monte Carlo run should see.

The design's operating points (steps 6-11) each have their own ``G``; the
compensator that is shipped has the final constant ``G`` and, for the
QLQG/LTR compensator, the IRIDF function ``f`` (step 15) in place of
``N_c z2``. Its statistically linearized loop at a command intensity ``R`` is
Eq. (39) with

* the plant's describing gains ``N_k(sigma_k)`` of ``sigma_k^2 = c_k^T X c_k``
  (Coulomb friction: ``sqrt(2/pi) T_c / sigma_x2``),
* the compensator's describing gains: the RIDF of its element functions at
  ``sigma`` of ``c_k^T Z c_k`` (:func:`design.iridf.table_ridf` of the table,
  or a constant for the LQG/LTR compensator's linear model),

and the stationary covariance of Eq. (35) (:func:`design.statistics.stationary_statistics`).
:func:`predict_loop` solves this fixed point (in ``log sigma``, SciPy's
``root``, tolerance :data:`TOL`) from a start that depends on its own ``R``
alone, checks that the root is a crossing of the plant's equation (not a
point where the map runs flat within its rounding), and otherwise scans the
plant's equation over decades of sigma_x2. Where no fixed point exists it
says why (:class:`NoStationaryPrediction`): a nearly stuck load, where the
friction's describing gain grows without bound as sigma_x2 -> 0 and Eq. (35)
gives less than assumed at every sigma_x2 (the eigenvalue near 0 of such a
loop is the load's position barely moving), or a loop that is unstable where
a fixed point would be.

:func:`sampled_loop_covariance` gives, for the same linearized loop, the
covariance at the communication points of a co-simulation with step ``h``
(zero-order hold of ``u``, ``y`` and a command sequence of variance ``R/h``):
the exact discrete-time counterpart of Eq. (35), which separates the effect
of sampling from that of statistical linearization.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import root

from .errors import DesignError
from .statistics import Statistics, stationary_statistics

__all__ = ["TOL", "Prediction", "NoStationaryPrediction", "compensator_gain_function", "predict_loop",
           "sampled_loop_covariance"]

#: Tolerance of the fixed point on ``log sigma``.
TOL = 1e-12


@dataclass(frozen=True, eq=False)
class Prediction:
    """Quasi-linear prediction of a loop at one ``R``.

    Attributes
    ----------
    R : float
    sigma_x2 : float
        Standard deviation of the (first) plant element's input (the load speed x2).
    sigma_z2 : float
        Standard deviation of the (first) compensator element's input (z2).
    describing_gain : float
        Plant element's describing gain at ``sigma_x2`` (Coulomb: ``N_c``).
    describing_gain_compensator : float
        Compensator element's describing gain at ``sigma_z2``.
    gains_plant, gains_compensator : (k,) ndarray
    statistics : Statistics
        Eq. (35) at the fixed point.
    """

    R: float
    sigma_x2: float
    sigma_z2: float
    describing_gain: float
    describing_gain_compensator: float
    gains_plant: np.ndarray
    gains_compensator: np.ndarray
    statistics: Statistics


def compensator_gain_function(design, kind):
    """Describing gains of the shipped compensator's elements as a function of sigma.

    ``kind="qlqg"``: the RIDF of the IRIDF tables (:func:`design.iridf.table_ridf`);
    ``kind="lqg"``: the LQG/LTR compensator's constant ``linear_gain``.
    """
    if kind == "lqg":
        g = float(design.lqg_ltr.linear_gain)
        return lambda sigma: np.full(np.size(sigma), g)
    if kind != "qlqg":
        raise DesignError(f"kind must be 'qlqg' or 'lqg', got {kind!r}")
    if design.nonlinearity is None:
        raise DesignError("the design has no IRIDF table (one operating point): no QLQG/LTR compensator")
    from .iridf import table_ridf
    tables = design.nonlinearity
    return lambda sigma: np.array([table_ridf(x, f, float(s)) for (x, f), s in
                                   zip(tables, np.reshape(sigma, -1))])


class NoStationaryPrediction(DesignError):
    """The statistically linearized loop has no fixed point at this ``R``: nothing stationary to predict.

    Attributes
    ----------
    reason : {"stuck", "unstable", "no fixed point"}
        ``"stuck"``: at every ``sigma`` of the element's input searched, Eq. (35) gives a smaller one,
        so the describing gain of a friction element grows without bound and the linearized load sticks;
        ``"unstable"``: Eq. (35)'s system matrix is not stable where a fixed point would have to be;
        ``"no fixed point"``: neither, and none found.
    R : float
    loop : str
        The loop's name (e.g. ``"QLQG/LTR"``).
    """

    def __init__(self, message, reason, R, loop):
        super().__init__(message)
        self.reason, self.R, self.loop = reason, float(R), loop


#: Decades of sigma_x2 that the search for a fixed point covers on each side of its start.
_DECADES = 12

#: Relative change of the plant's equation over a decade of sigma_x2 below which the scan takes it
#: as its limit (as sigma_x2 -> 0, a stuck load: the friction's gain grows, the ratio stays).
_FLAT = 1e-3

#: Half-width (in log sigma) of the check that a root of the root finder is a crossing of the map:
#: a factor 2 in sigma_x2 either side.
_CROSS = math.log(2.0)


class _Inadmissible(Exception):
    """Eq. (35) has no stationary solution at a trial sigma: ``unstable`` (its system matrix has an
    eigenvalue in the closed right half-plane) or not solvable to the solvers' bound."""

    def __init__(self, message, unstable=False):
        super().__init__(message)
        self.unstable = unstable


class _Loop:
    """The statistically linearized loop of one compensator at one ``R``: the map
    ``s -> log sigma`` of Eq. (35) on ``s = (log sigma_plant, log sigma_compensator)``."""

    def __init__(self, plant, G, H, R, compensator_gains, W, V):
        self.plant, self.G, self.H, self.R = plant, G, H, float(R)
        self.gains, self.W, self.V = compensator_gains, W, V
        self.k = plant.n_elements

    def statistics(self, s):
        """Eq. (35) at ``s`` (raises :class:`_Inadmissible` where it has no stationary solution)."""
        sig = np.exp(np.asarray(s, dtype=float))
        if not np.all(np.isfinite(sig)) or not np.all(sig > 0):
            raise _Inadmissible(f"sigma = {sig.tolist()} is not a positive finite number")
        gx, gz = self.plant.describing_gains(sig[:self.k]), self.gains(sig[self.k:])
        lam = np.linalg.eigvals(self._matrix(gx, gz))
        if not np.all(lam.real < 0):
            worst = complex(lam[np.argmax(lam.real)])
            raise _Inadmissible(f"at sigma_x2 = {sig[0]:.3g} its system matrix has the eigenvalue "
                                f"{worst.real:+.3g}{worst.imag:+.3g}j 1/s", unstable=True)
        try:
            st = stationary_statistics(self.plant, gx, gz, self.G, self.H, self.R, self.W, self.V)
        except DesignError as exc:
            raise _Inadmissible(str(exc)) from exc
        out = np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs])
        if not np.all(out > 0):
            raise _Inadmissible(f"an element's input has zero variance (sigma = {out.tolist()})")
        return st

    def residual(self, s):
        """``F(s) - s``: the log sigmas Eq. (35) gives minus the assumed ones."""
        st = self.statistics(s)
        return np.log(np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs])) - s

    def reduced(self, sx, sz0, xtol=1e-14):
        """The plant's equation with the compensator's solved at ``log sigma_x2 = sx`` (one element):
        ``(F_x - sx, sz)``, the compensator's fixed point ``sz`` found from ``sz0`` (to ``xtol``)."""
        sol = root(lambda z: self.residual(np.r_[sx, z])[1:], np.atleast_1d(sz0), method="hybr",
                   options={"xtol": xtol})        # _Inadmissible from Eq. (35) goes to the caller
        r = self.residual(np.r_[sx, sol.x]) if np.all(np.isfinite(sol.x)) else np.full(2, np.inf)
        if not abs(r[1]) <= max(1e3 * xtol, self.floor(np.r_[sx, sol.x])):
            raise _Inadmissible(f"the compensator's element has no fixed point at sigma_x2 = {math.exp(sx):.3g} "
                                f"(its residual {abs(r[1]):.3g})")
        return float(r[0]), float(sol.x[0])

    def _matrix(self, gx, gz):
        """``N_t`` of Eq. (35) at the describing gains ``gx`` (plant) and ``gz`` (compensator)."""
        from .statistics import compensated_plant_matrix

        p = self.plant
        return compensated_plant_matrix(p.N(gx), p.N(gz), p.B, p.C, self.G, self.H)

    def floor(self, s):
        """What rounding explains of ``|F(s) - s|``: the solvers' backward-error bound times the
        condition estimate of the scaled compensated plant (as :mod:`design.psi` judges its solver)."""
        from .solvers import rounding_floor

        sig = np.exp(s)
        return rounding_floor(self._matrix(self.plant.describing_gains(sig[:self.k]), self.gains(sig[self.k:])))


def _solve(L, s0, tol):
    """The fixed point by SciPy's ``root`` (``hybr``) from ``s0``; ``None`` where it is not found to
    ``max(tol, rounding floor)`` or the root finder steps where Eq. (35) has no solution."""
    try:
        sol = root(L.residual, s0, method="hybr", options={"xtol": 1e-14})
        res = float(np.max(np.abs(L.residual(sol.x))))
    except _Inadmissible:
        return None
    return sol.x if res <= max(tol, L.floor(sol.x)) else None


def _crosses(L, s):
    """Whether the plant's equation changes sign across ``s`` (one element): a fixed point, not a
    point where the map runs flat within its rounding (the stuck limit)."""
    try:        # a sign is all this needs: the compensator's equation to 1e-10
        lo, _ = L.reduced(s[0] - _CROSS, s[1], xtol=1e-10)
        hi, _ = L.reduced(s[0] + _CROSS, s[1], xtol=1e-10)
    except _Inadmissible:
        return False
    return lo * hi < 0


def _scan(L, s0):
    """The plant's equation on whole decades of sigma_x2 from the start, each way until Eq. (35)
    has no solution, :data:`_DECADES` are done, or the equation has reached its limit (the same to
    :data:`_FLAT` of its value over a decade: further decades cannot change its sign):
    ``(points, ends)``, ``points`` sorted ``(sx, h, sz)``, ``ends`` ``{-1|+1: (sx, _Inadmissible)}``
    where a direction stopped at a point without a solution."""
    points, ends = [], {}
    for way in (-1, 1):
        sz, last = s0[1], None
        for j in range(0 if way < 0 else 1, _DECADES + 1):
            sx = s0[0] + way * j * math.log(10.0)
            try:        # a sign is all the scan needs: the compensator's equation to 1e-10
                h, sz = L.reduced(sx, sz, xtol=1e-10)
            except _Inadmissible as exc:
                ends[way] = (sx, exc)
                break
            points.append((sx, h, sz))
            if last is not None and abs(h - last) <= _FLAT * abs(h):
                break
            last = h
    return sorted(points), ends


def _bracketed(L, a, b, tol):
    """The fixed point between the scan's points ``a`` and ``b`` (a sign change of the plant's equation):
    Brent's method on it, then the root finder on both equations from there."""
    from scipy.optimize import brentq

    sz = {"last": a[2]}

    def h(sx):
        v, sz["last"] = L.reduced(sx, sz["last"])
        return v

    try:
        sx = brentq(h, a[0], b[0], xtol=1e-14, rtol=4 * np.finfo(float).eps)
        h(sx)
    except _Inadmissible:
        return None
    return _solve(L, np.r_[sx, sz["last"]], tol)


def _choose(points):
    """The scan's sign changes, the attracting ones first (the plant's equation falling through 0 as
    sigma rises: substitution converges there), the largest sigma first."""
    pairs = [(a, b) for a, b in zip(points, points[1:]) if a[1] * b[1] <= 0]
    return sorted(pairs, key=lambda ab: (not ab[0][1] > 0, -ab[0][0]))


def _no_fixed_point(L, points, ends, loop):
    """The :class:`NoStationaryPrediction` of a scan without a sign change: why, in numbers."""
    where = f"no stationary prediction of the {loop} loop at R = {L.R:g}"
    unstable = [exc for _, exc in ends.values() if exc.unstable]
    if points and all(h < 0 for _, h, _ in points):
        ratios = [math.exp(h) for _, h, _ in points]
        lo, hi = math.exp(points[0][0]), math.exp(points[-1][0])
        g = L.plant.describing_gains([lo])[0]
        return NoStationaryPrediction(
            f"{where}: the statistically linearized load sticks: at every sigma_x2 from {hi:.3g} down to "
            f"{lo:.3g}, Eq. (35) gives a smaller one (a factor {min(ratios):.3g} ... {max(ratios):.3g} of it), "
            f"so the friction's describing gain grows without bound ({g:.3g} at sigma_x2 = {lo:.3g}) and no "
            "fixed point has the load moving (a larger R, a stronger command, keeps it moving)", "stuck", L.R, loop)
    sliding = _sliding_text(L)
    if not points or (all(h > 0 for _, h, _ in points) and unstable):
        # sigma wants to rise (or nothing is stable): the upper end says where the loop fails
        why = (ends.get(1) or ends.get(-1))[1]
        kind = "unstable" if why.unstable else "no fixed point"
        return NoStationaryPrediction(f"{where}: Eq. (35) has no stationary solution where a fixed point would "
                                      f"have to be ({why}){sliding}{_STABILIZE}", kind, L.R, loop)
    lo, hi = math.exp(points[0][0]), math.exp(points[-1][0])
    return NoStationaryPrediction(f"{where}: no fixed point at any sigma_x2 from {lo:.3g} to {hi:.3g} "
                                  f"(Eq. (35) gives a larger one throughout){sliding}{_STABILIZE if sliding else ''}",
                                  "no fixed point", L.R, loop)


#: What to change where the loop has no stationary solution: its compensator's gains.
_STABILIZE = ("; the compensator must keep this loop stable while the load slides (for the LQG/LTR baseline: "
              "its linear_gain, the load damping its model assumes)")


def _sliding_text(L):
    """``"; on the sliding plant ... eigenvalue ..."``: the loop with the plant's describing gains at 0
    (the load sliding freely), where the loop is unstable there, else ``""``."""
    from .statistics import compensated_plant_matrix

    p = L.plant
    try:
        gz = L.gains(np.ones(L.k))
    except Exception:   # noqa: BLE001 - a compensator gain function that cannot be evaluated there
        return ""
    N_t = compensated_plant_matrix(p.N(np.zeros(L.k)), p.N(gz), p.B, p.C, L.G, L.H)
    lam = np.linalg.eigvals(N_t)
    worst = complex(lam[np.argmax(lam.real)])
    if worst.real < 0:
        return ""
    return (f"; the loop is unstable on the sliding plant (the friction's describing gain 0: eigenvalue "
            f"{worst.real:+.3g}{worst.imag:+.3g}j 1/s)")


def predict_loop(plant, G, H, R, compensator_gains, *, W=0.0, V=0.0, sigma0=None, tol=TOL, loop="compensated"):
    """The statistically linearized loop of a fixed compensator at ``R``: Eq. (39), (35).

    The fixed point of the sigmas is found by SciPy's ``root`` from a start that depends on this
    ``R`` alone (unit describing gains, or ``sigma0``), so a prediction does not depend on the
    other ``R`` of a list. For a plant of one element the root is checked to be a crossing of
    the plant's equation (the computed sigma_x2 above the assumed one on one side, below on the
    other, a factor 2 away, with the compensator's equation solved there); where it is not, or no
    root is found, the plant's equation is scanned on whole decades of sigma_x2 (12 each way, or
    until Eq. (35) has no solution) and the fixed point is found by Brent's method between a sign
    change (an attracting one first, the largest sigma first). Where no sign change exists,
    :class:`NoStationaryPrediction` says why.

    Parameters
    ----------
    plant : design.plant.Plant
        The plant (its elements give ``N_k(sigma)``).
    G, H : array_like
        Control and filter gain of the compensator, Eq. (38), (37).
    R : float
        Command intensity (> 0).
    compensator_gains : callable
        ``sigma (k,) -> (k,)`` describing gains of the compensator's elements
        (:func:`compensator_gain_function`).
    W, V : float
        Process and measurement noise intensities of Eq. (35).
    sigma0 : (2k,) array_like, optional
        Start (plant then compensator sigmas); default from unit gains.
    tol : float
        Tolerance on ``max |log sigma_new - log sigma|``.
    loop : str
        The loop's name in messages (e.g. ``"QLQG/LTR"``).

    Returns
    -------
    Prediction

    Raises
    ------
    NoStationaryPrediction
        Naming the loop, ``R`` and why (``reason``: the linearized load sticks; Eq. (35) is unstable
        where a fixed point would be; no fixed point).
    DesignError
        For a bad ``R``.
    """
    k = plant.n_elements
    if isinstance(R, bool) or not isinstance(R, (int, float)) or not math.isfinite(R) or R <= 0:
        raise DesignError(f"R must be a finite number > 0, got R={R!r}")
    L = _Loop(plant, G, H, R, compensator_gains, W, V)
    s0 = _start(L, sigma0)
    s = _solve(L, s0, tol)
    if s is not None and (k != 1 or _crosses(L, s)):
        return _prediction(L, s)
    if k != 1:
        raise NoStationaryPrediction(f"no stationary prediction of the {loop} loop at R = {R:g}: no fixed point "
                                     f"found from sigma = {np.exp(s0).tolist()}", "no fixed point", R, loop)
    points, ends = _scan(L, s0)
    for a, b in _choose(points):
        s = _bracketed(L, a, b, tol)
        if s is not None:
            return _prediction(L, s)
    raise _no_fixed_point(L, points, ends, loop)


def _start(L, sigma0):
    """The start of the root finder: ``sigma0``, or Eq. (35) with unit describing gains (a sigma of 1
    where that loop is unstable): a function of this ``R`` alone."""
    if sigma0 is not None:
        return np.log(np.asarray(sigma0, dtype=float).reshape(-1))
    try:
        st = stationary_statistics(L.plant, 1.0, 1.0, L.G, L.H, L.R, L.W, L.V)
        s0 = np.log(np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs]))
    except DesignError:
        s0 = np.zeros(2 * L.k)
    return s0 if np.all(np.isfinite(s0)) else np.zeros(2 * L.k)


def _prediction(L, s):
    st = L.statistics(s)
    sig = np.exp(s)
    gx = L.plant.describing_gains(sig[:L.k])
    gz = np.asarray(L.gains(sig[L.k:]), dtype=float)
    return Prediction(R=L.R, sigma_x2=float(st.sigma_plant_inputs[0]),
                      sigma_z2=float(st.sigma_compensator_inputs[0]), describing_gain=float(gx[0]),
                      describing_gain_compensator=float(gz[0]), gains_plant=gx, gains_compensator=gz,
                      statistics=st)


def sampled_loop_covariance(plant, gains_plant, gains_compensator, G, H, R, h):
    """Covariance of ``[x; z]`` at the communication points ``t_k = k h`` of a co-simulation.

    The linearized plant ``x' = N(N_x) x + B u`` and compensator
    ``z' = (N(N_z) - B G - H C) z + H (y - r)`` each step exactly over
    ``[t_k, t_k + h]`` with ``u = -G z_k``, ``y = C x_k`` and ``r = r_k`` held
    (Jacobi coupling), ``r_k`` white with variance ``R / h``. The stationary
    covariance solves the discrete Lyapunov equation
    ``P = Phi P Phi^T + Gamma (R / h) Gamma^T``; as ``h -> 0`` it tends to
    ``X_t`` of Eq. (35).

    Returns
    -------
    P : (2n, 2n) ndarray
    """
    n = plant.n
    B, C = plant.B, plant.C
    G = np.asarray(G, dtype=float).reshape(plant.m, n)
    H = np.asarray(H, dtype=float).reshape(n, plant.p)
    Nx = plant.N(gains_plant)
    M = plant.N(gains_compensator) - B @ G - H @ C

    def zoh(A, Bi):
        """exp(A h) and int_0^h exp(A s) ds Bi (one block exponential)."""
        m = Bi.shape[1]
        E = sla.expm(np.block([[A, Bi], [np.zeros((m, n)), np.zeros((m, m))]]) * h)
        return E[:n, :n], E[:n, n:]

    Ax, Bx = zoh(Nx, B)
    Az, Bz = zoh(M, H)
    Phi = np.block([[Ax, -Bx @ G], [Bz @ C, Az]])
    Gam = np.vstack([np.zeros((n, plant.p)), -Bz])
    Rm = np.atleast_2d(np.asarray(R, dtype=float)) / h
    radius = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    if radius >= 1:
        raise DesignError(f"the sampled loop with h={h!r} is unstable (spectral radius {radius:.6g} >= 1)")
    Q = Gam @ Rm @ Gam.T
    # Balanced (diagonal similarity, powers of two) as design.solvers does for Eq. (35):
    # the states differ in scale by orders of magnitude.
    _, (d, _) = sla.matrix_balance(Phi, permute=False, separate=True)
    Pb = sla.solve_discrete_lyapunov(Phi * (1.0 / d)[:, None] * d[None, :],
                                     Q * (1.0 / d)[:, None] * (1.0 / d)[None, :])
    P = Pb * d[:, None] * d[None, :]
    P = 0.5 * (P + P.T)
    res = np.linalg.norm(Phi @ P @ Phi.T + Q - P) / (np.linalg.norm(P) + np.linalg.norm(Q))
    if not res <= 1e-9:
        raise DesignError(f"discrete Lyapunov equation of the sampled loop: residual {res:.3g}")
    return P

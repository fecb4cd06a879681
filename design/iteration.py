"""The describing-gain iteration for one operating point, procedure steps 6-11.

At an operating point (command intensity ``R``) the QLQG/LTR design needs
describing gains that are consistent with the statistics they produce:

6.  estimate the DF gains (plant ``N_x``, compensator ``N_z``);
7.  TFL: filter gain ``H`` (held fixed, or redesigned from ``N(N_x)``);
8.  LTR: ``G`` from the CARE of ``N(N_x)``, Eq. (15)-(16) (the plant's QLQR);
9.  Lyapunov equation (35) of the compensated plant -> ``sigma_x``, ``sigma_z``;
10. DF gains from the statistics: ``N_x = N(sigma(c . x))``, ``N_z = N(sigma(c . z))``;
11. compare with the estimate and repeat until they agree.

The unknowns are the logarithms ``s`` of the standard deviations of the
elements' inputs in the plant and in the compensator (always > 0, for any
element kind; for Coulomb friction ``log N_c = const - log sigma``, so this
is iterating on the log DF gains). Steps 7-10 are a map ``F``; the iteration
is the damped fixed point::

    s_{k+1} = s_k + D_k (F(s_k) - s_k).

``damping`` a number ``a`` in (0, 1] gives ``D = a I`` (``a = 1``: plain
substitution; ``a = 1/2``: geometric mean of estimate and computed gain).
``damping="secant"`` (the default) chooses ``D_k = (I - J_k)^{-1}`` with ``J_k``
a secant (Broyden) estimate of the Jacobian of ``F``, started at ``J = 0``
(plain substitution) and reset to it whenever the residual does not decrease:
the damping that removes the linear part of the map's contraction, which
converges superlinearly near the fixed point. Convergence is declared when
``max |F(s) - s| <= max(tol, noise)``, i.e. estimated and computed standard
deviations (and, for Coulomb friction, DF gains) agree to a relative ``tol``,
or as well as the computation of ``F`` can tell: when the residual stops
falling, ``noise`` is measured as the difference of two evaluations of ``F`` at
the same point whose Riccati solves start from different warm starts (both
solutions meet the solver's backward-error bound; on an ill-conditioned CARE,
e.g. a stiff, nearly stuck load, they differ by its condition number times
the round-off, and so does ``F``). A fixed point is no better defined than that.

Where the iteration fails after the describing gains ran away monotonically
(by orders of magnitude), there is no fixed point at that ``R``:
:class:`~design.errors.NoFixedPointError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConvergenceError, DesignError, NoFixedPointError
from .ltr import control_gain
from .statistics import Statistics, _stats, compensated_plant_matrix, driving_intensity
from .solvers import lyap

__all__ = ["OperatingPoint", "solve_operating_point"]

#: Largest step of one iteration in log sigma (a factor e^2 ~ 7.4).
_MAX_STEP = 2.0

#: A failed iteration whose standard deviations moved monotonically (the last
#: _RUN_STEPS steps in one direction) by more than a factor 10 from the start,
#: while its residual |F(s) - s| did not fall below half its value at the start
#: of that run, has no fixed point at this R (NoFixedPointError): F(s) - s no
#: longer depends on s, so no further step can close the gap (for Coulomb
#: friction N_c sigma_x2 has saturated below sqrt(2/pi) T_c).
_RUNAWAY = math.log(10.0)
_RUN_STEPS = 3

#: Evaluations without a new smallest residual after which the rounding floor of
#: the map is measured (see ``noise`` in :func:`solve_operating_point`).
_STALL = 4


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """Result of the describing-gain iteration at one operating point.

    Attributes
    ----------
    R : float or ndarray
        Command intensity.
    G : (m, n) ndarray
        Control gain at the fixed point, Eq. (15).
    H : (n, p) ndarray
        Filter gain used, Eq. (9).
    gains_plant : (k,) ndarray
        Describing gains of the elements in the plant (from ``sigma_x``).
    gains_compensator : (k,) ndarray
        Describing gains in the compensator (from ``sigma_z``).
    statistics : design.statistics.Statistics
        Stationary statistics, Eq. (35), at the fixed point.
    iterations : int
        Number of evaluations of steps 7-10 (Riccati + Lyapunov solves).
    residual : float
        ``max |F(s) - s|`` reached (<= tol, or <= the map's measured rounding floor
        where the residual stopped falling above tol; see the module docstring).
    record : list of dict
        The iterates: ``iteration``, ``sigma_plant``, ``sigma_compensator``,
        ``gains_plant``, ``gains_compensator``, ``residual``.
    S : (n, n) ndarray
        CARE solution at the fixed point (a warm start for the next point).
    jacobian : (2k, 2k) ndarray
        Final secant estimate of the map's Jacobian (a warm start).
    """

    R: object
    G: np.ndarray
    H: np.ndarray
    gains_plant: np.ndarray
    gains_compensator: np.ndarray
    statistics: Statistics
    iterations: int
    residual: float
    record: list = field(repr=False)
    S: np.ndarray = field(repr=False)
    jacobian: np.ndarray = field(repr=False)


def _check_damping(damping):
    if isinstance(damping, str):
        if damping != "secant":
            raise DesignError(f"damping must be 'secant' or a number in (0, 1], got {damping!r}")
        return damping
    if isinstance(damping, bool) or not isinstance(damping, (int, float)) \
            or not math.isfinite(damping) or not 0.0 < damping <= 1.0:
        raise DesignError(f"damping must be 'secant' or a number in (0, 1], got {damping!r}")
    return float(damping)


def _check_arguments(plant, R, damping, tol, max_iter):
    """The checks of :func:`solve_operating_point`'s scalar arguments; returns ``damping``."""
    if plant.n_elements == 0:
        raise DesignError("the plant has no nonlinear elements: there is no describing gain to iterate")
    if isinstance(R, bool) or np.any(~np.isfinite(np.asarray(R, dtype=float))) \
            or np.any(np.linalg.eigvalsh(np.atleast_2d(np.asarray(R, dtype=float))) <= 0):
        raise DesignError(f"R must be a positive (definite) intensity, got R={R!r}")
    damping = _check_damping(damping)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise DesignError(f"tol must be a finite number > 0, got tol={tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise DesignError(f"max_iter must be an integer >= 1, got max_iter={max_iter!r}")
    return damping


class _StepMap:
    """Steps 7-10 as a map ``F``: the DF gains to the log standard deviations they produce.

    Calling it returns ``(log sigma, G, H, Statistics)``. It keeps the last CARE
    solution ``S`` as the warm start of the next solve (unless ``keep=False``).
    """

    def __init__(self, plant, R, H, rho, W, V, Gamma, S0):
        n = plant.n
        self.plant, self.R, self.rho, self.W, self.V, self.Gamma = plant, R, rho, W, V, Gamma
        self.H_of_N = H if callable(H) else None
        if self.H_of_N is None:
            H = np.asarray(H, dtype=float).reshape(n, plant.p)
            if not np.all(np.isfinite(H)):
                raise DesignError(f"H must be finite, got {H.tolist()}")
        self.H = H
        # Q_t depends on H only; build it once for a fixed H (checks R, W, V too).
        self.Q_t = None if self.H_of_N else driving_intensity(H, R, W, V, Gamma)
        self.rows = plant.input_rows()
        self.S = None if S0 is None else np.asarray(S0, dtype=float)

    def __call__(self, gx, gz, S0=None, keep=True):
        plant, R = self.plant, self.R
        n, B, C = plant.n, plant.B, plant.C
        N_x = plant.N(gx)
        G, S = control_gain(N_x, B, C, self.rho, S0=self.S if S0 is None else S0)
        if keep:
            self.S = S
        H_k = self.H if self.H_of_N is None else np.asarray(self.H_of_N(N_x), dtype=float).reshape(n, plant.p)
        Q = self.Q_t if self.Q_t is not None else driving_intensity(H_k, R, self.W, self.V, self.Gamma)
        N_t = compensated_plant_matrix(N_x, plant.N(gz), B, C, G, H_k)
        X_t = lyap(N_t, Q, what=f"Lyapunov equation (35) at R={R!r}", covariance=True)
        st = _stats(X_t, n, self.rows)
        sig = np.concatenate([st.sigma_plant_inputs, st.sigma_compensator_inputs])
        if not np.all(sig > 0):
            raise DesignError(f"at R={R!r} an element's input has zero variance "
                              f"(sigma = {sig.tolist()}): its describing gain is undefined")
        return np.log(sig), G, H_k, st

    def gains_of(self, s):
        """The DF gains (plant, compensator) of the log standard deviations ``s``."""
        sig = np.exp(s)
        k = self.plant.n_elements
        return self.plant.describing_gains(sig[:k]), self.plant.describing_gains(sig[k:])


def _estimate(F, sigma0, gains0, k):
    """Step 6: the estimate ``log sigma``, and the evaluations of ``F`` it took."""
    if sigma0 is not None:
        s = np.log(np.asarray(sigma0, dtype=float).reshape(-1))
        if s.size != 2 * k or not np.all(np.isfinite(s)):
            raise DesignError(f"sigma0 must be {2 * k} positive finite numbers, got {sigma0!r}")
        return s, 0
    g0 = np.asarray(1.0 if gains0 is None else gains0, dtype=float).reshape(-1)
    if g0.size == 1:
        g0 = np.full(2 * k, float(g0[0]))
    if g0.size != 2 * k or not np.all(np.isfinite(g0)):
        raise DesignError(f"gains0 must be 1 or {2 * k} finite numbers, got {gains0!r}")
    s, *_ = F(g0[:k], g0[k:])
    return s, 1


class _Iteration:
    """The damped fixed point ``s_{k+1} = s_k + D_k (F(s_k) - s_k)`` (module docstring).

    The iterate is ``s`` (log sigma) with ``Fs = F(s)``, ``g = Fs - s`` and
    ``res = max |g|``, and what ``F`` gave there (``gx``, ``gz``, ``G``, ``H_k``,
    ``st``); ``evals`` counts the evaluations of ``F``.
    """

    def __init__(self, F, R, damping, k):
        self.F, self.R, self.damping, self.k = F, R, damping, k
        self.record, self.moves = [], []
        self.noise, self.probed, self.stall = 0.0, False, 0

    def start(self, sigma0, gains0, jacobian0):
        """Step 6 and the first evaluation of ``F``; the secant starts at ``jacobian0``."""
        k, R = self.k, self.R
        s, self.evals = _estimate(self.F, sigma0, gains0, k)
        gx, gz = self.F.gains_of(s)
        try:
            Fs, self.G, self.H_k, self.st = self.F(gx, gz)
        except DesignError as exc:
            raise DesignError(f"describing-gain iteration at R={R!r}: the start point (plant gains "
                              f"{gx.tolist()}, compensator gains {gz.tolist()}) is not admissible: {exc}") from exc
        self.evals += 1
        self.s, self.Fs, self.gx, self.gz = s, Fs, gx, gz
        self.g = Fs - s
        self.res = float(np.max(np.abs(self.g)))
        self.note()
        self.s_start = s.copy()
        self.S_start = self.F.S
        self.J = np.zeros((2 * k, 2 * k)) if jacobian0 is None else np.array(jacobian0, dtype=float)
        self.eye = np.eye(2 * k)
        self.best = self.res

    def note(self):
        k, s = self.k, self.s
        self.record.append({"iteration": self.evals, "sigma_plant": np.exp(s[:k]).tolist(),
                            "sigma_compensator": np.exp(s[k:]).tolist(), "gains_plant": self.gx.tolist(),
                            "gains_compensator": self.gz.tolist(), "residual": self.res})

    def failure(self, text):
        """NoFixedPointError if the gains ran away monotonically, else ConvergenceError."""
        R, s, s_start, record = self.R, self.s, self.s_start, self.record
        gx, gz = self.gx, self.gz
        drift = float(np.max(np.abs(s - s_start)))
        last = self.moves[-_RUN_STEPS:]
        monotone = len(last) == _RUN_STEPS and (all(m > 0 for m in last) or all(m < 0 for m in last))
        run = [r["residual"] for r in record[-_RUN_STEPS - 1:]]
        monotone = monotone and min(run) >= 0.5 * run[0]
        start = f"(started from {record[0]['gains_plant']}, {record[0]['gains_compensator']})"
        if drift > _RUNAWAY and monotone:
            way = "fell" if float(np.max(s - s_start)) < -float(np.min(s - s_start)) else "rose"
            return NoFixedPointError(
                f"describing-gain iteration at R={R!r}: no fixed point; the standard deviations of the "
                f"elements' inputs {way} monotonically by a factor {math.exp(drift):.3g}, the describing "
                f"gains went {start} to plant gains {gx.tolist()}, "
                f"compensator gains {gz.tolist()} without meeting the statistics they produce ({text}). "
                "For Coulomb friction: a command this weak does not keep the load moving against T_c in the "
                "statistically linearized loop (the load sticks); drop this R or raise the smallest R", record,
                drift)
        return ConvergenceError(f"describing-gain iteration at R={R!r} {text}; reached plant gains "
                                f"{gx.tolist()}, compensator gains {gz.tolist()} {start}", record)

    def probe_noise(self):
        """The residual stopped falling: measure the map's rounding floor here, from a
        Riccati solve started elsewhere (both meet the solver's backward-error bound)."""
        self.probed = True
        if self.S_start is not None:
            try:
                Fs2 = self.F(self.gx, self.gz, S0=self.S_start, keep=False)[0]
                self.evals += 1
                self.noise = 2.0 * float(np.max(np.abs(Fs2 - self.Fs)))
            except DesignError:
                pass

    def _direction(self):
        """``D_k g``, at most ``_MAX_STEP`` long."""
        if self.damping == "secant":
            try:
                step = np.linalg.solve(self.eye - self.J, self.g)
            except np.linalg.LinAlgError:
                step = self.g
                self.J = np.zeros_like(self.J)
        else:
            step = self.damping * self.g
        big = float(np.max(np.abs(step)))
        if big > _MAX_STEP:
            step *= _MAX_STEP / big
        return step

    def _trial(self, step):
        """``s + step`` and ``F`` there; the step is halved while the compensated plant is unstable."""
        for _ in range(6):
            s_new = self.s + step
            try:
                gx_new, gz_new = self.F.gains_of(s_new)
                return s_new, gx_new, gz_new, self.F(gx_new, gz_new)
            except DesignError as exc:
                last_exc = exc
                self.evals += 1
                step = 0.5 * step
                self.J = np.zeros_like(self.J)
        raise self.failure(f"failed: {last_exc}") from last_exc

    def _update_jacobian(self, ds, dF, res_new):
        if res_new >= self.res:
            self.J = np.zeros_like(self.J)          # not decreasing: back to plain substitution
        else:
            # Broyden's (good) update of the Jacobian of F along the step.
            self.J = self.J + np.outer(dF - self.J @ ds, ds) / float(ds @ ds)

    def advance(self):
        """One damped step, and the bookkeeping of the iterate."""
        s_new, gx_new, gz_new, (Fs_new, G_new, H_new, st_new) = self._trial(self._direction())
        self.evals += 1
        g_new = Fs_new - s_new
        res_new = float(np.max(np.abs(g_new)))
        if self.damping == "secant":
            self._update_jacobian(s_new - self.s, Fs_new - self.Fs, res_new)
        i_big = int(np.argmax(np.abs(s_new - self.s)))
        self.moves.append(float((s_new - self.s)[i_big]))
        self.s, self.Fs, self.g, self.res = s_new, Fs_new, g_new, res_new
        self.gx, self.gz, self.G, self.H_k, self.st = gx_new, gz_new, G_new, H_new, st_new
        if res_new < self.best:
            self.best, self.stall = res_new, 0
        else:
            self.stall += 1
        self.note()

    def result(self):
        return OperatingPoint(R=self.R, G=self.G, H=self.H_k, gains_plant=self.gx, gains_compensator=self.gz,
                              statistics=self.st, iterations=self.evals, residual=self.res, record=self.record,
                              S=self.F.S, jacobian=self.J)


def solve_operating_point(plant, R, H, rho, *, W=0.0, V=0.0, Gamma=None,
                          sigma0=None, gains0=None, tol=1e-11, max_iter=100,
                          damping="secant", jacobian0=None, S0=None):
    """Steps 6-11 of the QLQG/LTR procedure at one operating point ``R``.

    Parameters
    ----------
    plant : design.plant.Plant
        Design plant.
    R : float or (p, p) array_like
        Command white-noise intensity (> 0) defining the operating point.
    H : (n, p) array_like or callable
        Filter gain, Eq. (9); or a callable ``H(N)`` returning it for the plant
        matrix ``N(N_x)`` (step 7 redone at every iterate).
    rho : float
        Control weighting parameter of the LTR, Eq. (15).
    W, V : float or matrix, optional
        Process- and measurement-noise intensities of Eq. (35) (default 0).
    Gamma : (n, q) array_like, optional
        Process-noise input matrix (default identity).
    sigma0 : (2k,) array_like, optional
        Initial standard deviations of the elements' inputs, plant then
        compensator (step 6 estimate).
    gains0 : float or (2k,) array_like, optional
        Initial describing gains instead (default: 1.0, the section 4.1
        linear plant); used when ``sigma0`` is not given.
    tol : float, optional
        Convergence tolerance on ``max |log sigma_new - log sigma|``.
    max_iter : int, optional
        Largest number of evaluations of steps 7-10.
    damping : {"secant"} or float, optional
        See the module docstring.
    jacobian0 : (2k, 2k) array_like, optional
        Initial Jacobian estimate for ``damping="secant"`` (default 0).
    S0 : (n, n) array_like, optional
        Warm start for the CARE.

    Returns
    -------
    OperatingPoint

    Raises
    ------
    ConvergenceError
        If the tolerance is not reached in ``max_iter`` evaluations; the
        message states the residual and gains reached, ``.record`` holds the
        iterates.
    DesignError
        For bad arguments, or if the compensated plant is unstable at the
        start point.
    """
    damping = _check_arguments(plant, R, damping, tol, max_iter)
    F = _StepMap(plant, R, H, rho, W, V, Gamma, S0)
    it = _Iteration(F, R, damping, plant.n_elements)
    it.start(sigma0, gains0, jacobian0)
    while it.res > max(tol, it.noise):
        if it.evals >= max_iter:
            raise it.failure(f"did not converge in {max_iter} evaluations: residual max|log sigma_new - "
                             f"log sigma| = {it.res:.3g} > tol = {tol:g}"
                             + (f" and the rounding floor of the map, {it.noise:.3g}" if it.probed else "")
                             + " (raise max_iter, or tol)")
        if it.stall >= _STALL and not it.probed:
            it.probe_noise()
            if it.res <= it.noise:
                break
        it.advance()
    return it.result()

"""Hunting predicted by the describing-function method: friction limit cycles of a servo loop.

Integral action with friction can hunt: a stick-slip limit cycle around the target.
This module predicts it by harmonic balance with sinusoidal-input describing
functions (not an equation of the paper, which uses random-input ones; symbols as
in :mod:`plant_fmu.model` and :mod:`controller_fmu.model`).

The loop is the servo (:func:`plant_fmu.model.servo_matrices`: states x1 load angle,
x2 load speed, x3 gear twist, x4 motor speed; input u motor torque), with the load's
Coulomb friction ``tau_f = -T_c sgn(x2)`` entering through ``e_f = [0, 1/J_L, 0, 0]``,
in feedback with a compensator of the generic piecewise-affine form of
:class:`controller_fmu.model.Compensator`::

    w' = M w - e_c phi(c_c . w) + H_in (y - r),    u = -G_out w,    y = x1,

``phi`` odd and piecewise linear (:class:`controller_fmu.piecewise.OddPiecewiseLinear`).
Any such compensator is accepted: the 4-state QLQG/LTR and LQG/LTR compensators, an
integral compensator with more states, or a PI/PID (``phi = 0``,
:func:`pid_compensator`).

Method
------
1. Describing functions for ``x2 = a sin(w t)`` and ``c_c . w = b sin(w t + psi)``:
   the friction's ``N_p(a) = 4 T_c / (pi a)`` (:func:`coulomb_df`) and the compensator's
   ``N_c(b)`` of ``phi``, in closed form per segment (:func:`sinusoidal_df`).
2. The quasi-linear loop (``tau_f = -N_p x2``, ``phi(v) = N_c v``,
   :func:`quasi_linear_matrix`) has a pair of eigenvalues ``+-j w`` exactly where
   ``1 + N_p(a) G_f(jw; N_c) = 0``, ``G_f`` being the loop seen by the friction: the
   transfer from a torque on the load to x2 with the compensator closed
   (:func:`friction_loop`). ``G_f`` is a linear fractional function of ``N_c``, so at
   each ``w`` the condition ``Im G_f = 0`` gives ``N_c`` as a root of a quadratic; then
   ``a = (4 T_c / pi) (-G_f)`` and ``b = a |v / x2|`` from the same response, and a limit
   cycle is where ``N_c(b)`` agrees (for a linear ``phi``: where ``Im G_f = 0``).
3. Stability (Loeb's criterion, as eigenvalues): a cycle is stable when the pair
   ``+-j w`` moves into the left half-plane as the amplitude grows (``a`` and ``b``
   together) and no other eigenvalue of the quasi-linear loop is unstable.

Every stability judgement of a quasi-linear loop is made beyond the eigenvalues' rounding,
``64 n^2 u ||A||`` of the balanced matrix (:func:`design.gate.loop_abscissa`, the stability
gate's): a largest real part within it is *marginal*, neither a divergence nor stable, and
Loeb's growth rate (a difference of two real parts over ``2 GROWTH_STEP``) is judged beyond
its own rounding, that bound over :data:`GROWTH_STEP`.

:func:`predict_limit_cycles` returns every cycle found (:class:`LimitCycle`) in a
:class:`LimitCyclePrediction`, or none with the reason. The simulation check (the
exact stick-slip plant with the compensator) is in :mod:`qlqg.studies.hunting`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from plant_fmu.model import SERVO_DEFAULTS, servo_matrices, validate_servo_parameters

from .gate import loop_abscissa
from .loop_compensator import (LoopCompensator, _check_odd, _positive, compensator_parts,  # noqa: F401 (re-exported)
                               pid_compensator)

__all__ = ["LoopCompensator", "LimitCycle", "LimitCyclePrediction", "compensator_parts", "pid_compensator",
           "coulomb_df", "sinusoidal_df", "quasi_linear_matrix", "friction_loop", "predict_limit_cycles"]

#: Default frequency range [rad/s] searched for limit cycles, and grid points per decade.
OMEGA_RANGE = (1e-2, 1e4)
POINTS_PER_DECADE = 200
#: Relative residual of harmonic balance below which a refined root is a limit cycle
#: (``|1 + N_p G_f|`` and the mismatch of ``N_c(b)``): a root found by bracketing across
#: a pole or a vanishing branch leaves a large residual and is discarded.
BALANCE_RTOL = 1e-6
#: Relative step of the amplitude by which Loeb's growth rate is differenced.
GROWTH_STEP = 1e-4


# --------------------------------------------------------------------------- describing functions
def coulomb_df(a, T_c):
    """Sinusoidal-input describing function of Coulomb friction: ``N_p(a) = 4 T_c / (pi a)``.

    The fundamental of ``T_c sgn(a sin wt)`` is ``(4 T_c / pi) sin wt``.

    Parameters
    ----------
    a : float or array_like
        Amplitude of the load speed x2 [rad/s], > 0.
    T_c : float
        Coulomb friction magnitude [N.m], >= 0.

    Raises
    ------
    ValueError
        ``a`` not finite and > 0, or ``T_c`` negative.
    """
    a_arr = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a_arr)) or np.any(a_arr <= 0.0):
        raise ValueError(f"amplitude a must be finite and > 0, got {a!r}")
    T_c = _positive("T_c", T_c, allow_zero=True)
    out = 4.0 * T_c / (math.pi * a_arr)
    return float(out) if out.ndim == 0 else out


def _right_half(phi):
    """Segments of ``phi`` on ``v >= 0``: (lower ends, slopes, intercepts), lower ends from 0."""
    bnd = phi.boundaries
    pos = bnd[bnd > 0.0]
    k0 = phi.segment(0.0) if not np.any(bnd == 0.0) else int(np.flatnonzero(bnd == 0.0)[0]) + 1
    lo = np.concatenate([[0.0], pos])
    return lo, phi.slopes[k0:k0 + lo.size], phi.intercepts[k0:k0 + lo.size]


def sinusoidal_df(phi, b):
    """Sinusoidal-input describing function of an odd piecewise-linear ``phi`` at amplitude ``b``.

    ``N(b) = (4 / (pi b)) int_0^{pi/2} phi(b sin t) sin t dt``, exact in closed form: on a
    segment ``phi(v) = s v + c`` for ``t`` in ``[t_k, t_{k+1}]``, ``t_k = asin(min(1,
    beta_k / b))``, the integral is ``s b [F(t_{k+1}) - F(t_k)] + c [cos t_k - cos t_{k+1}]``
    with ``F(t) = (t - sin t cos t) / 2``. A linear ``phi(v) = k v`` gives ``N = k``, a relay
    of height ``c`` gives ``4 c / (pi b)``.

    Parameters
    ----------
    phi : OddPiecewiseLinear
        Odd (checked).
    b : float or array_like
        Input amplitude, finite and > 0.

    Returns
    -------
    float or ndarray
        ``N(b)``, the shape of ``b``.

    Raises
    ------
    ValueError
        ``phi`` not odd, or a ``b`` not finite and > 0.
    """
    _check_odd(phi)
    b_arr = np.asarray(b, dtype=float)
    if not np.all(np.isfinite(b_arr)) or np.any(b_arr <= 0.0):
        raise ValueError(f"amplitude b must be finite and > 0, got {b!r}")
    lo, s, c = _right_half(phi)
    bb = b_arr.reshape(-1, 1)
    t = np.arcsin(np.minimum(1.0, np.append(lo, np.inf)[None, :] / bb))     # (nb, segments + 1)
    F = 0.5 * (t - np.sin(t) * np.cos(t))
    cos = np.cos(t)
    terms = s[None, :] * bb * np.diff(F, axis=1) + c[None, :] * (cos[:, :-1] - cos[:, 1:])
    out = (4.0 / (math.pi * bb[:, 0])) * terms.sum(axis=1)
    return float(out[0]) if b_arr.ndim == 0 else out.reshape(b_arr.shape)


def _df_limits(phi):
    """``N_c`` for small and large amplitudes: the middle slope, and the outer slope."""
    lo, s, _c = _right_half(phi)
    return float(s[0]), float(s[-1])


# --------------------------------------------------------------------------- the quasi-linear loop
def _plant(plant):
    p = dict(SERVO_DEFAULTS)
    if plant is not None:
        unknown = sorted(set(plant) - set(p))
        if unknown:
            raise ValueError(f"unknown plant parameter {unknown[0]!r}; known: {sorted(p)}")
        p.update(plant)
    p = validate_servo_parameters(**p)
    A0, B, C, c_f, e_f = servo_matrices(*(p[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")))
    return p, A0, B[:, 0], C[0], c_f, e_f


def quasi_linear_matrix(compensator, N_p, N_c, plant=None):
    """The quasi-linear closed loop ``d/dt [x; w] = A [x; w]`` (r = 0).

    ``x' = (A0 - N_p e_f c_f) x - B G_out w``, ``w' = H_in C x + (M - N_c e_c c_c) w``:
    the friction replaced by ``tau_f = -N_p x2``, ``phi(v)`` by ``N_c v``.

    Parameters
    ----------
    compensator : see :func:`compensator_parts`
    N_p, N_c : float
        Describing gains of the friction and of ``phi`` (finite).
    plant : mapping, optional
        Servo parameters overriding :data:`plant_fmu.model.SERVO_DEFAULTS`.

    Returns
    -------
    (4 + n, 4 + n) ndarray
    """
    comp = compensator_parts(compensator)
    for name, v in (("N_p", N_p), ("N_c", N_c)):
        if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    _p, A0, B, C, c_f, e_f = _plant(plant)
    return _matrix(A0, B, C, c_f, e_f, comp, float(N_p), float(N_c))


def _matrix(A0, B, C, c_f, e_f, comp, N_p, N_c):
    top = np.hstack([A0 - N_p * np.outer(e_f, c_f), -np.outer(B, comp.G_out)])
    bot = np.hstack([np.outer(comp.H_in, C), comp.M - N_c * np.outer(comp.e_c, comp.c_c)])
    return np.vstack([top, bot])


def _responses(A0, B, C, c_f, e_f, comp, N_c, w):
    """The 2x2 responses ``T(jw)`` from (torque on the load, ``-phi`` input) to (x2, v)."""
    A = _matrix(A0, B, C, c_f, e_f, comp, 0.0, N_c)
    n = A.shape[0]
    Bin = np.zeros((n, 2))
    Bin[:4, 0] = e_f
    Bin[4:, 1] = comp.e_c
    Cout = np.zeros((2, n))
    Cout[0, :4] = c_f
    Cout[1, 4:] = comp.c_c
    w = np.asarray(w, dtype=float).reshape(-1)
    S = 1j * w[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(S, np.broadcast_to(Bin, (w.size, n, 2)).astype(complex))
    return Cout[None] @ X                                        # (nw, 2, 2)


def friction_loop(compensator, omega, N_c=None, plant=None):
    """The loop seen by the friction, ``G_f(jw)``, and the compensator's input per unit x2.

    ``G_f`` is the transfer from a torque on the load (through ``e_f``) to the load speed
    x2, with the compensator closed and ``phi(v) = N_c v``; harmonic balance with the
    friction is ``1 + N_p(a) G_f(jw) = 0``. ``ratio = |v / x2|`` of the same response
    (``v = c_c . w``) gives the amplitude ``b = ratio * a`` at ``phi``'s input.

    Parameters
    ----------
    compensator : see :func:`compensator_parts`
    omega : float or array_like
        Frequencies [rad/s], finite and > 0.
    N_c : float, optional
        The describing gain of ``phi`` (default: its slope at the origin).
    plant : mapping, optional
        Servo parameters overriding :data:`plant_fmu.model.SERVO_DEFAULTS`.

    Returns
    -------
    G_f : complex ndarray
    ratio : ndarray
    """
    comp = compensator_parts(compensator)
    w = np.asarray(omega, dtype=float).reshape(-1)
    if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise ValueError(f"omega must be finite frequencies > 0, got {omega!r}")
    N_c = _df_limits(comp.phi)[0] if N_c is None else N_c
    if not isinstance(N_c, (int, float, np.floating, np.integer)) or not math.isfinite(N_c):
        raise ValueError(f"N_c must be a finite number, got {N_c!r}")
    _p, A0, B, C, c_f, e_f = _plant(plant)
    T = _responses(A0, B, C, c_f, e_f, comp, float(N_c), w)
    return T[:, 0, 0], np.abs(T[:, 1, 0]) / np.abs(T[:, 0, 0])


# --------------------------------------------------------------------------- harmonic balance
@dataclass(frozen=True)
class LimitCycle:
    """One limit cycle predicted by harmonic balance.

    Attributes
    ----------
    amplitude_x2 : float
        ``a``: amplitude of the load speed x2 [rad/s].
    amplitude_x1 : float
        ``a / omega``: amplitude of the load angle x1 about its mean [rad].
    omega : float
        Frequency [rad/s].
    period : float
        ``2 pi / omega`` [s].
    amplitude_v : float
        ``b``: amplitude of ``phi``'s input ``c_c . w``.
    N_p, N_c : float
        Describing gains of the friction at ``a`` and of ``phi`` at ``b``.
    growth_rate : float
        ``d Re(lambda) / d ln a`` of the eigenvalue pair at ``+-j omega`` [1/s] as the
        amplitude (``a`` and ``b`` together) grows; negative: Loeb-stable.
    others_max_real : float
        Largest real part of the loop's other eigenvalues [1/s] (``-inf`` if none).
    stable : bool
        ``growth_rate`` below minus its rounding and ``others_max_real`` within the
        eigenvalues' rounding at most: a cycle the loop settles into.
    rounding : float
        The eigenvalues' rounding [1/s] of the loop at the cycle
        (:func:`design.gate.loop_abscissa`); the growth rate's is ``rounding / GROWTH_STEP``.
    """

    amplitude_x2: float
    amplitude_x1: float
    omega: float
    period: float
    amplitude_v: float
    N_p: float
    N_c: float
    growth_rate: float
    others_max_real: float
    stable: bool
    rounding: float = 0.0

    @property
    def unstable(self) -> bool:
        """Loeb-unstable or another eigenvalue unstable, beyond the rounding: a threshold, not hunting."""
        return self.growth_rate > self.rounding / GROWTH_STEP or self.others_max_real > self.rounding

    @property
    def marginal(self) -> bool:
        """Neither stable nor unstable beyond the rounding: not judged."""
        return not (self.stable or self.unstable)


@dataclass(frozen=True)
class LimitCyclePrediction:
    """What harmonic balance predicts for a loop: its limit cycles, or none and why.

    Attributes
    ----------
    cycles : tuple of LimitCycle
        Every cycle found, by increasing ``amplitude_x2`` (stable and unstable).
    hunting : bool
        True if a stable cycle exists (the loop is predicted to hunt).
    reason : str
        One sentence: the hunting cycle, or why there is none (no friction; the loop
        seen by the friction never reaches -180 deg; only unstable cycles; ...).
    T_c : float
        The friction magnitude of the plant [N.m].
    omega_range : tuple of float
        The frequencies searched [rad/s].
    """

    cycles: tuple
    hunting: bool
    reason: str
    T_c: float
    omega_range: tuple

    @property
    def stable_cycles(self):
        """The stable cycles (those the loop settles into)."""
        return tuple(c for c in self.cycles if c.stable)


class _Balance:
    """Harmonic balance of one loop: residuals along a frequency, their roots."""

    def __init__(self, p, A0, B, C, c_f, e_f, comp):
        self.T_c = p["T_c"]
        self.mats = (A0, B, C, c_f, e_f)
        self.comp = comp
        self.linear = comp.phi.n_segments == 1
        self.N0 = _df_limits(comp.phi)[0] if self.linear else 0.0     # N_c of the base responses
        slopes = np.abs(comp.phi.slopes)
        self.scale = float(np.max(slopes)) if np.max(slopes) > 0.0 else 1.0

    def responses(self, w):
        """The 2x2 responses at ``w`` with ``phi``'s base gain (see :func:`_responses`)."""
        return _responses(*self.mats, self.comp, self.N0, w)

    def candidates(self, w):
        """Per frequency, up to two ``(N_c, G_f, vx)`` with ``Im G_f = 0``, and the residuals.

        Returns arrays (nw, 2): ``res`` (NaN where no candidate with ``Re G_f < 0``), ``N``,
        ``G`` (real part), ``vx`` (``|v/x2|``).
        """
        T = self.responses(w)
        T11, T12, T21, T22 = T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1]
        nw = T.shape[0]
        res = np.full((nw, 2), np.nan)
        N = np.full((nw, 2), np.nan)
        G = np.full((nw, 2), np.nan)
        vx = np.full((nw, 2), np.nan)
        if self.linear:
            # residual: the phase of G_f from -180 deg (Im G_f / |G_f| where Re G_f < 0)
            ok = T11.real < 0.0
            res[ok, 0] = T11.imag[ok] / np.abs(T11[ok])
            N[:, 0] = self.N0
            G[:, 0] = T11.real
            vx[:, 0] = np.abs(T21) / np.abs(T11)
            return res, N, G, vx
        alpha, beta, gamma = T11, T11 * T22 - T12 * T21, T22
        q2 = (beta * np.conj(gamma)).imag                # Im[(alpha + N beta)(1 + N conj(gamma))] = 0
        q1 = (beta + alpha * np.conj(gamma)).imag
        q0 = alpha.imag
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(np.where(q1 * q1 - 4.0 * q2 * q0 >= 0.0, q1 * q1 - 4.0 * q2 * q0, np.nan))
            qq = -0.5 * (q1 + np.where(q1 >= 0.0, 1.0, -1.0) * sq)   # roots qq/q2 and q0/qq, no cancellation
            roots = np.sort(np.column_stack([np.where(q2 != 0.0, qq / q2, np.nan), q0 / qq]), axis=1)
            for k in range(2):
                Nk = roots[:, k]
                Gk = (alpha + Nk * beta) / (1.0 + Nk * gamma)
                vk = np.abs(T21 / (1.0 + Nk * gamma)) / np.abs(Gk)
                b = -4.0 * self.T_c * Gk.real / math.pi * vk
                ok = np.isfinite(Nk) & (Gk.real < 0.0) & np.isfinite(b) & (b > 0.0)
                if np.any(ok):
                    Nc_b = sinusoidal_df(self.comp.phi, b[ok])
                    res[ok, k] = (Nc_b - Nk[ok]) / (self.scale + np.abs(Nk[ok]))
                N[ok, k], G[ok, k], vx[ok, k] = Nk[ok], Gk.real[ok], vk[ok]
        return res, N, G, vx

    def cycles(self, w):
        """Every cycle: sign changes of a residual branch on the grid ``w``, refined by Brent."""
        res, _N, _G, _vx = self.candidates(w)
        found = []
        for k in range(2):
            r = res[:, k]
            idx = np.flatnonzero(np.isfinite(r[:-1]) & np.isfinite(r[1:]) & (np.sign(r[:-1]) != np.sign(r[1:])))
            for i in idx:
                if r[i] == 0.0:
                    wk = float(w[i])
                else:
                    try:
                        wk = brentq(lambda x: self._finite_residual(x, k), float(w[i]), float(w[i + 1]),
                                    xtol=1e-14 * float(w[i]), rtol=1e-13, maxiter=200)
                    except ValueError:
                        continue
                c = self.cycle(wk, k)
                if c is not None and not any(abs(c.omega - o.omega) <= 1e-9 * c.omega for o in found):
                    found.append(c)
        return sorted(found, key=lambda c: c.amplitude_x2)

    def _finite_residual(self, w, k):
        r = self.candidates(np.array([w]))[0][0, k]
        if not math.isfinite(r):
            raise ValueError("branch vanished inside the bracket")
        return r

    def cycle(self, w, k):
        """The cycle at a refined root, or None if harmonic balance does not hold there."""
        res, N, G, vx = (x[0, k] for x in self.candidates(np.array([w])))
        if not (math.isfinite(res) and abs(res) < BALANCE_RTOL):
            return None
        a = -4.0 * self.T_c * G / math.pi
        b = a * vx
        N_c = self.N0 if self.linear else float(sinusoidal_df(self.comp.phi, b))
        N_p = float(coulomb_df(a, self.T_c))
        A = _matrix(*self.mats, self.comp, N_p, N_c)
        lam = np.linalg.eigvals(A)
        j = int(np.argmin(np.abs(lam - 1j * w)))
        if abs(lam[j] - 1j * w) > 1e-6 * max(w, float(np.max(np.abs(lam)))):
            return None                                 # not an eigenvalue pair at +-jw: no balance
        others = np.delete(lam, [j, int(np.argmin(np.abs(lam + 1j * w)))])
        growth = self._growth(a, b, w)
        other_max = float(np.max(others.real)) if others.size else -math.inf
        tol = loop_abscissa(A)[1]
        stable = growth < -tol / GROWTH_STEP and other_max <= tol
        return LimitCycle(float(a), float(a / w), float(w), float(2.0 * math.pi / w), float(b), N_p, N_c,
                          growth, other_max, bool(stable), tol)

    def _growth(self, a, b, w, eps=GROWTH_STEP):
        """``d Re(lambda) / d ln a`` of the pair near ``jw``, ``b`` growing with ``a``."""
        sig = []
        for f in (math.exp(-eps), math.exp(eps)):
            N_p = float(coulomb_df(a * f, self.T_c))
            N_c = self.N0 if self.linear else float(sinusoidal_df(self.comp.phi, b * f))
            lam = np.linalg.eigvals(_matrix(*self.mats, self.comp, N_p, N_c))
            sig.append(float(lam[int(np.argmin(np.abs(lam - 1j * w)))].real))
        return (sig[1] - sig[0]) / (2.0 * eps)

    def stable_everywhere(self):
        """The quasi-linear loop over a grid of gains: ``(state, re_max, tol, N_p, N_c)``.

        ``state`` is ``"unstable"`` if some loop's largest real part exceeds its rounding
        (:func:`design.gate.loop_abscissa`; the largest such part is given, with its rounding
        and gains), else ``"marginal"`` if some is within it, else ``"stable"`` (the largest).
        """
        N_p_grid = np.concatenate([[0.0], np.logspace(-8, 8, 65)])
        # the range of N_c(b): from the outer slope (large b) to the middle slope (small b)
        N_c_grid = [self.N0] if self.linear else np.linspace(*sorted(_df_limits(self.comp.phi)), 9)
        points = [(*loop_abscissa(_matrix(*self.mats, self.comp, float(N_p), float(N_c))), float(N_p), float(N_c))
                  for N_p in N_p_grid for N_c in N_c_grid]
        return _abscissa_state(points)


def _abscissa_state(points):
    """``(state, *point)`` of loops given as ``(re_max, tol, ...)`` (:func:`design.gate.loop_abscissa`
    first): "unstable" if some ``re_max > tol`` (the point of the largest such), else "marginal" if
    some ``re_max >= -tol`` (the largest such), else "stable" (the largest ``re_max``)."""
    unstable = [q for q in points if q[0] > q[1]]
    if unstable:
        return ("unstable", *max(unstable))
    marginal = [q for q in points if q[0] >= -q[1]]
    if marginal:
        return ("marginal", *max(marginal))
    return ("stable", *max(points))


def _loop_tail(state, re, tol, N_p, N_c, linear):
    """The clause on the quasi-linear loop's stability over the gains sampled (no cycle found)."""
    where = "at every amplitude sampled" if linear else "for every pair (N_p, N_c) sampled"
    some = "at some amplitude" if linear else "for some pair (N_p, N_c) sampled independently"
    at = f"N_p = {N_p:.3g} N.m.s/rad" + ("" if linear else f", N_c = {N_c:.3g}")
    part = f"largest real part {re:.3g} 1/s at {at}, the eigenvalues' rounding there {tol:.3g} 1/s"
    reach = "" if linear else ", which need not be amplitudes the loop can reach"
    if state == "stable":
        return f"; the quasi-linear loop is stable {where}"
    if state == "marginal":
        return (f"; the quasi-linear loop is marginal (within rounding) {some} ({part}){reach}: neither a "
                "divergence nor a limit cycle")
    if linear:
        return f"; but the quasi-linear loop is unstable {some} ({part}): a divergence, not a limit cycle"
    return f"; the quasi-linear loop is unstable {some} ({part}){reach}"


def _none_stable(cycles):
    """The reason of a prediction whose cycles are all unstable or marginal by Loeb's criterion."""
    listed = ", ".join(f"{c.amplitude_x2:.3g} rad/s at {c.omega:.4g} rad/s" + (" (marginal)" if c.marginal else "")
                       for c in cycles)
    if not any(c.marginal for c in cycles):
        return ("none stable: every predicted cycle is unstable by Loeb's criterion (a threshold "
                "amplitude between decaying and growing oscillations, not hunting): " + listed)
    return ("none stable: every predicted cycle is unstable (a threshold amplitude, not hunting) or marginal "
            "(its growth rate or another eigenvalue within the eigenvalues' rounding: not judged) by Loeb's "
            "criterion: " + listed)


def predict_limit_cycles(compensator, plant=None, *, omega_range=OMEGA_RANGE,
                         points_per_decade=POINTS_PER_DECADE):
    """Predict the friction limit cycles (hunting) of the servo loop by harmonic balance.

    A limit cycle of amplitude ``a`` (x2) and frequency ``w`` exists where the quasi-linear
    loop (:func:`quasi_linear_matrix` with ``N_p(a)`` and ``N_c(b)``) has the eigenvalues
    ``+-jw``, i.e. ``1 + N_p(a) G_f(jw; N_c(b)) = 0``, with ``b = a |v / x2|`` of the same
    response (see the module docstring). Frequencies are searched on a log grid and each
    root refined (Brent) to the residual :data:`BALANCE_RTOL`; stability by Loeb's
    criterion from the eigenvalues at ``a (1 +- 1e-4)``.

    Parameters
    ----------
    compensator : Compensator, LoopCompensator or sequence
        See :func:`compensator_parts`.
    plant : mapping, optional
        Servo parameters (``J_m, B_m, N_G, K_G, J_L, T_c``) overriding
        :data:`plant_fmu.model.SERVO_DEFAULTS`.
    omega_range : (float, float)
        Frequencies searched [rad/s], ``0 < low < high``. A cycle below ``low`` (a very
        slow hunt) is not found; the reason then says so.
    points_per_decade : int
        Grid density (>= 10): two roots closer than a grid step may be missed.

    Returns
    -------
    LimitCyclePrediction

    Raises
    ------
    ValueError
        A bad compensator item, plant parameter, ``omega_range`` or ``points_per_decade``
        (the message names it).

    Notes
    -----
    The method assumes x2 and ``c_c . w`` nearly sinusoidal. Measured against the exact
    stick-slip simulation on the paper's servo (``tests/test_limit_cycle.py``): where the
    load slides for most of the cycle (stuck < 30 % of it), frequency within 8 % and the x1
    fundamental within a factor 0.75 ... 1.8 (the worst on a barely stable linear loop). A
    hunt that is stuck for most of the cycle is over-predicted (x1 by factors up to 13,
    frequency up to 3.8 times), and a stick-dominated hunt can exist where none is
    predicted: the QLQG/LTR compensator with an integrator added by hand
    (``u = -G z - k_i xi``, ``k_i >= 300``) hunts with an x1 amplitude of about 7e-6 rad,
    stuck over 90 % of the time, while harmonic balance finds no cycle.

    Examples
    --------
    A filtered PID with a high integral gain on the paper's servo:

    >>> from design.limit_cycle import pid_compensator, predict_limit_cycles
    >>> pred = predict_limit_cycles(pid_compensator(0.18, 5.5, 0.11, 0.05))
    >>> pred.hunting
    True
    >>> print(pred.reason)
    hunting: a stable limit cycle of x2 amplitude 0.333 rad/s (x1 0.0498 rad) at 6.69 rad/s (period 0.9392 s)
    """
    comp = compensator_parts(compensator)
    p, A0, B, C, c_f, e_f = _plant(plant)
    try:
        lo, hi = (float(v) for v in omega_range)
    except (TypeError, ValueError):
        raise ValueError(f"omega_range must be two frequencies (low, high), got {omega_range!r}") from None
    if not (0.0 < lo < hi < math.inf):
        raise ValueError(f"omega_range must satisfy 0 < low < high < inf, got {omega_range!r}")
    if isinstance(points_per_decade, bool) or not isinstance(points_per_decade, (int, np.integer)) \
            or points_per_decade < 10:
        raise ValueError(f"points_per_decade must be an integer >= 10, got {points_per_decade!r}")
    rng = (lo, hi)
    if p["T_c"] == 0.0:
        return LimitCyclePrediction((), False, "none: the plant has no friction (T_c = 0)", 0.0, rng)
    bal = _Balance(p, A0, B, C, c_f, e_f, comp)
    w = np.logspace(math.log10(lo), math.log10(hi), int(math.ceil(points_per_decade * math.log10(hi / lo))) + 1)
    cycles = tuple(bal.cycles(w))
    stable = [c for c in cycles if c.stable]
    if stable:
        c = stable[-1]
        reason = (f"hunting: a stable limit cycle of x2 amplitude {c.amplitude_x2:.3g} rad/s (x1 "
                  f"{c.amplitude_x1:.3g} rad) at {c.omega:.4g} rad/s (period {c.period:.4g} s)")
        return LimitCyclePrediction(cycles, True, reason, p["T_c"], rng)
    if cycles:
        return LimitCyclePrediction(cycles, False, _none_stable(cycles), p["T_c"], rng)
    where = f"for w in [{lo:g}, {hi:g}] rad/s"
    if bal.linear:
        what = f"the loop seen by the friction G_f(jw) never reaches -180 deg {where}"
    else:
        what = (f"no frequency {where} where G_f(jw; N_c(b)) reaches -180 deg with N_c(b) consistent "
                "with the amplitude")
    tail = _loop_tail(*bal.stable_everywhere(), bal.linear)
    return LimitCyclePrediction((), False, "none: " + what + tail, p["T_c"], rng)

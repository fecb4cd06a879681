"""The model-based compensator of the paper, Eq. (37)-(38) and Fig. 11: pure numpy, no FMI.

The compensator state ``z`` (4) obeys, with the command ``r`` and the measured
load angle ``y`` held constant over a communication step::

    z' = A0 z + e_f * (-phi(c_f . z)) + B u + H (y - C z - r),   u = -G z     (37), (38)
       = (A0 - B G - H C) z - e_f phi(c_f . z) + H (y - r)

``A0, B, C, c_f, e_f`` are the servo's linear part (:func:`plant_fmu.model.servo_matrices`),
``G`` the control gain and ``H`` the filter gain. ``phi`` is

* QLQG/LTR: the IRIDF function ``f`` of the design (paper step 15, Fig. 10), given as a
  table ``x = [0, x1, ..., xn]``, ``f = [0, f1, ..., fn]``, odd-extended, linearly
  interpolated and constant beyond ``xn``;
* LQG/LTR (section 4.1): the linear model ``phi(v) = linear_gain * v``.

Both are *piecewise affine* in ``v = c_f . z``, so on each segment the compensator is an
affine ODE ``z' = M_k z + b_k`` which is propagated exactly (matrix exponential,
:class:`plant_fmu.flow.AffineFlow`). The stepping algorithm (:meth:`Compensator.step`),
deliberately small and explicit so that it can later be generated as C from
``design.json``:

1. one product ``P @ [z, y - r, 1]`` with a matrix cached per segment and step size gives
   ``z(h)``, ``u(h)`` and ``v +- ds v'`` on a sample grid of the step; if all samples lie
   inside the segment, no boundary is crossed and the step is done (the common case);
2. otherwise the first exit is located on the exact solution: the rigorous modal bounds
   and first-root search of :class:`plant_fmu.flow.ModalSignal` (or, for a (nearly)
   defective segment matrix, bracketing on the grid and safeguarded Newton); the state
   is propagated exactly to the crossing and the step continues in the neighbouring
   segment. Crossings are located, never rounded to the step.

The work of a step is bounded for every finite input (``MAX_CROSSINGS_PER_STEP``,
``MAX_SEARCH_NODES_PER_STEP``); a step that would exceed a bound, or whose state would
overflow, raises :class:`SteppingError` and changes nothing.

Runtime module of the controller FMU: imports only the standard library, numpy and
the project's own model modules.
"""
from __future__ import annotations

import bisect
import math
import operator
from collections import OrderedDict

import numpy as np

from plant_fmu.flow import AffineFlow, ModalError, RootSearchError
from plant_fmu.model import servo_matrices

__all__ = [
    "validate_table",
    "OddPiecewiseLinear",
    "Compensator",
    "SteppingError",
    "MAX_CROSSINGS_PER_STEP",
    "MAX_SEARCH_NODES_PER_STEP",
    "MAX_STEP_SIZE",
    "KINDS",
    "MODEL_PARAMETERS",
    "design_parts",
    "servo_compensator",
    "compensator_from_design",
]

_EPS = np.finfo(float).eps

#: Sample grid of a segment (see :meth:`_Segment.grid`): first spacing ``_THETA0 / rho``
#: (rho: spectral radius of M_k), geometric growth ``_GROWTH`` (fast modes started at a
#: step's beginning decay on that scale), capped at ``_THETA_OSC / omega`` (omega: largest
#: imaginary part, i.e. 16 samples per period of the fastest oscillation).
_THETA0 = 0.25
_GROWTH = 0.25
_THETA_OSC = math.pi / 8.0
#: Per-segment, per-step-size sample stacks kept (variable step sizes must not grow memory).
_STACK_CACHE = 8
#: Most samples of a segment's grid (one matrix exponential each, built once per step
#: size): about 0.2 s of the paper's design at 16 samples per period of its fastest
#: oscillation. A longer step skips the sample test and goes straight to the exact exit
#: search, whose work is bounded by MAX_SEARCH_NODES_PER_STEP (the grid alone grew as
#: h: 5 s to build for h = 100 s, ~10 min for 1e4 s, without end for h = 1e300 s).
_MAX_SAMPLES = 256
#: Work bounds of one :meth:`Compensator.step` (a host must get an answer in bounded
#: time for any finite input). Boundary crossings inside one step: a continuous phi gives
#: a Lipschitz vector field, so crossings come from the trajectory itself, a few per
#: period of its oscillation (measured: at most 6 per step for h = 1e-2 s, 12 for
#: h = 10 s with the paper's design); more means a step far too long for the table.
MAX_CROSSINGS_PER_STEP = 1000
#: Intervals examined by the exit searches (``ModalSignal.first_root``) over one step,
#: summed over its crossings (measured: at most 27 per search, h up to 10 s, inputs
#: from 1e-4 to 1e300 rad). Reached only by a signal drowned in rounding noise.
MAX_SEARCH_NODES_PER_STEP = 10_000
#: Longest step [s]: the matrix exponentials' rounding grows as ||M|| h eps (measured on
#: the LQG/LTR compensator against scipy: 2e-12 relative at h = 100 s, 2e-10 at 1e4 s,
#: 2e-6 at 1e8 s), and a search interval far longer than the dynamics costs search
#: intervals; a longer step is refused rather than answered wrongly.
MAX_STEP_SIZE = 1e5
#: Iterations of the grid locator's refinements (bisection for an extremum, safeguarded
#: Newton for a root). A bracket of width <= h around a time s reaches the resolution
#: 4 eps s in log2(h / (4 eps s)) halvings: 200 covers s down to 1e-45 h; a refinement
#: that runs out answers the bracket end, which is still on the correct side.
_MAX_REFINE = 200


class SteppingError(RuntimeError):
    """The exact stepping could not complete a step (overflow, or a work bound reached)."""


# --------------------------------------------------------------------------- table
def validate_table(x, f):
    """Check the IRIDF table of the QLQG/LTR compensator; return it as float arrays.

    The table describes an odd, monotone, single-valued function given for ``v >= 0``:
    ``x[0] = 0 < x[1] < ... < x[n]``, ``f[0] = 0 <= f[1] <= ... <= f[n]``, ``n >= 1``,
    all finite (design.json, ``qlqg_ltr.nonlinearity``).

    Parameters
    ----------
    x, f : array_like, shape (n+1,)

    Returns
    -------
    x, f : ndarray of float

    Raises
    ------
    ValueError
        Naming the offending entry: not 1-D numbers, fewer than 2 points, unequal
        lengths, a non-finite entry, ``x[0] != 0`` or ``f[0] != 0`` (not odd),
        ``x`` not strictly ascending, or ``f`` decreasing (not monotone).
    """
    try:
        xa = np.array(x, dtype=float)
        fa = np.array(f, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"table x and f must be arrays of numbers: {exc}") from exc
    if xa.ndim != 1 or fa.ndim != 1:
        raise ValueError(f"table x and f must be 1-D, got shapes {xa.shape} and {fa.shape}")
    if xa.size < 2:
        raise ValueError(f"table needs at least 2 points, got len(x) = {xa.size}")
    if fa.size != xa.size:
        raise ValueError(f"table x and f must have equal length, got {xa.size} and {fa.size}")
    for name, a in (("x", xa), ("f", fa)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"table {name}[{bad[0]}] = {a[bad[0]]!r} is not finite")
    if xa[0] != 0.0:
        raise ValueError(f"table x[0] must be 0 (odd extension from the origin), got {xa[0]!r}")
    if fa[0] != 0.0:
        raise ValueError(f"table f[0] must be 0 (an odd function), got {fa[0]!r}")
    bad = np.flatnonzero(np.diff(xa) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"table x must be strictly ascending, got x[{i}] = {xa[i]!r} "
                         f"after x[{i - 1}] = {xa[i - 1]!r}")
    bad = np.flatnonzero(np.diff(fa) < 0.0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"table f must be monotone (non-decreasing), got f[{i}] = {fa[i]!r} "
                         f"after f[{i - 1}] = {fa[i - 1]!r}")
    return xa, fa


class OddPiecewiseLinear:
    """An odd, continuous, piecewise-affine function ``phi`` on the real line.

    Segment ``k`` (``0 <= k <= len(boundaries)``) is ``[beta_{k-1}, beta_k]`` with
    ``beta_{-1} = -inf`` and ``beta_{nb} = +inf``; on it ``phi(v) = slopes[k] * v +
    intercepts[k]``. Build it with :meth:`from_table` (QLQG/LTR) or :meth:`linear`
    (LQG/LTR).

    Parameters
    ----------
    boundaries : array_like, shape (nb,)
        Strictly ascending, finite.
    slopes, intercepts : array_like, shape (nb + 1,)
        Finite; ``phi`` must be continuous at every boundary.
    """

    def __init__(self, boundaries, slopes, intercepts):
        self.boundaries = np.array(boundaries, dtype=float).reshape(-1)
        self.slopes = np.array(slopes, dtype=float).reshape(-1)
        self.intercepts = np.array(intercepts, dtype=float).reshape(-1)
        nb = self.boundaries.size
        if self.slopes.size != nb + 1 or self.intercepts.size != nb + 1:
            raise ValueError(f"slopes and intercepts need len(boundaries) + 1 = {nb + 1} entries, "
                             f"got {self.slopes.size} and {self.intercepts.size}")
        for name, a in (("boundaries", self.boundaries), ("slopes", self.slopes),
                        ("intercepts", self.intercepts)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite, got {a.tolist()!r}")
        if nb and np.any(np.diff(self.boundaries) <= 0.0):
            raise ValueError(f"boundaries must be strictly ascending, got {self.boundaries.tolist()!r}")
        for i, beta in enumerate(self.boundaries):
            left = self.slopes[i] * beta + self.intercepts[i]
            right = self.slopes[i + 1] * beta + self.intercepts[i + 1]
            if abs(left - right) > 1e-12 * max(1.0, abs(left), abs(right)):
                raise ValueError(f"phi must be continuous, it jumps from {left!r} to {right!r} "
                                 f"at boundary {beta!r}")

    @classmethod
    def from_table(cls, x, f):
        """The odd extension of the IRIDF table ``(x, f)`` (QLQG/LTR, paper Fig. 10).

        ``phi(v) = f(v)`` by linear interpolation for ``0 <= v <= x[n]``, ``phi(v) = f[n]``
        beyond, ``phi(-v) = -phi(v)``. Segments with equal slope and intercept are merged,
        so the middle segment is ``[-x1, x1]`` and a flat end of the table joins the
        constant tail.

        Parameters
        ----------
        x, f : array_like
            A table accepted by :func:`validate_table`.
        """
        xa, fa = validate_table(x, f)
        s = np.diff(fa) / np.diff(xa)                      # slope on [x_i, x_{i+1}]
        # right half: [x_i, x_{i+1}] for i = 0..n-1, then the constant tail [x_n, inf)
        r_slopes = np.append(s, 0.0)
        r_icepts = np.append(fa[:-1] - s * xa[:-1], fa[-1])
        # odd extension: on [-x_{i+1}, -x_i] phi(v) = s_i v - (f_i - s_i x_i)
        slopes = np.concatenate([r_slopes[:0:-1], r_slopes])
        icepts = np.concatenate([-r_icepts[:0:-1], r_icepts])
        bounds = np.concatenate([-xa[:0:-1], xa[1:]])
        # merge neighbours that are one affine piece (e.g. the middle [-x1, 0], [0, x1])
        keep_b, keep_s, keep_c = [], [slopes[0]], [icepts[0]]
        for i, beta in enumerate(bounds):
            if slopes[i + 1] == keep_s[-1] and icepts[i + 1] == keep_c[-1]:
                continue
            keep_b.append(beta)
            keep_s.append(slopes[i + 1])
            keep_c.append(icepts[i + 1])
        return cls(keep_b, keep_s, keep_c)

    @classmethod
    def linear(cls, gain):
        """``phi(v) = gain * v``: the linear friction model of the LQG/LTR design (section 4.1)."""
        g = float(gain)
        if not math.isfinite(g):
            raise ValueError(f"linear_gain must be finite, got {gain!r}")
        return cls([], [g], [0.0])

    @property
    def n_segments(self):
        """Number of affine segments."""
        return self.slopes.size

    def segment(self, v):
        """Index of a segment containing ``v`` (the lower one on a boundary)."""
        return int(np.searchsorted(self.boundaries, v, side="left"))

    def bounds(self, k):
        """``(lower, upper)`` boundary of segment ``k`` (infinite at the ends)."""
        lo = self.boundaries[k - 1] if k > 0 else -math.inf
        hi = self.boundaries[k] if k < self.boundaries.size else math.inf
        return float(lo), float(hi)

    def __call__(self, v):
        """Evaluate ``phi`` at a scalar or array ``v``."""
        va = np.asarray(v, dtype=float)
        k = np.searchsorted(self.boundaries, va, side="left")
        out = self.slopes[k] * va + self.intercepts[k]
        return float(out) if out.ndim == 0 else out


# --------------------------------------------------------------------------- segments
class _Segment:
    """One affine piece of the compensator: ``z' = M_k z + H e + bias_k``, ``e = y - r``.

    The exact flow is a :class:`plant_fmu.flow.AffineFlow` with the input ``(e, 1)``.
    Per step size ``h``, :meth:`stack` keeps one matrix ``P`` such that ``P @ [z0, e, 1]``
    gives in one product the element input ``v = c_f . z`` and its rate ``v'`` on a
    sample grid of ``[0, h]`` (the cheap no-crossing test), the end state ``z(h)`` and
    the output ``u(h) = -G z(h)``.
    """

    def __init__(self, M, H, bias, c_f, G, lo, hi):
        self.n = M.shape[0]
        self.c_f = c_f
        self.G = G
        self.lo = lo
        self.hi = hi
        Gin = np.column_stack([H, bias])                   # input (e, 1)
        self.flow = AffineFlow(M, Gin)
        self.cM = c_f @ M                                  # v' = cM . z + cG . (e, 1)
        self.cG = c_f @ Gin
        lam = np.linalg.eigvals(M)
        rho = float(np.max(np.abs(lam)))
        omega = float(np.max(np.abs(lam.imag)))
        self.ds0 = _THETA0 / rho if rho > 0.0 else math.inf
        self.ds_max = _THETA_OSC / omega if omega > 0.0 else math.inf
        self._stacks = OrderedDict()
        self._maps = None                                  # modal signal maps, lazily

    # ------------------------------------------------------------ exact flow
    def propagate(self, z0, t, e, cache=False):
        """Exact ``z(t)`` from ``z(0) = z0`` with ``e = y - r`` held."""
        return self.flow.propagate(z0, t, (e, 1.0), cache=cache)

    def eval(self, z0, e, t):
        """Exact ``v(t) = c_f . z(t)`` and ``v'(t)``."""
        z = self.propagate(z0, t, e)
        return float(self.c_f @ z), float(self.cM @ z) + float(self.cG[0] * e + self.cG[1])

    # ------------------------------------------------------------ sample stacks
    def grid(self, h):
        """Sample times ``0 = s_0 < ... < s_m = h`` for the crossing tests on ``[0, h]``.

        Spacing ``max(ds0, GROWTH * s)`` capped at ``ds_max``: fine where the fast modes
        excited at the start of a step live, never coarser than 1/16 of the period of
        the fastest oscillation, so that ``v`` has at most one extremum between two
        samples except in contrived cases. None if that takes more than
        ``_MAX_SAMPLES`` samples.
        """
        s = [0.0]
        while True:
            ds = min(max(self.ds0, _GROWTH * s[-1]), self.ds_max)
            if s[-1] + ds >= h * (1.0 - 1e-9):
                break
            s.append(s[-1] + ds)
            if len(s) >= _MAX_SAMPLES:
                return None                                # too long a step for a grid
        s.append(h)
        return s

    def stack(self, h):
        """``(s, P, Q, untested)`` for the step size ``h``: the sample grid, two row stacks.

        With ``X = [z0, e, 1]``, ``m = len(s)`` and ``ds_j`` the larger grid spacing
        next to ``s_j``: ``(P @ X)[:2m]`` are ``v(s_j) +- ds_j v'(s_j)`` (the no-crossing
        test: all inside ``(lo, hi)``), ``[2m:2m+n]`` is ``z(h)`` and ``[2m+n]`` is
        ``u(h) = -G z(h)``; ``(Q @ X)`` are ``v(s_j)`` then ``v'(s_j)``. All exact.
        The unbounded (single, linear) segment has no samples: ``m = 0``. ``untested``
        is True for a bounded segment whose grid would be too long (``m = 0`` too):
        crossings must then be searched for on the exact solution.
        """
        st = self._stacks.get(h)
        if st is not None:
            return st
        with np.errstate(over="ignore", invalid="ignore"):    # overflow is reported by step()
            st = self._build_stack(h)
        self._stacks[h] = st
        if len(self._stacks) > _STACK_CACHE:               # variable step sizes: bounded
            self._stacks.popitem(last=False)
        return st

    def _build_stack(self, h):
        s = self.grid(h) if (self.lo > -math.inf or self.hi < math.inf) else []
        untested = s is None
        if untested:
            s = []
        m, n = len(s), self.n
        Q = np.empty((2 * m, n + 2))
        for j, sj in enumerate(s):
            Phi, Gam = self.flow.transition(sj, cache=False)
            PG = np.hstack([Phi, Gam])                     # z(s_j) = PG @ X
            Q[j] = self.c_f @ PG
            Q[m + j] = self.cM @ PG
            Q[m + j, n:] += self.cG
        Phi, Gam = self.flow.transition(h)
        PG = np.hstack([Phi, Gam])
        ds = np.zeros((m, 1))                              # larger spacing next to s_j
        if m:
            gaps = np.diff(s)
            ds[:, 0] = np.maximum(np.append(gaps, 0.0), np.append(0.0, gaps))
        P = np.vstack([Q[:m] + ds * Q[m:], Q[:m] - ds * Q[m:], PG, -(self.G @ PG)])
        return s, P, Q, untested

    # ------------------------------------------------------------ exits
    def exit(self, z0, e, T, h, entry, budget):
        """First time in ``(0, T]`` at which ``v`` leaves ``[lo, hi]``: ``(s, side)`` or None.

        ``side`` is +1 for the upper, -1 for the lower boundary; ``entry`` (+1, -1 or
        None) names a boundary on which ``z0`` lies, moving inwards. Uses the modal
        signals of :class:`plant_fmu.flow.SignalMap` (rigorous interval bounds, first
        root by branch-and-bound and safeguarded Newton); if the segment's matrix is
        (nearly) defective, falls back to bracketing on the sample grid.

        ``budget`` is a one-element list: the search intervals still allowed in this
        step, decremented by the intervals used (``plant_fmu.flow.RootSearchError``
        when it runs out).
        """
        if self._maps is None:
            try:
                self._maps = (self.flow.signal_map(-self.c_f), self.flow.signal_map(self.c_f))
            except ModalError:
                self._maps = False
        if not self._maps:
            return self._grid_exit(z0, e, T, h, entry)
        x0, vin = z0.tolist(), (e, 1.0)
        best = None
        for side, amap, d in ((1, self._maps[0], self.hi), (-1, self._maps[1], -self.lo)):
            if math.isinf(d):
                continue
            # g = hi - v (side +1) or v - lo (side -1): > 0 inside, first root = exit
            sig = amap.signal(x0, vin, d)
            try:
                t = sig.first_root(T, 1 if entry == side else None, max_nodes=budget[0])
            finally:
                budget[0] -= sig.nodes
            if t is not None and (best is None or t < best[0]):
                best = (t, side)
        return best

    def _grid_exit(self, z0, e, T, h, entry):
        """Exit by bracketing on the sample grid, then safeguarded Newton (fallback).

        A sample beyond a boundary brackets an exit; an extremum between two samples
        whose bound ``|v - chord| <= ds (|v'_j| + |v'_j+1|) / 2`` reaches a boundary is
        located on the exact solution (root of ``v'``) and checked.
        """
        s, _, Q, untested = self.stack(h)
        if untested:
            raise SteppingError(f"the grid locator (for a nearly defective segment matrix) needs "
                                f"more than {_MAX_SAMPLES} samples for a step of h = {h!r}; a "
                                "shorter step may succeed")
        m = len(s)
        vd = (Q @ np.append(z0, (e, 1.0))).tolist()
        s, v, d = list(s), vd[:m], vd[m:]
        if T < h:                                          # the rest of a step
            j = bisect.bisect_left(s, T)
            vT, dT = self.eval(z0, e, T)
            s, v, d = s[:j] + [T], v[:j] + [vT], d[:j] + [dT]
        for j in range(len(s) - 1):
            a, c = s[j], s[j + 1]
            slack = 0.5 * (c - a) * (abs(d[j]) + abs(d[j + 1]))
            for side, beta in ((1, self.hi), (-1, self.lo)):
                if side * (v[j + 1] - beta) > 0.0:         # sample beyond: a sign change
                    return self._root(z0, e, a, c, v[j], v[j + 1], beta, side), side
                peak = max(side * v[j], side * v[j + 1]) + slack
                if side * d[j] > 0.0 > side * d[j + 1] and peak > side * beta \
                        and not (j == 0 and entry == side):
                    se, ve = self._extremum(z0, e, a, c, d[j])
                    if side * (ve - beta) > 0.0:
                        return self._root(z0, e, a, se, v[j], ve, beta, side), side
        return None

    def _extremum(self, z0, e, a, c, da):
        """Root of ``v'`` in ``(a, c)`` where ``v'`` changes sign, by bisection: ``(s, v(s))``."""
        for _ in range(_MAX_REFINE):
            mid = 0.5 * (a + c)
            vm, dm = self.eval(z0, e, mid)
            if dm == 0.0 or c - a <= 4 * _EPS * c:
                break
            if (dm > 0.0) == (da > 0.0):
                a, da = mid, dm
            else:
                c = mid
        return mid, vm

    def _root(self, z0, e, a, c, va, vc, beta, side):
        """``s`` in ``(a, c]`` with ``v(s) = beta``, ``side * (v - beta)`` turning > 0.

        Safeguarded Newton on the exact solution started from the secant of the
        bracket; a step leaving the bracket is replaced by bisection.
        """
        ga, gc = side * (va - beta), side * (vc - beta)    # ga <= 0 < gc
        s = a + (c - a) * ga / (ga - gc) if ga < 0.0 else a
        for _ in range(_MAX_REFINE):
            vs, dvs = self.eval(z0, e, s)
            g, dg = side * (vs - beta), side * dvs
            if g > 0.0:
                c = s
            elif g < 0.0:
                a = s
            else:
                return s
            s_new = s - g / dg if dg != 0.0 else math.nan
            if not (a <= s_new <= c):
                s_new = 0.5 * (a + c)
            if c - a <= 4 * _EPS * c:
                return c                                   # bracket closed: g(c) > 0
            if abs(s_new - s) <= 4 * _EPS * s:
                return s_new                               # Newton converged
            s = s_new
        return c


# --------------------------------------------------------------------------- compensator
def _context(zl, r, y, h):
    """The inputs of a step, for error messages (the host logs them)."""
    return f"r = {r!r}, y = {y!r}, h = {h!r}, z = {zl!r}"


def _vec(name, value, n):
    try:
        a = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if a.size != n:
        raise ValueError(f"{name} must have {n} entries, got {a.size}: {a.tolist()!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()!r}")
    return a


class Compensator:
    """The model-based compensator (MBC) of Eq. (37)-(38), Fig. 11, stepped exactly.

    ``z' = A0 z - e_f phi(c_f . z) + B u + H (y - C z - r)``, ``u = -G z``.

    Parameters
    ----------
    A0 : array_like, (n, n)
        Linear part of the design plant without the nonlinear element (Eq. (36) with
        ``N_c = 0``).
    B : array_like, (n, 1) or (n,)
    C : array_like, (1, n) or (n,)
    c_f : array_like, (n,)
        Row forming the element input ``v = c_f . z`` (the servo: ``z2``).
    e_f : array_like, (n,)
        Column through which ``tau = -phi(v)`` enters.
    G : array_like, (n,)
        Control gain, Eq. (38).
    H : array_like, (n,)
        Filter gain, Eq. (9).
    phi : OddPiecewiseLinear
        The compensator's nonlinearity (IRIDF table or linear model).
    locator : {"modal", "grid"}, optional
        How a boundary crossing is located once the cheap per-step test cannot exclude
        one: ``"modal"`` (default) uses the rigorous modal bounds and first-root search
        of :class:`plant_fmu.flow.ModalSignal`, falling back to ``"grid"`` for a segment
        whose matrix is (nearly) defective; ``"grid"`` brackets on the sample grid and
        refines by safeguarded Newton on the exact solution.

    Notes
    -----
    :meth:`step` is a pure function of its arguments (the object holds data, caches
    and a segment hint only), so a caller can validate, step, and then commit.
    """

    def __init__(self, A0, B, C, c_f, e_f, G, H, phi, *, locator="modal"):
        if locator not in ("modal", "grid"):
            raise ValueError(f"locator must be 'modal' or 'grid', got {locator!r}")
        self.locator = locator
        A0 = np.array(A0, dtype=float)
        if A0.ndim != 2 or A0.shape[0] != A0.shape[1] or not np.all(np.isfinite(A0)):
            raise ValueError(f"A0 must be a finite square matrix, got shape {A0.shape}")
        n = A0.shape[0]
        self.n = n
        self.A0 = A0
        self.B = _vec("B", B, n)
        self.C = _vec("C", C, n)
        self.c_f = _vec("c_f", c_f, n)
        self.e_f = _vec("e_f", e_f, n)
        if not isinstance(phi, OddPiecewiseLinear):
            raise ValueError(f"phi must be an OddPiecewiseLinear, got {type(phi).__name__}")
        self.phi = phi
        self._bounds = phi.boundaries.tolist()
        self._c_f = self.c_f.tolist()
        self.last_crossings = 0
        self.last_search_nodes = 0
        self.G = self.H = None
        self.set_gains(G, H)

    # ---------------------------------------------------------------- gains
    def set_gains(self, G=None, H=None):
        """Set the control gain ``G`` and/or the filter gain ``H``; the flows are rebuilt.

        Raises
        ------
        ValueError
            If a gain has the wrong size or a non-finite entry (nothing changes then).
        """
        G = self.G if G is None else _vec("G", G, self.n)
        H = self.H if H is None else _vec("H", H, self.n)
        self.G, self.H = G, H
        # Eq. (37) with u = -G z inside: the compensator's own closed-loop matrix
        self.M = self.A0 - np.outer(self.B, G) - np.outer(H, self.C)
        self._segments = [None] * self.phi.n_segments
        self._hint = self.phi.segment(0.0)

    def _segment(self, k):
        seg = self._segments[k]
        if seg is None:
            a, c = self.phi.slopes[k], self.phi.intercepts[k]
            lo, hi = self.phi.bounds(k)
            # -e_f phi(v) = -a e_f (c_f . z) - c e_f on segment k
            seg = _Segment(self.M - a * np.outer(self.e_f, self.c_f), self.H, -c * self.e_f,
                           self.c_f, self.G, lo, hi)
            if self.locator == "grid":
                seg._maps = False
            self._segments[k] = seg
        return seg

    # ---------------------------------------------------------------- equations
    def output(self, z):
        """Control law, Eq. (38): ``u = -G z``."""
        return -float(self.G @ z)

    def derivative(self, z, r, y):
        """Right-hand side of Eq. (37) with ``u = -G z``: ``z'``."""
        z = np.asarray(z, dtype=float)
        return (self.M @ z - self.e_f * self.phi(float(self.c_f @ z))
                + self.H * (float(y) - float(r)))

    # ---------------------------------------------------------------- stepping
    def step(self, z, r, y, h):
        """Exact solution of Eq. (37) over ``[0, h]`` with ``r`` and ``y`` held; Eq. (38) at ``h``.

        Parameters
        ----------
        z : array_like, (n,)
            Compensator state at the start of the step.
        r, y : float
            Command and measured output, constant over the step.
        h : float
            Step size, > 0.

        Returns
        -------
        z_next : ndarray, (n,)
            State at the end of the step (a new array; ``z`` is not modified).
        u_next : float
            ``-G z_next``. ``self.last_crossings`` tells how many segment boundaries of
            ``phi`` were crossed (each located on the exact solution), and
            ``self.last_search_nodes`` how many intervals their searches examined.

        Raises
        ------
        ValueError
            If ``z``, ``r``, ``y`` are not finite or ``h`` is not in ``(0, MAX_STEP_SIZE]``.
        SteppingError
            If ``y - r`` or the solution overflows, or the step would need more than
            ``MAX_CROSSINGS_PER_STEP`` boundary crossings or ``MAX_SEARCH_NODES_PER_STEP``
            search intervals; the message names ``r``, ``y``, ``h`` and ``z``.
        """
        z = np.asarray(z, dtype=float)
        if z.shape != (self.n,):
            raise ValueError(f"z must have shape ({self.n},), got {z.shape}")
        r, y, h = float(r), float(y), float(h)
        if not 0.0 < h <= MAX_STEP_SIZE:
            raise ValueError(f"step size h must be finite and > 0, got {h!r}" if not 0.0 < h < math.inf
                             else f"step size h must be <= MAX_STEP_SIZE = {MAX_STEP_SIZE!r} s, got {h!r}; "
                             "use shorter steps")
        e = y - r                                          # innovation input H (y - r)
        zl = z.tolist()
        if not (math.isfinite(e) and math.isfinite(sum(zl))):
            self._check_finite(zl, r, y, h)
        self.last_crossings = self.last_search_nodes = 0
        X = np.array(zl + [e, 1.0])
        n = self.n
        k = self._hint
        seg = self._segments[k] or self._segment(k)
        s, P, _, untested = seg.stack(h)
        out = P @ X                                        # test rows, z(h), u(h)
        lst = out.tolist()
        if not math.isfinite(sum(lst)):
            raise SteppingError(f"the compensator state overflows in this step ({_context(zl, r, y, h)})")
        m2 = 2 * len(s)
        # no crossing if v(s_j) +- ds_j v'(s_j) are all inside (lo, hi) (always in the
        # single segment of a linear phi: m2 = 0, not untested)
        if m2:
            if max(lst[:m2]) < seg.hi and min(lst[:m2]) > seg.lo:
                return out[m2:m2 + n], lst[m2 + n]
        elif not untested:
            return out[m2:m2 + n], lst[m2 + n]
        v0 = sum(map(operator.mul, self._c_f, zl))
        k, entry = (k, None) if seg.lo < v0 < seg.hi else self._locate(v0, z, e)
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                z_next, k = self._step_crossing(self._segment(k), k, entry, z, e, h)
        except SteppingError as exc:
            raise SteppingError(f"{exc} ({_context(zl, r, y, h)})") from None
        except RootSearchError as exc:
            raise SteppingError(f"a boundary crossing of this step could not be located: "
                                f"{exc} ({_context(zl, r, y, h)})") from None
        u_next = self.output(z_next)
        if not math.isfinite(sum(z_next.tolist()) + u_next):
            raise SteppingError(f"the compensator state overflows in this step ({_context(zl, r, y, h)})")
        self._hint = k
        return z_next, u_next

    @staticmethod
    def _check_finite(zl, r, y, h):
        """Raise the error for a non-finite ``z``, ``r`` or ``y``, or an overflowing ``y - r``."""
        for name, value in (("r", r), ("y", y)):
            if not math.isfinite(value):
                raise ValueError(f"input {name} must be finite, got {value!r}")
        bad = [i for i, v in enumerate(zl) if not math.isfinite(v)]
        if bad:
            raise ValueError(f"state z[{bad[0] + 1}] must be finite, got {zl[bad[0]]!r} (z = {zl!r})")
        raise SteppingError(f"the innovation input y - r overflows ({_context(zl, r, y, h)})")

    def _step_crossing(self, seg, k, entry, z, e, h):
        """A step that may cross boundaries: locate each exit exactly, continue from it.

        At most ``MAX_CROSSINGS_PER_STEP`` crossings and ``MAX_SEARCH_NODES_PER_STEP``
        search intervals; beyond either, :class:`SteppingError` (or
        ``plant_fmu.flow.RootSearchError``) is raised.
        """
        t = 0.0                                            # time done within the step
        budget = [MAX_SEARCH_NODES_PER_STEP]
        for _ in range(MAX_CROSSINGS_PER_STEP):
            try:
                hit = seg.exit(z, e, h - t, h, entry, budget)
            finally:
                self.last_search_nodes = MAX_SEARCH_NODES_PER_STEP - budget[0]
            if hit is None:
                return seg.propagate(z, h - t, e, cache=(t == 0.0)), k
            s, side = hit
            z = seg.propagate(z, s, e)
            t += s
            self.last_crossings += 1
            k += side                                      # into the neighbour segment
            entry = -side                                  # ... through its facing boundary
            seg = self._segment(k)
            if t >= h:
                return z, k
        raise SteppingError(f"more than {MAX_CROSSINGS_PER_STEP} crossings of the nonlinearity's "
                            "segment boundaries in one step (MAX_CROSSINGS_PER_STEP); a shorter "
                            "step may succeed")

    def _locate(self, v, z, e):
        """Segment of ``z`` (``v = c_f . z``) and the boundary it lies on, if any.

        On a boundary the segment is the one the trajectory enters (the vector field is
        continuous, so ``v'`` is the same on both sides; if it is 0, ``v''`` decides).
        Returns ``(k, entry)`` with ``entry`` = -1 (on the lower boundary of ``k``),
        +1 (upper) or None.
        """
        bnd = self._bounds
        k = bisect.bisect_left(bnd, v)
        for i in (k - 1, k):                               # boundaries adjacent to v
            if 0 <= i < len(bnd) and abs(v - bnd[i]) <= 8 * _EPS * max(abs(v), abs(bnd[i])):
                up = self._segment(i + 1)
                dv = float(up.cM @ z) + float(up.cG[0] * e + up.cG[1])
                if dv == 0.0:                              # tangent: decide by v''
                    dv = float(up.cM @ up.flow.rate(z, (e, 1.0)))
                return (i + 1, -1) if dv > 0.0 else (i, 1)
        return k, None


# --------------------------------------------------------------------------- design.json
#: Compensator kinds of a design: QLQG/LTR (IRIDF table) and the LQG/LTR baseline.
KINDS = ("qlqg", "lqg")
#: The servo parameters the compensator's internal model uses (Eq. (36) without T_c).
MODEL_PARAMETERS = ("J_m", "B_m", "N_G", "K_G", "J_L")
SCHEMA = "qlqg-design/1"


def _key(d, path):
    cur = d
    for key in path.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise ValueError(f"design.json has no {path!r} (missing {key!r})")
        cur = cur[key]
    return cur


def design_parts(design, kind="qlqg"):
    """The compensator data of a ``design.json`` dict (schema ``qlqg-design/1``).

    Parameters
    ----------
    design : dict
        The parsed ``design.json``.
    kind : {"qlqg", "lqg"}
        ``"qlqg"``: ``G = qlqg_ltr.control_gain``, ``phi`` = the IRIDF table
        ``qlqg_ltr.nonlinearity``; ``"lqg"``: ``G = lqg_ltr.control_gain``,
        ``phi(v) = lqg_ltr.linear_gain * v`` (section 4.1). ``H = filter_gain`` for both.

    Returns
    -------
    dict
        ``plant`` (the five model parameters), ``G``, ``H`` (lists) and ``phi``
        (:class:`OddPiecewiseLinear`).

    Raises
    ------
    ValueError
        Wrong schema, a missing key, a bad gain or table (the message names it), or a
        ``model`` section that is not the servo of :func:`plant_fmu.model.servo_matrices`
        for the design's own ``plant`` parameters.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not isinstance(design, dict):
        raise ValueError(f"design must be a dict (parsed design.json), got {type(design).__name__}")
    if design.get("schema") != SCHEMA:
        raise ValueError(f"design.json schema must be {SCHEMA!r}, got {design.get('schema')!r}")
    plant = {name: _key(design, f"plant.{name}") for name in MODEL_PARAMETERS}
    for name, value in plant.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"design.json plant.{name} must be a finite number, got {value!r}")
    A0, B, C, c_f, e_f = servo_matrices(**plant)
    # the design's model must be this servo (the compensator rebuilds it from the parameters)
    model = _key(design, "model")
    elements = _key(design, "model.elements")
    if not isinstance(elements, list) or len(elements) != 1:
        raise ValueError("design.json model.elements must hold exactly one element "
                         f"(the servo's friction), got {elements!r}")
    for name, ours, theirs in (("A0", A0, _key(model, "A0")), ("B", B, _key(model, "B")),
                               ("C", C, _key(model, "C")),
                               ("elements[0].input_row", c_f, _key(elements[0], "input_row")),
                               ("elements[0].output_col", e_f, _key(elements[0], "output_col"))):
        try:
            theirs = np.array(theirs, dtype=float).reshape(np.shape(ours))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"design.json model.{name} is not a {np.shape(ours)} matrix: {exc}") from exc
        if not np.allclose(theirs, ours, rtol=1e-9, atol=0.0):
            raise ValueError(f"design.json model.{name} is not the servo of its plant parameters "
                             f"{plant!r}: {theirs.tolist()!r} != {ours.tolist()!r}")
    H = _vec("filter_gain", _key(design, "filter_gain"), 4).tolist()
    if kind == "qlqg":
        G = _vec("qlqg_ltr.control_gain", _key(design, "qlqg_ltr.control_gain"), 4).tolist()
        table = _key(design, "qlqg_ltr.nonlinearity")
        try:
            phi = OddPiecewiseLinear.from_table(_key(table, "x"), _key(table, "f"))
        except ValueError as exc:
            raise ValueError(f"design.json qlqg_ltr.nonlinearity: {exc}") from None
    else:
        G = _vec("lqg_ltr.control_gain", _key(design, "lqg_ltr.control_gain"), 4).tolist()
        try:
            phi = OddPiecewiseLinear.linear(_key(design, "lqg_ltr.linear_gain"))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"design.json lqg_ltr.linear_gain: {exc}") from None
    return {"plant": plant, "G": G, "H": H, "phi": phi}


def servo_compensator(plant, G, H, phi, **options):
    """The compensator of Eq. (37)-(38) for the servo with the given model parameters.

    Parameters
    ----------
    plant : mapping
        ``J_m, B_m, N_G, K_G, J_L`` (finite; > 0 except ``B_m >= 0``). The internal
        model matrices come from :func:`plant_fmu.model.servo_matrices`.
    G, H : array_like, (4,)
    phi : OddPiecewiseLinear
    **options
        Passed to :class:`Compensator` (``locator``).

    Raises
    ------
    ValueError
        Naming a missing or bad parameter.
    """
    values = {}
    for name in MODEL_PARAMETERS:
        if name not in plant:
            raise ValueError(f"plant parameter {name} is missing")
        try:
            values[name] = float(plant[name])
        except (TypeError, ValueError):
            raise ValueError(f"plant parameter {name} must be a real number, got {plant[name]!r}") from None
        ok = values[name] >= 0.0 if name == "B_m" else values[name] > 0.0
        if not (math.isfinite(values[name]) and ok):
            bound = ">= 0" if name == "B_m" else "> 0"
            raise ValueError(f"plant parameter {name} must be finite and {bound}, got {values[name]!r}")
    A0, B, C, c_f, e_f = servo_matrices(**values)
    return Compensator(A0, B, C, c_f, e_f, G, H, phi, **options)


def compensator_from_design(design, kind="qlqg", plant=None, **options):
    """The QLQG/LTR (``kind="qlqg"``) or LQG/LTR (``"lqg"``) compensator of a design.

    Parameters
    ----------
    design : dict
        Parsed ``design.json`` (see :func:`design_parts`).
    kind : {"qlqg", "lqg"}
    plant : mapping, optional
        Model parameters overriding the design's (e.g. a compensator built for a
        mismatched plant).
    **options
        Passed to :class:`Compensator`.
    """
    parts = design_parts(design, kind)
    params = dict(parts["plant"], **(plant or {}))
    return servo_compensator(params, parts["G"], parts["H"], parts["phi"], **options)

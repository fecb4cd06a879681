"""The compensator's piecewise-affine nonlinearity phi and the exact flow of one affine segment.

Pure numpy, no FMI. The nonlinearity of the compensator of Eq. (37)-(38)
(:mod:`controller_fmu.model`) is odd, continuous and piecewise affine in the element
input ``v = c_f . z``: the IRIDF table of the QLQG/LTR design (paper step 15, Fig. 10),
or the linear model of the LQG/LTR baseline (section 4.1). This module holds

* :func:`validate_table` and :class:`OddPiecewiseLinear`: the table's checks and the
  function ``phi`` with its segments and boundaries;
* :class:`Segment`: one affine piece ``z' = M_k z + H e + bias_k`` of the compensator,
  its exact flow (:class:`plant_fmu.flow.AffineFlow`), the cached per-step-size sample
  stacks of the cheap no-crossing test, and the exact location of the first exit from
  the segment (modal first-root search, or bracketing on the sample grid and
  safeguarded Newton for a (nearly) defective segment matrix);
* :class:`SteppingError`, raised when a step cannot be completed.

:class:`controller_fmu.model.Compensator` strings the segments together into a step.

Runtime module of the controller FMU: imports only the standard library, numpy and
the project's own model modules.
"""
from __future__ import annotations

import bisect
import math
from collections import OrderedDict

import numpy as np

from plant_fmu.flow import AffineFlow, ModalError

__all__ = ["validate_table", "OddPiecewiseLinear", "Segment", "SteppingError"]

_EPS = np.finfo(float).eps

#: Sample grid of a segment (see :meth:`Segment.grid`): first spacing ``_THETA0 / rho``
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
#: search, whose work is bounded by ``controller_fmu.model.MAX_SEARCH_NODES_PER_STEP``
#: (the grid alone grew as h: 5 s to build for h = 100 s, ~10 min for 1e4 s, without
#: end for h = 1e300 s).
_MAX_SAMPLES = 256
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
class Segment:
    """One affine piece of the compensator: ``z' = M_k z + H e + bias_k``, ``e = y - r``.

    The exact flow is a :class:`plant_fmu.flow.AffineFlow` with the input ``(e, 1)``.
    Per step size ``h``, :meth:`stack` keeps one matrix ``P`` such that ``P @ [z0, e, 1]``
    gives in one product the element input ``v = c_f . z`` and its rate ``v'`` on a
    sample grid of ``[0, h]`` (the cheap no-crossing test), the end state ``z(h)`` and
    the output ``u(h) = -G z(h)``.

    ``modal`` (default True) lets :meth:`exit` use the modal first-root search;
    False makes it bracket on the sample grid (the compensator's ``locator="grid"``).
    """

    def __init__(self, M, H, bias, c_f, G, lo, hi, *, modal=True):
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
        self._maps = None if modal else False              # modal signal maps, lazily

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
        signals of :class:`plant_fmu.modal_signal.SignalMap` (rigorous interval bounds, first
        root by branch-and-bound and safeguarded Newton); if the segment's matrix is
        (nearly) defective, falls back to bracketing on the sample grid.

        ``budget`` is a one-element list: the search intervals still allowed in this
        step, decremented by the intervals used (``plant_fmu.modal_signal.RootSearchError``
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

"""Modal signals of an exact affine flow, and the location of their first root (switching events).

NumPy and the standard library only: this module ships inside the FMUs' ``resources/``.

A scalar output g(t) = a . x(t) + d of the exact flow of x' = M x + G v (v held; see
:class:`plant_fmu.flow.AffineFlow`) is, in the modal coordinates of M, a sum of
exponentials. Written so, it has interval bounds that are rigorous up to rounding,
and its first zero in a step can be found without sampling: that is how the
friction plant's stick/slip events and the piecewise-affine compensator's segment
crossings are located, never rounded to the step grid.

Public API
----------
SignalMap(flow, a)
    The map (x0, v, d) -> ModalSignal of g for one flow and row a (built once);
    ``quick_bounds`` / ``quick_rows`` give coarser bounds over a whole step
    without building the signal, for a per-step "no event" test.
ModalSignal
    g(t) as modal terms, with ``bounds`` / ``taylor_bounds`` and ``first_root``:
    the FIRST time in (0, t_end] at which g reaches 0, located to ~1e-15
    relative in time by branch-and-bound plus safeguarded Newton, with a bounded
    amount of work (``max_nodes``, ``RootSearchError``).
"""
from __future__ import annotations

import cmath
import math
from operator import mul as _mul

import numpy as np

__all__ = ["SignalMap", "ModalSignal", "RootSearchError", "MAX_ROOT_NODES"]

_EPS = np.finfo(float).eps
_TWO_PI = 2.0 * math.pi

#: Default work bound of ``ModalSignal.first_root``: intervals its branch-and-bound may
#: examine. Ordinary searches need a few to a few hundred (the Taylor bounds keep the
#: count from growing with the signal's magnitude); the bound makes the worst case finite
#: (a signal drowned in its own rounding noise, e.g. from inputs of 1e10 and more).
MAX_ROOT_NODES = 5000


class RootSearchError(RuntimeError):
    """``ModalSignal.first_root`` gave up: its work bound was reached or the signal is not finite."""


class SignalMap:
    """Modal form of the scalar output g(t) = a . x(t) + d of an :class:`plant_fmu.flow.AffineFlow`.

    With M = V diag(lam) W and modal coordinates z = W x, each mode obeys
    z_k' = lam_k z_k + b_k (b = W G v), hence

        real lam_k:    z_k(t) = z_k(0) e^{lam t} + b_k (e^{lam t} - 1) / lam   (= b_k t if lam = 0)
        complex pair:  2 Re[ (z_k(0) + b_k / lam) e^{lam t} ] - 2 Re[b_k / lam]

    so g(t) = p0 + sum_k Re(c_k e^{lam_k t}) + sum_j q_j phi1(lam_j, t): a
    ``ModalSignal``. Zero or tiny real eigenvalues (integrators, B_m = 0) are exact
    through the phi1 terms. Built once per (flow, a); ``signal`` is pure Python
    and cheap enough for a per-step check.
    """

    def __init__(self, flow, a):
        a = np.asarray(a, dtype=float).reshape(-1)
        if a.size != flow.n or not np.all(np.isfinite(a)):
            raise ValueError(f"SignalMap: a must be a finite vector of length {flow.n}")
        lam, V, W = flow.modal()
        G = flow.G
        n, m = flow.n, flow.m
        # rows over z = (x0, v): g's modal coefficients are dot products with z
        real_lam, real_cx, real_q = [], [], []
        cplx_lam, cplx_c = [], []
        p_row = np.zeros(n + m)
        for k in range(n):
            lk = lam[k]
            alpha = complex(a @ V[:, k])
            if lk.imag == 0.0:
                w = np.real(W[k]) * alpha.real
                real_lam.append(float(lk.real))
                real_cx.append(tuple(float(x) for x in np.concatenate([w, np.zeros(m)])))
                real_q.append(tuple(float(x) for x in np.concatenate([np.zeros(n), w @ G])))
            elif lk.imag > 0.0:
                w = W[k]
                cv = 2.0 * alpha * (w @ G) / lk
                p_row[n:] -= np.real(cv)
                cplx_lam.append(complex(lk))
                cplx_c.append(tuple(complex(x) for x in np.concatenate([2.0 * alpha * w, cv])))
        self._real_lam = tuple(real_lam)
        self._real_cx = tuple(real_cx)
        self._real_q = tuple(real_q)
        self._cplx_lam = tuple(cplx_lam)
        self._cplx_c = tuple(cplx_c)
        self._p_row = tuple(float(x) for x in p_row)
        self._tfactors = {}
        self.n = n
        self.m = m

    def _factors(self, t):
        f = self._tfactors.get(t)
        if f is None:
            f = (tuple((math.exp(lk * t), _phi1(lk, t)) for lk in self._real_lam),
                 tuple(max(1.0, math.exp(lk.real * t)) for lk in self._cplx_lam))
            if len(self._tfactors) >= 8:
                self._tfactors.pop(next(iter(self._tfactors)))
            self._tfactors[t] = f
        return f

    def quick_rows(self, t):
        """The data of ``quick_bounds`` for step length t, for hand-unrolled hot paths.

        Returns
        -------
        p_row : tuple of floats
            g's constant part is d + p_row . z, with z = (x0, v).
        real : tuple of (E, P, c_row, q_row)
            Per real mode: E = e^{lam t}, P = phi1(lam, t); exp coefficient
            c = c_row . z, phi1 coefficient q = q_row . z.
        cplx : tuple of (A, c_row)
            Per complex pair: A = max(1, e^{Re(lam) t}); coefficient c = c_row . z (complex).

        The bounds are then lo = const + sum(min(c, cE) + min(0, qP)) - sum(|c| A)
        and hi = const + sum(max(c, cE) + max(0, qP)) + sum(|c| A).
        """
        fr, fc = self._factors(t)
        real = tuple((E, P, cx, qr) for (E, P), cx, qr in zip(fr, self._real_cx, self._real_q))
        cplx = tuple((A, cz) for A, cz in zip(fc, self._cplx_c))
        return self._p_row, real, cplx

    def quick_bounds(self, x0, v, d, t):
        """Cheap (lo, hi) bounds of g on [0, t], without building the signal.

        Valid but coarser than ``ModalSignal.bounds``: oscillatory modes count
        with their full amplitude. Meant as the per-step test "no event in this
        step" (lo > 0), falling back to ``signal(...).first_root`` otherwise.
        Factors depending on t are cached (a master steps with a constant h).

        Parameters
        ----------
        x0 : tuple of n floats
        v : tuple of m floats
        d : float
        t : float
        """
        fr, fc = self._factors(t)
        z = tuple(x0) + tuple(v)
        lo = d + sum(map(_mul, self._p_row, z))
        hi = lo
        for cx, qr, (E, P) in zip(self._real_cx, self._real_q, fr):
            c = sum(map(_mul, cx, z))
            q = sum(map(_mul, qr, z))
            if c * E < c:
                lo += c * E
                hi += c
            else:
                lo += c
                hi += c * E
            if q * P < 0.0:
                lo += q * P
            else:
                hi += q * P
        for cz, A in zip(self._cplx_c, fc):
            r = abs(sum(map(_mul, cz, z))) * A
            lo -= r
            hi += r
        return lo, hi

    def signal(self, x0, v=(), d=0.0):
        """ModalSignal of g(t) = a . x(t) + d for x(0) = x0 and the held input v.

        Parameters
        ----------
        x0 : sequence of n floats
        v : sequence of m floats
        d : float
        """
        z = tuple(x0) + tuple(v)
        p0 = d + sum(map(_mul, self._p_row, z))
        ex = []
        ph = []
        for lk, cx, qr in zip(self._real_lam, self._real_cx, self._real_q):
            c = sum(map(_mul, cx, z))
            q = sum(map(_mul, qr, z))
            if c != 0.0:
                ex.append((lk, c))
            if q != 0.0:
                ph.append((lk, q))
        for lk, cz in zip(self._cplx_lam, self._cplx_c):
            c = sum(map(_mul, cz, z))
            if c != 0j:
                ex.append((lk, c))
        return ModalSignal(p0, ex, ph)


def _phi1(lam, t):
    """(e^{lam t} - 1) / lam, = t for lam = 0, without cancellation."""
    x = lam * t
    if x == 0.0:
        return t
    return math.expm1(x) / lam


def _cos_range(p, q):
    """(min, max) of cos over [p, q], q >= p (the full range for a non-finite p or q)."""
    if not q - p < _TWO_PI:
        return -1.0, 1.0
    cp = math.cos(p)
    cq = math.cos(q)
    lo, hi = (cp, cq) if cp <= cq else (cq, cp)
    if _TWO_PI * math.ceil(p / _TWO_PI) <= q:
        hi = 1.0
    if _TWO_PI * math.ceil((p - math.pi) / _TWO_PI) + math.pi <= q:
        lo = -1.0
    return lo, hi


def _add_monotone(lo, hi, ya, yb):
    """(lo, hi) plus the range of a term monotone in t, with the values ya, yb at the ends."""
    if ya <= yb:
        return lo + ya, hi + yb
    return lo + yb, hi + ya


class ModalSignal:
    """g(t) = p0 + sum Re(c_k e^{lam_k t}) + sum q_j phi1(lam_j, t), t >= 0.

    ``ex`` holds (lam, c) pairs (lam real with real c, or complex, one per
    conjugate pair with the factor 2 included); ``ph`` holds (lam, q) with real
    lam, phi1(lam, t) = (e^{lam t} - 1)/lam. Used to locate switching events of
    piecewise-affine systems exactly.
    """

    __slots__ = ("p0", "ex", "ph", "_d1", "nodes")

    def __init__(self, p0, ex, ph):
        self.p0 = float(p0)
        self.ex = ex
        self.ph = ph
        self._d1 = None
        self.nodes = 0          # intervals examined by the last first_root

    def __call__(self, t):
        return self.value(t)

    def value(self, t):
        """g(t)."""
        g = self.p0
        for lk, c in self.ex:
            if isinstance(lk, complex):
                g += (c * cmath.exp(lk * t)).real
            else:
                g += c * math.exp(lk * t)
        for lk, q in self.ph:
            g += q * _phi1(lk, t)
        return g

    def scaled(self, k, offset=0.0):
        """The signal k * g(t) + offset."""
        return ModalSignal(k * self.p0 + offset, [(lk, k * c) for lk, c in self.ex],
                           [(lk, k * q) for lk, q in self.ph])

    def derivative(self):
        """The signal g'(t) (cached)."""
        if self._d1 is None:
            ex = [(lk, c * lk) for lk, c in self.ex if lk != 0]
            ex += [(lk, q) for lk, q in self.ph]
            self._d1 = ModalSignal(0.0, ex, [])
        return self._d1

    def bounds(self, a, b):
        """Rigorous (up to rounding) lower and upper bounds of g on [a, b], 0 <= a <= b."""
        lo = hi = self.p0
        for lk, c in self.ex:
            if isinstance(lk, complex):
                r = abs(c)
                sig = lk.real
                om = lk.imag
                ph = cmath.phase(c)
                if om < 0.0:        # cos(-x) = cos(x)
                    om = -om
                    ph = -ph
                clo, chi = _cos_range(om * a + ph, om * b + ph)
                ea = math.exp(sig * a)
                eb = math.exp(sig * b)
                emin, emax = (ea, eb) if ea <= eb else (eb, ea)
                lo += r * clo * (emax if clo < 0.0 else emin)
                hi += r * chi * (emin if chi < 0.0 else emax)
            else:
                lo, hi = _add_monotone(lo, hi, c * math.exp(lk * a), c * math.exp(lk * b))
        for lk, q in self.ph:        # monotone in t
            lo, hi = _add_monotone(lo, hi, q * _phi1(lk, a), q * _phi1(lk, b))
        return lo, hi

    def lower_bound(self, a, b):
        """Lower bound of g on [a, b]."""
        return self.bounds(a, b)[0]

    def taylor_bounds(self, a, b):
        """Bounds of g on [a, b] from its Taylor expansion at a, rigorous up to rounding.

        g(a + s) = g(a) + g'(a) s + g''(a) s^2 / 2 + g'''(xi) s^3 / 6 with xi in [a, b]
        (Lagrange remainder), g''' bounded by ``bounds``. Tight where ``bounds`` is
        loose: when the modal terms nearly cancel, i.e. g is small against the state
        and input it is made of (just after the start of a step from rest they cancel
        in every order below the relative degree). The term-wise modal bounds then
        need intervals of width ~ |g| / sum |c_k lam_k|, which shrinks as the state
        grows; the Taylor bounds need ~ (|g| / |g'''|)^(1/3).
        """
        d1 = self.derivative()
        d2 = d1.derivative()
        g0, g1, g2 = self.value(a), d1.value(a), d2.value(a)
        r_lo, r_hi = d2.derivative().bounds(a, b)
        w = b - a
        gw = g0 + w * (g1 + 0.5 * w * g2)
        lo, hi = (g0, gw) if g0 <= gw else (gw, g0)
        if (0.0 < -g1 < w * g2) if g2 > 0.0 else (0.0 < g1 < -w * g2):
            gv = g0 - 0.5 * g1 * g1 / g2                   # the quadratic's vertex, inside
            lo, hi = min(lo, gv), max(hi, gv)
        c = w * w * w / 6.0
        return lo + min(r_lo, 0.0) * c, hi + max(r_hi, 0.0) * c

    def _finite(self, order):
        """True if g and its first ``order`` derivatives have finite coefficients only.

        The k-th derivative has the coefficients c lam^k and q lam^(k-1); products by
        multiplication (which overflows to inf, where ** raises), without building them.
        """
        if not abs(self.p0) < math.inf:
            return False
        for terms, k in ((self.ex, order), (self.ph, order - 1)):
            for lk, c in terms:
                x = abs(c)
                m = abs(lk)
                for _ in range(k):
                    x *= m if m > 1.0 else 1.0
                if not x < math.inf:
                    return False
        return True

    def _time_scale(self):
        """1 / max |lam| over the modes of g (inf if g has none but integrators)."""
        m = 0.0
        for lk, _c in self.ex:
            m = max(m, abs(lk))
        for lk, _q in self.ph:
            m = max(m, abs(lk))
        return 1.0 / m if m > 0.0 else math.inf

    def _tight_lower(self, a, b):
        """Lower bound of g on [a, b]: the modal bound, else the Taylor bound if better."""
        lo = self.bounds(a, b)[0]
        if lo > 0.0:
            return lo
        return max(lo, self.taylor_bounds(a, b)[0])

    def first_root(self, t_end, start_order=None, *, rtol=4.0 * _EPS, max_nodes=MAX_ROOT_NODES):
        """First t in (0, t_end] where g reaches 0 (g(t) <= 0), or None.

        Parameters
        ----------
        t_end : float
            End of the search interval (> 0).
        start_order : None, 1 or 2
            None: g(0) is expected > 0; if g(0) <= 0 the answer is 0.0.
            k = 1 or 2: the caller asserts that g starts on the boundary
            (g(0) = 0 up to rounding) and moves away with its k-th derivative
            positive (a friction mode just decided at zero speed). The search then
            skips the initial window on which the k-th derivative is provably
            positive (at least 1e-9 times the smaller of t_end and the time scale
            1 / max |lam| of g), so the same event is not found twice.
        rtol : float
            Relative time resolution of the located root (relative to the root,
            not to t_end: a long search interval does not blur an early root).
        max_nodes : int
            Work bound: at most this many intervals are examined by the
            branch-and-bound (``self.nodes`` tells how many were).

        Returns
        -------
        float or None
            The first root located to about ``rtol * t_end``, as the right end
            of a bracket (so g(t) <= 0 there up to rounding), or None if g > 0 on
            (0, t_end].

        Raises
        ------
        RootSearchError
            If g(0) or the bounds of g are not finite (an overflowed signal), or
            if more than ``max_nodes`` intervals would be needed (a signal drowned
            in its rounding noise: huge states or inputs against a small offset).

        Notes
        -----
        Branch-and-bound, left to right: an interval is discarded when the lower
        bound of g on it is positive, or when g' has a constant sign there and g
        stays positive at its ends; an interval with g' < 0 and g(b) <= 0 holds
        exactly one root, refined by safeguarded Newton. Since every interval to
        the left of a root has been discarded, the root returned is the first one.
        Where the modal bounds (``bounds``) decide neither, the Taylor bounds
        (``taylor_bounds``) of g and g' are tried before the interval is split.
        The work is bounded: at most ``max_nodes`` intervals, about 31 window
        halvings (start_order) and 200 refinement iterations.
        """
        self.nodes = 0
        if not t_end > 0.0:
            return None
        g0 = self.value(0.0)
        if not (math.isfinite(g0) and self._finite(5)):
            raise RootSearchError(f"first_root: the signal overflows (g(0) = {g0!r}; a coefficient "
                                  "of g or of one of its first 5 derivatives is not finite)")
        a = 0.0
        # time resolution: relative to the root, not to t_end (a long search interval
        # must not blur an early root), floored on the signal's own time scale
        scale = self._time_scale()
        floor = 8.0 * _EPS * min(t_end, scale)
        if start_order is None:
            if g0 <= 0.0:
                return 0.0
        else:
            if start_order not in (1, 2):
                raise ValueError(f"first_root: start_order must be None, 1 or 2, got {start_order!r}")
            w_min = 1e-9 * min(t_end, scale)
            dk = self.derivative()
            if start_order == 2:
                dk = dk.derivative()
            w = t_end
            while w > w_min and not dk._tight_lower(0.0, w) > 0.0:
                w *= 0.5
            a = max(w, w_min)
            if a >= t_end:
                return None
            if self.value(a) <= 0.0:
                return a
        # whole-interval exclusion first: the common, cheap case
        g_lo = self.lower_bound(a, t_end)
        if g_lo > 0.0:
            return None
        if not math.isfinite(g_lo):
            raise RootSearchError(f"first_root: the bounds of the signal are not finite "
                                  f"(g(0) = {g0!r}, lower bound {g_lo!r})")
        d1 = self.derivative()
        stack = [(a, t_end)]
        nodes = 0
        while stack:
            lo, hi = stack.pop()
            nodes += 1
            self.nodes = nodes
            if nodes > max_nodes:
                raise RootSearchError(f"first_root: undecided after {max_nodes} intervals of "
                                      f"(0, {t_end!r}] (g(0) = {g0!r}; rounding noise of a "
                                      "signal far smaller than its modal terms)")
            if self.lower_bound(lo, hi) > 0.0:
                continue
            g_hi = self.value(hi)
            dlo, dhi = d1.bounds(lo, hi)
            if not (dlo > 0.0 or dhi < 0.0):
                # modal bounds inconclusive: the Taylor bounds of g, then of g'
                if self.taylor_bounds(lo, hi)[0] > 0.0:
                    continue
                tlo, thi = d1.taylor_bounds(lo, hi)
                dlo, dhi = max(dlo, tlo), min(dhi, thi)
            if dlo > 0.0:            # increasing from g(lo) > 0: no root
                continue
            if dhi < 0.0:            # decreasing: one root iff g(hi) <= 0
                if g_hi > 0.0:
                    continue
                return self._refine(d1, lo, hi, g_hi, rtol)
            if hi - lo <= max(8.0 * _EPS * hi, floor):
                if g_hi <= 0.0:
                    return hi
                continue             # grazing below resolution: no crossing
            mid = 0.5 * (lo + hi)
            stack.append((mid, hi))
            stack.append((lo, mid))
        return None

    def _refine(self, d1, lo, hi, g_hi, rtol):
        """Root of a decreasing g with g(lo) > 0 >= g(hi): Newton safeguarded by bisection."""
        g_lo = self.value(lo)
        t = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        for _ in range(200):
            if not lo < t < hi:
                t = 0.5 * (lo + hi)
            gt = self.value(t)
            if gt > 0.0:
                lo = t
            else:
                hi = t
            tol = rtol * hi
            if hi - lo <= tol:
                break
            dt = d1.value(t)
            tn = t - gt / dt if dt < 0.0 else 0.5 * (lo + hi)
            if abs(tn - t) < 0.5 * tol:
                # Newton has converged from one side: close the bracket with one probe
                tn = t + tol if gt > 0.0 else t - tol
            t = tn
        return hi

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
   and first-root search of :class:`plant_fmu.modal_signal.ModalSignal` (or, for a (nearly)
   defective segment matrix, bracketing on the grid and safeguarded Newton); the state
   is propagated exactly to the crossing and the step continues in the neighbouring
   segment. Crossings are located, never rounded to the step.

The work of a step is bounded for every finite input (``MAX_CROSSINGS_PER_STEP``,
``MAX_SEARCH_NODES_PER_STEP``); a step that would exceed a bound, or whose state would
overflow, raises :class:`SteppingError` and changes nothing.

This module holds the compensator's equations and the step that strings segments
together (:class:`Compensator`), and the reading of ``design.json``
(:func:`design_parts`, :func:`compensator_from_design`). The nonlinearity and the
exact flow of one segment with its exit location (``Segment``) are in
:mod:`controller_fmu.piecewise`; its public names ``validate_table``,
``OddPiecewiseLinear`` and ``SteppingError`` are re-exported here.

Runtime module of the controller FMU: imports only the standard library, numpy and
the project's own model modules.
"""
from __future__ import annotations

import bisect
import math
import operator

import numpy as np

from controller_fmu.piecewise import OddPiecewiseLinear, Segment, SteppingError, validate_table
from plant_fmu.modal_signal import RootSearchError
from plant_fmu.model import check_range, servo_matrices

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
    "finite_vector",
    "servo_compensator",
    "compensator_from_design",
    "integral_matrices",
    "INTEGRAL_STATES",
    "friction_scale",
]

_EPS = np.finfo(float).eps
#: Inputs this large may overflow a step's product (an error the step then raises): numpy's
#: overflow warning is silenced for them only (np.errstate on every step costs 7 us).
_HUGE = 1e150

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


# --------------------------------------------------------------------------- compensator
def _context(zl, r, y, h):
    """The inputs of a step, for error messages (the host logs them)."""
    return f"r = {r!r}, y = {y!r}, h = {h!r}, z = {zl!r}"


def finite_vector(name, value, n, size_of=""):
    """``value`` as a finite float vector of ``n`` entries; ValueError naming it otherwise
    (``size_of``, e.g. ``" (the size of M)"``, says in the message where n comes from)."""
    try:
        a = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if a.size != n:
        raise ValueError(f"{name} must have {n} entries{size_of}, got {a.size}: {a.tolist()!r}")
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
        of :class:`plant_fmu.modal_signal.ModalSignal`, falling back to ``"grid"`` for a segment
        whose matrix is (nearly) defective; ``"grid"`` brackets on the sample grid and
        refines by safeguarded Newton on the exact solution.

    Notes
    -----
    :meth:`step` is a pure function of its arguments (the object holds data, caches
    and a segment hint only), so a caller can validate, step, and then commit.
    """

    def __init__(self, A0, B, C, c_f, e_f, G, H, phi, *, locator="modal", prefilter=None):
        if locator not in ("modal", "grid"):
            raise ValueError(f"locator must be 'modal' or 'grid', got {locator!r}")
        self.locator = locator
        A0 = np.array(A0, dtype=float)
        if A0.ndim != 2 or A0.shape[0] != A0.shape[1] or not np.all(np.isfinite(A0)):
            raise ValueError(f"A0 must be a finite square matrix, got shape {A0.shape}")
        n = A0.shape[0]
        self.n_model = n
        self.A0 = A0
        self.B = finite_vector("B", B, n)
        self.C = finite_vector("C", C, n)
        self.c_f = finite_vector("c_f", c_f, n)
        self.e_f = finite_vector("e_f", e_f, n)
        if not isinstance(phi, OddPiecewiseLinear):
            raise ValueError(f"phi must be an OddPiecewiseLinear, got {type(phi).__name__}")
        if prefilter is not None:
            prefilter = float(prefilter)
            if not (math.isfinite(prefilter) and prefilter > 0.0):
                raise ValueError(f"prefilter must be a finite pole > 0 [rad/s], got {prefilter!r}")
        self.prefilter = prefilter
        # The integral compensator (prefilter given) carries two more states than its model:
        # the integral x_e of the prefiltered error and the prefilter's state r_f (INTEGRAL_STATES).
        self.n = n + (2 if prefilter is not None else 0)
        pad = np.zeros(self.n - n)
        self.c_el = np.concatenate([self.c_f, pad])       # the element's input row, on the state
        self.e_el = np.concatenate([self.e_f, pad])       # ... and its output column
        self.phi_base = phi
        self.friction_scale = 1.0
        self.last_crossings = 0
        self.last_search_nodes = 0
        self.G = self.H = None
        self._set_phi(phi)
        self.set_gains(G, H)

    def _set_phi(self, phi):
        self.phi = phi
        self._bounds = phi.boundaries.tolist()
        self._c_el = self.c_el.tolist()

    # ---------------------------------------------------------------- gains
    def set_gains(self, G=None, H=None):
        """Set the control gain ``G`` and/or the filter gain ``H``; the flows are rebuilt.

        Raises
        ------
        ValueError
            If a gain has the wrong size or a non-finite entry (nothing changes then).
        """
        n = self.n_model
        G = self.G if G is None else finite_vector("G", G, n)
        H = self.H if H is None else finite_vector("H", H, n)
        self.G, self.H = G, H
        # Eq. (37) with u = -G z inside: the compensator's own closed-loop matrix
        M = self.A0 - np.outer(self.B, G) - np.outer(H, self.C)
        if self.prefilter is None:
            self.M, self.h_in, self.g_out = M, H, G
        else:
            # the model's measurement is x_e = int (y - r_f) dt (its C picks that state), so
            # H enters through x_e; x_e' = e - q with e = y - r and q = r_f - r (q' = -p q)
            W = np.zeros((self.n, self.n))
            W[:n, :n] = M
            W[:n, n] = H
            W[n, n + 1] = -1.0
            W[n + 1, n + 1] = -self.prefilter
            self.M = W
            self.h_in = np.zeros(self.n)
            self.h_in[n] = 1.0
            self.g_out = np.concatenate([G, [0.0, 0.0]])
        self._segments = [None] * self.phi.n_segments
        self._hint = self.phi.segment(0.0)

    def set_friction_scale(self, scale):
        """Scale the friction model: ``phi`` becomes ``scale * phi_base`` (``T_c_model / T_c``).

        The breakpoints stay; slopes and intercepts are scaled (``scale = 0``: no friction
        model). Raises ValueError for a scale that is not finite and >= 0 (nothing changes).
        """
        k = float(scale)
        if not (math.isfinite(k) and k >= 0.0):
            raise ValueError(f"the friction-model scale must be finite and >= 0, got {scale!r}")
        base = self.phi_base
        with np.errstate(over="ignore"):    # an overflow is refused just below, by its value
            phi = (OddPiecewiseLinear.linear(0.0) if k == 0.0 else
                   OddPiecewiseLinear(base.boundaries, k * base.slopes, k * base.intercepts))
        if not (np.all(np.isfinite(phi.slopes)) and np.all(np.isfinite(phi.intercepts))):
            raise ValueError(f"the friction-model scale {scale!r} overflows the friction model")
        self.friction_scale = k
        self._set_phi(phi)
        self._segments = [None] * phi.n_segments
        self._hint = phi.segment(0.0)

    def _segment(self, k):
        seg = self._segments[k]
        if seg is None:
            a, c = self.phi.slopes[k], self.phi.intercepts[k]
            lo, hi = self.phi.bounds(k)
            # -e_f phi(v) = -a e_f (c_f . z) - c e_f on segment k
            seg = Segment(self.M - a * np.outer(self.e_el, self.c_el), self.h_in, -c * self.e_el,
                          self.c_el, self.g_out, lo, hi, modal=(self.locator == "modal"))
            self._segments[k] = seg
        return seg

    # ---------------------------------------------------------------- equations
    def output(self, z):
        """Control law, Eq. (38): ``u = -G z`` (of the model's states)."""
        return -float(self.g_out @ z)

    def derivative(self, z, r, y):
        """Right-hand side of Eq. (37) with ``u = -G z``: ``z'`` (the integral states in q form)."""
        z = np.asarray(z, dtype=float)
        return (self.M @ z - self.e_el * self.phi(float(self.c_el @ z))
                + self.h_in * (float(y) - float(r)))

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
        if self.prefilter is not None:                     # the prefilter's state relative to r
            zl[-1] -= r
            if not math.isfinite(zl[-1]):
                raise SteppingError(f"the prefilter state r_f - r overflows ({_context(z.tolist(), r, y, h)})")
            z = np.array(zl)
        self.last_crossings = self.last_search_nodes = 0
        X = np.array(zl + [e, 1.0])
        n = self.n
        k = self._hint
        seg = self._segments[k] or self._segment(k)
        s, P, _, untested = seg.stack(h)
        if abs(e) < _HUGE and max(map(abs, zl)) < _HUGE:
            out = P @ X                                    # test rows, z(h), u(h)
        else:                                              # may overflow: said below, not warned
            with np.errstate(over="ignore", invalid="ignore"):
                out = P @ X
        lst = out.tolist()
        if not math.isfinite(sum(lst)):
            raise SteppingError(f"the compensator state overflows in this step ({_context(zl, r, y, h)})")
        m2 = 2 * len(s)
        # no crossing if v(s_j) +- ds_j v'(s_j) are all inside (lo, hi) (always in the
        # single segment of a linear phi: m2 = 0, not untested)
        if m2:
            if max(lst[:m2]) < seg.hi and min(lst[:m2]) > seg.lo:
                return self._absolute(out[m2:m2 + n], r), lst[m2 + n]
        elif not untested:
            return self._absolute(out[m2:m2 + n], r), lst[m2 + n]
        v0 = sum(map(operator.mul, self._c_el, zl))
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
        return self._absolute(z_next, r), u_next

    def _absolute(self, z, r):
        """The state as stored: the prefilter's ``q = r_f - r`` back to ``r_f``."""
        if self.prefilter is not None:
            z[-1] += r
            if not math.isfinite(z[-1]):
                raise SteppingError(f"the prefilter state r_f overflows (r = {r!r})")
        return z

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
        ``plant_fmu.modal_signal.RootSearchError``) is raised.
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


# --------------------------------------------------------------------------- integral action
#: The integral compensator's states beyond its model's: the integral of the prefiltered
#: tracking error and the command prefilter's state (FMU variables z[n+1], z[n+2]).
INTEGRAL_STATES = (("x_e", "rad.s", "the integral of the prefiltered tracking error, int (y - r_f) dt: "
                                    "the integral design's measured output"),
                   ("r_f", "rad", "the prefiltered command r_f, r_f' = p (r - r_f)"))


def integral_matrices(A0, B, C, c_f, e_f):
    """The design plant with an integrator of its measured output: integral action.

    ``x_a = [x, x_e]`` with ``x_e' = C x``; the augmented plant's measured output is
    ``x_e`` (``C_a = [0, ..., 0, 1]``), its input and elements those of the plant::

        A_a = [[A0, 0], [C, 0]],  B_a = [B; 0],  C_a = [0, 1],  c_a = [c_f, 0],  e_a = [e_f, 0]

    The compensator designed for it (Eq. (37)-(38) on ``x_a``) is driven by the integral
    of the tracking error, so at rest the error itself is zero: the integrator sits on
    the error side of the friction model, which holds no false equilibrium there (on the
    input side, the compensator's relay-like friction model balances the integrator off
    target: measured -20 % at a 0.5 deg step of the paper's servo).
    """
    A0 = np.asarray(A0, dtype=float)
    n = A0.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = A0
    A[n, :n] = np.asarray(C, dtype=float).reshape(-1)
    Ba = np.concatenate([np.asarray(B, dtype=float).reshape(-1), [0.0]]).reshape(n + 1, 1)
    Ca = np.zeros((1, n + 1))
    Ca[0, n] = 1.0
    return (A, Ba, Ca, np.concatenate([np.asarray(c_f, dtype=float).reshape(-1), [0.0]]),
            np.concatenate([np.asarray(e_f, dtype=float).reshape(-1), [0.0]]))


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
    integral = _integral_part(design)
    A0, B, C, c_f, e_f = servo_matrices(**plant)
    if integral is not None:
        A0, B, C, c_f, e_f = integral_matrices(A0, B, C, c_f, e_f)
    n = A0.shape[0]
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
    H = finite_vector("filter_gain", _key(design, "filter_gain"), n).tolist()
    if kind == "qlqg":
        G = finite_vector("qlqg_ltr.control_gain", _key(design, "qlqg_ltr.control_gain"), n).tolist()
        table = _key(design, "qlqg_ltr.nonlinearity")
        try:
            phi = OddPiecewiseLinear.from_table(_key(table, "x"), _key(table, "f"))
        except ValueError as exc:
            raise ValueError(f"design.json qlqg_ltr.nonlinearity: {exc}") from None
    else:
        G = finite_vector("lqg_ltr.control_gain", _key(design, "lqg_ltr.control_gain"), n).tolist()
        try:
            phi = OddPiecewiseLinear.linear(_key(design, "lqg_ltr.linear_gain"))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"design.json lqg_ltr.linear_gain: {exc}") from None
    T_c = design.get("plant", {}).get("T_c")
    T_c = float(T_c) if isinstance(T_c, (int, float)) and not isinstance(T_c, bool) and math.isfinite(T_c) \
        and T_c >= 0 else None
    T_c_model = design.get("T_c_model", T_c)
    return {"plant": plant, "G": G, "H": H, "phi": phi,
            "prefilter": None if integral is None else integral["prefilter_rad_s"],
            "T_c": T_c, "T_c_model": T_c_model}


def _integral_part(design):
    """``design.json`` ``integral`` (``None``: no integral action), checked."""
    part = design.get("integral")
    if part is None:
        return None
    if not isinstance(part, dict):
        raise ValueError(f"design.json integral must be an object or null, got {part!r}")
    for key in ("zero_rad_s", "prefilter_rad_s"):
        v = part.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"design.json integral.{key} must be a finite number > 0, got {v!r}")
    return part


def servo_compensator(plant, G, H, phi, prefilter=None, **options):
    """The compensator of Eq. (37)-(38) for the servo with the given model parameters.

    Parameters
    ----------
    plant : mapping
        ``J_m, B_m, N_G, K_G, J_L`` (finite; > 0 except ``B_m >= 0``; inside
        :data:`plant_fmu.model.SERVO_RANGES`). The internal
        model matrices come from :func:`plant_fmu.model.servo_matrices`.
    G, H : array_like, (4,), or (5,) with ``prefilter``
    phi : OddPiecewiseLinear
    prefilter : float, optional
        The integral design's command-prefilter pole [rad/s]; given, the model is the
        servo with an integrator of its output (:func:`integral_matrices`) and the
        compensator carries the two :data:`INTEGRAL_STATES`.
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
        check_range(name, values[name], "plant parameter")
    A0, B, C, c_f, e_f = servo_matrices(**values)
    if prefilter is not None:
        A0, B, C, c_f, e_f = integral_matrices(A0, B, C, c_f, e_f)
    return Compensator(A0, B, C, c_f, e_f, G, H, phi, prefilter=prefilter, **options)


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
    comp = servo_compensator(params, parts["G"], parts["H"], parts["phi"], prefilter=parts["prefilter"],
                             **options)
    scale = friction_scale(parts["T_c"], parts["T_c_model"])
    if scale != 1.0:
        comp.set_friction_scale(scale)
    return comp


def friction_scale(T_c, T_c_model):
    """``T_c_model / T_c``: how far the compensator's friction model is scaled (1 if equal).

    Raises ValueError for a ``T_c_model`` that is not a finite number >= 0, or a
    ``T_c_model > 0`` with ``T_c = 0`` (a design without friction has no table to scale).
    """
    if T_c_model is None or T_c is None:
        return 1.0
    if isinstance(T_c_model, bool) or not isinstance(T_c_model, (int, float)) \
            or not (math.isfinite(T_c_model) and T_c_model >= 0):
        raise ValueError(f"T_c_model must be a finite number >= 0 [N.m], got {T_c_model!r}")
    if T_c == 0.0:
        if T_c_model != 0.0:
            raise ValueError(f"T_c_model = {T_c_model!r} N.m: the design has T_c = 0, so its friction "
                             "model has no level to scale; T_c_model must be 0")
        return 1.0
    return float(T_c_model) / float(T_c)

"""Stability of the discrete coupled servo loop at a communication step h.

A fixed-step master holds each FMU's inputs over a step, so the loop the master
actually runs is a *sampled* loop, and a step size that is fine for each FMU
alone can make the coupled loop unstable ("overshoot 768 %" at h = 0.5 s). This
module predicts that before a run, from the design the controller FMU carries
(``resources/design.json``), linearized. Both friction elements are replaced
by a gain: the plant's Coulomb friction (Eq. 36) by ``s_p`` and the
compensator's nonlinearity phi (Eq. 37-38) by ``s_c``::

    x' = (A0 - s_p e_f c_f) x + B u,                     y = C x
    z' = (A0 - B G - H C - s_c e_f c_f) z + H (y - r),   u = -G z

Which ``(s_c, s_p)`` the loop really meets (:meth:`LinearLoop.linearizations`):

sliding
    While the load slides the plant's friction torque ``T_c sgn(x2)`` is
    constant: ``s_p = 0``. The compensator's slope is that of the segment of phi
    its estimated speed ``v = c_f z`` is in; the observer tracks the load, so
    ``v`` follows the sliding speed, which takes every value: every segment's
    slope is met with ``s_p = 0``. (The old cross pairs, ``s_p`` a slope of the
    compensator's table, are no slopes of the plant's friction and are gone.)
operating points
    The design's statistical linearization (``design.json``
    ``qlqg_ltr.operating_points[].describing_gain``): at command intensity R the
    plant's friction acts as its describing gain ``N_p(R)``, the compensator as
    its own describing gain ``N_c(R)`` (QLQG/LTR) or its linear gain (LQG/LTR).
stuck
    Not a slope: the load holds. It needs no pair of its own, see below.

Which of them decide whether the loop stays bounded: the plant's friction
torque is bounded in every mode (``|tau_f| <= T_c``, stuck or sliding), and
phi differs from its *outer* (unbounded) segments' affine piece by a bounded
amount (phi is continuous and equals that piece beyond the table). So the
nonlinear loop is the linear loop of ``(s_c = the outer slope, s_p = 0)``
driven by bounded inputs: if that loop is stable the state stays bounded, if
it is unstable a large enough signal grows without bound. For the LQG/LTR
compensator (one segment: its linear gain) that is "sliding" itself; for the
QLQG/LTR compensator the estimate beyond the table (slope 0). Such a loop is
*unstable*, at every step size (:attr:`StepCheck.continuous_unstable`; e.g.
an LQG/LTR linear gain of 1 N.m.s/rad on a load of J_L = 2e-3 kg.m^2: "largest
real part +14.1 1/s while the load slides"). A bounded segment (the steep middle of the IRIDF table) whose
continuous loop is unstable is a regime the loop leaves (its speed grows out
of the segment) and cannot diverge in; an unstable operating point is one the
random-input loop does not stay at. Those are reported
(:meth:`LinearLoop.locally_unstable`), not judged at h. The step-size
verdict is the worst case over :meth:`LinearLoop.pairs`: the outer sliding
pair always, and every other reachable pair whose continuous loop is stable.

Both FMUs integrate exactly with their input held over ``[t_k, t_k + h]``, so
each is its zero-order-hold discretization ``(Phi, Gamma)`` (matrix exponential
of the augmented matrix), and the master's coupling gives the loop matrix:

``jacobi``
    ``x+ = Phi_p x - Gamma_p G z``, ``z+ = Phi_c z + Gamma_c C x``
``gauss-seidel``, plant first (the servo's order)
    ``x+ = Phi_p x - Gamma_p G z``, ``z+ = Phi_c z + Gamma_c C x+``
``gauss-seidel``, controller first
    ``z+ = Phi_c z + Gamma_c C x``, ``x+ = Phi_p x - Gamma_p G z+``

The loop is stable at h when the spectral radius of that matrix is below 1;
:func:`largest_stable_step` finds the stability limit (the largest h below
which every step is stable) by a grid and bisection. The radius need not grow
with h: a step beyond the limit can be stable again, a window beyond the
limit that :meth:`StepCheck.message` names as such, never as a margin. A
stable h within a factor :data:`MARGIN` of the limit is reported as badly
under-resolved: the sampled loop has lost most of its damping there. NumPy
only (the co-simulation process keeps SciPy out, see
:func:`qlqg.cosim.master.write_csv`).
"""
from __future__ import annotations

import json
import math
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .metrics import diverged  # noqa: F401  (named here too: the step check's other half)

__all__ = ["LinearLoop", "Linearization", "StepCheck", "loop_from_design", "loop_from_fmu", "loop_from_system",
           "check_step", "largest_stable_step", "format_radius", "rounding_side", "diverged", "MARGIN"]

#: A stable h closer than this factor to the stability limit is "badly under-resolved".
MARGIN = 2.0

#: Kinds of the compensator FMUs by their model name.
#: The firmware FMUs (``qlqg.artefacts.sampled``) too: at h = k TS their k exact segment maps with the
#: input held are the compensator's exact flow over h, the same linearized loop.
_KINDS = {"Controller": "qlqg", "ControllerLQG": "lqg", "ControllerSampled": "qlqg", "ControllerLQGSampled": "lqg"}
_LABELS = {"qlqg": "QLQG/LTR", "lqg": "LQG/LTR"}


def format_radius(rho, digits=3):
    """A spectral radius as text that reads on its side of 1.

    ``digits`` significant digits (``"0.982"``, ``"1.02"``) unless they would read
    as 1 (0.9999906 and 1.0043 both print as ``"1"`` with ``.3g``): then its
    distance to 1, ``"1 - 9.4e-06"`` or ``"1 + 0.0043"``.
    """
    rho = float(rho)
    if not math.isfinite(rho):
        return f"{rho}"
    short = f"{rho:.{digits}g}"
    if float(short) != 1.0 and (float(short) < 1.0) == (rho < 1.0):
        return short
    d = rho - 1.0
    return "1" if d == 0.0 else f"1 {'+' if d > 0 else '-'} {abs(d):.2g}"


def rounding_side(value, ref, rounding):
    """The side of ``ref`` that ``value`` lies on, as far as rounding can tell: -1 below, +1 above,
    0 within ``rounding`` of it, or when the rounding is unknown (None, or not finite).

    A spectral radius against 1, a largest real part against 0: a value within its rounding of the
    boundary is on neither side (an undamped mode is marginal, not stable).
    """
    if rounding is None or not math.isfinite(rounding) or abs(value - ref) <= rounding:
        return 0
    return -1 if value < ref else 1


@dataclass(frozen=True)
class Linearization:
    """One regime of the loop the nonlinear servo really meets, linearized (see the module docstring).

    Attributes
    ----------
    s_c, s_p : float
        The compensator's and the plant's friction slopes [N.m.s/rad].
    regime : str
        ``"sliding"`` (``s_p = 0``, ``s_c`` a segment's slope) or ``"operating point"``.
    outer : bool
        Sliding with the compensator on an unbounded segment of phi: the pair that
        decides whether the loop stays bounded.
    alpha : float
        The largest real part of the continuous loop's eigenvalues [1/s].
    R : float or None
        The operating point's command intensity.
    bounds : (float, float) or None
        The range ``(lo, hi)`` of ``|v|``, the estimated speed [rad/s], on the segment (``hi``
        infinite on the outer one); None for a phi of one segment (LQG/LTR).
    """

    s_c: float
    s_p: float
    regime: str
    outer: bool
    alpha: float
    R: float | None = None
    bounds: tuple | None = None
    #: How far rounding can move ``alpha`` (:func:`plant_fmu.conditioning.abscissa_rounding`).
    rounding: float = 0.0

    @property
    def stable(self):
        """Not unstable: ``alpha`` below its rounding (a marginal regime, an undamped gear mode at
        -7e-14 1/s, is not called unstable)."""
        return self.alpha <= self.rounding

    def where(self):
        """Where the loop is in this regime, in words (for messages and the report)."""
        if self.regime == "operating point":
            return f"at the operating point R = {self.R:g} (the describing gains of the design)"
        if self.outer and self.bounds is None:
            return "while the load slides"
        if self.outer:
            return f"while the load slides with the estimated speed beyond the table (|v| > {self.bounds[0]:.3g} rad/s)"
        lo, hi = self.bounds
        span = f"|v| < {hi:.3g} rad/s" if lo == 0.0 else f"{lo:.3g} < |v| < {hi:.3g} rad/s"
        return f"while the load slides with the estimated speed in the table's segment {span}"


@dataclass(frozen=True)
class LinearLoop:
    """The servo loop's linear parts and the compensator's slopes.

    Attributes
    ----------
    A0, B, C : ndarray
        The plant's linear part (Eq. 36): (4, 4), (4, 1), (1, 4).
    c_f, e_f : ndarray
        Friction input row (1, 4) and output column (4, 1).
    G, H : ndarray
        Control gain (1, 4) and filter gain (4, 1).
    kind : str
        ``"qlqg"`` or ``"lqg"``.
    slopes : tuple of float
        The distinct slopes of the compensator's function phi.
    M_c, H_c, G_c, c_c, e_c : ndarray, optional
        The compensator in the general form of :class:`controller_fmu.model.Compensator`:
        ``z' = (M_c - s_c e_c c_c) z + H_c (y - r)``, ``u = -G_c z`` (an integral design's
        seven states); default the form above, from ``A0, B, C, G, H``.
    segments : tuple of (float, float, float), optional
        phi's segments as ``(slope, lo, hi)`` of ``v = c_c z`` (``lo``, ``hi`` may be
        infinite); default: every slope on an unbounded segment (the cautious reading).
    operating_points : tuple of (float, float, float), optional
        ``(R, N_c, N_p)``: the design's describing gains of compensator and plant.
    """

    A0: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c_f: np.ndarray
    e_f: np.ndarray
    G: np.ndarray
    H: np.ndarray
    kind: str
    slopes: tuple
    M_c: np.ndarray | None = None
    H_c: np.ndarray | None = None
    G_c: np.ndarray | None = None
    c_c: np.ndarray | None = None
    e_c: np.ndarray | None = None
    segments: tuple | None = None
    operating_points: tuple = ()

    def __post_init__(self):
        defaults = {"M_c": lambda: self.A0 - self.B @ self.G - self.H @ self.C, "H_c": lambda: self.H,
                    "G_c": lambda: self.G, "c_c": lambda: self.c_f, "e_c": lambda: self.e_f,
                    "segments": lambda: tuple((float(s), -math.inf, math.inf) for s in self.slopes)}
        for name, make in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, make())

    @property
    def label(self):
        return _LABELS.get(self.kind, self.kind)

    def alpha(self, s_c, s_p):
        """The largest real part of the continuous loop's eigenvalues at ``(s_c, s_p)`` [1/s]."""
        return self.alpha_rounding(s_c, s_p)[0]

    def alpha_rounding(self, s_c, s_p):
        """``(alpha, rounding)`` of the continuous loop at ``(s_c, s_p)`` (:mod:`plant_fmu.conditioning`)."""
        from plant_fmu.conditioning import abscissa_rounding

        alpha, _, rounding = abscissa_rounding(self.continuous(s_c, s_p))
        return alpha, rounding

    def linearizations(self):
        """Every regime the loop meets (:class:`Linearization`): sliding on each segment of phi
        (segments of one slope are one linear loop: outer if any of them is unbounded), and each
        operating point of the design."""
        out = []
        for s in sorted({float(seg[0]) for seg in self.segments}):
            segs = [seg for seg in self.segments if float(seg[0]) == s]
            outer = any(math.isinf(lo) or math.isinf(hi) for _, lo, hi in segs)
            a, rnd = self.alpha_rounding(s, 0.0)
            out.append(Linearization(s, 0.0, "sliding", outer, a, bounds=_speed_range(segs, outer), rounding=rnd))
        for R, n_c, n_p in self.operating_points:
            a, rnd = self.alpha_rounding(n_c, n_p)
            out.append(Linearization(float(n_c), float(n_p), "operating point", False, a, R=float(R),
                                     rounding=rnd))
        return out

    def divergent(self):
        """The outer sliding regime if its continuous loop is unstable (the loop then grows without
        bound from a large enough signal, at every step size), else None."""
        bad = [lin for lin in self.linearizations() if lin.outer and not lin.stable]
        return max(bad, key=lambda lin: lin.alpha) if bad else None

    def locally_unstable(self):
        """The bounded regimes whose continuous loop is unstable: the loop leaves them (see the
        module docstring); reported, not judged at a step size."""
        return [lin for lin in self.linearizations() if not lin.outer and not lin.stable]

    def pairs(self):
        """The ``(s_c, s_p)`` a step size is judged on: the outer sliding regime (stable or not)
        and every other regime whose continuous loop is stable."""
        out = []
        for lin in self.linearizations():
            if (lin.outer or lin.stable) and (lin.s_c, lin.s_p) not in out:
                out.append((lin.s_c, lin.s_p))
        return out

    def _parts(self, s_c, s_p):
        Ap = self.A0 - s_p * self.e_f @ self.c_f
        M = self.M_c - s_c * self.e_c @ self.c_c
        return Ap, M

    def continuous(self, s_c, s_p):
        """The continuous closed loop's matrix (states ``x, z``)."""
        Ap, M = self._parts(s_c, s_p)
        return np.block([[Ap, -self.B @ self.G_c], [self.H_c @ self.C, M]])

    def plant_map(self, h, s_p):
        """The plant's zero-order-hold map ``(Phi_p, Gamma_p)`` over ``h`` with friction slope ``s_p``."""
        return _zoh(self.A0 - s_p * self.e_f @ self.c_f, self.B, h)

    def compensator_map(self, h, s_c):
        """The compensator's zero-order-hold map ``(Phi_c, Gamma_c)`` of ``y - r`` over ``h`` with slope ``s_c``."""
        return _zoh(self.M_c - s_c * self.e_c @ self.c_c, self.H_c, h)

    def discrete(self, h, s_c, s_p, algorithm="jacobi", plant_first=True):
        """The loop matrix of the master's coupling at step ``h`` (see the module docstring)."""
        Ap, M = self._parts(s_c, s_p)
        Pp, Gp = _zoh(Ap, self.B, h)
        Pc, Gc = _zoh(M, self.H_c, h)
        n, m = len(Ap), len(M)
        Jx = np.hstack([Pp, -Gp @ self.G_c])               # x+ from (x, z)
        Jz = np.hstack([Gc @ self.C, Pc])                  # z+ from (x, z)
        if algorithm == "jacobi":
            return np.vstack([Jx, Jz])
        if algorithm != "gauss-seidel":
            raise ValueError(f"algorithm must be jacobi or gauss-seidel, got {algorithm!r}")
        if plant_first:   # z+ = Pc z + Gc C x+
            return np.vstack([Jx, np.hstack([np.zeros((m, n)), Pc]) + Gc @ self.C @ Jx])
        return np.vstack([np.hstack([Pp, np.zeros((n, m))]) - Gp @ self.G_c @ Jz, Jz])

    def spectral_radius(self, h, s_c, s_p, algorithm="jacobi", plant_first=True):
        return float(max(abs(np.linalg.eigvals(self.discrete(h, s_c, s_p, algorithm, plant_first)))))

    def radius_rounding(self, h, s_c, s_p, algorithm="jacobi", plant_first=True):
        """``(rho, rounding)``: the sampled loop's spectral radius and how far rounding can move it
        (:func:`plant_fmu.conditioning.radius_rounding` at the entries' :func:`~plant_fmu.conditioning.entry_level`)."""
        from plant_fmu.conditioning import entry_level, radius_rounding

        M = self.discrete(h, s_c, s_p, algorithm, plant_first)
        return float(max(abs(np.linalg.eigvals(M)))), float(radius_rounding(M, entry_level(M)))

    def unstable_at(self, h, s_c, s_p, algorithm="jacobi", plant_first=True):
        """The sampled loop's radius lies above 1 beyond its rounding (within it: marginal, not unstable)."""
        rho, rnd = self.radius_rounding(h, s_c, s_p, algorithm, plant_first)
        return rho > 1.0 + rnd


def _speed_range(segs, outer):
    """The range ``(lo, hi)`` of ``|v|`` on a slope's segments (phi is odd: they come in mirrored
    pairs), ``hi`` infinite for the outer ones; ``None`` for a phi of one unbounded segment."""
    finite = [abs(b) for _, lo, hi in segs for b in (lo, hi) if math.isfinite(b)]
    if not finite:
        return None
    if outer:
        return (max(finite), math.inf)
    return (min(0.0 if lo < 0.0 < hi else min(abs(lo), abs(hi)) for _, lo, hi in segs), max(finite))


def _zoh(A, B, h):
    """Zero-order-hold discretization ``(e^{A h}, int_0^h e^{A s} ds B)``.

    By the FMUs' own transition (:class:`plant_fmu.flow.AffineFlow`): the
    exponential of the power-of-two balanced augmented matrix, so the small
    entries of a stiff servo's ``e^{A h}`` are as accurate as its large ones
    (an unbalanced exponential is off by ~1e-7 in them, kernel-dependent).
    """
    from plant_fmu.flow import AffineFlow

    Phi, Gamma = AffineFlow(A, np.asarray(B, dtype=float).reshape(A.shape[0], -1)).transition(h, cache=False)
    return np.array(Phi), np.array(Gamma)


def loop_from_fmu(path):
    """The linearized loop of a compensator FMU's ``resources/design.json``.

    Parameters
    ----------
    path : path-like
        ``Controller.fmu`` (QLQG/LTR) or ``ControllerLQG.fmu`` (LQG/LTR).

    Returns
    -------
    LinearLoop or None
        ``None`` if the FMU is not one of this project's compensators (no
        design resource): then nothing can be predicted.

    Raises
    ------
    ValueError
        A design resource that is there but not a valid design.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            kind = _KINDS.get(ET.fromstring(zf.read("modelDescription.xml")).get("modelName"))
            if kind is None or "resources/design.json" not in zf.namelist():
                return None
            data = json.loads(zf.read("resources/design.json"))
    except (OSError, zipfile.BadZipFile, KeyError, ET.ParseError):
        return None
    return loop_from_design(data, kind)


def loop_from_design(data, kind):
    """The linearized loop of a ``design.json`` dict's compensator ``kind`` ("qlqg" or "lqg"),
    with phi's segments and the design's operating points (:meth:`LinearLoop.linearizations`).

    Raises
    ------
    ValueError
        Not a valid design.
    """
    from controller_fmu.model import compensator_from_design, design_parts
    from plant_fmu.model import servo_matrices

    parts = design_parts(data, kind)
    A0, B, C, c_f, e_f = (np.asarray(a, dtype=float) for a in servo_matrices(**parts["plant"]))
    comp = compensator_from_design(data, kind)             # the FMU's own compensator (T_c_model too)
    phi = comp.phi
    slopes = tuple(sorted({float(k) for k in phi.slopes}))
    segments = tuple((float(phi.slopes[k]), *phi.bounds(k)) for k in range(phi.n_segments))
    G, H = np.asarray(parts["G"], float), np.asarray(parts["H"], float)
    common = dict(segments=segments, operating_points=_operating_points(data, kind, comp))
    if parts["prefilter"] is None:
        return LinearLoop(A0, B.reshape(-1, 1), C.reshape(1, -1), c_f.reshape(1, -1),
                          e_f.reshape(-1, 1), G.reshape(1, -1), H.reshape(-1, 1), kind, slopes, **common)
    return LinearLoop(A0, B.reshape(-1, 1), C.reshape(1, -1), c_f.reshape(1, -1), e_f.reshape(-1, 1),
                      G.reshape(1, -1), H.reshape(-1, 1), kind, slopes, M_c=np.array(comp.M),
                      H_c=comp.h_in.reshape(-1, 1), G_c=comp.g_out.reshape(1, -1),
                      c_c=comp.c_el.reshape(1, -1), e_c=comp.e_el.reshape(-1, 1), **common)


def _gain(value):
    """A describing gain of ``design.json``: a number, or the one entry of a one-element list."""
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        return None
    return float(value)


def _operating_points(data, kind, comp):
    """``(R, N_c, N_p)`` of the design's operating points: the plant's describing gain ``N_p(R)``
    and the compensator's (QLQG/LTR: its own ``N_c(R)``, scaled with its friction model as phi is;
    LQG/LTR: its linear gain). Entries that are not one finite gain each are skipped."""
    ops = ((data.get("qlqg_ltr") or {}).get("operating_points")) or []
    out = []
    for op in ops if isinstance(ops, list) else []:
        dg = op.get("describing_gain") if isinstance(op, dict) else None
        if not isinstance(dg, dict):
            continue
        R, n_p = op.get("R"), _gain(dg.get("plant"))
        n_c = float(comp.phi.slopes[0]) if kind == "lqg" else _gain(dg.get("compensator"))
        if n_p is None or n_c is None or isinstance(R, bool) or not isinstance(R, (int, float)):
            continue
        out.append((float(R), n_c * (comp.friction_scale if kind == "qlqg" else 1.0), n_p))
    return tuple(out)


def loop_from_system(system):
    """``(LinearLoop, plant_first)`` of a :class:`qlqg.cosim.ssp.SystemDescription`, or ``(None, True)``.

    The compensator is the component whose FMU carries a design; ``plant_first``
    is whether it comes after the plant in the system's (Gauss-Seidel) order.
    """
    names = list(system.components)
    for i, name in enumerate(names):
        loop = loop_from_fmu(system.components[name])
        if loop is not None:
            return loop, i > 0
    return None, True


@dataclass(frozen=True)
class StepCheck:
    """The verdict on a step size h (see :func:`check_step`); worst case over the linearizations.

    Attributes
    ----------
    h : float
    algorithm, kind : str
    spectral_radius : float
        The worst radius at h over :meth:`LinearLoop.pairs`.
    stable : bool
        ``spectral_radius < 1``: the loop at h itself.
    h_stable_max : float
        The stability limit (0 when the continuous loop itself is unstable).
    gains : tuple
        ``(s_c, s_p)`` of the worst radius at h.
    limit_gains : tuple
        ``(s_c, s_p)`` of the pair that sets the limit.
    growth : float or None
        The largest real part [1/s] of the continuous loop in its divergent regime
        (:meth:`LinearLoop.divergent`, at ``limit_gains``), None when it has none.
    where : str
        That regime in words ("while the load slides"), or "".
    """

    h: float
    algorithm: str
    kind: str
    spectral_radius: float
    stable: bool
    h_stable_max: float
    gains: tuple
    limit_gains: tuple = None
    growth: float | None = None
    where: str = ""
    #: How far rounding can move ``spectral_radius`` (within it of 1: a marginal mode, not unstable).
    radius_rounding: float = 0.0

    def __post_init__(self):
        if self.limit_gains is None:
            object.__setattr__(self, "limit_gains", self.gains)

    @property
    def continuous_unstable(self):
        """The continuous loop itself is unstable: no small step is stable."""
        return self.growth is not None

    @property
    def beyond_limit(self):
        """h lies beyond the stability limit (even where the radius at h is below 1 again)."""
        return self.h > self.h_stable_max

    @property
    def under_resolved(self):
        """Stable, within the limit, but within a factor :data:`MARGIN` of it."""
        return self.stable and not self.beyond_limit and self.h * MARGIN > self.h_stable_max

    @property
    def ok(self):
        return self.stable and not self.beyond_limit and not self.under_resolved

    def message(self):
        """One line for the user (empty when h is fine), every word from the numbers above."""
        if self.ok:
            return ""
        label = _LABELS.get(self.kind, self.kind)
        radius = f"spectral radius {format_radius(self.spectral_radius)} {_side(self.spectral_radius, self.radius_rounding)}"
        at_h = f"{label}, {self.algorithm}, {_slopes(self.gains)}: {radius}"
        if self.continuous_unstable:
            named = "" if self.limit_gains == self.gains else f"{_slopes(self.limit_gains)}: "
            cause = f"its continuous loop is unstable {self.where} ({named}largest real part {self.growth:+.3g} 1/s)"
            if not self.stable:
                return (f"the coupled loop is unstable at h = {self.h:g} s ({at_h}), and a smaller step does not "
                        f"help: {cause}")
            return (f"at h = {self.h:g} s the coupled loop's {radius}, a window, not a margin ({at_h}): "
                    f"{cause}, and so is the sampled loop at small steps")
        limit = f"the largest stable step is h = {self.h_stable_max:.3g} s"
        if self.limit_gains != self.gains:
            limit += f" (set by {_slopes(self.limit_gains, unit=False)})"
        if not self.stable:
            return f"the coupled loop is unstable at h = {self.h:g} s ({at_h}); {limit}"
        if self.beyond_limit:
            return (f"h = {self.h:g} s lies beyond the coupled loop's stability limit: the loop is unstable just "
                    f"above h = {self.h_stable_max:.3g} s, and at h = {self.h:g} s ({at_h}) it is stable again, "
                    f"a window beyond the limit, not a margin; {limit}")
        return (f"h = {self.h:g} s badly under-resolves the coupled loop ({at_h}; h is within a factor "
                f"{MARGIN:g} of the stability limit); {limit}")

    def as_dict(self):
        return {"h": self.h, "algorithm": self.algorithm, "compensator": self.kind,
                "spectral_radius": self.spectral_radius, "stable": self.stable,
                "largest_stable_h": self.h_stable_max, "beyond_limit": self.beyond_limit,
                "under_resolved": self.under_resolved, "continuous_growth_1_s": self.growth,
                "radius_rounding": self.radius_rounding,
                "friction_gains": {"s_c": self.gains[0], "s_p": self.gains[1]},
                "limit_friction_gains": {"s_c": self.limit_gains[0], "s_p": self.limit_gains[1]}}


def _side(rho, rounding=0.0):
    if abs(rho - 1.0) <= rounding:
        return f"= 1 within its rounding ({rounding:.2g}: a marginal, undamped mode)"
    return "< 1" if rho < 1.0 else "> 1" if rho > 1.0 else "= 1"


def _slopes(gains, unit=True):
    return ((f"linearized with friction slopes [N.m.s/rad]: " if unit else "")
            + f"the compensator's s_c = {gains[0]:.4g}, the plant's s_p = {gains[1]:.4g}")


def _limit(loop, s_c, s_p, algorithm, plant_first, h_max):
    lam = np.linalg.eigvals(loop.continuous(s_c, s_p))
    alpha, rnd = loop.alpha_rounding(s_c, s_p)
    if alpha > rnd:                      # the continuous loop itself: no step is stable
        return 0.0
    start = 1e-2 / max(abs(lam))
    unstable = lambda h: loop.unstable_at(h, s_c, s_p, algorithm, plant_first)  # noqa: E731
    prev = start
    for h in np.geomspace(start, h_max, int(20 * math.log10(h_max / start)) + 2):
        if unstable(h):
            lo, hi = prev, h
            while hi / lo > 1 + 1e-6:
                mid = math.sqrt(lo * hi)
                lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
            return lo
        prev = h
    return h_max


def largest_stable_step(loop, algorithm="jacobi", plant_first=True, h_max=10.0):
    """The stability limit: the largest h such that every step in ``(0, h]`` is stable,
    for every linearization of :meth:`LinearLoop.pairs` (``h_max`` if none is found below it;
    0 if the continuous loop is itself unstable in its outer regime, :meth:`LinearLoop.divergent`).

    A log grid of 20 points per decade from ``0.01 / |lambda|_max`` finds the first
    unstable step; bisection locates the boundary to a relative 1e-6.

    Returns
    -------
    (float, tuple)
        The limit and the ``(s_c, s_p)`` that sets it.
    """
    key = (_fingerprint(loop), algorithm, bool(plant_first), float(h_max))
    if key not in _LIMITS:
        if len(_LIMITS) >= 64:                       # a long session of many designs: drop the oldest
            _LIMITS.pop(next(iter(_LIMITS)))
        _LIMITS[key] = min((_limit(loop, s_c, s_p, algorithm, plant_first, h_max), (s_c, s_p))
                           for s_c, s_p in loop.pairs())
    return _LIMITS[key]


#: The limits found so far in this process, by the loop's fingerprint: a limit is a bisection of
#: hundreds of sampled loops (seconds), asked again for every step size of the same loop
#: (``qlqg run`` checks each loop per experiment; ``check_step`` at several h).
_LIMITS: dict = {}


def _fingerprint(loop):
    """Every number that defines the loop (its arrays' bytes and its tuples), as a key."""
    import hashlib

    h = hashlib.sha256()
    for name in ("A0", "B", "C", "c_f", "e_f", "G", "H", "M_c", "H_c", "G_c", "c_c", "e_c"):
        a = np.ascontiguousarray(getattr(loop, name), dtype=float)
        h.update(repr(a.shape).encode() + a.tobytes())
    h.update(repr((loop.kind, loop.slopes, loop.segments, loop.operating_points)).encode())
    return h.hexdigest()


def _worst_radius(loop, h, algorithm, plant_first):
    """``((rho, rounding), (s_c, s_p))`` of the linearization whose sampled loop has the largest radius."""
    return max((loop.radius_rounding(h, s_c, s_p, algorithm, plant_first), (s_c, s_p))
               for s_c, s_p in loop.pairs())


def stable_at(loop, h, algorithm="jacobi", plant_first=True):
    """Whether the sampled loop is stable at step ``h``, by :func:`check_step`'s rule (its worst
    radius below 1, or within its rounding of 1), without the search for the stability limit."""
    (rho, rnd), _ = _worst_radius(loop, h, algorithm, plant_first)
    return rho <= 1.0 + rnd


def check_step(loop, h, algorithm="jacobi", plant_first=True):
    """Stability and resolution of the sampled loop at step ``h``, worst case over the
    linearizations (:meth:`LinearLoop.pairs`).

    Parameters
    ----------
    loop : LinearLoop
    h : float
        Communication step size [s], > 0.
    algorithm : {"jacobi", "gauss-seidel"}
    plant_first : bool
        Gauss-Seidel order (the servo: plant first).

    Returns
    -------
    StepCheck
    """
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not (math.isfinite(h) and h > 0):
        raise ValueError(f"h must be a finite number > 0, got {h!r}")
    (rho, rnd), worst = _worst_radius(loop, h, algorithm, plant_first)
    h_max, at = largest_stable_step(loop, algorithm, plant_first, h_max=max(10.0, 2 * h))
    bad = loop.divergent()
    if bad is not None:          # the outer sliding regime, unstable: it sets the limit 0 (and its pair)
        at = (bad.s_c, bad.s_p)
    # a radius within its rounding of 1 (an undamped mode) is not called unstable
    return StepCheck(float(h), algorithm, loop.kind, rho, rho <= 1.0 + rnd, h_max, worst, at,
                     None if bad is None else bad.alpha, "" if bad is None else bad.where(), rnd)

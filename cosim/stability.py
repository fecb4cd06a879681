"""Stability of the discrete coupled servo loop at a communication step h.

A fixed-step master holds each FMU's inputs over a step, so the loop the master
actually runs is a *sampled* loop, and a step size that is fine for each FMU
alone can make the coupled loop unstable ("overshoot 768 %" at h = 0.5 s). This
module predicts that before a run, from the design the controller FMU carries
(``resources/design.json``), linearized. Both friction elements are replaced
by a gain: the plant's Coulomb friction (Eq. 36) by ``s_p`` and the
compensator's nonlinearity (Eq. 37-38) by ``s_c``::

    x' = (A0 - s_p e_f c_f) x + B u,                     y = C x
    z' = (A0 - B G - H C - s_c e_f c_f) z + H (y - r),   u = -G z

``s_c`` runs over the slopes of the compensator's function (QLQG/LTR: the
IRIDF table's segments, 0 beyond it; LQG/LTR: its linear gain) and ``s_p``
over ``0`` (sliding: the friction torque is constant) and the same slopes
(the describing gain the design matched). Pairs whose continuous loop is
unstable are not operating points the loop can stay at and are left out; the
verdict is the worst case of the rest.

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
which every step is stable) by a grid and bisection. A stable h within a
factor :data:`MARGIN` of the limit is reported as badly under-resolved: the
sampled loop has lost most of its damping there. NumPy only (the
co-simulation process keeps SciPy out, see :func:`cosim.master.write_csv`).
"""
from __future__ import annotations

import json
import math
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .metrics import diverged  # noqa: F401  (named here too: the step check's other half)

__all__ = ["LinearLoop", "StepCheck", "loop_from_design", "loop_from_fmu", "loop_from_system", "check_step",
           "largest_stable_step", "diverged", "MARGIN"]

#: A stable h closer than this factor to the stability limit is "badly under-resolved".
MARGIN = 2.0

#: Kinds of the compensator FMUs by their model name.
#: The firmware FMUs (``artefacts.sampled``) too: at h = k TS their k exact segment maps with the
#: input held are the compensator's exact flow over h, the same linearized loop.
_KINDS = {"Controller": "qlqg", "ControllerLQG": "lqg", "ControllerSampled": "qlqg", "ControllerLQGSampled": "lqg"}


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

    def __post_init__(self):
        defaults = {"M_c": lambda: self.A0 - self.B @ self.G - self.H @ self.C, "H_c": lambda: self.H,
                    "G_c": lambda: self.G, "c_c": lambda: self.c_f, "e_c": lambda: self.e_f}
        for name, make in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, make())

    def pairs(self):
        """The ``(s_c, s_p)`` linearizations whose continuous loop is stable."""
        out = []
        for s_c in self.slopes:
            for s_p in sorted({0.0, *self.slopes}):
                if max(np.linalg.eigvals(self.continuous(s_c, s_p)).real) < 0:
                    out.append((s_c, s_p))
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
    """The linearized loop of a ``design.json`` dict's compensator ``kind`` ("qlqg" or "lqg").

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
    slopes = tuple(sorted({float(k) for k in comp.phi.slopes}))
    G, H = np.asarray(parts["G"], float), np.asarray(parts["H"], float)
    if parts["prefilter"] is None:
        return LinearLoop(A0, B.reshape(-1, 1), C.reshape(1, -1), c_f.reshape(1, -1),
                          e_f.reshape(-1, 1), G.reshape(1, -1), H.reshape(-1, 1), kind, slopes)
    return LinearLoop(A0, B.reshape(-1, 1), C.reshape(1, -1), c_f.reshape(1, -1), e_f.reshape(-1, 1),
                      G.reshape(1, -1), H.reshape(-1, 1), kind, slopes, M_c=np.array(comp.M),
                      H_c=comp.h_in.reshape(-1, 1), G_c=comp.g_out.reshape(1, -1),
                      c_c=comp.c_el.reshape(1, -1), e_c=comp.e_el.reshape(-1, 1))


def loop_from_system(system):
    """``(LinearLoop, plant_first)`` of a :class:`cosim.ssp.SystemDescription`, or ``(None, True)``.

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
    """The verdict on a step size h (see :func:`check_step`); worst case over the linearizations."""

    h: float
    algorithm: str
    kind: str
    spectral_radius: float
    stable: bool
    h_stable_max: float
    gains: tuple          # (s_c, s_p) of the worst case

    @property
    def under_resolved(self):
        return self.stable and self.h * MARGIN > self.h_stable_max

    @property
    def ok(self):
        return self.stable and not self.under_resolved

    def message(self):
        """One line for the user (empty when h is fine)."""
        if self.ok:
            return ""
        limit = f"the largest stable step is h = {self.h_stable_max:.3g} s"
        where = (f"{'QLQG/LTR' if self.kind == 'qlqg' else 'LQG/LTR'}, {self.algorithm}, "
                 f"linearized with friction slopes [N.m.s/rad]: the compensator's s_c = {self.gains[0]:.4g}, "
                 f"the plant's s_p = {self.gains[1]:.4g}")
        if not self.stable:
            return (f"the coupled loop is unstable at h = {self.h:g} s ({where}: spectral radius "
                    f"{self.spectral_radius:.3g} > 1); {limit}")
        return (f"h = {self.h:g} s badly under-resolves the coupled loop ({where}: spectral radius "
                f"{self.spectral_radius:.3g}, within a factor {MARGIN:g} of instability); {limit}")

    def as_dict(self):
        return {"h": self.h, "algorithm": self.algorithm, "compensator": self.kind,
                "spectral_radius": self.spectral_radius, "stable": self.stable,
                "largest_stable_h": self.h_stable_max, "under_resolved": self.under_resolved,
                "friction_gains": {"s_c": self.gains[0], "s_p": self.gains[1]}}


def _limit(loop, s_c, s_p, algorithm, plant_first, h_max):
    lam = np.linalg.eigvals(loop.continuous(s_c, s_p))
    start = 1e-2 / max(abs(lam))
    unstable = lambda h: loop.spectral_radius(h, s_c, s_p, algorithm, plant_first) >= 1.0  # noqa: E731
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
    for every linearization of :meth:`LinearLoop.pairs` (``h_max`` if none is found below it).

    A log grid of 20 points per decade from ``0.01 / |lambda|_max`` finds the first
    unstable step; bisection locates the boundary to a relative 1e-6.

    Returns
    -------
    (float, tuple)
        The limit and the ``(s_c, s_p)`` that sets it.
    """
    pairs = loop.pairs()
    if not pairs:
        raise ValueError("no linearization of the loop is stable in continuous time")
    return min((_limit(loop, s_c, s_p, algorithm, plant_first, h_max), (s_c, s_p))
               for s_c, s_p in pairs)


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
    rho, worst = max((loop.spectral_radius(h, s_c, s_p, algorithm, plant_first), (s_c, s_p))
                     for s_c, s_p in loop.pairs())
    h_max, at = largest_stable_step(loop, algorithm, plant_first, h_max=max(10.0, 2 * h))
    return StepCheck(float(h), algorithm, loop.kind, rho, rho < 1.0, h_max,
                     worst if rho >= 1.0 else at)

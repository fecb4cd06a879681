"""The stability gate: each compensator's loop at the plant's limits and at every operating point.

A compensator is shipped (or run as a baseline) only if its loop with the
*real* plant is stable in every regime that plant can be in. Statistical
linearization replaces the friction by its describing gain ``N_x(R)`` at the
operating points; the plant also has two limits the describing gains only
approach:

``sliding``
    The load moves: Coulomb friction is a constant torque, its incremental gain
    is 0 (``N(0)``, Eq. (36) with N_c = 0). A linear compensator (LQG/LTR, whose
    model keeps ``linear_gain``; the PID) sees this plant in every move.
``stuck``
    The load is held by the friction: ``y`` is frozen, so the loop is open and
    what is left is the compensator alone, ``z' = (N(s_c) - B G - H C) z`` (its
    model at its own slope at zero speed). An unstable compensator there grows
    the torque until the load breaks away, then the loop slides.
``R = ...``
    Each operating point: the plant at its describing gain ``N_x(R)``, the
    compensator at its own (``N_c(R)`` for QLQG/LTR, ``linear_gain`` for
    LQG/LTR): the loops of Eq. (35) and Fig. 7 / Fig. 12.

A regime is *unstable* when its largest real part exceeds the rounding of the
eigenvalues, ``64 n^2 u ||A||`` on the balanced matrix (the backward error of
the eigensolver, :func:`design.solvers.backward_error_bound`); within it, the
regime is marginal (a mode at 0 the loop does not move, such as an integral
design's integrator while the load is stuck) and not unstable.

Which regimes gate: the operating points in full, for every compensator (the
stationary regimes of Eq. (35), where the loop stays). ``sliding`` and ``stuck``
are regimes a loop passes through, whatever the compensator: a move ends with the
load at rest (stuck), and a stuck load breaks away once the torque exceeds its
friction. They fail the gate where their growth over the loop's settling time
``4 / w_c`` exceeds a factor 2 (``alpha > ln 2 w_c / 4``): a slower growth ends
with the regime (an undamped gear, ``B_m = 0``, leaves the LQG/LTR loop sliding at
+0.03 1/s, an e-fold in 32 s against a settling time of 0.36 s; the light load
of the precision stage at +14.1 1/s grows 150-fold within it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scaling import state_scaling
from .solvers import backward_error_bound

__all__ = ["Regime", "GateResult", "loop_abscissa", "model_compensator", "gate_model_compensator",
           "gate_linear_compensator"]


@dataclass(frozen=True)
class Regime:
    """One regime of a loop: its largest real part and whether it is unstable, and whether it gates."""

    name: str
    re_max: float       #: largest real part of the loop's poles [1/s]
    tol: float          #: the eigenvalues' rounding [1/s]
    gates: bool         #: counts in the verdict in full (else: only a growth faster than transit)
    limit: float        #: the largest real part the verdict allows [1/s]

    @property
    def unstable(self) -> bool:
        return self.re_max > self.tol

    @property
    def ok(self) -> bool:
        return self.re_max <= self.limit

    def text(self) -> str:
        """``"sliding: +14.1 1/s (unstable)"``."""
        if not self.unstable:
            state = "stable" if self.re_max < -self.tol else "marginal, within rounding"
        elif self.ok:
            state = f"unstable, e-folds in {1.0 / self.re_max:.3g} s, slower than a regime it passes through"
        else:
            state = "unstable"
        return f"{self.name}: largest real part {self.re_max:+.3g} 1/s ({state})"

    def to_dict(self):
        return {"name": self.name, "re_max": float(self.re_max), "tol": float(self.tol),
                "gates": bool(self.gates), "limit": float(self.limit), "unstable": self.unstable,
                "ok": self.ok}


@dataclass(frozen=True)
class GateResult:
    """The gate of one compensator: its regimes and the verdict."""

    compensator: str        #: "LQG/LTR", "QLQG/LTR", "PID"
    regimes: tuple

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.regimes)

    @property
    def failing(self):
        return tuple(r for r in self.regimes if not r.ok)

    def message(self) -> str:
        """One line: ``"the LQG/LTR loop is unstable while sliding: ..."`` or that it passes."""
        if self.ok:
            worst = max(self.regimes, key=lambda r: r.re_max)
            return f"the {self.compensator} loop passes the stability gate (worst: {worst.text()})"
        bad = sorted(self.failing, key=lambda r: -r.re_max)
        names = ", ".join(r.name for r in bad)
        return (f"the {self.compensator} loop is unstable on the real plant in {len(bad)} of its "
                f"{len(self.regimes)} regimes ({names}); the worst, {bad[0].text()}")

    def to_dict(self):
        return {"compensator": self.compensator, "ok": self.ok,
                "regimes": [r.to_dict() for r in self.regimes]}


def loop_abscissa(A):
    """``(largest real part of eig(A), its rounding)``: eigenvalues of the balanced matrix
    (a diagonal power-of-two similarity, exact) and ``64 n^2 u ||A_s||_F``."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return math.inf, 0.0
    s = state_scaling(A)
    A_s = A / s[:, None] * s[None, :]
    n = A.shape[0]
    return float(np.max(np.linalg.eigvals(A_s).real)), backward_error_bound(n) * float(np.linalg.norm(A_s))


def model_compensator(plant, G, H, gains):
    """A model-based compensator (Eq. 37-38 linearized) as ``(A_k, B_k, C_k, D_k)`` from ``y`` to ``u``:
    ``z' = (N(gains) - B G - H C) z + H y``, ``u = -G z``."""
    G, H = np.atleast_2d(G), np.atleast_2d(H).reshape(plant.n, -1)
    A_k = plant.N(gains) - plant.B @ G - H @ plant.C
    return A_k, H, -G, np.zeros((G.shape[0], H.shape[1]))


def _closed_loop(plant, gains_plant, comp):
    """The loop ``x' = N(gains_plant) x + B u``, ``y = C x``, with the compensator ``comp`` from y to u."""
    A_k, B_k, C_k, D_k = comp
    A_p, B, C = plant.N(gains_plant), plant.B, plant.C
    return np.block([[A_p + B @ D_k @ C, B @ C_k], [B_k @ C, A_k]])


def _regime(name, A, gates, transit_limit):
    re, tol = loop_abscissa(A)
    return Regime(name, re, tol, gates, tol if gates else max(tol, transit_limit))


def _zero(plant):
    return np.zeros(plant.n_elements)


def gate_linear_compensator(name, plant, comp, points, crossover_rad_s, stuck_comp=None):
    """The gate of a linear compensator (LQG/LTR, the PID): the operating points in full, sliding and
    stuck as transit regimes (module doc).

    Parameters
    ----------
    name : str
        "LQG/LTR" or "PID".
    plant : design.Plant
    comp : tuple
        ``(A_k, B_k, C_k, D_k)`` from ``y`` to ``u`` (:func:`model_compensator`).
    points : sequence of OperatingPoint
        The operating points (their ``gains_plant`` and ``R``).
    crossover_rad_s : float
        The loop's crossover w_c: the settling time ``4 / w_c`` of the transit regimes.
    stuck_comp : ndarray, optional
        The compensator's matrix while the load is stuck (default ``comp[0]``).
    """
    transit = _transit(crossover_rad_s)
    regimes = [_regime("sliding", _closed_loop(plant, _zero(plant), comp), False, transit),
               _regime("stuck", comp[0] if stuck_comp is None else stuck_comp, False, transit)]
    regimes += [_regime(f"R = {float(np.ravel(op.R)[0]):g}", _closed_loop(plant, op.gains_plant, comp), True, 0.0)
                for op in points]
    return GateResult(name, tuple(regimes))


def _transit(crossover_rad_s):
    """The largest growth rate a transit regime may have: a factor 2 over the settling time 4 / w_c."""
    return math.log(2.0) * float(crossover_rad_s) / 4.0


def gate_model_compensator(plant, G, H, points, *, kind, linear_gain=None, slope_at_rest=None,
                           crossover_rad_s=None):
    """The gate of a model-based compensator, Eq. (37)-(38) linearized.

    Parameters
    ----------
    plant : design.Plant
    G, H : ndarray
        Control and filter gains.
    points : sequence of OperatingPoint
    kind : {"lqg", "qlqg"}
        ``"lqg"``: the compensator's model keeps ``linear_gain`` in every regime;
        ``"qlqg"``: its describing gain ``N_c(R)`` at each operating point, slope 0 while the
        load slides fast (the IRIDF function is flat beyond its table) and ``slope_at_rest``
        (the table's first slope) while it is stuck. For both the two limits gate only for a
        growth within the settling time ``4 / crossover_rad_s`` (module doc).

    Returns
    -------
    GateResult
    """
    if kind == "lqg":
        gains = np.full(plant.n_elements, float(linear_gain))
        return gate_linear_compensator("LQG/LTR", plant, model_compensator(plant, G, H, gains), points,
                                       crossover_rad_s)
    transit = _transit(crossover_rad_s)
    zero = _zero(plant)
    rest = np.full(plant.n_elements, float(slope_at_rest if slope_at_rest is not None else 0.0))
    regimes = [_regime("sliding", _closed_loop(plant, zero, model_compensator(plant, G, H, zero)), False, transit),
               _regime("stuck", model_compensator(plant, G, H, rest)[0], False, transit)]
    regimes += [_regime(f"R = {float(np.ravel(op.R)[0]):g}",
                        _closed_loop(plant, op.gains_plant, model_compensator(plant, G, H, op.gains_compensator)),
                        True, 0.0)
                for op in points]
    return GateResult("QLQG/LTR", tuple(regimes))

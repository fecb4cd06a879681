"""Monolithic reference simulation of the servo loop, with (nearly) continuous coupling.

The same model modules as the FMUs, no FMI and no second copy of the
equations: the plant is :class:`plant_fmu.model.StickSlipServo` (exact
stick-slip stepping, events located), the compensator
:class:`controller_fmu.model.Compensator` (Eq. 37-38, exact piecewise-affine
stepping), both stepped through their C twins, the native FMUs' models, within rounding
of them (:mod:`qlqg.cosim.c_plant`, :mod:`qlqg.cosim.c_loop`; the Python models where no C
library is available). Both are advanced together by :func:`qlqg.cosim.closed_loop.record_loop`
on a fine internal step ``delta`` (default 1e-4 s, ten times finer than the
co-simulation's h), and the signals that couple them, ``u = -G z`` and ``y = x1``,
are coupled at second order (its ``"heun"`` coupling: a predictor step with
``u(t)``, ``y(t)`` held, then a corrector with their trapezoidal means held), so
the coupling error is ``O(delta^2)`` globally, against ``O(h)`` of a
co-simulation's zero-order hold. The friction events stay exact inside each
model step. The command ``r`` is evaluated at the middle of each internal
step (a step command jumps on the grid). ``test_reference`` checks that halving ``delta`` changes the
result far less than the co-simulation gap.

Results are sampled on a recording grid ``t_k = k * record_step`` (default
1e-3 s, the co-simulation grid), as a NumPy structured array with the
co-simulation's column names ``time, r, y, u`` plus the states
``x1..x4, z1..zn`` and ``plant_mode``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from .c_loop import TwinnedCompensator
from .c_plant import make_plant
from .closed_loop import record_loop

__all__ = ["compensator_from_design", "plant_from_design", "simulate_reference", "ReferenceResult",
           "gap_to_reference"]


def _design_dict(design) -> dict:
    """design.json content as a dict from a path, a dict or a :class:`design.Design`."""
    import json
    import os

    if isinstance(design, dict):
        return design
    if isinstance(design, (str, os.PathLike)):
        with open(design, "r", encoding="utf-8") as fh:
            return json.load(fh)
    to_dict = getattr(design, "to_dict", None)
    if callable(to_dict):
        return to_dict()
    raise TypeError(f"design must be a design.json path, its dict or a design.Design, "
                    f"got {type(design).__name__}")


def compensator_from_design(design, controller: str = "qlqg"):
    """The compensator of Eq. (37)-(38), built exactly as the controller FMUs build it.

    Delegates to :func:`controller_fmu.model.compensator_from_design` (the
    function the controller FMUs call at instantiation).

    Parameters
    ----------
    design : path-like, dict or design.Design
    controller : {"qlqg", "lqg"}
        ``"qlqg"``: phi = the IRIDF table ``qlqg_ltr.nonlinearity``,
        G = ``qlqg_ltr.control_gain``; ``"lqg"``: phi(v) = ``lqg_ltr.linear_gain * v``,
        G = ``lqg_ltr.control_gain``. H = ``filter_gain`` for both.

    Returns
    -------
    controller_fmu.model.Compensator
    """
    from controller_fmu.model import compensator_from_design as _build

    if controller not in ("qlqg", "lqg"):
        raise ValueError(f"controller must be 'qlqg' or 'lqg', got {controller!r}")
    return _build(_design_dict(design), controller)


def plant_from_design(design=None, parameters: Mapping[str, float] | None = None):
    """The stick-slip plant the design was made for (as in the built Plant.fmu), with overrides.

    Parameters
    ----------
    design : path-like, dict or design.Design, optional
        Its ``plant`` (the servo parameters of section 3) is the base, as
        ``qlqg build`` makes it Plant.fmu's start values; without a design, or for
        a numeric ``model`` with no servo parameters, the paper's
        (:data:`plant_fmu.model.SERVO_DEFAULTS`).
    parameters : mapping, optional
        Overrides of ``J_m, B_m, N_G, K_G, J_L, T_c`` (as set on the Plant FMU).

    Returns
    -------
    plant_fmu.model.StickSlipServo
        The Python model (:func:`simulate_reference` steps the same plant through its C twin,
        :func:`qlqg.cosim.c_plant.make_plant`).
    """
    from plant_fmu.model import StickSlipServo

    return StickSlipServo(**_servo_parameters(design, parameters))


def _servo_parameters(design, parameters):
    """The servo parameters of :func:`plant_from_design`: the design's, the paper's, overridden."""
    from plant_fmu.model import SERVO_DEFAULTS

    p = dict(SERVO_DEFAULTS)
    if design is not None:
        p.update({k: float(v) for k, v in (_design_dict(design).get("plant") or {}).items() if k in p})
    for k, v in dict(parameters or {}).items():
        if k not in p:
            raise ValueError(f"unknown plant parameter {k!r}; known: {sorted(p)}")
        p[k] = v
    return p


@dataclass
class ReferenceResult:
    """Result of :func:`simulate_reference`: ``data`` has ``time, r, y, u, x1..x4, z1..zn, plant_mode``
    (``n = 4``, or 7 for an integral design)."""

    data: np.ndarray
    delta: float
    record_step: float
    controller: str

    def __getitem__(self, name):
        return self.data[name]


def simulate_reference(design, controller: str = "qlqg", *, step_deg: float = 5.0,
                       r: Callable[[float], float] | None = None, stop_time: float = 2.0,
                       delta: float = 1e-4, record_step: float = 1e-3,
                       plant_parameters: Mapping[str, float] | None = None) -> ReferenceResult:
    """Simulate the closed loop monolithically (see the module docstring).

    Parameters
    ----------
    design : path-like, dict or design.Design
        The design (``design.json``) the compensator is built from.
    controller : {"qlqg", "lqg"}
    step_deg : float
        Step command [deg] applied at t = 0 (ignored if ``r`` is given).
    r : callable, optional
        Command r(t) [rad].
    stop_time : float
        End time [s]; a multiple of ``record_step``.
    delta : float
        Internal coupling step [s]; ``record_step`` must be a multiple of it.
    record_step : float
        Output grid [s].
    plant_parameters : mapping, optional
        Plant parameter overrides (as set on the Plant FMU).

    Returns
    -------
    ReferenceResult
    """
    for name, v in (("stop_time", stop_time), ("delta", delta), ("record_step", record_step)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    n_rec = round(stop_time / record_step)
    if abs(n_rec * record_step - stop_time) > 1e-9 * stop_time:
        raise ValueError(f"stop_time={stop_time!r} is not a multiple of record_step={record_step!r}")
    m = round(record_step / delta)
    if m < 1 or abs(m * delta - record_step) > 1e-9 * record_step:
        raise ValueError(f"record_step={record_step!r} is not a multiple of delta={delta!r}")
    if r is None:
        if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float)) or not math.isfinite(step_deg):
            raise ValueError(f"step_deg must be a finite number, got {step_deg!r}")
        amp = math.radians(step_deg)
        r = lambda t: amp if t >= 0.0 else 0.0  # noqa: E731
    elif not callable(r):
        raise ValueError(f"r must be a function of time, got {r!r}")

    comp = TwinnedCompensator(compensator_from_design(design, controller), _design_dict(design), controller)
    n_sub = n_rec * m
    dt = stop_time / n_sub                          # = delta up to rounding; exact grid below
    plant = make_plant(_servo_parameters(design, plant_parameters))     # the C twin, bitwise
    out = record_loop(plant, comp, np.zeros(comp.n), r=r, h=dt,
                      n_steps=n_sub, coupling="heun", record_every=m,
                      time_of=lambda k: k * record_step if k < n_rec else float(stop_time),
                      columns=[f"z{i + 1}" for i in range(comp.n)], values=lambda z: z.tolist())
    return ReferenceResult(data=out, delta=float(dt), record_step=float(record_step), controller=controller)


def gap_to_reference(design, controller: str, time, y, amplitude_rad: float, *,
                     step_deg: float | None = None, delta: float = 1e-4,
                     plant_parameters: Mapping[str, float] | None = None) -> float:
    """``max_t |y(t) - y_ref(t)| / |amplitude|`` of a co-simulation against the reference.

    Parameters
    ----------
    design : path-like, dict or design.Design
    controller : {"qlqg", "lqg"}
    time, y : array_like
        The co-simulation's time grid [s] and output [rad] (a step at t = 0).
    amplitude_rad : float
        The step amplitude [rad] (non-zero).
    step_deg : float, optional
        The step in degrees (default: from ``amplitude_rad``).
    delta : float
        The reference's internal step.
    plant_parameters : mapping, optional
        The plant the co-simulation ran (as in :func:`simulate_reference`),
        e.g. ``design.plant.parameters`` for a design of another servo.

    Returns
    -------
    float
        The gap on the time points the two grids share (the reference records
        every 1 ms; a coarser co-simulation grid must be a multiple of it).
    """
    t = np.asarray(time, dtype=float)
    y = np.asarray(y, dtype=float)
    if amplitude_rad == 0 or not math.isfinite(amplitude_rad):
        raise ValueError(f"amplitude_rad must be finite and non-zero, got {amplitude_rad!r}")
    stop = float(t[-1])
    rec = 1e-3
    ref = simulate_reference(design, controller, step_deg=math.degrees(amplitude_rad) if step_deg is None
                             else step_deg, stop_time=round(stop / rec) * rec, delta=delta, record_step=rec,
                             plant_parameters=plant_parameters)
    k = np.round(t / rec).astype(int)
    on = (np.abs(t - k * rec) < 1e-9) & (k < len(ref["time"]))
    if not np.any(on):
        raise ValueError("the co-simulation grid shares no time points with the reference's 1 ms grid")
    return float(np.max(np.abs(y[on] - ref["y"][k[on]]))) / abs(amplitude_rad)

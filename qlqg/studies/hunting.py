"""Hunting measured: the servo loop with exact stick-slip, simulated long, and its limit cycle read off.

The check of :func:`design.limit_cycle.predict_limit_cycles`. :func:`simulate_loop`
couples :class:`plant_fmu.model.StickSlipServo` (exact stick-slip, friction events
located) with :class:`controller_fmu.model.Compensator` built from any compensator of
the form ``w' = M w - e_c phi(c_c . w) + H_in (y - r)``, ``u = -G_out w``
(:func:`design.limit_cycle.compensator_parts`) on :mod:`qlqg.cosim.closed_loop`'s ``"heun"``
coupling, as :func:`qlqg.cosim.reference.simulate_reference` does: one step ``h`` for both,
the coupling signals ``u`` and ``y`` held at their trapezoidal means, so that the coupling
error is ``O(h^2)`` against a zero-order hold's ``O(h)``.

:func:`measure_limit_cycle` reads the cycle's amplitude and period from the last seconds
of a run: upward crossings of the load angle x1 through the middle of its range (with a
hysteresis, so that the stops and wiggles of a stick-slip cycle are not counted as
periods), half the peak-to-peak of x1 and x2 over whole periods, and their fundamental
(the amplitude a describing function predicts).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller_fmu.model import Compensator
from design.limit_cycle import compensator_parts
from plant_fmu.model import SERVO_DEFAULTS
from qlqg.cosim.c_plant import make_plant
from qlqg.cosim.closed_loop import record_loop

__all__ = ["simulate_loop", "MeasuredCycle", "measure_limit_cycle"]

def _number(name, value, positive=True):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or (positive and value <= 0):
        raise ValueError(f"{name} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return float(value)


def simulate_loop(compensator, plant=None, *, r=0.0, x0=(0.0, 0.0, 0.0, 0.0), stop_time=30.0, h=1e-3,
                  design=None, kind="qlqg"):
    """Simulate the servo loop with exact stick-slip and a piecewise-affine compensator.

    Parameters
    ----------
    compensator : Compensator, LoopCompensator or sequence
        See :func:`design.limit_cycle.compensator_parts`.
    plant : mapping, optional
        Servo parameters (``J_m, B_m, N_G, K_G, J_L, T_c``) overriding
        :data:`plant_fmu.model.SERVO_DEFAULTS`.
    r : float or callable
        Command [rad]: a constant (a step at t = 0) or ``r(t)``, taken at mid-step.
    x0 : sequence of 4 floats
        Initial plant state; the compensator starts at ``w = 0``.
    stop_time : float
        End time [s], a multiple of ``h``.
    h : float
        Step [s] of both models and of the recording grid ``t_k = k h``.
    design : dict, optional
        The ``design.json`` data whose compensator ``kind`` ("qlqg" or "lqg", without integral
        action) *is* ``compensator`` (``compensator_from_design(design, kind)``): the loop then
        runs in C, with the native Controller.fmu's model of it (:mod:`qlqg.cosim.c_loop`, within
        rounding of the Python loop), where the C library is available.

    Returns
    -------
    ndarray
        Structured, fields ``time, r, y, u, x1, x2, x3, x4, w_v`` (``c_c . w``, the input of
        ``phi``) and ``plant_mode`` (-1, 0 stuck, +1).

    Raises
    ------
    ValueError
        A bad argument (named); ``plant_fmu.model.StepError`` or
        ``controller_fmu.model.SteppingError`` if a model cannot complete a step.
    """
    comp = compensator_parts(compensator)
    stop_time = _number("stop_time", stop_time)
    h = _number("h", h)
    n = round(stop_time / h)
    if n < 1 or abs(n * h - stop_time) > 1e-9 * stop_time:
        raise ValueError(f"stop_time={stop_time!r} must be a positive multiple of h={h!r}")
    if callable(r):
        command = r
    else:
        r_value = _number("r", r, positive=False)
        command = lambda t: r_value  # noqa: E731
    p = dict(SERVO_DEFAULTS)
    unknown = sorted(set(plant or {}) - set(p))
    if unknown:
        raise ValueError(f"unknown plant parameter {unknown[0]!r}; known: {sorted(p)}")
    p.update(plant or {})
    zero = np.zeros(comp.n)
    # Eq. (37) with A0 = M, B = C = 0: the Compensator's own matrix is M itself
    K = Compensator(comp.M, zero, zero, comp.c_c, comp.e_c, comp.G_out, comp.H_in, comp.phi)
    c_c = comp.c_c
    if design is not None:          # the same compensator with its C twin (at w = 0, where the run starts)
        from qlqg.cosim.c_loop import TwinnedCompensator

        K = TwinnedCompensator(K, design, kind)
    # the plant's C twin (within rounding of the Python model, qlqg.cosim.c_plant)
    return record_loop(make_plant(p, x0=x0), K, np.zeros(comp.n), r=command, h=h, n_steps=n,
                       coupling="heun", time_of=lambda k: k * h, x0=x0, columns=("w_v",),
                       values=lambda z: (float(c_c @ z),))


@dataclass(frozen=True)
class MeasuredCycle:
    """A limit cycle read off a simulation (:func:`measure_limit_cycle`).

    Attributes
    ----------
    hunting : bool
        At least ``min_periods`` whole periods of x1 in the window, with an x1 amplitude
        above ``tol_x1``.
    period : float
        Mean time between the upward crossings of x1 through the middle of its range, with a
        hysteresis of half its amplitude [s] (NaN if not hunting).
    omega : float
        ``2 pi / period`` [rad/s].
    period_spread : float
        (max - min) / mean of the periods in the window (0 for a clean cycle).
    amplitude_x1, amplitude_x2 : float
        Half the peak-to-peak of x1 [rad] and x2 [rad/s] over the whole periods (over the
        window if not hunting).
    fundamental_x1, fundamental_x2 : float
        Amplitude of the fundamental (Fourier coefficient at ``omega`` over the whole
        periods): what a describing function predicts (NaN if not hunting).
    mean_x1 : float
        Mean of x1 over the whole periods (the window if not hunting) [rad].
    stuck_fraction : float
        Fraction of the samples with the load stuck.
    n_periods : int
    status : str
        ``"ok"``, or ``"diverged"`` (:func:`qlqg.cosim.metrics.diverged` of the command and x1 over
        the whole run): then ``hunting`` is False and every number NaN, since a growing
        response is neither a limit cycle nor a load at rest.
    """

    hunting: bool
    period: float
    omega: float
    period_spread: float
    amplitude_x1: float
    amplitude_x2: float
    fundamental_x1: float
    fundamental_x2: float
    mean_x1: float
    stuck_fraction: float
    n_periods: int
    status: str = "ok"


def measure_limit_cycle(data, *, window=10.0, min_periods=3, tol_x1=1e-9):
    """Amplitude and period of the limit cycle in the last ``window`` seconds of a run.

    Parameters
    ----------
    data : structured ndarray
        With fields ``time``, ``x1``, ``x2`` and ``plant_mode`` (:func:`simulate_loop`).
    window : float
        Seconds at the end of the run that are measured (> 0, within the run).
    min_periods : int
        Whole periods needed to call it hunting (>= 1).
    tol_x1 : float
        Amplitude of x1 [rad] below which the load is at rest (>= 0).

    Returns
    -------
    MeasuredCycle

    Raises
    ------
    ValueError
        A missing field, or a bad ``window``, ``min_periods`` or ``tol_x1`` (named).
    """
    try:
        t, x1, x2, mode = (np.asarray(data[f], dtype=float) for f in ("time", "x1", "x2", "plant_mode"))
    except (KeyError, ValueError, TypeError, IndexError):
        raise ValueError("data must be a structured array with fields time, x1, x2, plant_mode") from None
    window = _number("window", window)
    if window > t[-1] - t[0]:
        raise ValueError(f"window={window!r} s is longer than the run ({t[-1] - t[0]!r} s)")
    if isinstance(min_periods, bool) or not isinstance(min_periods, (int, np.integer)) or min_periods < 1:
        raise ValueError(f"min_periods must be an integer >= 1, got {min_periods!r}")
    tol_x1 = _number("tol_x1", tol_x1, positive=False)
    if tol_x1 < 0.0:
        raise ValueError(f"tol_x1 must be >= 0, got {tol_x1!r}")
    if _diverged(data, x1):
        from qlqg.cosim.metrics import DIVERGED

        nan = math.nan
        return MeasuredCycle(False, nan, nan, nan, nan, nan, nan, nan, nan, nan, 0, DIVERGED)
    m = t >= t[-1] - window
    t, x1, x2, mode = t[m], x1[m], x2[m], mode[m]
    stuck = float(np.mean(mode == 0.0))
    half = lambda v: 0.5 * float(np.max(v) - np.min(v))  # noqa: E731
    centre = 0.5 * float(np.max(x1) + np.min(x1))
    ups = _up_crossings(t, x1, centre, 0.5 * half(x1)) if half(x1) > tol_x1 else []
    if len(ups) < min_periods + 1:
        return MeasuredCycle(False, math.nan, math.nan, math.nan, half(x1), half(x2), math.nan, math.nan,
                             float(np.mean(x1)), stuck, max(len(ups) - 1, 0))
    times = np.array([tc for tc, _i in ups])
    periods = np.diff(times)
    period = float(np.mean(periods))
    omega = 2.0 * math.pi / period
    k = slice(ups[0][1], ups[-1][1])                           # whole periods (to a sample)
    tk = t[k]
    basis = np.exp(-1j * omega * (tk - tk[0]))
    fund = lambda v: 2.0 * abs(np.mean((v - np.mean(v)) * basis))  # noqa: E731
    return MeasuredCycle(True, period, omega, float(np.ptp(periods) / period), half(x1[k]), half(x2[k]),
                         fund(x1[k]), fund(x2[k]), float(np.mean(x1[k])), stuck, int(periods.size))


def _diverged(data, x1):
    """Whether the run diverged: :func:`qlqg.cosim.metrics.diverged` of its command (field ``r``) and the
    load angle x1. Without a command (r = 0 throughout, a run from an initial state) there is no
    scale to leave: non-finite, or an envelope of x1 that grew more than twofold over the run's
    last half (a limit cycle's saturates)."""
    from qlqg.cosim.metrics import diverged

    x1 = np.asarray(x1, dtype=float)
    names = getattr(getattr(data, "dtype", None), "names", None) or ()
    r = np.asarray(data["r"], dtype=float) if "r" in names else np.zeros_like(x1)
    if np.any(r != 0.0):
        return diverged(r, x1)
    if not np.all(np.isfinite(x1)):
        return True
    half = x1.size // 2
    if half < 2:
        return False
    early, late = float(np.max(np.abs(x1[half // 2:half]))), float(np.max(np.abs(x1[half:])))
    return bool(late > 2.0 * early > 0.0)


def _up_crossings(t, x, level, band):
    """Upward crossings of ``level`` by ``x`` with hysteresis ``band``: (interpolated time, index).

    A crossing counts only after ``x`` has been below ``level - band`` since the last one, so
    the wiggles of a stick-slip cycle near its centre are not taken for periods.
    """
    out = []
    armed = False
    below = x < level - band
    cross = np.flatnonzero((x[:-1] < level) & (x[1:] >= level))
    last = 0
    for i in cross:
        armed = armed or bool(np.any(below[last:i + 1]))
        if armed:
            f = (level - x[i]) / (x[i + 1] - x[i])
            out.append((float(t[i] + f * (t[i + 1] - t[i])), int(i + 1)))
            armed = False
            last = i + 1
    return out

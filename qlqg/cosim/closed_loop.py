"""The one closed-loop stepper: the servo's plant and controller models advanced together, coupled three ways.

The models are the FMUs' own (no second copy of the physics): the plant is
:class:`plant_fmu.model.StickSlipServo` (or any object with its ``reset``, ``step(u, tau_d, h)``,
``x`` and ``mode``), the controller anything with ``step(state, r, y, h) -> (state, u)``
(:class:`controller_fmu.model.Compensator` of Eq. (37)-(38), or a PID adapted to it) and, for
``"heun"``, ``output(state) -> u`` (Eq. (38) ``u = -G z``). Both take one step ``h`` at a
time on the grid ``t_j = j h``; the couplings (:data:`COUPLINGS`) differ in what each holds
over a step:

``"jacobi"``
    the co-simulation master's default: the plant holds ``u(t_j)``, the controller
    ``y(t_j)`` and ``r(t_j)``, both step from ``t_j`` (zero-order hold, error ``O(h)``);
``"gauss-seidel"``
    the plant first (the servo system's order), then the controller with the plant's new
    ``y(t_j + h)`` (and ``r(t_j)``);
``"heun"``
    (nearly) continuous coupling, the monolithic reference's: a predictor step of both
    with ``u(t_j)``, ``y(t_j)`` held, then both again from ``t_j`` with the trapezoidal
    means ``(u(t_j) + u~(t_j + h))/2``, ``(y(t_j) + y~(t_j + h))/2`` held; the command at
    mid-step. Exact to ``O(h^3)`` per step for inputs linear over the step, so the coupling
    error is ``O(h^2)`` globally; friction events stay exact inside each model step.

The command ``r`` and the load disturbance ``tau_d`` are sampled where the coupling holds
them: at ``t_j`` for the co-simulation couplings (as the master sets an FMU's inputs at a
communication point), at ``t_j + h/2`` for ``"heun"`` (a step command jumps on the grid).

:func:`closed_loop` yields the loop after each step; :func:`record_loop` runs it and keeps
a recording grid as a structured array ``time, r, y, u, x1..x4``, the controller's columns,
``plant_mode``; a Jacobi or Heun loop of a C plant and a controller with a C twin (``c_model(state)``)
it runs in C, the same coupling and records (:mod:`qlqg.cosim.c_loop`). NumPy and the standard
library only (the FMPy master's path stays SciPy-free).
"""
from __future__ import annotations

import copy
from typing import Callable, Iterator, Sequence

import numpy as np

__all__ = ["COUPLINGS", "closed_loop", "record_loop"]

#: The couplings :func:`closed_loop` steps (see the module docstring).
COUPLINGS = ("jacobi", "gauss-seidel", "heun")


def _held(signal, t):
    """A signal's value held over a step from ``t`` (0 for no signal)."""
    return 0.0 if signal is None else float(signal(t))


def _jacobi(plant, controller, state, u, r, tau_d, t0, h):
    """Both step from ``t0`` with the other's output at ``t0`` held."""
    rk, y = _held(r, t0), plant.x[0]
    plant.step(u, _held(tau_d, t0), h)
    return controller.step(state, rk, y, h)


def _gauss_seidel(plant, controller, state, u, r, tau_d, t0, h):
    """The plant first with ``u(t0)``; the controller then with its new ``y(t0 + h)``."""
    rk = _held(r, t0)
    plant.step(u, _held(tau_d, t0), h)
    return controller.step(state, rk, plant.x[0], h)


def _heun(plant, controller, state, u0, r, tau_d, t0, h):
    """Predictor with ``u(t0)``, ``y(t0)`` held; corrector with their trapezoidal means held."""
    rv, dv = _held(r, t0 + 0.5 * h), _held(tau_d, t0 + 0.5 * h)
    y0 = plant.x[0]
    # the predictor runs on a copy of the plant (a shallow copy is independent: a step
    # replaces the state, it does not mutate it; the shared members are read-only flows
    # and their caches)
    probe = copy.copy(plant)
    probe.step(u0, dv, h)
    _state, u1 = controller.step(state, rv, y0, h)
    plant.step(0.5 * (u0 + u1), dv, h)
    state, _u = controller.step(state, rv, 0.5 * (y0 + probe.x[0]), h)
    return state, controller.output(state)


_STEPS = {"jacobi": _jacobi, "gauss-seidel": _gauss_seidel, "heun": _heun}


def closed_loop(plant, controller, state, u, *, r: Callable[[float], float], h: float, n_steps: int,
                coupling: str = "jacobi", tau_d: Callable[[float], float] | None = None) -> Iterator[tuple]:
    """Advance the loop ``n_steps`` steps of ``h``, yielding ``(j, state, u)`` after step ``j = 1..n_steps``.

    Parameters
    ----------
    plant : plant_fmu.model.StickSlipServo
        At ``t = 0`` (reset); advanced in place, ``plant.x`` is the state at ``t_j = j h``.
    controller : object
        ``step(state, r, y, h) -> (state, u)``; for ``"heun"`` also ``output(state)``.
    state : object
        The controller's state at ``t = 0`` (never modified: each step returns a new one).
    u : float
        The controller's output at ``t = 0``, what the plant holds over the first step.
    r, tau_d : callable
        Command [rad] and load disturbance [N.m] (default 0), sampled as the coupling holds them.
    h : float
        The step [s] of both models.
    n_steps : int
    coupling : {"jacobi", "gauss-seidel", "heun"}

    Yields
    ------
    j : int
    state : object
        The controller's state at ``t_j``.
    u : float
        The controller's output at ``t_j`` (the one the next step holds, or starts from).
    """
    step = _STEPS.get(coupling)
    if step is None:
        raise ValueError(f"coupling must be one of {', '.join(COUPLINGS)}; got {coupling!r}")
    for j in range(n_steps):
        state, u = step(plant, controller, state, u, r, tau_d, j * h, h)
        yield j + 1, state, u


def record_loop(plant, controller, state, *, r: Callable[[float], float], h: float, n_steps: int,
                coupling: str, time_of: Callable[[int], float], record_every: int = 1,
                x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0), u0: float | None = None,
                tau_d: Callable[[float], float] | None = None, columns: Sequence[str] = (),
                values: Callable[[object], Sequence[float]] = lambda state: ()) -> np.ndarray:
    """Run :func:`closed_loop` from ``x0`` and record every ``record_every``-th step.

    Parameters
    ----------
    plant, controller, state, r, h, n_steps, coupling, tau_d
        As in :func:`closed_loop`; the plant is reset here to ``x0`` with its inputs at ``t = 0``
        (they decide its initial friction mode).
    time_of : callable
        Record index ``k`` -> its time [s] (the caller's exact grid: ``n_steps / record_every``
        records after the initial one).
    x0 : sequence of 4 floats
        The plant's initial state.
    u0 : float, optional
        The controller's output at ``t = 0`` (default ``controller.output(state)``).
    columns, values : sequence of str, callable
        The controller's columns and their values of a state (e.g. ``z1..zn`` and ``z.tolist()``).

    Returns
    -------
    ndarray
        Structured: ``time, r`` (the command at the record's time), ``y``, ``u``, ``x1..x4``, the
        controller's ``columns``, ``plant_mode``.
    """
    u = controller.output(state) if u0 is None else u0
    plant.reset(x0, u, _held(tau_d, 0.0))
    names = ("time", "r", "y", "u", "x1", "x2", "x3", "x4", *columns, "plant_mode")
    dtype = [(name, np.float64) for name in names]
    from .c_loop import record_in_c                   # both models' C twins, where they have them

    out = record_in_c(plant, controller, state, u, r=r, tau_d=tau_d, h=h, n_steps=n_steps, coupling=coupling,
                      time_of=time_of, record_every=record_every, dtype=dtype, columns=columns, values=values)
    if out is not None:
        return out
    # the Python loop: where the C loop ran and a model refused a step, it has moved the plant
    plant.reset(x0, u, _held(tau_d, 0.0))
    out = np.zeros(n_steps // record_every + 1, dtype=dtype)

    def record(k, state, u):
        t, x = time_of(k), plant.x
        out[k] = (t, float(r(t)), x[0], u, *x, *values(state), float(plant.mode))

    record(0, state, u)
    for j, state, u in closed_loop(plant, controller, state, u, r=r, h=h, n_steps=n_steps,
                                   coupling=coupling, tau_d=tau_d):
        if j % record_every == 0:
            record(j // record_every, state, u)
    return out

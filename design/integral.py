"""Integral action: the QLQG/LTR and LQG/LTR designs on a plant augmented with an integrator.

``[design] integral = true`` designs the compensator for the plant with an integrator of
its measured output (:func:`controller_fmu.model.integral_matrices`)::

    x_a = [x, x_e],  x_e' = C x,  y_a = x_e

so the compensator of Eq. (37)-(38) on ``x_a`` is driven by ``x_e = int (y - r_f) dt``.

Where the integrator goes, and why: LQG/LTR practice puts it at the plant input, but there
the compensator's own friction model (the IRIDF function, nearly a relay of height T_c)
holds the integrator in a false equilibrium off target: the model's friction balances it
with the load stuck short (measured on the paper's servo: -20 % at 0.5 deg, +3.7 % at
5 deg). On the tracking-error side, the integrator's rest *is* ``y = r``: no equilibrium
of the compensator keeps the load off target. For a linear compensator the two places give
the same transfer function.

Every stage runs on the augmented plant, as on any plant:

* the TFL (Eq. (41), (9), (10)) with the target loop ``(s + w_I) / s^2`` instead of ``1/s``:
  ``z_d = (s + w_I) det(sI - N_a) / s^2``; the zero ``w_I = INTEGRAL_ZERO_RATIO * w_c``
  keeps the phase margin of the type-2 target loop (63 deg at ``w_c``);
* its crossover ``w_c = INTEGRAL_CROSSOVER_FACTOR`` times the one the options ask for
  (``mu`` or ``crossover_rad_s``): the prefiltered type-2 loop is slower than ``1/s``. The
  factor 1.35 is the smallest (in steps of 0.05) at which 0.5, 5 and 50 deg steps settle to
  2 % within 1 s on the paper's servo and on one with T_c = 0.25, J_L = 0.08 (measured, worst
  of the six: 1.2 -> 1.07 s, 1.3 -> 0.97 s, 1.35 -> 0.93 s), and the loop's crossover stays in
  the paper's band of 8 ... 12.5 rad/s (12.3 rad/s; sqrt(2) gives 12.8);
* the LTR (Eq. (15)) with ``rho = INTEGRAL_RHO`` unless ``rho`` is given: the augmented
  output ``x_e`` is an angle times seconds, and the paper's 0.01 leaves the loop
  unrecovered at that scale (measured: 44 % overshoot at 50 deg with 0.01, 1 % with 1e-6);
* the describing-gain iteration and Eq. (35) on the augmented loop; the final G and the
  IRIDF synthesis follow as before.

The command reaches the compensator through the prefilter ``r_f' = p (r - r_f)`` with
``p = PREFILTER_RATIO * w_I``: the integrator puts a zero at ``s = -w_I`` into the loop's
response to the command, which overshoots (measured: 44 % at 50 deg without it); a
prefilter pole below that zero removes the overshoot. The prefilter is outside the
feedback loop: stability, margins and disturbance rejection are those of the loop.
"""
from __future__ import annotations

import math

import numpy as np

from controller_fmu.model import integral_matrices

from .errors import DesignError
from .plant import Plant
from .scaling import state_scaling
from .tfl import characteristic_coefficients

__all__ = [
    "INTEGRAL_ZERO_RATIO",
    "INTEGRAL_CROSSOVER_FACTOR",
    "INTEGRAL_RHO",
    "PREFILTER_RATIO",
    "integral_plant",
    "base_plant",
    "integral_z_d",
    "MONTE_CARLO_NOT_APPLICABLE",
    "check_integrable",
]

#: The target loop's zero w_I as a fraction of its crossover w_c: (s + w_I)/s^2 has the
#: phase -180 + atan(w_c / w_I) = -117 deg at w_c (63 deg of margin).
INTEGRAL_ZERO_RATIO = 0.5
#: The integral design's crossover over the one the options ask for (see the module text).
INTEGRAL_CROSSOVER_FACTOR = 1.35
#: The LTR control weight of the integral design, unless [design] rho is given.
INTEGRAL_RHO = 1e-6
#: The command prefilter's pole as a fraction of w_I.
PREFILTER_RATIO = 0.6


def check_integrable(plant, linear_gain=1.0):
    """Refuse a plant that integrates at its input, or has no free integrator, naming why.

    The integral design's target loop ``(s + w_I)/s^2`` keeps exactly two poles at
    ``s = 0``: the plant's free integrator (the load angle of a position servo) and the
    added one. A plant that already integrates at its input (a state ``x_k`` with
    ``x_k' = b_k u``: a zero row of ``N`` where ``B`` enters) has a third, which the
    target loop would cancel by a zero at ``s = 0``; the filter Riccati equation (10) then
    has no stabilizing solution. Such a loop is already of type 2 for a command.

    Raises
    ------
    DesignError
    """
    N = plant.N(linear_gain)
    B = np.asarray(plant.B, dtype=float)
    scale = np.max(np.abs(N), axis=1)
    for k in range(plant.n):
        if scale[k] == 0.0 and np.any(B[k] != 0.0):
            raise DesignError(
                f"integral = true: the plant already integrates at its input (state x{k + 1}: "
                f"x{k + 1}' = {float(B[k, 0]):g} u, row {k + 1} of A0 is zero), so the loop is already of "
                "type 2 for a command; the integral design's target loop (s + w_I)/s^2 would cancel its "
                "third pole at s = 0 and Eq. (10) has no stabilizing solution. Leave integral = false")
    # on the scaled states (design.scaling); a zero pole is exact to ||N_s|| sqrt(8 n u) even
    # when two of them form a Jordan block (design.plant.pbh_defects)
    d = state_scaling(N, B, plant.C)
    Ns = N / d[:, None] * d[None, :]
    lam = np.linalg.eigvals(Ns)
    tol = np.linalg.norm(Ns, 2) * math.sqrt(8 * plant.n * np.finfo(float).eps)
    zeros = int(np.sum(np.abs(lam) <= tol))
    lam = np.linalg.eigvals(N)
    if zeros != 1:
        raise DesignError(
            f"integral = true needs a plant with exactly one free integrator (the load angle of a position "
            f"servo), got {zeros} poles at s = 0 (poles {np.round(lam, 6).tolist()}): the target loop "
            "(s + w_I)/s^2 keeps that one and the added integrator")


def integral_plant(plant):
    """The plant with an integrator of its measured output (``x_e' = C x``, ``y_a = x_e``).

    Parameters
    ----------
    plant : Plant
        A single-output plant with one free integrator (:func:`check_integrable`).

    Returns
    -------
    Plant
        ``n + 1`` states; the elements act on the same states (rows and columns padded
        with 0); ``parameters`` are the plant's.
    """
    if plant.p != 1:
        raise DesignError(f"integral = true needs a single measured output, the plant has {plant.p}")
    check_integrable(plant)
    e0 = plant.elements[0] if plant.elements else None
    A, B, C, _, _ = integral_matrices(plant.A0, plant.B, plant.C,
                                      np.zeros(plant.n) if e0 is None else e0.input_row,
                                      np.zeros(plant.n) if e0 is None else e0.output_col)
    elements = tuple({"kind": el.kind, "params": dict(el.params),
                      "input_row": np.append(el.input_row, 0.0).tolist(),
                      "output_col": np.append(el.output_col, 0.0).tolist()} for el in plant.elements)
    return Plant(A, B, C, elements, parameters=plant.parameters)


def integral_z_d(N_a, w_I):
    """``z_d = (s + w_I) det(sI - N_a) / s^2`` of Eq. (41): the target loop ``(s + w_I)/s^2``.

    ``N_a`` has two poles at 0 (the plant's free integrator and the added one), so the two
    lowest coefficients of ``det(sI - N_a)`` are zero to rounding and are dropped.
    """
    c = characteristic_coefficients(N_a)
    n = N_a.shape[0]
    return np.convolve(c[:n - 1], [1.0, float(w_I)])


def base_plant(plant_a):
    """The plant an integral design was augmented from (the inverse of :func:`integral_plant`)."""
    n = plant_a.n - 1
    A = np.asarray(plant_a.A0, dtype=float)
    if n < 1 or np.any(A[:n, n] != 0.0) or np.any(np.asarray(plant_a.C)[0, :n] != 0.0):
        raise DesignError("not an integral design's plant: its last state is not the integral of the output")
    elements = tuple({"kind": el.kind, "params": dict(el.params), "input_row": el.input_row[:n].tolist(),
                      "output_col": el.output_col[:n].tolist()} for el in plant_a.elements)
    return Plant(A[:n, :n], np.asarray(plant_a.B)[:n], A[n:, :n], elements, parameters=plant_a.parameters)


#: Why the short Monte Carlo (section 6.2) does not check an integral design.
MONTE_CARLO_NOT_APPLICABLE = (
    "not applicable to an integral design: its Eq. (35) takes the command as white noise on the integrated "
    "channel (the augmented plant's measurement is int (y - r_f) dt, so the command is the derivative of white "
    "noise), which no command through the FMU's input r can reproduce")

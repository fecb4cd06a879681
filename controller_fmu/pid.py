"""The PID baseline with Coulomb-friction feed-forward, stepped exactly: pure Python, no FMI.

The controller of :mod:`design.pid` (SI units: u in N.m, r and y in rad)::

    r_f' = (r - r_f) / T_r                      command filter (its velocity: v_r = r_f')
    x_i' = e,            e = r - y               integral of the error
    x_d' = (e_b - x_d) / T_f,  e_b = b r - y     derivative filter (x_d: the low-passed e_b)
    u    = Kp e_b + Ki x_i + (Kd / T_f) (e_b - x_d) + T_ff sat(v_r / v_ff)

that is ``u = (b Kp + Ki/s + b Kd s/(T_f s + 1)) r - (Kp + Ki/s + Kd s/(T_f s + 1)) y + u_ff``
with the setpoint weight ``b`` (:mod:`design.pid`). State ``x = (r_f, x_i, x_d)``.

Stepping (:meth:`PID.step`) over a communication step h with ``r`` and ``y`` held: the
three states are decoupled first-order systems with constant input, so their flow is
exact in closed form (the matrix exponential of the diagonal affine system, no series
or quadrature)::

    r_f(h) = r_f + (r - r_f) a_r,   a_r = 1 - exp(-h / T_r) = -expm1(-h / T_r)
    x_i(h) = x_i + h e
    x_d(h) = x_d + (e_b - x_d) a_d,   a_d = -expm1(-h / T_f)

The output is the one at the end of the step, from ``x(h)`` and the held inputs (as the
compensators' ``u = -G z(h)``): the FMU has no direct feedthrough, it is a sampled PID
whose u, computed over a step, is applied over the next one.

The feed-forward's sign is not held over the step and needs no location: it acts only
on the output u at the communication points (evaluated at the end of each step from
``v_r = (r - r_f(h)) / T_r``), never on the controller's states, so the flow above is
exact whatever it does; u, with it, is then held by the plant's zero-order hold like
the rest of u. (With r held, v_r decays exponentially over a step and never changes
sign inside one anyway.)

Plain Python floats and ``math.expm1``, one operation order, so that the C twin
(``pid_model.c``) gives the same bits on the same libm.

Runtime module of the PID FMU: imports only the standard library.
"""
from __future__ import annotations

import math

__all__ = ["PID", "PARAMETERS", "CHECKS", "check_parameters", "pid_from_tuning"]

#: The controller's parameters (the FMU's tunable parameters), in order.
PARAMETERS = ("Kp", "Ki", "Kd", "T_f", "T_ff", "T_r", "v_ff", "b")
#: name -> (must be > 0: True, >= 0: False).
CHECKS = {"Kp": False, "Ki": False, "Kd": False, "T_f": True, "T_ff": False, "T_r": True, "v_ff": True,
          "b": False}
#: Parameters with an upper bound (the setpoint weight is a fraction of the command).
UPPER = {"b": 1.0}


def check_parameters(values):
    """``{name: float}`` of :data:`PARAMETERS`, or ValueError naming the bad value."""
    out = {}
    for name in PARAMETERS:
        if name not in values:
            raise ValueError(f"PID parameter {name} is missing")
        v = values[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"PID parameter {name} must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"PID parameter {name} = {v!r} must be finite")
        if (v <= 0.0) if CHECKS[name] else (v < 0.0):
            raise ValueError(f"PID parameter {name} = {v!r} must be {'> 0' if CHECKS[name] else '>= 0'}")
        if name in UPPER and v > UPPER[name]:
            raise ValueError(f"PID parameter {name} = {v!r} must be <= {UPPER[name]:g}")
        out[name] = v
    unknown = sorted(set(values) - set(PARAMETERS))
    if unknown:
        raise ValueError(f"unknown PID parameters {unknown}; known: {list(PARAMETERS)}")
    return out


class PID:
    """The PID with Coulomb feed-forward of :mod:`controller_fmu.pid`, stepped exactly.

    Parameters
    ----------
    **parameters : float
        ``Kp, Ki, Kd`` (>= 0; N.m/rad, N.m/(rad.s), N.m.s/rad), ``T_f`` (> 0, s),
        ``T_ff`` (>= 0, N.m), ``T_r`` (> 0, s), ``v_ff`` (> 0, rad/s).

    Raises
    ------
    ValueError
        A missing, unknown, non-finite or out-of-range parameter (named).
    """

    def __init__(self, **parameters):
        self._coef = {}
        self.set_parameters(parameters)

    def set_parameters(self, parameters):
        """Replace the parameters (all of them); nothing changes on ValueError."""
        p = check_parameters(parameters)
        self.p = p
        self.Kp, self.Ki, self.T_ff, self.v_ff = p["Kp"], p["Ki"], p["T_ff"], p["v_ff"]
        self.T_f, self.T_r, self.b = p["T_f"], p["T_r"], p["b"]
        self.kdf = p["Kd"] / p["T_f"]
        self._coef = {}

    def _coefficients(self, h):
        c = self._coef.get(h)
        if c is None:
            c = (-math.expm1(-h / self.T_r), -math.expm1(-h / self.T_f))
            self._coef = {h: c}              # a master steps with one h: keep the last
        return c

    def output(self, x, r, y):
        """``(u, u_ff, v_r)`` of the state ``x = (r_f, x_i, x_d)`` with the inputs ``r``, ``y``."""
        r_f, x_i, x_d = x
        e_b = self.b * r - y
        v_r = (r - r_f) / self.T_r
        s = v_r / self.v_ff
        s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
        u_ff = self.T_ff * s
        u = self.Kp * e_b + self.Ki * x_i + self.kdf * (e_b - x_d) + u_ff
        return u, u_ff, v_r

    def step(self, x, r, y, h):
        """Advance ``x = (r_f, x_i, x_d)`` over ``h`` with ``r`` and ``y`` held.

        Returns
        -------
        x : tuple of 3 float
            The state at the end of the step.
        out : tuple of 3 float
            ``(u, u_ff, v_r)`` at the end of the step.

        Raises
        ------
        ValueError
            A non-finite input or state, ``h <= 0``, or a state that would overflow
            (nothing is changed: the caller keeps its state).
        """
        r, y, h = float(r), float(y), float(h)
        if not (math.isfinite(r) and math.isfinite(y)):
            raise ValueError(f"inputs must be finite, got r = {r!r}, y = {y!r}")
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"the step size h must be finite and > 0, got {h!r}")
        r_f, x_i, x_d = x
        a_r, a_d = self._coefficients(h)
        e = r - y
        e_b = self.b * r - y
        r_f = r_f + (r - r_f) * a_r
        x_i = x_i + h * e
        x_d = x_d + (e_b - x_d) * a_d
        new = (r_f, x_i, x_d)
        out = self.output(new, r, y)
        if not all(math.isfinite(v) for v in (*new, *out)):
            raise ValueError(f"the step would overflow: r = {r!r}, y = {y!r}, h = {h!r}, x = {list(x)!r}")
        return new, out


def pid_from_tuning(tuning):
    """A :class:`PID` from a tuning: a :class:`design.pid.PIDTuning` or its dictionary (the keys
    of :data:`PARAMETERS` are taken, the rule's other fields ignored; a missing one is named)."""
    if not isinstance(tuning, dict):
        tuning = {k: getattr(tuning, k) for k in PARAMETERS if hasattr(tuning, k)}
    return PID(**{k: tuning[k] for k in PARAMETERS if k in tuning})

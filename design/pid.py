"""The practitioner's baseline: a PID with Coulomb-friction feed-forward, tuned to a crossover.

The baseline is the controller a drive engineer would put on the same
servo: a PID with a filtered derivative on the control error, plus a feed-forward of the
load's Coulomb friction seen at the motor. It is tuned by a stated loop-shaping rule to
the crossover of the QLQG/LTR design (``Design.tfl.crossover_rad_s``), so that a
comparison with the model-based compensators compares loops of the same bandwidth.

The controller (SI units: u in N.m, r and y in rad)::

    e    = r - y,   e_b = b r - y                                  (setpoint weight b, 0 <= b <= 1)
    u_fb = Kp e_b + Ki int(e) + Kd s/(T_f s + 1) e_b                (PID, P and D on e_b)
    r_f  = r / (T_r s + 1),   v_r = d r_f/dt = (r - r_f) / T_r      (command filter)
    u_ff = T_ff sat(v_r / v_ff),   T_ff = T_c / N_G                 (Coulomb feed-forward)
    u    = u_fb + u_ff

Its feedback part, from y, is ``C(s) = Kp + Ki/s + Kd s/(T_f s + 1)`` whatever ``b``: the loop
has the structure of the model-based compensators' (:func:`design.compensator_ss`), so the
loops compare at equal crossover. The setpoint weight is the drive engineer's way to a step
without the overshoot of the integral's zero: with ``b = 0`` ("I-PD") the command acts
through the integral alone, ``Ki/s``, which is the PID with a prefilter whose poles cancel
its zeros (as the integral QLQG/LTR design's prefilter does), and is slow; ``b = 1`` is the
1-DOF PID on the error, which overshoots (20.7 % on the linear plant of the paper's servo,
continuous, at its loop's 9.16 rad/s). The rule takes the largest ``b`` whose step on the linear plant overshoots
by at most 5 % (0.76 for the paper's servo at 9.16 rad/s). The command filter gives the feed-forward a
velocity.

The tuning rule (:func:`pid_baseline`)
--------------------------------------
On the linear plant (every nonlinear element taken out, ``T_c = 0``: ``P(s) = C (sI -
A0)^-1 B``), with ``s_c = j w_c``:

* derivative filter a factor ``derivative_ratio`` (default 10) above the crossover:
  ``T_f = 1 / (derivative_ratio w_c)``;
* integral corner a factor ``integral_ratio`` (default 4) below it: ``Ki = Kp w_c /
  integral_ratio``;
* ``Kp`` and ``Kd`` from the one complex equation
  ``C(s_c) P(s_c) = exp(j (phase_margin - 180 deg))``, i.e. ``|L(j w_c)| = 1`` (crossover
  at w_c) and ``arg L(j w_c) = -180 deg + phase_margin`` (default 60 deg). With
  ``C(s) = Kp (1 + w_c / (integral_ratio s)) + Kd s / (T_f s + 1)`` this is linear in
  (Kp, Kd): two real equations, two unknowns, solved exactly. A solution with ``Kp <= 0``
  or ``Kd < 0`` (the plant's phase at w_c out of the PID's reach) is refused.

The result is then measured, not trusted: ``control.margin`` of ``L = C P`` must give the
gain crossover w_c and the phase margin (to 1e-6 relative and 1e-6 deg), ``|L(jw)| < 1``
for every w above w_c on a dense grid (a second crossing, e.g. at the gearbox resonance
when the derivative filter is too far up, is refused), and the closed loop must be stable.
For the paper's servo at the QLQG/LTR loop's w_c = 9.16 rad/s (:func:`loop_crossover`):
Kp = 0.226 N.m/rad, Ki = 0.518 N.m/(rad.s), Kd = 0.0109 N.m.s/rad, T_f = 10.9 ms, gain
margin 10.2 (at the gear resonance), b = 0.76; at the TFL's 11.18 rad/s the gain margin
is 5.47.

The feed-forward: the reference's velocity, not the measured one
----------------------------------------------------------------
The Coulomb friction at the load is ``T_c sgn(x2)``; at the motor it is ``T_c / N_G``
(the gear ratio N_G, steady state). The feed-forward level is that, ``T_ff = T_c / N_G``,
and its sign is the sign of the **reference's velocity** ``v_r``, the velocity of the
first-order filtered command ``r_f`` (``T_r = 1 / w_c`` by default: ``r_f`` is a
first-order model of the closed loop, so while the load follows the command ``v_r`` has
the sign of its velocity; a step gets a finite velocity that decays as the load settles).

Why not the measured velocity (a filtered derivative of y): at rest it is noise and
stick-slip around zero, so ``sgn`` of it chatters, and a friction-sized torque switching
on the load's own motion is a relay in the loop, the classic cause of hunting (a
stick-slip limit cycle) with integral action. The reference velocity is a function of
the command alone: zero at rest, so the feed-forward cannot make the load hunt; and it
is an exogenous signal, not a loop element, so the linear analysis of the loop (the rule
above, the margins) holds as it stands. Its cost: it does not know when the load really
moves (a stuck load under a moving command, an overshoot's return).

The sign is a saturated ramp, ``sat(v_r / v_ff)``: full level for ``|v_r| >= v_ff``, a
linear fade to zero below (default ``v_ff = 1e-3 rad/s``, about 1 % of the smallest
step's initial filtered velocity, 0.5 deg at T_r = 0.089 s: 0.098 rad/s), so the torque is
continuous and zero at rest.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import DesignError

__all__ = ["PIDTuning", "pid_baseline", "pid_for_design", "loop_crossover", "pid_tf", "pid_reference_tf", "linear_plant_ss", "VELOCITY_SOURCE", "RULE"]

#: The setpoint weight's rule: the largest b whose step on the linear plant overshoots by no more.
OVERSHOOT_BAR_PCT = 5.0
#: Which velocity sets the sign of the feed-forward (see the module docstring).
VELOCITY_SOURCE = "reference"
#: The tuning rule, in one line (recorded with the tuning).
RULE = ("loop shaping on the linear plant (T_c = 0): |L(j w_c)| = 1 and arg L(j w_c) = -180 deg + "
        "phase margin, Ki = Kp w_c / integral_ratio, T_f = 1 / (derivative_ratio w_c); "
        "feed-forward T_c / N_G sat(v_r / v_ff) with v_r the velocity of r / (T_r s + 1); "
        "P and D on b r - y, b the largest in [0, 1] whose linear step overshoots <= 5 %")


@dataclass(frozen=True)
class PIDTuning:
    """A tuned PID with Coulomb-friction feed-forward (SI units; see :mod:`design.pid`).

    Attributes
    ----------
    Kp : float
        Proportional gain [N.m/rad].
    Ki : float
        Integral gain [N.m/(rad.s)].
    Kd : float
        Derivative gain [N.m.s/rad]; the derivative is ``Kd s / (T_f s + 1)``.
    T_f : float
        Derivative filter time constant [s].
    T_ff : float
        Feed-forward level [N.m] (``T_c / N_G``).
    T_r : float
        Time constant of the command filter whose velocity sets the feed-forward's sign [s].
    v_ff : float
        Velocity band of the feed-forward's smooth sign ``sat(v_r / v_ff)`` [rad/s].
    velocity_source : str
        ``"reference"``: the velocity of the filtered command (see the module docstring).
    crossover_rad_s, phase_margin_deg : float
        The rule's targets.
    integral_ratio, derivative_ratio : float
        The rule's ratios (w_c / integral corner, derivative filter corner / w_c).
    measured_crossover_rad_s, measured_phase_margin_deg, measured_gain_margin : float
        ``control.margin`` of the loop on the linear plant (gain margin ``inf`` if none).
    b : float
        Setpoint weight of the P and D terms, ``0 <= b <= 1`` (the rule's: see :func:`pid_baseline`).
    fallback : str
        ``""`` for the rule's defaults; else what :func:`pid_for_design` changed for this
        plant (a lower derivative corner, a PI, a lower crossover) and why.
    """

    Kp: float
    Ki: float
    Kd: float
    T_f: float
    T_ff: float
    T_r: float
    v_ff: float
    velocity_source: str
    crossover_rad_s: float
    phase_margin_deg: float
    integral_ratio: float
    derivative_ratio: float
    measured_crossover_rad_s: float
    measured_phase_margin_deg: float
    measured_gain_margin: float
    b: float = 0.0
    #: Where the rule had to depart from its defaults for this plant (:func:`pid_for_design`), or "".
    fallback: str = ""

    #: The controller's parameters (the FMU's tunable parameters), in order.
    PARAMETERS = ("Kp", "Ki", "Kd", "T_f", "T_ff", "T_r", "v_ff", "b")

    def gains(self):
        """``{name: value}`` of :attr:`PARAMETERS`."""
        return {k: getattr(self, k) for k in self.PARAMETERS}

    def to_dict(self):
        """JSON-ready dictionary (``gain_margin`` ``inf`` becomes None)."""
        d = asdict(self)
        if not math.isfinite(d["measured_gain_margin"]):
            d["measured_gain_margin"] = None
        d["rule"] = RULE
        return d


def _number(name, value, *, low=None, low_open=True, high=None):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise DesignError(f"{name} must be a number, got {name}={value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise DesignError(f"{name} must be finite, got {name}={value!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise DesignError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {name}={value!r}")
    if high is not None and v >= high:
        raise DesignError(f"{name} must be < {high:g}, got {name}={value!r}")
    return v


def linear_plant_ss(plant):
    """The linear plant of the rule, ``P(s) = C (sI - A0)^-1 B`` (every element out, T_c = 0).

    Parameters
    ----------
    plant : design.Plant
        A single-input single-output design plant (the servo).

    Returns
    -------
    control.StateSpace
    """
    import control

    A0, B, C = (np.asarray(getattr(plant, k), dtype=float) for k in ("A0", "B", "C"))
    if B.shape[1] != 1 or C.shape[0] != 1:
        raise DesignError(f"the PID baseline needs a single-input single-output plant, got "
                          f"{B.shape[1]} inputs and {C.shape[0]} outputs")
    return control.ss(A0, B, C, np.zeros((1, 1)))


def pid_tf(tuning):
    """The feedback part ``C(s) = Kp + Ki/s + Kd s/(T_f s + 1)`` as a ``control.TransferFunction``.

    ``C(s) = ((Kd + Kp T_f) s^2 + (Kp + Ki T_f) s + Ki) / (T_f s^2 + s)``; ``u_fb = C(s) (r - y)``.
    """
    import control

    Kp, Ki, Kd, Tf = tuning.Kp, tuning.Ki, tuning.Kd, tuning.T_f
    return control.tf([Kd + Kp * Tf, Kp + Ki * Tf, Ki], [Tf, 1.0, 0.0])


def pid_reference_tf(tuning):
    """The command's path ``C_r(s) = b Kp + Ki/s + b Kd s/(T_f s + 1)``: ``u_fb = C_r r - C y``."""
    import control

    b = tuning.b
    Kp, Ki, Kd, Tf = tuning.Kp, tuning.Ki, tuning.Kd, tuning.T_f
    return control.tf([b * (Kd + Kp * Tf), b * Kp + Ki * Tf, Ki], [Tf, 1.0, 0.0])


def _servo_feedforward(plant):
    params = getattr(plant, "parameters", None)
    if not params or "T_c" not in params or "N_G" not in params:
        raise DesignError("the PID baseline's feed-forward T_ff = T_c / N_G needs the servo's parameters "
                          "T_c and N_G (a [plant], not a numeric [model])")
    T_c = _number("T_c", params["T_c"], low=0.0, low_open=False)
    N_G = _number("N_G", params["N_G"], low=0.0)
    return T_c / N_G


def pid_baseline(plant, crossover_rad_s, *, phase_margin_deg=60.0, integral_ratio=4.0,
                 derivative_ratio=10.0, command_filter_s=None, velocity_band_rad_s=1e-3, setpoint_weight=None,
                 derivative=True):
    """Tune the PID with Coulomb feed-forward to a crossover (the rule of :mod:`design.pid`).

    Parameters
    ----------
    plant : design.Plant
        The servo (:func:`design.servo_plant`, ``Design.plant``): its linear part is the
        rule's plant, its ``T_c`` and ``N_G`` the feed-forward level ``T_c / N_G``.
    crossover_rad_s : float
        The gain crossover w_c of the loop [rad/s], > 0; the QLQG/LTR design's loop's is
        :func:`loop_crossover` (9.16 rad/s for the paper's servo, :func:`pid_for_design`).
    phase_margin_deg : float, optional
        Phase margin at w_c, in (0, 90) deg (default 60).
    integral_ratio : float, optional
        w_c over the integral corner, ``Ki = Kp w_c / integral_ratio``; > 1 (default 4).
    derivative_ratio : float, optional
        Derivative filter corner over w_c, ``T_f = 1 / (derivative_ratio w_c)``; > 1 (default 10).
    command_filter_s : float, optional
        ``T_r`` of the command filter whose velocity sets the feed-forward's sign [s], > 0
        (default ``1 / w_c``).
    velocity_band_rad_s : float, optional
        ``v_ff`` of the smooth sign ``sat(v_r / v_ff)`` [rad/s], > 0 (default 1e-3).
    setpoint_weight : float, optional
        ``b`` of the P and D terms, in [0, 1] (0: the command acts through the integral
        only; 1: the 1-DOF PID on the error). Default: the rule's, the largest ``b`` (to
        0.01) whose step on the linear plant overshoots by at most 5 %.
    derivative : bool, optional
        False: a PI (``Kd = 0``) whose integral corner gives the margin,
        ``Kp (1 - j / integral_ratio) = C(j w_c)`` (``integral_ratio`` is then solved for,
        not taken): for a plant whose phase at w_c is above ``phase_margin - 180`` deg
        (a damped motor side), which a PID's lead cannot lower.

    Returns
    -------
    PIDTuning
        The gains with the measured crossover, phase margin and gain margin.

    Raises
    ------
    DesignError
        A bad argument (the message names it), a plant without ``T_c`` and ``N_G`` or not
        single-input single-output, a phase at w_c the PID cannot lift to the margin
        (``Kp <= 0`` or ``Kd < 0``), or a loop that measures otherwise than the rule asks
        (another crossover above w_c, an unstable closed loop).

    Examples
    --------
    >>> import design
    >>> t = pid_baseline(design.servo_plant(), 11.18)
    >>> round(t.measured_phase_margin_deg, 6), round(t.measured_crossover_rad_s, 6)
    (60.0, 11.18)
    """
    import control

    w_c = _number("crossover_rad_s", crossover_rad_s, low=0.0)
    pm = _number("phase_margin_deg", phase_margin_deg, low=0.0, high=90.0)
    a = _number("integral_ratio", integral_ratio, low=1.0)
    b = _number("derivative_ratio", derivative_ratio, low=1.0)
    T_r = 1.0 / w_c if command_filter_s is None else _number("command_filter_s", command_filter_s, low=0.0)
    v_ff = _number("velocity_band_rad_s", velocity_band_rad_s, low=0.0)
    if setpoint_weight is not None:
        weight = _number("setpoint_weight", setpoint_weight, low=0.0, low_open=False)
        if weight > 1.0:
            raise DesignError(f"setpoint_weight must be <= 1, got setpoint_weight={setpoint_weight!r}")
    T_ff = _servo_feedforward(plant)
    P = linear_plant_ss(plant)

    T_f = 1.0 / (b * w_c)
    s = 1j * w_c
    P_c = complex(np.asarray(control.frequency_response(P, [w_c]).complex).ravel()[0])
    if not np.isfinite(P_c) or P_c == 0:
        raise DesignError(f"the linear plant has no finite nonzero gain at crossover_rad_s={w_c!r}")
    target = np.exp(1j * math.radians(pm - 180.0)) / P_c       # C(j w_c) of the rule
    alpha = 1.0 - 1j / a                                        # Kp (1 + w_c / (a s)) at s = j w_c
    beta = s / (T_f * s + 1.0)                                  # Kd s / (T_f s + 1)
    if derivative:
        Kp, Kd = np.linalg.solve([[alpha.real, beta.real], [alpha.imag, beta.imag]], [target.real, target.imag])
        Kp, Kd = float(Kp), float(Kd)
    else:                   # PI: Kp (1 - j / a) = target, the lag of the integral gives the margin
        Kp, Kd = float(target.real), 0.0
        if not (Kp > 0.0 and target.imag < 0.0 and Kp / -target.imag > 1.0):
            raise DesignError(
                f"a PI cannot give phase_margin_deg={pm:g} at crossover_rad_s={w_c:g}: the plant's phase "
                f"there is {math.degrees(np.angle(P_c)):.2f} deg, which an integral's lag of at most 45 deg "
                "does not bring to the margin")
        a = Kp / -float(target.imag)
    if not Kp > 0.0 or not Kd >= 0.0:
        raise DesignError(
            f"a PID cannot give phase_margin_deg={pm:g} at crossover_rad_s={w_c:g} with "
            f"integral_ratio={a:g}, derivative_ratio={b:g}: the plant's phase there is "
            f"{math.degrees(np.angle(P_c)):.2f} deg and the rule gives Kp = {Kp:.4g}, Kd = {Kd:.4g} "
            f"(Kp must be > 0, Kd >= 0); change the ratios or the margin")
    Ki = Kp * w_c / a
    partial = PIDTuning(Kp, Ki, Kd, T_f, T_ff, T_r, v_ff, VELOCITY_SOURCE, w_c, pm, a, b,
                        math.nan, math.nan, math.nan)
    # in state space: the loop's transfer function has coefficients over many decades (a stiff
    # gear), whose polynomial roots SciPy warns about; the state-space poles are eigenvalues
    L = control.ss(pid_tf(partial)) * P
    gm, pm_meas, _wpc, wgc = control.margin(L)
    _check_loop(L, w_c, pm, float(wgc), float(pm_meas))
    tuned = PIDTuning(Kp, Ki, Kd, T_f, T_ff, T_r, v_ff, VELOCITY_SOURCE, w_c, pm, a, b,
                      float(wgc), float(pm_meas), float(gm), 0.0)
    if setpoint_weight is None:
        weight = _setpoint_weight(tuned, P)
    from dataclasses import replace
    return replace(tuned, b=weight)


def _overshoot(tuning, P, w_c):
    """Overshoot [%] of the linear loop's step response (continuous, from r through C_r)."""
    import control

    t = np.linspace(0.0, 40.0 / w_c, 1601)
    _, y = control.step_response(control.feedback(P, control.ss(pid_tf(tuning))) *
                                 control.ss(pid_reference_tf(tuning)), t)
    return 100.0 * max(0.0, float(np.max(np.asarray(y).ravel())) - 1.0)


def _setpoint_weight(tuning, P):
    """The rule's b: the largest weight in [0, 1] (to 0.01) whose step on the linear plant
    overshoots by at most :data:`OVERSHOOT_BAR_PCT` (b = 0 removes the integral's zero from
    the command's path; more b is a faster step with more overshoot)."""
    from dataclasses import replace

    w_c = tuning.crossover_rad_s
    if _overshoot(replace(tuning, b=1.0), P, w_c) <= OVERSHOOT_BAR_PCT:
        return 1.0
    lo, hi = 0.0, 1.0
    if _overshoot(tuning, P, w_c) > OVERSHOOT_BAR_PCT:
        return 0.0
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _overshoot(replace(tuning, b=mid), P, w_c) <= OVERSHOOT_BAR_PCT else (lo, mid)
    return math.floor(lo * 100.0) / 100.0      # down: the bar holds at the weight returned


def _check_loop(L, w_c, pm, wgc, pm_meas):
    """The rule's loop measured: one crossover, at w_c, with the margin; a stable closed loop."""
    import control

    w = np.logspace(math.log10(w_c) + 1e-3, math.log10(w_c) + 5, 4000)
    mag = np.abs(np.asarray(control.frequency_response(L, w).complex).ravel())
    if np.any(mag >= 1.0):
        k = int(np.argmax(mag))
        raise DesignError(f"the tuned loop crosses 0 dB again above w_c: |L| = {mag[k]:.3g} at "
                          f"{w[k]:.4g} rad/s (a plant resonance); lower derivative_ratio")
    if not (math.isfinite(wgc) and abs(wgc - w_c) <= 1e-6 * w_c and abs(pm_meas - pm) <= 1e-6):
        raise DesignError(f"the tuned loop measures crossover {wgc:.6g} rad/s and phase margin "
                          f"{pm_meas:.6g} deg, not the rule's {w_c:g} rad/s and {pm:g} deg")
    poles = control.feedback(L, 1).poles()
    if not np.all(poles.real < 0.0):
        raise DesignError(f"the tuned closed loop is unstable: poles {np.array2string(poles, precision=4)}")


def loop_crossover(d):
    """The gain crossover of a design's QLQG/LTR loop at the operating point of its G [rad/s].

    Spec 2's value there (the statistically linearized loop of Fig. 12: 9.16 rad/s for the
    paper's servo, whose TFL crosses at 11.18); the TFL's crossover for a design without
    specs, or whose G is no one operating point's.
    """
    spec = (d.specs or {}).get("crossover") or {}
    R = d.gain_point_R()
    for row in spec.get("per_operating_point", ()):
        if R is not None and math.isclose(float(row["R"]), R, rel_tol=1e-9) and math.isfinite(row["value"]):
            return float(row["value"])
    return float(d.tfl.crossover_rad_s)


#: The rule's departures for a plant its defaults do not fit, tried in this order at each crossover
#: (a derivative corner nearer w_c lowers the loop's gain at a gearbox resonance; a PI has the
#: least gain there and needs no lead): ``(options of pid_baseline, what it is in words)``.
FALLBACKS = (({}, ""),
             ({"derivative_ratio": 5.0}, "derivative corner 5 w_c"),
             ({"derivative_ratio": 3.0}, "derivative corner 3 w_c"),
             ({"derivative_ratio": 2.0}, "derivative corner 2 w_c"),
             ({"derivative": False}, "a PI (Kd = 0), its integral corner set for the margin"))
#: Crossovers tried below the design's, as fractions of it (a resonance the loop must stay under).
CROSSOVER_FRACTIONS = (1.0, 2.0 ** -0.5, 0.5, 2.0 ** -1.5, 0.25, 2.0 ** -2.5, 0.125)


def pid_gate(plant, tuning, points):
    """The stability gate (:mod:`design.gate`) of a tuned PID: its loop with the plant sliding,
    stuck and at the describing gains of ``points``."""
    import control

    from .gate import gate_linear_compensator

    K = control.ss(pid_tf(tuning))
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (K.A, K.B, K.C, K.D))
    return gate_linear_compensator("PID", plant, (A, -B, C, -D), points,   # u = C(s) (r - y)
                                   tuning.crossover_rad_s)


def pid_for_design(d, **options):
    """The baseline of a design: its servo (before an integral design's augmentation) tuned by
    :func:`pid_baseline` to :func:`loop_crossover` of the design.

    With ``options`` they go to :func:`pid_baseline` as given. Without, the rule's defaults
    first; where they do not fit the plant (a gearbox resonance the loop crosses again, a
    phase the PID's lead cannot bring to the margin, a loop unstable at an operating point of
    the design), the departures of :data:`FALLBACKS` at the design's crossover, then at lower
    crossovers (:data:`CROSSOVER_FRACTIONS`): the first tuning that measures as the rule asks
    and passes the stability gate (:func:`pid_gate`). The tuning's ``fallback`` says which.

    Raises
    ------
    DesignError
        If none fits: naming the rule's own failure at the design's crossover.
    """
    from dataclasses import replace

    plant = d.plant
    if d.integral is not None:
        from .integral import base_plant
        plant = base_plant(plant)
    w_c = loop_crossover(d)
    if options:
        return pid_baseline(plant, w_c, **options)
    first = None
    for frac in CROSSOVER_FRACTIONS:
        for kw, words in FALLBACKS:
            try:
                t = pid_baseline(plant, frac * w_c, **kw)
            except DesignError as exc:
                first = first or exc
                continue
            gate = pid_gate(plant, t, d.operating_points)
            if not gate.ok:
                first = first or DesignError(gate.message())
                continue
            if frac == 1.0 and not words:
                return t
            parts = [words] if words else []
            if frac != 1.0:
                parts.append(f"crossover {frac * w_c:.4g} rad/s ({frac:.3g} of the design's {w_c:.4g})")
            return replace(t, fallback=f"{'; '.join(parts)}, because with the rule's defaults: {first}")
    raise DesignError(f"no PID of the rule fits this plant (tried derivative corners 10, 5, 3, 2 w_c and a PI, "
                      f"at crossovers {w_c:.4g} rad/s down to {w_c / 8:.4g}); with the defaults: {first}")

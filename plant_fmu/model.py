"""The geared position servo of the paper (section 3, Fig. 3): the one place of its physics.

Pure Python/NumPy, no FMI. Used by the plant FMU, the compensator's internal
model, the design library's default plant and the monolithic reference.
"""
from __future__ import annotations

import math as _math

import numpy as np

from .flow import AffineFlow, ModalError, RootSearchError

#: Section 3 parameters of the paper (SI units).
SERVO_DEFAULTS = {
    "J_m": 1.42e-5,  # motor and gearbox input inertia [kg.m2]
    "B_m": 2e-4,     # motor plus gearbox input shaft damping [N.m/(rad/s)]
    "N_G": 100.0,    # gear ratio [-]
    "K_G": 6000.0,   # gearbox stiffness at the output [N.m/rad]
    "J_L": 0.0426,   # load and gearbox output shaft inertia [kg.m2]
    "T_c": 0.1,      # load Coulomb friction magnitude [N.m]
}


#: Units of the servo parameters, as the FMUs declare them.
SERVO_UNITS = {"J_m": "kg.m2", "B_m": "N.m.s/rad", "N_G": "", "K_G": "N.m/rad", "J_L": "kg.m2", "T_c": "N.m"}


#: The ranges a servo parameter may take (SI units), wide around the servo box
#: (``design.plant.SERVO_BOX``: three decades and more on each side): finite but absurd
#: values (``J_m = 1e-300``, ``K_G = 1e300``) are refused here, naming the range, before
#: they overflow the model's matrices. The C twins (plant_model.c, controller_model.c)
#: hold the same ranges; tests/test_native_attack.py checks that both refuse the same.
SERVO_RANGES = {
    "J_m": (1e-9, 1e3),
    "B_m": (0.0, 1e3),
    "N_G": (1e-2, 1e5),
    "K_G": (1e-2, 1e12),
    "J_L": (1e-9, 1e5),
    "T_c": (0.0, 1e5),
}


def check_range(name, value, what="parameter"):
    """Refuse a servo parameter outside :data:`SERVO_RANGES`, naming the range.

    ``check_range("J_m", 1e-300)`` raises ``ValueError("parameter J_m = 1e-300 is outside
    [1e-09, 1000] kg.m2 ...")``; a value inside is returned unchanged.
    """
    lo, hi = SERVO_RANGES[name]
    if not lo <= value <= hi:
        unit = f" {SERVO_UNITS[name]}" if SERVO_UNITS[name] else ""
        raise ValueError(f"{what} {name} = {value!r} is outside [{lo:g}, {hi:g}]{unit}, the range a "
                         f"servo parameter may take")
    return value


def describe_servo(parameters):
    """The servo in words for an FMU description: ``"J_m = 3e-05 kg.m2, ..., T_c = 0.5 N.m"``.

    Followed by ``" (the QLQG/LTR paper's servo, section 3)"`` only when all six parameters
    are given and equal the paper's (:data:`SERVO_DEFAULTS`), so that no FMU of another servo
    claims to be the paper's.
    """
    params = {k: float(v) for k, v in dict(parameters).items() if k in SERVO_DEFAULTS}
    text = ", ".join(f"{k} = {v:g}" + (f" {SERVO_UNITS[k]}" if SERVO_UNITS[k] else "")
                     for k, v in params.items())
    if params and set(params) == set(SERVO_DEFAULTS) and all(params[k] == SERVO_DEFAULTS[k] for k in params):
        text += " (the QLQG/LTR paper's servo, section 3)"
    return text


def servo_matrices(J_m, B_m, N_G, K_G, J_L):
    """Linear part of the servo, Eq. (36) with the friction term taken out.

    x' = A0 x + B u + e_f * tau_f,  y = C x, with the friction torque tau_f
    (Coulomb: -T_c sgn(x2); statistically linearized: -N_c x2) entering the
    load-speed row through ``e_f = [0, 1/J_L, 0, 0]``, and acting on
    ``c_f x = x2`` with ``c_f = [0, 1, 0, 0]``. Hence N(sigma) = A0 - N_c e_f c_f.

    States: x1 load angle, x2 load speed, x3 gearbox output twist, x4 motor speed.

    Returns
    -------
    A0 : (4, 4) ndarray
    B : (4, 1) ndarray
    C : (1, 4) ndarray
    c_f : (4,) ndarray   row that forms the friction element's input (x2)
    e_f : (4,) ndarray   column through which the friction torque enters
    """
    A0 = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, K_G / J_L, 0.0],
        [0.0, -1.0, 0.0, 1.0 / N_G],
        [0.0, 0.0, -K_G / (J_m * N_G), -B_m / J_m],
    ])
    B = np.array([[0.0], [0.0], [0.0], [1.0 / J_m]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    c_f = np.array([0.0, 1.0, 0.0, 0.0])
    e_f = np.array([0.0, 1.0 / J_L, 0.0, 0.0])
    return A0, B, C, c_f, e_f


# ---------------------------------------------------------------------------
# The stick-slip plant: Eq. (36) with the Coulomb friction T_c*sgn(x2) itself.
# ---------------------------------------------------------------------------

#: Friction modes of the load.
STUCK, SLIP_POS, SLIP_NEG = 0, 1, -1

#: Relative tolerance of the "driving torque on the band edge" decision at zero
#: speed. Located events put |F| on the edge up to rounding (~1e-16 relative);
#: 1e-12 separates rounding from a real excess.
_EDGE_RTOL = 1e-12

#: Resolution of the modal driving torque F(t) on which break-away is located, in units
#: of eps * (sum of its terms' magnitudes): the rounding of a sum of a few terms of the
#: size of the steady state (~ N_G u), which leaves T_c far behind for large inputs.
_NOISE = 2.0
_EPS = float(np.finfo(float).eps)

#: Longest step [s]. The exact flow is a matrix exponential by scaling and squaring, whose
#: rounding grows as h (the load angle's coefficient, exactly 1: off by 2e-12 at h = 100 s,
#: 1e-10 at 1e4 s, 1e-4 at 1e10 s, and 0 beyond ~1e15 s); at 1e5 s the state is within
#: 2e-9 of the exact steady slip; a longer step is refused rather than answered wrongly.
MAX_STEP_SIZE = 1e5

#: Events in one step beyond which the step fails (Zeno-like chattering guard).
MAX_EVENTS_PER_STEP = 200
#: Intervals the event searches (``ModalSignal.first_root``) may examine in one step,
#: summed over its events; bounds the work of a step for every finite input.
MAX_SEARCH_NODES_PER_STEP = 10_000


class StepError(RuntimeError):
    """A step could not be completed; the plant state is left unchanged."""


def validate_servo_parameters(J_m, B_m, N_G, K_G, J_L, T_c):
    """Check the servo parameters of section 3; return them as floats.

    Parameters
    ----------
    J_m, B_m, N_G, K_G, J_L, T_c : float
        Motor inertia [kg.m2] (> 0), motor damping [N.m.s/rad] (>= 0), gear ratio
        [-] (> 0), gearbox stiffness [N.m/rad] (> 0), load inertia [kg.m2] (> 0),
        Coulomb friction magnitude [N.m] (>= 0); all finite and inside
        :data:`SERVO_RANGES`.

    Returns
    -------
    dict
        name -> float.

    Raises
    ------
    ValueError
        Naming the first bad parameter and its value.
    """
    values = {"J_m": J_m, "B_m": B_m, "N_G": N_G, "K_G": K_G, "J_L": J_L, "T_c": T_c}
    out = {}
    for name, value in values.items():
        try:
            f = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {name} must be a real number, got {value!r}") from None
        if not _math.isfinite(f):
            raise ValueError(f"parameter {name} must be finite, got {f!r}")
        if name in ("B_m", "T_c"):
            if f < 0.0:
                raise ValueError(f"parameter {name} must be >= 0, got {f!r}")
        elif f <= 0.0:
            raise ValueError(f"parameter {name} must be > 0, got {f!r}")
        out[name] = check_range(name, f)
    return out


_isfinite = _math.isfinite


def _context(u, tau_d, h, x):
    """The inputs of a step, for error messages (the host logs them)."""
    return f"u = {u!r}, tau_d = {tau_d!r}, h = {h!r}, x = {list(x)!r}"


def _finite(name, value):
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not _math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {f!r}")
    return f


def _flat_quick(rows, n):
    """``SignalMap.quick_rows`` flattened to floats (complex rows split into re, im).

    The unrolled bounds below skip the entries that are zero by construction (the
    first n entries of z are the state, the rest the input): checked here.
    """
    p_row, real, cplx = rows
    if any(p_row[:n]) or any(any(c[n:]) or any(q[:n]) for _E, _P, c, q in real):
        raise RuntimeError("unexpected structure of SignalMap.quick_rows")
    real = tuple((E, P) + tuple(c) + tuple(q) for E, P, c, q in real)
    cplx = tuple((A,) + tuple(c.real for c in cz) + tuple(c.imag for c in cz) for A, cz in cplx)
    return tuple(p_row), real, cplx


def _real_mode_bounds(lo, hi, c, E, qP):
    """(lo, hi) widened by one real mode's term of ``SignalMap.quick_rows``: its exp part
    between c and cE (E = e^{lam t}), its phi1 part qP between 0 and qP."""
    cE = c * E
    if cE < c:
        lo += cE
        hi += c
    else:
        lo += c
        hi += cE
    if qP < 0.0:
        lo += qP
    else:
        hi += qP
    return lo, hi


def _slip_x2_bounds(quick, x2, x3, x4, u, w):
    """Bounds (lo, hi) of x2 over the step while slipping (rows over z = (x2, x3, x4, u, w))."""
    p, real, cplx = quick
    lo = p[3] * u + p[4] * w
    hi = lo
    for E, P, a0, a1, a2, _a3, _a4, _b0, _b1, _b2, b3, b4 in real:
        lo, hi = _real_mode_bounds(lo, hi, a0 * x2 + a1 * x3 + a2 * x4, E, (b3 * u + b4 * w) * P)
    for A, r0, r1, r2, r3, r4, i0, i1, i2, i3, i4 in cplx:
        re = r0 * x2 + r1 * x3 + r2 * x4 + r3 * u + r4 * w
        im = i0 * x2 + i1 * x3 + i2 * x4 + i3 * u + i4 * w
        amp = _math.sqrt(re * re + im * im) * A
        lo -= amp
        hi += amp
    return lo, hi


def _stuck_F_bounds(quick, x3, x4, u, tau_d):
    """Bounds (lo, hi) of the driving torque F over the step while stuck (z = (x3, x4, u))."""
    p, real, cplx = quick
    lo = tau_d + p[2] * u
    hi = lo
    for E, P, a0, a1, _a2, _b0, _b1, b2 in real:
        lo, hi = _real_mode_bounds(lo, hi, a0 * x3 + a1 * x4, E, b2 * u * P)
    for A, r0, r1, r2, i0, i1, i2 in cplx:
        re = r0 * x3 + r1 * x4 + r2 * u
        im = i0 * x3 + i1 * x4 + i2 * u
        amp = _math.sqrt(re * re + im * im) * A
        lo -= amp
        hi += amp
    return lo, hi


class StickSlipServo:
    """The geared servo of section 3 (Fig. 3) with real Coulomb stick-slip on the load.

    States x1 = theta_L (load angle), x2 = load speed, x3 = gearbox output twist,
    x4 = motor speed; inputs u (motor torque) and tau_d (load disturbance torque),
    both held constant over a step. Eq. (36) with the friction torque
    tau_f = -T_c sgn(x2) in place of -N_c x2:

        x' = A0 x + B u + e_J (tau_d + tau_f),   e_J = [0, 1/J_L, 0, 0]

    where (A0, B, e_J) come from ``servo_matrices``. Friction modes:

    * slip with sign s = sgn(x2): tau_f = -s T_c, an affine system solved exactly;
    * stuck (x2 = 0): the load is held while the driving torque
      F = K_G x3 + tau_d satisfies |F| <= T_c; x1 is constant, x2 = 0 exactly,
      (x3, x4) follow the motor-side subsystem; tau_f = -F.

    Events inside a step are located, not rounded to the step: zero speed while
    slipping (root of the exact x2(t)), and break-away |F(t)| = T_c while stuck.
    At zero speed the load sticks if |F| <= T_c, otherwise it slips in the
    direction of F (on the band edge, the sign of dF/dt decides). No smoothing.
    The work of a step is bounded for every finite input (``MAX_EVENTS_PER_STEP``,
    ``MAX_SEARCH_NODES_PER_STEP``); a step that would exceed a bound or overflow
    raises ``StepError`` and changes nothing. The state after a step always passes
    ``check_state`` (mode * x2 >= 0), so ``set_state(get_state())`` round-trips.

    Parameters
    ----------
    J_m, B_m, N_G, K_G, J_L, T_c : float
        Section 3 parameters (defaults ``SERVO_DEFAULTS``); see
        ``validate_servo_parameters``. With T_c = 0 the plant is linear (never
        stuck; the slip sign ``mode`` just follows the sign of x2).
    x0 : sequence of 4 floats
        Initial state (default zeros).
    u0, tau_d0 : float
        Inputs at the initial time; they decide the initial friction mode when
        x2(0) = 0 and give the initial friction torque output.

    Raises
    ------
    ValueError
        A bad parameter, state or input (the message names it), or parameters
        whose modal basis is (nearly) defective (exact critical damping).
    """

    def __init__(self, J_m=SERVO_DEFAULTS["J_m"], B_m=SERVO_DEFAULTS["B_m"],
                 N_G=SERVO_DEFAULTS["N_G"], K_G=SERVO_DEFAULTS["K_G"],
                 J_L=SERVO_DEFAULTS["J_L"], T_c=SERVO_DEFAULTS["T_c"],
                 x0=(0.0, 0.0, 0.0, 0.0), u0=0.0, tau_d0=0.0):
        p = validate_servo_parameters(J_m, B_m, N_G, K_G, J_L, T_c)
        self.params = p
        self.J_m, self.B_m, self.N_G = p["J_m"], p["B_m"], p["N_G"]
        self.K_G, self.J_L, self.T_c = p["K_G"], p["J_L"], p["T_c"]
        A0, B, _C, _c_f, e_f = servo_matrices(self.J_m, self.B_m, self.N_G, self.K_G, self.J_L)
        G = np.column_stack([B[:, 0], e_f])          # inputs v = (u, tau_d + tau_f)
        # Slip: the full 4-state affine flow for the state, and its (x2, x3, x4)
        # subsystem (x1 is a pure integrator of x2) for the zero-speed event.
        self._slip = AffineFlow(A0, G)
        slip_sub = AffineFlow(A0[1:, 1:], G[1:, :])
        # Stuck: x2 = 0, x1 constant; (x3, x4) driven by u only.
        self._stuck = AffineFlow(A0[2:, 2:], B[2:, :])
        try:
            self._x2_pos = slip_sub.signal_map([1.0, 0.0, 0.0])     # g = +x2
            self._x2_neg = slip_sub.signal_map([-1.0, 0.0, 0.0])    # g = -x2
            self._F_map = self._stuck.signal_map([self.K_G, 0.0])  # F - tau_d = K_G x3
        except ModalError as exc:
            raise ValueError(f"servo parameters {p} not supported: {exc}") from None
        # natural frequency of the stuck motor side: scale of dF/dt in the edge test
        self._w_stuck = _math.sqrt(self.K_G / (self.N_G ** 2 * self.J_m))
        self._fast = {}      # h -> flattened transition tuples for the per-step hot path
        self.reset(x0, u0, tau_d0)

    # ----------------------------------------------------------------- state
    def reset(self, x0=(0.0, 0.0, 0.0, 0.0), u0=0.0, tau_d0=0.0):
        """Set the state to x0 and decide the friction mode with the inputs (u0, tau_d0)."""
        x = self._check_x(x0)
        u0 = _finite("u", u0)
        tau_d0 = _finite("tau_d", tau_d0)
        if self.T_c == 0.0:
            mode = SLIP_POS if x[1] >= 0.0 else SLIP_NEG
        elif x[1] > 0.0:
            mode = SLIP_POS
        elif x[1] < 0.0:
            mode = SLIP_NEG
        else:
            mode = self._decide(x[2], x[3], u0, tau_d0)[0]
        self._x = x
        self._mode = mode
        self._tau_d = tau_d0
        self._u = u0

    @staticmethod
    def _check_x(x0):
        try:
            x = [float(v) for v in x0]
        except (TypeError, ValueError):
            raise ValueError(f"state x must be 4 real numbers, got {x0!r}") from None
        if len(x) != 4:
            raise ValueError(f"state x must have 4 entries, got {len(x)}")
        for i, v in enumerate(x):
            if not _math.isfinite(v):
                raise ValueError(f"state x{i + 1} must be finite, got {v!r}")
        return x

    @property
    def x(self):
        """State (x1, x2, x3, x4) = (theta_L, omega_L, twist, omega_m)."""
        return tuple(self._x)

    @property
    def mode(self):
        """Friction mode: STUCK (0), SLIP_POS (+1) or SLIP_NEG (-1)."""
        return self._mode

    @property
    def stuck(self):
        """True while the load is held by static friction."""
        return self._mode == STUCK

    @property
    def tau_f(self):
        """Friction torque acting on the load now [N.m] (with the inputs held over the last step)."""
        if self._mode == STUCK:
            return 0.0 - (self.K_G * self._x[2] + self._tau_d)
        return 0.0 - self._mode * self.T_c

    def outputs(self):
        """(theta_L, omega_L, twist, omega_m, tau_f, stuck) now."""
        x1, x2, x3, x4 = self._x
        if self._mode == STUCK:
            return x1, x2, x3, x4, 0.0 - (self.K_G * x3 + self._tau_d), True
        return x1, x2, x3, x4, 0.0 - self._mode * self.T_c, False

    def get_state(self):
        """The full dynamic state as JSON-able data (floats, ints): x, mode, held inputs."""
        return {"x": list(self._x), "mode": self._mode, "u": self._u, "tau_d": self._tau_d}

    def check_state(self, state):
        """Validate ``get_state()`` data for this plant; return it normalized, change nothing.

        Raises
        ------
        ValueError
            Missing/unknown fields, wrong types, non-finite numbers, or a friction
            mode inconsistent with the load speed (stuck needs x2 == 0 and T_c > 0,
            slip s needs s*x2 >= 0).
        """
        if not isinstance(state, dict):
            raise ValueError(f"plant state must be a dict, got {type(state).__name__}")
        expected = {"x", "mode", "u", "tau_d"}
        if set(state) != expected:
            raise ValueError(f"plant state fields must be {sorted(expected)}, got {sorted(state)}")
        if not isinstance(state["x"], (list, tuple)):
            raise ValueError(f"plant state x must be a list, got {state['x']!r}")
        x = self._check_x(state["x"])
        mode = state["mode"]
        if isinstance(mode, bool) or not isinstance(mode, int) or mode not in (STUCK, SLIP_POS, SLIP_NEG):
            raise ValueError(f"plant state mode must be -1, 0 or 1, got {mode!r}")
        if mode == STUCK and (x[1] != 0.0 or self.T_c == 0.0):
            raise ValueError(f"plant state: stuck mode needs x2 == 0 and T_c > 0 (x2 = {x[1]!r})")
        if mode != STUCK and mode * x[1] < 0.0:
            raise ValueError(f"plant state: slip mode {mode} contradicts x2 = {x[1]!r}")
        u = _finite("plant state u", state["u"])
        tau_d = _finite("plant state tau_d", state["tau_d"])
        return {"x": x, "mode": mode, "u": u, "tau_d": tau_d}

    def set_state(self, state):
        """Restore ``get_state()`` data field by field, after validating all of it.

        Raises
        ------
        ValueError
            See ``check_state``; nothing is changed then.
        """
        s = self.check_state(state)
        self._x, self._mode, self._u, self._tau_d = s["x"], s["mode"], s["u"], s["tau_d"]

    # ------------------------------------------------------------- stepping
    def _edge_tol(self, x3, x4, u, tau_d, Fsig=None):
        """Rounding allowance of |F| against T_c at zero speed.

        The larger of the rounding of F = K_G x3 + tau_d itself (``_EDGE_RTOL``) and
        the resolution of the modal signal F(t) of the stuck segment starting here
        (``_NOISE``; ``Fsig``, built if None), on which break-away is located. The
        latter is of the size of the steady state's rounding (eps N_G |u|) and exceeds
        the former once |u| is large against T_c (5e-9 N.m at u = 1e6 N.m, where the
        decision said "stuck" while the stuck segment's search saw F past the edge at
        once: 200 events at one instant, refused as chattering). The friction band is
        thus resolved to the rounding of the driving torque; break-away times carry a
        relative error of about tol / T_c (1e-12 for |u| <= 1 N.m, 1e-8 at 1e4 N.m).
        """
        if Fsig is None:
            Fsig = self._F_map.signal((x3, x4), (u,), tau_d)
        terms = abs(Fsig.p0)
        for _lk, c in Fsig.ex:
            terms += abs(c)
        return max(_EDGE_RTOL * (self.T_c + abs(tau_d) + self.K_G * abs(x3)), _NOISE * _EPS * terms)

    def _decide(self, x3, x4, u, tau_d):
        """Friction mode at zero load speed, and how the new mode leaves the edge.

        With F = K_G x3 + tau_d and tol = ``_edge_tol``: slip in the direction s
        of F when |F| > T_c + tol (start order 1: the load accelerates at once), or
        when |F| is within tol of T_c and rising (dF/dt = K_G x4/N_G while stuck;
        start order 2: break-away on the edge); otherwise stuck. A stuck segment
        watches the band |F| <= T_c + 2 tol (``_next_event``), so a stuck decision
        is never undone at the same instant and a break-away found on that edge is
        a clear slip decision: no chattering between the two at one time.

        Returns
        -------
        (mode, start)
            start is the ``first_root`` start order of the new slip segment, or
            None for stuck.
        """
        T_c = self.T_c
        F = self.K_G * x3 + tau_d
        aF = abs(F)
        tol = self._edge_tol(x3, x4, u, tau_d)
        s = SLIP_POS if F > 0.0 else SLIP_NEG
        if aF > T_c + tol:
            return s, 1
        if aF >= T_c - tol and s * self.K_G * x4 / self.N_G > tol * self._w_stuck:
            return s, 2
        return STUCK, None

    def _fast_tables(self, h):
        """Per-h data of the hot path: flattened transitions and event-bound rows (cached)."""
        tab = self._fast.get(h)
        if tab is None:
            P, G = self._slip.transition(h, cache=False)
            Ps, Gs = self._stuck.transition(h, cache=False)
            tab = (tuple(P.ravel().tolist()), tuple(G.ravel().tolist()),
                   tuple(Ps.ravel().tolist()), tuple(Gs.ravel().tolist()),
                   _flat_quick(self._x2_pos.quick_rows(h), 3), _flat_quick(self._F_map.quick_rows(h), 2))
            if len(self._fast) >= 8:
                self._fast.pop(next(iter(self._fast)))
            self._fast[h] = tab
        return tab

    def _propagate(self, mode, x, t, u, tau_d, tab):
        """Exact state after t in a fixed mode; tab = cached tables of t, or None."""
        if tab is None:
            if mode == STUCK:
                Ps, Gs = self._stuck.transition(t, cache=False)
                P = Gm = None
                Ps, Gs = Ps.ravel().tolist(), Gs.ravel().tolist()
            else:
                P, Gm = self._slip.transition(t, cache=False)
                P, Gm = P.ravel().tolist(), Gm.ravel().tolist()
        else:
            P, Gm, Ps, Gs = tab[:4]
        x1, x2, x3, x4 = x
        if mode == STUCK:
            return [x1, 0.0,
                    Ps[0] * x3 + Ps[1] * x4 + Gs[0] * u,
                    Ps[2] * x3 + Ps[3] * x4 + Gs[1] * u]
        w = tau_d - mode * self.T_c
        return [P[0] * x1 + P[1] * x2 + P[2] * x3 + P[3] * x4 + Gm[0] * u + Gm[1] * w,
                P[4] * x1 + P[5] * x2 + P[6] * x3 + P[7] * x4 + Gm[2] * u + Gm[3] * w,
                P[8] * x1 + P[9] * x2 + P[10] * x3 + P[11] * x4 + Gm[4] * u + Gm[5] * w,
                P[12] * x1 + P[13] * x2 + P[14] * x3 + P[15] * x4 + Gm[6] * u + Gm[7] * w]

    def _next_event(self, mode, start, x, u, tau_d, t_end, budget):
        """Time of the first friction event in (0, t_end] of the current mode, or None.

        ``budget`` is a one-element list: the search intervals still allowed in this
        step, decremented by those used (``RootSearchError`` when it runs out).
        """
        if mode == STUCK:
            Fsig = self._F_map.signal((x[2], x[3]), (u,), tau_d)     # F(t)
            edge = self.T_c + 2.0 * self._edge_tol(x[2], x[3], u, tau_d, Fsig)
            lo, hi = Fsig.bounds(0.0, t_end)
            if hi < edge and lo > -edge:
                return None
            t_best = None
            for s in (1.0, -1.0):
                # g_s(t) = edge - s F(t) > 0 inside the band
                g = Fsig.scaled(-s, edge)
                try:
                    t = g.first_root(t_end, max_nodes=budget[0])
                finally:
                    budget[0] -= g.nodes
                if t is not None and (t_best is None or t < t_best):
                    t_best = t
                    t_end = t                   # only an earlier root matters now
            return t_best
        smap = self._x2_pos if mode == SLIP_POS else self._x2_neg
        g = smap.signal((x[1], x[2], x[3]), (u, tau_d - mode * self.T_c), 0.0)
        try:
            return g.first_root(t_end, start, max_nodes=budget[0])
        finally:
            budget[0] -= g.nodes

    def step(self, u, tau_d, h):
        """Advance the plant exactly over [t, t + h] with u and tau_d held.

        Parameters
        ----------
        u : float
            Motor torque [N.m] (finite).
        tau_d : float
            Load disturbance torque [N.m] (finite).
        h : float
            Step length [s] (finite, > 0).

        Returns
        -------
        tuple
            The friction events inside the step as (time offset in [0, h],
            old mode, new mode); usually empty.

        Raises
        ------
        ValueError
            A non-finite input or a step length that is not in (0, ``MAX_STEP_SIZE``];
            state unchanged.
        StepError
            More than ``MAX_EVENTS_PER_STEP`` events (chattering), an event that
            cannot be located within ``MAX_SEARCH_NODES_PER_STEP`` search intervals,
            or a state that overflows; the message names u, tau_d, h and x; state
            unchanged.
        """
        tab = self._fast.get(h)          # only validated step sizes are ever cached
        if tab is None:
            h = _finite("step size h", h)
            if not h > 0.0:
                raise ValueError(f"step size h must be > 0, got {h!r}")
            if h > MAX_STEP_SIZE:
                raise ValueError(f"step size h must be <= MAX_STEP_SIZE = {MAX_STEP_SIZE!r} s (the exact "
                                 f"propagation loses accuracy beyond), got {h!r}; use shorter steps")
            tab = self._fast_tables(h)
        try:
            ok = -_math.inf < u < _math.inf and -_math.inf < tau_d < _math.inf
        except TypeError:
            ok = False
        if not ok:
            u = _finite("input u", u)
            tau_d = _finite("input tau_d", tau_d)
        x = self._x
        mode = self._mode
        T_c = self.T_c
        if T_c == 0.0:                            # linear plant: no events
            xn = self._propagate(mode, x, h, u, tau_d, tab)
            if not _isfinite(xn[0] + xn[1] + xn[2] + xn[3]):
                raise StepError(self._overflow(u, tau_d, h, x))
            if mode * xn[1] < 0.0:                # no friction, no event: the slip sign follows
                self._mode = -mode                # x2, so that the state stays consistent
            self._x = xn
            self._u, self._tau_d = u, tau_d
            return ()
        # Hot path: a step without friction event, proven by cheap modal bounds.
        if x[1] != 0.0:
            w = tau_d - mode * T_c
            lo, hi = _slip_x2_bounds(tab[4], x[1], x[2], x[3], u, w)
            if (lo if mode > 0 else -hi) > 0.0:
                xn = self._propagate(mode, x, h, u, tau_d, tab)
                if not _isfinite(xn[0] + xn[1] + xn[2] + xn[3]):
                    raise StepError(self._overflow(u, tau_d, h, x))
                if mode * xn[1] < 0.0:            # x2(h) within rounding of 0, past it:
                    xn[1] = 0.0                   # at rest, the next step decides
                self._x = xn
                self._u, self._tau_d = u, tau_d
                return ()
        elif abs(self.K_G * x[2] + tau_d) < T_c:  # stuck, strictly inside the band
            lo, hi = _stuck_F_bounds(tab[5], x[2], x[3], u, tau_d)
            if -T_c < lo and hi < T_c:
                xn = self._propagate(STUCK, x, h, u, tau_d, tab)
                if not _isfinite(xn[0] + xn[2] + xn[3]):
                    raise StepError(self._overflow(u, tau_d, h, x))
                self._x = xn
                self._mode = STUCK
                self._u, self._tau_d = u, tau_d
                return ()
        try:
            mode, x, events = self._general_step(mode, x, u, tau_d, h, tab)
        except RootSearchError as exc:
            raise StepError(f"a friction event of this step could not be located: {exc} "
                            f"({_context(u, tau_d, h, self._x)}); state unchanged") from None
        if not _isfinite(x[0] + x[1] + x[2] + x[3]):
            raise StepError(self._overflow(u, tau_d, h, self._x))
        if mode != STUCK and mode * x[1] < 0.0:
            x[1] = 0.0                            # as in the hot path
        self._x = x
        self._mode = mode
        self._u, self._tau_d = u, tau_d
        return events

    @staticmethod
    def _overflow(u, tau_d, h, x):
        return f"the plant state overflows in this step ({_context(u, tau_d, h, x)}); state unchanged"

    def _general_step(self, mode, x, u, tau_d, h, tab):
        """The step with friction events, located one by one: ``(mode, x, events)`` at h.

        Raises
        ------
        StepError
            More than ``MAX_EVENTS_PER_STEP`` events.
        plant_fmu.flow.RootSearchError
            The searches needed more than ``MAX_SEARCH_NODES_PER_STEP`` intervals, or a
            signal overflows.
        """
        x_start = x
        start = None
        events = ()
        if x[1] == 0.0:                           # at rest: the new inputs decide
            mode, start = self._decide(x[2], x[3], u, tau_d)
            if mode != self._mode:
                events = ((0.0, self._mode, mode),)
        budget = [MAX_SEARCH_NODES_PER_STEP]
        n_located = 0
        tau = 0.0
        while True:
            rem = h - tau if n_located else h
            t_ev = self._next_event(mode, start, x, u, tau_d, rem, budget)
            if t_ev is None:
                x = self._propagate(mode, x, rem, u, tau_d, None if n_located else tab)
                break
            x = self._propagate(mode, x, t_ev, u, tau_d, None)
            x[1] = 0.0                            # zero speed, exactly
            tau += t_ev
            old = mode
            mode, start = self._decide(x[2], x[3], u, tau_d)
            events += ((float(tau), old, mode),)
            n_located += 1
            if n_located > MAX_EVENTS_PER_STEP:
                raise StepError(f"more than {MAX_EVENTS_PER_STEP} friction events in one step "
                                f"(chattering) ({_context(u, tau_d, h, x_start)}); state unchanged")
            if t_ev >= rem:
                break
        return mode, x, events

"""The stick-slip servo model (plant_fmu.model) and the exact flows (plant_fmu.flow), no FMI.

Independent references:
* scipy.linalg.expm, and a long-double Taylor series with scaling and squaring;
* scipy's solve_ivp (DOP853, rtol 1e-13) over each friction-mode segment, with its
  own event functions (x2 = 0 while slipping, |K_G x3 + tau_d| = T_c while stuck) and
  its own mode decisions, restarted at every event and input change (``_reference``);
* closed forms: energy and momentum balances, the exact ZOH map of the linear plant.
"""
import json
import re
import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from plant_fmu.flow import MAX_ROOT_NODES, AffineFlow, ModalError, ModalSignal, RootSearchError, expm
from plant_fmu.model import (SERVO_DEFAULTS, SLIP_NEG, SLIP_POS, STUCK, StepError, StickSlipServo,
                             servo_matrices, validate_servo_parameters)
from numerics_support import eta, expm_reference

P = SERVO_DEFAULTS
A0, B, _C, _cf, EJ = servo_matrices(P["J_m"], P["B_m"], P["N_G"], P["K_G"], P["J_L"])
SCALE = np.array([1e-2, 1.0, 1e-5, 100.0])     # typical magnitudes of x1..x4


# ------------------------------------------------------------------ references
def _expm_longdouble(A):
    """exp(A) far below double rounding (numerics_support.expm_reference: balanced, long double)."""
    return expm_reference(A)


def _reference(inputs, dt, x0=(0.0, 0.0, 0.0, 0.0), params=None, rtol=1e-13):
    """Event-located solve_ivp solution; inputs[k] = (u, tau_d) held on [k dt, (k+1) dt].

    Returns the states at the times k*dt and the events (t, old mode, new mode).
    """
    p = dict(SERVO_DEFAULTS, **(params or {}))
    A, Bm, _, _, e_J = servo_matrices(p["J_m"], p["B_m"], p["N_G"], p["K_G"], p["J_L"])
    Tc, KG, NG, Jm, Bmd = p["T_c"], p["K_G"], p["N_G"], p["J_m"], p["B_m"]

    def at_rest(x, u, td):
        F = KG * x[2] + td
        return 0 if abs(F) <= Tc else (1 if F > 0 else -1)

    x = np.array(x0, float)
    mode = (1 if x[1] > 0 else -1) if x[1] != 0.0 else at_rest(x, *inputs[0])
    out, events = [x.copy()], []
    atol = rtol * SCALE * 1e-3
    for k, (u, td) in enumerate(inputs):
        t, t1 = k * dt, (k + 1) * dt
        if x[1] == 0.0:                     # at rest: the new inputs decide
            old, mode = mode, at_rest(x, u, td)
            if mode != old:
                events.append((t, old, mode))
        leaving = mode != 0 and x[1] == 0.0
        while t < t1:
            if mode == 0:
                def f(t, y):
                    return np.array([0.0, 0.0, y[3] / NG, (-KG / NG * y[2] - Bmd * y[3] + u) / Jm])

                up = lambda t, y: KG * y[2] + td - Tc   # noqa: E731
                down = lambda t, y: KG * y[2] + td + Tc  # noqa: E731
                up.terminal = down.terminal = True
                up.direction, down.direction = 1, -1
                evs = [up, down]
            else:
                def f(t, y, s=mode):
                    return A @ y + Bm[:, 0] * u + e_J * (td - s * Tc)

                zero = lambda t, y, s=mode: s * y[1]    # noqa: E731
                zero.terminal, zero.direction = True, -1
                evs = [zero]
            if leaving and t1 - t > 1e-10:
                # leave the edge of the new mode without events (none within 1e-10 s)
                x = solve_ivp(f, (t, t + 1e-10), x, method="DOP853", rtol=rtol, atol=atol).y[:, -1]
                t += 1e-10
            leaving = False
            sol = solve_ivp(f, (t, t1), x, method="DOP853", rtol=rtol, atol=atol, events=evs)
            x = sol.y[:, -1].copy()
            if sol.status == 1:
                x[1] = 0.0
                old = mode
                mode = (1 if KG * x[2] + td > 0 else -1) if old == 0 else at_rest(x, u, td)
                events.append((sol.t[-1], old, mode))
                t, leaving = sol.t[-1], True
            else:
                t = t1
        out.append(x.copy())
    return np.array(out), events


def _run_model(inputs, dt, h, x0=(0.0, 0.0, 0.0, 0.0), params=None):
    m = StickSlipServo(x0=x0, u0=inputs[0][0], tau_d0=inputs[0][1], **(params or {}))
    n = int(round(dt / h))
    X, events = [m.x], []
    for k, (u, td) in enumerate(inputs):
        for j in range(n):
            for tau, old, new in m.step(u, td, h):
                events.append((k * dt + j * h + tau, old, new))
        X.append(m.x)
    return np.array(X), events


def _random_inputs(seed, n, us=(0.03, -0.03, 0.0, 0.0008, 0.005), tds=(0.0, 0.05, -0.12)):
    rng = np.random.default_rng(seed)
    return [(float(rng.choice(us)), float(rng.choice(tds))) for _ in range(n)]


# ------------------------------------------------------------------ expm and flows
@pytest.mark.parametrize("n,scale", [(1, 1.0), (2, 0.1), (4, 1.0), (4, 30.0), (6, 5.0)])
def test_expm_matches_scipy(n, scale):
    A = np.random.default_rng(n).normal(size=(n, n)) * scale
    R = sla.expm(A)
    assert np.max(np.abs(expm(A) - R)) <= 1e-12 * np.max(np.abs(R))


@pytest.mark.parametrize("h", [1e-7, 1e-5, 1e-3, 1e-2])
def test_servo_transition_elementwise_accurate(h):
    """The badly scaled servo transitions, entry by entry, against a long-double reference."""
    G = np.column_stack([B[:, 0], EJ])
    Phi, Gam = AffineFlow(A0, G).transition(h)
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4:] = A0, G
    R = _expm_longdouble(aug * h)[:4]
    E = np.hstack([Phi, Gam])
    assert np.all(np.abs(E - R) <= 1e-12 * np.abs(R) + 1e-300)


def test_numpy_sum_is_nps_sum_bit_for_bit():
    """The balancings sum lists in NumPy's order (numpy_sum): np.sum's result, bit for bit, over
    the sizes of its three regimes (sequential, 8 partial sums, halves) and on strided columns."""
    from plant_fmu.flow import numpy_sum

    rng = np.random.default_rng(7)
    for n in [*range(1, 140), 255, 256, 300, 1000]:
        for _ in range(20):
            A = rng.standard_normal((n, 3)) * np.exp(rng.uniform(-40.0, 40.0, (n, 3)))
            assert numpy_sum(A[:, 1].tolist()) == float(np.sum(A[:, 1]))          # a strided column
            assert numpy_sum(A.ravel().tolist()) == float(np.sum(A.ravel()))


def _balance_on_arrays(A, iterations=20):
    """plant_fmu.flow._balance as NumPy arrays wrote it (the reference of its list version)."""
    n = A.shape[0]
    d = np.ones(n)
    B = np.abs(A.copy())
    np.fill_diagonal(B, 0.0)
    for _ in range(iterations):
        changed = False
        for i in range(n):
            c, r = float(np.sum(B[:, i])), float(np.sum(B[i, :]))
            if c == 0.0 or r == 0.0 or not np.isfinite(c + r):
                continue
            f = 1.0
            while c < r / 2.0:
                c, r, f = c * 2.0, r / 2.0, f * 2.0
            while c >= r * 2.0:
                c, r, f = c / 2.0, r * 2.0, f / 2.0
            if f != 1.0:
                d[i] *= f
                B[:, i] *= f
                B[i, :] /= f
                changed = True
        if not changed:
            break
    return d


def _balanced_on_arrays(A, sweeps=8):
    """plant_fmu.conditioning._balanced as NumPy arrays wrote it."""
    A = np.array(A, dtype=float)
    for _ in range(sweeps):
        done = True
        for i in range(A.shape[0]):
            c = float(np.sum(np.abs(A[:, i]))) - abs(A[i, i])
            r = float(np.sum(np.abs(A[i, :]))) - abs(A[i, i])
            if c == 0.0 or r == 0.0:
                continue
            f = 2.0 ** round(0.5 * math.log2(r / c))
            if f != 1.0:
                A[:, i] *= f
                A[i, :] /= f
                done = False
        if done:
            break
    return A


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 8, 9, 12, 17])
def test_the_balancings_on_lists_are_the_arrays_bit_for_bit(n):
    """The flows' and the loop-rounding balancings run on Python floats (the stability check builds
    thousands of them): the same scaling as on NumPy arrays, bit for bit, on matrices scaled over
    40 decades with the servo's zeros."""
    from plant_fmu.conditioning import _balanced
    from plant_fmu.flow import _balance

    rng = np.random.default_rng(n)
    for _ in range(100):
        A = rng.standard_normal((n, n)) * np.exp(rng.uniform(-46.0, 46.0, (n, n)))
        A[rng.random((n, n)) < 0.3] = 0.0
        assert np.array_equal(_balance(A), _balance_on_arrays(A))
        assert np.array_equal(_balanced(A), _balanced_on_arrays(A))


def test_expm_rejects_bad_input():
    with pytest.raises(ValueError, match="square"):
        expm(np.ones((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        expm([[0.0, np.nan], [0.0, 0.0]])


def test_affine_flow_propagates_exactly_and_caches():
    M = np.array([[0.0, 1.0, 0.0], [-40.0, -0.3, 2.0], [0.0, -1.0, -5.0]])
    G = np.array([[0.0], [1.0], [0.5]])
    flow = AffineFlow(M, G)
    x0, v, t = np.array([0.3, -1.0, 2.0]), np.array([0.7]), 0.37
    sol = solve_ivp(lambda _t, x: M @ x + G @ v, (0.0, t), x0, method="DOP853", rtol=1e-13, atol=1e-15)
    assert np.allclose(flow.propagate(x0, t, v), sol.y[:, -1], rtol=1e-11, atol=1e-13)
    assert flow.transition(t) is flow.transition(t)             # cached per step length
    flow.transition(0.123, cache=False)
    assert 0.123 not in flow._cache
    affine = AffineFlow(M, np.array([0.0, 1.0, 0.5]))           # 1-D G: constant term, v omitted
    assert np.allclose(affine.propagate(x0, t), flow.propagate(x0, t, [1.0]), rtol=1e-15, atol=0)
    with pytest.raises(ValueError, match="length 1"):
        flow.propagate(x0, t, [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        AffineFlow([[np.inf]])


def _sampled(flow, x0, v, a, d, t_end, n=4001):
    ts = np.linspace(0.0, t_end, n)
    return ts, np.array([a @ flow.propagate(x0, t, v, cache=False) + d for t in ts])


def _random_signal(seed):
    """A seeded oscillatory 3-state affine flow, its signal g = x1 + d and g sampled over 0.5 s."""
    rng = np.random.default_rng(seed)
    M = np.array([[0.0, 1.0, 0.0], [-400.0, -2.0, 30.0], [0.0, -3.0, -8.0]])
    G = rng.normal(size=(3, 2))
    flow = AffineFlow(M, G)
    x0, v, a, d = rng.normal(size=3), rng.normal(size=2), np.array([1.0, 0.0, 0.0]), 0.05
    sig = flow.signal_map(a).signal(x0, v, d)
    ts, g = _sampled(flow, x0, v, a, d, 0.5)
    return M, G, flow, x0, v, a, d, sig, ts, g


@pytest.mark.parametrize("seed", range(4))
def test_modal_signal_values_bounds_and_first_root(seed):
    M, G, flow, x0, v, a, d, sig, ts, g = _random_signal(seed)
    assert np.allclose([sig.value(t) for t in ts[::200]], g[::200], rtol=1e-10, atol=1e-12)
    for lo_i, hi_i in [(0, 4000), (100, 180), (2000, 2001)]:
        lo, hi = sig.bounds(ts[lo_i], ts[hi_i])
        seg = g[lo_i:hi_i + 1]
        assert lo <= seg.min() + 1e-12 and seg.max() <= hi + 1e-12
    qlo, qhi = flow.signal_map(a).quick_bounds(tuple(x0), tuple(v), d, 0.5)
    assert qlo <= g.min() + 1e-12 and g.max() <= qhi + 1e-12
    if g[0] > 0:
        t = sig.first_root(0.5)
        crossings = np.nonzero(g <= 0)[0]
        if crossings.size == 0:
            assert t is None
        else:
            k = crossings[0]
            exact = brentq(lambda s: a @ flow.propagate(x0, s, v, cache=False) + d, ts[k - 1], ts[k],
                           xtol=1e-16, rtol=1e-15)
            assert t == pytest.approx(exact, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_taylor_bounds_enclose_the_signal(seed):
    """taylor_bounds of g and g' contain the exact (expm-propagated) values on subintervals."""
    M, G, flow, x0, v, a, d, sig, ts, g = _random_signal(seed)
    dg = np.array([M[0] @ flow.propagate(x0, t, v, cache=False) + G[0] @ v for t in ts])   # g' = x1'
    for lo_i, hi_i in [(0, 4000), (0, 40), (100, 180), (2000, 2001), (3990, 4000)]:
        for s, vals in ((sig, g), (sig.derivative(), dg)):
            lo, hi = s.taylor_bounds(ts[lo_i], ts[hi_i])
            seg = vals[lo_i:hi_i + 1]
            tol = 1e-10 * max(1.0, np.abs(vals).max())
            assert lo <= seg.min() + tol and seg.max() <= hi + tol


def _cancelling_signal(scale):
    """g = d - x1(t) from rest with the input scaled: g(0) = d = 1e-3 while its modal
    terms are ~ scale (they cancel at t = 0 in every order below the relative degree 2)."""
    M = np.array([[0.0, 1.0, 0.0], [-400.0, -2.0, 30.0], [0.0, -3.0, -8.0]])
    G = np.array([[0.0], [1.0], [0.5]])
    flow = AffineFlow(M, G)
    a = np.array([-1.0, 0.0, 0.0])
    return flow, a, flow.signal_map(a).signal([0.0] * 3, [scale], 1e-3)


@pytest.mark.parametrize("scale", [1.0, 1e4, 1e8, 1e12])
def test_first_root_work_does_not_grow_with_magnitude(scale):
    """Regression: the term-wise modal bounds alone needed ~ scale^0.6 intervals for such a
    signal (and did not end for the controller at r = 1e10); with the Taylor bounds the
    work stays small, and the root is the first one to the accuracy the modal form's
    rounding allows (relative noise eps * sum|terms| / g(0): 1e-15 at scale 1, 1e-3 at 1e12)."""
    flow, a, sig = _cancelling_signal(scale)
    t = sig.first_root(0.5)
    assert sig.nodes <= 60, sig.nodes
    exact = brentq(lambda s: a @ flow.propagate(np.zeros(3), s, [scale], cache=False) + 1e-3,
                   1e-12, t * 1.5, xtol=1e-300, rtol=1e-15)
    terms = abs(sig.p0) + sum(abs(c) for _lk, c in sig.ex) + sum(abs(q) * t for _lk, q in sig.ph)
    noise = np.finfo(float).eps * terms / 1e-3
    assert t == pytest.approx(exact, rel=1e-13 + 10.0 * noise)


def test_first_root_work_bound_and_overflow():
    _flow, _a, sig = _cancelling_signal(1e4)
    with pytest.raises(RootSearchError, match="undecided after 2 intervals"):
        sig.first_root(0.5, max_nodes=2)
    assert sig.nodes == 3
    assert sig.first_root(0.5) is not None                       # the default bound suffices
    assert MAX_ROOT_NODES >= 1000
    huge = ModalSignal(0.0, [(-1e200, 1e200)], [])              # its derivatives overflow
    with pytest.raises(RootSearchError, match="overflows"):
        huge.first_root(1.0)
    with pytest.raises(RootSearchError, match="overflows"):
        ModalSignal(math.nan, [], []).first_root(1.0)


def test_modal_signal_with_integrator_and_start_orders():
    """A simple zero eigenvalue is exact (phi1 terms); starts on the boundary are skipped."""
    with pytest.raises(ModalError):                 # a double integrator is defective
        AffineFlow([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]]).signal_map([1.0, 0.0])
    flow = AffineFlow([[0.0, 0.0], [0.0, -3.0]], [[1.0], [1.0]])
    sig = flow.signal_map([1.0, 1.0]).signal([0.0, 0.0], [-1.0], 0.0)   # g = -t - (1 - e^{-3t})/3
    assert sig.value(0.4) == pytest.approx(-0.4 - (1 - math.exp(-1.2)) / 3, rel=1e-14)
    assert sig.first_root(1.0) == 0.0                  # g(0) = 0, decreasing: the root is the start
    assert sig.scaled(-1.0).first_root(1.0, start_order=1) is None      # rising from 0: no root

    # g = (b/w^2)(1 - cos wt) - eps (1 - cos w2 t): g(0) = g'(0) = 0 < g''(0); first root just
    # before 2 pi / w, found when the start is declared second order.
    w, w2, b, eps = 50.0, 3.0, 2.0, 1e-4
    M = np.zeros((4, 4))
    M[0, 1], M[1, 0], M[2, 3], M[3, 2] = 1.0, -w * w, 1.0, -w2 * w2
    G = np.zeros((4, 2))
    G[1, 0], G[3, 1] = 1.0, 1.0
    osc = AffineFlow(M, G)
    a, v = np.array([1.0, 0.0, -1.0, 0.0]), (b, eps * w2 * w2)
    s2 = osc.signal_map(a).signal([0.0] * 4, v, 0.0)
    assert s2.first_root(1.0) == 0.0
    t = s2.first_root(1.0, start_order=2)
    exact = brentq(lambda s: a @ osc.propagate(np.zeros(4), s, v, cache=False),
                   math.pi / w, 2 * math.pi / w, xtol=1e-16, rtol=1e-15)
    assert t == pytest.approx(exact, rel=1e-12)


# ------------------------------------------------------------------ parameters and state
@pytest.mark.parametrize("name,value,match", [
    ("J_m", 0.0, "J_m must be > 0"), ("J_L", -1.0, "J_L must be > 0"), ("K_G", math.nan, "K_G must be finite"),
    ("N_G", -5.0, "N_G must be > 0"), ("T_c", -0.1, "T_c must be >= 0"), ("B_m", -1e-4, "B_m must be >= 0"),
    ("J_m", math.inf, "J_m must be finite"), ("K_G", "x", "K_G must be a real number")])
def test_bad_parameters_are_named(name, value, match):
    with pytest.raises(ValueError, match=match):
        StickSlipServo(**{name: value})
    with pytest.raises(ValueError, match=match):
        validate_servo_parameters(**dict(SERVO_DEFAULTS, **{name: value}))


def test_bad_step_arguments_leave_the_state_unchanged():
    m = StickSlipServo()
    m.step(0.02, 0.0, 1e-3)
    before = m.get_state()
    for args, match in [((math.nan, 0.0, 1e-3), "input u must be finite"),
                        ((0.0, math.inf, 1e-3), "input tau_d must be finite"),
                        ((0.0, 0.0, 0.0), "step size h must be > 0"),
                        ((0.0, 0.0, -1e-3), "step size h must be > 0"),
                        ((0.0, 0.0, math.nan), "step size h must be finite")]:
        with pytest.raises(ValueError, match=match):
            m.step(*args)
        assert m.get_state() == before


def test_state_round_trip_replays_bit_for_bit():
    m = StickSlipServo()
    for k in range(300):
        m.step(0.02 if k < 150 else -0.03, 0.01, 1e-3)
    saved = json.loads(json.dumps(m.get_state()))
    first = [(m.step(-0.01, 0.0, 1e-3), m.x, m.mode, m.tau_f)[1:] for _ in range(200)]
    m.set_state(saved)
    again = [(m.step(-0.01, 0.0, 1e-3), m.x, m.mode, m.tau_f)[1:] for _ in range(200)]
    assert first == again


@pytest.mark.parametrize("params", [{}, {"T_c": 0.0}, {"T_c": 0.0, "B_m": 0.0}, {"B_m": 0.0},
                                    {"T_c": 2.0}], ids=str)
def test_state_round_trips_for_every_parameter_set(params):
    """Regression: with T_c = 0 the slip sign stayed +1 once x2 < 0, so set_state refused
    get_state(). The state is checked after every step of a run with speed reversals
    (sticking too when T_c > 0), and a restored state replays bit for bit."""
    m = StickSlipServo(x0=(0.0, 2.0, 0.0, 0.0), **params)
    twin = StickSlipServo(**params)
    signs = set()
    for k in range(400):
        m.step(0.03 * math.sin(k / 25.0), -0.02 if k % 100 < 50 else 0.04, 1e-3)
        state = json.loads(json.dumps(m.get_state()))
        assert m.mode * m.x[1] >= 0.0 and (m.mode != STUCK or m.x[1] == 0.0)
        twin.set_state(state)                                # accepted, every time
        assert twin.get_state() == state
        signs.add(math.copysign(1.0, m.x[1]) if m.x[1] else 0.0)
    assert {-1.0, 1.0} <= signs                              # the load speed did reverse
    again = [(twin.step(0.01, 0.0, 1e-3), twin.x, twin.mode) for _ in range(50)]
    assert again == [(m.step(0.01, 0.0, 1e-3), m.x, m.mode) for _ in range(50)]


@pytest.mark.parametrize("change,match", [
    ({"mode": 0}, "stuck mode needs x2 == 0"), ({"mode": -1}, "contradicts"), ({"mode": True}, "mode must be"),
    ({"x": [0.0, 1.0, math.nan, 0.0]}, "x3 must be finite"), ({"u": math.inf}, "u must be finite"),
    ({"x": [0.0, 1.0]}, "4 entries"), ({"extra": 1}, "fields must be")])
def test_bad_state_is_rejected_without_change(change, match):
    m = StickSlipServo(x0=(0.0, 1.0, 0.0, 0.0))
    before = m.get_state()
    with pytest.raises(ValueError, match=match):
        m.set_state(dict(before, **change))
    assert m.get_state() == before


# ------------------------------------------------------------------ accuracy vs the event-located reference
SCENARIOS = [
    dict(seed=1, modes={STUCK, SLIP_POS, SLIP_NEG}),
    dict(seed=5, modes={STUCK, SLIP_POS, SLIP_NEG}),
    dict(seed=7, x0=(0.1, -2.0, 1e-5, -150.0), modes={SLIP_POS, SLIP_NEG}),   # reversals only
    dict(seed=10, params={"B_m": 0.0}, modes={STUCK, SLIP_POS, SLIP_NEG}),    # singular slip subsystem
]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: str(s))
def test_model_matches_event_located_reference(scenario):
    """State error <= 1e-8 relative + 1e-12 absolute for h = 1e-5 ... 1e-2, same events."""
    dt, x0, params = 1e-2, scenario.get("x0", (0.0, 0.0, 0.0, 0.0)), scenario.get("params")
    inputs = _random_inputs(scenario["seed"], 40)
    R, ref_events = _reference(inputs, dt, x0, params)
    assert len(ref_events) >= 10                   # the scenario does exercise the friction events
    assert {e[2] for e in ref_events} == scenario["modes"]
    for h in (1e-5, 1e-4, 1e-3, 1e-2):
        X, events = _run_model(inputs, dt, h, x0, params)
        assert np.all(np.abs(X - R) <= 1e-8 * np.abs(R) + 1e-12), h
        assert [e[1:] for e in events] == [e[1:] for e in ref_events], h
        assert np.max(np.abs(np.array([e[0] for e in events]) - [e[0] for e in ref_events])) < 1e-12


def test_step_size_independence():
    inputs = _random_inputs(11, 100)
    X4, _ = _run_model(inputs, 1e-2, 1e-4)
    X2, _ = _run_model(inputs, 1e-2, 1e-2)
    assert np.all(np.abs(X4 - X2) <= 1e-8 * np.abs(X2) + 1e-12)


# ------------------------------------------------------------------ stick, break-away, physics
def test_stuck_load_stays_stuck_below_break_away():
    m = StickSlipServo()
    for _ in range(2000):
        assert m.step(0.0, 0.099, 1e-3) == ()
        assert m.stuck and m.tau_f == -0.099
    assert m.x == (0.0, 0.0, 0.0, 0.0)            # exactly: no creep
    m.step(0.0, 0.1, 1e-3)                        # |F| = T_c: still held
    assert m.stuck and m.x[1] == 0.0


def test_break_away_exactly_above_t_c():
    m = StickSlipServo()
    events = m.step(0.0, 0.1 * (1 + 1e-9), 1e-3)
    assert events == ((0.0, STUCK, SLIP_POS),)
    assert m.mode == SLIP_POS and m.x[1] > 0 and m.tau_f == -0.1


def test_break_away_time_is_located_where_the_driving_torque_reaches_t_c():
    """Motor torque step u: stuck until K_G x3(t) = T_c, inside a step (independent expm + brentq)."""
    u, h = 1.2e-3, 1e-3                            # N_G u = 0.12 > T_c
    m = StickSlipServo()
    events, k = (), 0
    while not events:
        events = m.step(u, 0.0, h)
        k += 1
    (tau, old, new), = events[:1]
    assert (old, new) == (STUCK, SLIP_POS)
    Ms = A0[2:, 2:]
    Ga = np.zeros((3, 3))
    Ga[:2, :2], Ga[:2, 2] = Ms, B[2:, 0] * u

    def F(t):
        return P["K_G"] * (sla.expm(Ga * t)[:2, 2])[0]       # from rest: x3(t)
    t_star = brentq(lambda t: F(t) - P["T_c"], 0.0, k * h, xtol=1e-16)
    assert (k - 1) * h + tau == pytest.approx(t_star, abs=1e-13)
    assert F((k - 1) * h + tau - 1e-6) < P["T_c"]


def test_free_oscillation_conserves_energy_and_momentum():
    """B_m = 0, T_c = 0, u = 0: E = (J_L x2^2 + J_m x4^2 + K_G x3^2)/2 and J_L x2 + N_G J_m x4 are constant."""
    p = dict(B_m=0.0, T_c=0.0)
    m = StickSlipServo(x0=(0.0, 1.0, 0.0, 0.0), **p)

    def E(x):
        return 0.5 * (P["J_L"] * x[1] ** 2 + P["J_m"] * x[3] ** 2 + P["K_G"] * x[2] ** 2)

    def mom(x):
        return P["J_L"] * x[1] + P["N_G"] * P["J_m"] * x[3]
    E0, p0 = E(m.x), mom(m.x)
    for _ in range(2000):
        m.step(0.0, 0.0, 1e-3)
        assert E(m.x) == pytest.approx(E0, rel=1e-11)
        assert mom(m.x) == pytest.approx(p0, rel=1e-11)
    assert abs(m.x[2]) > 1e-6                      # it does oscillate


def test_friction_decelerates_at_t_c_and_dissipates():
    """B_m = 0, u = 0: while slipping, momentum falls at exactly T_c; energy never rises."""
    m = StickSlipServo(x0=(0.0, 1.0, 0.0, 0.0), B_m=0.0)

    def E(x):
        return 0.5 * (P["J_L"] * x[1] ** 2 + P["J_m"] * x[3] ** 2 + P["K_G"] * x[2] ** 2)
    p0, E0 = P["J_L"] * 1.0, E(m.x)
    E_prev, slipping, checked = E0, True, 0
    for k in range(20000):
        events = m.step(0.0, 0.0, 1e-5)
        slipping = slipping and not events
        x = m.x
        if slipping:
            checked += 1
            p = P["J_L"] * x[1] + P["N_G"] * P["J_m"] * x[3]
            assert p == pytest.approx(p0 - P["T_c"] * (k + 1) * 1e-5, rel=1e-12)
        assert E(x) <= E_prev * (1 + 1e-13)
        E_prev = E(x)
    assert checked >= 20 and not slipping          # the first slip phase was checked, then ended
    assert E_prev < 0.9 * E0


def test_linear_plant_equals_zero_order_hold_map():
    """T_c = 0: x_{k+1} = Ad x_k + Bd u_k + Ed tau_k with (Ad, Bd, Ed) from scipy's expm."""
    h = 1e-3
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4], aug[:4, 5] = A0, B[:, 0], EJ
    E = sla.expm(aug * h)
    m = StickSlipServo(T_c=0.0)
    x = np.zeros(4)
    rng = np.random.default_rng(0)
    for _ in range(500):
        u, td = rng.normal() * 0.01, rng.normal() * 0.05
        x = E[:4, :4] @ x + E[:4, 4] * u + E[:4, 5] * td
        assert m.step(u, td, h) == ()
    assert np.all(np.abs(np.array(m.x) - x) <= 1e-9 * np.abs(x) + 1e-13)
    assert not m.stuck and m.tau_f == 0.0


def test_chattering_guard_raises_and_keeps_state(monkeypatch):
    import plant_fmu.model as model
    m = StickSlipServo()
    before = m.get_state()
    monkeypatch.setattr(model, "MAX_EVENTS_PER_STEP", 0)
    with pytest.raises(StepError, match="friction events in one step"):
        m.step(0.1, 0.0, 1e-3)                      # break-away inside the step: one event too many now
    assert m.get_state() == before
    monkeypatch.setattr(model, "MAX_EVENTS_PER_STEP", 200)
    (tau, old, new), = m.step(0.1, 0.0, 1e-3)
    assert 0.0 < tau < 1e-3 and (old, new) == (STUCK, SLIP_POS)


# ------------------------------------------------------------------ huge inputs: bounded, exact or refused
@pytest.mark.parametrize("u", [1e4, 1e6, 1e10, -1e15])
def test_huge_torque_breaks_away_once_and_matches_reference(u):
    """Regression: from rest, u >= 1e6 N.m was refused as "more than 200 friction events"
    (the break-away located on the modal F(t) puts F on the edge only to ~5e-8 relative at
    1e6; the decision at 1e-12 saw "stuck", the next search "past the edge" at once).
    Now: one break-away, then slip, as the event-located solve_ivp reference; the friction
    band is resolved to the rounding of the driving torque (~ eps N_G |u|), so the
    break-away time to about that relative to T_c, and the state to 1e-8."""
    inputs = [(u, 0.0)] * 3
    X, events = _run_model(inputs, 1e-3, 1e-3)
    s = SLIP_POS if u > 0 else SLIP_NEG
    assert [(old, new) for _t, old, new in events] == [(STUCK, s)]
    ref, ref_events = _reference(inputs, 1e-3)
    assert [(old, new) for _t, old, new in ref_events] == [(STUCK, s)]
    resolution = 1e-14 * P["N_G"] * abs(u) / P["T_c"]          # measured: 9e-16 times that
    assert events[0][0] == pytest.approx(ref_events[0][0], rel=1e-10 + resolution)
    scale = np.abs(ref).max(axis=0)
    assert np.max(np.abs(X - ref) / scale) <= 1e-8


@pytest.mark.parametrize("u, tau_d, params", [
    (1e300, 0.0, {}), (-1e300, 0.0, {}), (0.0, 1e300, {}), (1.7e308, 0.0, {"T_c": 0.0})])
def test_overflowing_inputs_are_step_errors(u, tau_d, params):
    """Finite inputs whose arithmetic overflows: StepError naming them, the state unchanged
    (before, T_c = 0 stored an infinite state silently)."""
    m = StickSlipServo(**params)
    m.step(0.01, 0.0, 1e-3)
    before = m.get_state()
    with pytest.raises(StepError, match="overflow") as info:
        m.step(u, tau_d, 1e-3)
    assert f"u = {u!r}, tau_d = {tau_d!r}, h = 0.001, x = [" in str(info.value)
    assert m.get_state() == before
    m.step(0.01, 0.0, 1e-3)                                  # usable right away
    assert all(math.isfinite(v) for v in m.x)


def test_overflowing_state_is_a_step_error():
    """A finite start state that overflows within the step (hot slip path): refused."""
    m = StickSlipServo(x0=(1.797e308, 1e307, 0.0, 0.0))
    with pytest.raises(StepError, match="overflow"):
        m.step(0.0, 0.0, 1e-3)
    assert m.x == (1.797e308, 1e307, 0.0, 0.0)


def test_search_bound_is_a_step_error(monkeypatch):
    """The per-step bound on the event searches: StepError naming the step, state unchanged.

    No finite input reaches MAX_SEARCH_NODES_PER_STEP (see the tests above), so it is
    lowered here to reach its code path."""
    import plant_fmu.model as model
    m = StickSlipServo()
    before = m.get_state()
    monkeypatch.setattr(model, "MAX_SEARCH_NODES_PER_STEP", 0)
    with pytest.raises(StepError, match=r"could not be located.*u = 0\.1, tau_d = 0\.0, h = 0\.001"):
        m.step(0.1, 0.0, 1e-3)                               # a break-away to locate
    assert m.get_state() == before
    monkeypatch.undo()
    (tau, old, new), = m.step(0.1, 0.0, 1e-3)
    assert (old, new) == (STUCK, SLIP_POS)


def test_too_long_step_is_refused():
    """Beyond MAX_STEP_SIZE the matrix exponential's rounding (~ ||A|| h eps) takes over:
    at h = 1e100 the load angle's coefficient came out 0 instead of 1 (x = 0, silently)."""
    import plant_fmu.model as model
    assert model.MAX_STEP_SIZE == 1e5
    m = StickSlipServo(x0=(0.0, 1.0, 0.0, 0.0))
    before = m.get_state()
    for h in (2e5, 1e100, 1e300):
        with pytest.raises(ValueError, match=re.escape(f"MAX_STEP_SIZE = 100000.0 s")) as info:
            m.step(0.02, 0.0, h)
        assert f"got {h!r}" in str(info.value)
        assert m.get_state() == before
    m.step(0.02, 0.0, 1e5)                      # the longest step ends in the steady slip:
    x1, x2, x3, x4 = m.x                        # K_G x3 = T_c, x4 = N_G x2 = (u - T_c / N_G) / B_m
    # the step is one exponential of the balanced [A0, B, e_J] h: relative rounding
    # eta = u (||X_b h||_1 + 6) ~ 6e-9 at h = 1e5 (numerics_support), on x4 magnified by the
    # cancellation (|u| + T_c/N_G) / |u - T_c/N_G| of its two inputs; twice that where two
    # computed states are compared (x2 against x4)
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4], aug[:4, 5] = A0, B[:, 0], EJ
    rel = eta(aug * 1e5, 6) * (0.02 + P["T_c"] / P["N_G"]) / abs(0.02 - P["T_c"] / P["N_G"])
    assert x4 == pytest.approx((0.02 - P["T_c"] / P["N_G"]) / P["B_m"], rel=rel)
    assert x2 == pytest.approx(x4 / P["N_G"], rel=2 * rel) and P["K_G"] * x3 == pytest.approx(P["T_c"], rel=rel)
    assert x1 == pytest.approx(x2 * 1e5, rel=1e-3)

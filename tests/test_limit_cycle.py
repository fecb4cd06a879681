"""Hunting predicted by the describing-function method (design.limit_cycle), checked by exact stick-slip runs.

The simulations are qlqg.studies.hunting.simulate_loop: StickSlipServo (exact stick-slip) with the
Compensator at h = 1e-3 s, the coupling as qlqg.cosim.reference's; 60 s from a 1 deg step, the last
30 s measured. Agreement on the paper's servo (T_c = 0.1 N.m), predicted / simulated:

* PID A (K_p 0.18, K_i 5.5, K_d 0.11, T_f 0.05; load stuck 0.8 % of the time): frequency 1.002,
  x1 fundamental 1.13, x1 half peak-to-peak 1.07, x2 fundamental 1.13;
* PID B (K_p 0.18, K_i 0.9, K_d 0.074, T_f 0.2; stuck 21 %): frequency 0.923, x1 fundamental
  0.754, x1 half peak-to-peak 0.849, x2 fundamental 0.70;
* PID A with a saturating phi in the compensator (two nonlinearities; stuck 1.8 %): frequency
  1.016, x1 fundamental 1.25, x1 half peak-to-peak 0.99, x2 fundamental 1.27.

A scan of 23 filtered PIDs (crossover 5 and 10 rad/s, T_f 0.05 ... 0.2 s, K_i at 1.5 ... 3 times
K_p / (2 T_f), where the low-frequency proportional gain turns negative) that the method says hunt:
where the load is stuck less than 30 % of the time (6 cases), frequency within 8 % and x1
fundamental within a factor 0.75 ... 1.79 (the 1.79 on a loop whose linear part is barely stable,
largest real part -0.02 1/s, so that G_f grazes the negative real axis). The tolerances below
(frequency 15 %, amplitudes a factor 1.5) bound the three cases tested with margin. Where the load
is stuck for most of the cycle the sinusoid does not describe x2 and the method over-predicts (11
cases stuck 30 ... 80 %: x1 by factors 1.2 ... 13, frequency 1.0 ... 3.8 times; 6 cases stuck over
80 % showed fewer than 3 periods in 30 s): the tests assert the stuck fraction, the method's
condition of validity, along with the agreement.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.integrate import quad

import design
from controller_fmu.model import compensator_from_design
from controller_fmu.piecewise import OddPiecewiseLinear
from design.limit_cycle import (LimitCyclePrediction, compensator_parts, coulomb_df, friction_loop,
                                pid_compensator, predict_limit_cycles, quasi_linear_matrix, sinusoidal_df)
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices
from qlqg.studies.hunting import measure_limit_cycle, simulate_loop

STEP = math.radians(1.0)


@pytest.fixture(scope="module")
def design_dict():
    return design.design_to_dict(design.design(specs=False))


def _with_integrator(comp, k_i):
    """A 5-state integral compensator: the 4-state one with xi' = y - r and u = -G z - k_i xi."""
    _A0, B, _C, _c, _e = servo_matrices(**{k: SERVO_DEFAULTS[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")})
    M = np.zeros((5, 5))
    M[:4, :4] = comp.M
    M[:4, 4] = -B[:, 0] * k_i
    return (M, np.append(comp.H, 1.0), np.append(comp.c_f, 0.0), np.append(comp.e_f, 0.0),
            np.append(comp.G, k_i), comp.phi)


# --------------------------------------------------------------------------- describing functions
def test_sinusoidal_df_is_exact_for_a_piecewise_linear_phi(design_dict):
    phi = compensator_from_design(design_dict, "qlqg").phi          # the IRIDF table, relay-like
    x_max = float(phi.boundaries[-1])
    b = np.array([0.3, 0.99, 1.0, 1.01, 2.0, 10.0, 1e3]) * x_max
    for bk, N in zip(b, sinusoidal_df(phi, b)):
        ref = 4.0 / (math.pi * bk) * quad(lambda t: phi(bk * math.sin(t)) * math.sin(t), 0.0, math.pi / 2,
                                          points=[math.asin(min(1.0, x / bk)) for x in phi.boundaries if x > 0],
                                          epsabs=0.0, epsrel=1e-13)[0]
        assert N == pytest.approx(ref, rel=1e-11)
    assert sinusoidal_df(phi, 0.5 * x_max) == pytest.approx(float(phi.slopes[phi.segment(0.0)]), rel=1e-13)
    relay_height = float(phi(2 * x_max))
    assert sinusoidal_df(phi, 1e6 * x_max) == pytest.approx(4 * relay_height / (math.pi * 1e6 * x_max), rel=1e-6)
    assert sinusoidal_df(OddPiecewiseLinear.linear(2.5), 0.7) == pytest.approx(2.5, rel=1e-14)
    assert coulomb_df(0.2, 0.1) == pytest.approx(4 * 0.1 / (math.pi * 0.2), rel=1e-15)


def test_pid_compensator_is_the_filtered_pid():
    K_p, K_i, K_d, T_f = 0.18, 5.5, 0.11, 0.05
    c = pid_compensator(K_p, K_i, K_d, T_f)
    for w in (0.3, 6.0, 200.0):
        s = 1j * w
        K = c.G_out @ np.linalg.solve(s * np.eye(3) - c.M, c.H_in)    # u = -K(s) (y - r)
        assert K == pytest.approx((K_d * s ** 2 + K_p * s + K_i) / (s * (T_f * s + 1) ** 2), rel=1e-12)


# --------------------------------------------------------------------------- (1) built to hunt
@pytest.mark.parametrize("gains, stuck_max", [((0.18, 5.5, 0.11, 0.05), 0.05), ((0.18, 0.9, 0.074, 0.2), 0.3)],
                         ids=["PID-A", "PID-B"])
def test_a_pid_with_high_integral_gain_hunts_as_predicted(gains, stuck_max):
    comp = pid_compensator(*gains)
    pred = predict_limit_cycles(comp)
    assert pred.hunting and pred.reason.startswith("hunting")
    (cycle,) = pred.stable_cycles
    assert cycle.growth_rate < 0.0 and cycle.others_max_real < 0.0
    # harmonic balance holds: the quasi-linear loop has the pair +-j omega
    lam = np.linalg.eigvals(quasi_linear_matrix(comp, cycle.N_p, cycle.N_c))
    assert np.min(np.abs(lam - 1j * cycle.omega)) < 1e-8 * cycle.omega
    G_f, _ratio = friction_loop(comp, cycle.omega, N_c=cycle.N_c)
    assert 1.0 + cycle.N_p * G_f[0] == pytest.approx(0.0, abs=1e-9)
    assert cycle.amplitude_x1 == pytest.approx(cycle.amplitude_x2 / cycle.omega, rel=1e-15)

    run = simulate_loop(comp, r=STEP, stop_time=60.0)
    m = measure_limit_cycle(run, window=30.0)
    assert m.hunting and m.n_periods >= 10 and m.period_spread < 0.01       # a steady cycle
    assert m.stuck_fraction < stuck_max                                      # mostly sliding
    assert m.mean_x1 == pytest.approx(STEP, rel=0.02)                        # around the target
    assert cycle.omega / m.omega == pytest.approx(1.0, abs=0.15)
    assert 1 / 1.5 < cycle.amplitude_x1 / m.fundamental_x1 < 1.5
    assert 1 / 1.5 < cycle.amplitude_x1 / m.amplitude_x1 < 1.5
    assert 1 / 1.5 < cycle.amplitude_x2 / m.fundamental_x2 < 1.5


def _pid_through_phi(beta):
    """PID A with its filter's w2 term moved into phi, saturated beyond |w2| = beta (nonlinear phi)."""
    A = pid_compensator(0.18, 5.5, 0.11, 0.05)
    a1 = -A.M[2, 1]
    M = A.M.copy()
    M[2, 1] = 0.0
    phi = OddPiecewiseLinear.from_table([0.0, beta], [0.0, a1 * beta])
    return (M, A.H_in, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), A.G_out, phi)


def test_a_nonlinear_phi_moves_the_cycle_as_predicted():
    """Harmonic balance with two nonlinearities: the friction and a saturating phi in the compensator."""
    unsaturated = predict_limit_cycles(_pid_through_phi(1e-3)).stable_cycles[0]     # b << 1e-3: linear
    plain = predict_limit_cycles(pid_compensator(0.18, 5.5, 0.11, 0.05)).stable_cycles[0]
    assert unsaturated.omega == pytest.approx(plain.omega, rel=1e-9)
    assert unsaturated.amplitude_x2 == pytest.approx(plain.amplitude_x2, rel=1e-9)
    comp = _pid_through_phi(3e-5)                                                  # b ~ 2 beta
    (cycle,) = predict_limit_cycles(comp).stable_cycles
    assert cycle.amplitude_v > 1.5 * 3e-5 and cycle.N_c == pytest.approx(sinusoidal_df(comp[5], cycle.amplitude_v))
    assert cycle.amplitude_x1 < 0.5 * plain.amplitude_x1                           # the saturation shrinks it
    run = simulate_loop(comp, r=STEP, stop_time=60.0)
    m = measure_limit_cycle(run, window=30.0)
    assert m.hunting and m.n_periods >= 10 and m.stuck_fraction < 0.05
    assert cycle.omega / m.omega == pytest.approx(1.0, abs=0.15)
    assert 1 / 1.5 < cycle.amplitude_x1 / m.fundamental_x1 < 1.5
    w_v = run["w_v"][run["time"] >= 30.0]
    assert 1 / 1.5 < cycle.amplitude_v / (0.5 * np.ptp(w_v)) < 1.5


def test_an_unstable_cycle_is_the_threshold_between_settling_and_divergence(design_dict):
    """LQG/LTR with a too-high integral gain: Loeb's criterion says the one cycle is unstable."""
    comp = _with_integrator(compensator_from_design(design_dict, "lqg"), 1000.0)
    pred = predict_limit_cycles(comp)
    assert not pred.hunting and pred.reason.startswith("none stable")
    (cycle,) = pred.cycles
    assert not cycle.stable and cycle.growth_rate > 0.0
    # a rigid motion of the load below the threshold speed settles; above it, the loop diverges
    below, above = 0.3 * cycle.amplitude_x2, 3.0 * cycle.amplitude_x2
    run = simulate_loop(comp, x0=(0.0, below, 0.0, 100.0 * below), stop_time=3.0)
    assert np.max(np.abs(run["x1"][-500:])) < 1e-9
    run = simulate_loop(comp, x0=(0.0, above, 0.0, 100.0 * above), stop_time=3.0)
    assert np.max(np.abs(run["x2"][-500:])) > 100.0 * above


# --------------------------------------------------------------------------- (2) no limit cycle
@pytest.mark.parametrize("k_i", [None, 30.0], ids=["LQG/LTR", "LQG/LTR+integrator"])
def test_a_loop_predicted_not_to_hunt_settles(design_dict, k_i):
    comp = compensator_from_design(design_dict, "lqg")
    if k_i is not None:
        comp = _with_integrator(comp, k_i)
    pred = predict_limit_cycles(comp)
    assert isinstance(pred, LimitCyclePrediction)
    assert pred.cycles == () and not pred.hunting
    # the load all but held (N_p up to 1e8) leaves a mode at 0 within the eigenvalues' rounding
    assert "never reaches -180 deg" in pred.reason and "unstable" not in pred.reason
    assert "stable at every amplitude" in pred.reason or "marginal (within rounding)" in pred.reason
    run = simulate_loop(comp, r=STEP, stop_time=15.0)
    m = measure_limit_cycle(run, window=5.0)
    assert not m.hunting and m.amplitude_x1 < 1e-9
    if k_i is None:                                       # stuck for good inside the dead band
        assert m.stuck_fraction == 1.0
    else:                                                 # integral action: at the target (creeping
        assert abs(run["x1"][-1] - STEP) < 1e-9           # by rounding-level slips)


def test_the_nonlinear_path_agrees_with_the_linear_one(design_dict):
    """A phi with three segments of one slope takes the quadratic-in-N_c path; same cycle."""
    M, H, c_c, e_c, G, _phi = _with_integrator(compensator_from_design(design_dict, "lqg"), 1000.0)
    lin = predict_limit_cycles((M, H, c_c, e_c, G, OddPiecewiseLinear.linear(1.0)))
    seg = predict_limit_cycles((M, H, c_c, e_c, G, OddPiecewiseLinear([-1e-3, 1e-3], [1.0] * 3, [0.0] * 3)))
    (a,), (b,) = lin.cycles, seg.cycles
    assert b.omega == pytest.approx(a.omega, rel=1e-9) and b.amplitude_x2 == pytest.approx(a.amplitude_x2, rel=1e-9)
    assert b.amplitude_v == pytest.approx(a.amplitude_v, rel=1e-9) and b.stable == a.stable


def test_the_qlqg_compensators_are_accepted(design_dict):
    for comp in (compensator_from_design(design_dict, "qlqg"),
                 _with_integrator(compensator_from_design(design_dict, "qlqg"), 30.0)):
        pred = predict_limit_cycles(comp)
        assert pred.reason.startswith("none") and pred.T_c == SERVO_DEFAULTS["T_c"]


def test_no_friction_no_cycle():
    pred = predict_limit_cycles(pid_compensator(0.18, 5.5, 0.11, 0.05), {"T_c": 0.0})
    assert pred.cycles == () and "no friction" in pred.reason


# --------------------------------------------------------------------------- (3) bad input
def test_bad_input_is_refused_naming_it():
    good = pid_compensator(0.18, 5.5, 0.11, 0.05)
    M, H, c_c, e_c, G, phi = good.M, good.H_in, good.c_c, good.e_c, good.G_out, good.phi
    with pytest.raises(ValueError, match="G_out must have 3 entries"):
        compensator_parts((M, H, c_c, e_c, np.ones(4), phi))
    with pytest.raises(ValueError, match="M must be a square matrix"):
        compensator_parts((np.ones((3, 2)), H, c_c, e_c, G, phi))
    with pytest.raises(ValueError, match="H_in must be finite"):
        compensator_parts((M, [0.0, np.nan, 1.0], c_c, e_c, G, phi))
    with pytest.raises(ValueError, match="phi must be odd"):
        compensator_parts((M, H, c_c, e_c, G, OddPiecewiseLinear([0.5], [1.0, 0.0], [0.0, 0.5])))
    with pytest.raises(ValueError, match="phi must be a controller_fmu"):
        compensator_parts((M, H, c_c, e_c, G, lambda v: v))
    with pytest.raises(ValueError, match="six items"):
        compensator_parts((M, H, c_c))
    with pytest.raises(ValueError, match="T_f must be finite and > 0"):
        pid_compensator(0.18, 5.5, 0.11, 0.0)
    with pytest.raises(ValueError, match="K_i must be finite and >= 0"):
        pid_compensator(0.18, -1.0, 0.11, 0.05)
    with pytest.raises(ValueError, match="parameter J_L must be > 0"):
        predict_limit_cycles(good, {"J_L": -1.0})
    with pytest.raises(ValueError, match="unknown plant parameter 'T_s'"):
        predict_limit_cycles(good, {"T_s": 0.2})
    with pytest.raises(ValueError, match="omega_range"):
        predict_limit_cycles(good, omega_range=(10.0, 1.0))
    with pytest.raises(ValueError, match="points_per_decade"):
        predict_limit_cycles(good, points_per_decade=3)
    with pytest.raises(ValueError, match="amplitude a must be finite and > 0"):
        coulomb_df(0.0, 0.1)
    with pytest.raises(ValueError, match="T_c must be finite and >= 0"):
        coulomb_df(1.0, -0.1)
    with pytest.raises(ValueError, match="amplitude b must be finite and > 0"):
        sinusoidal_df(phi, [1.0, -2.0])
    with pytest.raises(ValueError, match="omega must be finite frequencies > 0"):
        friction_loop(good, [1.0, 0.0])
    with pytest.raises(ValueError, match="N_p must be a finite number"):
        quasi_linear_matrix(good, math.inf, 0.0)
    with pytest.raises(ValueError, match="h must be a positive finite number"):
        simulate_loop(good, h=0.0)
    with pytest.raises(ValueError, match="multiple of h"):
        simulate_loop(good, stop_time=1.0005, h=1e-3)
    run = simulate_loop(good, r=STEP, stop_time=0.5)
    with pytest.raises(ValueError, match="window=1.0 s is longer than the run"):
        measure_limit_cycle(run, window=1.0)
    with pytest.raises(ValueError, match="min_periods must be an integer >= 1"):
        measure_limit_cycle(run, window=0.2, min_periods=0)
    with pytest.raises(ValueError, match="structured array with fields"):
        measure_limit_cycle(np.zeros(10), window=0.2)


# --------------------------------------------------------------------------- (3) stability beyond rounding
#: The precision stage of issue 27's corpus, and the PID baseline its run tuned (ControllerPID.fmu).
STAGE = {"J_m": 2e-6, "B_m": 5e-6, "N_G": 8.0, "K_G": 1500.0, "J_L": 2e-3, "T_c": 0.02}
STAGE_PID = (0.01182972427537771, 0.03056692853908055, 0.002673537803443232, 0.009675264117764665)


def _numbers_after(text, words):
    return [float(m) for m in re.findall(re.escape(words) + r" ([-+0-9.e]+)", text)]


def test_a_largest_real_part_within_rounding_is_marginal_not_a_divergence():
    """Stage: "the quasi-linear loop is unstable at some amplitude (largest real part 3.42e-07 1/s):
    a divergence" of a PID loop whose largest real part lies within its eigenvalues' rounding."""
    from design.gate import loop_abscissa

    comp = pid_compensator(*STAGE_PID)
    re_max, tol = loop_abscissa(quasi_linear_matrix(comp, 1e8, 0.0, STAGE))   # the load all but held
    assert 0.0 < re_max <= tol                                               # the contradicting case
    reason = predict_limit_cycles(comp, STAGE).reason
    assert "divergence" not in reason.replace("neither a divergence", "") and "unstable" not in reason
    assert "marginal (within rounding)" in reason
    (re_said,), (tol_said,) = _numbers_after(reason, "largest real part"), _numbers_after(reason, "rounding there")
    assert 0.0 < re_said <= tol_said


def test_the_loop_state_is_judged_against_each_loops_rounding():
    """The stiff servo's LQG/LTR: largest real part 1.03e-06 1/s against its rounding 1.35e-06 1/s."""
    from design.limit_cycle import _abscissa_state, _loop_tail

    stiff = [(1.03e-6, 1.35e-6, 1e8, 0.0), (-20.5, 1.35e-6, 0.0, 0.0)]
    assert _abscissa_state(stiff)[0] == "marginal"
    assert _abscissa_state([(-20.5, 1e-6, 0.0, 0.0), (-1e-7, 1e-6, 1.0, 0.0)])[:2] == ("marginal", -1e-7)
    assert _abscissa_state([(-20.5, 1e-6, 0.0, 0.0), (-3.0, 1e-6, 1.0, 0.0)])[:2] == ("stable", -3.0)
    state = _abscissa_state([(14.1, 1e-8, 0.0, 0.0), (2e-6, 1e-6, 1.0, 0.0), (1e-6, 1e-5, 2.0, 0.0)])
    assert state[:3] == ("unstable", 14.1, 1e-8)
    assert "a divergence, not a limit cycle" in _loop_tail(*state, True)
    tail = _loop_tail(*_abscissa_state(stiff), True)
    assert "marginal (within rounding)" in tail and "divergence, not" not in tail and "1.03e-06" in tail


def test_a_cycle_whose_growth_is_within_its_rounding_is_marginal():
    """Loeb's growth rate is a difference of two real parts over 2 GROWTH_STEP: judged beyond that rounding."""
    from design.limit_cycle import GROWTH_STEP, LimitCycle, _none_stable

    def cycle(growth, others, rounding=1e-6):
        return LimitCycle(0.1, 0.01, 10.0, 0.628, 0.0, 1.0, 0.0, growth, others,
                          growth < -rounding / GROWTH_STEP and others <= rounding, rounding)

    assert cycle(0.5 * 1e-6 / GROWTH_STEP, -1.0).marginal                 # within the growth's rounding
    assert cycle(-2e-6 / GROWTH_STEP, 0.5e-6).stable                      # another eigenvalue within rounding
    assert cycle(2e-6 / GROWTH_STEP, -1.0).unstable and cycle(-1.0, 2e-6).unstable
    text = _none_stable([cycle(2e-6 / GROWTH_STEP, -1.0), cycle(0.0, -1.0)])
    assert "(marginal)" in text and text.count("(marginal)") == 1 and "not judged" in text
    assert "marginal" not in _none_stable([cycle(1.0, -1.0)])

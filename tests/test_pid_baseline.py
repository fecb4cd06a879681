"""The PID baseline (design.pid, controller_fmu.pid): its tuning rule measured, and its loop on the
linear plant (T_c = 0) against a hand calculation.

The hand calculation: the continuous loop C(s) P(s) of python-control, corrected for the
co-simulation's sampling to first order in h. Jacobi coupling at h with the inputs held:
the controller integrates r(t_k), y(t_k) over [t_k, t_k+1] and gives u at t_k+1 (from its
state there and the held e_k), which the plant holds over [t_k+1, t_k+2]. Relative to the
continuous signals a held sample lags by h/2 on average, so

* the dynamic part C(s) - D of the PID (D = Kp + Kd/T_f its feedthrough) sees a
  continuous input with a delay h (h/2 input hold, h/2 output hold) and the
  feedthrough D a delay 3h/2 (the sample of t_k acts over [t_k+1, t_k+2]);
* a step command r, held exactly, only the output hold: h/2 and h;
* the feed-forward's velocity v_r = (r - r_f)/T_r, computed at t_k+1 from the held r(t_k) and
  the state r_f(t_k+1): its r term lags 3h/2, its r_f term (driven by the held r) h.

So the co-simulated loop is the continuous loop with these delays (Pade order 2) up to
O(h^2); the tolerance of the comparison is 5 % of the first-order sampling effect itself,
``|y_cosim - y_model| <= 0.05 |y_model - y_continuous|`` (measured at h = 1e-3: 1.2 % for the
step, 1.9 % for the sine; both quarter at h/2: the rest is second order). A peak of a signal moves by at most the
sup-norm of a change, so the metrics follow from the same bound.
"""
import math

import control as ct
import numpy as np
import pytest

import design
from qlqg.cosim.metrics import step_metrics
from design.pid import RULE, PIDTuning, linear_plant_ss, pid_baseline, pid_tf
from controller_fmu.pid import PARAMETERS, PID, pid_from_tuning
from plant_fmu.model import SERVO_DEFAULTS, StickSlipServo

W_C = 11.18            # the QLQG/LTR design's crossover for the paper's servo (Design.tfl.crossover_rad_s)
H = 1e-3


@pytest.fixture(scope="module")
def servo():
    return design.servo_plant()


@pytest.fixture(scope="module")
def tuning(servo):
    return pid_baseline(servo, W_C)


# ---------------------------------------------------------------- the rule
def test_the_rule_gives_its_crossover_and_phase_margin_measured(servo, tuning):
    P = linear_plant_ss(servo)
    L = pid_tf(tuning) * P
    gm, pm, w_pc, w_gc = ct.margin(L)
    assert w_gc == pytest.approx(W_C, rel=1e-9)
    assert pm == pytest.approx(60.0, abs=1e-6)
    # the same at w_c from the frequency response itself: |L| = 1, arg L = -120 deg
    Lc = complex(np.asarray(ct.frequency_response(L, [W_C]).complex).ravel()[0])
    assert abs(Lc) == pytest.approx(1.0, rel=1e-12)
    assert math.degrees(np.angle(Lc)) == pytest.approx(-120.0, abs=1e-9)
    # one crossing: |L| < 1 everywhere above w_c (the gear resonance at ~427 rad/s included)
    w = np.logspace(math.log10(W_C) + 1e-3, 5, 20000)
    assert np.max(np.abs(np.asarray(ct.frequency_response(L, w).complex).ravel())) < 1.0
    assert gm == pytest.approx(tuning.measured_gain_margin) and gm > 2.0       # 5.47 at the resonance
    assert 300 < w_pc < 600
    assert np.all(ct.feedback(L, 1).poles().real < 0)
    # the rule's stated ratios and the feed-forward level T_c / N_G
    assert tuning.Ki == pytest.approx(tuning.Kp * W_C / 4.0, rel=1e-15)
    assert tuning.T_f == pytest.approx(1.0 / (10.0 * W_C), rel=1e-15)
    assert tuning.T_ff == pytest.approx(SERVO_DEFAULTS["T_c"] / SERVO_DEFAULTS["N_G"], rel=1e-15)
    assert tuning.T_r == pytest.approx(1.0 / W_C) and tuning.v_ff == 1e-3
    assert tuning.velocity_source == "reference"
    assert tuning.to_dict()["rule"] == RULE
    assert (tuning.Kp, tuning.Ki, tuning.Kd) == pytest.approx((0.29265, 0.81795, 0.014558), rel=1e-4)


@pytest.mark.parametrize("w_c, pm", [(9.0, 55.0), (9.0, 65.0), (11.18, 55.0), (11.18, 65.0), (12.0, 60.0)])
def test_the_rule_holds_at_other_crossovers_and_margins(servo, w_c, pm):
    t = pid_baseline(servo, w_c, phase_margin_deg=pm)
    _gm, pm_meas, _w, w_gc = ct.margin(pid_tf(t) * linear_plant_ss(servo))
    assert (w_gc, pm_meas) == pytest.approx((w_c, pm), rel=1e-8)


@pytest.mark.parametrize("kwargs, match", [
    ({"crossover_rad_s": -1.0}, "crossover_rad_s must be > 0, got crossover_rad_s=-1.0"),
    ({"crossover_rad_s": float("nan")}, "crossover_rad_s must be finite"),
    ({"crossover_rad_s": "11"}, "crossover_rad_s must be a number"),
    ({"phase_margin_deg": 95.0}, "phase_margin_deg must be < 90"),
    ({"integral_ratio": 0.5}, "integral_ratio must be > 1"),
    ({"derivative_ratio": 1.0}, "derivative_ratio must be > 1"),
    ({"command_filter_s": 0.0}, "command_filter_s must be > 0"),
    ({"velocity_band_rad_s": -1e-3}, "velocity_band_rad_s must be > 0"),
    ({"derivative_ratio": 20.0}, "crosses 0 dB again above w_c"),      # the gear resonance
    ({"crossover_rad_s": 15.0, "phase_margin_deg": 50.0}, "crosses 0 dB again .* at 42[0-9].* rad/s"),
    # at 3 rad/s the plant's phase is -105 deg: a 45 deg margin needs phase lag, Kd < 0
    ({"crossover_rad_s": 3.0, "phase_margin_deg": 45.0}, "a PID cannot give phase_margin_deg=45 at "
                                                         "crossover_rad_s=3 .* Kd = -0.005628"),
])
def test_bad_arguments_are_refused_naming_them(servo, kwargs, match):
    args = {"crossover_rad_s": W_C, **kwargs}
    with pytest.raises(design.DesignError, match=match):
        pid_baseline(servo, args.pop("crossover_rad_s"), **args)


def test_a_numeric_model_without_the_servos_parameters_is_refused(servo):
    model = design.Plant(servo.A0, servo.B, servo.C, servo.elements)
    with pytest.raises(design.DesignError, match="T_ff = T_c / N_G needs the servo's parameters"):
        pid_baseline(model, W_C)


# ---------------------------------------------------------------- the model
def test_the_model_steps_its_equations_exactly():
    pid = PID(Kp=0.3, Ki=0.8, Kd=0.015, T_f=0.009, T_ff=1e-3, T_r=0.09, v_ff=1e-3, b=1.0)
    x0, r, y, h = (0.01, -0.002, 0.003), 0.05, 0.02, 0.013
    x, (u, u_ff, v_r) = pid.step(x0, r, y, h)
    e = r - y
    assert x[0] == pytest.approx(r + (x0[0] - r) * math.exp(-h / 0.09), rel=1e-15)
    assert x[1] == pytest.approx(x0[1] + h * e, rel=1e-15)
    assert x[2] == pytest.approx(e + (x0[2] - e) * math.exp(-h / 0.009), rel=1e-15)
    assert v_r == pytest.approx((r - x[0]) / 0.09, rel=1e-15)
    assert u_ff == 1e-3                                   # |v_r| > v_ff: the full level
    assert u == pytest.approx(0.3 * e + 0.8 * x[1] + 0.015 / 0.009 * (e - x[2]) + 1e-3, rel=1e-15)
    # two half steps are the step (the flow is exact, not a discretization)
    xa, _ = pid.step(x0, r, y, h / 2)
    xb, out_b = pid.step(xa, r, y, h / 2)
    assert xb == pytest.approx(x, rel=1e-14, abs=1e-18) and out_b[0] == pytest.approx(u, rel=1e-13)
    # the smooth sign: a linear fade inside the band, zero at rest
    assert pid.output((0.05 - 0.5e-3 * 0.09, 0.0, 0.0), 0.05, 0.05)[1] == pytest.approx(0.5e-3)
    assert pid.output((0.05, 0.0, 0.0), 0.05, 0.05) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad, match", [
    ({"Kp": -0.1}, "Kp = -0.1 must be >= 0"), ({"T_f": 0.0}, "T_f = 0.0 must be > 0"),
    ({"Ki": float("nan")}, "Ki = nan must be finite"), ({"v_ff": True}, "v_ff must be a number"),
])
def test_bad_parameters_are_refused_naming_them(tuning, bad, match):
    with pytest.raises(ValueError, match=match):
        PID(**{**tuning.gains(), **bad})


def test_bad_steps_are_refused_and_change_nothing(tuning):
    pid = pid_from_tuning(tuning)
    for r, y, h, match in ((math.nan, 0.0, H, "inputs must be finite"), (0.0, math.inf, H, "inputs"),
                           (0.0, 0.0, 0.0, "h must be finite and > 0"), (0.0, 0.0, -1e-3, "h must"),
                           (1e300, -1e300, 1e10, "overflow")):
        with pytest.raises(ValueError, match=match):
            pid.step((0.0, 0.0, 0.0), r, y, h)


# ---------------------------------------------------------------- the loop on the linear plant
def cosimulate(tuning, r_of_t, stop, h=H, T_c=0.0, **override):
    """The Python PID and the plant model, Jacobi at h on t_k = k h (the master's default)."""
    pid = pid_from_tuning({**tuning.gains(), **override})
    plant = StickSlipServo(**{**SERVO_DEFAULTS, "T_c": T_c})
    n = round(stop / h)
    x, u = (0.0, 0.0, 0.0), 0.0
    y = np.zeros(n + 1)
    for k in range(n):
        x, (u_next, _uff, _vr) = pid.step(x, r_of_t(k * h), y[k], h)
        plant.step(u, 0.0, h)
        u = u_next
        y[k + 1] = plant.x[0]
    return np.arange(n + 1) * h, y


def _pade(tau):
    return ct.ss(ct.tf(*ct.pade(tau, 2)))


def sampled_loop(tuning, P, h, r_delays):
    """(from r, from u_ff) to y of the continuous loop with the sampling delays of the module doc."""
    C = ct.ss(pid_tf(tuning))
    D = tuning.Kp + tuning.Kd / tuning.T_f
    Dss = ct.ss([], [], [], [[D]])

    def path(a_dyn, a_dir):
        return ct.parallel(ct.series(C - D, _pade(a_dyn * h)), ct.series(Dss, _pade(a_dir * h)))

    closed = ct.feedback(ct.ss(P), path(1.0, 1.5))
    return ct.series(path(*r_delays), closed), closed


def test_step_on_the_linear_plant_against_the_hand_calculation(servo, tuning):
    """5 deg step, plant T_c = 0, feed-forward off (T_ff = T_c / N_G = 0 for the linear plant)."""
    A = math.radians(5.0)
    t, y = cosimulate(tuning, lambda _t: A, 3.0, T_ff=0.0, b=1.0)       # the 1-DOF PID on r - y
    P = linear_plant_ss(servo)
    _, y_cont = ct.step_response(ct.feedback(pid_tf(tuning) * P, 1), t)
    from_r, _ = sampled_loop(tuning, P, H, (0.5, 1.0))
    _, y_model = ct.step_response(from_r, t)
    y_cont, y_model, yn = y_cont * 1.0, y_model * 1.0, y / A
    first_order = np.max(np.abs(y_model - y_cont))          # the sampling's effect, ~0.018
    residual = np.max(np.abs(yn - y_model))
    assert 0.01 < first_order < 0.03
    assert residual <= 0.05 * first_order, (residual, first_order)
    m, m_model = step_metrics(t, A, y), step_metrics(t, 1.0, y_model)
    assert abs(m["overshoot_pct"] - m_model["overshoot_pct"]) <= 100 * residual
    assert m["overshoot_pct"] == pytest.approx(22.67, abs=0.05)          # continuous: 21.39 %
    assert abs(m["steady_state_error"]) < 1e-5 and abs(m_model["steady_state_error"]) < 1e-5
    for key in ("settling_time_s", "rise_time_s"):         # grid times: within a step of the model's
        assert abs(m[key] - m_model[key]) <= 2 * H, (key, m[key], m_model[key])


def test_sine_through_reversals_on_the_linear_plant_against_the_hand_calculation(servo, tuning):
    """A slow sine (10 deg, 0.25 Hz) with the feed-forward on: on the linear plant it is a known
    torque of the command (T_ff sat(v_r / v_ff)), and its peak tracking error at each of the four
    velocity reversals equals the hand calculation's within the bound of the module doc."""
    A, f, stop = math.radians(10.0), 0.25, 8.0
    w = 2 * math.pi * f
    t, y = cosimulate(tuning, lambda s: A * math.sin(w * s), stop, b=1.0)
    r = A * np.sin(w * t)
    P = linear_plant_ss(servo)
    # the feed-forward of the continuous command: v_r = s/(T_r s + 1) r, u_ff = T_ff sat(v_r / v_ff)
    _, v_r = ct.forced_response(ct.tf([1.0, 0.0], [tuning.T_r, 1.0]), t, r)
    u_ff = tuning.T_ff * np.clip(v_r / tuning.v_ff, -1.0, 1.0)
    C = pid_tf(tuning)
    _, y_cont = ct.forced_response(ct.feedback(C * P, 1), t, r)
    _, y_cont_ff = ct.forced_response(ct.feedback(P, C), t, u_ff)
    y_cont = y_cont + y_cont_ff
    from_r, closed = sampled_loop(tuning, P, H, (1.0, 1.5))          # r is sampled like y here
    _, y_r = ct.forced_response(from_r, t, r)
    # v_r = (r - r_f) / T_r at t_k+1 from the held r(t_k) and the state r_f(t_k+1), held over the
    # next step: the r term lags 3h/2, r_f (driven by the held r) h; shifted exactly here
    _, r_f = ct.forced_response(ct.tf([1.0], [tuning.T_r, 1.0]), t, r)
    v_model = (A * np.sin(w * (t - 1.5 * H)) - np.interp(t - H, t, r_f, left=0.0)) / tuning.T_r
    v_model[t < 1.5 * H] = 0.0
    _, y_ff = ct.forced_response(closed, t, tuning.T_ff * np.clip(v_model / tuning.v_ff, -1.0, 1.0))
    y_model = y_r + y_ff
    first_order = np.max(np.abs(y_model - y_cont))
    residual = np.max(np.abs(y - y_model))
    assert residual <= 0.05 * first_order, (residual, first_order)
    e, e_model = r - y, r - y_model
    peaks = []
    for k in range(4):                                    # reversals of dr/dt at t = 1, 3, 5, 7 s
        t_rev = (k + 0.5) / (2 * f)
        win = np.abs(t - t_rev) <= 1 / (4 * f)
        peaks.append((np.max(np.abs(e[win])), np.max(np.abs(e_model[win]))))
    for p, p_model in peaks:
        assert abs(p - p_model) <= residual
    # the peaks: 0.56 deg at each reversal once the start has died out (the feed-forward on a plant
    # without friction included)
    assert all(math.degrees(p) == pytest.approx(math.degrees(peaks[-1][0]), abs=0.05) for p, _ in peaks[1:])
    assert 0.05 < math.degrees(peaks[-1][0]) < 1.0


def test_setpoint_weight_zero_step_against_the_hand_calculation(servo, tuning):
    """The default b = 0: the command acts through Ki/s alone (no feedthrough, so only the output
    hold: a delay h/2 on a held step), the loop as before; the same bound as the 1-DOF step."""
    from design.pid import pid_reference_tf

    from dataclasses import replace

    tuning = replace(tuning, b=0.0)
    A = math.radians(5.0)
    t, y = cosimulate(tuning, lambda _t: A, 3.0, T_ff=0.0)
    P = linear_plant_ss(servo)
    C, C_r = pid_tf(tuning), pid_reference_tf(tuning)
    w = np.logspace(-2, 4, 7)            # C_r = Ki (T_f s + 1) / (s (T_f s + 1)) = Ki / s
    assert np.allclose(np.asarray(ct.frequency_response(C_r, w).complex).ravel(), tuning.Ki / (1j * w),
                       rtol=1e-12, atol=0)
    _, y_cont = ct.step_response(ct.series(C_r, ct.feedback(P, C)), t)
    _, closed = sampled_loop(tuning, P, H, (0.5, 1.0))
    _, y_model = ct.step_response(ct.series(ct.ss(C_r), _pade(0.5 * H), closed), t)
    yn = y / A
    first_order = np.max(np.abs(y_model - y_cont))
    residual = np.max(np.abs(yn - y_model))
    assert residual <= 0.05 * first_order, (residual, first_order)
    m, m_model = step_metrics(t, A, y), step_metrics(t, 1.0, y_model)
    assert abs(m["overshoot_pct"] - m_model["overshoot_pct"]) <= 100 * residual
    # the integral's zero is out of the command's path: the 22.7 % of b = 1 is gone
    assert m["overshoot_pct"] < 5.0 and abs(m["steady_state_error"]) < 1e-4


def test_setpoint_weight_rule(servo, tuning):
    """The largest b (to 0.01) whose linear step overshoots by at most 5 %: measured on both sides."""
    from dataclasses import replace
    from design.pid import OVERSHOOT_BAR_PCT, _overshoot

    P = linear_plant_ss(servo)
    assert 0.0 < tuning.b < 1.0
    assert _overshoot(tuning, P, W_C) <= OVERSHOOT_BAR_PCT < _overshoot(replace(tuning, b=tuning.b + 0.02), P, W_C)


def test_setpoint_weight_out_of_range_is_refused(servo, tuning):
    with pytest.raises(ValueError, match=r"PID parameter b = 1.5 must be <= 1"):
        PID(**{**tuning.gains(), "b": 1.5})
    with pytest.raises(design.DesignError, match=r"setpoint_weight must be <= 1, got setpoint_weight=2"):
        pid_baseline(servo, W_C, setpoint_weight=2)


def test_parameters_are_the_fmus(tuning):
    assert PARAMETERS == PIDTuning.PARAMETERS == tuple(tuning.gains())


# --------------------------------------------------------------------------- the box (issue 27)
#: Servos of the box (tests/test_servo_box.py's corpus) where the rule's defaults do not fit.
DAMPED_MOTOR = dict(J_m=1.42e-5, B_m=5.95e-3, N_G=5.95, K_G=3.4e4, J_L=1.94e-3, T_c=1.75e-4)
UNDAMPED_GEAR = dict(J_m=1.69e-4, B_m=0.0, N_G=136.0, K_G=1310.0, J_L=0.0124, T_c=0.026)


def test_a_damped_motor_gets_a_pi_that_measures_as_the_rule_asks():
    # the plant's phase at w_c is -96.7 deg: the PID's lead cannot lower it to -120, a PI's lag can
    d = design.design(design.servo_plant(**DAMPED_MOTOR), specs=False)
    with pytest.raises(design.DesignError, match="Kd >= 0"):
        pid_baseline(d.plant, d.tfl.crossover_rad_s)
    from design.pid import pid_for_design, pid_gate
    t = pid_for_design(d)
    assert t.Kd == 0.0 and t.fallback.startswith("a PI (Kd = 0)") and "Kd >= 0" in t.fallback
    P = linear_plant_ss(d.plant)
    gm, pm, _, wgc = ct.margin(pid_tf(t) * P)                 # measured independently of the rule
    assert wgc == pytest.approx(d.tfl.crossover_rad_s, rel=1e-6) and pm == pytest.approx(60.0, abs=1e-6)
    assert pid_gate(d.plant, t, d.operating_points).ok


def test_a_baseline_no_pid_fits_is_left_out_in_one_named_line(tmp_path):
    # an undamped gear (B_m = 0): every PID of the rule crosses 0 dB again at the resonance
    from qlqg.artefacts.pipeline import PID_ALL, build_all, pid_left_out
    from design.pid import pid_for_design
    d = design.design(design.servo_plant(**UNDAMPED_GEAR), specs=False)
    with pytest.raises(design.DesignError, match="no PID of the rule fits this plant.*resonance"):
        pid_for_design(d)
    assert "no PID of the rule fits" in pid_left_out(d)
    path = design.write_design(d, tmp_path / "design.json")
    out = tmp_path / "b"
    (out / "native").mkdir(parents=True)
    (out / "ControllerPID.fmu").write_bytes(b"an earlier build's")
    lines = []
    built = build_all(path, out, progress=lines.append)
    assert not any(n in built for n in PID_ALL) and "Controller.fmu" in built
    assert [ln for ln in lines if "PID baseline left out" in ln] == [
        ln for ln in lines if "PID" in ln and "left out" in ln] and len([ln for ln in lines if "left out" in ln]) == 1
    assert not (out / "ControllerPID.fmu").exists()          # not an earlier build's, of another design


def test_the_stage_pid_tunes_without_a_scipy_warning():
    # issue 27 item 17: SciPy's BadCoefficients leaked from the loop's transfer-function roots
    import warnings

    from scipy.signal import BadCoefficients

    from design.pid import pid_for_design
    d = design.design(design.servo_plant(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02), specs=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BadCoefficients)
        pid_for_design(d)

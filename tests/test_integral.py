"""Integral action (design.integral): the design, its refusals, and the compensator it ships.

The step metrics here are the Python models' (controller_fmu.model.Compensator and the
stick-slip plant plant_fmu.model.StickSlipServo at the co-simulation's h = 1e-3 with inputs
held over a step, as the FMPy master couples the FMUs); the native SSPs of issue 19's
numbers are co-simulated in tests/test_integral_native.py.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import design
from controller_fmu.model import compensator_from_design, friction_scale
from qlqg.cosim.metrics import step_metrics
from design.integral import INTEGRAL_CROSSOVER_FACTOR, PREFILTER_RATIO, INTEGRAL_ZERO_RATIO
from design.plant import Plant, servo_plant
from plant_fmu.model import SERVO_DEFAULTS, StickSlipServo

H_STEP = 1e-3


def _loop(comp, params, deg, stop=3.0):
    """The loop of comp and the stick-slip plant, Jacobi-coupled at H_STEP (the master's)."""
    plant = StickSlipServo(**params)
    z, u, r = np.zeros(comp.n), 0.0, math.radians(deg)
    n = int(round(stop / H_STEP))
    y = np.empty(n + 1)
    y[0] = 0.0
    for k in range(n):
        yk = plant.x[0]
        plant.step(u, 0.0, H_STEP)
        z, u = comp.step(z, r, yk, H_STEP)
        y[k + 1] = plant.x[0]
    return H_STEP * np.arange(n + 1), y, r


@pytest.fixture(scope="module")
def integral_designs():
    out = {}
    for name, params in (("paper", {}), ("other", {"T_c": 0.25, "J_L": 0.08})):
        d = design.design(servo_plant(**params), integral=True, specs=False)
        out[name] = (d, json.loads(json.dumps(d.to_dict())), dict(SERVO_DEFAULTS, **params))
    return out


def test_integral_design_is_the_augmented_plant(integral_designs):
    d, data, _ = integral_designs["paper"]
    base = design.design(specs=False)
    assert d.plant.n == 5 and d.G.shape == (1, 5) and d.H.shape == (5, 1)
    assert data["model"]["A0"][4] == [1.0, 0.0, 0.0, 0.0, 0.0]       # x_e' = C x
    assert data["model"]["C"] == [[0.0, 0.0, 0.0, 0.0, 1.0]]
    w_c = INTEGRAL_CROSSOVER_FACTOR * base.tfl.crossover_rad_s
    # the TFL crosses where it was asked to (mu_for_crossover solves to 1e-13 in log mu)
    assert d.tfl.crossover_rad_s == pytest.approx(w_c, rel=1e-9)
    assert d.integral["zero_rad_s"] == pytest.approx(INTEGRAL_ZERO_RATIO * w_c, rel=1e-12)
    # (rounded to 16 significant digits, what an FMU's start value holds: 5e-16 relative)
    assert d.integral["prefilter_rad_s"] == pytest.approx(PREFILTER_RATIO * d.integral["zero_rad_s"], rel=1e-12)
    assert d.integral["prefilter_rad_s"] == float(f"{d.integral['prefilter_rad_s']:.16g}")
    assert d.options.rho == 1e-6
    # the target loop is (s + w_I)/s^2: |G_f(j w)| w^2 / |j w + w_I| -> 1/sqrt(mu) ... checked as a
    # shape: at low frequency the TFL rises with two integrators (slope -40 dB/decade)
    from design.tfl import sigma_max
    N = d.plant.N(1.0)
    g1, g2 = sigma_max(N, d.H, d.plant.C, [1e-3, 1e-2])
    assert math.log10(g1 / g2) == pytest.approx(2.0, abs=1e-3)
    # the design round-trips through design.json
    assert design.design_from_dict(data) == d


@pytest.mark.parametrize("servo", ["paper", "other"])
@pytest.mark.parametrize("kind", ["lqg"])
def test_integral_steps_meet_the_issue_numbers(integral_designs, servo, kind):
    """Issue 19's numbers for the integral LQG/LTR compensator, on the Python models (QLQG/LTR's, on
    the native SSPs: tests/test_native_integral_fmu.py)."""
    d, data, params = integral_designs[servo]
    comp = compensator_from_design(data, kind)
    for scale in (1.0, 0.7, 1.3):
        p = dict(params, T_c=params["T_c"] * scale)
        for deg in (0.5, 5.0, 50.0):
            t, y, r = _loop(comp, p, deg)
            m = step_metrics(t, r, y)
            err = abs(y[-1] / r - 1.0)
            last = np.max(np.abs(y[t >= t[-1] - 1.0] / r - 1.0))
            where = f"{servo} {kind} T_c x {scale} {deg} deg: {m}"
            if scale == 1.0:
                assert err <= 0.002 and m["overshoot_pct"] <= 5.0, where
                assert m["settling_time_s"] <= 1.0 and last <= 0.005, where
            else:
                assert m["overshoot_pct"] <= 10.0 and err <= 0.005, where


def test_input_integrating_plant_is_refused():
    """A plant that already integrates at its input: refused with the reason."""
    # a rigid load on a torque integrator: x1' = x2, x2' = x3 / J, x3' = u (row 3 of A0 is zero)
    A0 = [[0, 1, 0], [0, 0, 10.0], [0, 0, 0]]
    plant = Plant(A0, [[0], [0], [2.0]], [[1, 0, 0]],
                  ({"kind": "coulomb", "params": {"T_c": 0.1}, "input_row": [0, 1, 0],
                    "output_col": [0, 1, 0]},))
    with pytest.raises(design.DesignError, match=r"already integrates at its input \(state x3: x3' = 2 u"):
        design.design(plant, integral=True, specs=False)


@pytest.mark.parametrize("options, match", [
    ({"T_c_min": 0.2, "T_c_max": 0.1}, r"T_c_min must not exceed T_c_max, got T_c_min=0.2 > T_c_max=0.1"),
    ({"T_c_min": -0.1, "T_c_max": 0.1}, r"T_c_min must be a finite number >= 0, got T_c_min=-0.1"),
    ({"T_c_min": 0.1, "T_c_max": -1.0}, r"T_c_max must be a finite number >= 0, got T_c_max=-1.0"),
    ({"T_c_min": 0.1}, r"needs both T_c_min and T_c_max, got only T_c_min=0.1"),
    ({"T_c_min": 0.1, "T_c_max": float("nan")}, r"T_c_max must be a finite number >= 0"),
    ({"integral": "yes"}, r"integral must be true or false, got integral='yes'"),
])
def test_bad_options_are_refused_naming_the_key(options, match):
    with pytest.raises(design.DesignError, match=match):
        design.DesignOptions(**options)


def test_friction_range_sets_the_plant_and_the_model_to_its_middle():
    with pytest.warns(design.DesignWarning, match=r"the plant's T_c = 0.1 N.m is replaced by the middle of the "
                                                  r"friction range T_c_min = 0.15 ... T_c_max = 0.35 N.m: T_c = 0.25"):
        d = design.design(T_c_min=0.15, T_c_max=0.35, integral=True, specs=False)
    assert d.plant.parameters["T_c"] == d.plant.elements[0].params["T_c"] == d.T_c_model == 0.25
    assert d.to_dict()["T_c_model"] == 0.25
    assert compensator_from_design(d.to_dict(), "qlqg").friction_scale == 1.0
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")                    # the plant's T_c at the middle: no warning
        design.design(T_c_min=0.07, T_c_max=0.13, specs=False, iridf={"n_points": 12})


def test_T_c_model_scales_the_table():
    d = design.design(integral=True, specs=False)
    data = dict(d.to_dict(), T_c_model=0.07)
    comp = compensator_from_design(data, "qlqg")
    assert comp.friction_scale == pytest.approx(0.7, rel=1e-15)
    x, f = d.nonlinearity[0]
    # the scaled table: phi = 0.7 f at the breakpoints (the segments' own arithmetic, one rounding)
    assert np.allclose(comp.phi(np.asarray(x)), 0.7 * np.asarray(f), rtol=4 * np.finfo(float).eps, atol=0)


def test_friction_scale_refusals():
    assert friction_scale(0.1, 0.1) == 1.0
    with pytest.raises(ValueError, match="T_c_model must be a finite number >= 0"):
        friction_scale(0.1, -1.0)
    with pytest.raises(ValueError, match="the design has T_c = 0"):
        friction_scale(0.0, 0.1)


def test_export_carries_the_integrator(integral_designs):
    """qlqg export's K(s) of an integral design: the FMU's states z[1..5] and x_e, a pole at s = 0,
    and with the servo the loop crosses over where spec 2 of the design says."""
    import control as ct

    from design.export import compensator_ss, export_data

    d, _, params = integral_designs["paper"]
    K = compensator_ss(d, "lqg")
    assert K.nstates == 6 and list(K.state_labels)[-1] == "x_e"
    # the integrator: A's last row is zero, so s = 0 is a pole of K (exactly, not to rounding)
    assert np.all(np.asarray(K.A)[-1] == 0.0)
    plant = servo_plant()
    L = ct.ss(plant.N(d.lqg_ltr.linear_gain), plant.B, plant.C, 0) * K
    _gm, pm, _wg, w_c = ct.margin(L)
    # the same loop, formed the design's way: the augmented plant with the augmented compensator
    from design import analysis
    p = d.plant
    N1 = p.N(d.lqg_ltr.linear_gain)
    specs = analysis.check_specs(analysis.loop(N1, p.B, p.C, d.lqg_ltr.G, d.H))
    assert w_c == pytest.approx(specs["crossover"].value, rel=1e-6) and pm > 45.0
    data = export_data(d)
    assert data["integral"]["prefilter_rad_s"] == d.integral["prefilter_rad_s"]

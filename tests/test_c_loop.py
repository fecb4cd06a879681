"""qlqg.cosim.c_loop: the closed-loop stepper's loops in C, against the Python loop.

The comparison study's Jacobi loops (every controller of section 7: LQG/LTR, QLQG/LTR, QLQG/LTR +
integral and the PID baseline) and the monolithic reference's Heun loop (both compensators, the
integral design's too) run in C where both models have C twins. They must give the Python loop's
friction modes and every state within rounding of it, on the paper's servo and on a stiff one of
the box, with a load disturbance; a loop a C model refuses is the Python loop's, exception and
message included.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import design
from design.pid import loop_crossover, pid_baseline
from qlqg.cosim import c_loop
from qlqg.studies import comparison

#: The stiff servo of the box whose stick-slip hunting the comparison steps (tests/test_c_plant.py's).
STIFF = {"J_m": 1.07e-06, "B_m": 9.88e-07, "N_G": 16.6, "K_G": 5710000.0, "J_L": 0.0411, "T_c": 0.000811}


@pytest.fixture(scope="module")
def controllers():
    """Servo name -> (the comparison's four controllers, the servo's parameters, the design and
    the integral design as design.json dicts)."""
    out = {}
    for name, plant in (("paper", None), ("stiff", design.servo_plant(**STIFF))):
        d = design.design(plant, specs=False)
        d_int = design.design(plant, integral=True, specs=False)
        out[name] = (comparison.controllers(d, d_int, pid_baseline(d.plant, loop_crossover(d))),
                     dict(d.plant.parameters), d.to_dict(), d_int.to_dict())
    return out


def _in_c_or_python(monkeypatch, in_c):
    """record_loop's C path as it is (``in_c``) or turned off; returns the list of whether each
    loop since ran in C."""
    used, real = [], c_loop.record_in_c

    def spy(*args, **kwargs):
        out = real(*args, **kwargs) if in_c else None
        used.append(out is not None)
        return out

    monkeypatch.setattr(c_loop, "record_in_c", spy)
    return used


def _runs(ctrl, params, monkeypatch, in_c):
    """A 5 deg step with a load disturbance from 1 s, and a 50 deg step, in C or in Python;
    asserts that the C loop ran (or did not)."""
    used = _in_c_or_python(monkeypatch, in_c)
    tau = 2.0 * params["T_c"]
    runs = [comparison.simulate_loop(ctrl, params, lambda t: math.radians(5.0), 2.0,
                                     tau_d=lambda t: tau if t >= 1.0 else 0.0),
            comparison.simulate_loop(ctrl, params, lambda t: math.radians(50.0), 1.0)]
    assert used == [in_c, in_c]
    return runs


@pytest.mark.parametrize("servo", ["paper", "stiff"])
@pytest.mark.parametrize("key", ["lqg", "qlqg", "qlqg_integral", "pid"])
def test_the_c_loop_is_the_python_loop_within_rounding(controllers, servo, key, monkeypatch):
    """Every record within 1e-9 of its peak (the rounding measured: about 1e-14 of the step, from
    the controllers' C models, tests/test_native_models.py, and the plant's, tests/test_c_plant.py);
    the command and time grid bit for bit; the same number of load reversals (friction events)."""
    ctrl, params = controllers[servo][:2]
    in_c = _runs(ctrl[key], params, monkeypatch, True)
    in_python = _runs(ctrl[key], params, monkeypatch, False)
    for c, py in zip(in_c, in_python):
        assert np.array_equal(c.t, py.t) and np.array_equal(c.r, py.r)
        for name in ("y", "u", "x2"):
            a, b = getattr(c, name), getattr(py, name)
            assert np.all(np.isfinite(a))
            assert float(np.max(np.abs(a - b))) <= 1e-9 * float(np.max(np.abs(b))), name
        assert _reversals(c.x2) == _reversals(py.x2)


@pytest.mark.parametrize("servo", ["paper", "stiff"])
@pytest.mark.parametrize("kind", ["lqg", "qlqg", "integral"])
def test_the_reference_in_c_is_the_python_reference_within_rounding(controllers, servo, kind, monkeypatch):
    """simulate_reference's Heun loop (every 10th step recorded, the compensator's states as
    columns): the same columns, every one within 1e-9 of its peak, the friction modes equal."""
    from qlqg.cosim.reference import simulate_reference

    data = controllers[servo][3 if kind == "integral" else 2]
    controller = "qlqg" if kind == "integral" else kind
    def run(in_c):
        used = _in_c_or_python(monkeypatch, in_c)
        out = simulate_reference(data, controller, step_deg=5.0, stop_time=0.4).data
        assert used == [in_c]
        return out

    _same_records(run(True), run(False), 401)


def _same_records(c, py, n):
    """The records of a loop in C and in Python: the same columns and ``n`` rows, the same friction
    modes and times, every column within 1e-9 of its peak."""
    assert c.dtype == py.dtype and len(c) == len(py) == n
    assert np.array_equal(c["plant_mode"], py["plant_mode"]) and np.array_equal(c["time"], py["time"])
    for name in py.dtype.names:
        peak = float(np.max(np.abs(py[name])))
        assert float(np.max(np.abs(c[name] - py[name]))) <= 1e-9 * peak, name


@pytest.mark.parametrize("servo", ["paper", "stiff"])
@pytest.mark.parametrize("kind", ["lqg", "qlqg"])
def test_the_hunting_loop_in_c_is_the_python_loop_within_rounding(controllers, servo, kind, monkeypatch):
    """The hunting study's Heun loop of a design's compensator (section 7's limit cycles), given the
    design: in C, every column within 1e-9 of its peak, the friction modes equal; the cycle read off
    it the same."""
    from controller_fmu.model import compensator_from_design
    from qlqg.studies.hunting import measure_limit_cycle, simulate_loop

    params, data = controllers[servo][1], controllers[servo][2]
    comp = compensator_from_design(data, kind)

    def run(in_c):
        used = _in_c_or_python(monkeypatch, True)
        out = simulate_loop(comp, params, r=math.radians(1.0), stop_time=3.0, **({"design": data, "kind": kind}
                                                                                    if in_c else {}))
        assert used == [in_c]
        return out

    c, py = run(True), run(False)
    _same_records(c, py, 3001)
    mc, mpy = measure_limit_cycle(c, window=1.5), measure_limit_cycle(py, window=1.5)
    assert (mc.hunting, mc.n_periods, mc.stuck_fraction, mc.status) == (mpy.hunting, mpy.n_periods,
                                                                         mpy.stuck_fraction, mpy.status)
    assert abs(mc.amplitude_x1 - mpy.amplitude_x1) <= 1e-9 * float(np.max(np.abs(py["x1"])))


def _reversals(x2):
    s = np.sign(x2[np.abs(x2) > 0.0])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def test_a_loop_the_c_models_refuse_is_the_python_loops(controllers):
    """A command that turns NaN mid-run: the C compensator refuses it, and the Python loop then
    raises its own exception, with its own message."""
    ctrl, params = controllers["paper"][:2]
    bad = lambda t: math.nan if t >= 0.5 else 0.1   # noqa: E731
    with pytest.raises(ValueError) as in_c:
        comparison.simulate_loop(ctrl["qlqg"], params, bad, 1.0)
    with pytest.raises(ValueError) as in_python:
        comparison.simulate_loop(comparison._Compensator(ctrl["qlqg"].comp), params, bad, 1.0)   # no C twin
    assert str(in_c.value) == str(in_python.value) and "nan" in str(in_c.value)


def test_c_models_refuse_bad_data_with_its_name():
    """A compensator or PID the C models cannot build: ValueError naming the value (and the
    stepper then keeps to Python)."""
    plant = {"J_m": 1.42e-5, "B_m": 2e-4, "N_G": 100.0, "K_G": 6000.0, "J_L": 0.0426}
    with pytest.raises(ValueError, match="compensator's C model"):
        c_loop.CCompensator(plant, [1.0, 0.0, 0.0, math.nan], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="PID's C model"):
        c_loop.CPID({"Kp": -1.0, "Ki": 0.0, "Kd": 0.0, "T_f": 1e-3, "T_ff": 0.0, "T_r": 1e-2, "v_ff": 1e-3, "b": 1.0})

    class Refusing:
        def c_model(self, state):
            raise ValueError("bad")

    assert c_loop._c_model(Refusing(), np.zeros(4)) is None


def test_the_comparison_says_which_models_its_loops_stepped(monkeypatch):
    """Section 7's sentence is the study's own record (settings["models"]): the C twins where the
    stepper runs the loops in C, the Python models with QLQG_PLANT=python."""
    from qlqg.report.comparison import comparison_lines

    d = design.design(specs=False)

    def said():
        data = comparison.comparison_study(d, None, None, left_out={"qlqg_integral": "not asked", "pid": "not asked"})
        return data["settings"]["models"], next(ln for ln in comparison_lines(data) if "Each loop couples" in ln)

    models, line = said()
    assert models == "c" and "the C twins of the controller's and the plant's" in line
    monkeypatch.setenv("QLQG_PLANT", "python")
    models, line = said()
    assert models == "python" and "Python models" in line and "C twins" not in line

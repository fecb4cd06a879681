"""qlqg.cosim.c_plant: the stick-slip plant stepped by its C twin, against the Python model.

The closed loops of the reference, the comparison and the hunting study run with
:func:`qlqg.cosim.c_plant.make_plant`: every step C's (also the steps with friction events), within
rounding of the Python model with its friction modes. With ``bitwise`` (``QLQG_PLANT=bitwise``)
they must give the Python model's arrays bit for bit, every column, on the paper's servo and on a
stiff servo of the box, with a load disturbance, in every coupling, through stuck and sliding phases. A step the
C model refuses raises the Python model's exception with its text, and changes nothing.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import design
from controller_fmu.model import compensator_from_design
from plant_fmu.model import SERVO_DEFAULTS, StepError, StickSlipServo
from qlqg.cosim import c_plant
from qlqg.cosim.c_plant import CPlant, make_plant
from qlqg.cosim.closed_loop import record_loop

#: A stiff servo of the box, whose stick-slip events cost the Python model minutes in `qlqg run`.
STIFF = {"J_m": 1.07e-06, "B_m": 9.88e-07, "N_G": 16.6, "K_G": 5710000.0, "J_L": 0.0411, "T_c": 0.000811}


@pytest.fixture(scope="module")
def designs():
    """The design of the paper's servo and of the stiff one, as design.json dicts."""
    return {"paper": design.design(specs=False).to_dict(),
            "stiff": design.design(design.servo_plant(**STIFF), specs=False).to_dict()}


def test_the_c_library_is_available_here():
    """zig is a runtime dependency: on Linux x86_64 the C plant must compile and load (no skip)."""
    assert c_plant.library() is not None
    assert isinstance(make_plant(SERVO_DEFAULTS), CPlant)


def _loop(plant, data, kind, coupling, *, deg, stop, h, tau_d=None):
    """A step of ``deg`` on the loop of ``plant`` and the design's ``kind`` compensator."""
    comp = compensator_from_design(data, kind)
    amp, n = math.radians(deg), round(stop / h)
    return record_loop(plant, comp, np.zeros(comp.n), r=lambda t: amp, h=h, n_steps=n, coupling=coupling,
                       time_of=lambda k: k * h, tau_d=tau_d, columns=[f"z{i + 1}" for i in range(comp.n)],
                       values=lambda z: z.tolist())


def _servo(data):
    return {k: data["plant"][k] for k in SERVO_DEFAULTS}


def _assert_identical(a, b):
    assert a.dtype.names == b.dtype.names
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), (name, float(np.max(np.abs(a[name] - b[name]))))


#: (servo, compensator, coupling, step [deg], stop [s], h [s], load disturbance)
CASES = [
    ("paper", "qlqg", "jacobi", 5.0, 2.0, 1e-3, None),
    ("paper", "lqg", "gauss-seidel", 0.5, 2.0, 1e-3, lambda t: 0.15 if t >= 1.0 else 0.0),
    ("paper", "qlqg", "heun", 5.0, 1.0, 1e-4, lambda t: -0.2 if t >= 0.5 else 0.0),
    ("stiff", "qlqg", "jacobi", 0.5, 1.0, 1e-3, None),
    ("stiff", "lqg", "jacobi", 5.0, 0.5, 1e-3, lambda t: 0.0016 if t >= 0.25 else 0.0),
    ("stiff", "qlqg", "heun", 5.0, 0.2, 1e-4, None),
]


@pytest.mark.parametrize("servo,kind,coupling,deg,stop,h,tau_d", CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}-{c[3]:g}deg" + ("-tau_d" if c[6] else "") for c in CASES])
def test_the_loop_with_the_c_plant_is_the_python_loop_bit_for_bit(designs, servo, kind, coupling, deg, stop, h,
                                                                   tau_d):
    data = designs[servo]
    py = _loop(StickSlipServo(**_servo(data)), data, kind, coupling, deg=deg, stop=stop, h=h, tau_d=tau_d)
    c = _loop(CPlant(_servo(data)), data, kind, coupling, deg=deg, stop=stop, h=h, tau_d=tau_d)
    _assert_identical(py, c)


def test_the_bitwise_cases_stick_and_slide(designs):
    """The loops above switch between stuck and sliding (both signs where the load reverses)."""
    data = designs["paper"]
    run = _loop(CPlant(_servo(data)), data, "qlqg", "jacobi", deg=5.0, stop=2.0, h=1e-3)
    assert {0.0, 1.0} <= set(np.unique(run["plant_mode"]))
    data = designs["stiff"]
    run = _loop(CPlant(_servo(data)), data, "qlqg", "jacobi", deg=0.5, stop=1.0, h=1e-3)
    assert {0.0, 1.0, -1.0} <= set(np.unique(run["plant_mode"]))


@pytest.mark.parametrize("servo", ["paper", "stiff"])
def test_every_step_in_c_agrees_within_rounding(designs, servo):
    """``bitwise=False``: the event steps are C's too (their event times from the C modal form):
    the loop within 1e-9 of the step in every state, the same friction modes."""
    data = designs[servo]
    py = _loop(StickSlipServo(**_servo(data)), data, "qlqg", "jacobi", deg=5.0, stop=1.0, h=1e-3)
    c = _loop(CPlant(_servo(data), bitwise=False), data, "qlqg", "jacobi", deg=5.0, stop=1.0, h=1e-3)
    assert np.array_equal(py["plant_mode"], c["plant_mode"])
    for name in ("y", "u", "x2", "x3", "x4"):
        peak = float(np.max(np.abs(py[name])))
        assert float(np.max(np.abs(py[name] - c[name]))) <= 1e-9 * peak, name


def test_the_studies_step_the_c_plant_within_rounding_of_the_python_model(designs, monkeypatch):
    """simulate_reference, the comparison's and the hunting study's loops: with the C plant (the
    default, every step in C) the Python model's friction modes, and every state within 1e-9 of its
    peak (the rounding measured is about 1e-12 of the step, test_every_step_in_c_agrees_within_rounding);
    with QLQG_PLANT=bitwise the Python model's arrays bit for bit."""
    from qlqg.cosim.reference import simulate_reference
    from qlqg.studies import comparison, hunting

    data = designs["stiff"]
    ctrl = comparison.controllers(design.design_from_dict(data), None, None)["qlqg"]

    def runs():
        ref = simulate_reference(data, "qlqg", step_deg=5.0, stop_time=0.3).data
        cmp = comparison.simulate_loop(ctrl, _servo(data), lambda t: 0.05, 1.0,
                                       tau_d=lambda t: 0.002 * (t >= 0.5))
        hunt = hunting.simulate_loop(compensator_from_design(data, "qlqg"), _servo(data), r=0.02, stop_time=1.0)
        cmp = np.array(list(zip(cmp.t, cmp.r, cmp.y, cmp.u, cmp.x2)),
                       dtype=[(n, float) for n in ("time", "r", "y", "u", "x2")])
        return ref, cmp, hunt

    with_c = runs()
    monkeypatch.setenv("QLQG_PLANT", "bitwise")
    bitwise = runs()
    monkeypatch.setitem(c_plant._LIB, "lib", None)
    assert type(make_plant(_servo(data))) is StickSlipServo
    with_python = runs()
    # C's own event steps: not the Python model's bits everywhere
    assert not all(np.array_equal(c[n], py[n]) for c, py in zip(with_c, with_python) for n in py.dtype.names)
    for c, b, py in zip(with_c, bitwise, with_python):
        _assert_identical(b, py)
        for name in py.dtype.names:
            if "mode" in name or name == "stuck":
                assert np.array_equal(c[name], py[name]), name
            else:
                peak = float(np.max(np.abs(py[name])))
                assert float(np.max(np.abs(c[name] - py[name]))) <= 1e-9 * peak, name


@pytest.mark.parametrize("u,tau_d,h", [
    (math.nan, 0.0, 1e-3), (0.0, math.inf, 1e-3), ("x", 0.0, 1e-3), (0.0, 0.0, 0.0), (0.0, 0.0, -1e-3),
    (0.0, 0.0, math.nan), (0.0, 0.0, 1e6), (1e305, 0.0, 1.0),
])
@pytest.mark.parametrize("bitwise", [True, False])
def test_a_refused_step_raises_the_python_models_exception_state_unchanged(u, tau_d, h, bitwise):
    py, c = StickSlipServo(**SERVO_DEFAULTS), CPlant(SERVO_DEFAULTS, bitwise=bitwise)
    c.step(0.3, 0.0, 1e-3)
    py.set_state({"x": list(c.x), "mode": c.mode, "u": 0.3, "tau_d": 0.0})   # the same state, bitwise or not
    before = c.outputs()
    with pytest.raises((ValueError, StepError)) as expected:
        py.step(u, tau_d, h)
    with pytest.raises(type(expected.value)) as got:
        c.step(u, tau_d, h)
    assert str(got.value) == str(expected.value)
    assert c.outputs() == before == py.outputs()
    c.step(0.3, 0.0, 1e-3)                        # and it steps on as the Python model does
    py.step(0.3, 0.0, 1e-3)
    assert c.mode == py.mode
    assert c.x == py.x if bitwise else np.allclose(c.x, py.x, rtol=1e-12, atol=0.0)


def test_bad_parameters_and_states_are_refused_as_by_the_python_model():
    for bad in ({"J_m": -1.0}, {"K_G": 1e300}, {"T_c": math.nan}):
        with pytest.raises(ValueError) as expected:
            StickSlipServo(**dict(SERVO_DEFAULTS, **bad))
        with pytest.raises(ValueError) as got:
            CPlant(dict(SERVO_DEFAULTS, **bad))
        assert str(got.value) == str(expected.value)
    c = CPlant(SERVO_DEFAULTS)
    with pytest.raises(ValueError, match="state x2 must be finite"):
        c.reset((0.0, math.inf, 0.0, 0.0))


def test_a_copy_is_independent_and_outputs_are_the_python_models():
    """The Heun predictor steps a copy: the original stays where it was."""
    py, c = StickSlipServo(**SERVO_DEFAULTS), CPlant(SERVO_DEFAULTS)
    py.reset((0.0, 0.0, 1e-5, 0.0), 0.5, 0.0)
    c.reset((0.0, 0.0, 1e-5, 0.0), 0.5, 0.0)
    assert c.mode == py.mode
    probe = copy.copy(c)
    for _ in range(50):
        probe.step(0.5, 0.0, 1e-3)
        py.step(0.5, 0.0, 1e-3)
    assert c.x == (0.0, 0.0, 1e-5, 0.0) and probe.x == py.x
    assert probe.outputs() == py.outputs() and probe.stuck == py.stuck and probe.tau_f == py.tau_f


def test_qlqg_plant_chooses_how_the_studies_step(monkeypatch):
    assert make_plant(SERVO_DEFAULTS)._bitwise == 0            # every step in C
    monkeypatch.setenv("QLQG_PLANT", "bitwise")
    assert make_plant(SERVO_DEFAULTS)._bitwise == 1
    monkeypatch.setenv("QLQG_PLANT", "c")
    assert make_plant(SERVO_DEFAULTS)._bitwise == 0
    monkeypatch.setenv("QLQG_PLANT", "fortran")
    with pytest.raises(ValueError, match="QLQG_PLANT='fortran' is not one of '', 'c', 'bitwise', 'python'"):
        make_plant(SERVO_DEFAULTS)

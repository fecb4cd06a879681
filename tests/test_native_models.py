"""The C models of the native FMUs against the Python reference models, step by step.

``plant_fmu/plant_model.c`` against ``plant_fmu.model.StickSlipServo`` and
``controller_fmu/controller_model.c`` against ``controller_fmu.model.Compensator``:
the same inputs, the same step sizes, compared after every step within 1e-9 of each
signal's peak; stick and slip events included (the stuck flag must agree exactly).
"""
import json
import math

import numpy as np
import pytest

import design
from controller_fmu.model import SteppingError, compensator_from_design, design_parts
from native_support import ZIG_CC, NativeCompensator, NativeError, NativePlant, compile_models, system_cc
from plant_fmu.model import SERVO_DEFAULTS, StepError, StickSlipServo

P = SERVO_DEFAULTS
RTOL_PEAK = 1e-9


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return compile_models(tmp_path_factory.mktemp("native_models"))


@pytest.fixture(scope="module")
def design_json(tmp_path_factory):
    """A real design.json written by the design library, read back as JSON."""
    path = tmp_path_factory.mktemp("design") / "design.json"
    design.write_design(design.design(specs=False), path)
    return json.loads(path.read_text())


def native_compensator(lib, d, kind, locator="modal"):
    """The C compensator of a design, from the data the controller FMUs carry."""
    parts = design_parts(d, kind)
    nl = d["qlqg_ltr"]["nonlinearity"]
    table = (nl["x"], nl["f"]) if kind == "qlqg" else None
    return NativeCompensator(lib, parts["plant"], parts["G"], parts["H"], table,
                             d["lqg_ltr"]["linear_gain"], locator)


def _compare(rows_py, rows_c, what):
    a, b = np.array(rows_py, float), np.array(rows_c, float)
    peak = np.max(np.abs(a), axis=0)
    err = np.max(np.abs(a - b), axis=0)
    bad = err > RTOL_PEAK * np.maximum(peak, 1e-300)
    assert not bad.any(), f"{what}: C differs from Python by {err} (peaks {peak})"
    return err / np.maximum(peak, 1e-300)


# ------------------------------------------------------------------- plant
@pytest.mark.parametrize("seed", range(8))
def test_plant_random_inputs_with_stick_slip(lib, seed):
    rng = np.random.default_rng(seed)
    h = (1e-3, 1e-2, 3e-3, 0.05)[seed % 4]
    amp = (0.05, 0.2, 0.3, 2.0)[seed % 4]
    params = dict(P) if seed < 6 else dict(P, B_m=0.0, T_c=0.3)
    py, c = StickSlipServo(**params), NativePlant(lib, **params)
    rows_py, rows_c, events, stuck_steps = [], [], 0, 0
    for k in range(1500):
        u = amp * rng.normal() if k % 400 < 100 else 0.0    # pauses: the load sticks
        td = 0.05 * rng.normal() if seed % 2 else 0.0
        events += len(py.step(u, td, h))
        c.step(u, td, h)
        o_py, o_c = py.outputs(), c.outputs()
        assert o_py[5] == o_c[5], f"stuck flag differs at step {k}"
        stuck_steps += o_py[5]
        rows_py.append(o_py[:5])
        rows_c.append(o_c[:5])
    assert events > 20                            # the test exercises the events ...
    if params["B_m"] > 0.0:                       # ... and sticking (undamped: it never rests)
        assert stuck_steps > 10
    _compare(rows_py, rows_c, f"plant seed {seed}")


def test_plant_variable_and_long_steps(lib):
    """Step sizes changing every step, up to 10 s (many events inside one step)."""
    rng = np.random.default_rng(11)
    py, c = StickSlipServo(**P), NativePlant(lib, **P)
    rows_py, rows_c = [], []
    for k in range(400):
        h = (1e-3, 3e-3, 0.05, 1e-3, 1.0, 10.0)[k % 6]
        u, td = 0.1 * rng.normal(), 0.05 * rng.normal()
        py.step(u, td, h)
        c.step(u, td, h)
        assert py.outputs()[5] == c.outputs()[5], k
        rows_py.append(py.outputs()[:5])
        rows_c.append(c.outputs()[:5])
    _compare(rows_py, rows_c, "plant variable steps")


def test_plant_linear_and_initial_modes(lib):
    for params, x0, u0 in ((dict(P, T_c=0.0), (0.0, -1.0, 0.0, 0.0), 0.0),
                           (dict(P), (0.0, 0.0, 2e-5, 0.0), 0.0),      # F = 0.12 > T_c: slips
                           (dict(P), (0.0, 0.0, 1e-5, 0.0), 0.0),      # inside the band: stuck
                           (dict(P), (0.1, 0.5, 0.0, 30.0), 0.0)):
        py, c = StickSlipServo(**params, x0=x0, u0=u0), NativePlant(lib, **params, x0=x0, u0=u0)
        assert py.outputs()[4:] == c.outputs()[4:]
        rows_py, rows_c = [], []
        for k in range(300):
            u = 0.2 * math.sin(0.05 * k)
            py.step(u, 0.0, 1e-3)
            c.step(u, 0.0, 1e-3)
            assert py.outputs()[5] == c.outputs()[5]
            rows_py.append(py.outputs()[:5])
            rows_c.append(c.outputs()[:5])
        _compare(rows_py, rows_c, f"plant {params} x0 = {x0}")


@pytest.mark.parametrize("bad,match", [
    (dict(J_m=-1.0), "J_m must be > 0"), (dict(B_m=-1e-3), "B_m must be >= 0"),
    (dict(K_G=math.nan), "K_G must be finite"), (dict(T_c=-0.1), "T_c must be >= 0"),
])
def test_plant_bad_parameters_named(lib, bad, match):
    with pytest.raises(ValueError, match=match):
        StickSlipServo(**dict(P, **bad))
    with pytest.raises(NativeError, match=match):
        NativePlant(lib, **dict(P, **bad))


@pytest.mark.parametrize("u,tau_d,h,match", [
    (math.nan, 0.0, 1e-3, "input u must be finite"), (0.0, math.inf, 1e-3, "input tau_d must be finite"),
    (0.0, 0.0, 0.0, "h must be > 0"), (0.0, 0.0, -1e-3, "h must be > 0"),
    (0.0, 0.0, math.nan, "h must be"), (0.0, 0.0, 1e6, "MAX_STEP_SIZE"),
])
def test_plant_bad_step_refused_state_unchanged(lib, u, tau_d, h, match):
    py, c = StickSlipServo(**P), NativePlant(lib, **P)
    py.step(0.3, 0.0, 1e-3)
    c.step(0.3, 0.0, 1e-3)
    before = c.outputs()
    with pytest.raises(ValueError, match=match):
        py.step(u, tau_d, h)
    with pytest.raises(NativeError, match=match) as info:
        c.step(u, tau_d, h)
    assert info.value.code == 1 and c.outputs() == before


def test_plant_overflow_refused(lib):
    py, c = StickSlipServo(**P), NativePlant(lib, **P)
    with pytest.raises(StepError):
        py.step(1e305, 0.0, 1.0)
    with pytest.raises(NativeError) as info:
        c.step(1e305, 0.0, 1.0)
    assert info.value.code == 2 and c.x == (0.0,) * 4


# ------------------------------------------------------------------ compensator
@pytest.mark.parametrize("locator", ["modal", "grid"])
@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
def test_compensator_random_inputs(lib, design_json, kind, locator):
    """Random (r, y) sequences, h = 1e-3 then 1e-2: the table's breakpoints are crossed.
    Both exit locators (the modal search, and the grid one for defective segments)."""
    py = compensator_from_design(design_json, kind, locator=locator)
    c = native_compensator(lib, design_json, kind, locator)
    phi = py.phi
    for v in (-1.0, -1e-3, 0.0, 2e-4, 1e-3, 100.0):
        assert c.phi(v) == pytest.approx(phi(v), rel=1e-15, abs=1e-300)
    rng = np.random.default_rng(1)
    z = np.zeros(4)
    rows_py, rows_c, crossings = [], [], 0
    for k in range(3000):
        r = 0.01 * rng.normal() if k % 300 < 200 else 0.0
        y = 0.01 * rng.normal()
        h = 1e-3 if k < 2000 else 1e-2
        z, u = py.step(z, r, y, h)
        crossings += py.last_crossings
        u_c = c.step(r, y, h)
        rows_py.append(list(z) + [u])
        rows_c.append(list(c.z) + [u_c])
    assert crossings > 100 if kind == "qlqg" else crossings == 0
    _compare(rows_py, rows_c, f"compensator {kind}")


@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
def test_compensator_long_steps(lib, design_json, kind):
    """Steps too long for a sample grid (0.3 s to 10 s): exits found by the modal search alone."""
    py = compensator_from_design(design_json, kind)
    c = native_compensator(lib, design_json, kind)
    rng = np.random.default_rng(3)
    z = np.zeros(4)
    rows_py, rows_c = [], []
    for k in range(60):
        h = (0.3, 1.0, 10.0, 1e-3)[k % 4]
        r, y = 0.01 * rng.normal(), 0.01 * rng.normal()
        z, u = py.step(z, r, y, h)
        u_c = c.step(r, y, h)
        rows_py.append(list(z) + [u])
        rows_c.append(list(c.z) + [u_c])
    _compare(rows_py, rows_c, f"long steps {kind}")


def _loop(plant, comp, r, steps=2000, h=1e-3, python=True):
    """The master's zero-order-hold Jacobi coupling of plant and compensator, at model level."""
    z, u, rows = np.zeros(4), 0.0, []
    for _ in range(steps):
        y = plant.x[0]
        plant.step(u, 0.0, h)
        if python:
            z, u = comp.step(z, r, y, h)
        else:
            u = comp.step(r, y, h)
            z = comp.z
        rows.append(list(plant.outputs()[:5]) + list(z) + [u])
    return rows


@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
@pytest.mark.parametrize("amplitude_deg", [0.5, 5.0, 50.0])
def test_six_step_experiments(lib, design_json, kind, amplitude_deg):
    """The paper's six step responses (2 s, h = 1e-3) with C models against Python models."""
    r = math.radians(amplitude_deg)
    rows_py = _loop(StickSlipServo(**P), compensator_from_design(design_json, kind), r)
    rows_c = _loop(NativePlant(lib, **P), native_compensator(lib, design_json, kind), r, python=False)
    _compare(rows_py, rows_c, f"step {kind} {amplitude_deg} deg")


@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
def test_compensator_gains_changed_mid_run(lib, design_json, kind):
    """New G and H while the state sits outside the middle segment: the step after the
    change starts from a rebuilt segment (a case that once used a stale transition)."""
    py = compensator_from_design(design_json, kind)
    c = native_compensator(lib, design_json, kind)
    rng = np.random.default_rng(7)
    z, rows_py, rows_c = np.zeros(4), [], []
    for k in range(900):
        r = 0.01 * rng.normal() if k % 300 < 200 else 0.0
        y = 0.01 * rng.normal()
        if k in (300, 600):
            G, H = list(py.G * (1.2, 1.0, 1.0, 1.1)), list(py.H * (0.8, 1.0, 1.0, 1.0))
            py.set_gains(G, H)
            c.set_gains(G, H)
        z, u = py.step(z, r, y, 1e-3)
        u_c = c.step(r, y, 1e-3)
        rows_py.append(list(z) + [u])
        rows_c.append(list(c.z) + [u_c])
    _compare(rows_py, rows_c, f"gains changed mid-run {kind}")


def test_compensator_gains_and_bad_values(lib, design_json):
    py = compensator_from_design(design_json, "qlqg")
    c = native_compensator(lib, design_json, "qlqg")
    G, H = list(py.G * 1.1), list(py.H * 0.9)
    py.set_gains(G, H)
    c.set_gains(G, H)
    z = np.zeros(4)
    for k in range(200):
        z, u = py.step(z, 0.01, 0.0, 1e-3)
        assert c.step(0.01, 0.0, 1e-3) == pytest.approx(u, rel=1e-9, abs=1e-12)
    before = c.z
    for r, y, h, match in ((math.nan, 0.0, 1e-3, "input r must be finite"),
                           (0.0, math.inf, 1e-3, "input y must be finite"),
                           (0.0, 0.0, 0.0, "h must be finite and > 0"),
                           (0.0, 0.0, 1e6, "MAX_STEP_SIZE")):
        with pytest.raises(ValueError, match=match):
            py.step(z, r, y, h)
        with pytest.raises(NativeError, match=match):
            c.step(r, y, h)
        assert c.z == before
    with pytest.raises(SteppingError):
        py.step(z, -1e308, 1e308, 1e-3)
    with pytest.raises(NativeError, match="overflows") as info:
        c.step(-1e308, 1e308, 1e-3)
    assert info.value.code == 2 and c.z == before
    with pytest.raises(NativeError, match="G must be finite"):
        c.set_gains([math.nan, 0, 0, 0], H)
    parts = design_parts(design_json, "qlqg")
    with pytest.raises(NativeError, match="J_L must be finite and > 0"):
        NativeCompensator(lib, dict(parts["plant"], J_L=0.0), parts["G"], parts["H"], ([0, 1], [0, 1]))
    for table, match in ((([0.0, 1.0], [0.0, -1.0]), "monotone"), (([0.0, 0.0], [0.0, 1.0]), "ascending"),
                         (([0.1, 1.0], [0.0, 1.0]), "x\\[0\\] must be 0")):
        with pytest.raises(NativeError, match=match):
            NativeCompensator(lib, parts["plant"], parts["G"], parts["H"], table)


def test_models_compile_with_zig_and_system_cc(tmp_path):
    """The sources are strict C99: they build warning-free with zig's clang and the system cc."""
    (tmp_path / "zig").mkdir()
    assert compile_models(tmp_path / "zig", ZIG_CC).is_file()
    cc = system_cc()
    if cc is None:
        pytest.skip("no system C compiler (cc, gcc, clang) on PATH")
    (tmp_path / "cc").mkdir()
    assert compile_models(tmp_path / "cc", cc).is_file()


# ------------------------------------------------------------------ integral action, friction scale
@pytest.fixture(scope="module")
def integral_json(tmp_path_factory):
    """An integral design (design.integral): 5 model states, a 7-state compensator."""
    path = tmp_path_factory.mktemp("design_integral") / "design.json"
    design.write_design(design.design(integral=True, specs=False), path)
    return json.loads(path.read_text())


def native_integral(lib, d, kind, locator="modal"):
    parts = design_parts(d, kind)
    assert parts["prefilter"] is not None and len(parts["G"]) == 5
    nl = d["qlqg_ltr"]["nonlinearity"]
    table = (nl["x"], nl["f"]) if kind == "qlqg" else None
    return NativeCompensator(lib, parts["plant"], parts["G"], parts["H"], table, d["lqg_ltr"]["linear_gain"],
                             locator, prefilter=parts["prefilter"])


@pytest.mark.parametrize("locator", ["modal", "grid"])
@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
def test_integral_compensator_random_inputs(lib, integral_json, kind, locator):
    """The 7-state compensator: random (r, y) with table crossings, then steps of r held
    for long stretches (the experiments' kind), h = 1e-3, 1e-2 and long steps."""
    py = compensator_from_design(integral_json, kind, locator=locator)
    c = native_integral(lib, integral_json, kind, locator)
    assert py.n == c.n == 7
    rng = np.random.default_rng(5)
    z = np.zeros(7)
    rows_py, rows_c, crossings = [], [], 0
    for k in range(3200):
        if k < 2000:
            r, y, h = (0.05 * rng.normal() if k % 300 < 200 else 0.0), 0.05 * rng.normal(), (1e-3, 1e-2)[k % 2]
        elif k < 3000:                      # steps of r of 0.5, 5, 50 deg, y settling toward it
            r = math.radians((0.5, 5.0, 50.0, -5.0)[(k - 2000) // 250])
            y = r * (1.0 - math.exp(-((k - 2000) % 250) / 40.0)) + 1e-4 * rng.normal()
            h = 1e-3 if k % 2 else 1e-2
        else:
            # long steps (no sample grid) for the modal search; the grid locator refuses them
            r, y, h = 0.01 * rng.normal(), 0.01 * rng.normal(), (0.3, 1.0, 1e-3)[k % 3] if locator == "modal" else 1e-2
        z, u = py.step(z, r, y, h)
        crossings += py.last_crossings
        u_c = c.step(r, y, h)
        rows_py.append(list(z) + [u])
        rows_c.append(list(c.z) + [u_c])
    assert crossings > 100 if kind == "qlqg" else crossings == 0
    _compare(rows_py, rows_c, f"integral compensator {kind} {locator}")


@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
@pytest.mark.parametrize("amplitude_deg", [0.5, 5.0, 50.0])
def test_integral_step_experiments(lib, integral_json, kind, amplitude_deg):
    """The step experiments (3 s, h = 1e-3) of the integral loop, C models against Python."""
    r = math.radians(amplitude_deg)
    rows = []
    for python in (True, False):
        plant = StickSlipServo(**P) if python else NativePlant(lib, **P)
        comp = compensator_from_design(integral_json, kind) if python else native_integral(lib, integral_json, kind)
        z, u, out = np.zeros(7), 0.0, []
        for _ in range(3000):
            y = plant.x[0]
            plant.step(u, 0.0, 1e-3)
            if python:
                z, u = comp.step(z, r, y, 1e-3)
            else:
                u = comp.step(r, y, 1e-3)
                z = comp.z
            out.append(list(plant.outputs()[:5]) + list(z) + [u])
        rows.append(out)
    _compare(rows[0], rows[1], f"integral step {kind} {amplitude_deg} deg")
    assert abs(rows[0][-1][0] / r - 1.0) < 2e-3           # integral action: no stop short


@pytest.mark.parametrize("scale", [0.7, 1.3, 0.0])
@pytest.mark.parametrize("which", ["plain", "integral"])
def test_friction_scale(lib, design_json, integral_json, which, scale):
    """set_friction_scale (T_c_model / T_c) in C as in Python, set before and during a run."""
    d = design_json if which == "plain" else integral_json
    py = compensator_from_design(d, "qlqg")
    c = native_compensator(lib, d, "qlqg") if which == "plain" else native_integral(lib, d, "qlqg")
    rng = np.random.default_rng(9)
    z = np.zeros(py.n)
    rows_py, rows_c = [], []
    for k in range(1500):
        if k in (0, 700):
            s = scale if k == 0 else 1.0 / 0.9
            py.set_friction_scale(s)
            c.set_friction_scale(s)
            for v in (-1.0, -1e-3, 0.0, 2e-4, 0.05, 100.0):
                assert c.phi(v) == py.phi(v)
        r = 0.01 * rng.normal() if k % 300 < 200 else 0.0
        y = 0.01 * rng.normal()
        z, u = py.step(z, r, y, 1e-3)
        rows_py.append(list(z) + [u])
        u_c = c.step(r, y, 1e-3)
        rows_c.append(list(c.z) + [u_c])
    _compare(rows_py, rows_c, f"friction scale {scale} {which}")
    before = c.z
    for bad in (math.nan, -1.0, math.inf):
        with pytest.raises(ValueError, match="finite and >= 0"):
            py.set_friction_scale(bad)
        with pytest.raises(NativeError, match="finite and >= 0"):
            c.set_friction_scale(bad)
        assert c.z == before and c.phi(0.05) == py.phi(0.05)
    big = float(np.max(np.abs(np.concatenate([py.phi_base.slopes, py.phi_base.intercepts]))))
    if big > 1.0:                                  # a finite k for which k * phi_base overflows
        huge = 1.7e308 / big * 2.0
        with pytest.raises(ValueError, match="finite|overflows"):
            py.set_friction_scale(huge)
        with pytest.raises(NativeError, match="overflows the friction model"):
            c.set_friction_scale(huge)
        assert c.z == before and c.phi(0.05) == py.phi(0.05)


def test_integral_bad_prefilter_and_prefilter_overflow(lib, integral_json):
    parts = design_parts(integral_json, "qlqg")
    nl = integral_json["qlqg_ltr"]["nonlinearity"]
    for p in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(NativeError, match="prefilter must be a finite pole > 0"):
            NativeCompensator(lib, parts["plant"], parts["G"], parts["H"], (nl["x"], nl["f"]), prefilter=p)
    c = native_integral(lib, integral_json, "qlqg")
    py = compensator_from_design(integral_json, "qlqg")
    c.step(0.01, 0.0, 1e-3)
    before = c.z
    with pytest.raises(SteppingError, match="overflows"):
        py.step(np.array(before), -1.7e308, -1.7e308, 1e-3)
    with pytest.raises(NativeError, match="overflows") as info:
        c.step(-1.7e308, -1.7e308, 1e-3)
    assert info.value.code == 2 and c.z == before

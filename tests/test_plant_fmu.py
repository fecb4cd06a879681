"""Plant.fmu, really built by qlqg.artefacts.build.build_plant, driven through FMPy's FMU2Slave.

Physics references are independent of the FMU: scipy's expm/brentq for the stuck
motor side and the slip that follows a break-away, conservation laws, and the FMU
itself at another step size. Error handling is checked through the FMI statuses
and the messages the FMU logs through the FMI logger callback.
"""
import json
import math
import os
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import scipy.linalg as sla
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from scipy.optimize import brentq

from conftest import CALLBACKS, fmu_messages
from cosim_support import assert_validators_clean
from numerics_support import eta
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices

REPO = Path(__file__).resolve().parent.parent
P = SERVO_DEFAULTS
OUTPUTS = ("theta_L", "omega_L", "twist", "omega_m", "tau_f")
DISCARD = 2


@pytest.fixture(scope="module")
def unzipped(plant_fmu_path, tmp_path_factory):
    return extract(str(plant_fmu_path), unzipdir=str(tmp_path_factory.mktemp("plant_unzip")))


@pytest.fixture(scope="module")
def md(plant_fmu_path):
    return read_model_description(str(plant_fmu_path))


class Plant:
    """One instance of Plant.fmu with name-based access and its log."""

    def __init__(self, md, unzipped, init=True, **start):
        self.name = f"plant-{uuid.uuid4().hex[:8]}"
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="Plant",
                             instanceName=self.name)
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
        self.k = 0
        if init:
            self.init(**start)

    def init(self, **start):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**start)
        self.fmu.exitInitializationMode()
        self.k = 0

    def set(self, **values):
        if values:
            self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])

    def out(self):
        return tuple(self.fmu.getReal([self.vr[n] for n in OUTPUTS])) + \
            (bool(self.fmu.getBoolean([self.vr["stuck"]])[0]),)

    def step(self, h, **inputs):
        self.set(**inputs)
        self.fmu.doStep(self.k * h, h)        # exact grid t_k = k*h
        self.k += 1
        return self.out()

    def errors(self):
        return [m for s, _c, m in fmu_messages(self.name) if s >= 3]

    def free(self):
        self.fmu.freeInstance()


@pytest.fixture
def plant(md, unzipped):
    made = []

    def make(init=True, **start):
        p = Plant(md, unzipped, init, **start)
        made.append(p)
        return p
    yield make
    for p in made:
        p.free()


def _discarded(fn, *args):
    with pytest.raises(FMICallException) as info:
        fn(*args)
    return info.value.status


# ------------------------------------------------------------------ the artefact
def test_validation_clean(plant_fmu_path):
    assert_validators_clean(plant_fmu_path)


def test_model_description_is_complete(plant_fmu_path, md):
    root = ElementTree.fromstring(zipfile.ZipFile(plant_fmu_path).read("modelDescription.xml"))
    cs = root.find("CoSimulation").attrib
    assert cs["modelIdentifier"] == "Plant" and cs["needsExecutionTool"] == "false"
    for flag in ("canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate", "canSerializeFMUstate"):
        assert cs[flag] == "true"
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 2.0, 1e-3)
    by = {v.name: v for v in md.modelVariables}
    assert {n for n, v in by.items() if v.causality == "input"} == {"u", "tau_d"}
    assert {n for n, v in by.items() if v.causality == "output"} == set(OUTPUTS) | {"stuck"}
    assert by["stuck"].type == "Boolean" and by["stuck"].variability == "discrete"
    units = {"u": "N.m", "tau_d": "N.m", "theta_L": "rad", "omega_L": "rad/s", "twist": "rad",
             "omega_m": "rad/s", "tau_f": "N.m", "J_m": "kg.m2", "B_m": "N.m.s/rad", "K_G": "N.m/rad",
             "J_L": "kg.m2", "T_c": "N.m", "theta_L_start": "rad", "omega_L_start": "rad/s",
             "twist_start": "rad", "omega_m_start": "rad/s"}
    assert {n: by[n].unit for n in units} == units
    assert {u.name for u in md.unitDefinitions} >= set(units.values())
    for name in ("J_m", "B_m", "N_G", "K_G", "J_L", "T_c"):
        assert by[name].causality == "parameter" and float(by[name].start) == P[name]
        assert by[name].description
    # no direct feedthrough: every output's dependencies are declared and empty
    assert {o.variable.name for o in md.outputs} == set(OUTPUTS) | {"stuck"}
    assert all(o.dependencies == [] for o in md.outputs)
    assert {u.variable.name for u in md.initialUnknowns} == set(OUTPUTS) | {"stuck"}
    assert [d.name for d in next(u for u in md.initialUnknowns
                                 if u.variable.name == "theta_L").dependencies] == ["theta_L_start"]


def test_an_fmu_loaded_first_does_not_shadow_the_installed_namespace(plant_fmu_path, tmp_path):
    """A Dask worker loads a pythonfmu FMU before it imports qlqg: the FMU's ``resources/qlqg/fmi``
    must not become the whole ``qlqg`` (then ``qlqg.studies`` is missing)."""
    with zipfile.ZipFile(plant_fmu_path) as zf:
        zf.extractall(tmp_path)
    code = (f"import sys; sys.path.insert(0, {str(tmp_path / 'resources')!r}); import plant_slave; "
            "import qlqg.studies, qlqg.fmi.fmi_base as b; print(qlqg.__file__); print(b.__file__)")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    top, base = (Path(x) for x in p.stdout.split())      # the installed package's, never the FMU's
    assert not top.is_relative_to(tmp_path) and not base.is_relative_to(tmp_path)
    assert base == top.parent / "fmi" / "fmi_base.py"       # qlqg.fmi of that same package


def test_resources_ship_exactly_the_runtime_package(plant_fmu_path):
    with zipfile.ZipFile(plant_fmu_path) as zf:
        names = set(zf.namelist())
        pkg = {n for n in names if n.startswith("resources/plant_fmu/")}
        assert pkg == {f"resources/plant_fmu/{f}" for f in ("__init__.py", "model.py", "flow.py",
                                                            "modal_signal.py")}
        for n in pkg:                                       # byte-identical to the sources
            assert zf.read(n) == (REPO / "plant_fmu" / n.split("/")[-1]).read_bytes()
        common = {n for n in names if n.startswith("resources/qlqg/fmi/")}
        assert common == {"resources/qlqg/fmi/__init__.py", "resources/qlqg/fmi/fmi_base.py",
                          "resources/qlqg/fmi/model_description.py"}
        for n in common:                                    # the shared plumbing, no C sources
            assert zf.read(n) == (REPO / "qlqg" / "fmi" / n.split("/")[-1]).read_bytes()
        assert "resources/qlqg/__init__.py" not in names    # a namespace portion, never the package
        assert "resources/plant_slave.py" in names and "documentation/index.html" in names
        assert zf.read("resources/slavemodule.txt").decode().strip() == "plant_slave"


def test_runs_self_contained_from_its_resources(plant_fmu_path, tmp_path):
    """In a fresh process without the project on sys.path, the FMU imports its own resources."""
    code = f"""
import sys
sys.path = [p for p in sys.path if p not in ("", {str(REPO)!r}) and "__editable__" not in p]
for k in [k for k in sys.modules if k.split('.')[0] in ('plant_fmu', 'plant_slave')]: del sys.modules[k]
import fmpy
r = fmpy.simulate_fmu({str(plant_fmu_path)!r}, stop_time=0.2, step_size=1e-3, fmi_call_logger=None,
                      start_values={{'omega_L_start': 1.0}}, output=['theta_L', 'omega_L'])
mod = sys.modules['plant_fmu']
assert '{REPO}' not in mod.__file__, mod.__file__
print(mod.__file__, r['theta_L'][-1])
"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env=env, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    path, theta = res.stdout.split()
    assert "resources" in path and 0.0 < float(theta) < 0.2


def test_a_build_after_a_pythonfmu_fmu_ran_in_the_process_is_complete(plant_fmu_path, tmp_path):
    """A pythonfmu FMU run first (pythonfmu not yet imported) leaves its resources' copy of
    pythonfmu in sys.modules, without binaries; an FMU built next must still be whole and run."""
    code = f"""
import sys, zipfile
from qlqg.cosim.master import run_system
from qlqg.cosim.ssp import SystemDescription
assert "pythonfmu" not in sys.modules
run_system(SystemDescription("Open", {{"Plant": {str(plant_fmu_path)!r}}}, []), stop_time=0.01)
assert "resources" in sys.modules["pythonfmu"].__file__, sys.modules["pythonfmu"].__file__
from qlqg.artefacts.build import build_plant
fmu = build_plant({str(tmp_path / "again")!r})
names = zipfile.ZipFile(fmu).namelist()
print(sum(n.startswith("binaries/") for n in names), sum(n.startswith("resources/pythonfmu/") for n in names))
print(run_system(SystemDescription("Open", {{"Plant": fmu}}, []), stop_time=0.01).complete)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    counts, complete = res.stdout.split("\n")[:2]
    with zipfile.ZipFile(plant_fmu_path) as zf:
        want = (sum(n.startswith("binaries/") for n in zf.namelist()),
                sum(n.startswith("resources/pythonfmu/") for n in zf.namelist()))
    assert tuple(int(x) for x in counts.split()) == want and want[0] > 0
    assert complete == "True"


# ------------------------------------------------------------------ physics through the FMU
def test_stuck_load_stays_stuck_below_break_away(plant):
    p = plant()
    for _ in range(2000):
        theta, omega, twist, omega_m, tau_f, stuck = p.step(1e-3, tau_d=0.099)
        assert stuck and theta == 0.0 and omega == 0.0 and tau_f == -0.099
    theta, omega, *_, stuck = p.step(1e-3, tau_d=P["T_c"])   # |F| = T_c: still held
    assert stuck and omega == 0.0


def test_break_away_at_the_right_torque(plant):
    """Motor torque u with N_G u > T_c: stuck until K_G x3(t) = T_c, then slipping at T_c."""
    u, h = 1.2e-3, 1e-3
    p = plant()
    outs = []
    while not outs or outs[-1][5]:
        outs.append(p.step(h, u=u))
    k = len(outs)                                   # first sample after the break-away
    assert all(abs(o[4]) <= P["T_c"] for o in outs[:-1])
    assert outs[-1][4] == -P["T_c"] and outs[-1][1] > 0.0
    # independent: stuck motor side from rest, then the slip, by scipy's expm
    A0, B, _, _, e_J = servo_matrices(P["J_m"], P["B_m"], P["N_G"], P["K_G"], P["J_L"])
    Gs = np.zeros((3, 3))
    Gs[:2, :2], Gs[:2, 2] = A0[2:, 2:], B[2:, 0] * u

    def stuck_state(t):
        return sla.expm(Gs * t)[:2, 2]
    t_star = brentq(lambda t: P["K_G"] * stuck_state(t)[0] - P["T_c"], 0.0, k * h, xtol=1e-16)
    assert (k - 1) * h < t_star <= k * h
    Ga = np.zeros((5, 5))
    Ga[:4, :4], Ga[:4, 4] = A0, B[:, 0] * u + e_J * (0.0 - P["T_c"])
    x = sla.expm(Ga * (k * h - t_star)) @ np.r_[0.0, 0.0, stuck_state(t_star), 1.0]
    assert np.allclose(outs[-1][:4], x[:4], rtol=1e-9, atol=1e-15)


def test_free_oscillation_energy_and_momentum(plant):
    p = plant(B_m=0.0, T_c=0.0, omega_L_start=1.0)
    E0 = 0.5 * P["J_L"]
    for _ in range(2000):
        _th, w_L, x3, w_m, tau_f, stuck = p.step(1e-3)
        E = 0.5 * (P["J_L"] * w_L ** 2 + P["J_m"] * w_m ** 2 + P["K_G"] * x3 ** 2)
        assert E == pytest.approx(E0, rel=1e-11)
        assert P["J_L"] * w_L + P["N_G"] * P["J_m"] * w_m == pytest.approx(P["J_L"], rel=1e-11)
        assert tau_f == 0.0 and not stuck


def _inputs(k_coarse):
    """Piecewise-constant inputs changing every 10 ms: stick-slip with reversals."""
    us = (0.03, -0.03, 0.0, 0.0008, 0.005)
    tds = (0.0, 0.05, -0.12)
    return us[(7 * k_coarse) % 5], tds[(3 * k_coarse + k_coarse // 4) % 3]


def test_step_size_independence(plant):
    fine, coarse = plant(), plant()
    for k in range(100):
        u, td = _inputs(k)
        for _ in range(100):
            a = fine.step(1e-4, u=u, tau_d=td)
        b = coarse.step(1e-2, u=u, tau_d=td)
        assert a[5] == b[5]
        assert np.all(np.abs(np.subtract(a[:5], b[:5])) <= 1e-8 * np.abs(b[:5]) + 1e-12), (k, a, b)
    assert not fine.errors() and not coarse.errors()


def test_state_save_restore_replays_bit_for_bit(plant, md, unzipped):
    p = plant()
    for k in range(50):
        p.step(1e-3, u=_inputs(k // 10)[0], tau_d=_inputs(k // 10)[1])
    state = p.fmu.getFMUstate()
    blob = p.fmu.serializeFMUstate(state)
    json.loads(blob)                                       # data only: plain JSON
    run = [p.step(1e-3, u=_inputs(k // 10)[0], tau_d=_inputs(k // 10)[1]) for k in range(50, 250)]
    p.fmu.setFMUstate(state)
    p.k = 50
    again = [p.step(1e-3, u=_inputs(k // 10)[0], tau_d=_inputs(k // 10)[1]) for k in range(50, 250)]
    assert again == run
    p.fmu.freeFMUstate(state)
    q = plant(J_L=0.05)                                    # another instance, other parameters
    q.fmu.setFMUstate(q.fmu.deSerializeFMUstate(blob))
    q.k = 50
    assert [q.step(1e-3, u=_inputs(k // 10)[0], tau_d=_inputs(k // 10)[1]) for k in range(50, 250)] == run
    assert not p.errors() and not q.errors()


def test_linear_plant_state_round_trip(plant):
    """Regression: with T_c = 0, once omega_L < 0 the saved FMU state was refused on restore
    ("slip mode 1 contradicts x2"); now it restores and replays bit for bit, also serialized."""
    p = plant(T_c=0.0, omega_L_start=1.0)
    for _ in range(40):
        p.step(1e-3, u=-0.01)
    assert p.out()[1] < 0.0                                # the load runs backwards now
    state = p.fmu.getFMUstate()
    blob = p.fmu.serializeFMUstate(state)
    run = [p.step(1e-3, u=0.02) for _ in range(60)]
    p.fmu.setFMUstate(state)
    p.k = 40
    assert [p.step(1e-3, u=0.02) for _ in range(60)] == run
    q = plant(T_c=0.0)
    q.fmu.setFMUstate(q.fmu.deSerializeFMUstate(blob))
    q.k = 40
    assert [q.step(1e-3, u=0.02) for _ in range(60)] == run
    assert not p.errors() and not q.errors()
    p.fmu.freeFMUstate(state)


def test_huge_torque_is_stepped_like_the_model(plant):
    """Regression: u >= 1e6 N.m from rest was discarded as "chattering"; now u = 1e10 breaks
    away once and the outputs equal the model's, finite."""
    from plant_fmu.model import StickSlipServo
    p, m = plant(), StickSlipServo()
    for k in range(5):
        out = p.step(1e-3, u=1e10)
        m.step(1e10, 0.0, 1e-3)
        assert out == m.outputs()
    assert all(math.isfinite(v) for v in out[:5]) and out[1] > 1e9 and not out[5]
    assert not p.errors()


@pytest.mark.parametrize("name, value", [("u", 1e300), ("u", -1e300), ("tau_d", 1e300)])
def test_overflowing_input_discards_and_keeps_state(plant, name, value):
    """Finite inputs whose arithmetic overflows: fmi2Discard naming them and the step, the
    state unchanged, no inf/NaN; a normal input continues."""
    p, ref = plant(), plant()
    for _ in range(20):
        p.step(1e-3, u=0.02)
        ref.step(1e-3, u=0.02)
    before = p.out()
    p.set(**{name: value})
    assert _discarded(p.fmu.doStep, p.k * 1e-3, 1e-3) == DISCARD
    msg = p.errors()[-1]
    assert "overflow" in msg and f"{name} = {value!r}" in msg and "h = 0.001" in msg and "t = 0.02" in msg
    assert p.out() == before
    p.set(u=0.02, tau_d=0.0)
    assert p.step(1e-3) == ref.step(1e-3, u=0.02)


def test_reset_returns_to_start_values(plant):
    p = plant(omega_L_start=0.5)
    first = [p.step(1e-3, u=0.01) for _ in range(100)]
    p.fmu.reset()
    assert p.fmu.getReal([p.vr["omega_L_start"], p.vr["J_m"]]) == [0.0, P["J_m"]]
    p.init(omega_L_start=0.5)
    assert p.out()[1] == 0.5
    assert [p.step(1e-3, u=0.01) for _ in range(100)] == first


def test_instances_are_independent(plant):
    a, b = plant(), plant(J_L=0.08, omega_L_start=-1.0)
    ra, rb = [], []
    for k in range(300):
        ra.append(a.step(1e-3, u=0.02))
        rb.append(b.step(1e-3, u=-0.01, tau_d=0.03))
    a2, b2 = plant(), plant(J_L=0.08, omega_L_start=-1.0)
    assert [a2.step(1e-3, u=0.02) for _ in range(300)] == ra
    assert [b2.step(1e-3, u=-0.01, tau_d=0.03) for _ in range(300)] == rb
    assert ra != rb


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("name,value,why", [
    ("u", math.nan, "not finite"), ("tau_d", math.inf, "not finite"), ("u", -math.inf, "not finite")])
def test_bad_input_discards_and_keeps_state(plant, name, value, why):
    p, ref = plant(), plant()
    for _ in range(20):
        p.step(1e-3, u=0.02)
        ref.step(1e-3, u=0.02)
    before = p.out()
    p.set(**{name: value})
    assert any(f"input {name} = {value!r} rejected: is {why}" in m for m in p.errors())
    assert _discarded(p.fmu.doStep, p.k * 1e-3, 1e-3) == DISCARD
    assert f"{name} = {value!r}" in p.errors()[-1] and "doStep" in p.errors()[-1]
    assert p.out() == before                               # the discarded step changed nothing
    p.set(**{name: 0.0 if name == "tau_d" else 0.02})     # a valid value again: usable
    assert p.step(1e-3) == ref.step(1e-3, u=0.02)


@pytest.mark.parametrize("name,value,why", [
    ("J_m", math.nan, "is not finite"), ("K_G", math.inf, "is not finite"), ("J_m", 0.0, "must be > 0"),
    ("J_L", -0.04, "must be > 0"), ("K_G", 0.0, "must be > 0"), ("N_G", -100.0, "must be > 0"),
    ("T_c", -0.1, "must be >= 0"), ("B_m", -2e-4, "must be >= 0"), ("omega_L_start", math.nan, "is not finite")])
def test_bad_parameter_is_an_error_until_reset(plant, name, value, why):
    p = plant(init=False)                                        # instantiated only
    p.fmu.setupExperiment(startTime=0.0)
    p.fmu.enterInitializationMode()
    p.set(**{name: value})
    assert any(f"parameter {name} = {value!r} rejected: {why}" in m for m in p.errors())
    p.fmu.exitInitializationMode()
    assert any("initialization failed" in m and f"{name} = {value!r}" in m for m in p.errors())
    assert _discarded(p.fmu.doStep, 0.0, 1e-3) == DISCARD
    assert f"{name} = {value!r}" in p.errors()[-1]
    p.fmu.reset()                                          # usable again after fmi2Reset
    p.init()
    assert p.step(1e-3, u=0.1)[1] > 0.0


def test_fixed_parameter_after_initialization_is_refused(plant):
    p, twin = plant(), plant()
    for _ in range(10):
        p.step(1e-3, u=0.02)
        twin.step(1e-3, u=0.02)
    state = p.fmu.getFMUstate()
    before = p.out()
    p.set(J_L=0.05)
    assert any("J_L = 0.05 rejected: is a fixed parameter" in m for m in p.errors())
    assert _discarded(p.fmu.doStep, p.k * 1e-3, 1e-3) == DISCARD
    assert p.out() == before
    p.fmu.setFMUstate(state)                               # usable again after a state restore
    assert p.step(1e-3, u=0.02) == twin.step(1e-3, u=0.02)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size_discards_and_keeps_state(plant, h):
    p, twin = plant(), plant()
    for _ in range(10):
        p.step(1e-3, u=0.02)
        twin.step(1e-3, u=0.02)
    before = p.out()
    assert _discarded(p.fmu.doStep, p.k * 1e-3, h) == DISCARD
    assert f"communicationStepSize h = {h!r} must be finite and > 0" in p.errors()[-1]
    assert p.out() == before
    assert p.step(1e-3, u=0.02) == twin.step(1e-3, u=0.02)   # the next good step proceeds


@pytest.mark.parametrize("h", [2e5, 1e100])
def test_too_long_step_discards_and_keeps_state(plant, h):
    """Regression: h = 1e100 answered x = 0 (the exponential's rounding); now refused."""
    p = plant(omega_L_start=1.0)
    before = p.out()
    assert _discarded(p.fmu.doStep, 0.0, h) == DISCARD
    assert f"MAX_STEP_SIZE = 100000.0 s" in p.errors()[-1] and f"got {h!r}" in p.errors()[-1]
    assert p.out() == before
    out = p.step(1e5, u=0.02)                                # the longest step is answered
    # steady slip omega_L = (u - T_c/N_G) / (B_m N_G) = 0.95, from one exponential of the balanced
    # [A0, B, e_J] h: eta = u (||X_b h||_1 + 6) ~ 6e-9 at h = 1e5 (numerics_support), times the
    # cancellation (|u| + T_c/N_G) / |u - T_c/N_G| of the two inputs
    A0, B, _, _, e_J = servo_matrices(P["J_m"], P["B_m"], P["N_G"], P["K_G"], P["J_L"])
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4], aug[:4, 5] = A0, B[:, 0], e_J
    rel = eta(aug * 1e5, 6) * (0.02 + P["T_c"] / P["N_G"]) / abs(0.02 - P["T_c"] / P["N_G"])
    assert out[1] == pytest.approx(0.95, rel=rel) and not out[5]


def test_do_step_before_initialization_is_refused(plant):
    p = plant(init=False)
    assert _discarded(p.fmu.doStep, 0.0, 1e-3) == DISCARD
    assert "before exitInitializationMode" in p.errors()[-1]
    p.init()                                               # the normal sequence still works
    assert p.step(1e-3, u=0.1)[1] > 0.0


@pytest.mark.parametrize("mutate,match", [
    (lambda s: s.update(evil=1), "fields must be"),
    (lambda s: s["values"].update(__class__="x"), "values must be exactly"),
    (lambda s: s["values"].update(J_m=-1.0), "J_m = -1.0 must be > 0"),
    (lambda s: s["model"].update(mode=0), "stuck mode needs x2 == 0"),
    (lambda s: s.update(schema="other/1"), "schema"),
])
def test_bad_state_blob_is_refused_until_restored(plant, mutate, match):
    p = plant()
    for _ in range(30):
        p.step(1e-3, u=0.02)
    good = p.fmu.getFMUstate()
    expected = p.step(1e-3, u=0.02)
    data = json.loads(p.fmu.serializeFMUstate(good))
    mutate(data)
    before = p.out()
    p.fmu.setFMUstate(p.fmu.deSerializeFMUstate(json.dumps(data).encode()))
    assert any("FMU state restore failed" in m and match in m for m in p.errors()), p.errors()
    assert p.out() == before                               # nothing was restored
    assert _discarded(p.fmu.doStep, p.k * 1e-3, 1e-3) == DISCARD
    p.fmu.setFMUstate(good)                                # a valid state makes it usable again
    p.k = 30
    assert p.step(1e-3, u=0.02) == expected


def test_garbage_state_bytes_do_not_kill_the_instance(plant):
    p = plant()
    p.step(1e-3, u=0.02)
    p.fmu.setFMUstate(p.fmu.deSerializeFMUstate(b"\x00not json{"))
    assert any("serialized FMU state is not valid" in m for m in p.errors())
    assert _discarded(p.fmu.doStep, 1e-3, 1e-3) == DISCARD
    p.fmu.reset()
    p.init()
    assert p.step(1e-3, u=0.1)[1] > 0.0


# ------------------------------------------------------------------ benchmark plumbing (no timing asserts)
def test_dostep_benchmark_runs(plant_fmu_path, tmp_path):
    from qlqg.bench.bench_fmu import plant_ratio, time_dostep
    from qlqg.bench.bench_fmu import build_gain

    gain = build_gain(tmp_path)
    res = plant_ratio(n=20, repeats=2, plant_fmu=plant_fmu_path, gain_fmu=gain)
    assert set(res) == {"ratio", "plant_s", "gain_s"} and all(v > 0 and math.isfinite(v) for v in res.values())
    assert time_dostep(plant_fmu_path, {"u": 0.01}, n=10, repeats=1, warmup=0) > 0
    with pytest.raises(ValueError, match="not an input"):
        time_dostep(plant_fmu_path, {"theta_L": 1.0}, n=10)


# ------------------------------------------------------------------ build
def test_failed_build_leaves_no_half_written_file(tmp_path):
    from qlqg.artefacts.build import build_fmu

    script = tmp_path / "src" / "broken_slave.py"
    script.parent.mkdir()
    script.write_text("from pythonfmu import Fmi2Slave\n\n\nclass Broken(Fmi2Slave):\n"
                      "    def __init__(self, **kw):\n        super().__init__(**kw)\n"
                      "        raise RuntimeError('broken on purpose')\n\n"
                      "    def do_step(self, t, h):\n        return True\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "Broken.fmu").write_bytes(b"previous artefact")
    path_before = list(sys.path)
    with pytest.raises(RuntimeError, match="broken on purpose"):
        build_fmu(script, out, model_identifier="Broken")
    assert sorted(p.name for p in out.iterdir()) == ["Broken.fmu"]          # no temp files left
    assert (out / "Broken.fmu").read_bytes() == b"previous artefact"        # not replaced
    assert sys.path == path_before and "broken_slave" not in sys.modules
    with pytest.raises(FileNotFoundError, match="does not exist"):
        build_fmu(tmp_path / "missing.py", out)
    with pytest.raises(ValueError, match=r"\.py file"):
        build_fmu(out / "Broken.fmu", out)

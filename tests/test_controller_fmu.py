"""The compensator FMUs (Controller.fmu: QLQG/LTR, ControllerLQG.fmu: LQG/LTR) through FMPy.

The FMUs are built once per module from a real design.json made by the design
library. References: scipy's exact zero-order-hold discretization (LQG/LTR) and
the pure model controller_fmu.model stepped finely (QLQG/LTR; the model itself
is checked against solve_ivp in test_controller_model.py).
"""
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from scipy.signal import cont2discrete

import design
from controller_fmu.model import compensator_from_design
from qlqg.artefacts.build import build_controllers, build_plant
from qlqg.cosim.master import _LogSink
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from cosim_support import assert_validators_clean

KIND = {"Controller": "qlqg", "ControllerLQG": "lqg"}


# ------------------------------------------------------------------ fixtures / helpers
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("controllers")
    path = out / "design.json"
    design.write_design(design.design(specs=False), path)
    fmus = build_controllers(path, out)
    fmus["Plant"] = build_plant(out)
    return {"dir": out, "design_path": path, "design": json.loads(path.read_text()), **fmus}


class Logs:
    """FMU log messages per instance, through the master's permanent FMI logger dispatcher.

    (FMPy's C logging proxy keeps one process-wide pointer to the last registered
    Python logger; a per-test callback would leave it dangling after the test.)
    """

    def __init__(self):
        self._sink = _LogSink(maxlen=1000)
        self.callbacks = self._sink.callbacks

    def text(self, instance, min_status=0):
        return "\n".join(self._sink.of(instance, min_status))

    def close(self):
        self._sink.close()


class Unit:
    """One FMU instance through FMPy's FMU2Slave, with value references by name."""

    def __init__(self, fmu_path, name, logs, tmp_path, unzipdir=None):
        self.md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzip = unzipdir or extract(str(fmu_path), unzipdir=str(tmp_path / name))
        self.name = name
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=logs.callbacks, loggingOn=True)

    def init(self, **params):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if params:
            self.set(**params)
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        names = [k.replace("_", "[", 1) + "]" if k[:2] in ("G_", "H_") else k for k in values]
        self.fmu.setReal([self.vr[n] for n in names], [float(v) for v in values.values()])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def z(self):
        return np.array(self.get("z[1]", "z[2]", "z[3]", "z[4]"))

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()


@pytest.fixture
def units(tmp_path):
    """Factory of instances, all freed at the end of the test."""
    made = []
    logs = Logs()

    def make(fmu_path, name, unzipdir=None):
        u = Unit(fmu_path, name, logs, tmp_path, unzipdir)
        made.append(u)
        return u

    make.logs = logs
    yield make
    for u in made:
        u.close()
    logs.close()


def _drive(unit, R, Y, hs):
    """Set r, y and doStep with the step sizes hs; t on the exact grid; returns u, z after each."""
    t, us, zs = 0.0, [], []
    for r, y, h in zip(R, Y, hs):
        unit.set(r=r, y=y)
        unit.step(t, h)
        t += h
        us.append(unit.get("u")[0])
        zs.append(unit.z())
    return np.array(us), np.array(zs)


def _inputs(n, seed, amp=0.02):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, amp, n), rng.normal(0.0, amp, n)


# ------------------------------------------------------------------ model description
@pytest.mark.parametrize("ident", ["Controller", "ControllerLQG"])
def test_validation_clean(built, ident):
    assert_validators_clean(built[ident])


@pytest.mark.parametrize("ident", ["Controller", "ControllerLQG"])
def test_model_description(built, ident):
    with zipfile.ZipFile(built[ident]) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
        shipped = json.loads(zf.read("resources/design.json"))
    assert shipped == built["design"]                        # the design travels inside
    cs = root.find("CoSimulation")
    assert cs.get("modelIdentifier") == ident
    for flag in ("canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate",
                 "canSerializeFMUstate"):
        assert cs.get(flag) == "true"
    assert cs.get("needsExecutionTool") == "false"
    assert "resources/design.json" in root.get("description")
    assert root.find("DefaultExperiment") is not None
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    index = {name: str(i + 1) for i, name in enumerate(svs)}
    assert svs["r"].get("causality") == "input" and svs["r"].find("Real").get("unit") == "rad"
    assert svs["y"].get("causality") == "input" and svs["y"].find("Real").get("unit") == "rad"
    assert svs["u"].get("causality") == "output" and svs["u"].find("Real").get("unit") == "N.m"
    key = "qlqg_ltr" if KIND[ident] == "qlqg" else "lqg_ltr"
    G, H = built["design"][key]["control_gain"], built["design"]["filter_gain"]
    for i in range(4):
        g, h = svs[f"G[{i + 1}]"], svs[f"H[{i + 1}]"]
        assert g.get("variability") == "tunable" and h.get("variability") == "tunable"
        assert float(g.find("Real").get("start")) == pytest.approx(G[i], rel=1e-15)
        assert float(h.find("Real").get("start")) == pytest.approx(H[i], rel=1e-15, abs=1e-300)
    for name in ("J_m", "B_m", "N_G", "K_G", "J_L"):
        assert svs[name].get("variability") == "fixed"
        assert float(svs[name].find("Real").get("start")) == built["design"]["plant"][name]
    outputs = {u.get("index"): u for u in root.find("ModelStructure/Outputs")}
    assert outputs[index["u"]].get("dependencies") == ""    # no direct feedthrough
    initial = {u.get("index") for u in root.find("ModelStructure/InitialUnknowns")}
    assert index["u"] in initial
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in svs.values():
        unit = sv.find("Real").get("unit")
        assert unit is None or unit in units


# ------------------------------------------------------------------ numerics
def test_lqg_matches_exact_zoh(built, units):
    """LQG/LTR FMU driven by piecewise-constant r, y = exact ZOH discretization, to 1e-9."""
    d = built["design"]
    comp = compensator_from_design(d, "lqg")                 # only its matrices are used
    G, H = np.array(d["lqg_ltr"]["control_gain"]), np.array(d["filter_gain"])
    Ac = comp.A0 - d["lqg_ltr"]["linear_gain"] * np.outer(comp.e_f, comp.c_f) \
        - np.outer(comp.B, G) - np.outer(H, comp.C)
    Bc = np.column_stack([H, -H])                            # inputs (y, r)
    unit = units(built["ControllerLQG"], "lqg").init()
    n = 400
    R, Y = _inputs(n, seed=4)
    hs = [1e-3] * 200 + [2.5e-3] * 100 + [1e-4] * 100          # variable step sizes too
    us, zs = _drive(unit, R, Y, hs)
    disc = {h: cont2discrete((Ac, Bc, -G[None, :], np.zeros((1, 2))), h, method="zoh")
            for h in set(hs)}
    z = np.zeros(4)
    ref_z, ref_u = [], []
    for r, y, h in zip(R, Y, hs):
        Ad, Bd, Cd, _, _ = disc[h]
        z = Ad @ z + Bd @ [y, r]
        ref_z.append(z)
        ref_u.append(float((Cd @ z)[0]))
    ref_z, ref_u = np.array(ref_z), np.array(ref_u)
    assert np.max(np.abs(us - ref_u)) <= 1e-9 * np.max(np.abs(ref_u))
    assert np.max(np.abs(zs - ref_z) / np.abs(ref_z).max(axis=0)) <= 1e-9


def test_qlqg_converges_and_matches_model(built, units):
    """QLQG/LTR FMU: refining the communication step converges, to the model's reference."""
    d = built["design"]
    hin, n = 1e-2, 30
    R, Y = _inputs(n, seed=8)
    results = {}
    for h in (1e-2, 1e-3, 1e-4):
        per = int(round(hin / h))
        unit = units(built["Controller"], f"q{per}").init()
        us, zs = _drive(unit, np.repeat(R, per), np.repeat(Y, per), [h] * (n * per))
        results[h] = (us[per - 1::per], zs[per - 1::per])   # on the input grid
    model = compensator_from_design(d, "qlqg")
    z, ref_u, ref_z, crossings = np.zeros(4), [], [], 0
    for r, y in zip(R, Y):
        for _ in range(1000):                                 # 1e-5 steps
            z, u = model.step(z, r, y, 1e-5)
            crossings += model.last_crossings
        ref_u.append(u)
        ref_z.append(z)
    ref_u, ref_z = np.array(ref_u), np.array(ref_z)
    assert crossings >= 10                                    # the table's breakpoints are crossed
    errs = []
    for h, (us, zs) in results.items():
        errs.append(np.max(np.abs(zs - ref_z) / np.abs(ref_z).max(axis=0)))
        assert np.max(np.abs(us - ref_u)) <= 1e-8 * np.max(np.abs(ref_u)), h
    assert max(errs) <= 1e-8, errs


def test_tunable_gains(built, units):
    d = built["design"]
    unit = units(built["Controller"], "tune").init()
    R, Y = _inputs(40, seed=1)
    _drive(unit, R[:20], Y[:20], [1e-3] * 20)
    G = np.array(d["qlqg_ltr"]["control_gain"])
    z = unit.z()
    assert unit.get("u")[0] == pytest.approx(-G @ z, rel=1e-12)
    G2 = G * [1.5, 1.0, 0.8, 1.0]
    unit.set(G_1=G2[0], G_3=G2[2])
    assert unit.get("G[1]", "G[3]") == [G2[0], G2[2]]
    assert unit.get("u")[0] == pytest.approx(-G2 @ z, rel=1e-12)   # u = -G z, new G at once
    H2 = np.array(d["filter_gain"]) * 0.9
    unit.set(H_1=H2[0])
    us, zs = _drive(unit, R[20:], Y[20:], [1e-3] * 20)
    model = compensator_from_design(d, "qlqg")
    model.set_gains(G=G2, H=[H2[0]] + d["filter_gain"][1:])
    zm = z
    for k, (r, y) in enumerate(zip(R[20:], Y[20:])):
        zm, um = model.step(zm, r, y, 1e-3)
        assert us[k] == pytest.approx(um, rel=1e-12, abs=1e-15)
        assert us[k] == pytest.approx(-G2 @ zs[k], rel=1e-12, abs=1e-15)


def test_replay_in_a_fresh_instance_is_bitwise_identical_after_crossings(built, units):
    """The state carries the segment the compensator is in and its last u: a fresh instance
    restored from it replays bit for bit, also after crossings of the table's breakpoints
    (with z alone, the restored u was -G z recomputed, 2 ulp off the step's own u, and the
    fresh instance started its next step from the middle segment)."""
    a = units(built["Controller"], "a").init()
    R, Y = _inputs(500, seed=2, amp=0.01)
    _drive(a, R[:300], Y[:300], [1e-3] * 300)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    segment = json.loads(bytes(blob).decode())["model"]["segment"]
    u_saved = a.get("u")[0]
    first_u, first_z = [], []
    for k in range(300, 500):
        a.set(r=R[k], y=Y[k])
        a.step(k * 1e-3, 1e-3)
        first_u.append(a.get("u")[0])
        first_z.append(a.z())
    b = units(built["Controller"], "b").init()
    st = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(st)
    b.fmu.freeFMUstate(st)
    assert b.get("u")[0] == u_saved
    for i, k in enumerate(range(300, 500)):
        b.set(r=R[k], y=Y[k])
        b.step(k * 1e-3, 1e-3)
        assert b.get("u")[0] == first_u[i] and np.array_equal(b.z(), first_z[i]), k
    assert segment != 1        # saved outside the middle segment [-x1, x1], where a fresh instance starts


@pytest.mark.parametrize("ident", ["Controller", "ControllerLQG"])
def test_state_save_restore_replay(built, units, ident):
    unit = units(built[ident], "a").init()
    R, Y = _inputs(100, seed=2)
    _drive(unit, R[:50], Y[:50], [1e-3] * 50)
    state = unit.fmu.getFMUstate()
    blob = unit.fmu.serializeFMUstate(state)
    data = json.loads(bytes(blob).decode())                  # a data-only JSON blob
    assert data["schema"].startswith("qlqg-controller-state/2") and len(data["model"]["z"]) == 4
    assert set(data["values"]) == {"r", "y", "J_m", "B_m", "N_G", "K_G", "J_L", "T_c_model"} | {
        f"{g}[{i}]" for g in "GH" for i in range(1, 5)}
    first, zf = _drive(unit, R[50:], Y[50:], [1e-3] * 50)
    unit.fmu.setFMUstate(state)
    t0 = 50 * 1e-3
    unit.set(r=R[50], y=Y[50])
    unit.step(t0, 1e-3)
    again = [unit.get("u")[0]]
    for k in range(51, 100):
        unit.set(r=R[k], y=Y[k])
        unit.step(t0 + (k - 50) * 1e-3, 1e-3)
        again.append(unit.get("u")[0])
    assert np.array_equal(first, again)
    unit.fmu.freeFMUstate(state)
    # a new instance restored from the serialized blob continues identically
    other = units(built[ident], "b").init()
    st = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(st)
    other.fmu.freeFMUstate(st)
    for k in range(50, 100):
        other.set(r=R[k], y=Y[k])
        other.step(t0 + (k - 50) * 1e-3, 1e-3)
        assert other.get("u")[0] == first[k - 50]


def test_state_of_the_other_kind_is_refused(built, units):
    q = units(built["Controller"], "q").init()
    lqg = units(built["ControllerLQG"], "l").init()
    _drive(lqg, [0.01] * 5, [0.0] * 5, [1e-3] * 5)
    blob = lqg.fmu.serializeFMUstate(lqg.fmu.getFMUstate())
    st = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(st)
    q.fmu.freeFMUstate(st)
    _discarded(q, 0.0)
    assert "schema" in units.logs.text("q", min_status=3)


def test_instances_independent(built, units):
    """Controller (in a loop with Plant), a second Controller and ControllerLQG in one process."""
    d = built["design"]
    plant = units(built["Plant"], "plant").init()
    a = units(built["Controller"], "ctrlA").init()
    b = units(built["Controller"], "ctrlB").init()
    lqg = units(built["ControllerLQG"], "ctrlLQG").init()
    ma, mb, ml = (compensator_from_design(d, k) for k in ("qlqg", "qlqg", "lqg"))
    za, zb, zl = np.zeros(4), np.zeros(4), np.zeros(4)
    h, r = 1e-3, 0.1
    Rb, Yb = _inputs(300, seed=9)
    y = plant.get("theta_L")[0]
    for k in range(300):
        t = k * h
        a.set(r=r, y=y)
        b.set(r=Rb[k], y=Yb[k])
        lqg.set(r=Rb[k], y=-Yb[k])
        for unit in (a, b, lqg):
            unit.step(t, h)
        za, ua = ma.step(za, r, y, h)
        zb, ub = mb.step(zb, Rb[k], Yb[k], h)
        zl, ul = ml.step(zl, Rb[k], -Yb[k], h)
        assert a.get("u")[0] == pytest.approx(ua, rel=1e-12, abs=1e-15)
        assert b.get("u")[0] == pytest.approx(ub, rel=1e-12, abs=1e-15)
        assert lqg.get("u")[0] == pytest.approx(ul, rel=1e-12, abs=1e-15)
        plant.set(u=a.get("u")[0])
        plant.step(t, h)
        y = plant.get("theta_L")[0]
    assert y > 0.5 * r                                       # the loop moved the load towards r


# ------------------------------------------------------------------ bad input
def _discarded(unit, t, h=1e-3):
    with pytest.raises(FMICallException, match="discard"):
        unit.step(t, h)


@pytest.mark.parametrize("name, value", [("r", math.nan), ("y", math.inf), ("y", -math.inf),
                                         ("G[2]", math.nan), ("H[1]", math.inf)])
def test_bad_value_is_refused_and_recoverable(built, units, name, value):
    unit = units(built["Controller"], "bad").init()
    R, Y = _inputs(20, seed=3)
    _drive(unit, R[:10], Y[:10], [1e-3] * 10)
    before = (unit.z(), unit.get("u")[0])
    state = unit.fmu.getFMUstate()
    unit.fmu.setReal([unit.vr[name]], [value])
    _discarded(unit, 10e-3)
    assert np.array_equal(unit.z(), before[0]) and unit.get("u")[0] == before[1]
    log = units.logs.text("bad", min_status=3)
    assert name in log and "not finite" in log
    # a valid value makes the instance usable again, from the uncorrupted state
    good = {"r": R[10], "y": Y[10]}.get(name) if name in ("r", "y") else \
        unit.md.modelVariables[unit.vr[name]].start
    unit.fmu.setReal([unit.vr[name]], [float(good)])
    unit.set(r=R[10], y=Y[10])
    unit.step(10e-3, 1e-3)
    model = compensator_from_design(built["design"], "qlqg")
    z, u = model.step(before[0], R[10], Y[10], 1e-3)
    assert unit.get("u")[0] == pytest.approx(u, rel=1e-12)
    # and so does restoring the saved state
    unit.fmu.setReal([unit.vr[name]], [value])
    unit.fmu.setFMUstate(state)
    unit.set(r=R[10], y=Y[10])
    unit.step(10e-3, 1e-3)
    assert unit.get("u")[0] == pytest.approx(u, rel=1e-12)
    unit.fmu.freeFMUstate(state)


_HUGE_CHILD = """
import json, sys
sys.path = [p for p in sys.path if p not in ("", {repo!r}) and "__editable__" not in p]
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description({fmu!r})
vr = {{v.name: v.valueReference for v in md.modelVariables}}
unzip = extract({fmu!r})
out = {{}}
for r in (1e4, 1e6, 1e10):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName="huge",
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["r"], vr["y"]], [r, 0.0])
    rows = []
    for k in range(3):
        fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        rows.append(fmu.getReal([vr["u"], vr["z[1]"], vr["z[2]"], vr["z[3]"], vr["z[4]"]]))
    out[repr(r)] = rows
    fmu.terminate()
    fmu.freeInstance()
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName="long",
                modelIdentifier=md.coSimulation.modelIdentifier)
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.setReal([vr["r"], vr["y"]], [0.01, 0.0])
rows, t = [], 0.0
for h in (100.0, 1e4):                   # long steps: the sample grid grew as h
    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    t += h
    rows.append(fmu.getReal([vr["u"], vr["z[1]"], vr["z[2]"], vr["z[3]"], vr["z[4]"]]))
out["long"] = rows
fmu.terminate()
fmu.freeInstance()
mod = sys.modules["controller_fmu.model"]
assert {repo!r} not in mod.__file__, mod.__file__
print(json.dumps(out))
"""


def test_huge_commands_and_steps_answer_and_match_model(built, tmp_path):
    """Regression: doStep with r = 1e10 never returned (r = 1e4: 0.5 s per step, 1e6: 7 s),
    nor with a long step (a sample grid that grew as h: 5 s at h = 100 s, ~10 min at 1e4 s).

    Run by the shipped FMU from its own resources in a fresh process (the timeout turns a
    hang into a failure); each step must equal the model's, with finite outputs."""
    repo = str(Path(__file__).resolve().parent.parent)
    code = _HUGE_CHILD.format(repo=repo, fmu=str(built["Controller"]))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env=env, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    got = json.loads(res.stdout.splitlines()[-1])
    model = compensator_from_design(built["design"], "qlqg")
    for r in (1e4, 1e6, 1e10):
        rows = np.array(got[repr(r)])
        z = np.zeros(4)
        for k in range(3):
            z, u = model.step(z, r, 0.0, 1e-3)
            assert rows[k, 0] == pytest.approx(u, rel=1e-12)
            np.testing.assert_allclose(rows[k, 1:], z, rtol=1e-12, atol=0.0)
        assert np.all(np.isfinite(rows)) and abs(rows[-1, 0]) > 1e-3 * r
    rows, z = np.array(got["long"]), np.zeros(4)
    for k, h in enumerate((100.0, 1e4)):
        z, u = model.step(z, 0.01, 0.0, h)
        assert rows[k, 0] == pytest.approx(u, rel=1e-12)
        np.testing.assert_allclose(rows[k, 1:], z, rtol=1e-12, atol=0.0)
    assert np.all(np.isfinite(rows)) and rows[-1, 0] != 0.0


@pytest.mark.parametrize("ident, r, y, message", [
    ("Controller", 1e300, 0.0, "overflows"),
    ("ControllerLQG", 1.7e308, 0.0, "overflows"),
    ("Controller", 1.7e308, -1.7e308, "y - r overflows"),
])
def test_overflowing_command_is_discarded(built, units, ident, r, y, message):
    """Finite inputs whose arithmetic overflows: fmi2Discard naming them, state unchanged."""
    unit = units(built[ident], "ovf").init()
    _drive(unit, [0.01] * 3, [0.0] * 3, [1e-3] * 3)
    z, u = unit.z(), unit.get("u")[0]
    unit.set(r=r, y=y)
    _discarded(unit, 3e-3)
    assert np.array_equal(unit.z(), z) and unit.get("u")[0] == u
    log = units.logs.text("ovf", min_status=3)
    assert message in log and f"r = {r!r}, y = {y!r}, h = 0.001" in log and "t = 0.003" in log
    unit.set(r=0.01, y=0.0)
    unit.step(3e-3, 1e-3)                                    # usable right away
    assert np.all(np.isfinite(unit.z()))


def test_too_many_crossings_is_discarded(built, units, tmp_path):
    """A fine table (2400 breakpoints) swept in one step: more than MAX_CROSSINGS_PER_STEP
    crossings -> fmi2Discard with the step named; shorter steps of the same sweep succeed."""
    unzip = extract(str(built["Controller"]), unzipdir=str(tmp_path / "fine"))
    res = Path(unzip) / "resources" / "design.json"
    data = json.loads(res.read_text())
    x = np.linspace(0.0, 1e-2, 1201)
    data["qlqg_ltr"]["nonlinearity"] = {"x": x.tolist(), "f": (0.1 * np.sqrt(x / 1e-2)).tolist()}
    res.write_text(json.dumps(data))
    unit = units(built["Controller"], "fine", unzipdir=unzip).init()
    unit.set(r=100.0, y=0.0)
    _discarded(unit, 0.0)
    assert np.array_equal(unit.z(), np.zeros(4))
    log = units.logs.text("fine", min_status=3)
    assert "more than 1000 crossings" in log and "r = 100.0, y = 0.0, h = 0.001" in log
    for k in range(10):
        unit.step(k * 1e-4, 1e-4)
    assert np.all(np.isfinite(unit.z())) and unit.z()[1] > 1e-2   # the sweep is done


@pytest.mark.parametrize("h", [2e5, 1e300])
def test_too_long_step_is_discarded(built, units, h):
    """Beyond MAX_STEP_SIZE = 1e5 s the exact propagation loses accuracy: discarded, named."""
    unit = units(built["Controller"], "long").init()
    _drive(unit, [0.01] * 3, [0.0] * 3, [1e-3] * 3)
    z = unit.z()
    _discarded(unit, 3e-3, h)
    assert np.array_equal(unit.z(), z)
    assert f"MAX_STEP_SIZE = 100000.0 s, got {h!r}" in units.logs.text("long", min_status=3)
    unit.step(3e-3, 1e5)                                     # the longest step is fine
    assert np.all(np.isfinite(unit.z()))


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size(built, units, h):
    unit = units(built["ControllerLQG"], "h").init()
    _drive(unit, [0.01] * 5, [0.0] * 5, [1e-3] * 5)
    z = unit.z()
    _discarded(unit, 5e-3, h)
    assert np.array_equal(unit.z(), z)
    assert "communicationStepSize" in units.logs.text("h", min_status=3)
    unit.step(5e-3, 1e-3)                                    # usable right away
    assert not np.array_equal(unit.z(), z)


def test_wrong_call_order_and_reset(built, units):
    unit = units(built["Controller"], "order")
    _discarded(unit, 0.0)                                    # doStep before initialization
    assert "before exitInitializationMode" in units.logs.text("order", min_status=3)
    unit.init()
    _drive(unit, [0.01] * 5, [0.0] * 5, [1e-3] * 5)
    unit.set(J_m=2e-5)                                       # fixed parameter after init
    assert "fixed parameter" in units.logs.text("order", min_status=3)
    _discarded(unit, 5e-3)
    unit.fmu.reset()                                         # fmi2Reset: a fresh instance
    unit.init()
    assert np.array_equal(unit.z(), np.zeros(4))
    us, _ = _drive(unit, [0.01] * 5, [0.0] * 5, [1e-3] * 5)
    model = compensator_from_design(built["design"], "qlqg")
    z = np.zeros(4)
    for k in range(5):
        z, u = model.step(z, 0.01, 0.0, 1e-3)
        assert us[k] == pytest.approx(u, rel=1e-12)


def test_bad_parameter_at_initialization(built, units):
    unit = units(built["ControllerLQG"], "param")
    unit.fmu.setupExperiment(startTime=0.0)
    unit.fmu.enterInitializationMode()
    unit.set(J_L=-0.04)
    unit.fmu.exitInitializationMode()
    _discarded(unit, 0.0)
    assert "J_L" in units.logs.text("param", min_status=3)
    unit.fmu.reset()
    unit.init()
    unit.step(0.0, 1e-3)


def test_corrupt_state_blob_is_refused(built, units):
    unit = units(built["Controller"], "blob").init()
    _drive(unit, [0.01] * 5, [0.0] * 5, [1e-3] * 5)
    good = unit.fmu.getFMUstate()
    blob = bytearray(unit.fmu.serializeFMUstate(good))
    data = json.loads(bytes(blob).decode())
    data["model"]["z"][1] = "0.5"                            # not a number
    bad = unit.fmu.deSerializeFMUstate(json.dumps(data).encode())
    z = unit.z()
    unit.fmu.setFMUstate(bad)
    assert np.array_equal(unit.z(), z)
    _discarded(unit, 5e-3)
    assert "z must be 4 finite numbers" in units.logs.text("blob", min_status=3)
    unit.fmu.setFMUstate(good)                               # a valid state: usable again
    unit.step(5e-3, 1e-3)
    for st in (good, bad):
        unit.fmu.freeFMUstate(st)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.update(f=[0.05] + t["f"][1:]), "f[0] must be 0"),
    (lambda t: t.update(f=t["f"][:-1] + [0.0]), "monotone"),
    (lambda t: t.update(x=[-t["x"][1]] + t["x"][1:]), "x[0] must be 0"),
])
def test_bad_table_in_resource(built, units, tmp_path, edit, message):
    """A non-odd or non-monotone table in resources/design.json: logged, init refused, no crash."""
    unzip = extract(str(built["Controller"]), unzipdir=str(tmp_path / "edited"))
    res = Path(unzip) / "resources" / "design.json"
    data = json.loads(res.read_text())
    edit(data["qlqg_ltr"]["nonlinearity"])
    res.write_text(json.dumps(data))
    unit = units(built["Controller"], "table", unzipdir=unzip)
    unit.init()
    _discarded(unit, 0.0)
    log = units.logs.text("table", min_status=3)
    assert message in log and "design.json" in log


def test_missing_resource(built, units, tmp_path):
    unzip = extract(str(built["ControllerLQG"]), unzipdir=str(tmp_path / "nores"))
    (Path(unzip) / "resources" / "design.json").unlink()
    unit = units(built["ControllerLQG"], "nores", unzipdir=unzip)
    unit.init()
    _discarded(unit, 0.0)
    assert "not usable" in units.logs.text("nores", min_status=3)


def test_fmu_alone_is_enough(built, units, tmp_path):
    """Copied away from the build (no design.json beside it), the FMU runs on its own."""
    alone = tmp_path / "alone"
    alone.mkdir()
    fmu = shutil.copy(built["Controller"], alone / "Controller.fmu")
    unit = units(fmu, "alone").init()
    us, _ = _drive(unit, [0.01] * 3, [0.0] * 3, [1e-3] * 3)
    assert us[-1] != 0.0


def test_build_rejects_bad_design(built, tmp_path):
    data = json.loads(json.dumps(built["design"]))
    data["qlqg_ltr"]["nonlinearity"]["f"][-1] = -1.0
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="monotone"):
        build_controllers(path, out)
    assert not out.exists() or not any(out.glob("*.fmu"))
    with pytest.raises(FileNotFoundError):
        build_controllers(tmp_path / "missing.json", out)

"""ControllerPID.fmu (pythonfmu) and native/ControllerPID.fmu as built by ``qlqg build``.

Built once per machine (the ``paper_build`` fixture: the paper's design, ``build_all``). Checked:
validators clean; the tuning inside is the rule's for the design's plant and crossover; the
native FMU gives the pythonfmu FMU's bits under random inputs; the SSP loop through the
project's master equals the Python model co-simulated with the plant model; bad values
(NaN input, negative gain, h <= 0) answer with a status and a logged message, no crash;
bitwise replay after an FMU state restore; the PID and the compensators share one process.
"""
import json
import math
import uuid
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from qlqg import cosim
import design
from conftest import CALLBACKS, fmu_messages
from cosim_support import assert_validators_clean, unpacked_fmus
from design.pid import PIDTuning, pid_baseline
from test_pid_baseline import cosimulate

OUTPUTS = ("u", "u_ff", "v_r", "r_f", "x_i", "x_d")
PARAMS = ("Kp", "Ki", "Kd", "T_f", "T_ff", "T_r", "v_ff", "b")


@pytest.fixture(scope="module")
def build_dir(paper_build):
    return paper_build


@pytest.fixture(scope="module")
def unzipped(build_dir):
    return unpacked_fmus(build_dir, {"native": "native/ControllerPID.fmu", "python": "ControllerPID.fmu"})


class Slave:
    """One ControllerPID instance through FMPy's FMU2Slave, by variable name, on t_k = k h."""

    def __init__(self, unzipped, kind, init=True, **start):
        md, path = unzipped[kind]
        self.name = f"pid-{kind}-{uuid.uuid4().hex[:8]}"
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=path, modelIdentifier="ControllerPID",
                             instanceName=self.name)
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
        self.k = 0
        if init:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.set(**start)
            self.fmu.exitInitializationMode()

    def set(self, **values):
        self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h=1e-3, **inputs):
        if inputs:
            self.set(**inputs)
        status = self.fmu.doStep(self.k * h, h)
        self.k += 1
        return status

    def errors(self):
        return [m for s, _c, m in fmu_messages(self.name) if s >= 3]


def _status(fn, *args, **kwargs):
    """The status of an FMI call that FMPy reports as an exception (fmi2Discard 2, fmi2Error 3)."""
    with pytest.raises(FMICallException) as info:
        fn(*args, **kwargs)
    return info.value.status


def _run(s, steps, seed):
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(steps):
        s.step(r=0.01 * rng.normal() if k % 300 < 200 else 0.0, y=0.01 * rng.normal())
        rows.append(s.get(*OUTPUTS))
    return np.array(rows)


@pytest.mark.parametrize("kind", ["python", "native"])
def test_validators_clean(build_dir, kind):
    assert_validators_clean(build_dir / ("native" if kind == "native" else "") / "ControllerPID.fmu")


def test_the_fmus_carry_the_rules_tuning_for_the_designs_plant_and_crossover(build_dir, unzipped):
    d = design.read_design(build_dir / "design.json")
    # the QLQG/LTR loop's crossover at the operating point of G (spec 2), not the TFL's 11.18 rad/s
    w_c = next(r["value"] for r in d.specs["crossover"]["per_operating_point"] if r["R"] == d.gain_point_R())
    assert w_c == pytest.approx(9.16, abs=0.01)
    expected = pid_baseline(d.plant, w_c)
    with zipfile.ZipFile(build_dir / "ControllerPID.fmu") as zf:
        data = json.loads(zf.read("resources/pid.json"))
    assert data["schema"] == "qlqg-pid/1" and data["plant"] == d.plant.parameters
    tuning = data["tuning"]
    assert {k: v for k, v in tuning.items() if k not in PARAMS} == \
        {k: v for k, v in expected.to_dict().items() if k not in PARAMS}
    # the parameters to 16 digits (what a start value holds): the same floats everywhere
    assert {k: tuning[k] for k in PARAMS} == pytest.approx(expected.gains(), rel=1e-15)
    for kind in ("python", "native"):
        md = unzipped[kind][0]
        starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
        assert starts == {k: tuning[k] for k in PARAMS}
        tunable = {v.name for v in md.modelVariables if v.variability == "tunable"}
        assert tunable == set(PARAMS)
        outs = [v for v in md.modelVariables if v.causality == "output"]
        assert [v.name for v in outs] == list(OUTPUTS)
        assert all(v.unit for v in md.modelVariables)
    py, nat = unzipped["python"][0], unzipped["native"][0]
    assert [(v.name, v.valueReference, v.causality, v.variability, v.start, v.unit) for v in py.modelVariables] \
        == [(v.name, v.valueReference, v.causality, v.variability, v.start, v.unit) for v in nat.modelVariables]
    assert all(not u.dependencies for u in py.outputs) and all(not u.dependencies for u in nat.outputs)
    with zipfile.ZipFile(build_dir / "native" / "ControllerPID.fmu") as zf:
        assert b'<File name="pid_model.c"' in zf.read("modelDescription.xml")
        assert {"sources/pid_model.c", "sources/pid_fmi.c", "sources/fmi2_slave.c"} <= set(zf.namelist())


def test_native_gives_the_pythonfmus_bits_under_random_inputs(unzipped):
    a, b = Slave(unzipped, "python"), Slave(unzipped, "native")
    try:
        ra, rb = _run(a, 2000, 7), _run(b, 2000, 7)
        assert np.abs(ra).max() > 0.0
        assert ra.tobytes() == rb.tobytes(), np.max(np.abs(ra - rb), axis=0)
        # a tuned gain reaches both the same way
        for s in (a, b):
            s.set(Kp=0.5, T_f=0.02)
        assert a.get(*OUTPUTS) == b.get(*OUTPUTS)
        assert _run(a, 300, 8).tobytes() == _run(b, 300, 8).tobytes()
    finally:
        a.fmu.freeInstance()
        b.fmu.freeInstance()


@pytest.mark.parametrize("ssp", ["ServoLoopPID.ssp", "native/ServoLoopPID.ssp"])
def test_ssp_loop_equals_the_python_model_with_the_plant_model(build_dir, ssp):
    """Plant T_c = 0 through the SSP's parameter binding; the master's Jacobi loop is the test's."""
    A = math.radians(5.0)
    res = cosim.simulate(build_dir / ssp, step_deg=5.0, stop_time=2.0, parameters={"Plant.T_c": 0.0})
    with zipfile.ZipFile(build_dir / "ControllerPID.fmu") as zf:
        tuning = PIDTuning(**{k: v for k, v in json.loads(zf.read("resources/pid.json"))["tuning"].items()
                              if k != "rule"})
    _t, y = cosimulate(tuning, lambda _t: A, 2.0)
    assert res.data.size == y.size
    # the pythonfmu plant is the plant model itself; the native plant its C twin (1e-9 of the peak)
    tol = 0.0 if "native" not in ssp else 1e-9 * np.max(np.abs(y))
    assert np.max(np.abs(res["y"] - y)) <= tol
    # (the overshoot, 8.3 % here, is the feed-forward's T_c / N_G pushing a plant without friction:
    # the rule's b holds 5 % for the loop alone, tests/test_pid_baseline.py)


def test_the_pid_and_the_compensators_share_one_process(build_dir):
    """controller_fmu/ is shipped whole in every controller FMU: whichever loads first serves all."""
    for ssp in ("ServoLoopPID.ssp", "ServoLoop.ssp", "ServoLoopLQG.ssp", "ServoLoopPID.ssp"):
        res = cosim.simulate(build_dir / ssp, step_deg=5.0, stop_time=0.2)
        assert res.complete and np.all(np.isfinite(res["u"]))


@pytest.mark.parametrize("kind", ["python", "native"])
def test_bad_values_answer_a_status_with_a_message(unzipped, kind):
    bad = 3 if kind == "native" else 2          # native: fmi2Error; pythonfmu: fmi2Discard on doStep
    s = Slave(unzipped, kind)
    try:
        _run(s, 50, 1)
        state = s.fmu.getFMUstate()
        before = s.get(*OUTPUTS)
        for name, value, match in (("y", math.nan, "must be finite|is not finite"),
                                   ("Kp", -1.0, "Kp = -1.0 must be >= 0|Kp = -1 must be >= 0|must be >= 0"),
                                   ("T_f", 0.0, "must be > 0")):
            if kind == "native":
                assert _status(s.set, **{name: value}) == bad
            else:
                s.set(**{name: value})               # logged at error status; doStep refused
                assert _status(s.step) == bad
            assert any(name in m and __import__("re").search(match, m) for m in s.errors()), s.errors()
            assert s.get(*OUTPUTS) == before
            s.fmu.setFMUstate(state)
            s.k = 50
        for h in (0.0, -1e-3):
            assert _status(s.fmu.doStep, s.k * 1e-3, h) == bad
            assert any("h" in m and "> 0" in m for m in s.errors())
            assert s.get(*OUTPUTS) == before
            s.fmu.setFMUstate(state)
        s.step(r=0.01, y=0.0)                        # still usable
        s.fmu.freeFMUstate(state)
    finally:
        s.fmu.freeInstance()


def test_a_negative_gain_at_initialization_fails_it_with_the_name(unzipped):
    s = Slave(unzipped, "native", init=False)
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(Ki=-0.5)
        assert _status(s.fmu.exitInitializationMode) == 3
        assert any("PID parameter Ki = -0.5 must be >= 0" in m for m in s.errors()), s.errors()
    finally:
        s.fmu.freeInstance()


@pytest.mark.parametrize("kind", ["python", "native"])
def test_replay_after_restore_is_bitwise_identical(unzipped, kind):
    s = Slave(unzipped, kind)
    try:
        _run(s, 300, 1)
        k0 = s.k
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        first = _run(s, 400, 2)
        s.fmu.setFMUstate(state)
        s.k = k0
        assert _run(s, 400, 2).tobytes() == first.tobytes()
        restored = s.fmu.deSerializeFMUstate(blob)
        s.fmu.setFMUstate(restored)
        s.k = k0
        assert _run(s, 400, 2).tobytes() == first.tobytes()
        s.fmu.freeFMUstate(state)
        s.fmu.freeFMUstate(restored)
    finally:
        s.fmu.freeInstance()

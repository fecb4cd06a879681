"""qlqg.cosim.master on the real built FMUs: grid, coupling schemes, results, failures."""
from __future__ import annotations

import json
import math
import textwrap
import zipfile

import numpy as np
import pytest

from qlqg.cosim.master import CosimError, StepInput, run_system, simulate
from qlqg.cosim.ssp import Connection, SystemDescription, servo_system, servo_view

from cosim_support import built, declare_no_feedthrough, design_dict


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _hand_loop(dd, controller, amplitude, h, n, algorithm):
    """The discrete coupling written out with the model modules (no FMI)."""
    from qlqg.cosim.reference import compensator_from_design, plant_from_design

    comp = compensator_from_design(dd, controller)
    plant = plant_from_design()
    z = np.zeros(4)
    u = comp.output(z)
    plant.reset((0.0, 0.0, 0.0, 0.0), u, 0.0)
    ys, us = [0.0], [u]
    for _ in range(n):
        y = plant.x[0]
        plant.step(u, 0.0, h)
        y_for_comp = plant.x[0] if algorithm == "gauss-seidel" else y
        z, u = comp.step(z, amplitude, y_for_comp, h)
        ys.append(plant.x[0])
        us.append(u)
    return np.array(ys), np.array(us)


def test_grid_is_exact_and_columns_are_named(build_dir, tmp_path):
    h = 0.1   # 0.1 is not a binary fraction: a running sum would drift off k*h
    res = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=2.0, step_size=h,
                   out=tmp_path / "r.csv")
    t = res["time"]
    assert len(t) == 21
    assert np.array_equal(t[:-1], np.arange(20) * h)
    assert t[-1] == 2.0
    assert sum([h] * 20) != 2.0            # what the exact grid avoids
    assert res.names[:4] == ("time", "r", "y", "u")
    assert "Plant.theta_L" in res.names and "Controller.u" in res.names and "Plant.stuck" in res.names
    assert np.array_equal(res["y"], res["Plant.theta_L"])
    assert np.array_equal(res["u"], res["Controller.u"])
    assert np.all(res["r"] == math.radians(5.0))
    assert res.complete


def test_csv_and_sidecar(build_dir, tmp_path):
    out = tmp_path / "sub" / "step.csv"
    res = simulate(build_dir / "ServoLoop.ssp", step_deg=0.5, stop_time=0.2, out=out)
    lines = out.read_text().splitlines()
    assert lines[0].split(",")[:4] == ["time", "r", "y", "u"]
    back = np.genfromtxt(out, delimiter=",", names=True, deletechars="")
    assert back.dtype.names == res.names
    for name in res.names:
        np.testing.assert_array_equal(back[name], res[name])     # %.17g round-trips
    meta = json.loads((tmp_path / "sub" / "step.meta.json").read_text())
    assert meta["complete"] is True and meta["error"] is None
    assert meta["rows"] == 201 and meta["step_size"] == 1e-3 and meta["algorithm"] == "jacobi"


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("controller,ssp", [("qlqg", "ServoLoop.ssp"), ("lqg", "ServoLoopLQG.ssp")])
def test_coupling_scheme_matches_the_discrete_loop(build_dir, algorithm, controller, ssp):
    """Jacobi: both step with values at t_k; Gauss-Seidel (Plant, Controller): the
    compensator steps with the plant's fresh y(t_{k+1})."""
    h, n, A = 1e-3, 300, math.radians(5.0)
    res = simulate(build_dir / ssp, step_deg=5.0, stop_time=n * h, step_size=h, algorithm=algorithm)
    y, u = _hand_loop(design_dict(build_dir), controller, A, h, n, algorithm)
    np.testing.assert_allclose(res["y"], y, rtol=0, atol=1e-12 * A)
    np.testing.assert_allclose(res["u"], u, rtol=1e-10, atol=1e-12)


def test_jacobi_and_gauss_seidel_differ(build_dir):
    a = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.3)
    b = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.3, algorithm="gauss-seidel")
    d = np.max(np.abs(a["y"] - b["y"])) / math.radians(5.0)
    assert 1e-5 < d < 1e-2


def test_paths_and_ssp_give_the_same_result(build_dir):
    a = simulate(build_dir / "ServoLoop.ssp", step_deg=50.0, stop_time=0.5)
    b = simulate(controller=build_dir / "Controller.fmu", plant=build_dir / "Plant.fmu",
                 step_deg=50.0, stop_time=0.5)
    assert a.names == b.names
    for name in a.names:
        np.testing.assert_array_equal(a[name], b[name])


def test_input_function_and_parameters(build_dir):
    A = math.radians(5.0)
    late = simulate(build_dir / "ServoLoop.ssp", r=StepInput(A, t_step=0.1), stop_time=0.3)
    assert np.all(late["y"][late["time"] <= 0.1] == 0.0)           # nothing moves before the step
    assert late["r"][late["time"] < 0.1].max() == 0.0 and late["r"][-1] == A
    # the plant parameter T_c = 0 (linear plant) changes the response
    lin = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.3, parameters={"Plant.T_c": 0.0})
    fric = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.3)
    assert np.max(np.abs(lin["y"] - fric["y"])) > 1e-4 * A


@pytest.mark.parametrize("kwargs,match", [
    (dict(step_size=0.0), "step_size"),
    (dict(step_size=-1e-3), "step_size"),
    (dict(stop_time=1.0005, step_size=1e-3), "integer multiple"),
    (dict(algorithm="euler"), "algorithm"),
    (dict(step_deg=float("nan")), "step_deg"),
    (dict(parameters={"Plant.nope": 1.0}), "parameters"),
])
def test_bad_arguments(build_dir, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate(build_dir / "ServoLoop.ssp", **kwargs)


def test_either_ssp_or_two_fmus(build_dir):
    with pytest.raises(ValueError, match="either ssp"):
        simulate(build_dir / "ServoLoop.ssp", controller=build_dir / "Controller.fmu")
    with pytest.raises(ValueError, match="both"):
        simulate(controller=build_dir / "Controller.fmu")


def test_missing_fmu(build_dir, tmp_path):
    with pytest.raises(CosimError, match=r"component 'Plant'.*does not exist") as ei:
        simulate(controller=build_dir / "Controller.fmu", plant=tmp_path / "nope.fmu", out=tmp_path / "m.csv")
    assert ei.value.component == "Plant"
    meta = json.loads((tmp_path / "m.partial.meta.json").read_text())
    assert meta["complete"] is False and "does not exist" in meta["error"]
    assert not (tmp_path / "m.csv").exists() and not (tmp_path / "m.partial.csv").exists()
    with pytest.raises(CosimError, match="does not exist"):
        simulate(tmp_path / "nope.ssp", out=tmp_path / "s.csv")
    assert json.loads((tmp_path / "s.partial.meta.json").read_text())["complete"] is False
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "s.meta.json").exists()


def test_corrupt_fmu(build_dir, tmp_path):
    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(CosimError, match=r"component 'Controller'.*corrupt") as ei:
        simulate(controller=bad, plant=build_dir / "Plant.fmu")
    assert ei.value.component == "Controller"
    # a zip without modelDescription.xml
    bad2 = tmp_path / "Bad2.fmu"
    with zipfile.ZipFile(bad2, "w") as zf:
        zf.writestr("readme.txt", "no model description")
    with pytest.raises(CosimError, match="component 'Plant'"):
        simulate(controller=build_dir / "Controller.fmu", plant=bad2)


def test_rejected_parameter_names_component_and_fmu_message(build_dir, tmp_path):
    out = tmp_path / "p.csv"
    with pytest.raises(CosimError) as ei:
        simulate(build_dir / "ServoLoop.ssp", parameters={"Plant.J_m": -1.0}, out=out)
    e = ei.value
    assert e.component == "Plant" and e.status in ("Discard", "Error", "Fatal")
    assert "J_m" in str(e) and any("J_m" in m for m in e.messages)      # the FMU's own message
    assert e.result is not None and not e.result.complete
    assert json.loads((tmp_path / "p.partial.meta.json").read_text())["complete"] is False


_FAILING = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real
from pythonfmu.enums import Fmi2Status


class {cls}(Fmi2Slave):
    """Test stand-in for the plant: y integrates u; fails deliberately at t >= 0.05 s."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.theta_L = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("theta_L", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        if t >= 0.05 - 1e-12:
            self.log("deliberate test failure at t = %.6f" % t, status=Fmi2Status.error)
            {fail}
        self.theta_L += 1e-4 * h * self.u
        return True
'''


def _failing_fmu(tmp_path, cls, fail):
    from qlqg.artefacts.build import build_fmu

    script = tmp_path / f"{cls.lower()}_slave.py"
    script.write_text(textwrap.dedent(_FAILING.format(cls=cls, fail=fail)))
    fmu = build_fmu(script, tmp_path, documentation=False)
    declare_no_feedthrough(fmu)
    return fmu


def test_failure_mid_run_keeps_partial_results(build_dir, tmp_path):
    """A plant that answers fmi2Discard with a logged error at t = 0.05 s."""
    fmu = _failing_fmu(tmp_path, "FailDiscard", "return False")
    out = tmp_path / "fail.csv"
    with pytest.raises(CosimError) as ei:
        simulate(controller=build_dir / "Controller.fmu", plant=fmu, step_deg=5.0, out=out)
    e = ei.value
    assert e.component == "Plant" and e.function == "fmi2DoStep" and e.status == "Discard"
    assert e.time == pytest.approx(0.05, abs=1e-12)
    assert "t = 0.05" in str(e) and "fmi2Discard" in str(e) and "deliberate test failure" in str(e)
    assert any("deliberate test failure at t = 0.050000" in m for m in e.messages)
    part = e.result
    assert not part.complete and len(part.data) == 51             # t = 0 ... 0.05
    assert part["time"][-1] == pytest.approx(0.05)
    assert not out.exists()
    back = np.genfromtxt(tmp_path / "fail.partial.csv", delimiter=",", names=True, deletechars="")
    assert len(back) == 51
    np.testing.assert_array_equal(back["y"], part["y"])
    meta = json.loads((tmp_path / "fail.partial.meta.json").read_text())
    assert meta["complete"] is False and "Plant" in meta["error"] and meta["rows"] == 51
    # the FMUs were freed and the process is fine: the next run works
    ok = simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.05)
    assert ok.complete


_FATAL_RUN = """
import json, os, sys
from qlqg.cosim.master import CosimError, simulate
try:
    simulate(controller=sys.argv[1], plant=sys.argv[2], step_deg=5.0, out=sys.argv[3])
    print(json.dumps({"raised": False}))
except CosimError as e:
    print(json.dumps({"raised": True, "component": e.component, "status": e.status,
                      "time": e.time, "text": str(e), "rows": len(e.result.data)}))
sys.stdout.flush()
os._exit(0)
"""


def test_fatal_failure_is_reported(build_dir, tmp_path):
    """A slave that raises: pythonfmu answers fmi2Fatal. Run in a child process, because
    pythonfmu's exception path leaves the embedded interpreter corrupted (a later garbage
    collection may crash the process); the master must still report and not hang."""
    import subprocess
    import sys

    fmu = _failing_fmu(tmp_path, "FailRaise", "raise RuntimeError('boom')")
    out = tmp_path / "fatal.csv"
    p = subprocess.run([sys.executable, "-c", _FATAL_RUN, str(build_dir / "Controller.fmu"), str(fmu),
                        str(out)], capture_output=True, text=True, timeout=120)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    assert line, p.stdout + p.stderr
    r = json.loads(line[-1])
    assert r["raised"] and r["component"] == "Plant" and r["status"] == "Fatal"
    assert r["time"] == pytest.approx(0.05) and r["rows"] == 51 and "fmi2Fatal" in r["text"]
    assert json.loads((tmp_path / "fatal.partial.meta.json").read_text())["complete"] is False


def test_algebraic_loop_is_reported(build_dir, tmp_path):
    """Outputs without a dependencies attribute depend on all inputs (FMI 2.0): a loop of them
    is an algebraic loop, which an explicit fixed-step master must refuse."""
    from qlqg.artefacts.build import build_fmu

    script = tmp_path / "loopy_slave.py"
    script.write_text(textwrap.dedent(_FAILING.format(cls="Loopy", fail="return False")))
    fmu = build_fmu(script, tmp_path, documentation=False)       # no dependencies declared
    sysd = SystemDescription("Loop", {"A": fmu, "B": build_dir / "Controller.fmu"}, [
        Connection("B", "u", "A", "u"), Connection("A", "theta_L", "B", "y"),
        Connection(None, "r", "B", "r"), Connection("A", "theta_L", None, "y")],
        inputs=["r"], outputs=["y"])
    # the controller declares no feedthrough, so this loop is explicit...
    res = run_system(sysd, {"r": lambda t: 0.1}, stop_time=0.01)
    assert res.complete
    # ...a loop of two undeclared components is not
    sysd2 = SystemDescription("Loop2", {"A": fmu, "B": fmu}, [
        Connection("A", "theta_L", "B", "u"), Connection("B", "theta_L", "A", "u"),
        Connection("A", "theta_L", None, "y")], inputs=[], outputs=["y"])
    with pytest.raises(CosimError, match="algebraic loop"):
        run_system(sysd2, stop_time=0.01)


def test_servo_system_topology(build_dir):
    s = servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu", command=0.1,
                     plant_parameters={"J_L": 0.08})
    assert {str(c) for c in s.connections} == {"Controller.u -> Plant.u", "Plant.theta_L -> Controller.y"}
    assert s.inputs == [] and s.outputs == [] and list(s.components) == ["Plant", "Controller"]
    assert s.parameters == {"Controller.r": 0.1, "Plant.J_L": 0.08}
    # the master's view: r drives Controller.r (its binding dropped), y and u are recorded
    v = servo_view(s)
    assert {str(c) for c in v.connections} == {"r -> Controller.r", "Controller.u -> Plant.u",
                                               "Plant.theta_L -> Controller.y", "Plant.theta_L -> y",
                                               "Controller.u -> u"}
    assert v.inputs == ["r"] and v.outputs == ["y", "u"] and v.parameters == {"Plant.J_L": 0.08}


def test_values_are_exchanged_at_initialization(build_dir):
    """Plant starting at theta_L = r: the compensator must see y(0) = r before its first step
    (innovation y - Cz - r = 0, z stays 0, u stays 0, the load stays put). Without the
    exchange at initialization it would see y = 0 and drive the load away."""
    r0 = 0.1
    res = simulate(build_dir / "ServoLoop.ssp", r=lambda t: r0, stop_time=0.2,
                   parameters={"Plant.theta_L_start": r0})
    assert res["y"][0] == r0
    assert np.max(np.abs(res["y"] - r0)) < 1e-12 and np.max(np.abs(res["u"])) < 1e-12
    moved = simulate(build_dir / "ServoLoop.ssp", r=lambda t: r0, stop_time=0.2)
    assert np.max(np.abs(moved["u"])) > 1e-3          # the same command from y = 0 does move it


def test_a_failed_run_keeps_the_earlier_result(build_dir, tmp_path):
    """A good CSV and sidecar survive a later failed run byte for byte; the failure's rows go to
    ``<stem>.partial.csv`` and its sidecar says why; the next good run removes the stale pair."""
    out = tmp_path / "keep.csv"
    simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.2, out=out)
    side = tmp_path / "keep.meta.json"
    before = out.read_bytes(), side.read_bytes()
    failing = _failing_fmu(tmp_path, "FailKeep", "return False")
    for kwargs in ({"ssp": tmp_path / "missing.ssp"},
                   {"controller": build_dir / "Plant.fmu", "plant": build_dir / "Controller.fmu"},
                   {"controller": build_dir / "Controller.fmu", "plant": failing}):
        with pytest.raises(CosimError):
            simulate(**kwargs, step_deg=5.0, stop_time=0.2, out=out)
        assert (out.read_bytes(), side.read_bytes()) == before, kwargs
        meta = json.loads((tmp_path / "keep.partial.meta.json").read_text())
        assert meta["complete"] is False and meta["error"]
    assert len(np.genfromtxt(tmp_path / "keep.partial.csv", delimiter=",", names=True)) == 51
    simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.1, out=out)
    assert not (tmp_path / "keep.partial.csv").exists()
    assert not (tmp_path / "keep.partial.meta.json").exists()
    assert not [f for f in tmp_path.glob(".*")]      # no temporaries

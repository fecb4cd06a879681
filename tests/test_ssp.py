"""ServoLoop.ssp: SSP 1.0 schema validity, topology, atomic writing, and two independent masters
(FMPy's fmpy.ssp.simulate_ssp and an fmu-manipulation-toolbox container run by fmpy.simulate_fmu)
agreeing with cosim.master."""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.master import StepInput, simulate
from cosim.ssp import Connection, SSPError, read_ssp, servo_system, write_servo_ssp, write_ssp

from cosim_support import built


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _schema():
    """The SSP 1.0 SystemStructureDescription schema shipped with FMPy (read independently here)."""
    import fmpy.ssp
    from lxml import etree

    xsd = Path(fmpy.ssp.__file__).parent / "schema" / "SystemStructureDescription.xsd"
    return etree.XMLSchema(etree.parse(str(xsd)))


@pytest.mark.parametrize("name,controller", [("ServoLoop", "Controller"), ("ServoLoopLQG", "ControllerLQG")])
def test_built_ssp_is_valid_ssp_1_0(build_dir, name, controller):
    from lxml import etree

    path = build_dir / f"{name}.ssp"
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        assert names == {"SystemStructure.ssd", "resources/Plant.fmu", "resources/Controller.fmu"}
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
        # the embedded FMUs are byte copies of the built ones
        assert zf.read("resources/Plant.fmu") == (build_dir / "Plant.fmu").read_bytes()
        assert zf.read("resources/Controller.fmu") == (build_dir / f"{controller}.fmu").read_bytes()
    schema = _schema()
    assert schema.validate(root), schema.error_log
    assert root.get("version") == "1.0" and root.get("name") == name


def test_ssd_connections_and_system_connectors(build_dir):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(build_dir / "ServoLoop.ssp"), validate=True)
    sys_ = ssd.system
    kinds = {c.name: c.kind for c in sys_.connectors}
    assert kinds == {"r": "input", "y": "output", "u": "output"}
    conns = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in sys_.connections}
    assert conns == {
        (None, "r", "Controller", "r"),
        ("Controller", "u", "Plant", "u"),
        ("Plant", "theta_L", "Controller", "y"),
        ("Plant", "theta_L", None, "y"),
        ("Controller", "u", None, "u"),
    }
    comps = {c.name: c.source for c in sys_.elements}
    assert comps == {"Plant": "resources/Plant.fmu", "Controller": "resources/Controller.fmu"}
    units = {u.name: (u.kg, u.m, u.s, u.rad) for u in ssd.units}
    assert units["rad"] == (0, 0, 0, 1) and units["N.m"] == (1, 2, -2, 0)


def test_read_ssp_roundtrip(build_dir, tmp_path):
    s = read_ssp(build_dir / "ServoLoop.ssp", tmp_path)
    assert s.name == "ServoLoop" and s.inputs == ["r"] and s.outputs == ["y", "u"]
    assert set(s.components) == {"Plant", "Controller"}
    assert all(Path(p).is_file() for p in s.components.values())


def test_bad_connector_is_refused_and_nothing_written(build_dir, tmp_path):
    target = tmp_path / "Bad.ssp"
    sysd = servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu", name="Bad")
    sysd.connections[1] = Connection("Controller", "torque", "Plant", "u")
    with pytest.raises(SSPError, match="no variable 'torque'"):
        write_ssp(target, sysd)
    assert not target.exists() and not list(tmp_path.glob(".Bad.ssp*"))
    # causality mismatch: an input used as a start connector
    sysd = servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu", name="Bad")
    sysd.connections[2] = Connection("Controller", "y", "Plant", "u")
    with pytest.raises(SSPError):
        write_ssp(target, sysd)
    with pytest.raises(SSPError, match="does not exist"):
        write_servo_ssp(target, tmp_path / "missing.fmu", build_dir / "Plant.fmu")


def test_failed_write_keeps_the_previous_file(build_dir, tmp_path):
    target = tmp_path / "ServoLoop.ssp"
    write_servo_ssp(target, build_dir / "Controller.fmu", build_dir / "Plant.fmu")
    before = target.read_bytes()
    with pytest.raises(SSPError):
        write_servo_ssp(target, build_dir / "Controller.fmu", tmp_path / "missing.fmu")
    assert target.read_bytes() == before


def test_unvalid_ssd_is_rejected(tmp_path):
    bad = tmp_path / "x.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("SystemStructure.ssd", '<ssd:SystemStructureDescription xmlns:ssd='
                    '"http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0"/>')
    with pytest.raises(SSPError, match="validate"):
        read_ssp(bad, tmp_path)
    with pytest.raises(SSPError, match="not an SSP archive"):
        (tmp_path / "y.ssp").write_text("plain text")
        read_ssp(tmp_path / "y.ssp", tmp_path)


# ----------------------------------------------------------------------- independent masters
H = 1e-3


def _ours(ssp, deg):
    # the step starts at t = h: the other masters start every connector at 0, so
    # the compensator sees r = 0 during the first step there, as here
    return simulate(ssp, r=StepInput(math.radians(deg), t_step=H), step_size=H, stop_time=2.0)


@pytest.mark.parametrize("ssp,deg", [("ServoLoop.ssp", 0.5), ("ServoLoop.ssp", 50.0), ("ServoLoopLQG.ssp", 5.0)])
def test_fmpy_simulate_ssp_agrees(build_dir, ssp, deg):
    """fmpy.ssp.simulate_ssp: Jacobi too, but (read from fmpy/ssp/simulation.py) each row is
    labelled with the step's start time while holding the values after the step, and a system
    input reaches the component one step late (connections are applied after the steps). So
    its row k is our row k + 1, and it is given r(t + h)."""
    from fmpy.ssp.simulation import simulate_ssp

    A = math.radians(deg)
    ours = _ours(build_dir / ssp, deg)
    theirs = simulate_ssp(str(build_dir / ssp), stop_time=2.0, step_size=H,
                          input={"r": lambda t: A if t + H >= H - 1e-12 else 0.0})
    n = min(len(theirs), len(ours.data) - 1)
    assert n >= 1999
    np.testing.assert_allclose(theirs["time"][:n], ours["time"][:n], atol=1e-9)
    gap = np.max(np.abs(theirs["y"][:n] - ours["y"][1:n + 1])) / A
    assert gap <= 1e-3
    assert np.max(np.abs(theirs["Plant.theta_L"][:n] - ours["Plant.theta_L"][1:n + 1])) / A <= 1e-3


def test_container_fmu_agrees(build_dir, tmp_path):
    """fmu-manipulation-toolbox's fmucontainer builds one FMU from ServoLoop.ssp; FMPy's
    simulate_fmu runs it with r as an input table."""
    import fmpy

    work = tmp_path / "container"
    work.mkdir()
    shutil.copy(build_dir / "ServoLoop.ssp", work / "ServoLoop.ssp")
    tool = Path(sys.executable).parent / "fmucontainer"
    cmd = [str(tool)] if tool.exists() else [sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmucontainer"]
    p = subprocess.run(cmd + ["-container", f"ServoLoop.ssp:{H}"], cwd=work, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    container = work / "ServoLoop.fmu"
    assert container.is_file()
    md = fmpy.read_model_description(str(container))
    assert {v.name for v in md.modelVariables if v.causality == "input"} == {"r"}
    assert {v.name for v in md.modelVariables if v.causality == "output"} == {"y", "u"}
    for deg in (0.5, 50.0):
        A = math.radians(deg)
        table = np.array([(0.0, 0.0), (H, 0.0), (H, A), (2.0, A)], dtype=[("time", float), ("r", float)])
        theirs = fmpy.simulate_fmu(str(container), start_time=0.0, stop_time=2.0, step_size=H,
                                   output_interval=H, input=table, output=["y", "u"])
        ours = _ours(build_dir / "ServoLoop.ssp", deg)
        n = min(len(theirs), len(ours.data))
        assert n >= 2000
        np.testing.assert_allclose(theirs["time"][:n], ours["time"][:n], atol=1e-9)
        gap = np.max(np.abs(theirs["y"][:n] - ours["y"][:n])) / A
        assert gap <= 1e-3

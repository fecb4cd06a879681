"""ServoLoop.ssp: SSP 1.0 schema validity, topology and parameter bindings, atomic writing, and
independent engines loading it unmodified (FMPy's fmpy.ssp.simulate_ssp, libcosim through
libcosimpy, ecos through ecospy; plus an fmu-manipulation-toolbox container of the loop run by
fmpy.simulate_fmu) agreeing with qlqg.cosim.master."""
from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from qlqg.cosim.master import StepInput, simulate
from qlqg.cosim.ssp import Connection, SSPError, read_ssp, servo_system, write_servo_ssp, write_ssp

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


def test_ssd_connections_and_parameter_bindings(build_dir):
    """No system-level connectors (libcosim and ecos refuse connections to them): two
    component connections, and inline SSV bindings of the design's plant and of the command."""
    from fmpy.ssp.ssd import read_ssd

    from cosim_support import design_dict

    ssd = read_ssd(str(build_dir / "ServoLoop.ssp"), validate=True)
    sys_ = ssd.system
    assert sys_.connectors == []
    conns = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in sys_.connections}
    assert conns == {("Controller", "u", "Plant", "u"), ("Plant", "theta_L", "Controller", "y")}
    comps = {c.name: c for c in sys_.elements}
    assert {n: c.source for n, c in comps.items()} == {"Plant": "resources/Plant.fmu",
                                                        "Controller": "resources/Controller.fmu"}
    bound = {n: {p.name: float(p.value) for b in c.parameterBindings for s in b.parameterValues
                 for p in s.parameters} for n, c in comps.items()}
    assert bound["Plant"] == design_dict(build_dir)["plant"]
    assert bound["Controller"] == {"r": math.radians(5.0)}
    # the command is bound, not declared: FMPy's simulate_ssp would overwrite a declared input
    assert "r" not in {c.name for c in comps["Controller"].connectors}
    units = {u.name: (u.kg, u.m, u.s, u.rad) for u in ssd.units}
    assert units["rad"] == (0, 0, 0, 1) and units["N.m"] == (1, 2, -2, 0)


def test_read_ssp_roundtrip(build_dir, tmp_path):
    from cosim_support import design_dict

    s = read_ssp(build_dir / "ServoLoop.ssp", tmp_path)
    assert s.name == "ServoLoop" and s.inputs == [] and s.outputs == []
    assert set(s.components) == {"Plant", "Controller"}
    assert all(Path(p).is_file() for p in s.components.values())
    plant = {f"Plant.{k}": v for k, v in design_dict(build_dir)["plant"].items()}
    assert s.parameters == {**plant, "Controller.r": math.radians(5.0)}


def test_bad_connector_is_refused_and_nothing_written(build_dir, tmp_path):
    target = tmp_path / "Bad.ssp"
    sysd = servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu", name="Bad")
    sysd.connections[0] = Connection("Controller", "torque", "Plant", "u")
    with pytest.raises(SSPError, match="no variable 'torque'"):
        write_ssp(target, sysd)
    assert not target.exists() and not list(tmp_path.glob(".Bad.ssp*"))
    # causality mismatch: an input used as a start connector
    sysd = servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu", name="Bad")
    sysd.connections[1] = Connection("Controller", "y", "Plant", "u")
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
N = 2000


def _engine(engine, ssp, tmp_path):
    """Run an SSP in libcosim or ecos (tests/third_party_engines.py, in a subprocess with
    libtbb on LD_LIBRARY_PATH); returns the values after each step (row k: t = (k + 1) h)."""
    from third_party_engines import run_engine

    return run_engine(engine, ssp, tmp_path / f"{engine}-{Path(ssp).stem}.npz", h=H, n=N)


def _fmpy(ssp):
    """fmpy.ssp.simulate_ssp with the SSP's bindings (it does not read them itself). Its row k is
    labelled with the step's start time and holds the values after the step."""
    from fmpy.ssp.simulation import simulate_ssp

    from qlqg.cosim.ssp import fmpy_parameter_set

    res = simulate_ssp(str(ssp), stop_time=N * H, step_size=H, parameter_set=fmpy_parameter_set(ssp))
    return {"time": res["time"] + H, "Plant.theta_L": res["Plant.theta_L"], "Controller.u": res["Controller.u"]}


def _agree(theirs, ours, A):
    """Largest gap of theta_L relative to the step A, and of u, after aligning the rows."""
    n = len(theirs["time"])
    assert n >= N and len(ours.data) == N + 1
    np.testing.assert_allclose(theirs["time"][:N], ours["time"][1:], rtol=0, atol=1e-12)
    gap_y = np.max(np.abs(theirs["Plant.theta_L"][:N] - ours["Plant.theta_L"][1:])) / abs(A)
    gap_u = np.max(np.abs(theirs["Controller.u"][:N] - ours["Controller.u"][1:]))
    return gap_y, gap_u


@pytest.fixture(scope="module")
def other_plant_ssps(build_dir, tmp_path_factory):
    """SSPs binding a servo other than the one in Plant.fmu's start values (T_c = 0.2, J_L = 0.08,
    the paper's FMUs otherwise) and commands of 0.5 and 50 deg: an engine that ignored the
    bindings would run another loop."""
    from qlqg.cosim.ssp import write_servo_ssp

    d = tmp_path_factory.mktemp("bound")
    plant = {**design_dict_of(build_dir)["plant"], "T_c": 0.2, "J_L": 0.08}
    out = {}
    for deg in (0.5, 50.0):
        out[deg] = write_servo_ssp(d / f"Bound{int(deg * 10)}.ssp", build_dir / "Controller.fmu",
                                   build_dir / "Plant.fmu", command=math.radians(deg), plant_parameters=plant)
    return out


def design_dict_of(build_dir):
    from cosim_support import design_dict
    return design_dict(build_dir)


CASES = [("built", "ServoLoop.ssp"), ("built", "ServoLoopLQG.ssp"), ("bound", 0.5), ("bound", 50.0)]


def _case(build_dir, other_plant_ssps, kind, which):
    return build_dir / which if kind == "built" else other_plant_ssps[which]


@pytest.mark.parametrize("kind,which", CASES)
@pytest.mark.parametrize("engine", ["fmpy", "libcosim", "ecos"])
def test_other_engines_agree_with_the_master(build_dir, other_plant_ssps, tmp_path, engine, kind, which):
    """The SSP, unmodified, in fmpy.ssp.simulate_ssp, libcosim (libcosimpy) and ecos (ecospy)
    gives the master's loop: the same bound command and plant, the same Jacobi coupling."""
    ssp = _case(build_dir, other_plant_ssps, kind, which)
    ours = simulate(ssp, step_size=H, stop_time=N * H)      # step_deg: the SSP's bound command
    A = ours["r"][0]
    assert A == pytest.approx(math.radians(5.0 if kind == "built" else which), rel=1e-15)
    theirs = _fmpy(ssp) if engine == "fmpy" else _engine(engine, ssp, tmp_path)
    gap_y, gap_u = _agree(theirs, ours, A)
    assert gap_y <= 1e-12 and gap_u <= 1e-9 * max(1.0, np.max(np.abs(ours["u"])))


def test_bindings_change_the_loop(build_dir, other_plant_ssps):
    """The bound plant is not the FMU's start-value plant: the master with the bindings differs
    from the master without them by far more than the engines' agreement above."""
    bound = simulate(other_plant_ssps[50.0], step_size=H, stop_time=N * H)
    start_values = simulate(controller=build_dir / "Controller.fmu", plant=build_dir / "Plant.fmu",
                            step_deg=50.0, step_size=H, stop_time=N * H)
    assert np.max(np.abs(bound["y"] - start_values["y"])) / math.radians(50.0) > 1e-2


def test_container_fmu_agrees(build_dir, tmp_path):
    """fmu-manipulation-toolbox's fmucontainer builds one FMU from the servo loop with system
    connectors r, y, u (:func:`qlqg.cosim.ssp.servo_view` written by the generic writer; fmucontainer
    ignores SSV parameter bindings, so it gets the command as a system input instead); FMPy's
    simulate_fmu runs it with r as an input table."""
    import fmpy

    from qlqg.cosim.ssp import servo_view

    work = tmp_path / "container"
    work.mkdir()
    loop = servo_view(servo_system(build_dir / "Controller.fmu", build_dir / "Plant.fmu"))
    write_ssp(work / "ServoLoop.ssp", loop, stop_time=2.0)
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
        # the step at t = h: the container starts every connector at 0, so the compensator
        # sees r = 0 during the first step there, as here
        ours = simulate(build_dir / "ServoLoop.ssp", r=StepInput(A, t_step=H), step_size=H, stop_time=2.0)
        n = min(len(theirs), len(ours.data))
        assert n >= 2000
        np.testing.assert_allclose(theirs["time"][:n], ours["time"][:n], atol=1e-9)
        gap = np.max(np.abs(theirs["y"][:n] - ours["y"][:n])) / A
        assert gap <= 1e-3

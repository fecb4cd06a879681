"""A plant FMU from another tool, with its own port names, in the servo loop: `qlqg cosim
--map`, `qlqg ssp --map`, and the refusal of a port the FMU does not have (issue 9, item 5).

The stand-in for the other tool's FMU is a plain pythonfmu slave (no model-structure
dependencies, other variable names) that steps this project's plant model, so the loop
it closes must be the loop of Plant.fmu to the last bit."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from qlqg.cosim.master import StepInput, simulate

from cosim_support import built

_OTHER_TOOL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

from plant_fmu.model import StickSlipServo


class OtherToolServo(Fmi2Slave):
    """The paper's servo, as another tool would export it: ports MotorTorque, LoadTorque, LoadAngle."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.MotorTorque = 0.0
        self.LoadTorque = 0.0
        self.LoadAngle = 0.0
        self.register_variable(Real("MotorTorque", causality=Fmi2Causality.input))
        self.register_variable(Real("LoadTorque", causality=Fmi2Causality.input))
        self.register_variable(Real("LoadAngle", causality=Fmi2Causality.output))
        self._model = None

    def exit_initialization_mode(self):
        self._model = StickSlipServo(u0=self.MotorTorque, tau_d0=self.LoadTorque)

    def do_step(self, t, h):
        self._model.step(self.MotorTorque, self.LoadTorque, h)
        self.LoadAngle = float(self._model.x[0])
        return True
'''


@pytest.fixture(scope="module")
def b(tmp_path_factory):
    return built(tmp_path_factory)


@pytest.fixture(scope="module")
def other_fmu(tmp_path_factory):
    from qlqg.artefacts.build import PLANT_RUNTIME_FILES, PLANT_SCRIPT, build_fmu, stage_package

    d = tmp_path_factory.mktemp("other-tool")
    script = d / "other_tool_servo.py"
    script.write_text(textwrap.dedent(_OTHER_TOOL))
    pkg = stage_package(PLANT_SCRIPT.parent, PLANT_RUNTIME_FILES, d / "stage")
    return build_fmu(script, d / "fmu", [pkg], documentation=False)


def qlqg(*args):
    return subprocess.run([sys.executable, "-m", "qlqg.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def _csv(path):
    return np.genfromtxt(path, delimiter=",", names=True, deletechars="")


MAP = ["--map", "u=MotorTorque", "--map", "theta_L=LoadAngle"]


def test_cosim_with_mapped_ports_is_the_loop_of_plant_fmu(b, other_fmu, tmp_path):
    p = qlqg("cosim", "--controller", b / "Controller.fmu", "--plant", other_fmu, *MAP,
             "--step-deg", "50", "--out", tmp_path / "other.csv")
    assert p.returncode == 0, p.stderr
    ours = simulate(controller=b / "Controller.fmu", plant=b / "Plant.fmu", step_deg=50.0)
    other = _csv(tmp_path / "other.csv")
    np.testing.assert_array_equal(other["y"], ours["y"])
    np.testing.assert_array_equal(other["u"], ours["u"])
    np.testing.assert_array_equal(other["Plant.LoadAngle"], ours["Plant.theta_L"])
    assert abs(ours["y"][-1]) > 0.5 * np.radians(50)
    meta = json.loads((tmp_path / "other.meta.json").read_text())
    assert meta["source"]["ports"] == {"u": "MotorTorque", "theta_L": "LoadAngle"}
    # the disturbance through a mapped port
    p = qlqg("cosim", "--controller", b / "Controller.fmu", "--plant", other_fmu, *MAP,
             "--map", "tau_d=LoadTorque", "--tau-d", "0.05", "--tau-d-time", "1",
             "--out", tmp_path / "dist.csv")
    assert p.returncode == 0, p.stderr
    dist_ours = simulate(controller=b / "Controller.fmu", plant=b / "Plant.fmu", tau_d=StepInput(0.05, 1.0))
    np.testing.assert_array_equal(_csv(tmp_path / "dist.csv")["y"], dist_ours["y"])
    assert np.max(np.abs(dist_ours["y"] - simulate(controller=b / "Controller.fmu",
                                                   plant=b / "Plant.fmu")["y"])) > 1e-4


def test_ssp_for_the_other_plant(b, other_fmu, tmp_path):
    """`qlqg ssp --map` writes an SSP that the master and libcosim run as the mapped loop."""
    ssp = tmp_path / "OtherLoop.ssp"
    p = qlqg("ssp", "--controller", b / "Controller.fmu", "--plant", other_fmu, *MAP,
             "--step-deg", "5", "--out", ssp)
    assert p.returncode == 0, p.stderr
    from fmpy.ssp.ssd import read_ssd
    conns = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in read_ssd(str(ssp)).system.connections}
    assert conns == {("Controller", "u", "Plant", "MotorTorque"), ("Plant", "LoadAngle", "Controller", "y")}
    p = qlqg("cosim", "--ssp", ssp, "--out", tmp_path / "s.csv")
    assert p.returncode == 0, p.stderr
    got, ref = _csv(tmp_path / "s.csv"), simulate(b / "ServoLoop.ssp")
    np.testing.assert_array_equal(got["y"], ref["y"])
    # a third-party engine loads it unmodified
    from third_party_engines import run_engine
    lc = run_engine("libcosim", ssp, tmp_path / "lc.npz", signals=("Plant.LoadAngle",))
    assert np.max(np.abs(lc["Plant.LoadAngle"] - ref["y"][1:])) <= 1e-12


@pytest.mark.parametrize("cmd", ["cosim", "ssp"])
@pytest.mark.parametrize("maps,needle", [
    (["--map", "u=Torque", "--map", "theta_L=LoadAngle"], "u=Torque"),
    (["--map", "u=MotorTorque", "--map", "theta_L=LoadTorque"], "theta_L=LoadTorque"),
    (["--map", "u=MotorTorque"], "no Real output 'theta_L'"),
    ([], "no Real input 'u'"),
    (["--map", "speed=MotorTorque"], "not a loop role"),
])
def test_a_port_the_fmu_lacks_is_refused_before_the_run(b, other_fmu, tmp_path, capsys, cmd, maps, needle):
    from qlqg.cli import main

    out = tmp_path / "o" / ("x.ssp" if cmd == "ssp" else "x.csv")
    rc = main([cmd, "--controller", str(b / "Controller.fmu"), "--plant", str(other_fmu), *maps,
               "--out", str(out)])
    line = capsys.readouterr().err.strip()
    assert rc == 1, line
    assert len(line.splitlines()) == 1 and needle in line, line
    if "loop role" not in needle:
        assert str(other_fmu) in line                         # names the FMU...
        assert "LoadAngle" in line or "MotorTorque" in line   # ...and lists its ports
    assert not (tmp_path / "o").exists()


def test_ssp_help_names_the_roles(capsys):
    from qlqg.cli import main

    with pytest.raises(SystemExit) as ei:
        main(["ssp", "--help"])
    assert ei.value.code == 0
    text = capsys.readouterr().out
    assert "usage: qlqg ssp" in text and "theta_L" in text and "--map" in text


@pytest.mark.parametrize("param,needle", [("Plant.J_L=-1", "J_L"), ("Plant.T_c=-0.1", "T_c"),
                                          ("Controller.J_L=0", "J_L")])
def test_ssp_refuses_a_non_physical_param_and_keeps_the_earlier_file(b, tmp_path, capsys, param, needle):
    """`qlqg ssp --param` with a value the FMU rejects: one line naming it, exit 1, the old SSP kept."""
    from qlqg.cli import main

    out = tmp_path / "Loop.ssp"
    assert main(["ssp", "--controller", str(b / "Controller.fmu"), "--plant", str(b / "Plant.fmu"),
                 "--out", str(out)]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    rc = main(["ssp", "--controller", str(b / "Controller.fmu"), "--plant", str(b / "Plant.fmu"),
               "--param", param, "--out", str(out)])
    line = capsys.readouterr().err.strip()
    assert rc == 1, line
    assert len(line.splitlines()) == 1 and param.split("=")[0] in line and needle in line, line
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Loop.ssp"]


def test_cosim_ssp_disturbance_without_the_port_names_the_ssp(b, other_fmu, tmp_path, capsys):
    """--tau-d on an SSP whose plant has no input tau_d: the message names the SSP's Plant and its
    inputs, not a temporary file, and does not suggest --map (refused with --ssp)."""
    from qlqg.cli import main

    ssp = tmp_path / "Other.ssp"
    assert main(["ssp", "--controller", str(b / "Controller.fmu"), "--plant", str(other_fmu), *MAP,
                 "--out", str(ssp)]) == 0
    capsys.readouterr()
    rc = main(["cosim", "--ssp", str(ssp), "--tau-d", "0.05", "--out", str(tmp_path / "o" / "x.csv")])
    line = capsys.readouterr().err.strip()
    assert rc == 1, line
    assert len(line.splitlines()) == 1, line
    assert str(ssp) in line and "Plant" in line and "LoadTorque" in line and "tau_d" in line, line
    assert "qlqg-cosim-check" not in line and "--map" not in line, line
    assert not (tmp_path / "o").exists()


def test_messages_name_what_each_command_accepts(b, other_fmu, tmp_path, capsys):
    """An unknown --map role lists the roles of that command (cosim: also tau_d), and
    --param Controller.r points to the options that set the command in that command."""
    from qlqg.cli import main

    fmus = ["--controller", str(b / "Controller.fmu"), "--plant", str(other_fmu)]
    assert main(["cosim", *fmus, "--map", "speed=X", "--out", str(tmp_path / "x.csv")]) == 1
    line = capsys.readouterr().err.strip()
    assert "the roles are 'u', 'theta_L', 'tau_d'" in line, line
    assert main(["ssp", *fmus, "--map", "speed=X", "--out", str(tmp_path / "x.ssp")]) == 1
    line = capsys.readouterr().err.strip()
    assert "the roles are 'u', 'theta_L'" in line and "tau_d" not in line, line
    # the loop role tau_d is not rewritten as the flag --tau-d (qlqg.cli.flag_names)
    assert main(["cosim", *fmus, *MAP, "--tau-d", "0.05", "--out", str(tmp_path / "x.csv")]) == 1
    line = capsys.readouterr().err.strip()
    assert "has no Real input 'tau_d'" in line and "the loop's role 'tau_d'" in line, line
    assert line.endswith("name it with --map tau_d=PORT"), line
    assert main(["cosim", *fmus, *MAP, "--map", "tau_d=Nope", "--tau-d", "0.05",
                 "--out", str(tmp_path / "x.csv")]) == 1
    line = capsys.readouterr().err.strip()
    assert line.startswith("qlqg cosim: error: --map tau_d=Nope: "), line
    assert main(["ssp", *fmus, *MAP, "--param", "Controller.r=0.1", "--out", str(tmp_path / "x.ssp")]) == 1
    line = capsys.readouterr().err.strip()
    assert "--step-deg" in line and "--reference" not in line, line
    assert main(["cosim", *fmus, *MAP, "--param", "Controller.r=0.1", "--out", str(tmp_path / "x.csv")]) == 1
    line = capsys.readouterr().err.strip()
    assert "--step-deg" in line and "--reference" in line, line
    assert main(["cosim", *fmus, "--map", "u=LoadAngle", "--map", "theta_L=LoadAngle",
                 "--out", str(tmp_path / "x.csv")]) == 1
    line = capsys.readouterr().err.strip()
    assert "has 'LoadAngle' as an output, not an input" in line, line
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("cmd", ["cosim", "ssp"])
@pytest.mark.parametrize("maps,needle", [
    (["--map", "theta_L=omega_L"], "its output 'omega_L' has unit 'rad/s', not the role's 'rad'"),
    (["--map", "u=tau_d", "--map", "theta_L=twist"], None),       # units right (N.m, rad): accepted
    (["--map", "theta_L=tau_f"], "its output 'tau_f' has unit 'N.m', not the role's 'rad'"),
])
def test_a_port_of_another_unit_is_refused_before_the_run(b, tmp_path, capsys, cmd, maps, needle):
    # issue 27 item 14: --map theta_L=omega_L (a rad/s port in the rad role) ran silently
    from qlqg.cli import main

    out = tmp_path / "o" / ("x.ssp" if cmd == "ssp" else "x.csv")
    rc = main([cmd, "--controller", str(b / "Controller.fmu"), "--plant", str(b / "Plant.fmu"), *maps,
               "--out", str(out), *(["--stop-time", "0.01"] if cmd == "cosim" else [])])
    line = capsys.readouterr().err.strip()
    if needle is None:
        assert rc == 0, line
        return
    assert rc == 1 and len(line.splitlines()) == 1 and needle in line, line
    assert not (tmp_path / "o").exists()


def test_a_port_without_a_unit_is_taken_as_the_roles(other_fmu):
    # the other tool's FMU declares no units: nothing contradicts the role, so it is accepted
    from qlqg.cosim_options import check_ports
    from qlqg.cosim.ssp import LOOP_PORTS

    check_ports(other_fmu, {"u": "MotorTorque", "theta_L": "LoadAngle"}, LOOP_PORTS)

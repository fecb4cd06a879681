"""A servo other than the paper's, end to end: the design's plant reaches every artefact
(Plant.fmu's start values, the SSPs' bindings, the sweep's nominal sample) and the
co-simulated loop is the monolithic reference loop of that plant (issue 9, items 1-3)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qlqg.cosim.reference import simulate_reference

ROOT = Path(__file__).resolve().parent.parent
OTHER = {"T_c": 0.2, "J_L": 0.08}


def _qlqg(*args, cwd):
    return subprocess.run([sys.executable, "-m", "qlqg.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """`qlqg design --plant plant.toml` and `qlqg build` for T_c = 0.2, J_L = 0.08, as a user would."""
    work = tmp_path_factory.mktemp("other-servo")
    (work / "plant.toml").write_text("[plant]\nT_c = 0.2\nJ_L = 0.08\n")
    p = _qlqg("design", "--plant", "plant.toml", "--out", "alt/design.json", cwd=work)
    assert p.returncode == 0, p.stderr
    stale = work / "alt" / "sampled" / "ControllerSampled.fmu"      # of an earlier build, another design
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"PK")
    p = _qlqg("build", "--design", "alt/design.json", "--out", "alt", cwd=work)
    assert p.returncode == 0, p.stderr
    assert not stale.parent.exists() and f"removed {Path('alt') / 'sampled' / 'ControllerSampled.fmu'}" in p.stdout
    return work


def _starts(fmu):
    import fmpy

    md = fmpy.read_model_description(str(fmu))
    return {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}


def test_plant_fmu_and_ssps_carry_the_designs_plant(other):
    from fmpy.ssp.ssd import read_ssd

    alt = other / "alt"
    plant = json.loads((alt / "design.json").read_text())["plant"]
    assert {k: plant[k] for k in OTHER} == OTHER
    starts = _starts(alt / "Plant.fmu")
    assert {k: starts[k] for k in plant} == plant
    ctrl = _starts(alt / "Controller.fmu")
    assert {k: ctrl[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")} == \
        {k: plant[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")}
    for ssp in ("ServoLoop.ssp", "ServoLoopLQG.ssp"):
        el = {e.name: e for e in read_ssd(str(alt / ssp)).system.elements}["Plant"]
        bound = {p.name: float(p.value) for b in el.parameterBindings for s in b.parameterValues
                 for p in s.parameters}
        assert bound == plant


def test_the_plant_fmu_runs_the_designs_plant(other, tmp_path):
    """The instance's defaults are the start values (resources/plant.json): the free plant
    under a constant torque accelerates as the designed load does, not as the paper's."""
    from qlqg.cosim.master import run_system
    from qlqg.cosim.ssp import SystemDescription
    from plant_fmu.model import StickSlipServo

    system = SystemDescription("Open", {"Plant": other / "alt" / "Plant.fmu"}, [], inputs=[], outputs=[])
    res = run_system(system, parameters={"Plant.u": 0.01}, stop_time=0.5, step_size=1e-3)
    plant = json.loads((other / "alt" / "design.json").read_text())["plant"]
    model = StickSlipServo(**plant)
    for _ in range(500):
        model.step(0.01, 0.0, 1e-3)
    assert res["Plant.theta_L"][-1] == pytest.approx(model.x[0], rel=1e-12, abs=1e-15)
    assert abs(res["Plant.theta_L"][-1]) > 1e-4


@pytest.mark.parametrize("ssp,controller", [("ServoLoop.ssp", "qlqg"), ("ServoLoopLQG.ssp", "lqg")])
def test_cosim_of_the_other_servo_is_its_reference_loop(other, ssp, controller):
    """`qlqg cosim --ssp alt/...` equals qlqg.cosim.reference for that plant within the co-simulation
    bar of test_reference (1 % of the step), and is far from the loop of the paper's plant."""
    out = other / f"alt_{controller}.csv"
    p = _qlqg("cosim", "--ssp", f"alt/{ssp}", "--step-deg", "2", "--out", out, cwd=other)
    assert p.returncode == 0, p.stderr
    res = np.genfromtxt(out, delimiter=",", names=True, deletechars="")
    A = math.radians(2.0)
    assert res["r"][0] == pytest.approx(A, rel=1e-15)
    design = other / "alt" / "design.json"

    def gap(ref):
        k = np.round(res["time"] / 1e-3).astype(int)
        return float(np.max(np.abs(res["y"] - ref["y"][k]))) / A

    ref = simulate_reference(design, controller, step_deg=2.0)
    assert np.max(np.abs(ref["y"])) > 0.5 * A
    assert gap(ref) <= 0.01
    from plant_fmu.model import SERVO_DEFAULTS
    paper = simulate_reference(design, controller, step_deg=2.0, plant_parameters=SERVO_DEFAULTS)
    assert gap(paper) > 0.02


def test_sweep_nominal_sample_is_the_designs_plant(other):
    from qlqg.studies.sweep.cases import PLANT_PARAMETERS
    from qlqg.studies.sweep.sweep import build_cases, load_fmus, plant_nominal

    designed = json.loads((other / "alt" / "design.json").read_text())["plant"]
    plant = {k: designed[k] for k in PLANT_PARAMETERS}      # what a sweep varies
    assert {"T_c", "J_L"} <= set(plant)
    bundle = load_fmus(other / "alt", ["qlqg"])
    assert plant_nominal(bundle) == plant
    cases = build_cases(bundle, amplitudes_deg=[5.0], controllers=["qlqg"], samples=3, seed=1)
    nominal = [c for c in cases if c.sample == 0]
    assert nominal and all(c.parameters == plant for c in nominal)
    drawn = [c.parameters for c in cases if c.sample > 0]
    assert drawn and all(d != plant for d in drawn)
    # drawn around the designed load, within the default bounds (not around the paper's 0.0426)
    from qlqg.studies.sweep.cases import DEFAULT_BOUNDS
    for d in drawn:
        for name, b in DEFAULT_BOUNDS.items():
            assert abs(d[name] / plant[name] - 1.0) <= b + 1e-12


def test_build_plant_refuses_a_bad_servo_and_writes_nothing(tmp_path):
    from qlqg.artefacts.build import build_plant
    from plant_fmu.model import SERVO_DEFAULTS

    with pytest.raises(ValueError, match="J_L"):
        build_plant(tmp_path, {**SERVO_DEFAULTS, "J_L": -1.0})
    with pytest.raises(ValueError, match="unknown"):
        build_plant(tmp_path, {**SERVO_DEFAULTS, "K": 1.0})
    assert list(tmp_path.iterdir()) == []


def test_an_unusable_plant_resource_fails_initialization(tmp_path):
    """A Plant.fmu whose resources/plant.json is broken (edited by hand) refuses to initialize,
    naming the resource, instead of running the paper's servo in its place."""
    from cosim_support import replace_in_member

    from qlqg.artefacts.build import build_plant
    from qlqg.cosim.master import CosimError, run_system
    from qlqg.cosim.ssp import SystemDescription

    good = build_plant(tmp_path / "good", {"J_m": 1.42e-5, "B_m": 2e-4, "N_G": 100.0, "K_G": 6000.0,
                                           "J_L": 0.08, "T_c": 0.2})
    bad = tmp_path / "Plant.fmu"
    replace_in_member(good, bad, "resources/plant.json", b'"J_L": 0.08', b'"J_L": "heavy"')
    system = SystemDescription("Open", {"Plant": bad}, [], inputs=[], outputs=[])
    with pytest.raises(CosimError, match="plant.json") as ei:
        run_system(system, stop_time=0.01)
    assert "J_L" in str(ei.value)
    assert run_system(SystemDescription("Open", {"Plant": good}, []), stop_time=0.01).complete

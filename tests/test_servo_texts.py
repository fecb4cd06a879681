"""True texts for the servo at hand: FMU descriptions and the report's verdicts.

Another servo than the paper's (the issue's new user's, T_c = 0.5 N.m, J_L = 0.2 kg.m2): its
FMUs must not call themselves the paper's servo, they name the servo they carry, and z[1] is
described as what it is in closed loop (the compensator is driven by y - r, so z[1] tracks
y - r, not theta_L). Its LQG/LTR loop does not move the load at 0.5 deg (the command lies in
the loop's stiction dead band): the report must say the load never moves instead of judging
the speed of a response that is not there.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

import design
from plant_fmu.model import SERVO_DEFAULTS, describe_servo

OTHER = {"J_m": 3e-5, "B_m": 1e-4, "N_G": 50.0, "K_G": 2e4, "J_L": 0.2, "T_c": 0.5}
PAPER_CLAIM = "paper's servo"
OLD_CLAIM = "of the QLQG/LTR paper's position servo"


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """Design, pythonfmu FMUs and SSPs of the other servo (no native build: not needed here)."""
    from qlqg.artefacts.build import build_controllers, build_plant
    from qlqg.cosim.ssp import write_servo_ssp

    out = tmp_path_factory.mktemp("other-servo")
    d = design.design(design.servo_plant(**OTHER), R=(1e-2, 1e-4, 1e-6))
    design.write_design(d, out / "design.json")
    build_plant(out, OTHER)
    build_controllers(out / "design.json", out)
    for ssp, ctrl in (("ServoLoop.ssp", "Controller.fmu"), ("ServoLoopLQG.ssp", "ControllerLQG.fmu")):
        write_servo_ssp(out / ssp, out / ctrl, out / "Plant.fmu", command=math.radians(0.5),
                        plant_parameters=OTHER)
    return d, out


def _root(fmu):
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def _var_descriptions(root):
    return {sv.get("name"): sv.get("description") or "" for sv in root.find("ModelVariables")}


def test_describe_servo_claims_the_paper_only_for_the_papers_servo():
    assert describe_servo(SERVO_DEFAULTS).endswith("(the QLQG/LTR paper's servo, section 3)")
    text = describe_servo(OTHER)
    assert PAPER_CLAIM not in text
    assert "J_L = 0.2 kg.m2" in text and "T_c = 0.5 N.m" in text and "N_G = 50," in text
    # five of the six parameters (a compensator's model) are not the claim of a whole servo
    five = {k: v for k, v in SERVO_DEFAULTS.items() if k != "T_c"}
    assert PAPER_CLAIM not in describe_servo(five)


@pytest.mark.parametrize("fmu", ["Plant.fmu", "Controller.fmu", "ControllerLQG.fmu"])
def test_fmu_descriptions_name_the_servo_they_carry(other, fmu):
    _, out = other
    root = _root(out / fmu)
    text = root.get("description")
    assert OLD_CLAIM not in text and PAPER_CLAIM not in text
    for k, v in OTHER.items():
        assert f"{k} = {v:g}" in text, (k, text)
    for name, desc in _var_descriptions(root).items():
        assert PAPER_CLAIM not in desc and OLD_CLAIM not in desc, name


def test_paper_servo_plant_fmu_says_it_is_the_papers(tmp_path):
    from qlqg.artefacts.build import build_plant

    build_plant(tmp_path, SERVO_DEFAULTS)
    assert "(the QLQG/LTR paper's servo, section 3)" in _root(tmp_path / "Plant.fmu").get("description")


@pytest.mark.parametrize("fmu", ["Controller.fmu", "ControllerLQG.fmu"])
def test_z_descriptions_say_what_the_states_track(other, fmu):
    _, out = other
    desc = _var_descriptions(_root(out / fmu))
    assert "theta_L - r" in desc["z[1]"] and "y - r" in desc["z[1]"]
    assert "estimate of theta_L " not in desc["z[1]"] and not desc["z[1]"].endswith("estimate of theta_L")
    assert "omega_L" in desc["z[2]"] and "twist" in desc["z[3]"] and "omega_m" in desc["z[4]"]


def test_z1_tracks_y_minus_r_in_closed_loop(other):
    """Co-simulated with the FMUs: at the end of a 50 deg step, z[1] is nearer y - r than y.

    The two readings (estimate of theta_L = y, or of theta_L - r = y - r) differ by r, so the
    decision boundary is |r|/2 from each."""
    from qlqg.cosim.master import simulate

    _, out = other
    res = simulate(out / "ServoLoop.ssp", step_deg=50.0, stop_time=2.0, step_size=1e-3)
    names = res.data.dtype.names
    z1 = res.data[next(n for n in names if n.endswith("z[1]"))]
    y, r = res["y"], res["r"]
    half = abs(float(r[-1])) / 2.0
    assert abs(z1[-1] - (y[-1] - r[-1])) < half
    assert abs(z1[-1] - y[-1]) > half


def test_native_descriptions_name_the_servo(other):
    from qlqg.artefacts.native import native_model_description

    d, out = other
    data = design.design_to_dict(d)
    for ident, servo in (("Plant", None), ("Controller", data["plant"]), ("ControllerLQG", data["plant"])):
        with zipfile.ZipFile(out / f"{ident}.fmu") as zf:
            twin = zf.read("modelDescription.xml")
        root = native_model_description(twin, ident, ["x.c"], "{0}", servo=servo)
        text = root.get("description")
        assert OLD_CLAIM not in text and PAPER_CLAIM not in text
        assert "Native build" in text and "T_c = 0.5 N.m" in text and "J_L = 0.2 kg.m2" in text
        assert "theta_L - r" in _var_descriptions(root).get("z[1]", "theta_L - r")


# ---------------------------------------------------------------------------- verdicts
@pytest.fixture(scope="module")
def stuck_runs(other):
    from qlqg.studies.experiments import run_experiment

    d, out = other
    return d, [run_experiment(out, c, a) for c in ("lqg", "qlqg") for a in (0.5, 50.0)]


def test_a_response_that_never_moves_is_called_stuck(stuck_runs):
    from qlqg.cosim.metrics import SETTLING_THRESHOLD
    from qlqg.report.markdown import deadband, never_moves, render_report

    d, exps = stuck_runs
    small = next(e for e in exps if e.controller == "lqg" and e.amplitude_deg == 0.5)
    # the case: the LQG/LTR loop's dead band holds a 0.5 deg command (rest is an equilibrium)
    assert math.radians(0.5) <= deadband(d)["lqg"]["e_max_rad"]
    assert np.max(np.abs(small.y / small.r[-1])) < SETTLING_THRESHOLD and never_moves(small)
    assert not any(never_moves(e) for e in exps if e.amplitude_deg == 50.0)
    text = render_report(d, exps)
    row = next(ln for ln in text.splitlines() if ln.startswith("| LQG/LTR: very slow response for small input"))
    err = f"{100 * small.metrics['steady_state_error']:.2f} % error"
    assert "the load never moves: stuck" in row and err in row and "**stuck**" in row
    assert "at rest after" not in row and "| **no** |" not in row and "| yes |" not in row
    assert "within the dead band" in row
    table = next(ln for ln in text.splitlines() if ln.startswith("| LQG/LTR | 0.5 deg"))
    assert "stuck: never moves" in table


def test_stuck_steps_are_left_out_of_the_overshoot_verdict(stuck_runs):
    from qlqg.report.markdown import never_moves, overshoot_row

    _, exps = stuck_runs
    lqg = [e for e in exps if e.controller == "lqg"]
    assert never_moves(lqg[0])
    row = overshoot_row("no overshoot", lqg)
    moving = max(e.metrics["overshoot_pct"] for e in lqg if not never_moves(e))
    assert f"max {moving:.3g} %" in row and "the load never moves" in row
    assert row.endswith("for the steps that move |")
    assert overshoot_row("no overshoot", lqg[:1]).endswith("| not judged (every step is stuck) |")

"""The command line tells what happened: ``validate -v`` shows its logging and the traceback,
port names in messages stay port names, and a command beyond the design's operating range
says so on the console and in ``meta.json``."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim_support import built

ROOT = Path(__file__).resolve().parents[1]


def _qlqg(*args, timeout=300):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "qlqg", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return built(tmp_path_factory)


# ------------------------------------------------------------ qlqg validate --verbose
def test_validate_verbose_prints_its_logging_and_the_traceback(build, tmp_path):
    (tmp_path / "empty").mkdir()
    args = ("validate", "--design", build / "design.json", "--build", tmp_path / "empty", "--out", tmp_path / "v")
    quiet = _qlqg(*args)
    loud = _qlqg(*args, "-v")
    assert quiet.returncode == loud.returncode == 1
    assert "Traceback" not in quiet.stderr and "qlqg.studies.validation:" not in quiet.stderr
    assert quiet.stderr.strip().splitlines() == [
        f"qlqg validate: error: '{tmp_path / 'empty' / 'Plant.fmu'}' not found; "
        f"run `qlqg build --out {tmp_path / 'empty'}` first"]
    err = loud.stderr
    assert "qlqg.studies.validation: design " in err and "operating points, R = 0.1, 0.01" in err, err
    assert "Traceback (most recent call last)" in err and "load_fmus" in err, err
    assert err.rstrip().endswith(quiet.stderr.rstrip()), err      # the same one-line error, last


# ------------------------------------------------------------ port names are not flags
def test_a_port_list_in_an_error_names_tau_d_not_the_flag(build, tmp_path, capsys):
    from qlqg.cli import main

    base = ["cosim", "--controller", str(build / "Controller.fmu"), "--plant", str(build / "Plant.fmu"),
            "--stop-time", "0.01", "--out", str(tmp_path / "c.csv")]
    assert main([*base, "--map", "u=MotorTorque"]) == 1
    err = capsys.readouterr().err
    assert "has no Real input 'MotorTorque'" in err and "its Real inputs: 'tau_d', 'u'" in err, err
    assert "--tau-d" not in err, err
    assert main([*base, "--param", "Plant.J_x=1"]) == 1
    err = capsys.readouterr().err
    assert "Plant has no variable 'J_x'; its settable variables: 'B_m', 'J_L'" in err, err
    assert "'tau_d'" in err and "--tau-d" not in err, err


def test_flag_names_keeps_a_components_variable_and_still_rewrites_the_argument():
    from qlqg.cli import flag_names

    flags = {"tau_d": "--tau-d", "step_size": "--step-size"}
    assert flag_names("Plant.tau_d=2 refused", flags) == "Plant.tau_d=2 refused"
    assert flag_names("tau_d=2 and step_size must be > 0", flags) == "--tau-d 2 and --step-size must be > 0"


# ------------------------------------------------------------ the design's operating range
def test_the_paper_designs_range_holds_its_operating_range_and_not_a_million_degrees(build):
    from qlqg.cosim.operating_range import check_amplitude, design_range, range_from_fmu

    data = json.loads((build / "design.json").read_text())
    r = design_range(data)
    assert r == range_from_fmu(build / "Controller.fmu") == range_from_fmu(build / "ControllerLQG.fmu")
    assert r["R"] == [1e-7, 0.1]
    sig = sorted(math.degrees(p["sigma"]["x1"]) for p in data["qlqg_ltr"]["operating_points"])
    assert r["sigma_theta_L_deg"] == pytest.approx([sig[0], sig[-1]])
    lo, hi = r["amplitude_deg"]
    assert lo == pytest.approx(sig[0]) and hi == pytest.approx(3 * sig[-1])
    assert lo < 0.5 and 50 < hi < 1e3                    # the paper's 0.5 ... 50 deg is inside
    for a in (0.5, 5, 50, -50):
        assert check_amplitude(r, a, "x")[1] is None
    rec, text = check_amplitude(r, 1e6, "--step-deg 1e6")
    assert rec["beyond_operating_range"] is True and text.startswith("--step-deg 1e6: ") and "above" in text
    assert "below" in check_amplitude(r, lo / 2, "x")[1]
    assert design_range({"qlqg_ltr": {"operating_points": []}, "model": {"C": [[1, 0, 0, 0]]}}) is None
    assert range_from_fmu(build / "Plant.fmu") is None   # no design inside: nothing to check


def _meta(csv):
    return json.loads(Path(csv).with_suffix(".meta.json").read_text())


def test_a_step_beyond_the_operating_range_warns_once_and_is_recorded(build, tmp_path, capsys):
    from qlqg.cli import main

    base = ["cosim", "--controller", str(build / "Controller.fmu"), "--plant", str(build / "Plant.fmu"),
            "--stop-time", "0.05"]
    assert main([*base, "--step-deg", "1e6", "--out", str(tmp_path / "big.csv")]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "operating range" in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("qlqg cosim: warning: --step-deg 1e6: a command amplitude of 1e+06 deg is "
                               "above the design's operating range 0.0402 ... 122 deg"), lines[0]
    assert "R = 1e-07 ... 0.1" in lines[0] and "beyond_operating_range = true" in lines[0]
    meta = _meta(tmp_path / "big.csv")
    assert meta["beyond_operating_range"] is True
    rng = meta["operating_range"]
    assert rng["command_amplitude_deg"] == 1e6 and rng["R"] == [1e-7, 0.1]
    assert rng["amplitude_deg"][0] < 0.5 and 50 < rng["amplitude_deg"][1] < 1e3

    assert main([*base, "--step-deg", "5", "--out", str(tmp_path / "five.csv")]) == 0
    assert "operating range" not in capsys.readouterr().err
    meta = _meta(tmp_path / "five.csv")
    assert meta["beyond_operating_range"] is False and meta["operating_range"]["command_amplitude_deg"] == 5


def test_a_reference_beyond_the_operating_range_warns_and_is_recorded(build, tmp_path, capsys):
    from qlqg.cli import main

    ref = tmp_path / "r.csv"
    ref.write_text("time,r\n0,0\n0.01,100\n0.05,100\n")       # 100 rad = 5730 deg
    assert main(["cosim", "--controller", str(build / "Controller.fmu"), "--plant", str(build / "Plant.fmu"),
                 "--stop-time", "0.05", "--reference", str(ref), "--out", str(tmp_path / "ref.csv")]) == 0
    err = capsys.readouterr().err
    assert f"qlqg cosim: warning: --reference {ref} (largest |r| 5730 deg): a command amplitude" in err, err
    meta = _meta(tmp_path / "ref.csv")
    assert meta["beyond_operating_range"] is True
    assert meta["operating_range"]["command_amplitude_deg"] == pytest.approx(math.degrees(100))


def test_sweep_amplitudes_beyond_the_operating_range_warn_before_any_case(build, capsys):
    from qlqg.sweep_cli import _warn_operating_range

    _warn_operating_range(build, ["qlqg", "lqg"], [0.5, 5.0, 50.0])
    assert capsys.readouterr().err == ""
    _warn_operating_range(build, ["lqg"], [0.001, 5.0, 500.0, 1e6])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("qlqg sweep: warning: --amplitudes-deg: 3 of 4 amplitudes (0.001, 500, 1e+06) are "
                             "outside the design's operating range 0.0402 ... 122 deg"), err[0]
    _warn_operating_range(build, ["qlqg"], None)           # the default amplitudes: nothing to say
    assert capsys.readouterr().err == ""


def test_qlqg_run_names_every_problem_in_one_error_line(monkeypatch, tmp_path, capsys):
    # issue 27 item 17: two failed side studies printed two "qlqg run: error:" lines, and a
    # diverged experiment none (exit 0); the summary is the run's own data class
    import numpy as np

    import qlqg.run
    from qlqg.cli import main
    from qlqg.studies.experiments import Experiment

    t = np.linspace(0, 2, 201)
    bad = Experiment("lqg", 50.0, t, np.full_like(t, 0.87), 0.87 * np.exp(14 * t), 0 * t,
                     {"status": "diverged"})
    ok = Experiment("qlqg", 50.0, t, np.full_like(t, 0.87), np.full_like(t, 0.87), 0 * t, {"status": "ok"})

    def fake_run(out, **kw):
        return qlqg.run.RunSummary(out_dir=tmp_path, design_path=tmp_path / "design.json", artefacts={},
                                   experiments=[bad, ok], figures={}, report=tmp_path / "report.md",
                                   failed_studies=[("montecarlo", "DesignError: A"), ("psi", "ConvergenceError: B")])

    monkeypatch.setattr(qlqg.run, "run", fake_run)
    assert main(["run", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("qlqg run: error: 3 problems: LQG/LTR 50 deg diverged; side study montecarlo "
                             "failed: DesignError: A; side study psi failed: ConvergenceError: B;"), err

"""End to end: ``qlqg run --out DIR`` in a child process, plus the build / cosim / run CLI errors."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_support import built

ROOT = Path(__file__).resolve().parent.parent


def qlqg(*args, cwd=None, timeout=300):
    """Run the CLI as a user would (``python -m qlqg.cli`` = the ``qlqg`` console script)."""
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "qlqg.cli", *map(str, args)], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_qlqg_run_end_to_end(tmp_path):
    out = tmp_path / "out"
    p = qlqg("run", "--out", out)
    assert p.returncode == 0, p.stdout + p.stderr
    # progress lines, one per stage
    for stage in ("[1/6] design", "[2/6] build", "[3/6] co-simulate", "[4/6] check", "[5/6] figures",
                  "[6/6] report", "done in"):
        assert stage in p.stdout
    import re
    # steady-state errors with their unit, e.g. "+33.97 %" (not "+0.3397")
    assert len(re.findall(r"steady-state error [+-]\d+\.\d\d % ", p.stdout)) == 6, p.stdout
    # section 2 co-simulates the native twins (qlqg.studies.experiments.experiment_fmus) and says so
    assert re.search(r"\[3/6\] co-simulate: .*, native FMUs\n", p.stdout), p.stdout
    for name in ("design.json", "Plant.fmu", "Controller.fmu", "ControllerLQG.fmu", "ServoLoop.ssp",
                 "ServoLoopLQG.ssp", "report.md"):
        assert (out / name).is_file(), name
    csvs = sorted((out / "experiments").glob("*.csv"))
    assert [c.name for c in csvs] == sorted(f"{c}_{a}deg.csv" for c in ("lqg", "qlqg") for a in ("0.5", "5", "50"))
    for c in csvs:
        assert json.loads(c.with_name(c.stem + ".meta.json").read_text())["complete"] is True
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert [n[:5] for n in pngs] == ["compa"] * 4 + ["fig05", "fig06", "fig07", "fig08", "fig09", "fig10",
                                                     "fig12", "fig13", "sampl", "specs"]
    for png in (out / "figures").glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    report = (out / "report.md").read_text()
    for heading in ("Table 1", "Design specifications 2-4", "Step responses", "paper's claims",
                    "monolithic reference", "Figures", "Run time", "The compensator on the drive"):
        assert heading in report
    # the report's numbers are the run's numbers: the 0.5 deg LQG/LTR steady-state error from its CSV
    d = np.genfromtxt(out / "experiments" / "lqg_0.5deg.csv", delimiter=",", names=True, deletechars="")
    sse = 1.0 - d["y"][-1] / d["r"][-1]
    assert f"{100 * sse:+.2f}" in report
    assert "(target <= 60 s)" in report
    # the method section (issue 12): Psi table, short Monte Carlo against the prediction, rho trade
    for heading in ("The method, validated", "Exact QLQR", "against Monte Carlo", "The rho trade"):
        assert heading in report
    assert "issue 1" not in report                     # the project's tracker means nothing to a reader
    val = json.loads((out / "validation_short" / "validation.json").read_text())
    assert {p["controller"] for p in val["points"]} == {"qlqg", "lqg"} and val["psi"]
    # the Monte Carlo ran the native twins (qlqg.studies.method.method_fmus), and the report says so
    import hashlib
    assert val["fmus"]["Plant.fmu"] == hashlib.sha256((out / "native" / "Plant.fmu").read_bytes()).hexdigest()
    assert "The built native FMUs (the C twins in `native/`: stick-slip plant, " in report
    assert "Co-simulation of the built FMUs (`native/ServoLoopLQG.ssp`, `native/ServoLoop.ssp`: " in report
    p0 = val["points"][0]
    assert f"{p0['simulated']['sigma_x2']['mean']:.4g} [" in report
    # section 8: the sampled-data study's data beside the experiments
    sampled = json.loads((out / "experiments" / "sampled_analysis.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"{c} in sampled_analysis.json"))
    assert len(sampled["cases"]) == 2 * 6 * 2 and sampled["encoder_counts"] is None
    # no temporary files left behind
    assert not [f for f in out.rglob(".*") if f.is_file()]


def test_help_of_each_subcommand():
    for cmd in ("build", "cosim", "run", "export"):
        p = qlqg(cmd, "--help")
        assert p.returncode == 0 and "usage: qlqg " + cmd in p.stdout


def test_build_errors(tmp_path):
    p = qlqg("build", "--design", tmp_path / "missing.json", "--out", tmp_path / "b")
    assert p.returncode == 1 and "error:" in p.stderr and "missing.json" in p.stderr
    assert "Traceback" not in p.stderr
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    p = qlqg("build", "--design", bad, "--out", tmp_path / "b")
    assert p.returncode == 1 and "bad.json" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "b" / "Plant.fmu").exists()


def test_cosim_cli(tmp_path_factory, tmp_path):
    b = built(tmp_path_factory)
    out = tmp_path / "c.csv"
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--step-deg", "5", "--stop-time", "0.5",
             "--step-size", "1e-3", "--algorithm", "gauss-seidel", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout and "overshoot" in p.stdout
    d = np.genfromtxt(out, delimiter=",", names=True, deletechars="")
    assert d.dtype.names[:4] == ("time", "r", "y", "u") and len(d) == 501
    assert json.loads((tmp_path / "c.meta.json").read_text())["algorithm"] == "gauss-seidel"
    p = qlqg("cosim", "--controller", b / "ControllerLQG.fmu", "--plant", b / "Plant.fmu",
             "--stop-time", "0.1", "--out", tmp_path / "d.csv")
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize("args,needle", [
    (["--ssp", "nope.ssp"], "nope.ssp"),
    (["--controller", "x.fmu"], "--plant"),
    ([], "--ssp"),
    (["--ssp", "{b}/ServoLoop.ssp", "--plant", "{b}/Plant.fmu"], "not both"),
    (["--ssp", "{b}/ServoLoop.ssp", "--stop-time", "1.0005"], "does not divide --stop-time"),
    (["--controller", "{b}/Plant.fmu", "--plant", "{b}/Plant.fmu"], "Controller"),
    (["--ssp", "{b}/ServoLoop.ssp", "--step-size", "abc"], "--step-size"),
    (["--ssp", "{b}/ServoLoop.ssp", "--step-size=-1e-3"], "> 0"),
    (["--ssp", "{b}/ServoLoop.ssp", "--step-deg", "nan"], "--step-deg"),
    (["--ssp", "{b}/ServoLoop.ssp", "--algorithm", "euler"], "gauss-seidel"),
])
def test_cosim_cli_errors(tmp_path_factory, tmp_path, args, needle):
    b = built(tmp_path_factory)
    args = [a.format(b=b) for a in args]
    p = qlqg("cosim", *args, "--out", tmp_path / "e.csv")
    assert p.returncode == 1, p.stdout + p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr


def _tree(path):
    """Files below path, relative, sorted (native/ holds the native twins)."""
    return sorted(p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file())


def test_failed_build_replaces_nothing(tmp_path_factory, tmp_path):
    """A design that cannot be built leaves the previous artefacts byte for byte and no temporaries."""
    import shutil

    from qlqg.artefacts.pipeline import ARTEFACTS, BuildError, build_all

    b = built(tmp_path_factory)
    out = tmp_path / "out"
    out.mkdir()
    (out / "native").mkdir()
    (out / "fmi3").mkdir()
    for name in ARTEFACTS:
        shutil.copy(b / name, out / name)
    before = {name: (out / name).read_bytes() for name in ARTEFACTS}
    bad = tmp_path / "design.json"
    data = json.loads((b / "design.json").read_text())
    del data["qlqg_ltr"]["nonlinearity"]
    bad.write_text(json.dumps(data))
    with pytest.raises(BuildError, match="design"):
        build_all(bad, out)
    assert {name: (out / name).read_bytes() for name in ARTEFACTS} == before
    assert _tree(out) == sorted(ARTEFACTS)
    # a model that is not the servo of its plant parameters: refused before anything is built
    data = json.loads((b / "design.json").read_text())
    data["model"]["A0"][1][2] *= 2.0
    bad.write_text(json.dumps(data))
    with pytest.raises(BuildError, match=r"numeric \[model\]"):
        build_all(bad, out)
    assert {name: (out / name).read_bytes() for name in ARTEFACTS} == before
    # a design that reads but fails in the controller build, after Plant.fmu was built (staged)
    data = json.loads((b / "design.json").read_text())
    data["qlqg_ltr"]["nonlinearity"].update(x=[-1.0, 1.0], f=[0.0, 0.1])   # not an odd table from 0
    bad.write_text(json.dumps(data))
    with pytest.raises(BuildError, match="Controller"):
        build_all(bad, out)
    assert {name: (out / name).read_bytes() for name in ARTEFACTS} == before
    assert _tree(out) == sorted(ARTEFACTS)


def test_build_all_writes_every_artefact(tmp_path_factory, tmp_path):
    from qlqg.artefacts.pipeline import ARTEFACTS, build_all

    b = built(tmp_path_factory)
    lines = []
    out = build_all(b / "design.json", tmp_path / "new", progress=lines.append)
    assert list(out) == list(ARTEFACTS)
    assert _tree(tmp_path / "new") == sorted(ARTEFACTS)   # no staging left
    assert any("SSP 1.0 schema" in ln for ln in lines)


def test_qlqg_run_for_another_servo_end_to_end(tmp_path):
    """``qlqg run --plant FILE``: the whole chain and a report for that servo; then ``--design``."""
    from fmpy import read_model_description

    import design

    plant = tmp_path / "servo.toml"
    plant.write_text("[plant]\nT_c = 0.2\nJ_L = 0.08\n\n[design]\nR = [1e-2, 1e-4, 1e-6]\n")
    out = tmp_path / "alt"
    # the side studies are the servo box's business (tests/test_servo_box_runs_*.py run them for other servos)
    p = qlqg("run", "--plant", plant, "--out", out, "--skip", "psi", "--skip", "montecarlo", "--skip", "compare",
             "--skip", "sampled")
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"[1/6] design: QLQG/LTR for the plant file {plant}" in p.stdout and "done in" in p.stdout
    d = design.read_design(out / "design.json")
    assert d == design.design(design.servo_plant(T_c=0.2, J_L=0.08), d.options)
    assert [op.R for op in d.operating_points] == [1e-2, 1e-4, 1e-6]
    report = (out / "report.md").read_text()
    assert f"Design from the plant file `{plant}`." in report
    assert "| J_L | load and output shaft inertia | kg.m2 | 0.08 | 0.0426 (differs) |" in report
    assert "| T_c | load Coulomb friction magnitude | N.m | 0.2 | 0.1 (differs) |" in report
    assert "| K_G | gearbox stiffness at the output | N.m/rad | 6000 | 6000 |" in report
    assert "This is not the paper's servo" in report
    # no comparison with the paper's printed numbers, the claims judged on this servo's results
    assert "Table 1: control gains at the operating points" not in report
    assert "The paper's claims for this servo" in report
    assert "not judged (0.4 s is the paper's servo's)" in report
    # as for the paper's servo: no raw Python dict, every verdict with its tolerance, errors in %
    assert "{'" not in report and "'rule'" not in report
    assert "| gain rule | G of the operating point R = 0.0001 |" in report
    claims = report.split("### The paper's claims for this servo")[1].split("\n\n")[2].splitlines()
    assert claims[0] == "| claim (paper) | measured on this servo | tolerance of the verdict | holds |"
    for ln in claims[2:]:
        assert ln.count("|") == 5 and ln.split("|")[3].strip(), ln
    ss = [ln for ln in claims if ln.startswith("| QLQG/LTR: no steady-state error")][0]
    assert re.search(r"\| [+-]\d+\.\d\d %, ", ss) and "abs(1 - y(2 s)/r) < 0.5 % at every step" in ss, ss
    os_ = max(float(np.max(np.genfromtxt(out / "experiments" / f"qlqg_{a}deg.csv", delimiter=",",
                                         names=True, deletechars="")["y"])) / np.radians(a) - 1.0
              for a in (0.5, 5, 50))
    assert f"| QLQG/LTR: no overshoot for any input | max {max(0.0, 100 * os_):.3g} %" in report
    # the report says truthfully whether Plant.fmu carries the designed plant
    start = {v.name: float(v.start) for v in read_model_description(str(out / "Plant.fmu")).modelVariables
             if v.causality == "parameter"}
    carries = all(start[k] == v for k, v in d.plant.parameters.items())
    assert ("`Plant.fmu` carries this plant" in report) == carries
    assert ("**`Plant.fmu` does not carry this plant**" in report) == (not carries)
    assert not [f for f in out.rglob(".*") if f.is_file()]

    # start from the existing design: no design stage, the same design.json beside the artefacts
    out2 = tmp_path / "again"
    p = qlqg("run", "--design", out / "design.json", "--out", out2, "--skip", "psi", "--skip", "montecarlo",
             "--skip", "rho-trade", "--skip", "compare", "--skip", "sampled")
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"[1/6] design: read {out / 'design.json'} (no new design)" in p.stdout
    assert design.read_design(out2 / "design.json") == d
    assert f"Design from the existing design `{out / 'design.json'}`." in (out2 / "report.md").read_text()


def test_run_refuses_plant_and_design_together_and_a_bad_plant_file(tmp_path):
    p = qlqg("run", "--plant", "a.toml", "--design", "b.json", "--out", tmp_path / "x")
    assert p.returncode == 2 and "not allowed with" in p.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\nT_c = "0.2"\n')
    p = qlqg("run", "--plant", bad, "--out", tmp_path / "y")
    assert p.returncode == 1 and "T_c" in p.stderr and "'0.2'" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "y" / "design.json").exists()
    p = qlqg("run", "--design", tmp_path / "missing.json", "--out", tmp_path / "z")
    assert p.returncode == 1 and "missing.json" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "z").exists()


@pytest.mark.parametrize("plant_table", [
    "",                                                                  # a [model] only
    "[plant]\nT_c = 0.3\n",                                              # recorded beside it
    "[plant]\nJ_m = 1.42e-5\nB_m = 2e-4\nN_G = 100\nK_G = 6000\nJ_L = 0.0426\nT_c = 0.3\n",
])
def test_run_refuses_a_numeric_model_before_writing_anything(tmp_path, capsys, plant_table):
    """`qlqg run --plant` with a [model] plant file (no servo: no FMUs for it) is refused before
    the design stage, so an earlier run's design.json in --out is not replaced by the model's;
    also when a [plant] table (only recorded, README) stands beside the [model]."""
    from qlqg.cli import main

    model = tmp_path / "model.toml"
    model.write_text('[model]\nA0 = [[0, 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, 0]]\n'
                     'elements = [{kind = "coulomb", params = {T_c = 0.1}, input_row = [0, 1], '
                     'output_col = [0, 1]}]\n\n[design]\nR = [1e-1, 1e-2]\n\n' + plant_table)
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "design.json").write_text("an earlier run's design\n")
    rc = main(["run", "--plant", str(model), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1, err
    assert len(err.splitlines()) == 1 and str(model) in err and "[model]" in err, err
    assert "qlqg export" in err and "--map" not in err, err     # what can be done with it
    assert (out / "design.json").read_text() == "an earlier run's design\n"
    assert sorted(p.name for p in out.iterdir()) == ["design.json"]
    # qlqg build of such a design: the same one line, no FMU written
    assert main(["design", "--plant", str(model), "--out", str(tmp_path / "m" / "design.json")]) == 0
    capsys.readouterr()
    assert main(["build", "--design", str(tmp_path / "m" / "design.json"), "--out", str(tmp_path / "m")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.splitlines()[-1].startswith("qlqg build: error: ") and "[model]" in err, err
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["design.json"]

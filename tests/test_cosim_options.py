"""`qlqg cosim` covers the Python API: --param, a disturbance tau_d, --reference CSV,
--metrics-json, and a meta.json that records what was run; bad input is refused with one
line, exit 1 and nothing written (issue 9, item 4)."""
from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from qlqg.cosim.master import StepInput, simulate

from cosim_support import built


@pytest.fixture(scope="module")
def b(tmp_path_factory):
    return built(tmp_path_factory)


def qlqg(*args):
    return subprocess.run([sys.executable, "-m", "qlqg.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def _csv(path):
    return np.genfromtxt(path, delimiter=",", names=True, deletechars="")


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_params_disturbance_step_metrics_and_meta(b, tmp_path):
    out, mj = tmp_path / "run.csv", tmp_path / "m.json"
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--step-deg", "2", "--param", "Plant.T_c=0.15",
             "--param", "Controller.G[1]=1.5", "--tau-d", "0.05", "--tau-d-time", "1.0",
             "--stop-time", "1.5", "--out", out, "--metrics-json", mj)
    assert p.returncode == 0, p.stderr
    d = _csv(out)
    api = simulate(b / "ServoLoop.ssp", step_deg=2.0, stop_time=1.5,
                   parameters={"Plant.T_c": 0.15, "Controller.G[1]": 1.5},
                   tau_d=StepInput(0.05, t_step=1.0))
    np.testing.assert_array_equal(d["y"], api["y"])
    np.testing.assert_array_equal(d["tau_d"], np.where(d["time"] >= 1.0, 0.05, 0.0))
    # the disturbance acts from t = 1 s on: before, the loop is the undisturbed one
    calm = simulate(b / "ServoLoop.ssp", step_deg=2.0, stop_time=1.5,
                    parameters={"Plant.T_c": 0.15, "Controller.G[1]": 1.5})
    before = d["time"] <= 1.0
    np.testing.assert_array_equal(d["y"][before], calm["y"][before])
    assert np.max(np.abs(d["y"] - calm["y"])) > 1e-4
    meta = json.loads((tmp_path / "run.meta.json").read_text())
    assert meta["complete"] is True
    assert meta["source"] == {"ssp": str(b / "ServoLoop.ssp"), "sha256": _sha(b / "ServoLoop.ssp")}
    assert meta["command"] == {"kind": "step", "amplitude_deg": 2.0, "amplitude_rad": math.radians(2.0),
                               "t_step": 0.0}
    assert meta["stop_time"] == 1.5 and meta["step_size"] == 1e-3 and meta["algorithm"] == "jacobi"
    assert meta["parameters"] == {"Plant.T_c": 0.15, "Controller.G[1]": 1.5}
    assert meta["disturbance"] == {"tau_d_N_m": 0.05, "t_step": 1.0}
    assert meta["bindings"]["Plant.J_L"] == 0.0426
    from qlqg.cosim.metrics import step_metrics
    expected = step_metrics(d["time"], d["r"], d["y"])
    metrics = json.loads(mj.read_text())["metrics"]
    assert set(metrics) == set(expected)
    for k, v in expected.items():
        if isinstance(v, str):                      # the run's status: "ok"
            assert metrics[k] == v == "ok"
        else:
            assert (metrics[k] is None and math.isnan(v)) or metrics[k] == pytest.approx(v, rel=1e-12)
        assert meta["metrics"][k] == metrics[k]


def test_constant_disturbance_from_the_fmus(b, tmp_path):
    out = tmp_path / "c.csv"
    p = qlqg("cosim", "--controller", b / "Controller.fmu", "--plant", b / "Plant.fmu", "--tau-d", "-0.02",
             "--stop-time", "0.5", "--out", out)
    assert p.returncode == 0, p.stderr
    d = _csv(out)
    assert np.all(d["tau_d"] == -0.02)
    api = simulate(controller=b / "Controller.fmu", plant=b / "Plant.fmu", stop_time=0.5,
                   tau_d=lambda t: -0.02)
    np.testing.assert_array_equal(d["y"], api["y"])
    meta = json.loads((tmp_path / "c.meta.json").read_text())
    assert meta["source"]["plant"]["sha256"] == _sha(b / "Plant.fmu")
    assert meta["source"]["controller"]["sha256"] == _sha(b / "Controller.fmu")
    assert meta["command"]["amplitude_deg"] == 5.0 and meta["disturbance"]["t_step"] == 0.0


def test_reference_csv_drives_the_command(b, tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_text("time,r\n0,0\n0.5,0.1\n1.0,0.1\n1.0,0.05\n2,0.05\n")
    out, mj = tmp_path / "r.csv", tmp_path / "rm.json"
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--reference", ref, "--out", out, "--metrics-json", mj)
    assert p.returncode == 0, p.stderr
    d = _csv(out)
    t = d["time"]
    expected_r = np.where(t < 0.5, 0.2 * t, np.where(t < 1.0, 0.1, 0.05))
    np.testing.assert_allclose(d["r"], expected_r, rtol=0, atol=1e-15)
    api = simulate(b / "ServoLoop.ssp", r=lambda s: 0.2 * s if s < 0.5 else (0.1 if s < 1.0 else 0.05))
    np.testing.assert_allclose(d["y"], api["y"], rtol=0, atol=1e-15)
    meta = json.loads((tmp_path / "r.meta.json").read_text())
    assert meta["command"] == {"kind": "reference", "path": str(ref), "sha256": _sha(ref), "samples": 5}
    m = json.loads(mj.read_text())["metrics"]
    assert m["max_abs_error_rad"] == pytest.approx(np.max(np.abs(d["y"] - d["r"])), rel=1e-12)


@pytest.mark.parametrize("args,needle", [
    (["--param", "Plnt.J_L=0.05"], "'Plnt'"),
    (["--param", "Plant.JL=0.05"], "'JL'"),
    (["--param", "Plant.theta_L=0.1"], "Plant.theta_L"),
    (["--param", "Plant.J_L=nan"], "Plant.J_L=nan"),
    (["--param", "Plant.J_L=inf"], "Plant.J_L=inf"),
    (["--param", "Plant.J_L=abc"], "Plant.J_L=abc"),
    (["--param", "Plant.J_L"], "Plant.J_L"),
    (["--param", "Plant.J_L=-1"], "J_L"),                 # non-physical: the FMU's own check
    (["--param", "Plant.T_c=-0.1"], "T_c"),
    (["--param", "Controller.r=0.1"], "Controller.r"),
    (["--reference", "{tmp}/bad_ref.csv"], "time must not decrease (row 3: 0.5 after 1)"),
    (["--reference", "{tmp}/nan_ref.csv"], "row 2 is not finite (time 1, r nan)"),
    (["--reference", "{tmp}/no_r.csv"], "'r'"),
    (["--reference", "{tmp}/missing.csv"], "missing.csv"),
    (["--step-deg", "1", "--reference", "{tmp}/bad_ref.csv"], "not both"),
    (["--tau-d-time", "1"], "--tau-d"),
    (["--tau-d", "x"], "--tau-d"),
])
def test_bad_input_is_one_line_exit_1_nothing_written(b, tmp_path, capsys, args, needle):
    """In-process (qlqg.cli.main) for speed; the subprocess path is covered above."""
    from qlqg.cli import main

    (tmp_path / "bad_ref.csv").write_text("time,r\n0,0\n1,0.1\n0.5,0.1\n")
    (tmp_path / "no_r.csv").write_text("time,command\n0,0\n1,0.1\n")
    (tmp_path / "nan_ref.csv").write_text("time,r\n0,0\n1,nan\n")
    args = [a.format(tmp=tmp_path) for a in args]
    out, mj = tmp_path / "out" / "e.csv", tmp_path / "out" / "e.json"
    rc = main(["cosim", "--ssp", str(b / "ServoLoop.ssp"), *args, "--stop-time", "0.2", "--out", str(out),
               "--metrics-json", str(mj)])
    err = capsys.readouterr().err
    assert rc == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("qlqg cosim: error: ") and needle in lines[0], err
    assert not (tmp_path / "out").exists()


def test_a_refused_param_keeps_the_earlier_result(b, tmp_path):
    out = tmp_path / "keep.csv"
    assert qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--stop-time", "0.1", "--out", out).returncode == 0
    before = out.read_bytes(), (tmp_path / "keep.meta.json").read_bytes()
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--param", "Plant.K_G=0", "--stop-time", "0.1",
             "--out", out)
    assert p.returncode == 1 and "K_G" in p.stderr
    assert (out.read_bytes(), (tmp_path / "keep.meta.json").read_bytes()) == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["keep.csv", "keep.meta.json"]

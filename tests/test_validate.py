"""``qlqg validate`` (qlqg.studies.validation) on a real Dask LocalCluster, with short runs."""
import json

import pytest

from cosim_support import on_scheduler
from qlqg.cli import main


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import cosim_support

    return cosim_support.built(tmp_path_factory)


def _args(built, out, *extra):
    return ["validate", "--design", str(built / "design.json"), "--build", str(built), "--out", str(out),
            "--workers", "2", "--seeds", "2", "--duration", "0.4", "--warmup", "0.1", "--batches", "4",
            "--R", "1e-2,1e-6", "--no-progress", *extra]


def test_validate_runs_on_a_local_cluster_writes_json_and_figures_and_resumes(built, tmp_path, capsys):
    out = tmp_path / "val"
    assert main(_args(built, out)) == 0
    text = capsys.readouterr().out
    assert "LocalCluster, 2 worker process(es)" in text
    data = json.loads((out / "validation.json").read_text())
    assert len(data["points"]) == 4                       # 2 controllers x 2 R
    for p in data["points"]:
        assert p["controller"] in ("qlqg", "lqg") and p["R"] in (1e-2, 1e-6)
        assert set(p["predicted"]) >= {"sigma_x2", "sigma_z2", "describing_gain"}
        for k in ("sigma_x2", "sigma_z2", "describing_gain"):
            lo, hi = p["simulated"][k]["ci95"]
            assert lo <= p["simulated"][k]["mean"] <= hi
        assert p["seeds"] == [0, 1]
        assert p["simulated_time_s"] == pytest.approx(2 * 0.5)
        # The prediction is the right order of magnitude (it differs by far more at small R
        # only in the stuck fraction; a factor 2 means a broken estimator or prediction).
        assert 0.5 < p["simulated"]["sigma_x2"]["mean"] / p["predicted"]["sigma_x2"] < 2.0
    assert {(r["rho"], r["R"]) for r in data["psi"]} == {(rho, R) for rho in (1e-1, 1e-2, 1e-3, 1e-4)
                                                         for R in (1e-2, 1e-6)}
    assert {"psi_ratio", "dG_rel", "dsigma_rel"} <= set(data["psi"][0])
    for name in ("validation_sigma.png", "validation_hist.png"):
        assert (out / name).stat().st_size > 10_000
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 8 and all("result" in json.loads(ln) for ln in lines)
    # Resumed: nothing to run, same numbers (no Dask needed, no new lines).
    assert main(_args(built, out, "--no-psi")) == 0
    assert "8 already in" in capsys.readouterr().out
    assert len((out / "runs.jsonl").read_text().splitlines()) == 8
    assert not (out / "runs.jsonl.lock").exists()           # no lock left behind
    again = json.loads((out / "validation.json").read_text())
    assert again["psi"] == []                                # --no-psi: the list, empty
    assert [p["simulated"] for p in again["points"]] == [p["simulated"] for p in data["points"]]


def test_validate_cut_line_is_dropped_and_rerun(built, tmp_path, capsys, dask_cli_cluster):
    out = tmp_path / "val"
    args = on_scheduler(_args(built, out, "--no-psi", "--controllers", "lqg", "--R", "1e-3"), dask_cli_cluster)
    assert main(args) == 0
    path = out / "runs.jsonl"
    text = path.read_text()
    path.write_text(text + text.splitlines()[0][:40])    # a line cut by a kill
    capsys.readouterr()
    assert main(args) == 0
    assert "2 already in" in capsys.readouterr().out
    assert path.read_text() == text


def test_validate_bad_input_exits_1_with_the_value(built, tmp_path, capsys):
    assert main(_args(built, tmp_path / "v", "--seeds", "0")) == 1
    assert "--seeds must be >= 1" in capsys.readouterr().err
    assert main(_args(built, tmp_path / "v", "--controllers", "pid")) == 1
    assert "'pid'" in capsys.readouterr().err
    assert main(["validate", "--design", str(tmp_path / "none.json"), "--build", str(built),
                 "--out", str(tmp_path / "v")]) == 1
    assert "none.json" in capsys.readouterr().err
    assert not (tmp_path / "v" / "validation.json").exists()


def test_validate_quiet_prints_no_progress_bar(built, tmp_path, capsys, dask_cli_cluster):
    # --quiet: errors and warnings only, as every command; the bar (stderr) was still drawn
    args = [a for a in on_scheduler(_args(built, tmp_path / "q", "-q", "--seeds", "1", "--R", "1e-2",
                                          "--controllers", "qlqg", "--no-psi"), dask_cli_cluster) if a != "--no-progress"]
    assert main(args) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and "runs |" not in cap.err and cap.err == "", cap.err
    assert (tmp_path / "q" / "validation.json").is_file()


def test_validate_grid_errors_name_the_flags(built, tmp_path, capsys):
    # a duration or warm-up off the grid of --batches x --step-size is refused naming the flags,
    # not the Python API's arguments ("duration=0.001 must be ..."), before anything is written
    assert main(_args(built, tmp_path / "v", "--duration", "0.001")) == 1
    err = capsys.readouterr().err
    assert "--duration 0.001" in err and "--batches 4" in err and "--step-size 0.001" in err, err
    assert "duration=" not in err and "step_size" not in err
    assert main(_args(built, tmp_path / "v", "--step-size", "0.003")) == 1
    err = capsys.readouterr().err
    assert "--step-size 0.003" in err and "duration=" not in err, err
    assert main(_args(built, tmp_path / "v", "--warmup", "0.0005")) == 1
    err = capsys.readouterr().err
    assert "--warmup 0.0005" in err and "--step-size 0.001" in err and "warmup=" not in err, err
    assert not (tmp_path / "v").exists()


def test_validate_refuses_fmus_not_built_from_the_design(built, tmp_path, capsys):
    import design

    d = design.design(rho=0.02, specs=False, iridf={"n_points": 24})
    design.write_design(d, tmp_path / "other.json")
    assert main(["validate", "--design", str(tmp_path / "other.json"), "--build", str(built),
                 "--out", str(tmp_path / "v")]) == 1
    assert "was not built from this design" in capsys.readouterr().err


def test_validate_unreachable_scheduler_exits_1(built, tmp_path, capsys):
    args = ["validate", "--design", str(built / "design.json"), "--build", str(built), "--out",
            str(tmp_path / "v"), "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "2",
            "--R", "1e-3", "--no-psi", "--no-progress"]
    assert main(args) == 1
    assert "cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'" in capsys.readouterr().err
    assert not (tmp_path / "v" / "validation.json").exists()
    assert list((tmp_path / "v").iterdir()) == []          # no empty runs.jsonl, no lock file


def test_a_failing_run_is_recorded_with_its_error_not_raised(built):
    from qlqg.studies import montecarlo as mc
    from qlqg.studies.sweep.sweep import load_fmus
    from qlqg.studies.validation import _task

    bundle = load_fmus(built, ("lqg",))
    bad = mc.RunSpec(controller="lqg", R=1e-4, seed=0, duration=0.2, warmup=0.0, step_size=1e-3, batches=2,
                     sigma_ref=0.7, phi=("linear", 1.0), plant={"J_L": -1.0})
    [rec] = _task([bad.as_dict()], bundle)
    assert "result" not in rec and "J_L" in rec["error"]


def test_a_linear_plant_design_runs_its_own_plant_and_matches(tmp_path):
    """A T_c = 0 design: every run sets the design's plant on Plant.fmu (whatever its start
    values), so the load never sticks, the friction's gain is 0, and sigma is predicted."""
    import design
    from qlqg.artefacts.pipeline import build_all
    from qlqg.studies.validation import run_validation

    d = design.design(design.servo_plant(T_c=0.0), R=(1e-2, 1e-5), specs=False)
    design.write_design(d, tmp_path / "design.json")
    build_all(tmp_path / "design.json", tmp_path)
    s = run_validation(tmp_path / "design.json", tmp_path, tmp_path / "val", serial=True, psi=False,
                       figures=False, seeds=2, duration=4.0, warmup=1.0, batches=8)
    assert s.data["plant"]["T_c"] == 0.0
    for p in s.data["points"]:
        assert p["zero_fraction"] == 0.0
        assert p["simulated"]["describing_gain"]["mean"] == 0.0 and p["rel_error"]["describing_gain"] is None
        lo, hi = p["simulated"]["sigma_x2"]["ci95"]
        assert lo <= p["predicted"]["sigma_x2_sampled"] <= hi, p


def test_run_store_is_locked_against_a_second_writer(tmp_path):
    from qlqg.studies.validation import RunStore, ValidationError

    a = RunStore(tmp_path / "runs.jsonl")
    try:
        with pytest.raises(ValidationError, match="another qlqg validate"):
            RunStore(tmp_path / "runs.jsonl")
    finally:
        a.close()
    RunStore(tmp_path / "runs.jsonl").close()       # free again


def test_a_failing_psi_table_keeps_the_monte_carlo_and_says_why(built, tmp_path, capsys, monkeypatch,
                                                               dask_cli_cluster):
    """The Psi table fails after all the runs (as for the issue's servo): the Monte Carlo results are
    written, validation.json records the failure, the message names the table and its error, exit 1;
    --skip psi then gives exit 0 from the same runs."""
    import design.psi

    def psi_study(plant=None, rhos=(), R=None, options=None):
        raise design.DesignError("CARE Eq. (16) (Psi neglected): relative residual 5.11e-08 exceeds 1e-09 "
                                 "(injected by the test)")

    monkeypatch.setattr(design.psi, "psi_study", psi_study)
    out = tmp_path / "val"
    args = ["validate", "--design", str(built / "design.json"), "--build", str(built), "--out", str(out),
            "--scheduler", dask_cli_cluster, "--seeds", "2", "--duration", "0.2", "--warmup", "0", "--batches", "2",
            "--controllers", "lqg", "--R", "1e-2", "--no-progress"]
    assert main(args) == 1
    text = capsys.readouterr()
    assert "the Psi table (exact QLQR, design.psi) failed at the design's rho = 0.01" in text.err, text.err
    assert "injected by the test" in text.err and "Monte Carlo results of all 2 runs" in text.err, text.err
    assert "--skip psi" in text.err
    assert "lqg" in text.out and "wrote" in text.out                     # the runs' summary is printed
    data = json.loads((out / "validation.json").read_text())
    assert len(data["points"]) == 1 and data["points"][0]["extrapolated"] == []
    assert data["psi"] == [] and data["psi_study"]["status"] == "failed"
    assert "injected by the test" in data["psi_study"]["error"]
    assert main([*args, "--skip", "psi"]) == 0
    assert "2 already in" in capsys.readouterr().out
    assert json.loads((out / "validation.json").read_text())["psi_study"] == {"status": "skipped", "error": None}


def test_an_R_beyond_the_designs_operating_points_is_marked(built, tmp_path, capsys):
    from qlqg.studies.validation import run_validation

    d = tmp_path / "val"
    s = run_validation(built / "design.json", built, d, serial=True, psi=False, figures=False,
                       controllers=("lqg",), R=(1e-2, 3e-3), seeds=1, duration=0.2, warmup=0.0, batches=2,
                       progress=False)
    assert [(p["R"], p["extrapolated"]) for p in s.data["points"]] == [(1e-2, []), (3e-3, ["R"])]
    from qlqg.report.method import _mc_table
    assert "| LQG/LTR | 3e-03 (not one of the design's operating points) |" in "\n".join(
        _mc_table(s.data["points"]))

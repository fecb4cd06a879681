"""Sweeps: case generation, the resumable result file, and real Dask runs of the built FMUs.

The Dask tests use real clusters (a LocalCluster of 2 worker processes, and a
scheduler and a worker started as separate processes with the ``dask`` CLI)
and real FMUs built from the project's design; nothing is mocked.
"""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from qlqg.studies.sweep import cases as C
from qlqg.studies.sweep.sweep import RESULT_COLUMNS, ResultFile, SweepError, read_results

NOMINAL = {"T_c": 0.1, "J_L": 0.0426, "K_G": 6000.0, "B_m": 2e-4}


# ------------------------------------------------------------------------------ cases

def test_default_amplitudes_are_20_log_spaced_from_half_to_50_deg():
    a = np.array(C.default_amplitudes_deg())
    assert len(a) == 20
    assert a[0] == pytest.approx(0.5, rel=1e-12) and a[-1] == pytest.approx(50.0, rel=1e-12)
    # constant ratio (100)**(1/19) between neighbours
    assert np.allclose(a[1:] / a[:-1], 100.0 ** (1 / 19), rtol=1e-12)


@pytest.mark.parametrize("text, message", [
    ("", "amplitudes"), ("1,x", "'x' is not a number"), ("1,0", "non-zero"),
    ("1,nan", "non-zero"), ("2,2", "duplicates"),
])
def test_parse_amplitudes_rejects_bad_lists(text, message):
    with pytest.raises(ValueError, match=message):
        C.parse_amplitudes(text)


def test_parse_amplitudes_and_controllers():
    assert C.parse_amplitudes(" 0.5, 5,50 ") == [0.5, 5.0, 50.0]
    assert C.parse_controllers("lqg,QLQG,lqg") == ("lqg", "qlqg")
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        C.parse_controllers("qlqg,pid")


@pytest.mark.parametrize("text, message", [
    ("T_c", "not NAME=VALUE"), ("T_c=abc", "not a number"), ("N_G=0.1", "unknown plant parameter 'N_G'"),
    ("T_c=1.0", r"\[0, 1\)"), ("T_c=-0.1", r"\[0, 1\)"), ("T_c=0.1,T_c=0.2", "given twice"),
])
def test_parse_bounds_rejects_bad_input(text, message):
    with pytest.raises(ValueError, match=message):
        C.parse_bounds(text)


def test_parse_bounds():
    assert C.parse_bounds("T_c=0.2, J_L=0.1") == {"T_c": 0.2, "J_L": 0.1}


def test_plant_samples_nominal_first_within_bounds_and_reproducible():
    bounds = {"T_c": 0.2, "J_L": 0.1, "K_G": 0.05}
    s = C.sample_plants(NOMINAL, bounds, 50, seed=3)
    assert len(s) == 50
    assert s[0] == NOMINAL
    for k, p in enumerate(s[1:], start=1):
        for name, b in bounds.items():
            assert abs(p[name] / NOMINAL[name] - 1.0) <= b, (k, name)
        assert p["B_m"] == NOMINAL["B_m"]          # not bounded: stays nominal
    # the draws actually spread over the band (not all at the centre)
    rel = np.array([p["T_c"] / NOMINAL["T_c"] - 1 for p in s[1:]])
    assert rel.min() < -0.1 and rel.max() > 0.1
    assert C.sample_plants(NOMINAL, bounds, 50, seed=3) == s          # same seed, same samples
    assert C.sample_plants(NOMINAL, bounds, 50, seed=4)[1] != s[1]    # other seed, other samples
    # sample k does not depend on how many samples are asked for
    assert C.sample_plants(NOMINAL, bounds, 5, seed=3) == s[:5]


def test_plant_samples_reject_bad_arguments():
    with pytest.raises(ValueError, match="n_samples"):
        C.sample_plants(NOMINAL, {}, 0)
    with pytest.raises(ValueError, match="nominal J_L"):
        C.sample_plants({**NOMINAL, "J_L": -1.0}, {}, 2)
    with pytest.raises(ValueError, match="seed"):
        C.sample_plants(NOMINAL, {}, 2, seed=-1)


def _ids_in_subprocess(seed_env):
    code = ("from qlqg.studies.sweep.cases import make_cases, sample_plants;"
            f"p = sample_plants({NOMINAL!r}, {{'T_c': 0.2}}, 3, seed=7);"
            "print(','.join(c.case_id for c in make_cases([0.5, 5.0], ['qlqg', 'lqg'], p, fmu_hashes={'qlqg': 'a', 'lqg': 'b'})))")
    env = {**os.environ, "PYTHONHASHSEED": seed_env}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    return out.stdout.strip().split(",")


def test_case_ids_are_stable_across_processes_and_unique():
    a, b = _ids_in_subprocess("1"), _ids_in_subprocess("2")
    assert a == b
    assert len(a) == 12 and len(set(a)) == 12


def test_case_id_changes_with_each_input():
    base = dict(controller="qlqg", amplitude_deg=5.0, plant=NOMINAL, stop_time=2.0,
                step_size=1e-3, fmus="x")
    ref = C.case_id(**base)
    for key, value in [("controller", "lqg"), ("amplitude_deg", 5.000000001),
                       ("plant", {**NOMINAL, "K_G": 6000.5}), ("stop_time", 1.0),
                       ("step_size", 5e-4), ("fmus", "y")]:
        assert C.case_id(**{**base, key: value}) != ref, key
    # the order of the plant parameters does not matter
    assert C.case_id(**{**base, "plant": dict(reversed(list(NOMINAL.items())))}) == ref


def test_make_cases_counts_and_rejects_duplicates():
    plants = C.sample_plants(NOMINAL, {"T_c": 0.2}, 3, seed=0)
    cases = C.make_cases([0.5, 5, 50], ["qlqg", "lqg"], plants)
    assert len(cases) == 3 * 2 * 3
    assert [c.sample for c in cases[:6]] == [0] * 6          # nominal cases first
    with pytest.raises(ValueError, match="identical"):
        C.make_cases([1.0], ["qlqg"], C.sample_plants(NOMINAL, {"T_c": 0.0}, 2))
    with pytest.raises(ValueError, match="step_size"):
        C.make_cases([1.0], ["qlqg"], plants, stop_time=1.0, step_size=0.0)


# ------------------------------------------------------------------------------ result file

def _row(case_id, status="ok", **kw):
    row = {c: 1.0 for c in RESULT_COLUMNS}
    row.update(case_id=case_id, controller="qlqg", sample=0, status=status, error="", fmus="f",
               design="d0")
    row.update(kw)
    return row


def test_result_file_appends_flushes_and_resumes(tmp_path):
    path = tmp_path / "r.csv"
    with ResultFile(path) as f:
        assert f.done == {}
        f.write(_row("a"))
        # flushed per row: another reader sees it before the file is closed
        assert path.read_text().count("\n") == 2
        f.write(_row("b", status="failed", error="CosimError: x, y", overshoot_pct=float("nan")))
    with ResultFile(path) as f:
        assert f.done == {"a": "ok", "b": "failed"}
        f.write(_row("b", overshoot_pct=2.5))          # a retried case: the last row wins
    t = read_results(path)
    assert list(t["case_id"]) == ["a", "b"]
    assert t["status"][1] == "ok" and t["overshoot_pct"][1] == 2.5
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == RESULT_COLUMNS
    assert rows[2][RESULT_COLUMNS.index("error")] == "CosimError: x, y"   # comma survives quoting
    assert rows[2][RESULT_COLUMNS.index("overshoot_pct")] == ""           # no value, not "nan"


def test_result_file_drops_a_row_cut_by_an_interruption(tmp_path):
    path = tmp_path / "r.csv"
    with ResultFile(path) as f:
        f.write(_row("a"))
        f.write(_row("b"))
    text = path.read_text()
    path.write_text(text[:-7])             # the last row lost its end (killed mid-write)
    with ResultFile(path) as f:
        assert f.done == {"a": "ok"}
        f.write(_row("b"))
    assert [r["case_id"] for r in csv.DictReader(open(path))] == ["a", "b"]


def test_result_file_refuses_other_files_and_a_second_writer(tmp_path):
    other = tmp_path / "other.csv"
    other.write_text("time,r,y\n0,1,2\n")
    with pytest.raises(SweepError, match="not a result file"):
        ResultFile(other)
    assert other.read_text() == "time,r,y\n0,1,2\n"      # left untouched
    path = tmp_path / "r.csv"
    with ResultFile(path):
        with pytest.raises(SweepError, match="being written by another sweep"):
            ResultFile(path)
    with pytest.raises(SweepError, match="is a directory"):
        ResultFile(tmp_path)


def test_sweep_figures_from_a_result_table(tmp_path):
    from qlqg.report.sweep_figures import plot_monte_carlo_spread, plot_sweep

    path = tmp_path / "r.csv"
    with ResultFile(path) as f:
        for k in range(3):
            for c in ("qlqg", "lqg"):
                for a in (0.5, 5.0, 50.0):
                    f.write(_row(f"{k}{c}{a}", controller=c, amplitude_deg=a, sample=k,
                                 T_c=0.1 * (1 + 0.1 * k), settling_time_s=math.nan if a == 0.5 else 0.4,
                                 stop_time=2.0))
        f.write(_row("bad", status="failed", error="x", sample=1, overshoot_pct=float("nan")))
    t = read_results(path)
    paths = plot_sweep(t, tmp_path / "fig", prefix="s")
    assert [p.name for p in paths] == ["s_metrics_vs_amplitude.png", "s_monte_carlo.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    assert not list((tmp_path / "fig").glob(".*"))         # no temporary file left behind
    with pytest.raises(ValueError, match="at least 2"):
        plot_monte_carlo_spread(t[t["sample"] == 0], tmp_path / "x.png")
    with pytest.raises(ValueError, match="not a sweep result table"):
        plot_sweep(np.zeros(2, dtype=[("a", "f8")]), tmp_path)


# ------------------------------------------------------------------------------ real sweeps
# Short runs (1 s simulated) keep the Dask tests fast; the engine does not
# depend on the length of a case.

STOP = 1.0


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A design and the FMUs built from it by ``qlqg.artefacts.pipeline.build_all`` (shared per session)."""
    import cosim_support

    return cosim_support.built(tmp_path_factory)


def _plant_start_values(path):
    import fmpy

    md = fmpy.read_model_description(str(path))
    return {v.name: float(v.start) for v in md.modelVariables if v.name in C.PLANT_PARAMETERS}


def _csv_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_on_a_local_cluster_of_two_workers(built, tmp_path):
    import io

    from qlqg.cosim import master
    from qlqg.studies import experiments
    from qlqg.studies.sweep.sweep import run_sweep

    out = tmp_path / "sweep.csv"
    bar = io.StringIO()
    s = run_sweep(built, out, amplitudes_deg=[0.5, 50.0], controllers=("qlqg", "lqg"),
                  samples=2, bounds={"T_c": 0.3, "J_L": 0.1}, seed=1, stop_time=STOP,
                  workers=2, progress=bar)
    assert (s.n_cases, s.n_run, s.n_skipped, s.n_failed) == (8, 8, 0, 0)
    assert s.engine.startswith("LocalCluster, 2 worker")
    assert "8/8 cases" in bar.getvalue()              # distributed's progress bar drew the end

    t = s.table
    assert len(t) == 8 and set(t["status"]) == {"ok"}
    assert sorted(zip(t["controller"], t["amplitude_deg"], t["sample"])) == sorted(
        (c, a, k) for c in ("qlqg", "lqg") for a in (0.5, 50.0) for k in (0, 1))
    assert len(set(t["worker"])) == 2                  # both worker processes ran cases
    # inputs: sample 0 is the plant FMU's own start values, sample 1 varies the bounded ones
    nominal = _plant_start_values(built / "Plant.fmu")
    for row in t:
        p = {n: row[n] for n in C.PLANT_PARAMETERS}
        if row["sample"] == 0:
            assert p == nominal
        else:
            assert p["T_c"] != nominal["T_c"] and abs(p["T_c"] / nominal["T_c"] - 1) <= 0.3
            assert abs(p["J_L"] / nominal["J_L"] - 1) <= 0.1
            assert p["K_G"] == nominal["K_G"] and p["B_m"] == nominal["B_m"]
    # the file holds the same rows, one per case, with the documented header
    rows = _csv_rows(out)
    assert tuple(rows[0].keys()) == RESULT_COLUMNS and len(rows) == 8
    assert {r["case_id"] for r in rows} == set(t["case_id"])

    # each row is what the master gives for that case, run here in this process
    row = t[(t["controller"] == "qlqg") & (t["amplitude_deg"] == 50.0) & (t["sample"] == 1)][0]
    res = master.simulate(controller=built / "Controller.fmu", plant=built / "Plant.fmu",
                          step_deg=50.0, stop_time=STOP,
                          parameters={f"Plant.{n}": float(row[n]) for n in C.PLANT_PARAMETERS})
    m = experiments.step_metrics(res["time"], res["r"], res["y"])
    assert row["overshoot_pct"] == pytest.approx(m["overshoot_pct"], rel=1e-9, abs=1e-12)
    assert row["steady_state_error"] == pytest.approx(m["steady_state_error"], rel=1e-9)
    assert row["settling_time_s"] == m["settling_time_s"] or (
        math.isnan(row["settling_time_s"]) and math.isnan(m["settling_time_s"]))     # NaN: not settled
    e = np.abs(res["r"] - res["y"]) / math.radians(50.0)
    assert row["iae_s"] == pytest.approx(np.trapezoid(e, res["time"]), rel=1e-9)
    # and the plant variation reached the plant FMU: the nominal case differs
    nom = t[(t["controller"] == "qlqg") & (t["amplitude_deg"] == 50.0) & (t["sample"] == 0)][0]
    assert nom["steady_state_error"] != row["steady_state_error"]


def test_a_failed_case_is_recorded_and_the_sweep_goes_on(built, tmp_path, dask_cli_cluster):
    from qlqg.studies.sweep.sweep import load_fmus, run_cases

    bundle = load_fmus(built, ["qlqg"])
    nominal = _plant_start_values(built / "Plant.fmu")
    good = C.Case("qlqg", 5.0, 0, tuple(sorted(nominal.items())), STOP, 1e-3,
                  bundle.case_hash("qlqg"))
    bad_plant = {**nominal, "J_L": -1.0}              # the plant FMU rejects a negative inertia
    bad = C.Case("qlqg", 5.0, 1, tuple(sorted(bad_plant.items())), STOP, 1e-3,
                 bundle.case_hash("qlqg"))
    out = tmp_path / "r.csv"
    s = run_cases(bundle, [bad, good], out, scheduler=dask_cli_cluster, progress=False)
    assert (s.n_run, s.n_failed) == (2, 1)
    by_id = {r["case_id"]: r for r in s.table}
    assert by_id[good.case_id]["status"] == "ok"
    assert by_id[bad.case_id]["status"] == "failed"
    err = by_id[bad.case_id]["error"]
    assert "Plant" in err and "J_L" in err and "rejected" in err        # the FMU's own message
    assert math.isnan(by_id[bad.case_id]["overshoot_pct"])
    # a re-run skips both; --retry-failed runs the failed one again (and only it)
    s2 = run_cases(bundle, [bad, good], out, scheduler=dask_cli_cluster, progress=False)
    assert (s2.n_run, s2.n_skipped) == (0, 2)
    s3 = run_cases(bundle, [bad, good], out, scheduler=dask_cli_cluster, progress=False,
                   retry_failed=True)
    assert (s3.n_run, s3.n_skipped, s3.n_failed) == (1, 1, 1)
    assert [r["case_id"] for r in _csv_rows(out)].count(bad.case_id) == 2


def test_an_interrupted_sweep_resumes_without_redoing_finished_cases(built, tmp_path,
                                                                      dask_cli_cluster):
    from qlqg.studies.sweep.sweep import run_sweep

    out = tmp_path / "sweep.csv"
    kw = dict(controllers=("qlqg", "lqg"), stop_time=STOP, scheduler=dask_cli_cluster,
              progress=False)
    first = run_sweep(built, out, amplitudes_deg=[0.5, 5.0], **kw)
    assert first.n_run == 4
    before = out.read_text()
    # a kill in the middle of writing the last row leaves it cut short
    lines = before.splitlines(keepends=True)
    cut = "".join(lines[:-1]) + lines[-1][:25]
    out.write_text(cut)
    lost = lines[-1].split(",")[0]

    full = run_sweep(built, out, amplitudes_deg=[0.5, 5.0, 50.0], **kw)
    # co-simulations executed: the 2 new cases of 50 deg and the one whose row was cut
    assert (full.n_cases, full.n_skipped, full.n_run, full.n_failed) == (6, 3, 3, 0)
    after = out.read_text()
    assert after.startswith("".join(lines[:-1]))       # finished rows untouched, not redone
    ids = [r["case_id"] for r in _csv_rows(out)]
    assert len(ids) == 6 and len(set(ids)) == 6 and lost in ids
    assert set(ids) == set(full.table["case_id"])
    # once more: nothing left to do, nothing run
    again = run_sweep(built, out, amplitudes_deg=[0.5, 5.0, 50.0], **kw)
    assert (again.n_run, again.n_skipped) == (0, 6) and out.read_text() == after


def test_qlqg_sweep_cli_on_a_separately_started_scheduler(built, tmp_path, dask_cli_cluster,
                                                          capsys):
    from qlqg.cli import main

    out = tmp_path / "cli" / "sweep.csv"
    argv = ["sweep", "--build", str(built), "--scheduler", dask_cli_cluster,
            "--amplitudes-deg", "0.5,5", "--controllers", "qlqg", "--stop-time", str(STOP),
            "--samples", "2", "--bounds", "T_c=0.2", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "4 cases" in text and "0 failed" in text
    t = read_results(out)
    assert len(t) == 4 and set(t["status"]) == {"ok"} and set(t["controller"]) == {"qlqg"}
    assert sorted(t["sample"]) == [0, 0, 1, 1]
    figures = sorted((out.parent / "figures").glob("sweep_*.png"))
    assert [f.name for f in figures] == ["sweep_metrics_vs_amplitude.png", "sweep_monte_carlo.png"]
    assert all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in figures)


@pytest.mark.parametrize("extra, message", [
    (["--bounds", "N_G=0.1"], "unknown plant parameter 'N_G'"),
    (["--amplitudes-deg", "1,x"], "'x' is not a number"),
    (["--samples", "0"], "--samples must be >= 1"),
    (["--controllers", "pid"], "unknown controller 'pid'"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers applies to the local"),
    (["--case-timeout", "0"], "--case-timeout must be a number of seconds > 0, got '0'"),
    (["--case-timeout", "soon"], "--case-timeout must be a number, got 'soon'"),
    (["--save-traces", "-1"], "--save-traces must be >= 0"),
    (["--save-traces", "10"], "--save-traces needs a Parquet result"),
])
def test_qlqg_sweep_cli_bad_values_exit_1_with_a_message(extra, message, tmp_path, capsys):
    from qlqg.cli import main

    out = tmp_path / "s.csv"
    assert main(["sweep", "--build", str(tmp_path), "--out", str(out), *extra]) == 1
    err = capsys.readouterr().err
    assert err.startswith("qlqg sweep: error:") and message in err
    assert not out.exists()


def test_qlqg_sweep_cli_missing_build_and_unreachable_scheduler(built, tmp_path, capsys):
    from qlqg.cli import main

    assert main(["sweep", "--build", str(tmp_path / "nope"), "--out", str(tmp_path / "a.csv")]) == 1
    assert "run `qlqg build` first" in capsys.readouterr().err
    port = _free_port()
    code = main(["sweep", "--build", str(built), "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--out", str(tmp_path / "b.csv"), "--amplitudes-deg", "5", "--no-figures",
                 "--connect-timeout", "1"])
    assert code == 1
    assert "cannot connect to the Dask scheduler" in capsys.readouterr().err


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_qlqg_sweep_cli_exits_1_when_a_case_failed(built, tmp_path, dask_cli_cluster, capsys):
    """Every case fails (a step longer than the compensator's MAX_STEP_SIZE): the figures
    of nothing are not drawn as a success; exit 1 with one line saying how many and why."""
    from qlqg.cli import main

    out = tmp_path / "f.csv"
    argv = ["sweep", "--build", str(built), "--scheduler", dask_cli_cluster, "--amplitudes-deg",
            "5", "--stop-time", "2e5", "--step-size", "2e5", "--out", str(out), "--no-progress"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    # (before the run, the step-size warning of each compensator)
    assert all(ln.startswith("qlqg sweep: warning: ") for ln in err[:-1])
    assert err[-1].startswith("qlqg sweep: error: 2 of 2 cases failed (2 with: ")
    assert "step" in err[-1]
    assert len(read_results(out)) == 2            # the failures are rows of the CSV
    assert main(argv) == 1                         # and a resumed run still reports them
    assert "2 of 2 cases failed" in capsys.readouterr().err


#: Amplitudes of the interrupted sweep: 2 controllers x 4 = 8 pythonfmu cases on 2 workers, enough
#: to be interrupted after the first and to leave some for the resume (the suite's time: 12 took 25 s).
_AMPLITUDES = 4


def _interrupt_sweep(tmp_path, sig, to_group, bar=False):
    import os
    import subprocess
    import sys
    import time

    out = tmp_path / "i.csv"
    argv = [sys.executable, "-m", "qlqg.cli", "sweep", "--build", str(_BUILT[0]), "--workers", "2",
            "--amplitudes-deg", ",".join(str(a) for a in range(1, 1 + _AMPLITUDES)), "--out", str(out),
            "--no-figures", "--fmus", "python", *([] if bar else ["--no-progress"])]   # native: over too soon
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if out.exists() and len(out.read_text().splitlines()) >= 2:      # a case finished
            break
        time.sleep(0.05)
    assert p.poll() is None, "the sweep ended before it could be interrupted"
    (os.killpg if to_group else os.kill)(p.pid, sig)   # Ctrl-C in a terminal signals the group
    _, err = p.communicate(timeout=120)
    return p.returncode, err, out, argv, env


_BUILT = []


@pytest.mark.parametrize("sig_name, to_group, code, bar", [("SIGINT", True, 130, False),
                                                          ("SIGTERM", False, 143, True)])
def test_interrupting_qlqg_sweep_prints_one_line_and_leaves_nothing(built, tmp_path, sig_name,
                                                                    to_group, code, bar, dask_cli_cluster,
                                                                    capsys):
    """One line that says how many cases are saved, the true number (issue 27, item 15: "finished
    cases are in ..." with none saved, and a CommClosedError traceback in one of three)."""
    import re
    import signal

    from qlqg.cli import main

    _BUILT[:] = [built]
    rc, err, out, argv, env = _interrupt_sweep(tmp_path, getattr(signal, sig_name), to_group, bar)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]    # [###  ] the bar
    assert rc == code, err
    assert len(lines) == 1, err                                                         # no tracebacks
    assert "leaked" not in err and "Traceback" not in err
    n_done = len(read_results(out))
    n_cases = 2 * _AMPLITUDES
    said = re.search(rf"; (\d+) of {n_cases} cases are saved in (\S+); run the same command again", lines[0])
    assert said and int(said.group(1)) == n_done and said.group(2) == str(out), (lines[0], n_done)
    assert 1 <= n_done < n_cases
    if sig_name == "SIGTERM":
        return                  # resuming after an interrupt: once is enough (the suite's time)
    # resuming runs only the rest (here on the session's running cluster: a local one is started per
    # command, and the cases are the same whatever runs them)
    from cosim_support import on_scheduler

    again = on_scheduler(argv[3:], dask_cli_cluster)
    assert main(again) == 0, capsys.readouterr().err
    assert f"{n_done} already done" in capsys.readouterr().out and len(read_results(out)) == n_cases


def _mc_table(tmp_path, n_samples, designs=("d0",)):
    path = tmp_path / f"mc{n_samples}.csv"
    with ResultFile(path) as f:
        for d in designs:
            for k in range(n_samples):
                for c in ("qlqg", "lqg"):
                    for a in (0.5, 5.0, 50.0):
                        f.write(_row(f"{d}{k}{c}{a}", controller=c, amplitude_deg=a, sample=k,
                                     T_c=0.1 * (1 + 0.15 * math.sin(k + 1)), J_L=1.0,
                                     overshoot_pct=(1.0 if d == "d0" else 500.0) + k,
                                     stop_time=2.0, design=d))
    return read_results(path)


def test_sweep_figures_state_bounds_spread_and_use_one_design(tmp_path):
    from qlqg.report.sweep_figures import draw_metrics_vs_amplitude, draw_monte_carlo_spread, plot_sweep

    t = _mc_table(tmp_path, 3, designs=("old", "d0"))
    fig = draw_monte_carlo_spread(t, bounds={"T_c": 0.2, "J_L": 0.1})
    title = fig._suptitle.get_text()
    assert "asked: T_c ±20 %, J_L ±10 %" in title
    tc = [1 + 0.15 * math.sin(k + 1) for k in range(3)]
    drawn = 100 * max(abs(v / tc[0] - 1) for v in tc)
    assert f"drawn (largest deviation from nominal): T_c ±{drawn:.3g} %" in title
    assert "18 row(s) of other designs not shown" in title and "design d0" in title
    labels = fig.axes[0].get_legend_handles_labels()[1]
    # 3 samples per amplitude: no median, no 10-90 % band; the samples and their range
    assert not any("median" in s or "10-90" in s for s in labels)
    assert "QLQG/LTR samples (< 10 per amplitude: no bands)" in labels
    assert "QLQG/LTR min-max" in labels and "QLQG/LTR nominal plant" in labels
    # only rows of design d0 are drawn (overshoot 1..3 %, the old design's 500 % is not)
    ys = np.concatenate([ln.get_ydata() for ln in fig.axes[0].get_lines()])
    assert ys.max() < 100
    # readable amplitude ticks: plain numbers, no powers of ten
    fig.canvas.draw()
    ticks = [tl.get_text() for tl in fig.axes[0].get_xticklabels() if tl.get_text()]
    assert {"1", "5", "10"} <= set(ticks) and not any("10^" in s or "$" in s for s in ticks)
    # with 10 samples per amplitude: median and 10-90 % band
    many = draw_monte_carlo_spread(_mc_table(tmp_path, 10))
    labels = many.axes[0].get_legend_handles_labels()[1]
    assert "QLQG/LTR median" in labels and "QLQG/LTR 10-90 %" in labels
    # the amplitude figure and plot_sweep also keep to one design
    fig = draw_metrics_vs_amplitude(t)
    ys = np.concatenate([ln.get_ydata() for ln in fig.axes[0].get_lines()])
    assert ys.max() < 100 and "other designs not shown" in fig._suptitle.get_text()
    assert len(plot_sweep(t, tmp_path / "f", bounds={"T_c": 0.2})) == 2


def test_each_row_records_the_design_the_controller_fmu_carries(built):
    import hashlib
    import zipfile

    from qlqg.studies.sweep.sweep import build_cases, load_fmus

    bundle = load_fmus(built, ["qlqg", "lqg"])
    with zipfile.ZipFile(built / "Controller.fmu") as zf:
        expect = hashlib.sha256(zf.read("resources/design.json")).hexdigest()[:16]
    cases = build_cases(bundle, amplitudes_deg=[5.0])
    assert {c.as_dict()["design"] for c in cases} == {expect}
    assert "design" in RESULT_COLUMNS


def test_qlqg_sweep_warns_of_a_step_size_that_makes_the_loop_unstable(built, tmp_path,
                                                                       dask_cli_cluster, capsys):
    """A user's coarse step (h = 0.5 s, nine times the largest stable one): the warning before the
    run, then the case is a result called diverged, not ok and not a failure to run: no metric
    in its row, counted in the summary, exit 1 (issue 27, item 3)."""
    from qlqg.cli import main

    out = tmp_path / "w.csv"
    argv = ["sweep", "--build", str(built), "--scheduler", dask_cli_cluster, "--amplitudes-deg", "5",
            "--controllers", "lqg", "--stop-time", "2", "--step-size", "0.5",
            "--out", str(out), "--no-progress", "--no-figures"]
    assert main(argv) == 1
    printed = capsys.readouterr()
    err = printed.err.splitlines()
    assert err[0].startswith("qlqg sweep: warning: the coupled loop is unstable at h = 0.5 s (LQG/LTR")
    assert "0 failed, 1 diverged" in printed.out, printed.out
    assert err[-1].startswith("qlqg sweep: error: 1 of 1 cases diverged (LQG/LTR 1;"), err[-1]
    row, = _csv_rows(out)
    assert row["status"] == "diverged" and row["error"] == ""
    assert all(row[m] == "" for m in ("overshoot_pct", "settling_time_s", "steady_state_error", "iae_s")), row
    main([*argv[:-6], "--step-size", "1e-3", "--stop-time", "0.1", "--out", str(tmp_path / "v.csv"),
          "--no-progress", "--no-figures"])
    assert "warning" not in capsys.readouterr().err


def _case(bundle, controller, stop_time, step_size, deg=5.0):
    from qlqg.studies.sweep.sweep import _case_dict, build_cases

    return _case_dict(bundle, build_cases(bundle, amplitudes_deg=[deg], controllers=(controller,),
                                          stop_time=stop_time, step_size=step_size)[0])


def test_not_settled_and_diverged_are_one_convention_in_every_output(built, tmp_path, capsys):
    """Not settled: NaN in Python, an empty CSV cell, null in Parquet and JSON; a diverged case has
    every metric so (issue 27, items 3 and 16: the sweep's CSV had inf, and "ok" at 8e14 %)."""
    import pyarrow.parquet as pq

    from qlqg.cosim.metrics import step_metrics
    from qlqg.cli import main
    from qlqg.studies.sweep.fmus import _worker_fmu_paths
    from qlqg.studies.sweep.parquet import ParquetResults
    from qlqg.studies.sweep.sweep import load_fmus, run_case

    bundle = load_fmus(built, ["qlqg", "lqg"])
    paths = _worker_fmu_paths(bundle)
    slow = run_case(_case(bundle, "qlqg", 0.1, 1e-3), paths)           # 0.1 s: still moving
    gone = run_case(_case(bundle, "lqg", 2.0, 0.5), paths)             # h far beyond the stable one
    assert slow["status"] == "ok" and math.isnan(slow["settling_time_s"]), slow
    assert math.isfinite(slow["overshoot_pct"]) and math.isfinite(slow["iae_s"])
    assert gone["status"] == "diverged" and gone["error"] == "", gone
    metrics = ("overshoot_pct", "settling_time_s", "steady_state_error", "iae_s")
    assert all(math.isnan(gone[m]) for m in metrics), gone
    for out in (tmp_path / "r.csv", tmp_path / "r.parquet"):
        with (ResultFile(out) if out.suffix == ".csv" else ParquetResults(out)) as f:
            f.write(slow)
            f.write(gone)
        t = read_results(out)                                             # the Python API: NaN
        assert list(t["status"]) == ["ok", "diverged"] and math.isnan(t["settling_time_s"][0])
        assert all(math.isnan(t[m][1]) for m in metrics)
    rows = _csv_rows(tmp_path / "r.csv")
    assert rows[0]["settling_time_s"] == "" and rows[0]["overshoot_pct"] != ""
    assert all(rows[1][m] == "" for m in metrics) and rows[1]["status"] == "diverged"
    table = pq.read_table(next((tmp_path / "r.parquet").glob("part-*.parquet"))).to_pylist()
    assert table[0]["settling_time_s"] is None and table[0]["overshoot_pct"] is not None
    assert all(table[1][m] is None for m in metrics) and table[1]["status"] == "diverged"
    # cosim's JSON (meta.json and --metrics-json) of the same not settled step: null
    csv_out, mjson = tmp_path / "c.csv", tmp_path / "m.json"
    assert main(["cosim", "--controller", str(built / "Controller.fmu"), "--plant", str(built / "Plant.fmu"),
                 "--step-deg", "5", "--stop-time", "0.1", "--out", str(csv_out), "--metrics-json", str(mjson)]) == 0
    capsys.readouterr()
    for doc in (json.loads(mjson.read_text()), json.loads(csv_out.with_suffix(".meta.json").read_text())):
        assert doc["metrics"]["settling_time_s"] is None and doc["metrics"]["status"] == "ok"
    res = np.genfromtxt(csv_out, delimiter=",", names=True)
    assert math.isnan(step_metrics(res["time"], res["r"], res["y"])["settling_time_s"])


def test_the_summary_counts_diverged_cases_apart_from_failed_ones():
    from qlqg.sweep_cli import failure_summary

    dtype = [("case_id", "U4"), ("controller", "U4"), ("status", "U8"), ("error", "U40")]
    rows = [("a", "lqg", "diverged", ""), ("b", "lqg", "diverged", ""), ("c", "qlqg", "ok", ""),
            ("d", "qlqg", "failed", "CosimError: Plant rejected J_L")]
    line = failure_summary(np.array(rows, dtype=dtype))
    assert line.startswith("2 of 4 cases diverged (LQG/LTR 2; status diverged, no metric); "), line
    assert "1 of 4 cases failed (1 with: CosimError: Plant rejected J_L)" in line
    assert failure_summary(np.array(rows[:3], dtype=dtype)).count("failed") == 0


def test_a_task_returns_its_rows_after_batch_seconds_and_the_rest_goes_on(built, tmp_path, dask_cli_cluster):
    """Finished cases reach the result file while the sweep runs (issue 27, item 15: batches of 50
    slow cases saved nothing in 20 s): a task returns what it ran after ``batch_seconds`` and the
    rest of its batch runs as a new task; fast cases keep their batch whole."""
    from distributed import Client, get_task_stream

    from qlqg.studies.sweep.sweep import build_cases, load_fmus, run_cases

    bundle = load_fmus(built, ["qlqg"])
    cases = build_cases(bundle, amplitudes_deg=[1.0, 2.0, 3.0], controllers=("qlqg",), stop_time=0.05)
    with Client(dask_cli_cluster) as client:
        tasks = {}
        for seconds in (0.0, None):
            with get_task_stream(client) as ts:
                s = run_cases(bundle, cases, tmp_path / f"b{seconds}.csv", client=client, batch_size=3,
                              batch_seconds=seconds, progress=False)
            assert s.n_run == 3 and set(s.table["status"]) == {"ok"}
            tasks[seconds] = [str(t["key"]) for t in ts.data if str(t["key"]).startswith("qlqg-case-")]
    assert len(tasks[0.0]) == 3 and sorted(k.split("-")[2] for k in tasks[0.0]) == sorted(
        c.case_id for c in cases)                     # one case per task: each row as it finished
    assert len(tasks[None]) == 1                      # 3 cases of 50 ms, well within BATCH_SECONDS


def test_trajectory_figure_draws_percentile_bands_only_from_10_samples(tmp_path):
    """As the metric figures: with 3 samples each trajectory is drawn (no median, no 10-90 %
    band of three curves); with 10, the median and the bands."""
    from qlqg.report.trace_figures import draw_trajectory_bands

    t = np.linspace(0.0, 0.5, 21)
    for n, banded in ((3, False), (10, True)):
        table = _mc_table(tmp_path, n)
        traces = {cid: (t, np.radians(a) * (1 - np.exp(-t / (0.05 + 0.001 * k))), 0.01 * np.exp(-t))
                  for cid, a, k in zip(table["case_id"], table["amplitude_deg"], table["sample"])}
        fig = draw_trajectory_bands(table, traces)
        labels = fig.axes[0].get_legend_handles_labels()[1]
        title = fig._suptitle.get_text()
        if banded:
            assert "QLQG/LTR median (10 samples)" in labels and "QLQG/LTR 10-90 %" in labels
            assert "median, 10-90 % and min-max bands" in title
        else:
            assert not any("median" in s or "10-90" in s or "min-max" in s for s in labels)
            assert "QLQG/LTR, each of 3 samples" in labels and "bands from 10 samples on" in title
            assert len([ln for ln in fig.axes[0].get_lines() if ln.get_color() != "0.5"]) == 2 * 3


def test_silencing_dask_reaches_the_loggers_with_levels_of_their_own():
    """After an interrupt nothing of distributed's shutdown reaches the terminal: distributed's
    configuration gives ``tornado.application`` a level of its own (ERROR), so silencing
    ``tornado`` alone let its traceback through (a SIGTERM mid-sweep, one run in several)."""
    import logging

    import distributed  # noqa: F401 - its configuration sets the levels

    from qlqg.studies.sweep.engine import DASK_LOGGERS, silence_dask_logs

    names = [n for n in logging.root.manager.loggerDict if any(n == p or n.startswith(p + ".") for p in DASK_LOGGERS)]
    saved = {n: logging.getLogger(n).level for n in [*DASK_LOGGERS, *names]}
    assert logging.getLogger("tornado.application").level not in (logging.NOTSET, logging.CRITICAL)
    try:
        silence_dask_logs()
        assert all(logging.getLogger(n).getEffectiveLevel() == logging.CRITICAL for n in saved), \
            {n: logging.getLogger(n).getEffectiveLevel() for n in saved}
    finally:
        for n, level in saved.items():
            logging.getLogger(n).setLevel(level)

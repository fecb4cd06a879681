"""Sweeps at scale: native FMUs in the workers, reused instances, timeouts, Parquet results.

Real FMUs built from the project's design (pythonfmu and native), a real Dask
LocalCluster, real case processes; short cases keep it fast.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import signal
import textwrap
import threading
import time

import numpy as np
import pytest

from qlqg.studies.sweep import cases as C
from qlqg.studies.sweep.sweep import read_results

STOP = 0.5


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import cosim_support

    d = cosim_support.built(tmp_path_factory)
    if not (d / "native" / "Plant.fmu").is_file():
        pytest.skip("the build has no native FMUs")
    return d


@pytest.fixture(scope="module")
def client():
    from qlqg.studies.sweep.sweep import dask_client

    with dask_client(workers=1) as (c, _):
        yield c


def _key(row):
    return (str(row["controller"]), float(row["amplitude_deg"]), int(row["sample"]))


def test_native_and_pythonfmu_sweeps_give_the_same_metrics(built, tmp_path, client):
    from qlqg.studies.sweep.sweep import build_cases, load_fmus, run_cases

    tables = {}
    for kind in ("native", "python"):
        bundle = load_fmus(built, ("qlqg", "lqg"), kind)
        cases = build_cases(bundle, amplitudes_deg=[0.5, 50.0], controllers=("qlqg", "lqg"),
                            samples=2, bounds={"T_c": 0.3, "J_L": 0.1}, seed=3, stop_time=STOP)
        s = run_cases(bundle, cases, tmp_path / f"{kind}.csv", client=client, progress=False)
        assert (s.n_run, s.n_failed) == (8, 0)
        tables[kind] = {_key(r): r for r in s.table}
        # the native sweep really ran the native FMUs: the case ids name their hashes
        assert {r["fmus"] for r in s.table} == {bundle.case_hash("qlqg"), bundle.case_hash("lqg")}
    assert tables["native"].keys() == tables["python"].keys()
    assert set(tables["native"]) and not (set(r["case_id"] for r in tables["native"].values())
                                          & set(r["case_id"] for r in tables["python"].values()))
    for k, n in tables["native"].items():
        p = tables["python"][k]
        for m in ("overshoot_pct", "steady_state_error", "iae_s"):
            assert n[m] == pytest.approx(p[m], rel=1e-9, abs=1e-12), (k, m)
        assert (n["settling_time_s"] == pytest.approx(p["settling_time_s"], rel=1e-9)
                or (np.isnan(n["settling_time_s"]) and np.isnan(p["settling_time_s"])))     # not settled


@pytest.mark.parametrize("kind", ["native", "python"])
def test_a_reused_instance_gives_bitwise_the_result_of_a_fresh_one(built, kind):
    from qlqg.cosim import master

    d = built / ("native" if kind == "native" else "")
    ctrl, plant = d / "Controller.fmu", d / "Plant.fmu"
    case = dict(step_deg=5.0, stop_time=STOP, parameters={"Plant.T_c": 0.13, "Plant.J_L": 0.05})
    fresh = master.simulate(controller=ctrl, plant=plant, **case)
    with master.InstancePool() as pool:
        other = master.simulate(controller=ctrl, plant=plant, step_deg=50.0, stop_time=STOP,
                                parameters={"Plant.T_c": 0.3}, pool=pool)
        comps = list(pool._comps.values())
        slaves = [c.slave for c in comps]
        again = master.simulate(controller=ctrl, plant=plant, **case, pool=pool)
        assert [c.slave for c in comps] == slaves            # the same instances, reset
        # a failed case frees its instances; the next case gets fresh ones, same result
        with pytest.raises(master.CosimError, match="J_L"):
            master.simulate(controller=ctrl, plant=plant, step_deg=5.0, stop_time=STOP,
                            parameters={"Plant.J_L": -1.0}, pool=pool)
        after_failure = master.simulate(controller=ctrl, plant=plant, **case, pool=pool)
    assert other.data.tobytes() != fresh.data.tobytes()
    assert again.data.tobytes() == fresh.data.tobytes()
    assert after_failure.data.tobytes() == fresh.data.tobytes()


# ------------------------------------------------------------------------------ faults

_HANGING = '''
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class HangingPlant(Fmi2Slave):
    """Test stand-in for the plant: theta_L integrates u; with J_L > 1 doStep never returns."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.theta_L = 0.0
        self.T_c, self.J_L, self.K_G, self.B_m = 0.1, 0.0426, 6000.0, 2e-4
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("theta_L", causality=Fmi2Causality.output))
        for name in ("T_c", "J_L", "K_G", "B_m"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, t, h):
        if self.J_L > 1.0:
            time.sleep(3600.0)
        self.theta_L += 1e-3 * h * self.u
        return True
'''


@pytest.fixture(scope="module")
def hanging_bundle(built, tmp_path_factory):
    from qlqg.artefacts.build import build_fmu
    from qlqg.studies.sweep.sweep import FmuBundle
    from cosim_support import declare_no_feedthrough

    tmp = tmp_path_factory.mktemp("hang")
    script = tmp / "hanging_plant_slave.py"
    script.write_text(textwrap.dedent(_HANGING))
    fmu = build_fmu(script, tmp, documentation=False)
    # no direct feedthrough of theta_L (pythonfmu declares none): the master's lean loop
    declare_no_feedthrough(fmu)
    files = {"Plant.fmu": fmu.read_bytes(), "Controller.fmu": (built / "Controller.fmu").read_bytes()}
    return FmuBundle(files, {k: hashlib.sha256(v).hexdigest() for k, v in files.items()})


def _hang_cases(bundle, n_good):
    good = [C.Case("qlqg", 5.0, k, (("J_L", 0.04 + 0.001 * k),), 0.2, 1e-3, bundle.case_hash("qlqg"))
            for k in range(n_good)]
    hang = C.Case("qlqg", 5.0, 99, (("J_L", 5.0),), 0.2, 1e-3, bundle.case_hash("qlqg"))
    return good, hang


def test_a_hanging_case_is_timed_out_and_recorded_while_the_others_finish(hanging_bundle,
                                                                          tmp_path, client):
    from qlqg.studies.sweep.sweep import run_cases

    good, hang = _hang_cases(hanging_bundle, 3)
    cases = [good[0], hang, *good[1:]]
    t0 = time.monotonic()
    # a good case (0.2 s simulated with a pythonfmu plant) takes well under a second, 1 s or so on a
    # loaded machine: 5 s tells them from the hanging one with room to spare
    s = run_cases(hanging_bundle, cases, tmp_path / "r.csv", client=client, progress=False,
                  case_timeout=5.0)
    wall = time.monotonic() - t0
    by_id = {r["case_id"]: r for r in s.table}
    assert (s.n_run, s.n_failed) == (4, 1)
    assert all(by_id[c.case_id]["status"] == "ok" for c in good)
    row = by_id[hang.case_id]
    assert row["status"] == "failed" and "TimeoutError" in row["error"] and "5 s" in row["error"]
    assert 5.0 <= row["wall_time_s"] < 60.0 and wall < 300.0
    assert math.isnan(row["overshoot_pct"])


def test_a_pool_removes_what_the_pools_of_dead_processes_left(tmp_path, monkeypatch):
    """A case process killed with its worker (SIGKILL) cannot remove its extracted FMUs: the next
    pool removes those of processes that are gone, and keeps those of living ones."""
    import subprocess
    import sys
    import tempfile

    from qlqg.cosim import master

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    left = tmp_path / f"qlqg-pool-{dead.pid}-x1"
    living = tmp_path / f"qlqg-pool-{os.getppid()}-x2"
    other = tmp_path / "qlqg-pool-notapid-x3"
    for d in (left, living, other):
        (d / "0").mkdir(parents=True)
    with master.InstancePool() as pool:
        assert pool._workdir.parent == tmp_path and pool._workdir.is_dir()
        assert not left.exists() and living.is_dir() and other.is_dir()
    assert not pool._workdir.exists()


def test_a_killed_case_process_fails_only_its_case(built):
    from qlqg.studies.sweep.case_runner import CaseRunner
    from qlqg.studies.sweep.sweep import _case_dict, build_cases, load_fmus

    bundle = load_fmus(built, ("qlqg",), "python")     # a 60 s case lasts seconds (native: ~0.1 s)
    cases = build_cases(bundle, amplitudes_deg=[5.0, 50.0], controllers=("qlqg",), stop_time=60.0)
    paths = {n: str(built / n) for n in bundle.files}
    with CaseRunner(timeout=120.0) as runner:
        runner._kill()
        runner._start()
        pid = runner.proc.pid
        threading.Timer(0.5, os.kill, (pid, signal.SIGKILL)).start()   # mid-case (60 s simulated)
        row = runner.run(_case_dict(bundle, cases[0]), paths)
        assert row["status"] == "failed" and "killed by signal 9" in row["error"], row["error"]
        import glob
        import tempfile
        assert not glob.glob(os.path.join(tempfile.gettempdir(), f"qlqg-pool-{pid}-*"))  # cleaned up
        short = build_cases(bundle, amplitudes_deg=[5.0], controllers=("qlqg",), stop_time=STOP)[0]
        row = runner.run(_case_dict(bundle, short), paths)
        assert row["status"] == "ok" and runner.started == 2 and runner.proc.pid != pid


def test_a_dask_worker_killed_mid_sweep_costs_nothing(built, tmp_path):
    """The killed worker's task is run again by the restarted worker; every case once, ok."""
    from qlqg.studies.sweep.sweep import dask_client, run_sweep

    out = tmp_path / "k.csv"
    with dask_client(workers=1) as (c, _):
        box = {}
        job = threading.Thread(target=lambda: box.setdefault("s", run_sweep(
            built, out, amplitudes_deg=[0.5, 5.0, 50.0], controllers=("qlqg", "lqg"),
            stop_time=1.0, fmus="python", client=c, progress=False)))
        job.start()
        deadline = time.monotonic() + 120
        while not (out.exists() and len(out.read_text().splitlines()) >= 2):
            assert time.monotonic() < deadline and job.is_alive()
            time.sleep(0.02)
        [pid] = c.run(os.getpid).values()
        os.kill(pid, signal.SIGKILL)
        job.join(300)
        assert not job.is_alive()
    s = box["s"]
    assert (s.n_cases, s.n_failed) == (6, 0)
    ids = list(read_results(out)["case_id"])
    assert len(ids) == len(set(ids)) == 6
    assert len(set(s.table["worker"])) == 2          # the restarted worker ran the rest


# ------------------------------------------------------------------------------ Parquet

def test_a_parquet_sweep_interrupted_and_resumed_holds_each_case_once(built, tmp_path, client):
    import pyarrow.parquet as pq

    from qlqg.studies.sweep.sweep import build_cases, load_fmus, run_cases
    from qlqg.studies.sweep.parquet import ParquetResults, read_table, read_traces

    bundle = load_fmus(built, ("qlqg", "lqg"), "native")
    cases = build_cases(bundle, amplitudes_deg=[0.5, 5.0, 50.0], controllers=("qlqg", "lqg"),
                        samples=2, stop_time=STOP)
    out = tmp_path / "r.parquet"
    first = run_cases(bundle, cases[:5], out, client=client, progress=False, save_traces=10)
    assert first.n_run == 5
    # an interruption: a part cut short (never renamed into place), rows not yet written lost
    (out / ".part-part-000001.1234.tmp").write_bytes(b"PAR1 cut short")
    full = run_cases(bundle, cases, out, client=client, progress=False, save_traces=10)
    assert (full.n_cases, full.n_skipped, full.n_run, full.n_failed) == (12, 5, 7, 0)
    assert not list(out.glob(".part-*.tmp"))
    ids = read_table(out).column("case_id").to_pylist()
    raw = [i for p in sorted(out.glob("part-*.parquet"))
           for i in pq.read_table(p, columns=["case_id"]).column("case_id").to_pylist()]
    assert sorted(raw) == sorted(ids) == sorted(c.case_id for c in cases)     # each case once
    again = run_cases(bundle, cases, out, client=client, progress=False, save_traces=10)
    assert (again.n_run, again.n_skipped) == (0, 12)
    # rows carry the design's hash and both FMUs' SHA-256; traces every 10th sample
    t = read_table(out)
    plant_sha = hashlib.sha256((built / "native" / "Plant.fmu").read_bytes()).hexdigest()
    assert set(t.column("plant_sha256").to_pylist()) == {plant_sha}
    ctrl = {hashlib.sha256((built / "native" / n).read_bytes()).hexdigest()
            for n in ("Controller.fmu", "ControllerLQG.fmu")}
    assert set(t.column("controller_sha256").to_pylist()) == ctrl
    assert set(t.column("design").to_pylist()) == {bundle.design_hash("qlqg")}
    traces = read_traces(out)
    tt, y, u = traces[cases[0].case_id]
    assert len(tt) == len(y) == len(u) == int(STOP / 1e-3) // 10 + 1
    np.testing.assert_allclose(np.diff(tt), 0.01, rtol=1e-9)
    # the same table through read_results as the CSV gives it
    tab = read_results(out, [c.case_id for c in cases])
    assert list(tab["case_id"]) == [c.case_id for c in cases] and set(tab["status"]) == {"ok"}
    # --retry-failed style rewrite: a case written again replaces its old row
    row = {name: tab[0][name] for name in tab.dtype.names}
    row = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
    with ParquetResults(out, save_traces=10) as res:
        res.write({**row, "status": "failed", "error": "x"})
    ids = read_table(out).column("case_id").to_pylist()
    assert ids.count(cases[0].case_id) == 1 and len(ids) == 12
    assert read_results(out, [cases[0].case_id])["status"][0] == "failed"


def test_parquet_options_are_checked(built, tmp_path):
    from qlqg.studies.sweep.sweep import SweepError, run_sweep
    from qlqg.studies.sweep.parquet import ParquetResults

    with pytest.raises(ValueError, match="save_traces needs a Parquet result"):
        run_sweep(built, tmp_path / "r.csv", save_traces=5)
    with pytest.raises(ValueError, match="case_timeout"):
        run_sweep(built, tmp_path / "r.csv", case_timeout=0)
    with ParquetResults(tmp_path / "a.parquet"):
        with pytest.raises(SweepError, match="another sweep"):
            ParquetResults(tmp_path / "a.parquet")
    (tmp_path / "f.parquet").write_text("x")
    with pytest.raises(SweepError, match="not a Parquet dataset directory"):
        ParquetResults(tmp_path / "f.parquet")


@pytest.mark.parametrize("kind", ["native"])   # (pythonfmu FMUs always run the Python loop)
def test_the_c_loop_gives_bitwise_the_python_loop(built, kind, monkeypatch):
    from qlqg.cosim import lean_loop, master

    if lean_loop.library() is None:
        pytest.skip("the C loop is not available here (not Linux x86_64, or zig could not compile)")
    d = built / ("native" if kind == "native" else "")
    run = dict(controller=d / "Controller.fmu", plant=d / "Plant.fmu", step_deg=50.0, stop_time=STOP,
               parameters={"Plant.T_c": 0.2})
    calls = []
    real_run = lean_loop.run
    monkeypatch.setattr(lean_loop, "run", lambda *a: calls.append(1) or real_run(*a))
    c_loop = master.simulate(**run)
    assert calls                                                  # the C loop ran
    monkeypatch.setitem(lean_loop._LIB, "lib", None)            # the Python loop
    py_loop = master.simulate(**run)
    assert c_loop.data.tobytes() == py_loop.data.tobytes()
    assert np.ptp(c_loop["y"]) > 0.5                             # a real response, not zeros


def test_default_batch_size():
    from qlqg.studies.sweep.sweep import MAX_TASKS, default_batch_size

    assert default_batch_size(8, 2) == 1 and default_batch_size(40, 1) == 2
    assert default_batch_size(200, 1) == 10 and default_batch_size(10**6, 100) == 500
    assert math.ceil(10**6 / default_batch_size(10**6, 100)) <= MAX_TASKS


def test_qlqg_sweep_cli_writes_parquet_with_traces_and_their_figure(built, tmp_path, capsys):
    from qlqg.cli import main
    from qlqg.studies.sweep.parquet import read_traces

    out = tmp_path / "s.parquet"
    argv = ["sweep", "--build", str(built), "--amplitudes-deg", "0.5,50", "--controllers", "qlqg",
            "--samples", "3", "--stop-time", str(STOP), "--workers", "1", "--out", str(out),
            "--save-traces", "25", "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "6 cases" in text and "0 failed" in text
    assert set(read_results(out)["status"]) == {"ok"} and len(read_traces(out)) == 6
    figure = out.parent / "figures" / "s_trajectories.png"
    assert f"figure {figure}" in text and figure.read_bytes()[:4] == b"\x89PNG"
    # the same command again: nothing to run, the dataset unchanged
    parts = sorted(p.name for p in out.glob("part-*.parquet"))
    assert main(argv) == 0 and "6 already done" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("part-*.parquet")) == parts


def test_a_parquet_sweep_terminated_mid_run_resumes_with_each_case_once(built, tmp_path):
    """SIGTERM to a running ``qlqg sweep --out X.parquet``: the rows it had are written as a part,
    and the same command again runs only the rest; every case is in the dataset once."""
    import subprocess
    import sys

    from qlqg.studies.sweep.parquet import read_table

    out = tmp_path / "t.parquet"
    n_cases = 4 * 2 * 2                                 # amplitudes x samples x controllers
    argv = [sys.executable, "-m", "qlqg.cli", "sweep", "--build", str(built), "--workers", "1",
            "--amplitudes-deg", ",".join(str(a) for a in range(1, 5)), "--samples", "2",
            "--out", str(out), "--no-figures", "--fmus", "python"]
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    # the progress bar (a line per count to a pipe): interrupted once the first cases are done
    seen = []
    for line in p.stderr:
        seen.append(line)
        m = re.search(rf"\] (\d+)/{n_cases} cases", line)
        if m and 0 < int(m.group(1)) < n_cases:
            break
    assert p.poll() is None, "the sweep ended before it could be interrupted: " + "".join(seen)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    n_done = read_table(out).num_rows if list(out.glob("part-*.parquet")) else 0
    assert 0 < n_done < n_cases
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"{n_done} already done" in done.stdout
    import pyarrow.parquet as pq
    raw = [i for part in sorted(out.glob("part-*.parquet"))
           for i in pq.read_table(part, columns=["case_id"]).column("case_id").to_pylist()]
    assert len(raw) == len(set(raw)) == n_cases

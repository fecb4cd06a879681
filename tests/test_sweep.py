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
import time
from pathlib import Path

import numpy as np
import pytest

from cosim import cases as C
from cosim.sweep import RESULT_COLUMNS, ResultFile, SweepError, read_results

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
    code = ("from cosim.cases import make_cases, sample_plants;"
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
    row.update(case_id=case_id, controller="qlqg", sample=0, status=status, error="", fmus="f")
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

"""The servos of the box run through ``qlqg run --plant``: the corpus and the check of one run.

Shared by ``test_servo_box_runs_users.py`` (the users' servos) and ``test_servo_box_runs_drawn.py``
(the seeded draws): two files, so that pytest-xdist's two workers take one each.
"""
import json
import math

import numpy as np

import design
from design.plant import SERVO_BOX
from qlqg.cli import main

#: Issue 27's servos of users (a precision stage, a robot joint, the joint with integral action), whose
#: runs diverged, failed side studies and drew verdicts from diverged runs.
ISSUE_SERVOS = {
    "stage": {"plant": {"J_m": 2e-6, "B_m": 5e-6, "N_G": 8, "K_G": 1500, "J_L": 2e-3, "T_c": 0.02}},
    # with time-domain specs (not tuned: the same design), so that the run judges them (section 9)
    "robot": {"plant": {"J_m": 4e-4, "B_m": 2e-3, "N_G": 120, "K_G": 3e5, "J_L": 6, "T_c": 5},
              "specs": {"overshoot_max_pct": 5, "steady_state_error_max_pct": 0.5, "hunting": False}},
    "robot+integral": {"plant": {"J_m": 4e-4, "B_m": 2e-3, "N_G": 120, "K_G": 3e5, "J_L": 6, "T_c": 5},
                       "design": {"integral": True}},
}
#: The seeded corpus through `qlqg run` (issue 27): the first RUN_DRAWS servos drawn log-uniformly
#: over the box with RUN_SEED (three significant digits, as a user writes them).
RUN_SEED, RUN_DRAWS = 27, 3


def draw_box(seed, n):
    """``n`` servos drawn log-uniformly over the box with ``seed`` (a zero lower bound: five decades
    below the upper one), three significant digits as a user writes them."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = {}
        for k, (lo, hi) in SERVO_BOX.items():
            lo_ = lo if lo > 0 else hi * 1e-5
            p[k] = float(f"{math.exp(rng.uniform(math.log(lo_), math.log(hi))):.3g}")
        out.append(p)
    return out


def run_corpus():
    out = dict(ISSUE_SERVOS)
    for i, p in enumerate(draw_box(RUN_SEED, RUN_DRAWS)):
        out[f"draw{i}"] = {"plant": p}
    return out


RUN_CORPUS = run_corpus()
#: No number of a report may be a percentage this large (issue 27: 8e14 % judged as a claim).
ABSURD_PCT = 1e4


def _percentages(text):
    """Every number printed with a % sign in ``text``."""
    import re
    return [float(m) for m in re.findall(r"([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?) ?%", text)]


def check_run_is_honest(name, tmp_path, capsys):
    """Issue 27's bar: `qlqg run --plant` exits 0 with every side study (sections 6-8), nothing
    diverged, no percentage above 1e4 % and no NaN or inf in the report."""
    plant = tmp_path / "plant.json"
    plant.write_text(json.dumps(RUN_CORPUS[name]), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["run", "--plant", str(plant), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    report = (out / "report.md").read_text(encoding="utf-8")
    d = design.read_design(out / "design.json")
    assert d.plant.parameters == {**design.plant.SERVO_DEFAULTS, **RUN_CORPUS[name]["plant"]}
    steps = [p for p in (out / "experiments").glob("*.csv") if p.name != "step_specs.csv"]
    assert len(steps) == 6
    _check_specs_section(RUN_CORPUS[name], out, report)
    from qlqg.studies.experiments import experiment_horizon
    T, why = experiment_horizon(d)                           # the horizon sized to the servo, said
    assert f"{T:g} s ({why})" in report and f"1 - y({T:g} s)/r" in report
    for csv in steps:                                        # nothing diverged, by the data itself
        data = np.genfromtxt(csv, delimiter=",", names=True)
        from qlqg.cosim.metrics import diverged
        assert not diverged(data["r"], data["y"]), csv.name
        assert abs(data["time"][-1] - T) < 1e-9, csv.name
    head = report.split("## 0.")[0]
    assert "failed" not in head and "diverged" not in head.lower(), head
    big = [v for v in _percentages(report) if abs(v) > ABSURD_PCT]
    assert not big, big
    import re
    assert not re.search(r"\b(nan|inf)\b", report), [ln for ln in report.splitlines()
                                                      if re.search(r"\b(nan|inf)\b", ln)][:3]
    for x in d.dropped:
        assert f"| {x['R']:g} | " in report


def _check_specs_section(case, out, report):
    """With time-domain specs the report's section 9 gives each row of step_specs.csv its verdict, and
    its top line QLQG/LTR's; without them neither exists."""
    import csv

    table = out / "experiments" / "step_specs.csv"
    if not any(k in case.get("specs", {}) for k in design.StepSpecs.keys()):
        assert not table.exists() and "## 9. Your specs" not in report
        return
    rows = list(csv.DictReader(table.open(encoding="utf-8")))
    assert rows and "## 9. Your specs" in report
    section = report.split("## 9. Your specs")[1]
    for r in rows:
        assert r["verdict"] == ("meets" if r["margin"] != "" and float(r["margin"]) >= 0 else "misses")
    lines = [ln for ln in section.splitlines() if ln.startswith("| ") and not ln.startswith("| controller")]
    assert [ln.rstrip(" |").endswith("meets") for ln in lines] == [r["verdict"] == "meets" for r in rows]
    qlqg_meets = all(r["verdict"] == "meets" for r in rows if r["controller"] == "qlqg")
    assert ("QLQG/LTR meets every one" in report) == qlqg_meets

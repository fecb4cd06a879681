"""A design tuned to the user's time-domain specs (qlqg.studies.tune, `qlqg design --tune`).

The paper's own claims as specs (settling 0.45 s, overshoot 2 %, steady-state error 0.1 % at 0.5, 5
and 50 deg) are met by the tuned design, judged again on the built native SSPs; a spec that cannot
be met exits 1 with one line per spec missed and writes nothing; `--best-effort` writes the nearest
design, marked; the search is deterministic and logs each candidate; the margins follow their rule.
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
import math

import pytest

import design
from design.step_specs import StepSpecs
from qlqg.cli import main
from qlqg.studies.tune import spec_margins
from plant_files import write as write_plant_file

#: A torque bound below what the friction asks of the motor (T_c / N_G = 1e-3 N.m) with an error bound:
#: no design meets both (cheap: 1 ms steps, one step).
CONFLICTING = ("[plant]\nT_c = 0.1\n\n[design]\nR = [0.1, 1e-4, 1e-7]\n\n[specs]\nu_max_N_m = 1e-4\n"
               "steady_state_error_max_pct = 0.2\namplitudes_deg = [5]\n")
PAPER_CLAIMS = ("[plant]\nT_c = 0.1\n\n[specs]\nsettling_time_max_s = 0.45\novershoot_max_pct = 2\n"
                "steady_state_error_max_pct = 0.1\n")
#: A settling spec no servo of the box meets (issue: "a settling spec of 1 ms is refused"), one step
#: and three operating points (the refusal's cost: every candidate of both families).
IMPOSSIBLE = ("[plant]\nT_c = 0.1\n\n[design]\nR = [0.1, 1e-4, 1e-7]\n\n[specs]\nsettling_time_max_s = 0.001\n"
              "steady_state_error_max_pct = 0.2\namplitudes_deg = [5]\n")


_file = write_plant_file


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """The paper's servo tuned to the paper's claims, built: ``(design, build folder)``."""
    tmp = tmp_path_factory.mktemp("tuned")
    plant = _file(tmp, PAPER_CLAIMS)
    assert main(["design", "--plant", str(plant), "--tune", "--out", str(tmp / "design.json"), "-q"]) == 0
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["build", "--design", str(tmp / "design.json"), "--out", str(tmp / "build"), "-q"]) == 0
    return design.read_design(tmp / "design.json"), tmp / "build", err.getvalue()


def test_the_papers_claims_are_met_on_the_native_ssps(tuned):
    """The tuner's verdict (on the C models) holds on the built native SSPs, each step, each spec."""
    from qlqg.studies.experiments import experiment_horizon
    from qlqg.studies.spec_study import spec_study

    d, build, _ = tuned
    assert d.tuning["met"] and not d.tuning["best_effort"] and d.tuning["misses"] == []
    assert d.options.step_specs == StepSpecs(settling_time_max_s=0.45, overshoot_max_pct=2.0,
                                             steady_state_error_max_pct=0.1)
    T, why = experiment_horizon(d)
    assert T == 2.3 and why.startswith("5 x the settling spec")
    data = spec_study(build, d, stop_time=T)
    assert data["fmus"] == "native"
    q = data["controllers"]["qlqg"]
    assert q["meets"], q
    for deg, row in q["rows"].items():
        assert row["status"] == "ok" and row["settling_time_s"] <= 0.45 and row["overshoot_pct"] <= 2.0
        assert row["steady_state_error_pct"] <= 0.1
    # the chosen knobs are the design's: its crossover and rho, integral action as chosen
    c = d.tuning["chosen"]
    assert d.options.crossover_rad_s == c["crossover_rad_s"] and d.lqg_ltr.rho == c["rho"]
    assert (d.integral is not None) == c["integral"]
    # specs 2-4 follow the loop's own crossover (the paper's bounds are not the tuned loop's)
    from design.pid import loop_crossover
    w = loop_crossover(d)
    assert d.options.spec_bounds.crossover_band == pytest.approx((w / 1.25, w * 1.25), rel=1e-9)
    assert d.specs["crossover"]["pass"]


def test_a_baseline_off_its_rule_is_built_with_a_warning(tuned):
    """The tuned loop crosses far above 11 rad/s, where the PID rule fails on the paper's servo: the
    product's FMUs and the PID are built all the same, with one warning naming the PID's crossover."""
    from qlqg.artefacts.pid_build import fmu_tuning

    d, build, err = tuned
    pid = fmu_tuning(build / "ControllerPID.fmu")
    assert pid.fallback and (build / "native" / "Controller.fmu").is_file()
    warned = [line for line in err.splitlines() if line.startswith("qlqg build: warning: the PID baseline")]
    assert len(warned) == 1 and f"tuned to {pid.crossover_rad_s:.4g} rad/s" in warned[0] and pid.fallback in warned[0]


def test_an_impossible_spec_is_refused_writing_nothing(tmp_path, capsys):
    """1 ms: exit 1, one line per spec missed with the nearest value and what limits it (here the
    resonance: the fastest designs are at the top of the search); an earlier design.json is left as
    it was."""
    plant = _file(tmp_path, IMPOSSIBLE)
    out = tmp_path / "design.json"
    out.write_text("earlier", encoding="utf-8")
    assert main(["design", "--plant", str(plant), "--tune", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("qlqg design: error: tune: the specs cannot be met (") and "nothing written" in err[0]
    missed = [line.strip() for line in err[1:]]
    assert len(missed) == int(err[0].split("(")[1].split()[0])
    assert missed[0].startswith("settling_time_max_s = 0.001: the nearest design (crossover ")
    assert "gearbox resonance at 427.9 rad/s" in missed[0]
    assert out.read_text(encoding="utf-8") == "earlier"


def test_best_effort_writes_the_nearest_design_marked(tmp_path, capsys, caplog):
    """Torque the motor cannot push friction with: --best-effort writes the nearest design, marked in
    design.json and in the report's words; -v logs each candidate; the nearest has the most margin."""
    from qlqg.report.specs import summary_line

    plant = _file(tmp_path, CONFLICTING)
    out = tmp_path / "design.json"
    with caplog.at_level(logging.INFO, logger="qlqg.studies.tune"):
        assert main(["design", "--plant", str(plant), "--tune", "--best-effort", "--out", str(out), "-v"]) == 0
    printed = capsys.readouterr().out
    t = json.loads(out.read_text(encoding="utf-8"))["tuning"]
    assert not t["met"] and t["best_effort"] and t["misses"]
    assert "NOT met (best effort" in printed and all(m in printed for m in t["misses"])
    logged = [r.getMessage() for r in caplog.records if r.getMessage().startswith("tune: crossover ")]
    assert len(logged) == len(t["candidates"]) and len(t["candidates"]) > 40
    assert any(c["integral"] for c in t["candidates"])          # nothing met without it: integral tried
    judged = [c for c in t["candidates"] if c["margin"] is not None and not c["pruned"]]
    assert t["chosen"]["margin"] >= max(c["margin"] for c in judged) - 1e-3
    data = {"controllers": {"qlqg": {"label": "QLQG/LTR", "meets": False, "rows": {},
                                     "margins": {"u_max_N_m": {"5": -1.0}}}}}
    assert "a best-effort design" in summary_line(data, t)


def test_tune_needs_specs_and_best_effort_needs_tune(tmp_path, capsys):
    plant = _file(tmp_path, "[plant]\nT_c = 0.1\n")
    assert main(["design", "--plant", str(plant), "--tune", "--out", str(tmp_path / "d.json")]) == 1
    assert "needs time-domain specs in [specs]" in capsys.readouterr().err
    assert main(["design", "--plant", str(plant), "--best-effort", "--out", str(tmp_path / "d.json")]) == 1
    assert "--best-effort applies to a tuned design" in capsys.readouterr().err
    assert not (tmp_path / "d.json").exists()
    model = _file(tmp_path, '[model]\nA0 = [[0, 1], [0, -1]]\nB = [[0], [1]]\nC = [[1, 0]]\n\n[specs]\n'
                         'overshoot_max_pct = 5\n', "model.toml")
    assert main(["design", "--plant", str(model), "--tune", "--out", str(tmp_path / "d.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert "tune = true needs the servo's parameters" in err and "\n" not in err
    assert not (tmp_path / "d.json").exists()
    with pytest.raises(design.DesignError, match="tune must be true or false"):
        design.load_plant_file(_file(tmp_path, "[plant]\nT_c = 0.1\n[design]\ntune = 1\n"))
    _, options = design.load_plant_file(_file(tmp_path, "[plant]\nT_c = 0.1\n[design]\ntune = true\n"
                                              "[specs]\novershoot_max_pct = 5\n"))
    assert options.tune and options.step_specs.overshoot_max_pct == 5.0


def test_margins_follow_their_rule():
    """1 - achieved / bound; a step that does not settle, hunts where refused, or diverged: -inf."""
    specs = StepSpecs(overshoot_max_pct=4.0, settling_time_max_s=0.5, hunting=False, amplitudes_deg=[1, 2, 3, 4])
    ok = {"overshoot_pct": 1.0, "settling_time_s": 0.25, "steady_state_error_pct": 0.0, "peak_torque_Nm": 1.0,
          "hunting": False, "status": "ok"}
    rows = {1.0: ok, 2.0: dict(ok, settling_time_s=math.nan), 3.0: dict(ok, hunting=True),
            4.0: dict(ok, overshoot_pct=math.nan, settling_time_s=math.nan, hunting=None, status="diverged")}
    m = spec_margins(specs, rows)
    assert m["overshoot_max_pct"] == {1.0: 0.75, 2.0: 0.75, 3.0: 0.75, 4.0: -math.inf}
    assert m["settling_time_max_s"] == {1.0: 0.5, 2.0: -math.inf, 3.0: 0.5, 4.0: -math.inf}
    assert m["hunting"] == {1.0: 1.0, 2.0: 1.0, 3.0: -math.inf, 4.0: -math.inf}


def test_the_report_judges_the_specs_from_its_own_margins(tuned, tmp_path):
    """Section 9 and step_specs.csv: every verdict is its margin's sign; the top line follows them."""
    import csv

    from qlqg.report.specs import search_figure, spec_lines, summary_line
    from qlqg.studies.spec_study import spec_study, write_spec_csv

    d, build, _ = tuned
    data = spec_study(build, d, stop_time=2.3)
    rows = list(csv.DictReader(open(write_spec_csv(data, tmp_path / "s.csv"), encoding="utf-8")))
    assert len(rows) == len(data["controllers"]) * 3 * 3
    for r in rows:
        assert r["verdict"] == ("meets" if r["margin"] != "" and float(r["margin"]) >= 0 else "misses")
    lines = spec_lines(data, d.tuning, search_figure(d.tuning, tmp_path / "search.png", d.tuning["specs"]), tmp_path)
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| controller")]
    assert len(table) == len(rows)
    for line, r in zip(table, rows):
        assert line.rstrip(" |").endswith("meets" if r["verdict"] == "meets" else "**misses**")
    assert summary_line(data, d.tuning).startswith("**Your specs**: QLQG/LTR meets every one")
    lqg = data["controllers"]["lqg"]
    worse = dict(data, controllers={"qlqg": lqg})
    assert ("misses" in summary_line(worse)) == (not lqg["meets"])
    assert (tmp_path / "search.png").stat().st_size > 10_000

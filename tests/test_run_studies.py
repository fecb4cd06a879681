"""``qlqg run``'s side studies (Psi table, short Monte Carlo, rho trade) and its --out folder.

* The studies run at the design's own rho and operating points, and mark what goes beyond them.
* A failed study does not sink the run: a complete folder, the failure in the report, exit 1.
* ``--skip STUDY`` turns a study off, and the report says so.
* A run replaces its outputs together or not at all; a failed run leaves --out byte for byte.

Real FMUs and FMPy throughout; where a study must fail, the project's own study function
(``design.psi.psi_study``) is replaced inside the test.
"""
from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest

from qlqg.cli import main
from qlqg.report.comparison import COMPARISON_FIGURES


def _hashes(root: Path) -> dict[str, str]:
    """SHA-256 of every file below ``root`` (relative path -> hash)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _no_staging(root: Path) -> None:
    assert not [p for p in root.rglob(".qlqg-*")], sorted(root.rglob(".qlqg-*"))


def _failing_psi_study():
    """``design.psi.psi_study`` that fails as the issue's servo did (at any rho)."""
    from design import DesignError

    def psi_study(plant=None, rhos=(), R=None, options=None):
        raise DesignError("describing-gain iteration at R=1e-07: CARE Eq. (16) (Psi neglected): relative "
                          "residual 5.11e-08 exceeds 1e-09 (injected by the test)")
    return psi_study


@pytest.fixture(scope="module")
def failed_psi_run(tmp_path_factory):
    """One ``qlqg run`` of the paper's design whose Psi table fails, with the rho trade skipped."""
    import design
    import design.psi

    b = tmp_path_factory.mktemp("run-studies")
    design.write_design(design.design(), b / "design.json")     # the paper's design (qlqg run's default)
    out = b / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(design.psi, "psi_study", _failing_psi_study())
        import contextlib
        import io

        so, se = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            rc = main(["run", "--design", str(b / "design.json"), "--out", str(out), "--skip", "rho-trade",
                       "--skip", "compare", "--skip", "sampled"])
    return out, rc, so.getvalue(), se.getvalue()


def test_a_failed_study_leaves_a_complete_run_with_the_failure_in_the_report(failed_psi_run):
    from qlqg.report.figures import EXTRA_FIGURES, FIGURES
    from qlqg.artefacts.pipeline import ARTEFACTS

    out, rc, stdout, stderr = failed_psi_run
    assert rc == 1, stdout + stderr
    # the console names the study and its error
    assert "side study psi failed" in stderr and "injected by the test" in stderr, stderr
    assert "FAILED" in stdout and "1 side study failed" in stdout, stdout
    # everything else is written
    for name in ("design.json", *ARTEFACTS, "report.md", "validation_short/validation.json"):
        assert (out / name).is_file(), name
    assert len(list((out / "experiments").glob("*.csv"))) == 6
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted([*FIGURES.values(), *EXTRA_FIGURES.values()])
    assert not set(COMPARISON_FIGURES.values()) & {p.name for p in (out / "figures").iterdir()}   # --skip compare
    _no_staging(out)
    report = (out / "report.md").read_text()
    head = report.split("## 0.")[0]
    assert "**Study failed: the Psi table (exact QLQR, section 6.1)** (`psi`)" in head
    assert "injected by the test" in head
    sec6 = report.split("## 6. The method, validated")[1]
    assert "**This study failed**: DesignError: describing-gain iteration at R=1e-07" in sec6
    # the other studies: the Monte Carlo ran, the rho trade is named as skipped
    assert "| QLQG/LTR | 1e-01 |" in sec6 and "| LQG/LTR | 1e-07 |" in sec6
    assert ("Skipped: the rho trade (section 6.3) (`--skip rho-trade`); the comparison with integral action and "
            "the PID baseline (section 7) (`--skip compare`)") in head
    assert "Skipped (`qlqg run --skip rho-trade`)." in sec6
    # the short Monte Carlo's validation.json keeps its results and records the failure
    val = json.loads((out / "validation_short" / "validation.json").read_text())
    assert len(val["points"]) == 6 and val["psi"] == []
    assert val["psi_study"]["status"] == "failed" and "injected by the test" in val["psi_study"]["error"]
    assert val["design"] == str(out / "design.json")          # the final path, not the staging one


def test_a_second_run_replaces_the_runs_outputs_and_keeps_the_rest(failed_psi_run, tmp_path, capsys):
    """All studies skipped: the earlier run's validation_short/ goes (it is this run's output, not
    produced this time); another command's files in --out stay; the report says what was skipped."""
    src, *_ = failed_psi_run
    out = tmp_path / "out"
    shutil.copytree(src, out)
    (out / "validation").mkdir()
    (out / "validation" / "validation.json").write_text('{"points": []}\n')     # a user's qlqg validate
    (out / "figures" / "sweep_overshoot.png").write_bytes(b"a sweep's figure")  # a user's qlqg sweep
    (out / "compensator.mat").write_bytes(b"qlqg export")
    (out / "experiments" / "lqg_5deg.csv").write_text("an earlier run's experiment\n")
    keep = {k: v for k, v in _hashes(out).items()
            if k in ("validation/validation.json", "figures/sweep_overshoot.png", "compensator.mat")}
    rc = main(["run", "--design", str(src / "design.json"), "--out", str(out),
               "--skip", "psi", "--skip", "montecarlo", "--skip", "rho-trade", "--skip", "compare"])
    text = capsys.readouterr()
    assert rc == 0, text.out + text.err
    after = _hashes(out)
    assert {k: after[k] for k in keep} == keep
    assert not (out / "validation_short").exists()
    assert (out / "experiments" / "lqg_5deg.csv").read_text().startswith("time,")
    _no_staging(out)
    report = (out / "report.md").read_text()
    assert ("Skipped: the Psi table (exact QLQR, section 6.1) (`--skip psi`); the short Monte Carlo "
            "(section 6.2) (`--skip montecarlo`); the rho trade (section 6.3) (`--skip rho-trade`); the "
            "comparison with integral action and the PID baseline (section 7) (`--skip compare`).") in report
    assert "Study failed" not in report and "This study failed" not in report
    for name in ("psi", "montecarlo", "rho-trade"):
        assert f"Skipped (`qlqg run --skip {name}`)." in report


def test_skip_is_documented_and_checked():
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "qlqg.cli", "run", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0 and "--skip STUDY" in p.stdout and "rho-trade" in p.stdout, p.stdout
    p = subprocess.run([sys.executable, "-m", "qlqg.cli", "run", "--skip", "figures"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "invalid choice: 'figures'" in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "qlqg.cli", "validate", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0 and "--skip STUDY" in p.stdout and "--no-psi" in p.stdout, p.stdout


def test_a_run_failing_at_design_or_build_leaves_the_earlier_folder_byte_for_byte(failed_psi_run, tmp_path,
                                                                                  capsys):
    src, *_ = failed_psi_run
    out = tmp_path / "out"
    shutil.copytree(src, out)
    before = _hashes(out)
    # a plant file whose design fails (the describing-gain iteration cannot converge in 1 step)
    plant = tmp_path / "plant.toml"
    plant.write_text("[plant]\nT_c = 0.2\n\n[design]\nmax_iter = 1\n")
    assert main(["run", "--plant", str(plant), "--out", str(out)]) == 1
    assert "did not converge" in capsys.readouterr().err
    assert _hashes(out) == before
    _no_staging(out)
    # a design that reads but cannot be built: fails after the staging directory was made
    data = json.loads((src / "design.json").read_text())
    data["qlqg_ltr"]["nonlinearity"].update(x=[-1.0, 1.0], f=[0.0, 0.1])   # not an odd table from 0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["run", "--design", str(bad), "--out", str(out)]) == 1
    assert "Controller" in capsys.readouterr().err
    assert _hashes(out) == before
    _no_staging(out)
    # into a new folder: no folder left behind
    assert main(["run", "--design", str(bad), "--out", str(tmp_path / "new")]) == 1
    assert not (tmp_path / "new").exists()


def test_commit_moves_all_or_none(tmp_path, monkeypatch):
    """The last step of a run: if one move fails, the earlier outputs are all back in place."""
    import os

    from qlqg import run as pipeline

    out, staging = tmp_path / "out", tmp_path / "out" / ".qlqg-run-test"
    for root, tag in ((out, "old"), (staging, "new")):
        for name in ("design.json", "report.md", "experiments/lqg_5deg.csv", "figures/fig05_x.png",
                     "validation_short/validation.json"):
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_text(f"{tag} {name}\n")
    (out / "figures" / "sweep_x.png").write_text("a sweep's\n")
    before = _hashes(out)
    real, calls = os.replace, []

    def flaky(a, b):
        calls.append((a, b))
        if Path(b) == out / "report.md" and Path(a).parent == staging:     # the new report, once
            raise OSError(28, "No space left on device")
        return real(a, b)

    monkeypatch.setattr(pipeline.os, "replace", flaky)
    with pytest.raises(OSError, match="No space"):
        pipeline._commit(staging, out)
    monkeypatch.setattr(pipeline.os, "replace", real)
    assert {k: v for k, v in _hashes(out).items() if not k.startswith(".qlqg-run-test")} == \
        {k: v for k, v in before.items() if not k.startswith(".qlqg-run-test")}
    pipeline._commit(staging, out)
    assert (out / "report.md").read_text() == "new report.md\n"
    assert (out / "validation_short" / "validation.json").read_text() == "new validation_short/validation.json\n"
    assert (out / "figures" / "sweep_x.png").read_text() == "a sweep's\n"


@pytest.fixture(scope="module")
def own_design(tmp_path_factory):
    """A design at rho = 0.02 with operating points R = 1e-1 ... 1e-5, and its pythonfmu FMUs."""
    import design
    from qlqg.artefacts.build import build_controllers, build_plant

    out = tmp_path_factory.mktemp("own-design")
    d = design.design(design.servo_plant(), design.DesignOptions(rho=0.02, R=(1e-1, 1e-2, 1e-3, 1e-4, 1e-5)))
    design.write_design(d, out / "design.json")
    build_plant(out, {k: float(v) for k, v in d.plant.parameters.items()})
    build_controllers(out / "design.json", out)
    return d, out


def test_studies_run_at_the_designs_rho_and_operating_points(own_design):
    from qlqg.report.method import method_lines
    from qlqg.studies.method import method_study

    d, out = own_design
    R = [1e-1, 1e-2, 1e-3, 1e-4, 1e-5]
    assert [op.R for op in d.operating_points] == R and d.options.rho == 0.02
    lines = []
    m = method_study(d, out, out, progress=lines.append)
    assert {k: v["status"] for k, v in m["studies"].items()} == {"psi": "done", "montecarlo": "done",
                                                                 "rho-trade": "done"}, m["studies"]
    # the short Monte Carlo: the design's largest, middle and smallest R, none beyond them
    val = json.loads((out / "validation_short" / "validation.json").read_text())
    assert sorted({p["R"] for p in val["points"]}, reverse=True) == [1e-1, 1e-3, 1e-5]
    assert all(p["extrapolated"] == [] for p in val["points"])
    assert val["operating_points_R"] == R
    # the Psi table: the design's rho and R, and 10 rho, rho/10, rho/100 marked as beyond it
    rows = val["psi"]
    assert val["psi_study"]["status"] == "done" and val["psi_study"]["design_rho"] == 0.02
    assert {(r["rho"], r["R"]) for r in rows} == {(q, r) for q in (0.2, 0.02, 0.002, 0.0002) for r in R}
    for r in rows:
        assert r["extrapolated"] == ([] if r["rho"] == 0.02 else ["rho"]), r
    assert m["psi"] == rows
    # the rho trade: the design's rho among its rows, the others marked
    assert [(r["rho"], r["extrapolated"]) for r in m["rho_trade"]] == [(0.2, True), (0.02, False), (0.002, True),
                                                                       (0.0002, True)]
    assert all("error" not in r for r in m["rho_trade"])
    assert m["thresholds"]["lo"] == pytest.approx(2e-5) and m["thresholds"]["hi"] == pytest.approx(0.2)
    # the report's text says so, and names no R the design does not have
    text = "\n".join(method_lines(m, out))
    assert "At the design's rho = 0.02 the largest change" in text
    assert "| 0.02 (the design's) |" in text and "| 0.2 (extrapolated) |" in text
    assert text.count("extrapolated beyond the design's rho") >= 3 * len(R) + 2     # rows and texts
    assert "(the design's largest, middle and smallest operating points)" in text
    assert not re.findall(r"(?<![\d.])1e-0[67]", text)                 # R = 1e-6, 1e-7: not the design's
    assert any("the design's R = 0.1, 0.001, 1e-05" in ln for ln in lines), lines


def test_a_failing_rho_beyond_the_designs_is_left_out_not_a_failed_study(own_design, monkeypatch):
    """The issue's servo: the Psi table's redesign at 10 rho fails; the design's rho stands."""
    import design.psi

    from qlqg.report.method import _psi_lines
    from qlqg.studies.validation import psi_table

    d, _ = own_design
    real = design.psi.psi_study

    def psi_study(plant=None, rhos=(), R=None, options=None):
        if rhos[0] == 0.2:
            raise design.DesignError("no fixed point at R=1e-05 (injected by the test)")
        return real(plant, rhos=rhos, R=R[:2], options=options)     # two R: quick

    monkeypatch.setattr(design.psi, "psi_study", psi_study)
    rows, meta = psi_table(d)
    assert meta["status"] == "done"
    assert meta["failed_rhos"] == [{"rho": 0.2, "error": "DesignError: no fixed point at R=1e-05 (injected by the "
                                                         "test)"}]
    assert sorted({r["rho"] for r in rows}) == [0.0002, 0.002, 0.02]
    text = " ".join(_psi_lines(rows, 0.02, meta))
    assert "At rho = 0.2 (extrapolated beyond the design's rho = 0.02) the table has no rows: DesignError" in text


def test_each_study_fails_on_its_own_and_the_text_names_it(own_design, tmp_path, monkeypatch):
    """The Monte Carlo and the rho trade raising (the project's own study functions replaced):
    both are recorded with their errors, nothing is raised, the Psi table still runs alone."""
    import design.psi

    from qlqg.studies import rho_trade
    from qlqg.studies import validation
    from qlqg.report.method import method_lines
    from qlqg.studies.method import failed_studies, method_study

    d, out = own_design
    real = design.psi.psi_study

    def boom(name):
        def f(*a, **k):
            raise RuntimeError(f"{name} broke (injected by the test)")
        return f

    monkeypatch.setattr(validation, "run_validation", boom("the Monte Carlo"))
    monkeypatch.setattr(rho_trade, "rho_trade", boom("the trade"))
    monkeypatch.setattr(design.psi, "psi_study",
                        lambda plant=None, rhos=(), R=None, options=None: real(plant, rhos=rhos, R=R[:1],
                                                                              options=options))
    m = method_study(d, out, tmp_path)
    assert failed_studies(m) == [("montecarlo", "RuntimeError: the Monte Carlo broke (injected by the test)"),
                                 ("rho-trade", "RuntimeError: the trade broke (injected by the test)")]
    assert m["studies"]["psi"]["status"] == "done" and {r["R"] for r in m["psi"]} == {1e-1}
    text = "\n".join(method_lines(m, tmp_path))
    sec = text.split("### 6.2")[1]
    assert "**This study failed**: RuntimeError: the Monte Carlo broke" in sec.split("### 6.3")[0]
    assert "**This study failed**: RuntimeError: the trade broke" in sec.split("### 6.3")[1]
    assert "**Study failed: the short Monte Carlo (section 6.2)** (`montecarlo`)" in text
    assert not (tmp_path / "validation_short").exists()


def test_the_method_runs_the_native_twins_where_all_are_built(tmp_path):
    from qlqg.studies.method import METHOD_FMUS, method_fmus

    assert method_fmus(tmp_path) == (tmp_path, "pythonfmu")
    (tmp_path / "native").mkdir()
    for name in METHOD_FMUS[:-1]:
        (tmp_path / "native" / name).write_bytes(b"")
    assert method_fmus(tmp_path) == (tmp_path, "pythonfmu")          # one missing: not a native set
    (tmp_path / "native" / METHOD_FMUS[-1]).write_bytes(b"")
    assert method_fmus(tmp_path) == (tmp_path / "native", "native")

"""qlqg design / qlqg bench (qlqg.cli, qlqg.bench.command): files, exit codes, messages."""
import json
import subprocess
import sys

import pytest

import design
from qlqg.bench import command as bench
from qlqg.cli import main


def test_qlqg_design_writes_a_loadable_design(tmp_path, capsys):
    out = tmp_path / "build" / "design.json"
    assert main(["design", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "(G of the operating point R = 0.0001)" in text
    assert "{" not in text                 # no raw Python dict in the summary
    assert "bound 8 ... 12.5" in text      # a band as a band, not a list
    d = design.read_design(out)
    # Loading gives back an equal design; and it is the paper's design.
    assert d == design.design()
    assert [round(float(g), 2) for g in d.G[0][:3]] == [10.0, 0.03, 9.55]


def test_default_output_is_build_design_json(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["design"]) == 0
    assert (tmp_path / "build" / "design.json").is_file()


def test_plant_file_sets_parameters(tmp_path):
    plant = tmp_path / "servo.toml"
    plant.write_text('[plant]\nT_c = 0.2\n\n[design]\nR = [1e-3, 1e-5]\n')
    out = tmp_path / "d.json"
    assert main(["design", "--plant", str(plant), "--out", str(out)]) == 0
    j = json.loads(out.read_text())
    assert j["plant"]["T_c"] == 0.2 and j["model"]["elements"][0]["params"]["T_c"] == 0.2
    assert [op["R"] for op in j["qlqg_ltr"]["operating_points"]] == [1e-3, 1e-5]


def test_bad_plant_exits_1_with_the_message_and_no_traceback(tmp_path):
    plant = tmp_path / "bad.json"
    plant.write_text('{"J_m": -1.0}')
    out = tmp_path / "d.json"
    r = subprocess.run([sys.executable, "-m", "qlqg.cli", "design", "--plant", str(plant),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert "J_m" in r.stderr and "> 0" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["design", "--bogus"])
    assert exc.value.code == 2


def test_bench_writes_named_measurements(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--only", "design.sweep_7", "design.care_cold", "--repeat", "1",
                 "--json", str(path)]) == 0
    table = capsys.readouterr().out
    assert "design.sweep_7" in table
    data = json.loads(path.read_text())
    names = [m["name"] for m in data["measurements"]]
    assert names == ["design.sweep_7", "design.care_cold"]
    m = data["measurements"][0]
    assert m["seconds"] > 0 and m["bar_s"] == 0.2 and m["details"]["operating_points"] == 7


def test_bench_only_given_twice_runs_both(tmp_path, capsys):
    """`--only A --only B` runs A and B (it kept B alone: the second list replaced the first)."""
    path = tmp_path / "bench.json"
    assert main(["bench", "--only", "design.care_cold", "--only", "design.sweep_7", "--repeat", "1",
                 "--json", str(path)]) == 0
    capsys.readouterr()
    names = [m["name"] for m in json.loads(path.read_text())["measurements"]]
    assert names == ["design.sweep_7", "design.care_cold"]                # both, in the table's order


def test_bench_unknown_name_exits_1(capsys):
    assert main(["bench", "--only", "nope"]) == 1
    err = capsys.readouterr().err
    assert "no benchmark matches nope;" in err and "known: design.sweep_7, design.full_7," in err
    assert "['" not in err                                        # no raw Python list
    # a bad name beside a good one is not dropped silently (nothing runs)
    assert main(["bench", "--only", "design.care_cold", "fmu.native_"]) == 1
    out, err = capsys.readouterr()
    assert "no benchmark matches fmu.native_;" in err and "care_cold:" not in out + err


def test_bench_help_lists_the_measurement_names(capsys):
    from qlqg.bench.command import MEASUREMENTS

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    out = " ".join(capsys.readouterr().out.split())               # argparse wraps the help
    assert MEASUREMENTS and all(m.name in out for m in MEASUREMENTS)


def test_bench_registry_rejects_duplicates():
    with pytest.raises(ValueError, match="already registered"):
        bench.register("design.sweep_7")(lambda: None)


def test_bench_prints_each_measurement_as_it_completes_and_marks_a_missed_bar(monkeypatch, capsys):
    import time

    seen = []

    def slow():
        seen.append(capsys.readouterr())      # what was printed before this measurement ran
        time.sleep(0.002)

    monkeypatch.setattr(bench, "MEASUREMENTS", [
        bench.Measurement("t.fast", lambda: None, bar_s=10.0, description="within its bar"),
        bench.Measurement("t.slow", slow, bar_s=1e-6, description="misses its bar", max_repeat=1)])
    assert main(["bench", "--repeat", "2"]) == 0
    out, err = capsys.readouterr()
    # t.fast's line was on stdout before t.slow started; a progress line named it on stderr
    assert seen[0].out.startswith("t.fast: min ") and "bar 10000 ms ok" in seen[0].out
    assert "bench [1/2] t.fast: warm-up" in seen[0].err and "bench [2/2] t.slow: warm-up" in seen[0].err
    assert "MISSED (load average " in out and "t.slow" in out
    assert out.count("MISSED") == 2          # its line and its table row


def test_bench_a_missed_target_of_a_measurement_is_missed(monkeypatch, capsys):
    monkeypatch.setattr(bench, "MEASUREMENTS", [
        bench.Measurement("t.ratio", lambda: {"ratio": 9.0, "meets_target": False}),
        bench.Measurement("t.fine", lambda: {"ratio": 1.0, "meets_target": True})])
    assert main(["bench", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("t.ratio:"))
    assert "MISSED (load average" in line
    assert "MISSED" not in next(ln for ln in out.splitlines() if ln.startswith("t.fine:"))


def test_bench_details_print_no_raw_dict(monkeypatch, capsys):
    """Nested details (the native loop's setup times per FMU kind) print as key.sub=value."""
    monkeypatch.setattr(bench, "MEASUREMENTS", [
        bench.Measurement("t.nested", lambda: {"ratio": 0.4, "setup_s": {"native": 0.02, "pythonfmu": 0.03},
                                               "meets_target": False})])
    assert main(["bench", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "{" not in out and "setup_s.native=0.02" in out and "setup_s.pythonfmu=0.03" in out
    assert "MISSED" in next(ln for ln in out.splitlines() if ln.startswith("t.nested:"))


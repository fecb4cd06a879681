"""The README's plant-file reference lists every option the code accepts; build/README.md names real paths."""
from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

from design import DesignOptions
from design.plant import SERVO_PARAMETERS
from design.ridf import KINDS
from design.specs import SpecBounds
from plant_fmu.model import SERVO_DEFAULTS

ROOT = Path(__file__).resolve().parent.parent


def _section(text, heading):
    start = text.index(heading)
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _table_keys(block):
    """First-column keys (`key`) of the Markdown table rows in a block."""
    return {k for row in re.findall(r"^\| (`[^|]+`) \|", block, re.M) for k in re.findall(r"`([^`]+)`", row)}


def test_readme_lists_every_plant_design_and_model_option():
    ref = _section((ROOT / "README.md").read_text(), "### Plant file reference")
    plant = ref[ref.index("`[plant]`"):ref.index("`[model]`:")]
    model = ref[ref.index("`[model]`:"):ref.index("`[design]`:")]
    options = ref[ref.index("`[design]`:"):ref.index("`[specs]`:")]
    specs = ref[ref.index("`[specs]`:"):ref.index("### Your specs")]
    assert _table_keys(plant) == set(SERVO_PARAMETERS)
    # each servo parameter's default is the Plant FMU's, as printed
    for name, value in SERVO_DEFAULTS.items():
        row = re.search(rf"^\| `{name}` \|(.*)$", plant, re.M).group(1).split("|")
        assert float(row[2]) == value, (name, row)       # columns: meaning, unit, default, ...
    assert _table_keys(model) >= {"A0", "B", "C", "elements"}
    for kind in KINDS:
        assert f'`"{kind}"`' in model, kind
    # spec_bounds is the [specs] table, not a [design] key
    assert _table_keys(options) == {f.name for f in fields(DesignOptions)} - {"spec_bounds", "step_specs"}
    assert _table_keys(specs) == set(SpecBounds.keys())
    # the time-domain keys of [specs] (options.step_specs) in their own section
    from design.step_specs import StepSpecs
    yours = ref[ref.index("### Your specs"):]
    assert _table_keys(yours[:yours.index("\n### ")]) == set(StepSpecs.keys())
    for name, value in SpecBounds().to_dict().items():     # defaults as printed
        row = re.search(rf"^\| `{name}` \|(.*)$", specs, re.M).group(1).split("|")
        assert float(row[2]) == value, (name, row)


def test_build_readme_names_the_folders_the_commands_write():
    text = (ROOT / "build" / "README.md").read_text()
    assert "results/" not in text
    for path in ("experiments/", "figures/", "report.md", "design.json", "compensator.mat", "sweep.csv"):
        assert path in text


def test_build_readme_names_what_qlqg_cosim_writes_by_default(tmp_path_factory, tmp_path, monkeypatch):
    """Each file `qlqg cosim` writes into build/ without --out (a step and a --reference) is named."""
    from cosim_support import built
    from qlqg.cli import main

    b = built(tmp_path_factory)
    (tmp_path / "r.csv").write_text("time,r\n0,0\n0.05,0.01\n")
    monkeypatch.chdir(tmp_path)             # the default build/ is the working directory's
    for extra in (["--step-deg", "2"], ["--reference", "r.csv"]):
        assert main(["cosim", "--ssp", str(b / "ServoLoop.ssp"), "--stop-time", "0.05", "-q", *extra]) == 0
    written = sorted(f.name for f in (tmp_path / "build").iterdir())
    assert written == ["cosim_2deg.csv", "cosim_2deg.meta.json", "cosim_reference.csv",
                       "cosim_reference.meta.json"]
    text = (ROOT / "build" / "README.md").read_text()
    assert "`cosim_<step>deg.csv` and `cosim_<step>deg.meta.json`" in text
    assert "`cosim_reference.csv` and `cosim_reference.meta.json`" in text
    # the README's columns, with the disturbance's column between r and y
    assert main(["cosim", "--ssp", str(b / "ServoLoop.ssp"), "--stop-time", "0.05", "--tau-d", "0.01",
                 "--out", "d.csv", "-q"]) == 0
    header = (tmp_path / "d.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["time", "r", "tau_d", "y", "u"]
    assert "a CSV (`time, r, [tau_d,] y, u, <Component>.<name>...`)" in (ROOT / "README.md").read_text()

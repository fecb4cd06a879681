"""The master's lean set-up (qlqg.cosim.fmu_runtime, read_ssp(unpack=True)), on the real FMUs of a build.

What makes the set-up of a run cheap must not change what runs: FMPy's function table
reused from the first FMU is the one FMPy builds for every FMU; an SSP unpacked straight
into directories runs bitwise as its FMU files do and leaves no temporary files; the
SSD schema compiled once still refuses what it refused.
"""
import glob
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, platform, read_model_description
from fmpy.fmi2 import FMU2Slave

from qlqg.cosim import fmu_runtime
from qlqg.cosim.fmu_runtime import FMU2LeanSlave
from qlqg.cosim.master import CosimError, simulate
from qlqg.cosim.ssp import SSPError, read_ssp, validate_ssd
from cosim_support import built


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _load(cls, fmu, tmp_path, tag):
    md = read_model_description(str(fmu))
    d = extract(str(fmu), unzipdir=str(tmp_path / tag))
    return cls(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
               instanceName=tag)


@pytest.mark.parametrize("kind", ["native", "python"])
def test_lean_slave_has_fmpys_function_table(build_dir, tmp_path, kind):
    fmu = build_dir / ("native" if kind == "native" else "") / "Plant.fmu"
    ref = _load(FMU2Slave, fmu, tmp_path, "ref")
    fmu_runtime._SPECS.clear()
    first = _load(FMU2LeanSlave, fmu, tmp_path, "first")      # builds the table with FMPy's code
    assert FMU2LeanSlave in fmu_runtime._SPECS
    second = _load(FMU2LeanSlave, fmu, tmp_path, "second")    # takes it from the table
    assert len(ref._functions) > 30
    for lean in (first, second):
        assert set(lean._functions) == set(ref._functions)
        for name, f in ref._functions.items():
            g = lean._functions[name]
            assert (g.argnames, g.argtypes, g.restype) == (f.argnames, f.argtypes, f.restype), name
    # the functions are the loaded library's own, and they work through FMPy's methods
    second.instantiate()
    second.setupExperiment(startTime=0.0)
    second.enterInitializationMode()
    second.exitInitializationMode()
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    second.setReal([vr["u"]], [0.5])
    second.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert second.getReal([vr["omega_m"]])[0] != 0.0
    second.terminate()
    second.freeInstance()
    for s in (ref, first):
        s.freeLibrary()


@pytest.mark.parametrize("kind", ["native", "python"])
def test_unpacked_ssp_holds_only_what_runs_here(build_dir, tmp_path, kind):
    ssp = build_dir / ("native" if kind == "native" else "") / "ServoLoop.ssp"
    files = read_ssp(ssp, tmp_path / "files")
    dirs = read_ssp(ssp, tmp_path / "dirs", unpack=True)
    assert dirs.parameters == files.parameters and dirs.connections == files.connections
    for name, d in dirs.components.items():
        assert d.is_dir() and files.components[name].is_file()
        with zipfile.ZipFile(files.components[name]) as zf:
            wanted = {n for n in zf.namelist() if not n.endswith("/") and (
                n == "modelDescription.xml" or n.startswith(("resources/", f"binaries/{platform}/")))}
            assert any(n.startswith(f"binaries/{platform}/") for n in wanted)
            got = {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}
            assert got == wanted                      # no sources, no other platforms' binaries
            for n in wanted:
                assert (d / n).read_bytes() == zf.read(n)


def test_ssp_run_from_directories_equals_run_from_fmu_files(build_dir, tmp_path):
    ssp = build_dir / "native" / "ServoLoop.ssp"
    files = read_ssp(ssp, tmp_path / "files")
    a = simulate(ssp, step_deg=5.0, stop_time=0.5)                       # unpacked directories
    b = simulate(controller=files.components["Controller"], plant=files.components["Plant"],
                 step_deg=5.0, stop_time=0.5,
                 parameters={k: v for k, v in files.parameters.items() if k != "Controller.r"})
    assert a.names == b.names
    for name in a.names:
        np.testing.assert_array_equal(a[name], b[name])


def test_ssp_run_leaves_no_temporary_files(build_dir, tmp_path, monkeypatch):
    # a temp folder of the test's own: other processes (pytest-xdist's other worker) make qlqg-* too
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    pattern = os.path.join(tempfile.gettempdir(), "qlqg-*")
    simulate(build_dir / "native" / "ServoLoop.ssp", step_deg=5.0, stop_time=0.01)
    simulate(build_dir / "ServoLoop.ssp", step_deg=5.0, stop_time=0.01)
    assert tempfile.gettempdir() == str(tmp_path) and glob.glob(pattern) == []
    assert glob.glob(os.path.join(str(tmp_path), "*")) == [], "nothing else either"


def test_ssp_with_a_component_that_is_not_a_zip_is_refused(build_dir, tmp_path):
    bad = tmp_path / "Bad.ssp"
    with zipfile.ZipFile(build_dir / "native" / "ServoLoop.ssp") as src, zipfile.ZipFile(bad, "w") as dst:
        for n in src.namelist():
            dst.writestr(n, b"not a zip" if n == "resources/Plant.fmu" else src.read(n))
    with pytest.raises(SSPError, match=r"component 'Plant'.*not a readable FMU \(a corrupt zip\): BadZipFile: File is not a zip"):
        read_ssp(bad, tmp_path / "x", unpack=True)
    with pytest.raises(CosimError, match=r"component 'Plant'.*not a readable FMU \(a corrupt zip\): BadZipFile: File is not a zip"):
        simulate(bad, stop_time=0.01)


def test_native_binaries_are_stored_and_sources_deflated(build_dir):
    # a host unzips the binary at every load: stored, it costs no inflating
    for name in ("Plant", "Controller", "ControllerLQG"):
        with zipfile.ZipFile(build_dir / "native" / f"{name}.fmu") as zf:
            kinds = {i.filename: i.compress_type for i in zf.infolist()}
        binaries = [n for n in kinds if n.startswith("binaries/")]
        assert len(binaries) == 3
        assert all(kinds[n] == zipfile.ZIP_STORED for n in binaries)
        assert all(kinds[n] == zipfile.ZIP_DEFLATED for n in kinds if n.startswith("sources/"))


def test_cached_schema_still_refuses_a_bad_ssd(build_dir):
    validate_ssd(build_dir / "ServoLoop.ssp")               # compiles and caches the schema
    xml = zipfile.ZipFile(build_dir / "ServoLoop.ssp").read("SystemStructure.ssd")
    bad = xml.replace(b'<ssd:Connections>', b'<ssd:Connections><ssd:Bogus/>', 1)
    assert bad != xml
    with pytest.raises(SSPError, match=r"Failed to validate SystemStructure.ssd:\nERROR \(line \d+, column \d+\)"):
        validate_ssd(bad)
    validate_ssd(xml)                                       # and accepts the good one again


def _copy_ssp(src, dst, fmu=None, ssd=None):
    """``src`` with its plant FMU's bytes and its SSD text passed through the given functions."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for n in zin.namelist():
            data = zin.read(n)
            if n == "resources/Plant.fmu" and fmu:
                data = fmu(data)
            if n == "SystemStructure.ssd" and ssd:
                data = ssd(data)
            zout.writestr(n, data)
    return dst


def _bad_crc(fmu_bytes):
    so = zipfile.ZipFile(io.BytesIO(fmu_bytes)).read(f"binaries/{platform}/Plant.so")
    at = fmu_bytes.find(so[4000:4064]) + 10           # stored: the binary's bytes are in the zip as is
    return fmu_bytes[:at] + bytes([fmu_bytes[at] ^ 0xFF]) + fmu_bytes[at + 1:]


def _only_sources(fmu_bytes):
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(fmu_bytes)) as zin, zipfile.ZipFile(out, "w") as zout:
        for n in zin.namelist():
            if n.startswith("sources/"):
                zout.writestr(n, zin.read(n))
    return out.getvalue()


@pytest.mark.parametrize("case, match", [
    ("bad_crc", r"component 'Plant': 'resources/Plant.fmu' is not a readable FMU \(a corrupt zip\): "
                r"BadZipFile: Bad CRC-32 for file 'binaries/"),
    ("only_sources", r"component 'Plant': 'resources/Plant.fmu' is not an FMU: it has no modelDescription.xml"),
])
def test_corrupt_component_fmu_is_a_clear_error(build_dir, tmp_path, case, match):
    bad = _copy_ssp(build_dir / "native" / "ServoLoop.ssp", tmp_path / "Bad.ssp",
                    fmu={"bad_crc": _bad_crc, "only_sources": _only_sources}[case])
    with pytest.raises(SSPError, match=match):
        read_ssp(bad, tmp_path / "x", unpack=True)
    out = tmp_path / "run.csv"
    with pytest.raises(CosimError, match=match) as err:
        simulate(bad, stop_time=0.01, out=out)
    assert err.value.result is not None and not err.value.result.complete
    meta = json.loads((tmp_path / "run.partial.meta.json").read_text())   # the failure is on record
    assert not meta["complete"] and "resources/Plant.fmu" in meta["error"] and not out.exists()


@pytest.mark.parametrize("unpack", [True, False])
def test_component_name_cannot_write_outside_the_directory(build_dir, tmp_path, unpack):
    escaped = tmp_path / "escaped"
    bad = _copy_ssp(build_dir / "native" / "ServoLoop.ssp", tmp_path / "Bad.ssp",
                    ssd=lambda x: x.replace(b'"Plant"', b'"../escaped"'))
    assert b"../escaped" in zipfile.ZipFile(bad).read("SystemStructure.ssd")
    (tmp_path / "x").mkdir()
    try:
        s = read_ssp(bad, tmp_path / "x", unpack=unpack)
    except SSPError:
        pass                                              # refused is fine; writing outside is not
    else:
        assert all(tmp_path / "x" in Path(p).parents for p in s.components.values())
    assert not escaped.exists() and not (tmp_path / "escaped.fmu").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Bad.ssp", "x"]

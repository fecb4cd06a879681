"""The FMI 3.0 FMUs (fmi3/*.fmu of ``qlqg build``) against their FMI 2.0 native twins, through FMPy's FMU3Slave.

Built once per machine by ``qlqg.artefacts.pipeline.build_all`` (the ``paper_build`` fixture). Checked:
``fmpy.validation`` finds nothing; the interface is the FMI 2.0 twin's (names, units, start
values, descriptions; G, H and z as arrays); the binaries export exactly the FMI 3.0
functions; the numbers equal the FMI 2.0 native FMUs' (random inputs with stick/slip
events, the six step experiments, mixed FMI 3.0 + FMI 2.0 systems through the master);
the bad-input corpus through the FMI 3.0 API (bad parameters, NaN/Inf, calls in the wrong
state, NULL arguments, corrupted, truncated and foreign FMU states, a wrong
instantiationToken) answers fmi3Error with a message, in a child process where a crash
could take pytest with it; bitwise replay after fmi3SetFMUState.
"""
import json
import math
import shutil
import struct
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import read_build_description

from conftest import CALLBACKS
from cosim_support import unpacked_fmus

NAMES = ("Plant", "Controller", "ControllerLQG")
ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = {"Plant": ("theta_L", "omega_L", "twist", "omega_m", "tau_f"),
           "Controller": ("u", "z[1]", "z[2]", "z[3]", "z[4]"),
           "ControllerLQG": ("u", "z[1]", "z[2]", "z[3]", "z[4]")}


@pytest.fixture(scope="module")
def build_dir(paper_build):
    return paper_build


@pytest.fixture(scope="module")
def unzipped(build_dir):
    return unpacked_fmus(build_dir, {(kind, name): f"{kind}/{name}.fmu" for kind in ("fmi3", "native") for name in NAMES})


class Slave3:
    """One FMI 3.0 instance through FMPy's FMU3Slave; scalars by FMI 2.0 name (``z[2]`` is element 2 of z)."""

    def __init__(self, unzipped, name, init=True, **start):
        md, path = unzipped["fmi3", name]
        self.md, self.k, self.messages = md, 0, []
        self.var = {v.name: (v.valueReference, int(v.dimensions[0].start) if v.dimensions else 0)
                    for v in md.modelVariables}
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=path, modelIdentifier=name,
                             instanceName=f"fmi3-{name}-{uuid.uuid4().hex[:8]}")
        self.fmu.instantiate(loggingOn=True, logMessage=self._log)
        if init:
            self.fmu.enterInitializationMode(startTime=0.0)
            self.set(**start)
            self.fmu.exitInitializationMode()

    def _log(self, _env, status, _category, message):
        self.messages.append((status, message.decode()))

    def _array(self, base):
        vr, n = self.var[base]
        return vr, n

    def get(self, *names):
        out = []
        for name in names:
            if name in self.var:
                vr, n = self.var[name]
                out += self.fmu.getFloat64([vr], max(n, 1))
            else:
                base, i = name[:-1].split("[")
                vr, n = self.var[base]
                out.append(self.fmu.getFloat64([vr], n)[int(i) - 1])
        return out

    def set(self, **values):
        for name, value in values.items():
            vr, n = self.var[name]
            self.fmu.setFloat64([vr], list(np.atleast_1d(np.asarray(value, dtype=float))))

    def step(self, h=1e-3, **inputs):
        self.set(**inputs)
        self.fmu.doStep(self.k * h, h)
        self.k += 1

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def free(self):
        self.fmu.freeInstance()


class Slave2:
    """The FMI 2.0 native twin, by name."""

    def __init__(self, unzipped, name):
        md, path = unzipped["native", name]
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=path, modelIdentifier=name,
                             instanceName=f"fmi2-{name}-{uuid.uuid4().hex[:8]}")
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.k = 0

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values):
        self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])

    def step(self, h=1e-3, **inputs):
        self.set(**inputs)
        self.fmu.doStep(self.k * h, h)
        self.k += 1


def _inputs(name, rng, k):
    if name == "Plant":       # bursts and pauses: stick and slip
        return {"u": 0.05 * rng.normal() if k % 400 < 100 else 0.0, "tau_d": 0.02 * rng.normal()}
    return {"r": 0.01 * rng.normal() if k % 300 < 200 else 0.0, "y": 0.01 * rng.normal()}


def _status(fn, *args, **kwargs):
    with pytest.raises(FMICallException) as info:
        fn(*args, **kwargs)
    return info.value.status


# ------------------------------------------------------------------ the artefacts
@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validation_clean_and_build_description(build_dir, name):
    from fmpy.validation import validate_fmu

    fmu = build_dir / "fmi3" / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    (config,) = read_build_description(str(fmu))          # validated against fmi3BuildDescription.xsd
    assert config.modelIdentifier == name
    listed = config.sourceFileSets[0].sourceFiles
    with zipfile.ZipFile(fmu) as zf:
        files = set(zf.namelist())
    assert sorted(listed) == sorted(f[len("sources/"):] for f in files if f.startswith("sources/") and f.endswith(".c"))
    assert "fmi3_slave.c" in listed and "fmi2_slave.c" not in listed
    for plat, suffix in (("x86_64-linux", ".so"), ("x86_64-windows", ".dll"), ("x86_64-darwin", ".dylib")):
        assert f"binaries/{plat}/{name}{suffix}" in files


def _fmi2_table(build_dir, name):
    with zipfile.ZipFile(build_dir / "native" / f"{name}.fmu") as zf:
        return ElementTree.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_interface_is_the_fmi2_twins(build_dir, unzipped, name):
    """Same names (arrays as their elements), causality, variability, start values, units and
    descriptions; arrays whose entries have different units list each entry's in the description."""
    md3, _ = unzipped["fmi3", name]
    root2 = _fmi2_table(build_dir, name)
    with zipfile.ZipFile(build_dir / "fmi3" / f"{name}.fmu") as zf:
        root3 = ElementTree.fromstring(zf.read("modelDescription.xml"))
    assert md3.fmiVersion == "3.0" and md3.guid == root3.get("instantiationToken") != root2.get("guid")
    assert md3.modelVariables[0].name == "time" and md3.modelVariables[0].causality == "independent"
    scalars = []
    for v in md3.modelVariables[1:]:
        n = int(v.dimensions[0].start) if v.dimensions else 0
        starts = v.start.split() if (n and v.start is not None) else [v.start] * max(n, 1)
        for i in range(max(n, 1)):
            scalars.append((f"{v.name}[{i + 1}]" if n else v.name, v, starts[i]))
    svs = list(root2.find("ModelVariables"))
    assert [s[0] for s in scalars] == [sv.get("name") for sv in svs]
    arrays = set()
    for (sname, v, start), sv in zip(scalars, svs):
        typ = sv[0]
        assert v.type == {"Real": "Float64", "Boolean": "Boolean"}[typ.tag]
        assert (v.causality, v.variability) == (sv.get("causality"), sv.get("variability") or "continuous")
        if typ.get("start") is not None:
            assert float(start == "true" if typ.tag == "Boolean" else start) == float(
                typ.get("start") == "true" if typ.tag == "Boolean" else typ.get("start")), sname
        else:
            assert start is None, sname
        if v.dimensions:
            arrays.add(v.name)
            entry = f"{sname}" + (f" [{typ.get('unit')}]" if typ.get("unit") else "") + f": {sv.get('description')}"
            assert entry in v.description and v.unit in (None, typ.get("unit")), (entry, v.description)
        else:
            assert (v.unit, v.description) == (typ.get("unit"), sv.get("description")), sname
    assert arrays == (set() if name == "Plant" else {"z", "G", "H"})
    assert [d.start for v in md3.modelVariables if v.name in ("G", "H") for d in v.dimensions] == \
        ([] if name == "Plant" else [4, 4])
    units = {kind: [(u.get("name"), sorted(u[0].attrib.items())) for u in r.find("UnitDefinitions")]
             for kind, r in (("2", root2), ("3", root3))}
    assert units["2"] == units["3"] and units["3"]
    de2, de3 = root2.find("DefaultExperiment").attrib, root3.find("DefaultExperiment").attrib
    assert de2 == de3
    outputs = [v.valueReference for v in md3.modelVariables if v.causality == "output"]
    assert [u.variable.valueReference for u in md3.outputs] == outputs
    assert all(u.dependencies == [] for u in md3.outputs)                   # no direct feedthrough
    assert [u.variable.valueReference for u in md3.initialUnknowns] == outputs
    cs = md3.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.needsExecutionTool is False
    assert cs.hasEventMode is False


def _elf_exports(data):
    """Names of the defined global FUNC symbols in an ELF64 shared library's .dynsym."""
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    for s in sections:
        if s[1] == 11:                                          # SHT_DYNSYM
            strtab = sections[s[6]]
            out = set()
            for off in range(s[4], s[4] + s[5], 24):
                name, info, _other, shndx = struct.unpack_from("<IBBH", data, off)
                if info >> 4 == 1 and info & 0xF == 2 and shndx != 0:     # GLOBAL FUNC, defined
                    end = data.index(b"\0", strtab[4] + name)
                    out.add(data[strtab[4] + name:end].decode())
            return out
    raise AssertionError("no .dynsym")


def _pe_exports(data):
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    n_sections = struct.unpack_from("<H", data, pe + 6)[0]
    opt = pe + 24
    export_rva = struct.unpack_from("<I", data, opt + 112)[0]
    first = opt + struct.unpack_from("<H", data, pe + 20)[0]
    sections = [struct.unpack_from("<8sIIII", data, first + 40 * i) for i in range(n_sections)]

    def off(rva):
        for _name, vsize, vaddr, rsize, raw in sections:
            if vaddr <= rva < vaddr + max(vsize, rsize):
                return rva - vaddr + raw
        raise AssertionError(f"rva {rva:#x} in no section")

    e = off(export_rva)
    n_names, names_rva = struct.unpack_from("<I", data, e + 24)[0], struct.unpack_from("<I", data, e + 32)[0]
    names = set()
    for i in range(n_names):
        p = off(struct.unpack_from("<I", data, off(names_rva) + 4 * i)[0])
        names.add(data[p:data.index(b"\0", p)].decode())
    return names


def _fmi3_functions():
    text = (ROOT / "qlqg" / "fmi" / "fmi3Functions.h").read_text()
    import re

    return set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", text))


@pytest.mark.parametrize("name", NAMES)
def test_binaries_export_exactly_the_fmi3_functions(build_dir, name):
    """ELF (x86_64-linux) and PE (x86_64-windows) export tables parsed here equal the standard's
    75 functions; the Mach-O (x86_64-darwin) is an x86-64 dylib naming them and no fmi2 function."""
    expected = _fmi3_functions()
    assert len(expected) == 75
    with zipfile.ZipFile(build_dir / "fmi3" / f"{name}.fmu") as zf:
        elf = zf.read(f"binaries/x86_64-linux/{name}.so")
        pe = zf.read(f"binaries/x86_64-windows/{name}.dll")
        macho = zf.read(f"binaries/x86_64-darwin/{name}.dylib")
    assert elf[:4] == b"\x7fELF" and struct.unpack_from("<H", elf, 18)[0] == 0x3E
    assert _elf_exports(elf) == expected
    assert _pe_exports(pe) == expected
    magic, cputype, _sub, filetype = struct.unpack_from("<IiiI", macho, 0)
    assert magic == 0xFEEDFACF and cputype == 0x01000007 and filetype == 6
    assert all(f"_{f}\0".encode() in macho for f in expected) and b"_fmi2" not in macho


# ------------------------------------------------------------------ the same numbers
@pytest.mark.parametrize("name", NAMES)
def test_random_inputs_equal_fmi2(unzipped, name):
    """1200 steps of random inputs (the plant: bursts and pauses, so it sticks and slips; the
    compensators: a gain changed mid-run, G whole in FMI 3.0, G[1] in FMI 2.0). The same C code
    with the same flags: equal within 1e-12 of each signal's peak (in fact bitwise here)."""
    rng = np.random.default_rng(7)
    s3, s2 = Slave3(unzipped, name), Slave2(unzipped, name)
    try:
        rows3, rows2, stuck = [], [], 0
        for k in range(1200):
            inputs = _inputs(name, rng, k)
            if name != "Plant" and k == 600:
                G = s3.get("G")
                s3.set(G=[1.2 * G[0]] + G[1:], H=[0.8 * s3.get("H")[0]] + s3.get("H")[1:])
                s2.set(**{"G[1]": 1.2 * s2.get("G[1]")[0], "H[1]": 0.8 * s2.get("H[1]")[0]})
            s3.step(**inputs)
            s2.step(**inputs)
            rows3.append(s3.get(*OUTPUTS[name]))
            rows2.append(s2.get(*OUTPUTS[name]))
            if name == "Plant":
                st3 = s3.fmu.getBoolean([s3.var["stuck"][0]])[0]
                assert st3 == s2.fmu.getBoolean([s2.vr["stuck"]])[0], f"stuck differs at step {k}"
                stuck += st3
        a, b = np.array(rows2), np.array(rows3)
        peak = np.max(np.abs(a), axis=0)
        assert np.all(peak > 0)
        assert np.all(np.max(np.abs(a - b), axis=0) <= 1e-12 * peak), (np.max(np.abs(a - b), axis=0), peak)
        if name == "Plant":
            assert 50 < stuck < 1150                        # both friction modes occur
    finally:
        s3.free()
        s2.fmu.freeInstance()


@pytest.mark.parametrize("controller", ["lqg", "qlqg"])
@pytest.mark.parametrize("amplitude_deg", [0.5, 5.0, 50.0])
def test_six_step_experiments_fmi3_equal_fmi2(build_dir, controller, amplitude_deg):
    """cosim.simulate of the FMI 3.0 loop against the FMI 2.0 native loop: every column."""
    from qlqg.cosim.master import simulate
    from qlqg.studies.experiments import CONTROLLERS

    fmu = CONTROLLERS[controller][1]
    two = simulate(controller=build_dir / "native" / fmu, plant=build_dir / "native" / "Plant.fmu",
                   step_deg=amplitude_deg)
    three = simulate(controller=build_dir / "fmi3" / fmu, plant=build_dir / "fmi3" / "Plant.fmu",
                     step_deg=amplitude_deg)
    _assert_same(two, three)


def _assert_same(two, three):
    assert two.complete and three.complete
    assert two.names == three.names and len(two.data) == len(three.data) == 2001
    for col in two.names:
        a, b = two[col].astype(float), three[col].astype(float)
        peak = np.max(np.abs(a))
        assert np.max(np.abs(a - b)) <= 1e-12 * peak, (col, np.max(np.abs(a - b)), peak)
    assert np.ptp(two["y"].astype(float)) > 0                    # the loop moved


@pytest.mark.parametrize("kinds", [("fmi3", "native"), ("native", "fmi3")])
def test_mixed_fmi3_and_fmi2_system_equals_all_fmi2(build_dir, kinds):
    """A controller of one FMI version with a plant of the other, through cosim.simulate, with a
    tunable parameter of an array element set (Controller.G[1]), equals the all-FMI 2.0 loop."""
    from qlqg.cosim.master import simulate

    params = {"Controller.G[1]": 9.0, "Plant.T_c": 0.12}
    two = simulate(controller=build_dir / "native" / "Controller.fmu", plant=build_dir / "native" / "Plant.fmu",
                   step_deg=5.0, parameters=params)
    mixed = simulate(controller=build_dir / kinds[0] / "Controller.fmu", plant=build_dir / kinds[1] / "Plant.fmu",
                     step_deg=5.0, parameters=params)
    _assert_same(two, mixed)
    base = simulate(controller=build_dir / "native" / "Controller.fmu", plant=build_dir / "native" / "Plant.fmu",
                    step_deg=5.0)
    assert np.max(np.abs(base["u"].astype(float) - two["u"].astype(float))) > 1e-6   # the parameters acted


def test_pooled_fmi3_instances_reset_and_recover(build_dir):
    """An InstancePool (a sweep worker's) reuses FMI 3.0 instances through fmi3Reset, and replaces one
    whose run failed: each run equals the FMI 2.0 loop's."""
    from qlqg.cosim.instances import InstancePool
    from qlqg.cosim.master import simulate
    from qlqg.cosim.result import CosimError

    fmus = {k: dict(controller=build_dir / k / "Controller.fmu", plant=build_dir / k / "Plant.fmu")
            for k in ("native", "fmi3")}
    with InstancePool() as pool:
        for deg in (5.0, 50.0):
            _assert_same(simulate(**fmus["native"], step_deg=deg), simulate(**fmus["fmi3"], step_deg=deg, pool=pool))
        with pytest.raises(CosimError, match="fmi3ExitInitializationMode"):
            simulate(**fmus["fmi3"], step_deg=5.0, pool=pool, parameters={"Plant.J_L": -1.0})
        _assert_same(simulate(**fmus["native"], step_deg=5.0), simulate(**fmus["fmi3"], step_deg=5.0, pool=pool))


def test_qlqg_cosim_runs_fmi3_fmus(build_dir, tmp_path, capsys):
    """The CLI: qlqg cosim --controller fmi3/Controller.fmu --plant fmi3/Plant.fmu, and a mixed pair."""
    from qlqg.cli import main

    for plant in ("fmi3", "native"):
        out = tmp_path / f"run-{plant}.csv"
        rc = main(["cosim", "--controller", str(build_dir / "fmi3" / "Controller.fmu"),
                   "--plant", str(build_dir / plant / "Plant.fmu"), "--step-deg", "5", "--out", str(out)])
        assert rc == 0, capsys.readouterr()
        header = out.read_text().splitlines()[0].split(",")
        assert "Controller.z[4]" in header and "Plant.theta_L" in header
        assert json.loads(out.with_suffix(".meta.json").read_text())["complete"] is True
    assert (tmp_path / "run-fmi3.csv").read_text() == (tmp_path / "run-native.csv").read_text()


def test_integral_design_fmi3_equals_fmi2(integral_build):
    """An integral design (cosim_support.built_integral, shared with the native integral tests):
    G and H of 5 entries and z of 7 as arrays, validation clean, the 5 deg step equal to FMI 2.0's."""
    from fmpy.validation import validate_fmu

    from qlqg.cosim.master import simulate

    b = integral_build
    for name in ("Controller", "ControllerLQG"):
        fmu = b / "fmi3" / f"{name}.fmu"
        assert validate_fmu(str(fmu)) == []
        dims = {v.name: int(v.dimensions[0].start) for v in read_model_description(str(fmu)).modelVariables
                if v.dimensions}
        assert dims == {"z": 7, "G": 5, "H": 5}
    two = simulate(controller=b / "native" / "Controller.fmu", plant=b / "native" / "Plant.fmu", step_deg=5.0)
    three = simulate(controller=b / "fmi3" / "Controller.fmu", plant=b / "fmi3" / "Plant.fmu", step_deg=5.0)
    _assert_same(two, three)
    assert "Controller.z[7]" in three.names


# ------------------------------------------------------------------ statuses
@pytest.mark.parametrize("name,param,value,match", [
    ("Plant", "J_m", -1.0, "parameter J_m must be > 0, got -1"),
    ("Plant", "T_c", -0.1, "parameter T_c must be >= 0"),
    ("Controller", "K_G", 0.0, "plant parameter K_G must be finite and > 0, got 0"),
    ("ControllerLQG", "B_m", -1.0, "plant parameter B_m must be finite and >= 0"),
])
def test_bad_parameter_fails_exit_initialization(unzipped, name, param, value, match):
    s = Slave3(unzipped, name, init=False)
    try:
        s.fmu.enterInitializationMode(startTime=0.0)
        s.set(**{param: value})
        assert _status(s.fmu.exitInitializationMode) == 3          # fmi3Error
        assert any("fmi3ExitInitializationMode" in m and match in m for m in s.errors()), s.errors()
        assert _status(s.fmu.doStep, 0.0, 1e-3) == 3               # no stepping after that
        assert any("fmi3DoStep must not be called in state Error" in m for m in s.errors())
        s.fmu.reset()                                              # ... until a reset
        s.fmu.enterInitializationMode(startTime=0.0)
        s.fmu.exitInitializationMode()
        s.step()
    finally:
        s.free()


@pytest.mark.parametrize("name", NAMES)
def test_nan_inf_and_bad_calls_refused_state_unchanged(unzipped, name):
    s = Slave3(unzipped, name)
    try:
        rng = np.random.default_rng(3)
        for k in range(50):
            s.step(**_inputs(name, rng, k))
        state = s.fmu.getFMUState()
        before = s.get(*OUTPUTS[name])
        inp = "u" if name == "Plant" else "r"
        bad_cases = [({inp: bad}, f"input {inp} must be finite") for bad in (math.nan, math.inf, -math.inf)]
        if name != "Plant":                                        # one bad entry of a tunable array
            bad_cases.append(({"G": [1.0, math.nan, 1.0, 1.0]}, "parameter G[2] must be finite"))
        for values, match in bad_cases:
            assert _status(s.set, **values) == 3
            assert any(match in m for m in s.errors()), (match, s.errors())
            assert s.get(*OUTPUTS[name]) == before
            s.fmu.setFMUState(state)                               # out of the Error state
        assert s.get(inp)[0] != s.get(inp)[0] + 1 and math.isfinite(s.get(inp)[0])
        for h in (0.0, -1e-3, math.nan):
            assert _status(s.fmu.doStep, s.k * 1e-3, h) == 3
            assert any("step size h must be finite and > 0" in m for m in s.errors())
            assert s.get(*OUTPUTS[name]) == before
            s.fmu.setFMUState(state)
        assert _status(s.fmu.doStep, s.k * 1e-3 + 0.5, 1e-3) == 3   # not the FMU's time
        assert any("is not the FMU's time" in m for m in s.errors())
        s.fmu.setFMUState(state)
        assert _status(s.fmu.enterInitializationMode) == 3          # wrong state
        assert any("fmi3EnterInitializationMode must not be called in state StepMode" in m for m in s.errors())
        vr_out = s.var[OUTPUTS[name][0]][0]
        assert _status(s.fmu.setFloat64, [vr_out], [1.0]) == 3      # an output
        assert any("cannot be set: it is an output" in m for m in s.errors())
        s.fmu.setFMUState(state)
        assert _status(s.fmu.setFloat64, [0], [1.0]) == 3           # the independent variable
        assert any("value reference 0 (time) cannot be set" in m for m in s.errors())
        s.fmu.setFMUState(state)
        assert _status(s.fmu.getFloat64, [999], 1) == 3             # no such variable
        assert any("value reference 999" in m for m in s.errors())
        s.fmu.setFMUState(state)
        assert _status(s.fmu.getInt32, [1], 1) == 3                 # no Int32 variables
        s.fmu.setFMUState(state)
        if name != "Plant":                                         # an array needs all its values
            assert _status(s.fmu.getFloat64, [s.var["G"][0]], 1) == 3
            assert any("nValues is 1, the value references address 4 values" in m for m in s.errors())
            s.fmu.setFMUState(state)
            assert _status(s.fmu.setFloat64, [s.var["J_m"][0]], [2e-5]) == 3
            assert any("J_m cannot be set: it is a fixed parameter" in m for m in s.errors())
            s.fmu.setFMUState(state)
        assert _status(s.fmu.enterEventMode) == 3                   # no event mode
        assert any("hasEventMode=false" in m for m in s.errors())
        assert s.get("time")[0] == pytest.approx(s.k * 1e-3, abs=1e-15)
        s.step(**_inputs(name, rng, 51))                            # still usable
        s.fmu.freeFMUState(state)
    finally:
        s.free()


def test_wrong_instantiation_token_returns_null_with_a_message(unzipped):
    md, path = unzipped["fmi3", "Plant"]
    seen = []
    fmu = FMU3Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=path, modelIdentifier="Plant",
                    instanceName="wrong-token")
    with pytest.raises(Exception, match="Failed to instantiate FMU"):
        fmu.instantiate(logMessage=lambda env, st, cat, m: seen.append((st, m.decode())))
    assert seen and seen[-1][0] == 3 and "instantiationToken {00000000-0000-0000-0000-000000000000} does not " \
        f"match this FMU's {md.guid}" in seen[-1][1], seen
    fmu.freeLibrary()


def test_master_names_the_fmi3_function_and_the_message(build_dir):
    """A bad parameter through cosim.simulate: the CosimError names fmi3ExitInitializationMode and quotes the FMU."""
    from qlqg.cosim.master import simulate
    from qlqg.cosim.result import CosimError

    with pytest.raises(CosimError, match=r"fmi3ExitInitializationMode failed.*fmi3Error.*J_L must be > 0"):
        simulate(controller=build_dir / "fmi3" / "Controller.fmu", plant=build_dir / "fmi3" / "Plant.fmu",
                 step_deg=5.0, parameters={"Plant.J_L": -1.0})


# ------------------------------------------------------------------ FMU state
def _run(s, name, steps, seed):
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(steps):
        s.step(**_inputs(name, rng, k))
        rows.append(s.get(*OUTPUTS[name]))
    return np.array(rows)


@pytest.mark.parametrize("name", NAMES)
def test_replay_after_restore_is_bitwise_identical(unzipped, name):
    s = Slave3(unzipped, name)
    try:
        _run(s, name, 300, 1)
        k0 = s.k
        state = s.fmu.getFMUState()
        blob = s.fmu.serializeFMUState(state)
        first = _run(s, name, 400, 2)
        s.fmu.setFMUState(state)
        s.k = k0
        assert _run(s, name, 400, 2).tobytes() == first.tobytes()
        restored = s.fmu.deserializeFMUState(blob)
        s.fmu.setFMUState(restored)
        s.k = k0
        assert _run(s, name, 400, 2).tobytes() == first.tobytes()
        s.fmu.freeFMUState(state)
        s.fmu.freeFMUState(restored)
    finally:
        s.free()


#: The risky part of the corpus, in a child process: raw ctypes calls with NULL arguments,
#: truncated, bit-flipped and forged FMU states. Prints one JSON object {case: [status, message]}.
_CHILD = r'''
import ctypes as C, json, sys
lib = C.CDLL(sys.argv[1]); token = sys.argv[2].encode(); foreign = bytes.fromhex(sys.argv[3])
msgs = []
LOG = C.CFUNCTYPE(None, C.c_void_p, C.c_int, C.c_char_p, C.c_char_p)
log = LOG(lambda env, st, cat, m: msgs.append(m.decode()))
VP, SZ, B, D = C.c_void_p, C.c_size_t, C.c_bool, C.c_double
f = lambda n, res, *args: (setattr(getattr(lib, n), "restype", res), setattr(getattr(lib, n), "argtypes", list(args)), getattr(lib, n))[2]
inst = f("fmi3InstantiateCoSimulation", VP, C.c_char_p, C.c_char_p, C.c_char_p, B, B, B, B, VP, SZ, VP, LOG, VP)
enter = f("fmi3EnterInitializationMode", C.c_int, VP, B, D, D, B, D)
exit_ = f("fmi3ExitInitializationMode", C.c_int, VP)
step = f("fmi3DoStep", C.c_int, VP, D, D, B, VP, VP, VP, VP)
getf = f("fmi3GetFloat64", C.c_int, VP, VP, SZ, VP, SZ)
get_state = f("fmi3GetFMUState", C.c_int, VP, C.POINTER(VP))
set_state = f("fmi3SetFMUState", C.c_int, VP, VP)
size_of = f("fmi3SerializedFMUStateSize", C.c_int, VP, VP, C.POINTER(SZ))
ser = f("fmi3SerializeFMUState", C.c_int, VP, VP, C.c_char_p, SZ)
deser = f("fmi3DeserializeFMUState", C.c_int, VP, C.c_char_p, SZ, C.POINTER(VP))
free = f("fmi3FreeInstance", None, VP)
out = {}
def case(key, status):
    out[key] = [status, msgs[-1] if msgs else ""]
out["wrong token"] = [inst(b"x", b"{bad}", None, 0, 1, 0, 0, None, 0, None, log, None), msgs[-1]]
out["event mode"] = [inst(b"x", token, None, 0, 1, 1, 0, None, 0, None, log, None), msgs[-1]]
s = inst(b"x", token, None, 0, 1, 0, 0, None, 0, None, log, None)
B1 = C.c_bool(); T = D()
case("doStep in Instantiated", step(s, 0.0, 1e-3, 1, C.byref(B1), C.byref(B1), C.byref(B1), C.byref(T)))
enter(s, 0, 0.0, 0.0, 0, 0.0); exit_(s)
case("doStep NULL out-arguments", step(s, 0.0, 1e-3, 1, None, None, None, None))
case("after it, doStep is refused", step(s, 0.0, 1e-3, 1, C.byref(B1), C.byref(B1), C.byref(B1), C.byref(T)))
vr = (C.c_uint * 1)(1)
case("getFloat64 NULL values", getf(s, vr, 1, None, 1))
case("setFMUState NULL", set_state(s, None))
st = VP()
fs = FS = None
case("deserialize NULL", deser(s, None, 0, C.byref(st)))
# a good state from a fresh run, then the forged ones
free(s)
s = inst(b"x", token, None, 0, 1, 0, 0, None, 0, None, log, None)
enter(s, 0, 0.0, 0.0, 0, 0.0); exit_(s)
for k in range(20):
    step(s, k * 1e-3, 1e-3, 1, C.byref(B1), C.byref(B1), C.byref(B1), C.byref(T))
good = VP(); get_state(s, C.byref(good)); n = SZ(); size_of(s, good, C.byref(n))
buf = C.create_string_buffer(n.value); ser(s, good, buf, n.value); blob = buf.raw
y0 = (D * 1)(); getf(s, vr, 1, y0, 1)
def fnv(b):
    h = 14695981039346656037
    for x in b:
        h = ((h ^ x) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h.to_bytes(8, "little")
def forge(b):                      # a valid checksum over forged content
    return b[:-8] + fnv(b[:-8])
bad = {"truncated to 0": blob[:0], "truncated by 1": blob[:-1], "truncated to half": blob[:len(blob) // 2],
       "one byte more": blob + b"\0", "zeroed": b"\0" * len(blob), "FMI 2.0 native state": foreign,
       "format version 2": forge(blob[:8] + (2).to_bytes(4, "little") + blob[12:]),
       "other identifier": forge(blob[:12] + b"Nope".ljust(64, b"\0") + blob[76:]),
       "other token": forge(blob[:76] + b"{other}".ljust(64, b"\0") + blob[140:]),
       "invalid life-cycle state": forge(blob[:148] + (12345).to_bytes(4, "little") + blob[152:]),
       "NaN time": forge(blob[:152] + b"\0\0\0\0\0\0\xf8\x7f" + blob[160:]),
       "NaN value": forge(blob[:160] + b"\0\0\0\0\0\0\xf8\x7f" + blob[168:])}
for i in range(0, len(blob), max(1, len(blob) // 48)):       # ~48 single-bit flips across the blob
    flipped = bytearray(blob); flipped[i] ^= 0x04; bad[f"bit flip at {i}"] = bytes(flipped)
for key, b in bad.items():
    st = VP()
    case(key, deser(s, b, len(b), C.byref(st)))
    set_state(s, good)                                         # out of the Error state
y1 = (D * 1)(); getf(s, vr, 1, y1, 1)
out["unchanged"] = [0, repr((y0[0], y1[0]))] if y0[0] == y1[0] else [1, repr((y0[0], y1[0]))]
case("a step after all that", step(s, 20e-3, 1e-3, 1, C.byref(B1), C.byref(B1), C.byref(B1), C.byref(T)))
free(s); free(None)
print("RESULT " + json.dumps(out))
'''


def test_corrupt_truncated_forged_states_and_null_arguments_in_a_child(unzipped):
    """Each case answers fmi3Error (3) with its message, a wrong token or event mode NULL with a
    message, and the child process ends normally: the FMU never crashes its host."""
    md, path = unzipped["fmi3", "Plant"]
    n2 = Slave2(unzipped, "Plant")
    try:
        n2.step(u=0.02)
        foreign = bytes(n2.fmu.serializeFMUstate(n2.fmu.getFMUstate()))
    finally:
        n2.fmu.freeInstance()
    lib = Path(path) / "binaries" / "x86_64-linux" / "Plant.so"
    res = subprocess.run([sys.executable, "-c", _CHILD, str(lib), md.guid, foreign.hex()], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    out = json.loads(res.stdout.split("RESULT ", 1)[1])
    assert out["wrong token"][0] is None and "does not match this FMU's" in out["wrong token"][1]
    assert out["event mode"][0] is None and "eventModeUsed must be false" in out["event mode"][1]
    expect = {"doStep in Instantiated": "fmi3DoStep must not be called in state Instantiated",
              "doStep NULL out-arguments": "must not be NULL",
              "after it, doStep is refused": "must not be called in state Error",
              "getFloat64 NULL values": "must not be NULL", "setFMUState NULL": "the FMU state is NULL",
              "deserialize NULL": "the FMU state is NULL",
              "truncated to 0": "0 bytes", "truncated by 1": "bytes", "truncated to half": "bytes",
              "one byte more": "bytes", "zeroed": "not a qlqg-servo native FMI 3.0 FMU state",
              "FMI 2.0 native state": "not a qlqg-servo native FMI 3.0 FMU state", "format version 2": "format version 2",
              "other identifier": "belongs to FMU Nope", "other token": "instantiationToken {other}",
              "invalid life-cycle state": "invalid life-cycle state 12345", "NaN time": "time nan is not finite",
              "NaN value": "is not finite"}
    for key, match in expect.items():
        status, message = out[key]
        assert status == 3 and match in message, (key, out[key])
    flips = [k for k in out if k.startswith("bit flip")]
    assert len(flips) >= 40 and all(out[k][0] == 3 and out[k][1] for k in flips), \
        [(k, out[k]) for k in flips if out[k][0] != 3]
    assert out["unchanged"][0] == 0, out["unchanged"]
    assert out["a step after all that"][0] == 0


# ------------------------------------------------------------------ build, bench
def test_failed_fmi3_build_writes_nothing(build_dir, tmp_path, monkeypatch):
    """A compiler failure (an unknown target) leaves the destination as it was."""
    from qlqg.artefacts import native, native_fmi3

    dest = tmp_path / "fmi3"
    dest.mkdir()
    (dest / "Plant.fmu").write_bytes(b"previous")
    monkeypatch.setitem(native.PLATFORMS_FMI3, "bogus-os", ("x86_64-nosuchos-gnu", ".so"))
    with pytest.raises(native.NativeBuildError, match="compiling the native FMU failed"):
        native_fmi3.build_fmi3([build_dir / "native" / "Plant.fmu"], dest)
    assert sorted(p.name for p in dest.iterdir()) == ["Plant.fmu"]
    assert (dest / "Plant.fmu").read_bytes() == b"previous"


def test_bench_case_measures_both_versions(build_dir):
    """qlqg bench's fmu.fmi3_<Name>_doStep_ratio runs (tiny n): it reports both costs; no timing is asserted."""
    from qlqg.bench.bench_fmi3 import RATIO_BAR, fmi3_dostep_ratio

    details = fmi3_dostep_ratio("Controller", build=build_dir, n=50, repeats=1)
    assert details["fmi3_step_us"] > 0 and details["fmi2_step_us"] > 0 and details["bar"] == RATIO_BAR
    assert details["ratio"] == pytest.approx(details["fmi3_step_us"] / details["fmi2_step_us"], rel=0.05)


# ------------------------------------------------------------------ sources/: a source FMU
@pytest.mark.parametrize("compiler", ["zig", "system"])
def test_sources_build_a_working_binary(unzipped, tmp_path, compiler):
    """The files buildDescription.xml lists, compiled from sources/ alone (-Werror, zig and the system
    cc), make a binary that FMPy runs with the numbers of the shipped one."""
    from qlqg.artefacts.native import compile_binary
    from native_support import ZIG_CC, system_cc

    cc = ZIG_CC if compiler == "zig" else system_cc()
    if cc is None:
        pytest.skip("no system C compiler (cc, gcc, clang) on PATH")
    md, path = unzipped["fmi3", "Controller"]
    work = tmp_path / "fmu"
    shutil.copytree(path, work)
    (config,) = read_build_description(str(work))
    listed = sorted(config.sourceFileSets[0].sourceFiles)
    assert listed == sorted(p.name for p in (work / "sources").glob("*.c"))
    lib = work / "binaries" / "x86_64-linux" / "Controller.so"
    lib.unlink()
    cmd = compile_binary(work / "sources", lib, "x86_64-linux-gnu.2.17" if compiler == "zig" else None, cc=cc)
    res = subprocess.run(cmd + ["-Werror"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    mine = Slave3({("fmi3", "Controller"): (md, str(work))}, "Controller")
    ref = Slave3(unzipped, "Controller")
    try:
        for k in range(300):
            mine.step(r=0.01, y=0.001 * math.sin(k * 0.05))
            ref.step(r=0.01, y=0.001 * math.sin(k * 0.05))
        assert mine.get(*OUTPUTS["Controller"]) == pytest.approx(ref.get(*OUTPUTS["Controller"]), rel=1e-12)
    finally:
        mine.free()
        ref.free()


# ------------------------------------------------------------------ C hosts: no Python, and wine
def _host(src_dir, out, target):
    from native_support import link_host

    return link_host(Path(__file__).parent / "fmi3_host.c", src_dir, out, target)


def _fmpy_reference(unzipped, steps=1000):
    s = Slave3(unzipped, "Plant")
    try:
        for k in range(steps):
            s.step(u=0.2 * math.sin(0.01 * k))
        return s.get("theta_L")[0]
    finally:
        s.free()


@pytest.mark.parametrize("platform", ["x86_64-linux", "x86_64-windows"])
def test_c_host_runs_the_binary(unzipped, tmp_path, platform):
    """tests/fmi3_host.c (zig) runs the Plant binary: the same bits as FMPy on Linux; under wine
    the x86_64-windows DLL within 1e-12 (its libm); the host's refusals (wrong state, h = 0, a
    wrong token) hold."""
    md, path = unzipped["fmi3", "Plant"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if platform == "x86_64-windows":
        wine = shutil.which("wine") or shutil.which("wine64")
        if wine is None:
            pytest.skip("wine is not installed: the x86_64-windows binary is built and export-checked only")
        host = _host(Path(path) / "sources", tmp_path / "host.exe", "x86_64-windows-gnu")
        cmd = [wine, str(host), str(Path(path) / "binaries" / platform / "Plant.dll")]
    else:
        host = _host(Path(path) / "sources", tmp_path / "host", "x86_64-linux-gnu.2.17")
        cmd = [str(host), str(Path(path) / "binaries" / platform / "Plant.so")]
    res = subprocess.run([*cmd, md.guid, str(vr["u"]), str(vr["theta_L"]), "1000"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    got = float(res.stdout.strip().splitlines()[-1])
    expected = _fmpy_reference(unzipped)
    assert got == expected if platform == "x86_64-linux" else got == pytest.approx(expected, rel=1e-12)
    assert "instantiationToken {wrong} does not match" in res.stderr
    assert "fmi3DoStep must not be called in state Instantiated" in res.stderr
    assert "step size h must be finite and > 0" in res.stderr

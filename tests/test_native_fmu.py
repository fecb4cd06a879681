"""The native FMUs (native/*.fmu of ``qlqg build``) as artefacts, through FMPy and through C hosts.

Built once per machine by ``qlqg.artefacts.pipeline.build_all`` (the ``paper_build`` fixture). Checked:
the interface equals the pythonfmu twin's; validators find nothing; the numbers equal the
pythonfmu FMUs' (six step experiments through the FMPy master, random inputs); the FMI
state machine and statuses (bad parameters, NaN, h <= 0, wrong state, corrupt or foreign
FMU states); bitwise replay after fmi2SetFMUstate; the binaries need no Python and run
in a small C host (and, where wine is installed, the win64 binary).
"""
import math
import shutil
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from conftest import CALLBACKS, fmu_messages
from cosim_support import assert_validators_clean, unpacked_fmus
from native_support import ZIG_CC, link_host, system_cc

NAMES = ("Plant", "Controller", "ControllerLQG")
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def build_dir(paper_build):
    return paper_build


@pytest.fixture(scope="module")
def unzipped(build_dir):
    return unpacked_fmus(build_dir, {(kind, name): f"{'native/' if kind == 'native' else ''}{name}.fmu"
                                     for kind in ("native", "python") for name in NAMES})


class Slave:
    """One FMU instance through FMPy's FMU2Slave, by variable name, stepping on t_k = k h."""

    def __init__(self, unzipped, kind, name, init=True, **start):
        md, path = unzipped[kind, name]
        self.md = md
        self.name = f"{kind}-{name}-{uuid.uuid4().hex[:8]}"
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=path, modelIdentifier=name, instanceName=self.name)
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
        self.k = 0
        if init:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.set(**start)
            self.fmu.exitInitializationMode()

    def set(self, **values):
        if values:
            self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h=1e-3, **inputs):
        self.set(**inputs)
        self.fmu.doStep(self.k * h, h)
        self.k += 1

    def errors(self):
        return [m for s, _c, m in fmu_messages(self.name) if s >= 3]

    def free(self):
        self.fmu.freeInstance()


OUTPUTS = {"Plant": ("theta_L", "omega_L", "twist", "omega_m", "tau_f"),
           "Controller": ("u", "z[1]", "z[2]", "z[3]", "z[4]"),
           "ControllerLQG": ("u", "z[1]", "z[2]", "z[3]", "z[4]")}


def _inputs(name, rng, k):
    if name == "Plant":       # bursts and pauses: stick and slip
        return {"u": 0.05 * rng.normal() if k % 400 < 100 else 0.0, "tau_d": 0.02 * rng.normal()}
    return {"r": 0.01 * rng.normal() if k % 300 < 200 else 0.0, "y": 0.01 * rng.normal()}


# ------------------------------------------------------------------ the artefacts
@pytest.mark.parametrize("name", NAMES)
def test_validators_clean(build_dir, name):
    assert_validators_clean(build_dir / "native" / f"{name}.fmu")


def _variables(md):
    return [(v.name, v.valueReference, v.type, v.causality, v.variability, v.unit, v.start, v.description)
            for v in md.modelVariables]


@pytest.mark.parametrize("name", NAMES)
def test_same_interface_as_the_pythonfmu_twin(unzipped, build_dir, name):
    md_n, path = unzipped["native", name]
    md_p, _ = unzipped["python", name]
    assert _variables(md_n) == _variables(md_p)
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md_n.outputs] == \
        [(u.variable.name, [d.name for d in u.dependencies]) for u in md_p.outputs]
    assert all(not u.dependencies for u in md_n.outputs)              # no direct feedthrough
    assert [(u.variable.name, [d.name for d in (u.dependencies or [])]) for u in md_n.initialUnknowns] == \
        [(u.variable.name, [d.name for d in (u.dependencies or [])]) for u in md_p.initialUnknowns]
    de_n, de_p = md_n.defaultExperiment, md_p.defaultExperiment
    assert (de_n.startTime, de_n.stopTime, de_n.stepSize) == (de_p.startTime, de_p.stopTime, de_p.stepSize)
    units = {}
    for kind in ("native", "python"):
        with zipfile.ZipFile(build_dir / ("native" if kind == "native" else "") / f"{name}.fmu") as zf:
            r = ElementTree.fromstring(zf.read("modelDescription.xml"))
        units[kind] = [(u.get("name"), sorted(u[0].attrib.items())) for u in r.find("UnitDefinitions")]
    assert units["native"] == units["python"] and units["native"]
    assert md_n.guid != md_p.guid
    cs = md_n.coSimulation
    assert cs.needsExecutionTool is False and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    tunable = {v.name for v in md_n.modelVariables if v.variability == "tunable"}
    assert tunable == ({f"{g}[{i}]" for g in "GH" for i in range(1, 5)} | {"T_c_model"} if name != "Plant" else set())
    with zipfile.ZipFile(build_dir / "native" / f"{name}.fmu") as zf:
        files = set(zf.namelist())
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    listed = [f.get("name") for f in root.find("CoSimulation/SourceFiles")]
    assert sorted(listed) == sorted(f[len("sources/"):] for f in files if f.startswith("sources/") and f.endswith(".c"))
    assert {"sources/fmi2_slave.c", "sources/flow.c", "sources/fmu_data.h"} <= files
    for plat, suffix in (("linux64", ".so"), ("win64", ".dll"), ("darwin64", ".dylib")):
        assert f"binaries/{plat}/{name}{suffix}" in files
    assert not any(f.startswith("resources/") and f.endswith(".py") for f in files)   # no Python inside


def test_controllers_carry_the_design(build_dir):
    import json

    d = json.loads((build_dir / "design.json").read_text())
    with zipfile.ZipFile(build_dir / "native" / "Controller.fmu") as zf:
        header = zf.read("sources/fmu_data.h").decode()
    nl = d["qlqg_ltr"]["nonlinearity"]
    assert f"#define DESIGN_TABLE_N {len(nl['x'])}" in header
    assert "#define DESIGN_TABLE_X {" + ", ".join(repr(float(x)) for x in nl["x"]) + "}" in header
    with zipfile.ZipFile(build_dir / "native" / "ControllerLQG.fmu") as zf:
        header = zf.read("sources/fmu_data.h").decode()
    assert f"#define DESIGN_LINEAR_GAIN {float(d['lqg_ltr']['linear_gain'])!r}" in header


# ------------------------------------------------------------------ the same numbers
@pytest.mark.parametrize("name", NAMES)
def test_random_inputs_equal_pythonfmu(unzipped, name):
    rng = np.random.default_rng(7)
    n, p = Slave(unzipped, "native", name), Slave(unzipped, "python", name)
    try:
        rows_n, rows_p, stuck = [], [], 0
        for k in range(1200):
            inputs = _inputs(name, rng, k)
            if name != "Plant" and k == 600:          # a tunable gain changed mid-run, in both
                for s in (n, p):
                    s.set(**{"G[1]": 1.2 * s.get("G[1]")[0], "H[1]": 0.8 * s.get("H[1]")[0]})
            n.step(**inputs)
            p.step(**inputs)
            rows_n.append(n.get(*OUTPUTS[name]))
            rows_p.append(p.get(*OUTPUTS[name]))
            if name == "Plant":
                s_n = n.fmu.getBoolean([n.vr["stuck"]])[0]
                assert s_n == p.fmu.getBoolean([p.vr["stuck"]])[0], f"stuck differs at step {k}"
                stuck += s_n
        a, b = np.array(rows_p), np.array(rows_n)
        peak = np.max(np.abs(a), axis=0)
        assert np.all(np.max(np.abs(a - b), axis=0) <= 1e-9 * peak), (np.max(np.abs(a - b), axis=0), peak)
        if name == "Plant":
            assert 50 < stuck < 1150                        # both friction modes occur
    finally:
        n.free()
        p.free()


@pytest.mark.parametrize("controller", ["lqg", "qlqg"])
@pytest.mark.parametrize("amplitude_deg", [0.5, 5.0, 50.0])
def test_six_step_experiments_native_ssp_equals_pythonfmu_ssp(build_dir, controller, amplitude_deg):
    """The FMPy master on native/ServoLoop*.ssp against ServoLoop*.ssp: every column."""
    from qlqg.studies.experiments import CONTROLLERS
    from qlqg.cosim.master import simulate

    ssp = CONTROLLERS[controller][2]
    py = simulate(build_dir / ssp, step_deg=amplitude_deg)
    nat = simulate(build_dir / "native" / ssp, step_deg=amplitude_deg)
    assert py.complete and nat.complete
    assert py.names == nat.names and len(py.data) == len(nat.data) == 2001
    for col in py.names:
        a, b = py[col].astype(float), nat[col].astype(float)
        peak = np.max(np.abs(a))
        assert np.max(np.abs(a - b)) <= 1e-9 * peak, (col, np.max(np.abs(a - b)), peak)


# ------------------------------------------------------------------ statuses
def _status(fn, *args, **kwargs):
    with pytest.raises(FMICallException) as info:
        fn(*args, **kwargs)
    return info.value.status


@pytest.mark.parametrize("name,param,value,match", [
    ("Plant", "J_m", -1.0, "parameter J_m must be > 0, got -1"),
    ("Plant", "T_c", -0.1, "parameter T_c must be >= 0"),
    ("Controller", "K_G", 0.0, "plant parameter K_G must be finite and > 0, got 0"),
    ("ControllerLQG", "B_m", -1.0, "plant parameter B_m must be finite and >= 0"),
])
def test_bad_parameter_fails_exit_initialization(unzipped, name, param, value, match):
    s = Slave(unzipped, "native", name, init=False)
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(**{param: value})
        assert _status(s.fmu.exitInitializationMode) == 3          # fmi2Error
        assert any("fmi2ExitInitializationMode" in m and match in m for m in s.errors()), s.errors()
        assert _status(s.fmu.doStep, 0.0, 1e-3) == 3               # no stepping after that
        s.fmu.reset()                                              # ... until a reset
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        s.step()
    finally:
        s.free()


def test_simulate_fmu_stops_with_a_visible_error(build_dir):
    from fmpy import simulate_fmu

    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        simulate_fmu(str(build_dir / "native" / "Plant.fmu"), start_values={"J_L": -1.0}, stop_time=0.01)


@pytest.mark.parametrize("name", NAMES)
def test_nan_inputs_and_bad_steps_refused_state_unchanged(unzipped, name):
    s = Slave(unzipped, "native", name)
    try:
        rng = np.random.default_rng(3)
        for k in range(50):
            s.step(**_inputs(name, rng, k))
        state = s.fmu.getFMUstate()
        before = s.get(*OUTPUTS[name])
        inp = "u" if name == "Plant" else "r"
        for bad in (math.nan, math.inf, -math.inf):
            assert _status(s.set, **{inp: bad}) == 3
            assert any(f"input {inp} must be finite" in m for m in s.errors()), s.errors()
            assert s.get(*OUTPUTS[name]) == before and s.get(inp)[0] != bad
            s.fmu.setFMUstate(state)                               # out of the Error state
        for h in (0.0, -1e-3, math.nan):
            assert _status(s.fmu.doStep, s.k * 1e-3, h) == 3
            assert any("step size h must be finite and > 0" in m for m in s.errors())
            assert s.get(*OUTPUTS[name]) == before
            s.fmu.setFMUstate(state)
        assert _status(s.fmu.enterInitializationMode) == 3          # wrong state
        assert any("must not be called in state StepComplete" in m for m in s.errors())
        assert _status(s.set, **{OUTPUTS[name][0]: 1.0}) == 3       # an output
        s.fmu.setFMUstate(state)
        s.step(**_inputs(name, rng, 51))                            # still usable
        s.fmu.freeFMUstate(state)
    finally:
        s.free()


def test_fixed_parameter_after_initialization_refused_tunable_accepted(unzipped):
    s = Slave(unzipped, "native", "Controller")
    try:
        assert _status(s.set, J_m=2e-5) == 3
        assert any("J_m cannot be set: it is a fixed parameter" in m for m in s.errors())
        s2 = Slave(unzipped, "native", "Controller")
        s.fmu.reset()
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        for k in range(100):
            s.step(r=0.01, y=0.0)
            s2.step(r=0.01, y=0.0)
        G1 = s.get("G[1]")[0]
        s.set(**{"G[1]": 2.0 * G1})
        assert s.get("u")[0] == pytest.approx(s2.get("u")[0] - G1 * s2.get("z[1]")[0], rel=1e-12)
        s2.free()
    finally:
        s.free()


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
    s = Slave(unzipped, "native", name)
    try:
        _run(s, name, 300, 1)
        k0 = s.k
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        first = _run(s, name, 400, 2)
        s.fmu.setFMUstate(state)
        s.k = k0
        again = _run(s, name, 400, 2)
        assert first.tobytes() == again.tobytes()
        restored = s.fmu.deSerializeFMUstate(blob)
        s.fmu.setFMUstate(restored)
        s.k = k0
        assert _run(s, name, 400, 2).tobytes() == first.tobytes()
        s.fmu.freeFMUstate(state)
        s.fmu.freeFMUstate(restored)
    finally:
        s.free()


def test_corrupt_and_foreign_states_refused(unzipped):
    p = Slave(unzipped, "native", "Plant")
    c = Slave(unzipped, "native", "Controller")
    try:
        _run(p, "Plant", 100, 1)
        before = p.get(*OUTPUTS["Plant"])
        blob = bytes(p.fmu.serializeFMUstate(p.fmu.getFMUstate()))
        foreign = bytes(c.fmu.serializeFMUstate(c.fmu.getFMUstate()))
        flipped = bytearray(blob)
        flipped[len(blob) // 2] ^= 0x10
        wrong_mode = bytearray(blob)
        cases = [(bytes(flipped), "corrupt"), (blob[:-1], "bytes"), (foreign, "bytes"),
                 (b"\0" * len(blob), "not a qlqg-servo native FMU state")]
        for bad, match in cases:
            assert _status(p.fmu.deSerializeFMUstate, bad) == 3
            assert any(match in m for m in p.errors()), (match, p.errors())
            assert p.get(*OUTPUTS["Plant"]) == before
        del wrong_mode
        good = p.fmu.deSerializeFMUstate(blob)
        p.fmu.setFMUstate(good)
        assert p.get(*OUTPUTS["Plant"]) == before
    finally:
        p.free()
        c.free()


# ------------------------------------------------------------------ no Python, C hosts
def _native_binary(build_dir, name, plat, tmp_path):
    suffix = {"linux64": ".so", "win64": ".dll"}[plat]
    with zipfile.ZipFile(build_dir / "native" / f"{name}.fmu") as zf:
        zf.extractall(tmp_path / name)
    return tmp_path / name / "binaries" / plat / f"{name}{suffix}", tmp_path / name / "sources"


def test_linux64_binary_needs_no_python(build_dir, tmp_path):
    readelf = shutil.which("readelf")
    if readelf is None:
        pytest.skip("readelf (binutils) not installed")
    for name in NAMES:
        lib, _ = _native_binary(build_dir, name, "linux64", tmp_path)
        dyn = subprocess.run([readelf, "-d", "--dyn-syms", "-W", str(lib)], capture_output=True, text=True,
                             check=True).stdout
        needed = {line.split("[")[1].split("]")[0] for line in dyn.splitlines() if "(NEEDED)" in line}
        assert needed <= {"libm.so.6", "libc.so.6"}, needed
        assert "python" not in dyn.lower()
        versions = {tuple(int(x) for x in v.split(".")) for v in
                    __import__("re").findall(r"GLIBC_(\d+\.\d+(?:\.\d+)?)", dyn)}
        assert versions and max(versions) <= (2, 17), versions             # an old glibc suffices
        exported = {line.split()[-1] for line in dyn.splitlines() if " FUNC " in line and "GLOBAL" in line
                    and " UND " not in line}
        assert exported and all(f.startswith("fmi2") for f in exported), exported



def _fmpy_reference(unzipped, steps=1000):
    s = Slave(unzipped, "native", "Plant")
    try:
        for k in range(steps):
            s.step(u=0.2 * math.sin(0.01 * k))
        return s.get("theta_L")[0], s.vr
    finally:
        s.free()


@pytest.mark.parametrize("compiler", ["zig", "system"])
def test_c_host_runs_the_linux64_binary(build_dir, unzipped, tmp_path, compiler):
    cc = ZIG_CC if compiler == "zig" else system_cc()
    if cc is None:
        pytest.skip("no system C compiler (cc, gcc, clang) on PATH")
    lib, src = _native_binary(build_dir, "Plant", "linux64", tmp_path)
    host = link_host(HERE / "fmi_host.c", src, tmp_path / "host", "x86_64-linux-gnu.2.17" if compiler == "zig" else None,
                     cc)
    expected, vr = _fmpy_reference(unzipped)
    md = unzipped["native", "Plant"][0]
    res = subprocess.run([str(host), str(lib), md.guid, str(vr["u"]), str(vr["theta_L"]), "1000"],
                         capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert float(res.stdout) == expected                # the same binary, the same bits
    assert "must not be called in state Instantiated" in res.stderr
    assert "step size h must be finite and > 0" in res.stderr


def test_wine_runs_the_win64_binary(build_dir, unzipped, tmp_path):
    wine = shutil.which("wine") or shutil.which("wine64")
    if wine is None:
        pytest.skip("wine is not installed: the win64 binary is built and exported-symbol checked only")
    lib, src = _native_binary(build_dir, "Plant", "win64", tmp_path)
    host = link_host(HERE / "fmi_host.c", src, tmp_path / "host.exe", "x86_64-windows-gnu")
    expected, vr = _fmpy_reference(unzipped)
    md = unzipped["native", "Plant"][0]
    res = subprocess.run([wine, str(host), str(lib), md.guid, str(vr["u"]), str(vr["theta_L"]), "1000"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert float(res.stdout.strip().splitlines()[-1]) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("compiler", ["zig", "system"])
def test_fmu_sources_build_a_working_binary(build_dir, unzipped, tmp_path, compiler):
    """sources/ alone (as listed in SourceFiles) compiles with zig and the system cc into a
    binary that FMPy loads and that computes the same numbers."""
    from qlqg.artefacts.native import compile_binary

    cc = ZIG_CC if compiler == "zig" else system_cc()
    if cc is None:
        pytest.skip("no system C compiler (cc, gcc, clang) on PATH")
    md, path = unzipped["native", "Controller"]
    work = tmp_path / "fmu"
    shutil.copytree(path, work)
    lib = work / "binaries" / "linux64" / "Controller.so"
    lib.unlink()
    cmd = compile_binary(work / "sources", lib, "x86_64-linux-gnu.2.17" if compiler == "zig" else None, cc=cc)
    res = subprocess.run(cmd + ["-Werror"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    mine = Slave({("native", "Controller"): (md, str(work))}, "native", "Controller")
    ref = Slave(unzipped, "native", "Controller")
    try:
        for k in range(300):
            mine.step(r=0.01, y=0.001 * math.sin(k * 0.05))
            ref.step(r=0.01, y=0.001 * math.sin(k * 0.05))
        assert mine.get(*OUTPUTS["Controller"]) == pytest.approx(ref.get(*OUTPUTS["Controller"]), rel=1e-12)
    finally:
        mine.free()
        ref.free()


# The binaries as files (formats, architectures, the universal darwin64 Mach-O, exact
# exports, aarch64 Linux under qemu): tests/test_binaries.py.


_LIBCOSIM = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimManipulator import CosimManipulator
ex = CosimExecution.from_step_size(step_size=1000000)            # 1 ms in ns
i = ex.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="plant"))
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
man = CosimManipulator.create_override()
ex.add_manipulator(man)
man.slave_real_values(i, [int(sys.argv[2])], [0.02])
assert ex.simulate_until(500000000)
print("RESULT", *[repr(v) for v in obs.last_real_values(i, [int(v) for v in sys.argv[3:]])])
"""


def test_libcosim_runs_the_native_plant(unzipped, build_dir, tmp_path):
    """A third-party C++ engine (libcosim, through libcosimpy) runs native/Plant.fmu: no Python
    is involved in the FMU; the numbers equal FMPy's."""
    pytest.importorskip("libcosimpy")
    md, _ = unzipped["native", "Plant"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = ("theta_L", "omega_L", "omega_m")
    script = tmp_path / "run_libcosim.py"
    script.write_text(_LIBCOSIM)
    res = subprocess.run([sys.executable, str(script), str(build_dir / "native" / "Plant.fmu"), str(vr["u"]),
                          *[str(vr[o]) for o in outs]], capture_output=True, text=True, timeout=120)
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT")]
    assert res.returncode == 0 and line, res.stdout[-2000:] + res.stderr[-2000:]
    got = [float(v) for v in line[0].split()[1:]]
    s = Slave(unzipped, "native", "Plant")
    try:
        for _ in range(500):
            s.step(u=0.02)
        expected = s.get(*outs)
    finally:
        s.free()
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert got[1] > 0.5                                   # the load slips: a real run


def test_failed_native_build_writes_nothing(build_dir, tmp_path, monkeypatch):
    """A compiler failure (here: an unknown target) leaves the destination as it was."""
    import json

    from qlqg.artefacts import native

    dest = tmp_path / "native"
    dest.mkdir()
    (dest / "Plant.fmu").write_bytes(b"previous")
    monkeypatch.setitem(native.PLATFORMS, "bogus64", ("x86_64-nosuchos-gnu", ".so"))
    design = json.loads((build_dir / "design.json").read_text())
    with pytest.raises(native.NativeBuildError, match="compiling the native FMU failed"):
        native.build_native([build_dir / "Plant.fmu"], dest, design)
    assert sorted(p.name for p in dest.iterdir()) == ["Plant.fmu"]
    assert (dest / "Plant.fmu").read_bytes() == b"previous"

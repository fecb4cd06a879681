"""The native FMUs under attack: overflowing gains, absurd parameters, memory per instance.

Each case runs the scripted C host ``attack_host.c`` twice: against the FMU's shipped
``sources/`` compiled with gcc's AddressSanitizer and UndefinedBehaviorSanitizer (every
report fatal), and under valgrind against the shipped linux64 binary (an uninitialised
read, an invalid access or a leak fails the run). ``attack_flow.c`` drives ``flow.c``'s
modal form and balancing with finite matrices whose products overflow. The servo
parameter ranges (``plant_fmu.model.SERVO_RANGES``) are checked to be the same in the
Python models and in both C twins.
"""
import math
import os
import shutil
import subprocess
from pathlib import Path
from xml.etree import ElementTree

import pytest

from fmu_cache import unpacked
from native_support import NativeCompensator, NativeError, NativePlant, compile_models

from controller_fmu.model import servo_compensator
from controller_fmu.piecewise import OddPiecewiseLinear
from design.plant import SERVO_BOX
from plant_fmu.model import SERVO_DEFAULTS, SERVO_RANGES, StickSlipServo

HERE = Path(__file__).resolve().parent
GCC = shutil.which("gcc")
VALGRIND = shutil.which("valgrind")
SAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
SAN_ENV = dict(os.environ, ASAN_OPTIONS="abort_on_error=0:exitcode=98", UBSAN_OPTIONS="print_stacktrace=1")
VG = ["--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect"]
STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}

needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not installed: no sanitizer build")
needs_valgrind = pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed")


class Unpacked:
    """One native FMU unpacked: its GUID, value references by name, binary, sources/."""

    def __init__(self, out):
        root = ElementTree.parse(out / "modelDescription.xml").getroot()
        self.name = root.get("modelName")
        self.identifier = root.find("CoSimulation").get("modelIdentifier")
        self.guid = root.get("guid")
        self.vr = {v.get("name"): int(v.get("valueReference")) for v in root.find("ModelVariables")}
        self.binary = out / "binaries" / "linux64" / f"{self.identifier}.so"
        self.sources = out / "sources"


@pytest.fixture(scope="module")
def fmus(paper_build):
    return {n: Unpacked(unpacked(paper_build, f"native/{n}.fmu")) for n in ("Plant", "Controller", "ControllerLQG")}


def _gcc(args):
    res = subprocess.run([GCC, *args], capture_output=True, text=True)
    assert res.returncode == 0, f"gcc {' '.join(map(str, args))}:\n{res.stderr}"


@pytest.fixture(scope="module")
def hosts(fmus, tmp_path_factory):
    """(sanitized host, {name: sanitized library from sources/}, plain host for valgrind)."""
    if GCC is None:
        pytest.skip("gcc is not installed")
    out = tmp_path_factory.mktemp("attack-bin")
    inc = fmus["Plant"].sources
    _gcc([*SAN, "-g", "-O1", f"-I{inc}", str(HERE / "attack_host.c"), "-ldl", "-o", str(out / "host-san")])
    _gcc(["-g", "-O1", f"-I{inc}", str(HERE / "attack_host.c"), "-ldl", "-o", str(out / "host")])
    libs = {}
    for name, f in fmus.items():
        libs[name] = out / f"{name}-san.so"
        _gcc([*SAN, "-std=c99", "-g", "-O0", "-fPIC", "-shared", f"-I{f.sources}",
              *map(str, sorted(f.sources.glob("*.c"))), "-lm", "-o", str(libs[name])])
    return out / "host-san", libs, out / "host"


class Run:
    """The statuses, values and log of one scripted host run."""

    def __init__(self, res, what):
        self.what, self.rc, self.log = what, res.returncode, res.stderr
        self.calls, self.values = [], {}
        for line in res.stdout.splitlines():
            parts = line.split()
            if len(parts) == 2:
                self.calls.append((parts[0], int(parts[1])))
            elif len(parts) == 3:
                self.values[int(parts[1])] = float(parts[2])
        assert self.rc == 0, f"{what}: exit {self.rc} (98: sanitizer, 99: valgrind)\n{self.log[-4000:]}"

    def status(self, call, index=-1):
        return [s for c, s in self.calls if c == call][index]


def _script(f, commands):
    out = []
    for c in commands:
        out += [str(f.vr[c]) if isinstance(c, str) and c in f.vr else str(c)]
    return out


def attack(fmus, hosts, name, commands, valgrind=True):
    """Run the commands (variable names become value references) on the sanitized build
    and, where valgrind is installed, under valgrind on the shipped binary; both runs
    must end cleanly and answer the same statuses. Returns the sanitized run."""
    f = fmus[name]
    host_san, libs, host = hosts
    args = _script(f, commands)
    san = Run(subprocess.run([str(host_san), str(libs[name]), f.guid, *args], capture_output=True, text=True,
                             env=SAN_ENV, timeout=60), f"{name} under ASan+UBSan")
    if valgrind and VALGRIND:
        vg = Run(subprocess.run([VALGRIND, "-q", *VG, str(host), str(f.binary), f.guid, *args],
                                capture_output=True, text=True, timeout=120), f"{name} under valgrind")
        assert vg.calls == san.calls, f"valgrind run {vg.calls} != sanitized run {san.calls}"
    return san


# ------------------------------------------------------------------ finding 1

@needs_gcc
@needs_valgrind
@pytest.mark.parametrize("name", ["ControllerLQG", "Controller"])
def test_a_step_whose_transition_overflows_is_discarded_not_answered_from_garbage(fmus, hosts, name):
    """The issue's sequence: G[4] = 1e300 keeps M finite, but M h overflows for h = 1e5."""
    run = attack(fmus, hosts, name, ["set", "G[4]", 1e300, "setup", 0, "enter", "exit", "set", "y", 0.1,
                                     "step", 0, 1e5, "get", "u", "get", "z[1]"])
    assert STATUS[run.status("step")] == "fmi2Discard", run.log
    assert "transition over this step overflows" in run.log
    f = fmus[name]
    assert run.values[f.vr["u"]] == 0.0 and run.values[f.vr["z[1]"]] == 0.0   # the state did not change


@needs_gcc
@needs_valgrind
@pytest.mark.parametrize("name", ["ControllerLQG", "Controller"])
def test_gains_that_overflow_the_segment_matrix_are_discarded_with_the_reason(fmus, hosts, name):
    """G[1] = 1e308: B G overflows M; decided on the matrix, not on uninitialised rows."""
    run = attack(fmus, hosts, name, ["set", "G[1]", 1e308, "setup", 0, "enter", "exit", "set", "y", 0.1,
                                     "step", 0, 1e-3, "get", "u"])
    assert STATUS[run.status("step")] == "fmi2Discard", run.log
    assert "matrix M - a e_f c_f of segment" in run.log and "overflows with these gains" in run.log
    assert run.values[fmus[name].vr["u"]] == 0.0


@needs_gcc
@needs_valgrind
@pytest.mark.parametrize("name", ["ControllerLQG", "Controller"])
def test_gains_whose_matrix_rows_overflow_the_balancing_end_the_step(fmus, hosts, name):
    """G[4] = 2e303, just below where M overflows: the step ends with a finite answer or a
    discard with the reason (the balancing's endless halving of an overflowing norm is
    shown on flow.c itself, by test_flow_modal_form_and_balancing_...)."""
    run = attack(fmus, hosts, name, ["set", "G[4]", 2e303, "setup", 0, "enter", "exit", "set", "y", 0.1,
                                     "step", 0, 1e-3, "get", "u"])
    status = STATUS[run.status("step")]
    assert status in ("fmi2OK", "fmi2Discard"), run.log
    assert math.isfinite(run.values[fmus[name].vr["u"]])
    assert status == "fmi2OK" or "overflows" in run.log or "a shorter step may succeed" in run.log, run.log


@needs_gcc
def test_flow_modal_form_and_balancing_of_overflowing_matrices_fail_cleanly(fmus, tmp_path):
    """flow_map_init answers -1 (no modal form), writing what it reads; flow_balance ends."""
    src = fmus["Plant"].sources
    exe = tmp_path / "attack_flow"
    _gcc([*SAN, "-std=c99", "-g", "-O1", f"-I{src}", str(HERE / "attack_flow.c"), str(src / "flow.c"), "-lm",
          "-o", str(exe)])
    res = subprocess.run([str(exe)], capture_output=True, text=True, env=SAN_ENV, timeout=30)
    assert res.returncode == 0, res.stdout + res.stderr
    if VALGRIND:
        _gcc(["-std=c99", "-g", "-O2", f"-I{src}", str(HERE / "attack_flow.c"), str(src / "flow.c"), "-lm",
              "-o", str(exe)])
        res = subprocess.run([VALGRIND, "-q", *VG, str(exe)], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stdout + res.stderr


# ------------------------------------------------------------------ finding 2

ABSURD = [("K_G", 1e300), ("B_m", 1e100), ("J_m", 1e-300), ("N_G", 1e-200), ("J_L", 1e-300), ("K_G", 5e-324)]


def _range_text(name):
    lo, hi = SERVO_RANGES[name]
    return f"[{lo:g}, {hi:g}]"


@needs_gcc
@needs_valgrind
@pytest.mark.parametrize("name,value", ABSURD)
def test_absurd_plant_parameters_are_refused_by_their_range(fmus, hosts, name, value):
    run = attack(fmus, hosts, "Plant", ["setup", 0, "enter", "set", name, repr(value), "exit"])
    assert STATUS[run.status("exit")] == "fmi2Error"
    assert f"parameter {name} = " in run.log and f"is outside {_range_text(name)}" in run.log, run.log


@needs_gcc
@needs_valgrind
@pytest.mark.parametrize("name,value", [(n, v) for n, v in ABSURD if n != "T_c"])
def test_absurd_model_parameters_of_the_controller_are_refused_by_their_range(fmus, hosts, name, value):
    run = attack(fmus, hosts, "ControllerLQG", ["setup", 0, "enter", "set", name, repr(value), "exit"],
                 valgrind=name == "J_m")
    assert STATUS[run.status("exit")] == "fmi2Error"
    assert f"is outside {_range_text(name)}" in run.log, run.log


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return compile_models(tmp_path_factory.mktemp("attack-models"))


def _refusal(make):
    try:
        make()
    except (ValueError, NativeError) as exc:
        return str(exc)
    return None


def test_python_and_c_models_refuse_the_same_values_naming_the_range(lib):
    """Just outside each bound: refused by the Python plant and compensator and by both C
    twins, each naming the range; on the bound: no range refusal from any of them."""
    x, f = [0.0, 1e-3, 2e-3], [0.0, 0.05, 0.1]
    G, H = [10.0, 0.03, 8.0, 0.001], [11.0, 0.0, 0.0, 0.0]
    for name, (lo, hi) in SERVO_RANGES.items():
        outside = [v for v in (lo / 2.0, hi * 2.0) if v > 0.0]
        for value, expect in [(v, True) for v in outside] + [(v, False) for v in (lo, hi) if v > 0.0]:
            p = dict(SERVO_DEFAULTS, **{name: value})
            m = {k: v for k, v in p.items() if k != "T_c"}
            makers = {"Python plant": lambda: StickSlipServo(**p), "C plant": lambda: NativePlant(lib, **p)}
            if name != "T_c":
                makers["Python compensator"] = lambda: servo_compensator(m, G, H, OddPiecewiseLinear.from_table(x, f))
                makers["C compensator"] = lambda: NativeCompensator(lib, m, G, H, (x, f))
            for who, make in makers.items():
                msg = _refusal(make)
                refused = msg is not None and f"is outside {_range_text(name)}" in msg
                assert refused == expect, f"{who} with {name} = {value!r}: {msg}"


def test_the_ranges_hold_the_servo_box_and_the_paper_servo_with_wide_margins():
    for name, (lo, hi) in SERVO_RANGES.items():
        blo, bhi = SERVO_BOX[name]
        assert hi >= 100 * bhi and (lo == 0.0 == blo or lo <= blo / 100), name
        assert lo <= SERVO_DEFAULTS[name] <= hi


# ------------------------------------------------------------------ finding 8

#: Bytes per instance measured before this fix (resident set growth over 1000 instances,
#: shipped binaries): Controller and ControllerLQG 697,889 bytes (two 344,752-byte models).
BEFORE = 697_889


@needs_gcc
@pytest.mark.parametrize("name", ["Controller", "ControllerLQG", "Plant"])
def test_memory_per_instance_is_sized_to_the_design(fmus, hosts, lib, name):
    """RSS growth over 1000 initialised instances of the shipped binary: the two model
    objects of an instance (the layer's model and its spare) plus its value tables.
    Expected from ctrl_model_size of the design (3 table points; the linear LQG/LTR model:
    no sample grid) and plant_model_size, with 8 kB per instance for the rest."""
    import ctypes

    size = ctypes.CDLL(str(lib))
    size.ctrl_model_size.restype = size.plant_model_size.restype = ctypes.c_size_t
    size.ctrl_model_size.argtypes = [ctypes.c_int, ctypes.c_int]
    model = {"Controller": size.ctrl_model_size(3, 0), "ControllerLQG": size.ctrl_model_size(0, 0),
             "Plant": size.plant_model_size()}[name]
    n = 1000
    run = Run(subprocess.run([str(hosts[2]), str(fmus[name].binary), fmus[name].guid, "rss", str(n)],
                             capture_output=True, text=True, timeout=120), f"{name} rss")
    per = run.values[n] / n
    print(f"{name}: {per:.0f} bytes per instance (model object {model} bytes; before {BEFORE})")
    assert run.status("rss") == 0
    assert per <= 2 * model + 8192, f"{name}: {per:.0f} bytes per instance"
    assert per < BEFORE / 5 and math.isfinite(per)


@pytest.mark.parametrize("name", ["Plant", "ControllerLQG"])
def test_the_pythonfmu_slaves_refuse_the_absurd_values_as_the_native_ones(paper_build, name):
    """The pythonfmu twins (their models hold the ranges) refuse J_m = 1e-300 when they
    initialise, naming the same range as the native FMUs."""
    import uuid

    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from conftest import CALLBACKS, fmu_messages

    fmu = paper_build / f"{name}.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inst = f"attack-{name}-{uuid.uuid4().hex[:8]}"
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(unpacked(paper_build, f"{name}.fmu")),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst)
    s.instantiate(callbacks=CALLBACKS, loggingOn=True)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["J_m"]], [1e-300])
    try:          # (the status of a failed initialization is the pythonfmu layer's matter)
        s.exitInitializationMode()
    except FMICallException:
        pass
    text = " ".join(m for _s, _c, m in fmu_messages(inst))
    assert f"J_m = 1e-300 is outside {_range_text('J_m')} kg.m2" in text, text
    s.freeInstance()

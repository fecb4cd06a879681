"""The FMI 2.0 layer of the native FMUs against the standard's state table, attacked by a C host.

``tests/fsm_host.c`` is an adversarial C host, built two ways: with gcc
``-fsanitize=address,undefined -fno-sanitize-recover=all`` together with an FMU's shipped
``sources/`` (the layer and the model instrumented), and as a loader of the shipped linux64
binary, run under valgrind. Per FMU (Controller, ControllerLQG, Plant, ControllerSampled):

- the cases stop_time (a step past a defined stopTime is fmi2Error), tolerance (the
  communication point's tolerance is 16 ulps of t or 1e-9 h: no 0.5 s skipped at
  t = 1e9), state_table (fmi2Get*Status refused in the Error state, fmi2GetFMUstate allowed
  there), long_step (h > 1e5 s answers fmi2Discard) and foreign (a smaller foreign FMU state is
  refused by fmi2SetFMUstate and fmi2GetFMUstate, never read or written past its end);
- a seeded random walk over the whole FMI 2.0 API, each sequence in a forked child with an
  alarm, every status checked against the expected-status model of ``tests/fsm_walk.h`` (the
  FMI 2.0 table of section 4.2.4), no crash, hang or leak, every allowed (function, state) pair
  of the table exercised.

The same cases run on the FMI 3.0 FMUs (``tests/fsm3_host.c``, FMI 3.0's rules: a state saved
in the Error state, FMI 3.0's Terminated after an fmi3Error, may be taken but not restored).
"""
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from conftest import CALLBACKS
from cosim_support import SAMPLE_TIME, built

HERE = Path(__file__).resolve().parent
#: FMU -> its path in the shared build.
FMUS = {"Controller": "native/Controller.fmu", "ControllerLQG": "native/ControllerLQG.fmu",
        "Plant": "native/Plant.fmu", "ControllerSampled": "sampled/ControllerSampled.fmu"}
CASES = ("stop_time", "tolerance", "state_table", "long_step", "foreign")
#: The FMI 3.0 FMUs of the build (fmi3/).
FMUS3 = ("Controller", "ControllerLQG", "Plant")
#: Random sequences per FMU under the sanitizers, and under valgrind (each child's leak check
#: at exit costs valgrind ~0.1 s).
WALKS = {"Controller": 1500, "ControllerLQG": 800, "Plant": 1000, "ControllerSampled": 800}
WALKS_VALGRIND = 12
#: The FMI 2.0 table (section 4.2.4), the states these FMUs reach; fsm_walk.h holds the same
#: table as C, and the test checks the walk exercised all of it.
ANY = {"instantiated", "initializationMode", "stepComplete", "stepFailed", "terminated", "error"}
AFTER_INIT = ANY - {"instantiated"}
TABLE = {
    "fmi2SetDebugLogging": ANY, "fmi2Reset": ANY, "fmi2SetupExperiment": {"instantiated"},
    "fmi2EnterInitializationMode": {"instantiated"}, "fmi2ExitInitializationMode": {"initializationMode"},
    "fmi2Terminate": {"stepComplete", "stepFailed"},
    **{f"fmi2Get{t}": AFTER_INIT for t in ("Real", "Integer", "Boolean", "String")},
    **{f"fmi2Set{t}": {"instantiated", "initializationMode", "stepComplete"}
       for t in ("Real", "Integer", "Boolean", "String")},
    **{f: ANY for f in ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize",
                        "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate")},
    "fmi2DoStep": {"stepComplete"},
    **{f"fmi2Get{t}Status": {"stepComplete", "stepFailed", "terminated"}
       for t in ("", "Real", "Integer", "Boolean", "String")},
}
GCC = shutil.which("gcc")
VALGRIND = shutil.which("valgrind")
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _variables(md):
    """The VARS argument of fsm_host: each variable by value reference as TCV=START."""
    out = []
    for i, v in enumerate(sorted(md.modelVariables, key=lambda v: v.valueReference)):
        assert v.valueReference == i, "the layer indexes its variables by value reference"
        t = {"Real": "R", "Boolean": "B"}[v.type]
        start = v.start if v.start is not None else 0
        start = (1 if str(start).lower() in ("true", "1") else 0) if t == "B" else float(start)
        out.append(f"{t}{v.causality[0]}{v.variability[0]}={start!r}")
    return ",".join(out)


class Fmu:
    """One FMU of the build, unzipped, with its hosts (built on first use)."""

    def __init__(self, name, fmu_path, tmp):
        self.name, self.dir = name, tmp / name
        with zipfile.ZipFile(fmu_path) as z:
            z.extractall(self.dir)
        self.md = read_model_description(str(fmu_path))
        self.args = [self.md.guid, _variables(self.md), repr(SAMPLE_TIME)]
        self.library = self.dir / "binaries" / "linux64" / f"{name}.so"
        self._hosts = {}

    def compile_command(self, kind):
        """The gcc command of the ASan+UBSan host linked with sources/ ("asan", -O0: it compiles
        in a third of -O1's time), or of the host loading the shipped binary ("dl")."""
        src = self.dir / "sources"
        out = self._hosts[kind] = self.dir / f"fsm_host_{kind}"
        common = ["-std=c99", "-g", "-O0", f"-I{HERE}", f"-I{src}"]
        if kind == "asan":
            return [GCC, *common, *SANITIZE, "-DFSM_LINKED", *map(str, sorted(src.glob("*.c"))),
                    str(HERE / "fsm_host.c"), "-o", str(out), "-lm"]
        return [GCC, *common, "-Wall", "-Wextra", str(HERE / "fsm_host.c"), "-o", str(out), "-ldl", "-lm"]

    def host(self, kind):
        if GCC is None:
            pytest.skip("gcc is not installed: the C test hosts cannot be built")
        return self._hosts[kind]

    def run(self, kind, *args, valgrind=False, timeout=120, leaks=True):
        cmd = [str(self.host(kind))] + ([str(self.library)] if kind == "dl" else []) + self.args + list(args)
        if valgrind:
            cmd = [VALGRIND, "-q", "--error-exitcode=99", "--leak-check=full", "--show-leak-kinds=definite,indirect",
                   "--errors-for-leak-kinds=definite,indirect", "--track-origins=yes", *cmd]
        # the walk checks leaks itself (allocated bytes after fmi2FreeInstance, in every child):
        # LeakSanitizer's own check at each child's exit would cost more than the sequence
        env = {"ASAN_OPTIONS": f"detect_leaks={int(leaks)}:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1",
               "PATH": "/usr/bin:/bin"}
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def fmus(build_dir, tmp_path_factory):
    """The FMUs, unzipped, their hosts compiled (two compilers at a time: CI has two cores)."""
    tmp = tmp_path_factory.mktemp("fsm")
    out = {name: Fmu(name, build_dir / path, tmp) for name, path in FMUS.items()}
    if GCC is not None:
        _compile_all(f.compile_command(kind) for f in out.values() for kind in ("asan", "dl"))
    return out


def _serialized_state(fmu):
    """The serialized FMU state of an initialized instance of ``fmu`` (through FMPy)."""
    s = FMU2Slave(guid=fmu.md.guid, unzipDirectory=str(fmu.dir), modelIdentifier=fmu.name, instanceName="foreign")
    s.instantiate(callbacks=CALLBACKS)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        state = s.getFMUstate()
        blob = bytes(s.serializeFMUstate(state))
        s.freeFMUstate(state)
        return blob
    finally:
        s.freeInstance()


@pytest.fixture(scope="module")
def foreign_blobs(fmus, tmp_path_factory):
    """FMU -> a file holding another FMU's serialized state (the Plant's: smaller than a
    controller's; the Plant gets the sampled controller's)."""
    tmp = tmp_path_factory.mktemp("foreign")
    out = {}
    for name in FMUS:
        other = "ControllerSampled" if name == "Plant" else "Plant"
        path = tmp / f"{other}.state"
        if not path.exists():
            path.write_bytes(_serialized_state(fmus[other]))
        out[name] = path
    return out


def test_foreign_states_are_smaller_than_the_controllers(fmus, foreign_blobs):
    """The foreign case needs a foreign state smaller than the FMU's own: the Plant's is, for a controller."""
    for name in ("Controller", "ControllerLQG"):
        own = len(_serialized_state(fmus[name]))
        assert foreign_blobs[name].stat().st_size < own, name


def _report(res):
    return f"exit {res.returncode}\nstdout:\n{res.stdout[-4000:]}\nstderr:\n{res.stderr[-6000:]}"


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", list(FMUS))
def test_case_under_sanitizers(fmus, foreign_blobs, name, case):
    """Each case in the ASan+UBSan host built with the FMU's shipped sources/."""
    args = ["case", case] + ([str(foreign_blobs[name])] if case == "foreign" else [])
    res = fmus[name].run("asan", *args)
    assert res.returncode == 0 and f"case {case}: ok" in res.stdout, _report(res)
    assert "runtime error" not in res.stderr and "AddressSanitizer" not in res.stderr, _report(res)


@pytest.mark.parametrize("name", list(FMUS))
def test_cases_under_valgrind(fmus, foreign_blobs, name):
    """All the cases on the shipped linux64 binary under valgrind: no invalid access, no leak."""
    if VALGRIND is None:
        pytest.skip("valgrind is not installed")
    res = fmus[name].run("dl", "case", "all", str(foreign_blobs[name]), valgrind=True, timeout=300)
    assert res.returncode == 0, _report(res)
    assert all(f"case {c}: ok" in res.stdout for c in CASES), _report(res)


class Fmu3:
    """One FMI 3.0 FMU of the build, unzipped, with its two fsm3_host builds."""

    def __init__(self, name, fmu_path, tmp):
        self.name, self.dir = name, tmp / f"fmi3-{name}"
        with zipfile.ZipFile(fmu_path) as z:
            z.extractall(self.dir)
        xml = (self.dir / "modelDescription.xml").read_text(encoding="utf-8")
        self.token = re.search(r'instantiationToken="([^"]+)"', xml).group(1)
        self.library = self.dir / "binaries" / "x86_64-linux" / f"{name}.so"

    def compile_commands(self):
        src = self.dir / "sources"
        common = [GCC, "-std=c99", "-g", "-O0", f"-I{src}"]
        return [[*common, *SANITIZE, "-DFSM_LINKED", *map(str, sorted(src.glob("*.c"))), str(HERE / "fsm3_host.c"),
                 "-o", str(self.dir / "fsm3_host_asan"), "-lm"],
                [*common, "-Wall", "-Wextra", str(HERE / "fsm3_host.c"), "-o", str(self.dir / "fsm3_host_dl"),
                 "-ldl", "-lm"]]

    def run(self, case, valgrind=False):
        if valgrind:
            cmd = [VALGRIND, "-q", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect",
                   str(self.dir / "fsm3_host_dl"), str(self.library)]
        else:
            cmd = [str(self.dir / "fsm3_host_asan")]
        env = {"ASAN_OPTIONS": "detect_leaks=1", "UBSAN_OPTIONS": "print_stacktrace=1", "PATH": "/usr/bin:/bin"}
        return subprocess.run(cmd + [self.token, repr(SAMPLE_TIME), case], capture_output=True, text=True,
                              timeout=300, env=env)


def _compile_all(commands):
    """Run compiler commands, two at a time (CI has two cores); fail naming the first failure."""
    queue, running = list(commands), []
    while queue or running:
        while queue and len(running) < 2:
            cmd = queue.pop(0)
            running.append((cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        cmd, proc = running.pop(0)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"{' '.join(cmd)}\n{err}"


@pytest.fixture(scope="module")
def fmus3(build_dir, tmp_path_factory):
    if GCC is None:
        pytest.skip("gcc is not installed: the C test hosts cannot be built")
    tmp = tmp_path_factory.mktemp("fsm3")
    out = {name: Fmu3(name, build_dir / "fmi3" / f"{name}.fmu", tmp) for name in FMUS3}
    _compile_all(cmd for f in out.values() for cmd in f.compile_commands())
    return out


@pytest.mark.parametrize("name", FMUS3)
def test_fmi3_cases_under_sanitizers(fmus3, name):
    """The five cases on the FMI 3.0 layer, in the ASan+UBSan host built with the FMU's sources/."""
    res = fmus3[name].run("all")
    assert res.returncode == 0 and all(f"case {c}: ok" in res.stdout for c in CASES), _report(res)
    assert "runtime error" not in res.stderr, _report(res)


@pytest.mark.parametrize("name", FMUS3)
def test_fmi3_cases_under_valgrind(fmus3, name):
    """The five cases on the shipped x86_64-linux FMI 3.0 binary under valgrind."""
    if VALGRIND is None:
        pytest.skip("valgrind is not installed")
    res = fmus3[name].run("all", valgrind=True)
    assert res.returncode == 0 and all(f"case {c}: ok" in res.stdout for c in CASES), _report(res)


def _walk_pairs(stdout):
    return {tuple(line.split()[1:3]) for line in stdout.splitlines() if line.startswith("pair ")}


@pytest.mark.parametrize("name", list(FMUS))
def test_random_walk_under_sanitizers(fmus, name):
    """Seeded random FMI 2.0 call sequences in forked children: every status as the table says,
    no crash, hang, sanitizer report or leak, and the whole table exercised."""
    n = WALKS[name]
    res = fmus[name].run("asan", "walk", "22", str(n), timeout=600, leaks=False)
    summary = re.search(r"walk: (\d+) sequences, 0 wrong statuses, 0 crashes, 0 hangs, 0 leaks", res.stdout)
    assert res.returncode == 0 and summary and int(summary.group(1)) == n, _report(res)
    pairs = _walk_pairs(res.stdout)
    missing = {(f, s) for f, states in TABLE.items() for s in states} - pairs
    assert not missing, sorted(missing)
    refused = {(f, s) for f, s in pairs if f in TABLE and s not in TABLE[f]}
    assert len(refused) >= 30, refused          # calls the table rules out were made, and refused


@pytest.mark.parametrize("name", ["Controller"])
def test_random_walk_under_valgrind(fmus, name):
    """The walk on the shipped linux64 binary under valgrind (each child's leak check at exit)."""
    if VALGRIND is None:
        pytest.skip("valgrind is not installed")
    res = fmus[name].run("dl", "walk", "7", str(WALKS_VALGRIND), valgrind=True, timeout=600)
    assert res.returncode == 0, _report(res)
    assert f"walk: {WALKS_VALGRIND} sequences, 0 wrong statuses, 0 crashes, 0 hangs, 0 leaks" in res.stdout, \
        _report(res)

"""The drive's firmware as an FMU: ``qlqg build --sample-time TS`` (qlqg.artefacts.sampled).

The shared build (cosim_support.built) has ``sampled/`` at TS = 1 ms. Checked: the validators;
the FMU's steps against the exported C loaded by ctypes, bit for bit (the same sources, flags
and compiler), for steps of one and of several samples; the closed loop that ``cosim.simulate``
runs against the C's own loop with the native Plant.fmu; a step that is not a whole multiple of
TS and another sample time refused with their reasons; the torque limit's variant; the build's
refusals and the removal of an earlier build's sampled FMUs.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from qlqg.artefacts.sampled import SAMPLED, build_sampled_fmu
from c_export_support import c_loop, load_c
from cosim_support import SAMPLE_TIME, assert_validators_clean, built, design_dict


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _path(build_dir, kind):
    return build_dir / "sampled" / f"{SAMPLED[kind][0]}.fmu"


class _Slave:
    """An instance of a sampled FMU through FMPy, in initialization mode (``init()`` leaves it)."""

    def __init__(self, fmu, start=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.n = sum(1 for name in self.vr if name.startswith("z["))
        self.dir = extract(str(fmu))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="firmware")
        self.fmu.instantiate(loggingOn=True)      # FMPy's logger prints the FMU's messages
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (start or {}).items():
            self.fmu.setReal([self.vr[name]], [value])

    def init(self):
        self.fmu.exitInitializationMode()
        return self

    def get(self):
        vals = self.fmu.getReal([self.vr["u"]] + [self.vr[f"z[{i + 1}]"] for i in range(self.n)])
        return vals[0], vals[1:]

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def test_validators_clean(build_dir):
    """Both checkers on one (the other's description is the same code's with its own numbers)."""
    from fmpy.validation import validate_fmu

    assert_validators_clean(_path(build_dir, "qlqg"))
    assert validate_fmu(str(_path(build_dir, "lqg"))) == []


@pytest.mark.parametrize("kind", list(SAMPLED))
def test_the_fmu_runs_the_exported_c_bit_for_bit(build_dir, tmp_path_factory, kind):
    """Random r and y with stick and slip of the friction model, steps of 1, 3 and 7 samples:
    u and z after each step are the C's after as many calls of qlqg_step with the inputs held."""
    lib, State, n = load_c(design_dict(build_dir), kind, SAMPLE_TIME, "double", tmp_path_factory)
    st = State()
    lib.qlqg_init(ctypes.byref(st))
    rng = np.random.default_rng(20)
    s = _Slave(_path(build_dir, kind)).init()
    try:
        assert s.n == n
        t = 0.0
        for j in range(300):
            r = math.radians((0.5, 5.0, -50.0)[(j // 60) % 3])
            y = r * (1.0 - math.exp(-(j % 60) / 15.0)) + 1e-4 * rng.normal()
            k = (1, 3, 7)[j % 3]
            s.fmu.setReal([s.vr["r"], s.vr["y"]], [r, y])
            s.fmu.doStep(t, k * SAMPLE_TIME)
            t += k * SAMPLE_TIME
            for _ in range(k):
                u_c = lib.qlqg_step(ctypes.byref(st), r, y)
            u, z = s.get()
            assert u == u_c and z == list(st.z), (kind, j)
        assert max(abs(x) for x in st.z) > 0.0
    finally:
        s.close()


@pytest.mark.parametrize("kind", list(SAMPLED))
def test_cosim_with_the_firmware_fmu_is_the_drives_loop(build_dir, tmp_path_factory, kind):
    """``cosim.simulate`` with the firmware FMU and the native Plant.fmu at h = TS is the C's own loop
    with the plant (tests/c_export_support.c_loop), bit for bit: the same calls in the same order."""
    from qlqg.cosim.master import simulate

    lib, State, _ = load_c(design_dict(build_dir), kind, SAMPLE_TIME, "double", tmp_path_factory)
    res = simulate(controller=_path(build_dir, kind), plant=build_dir / "native" / "Plant.fmu", step_deg=5.0,
                   stop_time=0.3, step_size=SAMPLE_TIME)
    y = c_loop(lib, State, build_dir / "native" / "Plant.fmu", 5.0, 0.3, SAMPLE_TIME)
    assert np.array_equal(res["y"], y)
    assert abs(y[-1] / math.radians(5.0) - 1.0) < 0.1            # and it is a servo loop


def test_a_step_not_a_whole_multiple_of_ts_is_refused(build_dir, capsys):
    from fmpy.fmi1 import FMICallException

    s = _Slave(_path(build_dir, "qlqg")).init()
    try:
        s.fmu.doStep(0.0, 2 * SAMPLE_TIME * (1 + 1e-12))           # a master's rounding of t_{k+1} - t_k
        with pytest.raises(FMICallException):
            s.fmu.doStep(2 * SAMPLE_TIME, 1.5 * SAMPLE_TIME)
        assert "not a whole multiple of the firmware's sample time 0.001 s (h / TS = 1.5)" in capsys.readouterr().out
    finally:
        s.close()
    s = _Slave(_path(build_dir, "lqg"), {"sample_time": 5e-4})
    try:
        with pytest.raises(FMICallException):
            s.fmu.exitInitializationMode()
        assert "sample_time = 0.0005: the firmware is built for sample_time = 0.001" in capsys.readouterr().out
    finally:
        s.close()


def test_the_torque_limit_is_built_in(build_dir, tmp_path, tmp_path_factory, capsys):
    """``u_max``: the FMU is the limited C bit for bit, u stays within the limit, and the parameter
    shows the limit and refuses another."""
    from fmpy.fmi1 import FMICallException

    d, TS, u_max = design_dict(build_dir), 5e-4, 0.02
    fmu = build_sampled_fmu(d, "qlqg", TS, build_dir / "Controller.fmu", tmp_path, u_max=u_max,
                            platforms=("linux64",))
    lib, State, _ = load_c(d, "qlqg", TS, "double", tmp_path_factory, u_max=u_max)
    st = State()
    lib.qlqg_init(ctypes.byref(st))
    s = _Slave(fmu).init()
    try:
        us = []
        for j in range(400):
            r = math.radians(50.0)
            s.fmu.setReal([s.vr["r"], s.vr["y"]], [r, 0.0])
            s.fmu.doStep(j * TS, TS)
            u, z = s.get()
            assert u == lib.qlqg_step(ctypes.byref(st), r, 0.0) and z == list(st.z)
            us.append(u)
        assert max(abs(u) for u in us) == u_max
    finally:
        s.close()
    s = _Slave(fmu, {"u_max": 0.03})
    try:
        with pytest.raises(FMICallException):
            s.fmu.exitInitializationMode()
        assert "u_max = 0.03: the firmware is built for u_max = 0.02 (its tables are computed for it); build it " \
               "again for another value (qlqg build --sample-time TS --u-max N.M)" in capsys.readouterr().out
    finally:
        s.close()


def test_build_refuses_bad_sample_times_and_writes_nothing(build_dir, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(build_dir, out, ignore=shutil.ignore_patterns("sampled", "native", "fmi3", "*.ssp", "*.fmu"))
    for args, match in ((["--sample-time", "0.5"], "the sample time must be in [1e-06, 0.1] s (1 MHz to 10 Hz), got 0.5"),
                        (["--sample-time=-1e-3"], "--sample-time must be a finite number > 0, got '-1e-3'"),
                        (["--sample-time", "1e-3", "--u-max", "inf"], "--u-max must be a finite number > 0"),
                        (["--u-max", "0.1"], "--u-max 0.1 is the sampled firmware's torque limit: it needs "
                                             "--sample-time TS")):
        p = subprocess.run([sys.executable, "-m", "qlqg.cli", "build", "--design", str(out / "design.json"),
                            "--out", str(out), *args], capture_output=True, text=True, timeout=300)
        assert p.returncode == 1 and match in p.stderr, (args, p.stderr)
        assert sorted(f.name for f in out.iterdir()) == ["design.json"], args


def test_the_integral_designs_firmware_fmu(tmp_path, tmp_path_factory):
    """An integral design's firmware (7 states: the prefilter's r_f inside) as an FMU: the C, bit
    for bit, through a step of 50 deg and back."""
    from cosim_support import built_integral

    b = built_integral(tmp_path_factory)
    d = design_dict(b)
    fmu = build_sampled_fmu(d, "qlqg", SAMPLE_TIME, b / "Controller.fmu", tmp_path, platforms=("linux64",))
    lib, State, n = load_c(d, "qlqg", SAMPLE_TIME, "double", tmp_path_factory)
    st = State()
    lib.qlqg_init(ctypes.byref(st))
    s = _Slave(fmu).init()
    try:
        assert s.n == n == 7
        for j in range(200):
            r, y = math.radians(50.0 if j < 100 else 0.0), math.radians(0.4 * (j % 100))
            s.fmu.setReal([s.vr["r"], s.vr["y"]], [r, y])
            s.fmu.doStep(j * SAMPLE_TIME, SAMPLE_TIME)
            u, z = s.get()
            assert u == lib.qlqg_step(ctypes.byref(st), r, y) and z == list(st.z), j
    finally:
        s.close()


def test_the_master_refuses_a_step_size_that_is_no_multiple_before_the_run(build_dir, tmp_path):
    """Refused before any step (no partial result), naming the component, TS and a step that works;
    ``qlqg cosim`` then writes nothing."""
    from qlqg.cosim.master import simulate

    with pytest.raises(ValueError, match=r"component 'Controller' is firmware sampled at TS = 0.001 s: the step "
                                         r"size h = 0.0005 s must be a whole multiple of it \(e.g. h = 0.001 s\)"):
        simulate(controller=_path(build_dir, "qlqg"), plant=build_dir / "native" / "Plant.fmu", step_deg=5.0,
                 stop_time=0.01, step_size=5e-4)
    p = subprocess.run([sys.executable, "-m", "qlqg.cli", "cosim", "--controller", str(_path(build_dir, "lqg")),
                        "--plant", str(build_dir / "native" / "Plant.fmu"), "--stop-time", "0.03", "--step-size",
                        "1.5e-3", "--out", str(tmp_path / "c.csv")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 1 and "must be a whole multiple of it (e.g. h = 0.002 s)" in p.stderr, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_step_check_warns_for_the_firmware_as_for_the_compensator(build_dir):
    """The firmware FMU carries the design (resources/design.json): the master's step check sees the same
    linearized loop as for the continuous compensator FMU (k exact segment maps = the flow over k TS)."""
    from qlqg.cosim.stability import check_step, loop_from_fmu

    for kind, twin in (("qlqg", "Controller.fmu"), ("lqg", "ControllerLQG.fmu")):
        firmware, compensator = loop_from_fmu(_path(build_dir, kind)), loop_from_fmu(build_dir / "native" / twin)
        assert firmware is not None
        for h in (1e-3, 0.05, 0.1):
            a, b = check_step(firmware, h), check_step(compensator, h)
            assert (a.stable, a.spectral_radius) == (b.stable, b.spectral_radius), (kind, h)
        assert not check_step(firmware, 0.1).stable          # measured: unstable beyond 0.0843 s

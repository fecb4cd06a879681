"""``qlqg export --format c``: the compensator as freestanding C for a drive (qlqg.artefacts.c_export).

The C is compiled (gcc with the issue's flags where gcc is there, and always zig's C compiler,
a pip dependency), loaded with ctypes and run in closed loop with the native Plant.fmu through
FMPy, Jacobi-coupled at h = TS as the master couples the FMUs; the reference is `qlqg cosim`'s
master with the compensator FMU at step size TS. Its tables are checked bit for bit against
the Python twin of the step (``SampledCompensator.step``, the same operations in the same order),
and cross-compiled for a Cortex-M4F.
"""
from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from qlqg.artefacts.c_export import HEADER, SOURCE, sampled_compensator, write_c
from c_export_support import FLAGS, ZIG, c_loop as _c_loop, load_c
from cosim_support import built, design_dict



@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


@pytest.mark.parametrize("kind", ["qlqg", "lqg"])
@pytest.mark.parametrize("TS", [1e-3, 2e-4])
def test_the_c_in_closed_loop_is_the_compensator_fmu_within_one_percent(build_dir, tmp_path_factory, kind, TS):
    from qlqg.cosim.master import simulate

    d = design_dict(build_dir)
    lib, State, _ = load_c(d, kind, TS, "double", tmp_path_factory)
    libf, Statef, _ = load_c(d, kind, TS, "float", tmp_path_factory)
    fmu = "Controller.fmu" if kind == "qlqg" else "ControllerLQG.fmu"
    for deg in (0.5, 50.0):
        ref = simulate(controller=build_dir / "native" / fmu, plant=build_dir / "native" / "Plant.fmu",
                       step_deg=deg, stop_time=0.6, step_size=TS)      # the step and its settling
        y = _c_loop(lib, State, build_dir / "native" / "Plant.fmu", deg, 0.6, TS)
        yf = _c_loop(libf, Statef, build_dir / "native" / "Plant.fmu", deg, 0.6, TS)
        step = math.radians(deg)
        assert y.size == ref["y"].size
        assert np.max(np.abs(y - ref["y"])) <= 0.01 * step, (kind, TS, deg)
        assert np.max(np.abs(yf - y)) <= 0.01 * step, (kind, TS, deg)       # --precision float


def test_the_c_is_its_python_twin_bit_for_bit(build_dir, tmp_path_factory):
    """Random inputs with table crossings, the paper's QLQG/LTR and an integral design (7 states)."""
    import design

    rng = np.random.default_rng(3)
    cases = [design_dict(build_dir), design.design(integral=True, specs=False).to_dict()]
    for d in cases:
        sc = sampled_compensator(d, "qlqg", 1e-3)
        lib, State, n = load_c(d, "qlqg", 1e-3, "double", tmp_path_factory)
        st = State()
        lib.qlqg_init(ctypes.byref(st))
        z = np.zeros(n)
        crossings = set()
        for k in range(3000):
            r = math.radians((0.5, 5.0, -50.0)[(k // 1000) % 3])
            y = r * (1.0 - math.exp(-(k % 1000) / 150.0)) + 1e-4 * rng.normal()
            z, u = sc.step(z, r, y)
            u_c = lib.qlqg_step(ctypes.byref(st), r, y)
            assert u_c == u and list(st.z) == z.tolist(), k
            crossings.add(int(np.sum(float(sc.c @ z) > sc.bounds)))
        assert len(crossings) >= 2                      # the steps went through several segments


def test_no_ripple_at_rest_at_2_khz(tmp_path_factory):
    """The ripple of u at rest stays <= 0.1 % of the holding torque T_c / N_G, on the user's servo
    where a held nonlinearity chattered (1.6 % at 2 kHz), and on the paper's."""
    import design
    from plant_fmu.model import SERVO_DEFAULTS, StickSlipServo

    for params in ({"J_m": 3e-5, "B_m": 1e-4, "N_G": 50, "K_G": 2e4, "J_L": 0.2, "T_c": 0.5}, {}):
        d = design.design(design.servo_plant(**params), specs=False).to_dict()
        p = dict(SERVO_DEFAULTS, **params)
        for kind in ("qlqg", "lqg"):
            lib, State, _ = load_c(d, kind, 5e-4, "double", tmp_path_factory)
            st = State()
            lib.qlqg_init(ctypes.byref(st))
            plant = StickSlipServo(**p)
            u, us, r = 0.0, [], math.radians(0.5)
            for k in range(6000):                       # 3 s; the last second at rest
                y = plant.x[0]
                plant.step(u, 0.0, 5e-4)
                u = lib.qlqg_step(ctypes.byref(st), r, y)
                us.append(u)
            assert np.std(us[-2000:]) <= 1e-3 * p["T_c"] / p["N_G"], (params, kind)


def test_freestanding_headers_and_bad_input(build_dir, tmp_path):
    d = design_dict(build_dir)
    h, c = write_c(d, "qlqg", 1e-3, tmp_path)
    includes = set(re.findall(r"#include <([^>]+)>", h.read_text() + c.read_text()))
    assert includes <= {"stdint.h", "stddef.h", "float.h", "stdbool.h"}, includes
    assert "#define QLQG_SAMPLE_TIME 0.001" in h.read_text() and "void control_isr(void)" in h.read_text()
    for TS in (0.0, 1e-9, 0.2):
        with pytest.raises(ValueError, match=rf"the sample time must be in \[1e-06, 0.1\] s \(1 MHz to 10 Hz\), "
                                             rf"got {TS!r}"):
            sampled_compensator(d, "qlqg", TS)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed (a system program)")
def test_gcc_compiles_it_with_the_strict_flags(build_dir, tmp_path):
    d = design_dict(build_dir)
    for kind in ("qlqg", "lqg"):
        for precision in ("double", "float"):
            out = tmp_path / f"{kind}-{precision}"
            write_c(d, kind, 1e-3, out, precision=precision)
            p = subprocess.run(["gcc", *FLAGS, "-Wdouble-promotion", "-c", str(out / SOURCE), "-o", str(out / "a.o")],
                               capture_output=True, text=True)
            assert p.returncode == 0, p.stderr
            # gcc's own default (GNU) dialects, where firmware builds live: their built-ins (finite) too
            for std in ("-std=gnu99", "-std=gnu11", None):
                p = subprocess.run(["gcc", *([std] if std else []), "-Wall", "-Wextra", "-Werror", "-O2", "-c",
                                    str(out / SOURCE), "-o", str(out / "b.o")], capture_output=True, text=True)
                assert p.returncode == 0, (std, p.stderr)
            p = subprocess.run(["g++", "-x", "c++", "-Wall", "-Werror", "-fsyntax-only", str(out / HEADER)],
                               capture_output=True, text=True) if shutil.which("g++") else None
            assert p is None or p.returncode == 0, p.stderr        # the header in C++ firmware


@pytest.mark.skipif(shutil.which("nm") is None or shutil.which("size") is None,
                    reason="binutils' nm and size are not installed (system programs)")
def test_cortex_m4f_build_needs_no_libm_and_no_soft_double(build_dir, tmp_path):
    """zig for a Cortex-M4F: no undefined symbol (no libm; with -fno-unwind-tables, as firmware is
    built: zig's default unwind index would reference __aeabi_unwind_cpp_pr0), the float variant
    without software double arithmetic, and text + rodata + data <= 16 KiB."""
    d = design_dict(build_dir)
    for precision in ("double", "float"):
        out = tmp_path / precision
        write_c(d, "qlqg", 1e-3, out, precision=precision)
        obj = out / "m4.o"
        subprocess.run([*ZIG, "-target", "thumb-freestanding-eabihf", "-mcpu=cortex_m4+vfp4d16sp", "-ffreestanding",
                        "-fno-unwind-tables", "-fno-asynchronous-unwind-tables", *FLAGS, "-c", str(out / SOURCE),
                        "-o", str(obj)], check=True, capture_output=True)
        undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
        undefined = [s for s in undefined if s != "U"]
        if precision == "float":
            assert undefined == [] or set(undefined) <= {"memcpy", "memset"}, undefined
        else:                                        # the M4F's FPU is single precision: double is emulated
            assert all(s.startswith("__aeabi_d") or s in ("memcpy", "memset") for s in undefined), undefined
        sizes = dict(re.findall(r"^\.(text|rodata|data)\S*\s+(\d+)", subprocess.run(
            ["size", "-A", str(obj)], capture_output=True, text=True, check=True).stdout, flags=re.M))
        assert sum(int(v) for v in sizes.values()) <= 16 * 1024, sizes


def test_cli_writes_the_two_files_and_refuses_bad_options(build_dir, tmp_path, capsys):
    from qlqg.cli import main

    out = tmp_path / "c"
    assert main(["export", "--design", str(build_dir / "design.json"), "--format", "c", "--sample-time", "5e-4",
                 "--controller", "lqg", "--precision", "float", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([HEADER, SOURCE])
    assert "typedef float qlqg_real;" in (out / HEADER).read_text()
    for extra, message in ((["--format", "c"], "--format c needs --sample-time TS"),
                           (["--format", "c", "--sample-time", "-1"], "--sample-time must be a number of seconds"),
                           (["--format", "c", "--sample-time", "1e-9"], "in [1e-06, 0.1], got 1e-09"),
                           (["--format", "json", "--sample-time", "1e-3"], "--sample-time 0.001 is for --format c only"),
                           (["--format", "json", "--u-max", "0.05"], "--u-max 0.05 is for --format c only"),
                           (["--format", "mat", "--precision", "float"], "--precision 'float' is for --format c only")):
        capsys.readouterr()
        assert main(["export", "--design", str(build_dir / "design.json"), *extra, "--out", str(tmp_path / "x")]) == 1
        assert message in capsys.readouterr().err
        assert not (tmp_path / "x").exists()
    assert main(["export", "--design", str(build_dir / "design.json"), "--format", "c", "--sample-time", "1e-3",
                 "--out", str(tmp_path / "y.c")]) == 1
    assert "names a C file; --format c writes a directory" in capsys.readouterr().err
    assert not (tmp_path / "y.c").exists()


def test_torque_limit_with_anti_windup(tmp_path_factory):
    """A 50 deg step of the integral design with --u-max below its unsaturated peak (0.11 N.m):
    with anti-windup (the observer takes the limited torque, the integrator holds) it settles
    without the overshoot of a windup, which a torque clamped after the compensator shows."""
    import design
    from plant_fmu.model import SERVO_DEFAULTS, StickSlipServo

    d = design.design(integral=True, specs=False).to_dict()
    TS, u_max, r = 5e-4, 0.03, math.radians(50.0)
    aw = sampled_compensator(d, "qlqg", TS, u_max)
    lib, State, n = load_c(d, "qlqg", TS, "double", tmp_path_factory, u_max=u_max)
    free = sampled_compensator(d, "qlqg", TS)
    runs = {}
    for name in ("anti-windup", "clamped"):
        plant = StickSlipServo(**SERVO_DEFAULTS)
        z, u, ys, us = np.zeros(n), 0.0, [], []
        st = State()
        lib.qlqg_init(ctypes.byref(st))
        for k in range(6000):
            y = plant.x[0]
            plant.step(u, 0.0, TS)
            if name == "anti-windup":
                z, u = aw.step(z, r, y)
                assert lib.qlqg_step(ctypes.byref(st), r, y) == u and list(st.z) == z.tolist()   # the C, bitwise
            else:
                z, u = free.step(z, r, y)
                u = max(-u_max, min(u_max, u))            # a limit outside the compensator: it winds up
            ys.append(plant.x[0])
            us.append(u)
        ys = np.array(ys)
        runs[name] = (100 * max(0.0, ys.max() / r - 1.0), abs(ys[-1] / r - 1.0), max(abs(x) for x in us))
    (os_aw, err_aw, peak_aw), (os_cl, _err, _peak) = runs["anti-windup"], runs["clamped"]
    assert peak_aw <= u_max and err_aw <= 2e-3
    assert os_aw <= 0.25 * os_cl and os_cl > 20.0, runs         # measured: 6.9 % against 41 %
    with pytest.raises(ValueError, match=r"the torque limit u_max must be a finite number > 0 \[N.m\], got -1"):
        sampled_compensator(d, "qlqg", TS, -1)

"""The exported C (qlqg.artefacts.c_export) compiled and loaded by ctypes, and its closed loop with the
native Plant.fmu through FMPy (not a test module; tests/test_c_export.py, tests/test_sampled_fmu.py)."""
from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess
import sys

import numpy as np

from qlqg.artefacts.c_export import SOURCE, sampled_compensator, write_c

#: The issue's strict flags, and no FP contraction (the FMUs' flags: the same bits).
FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-ffp-contract=off")
ZIG = (sys.executable, "-m", "ziglang", "cc")

_LIBS = {}


def load_c(d, kind, TS, precision, tmp_path_factory, compiler=ZIG, u_max=None):
    """The exported C as a shared library: (lib, state struct, n)."""
    key = (json.dumps(d["filter_gain"]), kind, TS, precision, compiler[0], u_max)
    if key in _LIBS:
        return _LIBS[key]
    out = tmp_path_factory.mktemp(f"c-{kind}-{precision}")      # a path of its own: dlopen caches by path
    write_c(d, kind, TS, out, precision=precision, u_max=u_max)
    so = out / "libqlqg.so"
    subprocess.run([*compiler, *FLAGS, "-shared", "-fPIC", str(out / SOURCE), "-o", str(so)], check=True,
                   capture_output=True)
    lib = ctypes.CDLL(str(so))
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    n = sampled_compensator(d, kind, TS, u_max).n

    class State(ctypes.Structure):
        _fields_ = [("z", real * n), ("u", real)]

    lib.qlqg_step.restype = real
    lib.qlqg_step.argtypes = [ctypes.POINTER(State), real, real]
    lib.qlqg_init.argtypes = [ctypes.POINTER(State)]
    _LIBS[key] = (lib, State, n)
    return _LIBS[key]


def c_loop(lib, State, plant_fmu, deg, stop, TS):
    """The C compensator and the native Plant.fmu (FMPy), Jacobi at h = TS: y(t_k)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(plant_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = extract(str(plant_fmu))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        st = State()
        lib.qlqg_init(ctypes.byref(st))
        r, u = math.radians(deg), 0.0
        n = int(round(stop / TS))
        y = np.zeros(n + 1)
        for k in range(n):
            y[k] = fmu.getReal([vr["theta_L"]])[0]
            fmu.setReal([vr["u"]], [u])
            fmu.doStep(k * TS, TS)
            u = lib.qlqg_step(ctypes.byref(st), r, y[k])
        y[n] = fmu.getReal([vr["theta_L"]])[0]
        return y
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(unz, ignore_errors=True)



"""The master's lean Jacobi loop in C (``lean_loop.c``): compiled once per machine, loaded by ctypes.

:func:`run` steps a coupled system exactly as :func:`qlqg.cosim.stepping._lean_jacobi`'s Python
loop does (same FMI calls, order and doubles: the results are bitwise equal, tested),
without the Python interpreter between the calls: a step of two native FMUs then costs
about the FMUs' own work, which is what makes a native sweep case several times cheaper
than its pythonfmu twin.

The library is compiled at first use by the zig C compiler from PyPI (the ``ziglang``
runtime dependency) for Linux x86_64 into the per-user cache of :mod:`qlqg.cosim.c_library`,
named by the hash of the source, atomically; every later process loads it. Where it cannot be compiled or
loaded (another platform, no writable cache, ``QLQG_LEAN_LOOP=python``), and for FMUs that
run Python (pythonfmu: a signal must be able to reach the master's own Python between FMU
calls, see :data:`qlqg.cosim.stepping.FMU_CALLERS`), the master runs its Python loop; nothing
else changes.
"""
from __future__ import annotations

import ctypes
import os
import subprocess
import threading
from pathlib import Path

import numpy as np

from . import c_library

_SOURCE = Path(__file__).with_name("lean_loop.c")
_LOCK = threading.Lock()
_LIB = {}
#: Steps per call of the C loop (about 10 ms of two native FMUs).
CHUNK = 5000
FUNCTIONS = ("fmi2DoStep", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetReal")


class _Comp(ctypes.Structure):
    _fields_ = [("inst", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("real_vr", ctypes.c_void_p), ("n_real", ctypes.c_size_t),
                ("real_col", ctypes.c_int),
                ("get_int", ctypes.c_void_p), ("int_vr", ctypes.c_void_p), ("n_int", ctypes.c_size_t),
                ("int_col", ctypes.c_int),
                ("get_bool", ctypes.c_void_p), ("bool_vr", ctypes.c_void_p), ("n_bool", ctypes.c_size_t),
                ("bool_col", ctypes.c_int)]


class _Input(ctypes.Structure):
    _fields_ = [("inst", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("vr", ctypes.c_uint),
                ("src_col", ctypes.c_int), ("comp", ctypes.c_int)]


def library():
    """The compiled loop (a ctypes CDLL), or None where it is not available."""
    with _LOCK:
        if "lib" in _LIB:
            return _LIB["lib"]
        _LIB["lib"] = lib = _load()
        return lib


def _load():
    if os.environ.get("QLQG_LEAN_LOOP", "") == "python" or not c_library.native_host():
        return None
    try:
        lib = c_library.shared_library("lean_loop", (_SOURCE,), ("-fvisibility=hidden",))
        fn = lib.lean_jacobi
    except (c_library.CompileError, OSError, subprocess.SubprocessError):
        return None
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_int,
                   ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p,
                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                   ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                   ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_void_p]
    return lib


def _address(fn):
    return ctypes.cast(fn, ctypes.c_void_p).value


def input_values(inputs, names, t_next):
    """The system inputs at every ``t_next`` as an (n, len(names)) array, or None.

    Only for inputs the C loop can take without calling Python per step: absent (0) or a
    :class:`qlqg.cosim.step_input.StepInput` (the same doubles as its ``__call__``).
    """
    from .step_input import StepInput

    out = np.zeros((len(t_next), len(names)))
    for j, name in enumerate(names):
        f = inputs.get(name)
        if f is None:
            continue
        if type(f) is not StepInput:
            return None
        out[:, j] = np.where(t_next >= f.t_step, float(f.amplitude), float(f.initial))
    return out


def run(lib, comp_list, table, col, system, sys_out_src, in_vr, in_src, sys_in_values,
        start_time, stop_time, step_size, n_steps):
    """Run the C loop; returns (rows filled, None) or (rows filled, (component, function,
    status, t)) for the first status above fmi2Warning."""
    keep = []

    def arr(ctype, values):
        a = (ctype * max(len(values), 1))(*values)
        keep.append(a)
        return ctypes.addressof(a)

    comps = (_Comp * len(comp_list))()
    real_col = {}
    for i, c in enumerate(comp_list):
        fns = c.slave._functions
        first = col[f"{c.name}.{c.all_out_names[0]}"] if c.all_out_names else 0
        for j, name in enumerate(c.out_names):
            real_col[c.name, name] = first + j
        nr, ni = len(c.out_vr), len(c.int_vr)
        comps[i] = _Comp(c.slave.component, _address(fns["fmi2DoStep"]),
                         _address(fns["fmi2GetReal"]), arr(ctypes.c_uint, c.out_vr), nr, first,
                         _address(fns["fmi2GetInteger"]), arr(ctypes.c_uint, c.int_vr), ni, first + nr,
                         _address(fns["fmi2GetBoolean"]), arr(ctypes.c_uint, c.bool_vr), len(c.bool_vr),
                         first + nr + ni)
    inputs = []
    index = {c.name: i for i, c in enumerate(comp_list)}
    for c in comp_list:
        for vr, (sc, sv) in zip(in_vr[c.name], in_src[c.name]):
            src = col[sv] if sc is None else real_col.get((sc, sv))
            if src is None:
                return None
            inputs.append(_Input(c.slave.component, _address(c.slave._functions["fmi2SetReal"]), vr, src,
                                 index[c.name]))
    ins = (_Input * max(len(inputs), 1))(*inputs)
    sys_in_col = arr(ctypes.c_int, [col[n] for n in system.inputs])
    outs = list(sys_out_src.items())
    sys_out_col = arr(ctypes.c_int, [col[n] for n, _ in outs])
    sys_out_srcs = arr(ctypes.c_int, [real_col[s] for _, s in outs])
    sys_in = np.ascontiguousarray(sys_in_values, dtype=np.float64)
    fail = (ctypes.c_int * 4)(-1, -1, -1, 0)
    filled = 1
    for k0 in range(0, n_steps, CHUNK):       # back in Python between chunks: signals are handled
        k1 = min(n_steps, k0 + CHUNK)
        filled = lib.lean_jacobi(ctypes.addressof(comps), len(comp_list), ctypes.addressof(ins),
                                 len(inputs), sys_in_col, len(system.inputs), sys_in.ctypes.data,
                                 sys_out_col, sys_out_srcs, len(outs), table.ctypes.data,
                                 table.shape[1], n_steps, k0, k1, float(start_time), float(step_size),
                                 float(stop_time), ctypes.addressof(fail))
        if fail[1] >= 0:
            break
    del keep
    if fail[1] < 0:
        return filled, None
    k = fail[0]
    fname = FUNCTIONS[fail[2]]
    t = start_time + k * step_size if fname == "fmi2DoStep" else (
        float(stop_time) if k + 1 == n_steps else start_time + (k + 1) * step_size)
    return filled, (comp_list[fail[1]], fname, int(fail[3]), t)

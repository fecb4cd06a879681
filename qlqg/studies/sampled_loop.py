"""The engine of the sampled-data study: the exported C step with the plant's C model, in C.

Two libraries, both compiled by zig's C compiler into the per-user cache of
:mod:`qlqg.cosim.c_library` (:func:`~qlqg.cosim.c_library.shared_library`), each named by the hash
of its sources and flags and written atomically, so a later process only loads them:

* the loop (``sampled_loop.c``), linked with the plant's C model (``plant_fmu/plant_model.c``
  and ``flow.c``, the C twin of :class:`plant_fmu.model.StickSlipServo`), compiled once;
* the compensators: the exported ``qlqg_compensator.c`` of each (kind, TS) of a study, as
  :func:`qlqg.artefacts.c_export.write_c` writes it, each in a translation unit of its own that
  renames ``qlqg_init`` / ``qlqg_step`` (its tables stay file-local), all in one library.

The loop calls a compensator through its function pointers, so the closed loop runs the very
step the drive runs. :func:`loop_run` returns ``y(t_k)`` and the torque the plant got.
"""
from __future__ import annotations

import ctypes
import subprocess
import tempfile
from pathlib import Path

import numpy as np

import plant_fmu
from qlqg.cosim import c_library

__all__ = ["Compensators", "compile_compensators", "loop_run", "SampledLoopError"]

_HERE = Path(__file__).resolve().parent
_PLANT = Path(plant_fmu.__file__).resolve().parent   # the plant's C model, one place
_SOURCES = (_HERE / "sampled_loop.c", _PLANT / "plant_model.c", _PLANT / "flow.c")
_HEADERS = (_PLANT / "plant_model.h", _PLANT / "flow.h")
_STATE_DOUBLES = 64            # room for any qlqg_state (n <= 7 states and u)


class SampledLoopError(RuntimeError):
    """The engine cannot be compiled or a loop run fails (the plant's message)."""


def _compile(name, sources, extra, key):
    """The cached library of ``sources`` (:func:`qlqg.cosim.c_library.shared_library`); a failed
    compile as a :class:`SampledLoopError`."""
    try:
        return c_library.shared_library(name, sources, extra, key)
    except (c_library.CompileError, subprocess.SubprocessError) as exc:
        raise SampledLoopError(str(exc)) from None


def _loop_library():
    key = b"".join(p.read_bytes() for p in (*_SOURCES, *_HEADERS))
    lib = _compile("sampled_loop", _SOURCES, ("-I" + str(_PLANT),), key)
    fn = lib.sampled_loop
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                   ctypes.c_double, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    return lib


class Compensators:
    """The compiled exported steps of a study: ``functions(i) -> (init, step)`` addresses of the
    ``i``-th (design, kind, TS) given to :func:`compile_compensators`."""

    def __init__(self, lib, cases):
        self._lib, self.cases = lib, list(cases)

    def functions(self, i):
        init, step = getattr(self._lib, f"qlqg_init_{i}"), getattr(self._lib, f"qlqg_step_{i}")
        return ctypes.cast(init, ctypes.c_void_p).value, ctypes.cast(step, ctypes.c_void_p).value


def compile_compensators(cases):
    """The exported C of every ``(design_dict, kind, TS)`` in ``cases``, in one library.

    The C is :func:`qlqg.artefacts.c_export.write_c`'s (double precision, no torque limit).
    """
    from qlqg.artefacts.c_export import HEADER, SOURCE, write_c

    cases = list(cases)
    with tempfile.TemporaryDirectory(prefix="qlqg-sampled-") as tmp:
        tmp = Path(tmp)
        units, key = [], b""
        for i, (d, kind, TS) in enumerate(cases):
            out = tmp / f"c{i}"
            write_c(d, kind, TS, out)
            unit = tmp / f"unit{i}.c"
            # one translation unit per compensator: its static tables stay its own
            unit.write_text(f'#define qlqg_init qlqg_init_{i}\n#define qlqg_step qlqg_step_{i}\n'
                            f'#include "{out / SOURCE}"\n', encoding="utf-8")
            units.append(unit)
            key += (out / HEADER).read_bytes() + (out / SOURCE).read_bytes()
        lib = _compile("sampled_compensators", units, (), key)
    return Compensators(lib, cases)


def loop_run(par, functions, TS, n, r, *, delay=0, quantum=0.0):
    """One closed-loop run of ``n`` samples: ``(y, u)``.

    Parameters
    ----------
    par : sequence of 6 float
        The plant's ``J_m, B_m, N_G, K_G, J_L, T_c``.
    functions : (int, int)
        ``(init, step)`` addresses (:meth:`Compensators.functions`).
    TS : float
        The sample time [s].
    n : int
        Samples.
    r : float
        The step command [rad], from t = 0.
    delay : {0, 1}
        Samples of computation delay.
    quantum : float
        The encoder's count [rad] (y rounded to the nearest count); 0: an exact y.

    Returns
    -------
    y : (n + 1,) ndarray
        The load angle at ``t_k = k TS``; NaN from the sample after a diverging loop stopped
        (``|y|`` beyond 1e3 times ``max(|r|, 1 rad)``, or a torque that is not finite).
    u : (n,) ndarray
        The torque the plant got over ``[t_k, t_k + TS]`` (NaN where y is).
    """
    if delay not in (0, 1):
        raise ValueError(f"delay must be 0 or 1 samples, got {delay!r}")
    lib = _loop_library()
    y, u = np.zeros(n + 1), np.zeros(n)
    state = (ctypes.c_double * _STATE_DOUBLES)()
    msg = ctypes.create_string_buffer(1024)
    p = (ctypes.c_double * 6)(*map(float, par))
    rc = lib.sampled_loop(p, functions[0], functions[1], ctypes.addressof(state), float(TS), int(delay),
                          float(quantum), float(r), int(n), y.ctypes.data, u.ctypes.data, msg, len(msg))
    if rc:
        raise SampledLoopError(f"the sampled loop failed at TS = {TS:g} s (status {rc}): "
                               f"{msg.value.decode(errors='replace')}")
    return y, u


"""The C models of the native FMUs, compiled into a shared library and called through ctypes.

Test support only: ``compile_models`` builds ``plant_fmu/flow.c``,
``plant_fmu/plant_model.c`` and ``controller_fmu/controller_model.c`` with a given C
compiler command (the system ``cc`` or ``python -m ziglang cc``); ``NativePlant`` and
``NativeCompensator`` mirror ``plant_fmu.model.StickSlipServo`` and
``controller_fmu.model.Compensator`` so that the two can be stepped side by side.
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

from qlqg.cosim import zig_cc

ROOT = Path(__file__).resolve().parent.parent
MODEL_SOURCES = (ROOT / "plant_fmu" / "flow.c", ROOT / "plant_fmu" / "plant_model.c",
                 ROOT / "controller_fmu" / "controller_model.c")
INCLUDES = (ROOT / "plant_fmu", ROOT / "controller_fmu")
ZIG_CC = zig_cc.CC          # zig, with this environment's own cache
#: The C test hosts' flags (:func:`link_host`; tests/zig_warmup.py links its warm-up hosts with them)
HOST_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-s")


def system_cc():
    """The system C compiler command, or None."""
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return (path,)
    return None


def compile_models(out_dir, cc=None, extra=()):
    """Compile the C models into ``out_dir/libmodels.so``; return its path.

    Strict C99 with all warnings as errors: the sources must build cleanly on any compiler.
    """
    cc = tuple(cc or system_cc() or ZIG_CC)
    out = Path(out_dir) / "libmodels.so"
    cmd = [*cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fPIC", "-shared",
           *(f"-I{p}" for p in INCLUDES), *map(str, MODEL_SOURCES), *extra, "-o", str(out), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"compiling the C models failed ({' '.join(cmd)}):\n{res.stderr}")
    return out


def link_host(host_c, src_dir, out, target=None, cc=None):
    """Link the C test host ``host_c`` (``tests/fmi_host.c``, ...) with an FMU's headers in
    ``src_dir`` into the executable ``out``; return ``out``.

    ``target`` is a zig target (``cc`` defaults to zig then), or None for ``cc``'s own platform.
    The host is stripped (``-s``) as the FMU binaries are: zig builds a target's C libraries
    once per strip setting, and an unstripped host would build a second mingw-w64 CRT (about
    75 s of CPU on a fresh machine) beside the one the DLLs link.
    """
    cc = tuple(cc or ZIG_CC)
    cmd = [*cc, *(("-target", target) if target else ()), *HOST_FLAGS, f"-I{src_dir}", str(host_c), "-o", str(out)]
    if target is None or "windows" not in target:
        cmd += ["-ldl", "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if res.returncode:
        raise RuntimeError(f"linking {Path(host_c).name} failed ({' '.join(cmd)}):\n{res.stderr}")
    return Path(out)


class _PlantState(ctypes.Structure):
    _fields_ = [("x", ctypes.c_double * 4), ("mode", ctypes.c_int), ("u", ctypes.c_double),
                ("tau_d", ctypes.c_double)]


class NativeError(RuntimeError):
    """A C model call answered an error status (``code``: 1 bad value, 2 step error)."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


class _Lib:
    _cache = {}

    @classmethod
    def load(cls, path):
        path = str(path)
        lib = cls._cache.get(path)
        if lib is None:
            lib = ctypes.CDLL(path)
            d, p, i = ctypes.c_double, ctypes.c_void_p, ctypes.c_int
            lib.plant_model_size.restype = ctypes.c_size_t
            lib.plant_init.argtypes = [p, ctypes.POINTER(d), ctypes.POINTER(d), d, d, ctypes.c_char_p,
                                       ctypes.c_size_t]
            lib.plant_step.argtypes = [p, d, d, d, ctypes.c_char_p, ctypes.c_size_t]
            lib.plant_outputs.argtypes = [p, ctypes.POINTER(d), ctypes.POINTER(i)]
            lib.plant_check_state.argtypes = [p, ctypes.POINTER(_PlantState), ctypes.c_char_p, ctypes.c_size_t]
            lib.ctrl_model_size.restype = ctypes.c_size_t
            lib.ctrl_model_size.argtypes = [i, i]
            lib.ctrl_init.argtypes = [p, ctypes.POINTER(d), i, d, ctypes.POINTER(d), ctypes.POINTER(d), i,
                                      ctypes.POINTER(d), ctypes.POINTER(d), d, ctypes.c_char_p, ctypes.c_size_t]
            lib.ctrl_set_friction_scale.argtypes = [p, d, ctypes.c_char_p, ctypes.c_size_t]
            lib.ctrl_n.argtypes = [p]
            lib.ctrl_last_crossings.argtypes = [p]
            lib.ctrl_set_gains.argtypes = [p, ctypes.POINTER(d), ctypes.POINTER(d), ctypes.c_char_p,
                                           ctypes.c_size_t]
            lib.ctrl_step.argtypes = [p, d, d, d, ctypes.POINTER(d), ctypes.c_char_p, ctypes.c_size_t]
            lib.ctrl_phi.argtypes = [p, d]
            lib.ctrl_phi.restype = d
            lib.ctrl_get_z.argtypes = [p, ctypes.POINTER(d)]
            lib.ctrl_set_locator.argtypes = [p, i]
            cls._cache[path] = lib
        return lib


def _dbl(values):
    values = [float(v) for v in values]
    return (ctypes.c_double * len(values))(*values)


class NativePlant:
    """``plant_model.c`` behind the interface of ``StickSlipServo`` (x, mode, step, outputs)."""

    def __init__(self, lib_path, J_m, B_m, N_G, K_G, J_L, T_c, x0=(0.0,) * 4, u0=0.0, tau_d0=0.0):
        self._lib = _Lib.load(lib_path)
        self._buf = ctypes.create_string_buffer(self._lib.plant_model_size())
        self._msg = ctypes.create_string_buffer(1024)
        rc = self._lib.plant_init(self._buf, _dbl([J_m, B_m, N_G, K_G, J_L, T_c]), _dbl(x0),
                                  float(u0), float(tau_d0), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())

    def step(self, u, tau_d, h):
        rc = self._lib.plant_step(self._buf, float(u), float(tau_d), float(h), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())

    def outputs(self):
        out = (ctypes.c_double * 5)()
        stuck = ctypes.c_int()
        self._lib.plant_outputs(self._buf, out, ctypes.byref(stuck))
        return tuple(out) + (bool(stuck.value),)

    @property
    def x(self):
        return self.outputs()[:4]


class NativeCompensator:
    """``controller_model.c`` with its own state z (``step(r, y, h)`` returns ``u``).

    Built from the same data as ``controller_fmu.model.design_parts``: the plant's five
    model parameters, G, H and either the IRIDF table (x, f) or the linear gain; with
    ``prefilter`` (the integral design's pole, design_parts' ``"prefilter"``) G and H have
    5 entries and the state 7.
    """

    def __init__(self, lib_path, plant, G, H, table=None, linear_gain=0.0, locator="modal", prefilter=None):
        self._lib = _Lib.load(lib_path)
        par = [plant[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")]
        x, f = table if table is not None else ((), ())
        # the storage sized to the design (ctrl_model_size), 16-byte aligned as malloc's
        size = self._lib.ctrl_model_size(len(x), prefilter is not None)
        self._raw = ctypes.create_string_buffer(size + 16)
        self._buf = ctypes.c_void_p(ctypes.addressof(self._raw) + (-ctypes.addressof(self._raw)) % 16)
        self.size = size
        self._msg = ctypes.create_string_buffer(1024)
        rc = self._lib.ctrl_init(self._buf, _dbl(par), prefilter is not None,
                                 0.0 if prefilter is None else float(prefilter), _dbl(G), _dbl(H), len(x),
                                 _dbl(x), _dbl(f), float(linear_gain), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())
        if locator not in ("modal", "grid"):
            raise ValueError(f"locator must be 'modal' or 'grid', got {locator!r}")
        self._lib.ctrl_set_locator(self._buf, locator == "grid")

    @property
    def n(self):
        return self._lib.ctrl_n(self._buf)

    @property
    def z(self):
        out = (ctypes.c_double * self.n)()
        self._lib.ctrl_get_z(self._buf, out)
        return tuple(out)

    @property
    def last_crossings(self):
        return self._lib.ctrl_last_crossings(self._buf)

    def set_friction_scale(self, k):
        rc = self._lib.ctrl_set_friction_scale(self._buf, float(k), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())

    def step(self, r, y, h):
        u = ctypes.c_double()
        rc = self._lib.ctrl_step(self._buf, float(r), float(y), float(h), ctypes.byref(u), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())
        return u.value

    def set_gains(self, G, H):
        rc = self._lib.ctrl_set_gains(self._buf, _dbl(G), _dbl(H), self._msg, 1024)
        if rc:
            raise NativeError(rc, self._msg.value.decode())

    def phi(self, v):
        return self._lib.ctrl_phi(self._buf, float(v))

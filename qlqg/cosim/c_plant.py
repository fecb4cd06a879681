"""The stick-slip plant stepped by its C twin, for the closed-loop stepper's long runs.

:class:`CPlant` has the interface :mod:`qlqg.cosim.closed_loop` uses of
:class:`plant_fmu.model.StickSlipServo` (``reset``, ``step(u, tau_d, h)``, ``x``, ``mode``,
``stuck``, ``tau_f``, ``outputs``, and ``copy.copy`` for the Heun predictor) and steps
``plant_fmu/plant_model.c`` (with ``flow.c``), the C model of the native Plant.fmu, through ctypes
(``c_plant.c`` adds the few accessors it needs).

Where the bits agree (measured, tests/test_c_plant.py): the C twin is the Python model's up to
rounding, not bit for bit. The Python model's transitions ``expm([[M, G], [0, 0]] h)`` are NumPy
products and solves (BLAS, LAPACK), the C model's its own loops, so they differ in the last bits;
given the Python model's tables of the step size ``h`` (:meth:`CPlant._use_step_size`), every step
*without* a friction event is bit for bit the Python model's. A step *with* an event is not: its
event time comes from the C model's own modal form (eigenvectors) and root search, and its
transitions over the event times from the C ``expm``; the state then differs by about 1e-16
relative, and a closed loop carries that on (about 1e-12 of the step in ``y`` over 3 s of
stick-slip on the servos measured, the same friction modes).

Hence two ways to step (``bitwise``):

* ``False`` (what :func:`make_plant` gives, the studies' loops): every step is C's (with the Python
  model's tables of ``h``), 20-40 times faster on stick-slip (3 s step runs of the stiff servo
  measured), within rounding of the Python model, which stays the physics reference; the
  friction modes are the same (tests/test_c_plant.py);
* ``True`` (``QLQG_PLANT=bitwise``): a step with an event is handed back (``c_plant_step`` undoes
  it) and taken by the Python twin from the same state: every number is the Python model's, bit
  for bit. This gains nothing where the time goes into the events (a stiff servo's stick-slip).

:func:`make_plant` gives a CPlant where the library can be compiled and loaded (Linux x86_64, zig,
a writable cache; :mod:`qlqg.cosim.c_library`), else the Python model; ``QLQG_PLANT=python`` asks
for the Python model everywhere (``QLQG_PLANT=c``, the default, every step in C).
"""
from __future__ import annotations

import ctypes
import os
import subprocess
import threading
from pathlib import Path

import controller_fmu
import plant_fmu
from plant_fmu.model import MAX_STEP_SIZE, SERVO_DEFAULTS, STUCK, StepError, StickSlipServo

from . import c_library

__all__ = ["CPlant", "PLANT_CHOICES", "library", "make_plant"]

#: The values of ``QLQG_PLANT`` (unset or "" is "c": every step in C).
PLANT_CHOICES = ("", "c", "bitwise", "python")

_PLANT = Path(plant_fmu.__file__).resolve().parent      # the C model, one place
_CONTROLLER = Path(controller_fmu.__file__).resolve().parent
# the controllers' C models and the loop that steps them with the plant (qlqg.cosim.c_loop) share
# the library: the loop steps the CPlant's own plant_model
_SOURCES = (Path(__file__).with_name("c_plant.c"), _PLANT / "plant_model.c", _PLANT / "flow.c",
            Path(__file__).with_name("c_loop.c"), _CONTROLLER / "controller_model.c", _CONTROLLER / "pid_model.c")
_HEADERS = (_PLANT / "plant_model.h", _PLANT / "flow.h", _CONTROLLER / "controller_model.h",
            _CONTROLLER / "pid_model.h")
_LOCK = threading.Lock()
_LIB: dict = {}
#: plant_step's statuses (plant_model.h) and the exceptions of StickSlipServo.step they mean.
_ERRORS = {1: ValueError, 2: StepError}
#: c_plant_step's status of a step with a friction event, handed back (c_plant.c).
_EVENT = 3
_MSG_LEN = 1024


class _PlantState(ctypes.Structure):
    """plant_state of plant_model.h: what a step changes."""

    _fields_ = [("x", ctypes.c_double * 4), ("mode", ctypes.c_int), ("u", ctypes.c_double),
                ("tau_d", ctypes.c_double)]


def library():
    """The compiled C plant (a ctypes CDLL), or None where it is not available."""
    with _LOCK:
        if "lib" not in _LIB:
            _LIB["lib"] = _load()
        return _LIB["lib"]


def _load():
    if os.environ.get("QLQG_PLANT", "") == "python" or not c_library.native_host():
        return None
    key = b"".join(p.read_bytes() for p in (*_SOURCES, *_HEADERS))
    try:
        lib = c_library.shared_library("c_plant", _SOURCES, ("-I" + str(_PLANT), "-I" + str(_CONTROLLER)), key)
    except (c_library.CompileError, OSError, subprocess.SubprocessError):
        return None
    d, p, size = ctypes.c_double, ctypes.c_void_p, ctypes.c_size_t
    for name in ("plant_model_size", "c_plant_state_offset", "c_plant_state_size"):
        getattr(lib, name).restype = size
        getattr(lib, name).argtypes = []
    lib.plant_init.restype = ctypes.c_int
    lib.plant_init.argtypes = [p, ctypes.POINTER(d), ctypes.POINTER(d), d, d, ctypes.c_char_p, size]
    lib.c_plant_step.restype = ctypes.c_int
    lib.c_plant_step.argtypes = [p, d, d, d, ctypes.c_int, ctypes.c_char_p, size]
    lib.c_plant_set_tables.restype = None
    lib.c_plant_set_tables.argtypes = [p, d, *[ctypes.POINTER(d)] * 4]
    if lib.c_plant_state_size() != ctypes.sizeof(_PlantState):
        return None                                   # another ABI: the Python model then
    return lib


def make_plant(parameters, x0=(0.0, 0.0, 0.0, 0.0), u0=0.0, tau_d0=0.0, *, bitwise=None):
    """The stick-slip plant of ``parameters`` (``J_m, B_m, N_G, K_G, J_L, T_c``): a :class:`CPlant`
    where the C library is available, else :class:`plant_fmu.model.StickSlipServo`.

    ``bitwise`` as :class:`CPlant`'s (True gives the Python model's numbers, bit for bit); default
    False (every step in C), True with ``QLQG_PLANT=bitwise``.

    Raises
    ------
    ValueError
        As :class:`~plant_fmu.model.StickSlipServo` (its own check and message).
    """
    choice = os.environ.get("QLQG_PLANT", "")
    if choice not in PLANT_CHOICES:
        raise ValueError(f"QLQG_PLANT={choice!r} is not one of {', '.join(map(repr, PLANT_CHOICES))}")
    lib = library()
    if bitwise is None:
        bitwise = choice == "bitwise"
    if lib is None:
        return StickSlipServo(**parameters, x0=x0, u0=u0, tau_d0=tau_d0)
    return CPlant(parameters, x0, u0, tau_d0, bitwise=bitwise, lib=lib)


class CPlant:
    """:class:`plant_fmu.model.StickSlipServo` stepped by ``plant_model.c`` (see the module docstring).

    Parameters
    ----------
    parameters : mapping
        ``J_m, B_m, N_G, K_G, J_L, T_c`` (the missing ones: the paper's).
    x0, u0, tau_d0
        As :meth:`StickSlipServo.reset`.
    bitwise : bool
        True (default): the steps with a friction event are the Python twin's, so that every
        number is the Python model's; False: every step is C's (its event times and their
        transitions within rounding of the Python model's; see the module docstring).
    lib : ctypes.CDLL, optional
        The C plant (default :func:`library`).

    Raises
    ------
    ValueError
        A bad parameter or initial value (the Python model's check and message).
    RuntimeError
        No C library on this host (use :func:`make_plant` for the fallback).
    """

    def __init__(self, parameters, x0=(0.0, 0.0, 0.0, 0.0), u0=0.0, tau_d0=0.0, *, bitwise=True, lib=None):
        self._twin = StickSlipServo(**parameters, x0=x0, u0=u0, tau_d0=tau_d0)
        self._lib = lib or library()
        if self._lib is None:
            raise RuntimeError("the C plant is not available on this host (QLQG_PLANT=python, not "
                               "Linux x86_64, or zig could not compile it)")
        self.params = dict(self._twin.params)
        self._bitwise = int(bool(bitwise))
        self._h = None                                # the step size whose tables the C model holds
        self._msg = ctypes.create_string_buffer(_MSG_LEN)
        self._new_model()
        par = (ctypes.c_double * 6)(*(self.params[k] for k in SERVO_DEFAULTS))
        zeros = (ctypes.c_double * 4)()
        if self._lib.plant_init(self._p, par, zeros, 0.0, 0.0, self._msg, _MSG_LEN):
            raise ValueError(self._msg.value.decode(errors="replace"))
        self._load_twin_state()

    def _new_model(self):
        """Room for a plant_model (doubles, for its alignment) and a view of its state."""
        n = -(-self._lib.plant_model_size() // ctypes.sizeof(ctypes.c_double))
        self._buf = (ctypes.c_double * n)()
        self._p = ctypes.addressof(self._buf)
        self._s = _PlantState.from_address(self._p + self._lib.c_plant_state_offset())

    def _load_twin_state(self):
        """The C state := the Python twin's (which decided the mode)."""
        s = self._twin.get_state()
        self._s.x[:] = s["x"]
        self._s.mode, self._s.u, self._s.tau_d = s["mode"], s["u"], s["tau_d"]

    def __copy__(self):
        """An independent plant in the same state (the Heun predictor's probe)."""
        other = object.__new__(CPlant)
        other.__dict__.update(self.__dict__)
        other._new_model()
        ctypes.memmove(other._p, self._p, ctypes.sizeof(self._buf))
        return other

    def reset(self, x0=(0.0, 0.0, 0.0, 0.0), u0=0.0, tau_d0=0.0):
        """Set the state to x0 with the mode the inputs (u0, tau_d0) decide (:meth:`StickSlipServo.reset`)."""
        self._twin.reset(x0, u0, tau_d0)
        self._load_twin_state()

    def step(self, u, tau_d, h):
        """Advance exactly over [t, t + h] with u and tau_d held (:meth:`StickSlipServo.step`).

        Returns None (the events are not listed).

        Raises
        ------
        ValueError, plant_fmu.model.StepError
            The Python model's, from the same state; the state is unchanged.
        """
        if h != self._h:
            self._use_step_size(h)
        try:
            rc = self._lib.c_plant_step(self._p, u, tau_d, h, self._bitwise, self._msg, _MSG_LEN)
        except ctypes.ArgumentError:
            rc = 1                                    # not a number: the twin names it
        if rc:
            self._python_step(rc, u, tau_d, h)

    def _use_step_size(self, h):
        """The Python model's transition tables of a valid ``h`` into the C model (an invalid one
        the C step refuses, and the twin then names)."""
        try:
            if not 0.0 < h <= MAX_STEP_SIZE:
                return
        except TypeError:
            return
        tables = [(ctypes.c_double * len(t))(*t) for t in self._twin._fast_tables(h)[:4]]
        self._lib.c_plant_set_tables(self._p, h, *tables)
        self._h = h

    def _python_step(self, rc, u, tau_d, h):
        """The step the C model handed back (an event) or refused, taken by the Python twin."""
        s = self._s
        self._twin.set_state({"x": list(s.x), "mode": s.mode, "u": s.u, "tau_d": s.tau_d})
        self._twin.step(u, tau_d, h)                  # raises where the C step refused
        if rc != _EVENT and not self._bitwise:
            raise _ERRORS.get(rc, StepError)(self._msg.value.decode(errors="replace"))
        self._load_twin_state()                       # the Python model's step is the physics

    @property
    def x(self):
        """State (x1, x2, x3, x4) = (theta_L, omega_L, twist, omega_m)."""
        return tuple(self._s.x)

    @property
    def mode(self):
        """Friction mode: STUCK (0), SLIP_POS (+1) or SLIP_NEG (-1)."""
        return self._s.mode

    @property
    def stuck(self):
        """True while the load is held by static friction."""
        return self._s.mode == STUCK

    @property
    def tau_f(self):
        """Friction torque acting on the load now [N.m] (:attr:`StickSlipServo.tau_f`)."""
        if self._s.mode == STUCK:
            return 0.0 - (self.params["K_G"] * self._s.x[2] + self._s.tau_d)
        return 0.0 - self._s.mode * self.params["T_c"]

    def outputs(self):
        """(theta_L, omega_L, twist, omega_m, tau_f, stuck) now."""
        return (*self._s.x, self.tau_f, self.stuck)

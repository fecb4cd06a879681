"""The closed-loop stepper's loops in C (``c_loop.c``), for loops whose models all have C twins.

:func:`qlqg.cosim.closed_loop.record_loop` hands a Jacobi or Heun loop to :func:`record_in_c` when
the plant is a :class:`~qlqg.cosim.c_plant.CPlant` that takes every step in C (not ``bitwise``)
and the controller answers ``c_model(state)`` with one of this module's models: a
:class:`CCompensator` (``controller_fmu/controller_model.c``, the native Controller.fmu's model
of Eq. (37)-(38); :class:`TwinnedCompensator` gives a Python compensator its twin) or a
:class:`CPID` (``pid_model.c``, the native ControllerPID.fmu's; Jacobi only). The loop then runs
without Python between the steps: the comparison study's 50 000 steps of a controller, and the
monolithic reference's 20 000 Heun steps of a run, cost the models' own work, not the
interpreter's (the reference of a stiff servo's six experiments: 3.4 s before, 0.4 s in C).

The numbers are the C models', within rounding of the Python twins the slow path steps (the
controllers: tests/test_native_models.py; the plant: :mod:`qlqg.cosim.c_plant`; the loops:
tests/test_c_loop.py); the coupling, the inputs' sampling and the records are
:func:`~qlqg.cosim.closed_loop.record_loop`'s. A loop a C model refuses (a bad value, a step that
cannot be computed) is answered None and taken again by the Python path, which raises (or
answers) as it always did.
"""
from __future__ import annotations

import ctypes

import numpy as np

from . import c_plant

__all__ = ["CCompensator", "CPID", "TwinnedCompensator", "available", "record_in_c"]

_COMPENSATOR, _PID = 0, 1           # c_loop.c's controller kinds
_COUPLINGS = {"jacobi": 0, "heun": 1}   # ... and couplings (gauss-seidel: the Python loop)
_MSG_LEN = 1024


def _lib():
    """The C plant's library (it holds the loop and the controllers' models), with their
    signatures set; None where it is not available."""
    lib = c_plant.library()
    if lib is None or getattr(lib, "_c_loop_ready", False):
        return lib
    d, p, i, size = ctypes.c_double, ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t
    pd = ctypes.POINTER(d)
    lib.ctrl_model_size.restype, lib.ctrl_model_size.argtypes = size, [i, i]
    lib.ctrl_init.restype = i
    lib.ctrl_init.argtypes = [p, pd, i, d, pd, pd, i, pd, pd, d, ctypes.c_char_p, size]
    lib.ctrl_set_friction_scale.restype, lib.ctrl_set_friction_scale.argtypes = i, [p, d, ctypes.c_char_p, size]
    lib.c_loop_pid_size.restype, lib.c_loop_pid_size.argtypes = size, []
    lib.pid_init.restype, lib.pid_init.argtypes = i, [p, pd, ctypes.c_char_p, size]
    lib.ctrl_n.restype, lib.ctrl_n.argtypes = i, [p]
    lib.c_loop_run.restype = i
    lib.c_loop_run.argtypes = [p, i, p, i, d, i, d, i, pd, pd, pd, pd, ctypes.POINTER(i), pd, i,
                               ctypes.c_char_p, size]
    lib._c_loop_ready = True
    return lib


def available():
    """Whether the closed-loop stepper runs loops in C here: the C library loads and ``QLQG_PLANT``
    asks for every step in C (``bitwise`` and ``python`` keep the Python loop)."""
    import os

    return os.environ.get("QLQG_PLANT", "") in ("", "c") and _lib() is not None


def _doubles(values):
    """``values`` as a contiguous float64 array (the caller keeps it while C reads it)."""
    return np.ascontiguousarray(values, dtype=np.float64)


def _ptr(a, ctype=ctypes.c_double):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


class _Model:
    """A controller's C model in storage of its own (16-byte aligned, as malloc's)."""

    kind = None

    def __init__(self, lib, size):
        self.lib = lib
        self._raw = ctypes.create_string_buffer(size + 16)
        self.ptr = ctypes.addressof(self._raw) + (-ctypes.addressof(self._raw)) % 16
        self.msg = ctypes.create_string_buffer(_MSG_LEN)

    def _check(self, rc, what):
        if rc:
            raise ValueError(f"{what}: {self.msg.value.decode(errors='replace')}")


class CCompensator(_Model):
    """``controller_model.c`` at state z = 0: the compensator of a design as the native
    Controller.fmu builds it (:func:`controller_fmu.model.compensator_from_design`'s data)."""

    kind = _COMPENSATOR

    def __init__(self, plant, G, H, table=None, linear_gain=0.0, prefilter=None, friction_scale=1.0, lib=None):
        lib = lib or _lib()
        if lib is None:
            raise RuntimeError("the C models are not available on this host (see qlqg.cosim.c_plant)")
        x, f = table if table is not None else ((), ())
        integral = prefilter is not None
        super().__init__(lib, lib.ctrl_model_size(len(x), integral))
        par, g, hh, px, pf = (_doubles(v) for v in ([plant[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")],
                                                      G, H, x, f))
        # ctrl_init copies what it keeps: the arrays need outlive the call only
        self._check(lib.ctrl_init(self.ptr, _ptr(par), int(integral), float(prefilter or 0.0), _ptr(g), _ptr(hh),
                                  len(x), _ptr(px), _ptr(pf), float(linear_gain), self.msg, _MSG_LEN),
                    "the compensator's C model")
        if friction_scale != 1.0:
            self._check(lib.ctrl_set_friction_scale(self.ptr, float(friction_scale), self.msg, _MSG_LEN),
                        "the compensator's friction scale")
        self.n = lib.ctrl_n(self.ptr)

    @classmethod
    def from_design(cls, design, kind="qlqg"):
        """The C twin of ``compensator_from_design(design, kind)`` (a parsed design.json), from the
        data the native Controller.fmu (``"qlqg"``) or ControllerLQG.fmu (``"lqg"``) carries."""
        from controller_fmu.model import design_parts, friction_scale

        parts = design_parts(design, kind)
        nl = design["qlqg_ltr"]["nonlinearity"]
        table = (nl["x"], nl["f"]) if kind == "qlqg" else None
        return cls(parts["plant"], parts["G"], parts["H"], table, design["lqg_ltr"]["linear_gain"],
                   parts["prefilter"], friction_scale(parts["T_c"], parts["T_c_model"]))


class TwinnedCompensator:
    """A :class:`controller_fmu.model.Compensator` with its C twin: ``n``, ``step`` and ``output``
    are the Python model's (the closed-loop stepper's interface); ``c_model(state)`` the
    :class:`CCompensator` of the same design at z = 0 (None from another state, or without a
    ``design``: the Python model alone)."""

    def __init__(self, comp, design=None, kind="qlqg"):
        self.comp, self._design, self._kind = comp, design, kind
        self.n = comp.n

    def step(self, state, r, y, h):
        return self.comp.step(state, r, y, h)

    def output(self, state):
        return self.comp.output(state)

    def c_model(self, state):
        if self._design is None or np.any(state):
            return None
        return CCompensator.from_design(self._design, self._kind)


class CPID(_Model):
    """``pid_model.c`` at state 0: the PID baseline of ``parameters`` (:data:`controller_fmu.pid.PARAMETERS`),
    as the native ControllerPID.fmu steps it."""

    kind = _PID

    def __init__(self, parameters, lib=None):
        from controller_fmu.pid import PARAMETERS

        lib = lib or _lib()
        if lib is None:
            raise RuntimeError("the C models are not available on this host (see qlqg.cosim.c_plant)")
        super().__init__(lib, lib.c_loop_pid_size())
        par = _doubles([parameters[k] for k in PARAMETERS])
        self._check(lib.pid_init(self.ptr, _ptr(par), self.msg, _MSG_LEN), "the PID's C model")
        self.n = 3                                       # x = (r_f, x_i, x_d)


def record_in_c(plant, controller, state, u, *, r, tau_d, h, n_steps, coupling, time_of, record_every, dtype,
                columns=(), values=None):
    """The records of :func:`~qlqg.cosim.closed_loop.record_loop`, the loop stepped in C, or None
    where it cannot be (the plant or the controller has no C twin, a coupling C does not step) or a
    C model refused a step (the Python loop then answers).

    ``plant`` is at ``t = 0`` (reset by the caller), ``u`` the controller's output there; the other
    arguments as in ``record_loop``, whose records' ``dtype`` (``time, r, y, u, x1..x4``, the
    controller's ``columns`` from ``values(state)``, ``plant_mode``) is given.
    """
    model = _c_model(controller, state)
    if (model is None or coupling not in _COUPLINGS or not isinstance(plant, c_plant.CPlant) or plant._bitwise
            or (coupling == "heun" and model.kind != _COMPENSATOR)):
        return None
    if h != plant._h:
        plant._use_step_size(h)
        if h != plant._h:                    # an invalid h: the Python path names it
            return None
    # where closed_loop samples the inputs: at t_j (jacobi), at mid-step (heun)
    mid = 0.5 * h if coupling == "heun" else None
    t_hold = [j * h if mid is None else j * h + mid for j in range(n_steps)]
    rk = _doubles([float(r(t)) for t in t_hold])
    tk = _doubles([0.0 if tau_d is None else float(tau_d(t)) for t in t_hold])
    n_rec = n_steps // record_every + 1
    nz = model.n if columns else 0
    x, uu, z = np.empty((n_rec, 4)), np.empty(n_rec), np.empty((n_rec, max(nz, 1)))
    mode = np.empty(n_rec, dtype=np.intc)
    rc = model.lib.c_loop_run(plant._p, model.kind, model.ptr, _COUPLINGS[coupling], float(u), n_steps, float(h),
                              record_every, _ptr(rk), _ptr(tk), _ptr(x), _ptr(uu), _ptr(mode, ctypes.c_int), _ptr(z),
                              nz, model.msg, _MSG_LEN)
    if rc:
        return None
    out = np.zeros(n_rec, dtype=dtype)
    t = np.array([time_of(k) for k in range(n_rec)], dtype=float)
    out["time"], out["r"] = t, [float(r(tt)) for tt in t]
    out["y"], out["u"] = x[:, 0], uu
    for i in range(4):
        out[f"x{i + 1}"] = x[:, i]
    if columns:
        as_state = (lambda row: row.copy()) if model.kind == _COMPENSATOR else tuple
        cols = np.array([list(values(as_state(row))) for row in z[:, :nz]], dtype=float).reshape(n_rec, -1)
        for i, name in enumerate(columns):
            out[name] = cols[:, i]
    out["plant_mode"] = mode
    return out


def _c_model(controller, state):
    """The controller's C model at ``state`` (its ``c_model(state)``), or None."""
    c_model = getattr(controller, "c_model", None)
    if c_model is None:
        return None
    try:
        return c_model(state)
    except (RuntimeError, ValueError):          # no library, or data the C model refuses
        return None

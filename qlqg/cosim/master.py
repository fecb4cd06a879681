"""The servo's co-simulation entry point, :func:`simulate`: the loop set up from an SSP or two FMUs.

:func:`simulate` builds the servo loop's :class:`~qlqg.cosim.system.SystemDescription`
(read from a ``.ssp`` archive, :func:`qlqg.cosim.ssp.read_ssp`, or around two FMU
files, :func:`qlqg.cosim.system.servo_system`), drives the servo's command
``Controller.r`` with r(t) (:func:`qlqg.cosim.system.servo_view`, which replaces its
bound value) and optionally the plant's disturbance ``tau_d``, and runs it with
:func:`qlqg.cosim.stepping.run_system`.

The master's other parts live beside it, and are re-exported here:

* :mod:`qlqg.cosim.stepping`: :func:`run_system`, the fixed-step loop on the exact
  grid ``t_k = t_0 + k*h`` (Jacobi or Gauss-Seidel, dependencies, the lean loop);
* :mod:`qlqg.cosim.instances`: the FMU instances (:class:`InstancePool`) and the
  routing of their FMI log messages;
* :mod:`qlqg.cosim.result`: :class:`CosimResult`, :class:`CosimError`,
  :func:`write_csv` (CSV and its JSON sidecar, partial results of a failed run);
* :mod:`qlqg.cosim.step_input`: :class:`StepInput`, the step command.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

# the names of the modules beside this one that code imports from here (re-exported)
from .instances import InstancePool, _Component, _LogSink  # noqa: F401
from .result import CosimError, CosimResult, _default_mode, partial_path, write_csv  # noqa: F401
from .ssp import read_ssp
from .step_input import StepInput
from .stepping import ALGORITHMS, FMU_CALLERS, _exchange_order, _grid, _lean_jacobi, run_system  # noqa: F401
from .system import COMMAND, Connection, SSPError, SystemDescription, servo_system, servo_view

__all__ = [
    "CosimError",
    "CosimResult",
    "StepInput",
    "run_system",
    "simulate",
    "write_csv",
    "partial_path",
    "ALGORITHMS",
]


def simulate(ssp: str | os.PathLike | None = None, *, controller: str | os.PathLike | None = None,
             plant: str | os.PathLike | None = None, step_deg: float | None = None,
             r: Callable[[float], float] | None = None, tau_d: Callable[[float], float] | None = None,
             start_time: float = 0.0, stop_time: float = 2.0, step_size: float = 1e-3,
             algorithm: str = "jacobi", parameters: Mapping[str, float] | None = None,
             ports: Mapping[str, str] | None = None,
             out: str | os.PathLike | None = None, pool: InstancePool | None = None) -> CosimResult:
    """Co-simulate the servo loop, from ``ServoLoop.ssp`` or from two FMU files.

    Parameters
    ----------
    ssp : path-like, optional
        An SSP archive written by :func:`qlqg.cosim.ssp.write_ssp` (the loop of
        :func:`qlqg.cosim.ssp.servo_system`, or any flat SSP with a system input
        ``r``); its parameter bindings are applied. Give either ``ssp`` or both
        ``controller`` and ``plant``.
    controller, plant : path-like, optional
        The compensator FMU and the plant FMU, coupled as :func:`qlqg.cosim.ssp.servo_system`.
    step_deg : float, optional
        Step command amplitude in degrees (the paper: 0.5, 5, 50), applied at
        ``t = start_time``; converted to rad. Default: the SSP's bound command
        ``Controller.r`` (what other SSP engines run), else 5 deg. Ignored if
        ``r`` is given.
    r : callable, optional
        Command r(t) in rad instead of the step (drives ``Controller.r``).
    tau_d : callable, optional
        Disturbance torque on the load tau_d(t) in N.m (drives the plant's input
        ``tau_d``, or the port ``ports["tau_d"]``); default: the plant's own value.
    start_time, stop_time, step_size, algorithm, parameters, out, pool
        As in :func:`run_system`.
    ports : mapping of str to str, optional
        The plant's port names (``{"u": "MotorTorque", "theta_L": "LoadAngle",
        "tau_d": ...}``) for a plant FMU of another tool; see :data:`qlqg.cosim.ssp.LOOP_PORTS`.

    Returns
    -------
    CosimResult
        Columns ``time, r, [tau_d,] y, u`` (rad, [N.m,] rad, N.m) then every FMU output.

    Examples
    --------
    >>> res = simulate("build/ServoLoop.ssp", step_deg=5.0)   # doctest: +SKIP
    >>> res["y"][-1] / res["r"][-1]                            # doctest: +SKIP
    """
    if (ssp is None) == (controller is None and plant is None):
        raise ValueError("give either ssp=... or both controller=... and plant=..., "
                         f"got ssp={ssp!r}, controller={controller!r}, plant={plant!r}")
    if ssp is None and (controller is None or plant is None):
        raise ValueError(f"controller and plant must both be given, got controller={controller!r}, "
                         f"plant={plant!r}")
    if step_deg is not None and r is None:
        if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float)) or not math.isfinite(step_deg):
            raise ValueError(f"step_deg must be a finite number of degrees, got {step_deg!r}")
    if r is not None and not callable(r):
        raise ValueError(f"r must be a function of time, got {r!r}")
    if tau_d is not None and not callable(tau_d):
        raise ValueError(f"tau_d must be a function of time, got {tau_d!r}")
    ports = dict(ports or {})
    tmp = None
    try:
        if ssp is not None:
            tmp = tempfile.mkdtemp(prefix="qlqg-ssp-")
            try:
                # a pooled instance outlives tmp: it gets FMU files, which the pool extracts itself
                system = read_ssp(ssp, tmp, unpack=pool is None)
                bound = system.parameters.get(COMMAND)
                system = servo_view(system)
                system = _with_disturbance(system, tau_d, ports)
            except SSPError as exc:
                err = CosimError(str(exc))
                err.result = CosimResult(data=np.zeros(0, dtype=[(c, np.float64) for c in ("time", "r", "y", "u")]),
                                         complete=False, error=str(exc), algorithm=algorithm,
                                         step_size=float(step_size), system=Path(ssp).stem)
                if out is not None:
                    write_csv(err.result, out)
                raise err from exc
        else:
            bound = None
            system = servo_view(servo_system(controller, plant, ports={k: v for k, v in ports.items()
                                                                       if k != "tau_d"}))
            system = _with_disturbance(system, tau_d, ports)
        if r is None:
            amplitude = math.radians(step_deg) if step_deg is not None else \
                (bound if bound is not None else math.radians(5.0))
            r = StepInput(amplitude, t_step=start_time)
        inputs = {"r": r}
        if tau_d is not None:
            inputs["tau_d"] = tau_d
        return run_system(system, inputs, start_time=start_time, stop_time=stop_time,
                          step_size=step_size, algorithm=algorithm, parameters=parameters, out=out,
                          pool=pool)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _with_disturbance(system: SystemDescription, tau_d, ports) -> SystemDescription:
    """``system`` with a system input ``tau_d`` driving the plant's disturbance port (if tau_d is given)."""
    if tau_d is None:
        return system
    port = ports.get("tau_d", "tau_d")
    if "Plant" not in system.components:
        raise SSPError(f"system {system.name!r} has no component 'Plant' to apply tau_d to")
    if "tau_d" in system.inputs:
        return system
    return SystemDescription(
        name=system.name, components=dict(system.components),
        connections=[*system.connections, Connection(None, "tau_d", "Plant", port)],
        inputs=[*system.inputs, "tau_d"], outputs=list(system.outputs), units=dict(system.units),
        description=system.description,
        parameters={k: v for k, v in system.parameters.items() if k != f"Plant.{port}"})

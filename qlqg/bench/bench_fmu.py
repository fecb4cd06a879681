"""Cost of one FMI ``doStep`` round trip through FMPy, and the plant/gain ratio.

A master step of an FMU is timed as a master does it: one ``fmi2SetReal`` of
the inputs, one ``fmi2DoStep`` and one ``fmi2GetReal`` of the outputs, on an
exact time grid t_k = k*h. The yardstick is the trivial pythonfmu gain FMU
(``qlqg/bench/gain_slave.py``, y = k*u) timed in the same loop, so the ratio
measures what a model and its FMI plumbing add on top of the unavoidable
FMPy/pythonfmu crossing. ``qlqg bench`` reports these numbers.
"""
from __future__ import annotations

import math
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["time_dostep", "plant_ratio", "controller_ratio", "build_gain", "GAIN_SCRIPT"]

#: The slave script of the yardstick FMU (y = k*u).
GAIN_SCRIPT = Path(__file__).resolve().parent / "gain_slave.py"


def build_gain(out_dir):
    """Build ``Gain.fmu`` (y = k*u, the benchmark yardstick) into ``out_dir``; return its path."""
    from qlqg.artefacts.build import build_fmu

    return build_fmu(GAIN_SCRIPT, out_dir, (), model_identifier="Gain", documentation=False)


class _Loop:
    """An instantiated, initialized FMU and its master loop (setReal, doStep, getReal)."""

    def __init__(self, fmu_path, inputs, outputs, h):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        if not (isinstance(h, float) and h > 0.0 and math.isfinite(h)):
            raise ValueError(f"time_dostep: h must be a finite float > 0, got {h!r}")
        fmu_path = Path(fmu_path)
        if not fmu_path.is_file():
            raise ValueError(f"time_dostep: FMU {fmu_path} does not exist")
        md = read_model_description(str(fmu_path))
        by_name = {v.name: v for v in md.modelVariables}
        for name in inputs:
            if name not in by_name or by_name[name].causality != "input":
                raise ValueError(f"time_dostep: {name!r} is not an input of {fmu_path.name}")
        if outputs is None:
            outputs = [v.name for v in md.modelVariables
                       if v.causality == "output" and v.type == "Real"]
        for name in outputs:
            if name not in by_name or by_name[name].type != "Real":
                raise ValueError(f"time_dostep: {name!r} is not a Real variable of {fmu_path.name}")
        self.vr_in = [by_name[k].valueReference for k in inputs]
        self.val_in = [float(v) for v in inputs.values()]
        self.vr_out = [by_name[k].valueReference for k in outputs]
        self.h = h
        self.k = 0
        self.unzip = extract(str(fmu_path), unzipdir=tempfile.mkdtemp(prefix="qlqg-bench-"))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        try:
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except Exception:
            self.close()
            raise

    def run(self, n):
        """Seconds per step over n steps."""
        set_real, do_step, get_real = self.fmu.setReal, self.fmu.doStep, self.fmu.getReal
        vr_in, val_in, vr_out, h = self.vr_in, self.val_in, self.vr_out, self.h
        k = self.k
        t0 = time.perf_counter()
        for _ in range(n):
            set_real(vr_in, val_in)
            do_step(k * h, h)          # exact grid t_k = k*h
            get_real(vr_out)
            k += 1
        dt = time.perf_counter() - t0
        self.k = k
        return dt / n

    def close(self):
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzip, ignore_errors=True)


def time_dostep(fmu_path, inputs, n=2000, *, outputs=None, h=1e-3, repeats=5, warmup=200):
    """Seconds per master step (setReal + doStep + getReal) of an FMU through FMPy.

    Parameters
    ----------
    fmu_path : path-like
        A co-simulation FMU.
    inputs : dict
        Input name -> value, set before every step (one ``setReal`` call).
    n : int
        Steps per timing run (> 0).
    outputs : sequence of str, optional
        Real variables read after every step (one ``getReal`` call); default:
        every Real output of the FMU.
    h : float
        Communication step (> 0); steps run on the exact grid t_k = k*h.
    repeats : int
        Timing runs; the fastest is reported (least disturbed by other load).
    warmup : int
        Untimed steps first (caches, first-call costs).

    Returns
    -------
    float
        Best seconds per step over ``repeats`` runs.

    Raises
    ------
    ValueError
        Bad arguments or unknown variable names.
    """
    if not (isinstance(n, int) and n > 0):
        raise ValueError(f"time_dostep: n must be a positive int, got {n!r}")
    if not (isinstance(repeats, int) and repeats > 0):
        raise ValueError(f"time_dostep: repeats must be a positive int, got {repeats!r}")
    loop = _Loop(fmu_path, inputs, outputs, h)
    try:
        if warmup:
            loop.run(warmup)
        return min(loop.run(n) for _ in range(repeats))
    finally:
        loop.close()


def against_gain(fmu, inputs, gain, n, repeats):
    """Seconds per step of ``fmu`` (all Real outputs read) and of the gain FMU (u = 1, y read).

    Both are loaded in this process, warmed up by 200 steps, and timed in
    ``repeats`` alternating runs of ``n`` steps (gain first); the fastest run
    of each is returned, as ``(t_fmu, t_gain)``.
    """
    g = _Loop(gain, {"u": 1.0}, ["y"], 1e-3)
    try:
        x = _Loop(fmu, inputs, None, 1e-3)
        try:
            g.run(200)
            x.run(200)
            t_gain = t_fmu = math.inf
            for _ in range(repeats):
                t_gain = min(t_gain, g.run(n))
                t_fmu = min(t_fmu, x.run(n))
        finally:
            x.close()
    finally:
        g.close()
    return t_fmu, t_gain


def plant_ratio(n=500, *, build_dir=None, plant_fmu=None, gain_fmu=None, repeats=20):
    """Ratio (Plant doStep cost) / (Gain doStep cost), both through FMPy in the same loop.

    The plant is driven with u = 0.02 N.m, tau_d = 0 (it breaks away and slips:
    the common moving case) and its five Real outputs are read each step; the
    gain gets u = 1 and y is read. Both FMUs are loaded in one process and timed
    in alternating runs of n steps; the fastest run of each is used, which
    keeps the ratio stable on a loaded machine.

    Parameters
    ----------
    n : int
        Steps per timing run.
    build_dir : path-like, optional
        Where to build the FMUs that are not given (default: a temporary directory).
    plant_fmu, gain_fmu : path-like, optional
        Already built FMUs to time.
    repeats : int
        Alternating timing runs per FMU.

    Returns
    -------
    dict
        ``{"ratio": float, "plant_s": float, "gain_s": float}`` (seconds per step).
    """
    from qlqg.artefacts.build import build_plant

    if not (isinstance(n, int) and n > 0 and isinstance(repeats, int) and repeats > 0):
        raise ValueError(f"plant_ratio: n and repeats must be positive ints, got {n!r}, {repeats!r}")
    with tempfile.TemporaryDirectory(prefix="qlqg-bench-build-") as tmp:
        out = Path(build_dir) if build_dir is not None else Path(tmp)
        plant = Path(plant_fmu) if plant_fmu is not None else build_plant(out)
        gain = Path(gain_fmu) if gain_fmu is not None else build_gain(out)
        t_plant, t_gain = against_gain(plant, {"u": 0.02, "tau_d": 0.0}, gain, n, repeats)
    return {"ratio": t_plant / t_gain, "plant_s": t_plant, "gain_s": t_gain}


def controller_ratio(n=500, *, design_path=None, build_dir=None, controller_fmu=None, gain_fmu=None,
                     repeats=20):
    """Ratio (Controller doStep cost) / (Gain doStep cost), both through FMPy in the same loop.

    The QLQG/LTR compensator gets r = 0.01 rad, y = 0 (its state moves towards the
    command: the common tracking case) and its five Real outputs (u, z[1..4]) are
    read each step; the gain gets u = 1 and y is read. Timed as in
    :func:`plant_ratio` (one process, alternating runs, fastest run of each).

    Parameters
    ----------
    n : int
        Steps per timing run.
    design_path : path-like, optional
        design.json to build ``Controller.fmu`` from when ``controller_fmu`` is not
        given (default: a fresh design by the design library).
    build_dir : path-like, optional
        Where to build the FMUs that are not given (default: a temporary directory).
    controller_fmu, gain_fmu : path-like, optional
        Already built FMUs to time (e.g. ``ControllerLQG.fmu`` for the baseline).
    repeats : int
        Alternating timing runs per FMU.

    Returns
    -------
    dict
        ``{"ratio": float, "controller_s": float, "gain_s": float}`` (seconds per step).
    """
    from qlqg.artefacts.build import build_controllers

    if not (isinstance(n, int) and n > 0 and isinstance(repeats, int) and repeats > 0):
        raise ValueError(f"controller_ratio: n and repeats must be positive ints, got {n!r}, {repeats!r}")
    with tempfile.TemporaryDirectory(prefix="qlqg-bench-build-") as tmp:
        out = Path(build_dir) if build_dir is not None else Path(tmp)
        if controller_fmu is None:
            if design_path is None:
                import design

                design_path = Path(tmp) / "design.json"
                design.write_design(design.design(specs=False), design_path)
            controller = build_controllers(design_path, out)["Controller"]
        else:
            controller = Path(controller_fmu)
        gain = Path(gain_fmu) if gain_fmu is not None else build_gain(out)
        t_ctrl, t_gain = against_gain(controller, {"r": 0.01, "y": 0.0}, gain, n, repeats)
    return {"ratio": t_ctrl / t_gain, "controller_s": t_ctrl, "gain_s": t_gain}

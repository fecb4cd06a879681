"""``qlqg bench`` measurements of the FMI 3.0 FMUs (``fmi3/`` of ``qlqg build``) against their FMI 2.0 twins.

- ``fmu.fmi3_<Name>_doStep_ratio``: one master step of ``fmi3/<Name>.fmu`` (fmi3SetFloat64
  of the inputs, fmi3DoStep, fmi3GetFloat64 of the outputs) over the same step of
  ``native/<Name>.fmu`` (fmi2SetReal, fmi2DoStep, fmi2GetReal), with the same inputs on the
  same grid, both timed in C by ``qlqg/bench/step_host.c`` (built with zig for this
  machine; the best of 10 runs of ``n`` steps in each of ``repeats`` host processes, the two
  versions alternating): the
  FMUs' own cost, which a Python loop would bury under ctypes' (~1 us per call). Bar:
  ratio <= :data:`RATIO_BAR`. The same step through FMPy's high-level methods
  (``FMU3Slave.doStep`` builds four ctypes out-arguments per call) is reported as ``fmpy_*``.

Timings are taken on a shared machine: indicative only, never asserted.
"""
from __future__ import annotations

import ctypes
import shutil
import tempfile
import time
from pathlib import Path

from qlqg.bench.registry import register

__all__ = ["RATIO_BAR", "fmi3_dostep_ratio"]

#: The bar: an FMI 3.0 master step costs at most this multiple of the FMI 2.0 one.
RATIO_BAR = 1.1
_INPUTS = {"Plant": {"u": 0.02, "tau_d": 0.0}, "Controller": {"r": 0.01, "y": 0.0},
           "ControllerLQG": {"r": 0.01, "y": 0.0}}


class _Unit:
    """One initialized instance of an FMI 2.0 or 3.0 FMU (through FMPy) and what the C host needs of it."""

    def __init__(self, fmu_path, inputs):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        md = read_model_description(str(fmu_path))
        self.v3 = md.fmiVersion.startswith("3.")
        self.dir = extract(str(fmu_path), unzipdir=tempfile.mkdtemp(prefix="qlqg-bench-"))
        by_name = {v.name: v for v in md.modelVariables}
        outs = [u.variable for u in md.outputs if u.variable.type in ("Real", "Float64")]
        n_out = sum(int(v.dimensions[0].start) if v.dimensions else 1 for v in outs)
        kw = dict(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="bench")
        self.fmu = (FMU3Slave if self.v3 else FMU2Slave)(**kw)
        if self.v3:
            self.fmu.instantiate()
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        VR = ctypes.c_uint32
        self.vr_in = (VR * len(inputs))(*[by_name[k].valueReference for k in inputs])
        self.val_in = (ctypes.c_double * len(inputs))(*[float(x) for x in inputs.values()])
        self.vr_out = (VR * len(outs))(*[v.valueReference for v in outs])
        self.val_out = (ctypes.c_double * n_out)()
        self.n_in, self.n_vr_out, self.n_out = len(inputs), len(outs), n_out
        self.inputs, self.out_vrs = inputs, [v.valueReference for v in outs]
        self.k = 0
        self.lib = Path(self.fmu.dll._name)
        self.token = md.guid

    def fmpy(self, n, h=1e-3):
        """Seconds per step of ``n`` master steps through FMPy's high-level methods."""
        vi, xi, vo = list(self.vr_in), list(self.val_in), self.out_vrs
        fmu, k = self.fmu, self.k
        t0 = time.perf_counter()
        if self.v3:
            for j in range(k, k + n):
                fmu.setFloat64(vi, xi)
                fmu.doStep(j * h, h)
                fmu.getFloat64(vo, self.n_out)
        else:
            for j in range(k, k + n):
                fmu.setReal(vi, xi)
                fmu.doStep(j * h, h)
                fmu.getReal(vo)
        self.k = k + n
        return (time.perf_counter() - t0) / n

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


_HOST = {}


def _step_host():
    """``step_host.c`` compiled once per process (zig, this machine's target)."""
    import atexit
    import subprocess

    from qlqg.cosim import zig_cc

    if "path" not in _HOST:
        here = Path(__file__).resolve().parent
        tmp = tempfile.mkdtemp(prefix="qlqg-bench-host-")
        atexit.register(shutil.rmtree, tmp, True)
        out = Path(tmp) / "step_host"
        cmd = [*zig_cc.CC, "-target", "x86_64-linux-gnu.2.17", "-std=c99", "-O2", "-Wall", "-Wextra",
               f"-I{here.parent / 'fmi'}", str(here / "step_host.c"), "-o", str(out), "-ldl"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            raise RuntimeError(f"building the bench's C host failed: {' '.join(cmd)}\n{res.stderr}")
        _HOST["path"] = out
    return _HOST["path"]


def _time_in_c(host, unit, n):
    """Seconds per master step of ``unit``'s binary, timed by the C host (best of 10 runs of ``n``: the
    minimum of short runs is the least disturbed by the other load of a shared machine)."""
    import subprocess

    res = subprocess.run([str(host), "3" if unit.v3 else "2", str(unit.lib), unit.token, str(n), "10",
                          ",".join(str(v) for v in unit.vr_in), ",".join(repr(float(x)) for x in unit.val_in),
                          ",".join(str(v) for v in unit.out_vrs), str(unit.n_out)],
                         capture_output=True, text=True, timeout=120)
    if res.returncode:
        raise RuntimeError(f"the bench's C host failed ({res.returncode}) on {unit.lib}: {res.stderr}")
    return float(res.stdout)


def fmi3_dostep_ratio(name, build=None, n=2000, repeats=5):
    """The ``fmu.fmi3_<name>_doStep_ratio`` details: FMI 3.0 / FMI 2.0 master-step cost (see the module).

    Parameters
    ----------
    name : str
        ``"Plant"``, ``"Controller"`` or ``"ControllerLQG"``.
    build : path-like, optional
        A ``qlqg build`` directory (default: the bench's own fresh build).
    n, repeats : int
        Steps per timed run, alternating runs per version (the best is kept).
    """
    if name not in _INPUTS:
        raise ValueError(f"fmi3_dostep_ratio: name must be one of {sorted(_INPUTS)}, got {name!r}")
    if build is None:
        from qlqg.bench.bench_cosim import _build

        build = _build()
    build = Path(build)
    units = {v: _Unit(build / d / f"{name}.fmu", _INPUTS[name]) for v, d in (("fmi2", "native"), ("fmi3", "fmi3"))}
    try:
        host = _step_host()
        raw = {v: [] for v in units}
        high = {v: [] for v in units}
        for _ in range(repeats):
            for v, u in units.items():
                raw[v].append(_time_in_c(host, u, n))
                high[v].append(u.fmpy(n))
        best = {v: min(t) for v, t in raw.items()}
        best_high = {v: min(t) for v, t in high.items()}
    finally:
        for u in units.values():
            u.close()
    ratio = best["fmi3"] / best["fmi2"]
    return {"ratio": round(ratio, 3), "bar": RATIO_BAR, "meets_target": bool(ratio <= RATIO_BAR),
            "fmi3_step_us": round(1e6 * best["fmi3"], 3), "fmi2_step_us": round(1e6 * best["fmi2"], 3),
            "fmpy_fmi3_step_us": round(1e6 * best_high["fmi3"], 2),
            "fmpy_fmi2_step_us": round(1e6 * best_high["fmi2"], 2)}


for _name in ("Plant", "Controller", "ControllerLQG"):
    register(f"fmu.fmi3_{_name}_doStep_ratio", max_repeat=1,
             description=f"fmi3/{_name}.fmu master step (SetFloat64+DoStep+GetFloat64, timed in C) over "
                         f"native/{_name}.fmu's FMI 2.0 step, best of 5 x 10 alternating runs of 2000; "
                         f"bar {RATIO_BAR}")(lambda _n=_name: fmi3_dostep_ratio(_n))

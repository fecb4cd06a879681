"""``qlqg bench`` measurements of the native FMUs (``native/`` of ``qlqg build``).

- ``fmu.native_<Name>_doStep``: one master step (setReal + doStep + getReal) of each
  native FMU through FMPy's FMU2Slave (:func:`qlqg.bench.bench_fmu.time_dostep`), in us.
- ``cosim.native_loop_ratio``: the 2 s co-simulation at h = 1e-3 of
  ``native/ServoLoop.ssp`` against ``ServoLoop.ssp`` by the project's master
  (``master.simulate``, SSP reading and FMU extraction included), best of 3
  alternating runs each. Bar: native <= 0.15 of the pythonfmu loop's time.
  The fixed costs of ``simulate`` (reading the SSP, extracting and instantiating the FMUs,
  removing the work directories) are reported apart (``setup_s``: a 1-step run), and the
  stepping alone (``stepping_ratio``). The native run is mostly that set-up (~6 ms here,
  against ~1 ms of stepping), which is why the set-up is made lean: only this platform's
  binaries are unzipped, straight from the SSP, and stored uncompressed in the native
  FMUs; FMPy's function table is built once (:mod:`qlqg.cosim.fmu_runtime`); the SSD schema
  is compiled once.
- ``cosim.master_overhead_per_step``: what the master adds per communication step on
  top of its FMUs: the native loop's stepping time per step (a 20 s run minus a 1-step
  run: long enough that the set-up's jitter does not swamp it) minus that of a bare loop
  making the same FMI calls (two doStep, two getReal, two setReal of the same variables)
  through the raw ctypes functions with prepared arrays.

Timings are taken on a shared machine: indicative only, never asserted.
"""
from __future__ import annotations

import time

from qlqg.bench.registry import register
from qlqg.bench.bench_cosim import _build

#: The issue's bar: the native loop takes at most this fraction of the pythonfmu loop's time.
NATIVE_LOOP_BAR = 0.15
_INPUTS = {"Plant": {"u": 0.02, "tau_d": 0.0}, "Controller": {"r": 0.01, "y": 0.0},
           "ControllerLQG": {"r": 0.01, "y": 0.0}}


def _native_dostep(name):
    from qlqg.bench.bench_fmu import time_dostep

    build = _build()
    t = time_dostep(build / "native" / f"{name}.fmu", _INPUTS[name], n=2000, repeats=3)
    return {"step_us": round(1e6 * t, 2)}


for _name in ("Plant", "Controller", "ControllerLQG"):
    register(f"fmu.native_{_name}_doStep",
             description=f"native/{_name}.fmu master step (setReal+doStep+getReal) via FMPy, best of 3 x 2000",
             max_repeat=1)(lambda _n=_name: _native_dostep(_n))


def _loop(ssp, stop_time=2.0):
    from qlqg.cosim import master

    t0 = time.perf_counter()
    master.simulate(ssp, step_deg=5.0, stop_time=stop_time, step_size=1e-3)
    return time.perf_counter() - t0


@register("cosim.native_loop_ratio", max_repeat=1,
          description="master.simulate of native/ServoLoop.ssp over ServoLoop.ssp, 5 deg, 2 s at h = 1e-3, "
                      "best of 3 alternating runs each; also the stepping alone (2 s minus a 1-step run)")
def _native_loop_ratio():
    build = _build()
    runs = {"native": ([], []), "pythonfmu": ([], [])}
    for _ in range(3):
        for kind, ssp in (("native", build / "native" / "ServoLoop.ssp"), ("pythonfmu", build / "ServoLoop.ssp")):
            runs[kind][0].append(_loop(ssp))
            runs[kind][1].append(_loop(ssp, 1e-3))
    whole = {k: min(v[0]) for k, v in runs.items()}
    setup = {k: min(v[1]) for k, v in runs.items()}
    stepping = {k: whole[k] - setup[k] for k in runs}
    ratio = whole["native"] / whole["pythonfmu"]
    return {"native_s": round(whole["native"], 4), "pythonfmu_s": round(whole["pythonfmu"], 4),
            "ratio": round(ratio, 3), "bar": NATIVE_LOOP_BAR, "meets_target": bool(ratio <= NATIVE_LOOP_BAR),
            "setup_s": {k: round(v, 4) for k, v in setup.items()},
            "stepping_ratio": round(stepping["native"] / stepping["pythonfmu"], 3),
            "stepping_us_per_step": {k: round(1e6 * v / 1999, 1) for k, v in stepping.items()}}


def _bare_loop(build, n):
    """Seconds per step of the master's FMI calls alone, on the native FMUs (ctypes, prepared arrays)."""
    import ctypes
    import shutil
    import tempfile

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    slaves, dirs = {}, []
    try:
        for name in ("Controller", "Plant"):
            path = build / "native" / f"{name}.fmu"
            md = read_model_description(str(path))
            d = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="qlqg-bench-"))
            dirs.append(d)
            s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName=name)
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            vr = {v.name: v.valueReference for v in md.modelVariables}
            outs = [v.variable.name for v in md.outputs if v.variable.type == "Real"]
            slaves[name] = (s, vr, outs)
        (c, cvr, couts), (p, pvr, pouts) = slaves["Controller"], slaves["Plant"]
        VR, D = ctypes.c_uint * 2, ctypes.c_double
        c_in, c_val = VR(cvr["r"], cvr["y"]), (D * 2)(0.0873, 0.0)
        p_in, p_val = (ctypes.c_uint * 1)(pvr["u"]), (D * 1)(0.0)
        c_out, c_res = (ctypes.c_uint * len(couts))(*[cvr[o] for o in couts]), (D * len(couts))()
        p_out, p_res = (ctypes.c_uint * len(pouts))(*[pvr[o] for o in pouts]), (D * len(pouts))()
        cs, ps = c._functions["fmi2SetReal"], p._functions["fmi2SetReal"]      # raw ctypes functions
        cg, pg = c._functions["fmi2GetReal"], p._functions["fmi2GetReal"]
        cd, pd = c._functions["fmi2DoStep"], p._functions["fmi2DoStep"]
        ci, pi_ = c.component, p.component
        nc, np_ = len(couts), len(pouts)
        h = 1e-3
        t0 = time.perf_counter()
        for k in range(n):
            t = k * h
            cd(ci, t, h, 1)
            pd(pi_, t, h, 1)
            cg(ci, c_out, nc, c_res)
            pg(pi_, p_out, np_, p_res)
            c_val[1] = p_res[0]
            p_val[0] = c_res[0]
            cs(ci, c_in, 2, c_val)
            ps(pi_, p_in, 1, p_val)
        return (time.perf_counter() - t0) / n
    finally:
        for s, _vr, _o in slaves.values():
            s.terminate()
            s.freeInstance()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


@register("cosim.master_overhead_per_step", max_repeat=1,
          description="master.simulate of native/ServoLoop.ssp per step (20 s run minus 1-step run), minus a "
                      "bare ctypes loop of the same FMI calls on the same FMUs (us)")
def _master_overhead():
    build = _build()
    ssp = build / "native" / "ServoLoop.ssp"
    loop = (min(_loop(ssp, 20.0) for _ in range(3)) - min(_loop(ssp, 1e-3) for _ in range(3))) / 19999
    bare = min(_bare_loop(build, 2000) for _ in range(3))
    from qlqg.cosim.lean_loop import library
    if library() is not None:
        # the master steps these FMUs in C (qlqg.cosim.lean_loop): its whole step, FMI calls included,
        # costs less than the same calls made from Python, so "master minus bare" is no overhead
        return {"loop": "C (qlqg/cosim/lean_loop.c)", "master_step_us": round(1e6 * loop, 2),
                "bare_python_fmi_calls_us": round(1e6 * bare, 2)}
    return {"loop": "Python", "master_step_us": round(1e6 * loop, 2), "bare_fmi_calls_us": round(1e6 * bare, 2),
            "master_overhead_us": round(1e6 * (loop - bare), 2)}

"""``qlqg bench`` measurements of the FMUs, the co-simulation and the sweep.

Registered into :data:`qlqg.bench.command.MEASUREMENTS` when :mod:`qlqg.bench.command` is
imported. The runner times each function (minimum over repeats after one
untimed warm-up call); what a ratio or a throughput needs besides that time
is in the function's details.

- ``fmu.<Name>_doStep_ratio``: one master step (setReal + doStep + getReal)
  of the Plant, Controller (QLQG/LTR) and ControllerLQG FMUs through FMPy,
  as a ratio to the trivial pythonfmu Gain FMU in the same loop
  (:func:`qlqg.bench.bench_fmu.against_gain`, best of 3 alternating runs per call).
  Targets: Plant <= 2x, Controller and ControllerLQG <= 3x.
- ``cosim.loop_2s``: one co-simulation of the built FMUs by the project's
  master, 2 s at h = 1e-3 (FMU extraction, instantiation and freeing
  included). Target: <= 0.2 s, i.e. 0.1 s of wall time per simulated second.
- ``sweep.cases_<n>_worker(s)``: the default sweep (20 amplitudes x 2
  controllers = 40 cases, nominal plant, 2 s each) on a LocalCluster of 1 and
  of 2 worker processes. The runner's warm-up call starts the cluster and
  runs one case per worker (imports, FMUs written to the workers); the timed
  call runs the 40 cases into a fresh CSV. Target: 2 workers >= 1.7x the
  cases/s of 1 worker.

All of them use FMUs built once per process, from a fresh design, into a
temporary directory (build time is not measured here).
"""
from __future__ import annotations

import atexit
import math
import os
import tempfile
import time
from pathlib import Path

from qlqg.bench.registry import register

#: Targets of the issue.
COSIM_BAR_S = 0.2         # 2 s simulated at h = 1e-3
SPEEDUP_TARGET = 1.7      # 2 workers over 1, >= 40 cases
#: doStep cost through FMPy over the trivial Gain FMU's: what a model and its FMI plumbing add.
RATIO_TARGETS = {"Plant": 2.0, "Controller": 3.0, "ControllerLQG": 3.0}

_STATE = {}


def _build():
    """FMUs (and the Gain yardstick) built once per process into a temporary directory."""
    if "build" not in _STATE:
        import design

        from qlqg.bench.bench_fmu import build_gain
        from qlqg.artefacts.pipeline import build_all

        tmp = tempfile.TemporaryDirectory(prefix="qlqg-bench-")
        atexit.register(tmp.cleanup)
        out = Path(tmp.name)
        design.write_design(design.design(), out / "design.json")
        build_all(out / "design.json", out)
        build_gain(out)
        _STATE["tmp"] = tmp
        _STATE["build"] = out
    return _STATE["build"]


# ------------------------------------------------------------------ doStep ratios
_DOSTEP_INPUTS = {
    # The plant driven so that it breaks away and slips (the common moving case);
    # the compensators tracking a command with y = 0 (their state keeps moving).
    "Plant": {"u": 0.02, "tau_d": 0.0},
    "Controller": {"r": 0.01, "y": 0.0},
    "ControllerLQG": {"r": 0.01, "y": 0.0},
}


def _dostep_ratio(name, n=1000, repeats=3):
    from qlqg.bench.bench_fmu import against_gain

    build = _build()
    t_fmu, t_gain = against_gain(build / f"{name}.fmu", _DOSTEP_INPUTS[name], build / "Gain.fmu",
                                 n, repeats)
    ratio = t_fmu / t_gain
    return {"ratio": round(ratio, 2), "target": RATIO_TARGETS[name],
            "meets_target": bool(ratio <= RATIO_TARGETS[name]),
            "step_us": round(1e6 * t_fmu, 1), "gain_step_us": round(1e6 * t_gain, 1)}


for _name in ("Plant", "Controller", "ControllerLQG"):
    register(f"fmu.{_name}_doStep_ratio",
             description=f"{_name}.fmu master step (setReal+doStep+getReal) via FMPy / Gain.fmu's, "
                         f"best of 3 alternating runs of 1000 steps")(lambda _n=_name: _dostep_ratio(_n))


# ------------------------------------------------------------------ co-simulation
@register("cosim.loop_2s", bar_s=COSIM_BAR_S,
          description="master.simulate of Controller.fmu + Plant.fmu, 5 deg step, 2 s at h = 1e-3")
def _loop_2s():
    from qlqg.cosim import master

    build = _build()
    t0 = time.perf_counter()
    res = master.simulate(controller=build / "Controller.fmu", plant=build / "Plant.fmu",
                          step_deg=5.0, stop_time=2.0, step_size=1e-3)
    wall = time.perf_counter() - t0
    return {"steps": len(res.data) - 1, "wall_per_simulated_s": round(wall / 2.0, 4)}


# ------------------------------------------------------------------ sweep throughput
def _cluster(n):
    """A LocalCluster of ``n`` worker processes, kept for the measurement's calls;
    the cluster of another worker count is closed first (they would share the cores)."""
    from distributed import Client, LocalCluster

    cur = _STATE.get("cluster")
    if cur is not None and cur[0] == n:
        return cur[1], cur[2]
    _close_cluster()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, host="127.0.0.1")
    client = Client(cluster)
    _STATE["cluster"] = (n, cluster, client)
    return cluster, client


def _close_cluster():
    cur = _STATE.pop("cluster", None)
    if cur is not None:
        cur[2].close()
        cur[1].close()


atexit.register(_close_cluster)


def _sweep(n_workers):
    import numpy as np

    from qlqg.studies.sweep.sweep import build_cases, load_fmus, run_cases

    build = _build()
    bundle = load_fmus(build, ("qlqg", "lqg"))
    cases = build_cases(bundle)                     # the default sweep: 40 cases
    key = f"swept_{n_workers}"
    fresh = key not in _STATE
    _, client = _cluster(n_workers)
    tmp = Path(_STATE["tmp"].name)
    if fresh:
        # the runner's untimed warm-up: one case per worker
        run_cases(bundle, cases[:n_workers], tmp / f"warm{n_workers}.csv", client=client,
                  progress=False)
        _STATE[key] = None
        return {"cases": n_workers, "note": "warm-up"}
    out = tmp / f"sweep{n_workers}_{time.monotonic_ns()}.csv"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    t0 = time.perf_counter()
    s = run_cases(bundle, cases, out, client=client, progress=False)
    wall = time.perf_counter() - t0
    rate = len(cases) / wall
    _STATE[key] = rate
    # busy: share of the workers' wall time spent inside cases (the rest is the
    # engine: scheduling, transfers, result writing); with busy close to 1, a
    # speed-up below the worker count means the cores were not free (see load).
    busy = float(np.nansum(s.table["wall_time_s"])) / (wall * n_workers)
    details = {"cases": len(cases), "workers": n_workers, "cases_per_s": round(rate, 2),
               "failed": s.n_failed, "busy": round(busy, 2), "loadavg_before": round(load, 2)}
    one = _STATE.get("swept_1")
    if n_workers > 1 and one:
        speedup = rate / one
        details.update(speedup=round(speedup, 2), target=SPEEDUP_TARGET,
                       meets_target=bool(len(cases) >= 40 and speedup >= SPEEDUP_TARGET))
    return details


@register("sweep.cases_1_worker", max_repeat=1,
          description="default sweep, 40 cases x 2 s, LocalCluster 1 worker (cluster start untimed)")
def _sweep_1():
    return _sweep(1)


@register("sweep.cases_2_workers", max_repeat=1,
          description="default sweep, 40 cases x 2 s, LocalCluster 2 workers; speed-up over 1 worker")
def _sweep_2():
    return _sweep(2)

"""One case of a sweep, as a worker runs it: the co-simulation, its metrics and its result row."""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import math
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studies.sweep.cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS
from studies.sweep.columns import METRIC_COLUMNS, RESULT_COLUMNS, TRACE_COLUMNS


def simulate_case(case, fmu_paths, pool=None, save_traces=0):
    """Run one case with the project's master and compute its step metrics.

    The plant variation is set through the plant FMU's parameters
    (``Plant.T_c`` etc.) before initialization; the command is a step of
    ``amplitude_deg`` at t = 0.

    Parameters
    ----------
    case : dict
        :meth:`studies.sweep.cases.Case.as_dict`.
    fmu_paths : dict
        FMU file name -> local path.
    pool : cosim.master.InstancePool, optional
        Reuse the FMU instances of this pool (reset between cases).
    save_traces : int
        If > 0, also return every ``save_traces``-th sample of t, y and u.

    Returns
    -------
    dict
        ``overshoot_pct``, ``settling_time_s``, ``steady_state_error``, ``iae_s``
        (and ``trace_t``, ``trace_y``, ``trace_u`` as float arrays with ``save_traces``).

    Raises
    ------
    cosim.master.CosimError
        If the co-simulation fails (the caller records it as a failed case).
    """
    from cosim import master

    controller_fmu = fmu_paths[CONTROLLERS[case["controller"]][1]]
    res = master.simulate(controller=controller_fmu, plant=fmu_paths[PLANT_FMU],
                          step_deg=float(case["amplitude_deg"]),
                          stop_time=float(case["stop_time"]), step_size=float(case["step_size"]),
                          parameters={f"Plant.{k}": float(v) for k, v in case["plant"].items()},
                          pool=pool)
    t, r, y = res["time"], res["r"], res["y"]
    if not np.all(np.isfinite(y)):
        raise FloatingPointError("the co-simulated output y is not finite")
    metrics = step_metrics(t, r, y)
    metrics["iae_s"] = iae_normalized(t, r, y)
    if save_traces:
        every = slice(None, None, int(save_traces))
        metrics.update(trace_t=t[every].copy(), trace_y=y[every].copy(), trace_u=res["u"][every].copy())
    return metrics


def step_metrics(t, r, y):
    """Overshoot [%], 2% settling time [s], steady-state error of a step response.

    The definitions of :func:`cosim.metrics.step_metrics` (the report's),
    except that a response not settled by the end of the run has settling time
    ``inf`` (longer than the run) instead of NaN, so that NaN in a result
    always means "no value" (a failed case).
    """
    from cosim.metrics import step_metrics

    m = step_metrics(t, r, y)
    settling = m["settling_time_s"]
    return {
        "overshoot_pct": float(m["overshoot_pct"]),
        "settling_time_s": math.inf if math.isnan(settling) else float(settling),
        "steady_state_error": float(m["steady_state_error"]),
    }


def iae_normalized(t, r, y):
    """Integral of the absolute error of the normalized response, int |1 - y/r| dt [s].

    Normalized by the step amplitude so that cases of different amplitudes
    compare (a 0.5 deg and a 50 deg step with the same shape have the same IAE).
    Trapezoidal rule on the communication grid.
    """
    t, r, y = (np.asarray(a, dtype=float) for a in (t, r, y))
    amplitude = float(r[-1])
    if amplitude == 0.0:
        raise ValueError("IAE: the command r is 0 at the end; cannot normalize")
    e = np.abs(r - y) / abs(amplitude)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)))


def _row_of(case, status, error="", metrics=None, wall=float("nan"), worker=""):
    row = {
        "case_id": case["case_id"], "controller": case["controller"],
        "amplitude_deg": case["amplitude_deg"], "sample": case["sample"],
        **{p: case["plant"].get(p, float("nan")) for p in PLANT_PARAMETERS},
        "stop_time": case["stop_time"], "step_size": case["step_size"],
        "status": status, "error": error, "wall_time_s": wall, "worker": worker,
        "fmus": case.get("fmus", ""), "design": case.get("design", ""),
        "plant_sha256": case.get("plant_sha256", ""),
        "controller_sha256": case.get("controller_sha256", ""),
    }
    for m in METRIC_COLUMNS:
        row[m] = (metrics or {}).get(m, float("nan"))
    return row


def _error_text(exc):
    text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())[:2000]   # one CSV line, bounded


def run_case(case, fmu_paths, pool=None, save_traces=0):
    """One case as a result row; an exception becomes ``status = failed`` with its error.

    ``pool`` and ``save_traces`` as in :func:`simulate_case`; the traces go into the
    row as ``trace_t``, ``trace_y``, ``trace_u`` (written by a Parquet result only).
    """
    t0 = time.perf_counter()
    try:
        metrics = simulate_case(case, fmu_paths, pool=pool, save_traces=save_traces)
        bad = [k for k in METRIC_COLUMNS if not isinstance(metrics[k], float) or math.isnan(metrics[k])]
        if bad:
            raise FloatingPointError(f"metric(s) {', '.join(bad)} are NaN")
        row = _row_of(case, "ok", metrics=metrics, wall=time.perf_counter() - t0,
                      worker=_worker_id())
        for k in TRACE_COLUMNS:
            if k in metrics:
                row[k] = metrics[k]
        return row
    except Exception as exc:   # noqa: BLE001 - a failed case is data, not a crash
        return _row_of(case, "failed", error=_error_text(exc), wall=time.perf_counter() - t0,
                       worker=_worker_id())


def _worker_id():
    """``host:pid`` of the process running a case (recorded in the ``worker`` column)."""
    return f"{socket.gethostname()}:{os.getpid()}"

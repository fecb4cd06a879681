"""One case of a sweep, as a worker runs it: the co-simulation, its metrics and its result row."""
from __future__ import annotations

import math
import os
import socket
import time

import numpy as np

from qlqg.cosim.metrics import OK, diverged
from qlqg.studies.sweep.cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS
from qlqg.studies.sweep.columns import FAILED, METRIC_COLUMNS, TRACE_COLUMNS


def simulate_case(case, fmu_paths, pool=None, save_traces=0):
    """Run one case with the project's master and compute its step metrics.

    The plant variation is set through the plant FMU's parameters
    (``Plant.T_c`` etc.) before initialization; the command is a step of
    ``amplitude_deg`` at t = 0.

    Parameters
    ----------
    case : dict
        :meth:`qlqg.studies.sweep.cases.Case.as_dict`.
    fmu_paths : dict
        FMU file name -> local path.
    pool : qlqg.cosim.master.InstancePool, optional
        Reuse the FMU instances of this pool (reset between cases).
    save_traces : int
        If > 0, also return every ``save_traces``-th sample of t, y and u.

    Returns
    -------
    dict
        :func:`case_metrics` (``status``, ``overshoot_pct``, ``settling_time_s``,
        ``steady_state_error``, ``iae_s``), and ``trace_t``, ``trace_y``, ``trace_u`` as
        float arrays with ``save_traces``; ``error`` names the failure of a run that stopped
        after its response had diverged.

    Raises
    ------
    qlqg.cosim.master.CosimError
        If the co-simulation fails before its response diverged (the caller records it as a
        failed case).
    """
    from qlqg.cosim import master

    controller_fmu = fmu_paths[CONTROLLERS[case["controller"]][1]]
    try:
        res = master.simulate(controller=controller_fmu, plant=fmu_paths[PLANT_FMU],
                              step_deg=float(case["amplitude_deg"]),
                              stop_time=float(case["stop_time"]), step_size=float(case["step_size"]),
                              parameters={f"Plant.{k}": float(v) for k, v in case["plant"].items()},
                              pool=pool)
        error = ""
    except master.CosimError as exc:
        # an FMU that refuses the huge values of a response already diverged: the case diverged
        res, error = exc.result, _error_text(exc)
        if res is None or len(res["time"]) < 2 or not diverged(res["r"], res["y"]):
            raise
    t, r, y = res["time"], res["r"], res["y"]
    metrics = case_metrics(t, r, y)
    if error:
        metrics["error"] = f"stopped after the response diverged: {error}"
    if save_traces:
        every = slice(None, None, int(save_traces))
        metrics.update(trace_t=t[every].copy(), trace_y=y[every].copy(), trace_u=res["u"][every].copy())
    return metrics


def case_metrics(t, r, y):
    """The status and the metric columns of one case from its step response.

    The definitions of :func:`qlqg.cosim.metrics.step_metrics` (the report's) and one
    convention everywhere: a response not settled by the end of the run has settling time
    NaN ("not settled": an empty CSV cell, null in Parquet); a diverged response has status
    ``"diverged"`` and every metric NaN (never data for a figure or a verdict).

    Parameters
    ----------
    t, r, y : array_like
        Time [s], command and output [rad] of the co-simulation.

    Returns
    -------
    dict
        ``status`` (``"ok"`` or ``"diverged"``), ``overshoot_pct``, ``settling_time_s``,
        ``steady_state_error``, ``iae_s`` (:func:`iae_normalized`).
    """
    from qlqg.cosim.metrics import step_metrics

    m = step_metrics(t, r, y)
    out = {k: float(m[k]) for k in ("overshoot_pct", "settling_time_s", "steady_state_error")}
    out["iae_s"] = iae_normalized(t, r, y) if m["status"] == OK else math.nan
    out["status"] = m["status"]
    return out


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
    """One case as a result row: ``status`` ``ok`` or ``diverged`` (:func:`case_metrics`), or
    ``failed`` with its error when the case could not run (an exception becomes that row).

    ``pool`` and ``save_traces`` as in :func:`simulate_case`; the traces go into the
    row as ``trace_t``, ``trace_y``, ``trace_u`` (written by a Parquet result only).
    """
    t0 = time.perf_counter()
    try:
        metrics = simulate_case(case, fmu_paths, pool=pool, save_traces=save_traces)
        status = metrics["status"]
        if status == OK:
            # an ok response has every metric but the settling time (NaN: not settled)
            bad = [k for k in METRIC_COLUMNS if k != "settling_time_s" and not math.isfinite(metrics[k])]
            if bad:
                raise FloatingPointError(f"metric(s) {', '.join(bad)} of a response that did not "
                                         f"diverge are not finite")
        row = _row_of(case, status, error=metrics.get("error", ""), metrics=metrics,
                      wall=time.perf_counter() - t0, worker=_worker_id())
        for k in TRACE_COLUMNS:
            if k in metrics:
                row[k] = metrics[k]
        return row
    except Exception as exc:   # noqa: BLE001 - a failed case is data, not a crash
        return _row_of(case, FAILED, error=_error_text(exc), wall=time.perf_counter() - t0,
                       worker=_worker_id())


def _worker_id():
    """``host:pid`` of the process running a case (recorded in the ``worker`` column)."""
    return f"{socket.gethostname()}:{os.getpid()}"

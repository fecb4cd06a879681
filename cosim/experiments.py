"""The paper's time-domain experiments (section 4, Fig. 8 and Fig. 13) and step metrics.

Six experiments: steps of 0.5, 5 and 50 degrees (the paper's operating range
0.5 deg < r < 50 deg, section 5) with each compensator, LQG/LTR
(``ServoLoopLQG.ssp``) and QLQG/LTR (``ServoLoop.ssp``), 2 s each,
co-simulated by :mod:`cosim.master` on the built artefacts.

Step metrics (:func:`step_metrics`) are computed from the normalized response
y(t)/r with python-control's ``step_info`` on the data, with the final value
fixed to the command (``final_output=1``), so that a steady-state error shows:

overshoot [%]
    ``100 * max(0, max_t y/r - 1)``.
2% settling time [s]
    The first time after which ``|y/r - 1| < 0.02`` for the rest of the run;
    NaN ("not settled") if the response is still outside the band at 2 s.
steady-state error [-]
    ``1 - y(t_end)/r`` at the end of the run (t_end = 2 s).
10-90% rise time [s]
    From ``step_info`` with the same final value (NaN if 0.9 is never reached).
settling time to own final value [s]
    The 2% settling time relative to ``y(t_end)/r`` instead of 1, which
    measures how fast a response with a steady-state error comes to rest.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "AMPLITUDES_DEG",
    "CONTROLLERS",
    "Experiment",
    "step_metrics",
    "run_experiment",
    "run_experiments",
    "SETTLING_THRESHOLD",
]

#: Step amplitudes [deg]: small, medium and large input of the paper's range.
AMPLITUDES_DEG = (0.5, 5.0, 50.0)

#: Controller key -> (label, compensator FMU, SSP system) as written by ``qlqg build``.
CONTROLLERS = {
    "lqg": ("LQG/LTR", "ControllerLQG.fmu", "ServoLoopLQG.ssp"),
    "qlqg": ("QLQG/LTR", "Controller.fmu", "ServoLoop.ssp"),
}

#: Band of the settling time (2 %).
SETTLING_THRESHOLD = 0.02


def step_metrics(t, r, y, threshold: float = SETTLING_THRESHOLD) -> dict[str, float]:
    """Step-response metrics of the normalized response y/r (definitions in the module doc).

    Parameters
    ----------
    t : array_like
        Time [s], strictly increasing.
    r : array_like or float
        The step command [rad]; its final value normalizes y (must be non-zero).
    y : array_like
        The response [rad], same length as ``t``.
    threshold : float
        Settling band, relative (default 0.02).

    Returns
    -------
    dict
        ``overshoot_pct``, ``settling_time_s`` (NaN if not settled),
        ``steady_state_error``, ``rise_time_s``, ``settling_time_own_s``,
        ``peak`` (max y/r), ``final`` (y(t_end)/r).

    Raises
    ------
    ValueError
        For mismatched lengths, non-finite data, a zero command or a bad threshold.
    """
    import control

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r_arr = np.broadcast_to(np.asarray(r, dtype=float), t.shape) if np.ndim(r) == 0 else np.asarray(r, float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if y.shape != t.shape or r_arr.shape != t.shape:
        raise ValueError(f"t, r and y must have the same length, got {t.shape}, {r_arr.shape}, {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.isfinite(r_arr))):
        raise ValueError("t, r and y must be finite (the response contains NaN or inf)")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if not (0 < threshold < 1):
        raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
    amplitude = float(r_arr[-1])
    if amplitude == 0.0:
        raise ValueError("the command r is 0 at the end of the run; cannot normalize y/r")
    yn = y / amplitude
    final = float(yn[-1])

    def info(yfinal):
        # step_info locates the 10 % and 90 % rise points first and fails if the
        # data never reach them (a response with a large steady-state error);
        # the rise limits do not enter overshoot or settling time, so fall back
        # to limits that exist and report the rise time as NaN.
        peak = float(np.max(yn / yfinal))
        limits = (0.1, 0.9) if peak >= 0.9 and np.max(yn[:1] / yfinal) < 0.1 else (0.0, 0.0)
        if np.max(yn / yfinal) < 0.0:
            return {"Overshoot": 0.0, "SettlingTime": math.nan, "RiseTime": math.nan}
        d = control.step_info(yn, timepts=t, final_output=yfinal, SettlingTimeThreshold=threshold,
                              RiseTimeLimits=limits)
        if limits == (0.0, 0.0):
            d["RiseTime"] = math.nan
        return d

    cmd = info(1.0)
    own = info(final) if final > 0 else {"SettlingTime": math.nan}
    return {
        "overshoot_pct": float(cmd["Overshoot"]),
        "settling_time_s": float(cmd["SettlingTime"]),
        "steady_state_error": 1.0 - final,
        "rise_time_s": float(cmd["RiseTime"]),
        "settling_time_own_s": float(own["SettlingTime"]),
        "peak": float(np.max(yn)),
        "final": final,
    }


@dataclass
class Experiment:
    """One step experiment: which loop, which amplitude, the result and its metrics."""

    controller: str
    amplitude_deg: float
    time: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    metrics: dict[str, float]
    csv: Path | None = None
    wall_time_s: float = math.nan
    extra: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return CONTROLLERS[self.controller][0]

    @property
    def name(self) -> str:
        return f"{self.controller}_{self.amplitude_deg:g}deg"


def run_experiment(build_dir: str | os.PathLike, controller: str, amplitude_deg: float, *,
                   stop_time: float = 2.0, step_size: float = 1e-3, algorithm: str = "jacobi",
                   out_dir: str | os.PathLike | None = None) -> Experiment:
    """Co-simulate one step experiment on the built SSP of ``controller``.

    Parameters
    ----------
    build_dir : path-like
        Directory written by ``qlqg build`` (holds ``ServoLoop.ssp``, ``ServoLoopLQG.ssp``).
    controller : {"lqg", "qlqg"}
    amplitude_deg : float
        Step amplitude [deg] (> 0).
    stop_time, step_size, algorithm
        As in :func:`cosim.master.simulate`.
    out_dir : path-like, optional
        Write the co-simulation CSV as ``<out_dir>/<controller>_<A>deg.csv``.
    """
    import time as _time
    from .master import simulate

    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    if isinstance(amplitude_deg, bool) or not isinstance(amplitude_deg, (int, float)) \
            or not math.isfinite(amplitude_deg) or amplitude_deg <= 0:
        raise ValueError(f"amplitude_deg must be a positive number, got {amplitude_deg!r}")
    ssp = Path(build_dir) / CONTROLLERS[controller][2]
    csv = None if out_dir is None else Path(out_dir) / f"{controller}_{amplitude_deg:g}deg.csv"
    t0 = _time.perf_counter()
    res = simulate(ssp, step_deg=float(amplitude_deg), stop_time=stop_time, step_size=step_size,
                   algorithm=algorithm, out=csv)
    wall = _time.perf_counter() - t0
    metrics = step_metrics(res["time"], res["r"], res["y"])
    return Experiment(controller=controller, amplitude_deg=float(amplitude_deg), time=res["time"].copy(),
                      r=res["r"].copy(), y=res["y"].copy(), u=res["u"].copy(), metrics=metrics,
                      csv=csv, wall_time_s=wall)


def run_experiments(build_dir: str | os.PathLike, *, amplitudes_deg: Sequence[float] = AMPLITUDES_DEG,
                    controllers: Sequence[str] = ("lqg", "qlqg"), stop_time: float = 2.0,
                    step_size: float = 1e-3, algorithm: str = "jacobi",
                    out_dir: str | os.PathLike | None = None,
                    progress: Callable[[str], None] | None = None) -> list[Experiment]:
    """Run the paper's six step experiments (amplitudes x controllers).

    Parameters
    ----------
    build_dir : path-like
        Directory written by ``qlqg build``.
    amplitudes_deg : sequence of float
        Default: 0.5, 5, 50 deg.
    controllers : sequence of {"lqg", "qlqg"}
    out_dir : path-like, optional
        Where the per-experiment CSVs go.
    progress : callable, optional
        Called with one line of text per finished experiment.

    Returns
    -------
    list of Experiment
        In the order controllers x amplitudes.
    """
    out = []
    for c in controllers:
        for a in amplitudes_deg:
            e = run_experiment(build_dir, c, a, stop_time=stop_time, step_size=step_size,
                               algorithm=algorithm, out_dir=out_dir)
            out.append(e)
            if progress is not None:
                m = e.metrics
                st = "not settled" if math.isnan(m["settling_time_s"]) else f"{m['settling_time_s']:.3f} s"
                progress(f"{e.label:8s} {a:5g} deg: overshoot {m['overshoot_pct']:.2f} %, "
                         f"settling {st}, steady-state error {100 * m['steady_state_error']:+.2f} % "
                         f"({e.wall_time_s:.2f} s)")
    return out

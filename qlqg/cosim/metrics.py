"""Step-response metrics of a co-simulated step (overshoot, settling, steady-state error, rise).

The metrics are computed from the normalized response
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

status
    ``"ok"``, or ``"diverged"`` (:func:`diverged`: non-finite, or growing away
    from the command): a diverged run is a result called "diverged", never data
    for a verdict, so its numeric metrics are all NaN and every consumer that
    turns metrics into words checks ``status`` first (:data:`DIVERGED`).

"Not settled", one convention everywhere: a settling time of a step that does
not settle (and any metric of a diverged run) is NaN in the Python API, ``null``
in JSON and Parquet, and an empty cell in CSV.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["SETTLING_THRESHOLD", "DIVERGED", "OK", "step_metrics", "diverged", "diverged_metrics"]

#: Band of the settling time (2 %).
SETTLING_THRESHOLD = 0.02

#: The status of a run that finished as a servo response, and of one that diverged.
OK, DIVERGED = "ok", "diverged"

#: The numeric step metrics (all NaN for a diverged run).
_NUMERIC = ("overshoot_pct", "settling_time_s", "steady_state_error", "rise_time_s", "settling_time_own_s",
            "peak", "final")


def diverged(r, y, factor=10.0, unstable=False):
    """Whether a step response diverged: non-finite, ``|y|`` beyond ``factor * max|r|``, or an error
    ``|y - r|`` that grew away in the run's last half.

    What "grew away" takes depends on what is known of the loop. Unmistakable growth by default:
    an error in the last half above ``factor`` times both ``max|r|`` and the error of the run's
    second quarter (a response still on its way to a far rest at the end, a load pushed past its
    target by a disturbance whose error doubled in the last half, is no divergence: its numbers
    are measured and shown as they are). With ``unstable`` (the run's own loop predicted unstable
    at its step, :func:`qlqg.cosim.stability.check_step`), growth confirms the prediction: an error
    above ``max|r|`` that more than doubled over the last half (four steps of a loop of spectral
    radius 2 at h = 0.5 s).

    Parameters
    ----------
    r, y : array_like
        Command and output of a co-simulation.
    factor : float
        The bound on ``|y|`` and the default growth, relative to ``max|r|``.
    unstable : bool
        The run's linearized loop is unstable at its step.
    """
    r, y = np.asarray(r, float), np.asarray(y, float)
    if len(y) == 0:
        return False
    if not np.all(np.isfinite(y)):
        return True
    scale = max(float(np.max(np.abs(r))), 1e-12)
    if float(np.max(np.abs(y))) > factor * scale:
        return True
    e = np.abs(y - r)
    half = len(e) // 2
    if half < 2:
        return False
    early, late = float(np.max(e[half // 2:half])), float(np.max(e[half:]))
    if unstable:
        return bool(late > scale and late > 2.0 * early)
    return bool(late > factor * max(early, scale))


def diverged_metrics() -> dict:
    """The metrics of a diverged run: ``status = "diverged"`` and every number NaN."""
    return {**{k: math.nan for k in _NUMERIC}, "status": DIVERGED}


def step_metrics(t, r, y, threshold: float = SETTLING_THRESHOLD, unstable: bool = False) -> dict[str, float]:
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
    unstable : bool
        The run's loop is predicted unstable at its step (:func:`diverged`).

    Returns
    -------
    dict
        ``overshoot_pct``, ``settling_time_s`` (NaN if not settled),
        ``steady_state_error``, ``rise_time_s``, ``settling_time_own_s``,
        ``peak`` (max y/r), ``final`` (y(t_end)/r), and ``status``: ``"ok"``, or
        ``"diverged"`` (:func:`diverged`) with every number NaN (:func:`diverged_metrics`).

    Raises
    ------
    ValueError
        For mismatched lengths, non-finite time or command, a zero command or a bad threshold.
    """
    import control

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r_arr = np.broadcast_to(np.asarray(r, dtype=float), t.shape) if np.ndim(r) == 0 else np.asarray(r, float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if y.shape != t.shape or r_arr.shape != t.shape:
        raise ValueError(f"t, r and y must have the same length, got {t.shape}, {r_arr.shape}, {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r_arr))):
        raise ValueError("t and r must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if not (0 < threshold < 1):
        raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
    amplitude = float(r_arr[-1])
    if amplitude == 0.0:
        raise ValueError("the command r is 0 at the end of the run; cannot normalize y/r")
    if diverged(r_arr, y, unstable=unstable):
        return diverged_metrics()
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
        "status": OK,
    }

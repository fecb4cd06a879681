"""Beyond the paper: up to four controllers of the same servo in four experiments.

Controllers (:func:`controllers`):

* ``lqg``: the LQG/LTR compensator (section 4.1), the paper's baseline;
* ``qlqg``: the QLQG/LTR compensator (Fig. 11), the paper's design;
* ``qlqg_integral``: QLQG/LTR with integral action (:mod:`design.integral`);
* ``pid``: the practitioner's PID with Coulomb friction feed-forward (:mod:`design.pid`),
  tuned to the QLQG/LTR loop's crossover.

Experiments (:func:`comparison_study`), all on the design's stick-slip plant
(:class:`plant_fmu.model.StickSlipServo`):

* steps of 0.5, 5 and 50 deg for 3 s: steady-state error ``1 - y(3 s)/r``, overshoot, 2 %
  settling, peak torque, ``max |y/r - 1|`` over the last second, and hunting: the load's
  velocity reversals in the last second (a stick-slip limit cycle reverses, a load that
  creeps to rest does not), their frequency and the share of that second the load is stuck
  (:func:`last_second_motion`: a load that reverses without ever sticking oscillates, it does
  not hunt);
* a step of load disturbance ``tau_d = +-2 T_c`` at 1.5 s with the load held at 5 deg, both
  signs (an integrator wound up against the stuck load meets one sign with the torque it
  already holds, the other with the opposite): the peak deviation and the error left at 3.5 s;
* a slow sine, 1 deg at 0.1 Hz for 15 s, through three velocity reversals: the peak
  tracking error in the quarter period after each reversal (where friction makes the load
  stick), how long the load sticks there, and for the integral design the lag of its
  command prefilter compared with the error at the same instants (:func:`reversal_errors`,
  :func:`lag_shares`). Slow and small, so that
  friction rather than the loop's lag (which grows with amplitude times frequency) can show;
* friction mismatch: the steps with the plant's ``T_c`` at 0.7 and 1.3 times the designed one.

The loops are the models of the native FMUs, the C twins of the controllers and of the plant
(within rounding of the Python models the pythonfmu FMUs run: :mod:`qlqg.cosim.c_loop`,
:mod:`qlqg.cosim.c_plant`; the Python models where no C library is available), coupled as the co-simulation master couples the FMUs (:mod:`qlqg.cosim.closed_loop`'s
``"jacobi"``): both inputs held over each communication step ``h = 1e-3 s`` on the exact grid
``t_k = k h``. Every run
carries its ``status`` (:func:`qlqg.cosim.metrics.diverged`): a diverged run is a result called
"diverged", its numbers NaN, never data for a verdict.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qlqg.cosim.c_loop import TwinnedCompensator, available as c_loop_available
from qlqg.cosim.c_plant import make_plant
from qlqg.cosim.closed_loop import record_loop

__all__ = ["STEPS_DEG", "MISMATCH", "H_STEP", "CONTROLLER_LABELS", "OSCILLATION_REVERSALS", "LoopResult",
           "controllers", "simulate_loop", "comparison_study", "reversal_errors", "lag_shares", "last_second_motion"]

#: The step amplitudes [deg] and the duration of a step run [s].
STEPS_DEG = (0.5, 5.0, 50.0)
STEP_TIME = 3.0
#: Plant friction over the designed one in the mismatch runs.
MISMATCH = (0.7, 1.3)
#: The communication step of the loops [s] (the co-simulation's).
H_STEP = 1e-3
#: The disturbance run: load held at this angle, tau_d = DIST_FACTOR * T_c from DIST_TIME.
DIST_DEG, DIST_FACTOR, DIST_TIME, DIST_STOP = 5.0, 2.0, 1.5, 3.5
#: The slow sine: amplitude [deg], frequency [Hz], duration [s].
SINE_DEG, SINE_HZ, SINE_STOP = 1.0, 0.1, 15.0

CONTROLLER_LABELS = {"lqg": "LQG/LTR", "qlqg": "QLQG/LTR", "qlqg_integral": "QLQG/LTR + integral",
                     "pid": "PID + Coulomb feed-forward"}


@dataclass
class LoopResult:
    """One run: the grid ``t``, command ``r``, load angle ``y``, torque ``u``, load speed ``x2``."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    x2: np.ndarray


class _Compensator(TwinnedCompensator):
    """A :class:`controller_fmu.model.Compensator` as ``step(state, r, y, h) -> (state, u)``, with
    its C twin from zero where the design is given (``c_model``: the closed-loop stepper then runs
    the loop in C)."""

    def initial(self):
        return np.zeros(self.n)


class _PID:
    """A :class:`controller_fmu.pid.PID` as ``step(state, r, y, h) -> (state, u)``, with its C twin
    from zero (``c_model``)."""

    def __init__(self, pid):
        self.pid = pid

    def initial(self):
        return (0.0, 0.0, 0.0)

    def step(self, state, r, y, h):
        state, out = self.pid.step(state, r, y, h)
        return state, out[0]

    def c_model(self, state):
        from qlqg.cosim.c_loop import CPID

        return None if any(state) else CPID(self.pid.p)


def controllers(d, d_integral, pid_tuning):
    """The controllers of the comparison, ``{key: controller}``: the four, less those left out.

    Parameters
    ----------
    d, d_integral : design.Design or None
        The design without and with integral action (the same plant and options); None for
        one the method refuses on this servo (left out, with its reason in the study's data).
    pid_tuning : design.pid.PIDTuning or None
        The baseline's tuning; None where no PID of the rule fits the servo.
    """
    from controller_fmu.model import compensator_from_design
    from controller_fmu.pid import pid_from_tuning

    out = {}
    if d is not None:
        data = d.to_dict()
        out["lqg"] = _Compensator(compensator_from_design(data, "lqg"), data, "lqg")
        out["qlqg"] = _Compensator(compensator_from_design(data, "qlqg"), data, "qlqg")
    if d_integral is not None:
        data = d_integral.to_dict()
        out["qlqg_integral"] = _Compensator(compensator_from_design(data, "qlqg"), data, "qlqg")
    if pid_tuning is not None:
        out["pid"] = _PID(pid_from_tuning(pid_tuning))
    return out


def simulate_loop(controller, plant_parameters, r, stop_time, *, tau_d=None, h=H_STEP):
    """The loop of ``controller`` and the stick-slip plant, Jacobi-coupled at ``h``.

    Parameters
    ----------
    controller : object
        ``initial()`` and ``step(state, r, y, h) -> (state, u)`` (see :func:`controllers`).
    plant_parameters : mapping
        The servo's ``J_m, B_m, N_G, K_G, J_L, T_c``.
    r, tau_d : callable
        Command [rad] and load disturbance [N.m] at the communication points ``t_k``, held
        over ``[t_k, t_k + h]`` (``tau_d`` default 0).
    stop_time : float

    Returns
    -------
    LoopResult
    """
    n = int(round(stop_time / h))
    # the loop starts from zero torque (u = 0 held over the first step), whatever the controller;
    # the plant is stepped by its C twin (within rounding of the Python model, qlqg.cosim.c_plant)
    data = record_loop(make_plant(plant_parameters), controller, controller.initial(), r=r, h=h,
                       n_steps=n, coupling="jacobi", time_of=lambda k: k * h, u0=0.0, tau_d=tau_d)
    return LoopResult(**{f: np.ascontiguousarray(data[c]) for f, c in
                         (("t", "time"), ("r", "r"), ("y", "y"), ("u", "u"), ("x2", "x2"))})


#: The numbers of a step run (all NaN for a diverged one, :func:`qlqg.cosim.metrics.diverged_metrics`).
_STEP_NUMBERS = ("steady_state_error_pct", "overshoot_pct", "settling_time_s", "peak_torque_Nm", "last_second_pct",
                 "reversals_last_s", "stuck_last_s_pct", "oscillation_hz")
#: Reversals of the load's velocity in a step's last second from which the load still oscillates
#: there (a back and forth): its steady-state error is then a snapshot of the cycle, not a rest.
OSCILLATION_REVERSALS = 2
#: The keys of a step's metrics kept in a mismatch row (the steps' table less the peak torque).
MISMATCH_KEYS = ("steady_state_error_pct", "overshoot_pct", "last_second_pct", "settling_time_s", "reversals_last_s",
                 "stuck_last_s_pct", "oscillation", "oscillation_hz", "status")


def _status(res):
    """``"ok"`` or ``"diverged"`` of a run (:func:`qlqg.cosim.metrics.diverged` of its command and load angle)."""
    from qlqg.cosim.metrics import DIVERGED, OK, diverged

    return DIVERGED if diverged(res.r, res.y) else OK


def _step_metrics(res, amp):
    """The step run's metrics and ``status``; a diverged run's numbers are all NaN."""
    from qlqg.cosim.metrics import OK, step_metrics

    m = step_metrics(res.t, amp, res.y)
    if m["status"] != OK:
        return {**{k: math.nan for k in _STEP_NUMBERS}, "oscillation": None, "status": m["status"]}
    last = res.t >= res.t[-1] - 1.0
    return {"steady_state_error_pct": 100.0 * float(m["steady_state_error"]),     # 1 - y(t_end)/r
            "overshoot_pct": float(m["overshoot_pct"]), "settling_time_s": float(m["settling_time_s"]),
            "peak_torque_Nm": float(np.max(np.abs(res.u))),
            "last_second_pct": 100.0 * float(np.max(np.abs(res.y[last] / amp - 1.0))),
            **last_second_motion(res.t[last], res.x2[last]), "status": m["status"]}


def last_second_motion(t, x2):
    """How the load moves in a step's last second: its velocity reversals and what they are.

    Parameters
    ----------
    t, x2 : ndarray
        The grid and the load speed over the last second (x2 exactly 0 while the load is stuck).

    Returns
    -------
    dict
        ``reversals_last_s`` (sign changes of x2 between the samples where the load moves),
        ``stuck_last_s_pct`` (the share of samples stuck [%]), ``oscillation``: None for fewer
        than :data:`OSCILLATION_REVERSALS` reversals, else ``"hunting"`` (the load sticks in that
        second: a stick-slip cycle) or ``"oscillating"`` (it never sticks: an oscillation of the
        loop, not a stick-slip cycle), and ``oscillation_hz``, the frequency of the reversals
        (two per period, from the first to the last; NaN with fewer than 2).
    """
    t, x2 = np.asarray(t, dtype=float), np.asarray(x2, dtype=float)
    moves = x2 != 0.0
    tm, v = t[moves], x2[moves]
    at = tm[1:][np.diff(np.sign(v)) != 0] if v.size else tm[:0]     # each reversal at the sample after it
    n, stuck = int(at.size), 100.0 * float(np.mean(~moves)) if x2.size else 0.0
    hz = (n - 1) / (2.0 * float(at[-1] - at[0])) if n >= 2 and at[-1] > at[0] else math.nan
    kind = None if n < OSCILLATION_REVERSALS else "hunting" if stuck > 0.0 else "oscillating"
    return {"reversals_last_s": n, "stuck_last_s_pct": stuck, "oscillation": kind, "oscillation_hz": hz}


def _disturbance_metrics(res, tau):
    """Errors r - y of a disturbance run [deg] and its ``status`` (a diverged run's numbers NaN)."""
    from qlqg.cosim.metrics import OK

    status = _status(res)
    if status != OK:
        return {"tau_d_Nm": tau, "peak_deviation_deg": math.nan, "final_error_deg": math.nan,
                "error_before_deg": math.nan, "status": status}
    after = res.t >= DIST_TIME
    return {"tau_d_Nm": tau,
            "peak_deviation_deg": math.degrees(float(np.max(np.abs(res.r[after] - res.y[after])))),
            "final_error_deg": math.degrees(float(res.r[-1] - res.y[-1])),
            "error_before_deg": math.degrees(float(res.r[0] - res.y[np.searchsorted(res.t, DIST_TIME)])),
            "status": status}


def reversal_errors(res, amp, freq, prefilter=None):
    """Per reversal of the sine's velocity, in the quarter period after it: the peak ``|r - y|`` [deg]
    and when it comes after the reversal [s], the time the load is stuck [s] and, for an integral
    design's command prefilter ``p/(s + p)`` (``prefilter`` = p [rad/s]), its lag ``r - r_f``
    compared with the error ``r - y`` at the same instants (:func:`lag_shares`).

    The prefilter's lag is exact for ``r = amp sin(w t)`` from rest: ``r_f = amp p (p sin wt -
    w cos wt + w e^(-p t)) / (p^2 + w^2)``.

    Returns
    -------
    list of dict
        ``t_s``, ``peak_error_deg``, ``peak_after_s``, ``stuck_s``; with a prefilter also
        ``prefilter_lag_deg`` (the lag's peak in the window) and the two shares of
        :func:`lag_shares`, ``prefilter_lag_at_peak_pct`` and ``prefilter_lag_energy_pct``.
    """
    period = 1.0 / freq
    w = 2.0 * math.pi * freq
    stuck = np.asarray(getattr(res, "x2", np.ones_like(res.t)), dtype=float) == 0.0
    h = float(res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0
    out = []
    k = 0
    while True:
        t_rev = (0.25 + 0.5 * k) * period          # r = A sin(w t): r' = 0 there
        if t_rev + period / 4.0 > res.t[-1] + 1e-12:
            break
        win = (res.t >= t_rev) & (res.t <= t_rev + period / 4.0)
        e = res.r[win] - res.y[win]
        i = int(np.argmax(np.abs(e)))
        rev = {"t_s": t_rev, "peak_error_deg": math.degrees(float(abs(e[i]))),
               "peak_after_s": float(res.t[win][i] - t_rev), "stuck_s": h * float(np.count_nonzero(stuck[win]))}
        if prefilter is not None:
            p, t = float(prefilter), res.t[win]
            r_f = amp * p * (p * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-p * t)) / (p * p + w * w)
            lag = amp * np.sin(w * t) - r_f
            at_peak, energy = lag_shares(e, lag)
            rev.update(prefilter_lag_deg=math.degrees(float(np.max(np.abs(lag)))),
                       prefilter_lag_at_peak_pct=at_peak, prefilter_lag_energy_pct=energy)
        out.append(rev)
        k += 1
    return out


def lag_shares(e, lag):
    """How much of the tracking error ``e = r - y`` a lag ``r - r_f`` makes, compared at the same instants.

    ``e = (r - r_f) + (r_f - y)``: the prefilter's lag plus what the loop (friction, its own lag)
    leaves of the filtered command.

    Parameters
    ----------
    e, lag : ndarray
        ``r - y`` and ``r - r_f`` on the same grid (a window).

    Returns
    -------
    at_peak : float
        ``100 lag(t*) / e(t*)`` [%] at the instant ``t*`` of the largest ``|e|``.
    energy : float
        ``100 (1 - sum (e - lag)^2 / sum e^2)`` [%]: the share of the error's energy over the
        window that the lag explains (negative where subtracting it leaves more). Both NaN where
        ``e`` is 0 throughout.
    """
    e, lag = np.asarray(e, dtype=float), np.asarray(lag, dtype=float)
    i = int(np.argmax(np.abs(e)))
    total = float(np.sum(e * e))
    if total == 0.0:
        return math.nan, math.nan
    return 100.0 * float(lag[i] / e[i]), 100.0 * (1.0 - float(np.sum((e - lag) ** 2)) / total)


def _sine_metrics(res, amp, prefilter=None):
    """The sine run's reversals (:func:`reversal_errors`) and ``status`` (a diverged run's errors NaN)."""
    from qlqg.cosim.metrics import OK

    status = _status(res)
    rev = reversal_errors(res, amp, SINE_HZ, prefilter)
    if status != OK:
        for r in rev:
            r.update({k: math.nan for k in r if k != "t_s"})
    return {"reversals": rev, "max_peak_error_deg": max(r["peak_error_deg"] for r in rev) if status == OK
            else math.nan, "status": status}


def comparison_study(d, d_integral, pid_tuning, *, progress=None, left_out=None):
    """Run the four experiments for each controller given (see the module docstring).

    A controller given as None (``d``, ``d_integral`` or ``pid_tuning``) is left out, with the
    reason ``left_out[key]`` (``"lqg"`` and ``"qlqg"`` for ``d``) in the data's ``"left_out"``.

    Returns
    -------
    dict
        ``"controllers"`` (key -> label), ``"plant"`` (the servo), ``"steps"``,
        ``"disturbance"``, ``"sine"``, ``"mismatch"`` (key -> results, JSON-ready; each run's
        ``status`` is ``"ok"`` or ``"diverged"``, :mod:`qlqg.cosim.metrics`, and a diverged run's
        numbers are NaN), ``"integral"`` (the integral design's prefilter pole and target-loop
        zero [rad/s]) and ``"traces"`` (key -> experiment -> :class:`LoopResult`, for the figures).
    """
    say = progress or (lambda m: None)
    params = dict((d if d is not None else d_integral).plant.parameters)
    ctrl = controllers(d, d_integral, pid_tuning)
    T_c = params["T_c"]
    p_f = None if d_integral is None else float(d_integral.integral["prefilter_rad_s"])
    out = {"controllers": dict(CONTROLLER_LABELS), "plant": params, "steps": {}, "disturbance": {},
           "sine": {}, "mismatch": {}, "traces": {}, "left_out": dict(left_out or {}),
           "settings": {"h_s": H_STEP, "step_time_s": STEP_TIME, "disturbance": {
               "deg": DIST_DEG, "tau_d_Nm": DIST_FACTOR * T_c, "t_s": DIST_TIME, "stop_s": DIST_STOP},
               "sine": {"deg": SINE_DEG, "hz": SINE_HZ, "stop_s": SINE_STOP}, "mismatch": list(MISMATCH),
               "oscillation_reversals": OSCILLATION_REVERSALS,
               # which models the loops step: the native FMUs' C twins, or the Python models
               "models": "c" if c_loop_available() else "python"}}
    if d_integral is not None:
        out["integral"] = {"prefilter_rad_s": p_f, "zero_rad_s": float(d_integral.integral["zero_rad_s"])}
    for key, c in ctrl.items():
        traces = out["traces"][key] = {}
        steps = out["steps"][key] = {}
        for deg in STEPS_DEG:
            amp = math.radians(deg)
            res = simulate_loop(c, params, lambda t, a=amp: a, STEP_TIME)
            steps[str(deg)] = _step_metrics(res, amp)
            traces[f"step_{deg:g}"] = res
        amp = math.radians(DIST_DEG)
        dist = out["disturbance"][key] = {}
        for sign, name in ((1.0, "plus"), (-1.0, "minus")):
            tau = sign * DIST_FACTOR * T_c
            res = simulate_loop(c, params, lambda t: amp, DIST_STOP,
                                tau_d=lambda t, tau=tau: tau if t >= DIST_TIME else 0.0)
            dist[name] = _disturbance_metrics(res, tau)        # errors r - y, as in the steps
            traces[f"disturbance_{name}"] = res
        amp = math.radians(SINE_DEG)
        w = 2.0 * math.pi * SINE_HZ
        res = simulate_loop(c, params, lambda t: amp * math.sin(w * t), SINE_STOP)
        out["sine"][key] = _sine_metrics(res, amp, p_f if key == "qlqg_integral" else None)
        traces["sine"] = res
        mis = out["mismatch"][key] = {}
        for scale in MISMATCH:
            p = dict(params, T_c=T_c * scale)
            row = mis[str(scale)] = {}
            for deg in STEPS_DEG:
                a = math.radians(deg)
                res = simulate_loop(c, p, lambda t, a=a: a, STEP_TIME)
                m = _step_metrics(res, a)
                row[str(deg)] = {k: m[k] for k in MISMATCH_KEYS}
                traces[f"mismatch_{scale:g}_{deg:g}"] = res
        say(f"compare: {CONTROLLER_LABELS[key]} done")
    return out

"""Hunting of the compared controllers: predicted by harmonic balance, checked by simulation.

For each controller of :mod:`qlqg.studies.comparison`, :func:`design.limit_cycle.predict_limit_cycles`
(the sinusoidal describing functions of the plant's Coulomb friction and of the compensator's
own nonlinearity, in the loop with the compensator) predicts the limit cycles or none, and
:func:`qlqg.studies.hunting.simulate_loop` runs the loop with exact stick-slip from a 1 deg step for
``STOP_TIME`` seconds, whose last ``WINDOW`` seconds :func:`qlqg.studies.hunting.measure_limit_cycle`
reads. The PID enters the prediction as :func:`design.limit_cycle.pid_compensator` with the
baseline's gains (its P and I parts filtered at 1/T_f, far above the crossover: the strictly
proper form the harmonic balance takes), and the same model is simulated.
"""
from __future__ import annotations

import math

__all__ = ["STOP_TIME", "WINDOW", "limit_cycle_study"]

#: Length of the simulated run [s] and the window at its end that is measured [s].
STOP_TIME = 10.0
WINDOW = 5.0


def _cycle(c):
    return {"amplitude_x1_rad": float(c.amplitude_x1), "amplitude_x2_rad_s": float(c.amplitude_x2),
            "omega_rad_s": float(c.omega), "period_s": float(c.period), "stable": bool(c.stable)}


def limit_cycle_study(plain, integral, pid_tuning, *, stop_time=STOP_TIME, window=WINDOW):
    """``{key: {"predicted": ..., "simulated": ...}}`` for the compared controllers.

    Parameters
    ----------
    plain, integral : design.Design or None
        The design without and with integral action (None: left out of the comparison).
    pid_tuning : design.pid.PIDTuning or None

    Returns
    -------
    dict
        Per controller key: ``predicted`` (``hunting``, ``reason``, ``cycles``: amplitude of x1
        and x2, frequency, period, stability) and ``simulated`` (``hunting``, the measured
        period and fundamental amplitude of x1 when hunting, the amplitude of x1 in the window,
        the fraction of it with the load stuck, and ``status``: ``"ok"`` or ``"diverged"``,
        :class:`qlqg.studies.hunting.MeasuredCycle`).
    """
    from controller_fmu.model import compensator_from_design
    from design.limit_cycle import pid_compensator, predict_limit_cycles
    from qlqg.studies.hunting import measure_limit_cycle, simulate_loop

    params = dict((plain if plain is not None else integral).plant.parameters)
    comps = {}                  # a controller left out of the comparison (None) is left out here too
    twins = {}                  # the design of those the native Controller.fmu's C model steps
    if plain is not None:
        data = plain.to_dict()
        comps["lqg"], comps["qlqg"] = compensator_from_design(data, "lqg"), compensator_from_design(data, "qlqg")
        if plain.integral is None:      # the C model's prefilter is not the hunting form's
            twins = {"lqg": data, "qlqg": data}
    if integral is not None:
        comps["qlqg_integral"] = compensator_from_design(integral.to_dict(), "qlqg")
    if pid_tuning is not None:
        comps["pid"] = pid_compensator(pid_tuning.Kp, pid_tuning.Ki, pid_tuning.Kd, pid_tuning.T_f)
    out = {"settings": {"stop_time_s": stop_time, "window_s": window, "step_deg": 1.0}}
    for key, comp in comps.items():
        pred = predict_limit_cycles(comp, params)
        run = simulate_loop(comp, params, r=math.radians(1.0), stop_time=stop_time, design=twins.get(key), kind=key)
        m = measure_limit_cycle(run, window=window)
        out[key] = {
            "predicted": {"hunting": bool(pred.hunting), "reason": pred.reason,
                          "cycles": [_cycle(c) for c in pred.cycles]},
            "simulated": {"hunting": bool(m.hunting), "status": m.status, "period_s": float(m.period),
                          "fundamental_x1_rad": float(m.fundamental_x1),
                          "amplitude_x1_rad": float(m.amplitude_x1), "stuck_fraction": float(m.stuck_fraction)}}
    return out

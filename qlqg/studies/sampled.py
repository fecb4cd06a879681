"""The compensator as the drive runs it: the exported sampled C step in closed loop with the plant.

:func:`sampled_study` runs, for both compensators (QLQG/LTR and LQG/LTR of a ``design.json``),
the exported step (:mod:`qlqg.artefacts.c_export`, the exact piecewise-affine flow per table segment
over TS) at the sample rates :data:`RATES_HZ`, each with no and with one sample of computation
delay, and with an encoder of ``encoder_counts`` counts per load revolution if given (y rounded
to the nearest count of ``2 pi / N``), in closed loop with the plant's C model with real
Coulomb friction (:mod:`qlqg.studies.sampled_loop`). For each case:

spectral radius
    Of the linearized sampled loop, the way :mod:`qlqg.cosim.stability` linearizes the coupled loop
    (the plant's friction by a slope ``s_p``: 0 while the load slides, its describing gain at the
    design's operating points; the compensator's by its own: the segment's slope, or its
    describing gain), worst case over :meth:`qlqg.cosim.stability.LinearLoop.pairs`, with the rounding
    that can move it (:func:`radius_rounding`): ``stability`` is "stable", "unstable" or "not
    judged" (1 within rounding). The plant is its zero-order hold at TS, the compensator the
    segment's exact map ``(Phi_k, Gamma_k)`` of the exported C (``u_k = -g . z_{k+1}``). With
    delay the loop's state gains the held torque. The margin: the stability limit, the largest TS
    below which every TS is stable (:func:`stability_limit`); 0 when the continuous loop is itself
    unstable where the loop can stay (the load sliding with the compensator on its outer segment,
    :meth:`qlqg.cosim.stability.LinearLoop.divergent`): every case of that compensator is then
    unstable, whatever TS; None (not judged) when a regime it is judged on is marginal, its
    largest real part within rounding of 0 (:func:`regimes`: an undamped mode).
step metrics
    :func:`qlqg.cosim.metrics.step_metrics` of ``y(t_k)`` over 2 s at 0.5, 5 and 50 deg, beside the
    continuous compensator's: the compensator FMU (native) co-simulated at h = 1e-4 s.
ripple of u at rest
    The standard deviation of the torque over the last second of a 3 s run at 0.5 deg, relative to
    the holding torque ``T_c / N_G``, measured only where the loop is at rest over that second
    (:func:`rest_state`: the load within the 2 % band of its final position, the torque without a
    drift beyond that share of the holding torque or beyond its scatter); else NaN, and why.
stuck runs
    A run whose load never leaves its start (the report's ``never_moves``: ``max |y/r|`` below the
    2 % band) has no settling time: ``stuck`` in its metrics, ``settling_time_own_s`` NaN.
the paper's step claims
    The verdicts of the report's section 2, computed by its own functions (the ``judge``
    :func:`sampled_study` is given, :class:`qlqg.report.sampled_claims.Section2Claims`), for each
    compensator only the claims its continuous loop reproduces; the largest TS of the grid below
    which every TS keeps them (the grid, not a bisection: a bisection between the rates would need
    a compile per TS). A case keeps or loses claims only where its run is a servo response to judge:
    a diverged run (:func:`qlqg.cosim.metrics.step_metrics`' ``status``; the loop stops once ``y`` is not
    finite or beyond 1e3 times the step), or a case whose linearization is unstable or within
    rounding of 1 (``stability``), keeps nothing and loses nothing (``keeps`` None), and it ends
    the largest TS that keeps the claims; with no claim judged (none reproduced, or the continuous
    loop diverged) nothing is kept or lost.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from qlqg.cosim.metrics import DIVERGED, diverged_metrics

__all__ = ["RATES_HZ", "DELAYS", "AMPLITUDES_DEG", "CONTINUOUS_STEP", "sampled_study", "spectral_radius",
           "sampled_radius", "radius_rounding", "alpha_rounding", "regimes", "stability_limit", "rest_state",
           "keeps", "largest_ts", "check_encoder_counts"]

#: The sample rates of the study [Hz].
RATES_HZ = (20000.0, 10000.0, 5000.0, 2000.0, 1000.0, 500.0)
#: Samples of computation delay.
DELAYS = (0, 1)
#: The paper's step amplitudes [deg] (qlqg.studies.experiments.AMPLITUDES_DEG).
AMPLITUDES_DEG = (0.5, 5.0, 50.0)
#: The step size of the continuous compensator's co-simulation [s]: ten times finer than section 2's.
CONTINUOUS_STEP = 1e-4
_STOP = 2.0                   # s, the experiments' run
_REST = (2.0, 3.0)            # s, the ripple window of the 0.5 deg run
_PARAMS = ("J_m", "B_m", "N_G", "K_G", "J_L", "T_c")
_STABILITY = {-1: "stable", 0: "not judged", 1: "unstable"}       # a radius against 1
_REGIME = {-1: "stable", 0: "marginal", 1: "unstable"}            # a largest real part against 0


def check_encoder_counts(n):
    """``n`` as the encoder's counts per load revolution: an integer >= 4 (else ValueError)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4:
        raise ValueError(f"the encoder's counts per load revolution must be an integer >= 4, got {n!r}")
    return int(n)


def _loop_matrix(loop, sc, TS, delay, s_c, s_p):
    """The linearized sampled loop's matrix at ``(s_c, s_p)`` (see :func:`spectral_radius`). The
    compensator's map is the exported segment's, or, for a describing gain that is no segment's
    slope, the compensator's exact map with that gain (:meth:`qlqg.cosim.stability.LinearLoop.compensator_map`)."""
    slopes = [float(seg[0]) for seg in loop.segments] if len(loop.segments) == sc.nseg else []
    if s_c in slopes:
        k = slopes.index(s_c)
        Pc, Ge = sc.Phi[k], sc.Gamma[k][:, :1]
    else:
        Pc, Ge = loop.compensator_map(TS, s_c)
    g = sc.g_out.reshape(1, -1)
    Pp, Gp = loop.plant_map(TS, s_p)
    zx, zz = Ge @ loop.C, Pc                       # z+ from (x, z)
    ux, uz = -g @ zx, -g @ zz                      # u_k from (x, z)
    if delay == 0:
        return np.block([[Pp + Gp @ ux, Gp @ uz], [zx, zz]])
    n, m = Pp.shape[0], Pc.shape[0]
    return np.block([[Pp, np.zeros((n, m)), Gp], [zx, zz, np.zeros((m, 1))], [ux, uz, np.zeros((1, 1))]])


# the eigenvalues' rounding, one estimate for the gate, the step check and this study
from plant_fmu.conditioning import abscissa_rounding as alpha_rounding  # noqa: E402
from plant_fmu.conditioning import radius_rounding  # noqa: E402


def _level(A):
    """The rounding level of the loop matrix's entries: each is a few exponentials and products of
    ~n terms (u (n + ||A||_1 on the balanced matrix) per the FMUs' Pade exponential, as
    tests/numerics_support.py bounds it), plus LAPACK's eigenvalue backward error, n u."""
    from scipy.linalg import matrix_balance

    n = A.shape[0]
    Ab = matrix_balance(A, permute=False)[0]
    u = np.finfo(float).eps / 2
    return u * (2 * n + float(np.max(np.sum(np.abs(Ab), axis=0))))


def sampled_radius(loop, sc, TS, delay):
    """The worst spectral radius of the linearized sampled loop over ``loop.pairs()``, and how far
    rounding can move it: ``{"radius", "gains": (s_c, s_p), "rounding"}``.

    ``sc`` is the :class:`qlqg.artefacts.c_export.SampledCompensator` at TS. States ``(x_k, z_k)``, and
    the held torque with delay::

        z_{k+1} = Phi z_k + Gamma_e C x_k,  u_k = -g . z_{k+1}
        delay 0:  x_{k+1} = Phi_p x_k + Gamma_p u_k
        delay 1:  x_{k+1} = Phi_p x_k + Gamma_p w_k,  w_{k+1} = u_k
    """
    worst = None
    for s_c, s_p in loop.pairs():
        A = _loop_matrix(loop, sc, TS, delay, s_c, s_p)
        rho = float(max(abs(np.linalg.eigvals(A))))
        if worst is None or rho > worst[0]:
            worst = (rho, (s_c, s_p), A)
    rho, gains, A = worst
    return {"radius": rho, "gains": gains, "rounding": radius_rounding(A, _level(A))}


def spectral_radius(loop, sc, slopes, TS, delay):
    """The worst spectral radius of the linearized sampled loop over ``loop.pairs()``: ``(rho, (s_c, s_p))``
    (:func:`sampled_radius`; ``slopes`` is ``sc``'s own, kept for the callers that name them)."""
    r = sampled_radius(loop, sc, TS, delay)
    return r["radius"], r["gains"]


def regimes(loop):
    """The loop's linearizations (:meth:`qlqg.cosim.stability.LinearLoop.linearizations`) as plain data, each
    with its continuous loop's largest real part ``alpha``, the imaginary part ``omega`` there, the
    rounding that can move ``alpha`` (:func:`alpha_rounding`) and its ``stability``: "stable",
    "unstable", or "marginal" (``alpha`` within rounding of 0)."""
    from qlqg.cosim.stability import rounding_side

    out = []
    for lin in loop.linearizations():
        alpha, omega, rounding = alpha_rounding(loop.continuous(lin.s_c, lin.s_p))
        out.append({"s_c": lin.s_c, "s_p": lin.s_p, "regime": lin.regime, "outer": lin.outer, "R": lin.R,
                    "alpha": alpha, "omega": omega, "alpha_rounding": _finite_or_none(rounding),
                    "stability": _REGIME[rounding_side(alpha, 0.0, rounding)], "where": lin.where()})
    return out


def _divergent(regs):
    """The outer regime whose continuous loop is unstable beyond rounding (the loop grows without bound
    from a large enough signal, at every TS), or None."""
    bad = [r for r in regs if r["outer"] and r["stability"] == "unstable"]
    return max(bad, key=lambda r: r["alpha"]) if bad else None


def _marginal(loop, regs):
    """A marginal regime among those a TS is judged on (:meth:`qlqg.cosim.stability.LinearLoop.pairs`), or None."""
    pairs = loop.pairs()
    return next((r for r in regs if r["stability"] == "marginal" and (r["s_c"], r["s_p"]) in pairs), None)


def stability_limit(loop, comp, delay, ts_max=0.1, regs=None):
    """The largest TS such that the sampled loop is stable at every TS in ``(0, TS]``, worst case over
    the linearizations: ``(TS_limit, (s_c, s_p))`` at the limit, ``(ts_max, None)`` if none is found,
    ``(0.0, pair)`` when the continuous loop itself is unstable where the loop can stay (its outer
    regime), ``(None, pair)`` (not judged) when a regime it is judged on is marginal (:func:`regimes`:
    the sampled radius is then 1 within rounding at small TS, and no TS is told stable).

    As :func:`qlqg.cosim.stability.largest_stable_step`: a log grid of 20 points per decade from 1e-5 s
    finds the first unstable TS, bisection locates the boundary to a relative 1e-6.
    """
    from qlqg.artefacts.c_export import SampledCompensator

    regs = regimes(loop) if regs is None else regs
    for r in (_divergent(regs), _marginal(loop, regs)):
        if r is not None:
            return (0.0 if r["stability"] == "unstable" else None), (r["s_c"], r["s_p"])

    def radius(TS):
        try:
            return spectral_radius(loop, SampledCompensator(comp, TS), comp.phi.slopes, TS, delay)
        except ValueError:                       # the exact map overflows: far beyond the limit
            return math.inf, None

    prev = 1e-5
    for TS in np.geomspace(1e-5, ts_max, int(20 * math.log10(ts_max / 1e-5)) + 1):
        if radius(TS)[0] >= 1.0:
            lo, hi = prev, float(TS)
            while hi / lo > 1 + 1e-6:
                mid = math.sqrt(lo * hi)
                lo, hi = (lo, mid) if radius(mid)[0] >= 1.0 else (mid, hi)
            return lo, radius(hi)[1]
        prev = float(TS)
    return ts_max, None


def rest_state(y, u, r, TS, hold, start=_REST[0]):
    """Whether the loop is at rest over ``[start, t_end]`` of a run, and the ripple of u there.

    At rest means both: the load within the 2 % settling band (``qlqg.cosim.metrics.SETTLING_THRESHOLD``)
    of its final position, ``max |y - y(t_end)| <= 2 % |r|``, and the torque without a drift: its
    least-squares line over the window changes by no more than 2 % of the holding torque, or than
    the scatter of u about that line (a ripple, not a trend). A load held by the friction while an
    integrator winds u up is not at rest: its "ripple" would be the ramp.

    Parameters
    ----------
    y : (n + 1,) ndarray
        The load angle at ``t_k = k TS`` [rad].
    u : (n,) ndarray
        The torque over ``[t_k, t_k + TS]`` [N.m].
    r : float
        The step [rad].
    hold : float
        The holding torque ``T_c / N_G`` [N.m].

    Returns
    -------
    dict
        ``at_rest``, ``load_span`` (``max |y - y(t_end)| / |r|`` over the window), ``torque_drift``
        and ``torque_scatter`` (the line's change and the scatter about it, per holding torque),
        ``ripple`` (``std(u) / hold`` over the window, NaN when not at rest), ``window_s``.
    """
    from qlqg.cosim.metrics import SETTLING_THRESHOLD

    k0 = round(start / TS)
    yw, uw = np.asarray(y[k0:], dtype=float), np.asarray(u[k0:], dtype=float)
    t = np.arange(uw.size) * TS
    span = float(np.max(np.abs(yw - yw[-1]))) / abs(r)
    slope, icpt = np.polyfit(t, uw, 1)
    drift = abs(float(slope)) * float(t[-1]) / hold
    scatter = float(np.std(uw - (slope * t + icpt))) / hold
    at_rest = bool(span <= SETTLING_THRESHOLD and drift <= max(SETTLING_THRESHOLD, scatter))
    return {"at_rest": at_rest, "load_span": span, "torque_drift": drift, "torque_scatter": scatter,
            "ripple": float(np.std(uw)) / hold if at_rest else math.nan,
            "window_s": [float(start), float(start + (len(y) - 1 - k0) * TS)]}


def keeps(verdicts, judged, stability="stable"):
    """Whether a case keeps the judged claims: False if it loses one, True if it keeps them all, None
    (not judged) when no claim is judged, its linearization is not told stable (``stability``:
    "unstable", "not judged"), or, losing none, a judged claim has no verdict on it (it diverged,
    or section 2 does not judge it there)."""
    if not judged or stability != "stable":
        return None
    found = [verdicts[c] for c in judged]
    return False if False in found else None if None in found else True


def largest_ts(rows):
    """The largest TS of ``rows`` (one kind, delay and sensor) up to which every case keeps the judged
    claims, from the shortest TS up: the first case that loses them, diverged or is not judged ends it.

    Returns
    -------
    (float or None, dict or None)
        That TS (None: not even the shortest; or nothing judged, see :func:`keeps`) and the case
        that ended it (None if none did).
    """
    best = None
    for c in sorted(rows, key=lambda c: c["TS"]):
        if c["keeps"] is not True:
            return best, c
        best = c["TS"]
    return best, None


def _experiment(kind, a, t, r, y, u, metrics):
    from qlqg.studies.experiments import Experiment

    return Experiment(controller=kind, amplitude_deg=float(a), time=np.asarray(t, dtype=float),
                      r=np.full(len(t), float(r)), y=np.asarray(y, dtype=float), u=np.asarray(u, dtype=float),
                      metrics=metrics)


def _continuous(build_dir, kind, amplitudes):
    """The continuous compensator: its native FMU co-simulated with the native plant at CONTINUOUS_STEP,
    one :class:`qlqg.studies.experiments.Experiment` per amplitude."""
    from qlqg.artefacts.names import COMPENSATORS, PLANT_FMU
    from qlqg.cosim.master import simulate
    from qlqg.cosim.metrics import step_metrics

    native = Path(build_dir) / "native"
    runs = {}
    for a in amplitudes:
        res = simulate(controller=native / COMPENSATORS[kind][1], plant=native / PLANT_FMU, step_deg=a,
                       stop_time=_STOP, step_size=CONTINUOUS_STEP)
        runs[a] = _experiment(kind, a, res["time"], math.radians(a), res["y"], res["u"],
                              step_metrics(res["time"], res["r"], res["y"]))
    return runs


def _case_runs(par, fns, TS, delay, q, amplitudes_deg, hold, kind="qlqg"):
    """One case's loop runs: ``(runs, rest)``, ``runs`` an :class:`qlqg.studies.experiments.Experiment` of the
    first 2 s per amplitude (a diverged one: :func:`qlqg.cosim.metrics.diverged_metrics`), ``rest`` the
    :func:`rest_state` of the smallest step's 3 s run and the load's peak to peak there [rad]
    (``rest_peak_to_peak``; NaN, and ``at_rest`` False, when that run diverged)."""
    from qlqg.cosim.metrics import step_metrics
    from qlqg.studies.sampled_loop import loop_run

    runs, rest = {}, {"at_rest": False, "ripple": math.nan, "rest_peak_to_peak": math.nan, "diverged": True}
    k2 = round(_STOP / TS)
    t = np.arange(k2 + 1) * TS
    for a in amplitudes_deg:
        small = a == min(amplitudes_deg)
        r = math.radians(a)
        y, u = loop_run(par, fns, TS, round((_REST[1] if small else _STOP) / TS), r, delay=delay, quantum=q)
        m = step_metrics(t, r, y[:k2 + 1])
        if m["status"] == DIVERGED or not np.all(np.isfinite(y)):
            m = diverged_metrics()
        runs[a] = _experiment(kind, a, t, r, y[:k2 + 1], u[:k2], m)
        if small and m["status"] != DIVERGED:
            rest = dict(rest_state(y, u, r, TS, hold), diverged=False,
                        rest_peak_to_peak=float(np.ptp(y[round(_REST[0] / TS):])))    # the load hunting [rad]
    return runs, rest


def _judge_runs(judge, kind, runs):
    """Section 2's verdicts on ``runs`` (``{amplitude: Experiment}``) and their metrics as data: a
    stuck run (``judge.stuck``) is marked ``stuck`` and has no settling time.

    Returns ``(metrics, verdicts, why)``: ``{"0.5": metrics}``, ``{claim: True/False/None}``,
    ``{claim: section 2's verdict in words}``."""
    found = judge(kind, [runs[a] for a in sorted(runs)])
    metrics = {}
    for a, e in runs.items():
        m = dict(e.metrics, stuck=bool(judge.stuck(e)))
        if m["stuck"]:
            m["settling_time_own_s"] = math.nan
        metrics[f"{a:g}"] = m
    return metrics, {c: v[0] for c, v in found.items()}, {c: v[1] for c, v in found.items()}


def _status(metrics):
    return DIVERGED if any(m.get("status") == DIVERGED for m in metrics.values()) else "ok"


def sampled_study(design, build_dir, *, judge, rates_hz=RATES_HZ, delays=DELAYS, amplitudes_deg=AMPLITUDES_DEG,
                  encoder_counts=None, kinds=("qlqg", "lqg"), progress=None):
    """The sampled-data analysis of a built design (see the module docstring).

    Parameters
    ----------
    design : dict
        The parsed ``design.json``.
    build_dir : path-like
        Its build (``native/`` holds the compensator FMUs and the plant FMU of the continuous runs).
    judge : callable
        Section 2's verdicts on the paper's step claims: ``judge(kind, runs)`` with ``runs`` the
        compensator's :class:`qlqg.studies.experiments.Experiment` per amplitude returns ``{claim: (holds,
        why)}`` (holds True, False or None: not judged); ``judge.stuck(run)`` tells a run whose load
        never moves. ``qlqg run`` passes :meth:`qlqg.report.sampled_claims.Section2Claims.of_design`'s.
    encoder_counts : int, optional
        Counts per load revolution (>= 4): every case also runs with y quantized to ``2 pi / N``.

    Returns
    -------
    dict
        Plain data (JSON-ready): ``rates_hz``, ``amplitudes_deg``, ``encoder_counts``, ``holding_torque``,
        ``integral`` (the design has integral action), ``claims`` (names per kind), ``continuous``
        {kind: metrics (with ``stuck``), claims, why (section 2's verdicts in words), judged, status},
        ``regimes`` {kind: :func:`regimes`}, ``divergent`` {kind: the unstable outer regime or None},
        ``marginal`` {kind: the marginal regime a TS is judged on, or None}, ``stability_limit``
        (TS: 0, a limit, or None), ``cases`` (one per kind, rate, delay and sensor: TS, spectral
        radius, its slopes, rounding and ``stability``, ``continuous_radius`` (the continuous loop's
        own factor over TS at those slopes, ``e^(alpha TS)``), ``status``, metrics per amplitude (a
        diverged one: ``status = "diverged"``, numbers NaN), ``rest`` (:func:`rest_state`), ripple,
        claims (None: not judged) and their ``why``, ``keeps`` (None: not judged)), ``largest_TS``
        {kind: {"delay 0" / "delay 1" [+ " encoder"]: TS or None}}, ``largest_TS_end`` (the same keys:
        the case that ended it, as its TS, status, stability, lost claims and the claims not judged
        there, or None) and ``wall_time_s``.
    """
    from qlqg.artefacts.c_export import SampledCompensator
    from controller_fmu.model import compensator_from_design
    from qlqg.cosim.stability import loop_from_design, rounding_side
    from plant_fmu.model import SERVO_DEFAULTS
    from qlqg.studies.sampled_loop import compile_compensators

    t0 = time.perf_counter()
    say = progress or (lambda m: None)
    if encoder_counts is not None:
        encoder_counts = check_encoder_counts(encoder_counts)
    rates = [float(f) for f in rates_hz]
    for f in rates:
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"a sample rate must be a finite number > 0 [Hz], got {f!r}")
    p = dict(SERVO_DEFAULTS, **{k: float(v) for k, v in (design.get("plant") or {}).items() if k in SERVO_DEFAULTS})
    par = [p[k] for k in _PARAMS]
    hold = p["T_c"] / p["N_G"]
    sensors = [0.0] + ([2.0 * math.pi / encoder_counts] if encoder_counts else [])
    cases = [(design, kind, 1.0 / f) for kind in kinds for f in rates]
    lib = compile_compensators(cases)
    data = {"rates_hz": rates, "delays": list(delays), "amplitudes_deg": list(amplitudes_deg),
            "encoder_counts": encoder_counts, "holding_torque": hold, "continuous_step": CONTINUOUS_STEP,
            "integral": design.get("integral") is not None, "claims": {}, "continuous": {}, "regimes": {},
            "divergent": {}, "marginal": {}, "stability_limit": {}, "cases": [], "largest_TS": {}}
    for kind in kinds:
        m, verdicts, why = _judge_runs(judge, kind, _continuous(build_dir, kind, amplitudes_deg))
        data["claims"][kind] = list(verdicts)
        data["continuous"][kind] = {"metrics": m, "claims": verdicts, "why": why, "status": _status(m),
                                    "judged": [c for c, v in verdicts.items() if v]}
        judged = data["continuous"][kind]["judged"]
        comp = compensator_from_design(design, kind)
        loop = loop_from_design(design, kind)
        regs = data["regimes"][kind] = regimes(loop)
        data["divergent"][kind], data["marginal"][kind] = _divergent(regs), _marginal(loop, regs)
        data["stability_limit"][kind] = {}
        for delay in delays:
            lim, at = stability_limit(loop, comp, delay, regs=regs)
            data["stability_limit"][kind][f"delay {delay}"] = {
                "TS": lim, "friction_gains": None if at is None else {"s_c": at[0], "s_p": at[1]}}
        for f in rates:
            TS = 1.0 / f
            sc = SampledCompensator(comp, TS)
            fns = lib.functions(cases.index((design, kind, TS)))
            for delay in delays:
                rad = sampled_radius(loop, sc, TS, delay)
                stability = _STABILITY[rounding_side(rad["radius"], 1.0, rad["rounding"])]
                limit = data["stability_limit"][kind][f"delay {delay}"]["TS"]
                for q in sensors:
                    runs, rest = _case_runs(par, fns, TS, delay, q, amplitudes_deg, hold, kind)
                    metrics, verdicts, why = _judge_runs(judge, kind, runs)
                    data["cases"].append({
                        "controller": kind, "rate_hz": f, "TS": TS, "delay": delay, "encoder": q > 0.0,
                        "status": _status(metrics), "spectral_radius": rad["radius"],
                        "radius_rounding": _finite_or_none(rad["rounding"]), "stability": stability,
                        "continuous_radius": math.exp(loop.alpha(*rad["gains"]) * TS),
                        "margin": None if limit is None else limit / TS,
                        "friction_gains": {"s_c": rad["gains"][0], "s_p": rad["gains"][1]},
                        "metrics": metrics, "rest": rest, "ripple": rest["ripple"],
                        "rest_peak_to_peak": rest["rest_peak_to_peak"], "claims": verdicts, "why": why,
                        "keeps": None if _status(metrics) != "ok" else keeps(verdicts, judged, stability)})
        say(f"sampled: {kind} at {', '.join(f'{f / 1e3:g}' for f in rates)} kHz done")
    data["largest_TS_end"] = {}
    for kind in kinds:
        data["largest_TS"][kind], data["largest_TS_end"][kind] = {}, {}
        for delay in delays:
            for enc in sorted({c["encoder"] for c in data["cases"]}):
                rows = [c for c in data["cases"] if c["controller"] == kind and c["delay"] == delay
                        and c["encoder"] == enc]
                key = f"delay {delay}" + (" encoder" if enc else "")
                data["largest_TS"][kind][key], end = largest_ts(rows)
                data["largest_TS_end"][kind][key] = _end(end, data["continuous"][kind]["judged"])
    data["wall_time_s"] = time.perf_counter() - t0
    return data


def _end(case, judged):
    """The case that ended the largest TS (:func:`largest_ts`) as data: its TS, status, stability, the
    judged claims it loses and those it has no verdict on (with section 2's words why), or None."""
    if case is None:
        return None
    none = [c for c in judged if case["claims"][c] is None]
    return {"TS": case["TS"], "status": case["status"], "stability": case["stability"],
            "lost": [c for c in judged if case["claims"][c] is False], "not_judged": none,
            "why": {c: case["why"][c] for c in none}}


def _finite_or_none(x):
    return float(x) if math.isfinite(x) else None

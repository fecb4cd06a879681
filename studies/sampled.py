"""The compensator as the drive runs it: the exported sampled C step in closed loop with the plant.

:func:`sampled_study` runs, for both compensators (QLQG/LTR and LQG/LTR of a ``design.json``),
the exported step (:mod:`artefacts.c_export`, the exact piecewise-affine flow per table segment
over TS) at the sample rates :data:`RATES_HZ`, each with no and with one sample of computation
delay, and with an encoder of ``encoder_counts`` counts per load revolution if given (y rounded
to the nearest count of ``2 pi / N``), in closed loop with the plant's C model with real
Coulomb friction (:mod:`studies.sampled_loop`). For each case:

spectral radius
    Of the linearized sampled loop, the way :mod:`cosim.stability` linearizes the coupled loop
    (the plant's friction by a slope ``s_p``: 0 while the load slides, its describing gain at the
    design's operating points; the compensator's by its own: the segment's slope, or its
    describing gain), worst case over :meth:`cosim.stability.LinearLoop.pairs`, with the rounding
    that can move it (:func:`radius_rounding`). The plant is its zero-order hold at TS, the
    compensator the segment's exact map ``(Phi_k, Gamma_k)`` of the exported C
    (``u_k = -g . z_{k+1}``). With delay the loop's state gains the held torque. The margin: the
    stability limit, the largest TS below which every TS is stable (:func:`stability_limit`); 0
    when the continuous loop is itself unstable where the loop can stay (the load sliding with the
    compensator on its outer segment, :meth:`cosim.stability.LinearLoop.divergent`): every case
    of that compensator is then unstable, whatever TS.
step metrics
    :func:`cosim.metrics.step_metrics` of ``y(t_k)`` over 2 s at 0.5, 5 and 50 deg, beside the
    continuous compensator's: the compensator FMU (native) co-simulated at h = 1e-4 s.
ripple of u at rest
    The standard deviation of the torque over the last second of a 3 s run at 0.5 deg,
    relative to the holding torque ``T_c / N_G``.
the paper's step claims
    The verdicts of the report's section 2 (thresholds below), for each compensator only the
    claims its continuous loop reproduces; the largest TS of the grid below which every TS keeps
    them (the grid, not a bisection: a bisection between the rates would need a compile per TS).
    A diverged run (:func:`cosim.metrics.step_metrics`' ``status``; the loop stops once ``y`` is
    not finite or beyond 1e3 times the step) is "diverged", never data for a verdict: its claims
    are None (not judged), so is ``keeps``, and it ends the largest TS that keeps the claims; with
    no claim judged (none reproduced, or the continuous loop diverged) nothing is kept or lost.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from cosim.metrics import DIVERGED, diverged_metrics

__all__ = ["RATES_HZ", "DELAYS", "AMPLITUDES_DEG", "CONTINUOUS_STEP", "sampled_study", "spectral_radius",
           "sampled_radius", "radius_rounding", "stability_limit", "claims", "keeps", "largest_ts",
           "check_encoder_counts"]

#: The sample rates of the study [Hz].
RATES_HZ = (20000.0, 10000.0, 5000.0, 2000.0, 1000.0, 500.0)
#: Samples of computation delay.
DELAYS = (0, 1)
#: The paper's step amplitudes [deg] (studies.experiments.AMPLITUDES_DEG).
AMPLITUDES_DEG = (0.5, 5.0, 50.0)
#: The step size of the continuous compensator's co-simulation [s]: ten times finer than section 2's.
CONTINUOUS_STEP = 1e-4
_STOP = 2.0                   # s, the experiments' run
_REST = (2.0, 3.0)            # s, the ripple window of the 0.5 deg run
#: Section 2's claim thresholds (report/markdown.py, _claims_lines).
_SETTLING, _SETTLING_TOL, _OS_PCT, _SS, _SPREAD, _LQG_SS, _LQG_SS_TOL, _SLOW = 0.4, 0.1, 0.5, 0.005, 0.1, 0.2, 0.1, 1.5
CLAIMS = {"qlqg": {"settling": "settling time about 0.4 s", "no_overshoot": "no overshoot for any input",
                   "no_sse": "no steady-state error for any constant input",
                   "insensitive": "responses insensitive to the input magnitude"},
          "lqg": {"sse_0.2": "steady-state error of about 0.2 for any constant input",
                  "large_overshoot": "some overshoot for large input",
                  "slow_small": "very slow response for small input"}}
_PARAMS = ("J_m", "B_m", "N_G", "K_G", "J_L", "T_c")


def check_encoder_counts(n):
    """``n`` as the encoder's counts per load revolution: an integer >= 4 (else ValueError)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4:
        raise ValueError(f"the encoder's counts per load revolution must be an integer >= 4, got {n!r}")
    return int(n)


def _loop_matrix(loop, sc, TS, delay, s_c, s_p):
    """The linearized sampled loop's matrix at ``(s_c, s_p)`` (see :func:`spectral_radius`). The
    compensator's map is the exported segment's, or, for a describing gain that is no segment's
    slope, the compensator's exact map with that gain (:meth:`cosim.stability.LinearLoop.compensator_map`)."""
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


def radius_rounding(A, level):
    """How far rounding can move the spectral radius of ``A``: ``level * kappa``, with ``kappa``
    the componentwise condition number of its largest eigenvalue, ``|y|^T |A| |x| / |y^H x|``
    (first-order perturbation of a simple eigenvalue by ``|E| <= level |A|``; invariant under
    the diagonal scalings that make the servo's matrices badly scaled). Infinite for a defective
    or nearly defective one (the eigenvectors do not invert)."""
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(abs(lam)))
    try:
        W = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return math.inf
    x, y = V[:, k], W[k, :]
    kappa = float(abs(y) @ abs(A) @ abs(x)) / max(abs(complex(y @ x)), np.finfo(float).tiny)
    return level * kappa if math.isfinite(kappa) else math.inf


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

    ``sc`` is the :class:`artefacts.c_export.SampledCompensator` at TS. States ``(x_k, z_k)``, and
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


def stability_limit(loop, comp, delay, ts_max=0.1):
    """The largest TS such that the sampled loop is stable at every TS in ``(0, TS]``, worst case over
    the linearizations: ``(TS_limit, (s_c, s_p))`` at the limit, ``(ts_max, None)`` if none is found,
    ``(0.0, pair)`` when the continuous loop itself is unstable (:meth:`cosim.stability.LinearLoop.divergent`).

    As :func:`cosim.stability.largest_stable_step`: a log grid of 20 points per decade from 1e-5 s
    finds the first unstable TS, bisection locates the boundary to a relative 1e-6.
    """
    from artefacts.c_export import SampledCompensator

    bad = loop.divergent()
    if bad is not None:
        return 0.0, (bad.s_c, bad.s_p)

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


def _moves(m):
    return m["peak"] >= 0.02 or m["final"] >= 0.02


def _diverged(m):
    return m is None or m.get("status") == DIVERGED


def claims(kind, metrics, traces):
    """Section 2's verdicts on the paper's step claims for ``kind``: ``{claim: bool}``, or
    ``{claim: None}`` (not judged) when a run diverged: a diverged run is no data for a verdict.

    ``metrics`` maps the amplitude [deg] to :func:`cosim.metrics.step_metrics`, ``traces`` to
    ``y / r`` on one grid (for the insensitivity to the magnitude)."""
    amps = sorted(metrics)
    ms = [metrics[a] for a in amps]
    if any(_diverged(m) for m in ms):
        return {c: None for c in CLAIMS[kind]}
    if kind == "qlqg":
        moving = [m for m in ms if _moves(m)]
        spread = max(float(np.max(np.abs(traces[a] - traces[b]))) for i, a in enumerate(amps) for b in amps[i + 1:])
        return {"settling": all(not math.isnan(m["settling_time_s"])
                                and abs(m["settling_time_s"] - _SETTLING) <= _SETTLING_TOL for m in ms),
                "no_overshoot": bool(moving) and max(m["overshoot_pct"] for m in moving) < _OS_PCT,
                "no_sse": max(abs(m["steady_state_error"]) for m in ms) < _SS,
                "insensitive": spread < _SPREAD}
    small, big = ms[0], ms[-1]
    t_s, t_b = small["settling_time_own_s"], big["settling_time_own_s"]
    return {"sse_0.2": all(abs(m["steady_state_error"] - _LQG_SS) <= _LQG_SS_TOL for m in ms),
            "large_overshoot": _moves(big) and big["overshoot_pct"] > _OS_PCT,
            "slow_small": _moves(small) and _moves(big) and not math.isnan(t_s)
                          and (math.isnan(t_b) or t_s > _SLOW * t_b)}


def keeps(verdicts, judged):
    """Whether a case keeps the judged claims: True / False, or None (not judged) when no claim is
    judged or the case diverged (its verdicts are None)."""
    if not judged or any(verdicts[c] is None for c in judged):
        return None
    return all(verdicts[c] for c in judged)


def largest_ts(rows):
    """The largest TS of ``rows`` (one kind, delay and sensor) up to which every case keeps the judged
    claims, from the shortest TS up: the first case that loses them or diverged ends it.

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


def _continuous(build_dir, kind, amplitudes):
    """The continuous compensator: its native FMU co-simulated with the native plant at CONTINUOUS_STEP."""
    from artefacts.names import COMPENSATORS, PLANT_FMU
    from cosim.master import simulate
    from cosim.metrics import step_metrics

    native = Path(build_dir) / "native"
    out, traces = {}, {}
    for a in amplitudes:
        res = simulate(controller=native / COMPENSATORS[kind][1], plant=native / PLANT_FMU, step_deg=a,
                       stop_time=_STOP, step_size=CONTINUOUS_STEP)
        out[a] = step_metrics(res["time"], res["r"], res["y"])
        traces[a] = np.asarray(res["y"]) / math.radians(a)
    return out, traces


def _case_runs(par, fns, TS, delay, q, amplitudes_deg, hold):
    """One case's loop runs: ``(metrics, traces, ripple, rest_pp)`` per :func:`sampled_study`
    (ripple and rest NaN when the rest run diverged)."""
    from cosim.metrics import step_metrics
    from studies.sampled_loop import loop_run

    metrics, traces, ripple, rest_pp = {}, {}, math.nan, math.nan
    k2 = round(_STOP / TS)
    t = np.arange(k2 + 1) * TS
    for a in amplitudes_deg:
        stop = _REST[1] if a == min(amplitudes_deg) else _STOP
        y, u = loop_run(par, fns, TS, round(stop / TS), math.radians(a), delay=delay, quantum=q)
        metrics[a] = m = step_metrics(t, math.radians(a), y[:k2 + 1])
        if m["status"] == DIVERGED or not np.all(np.isfinite(y)):
            metrics[a] = diverged_metrics()
            continue
        traces[a] = y[:k2 + 1] / math.radians(a)
        if a == min(amplitudes_deg):
            ripple = float(np.std(u[round(_REST[0] / TS):])) / hold
            rest = y[round(_REST[0] / TS):]
            rest_pp = float(np.max(rest) - np.min(rest))      # the load hunting at rest [rad]
    return metrics, traces, ripple, rest_pp


def _regimes(loop):
    """The loop's linearizations as plain data (:meth:`cosim.stability.LinearLoop.linearizations`)."""
    return [{"s_c": lin.s_c, "s_p": lin.s_p, "regime": lin.regime, "outer": lin.outer, "R": lin.R,
             "alpha": lin.alpha, "where": lin.where()} for lin in loop.linearizations()]


def sampled_study(design, build_dir, *, rates_hz=RATES_HZ, delays=DELAYS, amplitudes_deg=AMPLITUDES_DEG,
                  encoder_counts=None, kinds=("qlqg", "lqg"), progress=None):
    """The sampled-data analysis of a built design (see the module docstring).

    Parameters
    ----------
    design : dict
        The parsed ``design.json``.
    build_dir : path-like
        Its build (``native/`` holds the compensator FMUs and the plant FMU of the continuous runs).
    encoder_counts : int, optional
        Counts per load revolution (>= 4): every case also runs with y quantized to ``2 pi / N``.

    Returns
    -------
    dict
        Plain data (JSON-ready): ``rates_hz``, ``amplitudes_deg``, ``encoder_counts``, ``holding_torque``,
        ``claims`` (names per kind), ``continuous`` {kind: metrics, claims, judged, status},
        ``regimes`` {kind: the linearizations with their continuous ``alpha``}, ``divergent``
        {kind: the unstable outer regime or None}, ``stability_limit``, ``cases`` (one per kind, rate,
        delay and sensor: TS, spectral radius, its slopes and rounding, ``continuous_radius`` (the
        continuous loop's own factor over TS at those slopes, ``e^(alpha TS)``), ``status``, metrics per
        amplitude (a diverged one: ``status = "diverged"``, numbers NaN), ripple, claims (None: not
        judged), ``keeps`` (None: not judged)), ``largest_TS`` {kind: {"delay 0" / "delay 1"
        [+ " encoder"]: TS or None}}, ``largest_TS_end`` (the same keys: the case that ended it, as
        its TS, status and lost claims, or None) and ``wall_time_s``.
    """
    from artefacts.c_export import SampledCompensator
    from controller_fmu.model import compensator_from_design
    from cosim.stability import loop_from_design
    from plant_fmu.model import SERVO_DEFAULTS
    from studies.sampled_loop import compile_compensators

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
            "claims": {k: CLAIMS[k] for k in kinds}, "continuous": {}, "regimes": {}, "divergent": {},
            "stability_limit": {}, "cases": [], "largest_TS": {}}
    for kind in kinds:
        m, tr = _continuous(build_dir, kind, amplitudes_deg)
        verdicts = claims(kind, m, tr)
        data["continuous"][kind] = {"metrics": {f"{a:g}": m[a] for a in amplitudes_deg}, "claims": verdicts,
                                    "status": DIVERGED if any(_diverged(v) for v in m.values()) else "ok",
                                    "judged": [c for c, v in verdicts.items() if v]}
        judged = data["continuous"][kind]["judged"]
        comp = compensator_from_design(design, kind)
        loop = loop_from_design(design, kind)
        data["regimes"][kind] = _regimes(loop)
        bad = loop.divergent()
        data["divergent"][kind] = None if bad is None else next(
            r for r in data["regimes"][kind] if (r["s_c"], r["s_p"], r["regime"]) == (bad.s_c, bad.s_p, bad.regime))
        data["stability_limit"][kind] = {}
        for delay in delays:
            lim, at = stability_limit(loop, comp, delay)
            data["stability_limit"][kind][f"delay {delay}"] = {
                "TS": lim, "friction_gains": None if at is None else {"s_c": at[0], "s_p": at[1]}}
        for f in rates:
            TS = 1.0 / f
            sc = SampledCompensator(comp, TS)
            fns = lib.functions(cases.index((design, kind, TS)))
            for delay in delays:
                rad = sampled_radius(loop, sc, TS, delay)
                limit = data["stability_limit"][kind][f"delay {delay}"]["TS"]
                for q in sensors:
                    metrics, traces, ripple, rest_pp = _case_runs(par, fns, TS, delay, q, amplitudes_deg, hold)
                    verdicts = claims(kind, metrics, traces)
                    data["cases"].append({
                        "controller": kind, "rate_hz": f, "TS": TS, "delay": delay, "encoder": q > 0.0,
                        "status": DIVERGED if any(_diverged(v) for v in metrics.values()) else "ok",
                        "spectral_radius": rad["radius"], "radius_rounding": _finite_or_none(rad["rounding"]),
                        "continuous_radius": math.exp(loop.alpha(*rad["gains"]) * TS), "margin": limit / TS,
                        "friction_gains": {"s_c": rad["gains"][0], "s_p": rad["gains"][1]},
                        "metrics": {f"{a:g}": v for a, v in metrics.items()}, "ripple": ripple,
                        "rest_peak_to_peak": rest_pp, "claims": verdicts, "keeps": keeps(verdicts, judged)})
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
    """The case that ended the largest TS (:func:`largest_ts`) as data: its TS, status and the
    judged claims it loses (none when it diverged), or None."""
    if case is None:
        return None
    return {"TS": case["TS"], "status": case["status"],
            "lost": [c for c in judged if case["claims"][c] is False]}


def _finite_or_none(x):
    return float(x) if math.isfinite(x) else None

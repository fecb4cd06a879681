"""The compensator as the drive runs it: the exported sampled C step in closed loop with the plant.

:func:`sampled_study` runs, for both compensators (QLQG/LTR and LQG/LTR of a ``design.json``),
the exported step (:mod:`artefacts.c_export`, the exact piecewise-affine flow per table segment
over TS) at the sample rates :data:`RATES_HZ`, each with no and with one sample of computation
delay, and with an encoder of ``encoder_counts`` counts per load revolution if given (y rounded
to the nearest count of ``2 pi / N``), in closed loop with the plant's C model with real
Coulomb friction (:mod:`studies.sampled_loop`). For each case:

spectral radius
    Of the linearized sampled loop, the way :mod:`cosim.stability` linearizes the coupled loop
    (the plant's friction by a slope ``s_p``, the compensator's segment by its own, the pairs of
    :meth:`cosim.stability.LinearLoop.pairs`), worst case over the pairs. The plant is its
    zero-order hold at TS, the compensator the segment's exact map ``(Phi_k, Gamma_k)`` of the
    exported C (``u_k = -g . z_{k+1}``). With delay the loop's state gains the held torque. The
    margin: the stability limit, the largest TS below which every TS is stable (:func:`stability_limit`).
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
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

__all__ = ["RATES_HZ", "DELAYS", "AMPLITUDES_DEG", "CONTINUOUS_STEP", "sampled_study", "spectral_radius",
           "stability_limit", "claims", "check_encoder_counts"]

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


def spectral_radius(loop, sc, slopes, TS, delay):
    """The worst spectral radius of the linearized sampled loop over ``loop.pairs()``: ``(rho, (s_c, s_p))``.

    ``sc`` is the :class:`artefacts.c_export.SampledCompensator` at TS, ``slopes`` its segments'
    slopes (``comp.phi.slopes``). States ``(x_k, z_k)``, and the held torque with delay::

        z_{k+1} = Phi z_k + Gamma_e C x_k,  u_k = -g . z_{k+1}
        delay 0:  x_{k+1} = Phi_p x_k + Gamma_p u_k
        delay 1:  x_{k+1} = Phi_p x_k + Gamma_p w_k,  w_{k+1} = u_k
    """
    worst = (-1.0, None)
    slopes = [float(a) for a in slopes]
    g = sc.g_out.reshape(1, -1)
    for s_c, s_p in loop.pairs():
        k = slopes.index(s_c)
        Pc, Ge = sc.Phi[k], sc.Gamma[k][:, :1]
        Pp, Gp = loop.plant_map(TS, s_p)
        zx, zz = Ge @ loop.C, Pc                       # z+ from (x, z)
        ux, uz = -g @ zx, -g @ zz                      # u_k from (x, z)
        if delay == 0:
            A = np.block([[Pp + Gp @ ux, Gp @ uz], [zx, zz]])
        else:
            n, m = Pp.shape[0], Pc.shape[0]
            A = np.block([[Pp, np.zeros((n, m)), Gp], [zx, zz, np.zeros((m, 1))], [ux, uz, np.zeros((1, 1))]])
        rho = float(max(abs(np.linalg.eigvals(A))))
        worst = max(worst, (rho, (s_c, s_p)))
    return worst


def stability_limit(loop, comp, delay, ts_max=0.1):
    """The largest TS such that the sampled loop is stable at every TS in ``(0, TS]``, worst case over
    the linearizations: ``(TS_limit, (s_c, s_p))`` at the limit, or ``(ts_max, None)`` if none is found.

    As :func:`cosim.stability.largest_stable_step`: a log grid of 20 points per decade from 1e-5 s
    finds the first unstable TS, bisection locates the boundary to a relative 1e-6.
    """
    from artefacts.c_export import SampledCompensator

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


def claims(kind, metrics, traces):
    """Section 2's verdicts on the paper's step claims for ``kind``: ``{claim: bool}``.

    ``metrics`` maps the amplitude [deg] to :func:`cosim.metrics.step_metrics`, ``traces`` to
    ``y / r`` on one grid (for the insensitivity to the magnitude)."""
    amps = sorted(metrics)
    ms = [metrics[a] for a in amps]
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
        ``claims`` (names per kind), ``continuous`` {kind: metrics, claims}, ``cases`` (one per kind, rate,
        delay and sensor: TS, spectral radius and its slopes, metrics per amplitude, ripple, claims,
        ``keeps``), ``largest_TS`` {kind: {"delay 0" / "delay 1" [+ " encoder"]: TS or None}} and
        ``wall_time_s``.
    """
    from artefacts.c_export import SampledCompensator
    from controller_fmu.model import compensator_from_design
    from cosim.metrics import step_metrics
    from cosim.stability import loop_from_design
    from plant_fmu.model import SERVO_DEFAULTS
    from studies.sampled_loop import compile_compensators, loop_run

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
            "claims": {k: CLAIMS[k] for k in kinds}, "continuous": {}, "cases": [], "largest_TS": {}}
    for kind in kinds:
        m, tr = _continuous(build_dir, kind, amplitudes_deg)
        data["continuous"][kind] = {"metrics": {f"{a:g}": m[a] for a in amplitudes_deg},
                                    "claims": claims(kind, m, tr)}
        comp = compensator_from_design(design, kind)
        loop = loop_from_design(design, kind)
        # the continuous loop's slowest decay: its sampled image e^(alpha TS) is what a radius near 1 is
        alpha = max(float(max(np.linalg.eigvals(loop.continuous(*pair)).real)) for pair in loop.pairs())
        data.setdefault("stability_limit", {})[kind] = {}
        for delay in delays:
            lim, at = stability_limit(loop, comp, delay)
            data["stability_limit"][kind][f"delay {delay}"] = {
                "TS": lim, "friction_gains": None if at is None else {"s_c": at[0], "s_p": at[1]}}
        for f in rates:
            TS = 1.0 / f
            sc = SampledCompensator(comp, TS)
            fns = lib.functions(cases.index((design, kind, TS)))
            for delay in delays:
                rho, gains = spectral_radius(loop, sc, comp.phi.slopes, TS, delay)
                for q in sensors:
                    metrics, traces, ripple, rest_pp = {}, {}, math.nan, math.nan
                    for a in amplitudes_deg:
                        stop = _REST[1] if a == min(amplitudes_deg) else _STOP
                        n = round(stop / TS)
                        y, u = loop_run(par, fns, TS, n, math.radians(a), delay=delay, quantum=q)
                        k2 = round(_STOP / TS)
                        t = np.arange(k2 + 1) * TS
                        if not np.all(np.isfinite(y)) or np.max(np.abs(y)) > 1e3:
                            metrics[a] = None                # diverged: no metrics
                            continue
                        metrics[a] = step_metrics(t, math.radians(a), y[:k2 + 1])
                        traces[a] = y[:k2 + 1] / math.radians(a)
                        if a == min(amplitudes_deg):
                            ripple = float(np.std(u[round(_REST[0] / TS):])) / hold
                            rest = y[round(_REST[0] / TS):]
                            rest_pp = float(np.max(rest) - np.min(rest))      # the load hunting at rest [rad]
                    ok = all(v is not None for v in metrics.values())
                    verdicts = claims(kind, metrics, traces) if ok else {c: False for c in CLAIMS[kind]}
                    judged = [c for c, v in data["continuous"][kind]["claims"].items() if v]
                    data["cases"].append({
                        "controller": kind, "rate_hz": f, "TS": TS, "delay": delay, "encoder": q > 0.0,
                        "spectral_radius": rho, "continuous_radius": math.exp(alpha * TS),
                        "margin": data["stability_limit"][kind][f"delay {delay}"]["TS"] / TS,
                        "friction_gains": {"s_c": gains[0], "s_p": gains[1]},
                        "metrics": {f"{a:g}": v for a, v in metrics.items()}, "ripple": ripple,
                        "rest_peak_to_peak": rest_pp,
                        "claims": verdicts, "keeps": ok and all(verdicts[c] for c in judged)})
        say(f"sampled: {kind} at {', '.join(f'{f / 1e3:g}' for f in rates)} kHz done")
    for kind in kinds:
        data["largest_TS"][kind] = {}
        for delay in delays:
            for enc in sorted({c["encoder"] for c in data["cases"]}):
                rows = sorted((c for c in data["cases"] if c["controller"] == kind and c["delay"] == delay
                               and c["encoder"] == enc), key=lambda c: c["TS"])
                best = None
                for c in rows:                         # from the shortest TS up: the first one lost ends it
                    if not c["keeps"]:
                        break
                    best = c["TS"]
                data["largest_TS"][kind][f"delay {delay}" + (" encoder" if enc else "")] = best
    data["wall_time_s"] = time.perf_counter() - t0
    return data

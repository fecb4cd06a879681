"""The report's verdicts on the paper's claims, each a function of the runs it speaks of.

A step experiment is one of three things before any verdict is drawn from it:

* **diverged** (``metrics["status"] == "diverged"``, :mod:`qlqg.cosim.metrics`): its numbers are
  NaN, and every claim that needs it says ``not judged (LQG/LTR 50 deg diverged)``;
* **stuck** (:func:`never_moves`): the load never leaves its start, held by the friction;
  it is at rest (a stuck step is not "still moving"), but it has no speed or overshoot;
* **at rest** (:func:`at_rest`) or not: a response that enters the 2 % band of its own
  final value only in the last tenth of the run may still be moving, so its "steady-state
  error" is a snapshot, and a claim about the error at rest is not judged on it.

Each ``*_row`` returns one row ``| claim | measured | tolerance | verdict |`` of the claims
table; ``integral`` names the compensators "QLQG/LTR + integral" and "LQG/LTR + integral"
(a design with integral action).
"""
from __future__ import annotations

import math

import numpy as np

from qlqg.report.format import _fmt, _mark, and_list, compensator_label

__all__ = ["AT_REST_SHARE", "BAR", "is_diverged", "never_moves", "at_rest", "runs_text", "diverged_text",
           "not_at_rest_text", "stuck_text", "deadband", "overshoot_row", "large_overshoot_row",
           "slow_small_row", "steady_state_row", "spread_row", "settling_row", "lqg_error_row", "keeps_row",
           "specs_row", "runs_end", "y_end"]

#: A response is at rest if it is inside the 2 % band of its own final value from before this
#: share of the run on (after it, the band around y(t_end) is met by any slow response).
AT_REST_SHARE = 0.9
#: The bar of "no overshoot" and "no steady-state error" (and of their opposites): 0.5 %.
BAR = 0.005
#: Relative slack of "within the dead band": the measured error is a simulated number and
#: e_max a computed one; both carry the co-simulation's rounding, far below this.
_BAND_RTOL = 0.01


def is_diverged(e) -> bool:
    """True for a diverged run (``status`` of :func:`qlqg.cosim.metrics.step_metrics`)."""
    from qlqg.cosim.metrics import DIVERGED

    return (getattr(e, "metrics", None) or {}).get("status") == DIVERGED


def never_moves(e, threshold=None) -> bool:
    """True if the response never leaves zero: ``max_t |y/r| < threshold`` (the 2 % settling band).

    The step metrics judge a response by bands of ``threshold`` times the command; a response
    that never gets that far from its start is at rest by every one of them, so its "settling
    to its own final value" measures nothing and a verdict on its speed or overshoot would be
    computed from a response that is not there. Such a load is stuck (held by the friction).
    A diverged run is not stuck.
    """
    from qlqg.cosim.metrics import SETTLING_THRESHOLD

    if is_diverged(e):
        return False
    threshold = SETTLING_THRESHOLD if threshold is None else threshold
    y, r = np.asarray(e.y, dtype=float), float(np.ravel(e.r)[-1])
    return bool(np.all(np.isfinite(y)) and np.max(np.abs(y / r)) < threshold)


def _t_end(e) -> float:
    t = getattr(e, "time", None)
    return float(t[-1]) if t is not None and len(t) else 2.0


def runs_end(exps) -> float:
    """The end time of the runs ``exps`` [s] (their horizon; the paper's 2 s for none)."""
    return _t_end(exps[0]) if exps else 2.0


def y_end(exps) -> str:
    """``"y(T s)"``, T the runs' end time (:func:`runs_end`: ``y(2 s)`` for the paper's runs)."""
    return f"y({runs_end(exps):g} s)"


def at_rest(e, share=AT_REST_SHARE) -> bool:
    """True if the load is at rest at the end: stuck (:func:`never_moves`), or inside the 2 % band
    of its own final value from before ``share`` of the run on. False for a diverged run."""
    if is_diverged(e):
        return False
    if never_moves(e):
        return True
    t_own = e.metrics.get("settling_time_own_s", math.nan)
    return not math.isnan(t_own) and t_own <= share * _t_end(e)


def runs_text(exps, integral=False) -> str:
    """``"LQG/LTR 0.5 and 50 deg, QLQG/LTR 5 deg"``: the runs named, grouped by compensator."""
    groups: dict[str, list] = {}
    for e in exps:
        groups.setdefault(compensator_label(e.controller, integral), []).append(f"{e.amplitude_deg:g}")
    return ", ".join(f"{name} {and_list(amps)} deg" for name, amps in groups.items())


def diverged_text(exps, integral=False) -> str:
    """``"LQG/LTR 50 deg diverged"`` for the diverged runs among ``exps`` ("" if none)."""
    bad = [e for e in exps if is_diverged(e)]
    return f"{runs_text(bad, integral)} diverged" if bad else ""


def not_at_rest_text(exps, integral=False, share=AT_REST_SHARE) -> str:
    """Which of the (not diverged) responses are not at rest at the end, in words ("" if none).

    ``"not at rest by 1.8 s (90 % of the 2 s run): LQG/LTR 0.5 deg (in its own 2 % band only
    from 1.81 s)"``. A stuck response is at rest (:func:`at_rest`): it is never named here.
    """
    out = [e for e in exps if not is_diverged(e) and not at_rest(e, share)]
    if not out:
        return ""
    t_end = _t_end(out[0])

    def when(e):
        t = e.metrics.get("settling_time_own_s", math.nan)
        return "never in its own 2 % band" if math.isnan(t) else f"in its own 2 % band only from {t:.3g} s"

    return (f"not at rest by {share * t_end:.3g} s ({100 * share:.0f} % of the {t_end:g} s run): "
            + ", ".join(f"{runs_text([e], integral)} ({when(e)})" for e in out))


def stuck_text(e, band=None) -> str:
    """``"the load never moves: stuck, 99.96 % error"`` and why, for a :func:`never_moves` response.

    ``band`` is the loop's stiction dead band e_max [rad] (:func:`deadband`), if known: a
    command inside it makes the rest position an equilibrium of the loop.
    """
    y, r = np.asarray(e.y, dtype=float), float(np.ravel(e.r)[-1])
    text = (f"the load never moves: stuck, {100 * e.metrics['steady_state_error']:.2f} % error "
            f"(max abs(y/r) = {100 * float(np.max(np.abs(y / r))):.2g} %)")
    if band is not None and band > 0.0:
        inside = abs(r) <= band
        text += (f"; the command {e.amplitude_deg:g} deg lies {'within' if inside else 'beyond'} the "
                 f"dead band {math.degrees(band):.3g} deg" + (", so rest is an equilibrium" if inside else ""))
    return text


def _spread(exps):
    """max_t |y/r(a) - y/r(b)| over pairs of amplitudes (same grid)."""
    worst = 0.0
    for i in range(len(exps)):
        for j in range(i + 1, len(exps)):
            a, b = exps[i], exps[j]
            if a.time.shape == b.time.shape:
                worst = max(worst, float(np.max(np.abs(a.y / a.r[-1] - b.y / b.r[-1]))))
    return worst


def deadband(d) -> dict[str, dict[str, float]]:
    """Static-friction dead band of each loop: ``e_max = T_c / (N_G |K(0)|)`` [rad].

    At rest the load is held while the driving torque ``|K_G x3| <= T_c``; with
    the motor at rest, ``u = K_G x3 / N_G``, so a held load needs
    ``|u| <= T_c / N_G``. A compensator without integral action gives, at
    equilibrium, ``u = K(0) (r - y)`` with its DC gain ``K(0)`` (Eq. 23 at s = 0;
    for the QLQG/LTR compensator its friction model linearized at zero speed,
    the table's first slope ``f1/x1``, since z2 = 0 at rest). Any error with
    ``|r - y| <= e_max`` is therefore an equilibrium: the load stops somewhere in
    the band, and the relative steady-state error is at most ``e_max / r``.
    """
    import control
    from design import analysis as an

    p = d.plant
    if getattr(d, "integral", None) is not None:
        return {}                 # integral action: K(0) is infinite, no error is an equilibrium
    el = p.elements[0]
    if el.kind != "coulomb" or "N_G" not in p.parameters:
        return {}
    T_c, N_G = el.params["T_c"], p.parameters["N_G"]
    out = {}
    K = an.compensator(p.N(d.lqg_ltr.linear_gain), p.B, p.C, d.lqg_ltr.G, d.H)
    k0 = float(np.real(np.ravel(control.dcgain(K))[0]))
    out["lqg"] = {"K0": k0, "e_max_rad": T_c / (N_G * abs(k0)), "slope": float(d.lqg_ltr.linear_gain)}
    if d.nonlinearity:
        x, f = (np.asarray(a, dtype=float) for a in d.nonlinearity[0])
        slope = float(f[1] / x[1])
        K = an.compensator(p.N(slope), p.B, p.C, d.G, d.H)
        k0 = float(np.real(np.ravel(control.dcgain(K))[0]))
        out["qlqg"] = {"K0": k0, "e_max_rad": T_c / (N_G * abs(k0)), "slope": slope}
    return out


def _row(claim, measured, tol, verdict) -> str:
    return f"| {claim} | {measured} | {tol} | {verdict} |"


def _diverged_row(claim, exps, tol, integral):
    """The row of a claim that needs a diverged run (None if none of ``exps`` diverged)."""
    text = diverged_text(exps, integral)
    return _row(claim, text, tol, f"not judged ({text})") if text else None


def _steady_state_errors(claim, exps, tol, integral):
    """``(row, None)`` of a steady-state claim with a diverged step among ``exps``, else
    ``(None, their steady-state errors)``."""
    bad = _diverged_row(claim, exps, tol, integral)
    return (bad, None) if bad else (None, [e.metrics["steady_state_error"] for e in exps])


def _pct(values) -> str:
    return ", ".join(f"{100 * v:+.2f} %" for v in values)


def overshoot_row(claim, exps, band=None, integral=False) -> str:
    """``| claim | measured | tolerance | verdict |`` for "no overshoot for any input".

    A step whose load never moves (:func:`never_moves`) has no overshoot to judge: it is
    named, and the verdict rests on the steps that move (none moving: not judged).
    """
    tol = f"overshoot < {100 * BAR:g} %"
    bad = _diverged_row(claim, exps, tol, integral)
    if bad:
        return bad
    moving = [e for e in exps if not never_moves(e)]
    stuck = [e for e in exps if never_moves(e)]
    os_ = [e.metrics["overshoot_pct"] for e in moving]
    measured = (f"max {max(os_):.3g} % ({', '.join(f'{e.amplitude_deg:g}' for e in moving)} deg)"
                if moving else "no step moves")
    if stuck:
        measured += "; " + "; ".join(f"at {e.amplitude_deg:g} deg {stuck_text(e, band)}" for e in stuck)
    verdict = _mark(max(os_) < 100 * BAR) if moving else "not judged (every step is stuck)"
    if moving and stuck:
        verdict += " for the steps that move"
    return _row(claim, measured, tol, verdict)


def large_overshoot_row(exps, band=None, integral=False) -> str:
    """The row of "LQG/LTR: some overshoot for large input" (a stuck large step: no overshoot to see)."""
    claim, tol = "LQG/LTR: some overshoot for large input", f"overshoot > {100 * BAR:g} %"
    big = max(exps, key=lambda e: e.amplitude_deg)
    bad = _diverged_row(claim, [big], tol, integral)
    if bad:
        return bad
    if never_moves(big):
        return _row(claim, f"at {big.amplitude_deg:g} deg {stuck_text(big, band)}", tol,
                    "**no** (stuck: the large step never moves)")
    return _row(claim, f"{big.metrics['overshoot_pct']:.3g} % at {big.amplitude_deg:g} deg (peak y/r = "
                       f"{big.metrics['peak']:.3f})", tol, _mark(big.metrics["overshoot_pct"] > 100 * BAR))


def slow_small_row(exps, band=None, integral=False):
    """``(row, verdict)`` of "LQG/LTR: very slow response for small input".

    The verdict compares when the small and the large step come to rest at their own final
    values; a small step whose load never moves gets the verdict "stuck" (it did not
    respond at all, which is neither a slow nor a fast response), and a stuck large step
    leaves nothing to compare with. A small step not at rest by the end of the run
    (:func:`at_rest`) comes to rest no earlier than it enters its own band (or the run
    ends): slow if that alone is more than 1.5 x the large step's time, else not judged.
    ``verdict`` is True/False, or None where the claim is not judged.
    """
    claim = "LQG/LTR: very slow response for small input"
    tol = "small step at rest more than 1.5 x later than the large one"
    small = min(exps, key=lambda e: e.amplitude_deg)
    big = max(exps, key=lambda e: e.amplitude_deg)
    bad = _diverged_row(claim, [small, big], tol, integral)
    if bad:
        return bad, None
    if never_moves(small):
        return (_row(claim, f"at {small.amplitude_deg:g} deg {stuck_text(small, band)}", tol,
                     f"**stuck**: the small step never moves, {100 * small.metrics['steady_state_error']:.2f} % "
                     "error (no response, not a slow one)"), None)
    t_s = small.metrics["settling_time_own_s"]
    t_b = big.metrics["settling_time_own_s"]
    if never_moves(big):
        return (_row(claim, f"at {small.amplitude_deg:g} deg at rest after {_fmt(t_s, 3)} s; at "
                            f"{big.amplitude_deg:g} deg {stuck_text(big, band)}", tol,
                     "not judged (the large step never moves)"), None)
    measured = (f"at {small.amplitude_deg:g} deg the response comes to rest (2 % of its own final value) "
                f"after {_fmt(t_s, 3)} s, at {big.amplitude_deg:g} deg after {_fmt(t_b, 3)} s")
    if not at_rest(big):
        return (_row(claim, measured, tol, f"not judged (LQG/LTR's large step {not_at_rest_text([big], integral)})"),
                None)
    if at_rest(small):
        slow = t_s > 1.5 * t_b
        return _row(claim, measured, tol, _mark(slow)), slow
    # not at rest by the end of the run: it comes to rest at t_s (in its own band) or later
    t_lb = _t_end(small) if math.isnan(t_s) else t_s
    if t_lb > 1.5 * t_b:
        t_late = AT_REST_SHARE * _t_end(small)
        return (_row(claim, measured + f" (a lower bound for the small step: not at rest by {t_late:.3g} s, "
                            f"{100 * AT_REST_SHARE:.0f} % of the run)", tol, "yes"), True)
    return _row(claim, measured, tol, f"not judged (the small step {not_at_rest_text([small], integral)})"), None


def _within_band(exps, ss, e_max) -> str:
    """``"; abs(r - y) within the dead band 0.239 deg"`` (or beyond it; "" without a band)."""
    if e_max is None:
        return ""
    if e_max == 0.0:          # T_c = 0: no load is held by friction, nothing to be within
        return "; no stiction dead band (T_c = 0)"
    inside = all(abs(v) * math.radians(e.amplitude_deg) <= e_max * (1 + _BAND_RTOL) + 1e-12 for v, e in zip(ss, exps))
    return f"; abs(r - y) {'within' if inside else 'beyond'} the dead band {math.degrees(e_max):.3g} deg"


def steady_state_row(q, e_max=None, integral=False) -> str:
    """"QLQG/LTR: no steady-state error for any constant input": every step at rest within the bar."""
    claim = "QLQG/LTR: no steady-state error for any constant input"
    tol = f"abs(1 - {y_end(q)}/r) < {100 * BAR:g} % at every step"
    bad, ss = _steady_state_errors(claim, q, tol, integral)
    if bad:
        return bad
    moving = not_at_rest_text(q, integral)
    return _row(claim, _pct(ss) + _within_band(q, ss, e_max), tol,
                f"not judged ({moving})" if moving else _mark(max(abs(v) for v in ss) < BAR))


def spread_row(q, integral=False) -> str:
    """"QLQG/LTR: responses insensitive to the input magnitude": the largest gap of y/r between steps."""
    claim, tol = "QLQG/LTR: responses insensitive to the input magnitude", "< 0.1"
    bad = _diverged_row(claim, q, tol, integral)
    if bad:
        return bad
    sp = _spread(q)
    return _row(claim, f"max over t of abs(y/r(a) - y/r(b)) = {sp:.3g}", tol, _mark(sp < 0.1))


def settling_row(q, integral=False) -> str:
    """"QLQG/LTR: settling time about 0.4 s" for another servo: shown, not judged (the paper's number)."""
    claim = "QLQG/LTR: settling time about 0.4 s"
    bad = _diverged_row(claim, q, "-", integral)
    if bad:
        return bad
    st = [e.metrics["settling_time_s"] for e in q]
    return _row(claim, ", ".join("not settled" if math.isnan(s) else f"{s:.3f} s" for s in st), "-",
                "not judged (0.4 s is the paper's servo's)")


def lqg_error_row(l, integral=False) -> str:
    """"LQG/LTR: a steady-state error for constant inputs", judged on the steps at rest (stuck ones too)."""
    claim = "LQG/LTR: a steady-state error for constant inputs"
    tol = f"abs(1 - {y_end(l)}/r) >= {100 * BAR:g} % at some step at rest"
    bad, ss = _steady_state_errors(claim, l, tol, integral)
    if bad:
        return bad
    rest = [(v, e) for v, e in zip(ss, l) if at_rest(e)]
    moving = not_at_rest_text(l, integral)
    if not rest:
        return _row(claim, _pct(ss), tol, f"not judged ({moving})")
    verdict = _mark(max(abs(v) for v, _ in rest) >= BAR)
    if moving:
        verdict += (f" at the steps at rest ({and_list([f'{e.amplitude_deg:g}' for _, e in rest])} deg); "
                    f"{moving}")
    return _row(claim, _pct(ss), tol, verdict + " (its size, about 0.2 in the paper, is not judged)")


def keeps_row(q, l, band=None, integral=False) -> str:
    """"QLQG/LTR keeps the performance where LQG/LTR loses it (small input)".

    The claim contrasts the two loops at the smallest step: LQG/LTR loses the performance
    there (its error at rest beyond the bar), QLQG/LTR keeps it (its error at rest within the
    bar). Where LQG/LTR loses nothing there is nothing to keep, and a QLQG/LTR load that
    never moves keeps nothing; a stuck LQG/LTR step is at rest, with its error.
    """
    claim = "QLQG/LTR keeps the performance where LQG/LTR loses it (small input)"
    tol = f"QLQG/LTR's error within {100 * BAR:g} %, LQG/LTR's not"
    sq = min(q, key=lambda e: e.amplitude_deg)
    sl = min(l, key=lambda e: e.amplitude_deg)
    bad = _diverged_row(claim, [sq, sl], tol, integral)
    if bad:
        return bad
    eq, el = abs(sq.metrics["steady_state_error"]), abs(sl.metrics["steady_state_error"])
    nq, nl = compensator_label("qlqg", integral), compensator_label("lqg", integral)
    measured = f"steady-state error at {sq.amplitude_deg:g} deg: {nq} {100 * eq:.2f} %, {nl} {100 * el:.2f} %"
    moving = not_at_rest_text([sq, sl], integral)
    if never_moves(sq):
        verdict = f"**no** ({nq} at {sq.amplitude_deg:g} deg: {stuck_text(sq, band)})"
    elif moving:
        verdict = f"not judged ({moving})"
    elif el < BAR:
        verdict = f"not judged ({nl} loses no performance at small input on this servo)"
    elif eq < BAR:
        verdict = "yes"
    else:
        verdict = (f"**no** ({nq}'s {100 * eq:.2f} % is beyond {100 * BAR:g} %"
                   + (f", though smaller than {nl}'s)" if eq < el else ")"))
    return _row(claim, measured, tol, verdict)


def specs_row(d) -> str | None:
    """"QLQG/LTR meets specs 2-4 over the whole operating range", from the design's own specs."""
    from design.specs import SpecBounds

    specs = {k: s for k, s in (d.specs or {}).items() if isinstance(s, dict) and "pass" in s}
    if not specs:
        return None
    b = SpecBounds.from_dict(getattr(d.options, "spec_bounds", None))
    words = {"crossover": "spec 2 (crossover)",
             "sensitivity": f"spec 3 (sigma(S) for w <= {b.sensitivity_up_to_rad_s:g} rad/s)",
             "complementary_sensitivity":
                 f"spec 4 (sigma(T_cl) for w >= {b.complementary_sensitivity_from_rad_s:g} rad/s)",
             "closed_loop_stability": "closed-loop stability"}
    failed = [words.get(k, k.replace("_", " ")) for k, s in specs.items() if not s["pass"]]
    whose = "the bounds of section 3" if b.is_paper() else "this design's own bounds (`[specs]`)"
    return _row("QLQG/LTR meets specs 2-4 over the whole operating range",
                "all pass" if not failed else "misses " + ", ".join(failed), f"{whose} at every operating point",
                _mark(not failed))

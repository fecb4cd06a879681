"""The building blocks of the report's verdicts on the paper's claims: stuck steps, the stiction dead band, overshoot and speed rows."""
from __future__ import annotations

import math

import numpy as np

from report.format import _fmt, _mark

__all__ = ["never_moves", "stuck_text", "deadband", "overshoot_row", "large_overshoot_row", "slow_small_row"]


def never_moves(e, threshold=None) -> bool:
    """True if the response never leaves zero: ``max_t |y/r| < threshold`` (the 2 % settling band).

    The step metrics judge a response by bands of ``threshold`` times the command; a response
    that never gets that far from its start is at rest by every one of them, so its "settling
    to its own final value" measures nothing and a verdict on its speed or overshoot would be
    computed from a response that is not there. Such a load is stuck (held by the friction).
    """
    from cosim.metrics import SETTLING_THRESHOLD

    threshold = SETTLING_THRESHOLD if threshold is None else threshold
    y, r = np.asarray(e.y, dtype=float), float(np.ravel(e.r)[-1])
    return bool(np.max(np.abs(y / r)) < threshold)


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


#: Relative slack of "within the dead band": the measured error is a simulated number and
#: e_max a computed one; both carry the co-simulation's rounding, far below this.
_BAND_RTOL = 0.01


def overshoot_row(claim, exps, band=None) -> str:
    """``| claim | measured | tolerance | verdict |`` for "no overshoot for any input".

    A step whose load never moves (:func:`never_moves`) has no overshoot to judge: it is
    named, and the verdict rests on the steps that move (none moving: not judged).
    """
    moving = [e for e in exps if not never_moves(e)]
    stuck = [e for e in exps if never_moves(e)]
    os_ = [e.metrics["overshoot_pct"] for e in moving]
    measured = (f"max {max(os_):.3g} % ({', '.join(f'{e.amplitude_deg:g}' for e in moving)} deg)"
                if moving else "no step moves")
    if stuck:
        measured += "; " + "; ".join(f"at {e.amplitude_deg:g} deg {stuck_text(e, band)}" for e in stuck)
    verdict = _mark(max(os_) < 0.5) if moving else "not judged (every step is stuck)"
    if moving and stuck:
        verdict += " for the steps that move"
    return f"| {claim} | {measured} | overshoot < 0.5 % | {verdict} |"


def large_overshoot_row(exps, band=None) -> str:
    """The row of "LQG/LTR: some overshoot for large input" (a stuck large step: no overshoot to see)."""
    big = max(exps, key=lambda e: e.amplitude_deg)
    if never_moves(big):
        return (f"| LQG/LTR: some overshoot for large input | at {big.amplitude_deg:g} deg "
                f"{stuck_text(big, band)} | overshoot > 0.5 % | **no** (stuck: the large step never moves) |")
    return (f"| LQG/LTR: some overshoot for large input | {big.metrics['overshoot_pct']:.3g} % at "
            f"{big.amplitude_deg:g} deg (peak y/r = {big.metrics['peak']:.3f}) | overshoot > 0.5 % | "
            f"{_mark(big.metrics['overshoot_pct'] > 0.5)} |")


def slow_small_row(exps, band=None):
    """``(row, verdict)`` of "LQG/LTR: very slow response for small input".

    The verdict compares when the small and the large step come to rest at their own final
    values; a small step whose load never moves gets the verdict "stuck" (it did not
    respond at all, which is neither a slow nor a fast response), and a stuck large step
    leaves nothing to compare with. ``verdict`` is True/False, or None for those.
    """
    small = min(exps, key=lambda e: e.amplitude_deg)
    big = max(exps, key=lambda e: e.amplitude_deg)
    tol = "small step at rest more than 1.5 x later than the large one"
    if never_moves(small):
        return (f"| LQG/LTR: very slow response for small input | at {small.amplitude_deg:g} deg "
                f"{stuck_text(small, band)} | {tol} | **stuck**: the small step never moves, "
                f"{100 * small.metrics['steady_state_error']:.2f} % error (no response, not a slow one) |",
                None)
    t_s = small.metrics["settling_time_own_s"]
    t_b = big.metrics["settling_time_own_s"]
    if never_moves(big):
        return (f"| LQG/LTR: very slow response for small input | at {small.amplitude_deg:g} deg at rest "
                f"after {_fmt(t_s, 3)} s; at {big.amplitude_deg:g} deg {stuck_text(big, band)} | {tol} | "
                f"not judged (the large step never moves) |", None)
    slow = (not math.isnan(t_s)) and (math.isnan(t_b) or t_s > 1.5 * t_b)
    return (f"| LQG/LTR: very slow response for small input | at {small.amplitude_deg:g} deg the "
            f"response comes to rest (2 % of its own final value) after {_fmt(t_s, 3)} s, at "
            f"{big.amplitude_deg:g} deg after {_fmt(t_b, 3)} s | {tol} | {_mark(slow)} |", slow)

"""The QLQG/LTR design, paper section 2 (procedure steps 1-15) and section 4.

:func:`design` runs the whole method on a plant:

1. the LQG/LTR design of section 4.1 (every element replaced by the linear
   gain ``linear_gain``): the TFL (Eq. (41), (9), (10)) and ``G`` (Eq. (15));
2. steps 5-13 for every operating point ``R`` (:func:`design.iteration.solve_operating_point`),
   warm-started from the previous point (see :func:`operating_points`);
3. step 14: the final constant ``G`` by a documented rule (:func:`select_gain`)
   and the relation ``N_c(sigma_z2)`` of the compensator's element (Fig. 9);
4. step 15: the IRIDF synthesis of the compensator's nonlinear function
   (Fig. 10, :func:`design.iridf.synthesize`);
5. the frequency-domain checks of specs 2-4 (:mod:`design.spec_checks`), when asked for.

The data it makes (:class:`~design.record.DesignOptions`, :class:`~design.record.LQGLTR`,
:class:`~design.record.Design`) are :mod:`design.record`'s, named here too.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DesignError, NoFixedPointError
from .exact_qlqr import solve_exact
from .iteration import solve_operating_point
from .ltr import control_gain
from .plant import Plant, servo_plant
# The design's data classes live in design.record (what design.io reads and writes); named here too.
from .record import (DEFAULT_GAIN_RULE, DEFAULT_R, LQGLTR, PAPER_MU, Design, DesignOptions,  # noqa: F401
                     _number, describe_gain_rule)
from .tfl import design_tfl

#: Section 4.1's gain replacing the element in the LQG/LTR design ("T_c sgn(x) assumed as x").
PAPER_LINEAR_GAIN = 1.0

__all__ = [
    "DesignOptions",
    "LQGLTR",
    "Design",
    "design",
    "lqg_ltr_design",
    "operating_points",
    "select_gain",
    "describing_relation",
    "DEFAULT_R",
    "DEFAULT_GAIN_RULE",
]


def lqg_ltr_design(plant, options=None, integral=None):
    """The LQG/LTR design of section 4.1: TFL and ``G`` for the linearized plant.

    Every element is replaced by ``options.linear_gain`` (the paper replaces
    ``T_c sgn(x)`` by ``x``), the TFL is designed by Eq. (41), (9), (10) and
    the LTR gain by Eq. (15).

    Parameters
    ----------
    plant : Plant
    options : DesignOptions, optional
    integral : dict, optional
        For the integral design (``plant`` augmented, :mod:`design.integral`):
        ``zero_rad_s`` and ``crossover_rad_s`` of the target loop ``(s + w_I)/s^2``.

    Returns
    -------
    tfl : TFL
    lqg : LQGLTR
    """
    options = options or DesignOptions()
    gain = PAPER_LINEAR_GAIN if options.linear_gain is None else options.linear_gain
    N_lin = plant.N(gain)
    plant.check_linearized(gain, what=f"the LQG/LTR plant (linear_gain={gain:g})")
    if integral is None:
        tfl = design_tfl(N_lin, plant.C, mu=options.mu, crossover_rad_s=options.crossover_rad_s)
    else:
        from .integral import integral_z_d
        tfl = design_tfl(N_lin, plant.C, crossover_rad_s=integral["crossover_rad_s"],
                         z_d=integral_z_d(N_lin, integral["zero_rad_s"]))
    G, S = control_gain(N_lin, plant.B, plant.C, options.rho)
    source = "paper" if options.linear_gain is None else "given"
    return tfl, LQGLTR(rho=options.rho, linear_gain=gain, G=G, S=S, linear_gain_source=source)


def _filter(plant, options, tfl, integral=None):
    """H for the iteration: fixed, or step 7 redone on N(N_x) with the same mu."""
    if options.filter == "fixed":
        return tfl.H
    if integral is not None:
        from .integral import integral_z_d
        return lambda N: design_tfl(N, plant.C, mu=tfl.mu, z_d=integral_z_d(N, integral["zero_rad_s"])).H
    return lambda N: design_tfl(N, plant.C, mu=tfl.mu).H


def _friction_range(plant, options):
    """The design plant of a friction range: its Coulomb elements at the range's middle, and the
    compensator's friction-model level ``T_c_model``, the same middle (see DesignOptions)."""
    if options.T_c_min is None:
        return plant, None
    coulomb = [el for el in plant.elements if el.kind == "coulomb"]
    if not coulomb:
        raise DesignError(f"a friction range (T_c_min={options.T_c_min:g}, T_c_max={options.T_c_max:g}) "
                          "needs a plant with a Coulomb friction element")
    T_c = float(f"{0.5 * (options.T_c_min + options.T_c_max):.16g}")      # as an FMU start value holds it
    given = [float(el.params["T_c"]) for el in coulomb if float(el.params["T_c"]) != T_c]
    if given:
        import warnings

        from .errors import DesignWarning
        warnings.warn(f"the plant's T_c = {given[0]:g} N.m is replaced by the middle of the friction range "
                      f"T_c_min = {options.T_c_min:g} ... T_c_max = {options.T_c_max:g} N.m: T_c = {T_c:g} N.m",
                      DesignWarning, stacklevel=3)
    elements = tuple({"kind": el.kind, "params": ({**el.params, "T_c": T_c} if el.kind == "coulomb"
                                                  else dict(el.params)),
                      "input_row": el.input_row.tolist(), "output_col": el.output_col.tolist()}
                     for el in plant.elements)
    params = None if plant.parameters is None else {**plant.parameters, "T_c": T_c}
    return Plant(plant.A0, plant.B, plant.C, elements, parameters=params), T_c


def prepare(plant, options):
    """The plant the stages run on and the integral design's data: ``(plant, T_c_model, integral)``.

    A friction range sets the plant's friction to its middle; ``integral = true``
    augments the plant (:mod:`design.integral`); ``integral`` is None otherwise.
    """
    plant, T_c_model = _friction_range(plant, options)
    plant, integral = _integral(plant, options)
    return plant, T_c_model, integral


def _integral(plant, options):
    """``(augmented plant, integral dict)`` for ``options.integral``, else ``(plant, None)``."""
    if not options.integral:
        return plant, None
    from .integral import (INTEGRAL_CROSSOVER_FACTOR, INTEGRAL_ZERO_RATIO, PREFILTER_RATIO,
                           integral_plant)
    augmented = integral_plant(plant)
    if options.crossover_rad_s is not None:
        base = options.crossover_rad_s
    else:        # the crossover the options' mu gives the paper's TFL on the plant itself (Eq. (41) shapes
        # the loop to the target whatever the element's gain, so the paper's gain serves)
        gain = PAPER_LINEAR_GAIN if options.linear_gain is None else options.linear_gain
        base = design_tfl(plant.N(gain), plant.C, mu=options.mu).crossover_rad_s
    w_c = INTEGRAL_CROSSOVER_FACTOR * base
    w_I = INTEGRAL_ZERO_RATIO * w_c
    # the prefilter pole to 16 significant digits: what an FMU's start value holds (%.16g), so that
    # the FMUs' start value, the pythonfmu FMU's run-time value and the native FMU's are one float
    return augmented, {"zero_rad_s": w_I, "prefilter_rad_s": float(f"{PREFILTER_RATIO * w_I:.16g}"),
                       "base_crossover_rad_s": base, "crossover_rad_s": w_c}


def _log_sigma(op):
    return np.log(np.concatenate([op.statistics.sigma_plant_inputs, op.statistics.sigma_compensator_inputs]))


def _starts(points, R, options, lqg):
    """Start points of the iteration at ``R``, best first (see :func:`operating_points`)."""
    cold = {"gains0": lqg.linear_gain if lqg is not None else
            (PAPER_LINEAR_GAIN if options.linear_gain is None else options.linear_gain)}
    if lqg is not None and lqg.S is not None:
        cold["S0"] = lqg.S
    if not (options.warm_start and points):
        return [cold]
    prev = points[-1]
    logs = _log_sigma(prev)
    if len(points) >= 2:
        pp = points[-2]
        slope = (logs - _log_sigma(pp)) / (math.log(prev.R) - math.log(pp.R))
    else:
        slope = 0.5
    warm = {"S0": prev.S, "jacobian0": prev.jacobian}
    return [dict(warm, sigma0=np.exp(logs + slope * (math.log(R) - math.log(prev.R)))),
            dict(warm, sigma0=np.exp(logs)), cold]


def _gains_text(g):
    return "[" + ", ".join(f"{float(x):.4g}" for x in np.ravel(g)) + "]"


def _defect_text(plant, gains):
    """``"its mode at s = ... is not controllable from u"`` for a PBH defect at ``gains``, or None."""
    from .plant import pbh_defects

    defects = pbh_defects(plant.N(gains), plant.B, plant.C)
    if not defects:
        return None
    lam, label = defects[0]
    noun = "controllable from u" if label == "stabilizable" else "observable from y"
    return f"the linearized plant's mode at s = {complex(lam):.3g} is not {noun} to working precision"


#: Why an element's huge describing gain makes an operating point useless, in the servo's words.
_STUCK = "the element's describing gain dominates the plant (for Coulomb friction: the load is as good as stuck)"


def _stuck(plant, failures):
    """Why every failed iteration ended where the plant is not admissible (PBH), or None.

    An iteration that fails where [N, B] is not stabilizable (or [N, C] not
    detectable) to working precision failed because the linearized element
    dominates the plant there, not for want of iterations.
    """
    text = None
    for exc in failures:
        record = getattr(exc, "record", None)
        if not record:
            return None
        defect = _defect_text(plant, record[-1]["gains_plant"])
        if defect is None:
            return None
        text = f"it failed at plant describing gains {_gains_text(record[-1]['gains_plant'])}, where {defect}"
    return text


def operating_points(plant, options, tfl, lqg=None, dropped=None, integral=None):
    """Steps 5-13: the describing-gain iteration at every operating point ``R``.

    Warm start (``options.warm_start``): the first point starts from the DF
    gains ``linear_gain`` (step 6 estimate of the linear design); each next
    point starts from standard deviations extrapolated from the previous
    points in ``log sigma`` versus ``log R`` (one previous point: the linear
    law ``sigma ~ sqrt(R)``; two or more: the secant through the last two),
    and reuses the previous CARE solution and secant Jacobian. The result is
    the same fixed point to the tolerance; only the number of iterations drops.
    If the iteration fails from that start, it is tried again from the
    previous point's standard deviations, then from the linear design's gains.

    An ``R`` at which the iteration runs away (:class:`~design.errors.NoFixedPointError`:
    no fixed point exists there, e.g. a command too weak to keep the load
    moving against its friction), or whose fixed point fails section 2.2's
    condition ([N, B] stabilizable, [N, C] detectable, to working precision),
    is left out; it is appended to ``dropped`` as ``{"R": R, "reason": message}``.
    Any other failure is raised.

    Returns
    -------
    tuple of OperatingPoint
        In the order of ``options.R``, without the dropped ones.

    Raises
    ------
    DesignError
        If no ``R`` has a fixed point, or the iteration fails at an ``R`` for
        another reason (the message says which start points were tried).
    """
    H = _filter(plant, options, tfl, integral)
    points = []
    dropped = [] if dropped is None else dropped
    for R in options.R:
        failures, op = [], None
        for kw in _starts(points, R, options, lqg):
            try:
                op = solve_operating_point(
                    plant, R, H, options.rho, W=options.W, V=options.V, tol=options.tol,
                    max_iter=options.max_iter, damping=options.damping, **kw)
                break
            except DesignError as exc:   # ConvergenceError, NoFixedPointError, a bad start point
                failures.append(exc)
        if op is None:
            runaway = [e for e in failures if isinstance(e, NoFixedPointError)]
            if runaway:
                e = runaway[0]
                dropped.append({"R": float(R), "reason": (
                    f"no fixed point: the describing gains ran away, plant {_gains_text(e.record[0]['gains_plant'])}"
                    f" -> {_gains_text(e.record[-1]['gains_plant'])} (the standard deviations of the elements' "
                    f"inputs, in plant and compensator, moved monotonically by up to a factor "
                    f"{math.exp(e.drift):.3g}), without meeting the statistics they produce; the command is too "
                    "weak to keep the element's input moving (for Coulomb friction: the load sticks)")})
                continue
            stuck = _stuck(plant, failures)
            if stuck is not None:
                dropped.append({"R": float(R), "reason": f"no admissible fixed point: {stuck}; {_STUCK}"})
                continue
            others = [R2 for R2 in options.R if R2 != R]
            raise DesignError(
                f"operating point R = {R:g}: the describing-gain iteration failed from each of its "
                f"{len(failures)} start points; the last: {failures[-1]}. Raise max_iter (now "
                f"{options.max_iter}), or leave R = {R:g} out of [design] R "
                f"(e.g. R = [{', '.join(f'{x:g}' for x in others)}])") from failures[-1]
        if options.psi:      # exact QLQR, Eq. (16)-(17) with (35), started from the Psi = 0 point
            exact = solve_exact(plant, op, H, options.rho, W=options.W, V=options.V)
            op = exact.operating_point(H(plant.N(exact.gains_plant)) if callable(H) else H)
        defect = _defect_text(plant, op.gains_plant)    # section 2.2 at the fixed point (PBH)
        if defect is not None:
            dropped.append({"R": float(R), "reason": (
                f"the fixed point (plant describing gains {_gains_text(op.gains_plant)}) is not admissible: "
                f"{defect}; {_STUCK}")})
            continue
        points.append(op)
    if not points:
        raise DesignError(
            f"no operating point of R = [{', '.join(f'{x:g}' for x in options.R)}] has a fixed point of the "
            f"describing-gain iteration (the first: {dropped[0]['reason']}); choose larger command "
            "intensities R in [design] R")
    return tuple(points)



def select_gain(points, rule=None):
    """Step 14: the final constant control gain ``G`` by a documented rule.

    Rules (``rule["rule"]``):

    * ``"operating_point"`` with ``"R"``: ``G`` of the operating point whose
      ``R`` is nearest in ``log R`` (default ``R = 1e-4``, the log-middle of
      1e-1 ... 1e-7: the paper's ``[10, 0.03, 9.55, 0.0015]`` is that point's
      gain rounded);
    * ``"mean"``: the element-wise mean over the operating points;
    * ``"median"``: the element-wise median;
    * ``"given"`` with ``"G"``: a user-given gain (e.g. the paper's printed one).

    Parameters
    ----------
    points : sequence of OperatingPoint
    rule : mapping, optional
        Default :data:`DEFAULT_GAIN_RULE`.

    Returns
    -------
    G : (m, n) ndarray

    Raises
    ------
    DesignError
        For an unknown rule or bad rule parameters.
    """
    rule = dict(DEFAULT_GAIN_RULE if rule is None else rule)
    if not points:
        raise DesignError("no operating points to select a control gain from")
    Gs = np.array([op.G for op in points])
    kind = rule.get("rule")
    allowed = {"operating_point": {"rule", "R"}, "mean": {"rule"}, "median": {"rule"},
               "given": {"rule", "G"}}
    if kind not in allowed:
        raise DesignError(f"unknown gain rule {kind!r}; known: {sorted(allowed)}")
    extra = sorted(set(rule) - allowed[kind])
    if extra:
        raise DesignError(f"gain rule {kind!r} takes no key(s) {extra}")
    if kind == "operating_point":
        R = _number("gain_rule R", rule.get("R"), positive=True)
        i = int(np.argmin([abs(math.log(op.R) - math.log(R)) for op in points]))
        return np.array(points[i].G)
    if kind == "mean":
        return Gs.mean(axis=0)
    if kind == "median":
        return np.median(Gs, axis=0)
    from .plant import non_number

    if rule.get("G") is not None and non_number(rule["G"]) is not None:
        raise DesignError(f"gain rule 'given' needs G with {Gs[0].size} numbers, got the entry "
                          f"{non_number(rule['G'])[0]!r} (not a number) in G = {rule['G']!r}")
    G = np.asarray(rule.get("G"), dtype=float) if rule.get("G") is not None else None
    if G is None or G.size != Gs[0].size or not np.all(np.isfinite(G)):
        raise DesignError(f"gain rule 'given' needs G with {Gs[0].size} finite numbers, got {rule.get('G')!r}")
    return G.reshape(Gs[0].shape)


def describing_relation(points):
    """Step 14: ``N_c(sigma_z2)`` of each element at the operating points (Fig. 9).

    Returns
    -------
    list of dict
        Per element ``{"sigma_z2": ndarray, "N_c": ndarray}``: the standard
        deviation of the compensator element's input (``z2`` for the servo)
        and the compensator's describing gain, sorted by ascending sigma.
    """
    sig = np.array([op.statistics.sigma_compensator_inputs for op in points])
    gain = np.array([op.gains_compensator for op in points])
    out = []
    for k in range(sig.shape[1]):
        order = np.argsort(sig[:, k])
        out.append({"sigma_z2": sig[order, k], "N_c": gain[order, k]})
    return out


def _synthesize(relation, options):
    from . import iridf
    tables = []
    for k, rel in enumerate(relation):
        s, N = rel["sigma_z2"], rel["N_c"]
        if s.size < 2:
            return None          # one operating point: no relation to synthesize
        try:
            x, f = iridf.synthesize(s, N, **options.iridf)
        except (ValueError, TypeError) as exc:
            raise DesignError(f"IRIDF synthesis of element {k} failed: {exc}") from exc
        tables.append((np.asarray(x, dtype=float), np.asarray(f, dtype=float)))
    return tables


def _baseline_candidates(plant, points):
    """Describing gains to scale ``linear_gain`` to: the plant's at the middle operating point,
    then the others nearest to it in log R (single-element plants only)."""
    if plant.n_elements != 1 or not points:
        return []
    Rs = [float(np.ravel(op.R)[0]) for op in points]
    mid = math.log(sorted(Rs)[len(Rs) // 2])
    order = sorted(range(len(points)), key=lambda i: abs(math.log(Rs[i]) - mid))
    out = {}
    for i in order:
        g = float(np.ravel(points[i].gains_plant)[0])
        if math.isfinite(g) and g >= 0.0 and g not in out:     # 0: a linear plant (T_c = 0)
            out[g] = Rs[i]
    return list(out.items())


def gate_baseline(plant, options, tfl, lqg, points, integral=None):
    """The stability gate of the LQG/LTR baseline (:mod:`design.gate`), scaling ``linear_gain``.

    Section 4.1 replaces the friction by the gain 1 ("T_c sgn(x) assumed as x"): for the
    paper's servo a gain of the order of its describing gains, for a servo with a light
    load a huge damping its compensator then assumes (J_L = 2e-3 kg.m2: the loop is
    unstable while the load slides, +14 1/s). The method's intent is a gain of the
    plant's own order, so where the paper's 1 fails the gate the design scales it to the
    plant's describing gain at the middle operating point (then the others, nearest
    first), and says so in ``lqg_ltr.note``. A ``linear_gain`` the user gave is kept, or
    refused if it fails.

    Returns
    -------
    tfl, lqg, gate : TFL, LQGLTR, GateResult

    Raises
    ------
    DesignError
        If the given ``linear_gain``, or every candidate, fails the gate (the message names
        the regime and the gain).
    """
    from dataclasses import replace

    from .gate import gate_model_compensator

    def check(lq):
        return gate_model_compensator(plant, lq.G, tfl.H, points, kind="lqg", linear_gain=lq.linear_gain,
                                      crossover_rad_s=tfl.crossover_rad_s)

    gate = check(lqg)
    if gate.ok:
        return tfl, lqg, gate
    if options.linear_gain is not None:
        raise DesignError(f"[design] linear_gain = {options.linear_gain:g}: {gate.message()}; leave "
                          "linear_gain out (the design then scales it to the plant's describing gain) "
                          "or give one of the plant's order")
    tried = [f"{lqg.linear_gain:g}"]
    for g, R in _baseline_candidates(plant, points):
        tfl_g, lqg_g = lqg_ltr_design(plant, replace(options, linear_gain=g), integral)
        gate_g = check(lqg_g)
        if gate_g.ok:
            note = (f"linear_gain = {g:.4g}, the plant's describing gain at R = {R:g}, instead of "
                    f"section 4.1's {lqg.linear_gain:g}, with which {gate.message()}")
            return tfl_g, replace(lqg_g, linear_gain_source="scaled", note=note), gate_g
        tried.append(f"{g:.4g}")
    raise DesignError(f"no linear_gain makes the LQG/LTR baseline of section 4.1 pass the stability gate on "
                      f"this plant (tried {', '.join(tried)}; with the paper's 1: {gate.message()}): the "
                      "baseline cannot be made for this servo")


def _gate_qlqg(plant, tfl, points, G, nonlinearity):
    from .gate import gate_model_compensator

    slope = 0.0
    if nonlinearity:
        x, f = (np.asarray(a, dtype=float) for a in nonlinearity[0])
        slope = float(f[1] / x[1]) if x.size > 1 and x[1] > 0 else 0.0
    return gate_model_compensator(plant, G, tfl.H, points, kind="qlqg", slope_at_rest=slope,
                                  crossover_rad_s=tfl.crossover_rad_s)


def gate_qlqg(plant, tfl, points, G, nonlinearity, rule=None):
    """The stability gate of the QLQG/LTR compensator with its final constant G (:mod:`design.gate`).

    Step 14 keeps one G for every operating point; the paper's rule takes the middle point's.
    Where that G leaves the loop unstable at another operating point (a soft, heavy servo: the
    middle G at R = 1e-4 is unstable at R = 0.1 by +0.65 1/s), the rule ``operating_point`` takes
    the G of the kept point nearest to its R in log R whose loop passes at every point, which is
    the rule's intent (one G that holds over the whole operating range), and says so.

    Returns
    -------
    G, rule, gate, note : ndarray, dict, GateResult, str or None
        The final G, the rule it was taken by, its gate and why it is not the rule's own (None).

    Raises
    ------
    DesignError
        If the G fails and no operating point's G passes (or the rule is not ``operating_point``).
    """
    rule = dict(DEFAULT_GAIN_RULE if rule is None else rule)
    gate = _gate_qlqg(plant, tfl, points, G, nonlinearity)
    if gate.ok:
        return G, rule, gate, None
    if rule.get("rule") == "operating_point":
        R0 = math.log(float(rule.get("R", DEFAULT_GAIN_RULE["R"])))
        for op in sorted(points, key=lambda op: abs(math.log(float(np.ravel(op.R)[0])) - R0)):
            R = float(np.ravel(op.R)[0])
            g = _gate_qlqg(plant, tfl, points, op.G, nonlinearity)
            if g.ok:
                note = (f"G of the operating point R = {R:g} instead of the rule's R = {math.exp(R0):g}, with whose "
                        f"G {gate.message()}")
                return np.array(op.G), {"rule": "operating_point", "R": R}, g, note
    raise DesignError(f"{gate.message()}; no operating point's G holds the loop at every operating point: "
                      "the shipped compensator would diverge: change rho, mu (or crossover_rad_s) or the operating "
                      "points R")


def _specs(plant, tfl, lqg, points, G, bounds=None):
    from .spec_checks import design_specs      # python-control is imported only when specs are checked
    return design_specs(plant, tfl, lqg, points, G, bounds=bounds)


def design(plant=None, options=None, **overrides):
    """Run the QLQG/LTR design (paper sections 2 and 4).

    Parameters
    ----------
    plant : Plant, optional
        Default: the paper's servo (:func:`design.plant.servo_plant`).
    options : DesignOptions, optional
        Default: the paper's choices.
    **overrides
        Options given as keywords (e.g. ``rho=0.02``), applied on ``options``.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Naming the stage and the problem (bad plant, unstable loop,
        non-convergence, failed synthesis).

    Examples
    --------
    >>> d = design(specs=False, iridf={"n_points": 24})
    >>> [round(float(g), 2) for g in d.G[0]]
    [10.0, 0.03, 9.55, 0.0]
    """
    plant = servo_plant() if plant is None else plant
    if not isinstance(plant, Plant):
        raise DesignError(f"plant must be a design.plant.Plant, got {type(plant).__name__}")
    if options is None:
        options = DesignOptions.from_dict(overrides) if overrides else DesignOptions()
    elif overrides:
        d = options.to_dict()
        if "crossover_rad_s" in overrides and "mu" not in overrides:
            d["mu"] = None       # a requested crossover replaces the default mu
        if "integral" in overrides and "rho" not in overrides:
            d["rho"] = None      # the default rho of the integral design or of the paper's
        d.update(overrides)
        options = DesignOptions.from_dict(d)
    if not isinstance(options, DesignOptions):
        raise DesignError(f"options must be DesignOptions, got {type(options).__name__}")
    if options.tune:
        raise DesignError("tune = true: the knobs are searched by qlqg.studies.tune.tune_design (`qlqg design "
                          "--tune`); design() designs with the knobs it is given")
    plant, T_c_model, integral = prepare(plant, options)
    tfl, lqg = lqg_ltr_design(plant, options, integral)
    dropped = []
    points = operating_points(plant, options, tfl, lqg, dropped=dropped, integral=integral)
    tfl, lqg, gate_lqg = gate_baseline(plant, options, tfl, lqg, points, integral)
    relation = describing_relation(points)
    nonlinearity = _synthesize(relation, options)
    G, gain_rule, gate_q, gain_note = gate_qlqg(plant, tfl, points, select_gain(points, options.gain_rule),
                                                nonlinearity, options.gain_rule)
    stability = {"lqg": gate_lqg.to_dict(), "qlqg": gate_q.to_dict()}
    if gain_note:
        stability["gain_note"] = gain_note
    specs = _specs(plant, tfl, lqg, points, G, options.spec_bounds) if options.specs else {}
    return Design(plant=plant, options=options, tfl=tfl, lqg_ltr=lqg, operating_points=points,
                  gain_rule=dict(gain_rule), G=G, relation=relation,
                  nonlinearity=nonlinearity, specs=specs, dropped=tuple(dropped),
                  integral=None if integral is None else {k: v for k, v in integral.items()
                                                          if k != "crossover_rad_s"},
                  T_c_model=T_c_model, stability=stability)

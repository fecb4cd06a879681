"""A design tuned to the user's time-domain specs (``qlqg design --tune``, ``[design] tune = true``).

The QLQG/LTR method's knobs include the TFL crossover (through ``mu``) and integral action; the
user brings specs instead (:class:`design.step_specs.StepSpecs`: overshoot, 2 % settling,
steady-state error, peak torque, no hunting, at each step of ``amplitudes_deg``). The search:

1. **The truth, not a prediction.** Each candidate is designed (:func:`design.qlqg.design`) and
   its QLQG/LTR loop co-simulated with the stick-slip servo at every step of the specs
   (:func:`judged`), on the native FMUs' C models as the comparison runs them
   (:func:`qlqg.studies.comparison.simulate_loop`: Jacobi), with the experiments' communication
   step and horizon (:func:`qlqg.studies.experiments.spec_step`: 1 ms, or 50 steps within
   a shorter settling spec; :func:`~qlqg.studies.experiments.experiment_horizon`: at least 5
   settling specs); where the stability check calls the coupled loop unstable at that step, the
   largest step of the ladder it is stable at (:func:`~qlqg.studies.experiments.sized_step`), and
   a loop stable at none is refused, not judged.
2. **Margins.** Each spec's relative margin ``1 - achieved / bound`` (a step that does not settle,
   a limit cycle where ``hunting = false``, a diverged run: minus infinity); a candidate's margin
   is its least over the specs and steps, and it meets the specs where that is >= 0.
3. **The grid.** Crossovers ``w_top / 2^k`` for k = 0 ... 8, with ``w_top`` a quarter of the
   first resonance (the loop stays below it), each with the LTR weight ``rho`` at its default
   and 1e-4 and 1e-8 times it (a faster loop needs more recovery: on the paper's servo the
   integral design at 22 rad/s overshoots 3.2 % at 50 deg with rho = 1e-6, 1.2 % with 1e-8;
   a servo whose reflected motor inertia dwarfs its load needs 1e-10 to settle in 0.013 s);
   then the best crossover at 1e-2 and 1e2 times the best rho, and twice a grid of half the
   spacing around the best (sqrt(2), then 2^(1/4)) at its rho.
   Deterministic: the same servo and specs give the same candidates.
4. **Integral action** is switched on when no candidate without it meets the specs (a friction
   servo without it leaves ``T_c / (N_G |K(0)|)`` of error, which a settling or steady-state spec
   may not allow); the same grid then runs with ``integral = true``.
5. **The choice.** Among the candidates that meet every spec, the most margin; at equal margin
   (within :data:`TIE`), the fastest (least worst settling). A candidate's steps run in turn, and
   it stops (``pruned``) once its least margin falls below the best's so far less :data:`TIE`:
   a margin only falls with more steps, so it cannot win, and the choice is the same. None meets them: the nearest (most
   margin) is returned with, for each missed spec, the best value any candidate reached and what
   limits it (:meth:`Tuning.misses`).
6. **The native FMUs have the last word.** The chosen design is built as native FMUs for this
   machine (Plant.fmu and Controller.fmu in C, :func:`native_check`) and its steps co-simulated
   by the master: the specs are met only if they hold there too.

Specs 2-4 of the chosen design follow its crossover where the user did not give them (a bound at
the paper's value counts as not given), ``w_c`` the loop's own crossover at the operating point of
its G (spec 2's value there, :func:`design.pid.loop_crossover`; below the TFL's where friction
lowers the loop gain): spec 2's band ``w_c / 1.25 ... 1.25 w_c`` (the paper's 8 ... 12.5 rad/s
about its 10), spec 3's band a decade below ``w_c`` and spec 4's a decade above (the paper's 1
and 100 rad/s about 10), both at the paper's -20 dB.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from design.errors import DesignError
from design.step_specs import ACHIEVED, SPEC_WORDS

__all__ = ["design_for", "tune_design", "TuneError", "Tuning", "Candidate", "TIE", "spec_row", "spec_margins",
           "all_met", "finite_or_none", "ssp_rows", "native_check", "first_resonance", "followed_bounds", "SPEC_WORDS"]

log = logging.getLogger(__name__)

#: The status of a step whose load never moved (:func:`spec_row`).
STUCK = "stuck"
#: Margins closer than this are equal (then the fastest candidate wins).
TIE = 1e-3
#: The top of the searched crossovers as a fraction of the servo's first resonance.
TOP_FRACTION = 0.25
#: Halvings below the top on the coarse grid, and refinements of the grid around the best.
COARSE_HALVINGS, REFINEMENTS = 8, 2
#: The LTR weights tried at each crossover of the coarse grid, as factors of the design's default rho,
#: and then at the best crossover, as factors of the best rho.
RHO_FACTORS = (1.0, 1e-4, 1e-8)
RHO_REFINE = (1e-2, 1e2)


class TuneError(DesignError):
    """The specs cannot be met (or the servo cannot be tuned); ``tuning`` holds the search."""

    def __init__(self, message, tuning=None):
        super().__init__(message)
        self.tuning = tuning


def first_resonance(plant):
    """The servo's first resonance [rad/s]: ``sqrt(K_G (1/J_L + 1/(N_G^2 J_m)))`` of its parameters,
    else the largest modulus of the model's complex poles (of all its poles if none is complex)."""
    p = plant.parameters
    if p is not None and all(k in p for k in ("K_G", "J_L", "N_G", "J_m")):
        return math.sqrt(p["K_G"] * (1.0 / p["J_L"] + 1.0 / (p["N_G"] ** 2 * p["J_m"])))
    poles = np.linalg.eigvals(np.asarray(plant.A0, dtype=float))
    complex_ = [abs(z) for z in poles if abs(z.imag) > 1e-9 * max(1.0, abs(z))]
    return float(max(complex_ or [abs(z) for z in poles]))


def followed_bounds(given, crossover):
    """Specs 2-4 about ``crossover`` (see the module docstring), keeping the user's own bounds."""
    from design.specs import OMEGA_RANGE, PAPER_SPEC_BOUNDS, SpecBounds

    rule = {"crossover_min_rad_s": crossover / 1.25, "crossover_max_rad_s": crossover * 1.25,
            "sensitivity_up_to_rad_s": max(OMEGA_RANGE[0], crossover / 10.0),
            "complementary_sensitivity_from_rad_s": min(OMEGA_RANGE[1], crossover * 10.0)}
    own = {k: v for k, v in given.to_dict().items() if v != getattr(PAPER_SPEC_BOUNDS, k)}
    return SpecBounds.from_dict({**rule, **own})


def spec_row(res, amp):
    """What the step ``res`` (a :class:`qlqg.studies.comparison.LoopResult`) of amplitude ``amp`` [rad]
    achieves: ``overshoot_pct``, ``settling_time_s`` (NaN: not settled), ``steady_state_error_pct``
    (``|1 - y(T)/r|``), ``peak_torque_Nm``, ``hunting`` (the load reverses at least
    :data:`qlqg.studies.comparison.OSCILLATION_REVERSALS` times in the last second: a limit cycle;
    None for a diverged or stuck run) and ``status``: ``"ok"``, ``"diverged"`` or :data:`STUCK` (the
    load never leaves the 2 % band about its start: a response that never moves meets no spec)."""
    from qlqg.cosim.metrics import SETTLING_THRESHOLD
    from qlqg.studies.comparison import OSCILLATION_REVERSALS, _step_metrics

    m = _step_metrics(res, amp)
    status = m["status"]
    if status == "ok" and float(np.max(np.abs(np.asarray(res.y) / amp))) < SETTLING_THRESHOLD:
        status = STUCK          # the load never left its start: no spec is met by not moving
    return {"overshoot_pct": m["overshoot_pct"], "settling_time_s": m["settling_time_s"],
            "steady_state_error_pct": abs(m["steady_state_error_pct"]), "peak_torque_Nm": m["peak_torque_Nm"],
            "hunting": bool(m["reversals_last_s"] >= OSCILLATION_REVERSALS) if status == "ok" else None,
            "status": status}


def spec_margins(specs, rows):
    """``{spec key: {amplitude_deg: margin}}``: ``1 - achieved / bound``; -inf where the step
    did not settle, hunts where that is refused, diverged or never moved (stuck)."""
    out = {}
    for key, bound in specs.bounds().items():
        per = out[key] = {}
        for deg, row in rows.items():
            value = row[ACHIEVED[key]]
            if row["status"] != "ok" or value is None or (isinstance(value, float) and math.isnan(value)):
                per[deg] = -math.inf
            elif key == "hunting":
                per[deg] = -math.inf if value else 1.0
            else:
                per[deg] = 1.0 - float(value) / float(bound)
    return out


def all_met(margins):
    """Whether every margin of :func:`spec_margins` is >= 0: every spec holds at every step."""
    return all(m >= 0.0 for per in margins.values() for m in per.values())


def finite_or_none(v):
    """``v`` as a float, or None for None, NaN and infinities (what JSON and the report's cells take)."""
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _json_value(v):
    """A worst value as design.json keeps it: a bool as it is, a number finite or None."""
    return v if isinstance(v, bool) else finite_or_none(v)


def _worst(rows, key):
    """The worst achieved value of spec ``key`` over the steps ``rows`` (inf where a step has none,
    not settled or diverged; for ``hunting``, whether any step hunts or has no verdict)."""
    values = [r[ACHIEVED[key]] for r in rows.values()]
    if key == "hunting":
        return any(v is not False for v in values)
    return math.inf if any(v is None or math.isnan(v) for v in values) else max(values, default=None)


@dataclass
class Candidate:
    """One design of the search: its knobs, its steps and margins, or why the method refused it."""

    crossover_rad_s: float          # asked of the design (the integral design crosses 1.35 times higher)
    integral: bool
    rho: float
    rows: dict = field(default_factory=dict)
    margins: dict = field(default_factory=dict)
    error: str | None = None
    horizon_s: float | None = None     # the steps' duration (the experiments' horizon of its design)
    step_s: float | None = None        # and their communication step (the experiments')
    pruned: bool = False               # stopped after a step that already lost to the best

    @property
    def margin(self):
        """The least margin over the specs and steps (-inf for a refused design)."""
        values = [m for per in self.margins.values() for m in per.values()]
        return min(values) if values and self.error is None else -math.inf

    @property
    def meets(self):
        return self.error is None and not self.pruned and self.margin >= 0.0

    @property
    def settling(self):
        """The worst 2 % settling time over the steps (inf where one does not settle)."""
        values = [r["settling_time_s"] for r in self.rows.values()]
        if not values or any(v is None or math.isnan(v) for v in values):
            return math.inf
        return max(values)

    def worst(self, key):
        """The worst achieved value of spec ``key`` over the steps (None for a refused design)."""
        if not self.rows or self.error is not None:
            return None
        return _worst(self.rows, key)

    def knobs(self):
        return f"crossover {self.crossover_rad_s:.4g} rad/s, rho {self.rho:g}, integral {'on' if self.integral else 'off'}"

    def describe(self):
        knobs = self.knobs()
        if self.error is not None:
            return f"{knobs}: {self.error}"
        parts = [f"{SPEC_WORDS[k][0]} {_value(self.worst(k), SPEC_WORDS[k][1])}" for k in self.margins]
        if self.pruned:
            steps = ", ".join(f"{a:g}" for a in self.rows)
            return (f"{knobs}: stopped after the {steps} deg step{'s' if len(self.rows) > 1 else ''}, margin "
                    f"{self.margin:+.3g} already below the best's (there: {', '.join(parts)})")
        return f"{knobs}: margin {self.margin:+.3g} ({'meets' if self.meets else 'misses'}; worst: {', '.join(parts)})"

    def to_dict(self):
        """JSON-ready (a non-finite margin or value as None)."""
        num = _json_value
        return {"crossover_rad_s": self.crossover_rad_s, "rho": self.rho, "integral": self.integral, "error": self.error,
                "pruned": self.pruned, "steps_deg": list(self.rows),
                "margin": num(self.margin), "meets": self.meets, "settling_time_s": num(self.settling),
                "overshoot_pct": num(max((r["overshoot_pct"] for r in self.rows.values()), default=None)),
                "peak_torque_Nm": num(max((r["peak_torque_Nm"] for r in self.rows.values()), default=None)),
                "worst": {k: num(self.worst(k)) for k in self.margins}}


def _rounded(rho):
    """A rho of the ladder as it is written (1e-06, not the product's 1.0000000000000002e-06)."""
    return float(f"{rho:.12g}")


def _first_line(exc):
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _least(c, key):
    """Candidate ``c``'s least margin on spec ``key`` over the steps."""
    return min(c.margins[key].values())


def _value(v, unit):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "a limit cycle at some step" if v else "no limit cycle"
    return "not settled" if math.isinf(v) else f"{v:.3g} {unit}".rstrip()


@dataclass
class Tuning:
    """The search's result: the chosen candidate, all candidates in the order tried, the range."""

    chosen: Candidate
    candidates: list
    top_rad_s: float
    resonance_rad_s: float
    horizon_s: float
    integral_reason: str | None = None
    native_note: str | None = None  # why the native FMUs did not judge it (no build for this platform)
    loop_crossover_rad_s: float | None = None   # the chosen loop's own, at G's operating point (spec 2's)
    native: dict | None = None      # the chosen design's steps on its native FMUs (:func:`native_check`)

    @property
    def met(self):
        """The chosen design meets every spec on the C models and, where built, on its native FMUs."""
        return self.chosen.meets and (self.native is None or self.native["meets"])

    def misses(self, specs):
        """One line per spec the chosen design misses: the bound, what it reaches, and why (specs that
        other designs meet one by one conflict; one that no design meets is limited by what the
        search met at its ends)."""
        tried = [c for c in self.candidates if c.error is None and not c.pruned]
        lines = []
        for key, bound in specs.bounds().items():
            if self.chosen.meets and self.native is not None and min(self.native["margins"][key].values()) < 0:
                worst = _worst(self.native["rows"], key)
                lines.append(f"{key} = {'false' if key == 'hunting' else f'{bound:g}'}: the native FMUs' co-simulation "
                             f"({self.native['platform']}) of the chosen design reaches "
                             f"{_value(worst, SPEC_WORDS[key][1])}, where its C models met it")
                continue
            if _least(self.chosen, key) >= 0.0:
                continue
            unit = SPEC_WORDS[key][1]
            head = (f"{key} = {'false' if key == 'hunting' else f'{bound:g}'}: the nearest design "
                    f"({self.chosen.knobs()}) reaches {_value(self.chosen.worst(key), unit)}")
            alone = [c for c in tried if _least(c, key) >= 0.0]
            if alone:
                c = max(alone, key=lambda c: (c.margin, -c.crossover_rad_s))
                others = [k for k in c.margins if _least(c, k) < 0.0]
                lines.append(f"{head}; designs found that meet it ({c.knobs()}) miss {', '.join(others)}: "
                             f"the specs conflict on this servo")
            elif not any(math.isfinite(_least(c, key)) for c in tried):
                what = {"settling_time_max_s": "settles", "hunting": "is free of a limit cycle"}.get(key, "moves")
                lo, hi = self.searched()
                lines.append(f"{head}; no design found {what} at every step (crossovers {lo:.3g} ... {hi:.4g} "
                             f"rad/s, below the gearbox resonance at {self.resonance_rad_s:.4g} rad/s)")
            else:
                best = max(tried, key=lambda c: (_least(c, key), -c.crossover_rad_s))
                why = self._why(best) if key == "settling_time_max_s" else "no design of the search does better"
                if best.knobs() == self.chosen.knobs():
                    lines.append(f"{head}, the best of every design found; {why}")
                else:
                    lines.append(f"{head}; the best of every design found is {_value(best.worst(key), unit)} "
                                 f"({best.knobs()}); {why}")
        return lines

    def searched(self):
        """The crossovers the search asked for, lowest and highest [rad/s]."""
        w = [c.crossover_rad_s for c in self.candidates]
        return min(w), max(w)

    def _why(self, best):
        refused = [c for c in self.candidates if c.error is not None and c.integral == best.integral]
        higher = [c for c in refused if c.crossover_rad_s > best.crossover_rad_s]
        if higher:
            c = min(higher, key=lambda c: c.crossover_rad_s)
            return f"the crossover {c.crossover_rad_s:.4g} rad/s above it fails ({c.error})"
        if best.crossover_rad_s >= self.top_rad_s * (1.0 - 1e-9):
            return (f"the crossover is limited by the gearbox resonance at {self.resonance_rad_s:.4g} rad/s "
                    f"(searched up to {TOP_FRACTION:g} of it, {self.top_rad_s:.4g} rad/s)")
        lo, hi = self.searched()
        return (f"faster and slower loops of the search do worse (searched {lo:.3g} ... {hi:.4g} rad/s, below the "
                f"gearbox resonance at {self.resonance_rad_s:.4g} rad/s)")

    def to_dict(self, specs, best_effort=False):
        """JSON-ready (design.json's ``tuning``)."""
        native = None if self.native is None else {
            "platform": self.native["platform"], "meets": self.native["meets"],
            "worst": {k: _json_value(_worst(self.native["rows"], k)) for k in self.native["margins"]}}
        return {"met": self.met, "best_effort": bool(best_effort and not self.met), "native": native,
                "native_note": self.native_note, "chosen": self.chosen.to_dict(), "specs": specs.to_dict(),
                "candidates": [c.to_dict() for c in self.candidates], "searched_rad_s": list(self.searched()),
                "loop_crossover_rad_s": self.loop_crossover_rad_s, "resonance_rad_s": self.resonance_rad_s,
                "horizon_s": self.horizon_s, "step_s": self.chosen.step_s, "integral_reason": self.integral_reason,
                "misses": self.misses(specs)}


def _outright(c):
    """How many (spec, step) pairs candidate ``c`` misses outright (not settled, stuck, diverged,
    hunting), and its least finite margin: what ranks candidates whose margins are all -inf."""
    values = [m for per in c.margins.values() for m in per.values()]
    finite = [m for m in values if math.isfinite(m)]
    return sum(not math.isfinite(m) for m in values), min(finite, default=-math.inf)


def _better(a, b):
    """Whether candidate ``a`` beats ``b``: meeting first, then the least margin (within TIE), then
    speed; of two that miss some step outright, the one with fewer such misses, then its least finite
    margin. A refused candidate is never better."""
    if (a.error is None) != (b.error is None):
        return a.error is None
    if a.meets != b.meets:
        return a.meets
    if math.isinf(a.margin) and math.isinf(b.margin):
        (na, fa), (nb, fb) = _outright(a), _outright(b)
        if na != nb:
            return na < nb
        if abs(fa - fb) > TIE and math.isfinite(fa - fb):
            return fa > fb
    elif abs(a.margin - b.margin) > TIE:
        return a.margin > b.margin
    return a.settling < b.settling


def _best(candidates):
    best = None
    for c in candidates:
        if c.pruned:
            continue
        if best is None or _better(c, best):
            best = c
    return best


class _Search:
    """Designs and judges candidates, each (crossover, rho, integral) once."""

    def __init__(self, plant, options, specs, say):
        self.plant, self.options, self.specs, self.say = plant, options, specs, say
        self.done, self.designs = {}, {}

    @staticmethod
    def key(crossover, rho, integral):
        return round(math.log2(crossover), 9), round(math.log10(rho), 9), integral

    def candidate(self, crossover, rho, integral):
        key = self.key(crossover, rho, integral)
        if key in self.done:
            return self.done[key]
        from controller_fmu.model import SteppingError
        from plant_fmu.model import StepError

        c = Candidate(crossover_rad_s=float(crossover), rho=float(rho), integral=integral)
        try:
            d = self.designs[key] = self.design(crossover, rho, integral)
        except (DesignError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            c.error = f"the method refuses it: {_first_line(exc)}"
        else:
            best = _best([x for x in self.done.values() if x.integral == integral])
            bar = None if best is None or not math.isfinite(best.margin) else best.margin - TIE
            try:
                judged(c, d, self.specs, bar)
            except (SteppingError, StepError, ArithmeticError) as exc:    # a step the models cannot take
                c.rows, c.margins = {}, {}
                c.error = f"its co-simulation fails: {_first_line(exc)}"
        self.done[key] = c
        log.info("tune: %s", c.describe())
        return c

    def design(self, crossover, rho, integral, **options):
        import design

        data = dict(self.options.to_dict(), mu=None, crossover_rad_s=float(crossover), integral=integral,
                    rho=float(rho), specs=False, tune=False)
        d = design.design(self.plant, design.DesignOptions.from_dict({**data, **options}))
        if d.nonlinearity is None:
            from qlqg.artefacts.pipeline import NO_IRIDF
            raise design.DesignError(f"the design {NO_IRIDF}")
        return d

    def family(self, top, integral, label):
        """The coarse grid and its refinements for one setting of integral action; its best."""
        import design

        # the options' rho in their own family (given or its default), the other family's default
        rho0 = self.options.rho if self.options.integral == integral else design.DesignOptions(integral=integral).rho
        # fastest first: a good candidate early lets the hopeless slow ones stop after one step
        grid = [(top / 2.0 ** k, _rounded(rho0 * f)) for k in range(COARSE_HALVINGS + 1) for f in RHO_FACTORS]
        self.say(f"tune: {label}: {len(grid)} designs of the coarse grid (crossover {top:.4g} ... "
                 f"{grid[-1][0]:.3g} rad/s, rho {', '.join(f'{rho0 * f:g}' for f in RHO_FACTORS)}), each stepped at "
                 f"{', '.join(f'{a:g}' for a in self.specs.amplitudes_deg)} deg")
        for w, rho in grid:
            self.candidate(w, rho, integral)
        best = _best([c for c in self.done.values() if c.integral == integral])
        for f in RHO_REFINE:        # rho between the coarse grid's, at the best crossover
            self.candidate(best.crossover_rad_s, _rounded(best.rho * f), integral)
        step = 2.0
        for r in range(REFINEMENTS):
            step = math.sqrt(step)
            best = _best([c for c in self.done.values() if c.integral == integral])
            for w in (best.crossover_rad_s / step, best.crossover_rad_s * step):
                if w <= top * (1.0 + 1e-9):
                    self.candidate(w, best.rho, integral)
        mine = [c for c in self.done.values() if c.integral == integral]
        best = _best(mine)
        self.say(f"tune: {label}: {len(mine)} designs ({sum(c.error is not None for c in mine)} refused or failed, "
                 f"{sum(c.pruned for c in mine)} stopped early); best: {best.describe()}")
        return best


def judged(c, d, specs, bar=None):
    """Judge candidate ``c`` (design ``d``) on the steps of ``specs`` with ``d``'s experiment step and
    horizon, the steps in turn; with ``bar``, stop (``c.pruned``) once its least margin so far is
    below it: its margin can only fall with more steps, so it cannot win."""
    from qlqg.studies.comparison import controllers, simulate_loop
    from qlqg.studies.experiments import experiment_horizon, sized_step

    c.horizon_s = experiment_horizon(d)[0]
    c.step_s, _, stable = sized_step(d)
    if stable is False:         # the tool's own word on the loop: no verdict on its steps
        c.error = (f"its coupled loop is unstable at every step of the ladder from h = {c.step_s:g} s down to "
                   "1e-05 s (qlqg.cosim.stability)")
        return c
    controller, servo = controllers(d, None, None)["qlqg"], dict(d.plant.parameters)
    c.rows = {}
    for deg in specs.amplitudes_deg:
        amp = math.radians(deg)
        c.rows[deg] = spec_row(simulate_loop(controller, servo, lambda t: amp, c.horizon_s, h=c.step_s), amp)
        c.margins = spec_margins(specs, c.rows)
        if bar is not None and c.margin < bar and len(c.rows) < len(specs.amplitudes_deg):
            c.pruned = True
            break
    return c


def tune_design(plant, options, *, progress=None, native_dir=None):
    """Search the knobs for the design that meets ``options.step_specs`` (see the module docstring).

    Parameters
    ----------
    native_dir : path-like, optional
        Keep the chosen design's native loop there (``native/ServoLoop.ssp``); default: a
        temporary folder.

    Returns
    -------
    (design.Design, Tuning)
        The chosen design (with specs 2-4 about its crossover, ``tune`` off, the step specs kept;
        judged again as ``qlqg run`` will see it, over its own horizon, and then on its native
        FMUs, :func:`native_check`) and the search. It may miss the specs: check ``Tuning.met``.

    Raises
    ------
    TuneError
        If there are no specs to tune to, the plant has no servo parameters, or the method
        refuses every candidate.
    """
    say = progress or (lambda m: None)
    specs = options.step_specs
    if specs is None:
        raise TuneError("tune = true needs time-domain specs in [specs] (overshoot_max_pct, settling_time_max_s, "
                        "steady_state_error_max_pct, u_max_N_m or hunting = false) to tune to")
    if plant.parameters is None:
        raise TuneError("tune = true needs the servo's parameters (J_m, B_m, N_G, K_G, J_L, T_c): the steps are "
                        "co-simulated on the stick-slip servo, which a numeric [model] does not describe")
    resonance = first_resonance(plant)
    top = TOP_FRACTION * resonance
    search = _Search(plant, options, specs, say)
    chosen, why = search.family(top, False, "without integral action"), None
    if not chosen.meets:
        why = "no design without it met the specs"
        say(f"tune: integral action on: {why}")
        with_integral = search.family(top, True, "with integral action")
        chosen = with_integral if _better(with_integral, chosen) else chosen
    tuning = Tuning(chosen=chosen, candidates=list(search.done.values()), top_rad_s=top, resonance_rad_s=resonance,
                    horizon_s=chosen.horizon_s, integral_reason=why if chosen.integral else None)
    if chosen.error is not None:
        raise TuneError(f"every candidate fails (crossover {top / 2 ** COARSE_HALVINGS:.3g} ... "
                        f"{top:.4g} rad/s), e.g.: {chosen.error}", tuning)
    from design.pid import loop_crossover

    key = search.key(chosen.crossover_rad_s, chosen.rho, chosen.integral)
    d = search.designs[key]
    if options.specs:       # specs 2-4 about the loop's own crossover at G's operating point (spec 2's value there)
        first = search.design(chosen.crossover_rad_s, chosen.rho, chosen.integral, specs=True,
                              spec_bounds=followed_bounds(options.spec_bounds, d.tfl.crossover_rad_s))
        d = search.design(chosen.crossover_rad_s, chosen.rho, chosen.integral, specs=True,
                          spec_bounds=followed_bounds(options.spec_bounds, loop_crossover(first)))
    final = judged(Candidate(crossover_rad_s=chosen.crossover_rad_s, rho=chosen.rho, integral=chosen.integral), d,
                   specs)
    tuning.chosen, tuning.horizon_s = final, final.horizon_s
    tuning.loop_crossover_rad_s = float(loop_crossover(d))
    say(f"tune: chosen {final.describe()}")
    tuning.native, tuning.native_note = _native_verdict(d, specs, final, native_dir, say)
    return d, tuning


def _native_verdict(d, specs, final, native_dir, say):
    """The chosen design judged again on its native FMUs: ``(native, note)`` (see :func:`native_check`)."""
    import tempfile
    from pathlib import Path

    from qlqg.artefacts.native import PLATFORMS
    from fmpy import platform

    if platform not in PLATFORMS:
        return None, f"no native FMU is built for this platform ({platform}): judged on the C models only"
    with tempfile.TemporaryDirectory(prefix="qlqg-tune-") as tmp:
        folder = Path(native_dir) if native_dir is not None else Path(tmp)
        rows = native_check(d, specs, folder, platform, final.horizon_s, final.step_s)
    margins = spec_margins(specs, rows)
    meets = all_met(margins)
    say(f"tune: on its native FMUs ({platform}): {'meets every spec' if meets else 'MISSES a spec'} at every step")
    return {"platform": platform, "rows": rows, "margins": margins, "meets": meets}, None


def native_check(d, specs, folder, platform, horizon, h):
    """Design ``d``'s steps on its native FMUs: Plant.fmu and Controller.fmu (pythonfmu twins, then C
    for ``platform``) into ``folder/native/ServoLoop.ssp``, co-simulated by the master
    (:func:`qlqg.cosim.master.simulate`, Jacobi) at each step of ``specs``: ``{amplitude_deg: row}``."""
    import json
    from pathlib import Path

    import design
    from qlqg.artefacts.build import build_controllers, build_plant
    from qlqg.artefacts.native import build_native_fmu
    from qlqg.cosim.ssp import write_servo_ssp

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    design.write_design(d, folder / "design.json")
    params = dict(d.plant.parameters)
    build_plant(folder, params)
    build_controllers(folder / "design.json", folder)
    data = json.loads((folder / "design.json").read_text(encoding="utf-8"))
    native = folder / "native"
    for name in ("Plant.fmu", "Controller.fmu"):
        build_native_fmu(folder / name, native, design=data, platforms=[platform])
    ssp = write_servo_ssp(native / "ServoLoop.ssp", native / "Controller.fmu", native / "Plant.fmu",
                          plant_parameters=params)
    return ssp_rows(ssp, specs.amplitudes_deg, horizon, h)


def ssp_rows(ssp, amplitudes_deg, horizon, h, algorithm="jacobi"):
    """The steps of a servo loop's SSP co-simulated by the master (:func:`qlqg.cosim.master.simulate`):
    ``{amplitude_deg: row}`` (:func:`spec_row`)."""
    from qlqg.cosim.master import simulate
    from qlqg.studies.comparison import LoopResult

    rows = {}
    for deg in amplitudes_deg:
        res = simulate(ssp, step_deg=float(deg), stop_time=horizon, step_size=h, algorithm=algorithm)
        rows[deg] = spec_row(LoopResult(t=res["time"], r=res["r"], y=res["y"], u=res["u"], x2=res["Plant.omega_L"]),
                             math.radians(deg))
    return rows


def design_for(plant, options, *, tune=False, best_effort=False, progress=None):
    """The design of ``plant`` with ``options`` (``qlqg design``, ``qlqg run``), tuned to its time-domain
    specs where asked (``tune``, or ``[design] tune = true`` in ``options``).

    Raises
    ------
    TuneError
        Specs that cannot be met, without ``best_effort``: one line per spec missed (the caller has
        written nothing yet); ``best_effort`` without tuning.
    """
    import design
    from dataclasses import replace

    tune = tune or (options is not None and options.tune)
    if not tune:
        if best_effort:
            raise TuneError("--best-effort applies to a tuned design: give --tune (or [design] tune = true)")
        return design.design(plant, options)
    options = replace(options if options is not None else design.DesignOptions(), tune=False)
    d, tuning = tune_design(plant, options, progress=progress)
    specs = options.step_specs
    if not tuning.met and not best_effort:
        missed = tuning.misses(specs)
        raise TuneError(f"tune: the specs cannot be met ({len(missed)} missed; nothing written, --best-effort "
                        "writes the nearest design):\n  " + "\n  ".join(missed), tuning)
    return replace(d, tuning=tuning.to_dict(specs, best_effort=best_effort))

"""The design as data: DesignOptions, LQGLTR, Design, and their design.json dictionary.

* :class:`DesignOptions`: the options of :func:`design.qlqg.design` (the paper's defaults);
* :class:`LQGLTR`: the LQG/LTR design of section 4.1;
* :class:`Design`: a complete QLQG/LTR design, what ``design.json`` holds;
* :func:`design_to_dict` / :func:`design_from_dict`: a :class:`Design` and its
  JSON dictionary (schema :data:`SCHEMA`); ``design_from_dict(design_to_dict(d)) == d``.

The files themselves (atomic writes, :func:`design.io.read_design`,
:func:`design.io.write_design`, plant files) are :mod:`design.io`'s.

Layout of design.json (see ``notes/DESIGN_JSON.md``): ``schema``, ``plant``
(physical parameters), ``model`` (A0, B, C, elements), ``filter_gain`` (H,
Eq. (9)), ``tfl`` (L, mu, crossover_rad_s, P), ``lqg_ltr`` (rho, linear_gain,
control_gain), ``qlqg_ltr`` (W, V, operating_points, dropped_operating_points
(R without a fixed point, with the reason; absent in older files), gain_rule, control_gain,
describing_relation, nonlinearity), ``specs`` and ``options``.

For a plant with one element (the servo) the per-element entries are
scalars / one table, as in the contract; with several elements they are
lists with one entry per element.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from .errors import DesignError
from .iteration import OperatingPoint
from .plant import Plant, plant_from_dict
from .specs import PAPER_SPEC_BOUNDS, SpecBounds
from .step_specs import StepSpecs
from .statistics import _stats
from .tfl import TFL

__all__ = [
    "DesignOptions",
    "LQGLTR",
    "Design",
    "describe_gain_rule",
    "SCHEMA",
    "design_to_dict",
    "design_from_dict",
    "DEFAULT_R",
    "DEFAULT_GAIN_RULE",
    "PAPER_MU",
]

#: The paper's fictitious measurement-noise intensity (section 4.1).
PAPER_MU = 0.008
#: The paper's LTR control weight (section 4.1).
PAPER_RHO = 0.01

#: Operating points of section 4.2: one per decade, 1e-1 ... 1e-7.
DEFAULT_R = tuple(10.0 ** -k for k in range(1, 8))

#: The paper's choice: G at the log-middle operating point R = 1e-4, whose
#: gains [10, .0295, 9.553, .00146] round to the printed [10, 0.03, 9.55, 0.0015].
DEFAULT_GAIN_RULE = {"rule": "operating_point", "R": 1e-4}


def _number(name, value, *, positive=False, nonnegative=False, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DesignError(f"{name} must be a number, got {name}={value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0) or (nonnegative and v < 0):
        cond = "> 0" if positive else ">= 0" if nonnegative else "finite"
        raise DesignError(f"{name} must be a finite number {cond}, got {name}={value!r}")
    return v


@dataclass(frozen=True)
class DesignOptions:
    """Options of :func:`design.qlqg.design` (all keywords; the defaults are the paper's).

    Attributes
    ----------
    mu : float or None
        Fictitious measurement-noise intensity of the TFL; ``None`` (default)
        means the paper's 0.008 unless ``crossover_rad_s`` is given.
    crossover_rad_s : float or None
        Requested TFL crossover instead of ``mu`` (then ``mu`` is searched by
        :func:`design.tfl.mu_for_crossover`); give at most one of the two.
    rho : float or None
        LTR control weight (paper: 0.01; see below for ``None``).
    linear_gain : float or None
        Gain replacing each element in the LQG/LTR design (section 4.1: 1). ``None``
        (default): the paper's 1 where the LQG/LTR loop passes the stability gate on this
        plant (:mod:`design.gate`), else the plant's describing gain at the middle
        operating point (then the others, nearest first), the first that passes; a given
        number that fails the gate is refused (:func:`~design.qlqg.design`).
    R : tuple of float
        Command intensities of the operating points (paper: 1e-1 ... 1e-7).
    W, V : float
        Process- and measurement-noise intensities in Eq. (35) (paper: 0).
    tol : float
        Tolerance of the describing-gain iteration (relative, on sigma).
    max_iter : int
        Iteration limit per operating point.
    damping : "secant" or float
        Damping of the fixed point (:mod:`design.iteration`).
    filter : {"fixed", "per_iteration"}
        ``"fixed"``: the LQG/LTR filter gain ``H`` at every operating point
        (the paper: "The filter gains have the same values as the LQG/LTR
        case"); ``"per_iteration"``: step 7 redone at every iterate (Eq. (41),
        (9), (10) on ``N(N_x)`` with the same ``mu``).
    warm_start : bool
        Start each operating point from the previous one (see
        :func:`~design.qlqg.operating_points`); the result agrees to ``tol`` either way.
    gain_rule : mapping
        Rule for the final constant ``G`` (:func:`~design.qlqg.select_gain`).
    iridf : mapping
        Keyword options for :func:`design.iridf.synthesize`.
    specs : bool
        Evaluate specs 2-4 with :mod:`design.spec_checks`.
    spec_bounds : design.specs.SpecBounds
        The bounds of specs 2-4 (a plant file's ``[specs]`` table, a mapping
        of its keys is accepted); default the paper's (section 3).
    psi : bool
        Exact QLQR: keep the correction term Psi of Eq. (16)-(17) and solve
        the modified CARE and Eq. (35) together at every operating point
        (:func:`design.exact_qlqr.solve_exact`); default False, the paper's choice.
    integral : bool
        Integral action (:mod:`design.integral`): design on the plant with an
        integrator of its measured output; default False, the paper's design.
    T_c_min, T_c_max : float or None
        A friction range instead of the plant's one ``T_c`` (give both, N.m,
        ``0 <= T_c_min <= T_c_max``; a plant ``T_c`` elsewhere is replaced, with a
        DesignWarning): the design plant's friction and the compensator's friction
        model ``T_c_model`` are the range's middle, the level whose largest distance
        to any friction of the range is smallest. Both ends cost: a model with more
        friction than the plant has pushes the load past the target, one with less
        leaves the integrator to build the missing torque, slowly (measured with
        ``T_c_model = T_c_min``: -0.41 % left after 3 s at 5 deg with the plant at the
        range's top, for T_c = 0.15 ... 0.35 on a servo with J_L = 0.08; -0.01 % with the
        middle). ``None``: the plant's ``T_c``.
    step_specs : design.step_specs.StepSpecs or None
        The user's time-domain specs of the steps (a plant file's ``[specs]`` keys
        ``overshoot_max_pct`` ...; a mapping of them is accepted): judged on co-simulation by
        ``qlqg design --tune`` and ``qlqg run``'s report, not by :func:`design.qlqg.design`,
        which they do not change. None (default): none given.
    tune : bool
        ``[design] tune = true``: ``qlqg design`` and ``qlqg run`` search the knobs for the
        design that meets ``step_specs`` (:mod:`qlqg.studies.tune`); :func:`design.qlqg.design`
        itself refuses it (it designs with the knobs it is given).

    ``rho`` defaults to the paper's 0.01, or :data:`design.integral.INTEGRAL_RHO`
    with ``integral = true``.
    """

    mu: float | None = None
    crossover_rad_s: float | None = None
    rho: float | None = None
    linear_gain: float | None = None
    R: tuple = DEFAULT_R
    W: float = 0.0
    V: float = 0.0
    tol: float = 1e-11
    max_iter: int = 100
    damping: object = "secant"
    filter: str = "fixed"
    warm_start: bool = True
    gain_rule: Mapping = field(default_factory=lambda: dict(DEFAULT_GAIN_RULE))
    iridf: Mapping = field(default_factory=dict)
    specs: bool = True
    psi: bool = False
    spec_bounds: SpecBounds = PAPER_SPEC_BOUNDS
    integral: bool = False
    T_c_min: float | None = None
    T_c_max: float | None = None
    step_specs: StepSpecs | None = None
    tune: bool = False

    def __post_init__(self):
        if self.mu is None and self.crossover_rad_s is None:
            object.__setattr__(self, "mu", PAPER_MU)
        elif self.mu is not None and self.crossover_rad_s is not None:
            raise DesignError("give mu or crossover_rad_s, not both: "
                              f"got mu={self.mu!r}, crossover_rad_s={self.crossover_rad_s!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("mu", _number("mu", self.mu, positive=True, allow_none=True))
        set_("crossover_rad_s", _number("crossover_rad_s", self.crossover_rad_s, positive=True,
                                        allow_none=True))
        if not isinstance(self.integral, bool):
            raise DesignError(f"integral must be true or false, got integral={self.integral!r}")
        if self.rho is None:
            from .integral import INTEGRAL_RHO
            set_("rho", INTEGRAL_RHO if self.integral else PAPER_RHO)
        set_("rho", _number("rho", self.rho, positive=True))
        if (self.T_c_min is None) != (self.T_c_max is None):
            given = "T_c_min" if self.T_c_max is None else "T_c_max"
            raise DesignError(f"a friction range needs both T_c_min and T_c_max, got only {given}="
                              f"{getattr(self, given)!r}")
        if self.T_c_min is not None:
            lo = _number("T_c_min", self.T_c_min, nonnegative=True)
            hi = _number("T_c_max", self.T_c_max, nonnegative=True)
            if lo > hi:
                raise DesignError(f"T_c_min must not exceed T_c_max, got T_c_min={self.T_c_min!r} > "
                                  f"T_c_max={self.T_c_max!r}")
            set_("T_c_min", lo)
            set_("T_c_max", hi)
        set_("linear_gain", _number("linear_gain", self.linear_gain, allow_none=True))
        if isinstance(self.R, (str, bytes)) or not isinstance(self.R, (Sequence, np.ndarray)):
            R = (self.R,)
        else:
            R = tuple(self.R)
        if not R:
            raise DesignError("R must list at least one operating point")
        R = tuple(_number(f"R[{i}]", r, positive=True) for i, r in enumerate(R))
        if len(set(R)) != len(R):
            raise DesignError(f"R must not repeat an operating point, got R={list(R)}")
        set_("R", R)
        set_("W", _number("W", self.W, nonnegative=True))
        set_("V", _number("V", self.V, nonnegative=True))
        set_("tol", _number("tol", self.tol, positive=True))
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) \
                or self.max_iter < 1:
            raise DesignError(f"max_iter must be an integer >= 1, got max_iter={self.max_iter!r}")
        if not (self.damping == "secant" or (not isinstance(self.damping, (bool, str))
                                             and isinstance(self.damping, (int, float))
                                             and 0 < self.damping <= 1)):
            raise DesignError(f"damping must be 'secant' or a number in (0, 1], got {self.damping!r}")
        if self.filter not in ("fixed", "per_iteration"):
            raise DesignError(f"filter must be 'fixed' or 'per_iteration', got filter={self.filter!r}")
        if not isinstance(self.warm_start, bool) or not isinstance(self.specs, bool):
            raise DesignError("warm_start and specs must be true or false")
        if not isinstance(self.psi, bool):
            raise DesignError(f"psi must be true or false, got psi={self.psi!r}")
        if not isinstance(self.gain_rule, Mapping) or "rule" not in self.gain_rule:
            raise DesignError(f"gain_rule must be a mapping with a 'rule', got {self.gain_rule!r}")
        set_("gain_rule", dict(self.gain_rule))
        if not isinstance(self.iridf, Mapping):
            raise DesignError(f"iridf must be a mapping of synthesize() options, got {self.iridf!r}")
        set_("iridf", dict(self.iridf))
        set_("spec_bounds", SpecBounds.from_dict(self.spec_bounds))
        set_("step_specs", StepSpecs.from_dict(self.step_specs))
        if not isinstance(self.tune, bool):
            raise DesignError(f"tune must be true or false, got tune={self.tune!r}")

    def to_dict(self):
        """JSON-ready dictionary of the options (``step_specs`` and ``tune`` only where given, so that a
        design without them writes the design.json it always has)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["R"] = list(self.R)
        d["spec_bounds"] = self.spec_bounds.to_dict()
        if self.step_specs is None:
            del d["step_specs"]
        else:
            d["step_specs"] = self.step_specs.to_dict()
        if not self.tune:
            del d["tune"]
        return d

    @classmethod
    def from_dict(cls, data):
        """Options from a mapping (a plant file's ``design`` table); unknown keys are errors."""
        if not isinstance(data, Mapping):
            raise DesignError(f"design options must be a mapping, got {data!r}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise DesignError(f"unknown design option(s) {unknown}; known: {sorted(names)}")
        return cls(**dict(data))


@dataclass(frozen=True, eq=False)
class LQGLTR:
    """The LQG/LTR design of section 4.1 (elements replaced by ``linear_gain``).

    Attributes
    ----------
    rho : float
    linear_gain : float
    G : (m, n) ndarray
        Control gain, Eq. (15).
    S : (n, n) ndarray or None
        CARE solution (not stored in design.json).
    linear_gain_source : str
        Where ``linear_gain`` comes from: ``"paper"`` (section 4.1's 1), ``"given"``
        (``[design] linear_gain``) or ``"scaled"`` (the plant's describing gain at an
        operating point, because the paper's 1 failed the stability gate).
    note : str or None
        Why it was scaled, in words (the gate's finding with the paper's 1).
    """

    rho: float
    linear_gain: float
    G: np.ndarray
    S: np.ndarray | None = None
    linear_gain_source: str = "given"
    note: str | None = None


@dataclass(frozen=True, eq=False)
class Design:
    """A complete QLQG/LTR design (what ``design.json`` holds).

    Equality compares the ``design.json`` content (:func:`design_to_dict`).

    Attributes
    ----------
    plant : Plant
    options : DesignOptions
    tfl : TFL
        Target filter loop; ``tfl.H`` is the filter gain, Eq. (9).
    lqg_ltr : LQGLTR
    operating_points : tuple of OperatingPoint
    gain_rule : dict
    G : (m, n) ndarray
        Final constant control gain of the QLQG/LTR compensator.
    relation : list of dict
        Per element: ``{"sigma_z2": ..., "N_c": ...}`` at the operating points,
        ascending in sigma (Fig. 9).
    nonlinearity : list of (x, f) or None
        Per element: IRIDF table (Fig. 10); None if not synthesized.
    specs : dict
        Specs 2-4 (value, bound, pass, margin), empty if not evaluated.
    dropped : tuple of dict
        Operating points of ``options.R`` without a fixed point of the
        describing-gain iteration, ``{"R": ..., "reason": ...}``, left out of
        ``operating_points`` (see :func:`~design.qlqg.operating_points`).
    integral : dict or None
        With integral action (:mod:`design.integral`): ``zero_rad_s`` (w_I),
        ``prefilter_rad_s`` (p) and ``base_crossover_rad_s``; ``plant`` is then
        the augmented plant. None: the paper's design.
    T_c_model : float or None
        The compensator's friction-model level (the controller FMUs' ``T_c_model``);
        None: the plant's ``T_c``.
    stability : dict
        The stability gate (:mod:`design.gate`) of each compensator, by key ``"lqg"``,
        ``"qlqg"``: ``GateResult.to_dict()``; empty for a design.json written before it.
    tuning : dict or None
        The search of a tuned design (``qlqg design --tune``, :mod:`qlqg.studies.tune`): whether
        the specs were met (``met``; ``best_effort`` where the nearest design was written
        anyway), the candidates, the chosen one and the specs missed. None: not tuned.
    """

    plant: Plant
    options: DesignOptions
    tfl: TFL
    lqg_ltr: LQGLTR
    operating_points: tuple
    gain_rule: dict
    G: np.ndarray
    relation: list
    nonlinearity: list | None
    specs: dict
    dropped: tuple = ()
    integral: dict | None = None
    T_c_model: float | None = None
    stability: dict = field(default_factory=dict)
    tuning: dict | None = None

    def gain_point_R(self):
        """R of the operating point whose G is the final G (rule ``"operating_point"``: the kept
        point nearest in log R to the rule's R, which may have been dropped), else None."""
        rule = dict(self.gain_rule or {})
        if rule.get("rule") != "operating_point" or not self.operating_points:
            return None
        target = math.log(float(rule.get("R", DEFAULT_GAIN_RULE["R"])))
        return min((float(np.ravel(op.R)[0]) for op in self.operating_points),
                   key=lambda R: abs(math.log(R) - target))

    def describe_gain(self):
        """The final G's origin in words, naming a substitute for a dropped rule point."""
        text = describe_gain_rule(self.gain_rule, used_R=self.gain_point_R())
        R = dict(self.gain_rule or {}).get("R")
        if R is not None and any(math.isclose(float(x["R"]), float(R), rel_tol=1e-9) for x in self.dropped):
            text = text.replace("(not an operating point of this design)", "(dropped: no admissible fixed point)")
        return text

    def span_R(self):
        """The largest, middle and smallest R of the operating points kept (1e-1, 1e-4, 1e-7 for
        Table 1): the operating points that figures and short studies show, never one the design has not."""
        Rs = sorted((float(np.ravel(op.R)[0]) for op in self.operating_points), reverse=True)
        return tuple(dict.fromkeys([Rs[0], Rs[len(Rs) // 2], Rs[-1]])) if Rs else ()

    @property
    def H(self):
        """Filter gain ``H`` (Eq. (9)), shared by the LQG/LTR and QLQG/LTR compensators."""
        return self.tfl.H

    def to_dict(self):
        """The ``design.json`` dictionary (schema ``qlqg-design/1``)."""
        return design_to_dict(self)

    def __eq__(self, other):
        if not isinstance(other, Design):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None


def describe_gain_rule(rule, used_R=None):
    """The gain rule of :func:`~design.qlqg.select_gain` in words, e.g. ``"G of the operating point R = 1e-4"``.

    Parameters
    ----------
    rule : mapping
        ``{"rule": ..., ...}`` as in :func:`~design.qlqg.select_gain`.
    used_R : float, optional
        R of the operating point actually taken (:meth:`Design.gain_point_R`); said when it is
        not the rule's own R (that point was dropped, or is not among the design's R).
    """
    rule = dict(rule)
    kind = rule.get("rule")
    if kind == "operating_point":
        R = float(rule.get("R", DEFAULT_GAIN_RULE["R"]))
        if used_R is not None and not math.isclose(used_R, R, rel_tol=1e-9):
            return (f"G of the operating point R = {used_R:g}, the kept point nearest to the rule's "
                    f"R = {R:g} (not an operating point of this design)")
        return f"G of the operating point R = {R:g}"
    if kind in ("mean", "median"):
        return f"element-wise {kind} of the operating points' G"
    if kind == "given":
        return "given G = [" + ", ".join(f"{float(g):.6g}" for g in rule.get("G", ())) + "]"
    return f"rule {kind}"


# ---------------------------------------------------------------- design.json
SCHEMA = "qlqg-design/1"


def _flat(a):
    return np.asarray(a, dtype=float).reshape(-1).tolist()


def _one_or_list(values, k):
    values = list(values)
    return values[0] if k == 1 else values


def _as_list(value, k, name):
    if k == 1:
        return [value]
    if not isinstance(value, list) or len(value) != k:
        raise DesignError(f"{name} must list {k} entries (one per element), got {value!r}")
    return value


def _point_to_dict(op, n, k):
    st = op.statistics
    sigma = {f"x{i + 1}": float(v) for i, v in enumerate(st.sigma_x)}
    sigma.update({f"z{i + 1}": float(v) for i, v in enumerate(st.sigma_z)})
    sigma["element_inputs"] = {"plant": _flat(st.sigma_plant_inputs),
                               "compensator": _flat(st.sigma_compensator_inputs)}
    return {
        "R": float(op.R),
        "control_gain": _flat(op.G),
        "filter_gain": _flat(op.H),
        "describing_gain": {"plant": _one_or_list(_flat(op.gains_plant), k),
                            "compensator": _one_or_list(_flat(op.gains_compensator), k)},
        "sigma": sigma,
        "iterations": int(op.iterations),
        "residual": float(op.residual),
        "covariance": np.asarray(st.X_t).tolist(),
    }


def design_to_dict(d):
    """The ``design.json`` dictionary of a design (JSON-ready: lists, floats, str).

    Raises
    ------
    DesignError
        If a value is not finite (no NaN is ever written).
    """
    plant, k = d.plant, d.plant.n_elements
    out = {
        "schema": SCHEMA,
        "plant": None if plant.parameters is None else dict(plant.parameters),
        "model": plant.to_dict(),
        "filter_gain": _flat(d.tfl.H),
        "tfl": {"L": _flat(d.tfl.L), "mu": float(d.tfl.mu),
                "crossover_rad_s": float(d.tfl.crossover_rad_s),
                "P": np.asarray(d.tfl.P).tolist()},
        "lqg_ltr": {"rho": float(d.lqg_ltr.rho), "linear_gain": float(d.lqg_ltr.linear_gain),
                    "control_gain": _flat(d.lqg_ltr.G), "linear_gain_source": d.lqg_ltr.linear_gain_source,
                    "note": d.lqg_ltr.note},
        "stability_gate": dict(d.stability),
        "qlqg_ltr": {
            "W": float(d.options.W), "V": float(d.options.V),
            "operating_points": [_point_to_dict(op, plant.n, k) for op in d.operating_points],
            "dropped_operating_points": [{"R": float(x["R"]), "reason": str(x["reason"])} for x in d.dropped],
            "gain_rule": dict(d.gain_rule),
            "control_gain": _flat(d.G),
            "gain_from_R": d.gain_point_R(),     # the kept point whose G it is (None: not one point's)
            "describing_relation": _one_or_list(
                [{"sigma_z2": _flat(r["sigma_z2"]), "N_c": _flat(r["N_c"])} for r in d.relation], k),
            "nonlinearity": None if d.nonlinearity is None else _one_or_list(
                [{"x": _flat(x), "f": _flat(f)} for x, f in d.nonlinearity], k),
        },
        "specs": d.specs,
        "options": d.options.to_dict(),
        "integral": None if d.integral is None else {k: float(v) for k, v in d.integral.items()},
    }
    if d.T_c_model is not None:
        out["T_c_model"] = float(d.T_c_model)
    if d.tuning is not None:
        out["tuning"] = d.tuning
    try:
        json.dumps(out, allow_nan=False)
    except ValueError as exc:
        raise DesignError(f"the design holds a non-finite number and cannot be written: {exc}") from exc
    except TypeError as exc:
        raise DesignError(f"the design holds a value JSON cannot represent: {exc}") from exc
    return out


def _get(mapping, key, where):
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise DesignError(f"design.json: missing key {key!r} in {where}")
    return mapping[key]


def design_from_dict(data):
    """Rebuild a :class:`Design` from its ``design.json`` dictionary.

    Raises
    ------
    DesignError
        For another schema or a missing or malformed entry (the message names it).
    """
    if not isinstance(data, Mapping):
        raise DesignError(f"design.json must hold an object, got {type(data).__name__}")
    schema = data.get("schema")
    if schema != SCHEMA:
        raise DesignError(f"design.json: schema {schema!r} is not {SCHEMA!r}")
    try:
        plant = plant_from_dict({"model": _get(data, "model", "the top level"),
                                 **({"plant": data["plant"]} if data.get("plant") is not None else {})})
        n, p, m, k = plant.n, plant.p, plant.m, plant.n_elements
        options = DesignOptions.from_dict(_get(data, "options", "the top level"))
        t = _get(data, "tfl", "the top level")
        tfl = TFL(L=np.array(_get(t, "L", "tfl"), dtype=float), mu=float(_get(t, "mu", "tfl")),
                  P=np.array(_get(t, "P", "tfl"), dtype=float),
                  H=np.array(_get(data, "filter_gain", "the top level"), dtype=float).reshape(n, p),
                  crossover_rad_s=float(_get(t, "crossover_rad_s", "tfl")))
        lq = _get(data, "lqg_ltr", "the top level")
        lqg = LQGLTR(rho=float(_get(lq, "rho", "lqg_ltr")),
                     linear_gain=float(_get(lq, "linear_gain", "lqg_ltr")),
                     G=np.array(_get(lq, "control_gain", "lqg_ltr"), dtype=float).reshape(m, n),
                     linear_gain_source=str(lq.get("linear_gain_source", "given")), note=lq.get("note"))
        q = _get(data, "qlqg_ltr", "the top level")
        rows = plant.input_rows()
        points = []
        for i, op in enumerate(_get(q, "operating_points", "qlqg_ltr")):
            where = f"qlqg_ltr.operating_points[{i}]"
            dg = _get(op, "describing_gain", where)
            X_t = np.array(_get(op, "covariance", where), dtype=float).reshape(2 * n, 2 * n)
            points.append(OperatingPoint(
                R=float(_get(op, "R", where)),
                G=np.array(_get(op, "control_gain", where), dtype=float).reshape(m, n),
                H=np.array(_get(op, "filter_gain", where), dtype=float).reshape(n, p),
                gains_plant=np.array(_as_list(_get(dg, "plant", where), k, where), dtype=float),
                gains_compensator=np.array(_as_list(_get(dg, "compensator", where), k, where),
                                           dtype=float),
                statistics=_stats(X_t, n, rows), iterations=int(_get(op, "iterations", where)),
                residual=float(_get(op, "residual", where)), record=[], S=None, jacobian=None))
        rel = _as_list(_get(q, "describing_relation", "qlqg_ltr"), k, "qlqg_ltr.describing_relation")
        relation = [{"sigma_z2": np.array(_get(r, "sigma_z2", "describing_relation"), dtype=float),
                     "N_c": np.array(_get(r, "N_c", "describing_relation"), dtype=float)} for r in rel]
        nl = _get(q, "nonlinearity", "qlqg_ltr")
        tables = None if nl is None else [
            (np.array(_get(t_, "x", "nonlinearity"), dtype=float),
             np.array(_get(t_, "f", "nonlinearity"), dtype=float))
            for t_ in _as_list(nl, k, "qlqg_ltr.nonlinearity")]
        return Design(plant=plant, options=options, tfl=tfl, lqg_ltr=lqg,
                      operating_points=tuple(points), gain_rule=dict(_get(q, "gain_rule", "qlqg_ltr")),
                      G=np.array(_get(q, "control_gain", "qlqg_ltr"), dtype=float).reshape(m, n),
                      relation=relation, nonlinearity=tables, specs=dict(data.get("specs") or {}),
                      dropped=tuple({"R": float(_get(x, "R", "dropped_operating_points")),
                                     "reason": str(_get(x, "reason", "dropped_operating_points"))}
                                    for x in q.get("dropped_operating_points") or ()),
                      integral=None if data.get("integral") is None else {
                          k: float(v) for k, v in dict(data["integral"]).items()},
                      T_c_model=None if data.get("T_c_model") is None else float(data["T_c_model"]),
                      stability=dict(data.get("stability_gate") or {}),
                      tuning=None if data.get("tuning") is None else dict(data["tuning"]))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, DesignError):
            raise
        raise DesignError(f"design.json is malformed: {exc}") from exc

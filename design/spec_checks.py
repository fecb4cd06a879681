"""The checks of specs 2-4 (paper section 3) on a loop and on a whole design.

* :class:`SpecResult`: one specification checked on a loop, ready for
  ``design.json`` ``"specs"`` (:func:`specs_to_dict`).
* :func:`check_specs`: closed-loop stability, the gain crossover (spec 2),
  ``S`` at low frequency (spec 3) and ``T (I + T)^{-1}`` at high frequency
  (spec 4) on one loop ``T(s)`` of :mod:`design.loops`. The loop is evaluated
  only near where the results lie (coarse to fine), since python-control
  evaluates a state-space response one frequency at a time.
* :func:`operating_point_specs`: the same on the statistically linearized
  loop at every operating point, worst case.
* :func:`design_specs`: a complete design's specs (Fig. 12; Fig. 7 optionally).

The bounds are the paper's unless a :class:`design.specs.SpecBounds` (a
plant file's ``[specs]``) gives others.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .errors import DesignError
from .loops import (DEFAULT_OMEGA, _crossover, _omega, _refine_crossover, _response, _sigma_max,
                    _square_loop, _system, complementary_sensitivity, loop)

__all__ = [
    "DEFAULT_COARSE_PER_DECADE",
    "SpecResult",
    "check_specs",
    "specs_to_dict",
    "operating_point_specs",
    "design_specs",
]

#: :func:`check_specs` evaluates the loop first on about this many grid points
#: per decade (every 10th point of :data:`DEFAULT_OMEGA`), then on every grid
#: point next to where a result lies.
DEFAULT_COARSE_PER_DECADE = 10.0


class _SpecResponse:
    """``sigma_max`` of the loop ``T``, of ``S`` and of ``T_cl`` on a fixed grid, evaluated on demand.

    Each grid frequency is evaluated once, by python-control, whichever
    quantity needs it; ``S = (I + T)^{-1}`` and ``T_cl = T (I + T)^{-1}`` come
    from the loop response by the same algebra as python-control's FRD
    ``feedback`` (``S = feedback(I, T)``, ``T_cl = feedback(T, I)``).
    """

    def __init__(self, T, w):
        self.T, self.w = T, w
        self.sv = np.full((3, w.size), np.nan)      # rows: T, S, T_cl
        self.done = np.zeros(w.size, dtype=bool)

    def evaluate(self, idx):
        """Evaluate the grid points ``idx`` not yet evaluated."""
        todo = np.unique(np.asarray(idx, dtype=int))
        todo = todo[~self.done[todo]]
        if todo.size:
            L = _response(self.T, self.w[todo])
            try:
                inv = np.linalg.inv(np.eye(L.shape[1])[np.newaxis] + L)
            except np.linalg.LinAlgError as exc:
                raise DesignError("I + T(jw) is singular at a grid frequency "
                                  "(a closed-loop pole on the imaginary axis)") from exc
            self.sv[:, todo] = _sigma_max(np.concatenate([L, inv, L @ inv])).reshape(3, -1)
            self.done[todo] = True


def _windows(idx, values, kind):
    """Grid points between the neighbours of the local maxima (``kind="max"``)
    or of all local extrema (``"extrema"``, interior points only) of
    ``values`` sampled at the ascending grid points ``idx``."""
    out = []
    if idx.size < 3:
        return out
    if kind == "max":
        left = np.concatenate(([-np.inf], values[:-1]))
        right = np.concatenate((values[1:], [-np.inf]))
        marks = np.nonzero((values >= left) & (values >= right))[0]
    else:
        marks = 1 + np.nonzero(np.diff(values)[:-1] * np.diff(values)[1:] <= 0.0)[0]
    for j in marks:
        out.append(np.arange(idx[max(j - 1, 0)], idx[min(j + 1, idx.size - 1)] + 1))
    return out


def _first_bracket(idx, lg):
    """First ``i`` with ``lg[i] > 0 >= lg[i+1]`` at neighbouring grid points ``idx[i], idx[i]+1``."""
    ok = (np.diff(idx) == 1) & (lg[:-1] > 0.0) & (lg[1:] <= 0.0)
    hits = np.nonzero(ok)[0]
    return int(hits[0]) if hits.size else None


# ---------------------------------------------------------------------- specs
@dataclass(frozen=True)
class SpecResult:
    """One design specification checked on a loop.

    Attributes
    ----------
    name : str
    value : float
        Measured value (in ``unit``).
    bound : float or tuple of float
        Upper bound, or ``(low, high)`` band.
    passed : bool
    margin : float
        Distance to the bound in ``unit``, positive when passed.
    unit : str
    description : str
    """

    name: str
    value: float
    bound: float | tuple[float, float]
    passed: bool
    margin: float
    unit: str
    description: str = ""
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready dict with the ``design.json`` keys value, bound, pass, margin."""
        d = {"value": float(self.value),
             "bound": list(map(float, self.bound)) if isinstance(self.bound, tuple) else float(self.bound),
             "pass": bool(self.passed), "margin": float(self.margin), "unit": self.unit,
             "description": self.description}
        d.update(self.extra)
        return d


def _finite_positive(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
            or not math.isfinite(v) or v <= 0:
        raise DesignError(f"{name} must be a finite number > 0, got {name}={v!r}")
    return float(v)


def _finite(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
        raise DesignError(f"{name} must be a finite number, got {name}={v!r}")
    return float(v)


def _crossover_band(crossover_band, crossover_target, crossover_factor):
    """Spec 2's band ``(low, high)`` [rad/s] and its description."""
    if crossover_band is None:
        crossover_target = _finite_positive("crossover_target", crossover_target)
        crossover_factor = _finite_positive("crossover_factor", crossover_factor)
        if crossover_factor <= 1.0:
            raise DesignError(f"crossover_factor must be > 1, got crossover_factor={crossover_factor!r}")
        lo, hi = crossover_target / crossover_factor, crossover_target * crossover_factor
        return lo, hi, f"gain crossover about {crossover_target:g} rad/s (within a factor {crossover_factor:g})"
    try:
        lo, hi = crossover_band
    except (TypeError, ValueError) as exc:
        raise DesignError(f"crossover_band must be (low, high), got {crossover_band!r}") from exc
    lo, hi = _finite_positive("crossover_band low", lo), _finite_positive("crossover_band high", hi)
    if lo >= hi:
        raise DesignError(f"crossover_band must have low < high, got crossover_band={crossover_band!r}")
    return lo, hi, f"gain crossover in {lo:g} ... {hi:g} rad/s"


def _coarse_to_fine(T, w_all, s_idx, t_idx, coarse_per_decade):
    """The loop response evaluated only where the results lie (see :func:`check_specs`):
    python-control evaluates a state-space response one frequency at a time."""
    n = w_all.size
    resp = _SpecResponse(T, w_all)
    if coarse_per_decade is None:
        coarse_stride = 1
    else:          # grid points per decade over the coarse density (rounding spared)
        coarse_stride = max(1, int((n - 1) / math.log10(w_all[-1] / w_all[0]) / coarse_per_decade + 1e-9))
    # pass 1: every coarse_stride-th grid point, the grid ends and the band edges
    coarse = np.unique(np.concatenate([np.arange(0, n, coarse_stride), [n - 1, s_idx[-1], t_idx[0]]]))
    resp.evaluate(coarse)
    # pass 2: every grid point next to where a result lies on the coarse samples
    if coarse_stride > 1:
        lg = np.log(resp.sv[0, coarse])
        down = np.nonzero((lg[:-1] > 0.0) & (lg[1:] <= 0.0))[0]
        if down.size == 0:
            fine = [np.arange(n)]            # no coarse crossover: search the whole grid
        else:
            k = int(down[0])
            # the first coarse bracket, and the gain's coarse extrema below it
            # (a dip or bump through 0 dB could hide between two samples there)
            fine = [np.arange(coarse[k], coarse[k + 1] + 1)] + _windows(coarse[:k + 2], lg[:k + 2], "extrema")
        cs, ct_ = coarse[coarse <= s_idx[-1]], coarse[coarse >= t_idx[0]]
        fine += _windows(cs, resp.sv[1, cs], "max") + _windows(ct_, resp.sv[2, ct_], "max")
        resp.evaluate(np.concatenate(fine))
    return resp


def _stability_result(T):
    T_cl = complementary_sensitivity(T)
    re_max = float(np.max(np.real(ct.poles(T_cl)))) if T_cl.nstates else -math.inf
    return SpecResult("closed_loop_stability", re_max, 0.0, re_max < 0.0, -re_max, "1/s",
                      "max real part of the closed-loop poles (must be < 0)")


def _crossover_result(T, w_all, resp, lo, hi, crossover_text):
    """Spec 2 from the first bracket of 0 dB among the evaluated grid points."""
    done = np.nonzero(resp.done)[0]
    lg = np.log(resp.sv[0, done])
    i = _first_bracket(done, lg)
    if i is None:      # then the whole grid is evaluated: raises naming the gain range
        w_c = _crossover(T, w_all, resp.sv[0])
    else:
        w_c = _refine_crossover(T, w_all[done[i]], w_all[done[i + 1]], lg[i], lg[i + 1])
    return SpecResult("crossover", w_c, (lo, hi), lo <= w_c <= hi, min(w_c - lo, hi - w_c), "rad/s",
                      f"spec 2: {crossover_text}")


def _peak_result(name, resp, row, idx, bound_db, description, band):
    """Spec 3 (``row`` 1, S) or 4 (row 2, T_cl): the largest ``sigma_max`` [dB] at the
    evaluated grid points ``idx`` of its band, below ``bound_db``."""
    db = float(20.0 * np.log10(np.max(resp.sv[row, idx[resp.done[idx]]])))
    return SpecResult(name, db, bound_db, db < bound_db, bound_db - db, "dB", description, {"band_rad_s": band})


def check_specs(T, omega=None, *, bounds=None, crossover_target=10.0, crossover_factor=1.25,
                crossover_band=None, s_bound_db=-20.0, s_band=1.0, t_bound_db=-20.0, t_band=100.0,
                coarse_per_decade=DEFAULT_COARSE_PER_DECADE):
    """The specifications 2-4 (section 3) on a loop ``T(s)``, plus closed-loop stability.

    The bounds are the paper's unless ``bounds`` (a
    :class:`design.specs.SpecBounds`, e.g. a plant file's ``[specs]``) or the
    individual keywords give others.

    * ``"closed_loop_stability"``: max real part of the poles of
      ``T (I + T)^{-1}`` (bound 0; margin is its negative). Specs on ``S``
      and ``T_cl`` only mean something for a stable closed loop.
    * ``"crossover"`` (spec 2, "about 10 rad/s"): the gain crossover
      :func:`crossover_frequency` within the band ``crossover_band`` =
      ``(low, high)``, by default ``[target/factor, target*factor]`` (10 rad/s
      within a factor 1.25: 8 to 12.5 rad/s, which holds the paper's TFL
      crossover 11.18 rad/s); margin in rad/s to the nearer band edge.
    * ``"sensitivity"`` (spec 3): ``max sigma_max(S(jw))`` in dB for
      ``w <= s_band`` (1 rad/s) below ``s_bound_db`` (-20 dB); margin in dB.
    * ``"complementary_sensitivity"`` (spec 4): ``max sigma_max(T_cl(jw))`` in
      dB for ``w >= t_band`` (100 rad/s, up to the grid's end) below
      ``t_bound_db`` (-20 dB); margin in dB.

    The band edges are added to the grid, so the maxima include them.

    The maxima and the crossover are those of the whole grid, found coarse to
    fine (python-control evaluates a state-space response one frequency at a
    time, so evaluating 600 frequencies per loop would dominate a design):
    the loop response first on every k-th grid point (about
    ``coarse_per_decade`` per decade, plus the grid ends and band edges), then
    on every grid point between the coarse neighbours of each coarse local
    maximum of ``sigma_max(S)`` and ``sigma_max(T_cl)`` in their bands (band
    edges included), of the first coarse bracket of the crossover and of the
    gain's coarse extrema below it. This gives the whole grid's result unless
    a peak narrower than the coarse spacing hides between two coarse samples
    without making a coarse local maximum there (a resonance does make one:
    its skirts raise the nearest samples); ``coarse_per_decade=None``
    evaluates every grid point.

    Parameters
    ----------
    T : control.LTI
        Loop transfer at the plant output (:func:`loop`).
    omega : array_like, optional
        Frequency grid [rad/s]; default :data:`DEFAULT_OMEGA` (1e-2..1e4).
    bounds : design.specs.SpecBounds or mapping, optional
        All the specification values at once (its ``check_options()``); it
        replaces the individual keywords below.
    crossover_target, crossover_factor, s_bound_db, s_band, t_bound_db, t_band : float
        The specification values (see above); ``crossover_factor > 1``.
    crossover_band : (float, float), optional
        The crossover band ``(low, high)`` [rad/s], ``0 < low < high``; replaces
        ``crossover_target`` and ``crossover_factor``.
    coarse_per_decade : float or None, optional
        Density of the first, coarse pass (> 0), default
        :data:`DEFAULT_COARSE_PER_DECADE`; None evaluates every grid point
        (as does a grid no denser than it).

    Returns
    -------
    dict of str to SpecResult

    Raises
    ------
    DesignError
        If an argument is not admissible or the loop gain has no crossover
        on the grid.
    """
    T = _system("T", T)
    w = _omega(omega)
    if bounds is not None:
        from .specs import SpecBounds
        opts = SpecBounds.from_dict(bounds).check_options()
        crossover_band, s_bound_db, s_band = opts["crossover_band"], opts["s_bound_db"], opts["s_band"]
        t_bound_db, t_band = opts["t_bound_db"], opts["t_band"]
    lo, hi, crossover_text = _crossover_band(crossover_band, crossover_target, crossover_factor)
    s_band = _finite_positive("s_band", s_band)
    t_band = _finite_positive("t_band", t_band)
    s_bound_db = _finite("s_bound_db", s_bound_db)
    t_bound_db = _finite("t_bound_db", t_bound_db)
    if coarse_per_decade is not None:
        coarse_per_decade = _finite_positive("coarse_per_decade", coarse_per_decade)
    if not (w[0] <= s_band <= w[-1] and w[0] <= t_band <= w[-1]):
        raise DesignError(f"s_band={s_band:g} and t_band={t_band:g} must lie in the grid {w[0]:g}..{w[-1]:g} rad/s")

    if not isinstance(T, ct.StateSpace):
        T = ct.ss(T)
    _square_loop(T)
    w_all = np.union1d(w, [s_band, t_band])
    s_idx = np.nonzero(w_all <= s_band)[0]
    t_idx = np.nonzero(w_all >= t_band)[0]
    resp = _coarse_to_fine(T, w_all, s_idx, t_idx, coarse_per_decade)
    return {
        "closed_loop_stability": _stability_result(T),
        "crossover": _crossover_result(T, w_all, resp, lo, hi, crossover_text),
        "sensitivity": _peak_result(
            "sensitivity", resp, 1, s_idx, s_bound_db,
            f"spec 3: max singular value of S below {s_bound_db:g} dB for w <= {s_band:g} rad/s",
            [float(w_all[0]), s_band]),
        "complementary_sensitivity": _peak_result(
            "complementary_sensitivity", resp, 2, t_idx, t_bound_db,
            f"spec 4: max singular value of T/(1+T) below {t_bound_db:g} dB for w >= {t_band:g} rad/s",
            [t_band, float(w_all[-1])]),
    }


def specs_to_dict(specs):
    """``{name: SpecResult}`` to the JSON-ready ``design.json`` ``"specs"`` mapping."""
    return {name: r.to_dict() for name, r in specs.items()}


# ------------------------------------------------------- design-level specs
def _R_value(R):
    a = np.asarray(R, dtype=float).reshape(-1)
    return float(a[0]) if a.size == 1 else a.tolist()


def operating_point_specs(plant, H, G, points, *, compensator_gains="operating_point",
                          omega=None, **spec_options):
    """Specs 2-4 on the statistically linearized loop at each operating point, worst case.

    At operating point ``i`` the loop is :func:`loop` with ``N_plant =
    plant.N(points[i].gains_plant)`` and the compensator model ``N_comp``:

    * ``compensator_gains="operating_point"``: ``plant.N(points[i].gains_compensator)``,
      the QLQG/LTR compensator with its describing gain ``N_c(sigma_z)``
      (paper Fig. 12);
    * a number or per-element array: ``plant.N(that)``, e.g. the linear gain
      1 of the LQG/LTR compensator (paper Fig. 7).

    Parameters
    ----------
    plant : design.plant.Plant
        Uses ``plant.N(gains)``, ``plant.B``, ``plant.C``.
    H : (n, p) array_like
        Filter gain, Eq. (9).
    G : (m, n) array_like
        Control gain used at every point (the final constant G, or the LQG/LTR G).
    points : sequence of design.iteration.OperatingPoint
        Uses ``R``, ``gains_plant`` and ``gains_compensator``.
    compensator_gains : "operating_point" or float or array_like
    omega : array_like, optional
        Frequency grid; default :data:`DEFAULT_OMEGA`.
    **spec_options
        Passed to :func:`check_specs` (bounds, bands, crossover tolerance).

    Returns
    -------
    dict
        ``{name: {"value", "bound", "pass", "margin", "unit", "description",
        "worst_R", "per_operating_point": [{"R", "value", "pass", "margin"}, ...]}}``
        where value/margin are those of the worst operating point (smallest
        margin) and ``pass`` holds when every point passes.

    Raises
    ------
    DesignError
        If ``points`` is empty or a loop cannot be analysed (no crossover).
    """
    points = list(points)
    if not points:
        raise DesignError("points must hold at least one operating point")
    per = []
    for op in points:
        gc = op.gains_compensator if isinstance(compensator_gains, str) and \
            compensator_gains == "operating_point" else compensator_gains
        T = loop(plant.N(op.gains_plant), plant.B, plant.C, G, H, N_comp=plant.N(gc))
        try:
            per.append((op, check_specs(T, omega, **spec_options)))
        except DesignError as exc:
            raise DesignError(f"spec check at operating point R={_R_value(op.R)!r} failed: {exc}") from exc
    out = {}
    for name in per[0][1]:
        rows = [{"R": _R_value(op.R), "value": float(r[name].value), "pass": bool(r[name].passed),
                 "margin": float(r[name].margin)} for op, r in per]
        k = int(np.argmin([row["margin"] for row in rows]))
        d = per[k][1][name].to_dict()
        d["pass"] = all(row["pass"] for row in rows)
        d["worst_R"] = rows[k]["R"]
        d["per_operating_point"] = rows
        out[name] = d
    return out


def design_specs(plant, tfl, lqg, points, G, *, omega=None, include_lqg_ltr=False, **spec_options):
    """The design's specs 2-4 (section 3) for ``design.json`` ``"specs"``.

    The QLQG/LTR control system (final constant ``G``, filter gain
    ``tfl.H``) with the statistically linearized plant and compensator at
    every operating point (paper Fig. 12), worst case over the points; see
    :func:`operating_point_specs`. With ``include_lqg_ltr=True`` the LQG/LTR
    comparison is added under names prefixed ``"lqg_ltr."``: the same specs
    with the linear compensator (``lqg.G``, describing gain
    ``lqg.linear_gain``) at every operating point (Fig. 7), which the paper
    reports failing for small inputs.

    Parameters
    ----------
    plant : design.plant.Plant
    tfl : design.tfl.TFL
        Uses ``tfl.H``.
    lqg : design.qlqg.LQGLTR
        Uses ``lqg.G`` and ``lqg.linear_gain`` (only with ``include_lqg_ltr``).
    points : sequence of design.iteration.OperatingPoint
    G : (m, n) array_like
        Final constant control gain of the QLQG/LTR compensator.
    omega : array_like, optional
    include_lqg_ltr : bool, optional
    **spec_options
        Passed to :func:`check_specs`.

    Returns
    -------
    dict of str to dict
        JSON-ready, each with ``value``, ``bound``, ``pass``, ``margin``.
    """
    out = operating_point_specs(plant, tfl.H, G, points, omega=omega, **spec_options)
    for d in out.values():
        d["loop"] = "QLQG/LTR compensator, statistically linearized plant and compensator (Fig. 12)"
    if include_lqg_ltr:
        lq = operating_point_specs(plant, tfl.H, lqg.G, points, compensator_gains=lqg.linear_gain,
                                   omega=omega, **spec_options)
        for name, d in lq.items():
            d["loop"] = "LQG/LTR compensator, statistically linearized plant (Fig. 7)"
            out["lqg_ltr." + name] = d
    return out

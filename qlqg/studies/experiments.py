"""The paper's time-domain experiments (section 4, Fig. 8 and Fig. 13) and step metrics.

Six experiments: steps of 0.5, 5 and 50 degrees (the paper's operating range
0.5 deg < r < 50 deg, section 5) with each compensator, LQG/LTR
(``ServoLoopLQG.ssp``) and QLQG/LTR (``ServoLoop.ssp``), co-simulated by
:mod:`qlqg.cosim.master` on the built artefacts over a horizon sized to the servo
(:func:`experiment_horizon`: the paper's 2 s, or 10 time constants of the loop's crossover, or 5
settling specs where that is longer) and with a step sized to it (:func:`experiment_step`).

Step metrics: :mod:`qlqg.cosim.metrics` (:func:`qlqg.cosim.metrics.step_metrics`).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from qlqg.artefacts.names import COMPENSATORS
from qlqg.cosim.metrics import DIVERGED, SETTLING_THRESHOLD, step_metrics

__all__ = [
    "AMPLITUDES_DEG",
    "CONTROLLERS",
    "Experiment",
    "step_metrics",
    "run_experiment",
    "run_experiments",
    "step_check",
    "experiment_fmus",
    "experiment_horizon", "experiment_step", "sized_step", "spec_step",
    "native_twins",
    "SETTLING_THRESHOLD",
]

#: Step amplitudes [deg]: small, medium and large input of the paper's range.
AMPLITUDES_DEG = (0.5, 5.0, 50.0)

#: Controller key -> (label, compensator FMU, SSP system) as written by ``qlqg build``, LQG/LTR first.
CONTROLLERS = {key: COMPENSATORS[key] for key in ("lqg", "qlqg")}

#: The shortest horizon of the step experiments [s] (the paper's, section 4).
MIN_HORIZON_S = 2.0
#: Time constants of the loop's gain crossover a step experiment lasts at least (10 / w_c).
HORIZON_CROSSOVER_TIMES = 10.0
#: Settling specs a step experiment lasts at least, where one is given (5 settling_time_max_s).
HORIZON_SETTLING_TIMES = 5.0


def _tenths_up(T):
    return math.ceil(round(10.0 * T, 9)) / 10.0


def experiment_horizon(d) -> tuple[float, str]:
    """How long a step experiment of design ``d`` runs, and why: ``(T, reason)``.

    With a settling spec (``[specs] settling_time_max_s``): ``T = max(2 s, 5 settling_time_max_s)``,
    long enough to see the settled response hold. Otherwise ``T = max(2 s, 10 / w_c)`` with ``w_c``
    the gain crossover of the design's QLQG/LTR loop (:func:`design.pid.loop_crossover`): long
    enough for a slow servo's loop to settle and be judged (its 2 % settling takes a few
    ``1 / w_c``), the paper's 2 s for the paper's servo (w_c = 9.2 rad/s). Both rounded up to
    0.1 s. A crossover that cannot be found keeps 2 s.
    """
    from design.pid import loop_crossover

    specs = d.options.step_specs
    if specs is not None and specs.settling_time_max_s is not None:
        T = HORIZON_SETTLING_TIMES * specs.settling_time_max_s
        if T <= MIN_HORIZON_S:
            return MIN_HORIZON_S, f"the paper's, above {HORIZON_SETTLING_TIMES:g} x the settling spec"
        return _tenths_up(T), (f"{HORIZON_SETTLING_TIMES:g} x the settling spec {specs.settling_time_max_s:g} s, "
                               f"above the paper's {MIN_HORIZON_S:g} s")
    try:
        w_c = float(loop_crossover(d))
    except (ValueError, ArithmeticError, RuntimeError):
        w_c = math.nan
    if not (math.isfinite(w_c) and w_c > 0.0):
        return MIN_HORIZON_S, "the paper's (no crossover found)"
    if HORIZON_CROSSOVER_TIMES / w_c <= MIN_HORIZON_S:
        return MIN_HORIZON_S, "the paper's"
    T = _tenths_up(HORIZON_CROSSOVER_TIMES / w_c)
    return T, f"{HORIZON_CROSSOVER_TIMES:g} / the loop's crossover {w_c:.3g} rad/s, above the paper's {MIN_HORIZON_S:g} s"


#: Communication steps a step experiment takes within the settling spec at least, and the steps tried.
SETTLING_STEPS = 50
STEP_LADDER_S = (1e-3, 5e-4, 2e-4, 1e-4, 5e-5, 2e-5, 1e-5)


def experiment_step(d) -> tuple[float, str]:
    """The communication step of design ``d``'s step experiments, and why: ``(h, reason)``.

    The paper's 1 ms, or where a settling spec (``[specs] settling_time_max_s``) is shorter than
    :data:`SETTLING_STEPS` of it, the largest step of :data:`STEP_LADDER_S` that fits 50 times into
    the spec: a loop held for ``h`` between samples lags ``w_c h`` rad at its crossover, and a
    fast servo's settling within a few steps is decided by the hold, not the design. A design
    with time-domain specs (one that is judged by them, and may be tuned far from the paper's)
    takes, where its coupled loop is unstable at that ``h`` (:func:`qlqg.cosim.stability.stable_at`,
    the rule of the check ``qlqg cosim`` warns by), the largest step of the ladder it is stable at.
    """
    h, why, _ = sized_step(d)
    return h, why


def spec_step(specs) -> tuple[float, str]:
    """The step the settling spec asks for (:func:`experiment_step` before the stability limit)."""
    T_s = None if specs is None else specs.settling_time_max_s
    if T_s is None or T_s / SETTLING_STEPS >= STEP_LADDER_S[0]:
        return STEP_LADDER_S[0], "the paper's"
    h = next((h for h in STEP_LADDER_S if h <= T_s / SETTLING_STEPS * (1 + 1e-12)), STEP_LADDER_S[-1])
    return h, f"{SETTLING_STEPS} steps within the settling spec {T_s:g} s"


def sized_step(d) -> tuple[float, str, bool | None]:
    """:func:`experiment_step`'s ``(h, reason)`` and whether the coupled loop is stable at that ``h``
    (None: not checked, a design without time-domain specs, or no linearized loop)."""
    from qlqg.cosim.stability import loop_from_design, stable_at

    specs = d.options.step_specs
    h, why = spec_step(specs)
    if specs is None:
        return h, why, None         # a design without specs runs at the paper's step, as it always has
    try:
        loop = loop_from_design(d.to_dict(), "qlqg")
        if stable_at(loop, h):
            return h, why, True
        for x in (x for x in STEP_LADDER_S if x < h):     # down the ladder to a step the loop is stable at
            if stable_at(loop, x):
                return x, f"the largest step of the ladder the coupled loop is stable at; not at {h:g} s", True
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return h, why, None
    return h, why, False


@dataclass
class Experiment:
    """One step experiment: which loop, which amplitude, the result and its metrics."""

    controller: str
    amplitude_deg: float
    time: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    metrics: dict[str, float]
    csv: Path | None = None
    wall_time_s: float = math.nan
    extra: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        """``"ok"`` or ``"diverged"`` (:func:`qlqg.cosim.metrics.diverged`): a diverged run has NaN metrics."""
        return self.metrics.get("status", "ok")

    @property
    def diverged(self) -> bool:
        return self.status == DIVERGED

    @property
    def label(self) -> str:
        return CONTROLLERS[self.controller][0]

    @property
    def name(self) -> str:
        return f"{self.controller}_{self.amplitude_deg:g}deg"


def run_experiment(build_dir: str | os.PathLike, controller: str, amplitude_deg: float, *,
                   stop_time: float = 2.0, step_size: float = 1e-3, algorithm: str = "jacobi",
                   out_dir: str | os.PathLike | None = None, check=None) -> Experiment:
    """Co-simulate one step experiment on the built SSP of ``controller``.

    Parameters
    ----------
    build_dir : path-like
        Directory written by ``qlqg build`` (holds ``ServoLoop.ssp``, ``ServoLoopLQG.ssp``).
    controller : {"lqg", "qlqg"}
    amplitude_deg : float
        Step amplitude [deg] (> 0).
    stop_time, step_size, algorithm
        As in :func:`qlqg.cosim.master.simulate`.
    out_dir : path-like, optional
        Write the co-simulation CSV as ``<out_dir>/<controller>_<A>deg.csv``.
    check : qlqg.cosim.stability.StepCheck, optional
        The loop's verdict on the step size (:func:`step_check`): where it predicts the loop
        unstable at h, a growth of the error confirms a divergence (:func:`qlqg.cosim.metrics.diverged`);
        it is kept in ``extra["step_check"]``.
    """
    import time as _time
    from qlqg.cosim.master import simulate

    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    if isinstance(amplitude_deg, bool) or not isinstance(amplitude_deg, (int, float)) \
            or not math.isfinite(amplitude_deg) or amplitude_deg <= 0:
        raise ValueError(f"amplitude_deg must be a positive number, got {amplitude_deg!r}")
    ssp = Path(build_dir) / CONTROLLERS[controller][2]
    csv = None if out_dir is None else Path(out_dir) / f"{controller}_{amplitude_deg:g}deg.csv"
    t0 = _time.perf_counter()
    res = simulate(ssp, step_deg=float(amplitude_deg), stop_time=stop_time, step_size=step_size,
                   algorithm=algorithm, out=csv)
    wall = _time.perf_counter() - t0
    metrics = step_metrics(res["time"], res["r"], res["y"], unstable=check is not None and not check.stable)
    extra = {} if check is None else {"step_check": {"ok": bool(check.ok), "stable": bool(check.stable),
                                                     "message": check.message()}}
    return Experiment(controller=controller, amplitude_deg=float(amplitude_deg), time=res["time"].copy(),
                      r=res["r"].copy(), y=res["y"].copy(), u=res["u"].copy(), metrics=metrics,
                      csv=csv, wall_time_s=wall, extra=extra)


def step_check(build_dir, controller, step_size, algorithm="jacobi"):
    """The linearized loop's verdict on the step size (:func:`qlqg.cosim.stability.check_step`) for the
    compensator FMU of ``controller`` in ``build_dir``, or None where it cannot be made."""
    from qlqg.cosim.stability import check_step, loop_from_fmu

    try:
        loop = loop_from_fmu(Path(build_dir) / CONTROLLERS[controller][1])
        return None if loop is None else check_step(loop, step_size, algorithm)
    except (OSError, ValueError):
        return None


def _growth_text(y):
    """How a diverged response left the command: ``"max |y| = 3.1e+12 rad"`` or ``"y not finite"``."""
    y = np.asarray(y, dtype=float)
    if not np.all(np.isfinite(y)):
        return "y not finite"
    return f"max |y| = {float(np.max(np.abs(y))):.3g} rad"


def native_twins(build_dir, names) -> tuple[Path, str]:
    """``(folder, kind)``: ``build_dir/native`` and ``"native"`` where every file of ``names`` is
    built there (the native twins: C, no Python at run time, within rounding of the pythonfmu FMUs,
    tests/test_native_fmu.py), else ``build_dir`` and ``"pythonfmu"``."""
    native = Path(build_dir) / "native"
    if all((native / n).is_file() for n in names):
        return native, "native"
    return Path(build_dir), "pythonfmu"


def experiment_fmus(build_dir) -> tuple[Path, str]:
    """``(folder, kind)`` of the SSPs the step experiments of ``qlqg run`` co-simulate
    (:func:`native_twins` of both SSPs and their FMUs: a step of a stiff servo's pythonfmu plant
    locates its friction events in Python, 30 s of a 68 s run measured here)."""
    return native_twins(build_dir, {n for c in CONTROLLERS.values() for n in c[1:]} | {"Plant.fmu"})


def run_experiments(build_dir: str | os.PathLike, *, amplitudes_deg: Sequence[float] = AMPLITUDES_DEG,
                    controllers: Sequence[str] = ("lqg", "qlqg"), stop_time: float = 2.0,
                    step_size: float = 1e-3, algorithm: str = "jacobi",
                    out_dir: str | os.PathLike | None = None,
                    progress: Callable[[str], None] | None = None, integral: bool = False) -> list[Experiment]:
    """Run the paper's six step experiments (amplitudes x controllers).

    Parameters
    ----------
    build_dir : path-like
        Directory written by ``qlqg build``.
    amplitudes_deg : sequence of float
        Default: 0.5, 5, 50 deg.
    controllers : sequence of {"lqg", "qlqg"}
    out_dir : path-like, optional
        Where the per-experiment CSVs go.
    progress : callable, optional
        Called with one line of text per finished experiment.
    integral : bool
        The build's design has integral action: its compensators are named "... + integral".

    Returns
    -------
    list of Experiment
        In the order controllers x amplitudes.
    """
    out = []
    suffix = " + integral" if integral else ""
    for c in controllers:
        check = step_check(build_dir, c, step_size, algorithm)
        if check is not None and not check.ok and progress is not None:    # said before the runs, as cosim does
            progress(f"warning: {CONTROLLERS[c][0]}{suffix}: {check.message()}")
        for a in amplitudes_deg:
            e = run_experiment(build_dir, c, a, stop_time=stop_time, step_size=step_size,
                               algorithm=algorithm, out_dir=out_dir, check=check)
            out.append(e)
            if progress is not None and e.diverged:
                progress(f"{e.label + suffix:8s} {a:5g} deg: DIVERGED ({_growth_text(e.y)} for a {a:g} deg step): "
                         f"no metrics ({e.wall_time_s:.2f} s)")
            elif progress is not None:
                m = e.metrics
                st = "not settled" if math.isnan(m["settling_time_s"]) else f"{m['settling_time_s']:.3f} s"
                progress(f"{e.label + suffix:8s} {a:5g} deg: overshoot {m['overshoot_pct']:.2f} %, "
                         f"settling {st}, steady-state error {100 * m['steady_state_error']:+.2f} % "
                         f"({e.wall_time_s:.2f} s)")
    return out

"""Step metrics (against closed-form responses) and the paper's six experiments on the built FMUs."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qlqg.studies.experiments import AMPLITUDES_DEG, run_experiments, step_metrics

from cosim_support import built


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


T = np.linspace(0.0, 2.0, 20001)      # 0.1 ms grid: metrics resolved to 1e-4 s
DT = T[1] - T[0]


def _first_sample_after(value, exact):
    """A time that control.step_info reads off the grid (the first sample at or past the
    crossing, e.g. settling: the sample after the last one outside the band) lies in
    [exact, exact + DT): one grid spacing late at most, never early."""
    return 0.0 <= value - exact < DT


def _difference_of_samples(value, exact):
    """A difference of two such times (the rise time, 10 % -> 90 %): within one spacing."""
    return abs(value - exact) < DT


def test_first_order_response():
    tau = 0.1
    m = step_metrics(T, 2.0, 2.0 * (1.0 - np.exp(-T / tau)))
    assert m["overshoot_pct"] == 0.0
    assert _first_sample_after(m["settling_time_s"], tau * math.log(50.0))          # |y/r - 1| = 2 %
    assert _difference_of_samples(m["rise_time_s"], tau * math.log(9.0))           # 10 % -> 90 %
    assert m["steady_state_error"] == pytest.approx(math.exp(-2.0 / tau), abs=1e-12)


def test_second_order_overshoot_and_settling():
    zeta, wn = 0.3, 20.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)
    y = 1.0 - np.exp(-zeta * wn * T) * np.sin(wd * T + phi) / math.sqrt(1 - zeta ** 2)
    m = step_metrics(T, 1.0, y)
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)),
                                               rel=1e-4)
    # settled: the last time the envelope-bounded error leaves the 2 % band is before 4.6/(zeta wn)
    assert 0.3 < m["settling_time_s"] < 4.6 / (zeta * wn)
    after = T >= m["settling_time_s"]
    assert np.all(np.abs(y[after] - 1.0) < 0.02) and abs(y[np.flatnonzero(after)[0] - 1] - 1.0) >= 0.02


def test_steady_state_error_means_not_settled():
    y = 0.8 * (1.0 - np.exp(-T / 0.05))
    m = step_metrics(T, 1.0, y)
    assert m["steady_state_error"] == pytest.approx(0.2, abs=1e-12)
    assert math.isnan(m["settling_time_s"])          # never within 2 % of the command
    assert math.isnan(m["rise_time_s"])              # never reaches 90 % of the command
    assert _first_sample_after(m["settling_time_own_s"], 0.05 * math.log(50.0))
    assert m["overshoot_pct"] == 0.0


def test_negative_step_is_normalized():
    m = step_metrics(T, -0.5, -0.5 * (1.0 - np.exp(-T / 0.1)))
    assert m["overshoot_pct"] == 0.0 and m["steady_state_error"] < 1e-8
    assert _first_sample_after(m["settling_time_s"], 0.1 * math.log(50.0))


def test_a_diverged_response_has_status_diverged_and_no_numbers():
    # a response with NaN, or one that grows away from the command, is "diverged": no number of
    # it may become a verdict (issue 27: overshoot 2.96e14 % printed and judged)
    for y in (np.where(T > 1, np.nan, T), 0.1 * np.exp(5 * T)):
        m = step_metrics(T, 1.0, y)
        assert m["status"] == "diverged"
        assert all(math.isnan(v) for k, v in m.items() if k != "status")
    assert step_metrics(T, 1.0, 1.0 - np.exp(-T / 0.1))["status"] == "ok"


@pytest.mark.parametrize("args,match", [
    ((T, 0.0, T), "0 at the end"),
    ((T, 1.0, T[:-1]), "same length"),
    ((T, np.where(T > 1, np.nan, 1.0), T), "finite"),
    ((T[::-1], 1.0, T), "increasing"),
])
def test_bad_metric_inputs(args, match):
    with pytest.raises(ValueError, match=match):
        step_metrics(*args)


@pytest.fixture(scope="module")
def experiments(build_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    lines = []
    ex = run_experiments(build_dir, out_dir=out, progress=lines.append)
    return ex, out, lines


def test_six_experiments_written(experiments):
    ex, out, lines = experiments
    assert [(e.controller, e.amplitude_deg) for e in ex] == \
        [(c, a) for c in ("lqg", "qlqg") for a in AMPLITUDES_DEG]
    assert len(lines) == 6 and all("deg" in ln for ln in lines)
    for e in ex:
        assert e.csv.is_file()
        meta = json.loads(e.csv.with_name(e.csv.stem + ".meta.json").read_text())
        assert meta["complete"] and meta["rows"] == 2001
        back = np.genfromtxt(e.csv, delimiter=",", names=True, deletechars="")
        # the metrics are those of the written data
        assert step_metrics(back["time"], back["r"], back["y"]) == pytest.approx(e.metrics, nan_ok=True)
        assert e.r[-1] == pytest.approx(math.radians(e.amplitude_deg))


def test_lqg_small_step_sticks_and_qlqg_does_not(experiments):
    """The physics the paper's comparison rests on: the linear compensator (no integrator)
    leaves the load stuck short of a small command (Coulomb friction holds it), the
    QLQG/LTR compensator, whose model carries the friction, brings it much closer."""
    ex, _, _ = experiments
    m = {(e.controller, e.amplitude_deg): e.metrics for e in ex}
    assert m[("lqg", 0.5)]["steady_state_error"] > 0.1
    assert abs(m[("qlqg", 0.5)]["steady_state_error"]) < 0.5 * m[("lqg", 0.5)]["steady_state_error"]
    for a in AMPLITUDES_DEG:
        assert m[("qlqg", a)]["overshoot_pct"] < m[("lqg", a)]["overshoot_pct"] + 1e-9


def test_bad_experiment_arguments(build_dir):
    from qlqg.studies.experiments import run_experiment

    with pytest.raises(ValueError, match="controller"):
        run_experiment(build_dir, "pid", 5.0)
    with pytest.raises(ValueError, match="amplitude_deg"):
        run_experiment(build_dir, "qlqg", -5.0)


def test_qlqg_runs_experiments_take_the_native_twins_within_rounding_of_the_pythonfmu_ones(
        experiments, build_dir, tmp_path):
    """experiment_fmus: the native SSPs where they and their FMUs are built (qlqg run's section 2),
    else the pythonfmu ones; the native experiments reproduce the pythonfmu ones' data within the
    C plant's agreement with the Python model (1e-9 of the step, tests/test_c_plant.py) and their
    metrics (the same friction events: the C and Python plants switch modes at the same steps)."""
    import shutil

    from qlqg.studies.experiments import experiment_fmus

    assert experiment_fmus(build_dir) == (build_dir / "native", "native")
    alone = tmp_path / "pythonfmu-only"
    (alone / "native").mkdir(parents=True)
    for name in ("ServoLoop.ssp", "ServoLoopLQG.ssp", "Plant.fmu", "Controller.fmu", "ControllerLQG.fmu"):
        shutil.copy(build_dir / name, alone / name)
        shutil.copy(build_dir / "native" / name, alone / "native" / name)
    (alone / "native" / "Plant.fmu").unlink()                  # one native FMU missing: the pythonfmu ones
    assert experiment_fmus(alone) == (alone, "pythonfmu")
    pythonfmu, _, _ = experiments
    native = run_experiments(build_dir / "native")
    for py, c in zip(pythonfmu, native):
        peak = float(np.max(np.abs(py.r)))
        assert float(np.max(np.abs(py.y - c.y))) <= 1e-9 * peak, py.name
        numbers = {k: v for k, v in py.metrics.items() if not isinstance(v, str)}
        assert {k: v for k, v in c.metrics.items() if k not in numbers} == \
            {k: v for k, v in py.metrics.items() if k not in numbers}, py.name       # status
        assert {k: c.metrics[k] for k in numbers} == pytest.approx(numbers, rel=1e-6, abs=1e-9, nan_ok=True)


def test_the_experiments_horizon_is_sized_to_the_servo():
    """experiment_horizon: the paper's 2 s for its servo (crossover 9.2 rad/s); 10 / w_c, rounded up
    to 0.1 s, for a slow servo of the box (draw0: w_c = 1.8 rad/s), with the reason named."""
    import math

    import design
    from design.pid import loop_crossover
    from qlqg.studies.experiments import experiment_horizon

    assert experiment_horizon(design.design(specs=False)) == (2.0, "the paper's")
    slow = design.design(design.servo_plant(J_m=0.000124, B_m=3.71e-06, N_G=8.21, K_G=12300.0, J_L=5.31,
                                            T_c=0.888))      # specs: the loop's own crossover
    w_c = loop_crossover(slow)
    T, why = experiment_horizon(slow)
    assert w_c < 2.0 and 10.0 / w_c <= T < 10.0 / w_c + 0.1 and math.isclose(10 * T, round(10 * T))
    assert why == f"10 / the loop's crossover {w_c:.3g} rad/s, above the paper's 2 s"

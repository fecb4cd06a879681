"""Monte Carlo engine (qlqg.studies.montecarlo): white-noise co-simulation of the built FMUs, batch means."""
import math

import numpy as np
import pytest

import design
from qlqg.studies.montecarlo import (RunSpec, batch_ci, command_sequence, ratio_ci, run_once, sigma_ci,
                              summarize)
from design import Plant
from design.prediction import sampled_loop_covariance
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import cosim_support

    return cosim_support.built(tmp_path_factory)


def _linear_plant():
    A0, B, C, c, e = servo_matrices(*(SERVO_DEFAULTS[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")))
    return Plant(A0, B, C, ({"kind": "coulomb", "params": {"T_c": 0.0}, "input_row": c,
                             "output_col": e},))


def _spec(**kw):
    base = dict(controller="lqg", R=1e-4, seed=0, duration=16.0, warmup=2.0, step_size=1e-3,
                batches=16, sigma_ref=0.74, phi=("linear", 1.0), plant={"T_c": 0.0})
    base.update(kw)
    return RunSpec(**base)


def _fmus(built, controller="lqg"):
    return (str(built / ("ControllerLQG.fmu" if controller == "lqg" else "Controller.fmu")),
            str(built / "Plant.fmu"))


def test_linear_plant_matches_the_lyapunov_prediction_within_the_ci(built):
    """T_c = 0 (the plant FMU's linear plant) with the LQG/LTR compensator: a linear loop,
    where the Lyapunov prediction is exact; the estimator must find it inside its CI."""
    d = design.read_design(built / "design.json")
    lin = _linear_plant()
    R, h = 1e-4, 1e-3
    st = design.stationary_statistics(lin, 0.0, d.lqg_ltr.linear_gain, d.lqg_ltr.G, d.H, R)   # Eq. (35)
    P = sampled_loop_covariance(lin, 0.0, d.lqg_ltr.linear_gain, d.lqg_ltr.G, d.H, R, h)
    runs = [run_once(_spec(seed=s, sigma_ref=float(st.sigma_x[1])), *_fmus(built)) for s in (1, 2)]
    est = summarize(runs)
    for name, cont, samp in (("sigma_x2", st.sigma_x[1], math.sqrt(P[1, 1])),
                             ("sigma_z2", st.sigma_z[1], math.sqrt(P[5, 5]))):
        lo, hi = est[name]["ci95"]
        assert lo <= samp <= hi, (name, samp, est[name])
        assert lo <= cont <= hi, (name, cont, est[name])
        assert hi - lo < 0.15 * samp                  # a CI narrow enough to mean something
    assert est["zero_fraction"] == 0.0                # no friction: the load never sticks
    # Sampling h = 1 ms changes sigma by < 1 %: the CI is what limits the check.
    assert abs(math.sqrt(P[1, 1]) / st.sigma_x[1] - 1) < 0.01


def test_same_seed_reproduces_bitwise_and_another_seed_differs(built):
    spec = _spec(duration=2.0, warmup=0.5, batches=4, seed=7)
    a = run_once(spec, *_fmus(built), keep_trace=True)
    b = run_once(spec, *_fmus(built), keep_trace=True)
    assert a["digest"] == b["digest"]
    assert np.array_equal(a["x2"], b["x2"])
    assert a["m2_x2"] == b["m2_x2"] and a["a_comp"] == b["a_comp"]
    c = run_once(_spec(duration=2.0, warmup=0.5, batches=4, seed=8), *_fmus(built))
    assert c["digest"] != a["digest"]
    np.testing.assert_array_equal(command_sequence(1e-4, 7, 10, 1e-3), command_sequence(1e-4, 7, 10, 1e-3))
    assert not np.array_equal(command_sequence(1e-4, 7, 10, 1e-3), command_sequence(1e-5, 7, 10, 1e-3))


def test_ci_of_the_cosimulated_sigma_shrinks_as_one_over_sqrt_time(built):
    """Batches of 0.5 s (ten integrated correlation times of x2^2, ~0.05 s): 1 seed x 16 s against
    4 seeds x 16 s; the standard error (CI half-width / t quantile) halves."""
    from scipy.stats import t as student

    runs = [run_once(_spec(duration=16.0, batches=32, seed=s), *_fmus(built)) for s in (11, 12, 13, 14)]
    se = []
    for group in (runs[:1], runs):
        est = summarize(group)
        lo, hi = est["sigma_x2"]["ci95"]
        se.append((hi - lo) / 2 / student.ppf(0.975, est["batches"] - 1))
    assert 1.4 < se[0] / se[1] < 2.8, se                # 1/sqrt(time): 2


def _ar1(rng, n, a=0.9):
    """Stationary AR(1) with unit variance."""
    e = rng.standard_normal(n) * math.sqrt(1 - a * a)
    x = np.empty(n)
    x[0] = rng.standard_normal()
    for k in range(1, n):
        x[k] = a * x[k - 1] + e[k]
    return x


def test_batch_means_ci_shrinks_as_one_over_sqrt_time_and_covers():
    rng = np.random.default_rng(0)
    widths = {n: [] for n in (4000, 16000, 64000)}
    covered = 0
    for _ in range(40):
        for n in widths:
            x = _ar1(rng, n)
            _, (lo, hi) = sigma_ci((x * x).reshape(20, -1).mean(axis=1))
            widths[n].append(hi - lo)
            if n == 16000:
                covered += lo <= 1.0 <= hi
    w = {n: float(np.mean(v)) for n, v in widths.items()}
    assert w[4000] / w[16000] == pytest.approx(2.0, rel=0.15)
    assert w[16000] / w[64000] == pytest.approx(2.0, rel=0.15)
    assert 33 <= covered <= 40                          # 95 % nominal, 40 trials
    # The ratio estimator recovers a known gain: a = 0.3 c + noise.
    c = 1 + 0.1 * rng.standard_normal(50)
    r, (lo, hi) = ratio_ci(0.3 * c + 0.01 * rng.standard_normal(50), c)
    assert lo < 0.3 < hi and hi - lo < 0.02
    with pytest.raises(ValueError, match="2 batches"):
        batch_ci([1.0])


def test_runspec_rejects_bad_values():
    with pytest.raises(ValueError, match="R must"):
        _spec(R=-1.0)
    with pytest.raises(ValueError, match="multiple"):
        _spec(duration=1.0005)
    with pytest.raises(ValueError, match="controller"):
        _spec(controller="pid")
    s = _spec()
    assert RunSpec.from_dict(s.as_dict()) == s and s.key() == RunSpec.from_dict(s.as_dict()).key()


def test_ratio_ci_over_a_zero_mean_is_nan_not_a_division_by_zero():
    """z2 of a compensator element whose input stays 0 (the robot's integral design): the ratio
    E[z2 f(z2)] / E[z2^2] has no value; it raised ZeroDivisionError after 28 runs (issue 27 item 6)."""
    r, (lo, hi) = ratio_ci([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert math.isnan(r) and math.isnan(lo) and math.isnan(hi)
    r, (lo, hi) = ratio_ci([1.0, 2.0], [1.0, -1.0])          # batch means that cancel: mean 0 as well
    assert math.isnan(r) and math.isnan(lo) and math.isnan(hi)
    est = summarize([{"m2_x2": [0.0, 0.0], "m2_z2": [1.0, 1.0], "a_plant": [0.0, 0.0], "a_comp": [0.5, 0.5],
                      "zero_fraction": 1.0, "hist": [0] * 82}])
    assert math.isnan(est["describing_gain"]["mean"]) and est["describing_gain_compensator"]["mean"] == 0.5

"""The tuner's bar over the servo box: a seeded corpus, each servo tuned and judged on its native loop.

Shared by ``test_tune_corpus_a.py`` and ``test_tune_corpus_b.py`` (half the corpus each, so that
pytest-xdist's two workers take one each). The specs are the bar's: settling within
250 / (the first resonance sqrt(K_G (1/J_L + 1/(N_G^2 J_m)))), overshoot 5 %, steady-state error
0.2 % at 0.5, 5 and 50 deg. Each servo is tuned (:func:`qlqg.studies.tune.tune_design`, the real
search, which builds the chosen design as native FMUs, C for this machine, into ServoLoop.ssp); the
test co-simulates that SSP with the master at each step, with the experiments' step and horizon:
every spec must hold there, on the FMUs, not only in the tuner's verdict on the C models.
"""

import design
from design.step_specs import StepSpecs
from servo_box_runs import draw_box

#: Seed and size of the corpus (the bar: at least 12 servos over the box), three significant digits
#: as a user writes them.
SEED, N = 29, 12


CORPUS = draw_box(SEED, N)


def bar_specs(params):
    from qlqg.studies.tune import first_resonance

    w_r = first_resonance(design.servo_plant(**params))
    return StepSpecs(settling_time_max_s=250.0 / w_r, overshoot_max_pct=5.0, steady_state_error_max_pct=0.2)


def check_servo(i, tmp_path):
    """Servo ``i`` of the corpus: tuned, it meets every spec at every step on its native loop."""
    from qlqg.studies.experiments import experiment_horizon, experiment_step
    from qlqg.studies.tune import spec_margins, ssp_rows, tune_design

    params = CORPUS[i]
    specs = bar_specs(params)
    d, tuning = tune_design(design.servo_plant(**params), design.DesignOptions(step_specs=specs), native_dir=tmp_path)
    assert tuning.met and tuning.native["meets"], (params, tuning.misses(specs))
    ssp = tmp_path / "native" / "ServoLoop.ssp"           # the tuner's native loop, co-simulated here again
    T, h = experiment_horizon(d)[0], experiment_step(d)[0]
    rows = ssp_rows(ssp, specs.amplitudes_deg, T, h)
    margins = spec_margins(specs, rows)
    missed = {k: {deg: m for deg, m in per.items() if m < 0} for k, per in margins.items()}
    assert not any(missed.values()), (params, specs.bounds(), rows, missed)

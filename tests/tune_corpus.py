"""The tuner's bar over the servo box: a seeded corpus, each servo tuned and judged on its native loop.

Shared by ``test_tune_corpus_a.py`` and ``test_tune_corpus_b.py`` (half the corpus each, so that
pytest-xdist's two workers take one each). The specs are the bar's: settling within
250 / (the first resonance sqrt(K_G (1/J_L + 1/(N_G^2 J_m)))), overshoot 5 %, steady-state error
0.2 % at 0.5, 5 and 50 deg. Each servo is tuned (:func:`qlqg.studies.tune.tune_design`, the real
search) and its design built as native FMUs (C, the linux64 binary) into ServoLoop.ssp, which the
co-simulation master runs at each step, with the experiments' step and horizon: every spec must
hold there, on the FMUs, not only in the tuner's own verdict.
"""
import json
import math

import numpy as np

import design
from design.plant import SERVO_BOX
from design.step_specs import StepSpecs

#: Seed and size of the corpus (the bar: at least 12 servos over the box), three significant digits
#: as a user writes them.
SEED, N = 29, 12


def corpus():
    rng = np.random.default_rng(SEED)
    out = []
    for _ in range(N):
        p = {}
        for k, (lo, hi) in SERVO_BOX.items():
            lo_ = lo if lo > 0 else hi * 1e-5
            p[k] = float(f"{math.exp(rng.uniform(math.log(lo_), math.log(hi))):.3g}")
        out.append(p)
    return out


CORPUS = corpus()


def bar_specs(params):
    from qlqg.studies.tune import first_resonance

    w_r = first_resonance(design.servo_plant(**params))
    return StepSpecs(settling_time_max_s=250.0 / w_r, overshoot_max_pct=5.0, steady_state_error_max_pct=0.2)


def native_loop(d, folder):
    """``folder/native/ServoLoop.ssp``: the design's Plant.fmu and Controller.fmu as native linux64 FMUs."""
    from qlqg.artefacts.build import build_controllers, build_plant
    from qlqg.artefacts.native import build_native_fmu
    from qlqg.cosim.ssp import write_servo_ssp

    design.write_design(d, folder / "design.json")
    params = dict(d.plant.parameters)
    build_plant(folder, params)
    build_controllers(folder / "design.json", folder)
    data = json.loads((folder / "design.json").read_text(encoding="utf-8"))
    native = folder / "native"
    for name in ("Plant.fmu", "Controller.fmu"):
        build_native_fmu(folder / name, native, design=data, platforms=["linux64"])
    return write_servo_ssp(native / "ServoLoop.ssp", native / "Controller.fmu", native / "Plant.fmu",
                           plant_parameters=params)


def check_servo(i, tmp_path):
    """Servo ``i`` of the corpus: tuned, it meets every spec at every step on its native loop."""
    from qlqg.cosim.master import simulate
    from qlqg.studies.comparison import LoopResult
    from qlqg.studies.experiments import experiment_horizon, experiment_step
    from qlqg.studies.tune import spec_margins, spec_row, tune_design

    params = CORPUS[i]
    specs = bar_specs(params)
    d, tuning = tune_design(design.servo_plant(**params), design.DesignOptions(step_specs=specs))
    assert tuning.met, (params, tuning.misses(specs))
    ssp = native_loop(d, tmp_path)
    T, h = experiment_horizon(d)[0], experiment_step(d)[0]
    rows = {}
    for deg in specs.amplitudes_deg:
        res = simulate(ssp, step_deg=deg, stop_time=T, step_size=h)
        rows[deg] = spec_row(LoopResult(t=res["time"], r=res["r"], y=res["y"], u=res["u"], x2=res["Plant.omega_L"]),
                             math.radians(deg))
    margins = spec_margins(specs, rows)
    missed = {k: {deg: m for deg, m in per.items() if m < 0} for k, per in margins.items()}
    assert not any(missed.values()), (params, specs.bounds(), rows, missed)
    # the tuner's verdict (the C models) and the FMUs' agree on what was achieved, within a step of h
    for deg, row in rows.items():
        mine = tuning.chosen.rows[deg]
        assert abs(row["settling_time_s"] - mine["settling_time_s"]) <= h * (1 + 1e-9) + 1e-12, (deg, row, mine)

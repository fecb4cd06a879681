"""The user's time-domain specs in [specs] (design.step_specs.StepSpecs): read, refused, stored.

A plant file's [specs] holds, beside the bounds of specs 2-4, what the steps must do. The keys are
checked and refused like the others (naming the key and the file); design.json keeps them; and a
design without them writes the design.json it always wrote (the paper's defaults unchanged).
"""
from __future__ import annotations

import json

import pytest

import design
from design import DesignError
from design.io import design_from_dict, design_to_dict, load_plant_file
from design.step_specs import DEFAULT_AMPLITUDES_DEG, StepSpecs
from plant_files import write as write_plant_file

PLANT = "[plant]\nT_c = 0.1\n"
SPECS = ("[specs]\novershoot_max_pct = 5\nsettling_time_max_s = 0.3\nsteady_state_error_max_pct = 0.2\n"
         "amplitudes_deg = [50, 0.5, 5]\nu_max_N_m = 0.8\nhunting = false\ncrossover_min_rad_s = 6\n")


_file = write_plant_file


def test_time_domain_specs_read_beside_the_frequency_bounds(tmp_path):
    _, options = load_plant_file(_file(tmp_path, PLANT + SPECS))
    s = options.step_specs
    assert (s.overshoot_max_pct, s.settling_time_max_s, s.steady_state_error_max_pct, s.u_max_N_m) == \
        (5.0, 0.3, 0.2, 0.8)
    assert s.amplitudes_deg == (0.5, 5.0, 50.0) and s.hunting is False      # sorted
    assert options.spec_bounds.crossover_min_rad_s == 6.0                    # the frequency bound beside them
    assert s.bounds() == {"overshoot_max_pct": 5.0, "settling_time_max_s": 0.3,
                          "steady_state_error_max_pct": 0.2, "u_max_N_m": 0.8, "hunting": False}
    js = _file(tmp_path, json.dumps({"plant": {"T_c": 0.1}, "specs": {"settling_time_max_s": 1}}), "p.json")
    _, options = load_plant_file(js)
    assert options.step_specs == StepSpecs(settling_time_max_s=1.0)
    assert options.step_specs.amplitudes_deg == DEFAULT_AMPLITUDES_DEG and options.step_specs.hunting
    _, options = load_plant_file(_file(tmp_path, PLANT + "[specs]\ncrossover_min_rad_s = 6\n"))
    assert options.step_specs is None                                        # frequency bounds only


@pytest.mark.parametrize("line, key", [
    ("overshoot_max_pct = -1", "overshoot_max_pct"),
    ("overshoot_max_pct = 0", "overshoot_max_pct"),
    ("overshoot_max_pct = 150", "overshoot_max_pct"),
    ('settling_time_max_s = "0.3"', "settling_time_max_s"),
    ("settling_time_max_s = 0", "settling_time_max_s"),
    ("settling_time_max_s = 300", "settling_time_max_s"),                    # ms given as s
    ("settling_time_max_s = nan", "settling_time_max_s"),
    ("steady_state_error_max_pct = true", "steady_state_error_max_pct"),
    ("steady_state_error_max_pct = -0.2", "steady_state_error_max_pct"),
    ("u_max_N_m = 0", "u_max_N_m"),
    ("u_max_N_m = inf", "u_max_N_m"),
    ("hunting = 0", "hunting"),
    ("settling_time_max_s = 1\namplitudes_deg = 5", "amplitudes_deg"),      # not a list
    ("settling_time_max_s = 1\namplitudes_deg = []", "amplitudes_deg"),
    ("settling_time_max_s = 1\namplitudes_deg = [5, -5]", r"amplitudes_deg\[1\]"),
    ("settling_time_max_s = 1\namplitudes_deg = [5, 5]", "amplitudes_deg"),
    ("settling_time_max_s = 1\namplitudes_deg = [720]", r"amplitudes_deg\[0\]"),
    ("amplitudes_deg = [1, 10]", "amplitudes_deg"),                          # steps with no bound
    ("hunting = true", "hunting = false"),                                   # likewise: nothing to hold
    ("overshoot_pct = 5", "overshoot_pct"),                                  # unknown key
])
def test_bad_time_domain_specs_are_refused_naming_the_key(tmp_path, line, key):
    path = _file(tmp_path, PLANT + "[specs]\n" + line + "\n")
    with pytest.raises(DesignError, match=key) as info:
        load_plant_file(path)
    message = str(info.value)
    assert "[specs]" in message and str(path) in message and "\n" not in message


def test_design_json_keeps_the_specs_and_the_default_is_unchanged():
    """The specs ride in design.json's options and come back; without them no new key appears."""
    specs = StepSpecs(overshoot_max_pct=2.0, settling_time_max_s=0.45, steady_state_error_max_pct=0.1)
    d = design.design(specs=False, step_specs=specs)
    data = design_to_dict(d)
    assert data["options"]["step_specs"] == {**specs.bounds(), "amplitudes_deg": [0.5, 5.0, 50.0]}
    back = design_from_dict(json.loads(json.dumps(data)))
    assert back.options.step_specs == specs and back == d
    plain = design_to_dict(design.design(specs=False))
    assert "step_specs" not in plain["options"] and "tune" not in plain["options"]
    # the specs do not change the design: the same numbers as without them
    assert {k: v for k, v in data.items() if k != "options"} == {k: v for k, v in plain.items() if k != "options"}


def test_design_refuses_tune_it_cannot_do():
    """design() designs with the knobs it is given; tune = true is the tuner's (qlqg design --tune)."""
    with pytest.raises(DesignError, match="tune = true"):
        design.design(tune=True, specs=False)
    with pytest.raises(DesignError, match="tune must be true or false"):
        design.DesignOptions(tune="yes")


def test_the_horizon_is_five_settling_specs():
    """experiment_horizon with a settling spec: max(2 s, 5 x the spec), rounded up to 0.1 s, said."""
    from qlqg.studies.experiments import experiment_horizon

    d = design.design(specs=False, step_specs={"settling_time_max_s": 0.61})
    assert experiment_horizon(d) == (3.1, "5 x the settling spec 0.61 s, above the paper's 2 s")
    d = design.design(specs=False, step_specs={"settling_time_max_s": 0.3})
    assert experiment_horizon(d) == (2.0, "the paper's, above 5 x the settling spec")
    d = design.design(specs=False, step_specs={"overshoot_max_pct": 5})          # no settling spec: the loop's
    assert experiment_horizon(d) == (2.0, "the paper's")


def test_the_step_is_sized_to_a_short_settling_spec():
    """experiment_step: the paper's 1 ms, or the largest step of the ladder 50 times within the spec."""
    from qlqg.studies.experiments import experiment_step

    assert experiment_step(design.design(specs=False)) == (1e-3, "the paper's")
    assert experiment_step(design.design(specs=False, step_specs={"settling_time_max_s": 0.05})) == \
        (1e-3, "the paper's")
    assert experiment_step(design.design(specs=False, step_specs={"settling_time_max_s": 0.0102})) == \
        (2e-4, "50 steps within the settling spec 0.0102 s")
    assert experiment_step(design.design(specs=False, step_specs={"settling_time_max_s": 0.00275}))[0] == 5e-5

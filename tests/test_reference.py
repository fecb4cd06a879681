"""qlqg.cosim.reference: the monolithic loop, its own convergence, a linear check against python-control,
and the co-simulation of the built FMUs against it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from qlqg.cosim.master import simulate
from qlqg.cosim.reference import simulate_reference

from cosim_support import built, design_dict

SSP = {"qlqg": "ServoLoop.ssp", "lqg": "ServoLoopLQG.ssp"}


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


@pytest.fixture(scope="module")
def dd(build_dir):
    return design_dict(build_dir)


def _gap(res, ref, amplitude):
    """max_t |y_cosim - y_ref| / amplitude on the common 1 ms grid."""
    t, tr = res["time"], ref["time"]
    k = np.round(t / 1e-3).astype(int)
    on_grid = np.abs(t - k * 1e-3) < 1e-9
    assert np.allclose(tr[k[on_grid]], t[on_grid], atol=1e-9)
    return float(np.max(np.abs(res["y"][on_grid] - ref["y"][k[on_grid]]))) / amplitude


def test_reference_converges_at_second_order(dd):
    A = math.radians(5.0)
    y = {d: simulate_reference(dd, "qlqg", step_deg=5.0, delta=d, stop_time=1.0)["y"] for d in (2e-4, 1e-4, 5e-5)}
    d1 = np.max(np.abs(y[2e-4] - y[1e-4])) / A
    d2 = np.max(np.abs(y[1e-4] - y[5e-5])) / A
    assert d2 < 1e-4                      # far below the co-simulation's gap (~4e-3)
    assert 2.5 < d1 / d2 < 6.0            # halving delta divides the change by ~4


def test_reference_matches_python_control_for_the_linear_loop(dd):
    """T_c = 0 makes the plant linear (A0); the LQG/LTR compensator is linear: the loop is
    an LTI system whose step response python-control computes independently."""
    import control

    A0 = np.array(dd["model"]["A0"])
    B = np.array(dd["model"]["B"]).reshape(4, 1)
    C = np.array(dd["model"]["C"]).reshape(1, 4)
    el = dd["model"]["elements"][0]
    A = A0 - dd["lqg_ltr"]["linear_gain"] * np.outer(el["output_col"], el["input_row"])
    G = np.array(dd["lqg_ltr"]["control_gain"]).reshape(1, 4)
    H = np.array(dd["filter_gain"]).reshape(4, 1)
    # [x; z]' with u = -G z and z' = A z + B u + H (C x - C z - r)   (Eq. 37-38)
    Acl = np.block([[A0, -B @ G], [H @ C, A - B @ G - H @ C]])
    Bcl = np.vstack([np.zeros((4, 1)), -H])
    Ccl = np.hstack([C, np.zeros((1, 4))])
    amp = math.radians(5.0)
    ref = simulate_reference(dd, "lqg", step_deg=5.0, stop_time=1.0, plant_parameters={"T_c": 0.0})
    t = ref["time"]
    resp = control.forced_response(control.ss(Acl, Bcl, Ccl, 0.0), T=t, U=np.full_like(t, amp))
    y_lti = np.ravel(resp.outputs)
    # the LTI response is exact to rounding; the reference's coupling error is O(delta^2), so it
    # is the sum of the changes of the halvings to come: with each change smaller by a factor
    # q >= 2.5 (test_reference_converges_at_second_order), at most q / (q - 1) = 5/3 of the
    # change from delta = 1e-4 to 5e-5
    half = simulate_reference(dd, "lqg", step_deg=5.0, stop_time=1.0, delta=5e-5, plant_parameters={"T_c": 0.0})
    assert np.max(np.abs(ref["y"] - y_lti)) <= 5.0 / 3.0 * np.max(np.abs(ref["y"] - half["y"]))
    # and it is not trivially zero: the loop tracks the step
    assert abs(ref["y"][-1] / amp - 1.0) < 0.05


@pytest.mark.parametrize("controller", ["lqg", "qlqg"])
@pytest.mark.parametrize("deg", [0.5, 5.0, 50.0])
def test_cosim_agrees_with_reference_within_1_percent(build_dir, dd, controller, deg):
    A = math.radians(deg)
    ref = simulate_reference(dd, controller, step_deg=deg)
    res = simulate(build_dir / SSP[controller], step_deg=deg, step_size=1e-3)
    gap = _gap(res, ref, A)
    assert gap <= 0.01
    # the plant really moves (not a vacuous agreement of two zeros)
    assert np.max(np.abs(ref["y"])) > 0.5 * A


@pytest.mark.parametrize("controller,deg", [("qlqg", 5.0), ("lqg", 50.0)])
def test_gap_shrinks_with_the_step_size(build_dir, dd, controller, deg):
    A = math.radians(deg)
    ref = simulate_reference(dd, controller, step_deg=deg)
    gaps = [_gap(simulate(build_dir / SSP[controller], step_deg=deg, step_size=h), ref, A)
            for h in (4e-3, 2e-3, 1e-3)]
    assert gaps[0] > gaps[1] > gaps[2]
    # first order in h (zero-order hold of u and y over a communication step)
    assert 1.6 < gaps[0] / gaps[1] < 2.6 and 1.6 < gaps[1] / gaps[2] < 2.6


def test_reference_columns_and_start(dd):
    ref = simulate_reference(dd, "qlqg", step_deg=0.5, stop_time=0.01)
    assert ref.data.dtype.names[:4] == ("time", "r", "y", "u")
    assert len(ref["time"]) == 11 and ref["time"][-1] == 0.01
    assert ref["y"][0] == 0.0 and ref["r"][0] == math.radians(0.5)
    assert ref["plant_mode"][0] == 0.0          # at rest and stuck before the torque builds up


@pytest.mark.parametrize("kwargs,match", [
    (dict(delta=0.0), "delta"),
    (dict(delta=3e-4), "multiple"),
    (dict(stop_time=1.0005), "multiple"),
    (dict(step_deg=float("inf")), "step_deg"),
    (dict(plant_parameters={"K": 1.0}), "unknown plant parameter"),
])
def test_reference_bad_arguments(dd, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_reference(dd, "qlqg", **kwargs)
    with pytest.raises(ValueError, match="controller"):
        simulate_reference(dd, "pid")

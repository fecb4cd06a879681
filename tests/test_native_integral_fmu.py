"""The native FMUs of an integral design (issue 19), and the tunable friction-model level.

``qlqg build`` of a ``design(integral=True)``: the native Controller / ControllerLQG carry
G[1..5], H[1..5], z[1..7], the fixed ``prefilter`` and the tunable ``T_c_model``, and
compute what their pythonfmu twins compute (within 1e-9 of each output's peak, the
tolerance of tests/test_native_fmu.py), T_c_model changed at run time included; NaN and
-1 for T_c_model are refused with fmi2Error and a message, the instance unchanged (the
pythonfmu twin logs the error, keeps the value and refuses the next doStep with
fmi2Discard: pythonfmu has no status for a setter);
replay after fmi2SetFMUstate is bitwise; the validators find nothing; the native
ServoLoop.ssp meets issue 19's step numbers at 0.5, 5 and 50 deg.
"""
import math

import numpy as np
import pytest

from cosim_support import assert_validators_clean, built_integral_other, design_dict, unpacked_fmus
from test_native_fmu import Slave, _status

NAMES = ("Controller", "ControllerLQG")
OUT = ("u",) + tuple(f"z[{i}]" for i in range(1, 8))


@pytest.fixture(scope="module")
def build_dir(integral_build):
    return integral_build


@pytest.fixture(scope="module")
def unzipped(build_dir):
    return unpacked_fmus(build_dir, {(kind, name): f"{'native/' if kind == 'native' else ''}{name}.fmu"
                                     for kind in ("native", "python") for name in NAMES})


def _inputs(rng, k):
    if k % 500 < 250:                                  # a held step, y settling toward it
        r = math.radians((0.5, 5.0, 50.0, -5.0)[(k // 500) % 4])
        return {"r": r, "y": r * (1.0 - math.exp(-(k % 250) / 40.0)) + 1e-4 * rng.normal()}
    return {"r": 0.05 * rng.normal(), "y": 0.05 * rng.normal()}


def _assert_close(rows_p, rows_n, what):
    a, b = np.array(rows_p), np.array(rows_n)
    peak = np.max(np.abs(a), axis=0)
    err = np.max(np.abs(a - b), axis=0)
    assert np.all(err <= 1e-9 * peak), (what, err, peak)


@pytest.mark.parametrize("name", NAMES)
def test_validators_clean(build_dir, name):
    assert_validators_clean(build_dir / "native" / f"{name}.fmu")


@pytest.mark.parametrize("name", NAMES)
def test_integral_interface(unzipped, build_dir, name):
    md, _ = unzipped["native", name]
    names = {v.name: v for v in md.modelVariables}
    assert {f"G[{i}]" for i in range(1, 6)} | {f"H[{i}]" for i in range(1, 6)} | set(OUT[1:]) <= set(names)
    assert "G[6]" not in names and "z[8]" not in names
    assert names["T_c_model"].variability == "tunable" and names["prefilter"].variability == "fixed"
    d = design_dict(build_dir)
    assert float(names["prefilter"].start) == d["integral"]["prefilter_rad_s"]
    assert float(names["T_c_model"].start) == d["plant"]["T_c"]
    import zipfile

    with zipfile.ZipFile(build_dir / "native" / f"{name}.fmu") as zf:
        header = zf.read("sources/fmu_data.h").decode()
    assert "#define DESIGN_INTEGRAL 1" in header and f"#define DESIGN_T_C {d['plant']['T_c']!r}" in header


@pytest.mark.parametrize("name", NAMES)
def test_random_inputs_and_T_c_model_tuning_equal_pythonfmu(unzipped, build_dir, name):
    """Steps and random inputs; T_c_model set to 0.7, then 1.3 times the design's T_c at run
    time (and a gain), in both FMUs: the same numbers."""
    T_c = design_dict(build_dir)["plant"]["T_c"]
    rng = np.random.default_rng(4)
    n, p = Slave(unzipped, "native", name), Slave(unzipped, "python", name)
    try:
        rows_n, rows_p = [], []
        for k in range(2000):
            inputs = _inputs(rng, k)
            for s in (n, p):
                if k == 500:
                    s.set(T_c_model=0.7 * T_c)
                elif k == 1000:
                    s.set(T_c_model=1.3 * T_c, **{"G[5]": 1.1 * s.get("G[5]")[0]})
                elif k == 1500:
                    s.set(T_c_model=0.0)
            n.step(**inputs)
            p.step(**inputs)
            rows_n.append(n.get(*OUT))
            rows_p.append(p.get(*OUT))
        assert n.get("T_c_model") == p.get("T_c_model") == [0.0]
        _assert_close(rows_p, rows_n, name)
    finally:
        n.free()
        p.free()


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("name", NAMES)
def test_bad_T_c_model_refused_instance_unchanged(unzipped, kind, name):
    s, ref = Slave(unzipped, kind, name), Slave(unzipped, kind, name)
    try:
        rng = np.random.default_rng(2)
        for k in range(300):
            inputs = _inputs(rng, k)
            s.step(**inputs)
            ref.step(**inputs)
        before = s.get(*OUT)
        start = s.get("T_c_model")
        state = s.fmu.getFMUstate()
        matches = ({math.nan: "parameter T_c_model must be finite", -1.0: "T_c_model must be a finite number >= 0"}
                   if kind == "native" else
                   {math.nan: "T_c_model = nan rejected: is not finite", -1.0: "T_c_model = -1.0 rejected: must be >= 0"})
        for bad, match in matches.items():
            if kind == "native":                                            # fmi2SetReal answers fmi2Error
                assert _status(s.set, T_c_model=bad) == 3
            else:   # pythonfmu cannot answer a status from a setter: it logs an error, keeps the value
                s.set(T_c_model=bad)                                        # and refuses doStep (fmi2Discard)
                assert _status(s.fmu.doStep, s.k * 1e-3, 1e-3) == 2
            assert any(match in m for m in s.errors()), (bad, s.errors())
            assert s.get(*OUT) == before and s.get("T_c_model") == start
            s.fmu.setFMUstate(state)                                        # out of the Error state
        assert s.get(*OUT) == before and s.get("T_c_model") == start
        for k in range(300, 400):                                           # and it steps on as before
            inputs = _inputs(rng, k)
            s.step(**inputs)
            ref.step(**inputs)
            assert s.get(*OUT) == ref.get(*OUT)
        s.fmu.freeFMUstate(state)
    finally:
        s.free()
        ref.free()


def test_native_bad_T_c_model_refused_at_initialization(unzipped):
    s = Slave(unzipped, "native", "Controller", init=False)
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(T_c_model=-1.0)
        assert _status(s.fmu.exitInitializationMode) == 3
        assert any("T_c_model must be a finite number >= 0" in m for m in s.errors()), s.errors()
    finally:
        s.free()


def _run(s, steps, seed):
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(steps):
        s.step(**_inputs(rng, k))
        rows.append(s.get(*OUT))
    return np.array(rows)


@pytest.mark.parametrize("name", NAMES)
def test_replay_after_restore_is_bitwise_identical(unzipped, build_dir, name):
    s = Slave(unzipped, "native", name)
    try:
        _run(s, 600, 1)
        s.set(T_c_model=0.7 * design_dict(build_dir)["plant"]["T_c"])       # restored with the state
        k0 = s.k
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        first = _run(s, 700, 2)
        s.set(T_c_model=1.3 * design_dict(build_dir)["plant"]["T_c"])
        s.fmu.setFMUstate(state)
        s.k = k0
        again = _run(s, 700, 2)
        assert first.tobytes() == again.tobytes()
        restored = s.fmu.deSerializeFMUstate(blob)
        s.fmu.setFMUstate(restored)
        s.k = k0
        assert _run(s, 700, 2).tobytes() == first.tobytes()
        s.fmu.freeFMUstate(state)
        s.fmu.freeFMUstate(restored)
    finally:
        s.free()


@pytest.mark.parametrize("amplitude_deg", [0.5, 5.0, 50.0])
def test_native_integral_loop_meets_the_step_numbers(build_dir, amplitude_deg):
    """native/ServoLoop.ssp for 3 s (issue 19): |steady-state error| <= 0.2 %, overshoot <= 5 %,
    2 % settling <= 1.0 s, |y/r - 1| <= 0.5 % over the last second; equal to the pythonfmu SSP."""
    from qlqg.cosim.master import simulate
    from qlqg.cosim.metrics import step_metrics

    nat = simulate(build_dir / "native" / "ServoLoop.ssp", step_deg=amplitude_deg, stop_time=3.0)
    py = simulate(build_dir / "ServoLoop.ssp", step_deg=amplitude_deg, stop_time=3.0)
    assert nat.complete and py.complete and nat.names == py.names
    for col in py.names:
        a, b = py[col].astype(float), nat[col].astype(float)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(a)), col
    t, r, y = nat["time"], nat["r"], nat["y"]
    m = step_metrics(t, r, y)
    last = t >= t[-1] - 1.0
    assert abs(m["steady_state_error"]) <= 2e-3, m
    assert m["overshoot_pct"] <= 5.0, m
    assert m["settling_time_s"] <= 1.0, m
    assert np.max(np.abs(y[last] / r[last] - 1.0)) <= 5e-3


@pytest.fixture(scope="module")
def other_build_dir():
    """The second servo of issue 19's numbers: T_c = 0.25, J_L = 0.08 (built once per machine)."""
    return built_integral_other()


@pytest.mark.parametrize("servo", ["paper", "other"])
@pytest.mark.parametrize("scale", [1.0, 0.7, 1.3])
def test_native_ssp_numbers_for_both_servos_and_the_friction_mismatch(build_dir, other_build_dir, servo, scale):
    """Issue 19's numbers on the native SSP, 3 s at 0.5, 5 and 50 deg, for the paper's servo and
    T_c = 0.25, J_L = 0.08; with the plant's T_c at 0.7 and 1.3 times the designed value
    (Plant.T_c, as `--param` sets it): overshoot <= 10 % and |error| <= 0.5 %."""
    from qlqg.cosim.master import simulate
    from qlqg.cosim.metrics import step_metrics

    b = build_dir if servo == "paper" else other_build_dir
    T_c = design_dict(b)["plant"]["T_c"]
    for deg in (0.5, 5.0, 50.0):
        res = simulate(b / "native" / "ServoLoop.ssp", step_deg=deg, stop_time=3.0,
                       parameters={"Plant.T_c": scale * T_c})
        assert res.complete
        t, r, y = res["time"], res["r"], res["y"]
        m = step_metrics(t, r, y)
        where = f"{servo}, plant T_c x {scale}, {deg} deg: {m}"
        if scale == 1.0:
            last = t >= t[-1] - 1.0
            assert abs(m["steady_state_error"]) <= 2e-3, where
            assert m["overshoot_pct"] <= 5.0 and m["settling_time_s"] <= 1.0, where
            assert np.max(np.abs(y[last] / r[last] - 1.0)) <= 5e-3, where
        else:
            assert m["overshoot_pct"] <= 10.0 and abs(m["steady_state_error"]) <= 5e-3, where

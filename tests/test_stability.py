"""The step-size check of the coupled loop (cosim/stability.py) against the real co-simulation."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_support import built as _built

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return _built(tmp_path_factory)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_the_discrete_loop_is_the_masters_coupling(build_dir, algorithm):
    """With T_c = 0 the plant is linear and the LQG/LTR compensator is linear: the master's
    rows are the loop matrix's recursion (r held over each step), to rounding."""
    from cosim.master import simulate
    from cosim.stability import _zoh, loop_from_fmu

    loop = loop_from_fmu(build_dir / "ControllerLQG.fmu")
    assert loop.kind == "lqg" and loop.slopes == (1.0,)
    h, n, amp = 0.01, 60, math.radians(5.0)
    res = simulate(controller=build_dir / "ControllerLQG.fmu", plant=build_dir / "Plant.fmu",
                   step_deg=5.0, stop_time=n * h, step_size=h, algorithm=algorithm,
                   parameters={"Plant.T_c": 0.0})
    A = loop.discrete(h, 1.0, 0.0, algorithm)
    # the command's input column: r enters the compensator as -H r through Gamma_c
    _, Gc = _zoh(loop.continuous(1.0, 0.0)[4:, 4:], loop.H, h)
    b = np.concatenate([np.zeros(4), -Gc[:, 0] * amp])          # jacobi and plant-first gauss-seidel alike
    w = np.zeros(8)
    ys = [0.0]
    for _ in range(n):
        w = A @ w + b
        ys.append(w[0])
    np.testing.assert_allclose(res["y"], ys, rtol=1e-7, atol=1e-12 * amp)
    z = np.column_stack([res[f"Controller.z[{i}]"] for i in range(1, 5)])
    assert np.allclose(z[-1], w[4:], rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("fmu, algorithm", [("ControllerLQG.fmu", "jacobi"),
                                            ("Controller.fmu", "jacobi"),
                                            ("Controller.fmu", "gauss-seidel")])
def test_the_predicted_limit_separates_stable_and_diverging_runs(build_dir, fmu, algorithm):
    """Just below the predicted largest stable h the nonlinear co-simulation settles, at 1.5 x
    the limit it diverges (10 s, steps of 5 and 50 deg)."""
    from cosim.master import simulate
    from cosim.stability import check_step, diverged, largest_stable_step, loop_from_fmu

    loop = loop_from_fmu(build_dir / fmu)
    limit, _ = largest_stable_step(loop, algorithm)
    assert 1e-3 < limit < 1.0
    assert check_step(loop, 0.9 * limit, algorithm).stable
    assert not check_step(loop, 1.1 * limit, algorithm).stable
    for factor, expect in ((0.9, False), (1.5, True)):
        n = math.ceil(10.0 / (factor * limit))
        h = 10.0 / n                                   # a grid that divides 10 s
        for deg in (5.0, 50.0):
            res = simulate(controller=build_dir / fmu, plant=build_dir / "Plant.fmu", step_deg=deg,
                           stop_time=10.0, step_size=h, algorithm=algorithm)
            assert diverged(res["r"], res["y"]) is expect, (fmu, algorithm, h, deg)
            if not expect:
                assert abs(res["y"][-1] / res["r"][-1] - 1) < 0.1


def test_default_step_is_fine_and_checks_name_the_largest_stable_step(build_dir):
    from cosim.stability import check_step, loop_from_fmu

    for fmu in ("Controller.fmu", "ControllerLQG.fmu"):
        loop = loop_from_fmu(build_dir / fmu)
        for alg in ("jacobi", "gauss-seidel"):
            assert check_step(loop, 1e-3, alg).ok
        c = check_step(loop, 0.5, "jacobi")
        assert not c.stable and c.spectral_radius > 1
        assert f"largest stable step is h = {c.h_stable_max:.3g} s" in c.message()
    assert loop_from_fmu(build_dir / "Plant.fmu") is None        # not a compensator


def test_diverged():
    from cosim.stability import diverged

    t = np.linspace(0, 2, 201)
    r = np.full_like(t, 0.1)
    assert not diverged(r, 0.1 * (1 - np.exp(-5 * t)))
    assert diverged(r, 0.1 * np.exp(t) * np.cos(20 * t))
    assert diverged(r, np.where(t > 1, np.nan, 0.1))
    assert not diverged(r, 0.1 + 0.05 * np.exp(-t) * np.cos(20 * t))


def test_cosim_warns_before_a_large_step_and_flags_the_divergence(build_dir, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    out = tmp_path / "big.csv"
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "cosim", "--ssp", build_dir / "ServoLoop.ssp",
                        "--step-size", "0.5", "--out", out], cwd=ROOT, capture_output=True,
                       text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    warn, *rest = p.stderr.splitlines()
    assert warn.startswith("qlqg cosim: warning: the coupled loop is unstable at h = 0.5 s")
    from cosim.stability import largest_stable_step, loop_from_fmu

    limit, _ = largest_stable_step(loop_from_fmu(build_dir / "Controller.fmu"), "jacobi")
    assert f"largest stable step is h = {limit:.3g} s" in warn
    assert any("DIVERGED" in ln for ln in rest)
    assert json.loads((tmp_path / "big.meta.json").read_text())["diverged"] is True
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "cosim", "--ssp", build_dir / "ServoLoop.ssp",
                        "--stop-time", "0.5", "--out", out], cwd=ROOT, capture_output=True,
                       text=True, env=env, timeout=300)
    assert p.returncode == 0 and "warning" not in p.stderr and "% of the step" in p.stdout
    assert json.loads((tmp_path / "big.meta.json").read_text())["diverged"] is False


def test_native_compensators_carry_the_design_so_the_step_check_runs(build_dir, tmp_path):
    # native/ServoLoop.ssp at an unstable h was run without a word: the native FMUs held no
    # design resource, so the check had nothing to linearize
    from cosim.stability import largest_stable_step, loop_from_fmu

    for fmu in ("Controller.fmu", "ControllerLQG.fmu"):
        native, python = loop_from_fmu(build_dir / "native" / fmu), loop_from_fmu(build_dir / fmu)
        assert native is not None and native.kind == python.kind
        assert largest_stable_step(native, "jacobi") == largest_stable_step(python, "jacobi")
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "cosim", "--ssp", build_dir / "native" / "ServoLoop.ssp",
                        "--step-size", "0.5", "--out", tmp_path / "n.csv"], cwd=ROOT, capture_output=True,
                       text=True, env=dict(os.environ, MPLBACKEND="Agg"), timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr.startswith("qlqg cosim: warning: the coupled loop is unstable at h = 0.5 s"), p.stderr
    assert json.loads((tmp_path / "n.meta.json").read_text())["diverged"] is True


def test_the_step_warning_says_what_its_friction_gains_are(build_dir):
    # "linearized with friction gains s_c = 0, s_p = 0" named two symbols a user never met
    from cosim.stability import check_step, loop_from_fmu

    msg = check_step(loop_from_fmu(build_dir / "Controller.fmu"), 0.5, "jacobi").message()
    assert "friction slopes [N.m.s/rad]: the compensator's s_c = " in msg and ", the plant's s_p = " in msg, msg

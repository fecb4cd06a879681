"""qlqg.cosim.closed_loop: the one stepper of the reference, the comparison and the hunting study.

Its Jacobi and Gauss-Seidel couplings are checked against an independent account of them: for a
linear loop (T_c = 0, the LQG/LTR compensator) each model steps exactly with its input held, so
the loop is the matrix of :meth:`qlqg.cosim.stability.LinearLoop.discrete` (matrix exponentials)
applied once a step. The Heun coupling's own convergence is test_reference's.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import design
from controller_fmu.model import compensator_from_design
from plant_fmu.model import StickSlipServo
from qlqg.cosim.closed_loop import COUPLINGS, closed_loop, record_loop
from qlqg.cosim.stability import loop_from_design

ROOT = Path(__file__).resolve().parents[1]
X0 = (0.01, 0.2, 0.0, -1.0)
H = 1e-3


@pytest.fixture(scope="module")
def data():
    return design.design().to_dict()


def _linear_run(data, coupling, n):
    """The LQG/LTR loop on the frictionless plant from ``X0`` with r = 0: the states ``x, z`` at each step."""
    comp = compensator_from_design(data, "lqg")
    plant = StickSlipServo(**dict(data["plant"], T_c=0.0))
    run = record_loop(plant, comp, np.zeros(comp.n), r=lambda t: 0.0, h=H, n_steps=n, coupling=coupling,
                      time_of=lambda k: k * H, x0=X0, columns=[f"z{i + 1}" for i in range(comp.n)],
                      values=lambda z: z.tolist())
    names = [f"x{i + 1}" for i in range(4)] + [f"z{i + 1}" for i in range(comp.n)]
    return np.column_stack([run[c] for c in names]), comp


@pytest.mark.parametrize("coupling", ["jacobi", "gauss-seidel"])
def test_the_cosimulation_couplings_are_the_masters_loop_matrix(data, coupling):
    n = 200
    states, comp = _linear_run(data, coupling, n)
    loop = loop_from_design(data, "lqg")
    D = loop.discrete(H, float(comp.phi.slopes[0]), 0.0, coupling, plant_first=True)
    s = np.concatenate([X0, np.zeros(comp.n)])
    scale = np.max(np.abs(states), axis=0)
    for k in range(n + 1):
        assert np.all(np.abs(states[k] - s) <= 1e-12 * scale), (coupling, k)   # rounding (found ~1e-14)
        s = D @ s


def test_gauss_seidel_differs_from_jacobi_by_the_plants_new_output(data):
    jacobi, _ = _linear_run(data, "jacobi", 50)
    gauss, _ = _linear_run(data, "gauss-seidel", 50)
    assert np.array_equal(jacobi[:2, :4], gauss[:2, :4])     # the first step's plant holds u(0) in both
    assert not np.array_equal(jacobi[1, 4:], gauss[1, 4:])   # the controller saw y(h), not y(0)


def test_the_coupling_samples_the_command_where_it_holds_it(data):
    comp = compensator_from_design(data, "qlqg")
    seen = {}
    for coupling in COUPLINGS:
        seen[coupling] = times = []

        def r(t, times=times):
            times.append(t)
            return 0.0

        plant = StickSlipServo(**data["plant"])
        for _ in closed_loop(plant, comp, np.zeros(comp.n), 0.0, r=r, h=0.25, n_steps=2, coupling=coupling):
            pass
    assert seen["jacobi"] == seen["gauss-seidel"] == [0.0, 0.25]
    assert seen["heun"] == [0.125, 0.375]


def test_a_disturbance_is_held_as_the_command(data):
    """tau_d steps the load as the plant FMU's input does: the same run as the plant stepped by hand."""
    comp = compensator_from_design(data, "qlqg")
    tau = lambda t: 0.5 if t >= 2 * H else 0.0  # noqa: E731
    run = record_loop(StickSlipServo(**data["plant"]), comp, np.zeros(comp.n), r=lambda t: 0.0, h=H, n_steps=5,
                      coupling="jacobi", time_of=lambda k: k * H, u0=0.0, tau_d=tau)
    plant, z, u = StickSlipServo(**data["plant"]), np.zeros(comp.n), 0.0
    for k in range(5):
        y = plant.x[0]
        plant.step(u, tau(k * H), H)
        z, u = comp.step(z, 0.0, y, H)
        assert run["x2"][k + 1] == plant.x[1] and run["u"][k + 1] == u


def test_a_coupling_it_does_not_know_is_refused(data):
    comp = compensator_from_design(data, "qlqg")
    with pytest.raises(ValueError, match="coupling must be one of jacobi, gauss-seidel, heun"):
        next(closed_loop(StickSlipServo(), comp, np.zeros(comp.n), 0.0, r=lambda t: 0.0, h=H, n_steps=1,
                         coupling="trapezoid"))


def test_the_stepper_loads_no_scipy():
    """It runs in the co-simulation engine, whose master keeps SciPy out."""
    code = ("import sys, qlqg.cosim.closed_loop, qlqg.cosim.reference; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'design')))")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr


def test_heun_is_second_order_in_its_step(data):
    """The hunting study's coupling: halving h divides the change of the run by about 4."""
    comp = compensator_from_design(data, "qlqg")

    def y_at(h):
        n = round(0.2 / h)
        run = record_loop(StickSlipServo(**data["plant"]), comp, np.zeros(comp.n), r=lambda t: math.radians(5.0),
                          h=h, n_steps=n, coupling="heun", time_of=lambda k: k * h, record_every=n // 20)
        return run["y"]

    y1, y2, y3 = y_at(4e-4), y_at(2e-4), y_at(1e-4)
    ratio = np.max(np.abs(y1 - y2)) / np.max(np.abs(y2 - y3))
    assert 2.5 < ratio < 6.0

"""The step-size check of the coupled loop (qlqg/cosim/stability.py) against the real co-simulation."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim_support import built as _built
from numerics_support import eta

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return _built(tmp_path_factory)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_the_discrete_loop_is_the_masters_coupling(build_dir, algorithm, monkeypatch):
    """With T_c = 0 the plant is linear and the LQG/LTR compensator is linear: the master's
    rows are the loop matrix's recursion (r held over each step), to rounding.

    The loop matrix is built by ``LinearLoop.discrete`` from the FMUs' own zero-order holds
    (``AffineFlow.transition``: Pade(13) on the balanced augmented matrix), so that both sides
    step the same transitions and differ by rounding alone. ``qlqg.cosim.stability._zoh`` takes the
    exponential of the unbalanced matrix (||A_p h||_1 ~ 4e4): its small entries are only good
    to ~1e-7 relative, and which 1e-7 depends on the BLAS kernel (this test failed at rtol=1e-7
    under OPENBLAS_CORETYPE=Haswell/Zen); that is the stability check's business, not the
    coupling's, whose spectral radius it only needs.
    """
    from qlqg.cosim import stability
    from qlqg.cosim.master import simulate
    from plant_fmu.flow import AffineFlow

    def fmu_zoh(A, B, h):
        return AffineFlow(A, B).transition(h, cache=False)

    loop = stability.loop_from_fmu(build_dir / "ControllerLQG.fmu")
    assert loop.kind == "lqg" and loop.slopes == (1.0,)
    h, n, amp = 0.01, 60, math.radians(5.0)
    res = simulate(controller=build_dir / "ControllerLQG.fmu", plant=build_dir / "Plant.fmu",
                   step_deg=5.0, stop_time=n * h, step_size=h, algorithm=algorithm,
                   parameters={"Plant.T_c": 0.0})
    monkeypatch.setattr(stability, "_zoh", fmu_zoh)
    A_cl = loop.continuous(1.0, 0.0)
    A = loop.discrete(h, 1.0, 0.0, algorithm)
    # the command's input column: r enters the compensator as -H r through Gamma_c
    _, Gc = fmu_zoh(A_cl[4:, 4:], loop.H, h)
    b = np.concatenate([np.zeros(4), -Gc[:, 0] * amp])          # jacobi and plant-first gauss-seidel alike
    W = [np.zeros(8)]
    for _ in range(n):
        W.append(A @ W[-1] + b)
    W = np.array(W)
    # both sides form and apply e^(X h) of the plant's and the compensator's augmented X
    # (numerics_support.eta: ||X_b h||_1 ~ 7 against ~4e4 unbalanced)
    aug = [np.block([[X, G], [np.zeros((G.shape[1], len(X) + G.shape[1]))]])
           for X, G in ((A_cl[:4, :4], loop.B), (A_cl[4:, 4:], loop.H))]
    bound = _propagated_rounding_bound(A, b, W, sum(2.0 * eta(X * h, len(A)) for X in aug))
    x = np.column_stack([res[f"Plant.{v}"] for v in ("theta_L", "omega_L", "twist", "omega_m")]
                        + [res[f"Controller.z[{i}]"] for i in range(1, 5)])
    assert np.array_equal(res["y"], x[:, 0])
    err = np.abs(x - W)
    assert np.all(err <= bound), np.max(err / np.where(bound > 0, bound, np.inf), axis=0)


def _propagated_rounding_bound(A, b, W, level):
    """Componentwise first-order bound on |master - recursion| at each step k of w+ = A w + b.

    Both sides step the same transitions, and one step's maps differ by |dA| <= level |A|,
    |db| <= level |b| (``level``: the rounding of forming and applying the exponentials on each
    side, numerics_support). A step's perturbation d_k = dA w_k + db is then
    <= level (|A| |w_k| + |b|) componentwise, and it propagates through the loop as
    e_k = sum_j A^j d_(k-1-j), so |e_k| <= level sum_j |A^j| (|A| |w_(k-1-j)| + |b|).
    |A^j| (not |A|^j: rho(|A|) > 1 here) carries the transient growth and the decay of this
    badly scaled loop (cond(A) ~ 2e8). The bound is ~1e-13 of |w| at most; a wrong coupling or
    matrix errs by O(|w|) and fails (so does a 1e-9 change of one entry of A or of b).
    """
    n = len(W) - 1
    powers = [np.eye(len(A))]
    for _ in range(n - 1):
        powers.append(A @ powers[-1])
    d = np.abs(A) @ np.abs(W[:-1]).T + np.abs(b)[:, None]             # d[:, k]: step k's scale
    bound = np.zeros_like(W)
    for k in range(1, n + 1):
        bound[k] = level * sum(np.abs(powers[j]) @ d[:, k - 1 - j] for j in range(k))
    return bound


@pytest.mark.parametrize("fmu, algorithm", [("ControllerLQG.fmu", "jacobi"),
                                            ("Controller.fmu", "jacobi"),
                                            ("Controller.fmu", "gauss-seidel")])
def test_the_predicted_limit_separates_stable_and_diverging_runs(build_dir, fmu, algorithm):
    """Just below the predicted largest stable h the nonlinear co-simulation settles, at 1.5 x
    the limit it diverges (10 s, steps of 5 and 50 deg)."""
    from qlqg.cosim.master import simulate
    from qlqg.cosim.stability import check_step, diverged, largest_stable_step, loop_from_fmu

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
    from qlqg.cosim.stability import check_step, loop_from_fmu

    for fmu in ("Controller.fmu", "ControllerLQG.fmu"):
        loop = loop_from_fmu(build_dir / fmu)
        for alg in ("jacobi", "gauss-seidel"):
            assert check_step(loop, 1e-3, alg).ok
        c = check_step(loop, 0.5, "jacobi")
        assert not c.stable and c.spectral_radius > 1
        assert f"largest stable step is h = {c.h_stable_max:.3g} s" in c.message()
    assert loop_from_fmu(build_dir / "Plant.fmu") is None        # not a compensator


def test_diverged():
    from qlqg.cosim.stability import diverged

    t = np.linspace(0, 2, 201)
    r = np.full_like(t, 0.1)
    assert not diverged(r, 0.1 * (1 - np.exp(-5 * t)))
    assert diverged(r, 0.1 * np.exp(3 * t) * np.cos(20 * t))               # |y| past 10 max|r|
    e = np.where(t < 1, 0.0, 0.11 * np.exp(4 * (t - 1)))                    # growth 11x in the last half
    assert diverged(r, r + e) and not diverged(r, r + np.minimum(e, 0.15))
    # a load pushed past its target by a disturbance from t = 1, still moving at the end (issue 27
    # corpus: its error doubled in the last half): no divergence, its numbers are measured
    assert not diverged(r, 0.1 + 0.1 * np.clip(t - 1.0, 0.0, None))
    # a loop the step check predicts unstable: growth confirms it (four steps at h = 0.5 s, radius 2.05)
    r5, y5 = np.full(5, 0.0873), np.array([0.0, 0.0, 0.327, 0.727, -0.101])
    assert diverged(r5, y5, unstable=True) and not diverged(r5, y5)
    assert diverged(r, np.where(t > 1, np.nan, 0.1))
    assert not diverged(r, 0.1 + 0.05 * np.exp(-t) * np.cos(20 * t))


def _cosim(capsys, *args):
    """``qlqg cosim ARGS`` in this process: ``(exit code, stdout, stderr)``."""
    from qlqg.cli import main

    capsys.readouterr()
    code = main(["cosim", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_cosim_warns_before_a_large_step_and_flags_the_divergence(build_dir, tmp_path, capsys):
    out = tmp_path / "big.csv"
    code, stdout, stderr = _cosim(capsys, "--ssp", build_dir / "ServoLoop.ssp", "--step-size", "0.5", "--out", out)
    assert code == 1, stderr           # a diverged run is a failure, never exit 0
    warn, *rest = stderr.splitlines()
    assert warn.startswith("qlqg cosim: warning: the coupled loop is unstable at h = 0.5 s")
    from qlqg.cosim.stability import largest_stable_step, loop_from_fmu

    limit, _ = largest_stable_step(loop_from_fmu(build_dir / "Controller.fmu"), "jacobi")
    assert f"largest stable step is h = {limit:.3g} s" in warn
    assert any("DIVERGED" in ln for ln in rest)
    meta = json.loads((tmp_path / "big.meta.json").read_text())
    assert meta["diverged"] is True and meta["status"] == "diverged"
    assert not any("overshoot" in ln for ln in stdout.splitlines())     # no metric of a diverged run
    code, stdout, stderr = _cosim(capsys, "--ssp", build_dir / "ServoLoop.ssp", "--stop-time", "0.5", "--out", out)
    assert code == 0 and "warning" not in stderr and "% of the step" in stdout
    assert json.loads((tmp_path / "big.meta.json").read_text())["diverged"] is False


def test_native_compensators_carry_the_design_so_the_step_check_runs(build_dir, tmp_path, capsys):
    # native/ServoLoop.ssp at an unstable h was run without a word: the native FMUs held no
    # design resource, so the check had nothing to linearize
    from qlqg.cosim.stability import largest_stable_step, loop_from_fmu

    for fmu in ("Controller.fmu", "ControllerLQG.fmu"):
        native, python = loop_from_fmu(build_dir / "native" / fmu), loop_from_fmu(build_dir / fmu)
        assert native is not None and native.kind == python.kind
        assert largest_stable_step(native, "jacobi") == largest_stable_step(python, "jacobi")
    code, _, stderr = _cosim(capsys, "--ssp", build_dir / "native" / "ServoLoop.ssp", "--step-size", "0.5",
                             "--out", tmp_path / "n.csv")
    assert code == 1, stderr           # it diverges: a failure
    assert stderr.startswith("qlqg cosim: warning: the coupled loop is unstable at h = 0.5 s"), stderr
    assert json.loads((tmp_path / "n.meta.json").read_text())["diverged"] is True


def test_the_step_warning_says_what_its_friction_gains_are(build_dir):
    # "linearized with friction gains s_c = 0, s_p = 0" named two symbols a user never met
    from qlqg.cosim.stability import check_step, loop_from_fmu

    msg = check_step(loop_from_fmu(build_dir / "Controller.fmu"), 0.5, "jacobi").message()
    assert "friction slopes [N.m.s/rad]: the compensator's s_c = " in msg and ", the plant's s_p = " in msg, msg


def test_the_step_message_is_computed_from_its_numbers():
    """Issue 27, item 4: at h = 0.05 s, beyond its own "largest stable step is h = 0.0218 s", the
    warning said "spectral radius 1, within a factor 2 of instability"."""
    from qlqg.cosim.stability import StepCheck

    beyond = StepCheck(0.05, "jacobi", "qlqg", 0.9999906, True, 0.0218, (0.0, 0.0))
    msg = beyond.message()
    assert "within a factor" not in msg and "lies beyond the coupled loop's stability limit" in msg, msg
    assert "spectral radius 1 - 9.4e-06 < 1" in msg and "largest stable step is h = 0.0218 s" in msg, msg
    assert not beyond.ok and beyond.beyond_limit and not beyond.under_resolved
    unstable = StepCheck(0.1, "jacobi", "qlqg", 1.0043, False, 0.0218, (0.0, 0.0))
    assert "unstable at h = 0.1 s" in unstable.message() and "spectral radius 1 + 0.0043 > 1" in unstable.message()
    close = StepCheck(0.012, "jacobi", "qlqg", 0.99, True, 0.0218, (0.0, 0.0))
    assert close.under_resolved and "within a factor 2 of the stability limit" in close.message()
    assert "spectral radius 0.99 < 1" in close.message()
    fine = StepCheck(0.005, "jacobi", "qlqg", 0.9, True, 0.0218, (0.0, 0.0))
    assert fine.ok and fine.message() == ""


def _sliding_loop_matrix(d, gain):
    """The continuous LQG/LTR loop with the plant sliding (friction slope 0), from the plant's
    matrices and the design's gains, written out here (Eq. 36-38 with N = 0 in the plant)."""
    from plant_fmu.model import servo_matrices

    p = {k: d["plant"][k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")}
    A0, B, C, c_f, e_f = servo_matrices(**p)
    G = np.array(d["lqg_ltr"]["control_gain"]).reshape(1, -1)
    H = np.array(d["filter_gain"]).reshape(-1, 1)
    M = A0 - B @ G - H @ C - gain * np.outer(e_f, c_f)
    return np.block([[A0, -B @ G], [H @ C, M]])


def test_a_loop_unstable_while_the_load_slides_is_unstable_at_every_step(build_dir):
    """Issue 27, item 2: a compensator whose continuous loop is unstable with the plant sliding
    (s_p = 0) was left out of the pairs, so the stage's diverging LQG/LTR read "stable". A user's own
    linear gain (here 300 N.m.s/rad on the paper's servo) makes the same regime, constructed."""
    from qlqg.cosim.stability import check_step, largest_stable_step, loop_from_design
    from cosim_support import design_dict

    d = design_dict(build_dir)
    d["lqg_ltr"]["linear_gain"] = 300.0
    alpha = float(max(np.linalg.eigvals(_sliding_loop_matrix(d, 300.0)).real))
    assert alpha > 1.0
    loop = loop_from_design(d, "lqg")
    assert (300.0, 0.0) in loop.pairs()
    assert largest_stable_step(loop, "jacobi")[0] == 0.0
    c = check_step(loop, 1e-3, "jacobi")
    msg = c.message()
    assert msg.startswith("the coupled loop is unstable at h = 0.001 s") and "a smaller step does not help" in msg
    assert f"its continuous loop is unstable while the load slides (largest real part {alpha:+.3g} 1/s)" in msg, msg
    assert c.continuous_unstable and not c.stable and not c.ok and c.spectral_radius > 1.0
    bad = loop.divergent()
    assert bad is not None and (bad.s_c, bad.s_p) == (300.0, 0.0) and bad.alpha == pytest.approx(alpha, rel=1e-9)


def test_the_linearizations_are_the_regimes_the_loop_meets(build_dir):
    """Sliding (s_p = 0) on every segment of the compensator's table, and the design's operating
    points with their describing gains; not the old cross pairs (s_p a slope of the compensator's
    table). The steep middle segment is locally unstable on the paper's servo and left out of the
    step check; the outer one (beyond the table, slope 0) decides boundedness and is stable."""
    from qlqg.cosim.stability import loop_from_design
    from cosim_support import design_dict

    d = design_dict(build_dir)
    loop = loop_from_design(d, "qlqg")
    lins = loop.linearizations()
    sliding = [lin for lin in lins if lin.regime == "sliding"]
    assert {lin.s_c for lin in sliding} == set(loop.slopes) and all(lin.s_p == 0.0 for lin in sliding)
    assert [lin.s_c for lin in sliding if lin.outer] == [0.0]
    ops = [(lin.R, lin.s_c, lin.s_p) for lin in lins if lin.regime == "operating point"]
    assert ops == [(op["R"], op["describing_gain"]["compensator"], op["describing_gain"]["plant"])
                   for op in d["qlqg_ltr"]["operating_points"]]
    assert loop.divergent() is None
    middle = max(loop.slopes)
    assert [(lin.s_c, lin.s_p) for lin in loop.locally_unstable()] == [(middle, 0.0)]
    assert (middle, 0.0) not in loop.pairs() and (0.0, 0.0) in loop.pairs()
    assert not any(s_p == middle for _, s_p in loop.pairs())
    assert all(lin.alpha < 0 for lin in lins if (lin.s_c, lin.s_p) in loop.pairs())


def test_a_radius_within_its_rounding_of_1_is_marginal_not_unstable():
    # review of issue 27: an undamped gear (B_m = 0; the TFL cancels its mode, the loop leaves it
    # undamped) gave "spectral radius 1 + 6.7e-16 > 1": rounding, called unstable
    from qlqg.cosim.stability import StepCheck, _side

    assert _side(1.0 + 6.7e-16, 1e-12).startswith("= 1 within its rounding")
    assert _side(1.0 + 5.6e-6, 1e-12) == "> 1" and _side(0.999, 1e-12) == "< 1"
    c = StepCheck(1e-3, "jacobi", "qlqg", 1.0 + 6.7e-16, True, 1.0, (0.0, 0.0), radius_rounding=1e-12)
    assert c.ok and c.message() == ""
    from plant_fmu.conditioning import abscissa_rounding
    A = np.array([[0.0, 1870.0], [-1870.0, -7.1e-14]])        # an undamped mode at 1870 rad/s
    alpha, omega, rnd = abscissa_rounding(A)
    assert abs(alpha) <= rnd and omega == pytest.approx(1870.0)

"""The design over the servo box (design.plant.SERVO_BOX): numerics scaled to the servo.

A seeded corpus of servos drawn log-uniformly over the box goes through
``qlqg design``; every design is checked by what it claims (Eq. (35) and the
CARE hold at each operating point, the final loop is stable), and every
operating point it drops carries its reason. Tolerances come from the solvers'
own bound (:func:`design.solvers.backward_error_bound`) and the problems'
condition estimates.
"""
import json
import math
import warnings

import numpy as np
import pytest

import design
from qlqg.cli import main
from design.plant import SERVO_BOX, pbh_defects
from design.solvers import backward_error_bound, condition_estimate, lyap_residual
from design.statistics import compensated_plant_matrix, driving_intensity

#: Corpus size and seed (issue: at least 40 servos over the box).
N_SERVOS = 40
SEED = 20261218


def draw_servos(n=N_SERVOS, seed=SEED):
    """``n`` servos, each parameter log-uniform over its box range; a zero lower bound
    (B_m, T_c) is drawn over five decades below the upper one, and every eighth servo
    takes the zero itself (the undamped motor, the linear plant)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        p = {}
        for k, (lo, hi) in SERVO_BOX.items():
            lo_ = lo if lo > 0 else hi * 1e-5
            p[k] = float(np.exp(rng.uniform(math.log(lo_), math.log(hi))))
            if lo == 0 and i % 8 == (0 if k == "B_m" else 4):
                p[k] = 0.0
        out.append(p)
    return out


def _lyap_backward_error(d):
    """The largest backward error of Eq. (35) over the design's operating points, in the scaled
    states where the solver checked it (the same measure, so the same bound); and each point's
    control gain stabilizes its linearized plant (the CARE's stabilizing solution)."""
    from design.scaling import state_scaling

    p = d.plant
    worst = 0.0
    for op in d.operating_points:
        N_x = p.N(op.gains_plant)
        N_t = compensated_plant_matrix(N_x, p.N(op.gains_compensator), p.B, p.C, op.G, op.H)
        Q = driving_intensity(op.H, op.R, d.options.W, d.options.V)
        s = state_scaling(N_t)
        X_s = op.statistics.X_t / s[:, None] / s[None, :]
        worst = max(worst, lyap_residual(N_t / s[:, None] * s[None, :], X_s, Q / s[:, None] / s[None, :]))
        assert np.all(np.linalg.eigvals(N_x - p.B @ op.G).real < 0), f"R = {op.R}: A - B G is not stable"
    return worst


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """Each servo of the corpus through ``qlqg design --plant`` (in-process): (params, exit code, design)."""
    root = tmp_path_factory.mktemp("box")
    out = []
    for i, params in enumerate(draw_servos()):
        plant = root / f"servo{i}.json"
        plant.write_text(json.dumps({"plant": params}), encoding="utf-8")
        path = root / f"design{i}.json"
        code = main(["design", "--plant", str(plant), "--out", str(path), "--quiet"])
        out.append((params, code, design.read_design(path) if code == 0 else None))
    return out


def test_every_servo_of_the_box_designs(corpus):
    failed = [(p, c) for p, c, _ in corpus if c != 0]
    assert not failed, f"{len(failed)} of {len(corpus)} servos failed: {failed[:3]}"


def test_each_design_of_the_corpus_holds_its_equations(corpus):
    for params, _, d in corpus:
        assert d.operating_points, params
        bound = backward_error_bound(2 * d.plant.n)
        worst = _lyap_backward_error(d)
        assert worst <= bound, (params, worst)
        kept = {op.R for op in d.operating_points}
        for x in d.dropped:      # dropped ones are the rest of R, each with its reason
            assert x["R"] not in kept and x["R"] in d.options.R
            assert "fixed point" in x["reason"], x
        assert kept | {x["R"] for x in d.dropped} == set(d.options.R)
        N_lin = d.plant.N(d.lqg_ltr.linear_gain)
        assert np.all(np.linalg.eigvals(N_lin - d.plant.B @ d.lqg_ltr.G).real < 0), params


def test_every_baseline_of_the_corpus_is_stable_on_the_real_plant(corpus):
    """Issue 27: the LQG/LTR baseline's loop with the plant sliding (friction slope 0) and at
    every operating point, rebuilt here from the matrices: stable for every servo of the box
    (section 4.1's linear_gain = 1 was unstable while sliding on four of them). Eigenvalues of
    the balanced matrix (SciPy's ``matrix_balance``) are exact to 64 n^2 u of its norm: a largest
    real part within that is a marginal mode, above it a growth."""
    import scipy.linalg as sla

    for params, _, d in corpus:
        p, lq = d.plant, d.lqg_ltr
        el = p.elements[0]
        A_c = p.N(lq.linear_gain) - p.B @ lq.G - d.H @ p.C
        for g in [0.0] + [float(op.gains_plant[0]) for op in d.operating_points]:
            A = np.block([[p.A0 - g * np.outer(el.output_col, el.input_row), -p.B @ lq.G], [d.H @ p.C, A_c]])
            A_b, _ = sla.matrix_balance(A, permute=False)
            tol = backward_error_bound(2 * p.n) * np.linalg.norm(A_b)
            assert max(np.linalg.eigvals(A_b).real) <= tol, (params, g)
        assert d.stability["lqg"]["ok"] and d.stability["qlqg"]["ok"], params
        assert (lq.linear_gain_source == "scaled") == (lq.note is not None)


def test_the_corpus_covers_the_box(corpus):
    """The draw is what it says: each parameter spans most of its decades, zeros included."""
    for k, (lo, hi) in SERVO_BOX.items():
        v = np.array([p[k] for p, _, _ in corpus])
        pos = v[v > 0]
        lo_ = lo if lo > 0 else hi * 1e-5
        assert math.log(pos.max() / pos.min()) >= 0.7 * math.log(hi / lo_), k
        if lo == 0:
            assert np.any(v == 0), k


@pytest.mark.parametrize("K_G", [1e6, 1e7])
def test_a_stiff_gearbox_is_stabilizable(K_G):
    """PBH on the scaled system: the free integrator of a stiff servo is controllable from u."""
    p = design.servo_plant(K_G=K_G)     # raised "not stabilizable" before the scaling
    assert pbh_defects(p.N(1.0), p.B, p.C) == []


def test_a_stiff_servo_augmented_with_an_integrator_is_stabilizable():
    """The double integrator at s = 0 of an integral design's plant is one Jordan cluster of two;
    the widest split counted a real pole at -24 into it (||N_s|| = 1.5e5 with the gear at
    1.4e5 rad/s) and called the plant "not stabilizable" (issue 27: the comparison's
    integral counterpart of box servos failed `qlqg run`)."""
    from design.integral import integral_plant

    p = design.servo_plant(J_m=1.07e-06, B_m=9.88e-07, N_G=16.6, K_G=5.71e6, J_L=0.0411, T_c=0.000811)
    a = integral_plant(p)                              # raised "not stabilizable" before
    assert pbh_defects(a.N(1.0), a.B, a.C) == []
    d = design.design(p, specs=False, integral=True)
    assert d.stability["lqg"]["ok"] and d.stability["qlqg"]["ok"]


def test_a_near_stuck_cluster_of_an_integral_plant_is_judged_by_its_own_couplings():
    """An integral design's plant with a small describing gain has eigenvalues {0, 0, -N/J_L ~ -1e-5}:
    a cluster whose split under rounding is set by the chain's couplings (4 and 8 in the scaled
    states), not ||N|| = 1.5e5 (the gear). The cruder bound dropped six of seven operating points
    as "not admissible ... as good as stuck" at describing gains of 5e-7 (issue 27's corpus)."""
    p = design.servo_plant(J_m=1.07e-06, B_m=9.88e-07, N_G=16.6, K_G=5.71e6, J_L=0.0411, T_c=0.000811)
    d = design.design(p, specs=False, integral=True)
    assert len(d.operating_points) == len(d.options.R) and not d.dropped
    assert d.nonlinearity is not None


def test_a_hidden_uncontrollable_mode_of_a_stiff_servo_is_still_found():
    """The scaled test still fails where it must: a fifth, uncoupled integrator beside a stiff
    servo is neither controllable nor observable."""
    s = design.servo_plant(K_G=1e7, J_m=1e-6)
    A0 = np.zeros((5, 5))
    A0[:4, :4] = s.A0
    B = np.vstack([s.B, [[0.0]]])
    C = np.hstack([s.C, [[0.0]]])
    el = s.elements[0]
    found = pbh_defects(A0 - np.outer(np.r_[el.output_col, 0], np.r_[el.input_row, 0]), B, C)
    assert {label for _, label in found} == {"stabilizable", "detectable"}
    assert all(abs(lam) < 1e-6 for lam, _ in found)
    with pytest.raises(design.DesignError, match="not stabilizable.*s = 0.*does not reach it"):
        design.Plant(A0, B, C, [{"kind": "coulomb", "params": {"T_c": 0.1},
                                 "input_row": np.r_[el.input_row, 0], "output_col": np.r_[el.output_col, 0]}])


def test_the_design_does_not_depend_on_the_units_of_the_states():
    """x = T x': the design of the rescaled plant is the same design (G' = G T, H' = T^-1 H).

    Bounds: the direct solves (FARE, LQG/LTR CARE) are exact to their condition estimate times
    the solvers' backward-error bound; each describing gain is a fixed point found to the
    iteration's residual, so two of them differ by at most ||(I - J)^-1|| times the sum of the
    residuals (J the secant Jacobian of the map at the fixed point), plus the solves' error.
    """
    p = design.servo_plant()
    T = np.diag([1e3, 3.0, 1e-3, 7.0])
    Ti = np.linalg.inv(T)
    el = p.elements[0]
    q = design.Plant(Ti @ p.A0 @ T, Ti @ p.B, p.C @ T,
                     [{"kind": "coulomb", "params": dict(el.params), "input_row": el.input_row @ T,
                       "output_col": Ti @ el.output_col}])
    d1, d2 = design.design(p, specs=False), design.design(q, specs=False)
    N1 = p.N(1.0)
    solve = condition_estimate(N1 - p.B @ d1.lqg_ltr.G) * backward_error_bound(p.n)
    np.testing.assert_allclose(d2.lqg_ltr.G, d1.lqg_ltr.G @ T, rtol=solve, atol=0)
    np.testing.assert_allclose(d2.H[0], (Ti @ d1.H)[0], rtol=solve, atol=0)
    for a, b in zip(d1.operating_points, d2.operating_points):
        amp = np.linalg.norm(np.linalg.inv(np.eye(len(a.jacobian)) - a.jacobian), 2)
        bound = amp * (a.residual + b.residual) + solve
        assert abs(math.log(b.gains_plant[0] / a.gains_plant[0])) <= bound, a.R


def test_an_R_without_a_fixed_point_is_dropped_and_said(tmp_path, capsys):
    """T_c = 2 N.m: at R = 1e-7 the command is too weak to keep the load moving; the design keeps
    the other operating points and says which R it dropped and why (design.json, console)."""
    plant = tmp_path / "tc2.toml"
    plant.write_text("[plant]\nT_c = 2\n", encoding="utf-8")
    out = tmp_path / "d.json"
    assert main(["design", "--plant", str(plant), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text(encoding="utf-8"))
    dropped = data["qlqg_ltr"]["dropped_operating_points"]
    assert [x["R"] for x in dropped] == [1e-7]
    assert "no fixed point" in dropped[0]["reason"] and "sticks" in dropped[0]["reason"]
    assert "dropped R = 1e-07" in printed and "no fixed point" in printed
    d = design.read_design(out)
    assert d.dropped == tuple(dropped) and [op.R for op in d.operating_points] == [10.0 ** -k for k in range(1, 7)]
    # the report says it too
    from qlqg.report.markdown import dropped_lines
    text = "\n".join(dropped_lines(d))
    assert "| 1e-07 | no fixed point" in text and "keeps R = 0.1, 0.01, 0.001, 0.0001, 1e-05, 1e-06" in text
    # the iteration itself names the cause
    with pytest.raises(design.NoFixedPointError, match="no fixed point"):
        design.solve_operating_point(d.plant, 1e-7, d.H, 0.01, sigma0=[1e-4, 1e-4])


def test_a_servo_outside_the_box_warns_and_is_designed(tmp_path, capsys):
    with pytest.warns(design.DesignWarning, match=r"J_L = 50 kg.m2 is outside the servo box 0.001 \.\.\. 10"):
        design.servo_plant(J_L=50.0)
    plant = tmp_path / "big.toml"
    plant.write_text("[plant]\nJ_L = 50\n", encoding="utf-8")
    assert main(["design", "--plant", str(plant), "--out", str(tmp_path / "d.json")]) == 0
    err = capsys.readouterr().err
    assert "qlqg design: warning: J_L = 50 kg.m2 is outside the servo box" in err
    with warnings.catch_warnings():
        warnings.simplefilter("error", design.DesignWarning)
        design.servo_plant(J_L=10.0, T_c=0.0, B_m=0.0)      # the box's edges are inside


@pytest.mark.parametrize("k", [1e-3, 3e5])
def test_a_crossover_outside_the_grid_is_found(k):
    """A nearly stuck load moves a loop's crossover by decades: it is searched beyond the grid."""
    from design.analysis import crossover_frequency, target_loop

    assert crossover_frequency(target_loop([[0.0]], [[1.0]], [k])) == pytest.approx(k, rel=1e-12)


def test_a_zero_variance_rounded_below_zero_is_zero_but_a_negative_one_is_not():
    """lyap(covariance=True): a variance below zero by no more than the solve's forward-error
    bound is a zero variance (a stuck load's position); a clearly negative one stays an error."""
    from design.solvers import lyap

    X = lyap(np.diag([-1.0, -2.0]), np.diag([1.0, -1.0]), covariance=True)     # Q not PSD: X_22 < 0
    assert X[1, 1] == pytest.approx(-0.25, rel=1e-12)
    # A servo of the corpus (K_G = 8.9e6, J_L = 6.7, T_c = 8.9) whose quasi-linear prediction at
    # R = 1e-4 has a load-angle variance of -1.3e-11 beside 25.1: rounding, not a negative variance.
    p = design.servo_plant(J_m=1.3707761813977308e-05, B_m=6.671725567840982e-07, N_G=15.332271943037227,
                           K_G=8909125.664966684, J_L=6.717763852279394, T_c=8.906266194019295)
    d = design.design(p, specs=False)
    from qlqg.studies.validation import predictions

    preds = predictions(d, d.span_R(), ("qlqg", "lqg"), step_size=1e-3)
    assert len(preds) == 2 * len(d.span_R())
    assert all(row["sigma_x2"] > 0 and math.isfinite(row["sigma_x2"]) for row in preds.values())

"""Exact QLQR (design.psi): Eq. (16) with Psi from Eq. (17), coupled to Eq. (35)."""
import numpy as np
import pytest

import design
from design import DesignError, DesignOptions, Element, Plant
from design.psi import modified_care_residual, psi, psi_study, solve_exact
from design.solvers import lyap_residual
from design.statistics import compensated_plant_matrix, driving_intensity
from design.tfl import design_tfl
from plant_fmu.model import servo_matrices, SERVO_DEFAULTS


def _point(plant, R, rho):
    o = DesignOptions(rho=rho, R=(R,), specs=False)
    tfl, lqg = design.lqg_ltr_design(plant, o)
    return tfl, design.operating_points(plant, o, tfl, lqg)[0]


def _psi_by_definition(plant, S, X, h=1e-6):
    """Eq. (17) literally: Psi_ij = 2 tr(S dN/dX_ij X), dN/dX_ij by central differences
    of N(N_k(sqrt(c_k^T X c_k))) in the single entry X_ij (X_ji left alone)."""
    rows = plant.input_rows()

    def N_of(Xm):
        return plant.N(plant.describing_gains(np.sqrt(np.einsum("ki,ij,kj->k", rows, Xm, rows))))

    n = plant.n
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            d = h * np.sqrt(X[i, i] * X[j, j])
            Xp, Xm = X.copy(), X.copy()
            Xp[i, j] += d
            Xm[i, j] -= d
            dN = (N_of(Xp) - N_of(Xm)) / (2 * d)
            out[i, j] = 2 * np.trace(S @ dN @ X)
    return out


def test_exact_solution_satisfies_eq16_with_psi_and_eq35():
    p = design.servo_plant()
    tfl, op = _point(p, 1e-4, 0.01)
    ex = solve_exact(p, op, tfl.H, 0.01)
    X_t = ex.statistics.X_t
    X = X_t[:4, :4]
    # Psi of the solver is Eq. (17) (checked against the definition, by differences).
    P_def = _psi_by_definition(p, ex.S, X)
    np.testing.assert_allclose(ex.Psi, P_def, rtol=1e-6, atol=1e-6 * np.abs(P_def).max())
    assert np.abs(P_def).max() > 0
    # Eq. (16) with that Psi, recomputed here from S and X alone.
    sig_x2 = np.sqrt(X[1, 1])
    N = p.N(p.describing_gains([sig_x2]))
    SN, SB = ex.S @ N, ex.S @ p.B
    res = p.C.T @ p.C + SN + SN.T - SB @ SB.T / 0.01 + P_def
    scale = 1 + 2 * np.linalg.norm(SN) + np.linalg.norm(SB @ SB.T / 0.01)
    assert np.linalg.norm(res) / scale <= 1e-9
    assert modified_care_residual(p, ex.S, X, 0.01) <= 1e-10
    np.testing.assert_allclose(ex.G, p.B.T @ ex.S / 0.01, rtol=1e-14)       # Eq. (15)
    # Eq. (35) with the describing gains of this X_t (the DF fixed point is part of the system).
    gz = p.describing_gains([np.sqrt(X_t[5, 5])])
    N_t = compensated_plant_matrix(N, p.N(gz), p.B, p.C, ex.G, tfl.H)
    assert lyap_residual(N_t, X_t, driving_intensity(tfl.H, 1e-4)) <= 1e-10
    # The paper's Psi = 0 point does not solve Eq. (16) with Psi: the test can fail.
    assert modified_care_residual(p, op.S, op.statistics.X_t[:4, :4], 0.01) > 1e-7


def _servo_matrices():
    return servo_matrices(*(SERVO_DEFAULTS[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")))


@pytest.mark.parametrize("element", [
    {"kind": "coulomb", "params": {"T_c": 0.0}},     # T_c = 0: the linear plant
    {"kind": "linear", "params": {"k": 1.0}},        # the LQG/LTR design plant
])
def test_psi_is_exactly_zero_when_N_does_not_depend_on_X(element):
    A0, B, C, c_f, e_f = _servo_matrices()
    p = Plant(A0, B, C, (dict(element, input_row=c_f, output_col=e_f),))
    tfl, op = _point(p, 1e-4, 0.01)
    X = op.statistics.X_t[:4, :4]
    assert np.array_equal(psi(p, op.S, X), np.zeros((4, 4)))
    ex = solve_exact(p, op, tfl.H, 0.01)
    assert np.array_equal(ex.Psi, np.zeros((4, 4)))
    assert ex.psi_ratio == 0.0
    np.testing.assert_allclose(ex.G, op.G, rtol=1e-10)


def _small_plant():
    """A mass with Coulomb friction: x1' = x2, m x2' = u - T_c sgn(x2), y = x1."""
    m = 0.5
    return Plant([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / m]], [[1.0, 0.0]],
                 ({"kind": "coulomb", "params": {"T_c": 0.2}, "input_row": [0, 1],
                   "output_col": [0, 1.0 / m]},))


def test_the_change_vanishes_as_rho_decreases_on_a_small_case():
    p = _small_plant()
    rows = psi_study(p, rhos=(1e-1, 1e-2, 1e-3, 1e-4), R=(1e-2,),
                     options=DesignOptions(mu=0.01))
    dG = [r["dG_rel"] for r in rows]
    ratio = [r["psi_ratio"] for r in rows]
    ds = [abs(r["dsigma_rel"]) for r in rows]
    assert all(a > b for a, b in zip(dG, dG[1:])), dG
    assert all(a > b for a, b in zip(ratio, ratio[1:])), ratio
    assert all(a > b for a, b in zip(ds, ds[1:])), ds
    assert dG[-1] < dG[0] / 10
    assert all(r["residual_care"] <= 1e-10 and r["residual_lyap"] <= 1e-10 for r in rows)


def test_design_option_psi_selects_the_exact_solver(tmp_path):
    kw = dict(R=(1e-2, 1e-4), specs=False, iridf={"n_points": 24})
    d0 = design.design(**kw)
    d1 = design.design(psi=True, **kw)
    assert d1.options.psi is True
    p = d1.plant
    for op0, op1 in zip(d0.operating_points, d1.operating_points):
        assert not np.allclose(op0.G, op1.G, rtol=1e-4)
        assert modified_care_residual(p, op1.S, op1.statistics.X_t[:4, :4], 0.01) <= 1e-10
    path = design.write_design(d1, tmp_path / "design.json")
    assert design.read_design(path).options.psi is True
    f = tmp_path / "plant.toml"
    f.write_text("[plant]\nT_c = 0.1\n[design]\npsi = true\n")
    assert design.load_plant_file(f)[1].psi is True
    f.write_text("[design]\npsi = \"yes\"\n")
    with pytest.raises(DesignError, match="psi"):
        design.load_plant_file(f)


def test_psi_study_on_the_servo_table():
    rows = psi_study(rhos=(1e-2, 1e-3), R=(1e-1, 1e-4))
    assert [(r["rho"], r["R"]) for r in rows] == [(1e-2, 1e-1), (1e-2, 1e-4), (1e-3, 1e-1), (1e-3, 1e-4)]
    by = {(r["rho"], r["R"]): r for r in rows}
    for R in (1e-1, 1e-4):
        assert by[(1e-3, R)]["dG_rel"] < by[(1e-2, R)]["dG_rel"]
        assert by[(1e-3, R)]["psi_ratio"] < by[(1e-2, R)]["psi_ratio"]


def test_newton_agrees_with_an_independent_damped_fixed_point():
    """Another algorithm on the same equations: Psi lagged into the CARE's weight, Eq. (35)
    re-solved, both halved toward the new iterate (Picard), from the Psi = 0 point."""
    from design.solvers import care, lyap

    p = design.servo_plant()
    rho, R = 0.01, 1e-5
    tfl, op = _point(p, R, rho)
    ex = solve_exact(p, op, tfl.H, rho)
    X_t, S = op.statistics.X_t.copy(), op.S.copy()
    Q, Qt = p.C.T @ p.C, driving_intensity(tfl.H, R)
    for _ in range(300):
        X = X_t[:4, :4]
        N = p.N(p.describing_gains([np.sqrt(X[1, 1])]))
        S = 0.5 * S + 0.5 * care(N, p.B, Q + psi(p, S, X), rho, S0=S)
        G = p.B.T @ S / rho
        N_t = compensated_plant_matrix(N, p.N(p.describing_gains([np.sqrt(X_t[5, 5])])), p.B, p.C, G, tfl.H)
        X_t = 0.5 * X_t + 0.5 * lyap(N_t, Qt)
    np.testing.assert_allclose(G, ex.G, rtol=1e-9)
    np.testing.assert_allclose(X_t, ex.statistics.X_t, rtol=1e-8, atol=1e-12 * np.abs(X_t).max())
    assert not np.allclose(op.G, ex.G, rtol=1e-3)          # and it is not the Psi = 0 point


def test_exact_qlqr_with_the_filter_redone_per_iterate():
    """filter = "per_iteration": H(N(N_x)) inside the coupled system; Eq. (16) and (35) still hold."""
    d = design.design(psi=True, filter="per_iteration", R=(1e-3,), specs=False)
    op = d.operating_points[0]
    p = d.plant
    X_t = op.statistics.X_t
    assert modified_care_residual(p, op.S, X_t[:4, :4], 0.01) <= 1e-10
    N = p.N(op.gains_plant)
    H = design_tfl(N, p.C, mu=d.tfl.mu).H                   # step 7 on the plant's N at the solution
    np.testing.assert_allclose(op.H, H, rtol=1e-9, atol=1e-12)
    N_t = compensated_plant_matrix(N, p.N(op.gains_compensator), p.B, p.C, op.G, H)
    assert lyap_residual(N_t, X_t, driving_intensity(H, 1e-3)) <= 1e-9


#: The issue's precision stage (issue 27): a light load (J_L = 2e-3) on a soft gear (K_G = 1500).
STAGE = dict(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02)


def test_exact_qlqr_holds_at_every_operating_point_of_the_precision_stage():
    """`[design] psi = true` on the stage: Newton on (S, X_t) did not converge at R <= 1e-5 (and a
    longer run of it ended at an X_t that is not a covariance); every point now meets Eq. (16) with
    Psi and Eq. (35), recomputed here from S and X_t, with X_t positive semi-definite."""
    d = design.design(design.servo_plant(**STAGE), psi=True, specs=False)
    p = d.plant
    assert [op.R for op in d.operating_points] == list(design.DEFAULT_R)
    for op in d.operating_points:
        X_t = op.statistics.X_t
        assert modified_care_residual(p, op.S, X_t[:4, :4], d.options.rho) <= 1e-10
        gz = p.describing_gains([np.sqrt(X_t[5, 5])])
        N_t = compensated_plant_matrix(p.N(op.gains_plant), p.N(gz), p.B, p.C, op.G, d.H)
        assert lyap_residual(N_t, X_t, driving_intensity(d.H, op.R)) <= 1e-10
        w = np.linalg.eigvalsh(X_t / np.sqrt(np.outer(np.diag(X_t), np.diag(X_t))))   # the correlations
        assert w.min() >= -1e-10, (op.R, w.min())


def test_the_continuation_in_psi_reaches_the_one_step_solution():
    """From a quarter of Psi on (step0 = 0.25), the continuation goes 0.25 -> 0.75 -> 1 and ends
    where the one step ends, to the forward error both solutions allow (backward error <= 1e-10
    times the condition estimate of their Lyapunov operator)."""
    from design.solvers import condition_estimate

    p = design.servo_plant()
    tfl, op = _point(p, 1e-7, 0.01)                  # the paper's largest change of G (24 %)
    one = solve_exact(p, op, tfl.H, 0.01)
    cont = solve_exact(p, op, tfl.H, 0.01, step0=0.25)
    assert [r["lambda"] for r in one.record] == [1.0]
    assert [r["lambda"] for r in cont.record] == [0.25, 0.75, 1.0]
    N_t = compensated_plant_matrix(p.N(one.gains_plant), p.N(one.gains_compensator), p.B, p.C, one.G, tfl.H)
    bound = 1e-10 * condition_estimate(N_t / np.sqrt(np.diag(one.statistics.X_t))[:, None]
                                       * np.sqrt(np.diag(one.statistics.X_t))[None, :])
    np.testing.assert_allclose(cont.G, one.G, rtol=bound)
    assert not np.allclose(one.G, op.G, rtol=1e-2)          # and it is not the Psi = 0 point


def test_a_failed_exact_solve_names_R_rho_and_what_to_change():
    p = design.servo_plant()
    tfl, op = _point(p, 1e-7, 0.01)
    with pytest.raises(design.ConvergenceError) as e:
        solve_exact(p, op, tfl.H, 0.01, max_iter=1)
    text = str(e.value)
    for part in ("R=1e-07, rho=0.01", "spend max_iter = 1: raise it", "leave R = 1e-07 out of [design] R",
                 "lower rho below 0.01", "`[design] psi = false`"):
        assert part in text, text


def test_a_point_whose_exact_solve_fails_is_a_row_with_its_reason(monkeypatch):
    """psi_study keeps the other rows; qlqg.studies.validation.psi_table moves the failed one to
    failed_points, with the solver's message."""
    import design.psi as psi_mod
    from qlqg.studies.validation import psi_table

    real = psi_mod.solve_exact

    def failing_at_1e_3(plant, base, *a, **kw):
        if base.R == 1e-3:
            raise design.ConvergenceError("exact QLQR at R=0.001: leave R = 0.001 out of [design] R")
        return real(plant, base, *a, **kw)

    monkeypatch.setattr(psi_mod, "solve_exact", failing_at_1e_3)
    d = design.design(R=(1e-1, 1e-3), specs=False, iridf={"n_points": 24})
    rows, meta = psi_table(d, rhos=(0.01,))
    assert [(r["rho"], r["R"]) for r in rows] == [(0.01, 0.1)]
    [f] = meta["failed_points"]
    assert (f["rho"], f["R"]) == (0.01, 1e-3) and "leave R = 0.001 out of [design] R" in f["error"]

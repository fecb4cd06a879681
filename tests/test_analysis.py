"""Frequency-domain analysis: TFL (Fig. 5), recovered loop (Fig. 6), operating-point loops, specs."""
import math

import numpy as np
import pytest
import scipy.linalg as sl

from design import analysis as an
from design.errors import DesignError
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices

MU, RHO = 0.008, 0.01


def _servo():
    p = {k: v for k, v in SERVO_DEFAULTS.items() if k != "T_c"}
    A0, B, C, c_f, e_f = servo_matrices(**p)
    return A0, B, C, c_f, e_f


def _N(N_c):
    """N(sigma) = A0 - N_c e_f c_f; N_c = 1 is the linear design plant A of Eq. (40)."""
    A0, _, _, c_f, e_f = _servo()
    return A0 - N_c * np.outer(e_f, c_f)


def _gains(mu=MU, rho=RHO):
    """H from the FARE Eq. (9)-(10) with L = e1, G from the CARE Eq. (15), by scipy."""
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    L = np.array([[1.0], [0.0], [0.0], [0.0]])
    P = sl.solve_continuous_are(A.T, C.T, L @ L.T, np.array([[mu]]))
    S = sl.solve_continuous_are(A, B, C.T @ C, np.array([[rho]]))
    return P @ C.T / mu, B.T @ S / rho


def _freq(Am, Bm, Cm, w):
    """Independent evaluation of C (jwI - A)^{-1} B with numpy (SISO)."""
    n = Am.shape[0]
    return np.array([(Cm @ np.linalg.solve(1j * wi * np.eye(n) - Am, Bm))[0, 0] for wi in w])


def test_gains_are_the_papers():
    H, G = _gains()
    # to the digits the paper prints: H = [11.18, 0, 0, 0], G = [10, 0.034, 8.15, 0.0013]
    assert [round(H[0, 0], 2), *np.round(H[1:, 0], 6)] == [11.18, 0, 0, 0]
    g = G.ravel()
    assert (round(g[0]), round(g[1], 3), round(g[2], 2), round(g[3], 4)) == (10, 0.034, 8.15, 0.0013)


def test_target_loop_is_11_18_over_s_and_crosses_at_11_rad_s():
    A = _N(1.0)
    _, _, C, _, _ = _servo()
    H, _ = _gains()
    Gf = an.target_loop(A, C, H)
    w = np.logspace(-2, 4, 61)
    np.testing.assert_allclose(an.singular_values(Gf, w)[0], 1.0 / (math.sqrt(MU) * w), rtol=1e-6)
    wc = an.crossover_frequency(Gf)
    assert round(wc) == 11                              # the paper: "about 11 rad/sec"
    assert wc == pytest.approx(1.0 / math.sqrt(MU), rel=1e-6)   # 11.1803


def test_compensator_and_loop_match_eq_23_evaluated_directly():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, G = _gains()
    w = np.logspace(-1, 3, 9)
    K = an.compensator(A, B, C, G, H)
    K_ref = _freq(A - B @ G - H @ C, H, G, w)
    np.testing.assert_allclose(an.singular_values(K, w)[0], np.abs(K_ref), rtol=1e-9)
    Np = _N(0.05)
    T = an.loop(Np, B, C, G, H, N_comp=A)
    T_ref = _freq(Np, B, C, w) * K_ref
    np.testing.assert_allclose(an.singular_values(T, w)[0], np.abs(T_ref), rtol=1e-9)
    # S + T_cl = 1 and |S| = 1/|1+T|
    S, Tcl = an.sensitivity(T), an.complementary_sensitivity(T)
    np.testing.assert_allclose(an.singular_values(S, w)[0], 1 / np.abs(1 + T_ref), rtol=1e-9)
    np.testing.assert_allclose(an.singular_values(Tcl, w)[0], np.abs(T_ref / (1 + T_ref)), rtol=1e-9)


def test_recovered_loop_close_to_target_up_to_a_decade_beyond_crossover():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, G = _gains()
    Gf = an.target_loop(A, C, H)
    T = an.loop(A, B, C, G, H)
    w = np.logspace(-2, 4, 601)
    diff = an.singular_values_db(T, w)[0] - an.singular_values_db(Gf, w)[0]
    assert np.max(np.abs(diff[w <= 30.0])) < 2.0          # recovered within 2 dB
    assert np.max(np.abs(diff[w <= 100.0])) < 7.0
    assert np.all(diff[w >= 1000.0] < -40.0)              # extra roll-off beyond
    assert 8.0 < an.crossover_frequency(T) < 11.2


def test_recovery_improves_as_rho_goes_to_zero_eq_25():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, _ = _gains()
    Gf = an.target_loop(A, C, H)
    w = np.logspace(-2, 2, 41)
    errs = []
    for rho in (1e-2, 1e-4, 1e-6):
        _, G = _gains(rho=rho)
        T = an.loop(A, B, C, G, H)
        errs.append(np.max(np.abs(an.singular_values_db(T, w)[0] - an.singular_values_db(Gf, w)[0])))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.5


def test_specs_of_the_target_loop_and_the_lqg_ltr_loop():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, G = _gains()
    sg = an.check_specs(an.target_loop(A, C, H))
    # 11.18/s: |S(j1)| = 1/sqrt(1 + 125) -> -21.00 dB; |T_cl(j100)| = 11.18/sqrt(1e4 + 125) -> -19.08 dB
    # (the printed digits are rounded: each tolerance is half a unit in its last digit)
    assert sg["crossover"].passed and sg["crossover"].value == pytest.approx(11.1803, abs=0.5e-4)
    assert sg["sensitivity"].value == pytest.approx(-21.004, abs=0.5e-3) and sg["sensitivity"].passed
    assert sg["complementary_sensitivity"].value == pytest.approx(-19.085, abs=0.5e-3)
    assert not sg["complementary_sensitivity"].passed                  # the target has no roll-off
    assert sg["complementary_sensitivity"].margin == pytest.approx(-0.915, abs=0.5e-3)

    s = an.check_specs(an.loop(A, B, C, G, H))
    assert s["closed_loop_stability"].passed
    assert s["complementary_sensitivity"].passed        # LTR roll-off beyond a decade
    d = an.specs_to_dict(s)
    for name in ("crossover", "sensitivity", "complementary_sensitivity", "closed_loop_stability"):
        assert set(d[name]) >= {"value", "bound", "pass", "margin"}
        assert d[name]["pass"] == (d[name]["margin"] >= 0)
    assert d["crossover"]["bound"] == [8.0, 12.5]


def test_operating_point_loops_lqg_ltr_compensator_fig_7():
    # Large input (small friction gain N_c) meets the specs; small input (large N_c) does not.
    _, B, C, _, _ = _servo()
    A = _N(1.0)
    H, G = _gains()
    large = an.check_specs(an.loop(_N(0.01), B, C, G, H, N_comp=A))
    small = an.check_specs(an.loop(_N(5.0), B, C, G, H, N_comp=A))
    assert all(r.passed for r in large.values())
    assert not small["crossover"].passed and not small["sensitivity"].passed
    assert small["crossover"].value < 8.0


def test_bad_designs_are_detected():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    # mu large: slow target loop (crossover 1 rad/s), spec 2 and 3 fail
    H, G = _gains(mu=1.0)
    s = an.check_specs(an.loop(A, B, C, G, H))
    assert not s["crossover"].passed and s["crossover"].margin < 0
    assert not s["sensitivity"].passed and s["sensitivity"].margin < 0
    # mu tiny: crossover ~ 316 rad/s, spec 4 fails
    H, G = _gains(mu=1e-5, rho=1e-8)
    s = an.check_specs(an.loop(A, B, C, G, H))
    assert not s["crossover"].passed
    assert not s["complementary_sensitivity"].passed


def test_unstable_closed_loop_detected():
    # positive feedback through a negated compensator gain
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, G = _gains()
    s = an.check_specs(an.loop(A, B, C, -G, H))
    assert not s["closed_loop_stability"].passed and s["closed_loop_stability"].value > 0


def test_argument_errors_named():
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    H, G = _gains()
    with pytest.raises(DesignError, match="N must be a square"):
        an.target_loop(np.ones((2, 3)), C, H)
    with pytest.raises(DesignError, match="H must have shape"):
        an.target_loop(A, C, np.ones(3))
    with pytest.raises(DesignError, match="G must have shape"):
        an.compensator(A, B, C, np.ones(3), H)
    with pytest.raises(DesignError, match="N must be finite"):
        an.plant(np.full((4, 4), np.nan), B, C)
    with pytest.raises(DesignError, match="omega"):
        an.singular_values(an.target_loop(A, C, H), [1.0, -1.0])
    with pytest.raises(DesignError, match="sys must be"):
        an.singular_values("not a system")
    with pytest.raises(DesignError, match="crossover_factor"):
        an.check_specs(an.target_loop(A, C, H), crossover_factor=0.9)
    with pytest.raises(DesignError, match="does not cross 0 dB"):      # 0.5 / (s + 1) stays below 1
        an.crossover_frequency(an.target_loop([[-1.0]], [[1.0]], [0.5]))
    # 1e-6 of the loop crosses five decades lower, below the grid: searched beyond it
    w_c = an.crossover_frequency(an.target_loop(A, C, H))
    assert an.crossover_frequency(an.target_loop(A, C, 1e-6 * H)) < 1e-2 < w_c


class _Plant:
    """The servo as the small interface operating_point_specs uses: N(gains), B, C."""

    def __init__(self):
        self.A0, self.B, self.C, self.c_f, self.e_f = _servo()

    def N(self, gains):
        return self.A0 - float(np.ravel(gains)[0]) * np.outer(self.e_f, self.c_f)


class _Point:
    def __init__(self, R, gp, gc):
        self.R, self.gains_plant, self.gains_compensator = R, np.array([gp]), np.array([gc])


def test_operating_point_specs_worst_case_and_per_point():
    plant = _Plant()
    H, G = _gains()
    points = [_Point(1e-1, 0.01, 0.02), _Point(1e-7, 5.0, 4.0)]
    # LQG/LTR compensator (linear gain 1) at both points, Fig. 7
    out = an.operating_point_specs(plant, H, G, points, compensator_gains=1.0)
    single = an.check_specs(an.loop(_N(5.0), plant.B, plant.C, G, H, N_comp=_N(1.0)))
    sens = out["sensitivity"]
    assert sens["pass"] is False and sens["worst_R"] == 1e-7
    assert sens["value"] == pytest.approx(single["sensitivity"].value, rel=1e-12)
    assert [r["R"] for r in sens["per_operating_point"]] == [1e-1, 1e-7]
    assert sens["per_operating_point"][0]["pass"] is True
    # QLQG/LTR-style: each point's own compensator gain, Fig. 12
    q = an.operating_point_specs(plant, H, G, points)
    single_q = an.check_specs(an.loop(_N(5.0), plant.B, plant.C, G, H, N_comp=_N(4.0)))
    assert q["crossover"]["per_operating_point"][1]["value"] == pytest.approx(single_q["crossover"].value,
                                                                              rel=1e-12)
    with pytest.raises(DesignError, match="at least one operating point"):
        an.operating_point_specs(plant, H, G, [])


def test_design_specs_names_and_lqg_comparison():
    plant = _Plant()
    H, G = _gains()
    tfl = type("TFL", (), {"H": H})()
    lqg = type("LQG", (), {"G": G, "linear_gain": 1.0})()
    points = [_Point(1e-1, 0.01, 0.02), _Point(1e-7, 5.0, 4.0)]
    d = an.design_specs(plant, tfl, lqg, points, G, include_lqg_ltr=True)
    base = {"closed_loop_stability", "crossover", "sensitivity", "complementary_sensitivity"}
    assert set(d) == base | {"lqg_ltr." + n for n in base}
    assert "Fig. 12" in d["crossover"]["loop"] and "Fig. 7" in d["lqg_ltr.crossover"]["loop"]
    import json
    json.dumps(d)   # JSON-ready

"""Tests of controller_fmu.model: the compensator of Eq. (37)-(38), stepped exactly.

References are computed here independently of the code under test: scipy's expm
(exact zero-order hold of the linear compensator) and scipy's solve_ivp (DOP853 at
tight tolerances, checked converged) on the right-hand side written out in the test.
"""
import json
import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

import design
from design import iridf
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices
from controller_fmu import model
from controller_fmu.model import (Compensator, OddPiecewiseLinear, SteppingError,
                                  compensator_from_design, design_parts, validate_table)
from numerics_support import U, balance, eta, expm_reference

PLANT = {k: SERVO_DEFAULTS[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L")}
A0, B, C, C_F, E_F = servo_matrices(**PLANT)
#: A table with several segments and a steep, relay-like middle (not from the design).
RELAY_X = [0.0, 1e-3, 1e-2, 0.1, 1.0]
RELAY_F = [0.0, 0.08, 0.095, 0.099, 0.1]


@pytest.fixture(scope="module")
def design_json(tmp_path_factory):
    """A real design.json written by the design library, read back as JSON."""
    path = tmp_path_factory.mktemp("design") / "design.json"
    design.write_design(design.design(specs=False), path)
    return json.loads(path.read_text())


def _test_gains():
    """H = [1/sqrt(mu), 0, 0, 0] (paper: 11.18) and the LTR gain of the linear plant (CARE)."""
    A = A0 - np.outer(E_F, C_F)                            # section 4.1: Tc sgn(x) -> 1*x
    S = sla.solve_continuous_are(A, B, C.T @ C, np.array([[0.01]]))
    G = (B.T @ S / 0.01).ravel()
    H = np.array([1.0 / math.sqrt(0.008), 0.0, 0.0, 0.0])
    return G, H


def _odd_table(x, f, v):
    """Odd extension of (x, f), linear interpolation, constant beyond: numpy's interp."""
    v = np.asarray(v, dtype=float)
    return np.sign(v) * np.interp(np.abs(v), x, f)


def _rhs(G, H, x, f, r, y):
    """Eq. (37) with u = -G z, written out term by term."""
    def rhs(t, z):
        u = -G @ z
        return A0 @ z + E_F * (-_odd_table(x, f, C_F @ z)) + B[:, 0] * u + H * (y - C[0] @ z - r)
    return rhs


def _inputs(T, hin, seed, amp):
    rng = np.random.default_rng(seed)
    n = int(round(T / hin))
    return rng.normal(0.0, amp, n), rng.normal(0.0, amp, n)


def _reference(G, H, x, f, R, Y, hin, rtol):
    """solve_ivp (DOP853) over each input interval: the state on the input grid."""
    z = np.zeros(4)
    out = [z]
    for r, y in zip(R, Y):
        sol = solve_ivp(_rhs(G, H, x, f, r, y), (0.0, hin), z, method="DOP853",
                        rtol=rtol, atol=1e-16)
        z = sol.y[:, -1]
        out.append(z)
    return np.array(out)


def _run(comp, R, Y, hin, h):
    """Step the model with h (hin a multiple of h); state on the input grid, crossings."""
    per = int(round(hin / h))
    z = np.zeros(4)
    out, crossings = [z], 0
    for r, y in zip(R, Y):
        for _ in range(per):
            z, u = comp.step(z, r, y, h)
            crossings += comp.last_crossings
        assert u == pytest.approx(-comp.G @ z, rel=1e-12, abs=1e-300)
        out.append(z)
    return np.array(out), crossings


# ------------------------------------------------------------------ the table
@pytest.mark.parametrize("x, f, message", [
    ([0.0, 1.0, 2.0], [0.0, 1.0], "equal length"),
    ([0.0], [0.0], "at least 2"),
    ([0.1, 1.0], [0.0, 1.0], "x[0] must be 0"),
    ([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], "x[0] must be 0"),
    ([0.0, 1.0], [0.5, 1.0], "f[0] must be 0"),
    ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], "strictly ascending"),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], "strictly ascending"),
    ([0.0, 1.0, 2.0], [0.0, 1.0, 0.5], "monotone"),
    ([0.0, 1.0, np.nan], [0.0, 1.0, 2.0], "x[2]"),
    ([0.0, 1.0, 2.0], [0.0, np.inf, 2.0], "f[1]"),
    ([[0.0, 1.0]], [[0.0, 1.0]], "1-D"),
    ("abc", [0.0], "numbers"),
])
def test_validate_table_rejects(x, f, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        validate_table(x, f)


def test_design_library_uses_the_runtime_table_check():
    """One table check: the design library's is the compensator's numpy-only one."""
    assert iridf.validate_table is validate_table


def test_odd_piecewise_linear_matches_interp():
    phi = OddPiecewiseLinear.from_table(RELAY_X, RELAY_F)
    v = np.concatenate([np.linspace(-2.0, 2.0, 4001), RELAY_X, -np.array(RELAY_X), [5e-4, -5e-4]])
    np.testing.assert_allclose(phi(v), _odd_table(RELAY_X, RELAY_F, v), rtol=1e-13, atol=1e-17)
    assert np.all(np.diff(phi.boundaries) > 0)
    # 2n boundaries +-x_i; [-x1, 0] and [0, x1] are one piece: 2n + 1 segments
    assert phi.n_segments == 2 * (len(RELAY_X) - 1) + 1
    assert phi(0.3) == -phi(-0.3)


def test_flat_table_end_merges_with_tail():
    phi = OddPiecewiseLinear.from_table([0.0, 1.0, 3.0], [0.0, 2.0, 2.0])
    assert phi.boundaries.tolist() == [-1.0, 1.0]
    assert phi(10.0) == 2.0 and phi(-2.0) == -2.0 and phi(0.5) == 1.0


def test_linear_phi():
    phi = OddPiecewiseLinear.linear(1.5)
    assert phi.n_segments == 1 and phi(2.0) == 3.0
    with pytest.raises(ValueError, match="linear_gain"):
        OddPiecewiseLinear.linear(np.nan)


def test_discontinuous_phi_rejected():
    with pytest.raises(ValueError, match="continuous"):
        OddPiecewiseLinear([0.0], [1.0, 1.0], [0.0, 1.0])


# ------------------------------------------------------------------ equations
def test_derivative_is_eq37():
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(RELAY_X, RELAY_F))
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = rng.normal(size=4) * [0.01, 0.05, 1e-5, 5.0]
        r, y = rng.normal(size=2) * 0.01
        np.testing.assert_allclose(comp.derivative(z, r, y), _rhs(G, H, RELAY_X, RELAY_F, r, y)(0, z),
                                   rtol=1e-12, atol=1e-9)
        assert comp.output(z) == pytest.approx(-G @ z, rel=1e-14)


def test_lqg_step_is_exact_zoh():
    """LQG/LTR: one affine segment, the step is the exact ZOH of the linear compensator."""
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.linear(1.0))
    Ac = A0 - np.outer(E_F, C_F) - np.outer(B, G) - np.outer(H, C)
    rng = np.random.default_rng(5)
    for h in (1e-5, 1e-3, 1e-2, 0.3):
        aug = np.zeros((6, 6))
        aug[:4, :4] = Ac
        aug[:4, 4] = H                                       # input y
        aug[:4, 5] = -H                                      # input r
        # reference: the balanced exponential in long double (scipy's expm of the unbalanced
        # aug h, ||.||_1 up to 1.5e6, erred 80 times the bound below at h = 0.3); the step
        # exponentiates the balanced aug h in double: eta = u (||(aug h)_b||_1 + 6), per entry
        # of |E| |v| (numerics_support)
        E = expm_reference(aug * h)
        z = rng.normal(size=4) * [0.01, 0.05, 1e-5, 5.0]
        r, y = rng.normal(size=2) * 0.01
        z_next, u_next = comp.step(z, r, y, h)
        v = np.concatenate([z, [y, r]])
        ref = E[:4] @ v
        bound = eta(aug * h, 6) * (np.abs(E[:4]) @ np.abs(v))
        assert np.all(np.abs(z_next - ref) <= bound), (h, np.abs(z_next - ref) / bound)
        assert u_next == pytest.approx(-G @ ref, rel=1e-10)


@pytest.mark.parametrize("table", ["design", "relay"])
def test_qlqg_matches_converged_reference(table, design_json):
    """Accuracy <= 1e-8 relative for h = 1e-5 ... 1e-2, crossings located, none missed."""
    if table == "design":
        parts = design_parts(design_json, "qlqg")
        G, H = np.array(parts["G"]), np.array(parts["H"])
        nl = design_json["qlqg_ltr"]["nonlinearity"]
        x, f = nl["x"], nl["f"]
    else:
        G, H = _test_gains()
        x, f = RELAY_X, RELAY_F
    T, hin = 0.3, 1e-2
    R, Y = _inputs(T, hin, seed=11, amp=0.02)
    ref = _reference(G, H, x, f, R, Y, hin, rtol=1e-13)
    coarse = _reference(G, H, x, f, R, Y, hin, rtol=1e-11)
    scale = np.abs(ref).max(axis=0)
    assert np.max(np.abs(coarse - ref) / scale) < 1e-8          # the reference has converged
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(x, f))
    counts = {}
    for h in (1e-2, 1e-3, 1e-4, 1e-5):
        got, counts[h] = _run(comp, R, Y, hin, h)
        err = np.max(np.abs(got - ref) / scale)
        assert err <= 1e-8, f"h = {h}: relative error {err:.3g}"
    assert counts[1e-2] >= 10                                    # the test exercises crossings
    # the same crossings are found whatever the step: none missed inside long steps
    assert len(set(counts.values())) == 1, counts


def test_grid_locator_matches_modal():
    """The fallback locator (sample grid + Newton) gives the same trajectory."""
    G, H = _test_gains()
    phi = OddPiecewiseLinear.from_table(RELAY_X, RELAY_F)
    T, hin = 0.2, 1e-2
    R, Y = _inputs(T, hin, seed=2, amp=0.02)
    modal, n_modal = _run(Compensator(A0, B, C, C_F, E_F, G, H, phi), R, Y, hin, 1e-2)
    grid, n_grid = _run(Compensator(A0, B, C, C_F, E_F, G, H, phi, locator="grid"), R, Y, hin, 1e-2)
    assert n_modal == n_grid > 5
    np.testing.assert_allclose(grid, modal, rtol=0, atol=1e-10 * np.abs(modal).max())


def test_odd_symmetry_and_semigroup():
    """phi odd -> step(-z, -r, -y) = -step(z, r, y); two steps h1, h2 = one step h1 + h2."""
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(RELAY_X, RELAY_F))
    z = np.array([0.002, 0.05, 1e-5, 4.0])
    zp, up = comp.step(z, 0.01, 0.003, 7e-3)
    zm, um = comp.step(-z, -0.01, -0.003, 7e-3)
    np.testing.assert_allclose(zm, -zp, rtol=1e-12, atol=1e-15)
    z1, _ = comp.step(z, 0.01, 0.003, 3e-3)
    z2, _ = comp.step(z1, 0.01, 0.003, 4e-3)
    np.testing.assert_allclose(z2, zp, rtol=1e-10, atol=1e-12 * np.abs(zp).max())


def test_step_is_pure_and_set_gains():
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(RELAY_X, RELAY_F))
    z = np.array([0.002, 0.05, 1e-5, 4.0])
    keep = z.copy()
    z1, u1 = comp.step(z, 0.01, 0.0, 1e-3)
    assert np.array_equal(z, keep)
    G2 = G * [2.0, 1.0, 0.5, 1.0]
    comp.set_gains(G=G2)
    assert comp.output(z1) == pytest.approx(-G2 @ z1, rel=1e-14)
    z2, u2 = comp.step(z, 0.01, 0.0, 1e-3)
    assert u2 == pytest.approx(-G2 @ z2, rel=1e-12) and not np.allclose(z2, z1)
    with pytest.raises(ValueError, match="G must be finite"):
        comp.set_gains(G=[1.0, np.nan, 0.0, 0.0])
    np.testing.assert_array_equal(comp.G, G2)                   # unchanged by the bad call


@pytest.mark.parametrize("z, r, y, h, message", [
    ([0.0, np.nan, 0.0, 0.0], 0.0, 0.0, 1e-3, "finite"),
    ([0.0, 0.0, 0.0, 0.0], np.inf, 0.0, 1e-3, "finite"),
    ([0.0, 0.0, 0.0, 0.0], 0.0, np.nan, 1e-3, "finite"),
    ([0.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, "h must be"),
    ([0.0, 0.0, 0.0, 0.0], 0.0, 0.0, -1e-3, "h must be"),
    ([0.0, 0.0, 0.0, 0.0], 0.0, 0.0, np.nan, "h must be"),
    ([0.0, 0.0, 0.0], 0.0, 0.0, 1e-3, "shape"),
])
def test_step_rejects_bad_values(z, r, y, h, message):
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(RELAY_X, RELAY_F))
    with pytest.raises(ValueError, match=message):
        comp.step(np.array(z), r, y, h)


def test_overflow_is_a_stepping_error():
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, -G, H, OddPiecewiseLinear.linear(1.0))  # unstable
    with pytest.raises(SteppingError, match="overflow"):
        comp.step(np.ones(4), 0.0, 0.0, 1e3)


# ------------------------------------------------------------------ huge inputs: bounded work
def _design_compensator(design_json, **options):
    """The design's QLQG/LTR compensator built from the servo matrices of this module."""
    parts = design_parts(design_json, "qlqg")
    nl = design_json["qlqg_ltr"]["nonlinearity"]
    G, H = np.array(parts["G"]), np.array(parts["H"])
    return Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(nl["x"], nl["f"]),
                       **options), G, H, nl


@pytest.mark.parametrize("r", [1e4, 1e6, 1e10])
def test_huge_command_bounded_work_and_exact(r, design_json):
    """Regression: from rest, the exit search of a step with r = 1e4 examined ~1.9e5
    intervals (0.5 s), ~4.7e6 at r = 1e6, and never ended at r = 1e10: the modal
    interval bounds of z2 - x1 cancel, the signal (~ the breakpoint x1) being tiny against
    its modal terms (~ r). Now a handful of intervals, and the result is still exact."""
    comp, G, H, nl = _design_compensator(design_json)
    R, Y, hin = [r] * 4, [0.0] * 4, 1e-3
    z, out, nodes, crossings = np.zeros(4), [np.zeros(4)], [], 0
    for rk, yk in zip(R, Y):
        z, u = comp.step(z, rk, yk, hin)
        nodes.append(comp.last_search_nodes)
        crossings += comp.last_crossings
        out.append(z)
    assert crossings >= 1                                        # the breakpoint is crossed
    assert max(nodes) <= 50, nodes
    ref = _reference(G, H, nl["x"], nl["f"], R, Y, hin, rtol=1e-13)
    coarse = _reference(G, H, nl["x"], nl["f"], R, Y, hin, rtol=1e-11)
    scale = np.abs(ref).max(axis=0)
    assert np.max(np.abs(coarse - ref) / scale) < 1e-8          # the reference has converged
    err = np.max(np.abs(np.array(out) - ref) / scale)
    assert err <= 1e-8, f"r = {r}: relative error {err:.3g}"


def test_search_bound_is_a_stepping_error(design_json, monkeypatch):
    """The per-step bound on the exit searches: SteppingError naming the step, nothing changed.

    No finite input reaches MAX_SEARCH_NODES_PER_STEP now (see the test above), so the
    bound is lowered here to reach its code path."""
    comp, *_ = _design_compensator(design_json)
    z = np.zeros(4)
    want = comp.step(z, 1e4, 0.0, 1e-3)
    assert comp.last_search_nodes >= 1
    monkeypatch.setattr(model, "MAX_SEARCH_NODES_PER_STEP", 0)
    with pytest.raises(SteppingError, match=r"could not be located.*r = 10000\.0, y = 0\.0, h = 0\.001, z = \["):
        comp.step(z, 1e4, 0.0, 1e-3)
    monkeypatch.undo()
    got = comp.step(z, 1e4, 0.0, 1e-3)                           # the failed step changed nothing
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]


def test_crossing_bound_is_a_stepping_error(design_json):
    """A fine table (2400 breakpoints) swept in one step: more than MAX_CROSSINGS_PER_STEP
    genuine crossings -> SteppingError; a shorter step does the same sweep in pieces."""
    x = np.linspace(0.0, 1e-2, 1201)
    f = 0.1 * np.sqrt(x / 1e-2)                                  # every segment its own slope
    G, H = _test_gains()
    comp = Compensator(A0, B, C, C_F, E_F, G, H, OddPiecewiseLinear.from_table(x, f))
    assert comp.phi.n_segments == 2401
    with pytest.raises(SteppingError, match=r"more than 1000 crossings.*shorter.*r = 100\.0, y = 0\.0, h = 0\.001"):
        comp.step(np.zeros(4), 100.0, 0.0, 1e-3)
    assert model.MAX_CROSSINGS_PER_STEP == 1000
    z, total = np.zeros(4), 0
    for _ in range(10):
        z, _u = comp.step(z, 100.0, 0.0, 1e-4)
        total += comp.last_crossings
    assert total > 1000 and np.all(np.isfinite(z))


@pytest.mark.parametrize("h", [0.3, 10.0])
def test_long_step_equals_many_short_ones(h, design_json):
    """Regression: a long step built a sample grid growing as h (5 s for h = 100 s, no end
    for h = 1e300). Beyond 256 samples the crossings are now searched for on the exact
    solution directly: one step of h equals h / 1e-3 steps, crossing for crossing."""
    comp, *_ = _design_compensator(design_json)
    z0 = np.array([0.01, 0.5, 1e-4, 50.0])
    z_long, _u = comp.step(z0, 0.0, 0.0, h)
    n_long = comp.last_crossings
    z, n = z0, 0
    for _ in range(int(round(h / 1e-3))):
        z, _u = comp.step(z, 0.0, 0.0, 1e-3)
        n += comp.last_crossings
    assert n_long == n >= 20
    np.testing.assert_allclose(z_long, z, rtol=1e-11, atol=1e-13 * np.abs(z0).max())


def test_longest_step_reaches_the_steady_state_and_longer_is_refused(design_json):
    """h = MAX_STEP_SIZE = 1e5 s ends on the steady state of the tail segment (phi = f_n),
    solved here; a longer step is refused (the exponentials' rounding grows as h)."""
    comp, G, H, nl = _design_compensator(design_json)
    r = 0.01
    z, u = comp.step(np.zeros(4), r, 0.0, 1e5)
    M = A0 - np.outer(B[:, 0], G) - np.outer(H, C[0])            # Eq. (37) with u = -G z
    # 0 = M z - e_f f_n + H (0 - r), solved on the balanced M (cond ~ 14, against ~6e8 as it is)
    Mb, d = balance(M)
    z_ss = np.linalg.solve(Mb, (E_F * nl["f"][-1] + H * r) / d) * d
    assert z_ss[1] > nl["x"][1]                                  # indeed in the tail segment
    # the step: one exponential of the balanced [M, e_f, H] h, eta = u (||X_b h||_1 + 6) ~ 8e-9
    # at h = 1e5 (its 2^s ~ ||X_b h|| squarings); the solve: n u cond(M_b) ~ 1e-14
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4], aug[:4, 5] = M, E_F, H
    np.testing.assert_allclose(z, z_ss, rtol=eta(aug * 1e5, 6) + 4 * U * np.linalg.cond(Mb, 1))
    assert model.MAX_STEP_SIZE == 1e5
    for h in (2e5, 1e300):
        with pytest.raises(ValueError, match=r"MAX_STEP_SIZE = 100000\.0 s"):
            comp.step(z, r, 0.0, h)


@pytest.mark.parametrize("kind, r, y, message", [
    ("qlqg", 1e300, 0.0, "overflows"),
    ("qlqg", -1e300, 0.0, "overflows"),
    ("lqg", 1.7e308, 0.0, "overflows"),
    ("lqg", 0.0, 1.7e308, "overflows"),
    ("qlqg", 1.7e308, -1.7e308, "y - r overflows"),
])
def test_overflowing_inputs_are_stepping_errors(design_json, kind, r, y, message):
    """Finite inputs whose arithmetic overflows: SteppingError naming them, never inf/NaN."""
    comp = compensator_from_design(design_json, kind)
    with pytest.raises(SteppingError, match=message) as info:
        comp.step(np.zeros(4), r, y, 1e-3)
    assert f"r = {r!r}, y = {y!r}, h = 0.001" in str(info.value)
    z, u = comp.step(np.zeros(4), 0.01, 0.0, 1e-3)              # usable right away
    assert np.all(np.isfinite(z)) and math.isfinite(u)


# ------------------------------------------------------------------ design.json
def test_from_design(design_json):
    q = compensator_from_design(design_json, "qlqg")
    l = compensator_from_design(design_json, "lqg")
    np.testing.assert_array_equal(q.G, design_json["qlqg_ltr"]["control_gain"])
    np.testing.assert_array_equal(l.G, design_json["lqg_ltr"]["control_gain"])
    np.testing.assert_array_equal(q.H, design_json["filter_gain"])
    np.testing.assert_allclose(q.A0, design_json["model"]["A0"], rtol=1e-12)
    nl = design_json["qlqg_ltr"]["nonlinearity"]
    v = np.linspace(-0.01, 0.01, 101)
    np.testing.assert_allclose(q.phi(v), _odd_table(nl["x"], nl["f"], v), rtol=1e-12, atol=1e-15)
    assert l.phi(0.2) == pytest.approx(design_json["lqg_ltr"]["linear_gain"] * 0.2)
    # paper, section 4: H = [11.18, 0, 0, 0]; G (LQG/LTR) = [10, 0.034, 8.15, 0.0013]
    assert round(q.H[0], 2) == 11.18
    assert [round(l.G[0]), round(l.G[1], 3), round(l.G[2], 2), round(l.G[3], 4)] == [10, 0.034, 8.15, 0.0013]
    mismatched = compensator_from_design(design_json, "qlqg", plant={"J_L": 0.05})
    assert mismatched.A0[1, 2] == pytest.approx(design_json["plant"]["K_G"] / 0.05)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(schema="qlqg-design/0"), "schema"),
    (lambda d: d["qlqg_ltr"].pop("nonlinearity"), "nonlinearity"),
    (lambda d: d["qlqg_ltr"]["nonlinearity"].update(f=[0.0, 0.1, 0.05]), "monotone"),
    (lambda d: d["qlqg_ltr"]["nonlinearity"].update(x=[0.1, 0.2, 0.3]), "x\\[0\\] must be 0"),
    (lambda d: d.update(filter_gain=[1.0, 2.0]), "filter_gain"),
    (lambda d: d["lqg_ltr"].update(control_gain=[1.0, None, 0, 0]), "control_gain"),
    (lambda d: d["plant"].update(J_L=0.05), "not the servo"),
])
def test_design_errors(design_json, edit, message):
    d = json.loads(json.dumps(design_json))
    edit(d)
    kind = "lqg" if "lqg_ltr" in message or "control_gain" in message else "qlqg"
    with pytest.raises(ValueError, match=message):
        design_parts(d, kind)


def test_bad_plant_parameter(design_json):
    with pytest.raises(ValueError, match="J_m"):
        compensator_from_design(design_json, "qlqg", plant={"J_m": -1.0})
    with pytest.raises(ValueError, match="B_m"):
        compensator_from_design(design_json, "lqg", plant={"B_m": float("nan")})


def test_runtime_imports_no_scipy():
    """The FMU runtime module must not need scipy or the design library."""
    import subprocess
    import sys
    code = ("import sys; import controller_fmu.model; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('scipy', 'design', 'pythonfmu')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert model.__name__ == "controller_fmu.model"

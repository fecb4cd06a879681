"""Spec checks coarse to fine (design.analysis.check_specs): the whole grid's results, for less work.

check_specs evaluates a loop on about 10 frequencies per decade first and then
on every grid point next to where a result lies. These tests show that this
gives the results of the whole grid: against python-control's own FRD algebra
on the whole grid, on every loop of a 100-point design (Fig. 12 and Fig. 7),
and on loops built to have their maxima inside the bands (resonances, notches)
and a crossover hidden in a narrow notch.
"""
import math

import control as ct
import numpy as np
import pytest
import scipy.linalg as sl

import design
from design import analysis as an
from design.errors import DesignError
from plant_fmu.model import SERVO_DEFAULTS, servo_matrices

NAMES = ("crossover", "sensitivity", "complementary_sensitivity", "closed_loop_stability")


def _servo():
    p = {k: v for k, v in SERVO_DEFAULTS.items() if k != "T_c"}
    return servo_matrices(**p)


def _N(N_c):
    A0, _, _, c_f, e_f = _servo()
    return A0 - N_c * np.outer(e_f, c_f)


def _gains(mu=0.008, rho=0.01):
    A = _N(1.0)
    _, B, C, _, _ = _servo()
    L = np.array([[1.0], [0.0], [0.0], [0.0]])
    P = sl.solve_continuous_are(A.T, C.T, L @ L.T, np.array([[mu]]))
    S = sl.solve_continuous_are(A, B, C.T @ C, np.array([[rho]]))
    return P @ C.T / mu, B.T @ S / rho


def _values(specs):
    return np.array([specs[name].value for name in NAMES])


def _frd_reference(T, w, s_band=1.0, t_band=100.0):
    """The specs' values on the whole grid by python-control's FRD algebra (independent path)."""
    w = np.union1d(w, [s_band, t_band])
    T_frd = ct.frequency_response(T, w)
    eye = np.eye(T.noutputs)
    sv = lambda sys, ww: np.asarray(ct.singular_values_response(sys, ww).frdata).reshape(-1, ww.size)[0]  # noqa: E731
    s_db = 20 * np.log10(np.max(sv(ct.feedback(eye, T_frd), w[w <= s_band])))
    t_db = 20 * np.log10(np.max(sv(ct.feedback(T_frd, eye), w[w >= t_band])))
    return an.crossover_frequency(T, w), s_db, t_db


def test_values_are_python_controls_frd_feedback_on_the_whole_grid():
    _, B, C, _, _ = _servo()
    H, G = _gains()
    loops = [an.target_loop(_N(1.0), C, H), an.loop(_N(1.0), B, C, G, H),
             an.loop(_N(0.01), B, C, G, H, N_comp=_N(1.0)), an.loop(_N(5.0), B, C, G, H, N_comp=_N(4.0))]
    for T in loops:
        s = an.check_specs(T)
        w_c, s_db, t_db = _frd_reference(T, an.DEFAULT_OMEGA)
        assert s["crossover"].value == pytest.approx(w_c, rel=1e-12)
        assert s["sensitivity"].value == pytest.approx(s_db, abs=1e-9)
        assert s["complementary_sensitivity"].value == pytest.approx(t_db, abs=1e-9)


def test_coarse_to_fine_equals_the_whole_grid_on_a_100_point_design():
    d = design.design(R=tuple(np.logspace(-1, -7, 100)))
    for G, kw in ((d.G, {}), (d.lqg_ltr.G, {"compensator_gains": d.lqg_ltr.linear_gain})):  # Fig. 12, 7
        fast = an.operating_point_specs(d.plant, d.H, G, d.operating_points, **kw)
        full = an.operating_point_specs(d.plant, d.H, G, d.operating_points, coarse_per_decade=None, **kw)
        for name in NAMES:
            a = np.array([r["value"] for r in fast[name]["per_operating_point"]])
            b = np.array([r["value"] for r in full[name]["per_operating_point"]])
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)
            assert [r["pass"] for r in fast[name]["per_operating_point"]] == \
                   [r["pass"] for r in full[name]["per_operating_point"]]
            if not kw:     # the design's own specs (design.json) are the whole grid's numbers
                assert d.specs[name]["value"] == pytest.approx(full[name]["value"], rel=1e-12, abs=1e-12)
                assert d.specs[name]["pass"] == full[name]["pass"]


_s = ct.tf("s")
_BASE = 11.18 / _s / (_s / 300 + 1)          # target-like loop with a roll-off


def _second_order(w0, zeta):
    return w0**2 / (_s**2 + 2 * zeta * w0 * _s + w0**2)


def _notch(w0, zeta):
    return (_s**2 + 2 * zeta * w0 * _s + w0**2) / (_s**2 + 1.4 * w0 * _s + w0**2)


@pytest.mark.parametrize("zeta", [0.3, 0.03, 0.003, 0.001])
def test_interior_resonance_of_the_closed_loop_is_found(zeta):
    interior = 0
    for w0 in (137.0, 333.3, 1234.5, 4321.0):           # off the grid points
        T = ct.ss(_BASE * _second_order(w0, zeta) / _second_order(w0, 0.7))
        fast, full = an.check_specs(T), an.check_specs(T, coarse_per_decade=None)
        np.testing.assert_allclose(_values(fast), _values(full), rtol=1e-12, atol=1e-12)
        edge = 20 * math.log10(abs(complex(ct.feedback(T, 1)(100j))))
        interior += fast["complementary_sensitivity"].value > edge + 1.0
    if zeta <= 0.03:
        assert interior >= 2              # maxima inside the band (10-24 dB above its edge)


@pytest.mark.parametrize("zeta", [0.1, 0.01, 0.001])
def test_notch_peaks_of_the_sensitivity_are_found(zeta):
    interior = 0
    for w0 in (0.0137, 0.0712, 0.3333, 0.87):
        T = ct.ss(_BASE * _notch(w0, zeta))
        fast, full = an.check_specs(T), an.check_specs(T, coarse_per_decade=None)
        np.testing.assert_allclose(_values(fast), _values(full), rtol=1e-12, atol=1e-12)
        edge = 20 * math.log10(abs(complex(ct.feedback(1, T)(1j))))
        interior += fast["sensitivity"].value > edge + 1.0
    assert interior >= 2                  # maxima inside the band (5-30 dB above its edge)


def test_a_crossover_in_a_narrow_notch_below_the_main_one_is_found():
    # the gain dips through 0 dB at about 3 rad/s, well below the main crossover near 11 rad/s
    for w0 in (2.9, 3.07, 3.3):
        T = ct.ss(_BASE * _notch(w0, 0.002))
        fast, full = an.check_specs(T), an.check_specs(T, coarse_per_decade=None)
        assert fast["crossover"].value == pytest.approx(full["crossover"].value, rel=1e-12)
        assert fast["crossover"].value < 3.5
    T = ct.ss(_BASE)
    assert an.check_specs(T)["crossover"].value > 10.0


def test_coarse_per_decade_is_checked():
    T = ct.ss(_BASE)
    for bad in (0.0, -1.0, math.nan, True, "10"):
        with pytest.raises(DesignError, match="coarse_per_decade"):
            an.check_specs(T, coarse_per_decade=bad)
    # a coarse pass as dense as the grid, or denser, evaluates the whole grid
    w = np.logspace(-2, 4, 61)
    np.testing.assert_allclose(_values(an.check_specs(T, w, coarse_per_decade=50.0)),
                               _values(an.check_specs(T, w, coarse_per_decade=None)), rtol=1e-12)

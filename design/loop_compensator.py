"""The compensator form of the limit-cycle analysis: ``w' = M w - e_c phi(c_c . w) + H_in (y - r)``, ``u = -G_out w``.

Any compensator the harmonic balance of :mod:`design.limit_cycle` takes, as checked arrays
(:class:`LoopCompensator`, :func:`compensator_parts`): the QLQG/LTR and LQG/LTR compensators of
a design (:class:`controller_fmu.model.Compensator`), an integral compensator with more states,
or a filtered PID (``phi = 0``, :func:`pid_compensator`). ``phi`` is odd and piecewise linear
(:class:`controller_fmu.piecewise.OddPiecewiseLinear`). Symbols as in :mod:`controller_fmu.model`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller_fmu.model import finite_vector
from controller_fmu.piecewise import OddPiecewiseLinear

__all__ = ["LoopCompensator", "compensator_parts", "pid_compensator"]

# --------------------------------------------------------------------------- the compensator
@dataclass(frozen=True, eq=False)
class LoopCompensator:
    """A compensator ``w' = M w - e_c phi(c_c . w) + H_in (y - r)``, ``u = -G_out w``.

    Attributes
    ----------
    M : (n, n) ndarray
    H_in, c_c, e_c, G_out : (n,) ndarray
    phi : OddPiecewiseLinear
        Odd (checked): boundaries symmetric about 0, slopes even, intercepts odd.
    """

    M: np.ndarray
    H_in: np.ndarray
    c_c: np.ndarray
    e_c: np.ndarray
    G_out: np.ndarray
    phi: OddPiecewiseLinear

    @property
    def n(self):
        """Number of compensator states."""
        return self.M.shape[0]


def _vector(name, value, n):
    return finite_vector(name, value, n, " (the size of M)")


def _check_odd(phi):
    if not isinstance(phi, OddPiecewiseLinear):
        raise ValueError(f"phi must be a controller_fmu.piecewise.OddPiecewiseLinear, got {phi!r}")
    bnd, s, c = phi.boundaries, phi.slopes, phi.intercepts
    scale = max(1.0, float(np.max(np.abs(bnd), initial=0.0)))
    fscale = max(1.0, float(np.max(np.abs(phi(bnd)), initial=0.0)))
    if (not np.allclose(bnd, -bnd[::-1], rtol=1e-12, atol=1e-15 * scale)
            or not np.allclose(s, s[::-1], rtol=1e-12, atol=0.0)
            or not np.allclose(c, -c[::-1], rtol=1e-12, atol=1e-15 * fscale)):
        raise ValueError(f"phi must be odd (boundaries {bnd.tolist()!r}, slopes {s.tolist()!r}, "
                         f"intercepts {c.tolist()!r})")


def compensator_parts(compensator):
    """The compensator as checked arrays: a :class:`LoopCompensator`.

    Parameters
    ----------
    compensator : Compensator, LoopCompensator or sequence
        A :class:`controller_fmu.model.Compensator` (its ``M``, ``H``, ``c_f``, ``e_f``,
        ``G``, ``phi``: ``compensator_from_design(design_dict, kind)`` for the QLQG/LTR and
        LQG/LTR compensators), a :class:`LoopCompensator`, or the six items
        ``(M, H_in, c_c, e_c, G_out, phi)``.

    Returns
    -------
    LoopCompensator

    Raises
    ------
    ValueError
        Naming the bad item: ``M`` not a finite square matrix, a vector of the wrong
        size or not finite, ``phi`` not an odd :class:`OddPiecewiseLinear`.
    """
    if isinstance(compensator, LoopCompensator):
        return compensator
    if all(hasattr(compensator, k) for k in ("M", "h_in", "c_el", "e_el", "g_out", "phi")):
        # the general form (an integral compensator's seven states, or the servo's four)
        items = (compensator.M, compensator.h_in, compensator.c_el, compensator.e_el, compensator.g_out,
                 compensator.phi)
    elif all(hasattr(compensator, k) for k in ("M", "H", "c_f", "e_f", "G", "phi")):
        items = (compensator.M, compensator.H, compensator.c_f, compensator.e_f, compensator.G,
                 compensator.phi)
    elif isinstance(compensator, (tuple, list)) and len(compensator) == 6:
        items = tuple(compensator)
    else:
        raise ValueError("compensator must be a controller_fmu.model.Compensator or the six items "
                         f"(M, H_in, c_c, e_c, G_out, phi), got {type(compensator).__name__}")
    M_raw, H_in, c_c, e_c, G_out, phi = items
    try:
        M = np.array(M_raw, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"M must be a square matrix of numbers, got {M_raw!r}") from None
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] < 1:
        raise ValueError(f"M must be a square matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"M must be finite, got {M.tolist()!r}")
    n = M.shape[0]
    _check_odd(phi)
    return LoopCompensator(M, _vector("H_in", H_in, n), _vector("c_c", c_c, n), _vector("e_c", e_c, n),
                           _vector("G_out", G_out, n), phi)


def _positive(name, value, allow_zero=False):
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(f) or f < 0.0 or (f == 0.0 and not allow_zero):
        raise ValueError(f"{name} must be finite and {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return f


def pid_compensator(K_p, K_i, K_d, T_f):
    """A PID on the load angle in the compensator form (``phi = 0``): a test case that hunts.

    ``u = -(K_d s^2 + K_p s + K_i) / (s (T_f s + 1)^2) (y - r)``: the PID with its
    derivative and proportional parts filtered by ``1 / (T_f s + 1)^2``, so strictly
    proper as ``u = -G_out w`` requires (3 states, controllable canonical form).

    Parameters
    ----------
    K_p : float
        Proportional gain [N.m/rad of motor torque per rad of load angle], >= 0.
    K_i : float
        Integral gain [N.m/(rad.s)], >= 0.
    K_d : float
        Derivative gain [N.m.s/rad], >= 0.
    T_f : float
        Filter time constant [s], > 0.

    Returns
    -------
    LoopCompensator

    Raises
    ------
    ValueError
        Naming a gain that is negative or not finite, or ``T_f <= 0``.
    """
    K_p, K_i, K_d = (_positive(n, v, allow_zero=True) for n, v in (("K_p", K_p), ("K_i", K_i), ("K_d", K_d)))
    T_f = _positive("T_f", T_f)
    a1, a2 = 1.0 / T_f ** 2, 2.0 / T_f          # s^3 + a2 s^2 + a1 s  (the common factor T_f^2 out)
    M = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -a1, -a2]])
    G_out = np.array([K_i, K_p, K_d]) / T_f ** 2
    zero = np.zeros(3)
    return LoopCompensator(M, np.array([0.0, 0.0, 1.0]), zero, zero, G_out, OddPiecewiseLinear.linear(0.0))

"""Random-input describing functions (RIDF) of symmetric single-valued elements.

Statistical linearization (paper section 2, step 2 of the procedure; Gelb 1968,
Atherton 1975) replaces a memoryless odd element ``f`` driven by a zero-mean
Gaussian signal ``x`` of standard deviation ``sigma`` by the gain that minimizes
``E[(f(x) - N x)^2]``::

    N(sigma) = E[x f(x)] / sigma**2.

For the servo's Coulomb friction ``T_c sgn(x2)`` this is the paper's
``N_c = sqrt(2/pi) T_c / sigma_x2``.

Closed forms are given for Coulomb friction (relay), saturation, dead zone and
a linear gain; :func:`odd_function` evaluates the RIDF of any user-given odd
function by quadrature, and :func:`ridf_gain` dispatches on an element kind as
written in ``design.json`` (``model.elements[*].kind``/``params``).

All functions accept ``sigma`` as a scalar (returning a float) or an array
(returning an array of the same shape).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from numpy.polynomial.hermite_e import hermegauss
from numpy.polynomial.legendre import leggauss
from scipy.special import erf, erfc

__all__ = [
    "coulomb",
    "saturation",
    "dead_zone",
    "linear",
    "odd_function",
    "ridf_gain",
    "KINDS",
]

_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)
#: The half-range quadrature ends 13 sigma beyond the last breakpoint (the
#: Gaussian weight falls by exp(-84.5) ~ 2e-37 or more there) and at most at
#: 40 sigma, where exp(-t^2/2) underflows; pieces longer than 2 sigma are
#: split so that each piece sees a smooth, well-resolved Gaussian.
_T_TAIL = 13.0
_T_CAP = 40.0
_PIECE = 2.0
#: Largest Gauss-Hermite order numpy computes without overflow in its weights.
_N_MAX_HERMITE = 300


# --------------------------------------------------------------------------- checks
def _check_sigma(sigma):
    """Return sigma as a float array; raise ValueError naming a bad value."""
    try:
        s = np.asarray(sigma, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"sigma must be a positive finite number or array, got {sigma!r}") from exc
    if s.size == 0:
        raise ValueError("sigma must not be empty")
    bad = ~np.isfinite(s) | (s <= 0.0)
    if np.any(bad):
        first = s.reshape(-1)[np.argmax(bad.reshape(-1))]
        raise ValueError(f"sigma must be positive and finite, got sigma={first!r}")
    return s


def _check_param(name, value, *, positive=False, nonnegative=False):
    """Return a parameter as float; raise ValueError naming it if not admissible."""
    # Numbers only: a bool or a string ("0.2" from a plant file) is refused, never converted.
    if isinstance(value, (bool, str, bytes)):
        raise ValueError(f"parameter {name} must be a number, got {name}={value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"parameter {name} must be a number, got {name}={value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"parameter {name} must be finite, got {name}={v!r}")
    if positive and v <= 0.0:
        raise ValueError(f"parameter {name} must be > 0, got {name}={v!r}")
    if nonnegative and v < 0.0:
        raise ValueError(f"parameter {name} must be >= 0, got {name}={v!r}")
    return v


def _out(s, value):
    """Scalar in, float out; array in, array out."""
    value = np.asarray(value, dtype=float)
    return float(value) if s.ndim == 0 else value


# ------------------------------------------------------------------- closed forms
def coulomb(sigma, T_c):
    """RIDF of Coulomb friction (ideal relay) ``T_c sgn(x)``.

    ``N_c = sqrt(2/pi) T_c / sigma`` (the paper's quasi-linear gain of Eq. (36)).

    Parameters
    ----------
    sigma : float or array_like
        Standard deviation of the Gaussian input (> 0).
    T_c : float
        Friction magnitude (>= 0).

    Returns
    -------
    N : float or ndarray
        Describing gain, same shape as ``sigma``.

    Raises
    ------
    ValueError
        If ``sigma`` is not positive and finite or ``T_c`` is negative or not finite.

    Examples
    --------
    >>> round(coulomb(1.0, 0.1), 6)
    0.079788
    """
    s = _check_sigma(sigma)
    T_c = _check_param("T_c", T_c, nonnegative=True)
    return _out(s, math.sqrt(2.0 / math.pi) * T_c / s)


def saturation(sigma, delta, k=1.0):
    """RIDF of a saturation: ``f = k x`` for ``|x| <= delta``, ``k delta sgn(x)`` beyond.

    ``N = k erf(delta / (sqrt(2) sigma))``.

    Parameters
    ----------
    sigma : float or array_like
        Standard deviation of the Gaussian input (> 0).
    delta : float
        Input level at which the element saturates (> 0).
    k : float, optional
        Slope of the linear zone (> 0), default 1.

    Returns
    -------
    N : float or ndarray

    Raises
    ------
    ValueError
        If an argument is not admissible (the message names it).
    """
    return _erf_element(sigma, delta, k, erf, positive=True)


def dead_zone(sigma, delta, k=1.0):
    """RIDF of a dead zone: ``f = 0`` for ``|x| <= delta``, ``k (x - delta sgn x)`` beyond.

    ``N = k erfc(delta / (sqrt(2) sigma))`` (the dead zone is ``k x`` minus a
    saturation of slope ``k`` and level ``delta``). Arguments, result and errors
    as :func:`saturation`, but ``delta`` is the half width of the dead zone
    (>= 0) and ``k`` the slope outside it.
    """
    return _erf_element(sigma, delta, k, erfc, nonnegative=True)


def _erf_element(sigma, delta, k, erf_, **delta_range):
    """``N = k erf_(delta / (sqrt(2) sigma))``, saturation (``erf``) and dead zone (``erfc``)
    alike; ``delta_range`` is :func:`_check_param`'s bound on ``delta``."""
    s = _check_sigma(sigma)
    delta = _check_param("delta", delta, **delta_range)
    k = _check_param("k", k, positive=True)
    return _out(s, k * erf_(delta / (_SQRT2 * s)))


def linear(sigma, k=1.0):
    """RIDF of a linear gain ``f = k x``: ``N = k`` for every sigma.

    Section 4.1 of the paper replaces ``T_c sgn(x)`` by ``1 * x`` for the
    LQG/LTR design; that is this element with ``k = 1``.
    """
    s = _check_sigma(sigma)
    k = _check_param("k", k)
    return _out(s, np.full(s.shape, k))


# ---------------------------------------------------------------------- quadrature
def _eval_odd(f, t, name="f"):
    """Evaluate f on nodes t (any shape), check shape, finiteness and oddness."""
    try:
        ft = np.asarray(f(t), dtype=float)
        fm = np.asarray(f(-t), dtype=float)
    except Exception as exc:  # a user function failing is a bad argument
        raise ValueError(f"{name} could not be evaluated on an array: {exc}") from exc
    if ft.shape != t.shape or fm.shape != t.shape:
        raise ValueError(
            f"{name} must be vectorized (return an array of the input's shape {t.shape}), "
            f"got shape {ft.shape}")
    if not (np.all(np.isfinite(ft)) and np.all(np.isfinite(fm))):
        raise ValueError(f"{name} returned non-finite values on the quadrature nodes")
    scale = max(float(np.max(np.abs(ft))), 1e-300)
    if np.max(np.abs(ft + fm)) > 1e-10 * scale:
        i = int(np.argmax(np.abs(ft + fm)))
        x = float(t.reshape(-1)[i])
        raise ValueError(
            f"{name} is not odd: f({x!r}) = {ft.reshape(-1)[i]!r} but f({-x!r}) = {fm.reshape(-1)[i]!r}")
    return ft


def _split_pieces(edges):
    """Left/right ends of the pieces between sorted edges, each at most _PIECE long."""
    a, b = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = max(1, int(math.ceil((hi - lo) / _PIECE)))
        e = np.linspace(lo, hi, m + 1)
        a.append(e[:-1])
        b.append(e[1:])
    return np.concatenate(a), np.concatenate(b)


def odd_function(f: Callable[[np.ndarray], np.ndarray], sigma, n: int = 64,
                 breakpoints: Sequence[float] | None = None):
    """RIDF ``N(sigma) = E[x f(x)] / sigma^2`` of an odd function by quadrature.

    Two rules, chosen by ``breakpoints``:

    * ``breakpoints=None``: Gauss-Hermite quadrature (probabilists' weight
      ``exp(-t^2/2)``, :func:`numpy.polynomial.hermite_e.hermegauss`) with
      ``n`` nodes, ``x = sigma t``::

          N = sum_i w_i t_i f(sigma t_i) / (sqrt(2 pi) sigma).

      Exponentially accurate for smooth ``f``; for an ``f`` with a kink or a
      jump it converges only algebraically (a saturation reaches about 1e-3
      with 200 nodes), so give its breakpoints instead.
    * ``breakpoints`` a sequence of ``x >= 0`` where ``f`` or a derivative
      jumps (may be empty): composite Gauss-Legendre with ``n`` nodes per piece
      on the half line ``0 < x < X`` (``X`` 13 sigma beyond the last
      breakpoint, at most 40 sigma) split at the breakpoints and into
      pieces of at most 2 sigma, using
      ``E[x f(x)] = 2 int_0^inf x f(x) p(x) dx`` for odd ``f``. Because the
      nodes never touch ``x = 0``, a jump at the origin (a relay, Coulomb
      friction) needs no breakpoint. Exponentially accurate for piecewise
      smooth ``f``.

    Parameters
    ----------
    f : callable
        Odd, vectorized ``f(x) -> array`` of the same shape as ``x``.
    sigma : float or array_like
        Standard deviation(s) of the Gaussian input (> 0).
    n : int, optional
        Number of nodes (Gauss-Hermite: 2..300) or nodes per piece.
    breakpoints : sequence of float, optional
        Non-negative abscissae of the pieces of ``f`` (see above).

    Returns
    -------
    N : float or ndarray
        Describing gain, same shape as ``sigma``.

    Raises
    ------
    ValueError
        If ``sigma``, ``n`` or ``breakpoints`` is not admissible, or ``f`` is not
        callable, not vectorized, not odd, or returns non-finite values.

    Examples
    --------
    >>> import numpy as np
    >>> round(odd_function(lambda x: x**3, 2.0), 10)   # E[x^4]/sigma^2 = 3 sigma^2
    12.0
    """
    s = _check_sigma(sigma)
    if not callable(f):
        raise ValueError(f"f must be callable, got {f!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got n={n!r}")
    sf = s.reshape(-1)
    if breakpoints is None:
        if n > _N_MAX_HERMITE:
            raise ValueError(f"n must be <= {_N_MAX_HERMITE} for Gauss-Hermite, got n={n!r}")
        t, w = hermegauss(int(n))
        x = np.outer(sf, t)                       # (n_sigma, n)
        fx = _eval_odd(f, x)
        N = (fx * (w * t)).sum(axis=1) / (_SQRT2PI * sf)
        return _out(s, N.reshape(s.shape))

    try:
        bp = np.asarray(breakpoints, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"breakpoints must be a sequence of numbers, got {breakpoints!r}") from exc
    if np.any(~np.isfinite(bp)) or np.any(bp < 0.0):
        raise ValueError(f"breakpoints must be finite and >= 0, got {breakpoints!r}")
    u, wu = leggauss(int(n))                      # nodes on (-1, 1)
    N = np.empty(sf.shape)
    for i, si in enumerate(sf):
        # Pieces in units of sigma t = x/sigma.
        tb = bp / si
        t_end = min(_T_CAP, (tb.max() if tb.size else 0.0) + _T_TAIL)
        tb = np.unique(np.concatenate(([0.0], tb[tb < t_end], [t_end])))
        a, b = _split_pieces(tb)
        half = 0.5 * (b - a)
        t = (0.5 * (a + b))[:, None] + half[:, None] * u[None, :]   # (pieces, n)
        wt = half[:, None] * wu[None, :]
        ft = _eval_odd(f, si * t)
        # N = 2/(sigma^2) int_0^inf x f(x) exp(-x^2/2s^2)/(s sqrt(2pi)) dx, x = s t
        N[i] = 2.0 * np.sum(wt * t * ft * np.exp(-0.5 * t * t)) / (_SQRT2PI * si)
    return _out(s, N.reshape(s.shape))


# ----------------------------------------------------------------------- dispatch
#: Element kinds known to :func:`ridf_gain`: required and optional parameters.
KINDS: dict[str, tuple[tuple[str, ...], dict[str, float]]] = {
    "coulomb": (("T_c",), {}),
    "saturation": (("delta",), {"k": 1.0}),
    "dead_zone": (("delta",), {"k": 1.0}),
    "linear": (("k",), {}),
}

_FUNCS = {"coulomb": coulomb, "saturation": saturation, "dead_zone": dead_zone, "linear": linear}


def ridf_gain(kind: str, params: Mapping[str, float], sigma):
    """Describing gain of a named element kind, as used by the plant description.

    Parameters
    ----------
    kind : {"coulomb", "saturation", "dead_zone", "linear"}
        Element kind (``design.json`` ``model.elements[*].kind``).
    params : mapping
        ``coulomb``: ``T_c``; ``saturation`` and ``dead_zone``: ``delta`` and
        optionally ``k`` (default 1); ``linear``: ``k``.
    sigma : float or array_like
        Standard deviation(s) of the element's Gaussian input (> 0).

    Returns
    -------
    N : float or ndarray

    Raises
    ------
    ValueError
        If ``kind`` is unknown, a required parameter is missing, an unknown
        parameter is given, or a value is not admissible (the message names it).

    Examples
    --------
    >>> round(ridf_gain("coulomb", {"T_c": 0.1}, 0.5), 6)
    0.159577
    """
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"unknown element kind {kind!r}; known kinds: {sorted(KINDS)}")
    if not isinstance(params, Mapping):
        raise ValueError(f"params for kind {kind!r} must be a mapping, got {params!r}")
    required, optional = KINDS[kind]
    unknown = sorted(set(params) - set(required) - set(optional))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for kind {kind!r}; expected {list(required) + list(optional)}")
    missing = [p for p in required if p not in params]
    if missing:
        raise ValueError(f"missing parameter(s) {missing} for kind {kind!r}")
    kwargs = dict(optional)
    kwargs.update(params)
    return _FUNCS[kind](sigma, **kwargs)

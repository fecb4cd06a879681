"""Inverse random-input describing function (IRIDF): synthesis of a nonlinear element.

Step 15 of the QLQG/LTR procedure (paper Fig. 10; Suzuki 1985): given the
designed quasi-linear gain ``N_c(sigma)`` of the compensator's element over an
operating range ``[sigma_min, sigma_max]`` (Fig. 9), find an odd, monotone
non-decreasing function ``f`` whose random-input describing function
``N(sigma) = E[x f(x)] / sigma^2`` (``x`` Gaussian, zero mean, standard
deviation ``sigma``) is ``N_c(sigma)``.

The result is a table ``(x, f)`` as stored in ``design.json``
(``qlqg_ltr.nonlinearity``): ``x[0] = 0 < x[1] < ... < x[n]``, ``f[0] = 0``,
``f`` non-decreasing; the function is the linear interpolation of the table
for ``0 <= v <= x[n]``, ``f[n]`` beyond, and odd, ``f(-v) = -f(v)``
(:func:`table_eval`).

Why it is solved the way it is: for odd ``f``,
``sigma^3 sqrt(pi/2) N(sigma) = int_0^inf x f(x) exp(-x^2/(2 sigma^2)) dx``,
i.e. ``sigma^3 sqrt(2 pi) N(sigma) / 4`` is the Laplace transform of
``f(sqrt(t))`` at ``s = 1/(2 sigma^2)``. Inverting a Laplace transform is
ill-posed, so the inversion is done as a constrained, regularized
least-squares problem: the RIDF of a piecewise-linear table is *linear* in
the table values (:func:`ridf_matrix`, exact closed forms), ``f`` is the
cumulative sum of non-negative increments (monotonicity as bounds), the
residual is the *relative* RIDF error on a log-spaced sigma grid, and a small
penalty on the second differences of ``f`` picks a smooth solution among the
near-equivalent ones. The result is always checked by computing the RIDF of
the table again (:func:`table_ridf`).

``validate_table`` is the controller FMU's own check
(:func:`controller_fmu.model.validate_table`, numpy only), so a table this
module accepts is one the compensator accepts; scipy is imported lazily by the
functions that need it.
"""
from __future__ import annotations

import math

import numpy as np

# The table format is the compensator's: one check, the numpy-only one the
# controller FMU runs at instantiation.
from controller_fmu.model import validate_table

__all__ = [
    "validate_table",
    "table_eval",
    "ridf_matrix",
    "table_ridf",
    "synthesize",
    "DEFAULT_TOL",
]

#: Acceptance bar of :func:`synthesize`: max relative RIDF error over the range.
DEFAULT_TOL = 0.02

_SQRT2PI = math.sqrt(2.0 * math.pi)
_GAMMA_3_2 = math.sqrt(math.pi) / 2.0


# ------------------------------------------------------------------------ tables
def table_eval(x, f, v):
    """Evaluate the table function: odd, linear interpolation, constant beyond.

    ``phi(v) = sgn(v) * interp(|v|; x, f)`` with ``phi(v) = sgn(v) f[n]`` for
    ``|v| > x[n]``. NumPy only.

    Parameters
    ----------
    x, f : array_like
        A table accepted by :func:`validate_table`.
    v : float or array_like
        Input(s), finite.

    Returns
    -------
    phi : float or ndarray, shape of ``v``

    Raises
    ------
    ValueError
        If the table is invalid or ``v`` is not finite.
    """
    xa, fa = validate_table(x, f)
    va = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(va)):
        raise ValueError(f"v must be finite, got {v!r}")
    # np.interp holds the end values beyond the table: f[n] for |v| > x[n].
    out = np.sign(va) * np.interp(np.abs(va), xa, fa)
    return float(out) if va.ndim == 0 else out


# ------------------------------------------------------------------- exact RIDF
def _check_sigma(sigma, name="sigma"):
    try:
        s = np.asarray(sigma, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be positive finite numbers, got {sigma!r}") from exc
    if s.size == 0:
        raise ValueError(f"{name} must not be empty")
    bad = ~np.isfinite(s) | (s <= 0.0)
    if np.any(bad):
        raise ValueError(f"{name} must be positive and finite, got {name}={s.reshape(-1)[np.argmax(bad.reshape(-1))]!r}")
    return s


def _pdiff(a, t):
    """``P(a, t[:, k+1]) - P(a, t[:, k])`` for rows ``t`` ascending from ``t[:, 0] >= 0``.

    ``P`` is the regularized lower incomplete gamma function. A segment
    starting below 1 takes the difference of the lower function, a segment in
    the far tail that of the upper one (``Q(a, t_k) - Q(a, t_k+1)``), so
    neither end loses digits. Each node value is computed once and shared by
    the two segments that meet there (the special functions are the cost of
    an IRIDF synthesis).
    """
    from scipy.special import gammainc, gammaincc

    lower = t[:, :-1] < 1.0                       # segments taken from P
    need_p = np.zeros(t.shape, dtype=bool)
    need_p[:, :-1] |= lower
    need_p[:, 1:] |= lower
    need_q = np.zeros(t.shape, dtype=bool)
    need_q[:, :-1] |= ~lower
    need_q[:, 1:] |= ~lower
    P = np.zeros(t.shape)
    Q = np.zeros(t.shape)
    P[need_p] = gammainc(a, t[need_p])
    Q[need_q] = gammaincc(a, t[need_q])
    return np.where(lower, P[:, 1:] - P[:, :-1], Q[:, :-1] - Q[:, 1:])


def ridf_matrix(x, sigma):
    """Matrix ``M`` with ``N(sigma_i) = sum_k M[i, k] f[k]`` for the table on ``x``.

    The RIDF of the table function is linear in the table values. With the
    Gaussian weight ``w(x) = exp(-x^2/(2 sigma^2))``, ``f`` linear between
    ``x[k-1]`` and ``x[k]`` and ``f[n]`` beyond ``x[n]``::

        N(sigma) = 2/(sqrt(2 pi) sigma^3) [ sum_k int_{x[k-1]}^{x[k]} x f(x) w dx
                                            + f[n] int_{x[n]}^inf x w dx ]

    and each piece uses, with ``A = a^2/(2 sigma^2)``, ``B = b^2/(2 sigma^2)``
    and the regularized incomplete gamma function ``P``::

        J1 = int_a^b x   w dx = sigma^2 (P(1, B) - P(1, A)),
        J2 = int_a^b x^2 w dx = sqrt(2) sigma^3 Gamma(3/2) (P(3/2, B) - P(3/2, A)).

    Parameters
    ----------
    x : array_like, shape (n+1,)
        Table abscissae (``x[0] = 0``, strictly ascending).
    sigma : float or array_like
        Standard deviation(s) of the Gaussian input (> 0).

    Returns
    -------
    M : ndarray, shape ``sigma.shape + (n+1,)``
        Column ``k`` multiplies ``f[k]`` (column 0 multiplies ``f[0] = 0``).

    Raises
    ------
    ValueError
        If ``x`` is not a valid table abscissa or ``sigma`` is not positive and finite.
    """
    xa, _ = validate_table(x, np.zeros(np.size(x)))
    s = _check_sigma(sigma)
    sf = s.reshape(-1, 1)
    a, b = xa[:-1], xa[1:]
    h = b - a
    t = xa * xa / (2.0 * sf * sf)         # A = a^2/(2 sigma^2) = t[:, :-1], B = t[:, 1:]
    J1 = sf**2 * _pdiff(1.0, t)
    J2 = math.sqrt(2.0) * sf**3 * _GAMMA_3_2 * _pdiff(1.5, t)
    # f on [a, b] = f_left (b - x)/h + f_right (x - a)/h
    left = (b * J1 - J2) / h
    right = (J2 - a * J1) / h
    M = np.zeros((sf.shape[0], xa.size))
    M[:, :-1] += left
    M[:, 1:] += right
    # constant tail f[n] on [x[n], inf): int x w = sigma^2 exp(-x[n]^2 / (2 sigma^2))
    M[:, -1] += sf[:, 0] ** 2 * np.exp(-xa[-1] ** 2 / (2.0 * sf[:, 0] ** 2))
    M *= 2.0 / (_SQRT2PI * sf**3)
    return M.reshape(s.shape + (xa.size,))


def table_ridf(x, f, sigma):
    """Exact RIDF ``N(sigma) = E[v phi(v)]/sigma^2`` of the table function ``phi``.

    ``phi`` is :func:`table_eval` of ``(x, f)``; the integral is evaluated in
    closed form (:func:`ridf_matrix`), vectorized in ``sigma``. This is the
    check applied to every synthesized table.

    Parameters
    ----------
    x, f : array_like
        A table accepted by :func:`validate_table`.
    sigma : float or array_like
        Standard deviation(s) of the Gaussian input (> 0).

    Returns
    -------
    N : float or ndarray, shape of ``sigma``

    Raises
    ------
    ValueError
        If the table is invalid or ``sigma`` is not positive and finite.
    """
    xa, fa = validate_table(x, f)
    s = _check_sigma(sigma)
    N = ridf_matrix(xa, s) @ fa
    return float(N) if s.ndim == 0 else N


# -------------------------------------------------------------------- synthesis
def _target(sigma, N):
    """Validate the designed relation and return its log-log interpolant."""
    s = _check_sigma(sigma)
    try:
        n_c = np.asarray(N, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"N must be positive finite numbers, got {N!r}") from exc
    if s.ndim != 1 or n_c.shape != s.shape:
        raise ValueError(f"sigma and N must be 1-D of equal length, got shapes {s.shape} and {n_c.shape}")
    if s.size < 2:
        raise ValueError(f"need at least 2 points of the designed relation, got {s.size}")
    bad = ~np.isfinite(n_c) | (n_c <= 0.0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"N must be positive and finite, got N[{i}] = {n_c[i]!r}")
    order = np.argsort(s)
    s, n_c = s[order], n_c[order]
    if np.any(np.diff(s) <= 0.0):
        i = int(np.argmax(np.diff(s) <= 0.0))
        raise ValueError(f"sigma values must be distinct, got sigma = {s[i]!r} twice")
    ls, ln = np.log(s), np.log(n_c)

    def target(q):
        # power law between design points: exact for the Coulomb relation 1/sigma
        return np.exp(np.interp(np.log(q), ls, ln))

    return s, n_c, target


def _curvature(x):
    """Rows ``x_k^2 f''(x_k)`` (divided differences) at the nodes k = 2..n-1, acting on f[1:].

    Scale-free (invariant to scaling x) and zero for straight lines, so
    neither a relay (constant beyond x[1]) nor a linear zone is penalized.
    """
    n = x.size - 1
    h = np.diff(x)
    D = np.zeros((max(n - 2, 0), n))
    for r, k in enumerate(range(2, n)):
        hl, hr = h[k - 1], h[k]
        c = 2.0 * x[k] ** 2 / (hl + hr)
        # columns are f[1:], so node j sits in column j - 1
        D[r, k - 2] += c / hl
        D[r, k - 1] -= c / hl + c / hr
        D[r, k] += c / hr
    return D


def _prune(x, f, rtol=1e-9):
    """Remove interior points at which the table is collinear with its neighbours.

    Greedy: point k is dropped when the chord from the last kept point to
    point k+1 passes through every point in between (k and the ones dropped
    before it) within ``rtol * max|f|``, so the pruned table deviates from the
    original by at most that. Points 0, 1 and the last are kept (x[1] fixes
    the first segment's slope).
    """
    atol = rtol * max(float(np.max(np.abs(f))), 1e-300)
    keep = [0, 1]
    for k in range(2, x.size - 1):
        i = keep[-1]
        j = np.arange(i + 1, k + 1)
        chord = f[i] + (f[k + 1] - f[i]) * (x[j] - x[i]) / (x[k + 1] - x[i])
        if np.max(np.abs(f[j] - chord)) > atol:
            keep.append(k)
    keep.append(x.size - 1)
    keep = np.array(sorted(set(keep)))
    return x[keep], f[keep]


def _zero_table(sigma, N, x_max):
    """The table of the zero function if every designed gain is exactly 0, else None.

    A linear plant (``T_c = 0``) has the describing gain 0 at every sigma, and
    so has the compensator's element; the zero function ``f = 0`` is the only
    odd function whose RIDF is 0 everywhere (``E[x f(x)] = 0`` for every
    Gaussian with ``f`` monotone forces ``f = 0``), so no fit is needed.
    """
    s = _check_sigma(sigma)
    try:
        n_c = np.asarray(N, dtype=float)
    except (TypeError, ValueError):
        return None                     # _target names the bad value
    if n_c.shape != s.shape or s.ndim != 1 or s.size < 2 or np.any(n_c != 0.0):
        return None
    x_hi = 3.0 * float(np.max(s)) if x_max is None else x_max
    if not (isinstance(x_hi, (int, float, np.floating)) and math.isfinite(x_hi) and x_hi > 0.0):
        raise ValueError(f"x_max must be a finite number > 0, got x_max={x_hi!r}")
    x, f = validate_table([0.0, float(x_hi)], [0.0, 0.0])
    return x, f


def _check_fit_options(n_points, n_fit, n_check, reg, tol, prune):
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or not 3 <= n_points <= 400:
        raise ValueError(f"n_points must be an integer in 3..400, got n_points={n_points!r}")
    for name, val in (("n_fit", n_fit), ("n_check", n_check)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {name}={val!r}")
    if isinstance(reg, bool) or not (isinstance(reg, (int, float)) and math.isfinite(reg) and reg >= 0.0):
        raise ValueError(f"reg must be a finite number >= 0, got reg={reg!r}")
    if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be a finite number > 0, got tol={tol!r}")
    if not isinstance(prune, (bool, np.bool_)):
        raise ValueError(f"prune must be true or false, got prune={prune!r}")


def _abscissae(s_lo, s_hi, x_min, x_max, n_points):
    """The table's x: 0 and ``n_points - 1`` log-spaced points in ``[x_min, x_max]``
    (default ``[sigma_min/20, 3 sigma_max]``)."""
    x_lo = s_lo / 20.0 if x_min is None else x_min
    x_hi = 3.0 * s_hi if x_max is None else x_max
    for name, val in (("x_min", x_lo), ("x_max", x_hi)):
        if not (isinstance(val, (int, float, np.floating)) and math.isfinite(val) and val > 0.0):
            raise ValueError(f"{name} must be a finite number > 0, got {name}={val!r}")
    if not x_lo < x_hi:
        raise ValueError(f"x_min must be < x_max, got x_min={x_lo!r}, x_max={x_hi!r}")
    return np.concatenate(([0.0], np.geomspace(x_lo, x_hi, n_points - 1)))


def _fit_table(A_fit, D2, r, f_ref):
    """The table's ``f`` from the bounded least squares (BVLS) for the increments
    ``d >= 0``, with the curvature penalty of weight ``r``."""
    from scipy.optimize import lsq_linear

    A = np.vstack([A_fit, math.sqrt(r) * D2]) if r > 0 else A_fit
    b = np.concatenate([np.ones(A_fit.shape[0]), np.zeros(D2.shape[0] if r > 0 else 0)])
    sol = lsq_linear(A, b, bounds=(0.0, np.inf), method="bvls", lsmr_tol=None)
    d = np.maximum(sol.x, 0.0)
    return np.concatenate(([0.0], f_ref * np.cumsum(d)))


def _accepted(x, f, prune, tol, s_chk, n_chk_t):
    """The table that met ``tol``, pruned if asked, validated."""
    if prune:
        x, f = _prune(x, f)
        err_p = float(np.max(np.abs(table_ridf(x, f, s_chk) / n_chk_t - 1.0)))
        if err_p > tol:  # cannot happen for a collinear pruning; kept as a guard
            raise ValueError(f"pruned IRIDF table missed the {tol:.3g} bar: {err_p:.4g}")
    validate_table(x, f)
    return x, f


def synthesize(sigma, N, *, n_points: int = 48, reg: float = 1e-6, tol: float = DEFAULT_TOL,
               x_min: float | None = None, x_max: float | None = None, n_fit: int = 240,
               n_check: int = 801, prune: bool = True):
    """IRIDF synthesis (paper step 15, Fig. 10): a monotone odd table whose RIDF is N(sigma).

    Solves, for non-negative increments ``d`` of ``f = cumsum(d)`` (so ``f``
    is non-decreasing with ``f[0] = 0``)::

        min_d  sum_i (N_tab(sigma_i; f) / N_c(sigma_i) - 1)^2
               + reg * sum_k (x[k]^2 f''(x[k]) / f_ref)^2              (k >= 2)

    on ``n_fit`` log-spaced ``sigma_i`` in ``[sigma_min, sigma_max]`` (plus the
    given points), with ``N_tab`` exact (:func:`ridf_matrix`), ``f_ref =
    max(N_c sigma)`` the relay-equivalent level, ``f''`` by divided
    differences, and ``N_c`` the log-log interpolant of the given relation
    (a power law between design points: exact for Coulomb's ``1/sigma``, an
    approximation otherwise, so give enough points of a curved relation).
    The scale-free curvature penalty vanishes on straight lines and leaves
    out the first segment, so neither a linear zone nor a relay-like jump
    near 0 costs anything. The table's
    abscissae are ``0`` and ``n_points - 1`` log-spaced points from ``x_min``
    (default ``sigma_min/20``) to ``x_max`` (default ``3 sigma_max``). If the
    result misses ``tol`` the fit is repeated with ``reg`` reduced 100-fold
    twice and then without penalty; the first table meeting ``tol`` is
    returned.

    Parameters
    ----------
    sigma : array_like, shape (m,)
        Standard deviations of the element's input at the design points (> 0,
        distinct, m >= 2), e.g. ``sigma_z2`` of the operating points (Fig. 9).
    N : array_like, shape (m,)
        Designed describing gains ``N_c`` at those points (> 0), or all
        exactly 0 (a linear plant, ``T_c = 0``): then the table is the zero
        function ``x = [0, x_max]``, ``f = [0, 0]``, whose RIDF is 0 exactly.
    n_points : int, optional
        Table length including ``x = 0`` (3..400), default 48.
    reg : float, optional
        Weight of the smoothness penalty (>= 0), default 1e-6.
    tol : float, optional
        Max relative RIDF error accepted over ``[sigma_min, sigma_max]``
        (checked on ``n_check`` log-spaced points and the given points),
        default 0.02 (2 %).
    x_min, x_max : float, optional
        First non-zero and last abscissa of the table (``0 < x_min < x_max``).
    n_fit, n_check : int, optional
        Sizes of the fitting and checking sigma grids.
    prune : bool, optional
        Drop interior points where the table is collinear to 1e-9 of
        ``f_ref`` (the function is unchanged; fewer segments for the
        compensator to integrate). The first two points and the last are
        always kept. Default True.

    Returns
    -------
    x, f : ndarray, shape (<= n_points,)
        The table (valid for :func:`validate_table`).

    Raises
    ------
    ValueError
        If an argument is not admissible, or if no table meets ``tol`` (the
        message gives the max relative error reached and where).

    Examples
    --------
    >>> import numpy as np
    >>> s = np.geomspace(0.02, 20.0, 7)
    >>> x, f = synthesize(s, np.sqrt(2 / np.pi) * 0.1 / s)     # Coulomb, T_c = 0.1
    >>> bool(abs(f[-1] - 0.1) < 0.002)
    True
    """
    zero = _zero_table(sigma, N, x_max)
    if zero is not None:
        return zero
    s_pts, n_pts, target = _target(sigma, N)
    _check_fit_options(n_points, n_fit, n_check, reg, tol, prune)
    s_lo, s_hi = float(s_pts[0]), float(s_pts[-1])
    x = _abscissae(s_lo, s_hi, x_min, x_max, n_points)
    s_fit = np.union1d(np.geomspace(s_lo, s_hi, n_fit), s_pts)
    s_chk = np.union1d(np.geomspace(s_lo, s_hi, n_check), s_pts)
    n_fit_t, n_chk_t = target(s_fit), target(s_chk)
    f_ref = float(np.max(n_fit_t * s_fit))

    # Unknowns: increments d_j >= 0 of g = f / f_ref, j = 1..n (f[0] = 0).
    n = n_points - 1
    T = np.tril(np.ones((n, n)))                       # g[1:] = T d
    A_fit = (ridf_matrix(x, s_fit)[:, 1:] * f_ref / n_fit_t[:, None]) @ T
    D2 = _curvature(x) @ T
    M_chk = ridf_matrix(x, s_chk)

    best = None
    for r in (reg, reg * 1e-2, reg * 1e-4, 0.0) if reg > 0 else (0.0,):
        f = _fit_table(A_fit, D2, r, f_ref)
        rel = M_chk @ f / n_chk_t - 1.0
        i = int(np.argmax(np.abs(rel)))
        err = abs(float(rel[i]))
        if best is None or err < best[0]:
            best = (err, float(s_chk[i]))
        if err <= tol:
            return _accepted(x, f, prune, tol, s_chk, n_chk_t)
    err, s_at = best
    raise ValueError(
        f"IRIDF synthesis missed the {tol:.3g} bar: max relative RIDF error {err:.4g} "
        f"at sigma={s_at:.4g} (n_points={n_points}, reg={reg:g})")

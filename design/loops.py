"""The loops of the design and their frequency responses (python-control).

Generic in the matrices of the paper (``N, B, C, G, H``); the frequency
responses and singular values come from python-control (``control.ss``,
``control.singular_values_response``, the systems' own ``T(s)`` evaluation),
not from hand-written loops.

* :func:`target_loop`: ``G_f(s) = C (sI - N)^{-1} H``, Eq. (7) (Fig. 5).
* :func:`compensator`: ``K(s) = G (sI - N + BG + HC)^{-1} H``, Eq. (23).
* :func:`plant`: ``P(s) = C (sI - N)^{-1} B`` (the design plant, Eq. 36/40).
* :func:`loop`: ``T(s) = P(s) K(s)``, the loop broken at the plant output:
  the recovered loop (Fig. 6, ``N_comp = N_plant``), the LQG/LTR compensator
  with the statistically linearized plant at an operating point (Fig. 7), and
  the QLQG/LTR compensator model with its own describing gain (Fig. 12).
* :func:`sensitivity`, :func:`complementary_sensitivity`: ``S = (I + T)^{-1}``
  and ``T (I + T)^{-1}``.
* :func:`singular_values`, :func:`singular_values_db` and
  :func:`crossover_frequency`: the singular values of Fig. 5-7, 12 and the
  gain crossover of spec 2.

The checks of specs 2-4 on these loops are in :mod:`design.spec_checks`.

Sign convention: the compensator of Eq. (37)-(38) gives ``u = K(s) (r - y)``
(``z' = ... + H (y - Cz - r)``, ``u = -Gz``), a negative-feedback loop with
loop transfer ``T = P K``.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np

from .errors import DesignError

__all__ = [
    "DEFAULT_OMEGA",
    "plant",
    "target_loop",
    "compensator",
    "loop",
    "sensitivity",
    "complementary_sensitivity",
    "singular_values",
    "singular_values_db",
    "crossover_frequency",
]

#: Default frequency grid [rad/s]: the paper's figures span about 1e-2..1e4;
#: 100 points per decade (python-control evaluates a state-space response
#: one frequency at a time, so the grid size is the cost of an analysis).
DEFAULT_OMEGA = np.logspace(-2.0, 4.0, 601)


# --------------------------------------------------------------------- checks
def _square(name, A):
    try:
        A = np.asarray(A, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name} must be a real matrix, got {A!r}") from exc
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise DesignError(f"{name} must be a square matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise DesignError(f"{name} must be finite, got {A.tolist()}")
    return A


def _matrix(name, M, rows=None, cols=None, vector_as=None):
    """Validate a real finite matrix; a 1-D vector is read as a column or row."""
    try:
        M = np.asarray(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name} must be a real matrix, got {M!r}") from exc
    if M.ndim == 1 and vector_as == "column":
        M = M.reshape(-1, 1)
    elif M.ndim == 1 and vector_as == "row":
        M = M.reshape(1, -1)
    if M.ndim != 2 or (rows is not None and M.shape[0] != rows) or (cols is not None and M.shape[1] != cols):
        want = f"({rows if rows is not None else '*'}, {cols if cols is not None else '*'})"
        raise DesignError(f"{name} must have shape {want}, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise DesignError(f"{name} must be finite, got {M.tolist()}")
    return M


def _omega(omega):
    if omega is None:
        return DEFAULT_OMEGA
    try:
        w = np.asarray(omega, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"omega must be positive frequencies, got {omega!r}") from exc
    if w.size < 2 or not np.all(np.isfinite(w)) or np.any(w <= 0.0) or np.any(np.diff(w) <= 0.0):
        raise DesignError("omega must hold >= 2 finite, positive, strictly increasing frequencies [rad/s]")
    return w


def _plant_matrices(N, B, C):
    """``N`` square, ``B`` with n rows (a vector is a column), ``C`` with n columns (a vector is a row)."""
    N = _square("N", N)
    n = N.shape[0]
    B = _matrix("B", B, rows=n, vector_as="column")
    C = _matrix("C", C, cols=n, vector_as="row")
    return N, B, C


def _system(name, sys):
    if not isinstance(sys, ct.LTI):
        raise DesignError(f"{name} must be a python-control LTI system, got {type(sys).__name__}")
    return sys


# ------------------------------------------------------------------ transfers
def plant(N, B, C):
    """Design plant ``P(s) = C (sI - N)^{-1} B`` (Eq. 36; Eq. 40 for the linear plant).

    Parameters
    ----------
    N : (n, n) array_like
        Plant matrix (statistically linearized ``N(sigma_x)`` or linear ``A``).
    B : (n, m) array_like
        Input matrix (a 1-D array is a column).
    C : (p, n) array_like
        Output matrix (a 1-D array is a row).

    Returns
    -------
    control.StateSpace

    Raises
    ------
    DesignError
        If a matrix has the wrong shape or non-finite entries.
    """
    N, B, C = _plant_matrices(N, B, C)
    return ct.ss(N, B, C, np.zeros((C.shape[0], B.shape[1])))


def target_loop(N, C, H):
    """Target filter loop ``G_f(s) = C (sI - N)^{-1} H``, Eq. (7) (paper Fig. 5).

    Parameters
    ----------
    N : (n, n) array_like
        Design plant matrix.
    C : (p, n) array_like
        Output matrix.
    H : (n, p) array_like
        Filter gain, Eq. (9) (a 1-D array is a column).

    Returns
    -------
    control.StateSpace

    Raises
    ------
    DesignError
        If a matrix has the wrong shape or non-finite entries.

    Examples
    --------
    >>> import numpy as np
    >>> Gf = target_loop([[0.0]], [[1.0]], [11.18])      # 11.18 / s
    >>> round(crossover_frequency(Gf), 2)
    11.18
    """
    N = _square("N", N)
    n = N.shape[0]
    C = _matrix("C", C, cols=n, vector_as="row")
    H = _matrix("H", H, rows=n, cols=C.shape[0], vector_as="column")
    return ct.ss(N, H, C, np.zeros((C.shape[0], C.shape[0])))


def compensator(N, B, C, G, H):
    """Model-based compensator ``K(s) = G (sI - N + BG + HC)^{-1} H``, Eq. (23).

    With ``N`` the compensator's plant model: the linear ``A`` for the
    LQG/LTR compensator, ``N(sigma_z)`` (the describing gain ``N_c`` of the
    compensator's element) for the QLQG/LTR compensator at an operating point.

    Parameters
    ----------
    N : (n, n) array_like
        Compensator model matrix.
    B : (n, m) array_like
        Input matrix.
    C : (p, n) array_like
        Output matrix.
    G : (m, n) array_like
        Control gain, Eq. (15) (a 1-D array is a row).
    H : (n, p) array_like
        Filter gain, Eq. (9) (a 1-D array is a column).

    Returns
    -------
    control.StateSpace
        Input ``r - y`` (p), output ``u`` (m).

    Raises
    ------
    DesignError
        If a matrix has the wrong shape or non-finite entries.
    """
    N, B, C = _plant_matrices(N, B, C)
    n = N.shape[0]
    G = _matrix("G", G, rows=B.shape[1], cols=n, vector_as="row")
    H = _matrix("H", H, rows=n, cols=C.shape[0], vector_as="column")
    return ct.ss(N - B @ G - H @ C, H, G, np.zeros((G.shape[0], C.shape[0])))


def loop(N_plant, B, C, G, H, N_comp=None):
    """Loop transfer at the plant output ``T(s) = P(s) K(s)`` (paper Fig. 6, 7, 12).

    ``P(s) = C (sI - N_plant)^{-1} B`` and ``K(s)`` of Eq. (23) built on
    ``N_comp``. As ``rho -> 0``, ``T(s) -> G_f(s)`` (Eq. 25, loop transfer
    recovery).

    Parameters
    ----------
    N_plant : (n, n) array_like
        Plant matrix: ``A`` (Fig. 6) or the statistically linearized
        ``N(sigma_x)`` at an operating point (Fig. 7, 12).
    B, C, G, H : array_like
        As in :func:`compensator`.
    N_comp : (n, n) array_like, optional
        Compensator model matrix; default ``N_plant`` (the recovered loop).
        ``A`` for the LQG/LTR compensator (Fig. 7), ``N(sigma_z)`` for the
        QLQG/LTR compensator (Fig. 12).

    Returns
    -------
    control.StateSpace
        2n states (plant, compensator).

    Raises
    ------
    DesignError
        If a matrix has the wrong shape or non-finite entries.
    """
    P = plant(N_plant, B, C)
    K = compensator(N_plant if N_comp is None else N_comp, B, C, G, H)
    return P * K


def _square_loop(T):
    """``T`` after checking that the loop is square (as many outputs as inputs)."""
    if T.ninputs != T.noutputs:
        raise DesignError(f"the loop T must be square, got {T.noutputs}x{T.ninputs}")
    return T


def _identity(p):
    return ct.ss(np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0)), np.eye(p))


def sensitivity(T):
    """Output sensitivity ``S(s) = (I + T(s))^{-1}`` of the loop ``T``.

    Raises
    ------
    DesignError
        If ``T`` is not a square python-control LTI system.
    """
    T = _square_loop(_system("T", T))
    return ct.feedback(_identity(T.noutputs), T)


def complementary_sensitivity(T):
    """Closed-loop (complementary sensitivity) ``T(s) (I + T(s))^{-1}``; raises as :func:`sensitivity`."""
    T = _square_loop(_system("T", T))
    return ct.feedback(T, np.eye(T.noutputs))


def singular_values(sys, omega=None):
    """Singular values of ``sys(j omega)``, by ``control.singular_values_response``.

    Parameters
    ----------
    sys : control.LTI
    omega : array_like, optional
        Frequencies [rad/s], positive, increasing; default :data:`DEFAULT_OMEGA`.

    Returns
    -------
    sv : ndarray, shape (min(p, m), len(omega))
        Descending along the first axis.

    Raises
    ------
    DesignError
        If ``sys`` is not an LTI system or ``omega`` is not admissible.
    """
    return _sv(_system("sys", sys), _omega(omega))


def _sv(sys, w):
    """Singular values of sys at the (already validated) frequencies w."""
    w = np.asarray(w, dtype=float).reshape(-1)
    resp = ct.singular_values_response(sys, w)
    # (n_sv, 1, n_w) regardless of squeezing; 'fresp' is the pre-0.10.1 name
    data = resp.frdata if hasattr(resp, "frdata") else resp.fresp
    sv = np.abs(np.asarray(data)).reshape(-1, w.size)
    if not np.all(np.isfinite(sv)):
        raise DesignError("singular values are not finite (a pole on the imaginary axis at a grid frequency?)")
    return sv


def singular_values_db(sys, omega=None):
    """Singular values of ``sys(j omega)`` in dB (``20 log10``), as plotted in Fig. 5-7, 12."""
    return 20.0 * np.log10(singular_values(sys, omega))


def crossover_frequency(T, omega=None):
    """Gain crossover: the lowest frequency where ``sigma_max(T(j w))`` falls through 1.

    Located on the grid, interpolated linearly in ``(log w, log sigma)``
    (exact for a power-law loop such as ``11.18/s``), then refined by bisection
    on the system's own frequency response.

    Parameters
    ----------
    T : control.LTI
        Loop transfer.
    omega : array_like, optional
        Search grid [rad/s]; default :data:`DEFAULT_OMEGA`.

    Returns
    -------
    w_c : float
        Crossover frequency [rad/s].

    Raises
    ------
    DesignError
        If the loop gain does not fall through 0 dB on the grid.
    """
    T = _system("T", T)
    w = _omega(omega)
    return _crossover(T, w, singular_values(T, w)[0])


def _crossover(T, w, sv_max):
    """Crossover from sigma_max on the grid w, refined on the state-space system T."""
    lg = np.log(sv_max)
    idx = np.nonzero((lg[:-1] > 0.0) & (lg[1:] <= 0.0))[0]
    if idx.size == 0:
        # A loop of the servo crosses outside the grid when a describing gain far from the
        # linear one (a nearly stuck load) moves it by decades: search beyond, a decade at a time.
        for k in range(1, 13):
            if lg[0] <= 0.0:
                w0, w1 = w[0] * 10.0 ** -k, w[0] * 10.0 ** (1 - k)
            elif lg[-1] > 0.0:
                w0, w1 = w[-1] * 10.0 ** (k - 1), w[-1] * 10.0 ** k
            else:
                break
            g0, g1 = (math.log(v) for v in _sigma_max(_response(T, [w0, w1])))
            if g0 > 0.0 >= g1:
                return _refine_crossover(T, w0, w1, g0, g1)
        raise DesignError(
            f"the loop gain does not cross 0 dB between {w[0]:g} and {w[-1]:g} rad/s "
            f"(sigma_max from {math.exp(lg[0]):.3g} to {math.exp(lg[-1]):.3g})")
    i = int(idx[0])
    return _refine_crossover(T, w[i], w[i + 1], lg[i], lg[i + 1])


def _refine_crossover(T, w0, w1, g0, g1):
    """Root of log sigma_max(T(jw)) in the bracket [w0, w1] (g0 > 0 >= g1: the logs there)."""
    lw0, lw1 = math.log(w0), math.log(w1)
    # log-log interpolation, then a few secant/bisection (regula falsi) steps on T itself
    for _ in range(30):
        lw = lw0 - g0 * (lw1 - lw0) / (g1 - g0)
        g = math.log(_sigma_max(_response(T, [math.exp(lw)]))[0])
        if abs(g) < 1e-13 or lw1 - lw0 < 1e-14:
            break
        if g > 0.0:
            lw0, g0 = lw, g
        else:
            lw1, g1 = lw, g
    return math.exp(lw)


def _response(T, w):
    """``T(j w)`` by python-control (``LTI.__call__``), stacked as (len(w), p, m)."""
    w = np.asarray(w, dtype=float).reshape(-1)
    return np.moveaxis(np.asarray(T(1j * w, squeeze=False)).reshape(T.noutputs, T.ninputs, w.size), 2, 0)


def _sigma_max(resp):
    """Largest singular value of each (p, m) matrix of a stacked response (as
    ``control.singular_values_response`` computes it); finite, or a DesignError."""
    sv = np.linalg.svd(resp, compute_uv=False)[:, 0]
    if not np.all(np.isfinite(sv)):
        raise DesignError("singular values are not finite (a pole on the imaginary axis at a grid frequency?)")
    return sv

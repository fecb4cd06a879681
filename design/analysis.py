"""Frequency-domain analysis of TFL, LTR and statistically linearized loops (python-control).

Generic in the matrices of the paper (``N, B, C, G, H``); the frequency
responses and singular values come from python-control (``control.ss``,
``control.singular_values_response``, the systems' own ``T(s)`` evaluation),
not from hand-written loops. The spec checks evaluate a loop only near where
their results lie (coarse to fine, :func:`check_specs`), since python-control
evaluates a state-space response one frequency at a time.

* :func:`target_loop`: ``G_f(s) = C (sI - N)^{-1} H``, Eq. (7) (Fig. 5).
* :func:`compensator`: ``K(s) = G (sI - N + BG + HC)^{-1} H``, Eq. (23).
* :func:`plant`: ``P(s) = C (sI - N)^{-1} B`` (the design plant, Eq. 36/40).
* :func:`loop`: ``T(s) = P(s) K(s)``, the loop broken at the plant output:
  the recovered loop (Fig. 6, ``N_comp = N_plant``), the LQG/LTR compensator
  with the statistically linearized plant at an operating point (Fig. 7), and
  the QLQG/LTR compensator model with its own describing gain (Fig. 12).
* :func:`sensitivity`, :func:`complementary_sensitivity`: ``S = (I + T)^{-1}``
  and ``T (I + T)^{-1}``.
* :func:`crossover_frequency` and :func:`check_specs`: the paper's
  specifications 2-4 (section 3), each as a :class:`SpecResult` ready for
  ``design.json`` ``"specs"``; :func:`design_specs` applies them to a
  complete design over all operating points (Fig. 12; Fig. 7 optionally).

Sign convention: the compensator of Eq. (37)-(38) gives ``u = K(s) (r - y)``
(``z' = ... + H (y - Cz - r)``, ``u = -Gz``), a negative-feedback loop with
loop transfer ``T = P K``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .errors import DesignError

__all__ = [
    "DEFAULT_OMEGA",
    "DEFAULT_COARSE_PER_DECADE",
    "plant",
    "target_loop",
    "compensator",
    "loop",
    "sensitivity",
    "complementary_sensitivity",
    "singular_values",
    "singular_values_db",
    "crossover_frequency",
    "SpecResult",
    "check_specs",
    "specs_to_dict",
    "operating_point_specs",
    "design_specs",
]

#: Default frequency grid [rad/s]: the paper's figures span about 1e-2..1e4;
#: 100 points per decade (python-control evaluates a state-space response
#: one frequency at a time, so the grid size is the cost of an analysis).
DEFAULT_OMEGA = np.logspace(-2.0, 4.0, 601)

#: :func:`check_specs` evaluates the loop first on about this many grid points
#: per decade (every 10th point of :data:`DEFAULT_OMEGA`), then on every grid
#: point next to where a result lies.
DEFAULT_COARSE_PER_DECADE = 10.0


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
    """Closed-loop (complementary sensitivity) ``T(s) (I + T(s))^{-1}``.

    Raises
    ------
    DesignError
        If ``T`` is not a square python-control LTI system.
    """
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


class _SpecResponse:
    """``sigma_max`` of the loop ``T``, of ``S`` and of ``T_cl`` on a fixed grid, evaluated on demand.

    Each grid frequency is evaluated once, by python-control, whichever
    quantity needs it; ``S = (I + T)^{-1}`` and ``T_cl = T (I + T)^{-1}`` come
    from the loop response by the same algebra as python-control's FRD
    ``feedback`` (``S = feedback(I, T)``, ``T_cl = feedback(T, I)``).
    """

    def __init__(self, T, w):
        self.T, self.w = T, w
        self.sv = np.full((3, w.size), np.nan)      # rows: T, S, T_cl
        self.done = np.zeros(w.size, dtype=bool)

    def evaluate(self, idx):
        """Evaluate the grid points ``idx`` not yet evaluated."""
        todo = np.unique(np.asarray(idx, dtype=int))
        todo = todo[~self.done[todo]]
        if todo.size:
            L = _response(self.T, self.w[todo])
            try:
                inv = np.linalg.inv(np.eye(L.shape[1])[np.newaxis] + L)
            except np.linalg.LinAlgError as exc:
                raise DesignError("I + T(jw) is singular at a grid frequency "
                                  "(a closed-loop pole on the imaginary axis)") from exc
            self.sv[:, todo] = _sigma_max(np.concatenate([L, inv, L @ inv])).reshape(3, -1)
            self.done[todo] = True


def _windows(idx, values, kind):
    """Grid points between the neighbours of the local maxima (``kind="max"``)
    or of all local extrema (``"extrema"``, interior points only) of
    ``values`` sampled at the ascending grid points ``idx``."""
    out = []
    if idx.size < 3:
        return out
    if kind == "max":
        left = np.concatenate(([-np.inf], values[:-1]))
        right = np.concatenate((values[1:], [-np.inf]))
        marks = np.nonzero((values >= left) & (values >= right))[0]
    else:
        marks = 1 + np.nonzero(np.diff(values)[:-1] * np.diff(values)[1:] <= 0.0)[0]
    for j in marks:
        out.append(np.arange(idx[max(j - 1, 0)], idx[min(j + 1, idx.size - 1)] + 1))
    return out


def _first_bracket(idx, lg):
    """First ``i`` with ``lg[i] > 0 >= lg[i+1]`` at neighbouring grid points ``idx[i], idx[i]+1``."""
    ok = (np.diff(idx) == 1) & (lg[:-1] > 0.0) & (lg[1:] <= 0.0)
    hits = np.nonzero(ok)[0]
    return int(hits[0]) if hits.size else None


# ---------------------------------------------------------------------- specs
@dataclass(frozen=True)
class SpecResult:
    """One design specification checked on a loop.

    Attributes
    ----------
    name : str
    value : float
        Measured value (in ``unit``).
    bound : float or tuple of float
        Upper bound, or ``(low, high)`` band.
    passed : bool
    margin : float
        Distance to the bound in ``unit``, positive when passed.
    unit : str
    description : str
    """

    name: str
    value: float
    bound: float | tuple[float, float]
    passed: bool
    margin: float
    unit: str
    description: str = ""
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready dict with the ``design.json`` keys value, bound, pass, margin."""
        d = {"value": float(self.value),
             "bound": list(map(float, self.bound)) if isinstance(self.bound, tuple) else float(self.bound),
             "pass": bool(self.passed), "margin": float(self.margin), "unit": self.unit,
             "description": self.description}
        d.update(self.extra)
        return d


def _finite_positive(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
            or not math.isfinite(v) or v <= 0:
        raise DesignError(f"{name} must be a finite number > 0, got {name}={v!r}")
    return float(v)


def _finite(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
        raise DesignError(f"{name} must be a finite number, got {name}={v!r}")
    return float(v)


def check_specs(T, omega=None, *, bounds=None, crossover_target=10.0, crossover_factor=1.25,
                crossover_band=None, s_bound_db=-20.0, s_band=1.0, t_bound_db=-20.0, t_band=100.0,
                coarse_per_decade=DEFAULT_COARSE_PER_DECADE):
    """The specifications 2-4 (section 3) on a loop ``T(s)``, plus closed-loop stability.

    The bounds are the paper's unless ``bounds`` (a
    :class:`design.specs.SpecBounds`, e.g. a plant file's ``[specs]``) or the
    individual keywords give others.

    * ``"closed_loop_stability"``: max real part of the poles of
      ``T (I + T)^{-1}`` (bound 0; margin is its negative). Specs on ``S``
      and ``T_cl`` only mean something for a stable closed loop.
    * ``"crossover"`` (spec 2, "about 10 rad/s"): the gain crossover
      :func:`crossover_frequency` within the band ``crossover_band`` =
      ``(low, high)``, by default ``[target/factor, target*factor]`` (10 rad/s
      within a factor 1.25: 8 to 12.5 rad/s, which holds the paper's TFL
      crossover 11.18 rad/s); margin in rad/s to the nearer band edge.
    * ``"sensitivity"`` (spec 3): ``max sigma_max(S(jw))`` in dB for
      ``w <= s_band`` (1 rad/s) below ``s_bound_db`` (-20 dB); margin in dB.
    * ``"complementary_sensitivity"`` (spec 4): ``max sigma_max(T_cl(jw))`` in
      dB for ``w >= t_band`` (100 rad/s, up to the grid's end) below
      ``t_bound_db`` (-20 dB); margin in dB.

    The band edges are added to the grid, so the maxima include them.

    The maxima and the crossover are those of the whole grid, found coarse to
    fine (python-control evaluates a state-space response one frequency at a
    time, so evaluating 600 frequencies per loop would dominate a design):
    the loop response first on every k-th grid point (about
    ``coarse_per_decade`` per decade, plus the grid ends and band edges), then
    on every grid point between the coarse neighbours of each coarse local
    maximum of ``sigma_max(S)`` and ``sigma_max(T_cl)`` in their bands (band
    edges included), of the first coarse bracket of the crossover and of the
    gain's coarse extrema below it. This gives the whole grid's result unless
    a peak narrower than the coarse spacing hides between two coarse samples
    without making a coarse local maximum there (a resonance does make one:
    its skirts raise the nearest samples); ``coarse_per_decade=None``
    evaluates every grid point.

    Parameters
    ----------
    T : control.LTI
        Loop transfer at the plant output (:func:`loop`).
    omega : array_like, optional
        Frequency grid [rad/s]; default :data:`DEFAULT_OMEGA` (1e-2..1e4).
    bounds : design.specs.SpecBounds or mapping, optional
        All the specification values at once (its ``check_options()``); it
        replaces the individual keywords below.
    crossover_target, crossover_factor, s_bound_db, s_band, t_bound_db, t_band : float
        The specification values (see above); ``crossover_factor > 1``.
    crossover_band : (float, float), optional
        The crossover band ``(low, high)`` [rad/s], ``0 < low < high``; replaces
        ``crossover_target`` and ``crossover_factor``.
    coarse_per_decade : float or None, optional
        Density of the first, coarse pass (> 0), default
        :data:`DEFAULT_COARSE_PER_DECADE`; None evaluates every grid point
        (as does a grid no denser than it).

    Returns
    -------
    dict of str to SpecResult

    Raises
    ------
    DesignError
        If an argument is not admissible or the loop gain has no crossover
        on the grid.
    """
    T = _system("T", T)
    w = _omega(omega)
    if bounds is not None:
        from .specs import SpecBounds
        opts = SpecBounds.from_dict(bounds).check_options()
        crossover_band, s_bound_db, s_band = opts["crossover_band"], opts["s_bound_db"], opts["s_band"]
        t_bound_db, t_band = opts["t_bound_db"], opts["t_band"]
    if crossover_band is None:
        crossover_target = _finite_positive("crossover_target", crossover_target)
        crossover_factor = _finite_positive("crossover_factor", crossover_factor)
        if crossover_factor <= 1.0:
            raise DesignError(f"crossover_factor must be > 1, got crossover_factor={crossover_factor!r}")
        lo, hi = crossover_target / crossover_factor, crossover_target * crossover_factor
        crossover_text = f"gain crossover about {crossover_target:g} rad/s (within a factor {crossover_factor:g})"
    else:
        try:
            lo, hi = crossover_band
        except (TypeError, ValueError) as exc:
            raise DesignError(f"crossover_band must be (low, high), got {crossover_band!r}") from exc
        lo, hi = _finite_positive("crossover_band low", lo), _finite_positive("crossover_band high", hi)
        if lo >= hi:
            raise DesignError(f"crossover_band must have low < high, got crossover_band={crossover_band!r}")
        crossover_text = f"gain crossover in {lo:g} ... {hi:g} rad/s"
    s_band = _finite_positive("s_band", s_band)
    t_band = _finite_positive("t_band", t_band)
    s_bound_db = _finite("s_bound_db", s_bound_db)
    t_bound_db = _finite("t_bound_db", t_bound_db)
    if coarse_per_decade is not None:
        coarse_per_decade = _finite_positive("coarse_per_decade", coarse_per_decade)
    if not (w[0] <= s_band <= w[-1] and w[0] <= t_band <= w[-1]):
        raise DesignError(f"s_band={s_band:g} and t_band={t_band:g} must lie in the grid {w[0]:g}..{w[-1]:g} rad/s")

    if not isinstance(T, ct.StateSpace):
        T = ct.ss(T)
    _square_loop(T)
    # The loop response is evaluated only where the results lie (coarse to
    # fine, see the docstring): python-control evaluates a state-space
    # response one frequency at a time.
    w_all = np.union1d(w, [s_band, t_band])
    n = w_all.size
    s_idx = np.nonzero(w_all <= s_band)[0]
    t_idx = np.nonzero(w_all >= t_band)[0]
    resp = _SpecResponse(T, w_all)
    if coarse_per_decade is None:
        coarse_stride = 1
    else:          # grid points per decade over the coarse density (rounding spared)
        coarse_stride = max(1, int((n - 1) / math.log10(w_all[-1] / w_all[0]) / coarse_per_decade + 1e-9))
    # pass 1: every coarse_stride-th grid point, the grid ends and the band edges
    coarse = np.unique(np.concatenate([np.arange(0, n, coarse_stride), [n - 1, s_idx[-1], t_idx[0]]]))
    resp.evaluate(coarse)
    # pass 2: every grid point next to where a result lies on the coarse samples
    if coarse_stride > 1:
        lg = np.log(resp.sv[0, coarse])
        down = np.nonzero((lg[:-1] > 0.0) & (lg[1:] <= 0.0))[0]
        if down.size == 0:
            fine = [np.arange(n)]            # no coarse crossover: search the whole grid
        else:
            k = int(down[0])
            # the first coarse bracket, and the gain's coarse extrema below it
            # (a dip or bump through 0 dB could hide between two samples there)
            fine = [np.arange(coarse[k], coarse[k + 1] + 1)] + _windows(coarse[:k + 2], lg[:k + 2], "extrema")
        cs, ct_ = coarse[coarse <= s_idx[-1]], coarse[coarse >= t_idx[0]]
        fine += _windows(cs, resp.sv[1, cs], "max") + _windows(ct_, resp.sv[2, ct_], "max")
        resp.evaluate(np.concatenate(fine))
    done = np.nonzero(resp.done)[0]
    out = {}

    T_cl = complementary_sensitivity(T)
    re_max = float(np.max(np.real(ct.poles(T_cl)))) if T_cl.nstates else -math.inf
    out["closed_loop_stability"] = SpecResult(
        "closed_loop_stability", re_max, 0.0, re_max < 0.0, -re_max, "1/s",
        "max real part of the closed-loop poles (must be < 0)")

    lg = np.log(resp.sv[0, done])
    i = _first_bracket(done, lg)
    if i is None:      # then the whole grid is evaluated: raises naming the gain range
        w_c = _crossover(T, w_all, resp.sv[0])
    else:
        w_c = _refine_crossover(T, w_all[done[i]], w_all[done[i + 1]], lg[i], lg[i + 1])
    out["crossover"] = SpecResult(
        "crossover", w_c, (lo, hi), lo <= w_c <= hi, min(w_c - lo, hi - w_c), "rad/s",
        f"spec 2: {crossover_text}")

    s_db = float(20.0 * np.log10(np.max(resp.sv[1, s_idx[resp.done[s_idx]]])))
    out["sensitivity"] = SpecResult(
        "sensitivity", s_db, s_bound_db, s_db < s_bound_db, s_bound_db - s_db, "dB",
        f"spec 3: max singular value of S below {s_bound_db:g} dB for w <= {s_band:g} rad/s",
        {"band_rad_s": [float(w_all[0]), s_band]})

    t_db = float(20.0 * np.log10(np.max(resp.sv[2, t_idx[resp.done[t_idx]]])))
    out["complementary_sensitivity"] = SpecResult(
        "complementary_sensitivity", t_db, t_bound_db, t_db < t_bound_db, t_bound_db - t_db, "dB",
        f"spec 4: max singular value of T/(1+T) below {t_bound_db:g} dB for w >= {t_band:g} rad/s",
        {"band_rad_s": [t_band, float(w_all[-1])]})
    return out


def specs_to_dict(specs):
    """``{name: SpecResult}`` to the JSON-ready ``design.json`` ``"specs"`` mapping."""
    return {name: r.to_dict() for name, r in specs.items()}


# ------------------------------------------------------- design-level specs
def _R_value(R):
    a = np.asarray(R, dtype=float).reshape(-1)
    return float(a[0]) if a.size == 1 else a.tolist()


def operating_point_specs(plant, H, G, points, *, compensator_gains="operating_point",
                          omega=None, **spec_options):
    """Specs 2-4 on the statistically linearized loop at each operating point, worst case.

    At operating point ``i`` the loop is :func:`loop` with ``N_plant =
    plant.N(points[i].gains_plant)`` and the compensator model ``N_comp``:

    * ``compensator_gains="operating_point"``: ``plant.N(points[i].gains_compensator)``,
      the QLQG/LTR compensator with its describing gain ``N_c(sigma_z)``
      (paper Fig. 12);
    * a number or per-element array: ``plant.N(that)``, e.g. the linear gain
      1 of the LQG/LTR compensator (paper Fig. 7).

    Parameters
    ----------
    plant : design.plant.Plant
        Uses ``plant.N(gains)``, ``plant.B``, ``plant.C``.
    H : (n, p) array_like
        Filter gain, Eq. (9).
    G : (m, n) array_like
        Control gain used at every point (the final constant G, or the LQG/LTR G).
    points : sequence of design.iteration.OperatingPoint
        Uses ``R``, ``gains_plant`` and ``gains_compensator``.
    compensator_gains : "operating_point" or float or array_like
    omega : array_like, optional
        Frequency grid; default :data:`DEFAULT_OMEGA`.
    **spec_options
        Passed to :func:`check_specs` (bounds, bands, crossover tolerance).

    Returns
    -------
    dict
        ``{name: {"value", "bound", "pass", "margin", "unit", "description",
        "worst_R", "per_operating_point": [{"R", "value", "pass", "margin"}, ...]}}``
        where value/margin are those of the worst operating point (smallest
        margin) and ``pass`` holds when every point passes.

    Raises
    ------
    DesignError
        If ``points`` is empty or a loop cannot be analysed (no crossover).
    """
    points = list(points)
    if not points:
        raise DesignError("points must hold at least one operating point")
    per = []
    for op in points:
        gc = op.gains_compensator if isinstance(compensator_gains, str) and \
            compensator_gains == "operating_point" else compensator_gains
        T = loop(plant.N(op.gains_plant), plant.B, plant.C, G, H, N_comp=plant.N(gc))
        try:
            per.append((op, check_specs(T, omega, **spec_options)))
        except DesignError as exc:
            raise DesignError(f"spec check at operating point R={_R_value(op.R)!r} failed: {exc}") from exc
    out = {}
    for name in per[0][1]:
        rows = [{"R": _R_value(op.R), "value": float(r[name].value), "pass": bool(r[name].passed),
                 "margin": float(r[name].margin)} for op, r in per]
        k = int(np.argmin([row["margin"] for row in rows]))
        d = per[k][1][name].to_dict()
        d["pass"] = all(row["pass"] for row in rows)
        d["worst_R"] = rows[k]["R"]
        d["per_operating_point"] = rows
        out[name] = d
    return out


def design_specs(plant, tfl, lqg, points, G, *, omega=None, include_lqg_ltr=False, **spec_options):
    """The design's specs 2-4 (section 3) for ``design.json`` ``"specs"``.

    The QLQG/LTR control system (final constant ``G``, filter gain
    ``tfl.H``) with the statistically linearized plant and compensator at
    every operating point (paper Fig. 12), worst case over the points; see
    :func:`operating_point_specs`. With ``include_lqg_ltr=True`` the LQG/LTR
    comparison is added under names prefixed ``"lqg_ltr."``: the same specs
    with the linear compensator (``lqg.G``, describing gain
    ``lqg.linear_gain``) at every operating point (Fig. 7), which the paper
    reports failing for small inputs.

    Parameters
    ----------
    plant : design.plant.Plant
    tfl : design.tfl.TFL
        Uses ``tfl.H``.
    lqg : design.qlqg.LQGLTR
        Uses ``lqg.G`` and ``lqg.linear_gain`` (only with ``include_lqg_ltr``).
    points : sequence of design.iteration.OperatingPoint
    G : (m, n) array_like
        Final constant control gain of the QLQG/LTR compensator.
    omega : array_like, optional
    include_lqg_ltr : bool, optional
    **spec_options
        Passed to :func:`check_specs`.

    Returns
    -------
    dict of str to dict
        JSON-ready, each with ``value``, ``bound``, ``pass``, ``margin``.
    """
    out = operating_point_specs(plant, tfl.H, G, points, omega=omega, **spec_options)
    for d in out.values():
        d["loop"] = "QLQG/LTR compensator, statistically linearized plant and compensator (Fig. 12)"
    if include_lqg_ltr:
        lq = operating_point_specs(plant, tfl.H, lqg.G, points, compensator_gains=lqg.linear_gain,
                                   omega=omega, **spec_options)
        for name, d in lq.items():
            d["loop"] = "LQG/LTR compensator, statistically linearized plant (Fig. 7)"
            out["lqg_ltr." + name] = d
    return out

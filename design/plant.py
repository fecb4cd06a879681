"""Plant description: a linear part plus symmetric single-valued nonlinear elements.

The design plant of the paper, Eq. (1)-(3) and (36)::

    x' = A0 x + sum_k e_k tau_k + B u,   tau_k = -phi_k(c_k . x),   y = C x

Each element ``k`` is a symmetric (odd), single-valued function ``phi_k`` of the
linear combination ``c_k . x`` of the states (its *input row* ``c_k``); its
output enters the state equation through the *output column* ``e_k``.
Statistical linearization replaces ``phi_k(v)`` by ``N_k v`` with the
random-input describing gain ``N_k(sigma_k)`` (:mod:`design.ridf`), which gives
the statistically linearized plant matrix of Eq. (2)::

    N(sigma) = A0 - sum_k N_k(sigma_k) outer(e_k, c_k).

For the paper's servo (section 3) the only element is the Coulomb friction
``T_c sgn(x2)`` with ``c = [0, 1, 0, 0]`` and ``e = [0, 1/J_L, 0, 0]``, so that
``N`` is the matrix of Eq. (36). The servo's linear physics is taken from
:func:`plant_fmu.model.servo_matrices`, never retyped.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from plant_fmu.model import SERVO_DEFAULTS, servo_matrices

from . import ridf
from .errors import DesignError, DesignWarning

__all__ = [
    "DesignError",
    "Element",
    "Plant",
    "servo_plant",
    "plant_from_dict",
    "SERVO_PARAMETERS",
    "SERVO_BOX",
    "outside_box",
    "pbh_defects",
]

#: Names of the servo's physical parameters (section 3), all > 0.
SERVO_PARAMETERS = tuple(SERVO_DEFAULTS)

#: The servo box: the ranges of plausible position servos (SI units) over which
#: the design and ``qlqg run`` are tested (tests/test_servo_box.py: a seeded,
#: log-uniform corpus). The paper's servo (section 3) lies inside. A servo
#: outside it is designed all the same, with a :class:`~design.errors.DesignWarning`.
SERVO_BOX = {"J_m": (1e-6, 1e-3), "B_m": (0.0, 1e-2), "N_G": (5.0, 300.0), "K_G": (5e2, 1e7),
             "J_L": (1e-3, 10.0), "T_c": (0.0, 10.0)}

#: Units of the servo parameters, for messages.
SERVO_UNITS = {"J_m": "kg.m2", "B_m": "N.m.s/rad", "N_G": "", "K_G": "N.m/rad", "J_L": "kg.m2", "T_c": "N.m"}


def outside_box(parameters):
    """Messages for the servo parameters outside :data:`SERVO_BOX` (empty if all are inside).

    Examples
    --------
    >>> outside_box({"J_L": 50.0})
    ['J_L = 50 kg.m2 is outside the servo box 0.001 ... 10 kg.m2 over which the design is tested']
    """
    out = []
    for name, value in parameters.items():
        if name not in SERVO_BOX:
            continue
        lo, hi = SERVO_BOX[name]
        if not lo <= float(value) <= hi:
            unit = f" {SERVO_UNITS[name]}" if SERVO_UNITS[name] else ""
            out.append(f"{name} = {float(value):g}{unit} is outside the servo box {lo:g} ... {hi:g}{unit} "
                       "over which the design is tested")
    return out


def non_number(value):
    """``(entry,)`` for the first entry of a (nested) sequence that is not a real number, else None.

    A string (``"0.2"``) or a boolean (``true``) is not a number, although
    ``np.array(..., dtype=float)`` would read it as one.
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return None
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        for v in value:
            bad = non_number(v)
            if bad is not None:
                return bad
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return (value,)
    return None


def _numeric(name, value, kind):
    """Return value as a float array; DesignError naming it (and an entry that is not a number) otherwise."""
    bad = non_number(value)
    if bad is not None:
        raise DesignError(f"{name} must be a numeric {kind}, got the entry {bad[0]!r} (not a number) in "
                          f"{name} = {value!r}")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name} must be a numeric {kind}, got {value!r}") from exc


def _matrix(name, value):
    """Return value as a finite 2-D float array; DesignError naming it otherwise."""
    a = _numeric(name, value, "matrix")
    if a.ndim != 2:
        raise DesignError(f"{name} must be a 2-D matrix, got an array of shape {a.shape}")
    if a.size == 0:
        raise DesignError(f"{name} must not be empty, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DesignError(f"{name} must be finite, got {a.tolist()}")
    return a


def _vector(name, value, n):
    """Return value as a finite float vector of length n; DesignError otherwise."""
    v = _numeric(name, value, "vector")
    if v.ndim == 2 and 1 in v.shape:
        v = v.reshape(-1)
    if v.ndim != 1 or v.size != n:
        raise DesignError(f"{name} must be a vector of length n = {n}, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise DesignError(f"{name} must be finite, got {v.tolist()}")
    if not np.any(v):
        raise DesignError(f"{name} must not be all zeros")
    return v


#: Servo parameters that may be 0, as in :func:`plant_fmu.model.validate_servo_parameters`:
#: ``T_c = 0`` is the linear plant (section 4.1's LQG/LTR case), ``B_m = 0`` an undamped motor.
_NONNEGATIVE = ("B_m", "T_c")


def _parameter(name, value):
    """Return a physical parameter as a float (> 0, or >= 0 for B_m, T_c); DesignError otherwise.

    Only numbers are accepted: a bool (``J_L = true``) or a string
    (``T_c = "0.2"`` in TOML) is refused, never converted.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DesignError(f"plant parameter {name} must be a number, got {name}={value!r}")
    v = float(value)
    if name in _NONNEGATIVE:
        if not math.isfinite(v) or v < 0.0:
            raise DesignError(f"plant parameter {name} must be a finite number >= 0, got {name}={value!r}")
    elif not math.isfinite(v) or v <= 0.0:
        raise DesignError(f"plant parameter {name} must be a finite number > 0, got {name}={value!r}")
    return v


#: What a user can do about a PBH defect, by the property that fails.
_PBH_WAY_OUT = {
    "stabilizable": ("The input u does not reach it, so no compensator can move it (section 2.2): check B and "
                     "the couplings of A0 that lead from u to this mode (for the servo: the motor inertia J_m "
                     "and the gear stiffness K_G connect the torque to the load)."),
    "detectable": ("The measurement y does not see it, so no filter can estimate it (section 2.2): check C and "
                   "the couplings of A0 that lead from this mode to y (for the servo: the gear stiffness K_G "
                   "couples the motor to the measured load angle)."),
}


def _cluster_split(Ns, lk, r, m, eps):
    """How far rounding ``eps`` (a perturbation of that norm) can move the ``m`` eigenvalues of
    ``Ns`` within ``r`` of ``lk``: ``(eps (a + eps)^(m-1))^(1/m)`` with ``a`` the norm of the strictly
    upper part of their block of a Schur form (a Jordan block of size m with couplings a moves
    so, Lidskii). The couplings of a servo's integrator chain are those of its own states, not
    ``||N||`` (the gear's stiffness): a cluster {0, 0, -1.2e-5} of an integral design's plant with
    couplings 4 and 8 moves by 3.5e-3, where ``||N|| (8 n u)^(1/3)`` said 3 and dropped every
    operating point as "not controllable". Also capped by that cruder bound."""
    import scipy.linalg as sla

    T, _, sdim = sla.schur(Ns.astype(complex), output="complex", sort=lambda z: abs(z - lk) <= r)
    k = max(int(sdim), 1)
    a = float(np.linalg.norm(np.triu(T[:k, :k], 1), 2))
    split = (eps * (a + eps) ** (k - 1)) ** (1.0 / k)
    return min(max(split, eps), float(np.linalg.norm(Ns, 2)) * (eps / float(np.linalg.norm(Ns, 2))) ** (1.0 / m))


def pbh_defects(N, B, C):
    """Modes of ``N`` with Re >= 0 that are not controllable from B or not observable from C (PBH test).

    The test runs on the scaled system (:func:`design.scaling.state_scaling`),
    where the matrix entries are comparable, with tolerances from the
    computation: an eigenvalue ``lambda`` of the scaled ``N_s`` is uncertain by
    ``delta = 8 n u kappa(lambda) ||N_s||_2`` (``kappa`` its condition number,
    ``u`` the unit round-off), and by no more than ``||N_s||_2 (8 n u)^(1/m)``
    when it is one of ``m`` clustered eigenvalues (a Jordan block); a mode is unstable or marginal if
    ``Re lambda >= -delta``, and not controllable if the smallest singular
    value of ``[lambda I - N_s, B_s]`` is at most ``delta`` plus the rounding
    of that matrix, ``8 n u ||[lambda I - N_s, B_s]||_2`` (the same for
    ``[lambda I - N_s; C_s]``).

    Returns
    -------
    list of (complex, str)
        ``(lambda, "stabilizable" | "detectable")`` for each defect, the
        eigenvalue of the unscaled ``N``.
    """
    import scipy.linalg as sla

    from .scaling import state_scaling

    N = np.asarray(N, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = N.shape[0]
    d = state_scaling(N, B, C)
    Ns, Bs, Cs = N / d[:, None] * d[None, :], B / d[:, None], C * d[None, :]
    lam, W, V = sla.eig(Ns, left=True, right=True)
    eps = float(np.finfo(float).eps)
    norm_N = float(np.linalg.norm(Ns, 2))
    out = []
    u8 = 8.0 * n * eps
    for i, lk in enumerate(lam):
        w, v = W[:, i], V[:, i]
        kappa = float(np.linalg.norm(w) * np.linalg.norm(v) / max(abs(np.vdot(w, v)), eps))
        delta = u8 * kappa * norm_N
        # A defective eigenvalue (a Jordan block of size m: the plant's own integrator in
        # series with the integral design's, both at s = 0) has kappa ~ 1/u, but moves
        # only by ||N|| (8 n u)^(1/m) under the rounding (Lidskii). m is the cluster's
        # own size: the eigenvalues within the split of a block of the size counted so far,
        # grown until it holds (the widest split, (8 n u)^(1/n), took in a real pole of a
        # stiff servo's augmented plant beside the double integrator and made it "not
        # stabilizable": ||N_s|| = 1.5e5 with the gear at 1.4e5 rad/s, the pole at -24).
        m, r = 1, norm_N * u8
        while True:
            k = int(np.sum(np.abs(lam - lk) <= r))
            if k <= m:
                break
            m, r = k, norm_N * u8 ** (1.0 / k)
        if m > 1:
            delta = min(delta, _cluster_split(Ns, lk, r, m, u8 * norm_N))
        if lk.real < -delta:
            continue
        M = lk * np.eye(n) - Ns
        for label, K in (("stabilizable", np.hstack([M, Bs])), ("detectable", np.vstack([M, Cs]))):
            s = np.linalg.svd(K, compute_uv=False)
            if s[-1] <= delta + 8.0 * n * eps * s[0]:
                out.append((complex(lk), label))
    return out


@dataclass(frozen=True, eq=False)
class Element:
    """One symmetric single-valued nonlinear element of the plant.

    Parameters
    ----------
    kind : str
        Element kind known to :func:`design.ridf.ridf_gain` (``"coulomb"``,
        ``"saturation"``, ``"dead_zone"``, ``"linear"``).
    params : mapping
        Its parameters, e.g. ``{"T_c": 0.1}`` for Coulomb friction.
    input_row : (n,) array_like
        ``c``: the element's input is ``c . x``.
    output_col : (n,) array_like
        ``e``: the element's output ``tau = -phi(c . x)`` enters as ``x' += e tau``.
    """

    kind: str
    params: dict
    input_row: np.ndarray
    output_col: np.ndarray

    def gain(self, sigma):
        """Random-input describing gain ``N(sigma)`` of this element (design.ridf)."""
        try:
            return ridf.ridf_gain(self.kind, self.params, sigma)
        except ValueError as exc:
            raise DesignError(f"element {self.kind!r}: {exc}") from exc

    def to_dict(self):
        """JSON-ready dictionary (``design.json`` ``model.elements[*]``)."""
        return {"kind": self.kind, "params": dict(self.params),
                "input_row": self.input_row.tolist(), "output_col": self.output_col.tolist()}


@dataclass(frozen=True, eq=False)
class Plant:
    """Design plant: linear part (A0, B, C) and nonlinear elements, Eq. (1)-(3).

    Construct with :func:`servo_plant` (the paper's servo), :func:`plant_from_dict`
    or directly; the constructor validates shapes and finiteness, and that the
    linearized plant with every element replaced by a unit gain (the LQG/LTR
    plant of section 4.1) is stabilizable and detectable.

    Parameters
    ----------
    A0 : (n, n) array_like
        Linear part of the state matrix (elements taken out).
    B : (n, m) array_like
        Input matrix.
    C : (p, n) array_like
        Output matrix.
    elements : sequence of Element or mapping
        The nonlinear elements (mappings as in ``design.json``).
    parameters : mapping, optional
        Physical parameters the matrices were built from (recorded in
        ``design.json`` ``"plant"``); ``None`` for a plant given by matrices.
    check_gains : float or sequence of float, optional
        Describing gains at which stabilizability and detectability are
        checked on construction (default 1.0 for every element).

    Raises
    ------
    DesignError
        Naming the bad shape, value or the failing property.
    """

    A0: np.ndarray
    B: np.ndarray
    C: np.ndarray
    elements: tuple = ()
    parameters: dict | None = None
    check_gains: object = field(default=1.0, repr=False)

    def __post_init__(self):
        A0 = _matrix("A0", self.A0)
        n = A0.shape[0]
        if A0.shape != (n, n):
            raise DesignError(f"A0 must be square, got shape {A0.shape}")
        B = _matrix("B", self.B)
        if B.shape[0] != n:
            raise DesignError(f"B must have n = {n} rows (as A0), got shape {B.shape}")
        C = _matrix("C", self.C)
        if C.shape[1] != n:
            raise DesignError(f"C must have n = {n} columns (as A0), got shape {C.shape}")
        if isinstance(self.elements, (str, bytes)) or not isinstance(self.elements, Sequence):
            raise DesignError(f"elements must be a sequence of elements, got {self.elements!r}")
        elements = tuple(self._element(i, e, n) for i, e in enumerate(self.elements))
        params = None if self.parameters is None else dict(self.parameters)
        for name, value in (("A0", A0), ("B", B), ("C", C), ("elements", elements),
                            ("parameters", params)):
            object.__setattr__(self, name, value)
        for a in (A0, B, C):
            a.setflags(write=False)
        gains = self._gains("check_gains", self.check_gains)
        self.check_linearized(gains, what="the linearized plant (unit describing gains, section 4.1)")

    @staticmethod
    def _element(i, e, n):
        if isinstance(e, Mapping):
            unknown = sorted(set(e) - {"kind", "params", "input_row", "output_col"})
            if unknown:
                raise DesignError(f"element {i}: unknown key(s) {unknown}")
            missing = [k for k in ("kind", "input_row", "output_col") if k not in e]
            if missing:
                raise DesignError(f"element {i}: missing key(s) {missing}")
            e = Element(e["kind"], e.get("params", {}), e["input_row"], e["output_col"])
        if not isinstance(e, Element):
            raise DesignError(f"element {i} must be an Element or a mapping, got {e!r}")
        if not isinstance(e.params, Mapping):
            raise DesignError(f"element {i}: params must be a mapping, got {e.params!r}")
        el = Element(e.kind, dict(e.params), _vector(f"element {i} input_row", e.input_row, n),
                     _vector(f"element {i} output_col", e.output_col, n))
        try:   # validates kind and parameters (names, values) in one place
            ridf.ridf_gain(el.kind, el.params, 1.0)
        except ValueError as exc:
            raise DesignError(f"element {i}: {exc}") from exc
        el.input_row.setflags(write=False)
        el.output_col.setflags(write=False)
        return el

    # ----------------------------------------------------------------- sizes
    @property
    def n(self):
        """Number of states."""
        return self.A0.shape[0]

    @property
    def m(self):
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def p(self):
        """Number of outputs."""
        return self.C.shape[0]

    @property
    def n_elements(self):
        """Number of nonlinear elements."""
        return len(self.elements)

    def _gains(self, name, gains):
        g = np.array(gains, dtype=float).reshape(-1)
        if g.size == 1:
            g = np.full(self.n_elements, float(g[0]))
        if g.size != self.n_elements:
            raise DesignError(f"{name} must have one gain per element ({self.n_elements}), got {gains!r}")
        if not np.all(np.isfinite(g)):
            raise DesignError(f"{name} must be finite, got {gains!r}")
        return g

    # --------------------------------------------------------------- physics
    def N(self, gains):
        """Statistically linearized plant matrix, Eq. (2) / (36).

        ``N = A0 - sum_k N_k outer(e_k, c_k)`` with the describing gains ``N_k``.

        Parameters
        ----------
        gains : float or (n_elements,) array_like
            Describing gains ``N_k`` (a scalar is used for every element).

        Returns
        -------
        N : (n, n) ndarray
        """
        g = self._gains("gains", gains)
        N = np.array(self.A0)
        for gk, el in zip(g, self.elements):
            N -= gk * np.outer(el.output_col, el.input_row)
        return N

    def input_rows(self):
        """``(n_elements, n)`` matrix whose rows are the elements' input rows ``c_k``."""
        return np.array([el.input_row for el in self.elements]).reshape(self.n_elements, self.n)

    def describing_gains(self, sigma):
        """Describing gains ``N_k(sigma_k)`` of all elements (Eq. (2), step 10)."""
        s = np.asarray(sigma, dtype=float).reshape(-1)
        if s.size != self.n_elements:
            raise DesignError(f"sigma must have one value per element ({self.n_elements}), got {sigma!r}")
        return np.array([el.gain(float(sk)) for sk, el in zip(s, self.elements)])

    def check_linearized(self, gains, what=None):
        """Check that [N, B] is stabilizable and [N, C] detectable (PBH test).

        Section 2.2: "[N, B] must be stabilizable and [N, C] must be detectable".

        Parameters
        ----------
        gains : float or (n_elements,) array_like
            Describing gains at which ``N`` is formed.
        what : str, optional
            Description used in the error message.

        Raises
        ------
        DesignError
            Naming the unstable mode that is not controllable or not observable.
        """
        g = self._gains("gains", gains)
        what = what or f"the linearized plant at describing gains {g.tolist()}"
        for lk, label in pbh_defects(self.N(g), self.B, self.C):
            noun = "controllable from u" if label == "stabilizable" else "observable from y"
            raise DesignError(
                f"{what} is not {label}: its mode at s = {complex(lk):.6g} (Re >= 0) is not {noun}. "
                + _PBH_WAY_OUT[label])

    # ------------------------------------------------------------------- I/O
    def to_dict(self):
        """``design.json`` ``"model"`` dictionary (A0, B, C, elements)."""
        return {"A0": self.A0.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
                "elements": [el.to_dict() for el in self.elements]}

    def __eq__(self, other):
        if not isinstance(other, Plant):
            return NotImplemented
        return (self.to_dict() == other.to_dict()) and (self.parameters == other.parameters)

    __hash__ = None


def servo_plant(**parameters):
    """The paper's position servo with Coulomb friction (section 3, Eq. (36)).

    Parameters
    ----------
    **parameters : float
        Any of ``J_m, B_m, N_G, K_G, J_L, T_c`` (SI units, numbers: each > 0,
        ``B_m`` and ``T_c`` >= 0); the others default to
        :data:`plant_fmu.model.SERVO_DEFAULTS`. ``T_c = 0`` is the linear
        plant: the describing gain of its friction element is 0 at every
        sigma, and the QLQG/LTR design degenerates to LQG/LTR.

    Returns
    -------
    Plant
        Linear part from :func:`plant_fmu.model.servo_matrices` and one
        ``"coulomb"`` element with ``T_c`` acting on ``x2`` through ``1/J_L``.

    Raises
    ------
    DesignError
        For an unknown parameter name, a value that is not a number (a bool or
        a string is refused), or a value out of range.

    Examples
    --------
    >>> p = servo_plant(T_c=0.2)
    >>> p.elements[0].params
    {'T_c': 0.2}
    """
    unknown = sorted(set(parameters) - set(SERVO_PARAMETERS))
    if unknown:
        raise DesignError(f"unknown servo parameter(s) {unknown}; known: {list(SERVO_PARAMETERS)}")
    values = dict(SERVO_DEFAULTS)
    values.update(parameters)
    values = {k: _parameter(k, values[k]) for k in SERVO_PARAMETERS}
    for message in outside_box(values):
        warnings.warn(message + "; it is designed all the same", DesignWarning, stacklevel=2)
    A0, B, C, c_f, e_f = servo_matrices(values["J_m"], values["B_m"], values["N_G"],
                                        values["K_G"], values["J_L"])
    coulomb = Element("coulomb", {"T_c": values["T_c"]}, c_f, e_f)
    return Plant(A0, B, C, (coulomb,), parameters=values)


def plant_from_dict(data):
    """Build a plant from a mapping (a plant file's content or design.json parts).

    Accepted forms:

    * servo parameters, flat (``{"T_c": 0.2}``) or under ``"plant"``
      (``{"plant": {"J_L": 0.05}}``): :func:`servo_plant`;
    * a numeric model under ``"model"`` (``A0``, ``B``, ``C``, ``elements`` as
      in ``design.json``), optionally with the parameters it came from under
      ``"plant"``.

    Other top-level keys than ``plant``, ``model`` and ``design`` (design
    options, read by :func:`design.qlqg.DesignOptions.from_dict`) are errors.

    Raises
    ------
    DesignError
        Naming the unknown key or the bad value.
    """
    if not isinstance(data, Mapping):
        raise DesignError(f"plant description must be a mapping, got {type(data).__name__}")
    data = dict(data)
    data.pop("design", None)
    if "model" in data:
        unknown = sorted(set(data) - {"model", "plant", "schema"})
        if unknown:
            raise DesignError(f"unknown plant-file key(s) {unknown} beside 'model'")
        model = data["model"]
        if not isinstance(model, Mapping):
            raise DesignError(f"'model' must be a mapping, got {model!r}")
        unknown = sorted(set(model) - {"A0", "B", "C", "elements"})
        missing = [k for k in ("A0", "B", "C") if k not in model]
        if unknown or missing:
            raise DesignError(f"'model' has unknown key(s) {unknown} / misses key(s) {missing}")
        params = data.get("plant")
        if params is not None and not isinstance(params, Mapping):
            raise DesignError(f"'plant' must be a mapping of parameters, got {params!r}")
        return Plant(model["A0"], model["B"], model["C"], tuple(model.get("elements", ())),
                     parameters=None if params is None else dict(params))
    if "plant" in data:
        unknown = sorted(set(data) - {"plant"})
        if unknown:
            raise DesignError(f"unknown plant-file key(s) {unknown} beside 'plant'")
        params = data["plant"]
        if not isinstance(params, Mapping):
            raise DesignError(f"'plant' must be a mapping of servo parameters, got {params!r}")
        return servo_plant(**params)
    return servo_plant(**data)

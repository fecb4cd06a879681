"""The compensator K(s) of a design as a python-control ``StateSpace``, and its export data.

For python-control and MATLAB users who take the compensator elsewhere:

* :func:`compensator_ss`: K(s) of Eq. (23) as ``control.StateSpace`` for the
  LQG/LTR compensator (section 4.1) or the QLQG/LTR compensator quasi-linearized
  at an operating point (its element replaced by a describing gain ``N_c``);
* :func:`export_data`: A, B, C, D of these, the gains G and H and the IRIDF table,
  as plain arrays (``cosim.export`` writes them as ``.mat`` or ``.json``).

Sign convention (the compensator FMUs', Eq. (37)-(38)): the FMU integrates
``z' = N z + B u + H (y - C z - r)`` and outputs ``u = -G z``. The StateSpace
here has exactly those states ``z`` (the FMU's ``z[1..4]``) and the input
``e = r - y``::

    z' = (N - B G - H C) z - H e,   u = -G z,

so ``u = K(s) (r - y)`` with ``K(s) = G (sI - N + BG + HC)^{-1} H`` of Eq. (23),
python-control's negative-feedback convention: ``control.feedback(P * K)`` is the
closed loop from r to y. For the FMU's own inputs (``y`` and ``r``, acting as
``y - r``), the transfer from ``y - r`` to ``u`` is ``-K(s)``.

An integral design (:mod:`design.integral`) is different: its compensator integrates the
error to the *prefiltered* command, so ``u = K(s) (r_f - y)`` with the command prefilter
``r_f = p/(s + p) r`` (``r_f' = p (r - r_f)``, ``p`` = ``integral["prefilter_rad_s"]``).
K(s) then has the augmented model's states and ``x_e = int (y - r_f) dt`` (the FMU's
``z[1..n+1]``; the FMU's last state ``z[n+2]`` is ``r_f``), and ``u = K(s) (r - y)`` does
not hold: :func:`export_data` writes :data:`INTEGRAL_CONVENTION` and the prefilter as a
state space beside K(s) (``prefilter``), and :data:`INTEGRAL_MODEL_EQUATIONS`.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DesignError

__all__ = ["CONVENTION", "INTEGRAL_CONVENTION", "MODEL_EQUATIONS", "INTEGRAL_MODEL_EQUATIONS", "compensator_ss",
           "prefilter_ss", "export_data"]

#: The sign convention, as written into exported files.
CONVENTION = ("u = K(s) (r - y), K(s) = G (sI - N + B G + H C)^-1 H (Eq. 23); "
              "realization z' = (N - B G - H C) z - H (r - y), u = -G z with z the compensator "
              "FMU's states z[1..n]; the FMU's input y - r maps to u through -K(s).")


#: How ``export_data(d)["model"]`` rebuilds the nonlinear compensator.
MODEL_EQUATIONS = ("z' = A0 z - sum_k output_col[k] phi_k(input_row[k] . z) + B u + H (y - C z - r), u = -G z; "
                   "phi = the IRIDF table (iridf: x, f; odd, linear between points, constant beyond x[-1]) "
                   "scaled by T_c_model / T_c for QLQG/LTR (G_qlqg), linear_gain * v for LQG/LTR (G_lqg)")
#: The integral design's convention, in place of :data:`CONVENTION`.
INTEGRAL_CONVENTION = ("integral design: u = K(s) (r_f - y) with the command prefilter r_f = p/(s + p) r "
                       "(r_f' = p (r - r_f), p = integral.prefilter_rad_s; the state space prefilter.A, B, C, D), "
                       "not u = K(s) (r - y); K(s) = lqg / qlqg A, B, C, D has the states z1..zn of the augmented "
                       "model and x_e = int (y - r_f) dt (the FMU's z[1..n+1]; its z[n+2] is r_f), input "
                       "e = r_f - y, and a pole at s = 0")
#: How ``export_data(d)["model"]`` rebuilds an integral design's compensator (the FMU's z[1..n+2]).
INTEGRAL_MODEL_EQUATIONS = ("z' = A0 z - sum_k output_col[k] phi_k(input_row[k] . z) + B u + H (x_e - C z), "
                            "x_e' = y - r_f, r_f' = p (r - r_f), u = -G z; A0, B, C the plant augmented with "
                            "the integrator of its output (C picks its last state), p = prefilter_rad_s; "
                            "phi = the IRIDF table (iridf: x, f; odd, linear between points, constant beyond "
                            "x[-1]) scaled by T_c_model / T_c for QLQG/LTR (G_qlqg), linear_gain * v for "
                            "LQG/LTR (G_lqg)")


def _element_gain(d, controller, R, sigma, N_c):
    """The describing gain(s) replacing the compensator's element(s)."""
    k = d.plant.n_elements
    if controller == "lqg":
        if any(v is not None for v in (R, sigma, N_c)):
            raise DesignError("the LQG/LTR compensator is linear: give no R, sigma or N_c")
        return np.full(k, float(d.lqg_ltr.linear_gain))
    given = [name for name, v in (("R", R), ("sigma", sigma), ("N_c", N_c)) if v is not None]
    if len(given) != 1:
        raise DesignError("the QLQG/LTR compensator is quasi-linearized at one operating point: give "
                          f"exactly one of R, sigma or N_c, got {given or 'none'}")
    if R is not None:
        known = [float(op.R) for op in d.operating_points]
        for op in d.operating_points:
            if _is_number(R) and math.isclose(float(op.R), float(R), rel_tol=1e-9):
                return np.asarray(op.gains_compensator, dtype=float).reshape(k)
        raise DesignError(f"R={R!r} is not an operating point of this design; known: {known}")
    if sigma is not None:
        s = np.asarray(sigma, dtype=float).reshape(-1)
        if s.size == 1:
            s = np.full(k, float(s[0]))
        if s.size != k or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise DesignError(f"sigma must be {k} finite number(s) > 0, got sigma={sigma!r}")
        if d.nonlinearity is None:
            raise DesignError("the design has no IRIDF table to quasi-linearize at a sigma")
        from .iridf import table_ridf
        return np.array([table_ridf(x, f, float(sk)) for (x, f), sk in zip(d.nonlinearity, s)])
    g = np.asarray(N_c, dtype=float).reshape(-1)
    if g.size == 1:
        g = np.full(k, float(g[0]))
    if g.size != k or not np.all(np.isfinite(g)):
        raise DesignError(f"N_c must be {k} finite number(s), got N_c={N_c!r}")
    return g


def _is_number(v):
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating))


def compensator_ss(d, controller="lqg", *, R=None, sigma=None, N_c=None):
    """The compensator K(s) of a design, Eq. (23), as a ``control.StateSpace``.

    Parameters
    ----------
    d : design.Design
    controller : {"lqg", "qlqg"}
        ``"lqg"``: the LQG/LTR compensator (section 4.1), the element replaced by
        ``lqg_ltr.linear_gain``, with ``lqg_ltr.control_gain`` (the
        ControllerLQG FMU). ``"qlqg"``: the QLQG/LTR compensator (Fig. 11) with
        the final constant ``G`` (the Controller FMU), its element replaced by
        the describing gain ``N_c`` given by exactly one of ``R``, ``sigma``, ``N_c``.
    R : float, optional
        An operating point of the design: ``N_c`` is the compensator's
        describing gain found there (Table 1, Fig. 9).
    sigma : float or sequence, optional
        Standard deviation of the element's input (``z2`` for the servo, rad/s):
        ``N_c`` is the RIDF of the shipped IRIDF table at sigma, the
        statistical linearization of the nonlinearity the FMU runs.
    N_c : float or sequence, optional
        The describing gain itself (e.g. the table's first slope ``f1/x1``, the
        FMU's exact linearization for signals inside its first segment).

    Returns
    -------
    control.StateSpace
        States ``z1..zn`` (the FMU's ``z``), input ``e = r - y``, output ``u``:
        ``A = N(N_c) - B G - H C``, ``B = -H``, ``C = -G``, ``D = 0``, so
        ``u = K(s) (r - y)`` (see the module docstring for the FMU's ``y - r``).
        For an integral design: states ``z1..zn, x_e``, input ``e = r_f - y``, so
        ``u = K(s) (r_f - y)`` with ``r_f`` from :func:`prefilter_ss`.

    Raises
    ------
    DesignError
        For an unknown controller, a missing or extra operating-point argument,
        or a bad value (the message names it).

    Examples
    --------
    >>> import design                                           # doctest: +SKIP
    >>> from design.export import compensator_ss                # doctest: +SKIP
    >>> d = design.read_design("build/design.json")             # doctest: +SKIP
    >>> K = compensator_ss(d, "qlqg", R=1e-4)                   # doctest: +SKIP
    >>> import control; T = control.feedback(P * K)             # doctest: +SKIP
    """
    import control as ct

    if controller not in ("lqg", "qlqg"):
        raise DesignError(f"controller must be 'lqg' or 'qlqg', got controller={controller!r}")
    gains = _element_gain(d, controller, R, sigma, N_c)
    p = d.plant
    G = np.asarray(d.lqg_ltr.G if controller == "lqg" else d.G, dtype=float).reshape(p.m, p.n)
    H = np.asarray(d.H, dtype=float).reshape(p.n, p.p)
    A = p.N(gains) - p.B @ G - H @ p.C
    names = {"states": [f"z{i + 1}" for i in range(p.n)],
             "inputs": ["e"] if p.p == 1 else [f"e{i + 1}" for i in range(p.p)],
             "outputs": ["u"] if p.m == 1 else [f"u{i + 1}" for i in range(p.m)]}
    name = "K_lqg" if controller == "lqg" else "K_qlqg"
    if d.integral is not None:
        # the design's measurement is x_e = int (y - r_f) dt, so x_e' = -e and H enters through x_e
        # (controller_fmu.model.Compensator with a prefilter; e = r_f - y)
        A = np.block([[A, H], [np.zeros((1, p.n + 1))]])
        Bk = np.zeros((p.n + 1, 1))
        Bk[p.n, 0] = -1.0
        names["states"] = names["states"] + ["x_e"]
        return ct.ss(A, Bk, np.hstack([-G, np.zeros((p.m, 1))]), np.zeros((p.m, 1)), **names, name=name)
    return ct.ss(A, -H, -G, np.zeros((p.m, p.p)), **names, name=name)


def prefilter_ss(d):
    """The integral design's command prefilter ``r_f = p/(s + p) r`` as a ``control.StateSpace``.

    ``r_f' = p (r - r_f)`` with ``p = d.integral["prefilter_rad_s"]`` (the FMU's ``z[n+2]``):
    the compensator of an integral design is ``u = K(s) (r_f - y)``, K from :func:`compensator_ss`.

    Raises
    ------
    DesignError
        For a design without integral action (it has no prefilter).
    """
    import control as ct

    if d.integral is None:
        raise DesignError("the design has no integral action, so no command prefilter: u = K(s) (r - y)")
    p = float(d.integral["prefilter_rad_s"])
    return ct.ss([[-p]], [[p]], [[1.0]], [[0.0]], states=["r_f"], inputs=["r"], outputs=["r_f"], name="prefilter")


def export_data(d):
    """Everything ``qlqg export`` writes, as plain NumPy arrays and numbers.

    Returns
    -------
    dict
        ``convention`` (str, :data:`CONVENTION`; :data:`INTEGRAL_CONVENTION` for an integral
        design, whose compensators take ``r_f - y``); ``H`` (n, p) the filter gain
        (Eq. 9); ``lqg``: ``A, B, C, D`` of :func:`compensator_ss` ``"lqg"``,
        ``G`` (Eq. 15) and ``linear_gain``; ``qlqg``: ``G`` (the final constant
        gain), per operating point ``R``, ``sigma_z2`` (the element input's
        standard deviation), ``N_c`` (the compensator's describing gain) and
        ``A, B, C, D`` stacked along the last axis (``A[:, :, i]`` at ``R[i]``,
        MATLAB's layout); ``iridf``: the table ``x``, ``f`` of each element
        (for the servo one table, odd extension, linear interpolation,
        constant beyond ``x[-1]``); ``model``: what rebuilds the nonlinear compensator
        (``A0`` without the elements, ``B``, ``C``, the elements' ``input_row`` and
        ``output_col``, ``G_qlqg``, ``G_lqg``, ``H``, ``linear_gain``, and the ``equations``
        in words); ``friction_model``: the servo's ``T_c_Nm`` and the
        compensators' ``T_c_model_Nm`` (the table is scaled by their ratio); ``integral``
        (an integral design): the prefilter pole and the target loop's zero [rad/s]; and
        ``prefilter`` (an integral design): ``A, B, C, D`` of :func:`prefilter_ss` (its
        ``model`` then has ``prefilter_rad_s`` and the equations :data:`INTEGRAL_MODEL_EQUATIONS`).
    """
    def abcd(K):
        return {"A": np.asarray(K.A), "B": np.asarray(K.B), "C": np.asarray(K.C), "D": np.asarray(K.D)}

    K = compensator_ss(d, "lqg")
    integral = d.integral is not None
    out = {"convention": INTEGRAL_CONVENTION if integral else CONVENTION, "H": np.asarray(d.H, dtype=float),
           "lqg": {**abcd(K), "G": np.asarray(d.lqg_ltr.G, dtype=float),
                   "linear_gain": float(d.lqg_ltr.linear_gain)}}
    pts = [abcd(compensator_ss(d, "qlqg", R=float(op.R))) for op in d.operating_points]
    out["qlqg"] = {
        "G": np.asarray(d.G, dtype=float),
        "R": np.array([float(op.R) for op in d.operating_points]),
        "sigma_z2": np.array([np.ravel(op.statistics.sigma_compensator_inputs) for op in d.operating_points]),
        "N_c": np.array([np.ravel(op.gains_compensator) for op in d.operating_points]),
        **{k: np.stack([q[k] for q in pts], axis=-1) for k in ("A", "B", "C", "D")},
    }
    p = d.plant
    # what rebuilds the nonlinear compensator (Eq. 37-38) in Simulink: the plant's matrix without
    # its elements, each element's input row c and output column e (z' = A0 z - e phi(c . z) + B u
    # + H (y - C z - r), u = -G z, phi the IRIDF table, odd, constant beyond it)
    out["model"] = {"A0": np.asarray(p.A0, dtype=float), "B": np.asarray(p.B, dtype=float),
                    "C": np.asarray(p.C, dtype=float),
                    "input_row": np.array([el.input_row for el in p.elements], dtype=float).reshape(-1, p.n),
                    "output_col": np.array([el.output_col for el in p.elements], dtype=float).reshape(-1, p.n),
                    "G_qlqg": np.asarray(d.G, dtype=float), "G_lqg": np.asarray(d.lqg_ltr.G, dtype=float),
                    "H": np.asarray(d.H, dtype=float), "linear_gain": float(d.lqg_ltr.linear_gain),
                    "equations": INTEGRAL_MODEL_EQUATIONS if integral else MODEL_EQUATIONS}
    T_c = (d.plant.parameters or {}).get("T_c")
    if T_c is not None:       # the compensator FMUs' T_c_model scales the IRIDF table by T_c_model / T_c
        out["friction_model"] = {"T_c_Nm": float(T_c),
                                 "T_c_model_Nm": float(T_c if d.T_c_model is None else d.T_c_model)}
    if integral:
        out["integral"] = {"prefilter_rad_s": float(d.integral["prefilter_rad_s"]),
                           "zero_rad_s": float(d.integral["zero_rad_s"]),
                           "convention": INTEGRAL_CONVENTION}
        out["prefilter"] = abcd(prefilter_ss(d))
        out["model"]["prefilter_rad_s"] = float(d.integral["prefilter_rad_s"])
    out["iridf"] = [] if d.nonlinearity is None else [
        {"x": np.asarray(x, dtype=float), "f": np.asarray(f, dtype=float)} for x, f in d.nonlinearity]
    return out

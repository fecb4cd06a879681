"""The effect of Psi over rho (the Psi table), and the names of the exact QLQR solver.

* :func:`psi_study`: for each control weight ``rho``, the operating points of
  the paper's method (``Psi = 0``) beside the exact ones, Eq. (16)-(17)
  coupled to Eq. (35): how much ``Psi`` moves ``G`` and the standard
  deviations, and whether it vanishes as ``rho -> 0``. It runs the design's
  LQG/LTR stage and operating points (:mod:`design.qlqg`).
* The exact QLQR at one operating point, :func:`solve_exact` with
  :func:`psi`, :func:`gain_slopes`, :func:`modified_care_residual`,
  :class:`ExactPoint` and :data:`TOL`, lives in :mod:`design.exact_qlqr`
  (which :mod:`design.qlqg` calls for ``DesignOptions(psi=True)``); it is
  named here too.
"""
from __future__ import annotations

import numpy as np

from .errors import DesignError
from .exact_qlqr import TOL, ExactPoint, gain_slopes, modified_care_residual, psi, solve_exact
from .plant import servo_plant
from .qlqg import lqg_ltr_design, operating_points, prepare
from .record import DesignOptions

__all__ = ["TOL", "STUDY_RHO", "psi", "gain_slopes", "modified_care_residual", "ExactPoint", "solve_exact",
           "psi_study"]

#: The rho values of the Psi table: does Psi vanish as rho -> 0, and how fast?
STUDY_RHO = (1e-1, 1e-2, 1e-3, 1e-4)


def psi_study(plant=None, rhos=STUDY_RHO, R=None, options=None):
    """Effect of Psi, Eq. (17), over ``rho`` at the operating points: the Psi table.

    For each ``rho``: the LQG/LTR TFL (fixed ``H``), the ``Psi = 0`` operating
    points (the paper's method) and the exact ones (:func:`solve_exact`).

    Parameters
    ----------
    plant : design.plant.Plant, optional
        Default: the paper's servo. For ``options.integral`` the plant before the
        augmentation (:func:`design.integral.base_plant` of a design's plant).
    rhos : sequence of float
        Control weights (default :data:`STUDY_RHO`).
    R : sequence of float, optional
        Operating points (default: the design's, 1e-1 ... 1e-7).
    options : design.qlqg.DesignOptions, optional
        Other options (mu, W, V, tol); ``rho`` and ``R`` are replaced.

    Returns
    -------
    list of dict
        ``{"rho", "R", "psi_ratio", "dG_rel", "dsigma_rel", "G_psi0", "G_exact",
        "sigma_x2_psi0", "sigma_x2_exact", "evaluations", "residual_care", "residual_lyap"}``
        with ``psi_ratio = ||Psi||_F / ||C^T C||_F``, ``dG_rel = ||G_exact - G||_F / ||G||_F``
        and ``dsigma_rel = sigma_exact / sigma - 1`` of the (first) element's input in the plant
        (``evaluations``: those of :func:`solve_exact`'s reduced map). A point whose
        exact solve fails is the row ``{"rho", "R", "error"}`` (the solver's message: why, and what
        to change); the other rows are kept.

    Raises
    ------
    DesignError
        If the ``Psi = 0`` design at a ``rho`` fails (its TFL, LTR or operating points).
    """
    plant = servo_plant() if plant is None else plant
    base = (options or DesignOptions()).to_dict()
    rows = []
    for rho in rhos:
        d = dict(base, rho=float(rho), psi=False, specs=False)
        if R is not None:
            d["R"] = list(R)
        o = DesignOptions.from_dict(d)
        p, _, integral = prepare(plant, o)
        tfl, lqg = lqg_ltr_design(p, o, integral)
        for op in operating_points(p, o, tfl, lqg, integral=integral):
            try:
                ex = solve_exact(p, op, tfl.H, o.rho, W=o.W, V=o.V)
            except DesignError as exc:      # this point only: its row says why, the others are kept
                rows.append({"rho": o.rho, "R": float(op.R), "error": str(exc)})
                continue
            s0 = float(op.statistics.sigma_plant_inputs[0])
            s1 = float(ex.statistics.sigma_plant_inputs[0])
            rows.append({"rho": o.rho, "R": float(op.R), "psi_ratio": ex.psi_ratio,
                         "dG_rel": float(np.linalg.norm(ex.G - op.G) / np.linalg.norm(op.G)),
                         "dsigma_rel": s1 / s0 - 1.0, "G_psi0": op.G.reshape(-1).tolist(),
                         "G_exact": ex.G.reshape(-1).tolist(), "sigma_x2_psi0": s0,
                         "sigma_x2_exact": s1, "evaluations": ex.iterations,
                         "residual_care": ex.residual_care, "residual_lyap": ex.residual_lyap})
    return rows

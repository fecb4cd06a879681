"""The Psi table of a design: the exact QLQR's effect over rho at the design's own operating points.

:func:`psi_table` runs :func:`design.psi.psi_study` at the design's rho and the rho values of its
slope (:func:`psi_rhos`), marking each row that goes beyond the design's rho or operating points,
and keeps what fails at one rho or one point as a recorded reason beside the other rows. It is a
side study of ``qlqg validate`` and ``qlqg run`` (:mod:`qlqg.studies.validation` records it in
``validation.json``); :func:`design_R` and :func:`among` are the design's own points that both
side studies and the rho trade share.
"""
from __future__ import annotations

__all__ = ["PSI_KEYS", "design_R", "among", "psi_rhos", "psi_table"]


def design_R(d):
    """The command intensities R of the design's operating points (Table 1), in its order."""
    return [float(op.R) for op in d.operating_points]


def among(value, values, rel=1e-12):
    """Whether ``value`` is one of ``values`` (to rounding: a float read back from JSON text)."""
    import math

    return any(math.isclose(float(value), float(v), rel_tol=rel, abs_tol=0.0) for v in values)


def psi_rhos(rho):
    """The rho values of the Psi table for a design of control weight ``rho``: 10 rho, rho,
    rho/10, rho/100 (the paper's 1e-1 ... 1e-4 for rho = 0.01). The design's own rho is kept
    exactly; the others go beyond it (the table's slope over rho) and are marked so."""
    rho = float(rho)
    return tuple(rho if f == 1.0 else float(f"{rho * f:.12g}") for f in (10.0, 1.0, 0.1, 0.01))


def _error_text(exc):
    """``Type: message`` on one line, bounded (the sweep's form of a failed case's error)."""
    from qlqg.studies.sweep.sweep import _error_text as text
    return text(exc)


#: The keys of a Psi table row as ``validation.json`` records it.
PSI_KEYS = ("rho", "R", "psi_ratio", "dG_rel", "dsigma_rel", "G_psi0", "G_exact")


def psi_table(d, R=None, rhos=None):
    """The Psi table (:func:`design.psi.psi_study`) of the design ``d`` at its own rho and operating points.

    Parameters
    ----------
    d : design.Design
    R : sequence of float, optional
        Operating points (default: the design's, :func:`design_R`).
    rhos : sequence of float, optional
        Control weights (default :func:`psi_rhos` of the design's rho); the design's
        rho is added if missing.

    Returns
    -------
    rows, meta
        ``rows``: ``{"rho", "R", "psi_ratio", "dG_rel", "dsigma_rel", "G_psi0", "G_exact",
        "extrapolated"}`` where ``extrapolated`` lists what of the row is beyond the design
        (``"rho"``: another rho than the design's; ``"R"``: not one of its operating points),
        empty for the design's own points. ``meta``: ``{"status": "done", "design_rho",
        "design_R", "rhos", "R", "failed_rhos": [{"rho", "error"}], "failed_points":
        [{"rho", "R", "error"}], "error": None}``; a rho other than the design's whose redesign
        fails is recorded in ``failed_rhos`` and left out of the rows (the design's own rho must
        succeed); a point whose exact solve fails, at any rho, is recorded in ``failed_points``
        with the solver's reason and advice, and the other rows are kept.

    Raises
    ------
    Exception
        Whatever the ``Psi = 0`` redesign at the design's own rho raises.
    """
    from design.psi import psi_study

    rho0 = float(d.options.rho)
    own_R = design_R(d)
    R = own_R if R is None else [float(r) for r in R]
    rhos = psi_rhos(rho0) if rhos is None else tuple(float(q) for q in rhos)
    if not among(rho0, rhos):
        rhos = (rho0, *rhos)
    rows, failed, failed_points = [], [], []
    if d.integral is not None:              # the study augments the plant itself, as the design did
        from design.integral import base_plant
        base = base_plant(d.plant)
    else:
        base = d.plant
    for rho in rhos:
        try:
            got = psi_study(base, rhos=(rho,), R=R, options=d.options)
        except Exception as exc:   # noqa: BLE001 - beyond the design: recorded, the others go on
            if among(rho, [rho0]):
                raise
            failed.append({"rho": rho, "error": _error_text(exc)})
            continue
        for r in got:
            if "error" in r:                # this point's exact solve failed: said, the others kept
                failed_points.append({"rho": float(r["rho"]), "R": float(r["R"]), "error": r["error"]})
                continue
            beyond = [name for name, own in (("rho", among(r["rho"], [rho0])), ("R", among(r["R"], own_R)))
                      if not own]
            rows.append({**{k: r[k] for k in PSI_KEYS}, "extrapolated": beyond})
    meta = {"status": "done", "design_rho": rho0, "design_R": own_R, "rhos": list(rhos), "R": list(R),
            "failed_rhos": failed, "failed_points": failed_points, "error": None}
    return rows, meta

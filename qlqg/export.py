"""``qlqg export``: the compensator of a design for python-control and MATLAB users.

Writes :func:`design.export.export_data` (A, B, C, D of the LQG/LTR compensator and
of the QLQG/LTR compensator quasi-linearized at each operating point, the gains
G and H, the IRIDF table) as a MATLAB ``.mat`` file (``scipy.io.savemat``; nested
dictionaries become structs) or as JSON, atomically (:func:`design.io.atomic_path`).

In MATLAB::

    s = load('compensator.mat');
    K = ss(s.lqg.A, s.lqg.B, s.lqg.C, s.lqg.D);          % u = K (r - y)
    Kq = ss(s.qlqg.A(:,:,4), s.qlqg.B(:,:,4), s.qlqg.C(:,:,4), s.qlqg.D(:,:,4));  % at s.qlqg.R(4)
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["FORMATS", "write_export", "add_export", "run_export"]

FORMATS = ("mat", "json")


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def _for_json(data):
    """JSON layout: the QLQG/LTR systems as a list of operating points (no 3-D arrays)."""
    q = data["qlqg"]
    points = [{"R": float(q["R"][i]), "sigma_z2": q["sigma_z2"][i], "N_c": q["N_c"][i],
               **{k: q[k][..., i] for k in ("A", "B", "C", "D")}} for i in range(q["R"].size)]
    out = dict(data, qlqg={"G": q["G"], "operating_points": points})
    return _jsonable(out)


def write_export(d, path, fmt):
    """Write the export data of design ``d`` to ``path`` as ``fmt`` ("mat" or "json"); returns the path.

    Raises
    ------
    ValueError
        For an unknown format.
    """
    from design.export import export_data
    from design.io import atomic_path

    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    data = export_data(d)
    path = Path(path)
    if fmt == "json":
        text = json.dumps(_for_json(data), indent=1, allow_nan=False) + "\n"
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
        return path
    from scipy.io import savemat

    if len(data["iridf"]) == 1:       # one element (the servo): a struct, not a cell of one
        data["iridf"] = data["iridf"][0]
    elif not data["iridf"]:
        data["iridf"] = np.zeros((0, 0))
    with atomic_path(path, suffix=".mat") as tmp:
        savemat(tmp, data, appendmat=False, oned_as="column")
    return path


def add_export(subparsers):
    """``qlqg export [--design PATH] --format mat|json [--out PATH]``."""
    p = subparsers.add_parser(
        "export", help="write the compensator K(s) (A, B, C, D), G, H and the IRIDF table as .mat or .json",
        description="Export the compensators of a design for python-control and MATLAB: A, B, C, D of the "
                    "LQG/LTR compensator and of the QLQG/LTR compensator quasi-linearized at each operating "
                    "point (its element replaced by the describing gain N_c found there), the gains G and H "
                    "and the IRIDF table. Convention: u = K(s) (r - y), states = the compensator FMU's z "
                    "(z' = (N - BG - HC) z - H (r - y), u = -G z). The .mat file is written with "
                    "scipy.io.savemat (structs lqg, qlqg, iridf; qlqg.A(:,:,i) at qlqg.R(i)).")
    p.add_argument("--design", metavar="PATH", type=Path, default=Path("build") / "design.json",
                   help="design.json (default: build/design.json)")
    p.add_argument("--format", choices=FORMATS, required=True, help="mat (MATLAB, scipy.io.savemat) or json")
    p.add_argument("--out", metavar="PATH", type=Path, default=None,
                   help="output file, ending in .mat or .json as --format (default: "
                        "compensator.<format> beside the design)")
    p.set_defaults(func=run_export)
    return p


def run_export(args):
    import design

    from qlqg.commands import _error

    if args.out is not None and args.out.suffix != f".{args.format}":
        raise _error(f"--out {str(args.out)!r} must end in .{args.format} for --format {args.format}")
    d = design.read_design(args.design)
    out = args.out or args.design.with_name(f"compensator.{args.format}")
    write_export(d, out, args.format)
    print(f"wrote {out} (LQG/LTR and {len(d.operating_points)} QLQG/LTR operating points; "
          f"u = K(s) (r - y))")
    return 0

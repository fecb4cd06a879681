"""``qlqg export``: the compensator of a design for python-control and MATLAB users.

Writes :func:`design.export.export_data` (A, B, C, D of the LQG/LTR compensator and
of the QLQG/LTR compensator quasi-linearized at each operating point, the gains
G and H, the IRIDF table) as a MATLAB ``.mat`` file (``scipy.io.savemat``; nested
dictionaries become structs) or as JSON, atomically (:func:`design.io.atomic_path`).

In MATLAB::

    s = load('compensator.mat');
    K = ss(s.lqg.A, s.lqg.B, s.lqg.C, s.lqg.D);          % u = K (r - y)
    Kq = ss(s.qlqg.A(:,:,4), s.qlqg.B(:,:,4), s.qlqg.C(:,:,4), s.qlqg.D(:,:,4));  % at s.qlqg.R(4)

An integral design's compensators take the prefiltered command (``s.convention`` says so)::

    F = ss(s.prefilter.A, s.prefilter.B, s.prefilter.C, s.prefilter.D);   % r_f = p/(s + p) r
    % u = K (r_f - y) = K F r - K y: the whole compensator from [r; y] is [K*F, -K]
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["FORMATS", "write_export", "add_export", "run_export"]

FORMATS = ("mat", "json")
#: ``--format c``: the freestanding C of :mod:`qlqg.artefacts.c_export` (a directory, two files).
C_FORMAT = "c"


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
                    "(z' = (N - BG - HC) z - H (r - y), u = -G z). An integral design ([design] integral = "
                    "true) differs: u = K(s) (r_f - y) with the command prefilter r_f = p/(s + p) r "
                    "(r_f' = p (r - r_f), p = integral.prefilter_rad_s, exported as the struct prefilter), K's "
                    "states the FMU's z[1..n+1] (the last one x_e = int (y - r_f) dt); the file's convention "
                    "says which. The .mat file is written with scipy.io.savemat (structs lqg, qlqg, iridf, "
                    "model; qlqg.A(:,:,i) at qlqg.R(i)).")
    p.add_argument("--design", metavar="PATH", type=Path, default=Path("build") / "design.json",
                   help="design.json (default: build/design.json)")
    p.add_argument("--format", choices=(*FORMATS, C_FORMAT), required=True,
                   help="mat (MATLAB, scipy.io.savemat), json, or c: the compensator as freestanding C99 "
                        "for a drive's control loop at --sample-time (qlqg_compensator.h/.c)")
    p.add_argument("--out", metavar="PATH", type=Path, default=None,
                   help="output file, ending in .mat or .json as --format (default: "
                        "compensator.<format> beside the design); for --format c a directory (default: c/ "
                        "beside the design)")
    c = p.add_argument_group("--format c")
    c.add_argument("--sample-time", metavar="TS", type=float, default=None,
                   help="the control loop's sample time in s, in [1e-6, 0.1] (required for --format c): every "
                        "number of the C is computed for it")
    c.add_argument("--controller", choices=("qlqg", "lqg"), default=None,
                   help="the compensator: qlqg (QLQG/LTR, default) or lqg (LQG/LTR)")
    c.add_argument("--precision", choices=("double", "float"), default=None,
                   help="qlqg_real: double (default) or float (a single-precision FPU, e.g. a Cortex-M4F)")
    c.add_argument("--u-max", metavar="N.M", type=float, default=None,
                   help="torque limit |u| <= N.M with anti-windup: the observer takes the limited torque, "
                        "and an integral design's integrator holds while it is reached")
    p.set_defaults(func=run_export)
    return p


def run_export(args):
    import design

    from qlqg.commands import _error

    if args.format == C_FORMAT:
        return _run_c(args)
    for flag, value in (("--sample-time", args.sample_time), ("--controller", args.controller),
                        ("--precision", args.precision), ("--u-max", args.u_max)):
        if value is not None:       # not silently ignored: a user would think it is in the file
            raise _error(f"{flag} {value!r} is for --format c only (a .{args.format} file holds the continuous "
                         "compensators, both, without a torque limit)")
    if args.out is not None and args.out.suffix != f".{args.format}":
        raise _error(f"--out {str(args.out)!r} must end in .{args.format} for --format {args.format}")
    d = design.read_design(args.design)
    out = args.out or args.design.with_name(f"compensator.{args.format}")
    write_export(d, out, args.format)
    relation = ("u = K(s) (r - y)" if d.integral is None else
                f"integral design: u = K(s) (r_f - y), r_f = p/(s + p) r with p = {d.integral['prefilter_rad_s']:.4g} "
                "rad/s (prefilter)")
    print(f"wrote {out} (LQG/LTR and {len(d.operating_points)} QLQG/LTR operating points; {relation})")
    return 0


def _run_c(args):
    """``qlqg export --format c --sample-time TS``: qlqg_compensator.h/.c into --out."""
    import math

    import design
    from qlqg.artefacts.c_export import TS_MAX, TS_MIN, write_c

    from qlqg.commands import _error

    TS = args.sample_time
    if TS is None:
        raise _error("--format c needs --sample-time TS, the control loop's sample time in s (e.g. 5e-4 "
                     "for a 2 kHz interrupt)")
    if not (math.isfinite(TS) and TS_MIN <= TS <= TS_MAX):
        raise _error(f"--sample-time must be a number of seconds in [{TS_MIN:g}, {TS_MAX:g}], got {TS!r}")
    args.controller = args.controller or "qlqg"
    args.precision = args.precision or "double"
    out = args.out if args.out is not None else args.design.with_name("c")
    if out.exists() and not out.is_dir():
        raise _error(f"--out {str(out)!r} is a file; --format c writes a directory")
    if out.suffix in (".c", ".h"):
        raise _error(f"--out {str(out)!r} names a C file; --format c writes a directory "
                     "(qlqg_compensator.h and .c in it)")
    d = design.read_design(args.design)
    try:
        h, c = write_c(d.to_dict(), args.controller, TS, out, precision=args.precision, u_max=args.u_max)
    except ValueError as exc:
        raise _error(str(exc)) from None
    print(f"wrote {h} and {c} ({'QLQG/LTR' if args.controller == 'qlqg' else 'LQG/LTR'}, "
          f"TS = {TS:g} s, {args.precision}" + (f", |u| <= {args.u_max:g} N.m" if args.u_max is not None else "")
          + ")")
    return 0

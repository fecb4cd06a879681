"""The ``qlqg build``, ``qlqg cosim`` and ``qlqg run`` subcommands.

Registered in :data:`cosim.cli.SUBCOMMANDS`; heavy imports (FMPy, pythonfmu,
matplotlib) happen inside the ``run_*`` functions so that ``qlqg --help``
stays fast. Failures are raised as :class:`cosim.cli.CommandError`, which the
CLI prints as ``qlqg <cmd>: error: ...`` with exit code 1 and no traceback.
"""
from __future__ import annotations

import math
from pathlib import Path

__all__ = ["add_build", "add_cosim", "add_run", "run_build", "run_cosim", "run_run"]

_DEFAULT_OUT = Path("build")


def _error(exc):
    from .cli import CommandError
    return CommandError(str(exc))


def _add_out_dir(p):
    """The ``--out DIR`` option of ``qlqg build`` and ``qlqg run`` (default ``build/``)."""
    p.add_argument("--out", metavar="DIR", type=Path, default=_DEFAULT_OUT,
                   help="output directory (default: build/)")


# ------------------------------------------------------------------------ build
def add_build(subparsers):
    """``qlqg build [--design PATH] [--out DIR]``."""
    p = subparsers.add_parser(
        "build", help="build Plant.fmu, Controller.fmu, ControllerLQG.fmu and the SSP systems",
        description="Build the FMI 2.0 co-simulation FMUs of a design (Plant.fmu: the friction plant; "
                    "Controller.fmu: the QLQG/LTR compensator; ControllerLQG.fmu: the LQG/LTR compensator) "
                    "and the coupled loops ServoLoop.ssp / ServoLoopLQG.ssp (SSP 1.0). Each file is "
                    "written to a temporary name and moved into place.")
    p.add_argument("--design", metavar="PATH", type=Path, default=_DEFAULT_OUT / "design.json",
                   help="design.json written by `qlqg design` (default: build/design.json)")
    _add_out_dir(p)
    p.set_defaults(func=run_build)
    return p


def run_build(args):
    from .pipeline import BuildError, build_all

    print(f"building from {args.design} into {args.out}/")
    try:
        out = build_all(args.design, args.out, progress=print)
    except BuildError as exc:
        raise _error(exc) from exc
    for name, path in out.items():
        print(f"wrote {path}")
    return 0


# ------------------------------------------------------------------------ cosim
def _number(name, text, positive=False):
    """Parse a numeric option here rather than in argparse, so a bad value is exit code 1."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise _error(f"{name} must be a number, got {text!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise _error(f"{name} must be a finite number{' > 0' if positive else ''}, got {text!r}")
    return v


def add_cosim(subparsers):
    """``qlqg cosim [--ssp PATH | --controller PATH --plant PATH] ...``."""
    p = subparsers.add_parser(
        "cosim", help="co-simulate the servo loop (SSP or two FMUs) with a step command",
        description="Co-simulate the servo loop with the project's FMPy master: a step command of "
                    "--step-deg degrees at t = 0, fixed communication step on the exact grid t_k = k*h. "
                    "Writes a CSV with columns time, r, y, u (SI units, rad) and then every FMU output "
                    "as <Component>.<name>, plus <name>.meta.json (complete flag, settings, error).")
    src = p.add_argument_group("system (give --ssp, or --controller and --plant)")
    src.add_argument("--ssp", metavar="PATH", type=Path, help="an SSP file, e.g. build/ServoLoop.ssp")
    src.add_argument("--controller", metavar="PATH", type=Path, help="compensator FMU, e.g. build/Controller.fmu")
    src.add_argument("--plant", metavar="PATH", type=Path, help="plant FMU, e.g. build/Plant.fmu")
    p.add_argument("--step-deg", metavar="DEG", default="5",
                   help="step command amplitude in degrees (default: 5)")
    p.add_argument("--stop-time", metavar="S", default="2",
                   help="stop time in s (default: 2)")
    p.add_argument("--step-size", metavar="H", default="1e-3",
                   help="communication step size in s (default: 1e-3)")
    p.add_argument("--algorithm", metavar="{jacobi,gauss-seidel}", default="jacobi",
                   help="coupling scheme: jacobi (all FMUs step with the values at t_k) or gauss-seidel "
                        "(the controller steps with the plant's fresh output); default: jacobi")
    p.add_argument("--out", metavar="CSV", type=Path, default=None,
                   help="result CSV (default: build/cosim_<step>deg.csv)")
    p.set_defaults(func=run_cosim)
    return p


def run_cosim(args):
    from .experiments import step_metrics
    from .master import CosimError, simulate

    step_deg = _number("--step-deg", args.step_deg)
    stop_time = _number("--stop-time", args.stop_time, positive=True)
    step_size = _number("--step-size", args.step_size, positive=True)
    if args.algorithm not in ("jacobi", "gauss-seidel"):
        raise _error(f"--algorithm must be jacobi or gauss-seidel, got {args.algorithm!r}")
    if args.ssp is not None and (args.controller is not None or args.plant is not None):
        raise _error("give either --ssp or --controller and --plant, not both")
    if args.ssp is None and (args.controller is None or args.plant is None):
        raise _error("give --ssp PATH, or both --controller PATH and --plant PATH")
    out = args.out or _DEFAULT_OUT / f"cosim_{step_deg:g}deg.csv"
    try:
        if args.ssp is not None:
            res = simulate(args.ssp, step_deg=step_deg, stop_time=stop_time,
                           step_size=step_size, algorithm=args.algorithm, out=out)
        else:
            res = simulate(controller=args.controller, plant=args.plant, step_deg=step_deg,
                           stop_time=stop_time, step_size=step_size,
                           algorithm=args.algorithm, out=out)
    except CosimError as exc:
        if exc.result is not None and len(exc.result.data):
            print(f"partial results ({len(exc.result.data)} rows, marked incomplete) written to {out}")
        raise _error(exc) from exc
    except ValueError as exc:
        raise _error(exc) from exc
    print(f"wrote {out} ({len(res.data)} rows, h = {step_size:g} s, {args.algorithm})")
    if step_deg != 0:
        m = step_metrics(res["time"], res["r"], res["y"])
        st = "not settled" if math.isnan(m["settling_time_s"]) else f"{m['settling_time_s']:.3f} s"
        print(f"  y(end)/r = {m['final']:.4f}, overshoot {m['overshoot_pct']:.2f} %, 2 % settling {st}, "
              f"steady-state error {m['steady_state_error']:+.4f}")
    return 0


# ------------------------------------------------------------------------ run
def add_run(subparsers):
    """``qlqg run [--plant FILE | --design FILE] [--out DIR]``."""
    p = subparsers.add_parser(
        "run", help="design, build, the paper's six step experiments, figures and report",
        description="The whole chain: QLQG/LTR design (design.json), build (FMUs and SSPs), "
                    "co-simulation of steps of 0.5, 5 and 50 deg with the LQG/LTR and QLQG/LTR "
                    "compensators (2 s), the paper's Fig. 5-10, 12, 13 (figures/*.png) and report.md "
                    "comparing this project's numbers with the paper's. With --plant or --design the "
                    "chain runs for that servo, and the report states its parameters and which of the "
                    "paper's claims hold for it.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--plant", metavar="FILE", type=Path,
                     help="plant file (.toml or .json, as for `qlqg design --plant`): design for this servo")
    src.add_argument("--design", metavar="FILE", type=Path,
                     help="start from an existing design.json (skips the design stage)")
    _add_out_dir(p)
    p.set_defaults(func=run_run)
    return p


def run_run(args):
    from .master import CosimError
    from .pipeline import BuildError, run
    from .ssp import SSPError

    try:
        run(args.out, progress=lambda s: print(s, flush=True), plant=args.plant, design_file=args.design)
    except (BuildError, CosimError, SSPError) as exc:
        raise _error(exc) from exc
    return 0

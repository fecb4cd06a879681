"""The ``qlqg`` command line (console script ``qlqg = cosim.cli:main``).

Each subcommand is a pair of functions in its own module (or here): an
``add_<name>(subparsers)`` that adds its parser and sets ``func`` to a
``run(args) -> int``. :data:`SUBCOMMANDS` lists the adders; a new stage adds
one line there. Heavy imports (SciPy, FMPy) happen inside the ``run``
functions, so ``qlqg --help`` stays fast.

Exit codes: 0 success, 1 a user-facing error (bad plant, failed design,
unreadable file; the message is printed without a traceback), 2 usage errors
(argparse).
"""
from __future__ import annotations

import os

# Every matrix of the method is tiny (<= 8x8; the IRIDF least squares a few
# hundred entries): a second BLAS thread only waits for a busy core and
# stalls the design several-fold on a loaded machine. Set before NumPy loads;
# a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path

__all__ = ["main", "build_parser", "CommandError", "SUBCOMMANDS", "DEFAULT_DESIGN_PATH"]

#: Where ``qlqg design`` writes by default (relative to the working directory).
DEFAULT_DESIGN_PATH = Path("build") / "design.json"


class CommandError(Exception):
    """A user-facing failure of a subcommand: printed as ``qlqg <cmd>: error: ...``, exit 1."""


# ----------------------------------------------------------------------- design
def add_design(subparsers):
    """``qlqg design [--plant FILE] [--out PATH]``."""
    p = subparsers.add_parser(
        "design", help="run the QLQG/LTR design and write design.json",
        description="Run the QLQG/LTR design of the paper (TFL, LTR, operating points "
                    "R = 1e-1 ... 1e-7, final gain, IRIDF table, specs) and write design.json.")
    p.add_argument("--plant", metavar="FILE", type=Path,
                   help="plant file (.json or .toml): servo parameters (J_m, B_m, N_G, K_G, J_L, T_c), "
                        "flat or in a [plant] table, or a numeric [model]; optional [design] options")
    p.add_argument("--out", metavar="PATH", type=Path, default=DEFAULT_DESIGN_PATH,
                   help=f"output file (default: {DEFAULT_DESIGN_PATH})")
    p.set_defaults(func=run_design)
    return p


def run_design(args):
    """Design and write; prints a short summary."""
    import design

    if args.plant is not None:
        plant, options = design.load_plant_file(args.plant)
    else:
        plant, options = design.servo_plant(), None
    d = design.design(plant, options)
    path = design.write_design(d, args.out)
    fmt = lambda a: "[" + ", ".join(f"{float(v):.6g}" for v in a.reshape(-1)) + "]"  # noqa: E731
    its = sum(op.iterations for op in d.operating_points)
    print(f"wrote {path}")
    print(f"  filter gain H         {fmt(d.H)}  (mu = {d.tfl.mu:g}, crossover {d.tfl.crossover_rad_s:.4g} rad/s)")
    print(f"  LQG/LTR gain G        {fmt(d.lqg_ltr.G)}  (rho = {d.lqg_ltr.rho:g})")
    print(f"  QLQG/LTR gain G       {fmt(d.G)}  (rule {d.gain_rule})")
    print(f"  operating points      {len(d.operating_points)} ({its} Riccati/Lyapunov evaluations)")
    from .report_plant import is_linear
    if is_linear(d):
        print("  linear plant          describing gains 0 at every operating point: the QLQG/LTR design "
              "is the LQG/LTR design of N = A0, its nonlinear function the zero function")
    for name, spec in (d.specs or {}).items():
        if isinstance(spec, dict) and "pass" in spec:
            value, bound = spec.get("value"), spec.get("bound")
            shown = f"{value:.4g}" if isinstance(value, float) else repr(value)
            print(f"  spec {name:<26} {'pass' if spec['pass'] else 'FAIL'}  value {shown} "
                  f"{spec.get('unit', '')}, bound {bound!r}")
    return 0


# ------------------------------------------------------------------- registry
def _add_bench(subparsers):
    from . import bench
    return bench.add_bench(subparsers)


def _add_build(subparsers):
    from . import commands
    return commands.add_build(subparsers)


def _add_cosim(subparsers):
    from . import commands
    return commands.add_cosim(subparsers)


def _add_run(subparsers):
    from . import commands
    return commands.add_run(subparsers)


def _add_export(subparsers):
    from . import export
    return export.add_export(subparsers)


def _add_ssp(subparsers):
    from . import ssp_cli
    return ssp_cli.add_parser(subparsers)


def _add_sweep(subparsers):
    from . import sweep_cli
    return sweep_cli.add_parser(subparsers)


def _add_validate(subparsers):
    from . import validate_cli
    return validate_cli.add_parser(subparsers)


#: Subcommand adders, in the order ``qlqg --help`` lists them.
SUBCOMMANDS = [add_design, _add_build, _add_cosim, _add_ssp, _add_run, _add_export, _add_sweep,
               _add_validate, _add_bench]


def build_parser():
    """The ``qlqg`` argument parser with all registered subcommands."""
    parser = argparse.ArgumentParser(
        prog="qlqg", description="QLQG/LTR servo design, FMU build and co-simulation.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv=None):
    """Entry point: parse ``argv`` and run the subcommand; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)      # exits 2 on usage errors
    from design.errors import DesignError
    try:
        return int(args.func(args) or 0)
    except (DesignError, CommandError) as exc:
        print(f"qlqg {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"qlqg {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"qlqg {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":      # python -m cosim.cli
    # run the package module's main, so that subcommand modules raising
    # cosim.cli.CommandError are caught (this file runs as __main__ here)
    from cosim.cli import main as _main
    sys.exit(_main())

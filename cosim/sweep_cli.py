"""The ``qlqg sweep`` subcommand: argument parsing and the command itself.

:mod:`cosim.cli` registers it with :func:`add_parser`; the work is
:func:`cosim.sweep.run_sweep`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import cases as _cases


def _positive_int(text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def _parsed(fn):
    def parse(text):
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = fn.__name__
    return parse


def add_parser(subparsers):
    """Add the ``sweep`` subcommand to an argparse ``subparsers`` object; returns its parser."""
    p = subparsers.add_parser(
        "sweep",
        help="co-simulate the built FMUs over amplitudes x controllers x plant variations on Dask",
        description=(
            "Run one co-simulation of the built FMUs per case: step amplitudes x controllers x "
            "Monte Carlo plant variations (T_c, J_L, K_G, B_m set through the plant FMU's "
            "parameters). Runs on a local Dask cluster (one worker process per core) or on an "
            "existing one (--scheduler). Results go to a CSV, one row per case, appended as "
            "cases finish; running the same command again skips the cases already there. "
            "Figures of the metrics against amplitude (and the Monte Carlo spread) are written "
            "next to it."),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--build", metavar="DIR", default="build",
                   help="directory with Plant.fmu, Controller.fmu, ControllerLQG.fmu (qlqg build)")
    p.add_argument("--amplitudes-deg", metavar="LIST", type=_parsed(_cases.parse_amplitudes),
                   default=None,
                   help="comma-separated step amplitudes in degrees "
                        "(default: 20 log-spaced from 0.5 to 50)")
    p.add_argument("--samples", metavar="N", type=_positive_int, default=1,
                   help="plant samples including the nominal one (1 = nominal plant only)")
    p.add_argument("--bounds", metavar="NAME=REL,...", type=_parsed(_cases.parse_bounds),
                   default=None,
                   help="relative bounds of the Monte Carlo plant samples, e.g. "
                        "T_c=0.2,J_L=0.1 (default with --samples > 1: "
                        + ",".join(f"{k}={v:g}" for k, v in _cases.DEFAULT_BOUNDS.items()) + ")")
    p.add_argument("--seed", metavar="S", type=int, default=0,
                   help="seed of the Monte Carlo plant samples")
    p.add_argument("--controllers", metavar="LIST", type=_parsed(_cases.parse_controllers),
                   default=("qlqg", "lqg"), help="comma-separated: qlqg (QLQG/LTR), lqg (LQG/LTR)")
    p.add_argument("--stop-time", metavar="S", type=float, default=2.0,
                   help="simulated time per case [s]")
    p.add_argument("--step-size", metavar="H", type=float, default=1e-3,
                   help="communication step size h [s]")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler (e.g. tcp://10.0.0.5:8786); "
                        "default: start a local cluster")
    p.add_argument("--workers", metavar="N", type=_positive_int, default=None,
                   help="worker processes of the local cluster (default: one per CPU core)")
    p.add_argument("--out", metavar="PATH", default="build/sweep.csv",
                   help="result CSV (appended to; cases already in it are skipped)")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help="directory of the figures <out stem>_*.png (default: figures/ next to --out)")
    p.add_argument("--no-figures", action="store_true", help="do not write figures")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the cases recorded as failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args):
    """Run ``qlqg sweep`` from parsed arguments; returns the exit code.

    0 when every case ran (failed cases are data: they are in the CSV and
    counted in the summary), 1 with a one-line message on bad input or an
    unusable build directory, output file or cluster, 130 when interrupted.
    """
    from .sweep import SweepError, run_sweep

    if args.scheduler is not None and args.workers is not None:
        print("qlqg sweep: error: --workers applies to the local cluster; "
              "do not give it with --scheduler", file=sys.stderr)
        return 1

    def log(msg):
        print(msg, flush=True)

    try:
        summary = run_sweep(
            args.build, args.out, amplitudes_deg=args.amplitudes_deg,
            controllers=args.controllers, samples=args.samples, bounds=args.bounds,
            seed=args.seed, stop_time=args.stop_time, step_size=args.step_size,
            scheduler=args.scheduler, workers=args.workers, retry_failed=args.retry_failed,
            progress=False if args.no_progress else None, log=log)
    except KeyboardInterrupt:
        print(f"\nqlqg sweep: interrupted; finished cases are in {args.out}; "
              f"run the same command again to resume", file=sys.stderr)
        return 130
    except (SweepError, ValueError, OSError) as exc:
        print(f"qlqg sweep: error: {exc}", file=sys.stderr)
        return 1
    print(f"sweep: {summary.n_cases} cases in {summary.out}: {summary.n_run} run now, "
          f"{summary.n_skipped} already done, {summary.n_failed} failed "
          f"({summary.wall_time_s:.1f} s)")
    if summary.n_failed:
        failed = summary.table[summary.table["status"] != "ok"]
        print(f"sweep: first failure: case {failed['case_id'][0]} "
              f"({failed['controller'][0]}, {failed['amplitude_deg'][0]:g} deg, "
              f"sample {failed['sample'][0]}): {failed['error'][0]}")
    if not args.no_figures:
        from .sweep_figures import plot_sweep

        fig_dir = Path(args.figures) if args.figures else Path(args.out).parent / "figures"
        try:
            for path in plot_sweep(summary.table, fig_dir, prefix=Path(args.out).stem):
                print(f"sweep: figure {path}")
        except (ValueError, OSError) as exc:
            print(f"qlqg sweep: error: figures: {exc}", file=sys.stderr)
            return 1
    return 0

"""The ``qlqg sweep`` subcommand: argument parsing and the command itself.

:mod:`cosim.cli` registers it with :func:`add_parser`; the work is
:func:`cosim.sweep.run_sweep`.
"""
from __future__ import annotations

import sys
from pathlib import Path

from . import cases as _cases


def _int(name, text, minimum):
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer, got {text!r}") from None
    if n < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {n}")
    return n


def _float(name, text):
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {text!r}") from None


def parse_args_values(args):
    """The sweep's options from the command line strings, validated.

    Values are parsed here rather than by argparse so that a bad value is a
    one-line error with exit code 1, like every other failure of the command.

    Returns
    -------
    dict
        Keyword arguments of :func:`cosim.sweep.run_sweep` (without paths).

    Raises
    ------
    ValueError
        Naming the option and the bad value.
    """
    def opt(name, fn, text):
        try:
            return fn(text)
        except ValueError as exc:
            msg = str(exc)
            for word in ("bounds: ", "amplitudes: ", "controllers: "):
                msg = msg.removeprefix(word)
            raise ValueError(f"{name}: {msg}") from None

    kw = {
        "amplitudes_deg": None if args.amplitudes_deg is None
        else opt("--amplitudes-deg", _cases.parse_amplitudes, args.amplitudes_deg),
        "controllers": opt("--controllers", _cases.parse_controllers, args.controllers),
        "samples": _int("--samples", args.samples, 1),
        "bounds": None if args.bounds is None else opt("--bounds", _cases.parse_bounds, args.bounds),
        "seed": _int("--seed", args.seed, 0),
        "stop_time": _float("--stop-time", args.stop_time),
        "step_size": _float("--step-size", args.step_size),
        "workers": None if args.workers is None else _int("--workers", args.workers, 1),
        "scheduler": args.scheduler,
        "connect_timeout": _float("--connect-timeout", args.connect_timeout),
    }
    if not kw["connect_timeout"] > 0:
        raise ValueError(f"--connect-timeout must be > 0, got {args.connect_timeout!r}")
    if kw["scheduler"] is not None and kw["workers"] is not None:
        raise ValueError("--workers applies to the local cluster; do not give it with --scheduler")
    return kw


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
    )
    p.add_argument("--build", metavar="DIR", default="build",
                   help="directory with Plant.fmu, Controller.fmu, ControllerLQG.fmu written by "
                        "`qlqg build` (default: build)")
    p.add_argument("--amplitudes-deg", metavar="LIST", default=None,
                   help="comma-separated step amplitudes in degrees "
                        "(default: 20 log-spaced from 0.5 to 50)")
    p.add_argument("--samples", metavar="N", default="1",
                   help="plant samples including the nominal sample 0, the plant of the build's "
                        "design (Plant.fmu's start values); the others are drawn around it "
                        "(default: 1, the nominal plant only)")
    p.add_argument("--bounds", metavar="NAME=REL,...", default=None,
                   help="relative bounds of the Monte Carlo plant samples, e.g. "
                        "T_c=0.2,J_L=0.1 (default with --samples > 1: "
                        + ",".join(f"{k}={v:g}" for k, v in _cases.DEFAULT_BOUNDS.items()) + ")")
    p.add_argument("--seed", metavar="S", default="0",
                   help="seed of the Monte Carlo plant samples (default: 0)")
    p.add_argument("--controllers", metavar="LIST", default="qlqg,lqg", help="comma-separated: qlqg (QLQG/LTR), lqg (LQG/LTR) (default: qlqg,lqg)")
    p.add_argument("--stop-time", metavar="S", default="2.0",
                   help="simulated time per case [s] (default: 2)")
    p.add_argument("--step-size", metavar="H", default="1e-3",
                   help="communication step size h [s] (default: 1e-3)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler (e.g. tcp://10.0.0.5:8786); "
                        "default: start a local cluster")
    p.add_argument("--connect-timeout", metavar="S", default="30",
                   help="seconds to wait for the scheduler given by --scheduler and a first "
                        "worker (default: 30)")
    p.add_argument("--workers", metavar="N", default=None,
                   help="worker processes of the local cluster (default: one per CPU core)")
    p.add_argument("--out", metavar="PATH", default="build/sweep.csv",
                   help="result CSV, appended to; cases already in it are skipped "
                        "(default: build/sweep.csv)")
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

    def log(msg):
        print(msg, flush=True)

    try:
        kw = parse_args_values(args)
        summary = run_sweep(args.build, args.out, retry_failed=args.retry_failed,
                            progress=False if args.no_progress else None, log=log, **kw)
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

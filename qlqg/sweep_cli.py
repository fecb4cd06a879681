"""The ``qlqg sweep`` subcommand: argument parsing and the command itself.

:mod:`qlqg.cli` registers it with :func:`add_parser`; the work is
:func:`qlqg.studies.sweep.sweep.run_sweep`.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
from pathlib import Path

from qlqg.studies.sweep import cases as _cases
from qlqg.cosim.options import check_run_options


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
        Keyword arguments of :func:`qlqg.studies.sweep.sweep.run_sweep` (without paths).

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
        # the validator of qlqg cosim, so a value cosim refuses is refused here before any case runs
        **dict(zip(("stop_time", "step_size"), check_run_options(args.stop_time, args.step_size)[:2])),
        "workers": None if args.workers is None else _int("--workers", args.workers, 1),
        "scheduler": args.scheduler,
        "connect_timeout": _float("--connect-timeout", args.connect_timeout),
        "fmus": args.fmus,
        "case_timeout": _float("--case-timeout", args.case_timeout),
        "save_traces": _int("--save-traces", args.save_traces, 0),
    }
    if not (kw["case_timeout"] > 0 and kw["case_timeout"] < float("inf")):
        raise ValueError(f"--case-timeout must be a number of seconds > 0, got {args.case_timeout!r}")
    if kw["save_traces"] and not str(args.out).endswith(".parquet"):
        raise ValueError(f"--save-traces needs a Parquet result: an --out ending in .parquet, "
                         f"got {args.out!r}")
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
    p.add_argument("--out", metavar="X.csv|X.parquet", default="build/sweep.csv",
                   help="result CSV, appended to; cases already in it are skipped; a path "
                        "ending in .parquet is a Parquet dataset (a directory of parts written "
                        "as cases finish, resumable the same way) (default: build/sweep.csv)")
    p.add_argument("--fmus", choices=("native", "python"), default="native",
                   help="which FMUs the workers run: the native C twins in <build>/native "
                        "(default; no Python at run time; about 20x the cases/s of the pythonfmu "
                        "ones in `qlqg bench` here) or the pythonfmu FMUs of <build>")
    p.add_argument("--case-timeout", metavar="S", default="300",
                   help="seconds a case may take; a case that takes longer (an FMU that hangs) "
                        "is killed and recorded as failed, and the sweep goes on (default: 300)")
    p.add_argument("--save-traces", metavar="N", default="0",
                   help="with a .parquet --out: keep every N-th sample of y(t) and u(t) of each "
                        "case, and draw percentile bands of the trajectories (default: 0, none)")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help="directory of the figures <out stem>_*.png (default: figures/ next to --out)")
    p.add_argument("--no-figures", action="store_true", help="do not write figures")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the cases recorded as failed (not the diverged ones: a diverged "
                        "response is a result, and the same case diverges again)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


@contextlib.contextmanager
def _interruptible():
    """Ctrl-C and SIGTERM end the sweep with one line and nothing left behind.

    SIGTERM becomes an exception (:class:`qlqg.errors.Terminated`) so that the Dask cluster is
    shut down as after Ctrl-C (no worker process or semaphore left behind). Either
    signal first silences distributed's logging in this process: the shutdown of a
    cluster whose work was cut short is logged at length (lost workers, restarts)
    and is no news to the user who stopped it.
    """
    def on_signal(signum, frame):
        from qlqg.studies.sweep.engine import silence_dask_logs

        silence_dask_logs()
        for sig in handled:      # a second signal must not cut the shutdown short
            signal.signal(sig, signal.SIG_IGN)
        from qlqg.errors import Terminated
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    handled = (signal.SIGINT, signal.SIGTERM)
    main = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, on_signal) for sig in handled} if main else {}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(args):
    """Run ``qlqg sweep`` from parsed arguments; returns the exit code.

    0 when every case ran and none failed or diverged; 1 with a one-line message on bad
    input, an unusable build directory, output file or cluster, or when any case failed
    or diverged (they are rows of the result, and the line says how many and why); 130
    on Ctrl-C and 143 on SIGTERM, after one line saying how many cases are saved.
    """
    from qlqg.studies.sweep.sweep import SweepError, SweepInterrupted, run_sweep

    def log(msg):
        print(msg, flush=True)

    try:
        kw = parse_args_values(args)
        _warn_step_size(args.build, kw["controllers"], kw["step_size"])
        _warn_operating_range(args.build, kw["controllers"], kw["amplitudes_deg"])
        bar = None if not (args.no_progress or getattr(args, "quiet", False)) else False
        with _interruptible():
            summary = run_sweep(args.build, args.out, retry_failed=args.retry_failed,
                                progress=bar, log=log, **kw)
    except SweepInterrupted as exc:
        return _interrupted(exc.interrupt, exc.saved_text())
    except KeyboardInterrupt as exc:           # before the result file was opened
        return _interrupted(exc, f"no case ran; {args.out} is as it was", resume=False)
    except (SweepError, ValueError, OSError) as exc:
        from qlqg.errors import CommandError
        # through the CLI's error path: API argument names shown as this command's flags
        raise CommandError(str(exc)) from None
    for line in summary_lines(summary):
        print(line)
    try:
        with _interruptible():
            code = 0 if args.no_figures else _figures(args, kw, summary)
    except KeyboardInterrupt as exc:
        return _interrupted(exc, f"while drawing the figures; all {summary.n_cases} cases are saved "
                                 f"in {summary.out}", resume=False)
    if summary.n_failed or summary.n_diverged:     # data in the result, and a failure of the command
        print(f"qlqg sweep: error: {failure_summary(summary.table)}", file=sys.stderr)
        return 1
    return code


def _interrupted(exc, what, resume=True):
    """The one line of an interrupted sweep; its exit code (130 Ctrl-C, 143 SIGTERM)."""
    from qlqg.errors import Terminated

    term = isinstance(exc, Terminated)
    again = "; run the same command again to resume" if resume else ""
    print(f"\nqlqg sweep: {'terminated' if term else 'interrupted'}; {what}{again}", file=sys.stderr)
    return 143 if term else 130


def summary_lines(summary):
    """The lines printed after a sweep: the counts, and the first failure if any.

    Parameters
    ----------
    summary : qlqg.studies.sweep.sweep.SweepSummary
    """
    from qlqg.studies.sweep.sweep import FAILED

    lines = [f"sweep: {summary.n_cases} cases in {summary.out}: {summary.n_run} run now, "
             f"{summary.n_skipped} already done, {summary.n_failed} failed, "
             f"{summary.n_diverged} diverged ({summary.wall_time_s:.1f} s)"]
    failed = summary.table[summary.table["status"] == FAILED]
    if len(failed):
        lines.append(f"sweep: first failure: case {failed['case_id'][0]} "
                     f"({failed['controller'][0]}, {failed['amplitude_deg'][0]:g} deg, "
                     f"sample {failed['sample'][0]}): {failed['error'][0]}")
    return lines


def _figures(args, kw, summary):
    """The sweep's figures next to its result (or in ``--figures``); returns the exit code."""
    from qlqg.report.sweep_figures import plot_sweep
    from qlqg.studies.sweep.sweep import OK, SweepError

    fig_dir = Path(args.figures) if args.figures else Path(args.out).parent / "figures"
    try:
        asked = kw["bounds"] if kw["bounds"] is not None else (
            _cases.DEFAULT_BOUNDS if kw["samples"] > 1 else None)
        for path in plot_sweep(summary.table, fig_dir, prefix=Path(args.out).stem, bounds=asked):
            print(f"sweep: figure {path}")
        if kw["save_traces"] and (summary.table["status"] == OK).any():
            from qlqg.studies.sweep.parquet import read_traces
            from qlqg.report.trace_figures import plot_trajectory_bands

            path = plot_trajectory_bands(summary.table, read_traces(args.out, summary.table["case_id"]),
                                         fig_dir / f"{Path(args.out).stem}_trajectories.png")
            print(f"sweep: figure {path}")
    except (ValueError, OSError, SweepError) as exc:
        print(f"qlqg sweep: error: figures: {exc}", file=sys.stderr)
        return 1
    return 0


def _warn_step_size(build, controllers, h):
    """The step-size check of ``qlqg cosim`` (:mod:`qlqg.cosim.stability`) for each compensator of
    the sweep (Jacobi coupling, the sweep's), as a warning before any case runs."""
    from qlqg.cosim.stability import check_step, loop_from_fmu

    for c in controllers:
        try:
            loop = loop_from_fmu(Path(build) / _cases.CONTROLLERS[c][1])
            check = None if loop is None else check_step(loop, h, "jacobi")
        except (OSError, ValueError):
            continue            # an unusable build is reported by the sweep itself
        if check is not None and not check.ok:
            print(f"qlqg sweep: warning: {check.message()}", file=sys.stderr, flush=True)


def _warn_operating_range(build, controllers, amplitudes_deg):
    """A warning before any case runs when given amplitudes leave the design's operating range
    (:mod:`qlqg.cosim.operating_range`, from the design the first compensator FMU carries)."""
    if not amplitudes_deg:
        return
    from qlqg.cosim.operating_range import range_from_fmu, range_warning

    op_range = next((r for r in (range_from_fmu(Path(build) / _cases.CONTROLLERS[c][1]) for c in controllers)
                     if r is not None), None)
    if op_range is None:
        return
    lo, hi = op_range["amplitude_deg"]
    above = [a for a in amplitudes_deg if abs(a) > hi]
    below = [a for a in amplitudes_deg if abs(a) < lo]
    beyond = [a for a in amplitudes_deg if a in above or a in below]
    if beyond:
        shown = ", ".join(f"{a:g}" for a in beyond[:5]) + (f" and {len(beyond) - 5} more" if len(beyond) > 5 else "")
        side = "outside" if above and below else ("above" if above else "below")
        print("qlqg sweep: warning: " + range_warning(
            op_range, f"--amplitudes-deg: {len(beyond)} of {len(amplitudes_deg)} amplitudes ({shown}) are", side),
            file=sys.stderr, flush=True)


def failure_summary(table):
    """One line: how many cases diverged (by controller) and failed (why, the most frequent
    reason first).

    Parameters
    ----------
    table : numpy structured array
        Result rows (:func:`qlqg.studies.sweep.sweep.read_results`).
    """
    from collections import Counter

    from qlqg.studies.sweep.sweep import DIVERGED, OK

    parts = []
    diverged = table[table["status"] == DIVERGED]
    if len(diverged):
        by = Counter(str(c) for c in diverged["controller"])
        who = ", ".join(f"{_cases.CONTROLLERS.get(c, (c,))[0]} {n}" for c, n in sorted(by.items()))
        parts.append(f"{len(diverged)} of {len(table)} cases diverged ({who}; status diverged, no "
                     f"metric)")
    failed = table[(table["status"] != OK) & (table["status"] != DIVERGED)]
    if len(failed):
        reasons = Counter(str(e) for e in failed["error"])
        (top, n_top), = reasons.most_common(1)
        others = len(reasons) - 1
        more = f"; {others} other reason{'s' if others > 1 else ''} in the CSV" if others else ""
        parts.append(f"{len(failed)} of {len(table)} cases failed ({n_top} with: "
                     f"{top[:300]}{'...' if len(top) > 300 else ''}){more}")
    return "; ".join(parts)

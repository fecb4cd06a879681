"""The ``qlqg`` command line (console script ``qlqg = qlqg.cli:main``; also ``python -m qlqg``).

Each subcommand is a pair of functions in its own module (or here): an
``add_<name>(subparsers)`` that adds its parser and sets ``func`` to a
``run(args) -> int``. :data:`SUBCOMMANDS` lists the adders; a new stage adds
one line there. Heavy imports (SciPy, FMPy) happen inside the ``run``
functions, so ``qlqg --help`` stays fast.

Every subcommand has ``--quiet`` (stdout silenced; errors and warnings still go
to stderr) and ``--verbose`` (INFO logging, a traceback with an error), given
by the subcommands' parser class, so a new command needs no code for them; a
Python argument name in an error message (``step_size=``) is shown as the
command's flag (``--step-size``), and a path error names the flag that gave it.

Exit codes: 0 success, 1 a user-facing error (bad plant, failed design,
unreadable file; the message is printed without a traceback), 2 usage errors
(argparse), 130 interrupted, 141 stdout closed by its reader (``| head``).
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
import re  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from qlqg.errors import CommandError, Terminated  # noqa: E402 (the subcommands' errors, re-exported)

__all__ = ["main", "build_parser", "flag_names", "CommandError", "SUBCOMMANDS", "DEFAULT_DESIGN_PATH"]

#: Where ``qlqg design`` writes by default (relative to the working directory).
DEFAULT_DESIGN_PATH = Path("build") / "design.json"


# ----------------------------------------------------------------------- design
def add_design(subparsers):
    """``qlqg design [--plant FILE] [--out PATH]``."""
    p = subparsers.add_parser(
        "design", help="run the QLQG/LTR design and write design.json",
        description="Run the QLQG/LTR design of the paper (TFL, LTR, operating points "
                    "R = 1e-1 ... 1e-7, final gain, IRIDF table, specs) and write design.json.")
    p.add_argument("--plant", metavar="FILE", type=Path,
                   help="plant file (.json or .toml): servo parameters (J_m, B_m, N_G, K_G, J_L, T_c), "
                        "flat or in a [plant] table, or a numeric [model]; optional [design] options and "
                        "[specs] bounds of specs 2-4 (default: the paper's)")
    p.add_argument("--out", metavar="PATH", type=Path, default=DEFAULT_DESIGN_PATH,
                   help=f"output file (default: {DEFAULT_DESIGN_PATH})")
    p.add_argument("--tune", action="store_true",
                   help="search the knobs (crossover, rho, integral action) for the design that meets the plant "
                        "file's time-domain [specs] (overshoot_max_pct, settling_time_max_s, "
                        "steady_state_error_max_pct, amplitudes_deg, u_max_N_m, hunting) with the most margin, "
                        "judged on co-simulated steps of the stick-slip servo (as [design] tune = true); specs "
                        "that cannot be met exit 1 and write nothing")
    p.add_argument("--best-effort", action="store_true",
                   help="with --tune: write the nearest design when the specs cannot be met (marked so in "
                        "design.json and the report)")
    p.set_defaults(func=run_design)
    return p


def run_design(args):
    """Design (or tune) and write; prints a short summary."""
    import design

    if args.plant is not None:
        plant, options = design.load_plant_file(args.plant)
    else:
        plant, options = design.servo_plant(), None
    from qlqg.studies.tune import design_for

    d = design_for(plant, options, tune=args.tune, best_effort=args.best_effort, progress=print)
    path = design.write_design(d, args.out)
    fmt = lambda a: "[" + ", ".join(f"{float(v):.6g}" for v in a.reshape(-1)) + "]"  # noqa: E731
    its = sum(op.iterations for op in d.operating_points)
    print(f"wrote {path}")
    print(f"  filter gain H         {fmt(d.H)}  (mu = {d.tfl.mu:g}, crossover {d.tfl.crossover_rad_s:.4g} rad/s)")
    print(f"  LQG/LTR gain G        {fmt(d.lqg_ltr.G)}  (rho = {d.lqg_ltr.rho:g}, linear_gain = "
          f"{d.lqg_ltr.linear_gain:.4g}, {d.lqg_ltr.linear_gain_source})")
    if d.lqg_ltr.note:
        print(f"  LQG/LTR baseline      {d.lqg_ltr.note}")
    print(f"  QLQG/LTR gain G       {fmt(d.G)}  ({d.describe_gain()})")
    if d.stability.get("gain_note"):
        print(f"  QLQG/LTR final G      {d.stability['gain_note']}")
    print(f"  operating points      {len(d.operating_points)} ({its} Riccati/Lyapunov evaluations)")
    for x in d.dropped:
        print(f"  dropped R = {x['R']:g}       {x['reason']}")
    from qlqg.report.plant import is_linear
    if is_linear(d):
        print("  linear plant          describing gains 0 at every operating point: the QLQG/LTR design "
              "is the LQG/LTR design of N = A0, its nonlinear function the zero function")
    for line in spec_lines(d):
        print(line)
    for line in tuning_lines(d):
        print(line)
    return 0


def tuning_lines(d):
    """The console lines of a tuned design: the knobs chosen, each time-domain spec's worst value
    over the steps against its bound, and whether the specs were met."""
    t = d.tuning
    if not t:
        return []
    from design.step_specs import SPEC_WORDS

    c, cands = t["chosen"], t["candidates"]
    head = "met" if t["met"] else "NOT met (best effort: the nearest design)"
    loop = t.get("loop_crossover_rad_s")
    lines = [f"  tuned                 time-domain specs {head}: crossover asked {c['crossover_rad_s']:.4g} rad/s"
             + (f" (the loop's own {loop:.4g})" if loop else "") + f", rho {c['rho']:g}, "
             f"integral {'on' if c['integral'] else 'off'}; margin "
             f"{'-inf' if c['margin'] is None else format(c['margin'], '+.3g')}; {len(cands)} designs searched "
             f"({sum(x['error'] is not None for x in cands)} refused or failed, {sum(bool(x.get('pruned')) for x in cands)} "
             f"stopped early), steps of {t['horizon_s']:g} s at h = {t.get('step_s') or 1e-3:g} s"]
    for key, bound in t["specs"].items():
        if key == "amplitudes_deg":
            continue
        unit = SPEC_WORDS[key][1]
        v = c["worst"].get(key)
        shown = ("hunts" if v else "no limit cycle") if key == "hunting" else (
            "not settled" if v is None else f"{v:.4g} {unit}".rstrip())
        lines.append(f"  step spec {key:<26} worst over {', '.join(f'{a:g}' for a in t['specs']['amplitudes_deg'])} "
                     f"deg: {shown}; bound {'no limit cycle' if key == 'hunting' else f'{bound:g} {unit}'.rstrip()}")
    native = t.get("native")
    if native is not None:
        lines.append(f"  on its native FMUs    ({native['platform']}, co-simulated at each step): "
                     + ("every spec holds" if native["meets"] else "a spec is MISSED"))
    elif t.get("native_note"):
        lines.append(f"  on its native FMUs    {t['native_note']}")
    for line in t.get("misses") or ():
        lines.append(f"  missed                {line}")
    return lines


def spec_lines(d):
    """The console lines of a design's specs: pass/FAIL, the value at the operating point of the
    final G, the worst operating point with its R, the failing operating points, the bound.

    A spec of ``design.json`` is a worst case over the operating points
    (:func:`design.analysis.operating_point_specs`); its value alone does not say where it
    lies, so each line names the R of the worst point and of the chosen G's point.
    """
    num = lambda v: f"{v:.4g}" if isinstance(v, (int, float)) else str(v)  # noqa: E731
    R_g = d.gain_point_R()
    lines = []
    for name, spec in (d.specs or {}).items():
        if not (isinstance(spec, dict) and "pass" in spec):
            continue
        unit = spec.get("unit", "")
        bound = spec.get("bound")
        shown = (" ... ".join(map(num, bound)) if isinstance(bound, (list, tuple)) else num(bound))
        per = spec.get("per_operating_point") or []
        failed = [float(row["R"]) for row in per if not row["pass"]]
        if per:         # the verdict over the operating points first, then where it holds and where not
            head = ("pass at every operating point" if not failed else
                    f"FAIL at {'every operating point' if len(failed) == len(per) else f'{len(failed)} of {len(per)} operating points'}")
        else:
            head = "pass" if spec["pass"] else "FAIL"
        parts = []
        at_g = next((row for row in per if R_g is not None and float(row["R"]) == R_g), None)
        if at_g is not None:
            parts.append(f"at the operating point of G, R = {R_g:g}: {num(at_g['value'])} {unit} "
                         f"({'holds' if at_g['pass'] else 'fails'} there)")
        if per:
            parts.append(f"worst at R = {float(spec['worst_R']):g}: {num(spec['value'])} {unit}")
            if failed and len(failed) < len(per):
                parts.append("fails at R = " + ", ".join(f"{R:g}" for R in failed))
        else:
            parts.append(f"value {num(spec.get('value'))} {unit}")
        parts.append(f"bound {shown} {unit}".rstrip())
        lines.append(f"  spec {name:<26} {head}: " + "; ".join(parts))
    return lines


# ------------------------------------------------------------------- registry
def _add_bench(subparsers):
    from qlqg.bench import command as bench
    return bench.add_bench(subparsers)


def _add_build(subparsers):
    from qlqg import commands
    return commands.add_build(subparsers)


def _add_cosim(subparsers):
    from qlqg import commands
    return commands.add_cosim(subparsers)


def _add_run(subparsers):
    from qlqg import commands
    return commands.add_run(subparsers)


def _add_export(subparsers):
    from qlqg import export
    return export.add_export(subparsers)


def _add_ssp(subparsers):
    from qlqg import ssp_cli
    return ssp_cli.add_parser(subparsers)


def _add_sweep(subparsers):
    from qlqg import sweep_cli
    return sweep_cli.add_parser(subparsers)


def _add_validate(subparsers):
    from qlqg import validate_cli
    return validate_cli.add_parser(subparsers)


#: Subcommand adders, in the order ``qlqg --help`` lists them.
SUBCOMMANDS = [add_design, _add_build, _add_cosim, _add_ssp, _add_run, _add_export, _add_sweep,
               _add_validate, _add_bench]


def _version():
    """The installed distribution's version (``pyproject.toml``), or the source tree's."""
    from importlib import metadata
    try:
        return metadata.version("qlqg-servo")
    except metadata.PackageNotFoundError:
        return "0.1.0 (source tree)"


class _CommandParser(argparse.ArgumentParser):
    """The parser of every subcommand: adds ``--quiet`` and ``--verbose``.

    It is the ``parser_class`` of the subparsers, so a command registered in
    :data:`SUBCOMMANDS` gets both options without declaring them.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if kwargs.get("add_help", True):     # the real subcommand parsers, not helpers
            g = self.add_mutually_exclusive_group()
            g.add_argument("-q", "--quiet", action="store_true",
                           help="print only errors (and warnings); exit codes are unchanged")
            g.add_argument("-v", "--verbose", action="store_true",
                           help="more detail: logging (INFO) and a traceback with an error")


def build_parser():
    """The ``qlqg`` argument parser with all registered subcommands."""
    parser = argparse.ArgumentParser(
        prog="qlqg", description="QLQG/LTR servo design, FMU build and co-simulation.")
    parser.add_argument("--version", action="version", version=f"qlqg {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                parser_class=_CommandParser)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


# ------------------------------------------------------------ flags in messages
def _flags(parser, command):
    """``dest -> option string`` of a subcommand's options (``step_size -> --step-size``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(command)
            if sub is not None:
                return {a.dest: a.option_strings[-1] for a in sub._actions
                        if a.option_strings and a.dest not in ("help", "quiet", "verbose")}
    return {}


def flag_names(message, flags):
    """Rewrite Python API argument names in an error message as the command's flags.

    Only names with an underscore are rewritten (``step_size=10.0`` becomes
    ``--step-size 10.0``), since a one-word name (``out``, ``plant``) is also a
    word of prose; the API's messages name their arguments exactly so. A quoted
    name, the role of ``--map ROLE=PORT`` and an FMU's log (after ``; FMU log: ``)
    are values (the loop role and Plant input ``tau_d`` is also the dest of
    ``--tau-d``) and stay as they are.
    """
    message, log_sep, fmu_log = message.partition("; FMU log: ")   # the FMU's own words stay
    for dest, flag in flags.items():
        if "_" not in dest:
            continue
        # a quoted name ('tau_d') or a --map ROLE is a value (a port, a loop role), not an argument
        # and so is a component's variable (Plant.tau_d)
        keep = r"(?<![\w'.-])(?<!--map )"
        message = re.sub(rf"{keep}{re.escape(dest)}=", flag + " ", message)
        message = re.sub(rf"{keep}{re.escape(dest)}\b(?!')", flag, message)
    return message + log_sep + fmu_log


def _path_flag(filename, args, flags):
    """The flag whose path value is ``filename`` (or contains it), else ``None``."""
    if not filename:
        return None
    target = os.path.abspath(os.fspath(filename))
    for dest, flag in flags.items():
        value = getattr(args, dest, None)
        if isinstance(value, (str, Path)) and str(value):
            mine = os.path.abspath(os.fspath(value))
            if target == mine or target.startswith(mine.rstrip(os.sep) + os.sep):
                return flag, value
    return None


#: Metavars of options that name a file (``DIR`` names a directory).
_FILE_METAVARS = ("PATH", "FILE", "CSV")


def _check_paths(parser, args):
    """Refuse a directory given where a file belongs, and a file where a directory belongs.

    Generic over the commands, by the option's ``metavar`` (the convention of every
    command here): ``DIR`` must not name an existing non-directory; ``PATH``,
    ``FILE`` and ``CSV`` name files and must not name an existing directory.
    Returns the message or ``None``.
    """
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(args.command)
            break
    else:
        return None
    for a in sub._actions:
        value = getattr(args, a.dest, None)
        if not a.option_strings or not isinstance(value, (str, Path)) or not str(value):
            continue
        flag, path = a.option_strings[-1], Path(value)
        if a.metavar == "DIR" and path.exists() and not path.is_dir():
            return f"{flag} {value}: is a file, but {flag} names a directory"
        if a.metavar in _FILE_METAVARS and path.is_dir():
            return f"{flag} {value}: is a directory, but {flag} names a file"
    return None


#: Python files of the project's pythonfmu FMUs (dev copies or extracted from resources/).
_FMU_FILES = ("fmi_base.py", "plant_slave.py", "controller_slave.py", "pid_slave.py", "gain_slave.py")


def _in_fmu_code(frame):
    """Whether ``frame`` runs Python called back from C under an FMI call: the code of an
    in-process (pythonfmu) FMU, or the master's logger callback. An exception raised there
    would be caught by pythonfmu (fmi2Fatal, a corrupted interpreter) or by ctypes, not reach
    the CLI. The master calls the FMI functions both through FMPy's wrappers and directly
    (its lean loop, ``qlqg.cosim.stepping.FMU_CALLERS``); the FMU side of a call is recognised too."""
    stepping = sys.modules.get("qlqg.cosim.stepping")
    callers = getattr(stepping, "FMU_CALLERS", ())

    def fmpy(f):        # a frame that calls into an FMU
        return f"{os.sep}fmpy{os.sep}" in f.f_code.co_filename or f.f_code in callers

    def fmu_side(f):    # the FMU's own Python, or the master's logger callback
        name = f.f_code.co_filename
        return (f"{os.sep}pythonfmu{os.sep}" in name or os.path.basename(name) in _FMU_FILES
                or (name.endswith(f"cosim{os.sep}instances.py") and f.f_code.co_name == "_dispatch"))
    if frame is None:
        return False
    if fmu_side(frame):
        return True
    if fmpy(frame):
        return False
    f = frame.f_back
    while f is not None:
        if fmpy(f) or fmu_side(f):
            return True
        f = f.f_back
    return False


def _sigterm_as_interrupt():
    """Ctrl-C and SIGTERM raise :class:`KeyboardInterrupt` / :class:`Terminated` in the CLI's
    own code only: a signal that arrives while an in-process FMU runs is delivered again a
    few milliseconds later, when control is back in Python outside the FMU."""
    import contextlib
    import signal
    import threading

    @contextlib.contextmanager
    def handler():
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def on_signal(signum, frame):
            if _in_fmu_code(frame):
                threading.Timer(0.005, os.kill, (os.getpid(), signum)).start()
                return
            for sig in handled:          # a second signal must not cut the clean-up short
                signal.signal(sig, signal.SIG_IGN)
            raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        handled = (signal.SIGINT, signal.SIGTERM)
        previous = {sig: signal.signal(sig, on_signal) for sig in handled}
        try:
            yield
        finally:
            for sig, prev in previous.items():
                signal.signal(sig, prev)
    return handler()


def _quiet_stdout():
    """A context in which stdout goes nowhere (``--quiet``); stderr is kept."""
    import contextlib
    return contextlib.redirect_stdout(open(os.devnull, "w"))


def _broken_pipe():
    """The reader of stdout went away (``qlqg design | head``): end quietly, as ``cat`` does."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())       # the interpreter's final flush must not fail
    except (OSError, ValueError):
        pass
    return 141                                      # 128 + SIGPIPE, the shell's code for it


def main(argv=None):
    """Entry point: parse ``argv`` and run the subcommand; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)      # exits 2 on usage errors
    flags = _flags(parser, args.command)
    prefix = f"qlqg {args.command}: error:"
    verbose, quiet = getattr(args, "verbose", False), getattr(args, "quiet", False)
    if verbose:     # libraries' INFO (Dask's cluster life cycle, ...), the project's DEBUG
        import logging
        logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
        for name in ("qlqg", "design", "plant_fmu", "controller_fmu"):
            logging.getLogger(name).setLevel(logging.DEBUG)
    bad_path = _check_paths(parser, args)
    if bad_path:
        print(f"{prefix} {bad_path}", file=sys.stderr)
        return 1
    from design.errors import DesignError, DesignWarning
    import contextlib
    import warnings

    shown = set()

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, DesignWarning):     # the design's own words, as the CLI's warnings
            if str(message) not in shown:           # once per command, however often the plant is read
                shown.add(str(message))
                print(f"qlqg {args.command}: warning: {message}", file=sys.stderr, flush=True)
        else:
            _show_warning(message, category, filename, lineno, file, line)

    _show_warning = warnings.showwarning
    warnings.showwarning = show
    try:
        with _sigterm_as_interrupt(), (_quiet_stdout() if quiet else contextlib.nullcontext()):
            code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        return _broken_pipe()
    except (DesignError, CommandError) as exc:
        if verbose:
            import traceback
            traceback.print_exc()
        print(f"{prefix} {flag_names(str(exc), flags)}", file=sys.stderr)
        return 1
    except OSError as exc:
        if verbose:
            import traceback
            traceback.print_exc()
        where = _path_flag(exc.filename, args, flags)
        text = f"{exc.strerror or exc}: {exc.filename}" if exc.filename else str(exc)
        if where is not None:
            text = f"{where[0]} {where[1]}: {text}"
        print(f"{prefix} {flag_names(text, flags)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        term = isinstance(exc, Terminated)
        print(f"qlqg {args.command}: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return 143 if term else 130
    finally:
        warnings.showwarning = _show_warning


if __name__ == "__main__":      # python -m qlqg.cli, as python -m qlqg (the errors live in qlqg.errors)
    sys.exit(main())

"""The ``qlqg build``, ``qlqg cosim`` and ``qlqg run`` subcommands.

Registered in :data:`qlqg.cli.SUBCOMMANDS`; heavy imports (FMPy, pythonfmu,
matplotlib) happen inside the ``run_*`` functions so that ``qlqg --help``
stays fast. Failures are raised as :class:`qlqg.errors.CommandError`, which the
CLI prints as ``qlqg <cmd>: error: ...`` with exit code 1 and no traceback.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

__all__ = ["add_build", "add_cosim", "add_run", "run_build", "run_cosim", "run_run"]

_DEFAULT_OUT = Path("build")


def _error(exc):
    from qlqg.errors import CommandError
    return CommandError(str(exc))


def _add_out_dir(p):
    """The ``--out DIR`` option of ``qlqg build`` and ``qlqg run`` (default ``build/``)."""
    p.add_argument("--out", metavar="DIR", type=Path, default=_DEFAULT_OUT,
                   help="output directory (default: build/)")


# ------------------------------------------------------------------------ build
def add_build(subparsers):
    """``qlqg build [--design PATH] [--out DIR]``."""
    p = subparsers.add_parser(
        "build", help="build Plant.fmu, Controller.fmu, ControllerLQG.fmu, ControllerPID.fmu and the SSP systems",
        description="Build the FMI 2.0 co-simulation FMUs of a design (Plant.fmu: the friction plant; "
                    "Controller.fmu: the QLQG/LTR compensator; ControllerLQG.fmu: the LQG/LTR compensator; "
                    "ControllerPID.fmu: the PID baseline with Coulomb feed-forward, tuned to the QLQG/LTR "
                    "loop's crossover; an integral design's compensators carry its integral action) "
                    "and the coupled loops ServoLoop.ssp / ServoLoopLQG.ssp / ServoLoopPID.ssp (SSP 1.0), "
                    "then their native "
                    "twins in native/ (C99, no Python at run time; linux64, win64 and universal (x86_64 + arm64) "
                    "darwin64 binaries cross-compiled with zig, C sources inside) and, from the same C models, FMI 3.0 "
                    "co-simulation FMUs in fmi3/ (the SSPs stay FMI 2.0 / SSP 1.0); with --sample-time TS, also the "
                    "drive's firmware (the sampled compensators of `qlqg export --format c`) as FMUs in sampled/. "
                    "Everything is built in a staging "
                    "directory and moved into place only when all of it succeeded.")
    p.add_argument("--design", metavar="PATH", type=Path, default=_DEFAULT_OUT / "design.json",
                   help="design.json written by `qlqg design` (default: build/design.json)")
    p.add_argument("--sample-time", metavar="TS", default=None,
                   help="also build the drive's firmware as FMUs in sampled/ (ControllerSampled.fmu, "
                        "ControllerLQGSampled.fmu: the C of `qlqg export --format c` at this sample time in s, "
                        "in [1e-6, 0.1]; a communication step must be a whole multiple of TS)")
    p.add_argument("--u-max", metavar="N.M", default=None,
                   help="with --sample-time: the firmware's torque limit in N.m, with anti-windup")
    _add_out_dir(p)
    p.set_defaults(func=run_build)
    return p


def run_build(args):
    from qlqg.artefacts.pipeline import BuildError, build_all

    TS = None if args.sample_time is None else _number("--sample-time", args.sample_time, positive=True)
    u_max = None if args.u_max is None else _number("--u-max", args.u_max, positive=True)
    if u_max is not None and TS is None:
        raise _error(f"--u-max {args.u_max} is the sampled firmware's torque limit: it needs --sample-time TS")
    print(f"building from {args.design} into {args.out}/")
    try:
        out = build_all(args.design, args.out, progress=print, sample_time=TS, u_max=u_max)
    except BuildError as exc:
        raise _error(exc) from exc
    for name, path in out.items():
        print(f"wrote {path}")
    return 0


# ------------------------------------------------------------------------ cosim
def _number(name, text, positive=False):
    """Parse a numeric option here rather than in argparse, so a bad value is exit code 1."""
    from qlqg.cosim.options import number
    try:
        return number(name, text, positive)
    except ValueError as exc:
        raise _error(exc) from None


def add_cosim(subparsers):
    """``qlqg cosim [--ssp PATH | --controller PATH --plant PATH [--map ROLE=PORT]...] ...``."""
    p = subparsers.add_parser(
        "cosim", help="co-simulate the servo loop (SSP or two FMUs) with a step or any command",
        description="Co-simulate the servo loop with the project's FMPy master: a step command of "
                    "--step-deg degrees at t = 0 (default: the SSP's bound command Controller.r, else "
                    "5 deg) or the command of --reference, optionally a disturbance torque tau_d on the "
                    "load; fixed communication step on the exact grid t_k = k*h. An SSP's parameter "
                    "bindings are applied, then --param. Writes a CSV with columns time, r, [tau_d,] y, u "
                    "(SI units, rad) and then every FMU output as <Component>.<name>, plus "
                    "<name>.meta.json (complete flag, what was run: files and sha256, command, "
                    "parameters, settings, metrics, error). Bad options are refused before the run, "
                    "with nothing written. A failed run leaves an earlier "
                    "result in place and writes <name>.partial.csv / .partial.meta.json (error, rows so far).")
    src = p.add_argument_group("system (give --ssp, or --controller and --plant)")
    src.add_argument("--ssp", metavar="PATH", type=Path, help="an SSP file, e.g. build/ServoLoop.ssp")
    src.add_argument("--controller", metavar="PATH", type=Path, help="compensator FMU, e.g. build/Controller.fmu")
    src.add_argument("--plant", metavar="PATH", type=Path,
                     help="plant FMU, e.g. build/Plant.fmu, or another tool's (see --map)")
    src.add_argument("--map", metavar="ROLE=PORT", action="append", default=[],
                     help="the plant FMU's port for a loop role (repeatable): u=<its torque input>, "
                          "theta_L=<its load-angle output>, tau_d=<its disturbance input>; "
                          "default: the role names (Plant.fmu's ports)")
    cmd = p.add_argument_group("command, disturbance, parameters")
    cmd.add_argument("--step-deg", metavar="DEG", default=None,
                     help="step command amplitude in degrees (default: the SSP's bound command, else 5)")
    cmd.add_argument("--reference", metavar="CSV", type=Path, default=None,
                     help="command r(t) in rad from a CSV with header columns time, r (linear between "
                          "samples, held outside; a time given twice is a jump); instead of --step-deg")
    cmd.add_argument("--tau-d", metavar="N.M", default=None,
                     help="disturbance torque on the load tau_d in N.m (constant, or from --tau-d-time on)")
    cmd.add_argument("--tau-d-time", metavar="S", default=None,
                     help="time in s at which the --tau-d step starts (default: at the start, constant)")
    cmd.add_argument("--param", metavar="COMPONENT.NAME=VALUE", action="append", default=[],
                     help="set a parameter or free input before initialization, e.g. Plant.T_c=0.15 "
                          "(repeatable; overrides the SSP's binding)")
    p.add_argument("--stop-time", metavar="S", default="2",
                   help="stop time in s (default: 2)")
    p.add_argument("--step-size", metavar="H", default="1e-3",
                   help="communication step size in s (default: 1e-3)")
    p.add_argument("--algorithm", metavar="{jacobi,gauss-seidel}", default="jacobi",
                   help="coupling scheme: jacobi (all FMUs step with the values at t_k) or gauss-seidel "
                        "(the controller steps with the plant's fresh output); default: jacobi")
    p.add_argument("--out", metavar="CSV", type=Path, default=None,
                   help="result CSV (default: build/cosim_<step>deg.csv, build/cosim_reference.csv)")
    p.add_argument("--metrics-json", metavar="PATH", type=Path, default=None,
                   help="write the step metrics (overshoot, settling, steady-state error, ...; for a "
                        "--reference the tracking error) as JSON")
    p.set_defaults(func=run_cosim)
    return p


def _command_metrics(res, reference, unstable=False):
    """Step metrics of a step run, tracking-error metrics of a --reference run (rad); ``unstable``: the
    step check predicts the loop unstable at this h (:func:`qlqg.cosim.metrics.diverged`)."""
    import numpy as np

    from qlqg.cosim.metrics import DIVERGED, OK, diverged, step_metrics

    t, r, y = res["time"], res["r"], res["y"]
    if reference is None:
        if r[-1] == 0:
            return {"status": DIVERGED if diverged(r, y, unstable=unstable) else OK}
        return {k: (v if isinstance(v, str) else float(v))
                for k, v in step_metrics(t, r, y, unstable=unstable).items()}
    if diverged(r, y, unstable=unstable):
        return {"max_abs_error_rad": math.nan, "rms_error_rad": math.nan, "final_error_rad": math.nan,
                "status": DIVERGED}
    e = y - r
    return {"max_abs_error_rad": float(np.max(np.abs(e))), "rms_error_rad": float(np.sqrt(np.mean(e * e))),
            "final_error_rad": float(e[-1]), "status": OK}


def run_cosim(args):
    from qlqg.cosim.master import simulate, write_csv

    stop_time, step_size, step_deg, tau_d, params, ports, reference = _cosim_options(args)
    # the system as the master will run it, to check every name before anything runs
    bound, bindings, source, check, op_range = _checked_system(args, params, ports, tau_d, step_size)
    if check is not None and not check.ok:
        print(f"qlqg cosim: warning: {check.message()}", file=sys.stderr, flush=True)
    command, label, step_deg = _command_record(args, reference, step_deg, bound)
    out = args.out or _DEFAULT_OUT / f"cosim_{label}.csv"
    info = {"source": source, "command": command, "stop_time": stop_time,
            "disturbance": None if tau_d is None else {"tau_d_N_m": tau_d.amplitude, "t_step": tau_d.t_step},
            "bindings": bindings, "parameters": params}
    info.update(_operating_range(op_range, step_deg, reference, args))
    kwargs = dict(step_deg=None if reference is not None else step_deg, r=reference, tau_d=tau_d,
                  stop_time=stop_time, step_size=step_size, algorithm=args.algorithm,
                  parameters=params or None, ports=ports)
    run = (lambda **kw: simulate(args.ssp, **kw)) if args.ssp is not None else \
        (lambda **kw: simulate(controller=args.controller, plant=args.plant, **kw))
    if params:
        _try_parameters(run, kwargs, params, step_size)
    res = _simulate_or_write_partial(run, kwargs, info, out)
    metrics = _command_metrics(res, reference, unstable=check is not None and not check.stable)
    res.info = _finite_or_null({**info, "metrics": metrics})
    if args.metrics_json is not None:
        _write_json(args.metrics_json, {"command": command, "metrics": metrics})
    write_csv(res, out)
    print(f"wrote {out} ({len(res.data)} rows, h = {step_size:g} s, {args.algorithm})")
    if args.metrics_json is not None:
        print(f"wrote {args.metrics_json}")
    return _say_metrics(res, metrics, reference, check)


def _cosim_options(args):
    """The options of ``qlqg cosim`` checked and parsed (exit 2 with the reason otherwise):
    ``(stop_time, step_size, step_deg, tau_d, params, ports, reference)``."""
    from qlqg import cosim_options as opt
    from qlqg.cosim.master import StepInput
    from qlqg.cosim.options import check_run_options

    try:    # the validator qlqg sweep uses too
        stop_time, step_size, _ = check_run_options(args.stop_time, args.step_size, args.algorithm)
    except ValueError as exc:
        raise _error(exc) from None
    if args.ssp is not None and (args.controller is not None or args.plant is not None):
        raise _error("give either --ssp or --controller and --plant, not both")
    if args.ssp is None and (args.controller is None or args.plant is None):
        raise _error("give --ssp PATH, or both --controller PATH and --plant PATH")
    if args.reference is not None and args.step_deg is not None:
        raise _error("give either --step-deg or --reference, not both")
    if args.map and args.ssp is not None:
        raise _error("--map is for --controller/--plant; an SSP's connections name the plant's ports")
    step_deg = None if args.step_deg is None else _number("--step-deg", args.step_deg)
    tau_d = None
    if args.tau_d is not None:
        t_d = 0.0 if args.tau_d_time is None else _number("--tau-d-time", args.tau_d_time)
        tau_d = StepInput(_number("--tau-d", args.tau_d), t_step=t_d)
    elif args.tau_d_time is not None:
        raise _error("--tau-d-time needs --tau-d")
    try:
        params = opt.parse_assignments("--param", args.param, numeric=True)
        ports = opt.parse_assignments("--map", args.map, numeric=False)
        reference = None if args.reference is None else opt.TableSignal.from_csv(args.reference)
    except opt.OptionError as exc:
        raise _error(exc) from None
    return stop_time, step_size, step_deg, tau_d, params, ports, reference


def _checked_system(args, params, ports, tau_d, step_size):
    """Read the system (an SSP, or the two FMUs), check every port and parameter name against it and
    judge the step size: ``(bound command, bindings, source, step check, operating range)``."""
    from qlqg import cosim_options as opt
    from qlqg.cosim.operating_range import range_from_system
    from qlqg.cosim.ssp import DISTURBANCE_PORT, SSPError, servo_view

    with tempfile.TemporaryDirectory(prefix="qlqg-cosim-check-") as tmp:
        try:
            if args.ssp is not None:
                system, bound, bindings, source = _ssp_system(args.ssp, tmp)
            else:
                system, bound, bindings, source = _fmu_system(args, ports, tau_d)
            view = servo_view(system)
            if tau_d is not None:
                from qlqg.cosim.ssp import Connection
                view.connections.append(Connection(None, "tau_d", "Plant", ports.get("tau_d", "tau_d")))
                if args.ssp is not None:
                    opt.check_ports(system.components["Plant"], {}, DISTURBANCE_PORT, mappable=False,
                                    label=f"the plant FMU of {str(args.ssp)!r} (component Plant)")
            opt.check_parameters(view, params)
        except (SSPError, opt.OptionError) as exc:
            raise _error(exc) from None
        check = _step_check(system, step_size, args.algorithm)
        op_range = range_from_system(system)
    return bound, bindings, source, check, op_range


def _ssp_system(ssp, tmp):
    """An SSP's system, its bound command ``Controller.r``, its other bindings and its source record."""
    from qlqg import cosim_options as opt
    from qlqg.cosim.ssp import COMMAND, read_ssp

    system = read_ssp(ssp, tmp)
    bound = system.parameters.get(COMMAND)
    bindings = {k: v for k, v in system.parameters.items() if k != COMMAND}
    return system, bound, bindings, {"ssp": str(ssp), "sha256": opt.file_sha256(ssp)}


def _fmu_system(args, ports, tau_d):
    """The servo loop of ``--controller`` and ``--plant`` (ports mapped), no bindings, its source record."""
    from qlqg import cosim_options as opt
    from qlqg.cosim.ssp import DISTURBANCE_PORT, LOOP_PORTS, servo_system

    for role_file in (args.controller, args.plant):
        if not Path(role_file).is_file():
            raise _error(f"FMU file {str(role_file)!r} does not exist")
    roles = {**LOOP_PORTS, **(DISTURBANCE_PORT if tau_d is not None or "tau_d" in ports else {})}
    opt.check_ports(args.plant, ports, roles, all_roles=[*LOOP_PORTS, *DISTURBANCE_PORT])
    system = servo_system(args.controller, args.plant,
                          ports={k: v for k, v in ports.items() if k != "tau_d"})
    source = {"controller": {"path": str(args.controller), "sha256": opt.file_sha256(args.controller)},
              "plant": {"path": str(args.plant), "sha256": opt.file_sha256(args.plant)},
              "ports": {role: ports.get(role, role) for role in roles}}
    return system, None, {}, source


def _command_record(args, reference, step_deg, bound):
    """``(command record, file label, step_deg)``: a reference table, or a step (default: the SSP's
    bound command, else 5 deg)."""
    from qlqg import cosim_options as opt

    if reference is not None:
        command = {"kind": "reference", "path": str(args.reference), "sha256": opt.file_sha256(args.reference),
                   "samples": int(len(reference.t))}
        return command, "reference", step_deg
    if step_deg is None:
        step_deg = math.degrees(bound) if bound is not None else 5.0
    command = {"kind": "step", "amplitude_deg": step_deg, "amplitude_rad": math.radians(step_deg),
               "t_step": 0.0}
    return command, f"{step_deg:g}deg", step_deg


def _try_parameters(run, kwargs, params, step_size):
    """The FMUs' own checks (a negative inertia) answer at initialization or the first step: try one
    step first, so a refused value writes nothing."""
    from qlqg.cosim.master import CosimError

    try:
        run(**{**kwargs, "stop_time": step_size})
    except CosimError as exc:
        named = [k for k in params if k.partition(".")[2] in str(exc)] or list(params)
        given = " ".join(f"{k}={params[k]:g}" for k in named)
        logged = [m.split("] ", 1)[-1] for m in exc.messages]
        why = logged[0] if logged else str(exc)
        raise _error(f"--param {given}: refused by {exc.component or 'the system'}: {why}") from None
    except ValueError as exc:
        raise _error(exc) from exc


def _simulate_or_write_partial(run, kwargs, info, out):
    """The run's result; on a failed run its rows so far are written (never over an earlier good
    result) before exit 2."""
    from qlqg.cosim.master import CosimError, write_csv

    try:
        return run(**kwargs)
    except CosimError as exc:
        part = exc.result
        if part is not None:
            part.info = info
            written = write_csv(part, out)      # never over an earlier good result: <stem>.partial.*
            if written is not None:
                kept = f"; the earlier result {out} is kept" if Path(out).exists() else ""
                print(f"partial results ({len(part.data)} rows, incomplete) written to {written}{kept}",
                      file=sys.stderr)
        raise _error(str(exc).replace("\n", " ")) from exc
    except ValueError as exc:
        raise _error(exc) from exc


def _say_metrics(res, metrics, reference, check):
    """The console's summary of the response; exit 1 for a diverged one."""
    if metrics.get("status") == "diverged":
        import numpy as np

        y = res["y"]
        grown = (f"max |y| = {float(np.max(np.abs(y))):.3g} rad" if np.all(np.isfinite(y))
                 else "y is not finite")
        print(f"qlqg cosim: error: DIVERGED: y(t) grows away from r ({grown}); the result is not a servo "
              f"response and has no metrics (meta.json: status = diverged)"
              + (f"; {check.message()}" if check is not None and not check.ok else ""),
              file=sys.stderr)
        return 1
    if reference is None and "settling_time_s" in metrics:
        m = metrics
        st = "not settled" if math.isnan(m["settling_time_s"]) else f"{m['settling_time_s']:.3f} s"
        print(f"  y(end)/r = {m['final']:.4f}, overshoot {m['overshoot_pct']:.2f} %, 2 % settling {st}, "
              f"steady-state error {100 * m['steady_state_error']:+.2f} % of the step")
    elif reference is not None:
        print(f"  tracking error: max {metrics['max_abs_error_rad']:.4g} rad, "
              f"rms {metrics['rms_error_rad']:.4g} rad")
    return 0


def _operating_range(op_range, step_deg, reference, args):
    """``meta.json``'s record of whether the command stays in the design's operating range
    (:mod:`qlqg.cosim.operating_range`), after a warning on stderr when it does not; ``{}`` when the
    system carries no design to tell."""
    from qlqg.cosim.operating_range import check_amplitude

    if reference is not None:
        import numpy as np

        amplitude = math.degrees(float(np.max(np.abs(reference.v))))
        what = f"--reference {args.reference} (largest |r| {amplitude:.4g} deg)"
    else:
        amplitude = step_deg
        what = (f"--step-deg {args.step_deg}" if args.step_deg is not None
                else f"the bound step command of {step_deg:g} deg")
    record, warning = check_amplitude(op_range, amplitude, what,
                                      note="meta.json: beyond_operating_range = true")
    if record is None:
        return {}
    if warning is not None:
        print(f"qlqg cosim: warning: {warning}", file=sys.stderr, flush=True)
    return {"beyond_operating_range": record["beyond_operating_range"], "operating_range": record}


def _finite_or_null(v):
    """NaN/inf (e.g. the settling time of a loop that does not settle) as JSON null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite_or_null(x) for k, x in v.items()}
    return v


def _write_json(path, data):
    """JSON to a temporary file beside ``path``, then moved into place (NaN written as null)."""
    import json
    import os

    from qlqg.cosim.master import _default_mode

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp",
                                     delete=False) as fh:
        json.dump(_finite_or_null(data), fh, indent=2, allow_nan=False)
        fh.write("\n")
    try:
        os.chmod(fh.name, _default_mode())
        os.replace(fh.name, path)
    except BaseException:
        os.unlink(fh.name)
        raise


def _step_check(system, step_size, algorithm):
    """The linearized loop's verdict on h (:mod:`qlqg.cosim.stability`), or None if it cannot be made
    (the system has no compensator of this project, or it does not load: the run says why)."""
    from qlqg.cosim.ssp import SSPError
    from qlqg.cosim.stability import check_step, loop_from_system

    try:
        loop, plant_first = loop_from_system(system)
        return None if loop is None else check_step(loop, step_size, algorithm, plant_first)
    except (SSPError, OSError, ValueError):
        return None


# ------------------------------------------------------------------------ run
#: ``qlqg run --skip`` choices (qlqg.studies.method.STUDIES, here without importing it).
_STUDIES = ("psi", "montecarlo", "rho-trade", "compare", "sampled")


def add_run(subparsers):
    """``qlqg run [--plant FILE | --design FILE] [--out DIR] [--skip STUDY]...``."""
    p = subparsers.add_parser(
        "run", help="design, build, the paper's six step experiments, figures and report",
        description="The whole chain: QLQG/LTR design (design.json), build (FMUs and SSPs), "
                    "co-simulation of steps of 0.5, 5 and 50 deg with the LQG/LTR and QLQG/LTR "
                    "compensators (over a horizon sized to the servo: 2 s, 10 / the loop crossover, or 5 settling specs), the paper's Fig. 5-10, 12, 13 (figures/*.png) and report.md "
                    "comparing this project's numbers with the paper's, with a section on the method "
                    "itself: three side studies at the design's own rho and operating points (psi: the "
                    "Psi table of the exact QLQR; montecarlo: a short Monte Carlo check in "
                    "validation_short/; rho-trade: the LTR's rho trade; rows at other rho values are "
                    "marked as extrapolated beyond the design's rho), and section 7 (compare): the "
                    "design with and without integral action and a PID with Coulomb feed-forward on the "
                    "same plant, in steps, a load-disturbance step, a slow sine and a friction mismatch "
                    "of -30 % and +30 %, with a hunting prediction, and section 8 (sampled): the exported C "
                    "compensator as a drive runs it, at 20 kHz down to 500 Hz, with and without one sample "
                    "of computation delay (and an encoder with --encoder-counts). With --plant or --design the "
                    "chain runs for that servo, and the report states its parameters and which of the "
                    "paper's claims hold for it. Everything is made in a staging directory inside --out "
                    "and replaces the earlier run's outputs together at the end: a run that fails "
                    "(design, build, co-simulation) leaves --out as it was. A side study that fails does "
                    "not stop the run: everything is written, the report and the console name the study "
                    "and its error, and the exit code is 1.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--plant", metavar="FILE", type=Path,
                     help="plant file (.toml or .json, as for `qlqg design --plant`): design for this servo")
    src.add_argument("--design", metavar="FILE", type=Path,
                     help="start from an existing design.json (skips the design stage)")
    _add_out_dir(p)
    p.add_argument("--skip", metavar="STUDY", action="append", default=[], choices=_STUDIES,
                   help="leave out a side study (repeatable): psi, montecarlo or rho-trade (section 6), "
                        "compare (section 7), sampled (section 8); the report says which were skipped")
    p.add_argument("--tune", action="store_true",
                   help="tune the design to the plant file's time-domain [specs] first (as `qlqg design --tune`); "
                        "specs that cannot be met exit 1 before anything is written")
    p.add_argument("--best-effort", action="store_true",
                   help="with --tune: go on with the nearest design when the specs cannot be met (the report "
                        "says so)")
    p.add_argument("--encoder-counts", metavar="N", type=_encoder_counts, default=None,
                   help="section 8 also runs every sample rate with an encoder of N counts per load "
                        "revolution (y rounded to 2 pi / N); an integer >= 4")
    p.set_defaults(func=run_run)
    return p


def _encoder_counts(text):
    """``--encoder-counts N``: an integer >= 4 (argparse names the option and the value)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 4 (counts per load revolution), got {text!r}")
    if n < 4:
        raise argparse.ArgumentTypeError(f"must be an integer >= 4 (counts per load revolution), got {text!r}")
    return n


def run_run(args):
    """Run ``qlqg run``; exit 0, or 1 when an experiment diverged or a side study failed (after everything
    was written), said in one line."""
    from qlqg.cosim.master import CosimError
    from qlqg.artefacts.pipeline import BuildError
    from qlqg.run import run
    from qlqg.cosim.ssp import SSPError

    if args.encoder_counts is not None and "sampled" in args.skip:
        print(f"qlqg run: error: --encoder-counts {args.encoder_counts} is for the sampled study (section 8), "
              "which --skip sampled leaves out", file=sys.stderr)
        return 2
    try:
        s = run(args.out, progress=lambda s: print(s, flush=True), plant=args.plant, design_file=args.design,
                skip=tuple(dict.fromkeys(args.skip)), encoder_counts=args.encoder_counts, tune=args.tune,
                best_effort=args.best_effort)
    except (BuildError, CosimError, SSPError) as exc:
        raise _error(exc) from exc
    problems = [f"{e.label} {e.amplitude_deg:g} deg diverged" for e in s.experiments if e.diverged]
    problems += [f"side study {name} failed: {err}" for name, err in s.failed_studies]
    if problems:            # one line, whatever the number (the report has each in full)
        head = problems[0] if len(problems) == 1 else f"{len(problems)} problems: " + "; ".join(problems)
        print(f"qlqg run: error: {head}; the design, FMUs, experiments, figures and {s.report} are written",
              file=sys.stderr)
    return 1 if problems else 0

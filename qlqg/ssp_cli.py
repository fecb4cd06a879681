"""``qlqg ssp``: write the servo loop around any compensator and plant FMU as an SSP 1.0 file.

For a plant FMU from another tool, ``--map`` names its ports for the loop's roles
(:data:`qlqg.cosim.ssp.LOOP_PORTS`); ``--param`` binds parameters (inline SSV, like the
plant parameters of the built SSPs) and ``--step-deg`` the command ``Controller.r``.
The result loads in the project's master (``qlqg cosim --ssp``), FMPy's
``fmpy.ssp``, libcosim and ecos like ``build/ServoLoop.ssp``. Every name is checked
against the FMUs, and every ``--param`` value by one communication step of the FMUs
(their own checks refuse a non-physical value), before anything is written; the
file is written atomically.
"""
from __future__ import annotations

import math
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers):
    """``qlqg ssp --controller C.fmu --plant P.fmu [--map ROLE=PORT]... --out X.ssp``."""
    p = subparsers.add_parser(
        "ssp", help="write the servo loop around a compensator FMU and any plant FMU as an SSP file",
        description="Write the servo loop (Controller.u -> plant torque input, plant load-angle output "
                    "-> Controller.y) as an SSP 1.0 archive with the FMUs inside, the command "
                    "Controller.r and any --param as inline SSV parameter bindings. For a plant FMU "
                    "from another tool give its port names with --map (roles: u, theta_L). The SSP "
                    "loads in `qlqg cosim --ssp`, fmpy.ssp, libcosim and ecos.")
    p.add_argument("--controller", metavar="PATH", type=Path, required=True,
                   help="compensator FMU, e.g. build/Controller.fmu")
    p.add_argument("--plant", metavar="PATH", type=Path, required=True,
                   help="plant FMU (build/Plant.fmu, or another tool's)")
    p.add_argument("--map", metavar="ROLE=PORT", action="append", default=[],
                   help="the plant FMU's port for a loop role (repeatable): u=<torque input>, "
                        "theta_L=<load-angle output>; default: the role names")
    p.add_argument("--param", metavar="COMPONENT.NAME=VALUE", action="append", default=[],
                   help="bind a parameter, e.g. Plant.J_L=0.08 (repeatable; Plant is the plant FMU)")
    p.add_argument("--step-deg", metavar="DEG", default="5",
                   help="the bound step command Controller.r in degrees (default: 5)")
    p.add_argument("--stop-time", metavar="S", default="2",
                   help="the SSD's DefaultExperiment stop time in s (default: 2)")
    p.add_argument("--out", metavar="PATH", type=Path, required=True, help="the .ssp file to write")
    p.set_defaults(func=run)
    return p


def run(args):
    from qlqg import cosim_options as opt
    from qlqg.commands import _error, _number
    from qlqg.cosim.ssp import LOOP_PORTS, SSPError, servo_system, servo_view, write_ssp

    step_deg = _number("--step-deg", args.step_deg)
    stop_time = _number("--stop-time", args.stop_time, positive=True)
    if args.out.suffix != ".ssp":
        raise _error(f"--out must end in .ssp, got {str(args.out)!r}")
    name = args.out.stem if args.out.stem.isidentifier() else "ServoLoop"
    for f in (args.controller, args.plant):
        if not f.is_file():
            raise _error(f"FMU file {str(f)!r} does not exist")
    try:
        ports = opt.parse_assignments("--map", args.map, numeric=False)
        params = opt.parse_assignments("--param", args.param, numeric=True)
        opt.check_ports(args.plant, ports, LOOP_PORTS)
        system = servo_system(args.controller, args.plant, name=name, command=math.radians(step_deg),
                              ports=ports)
        opt.check_parameters(servo_view(system), params, command_options="--step-deg")
        if params:
            _refused_by_the_fmus(args, ports, params, step_deg)
        system.parameters.update(params)
        write_ssp(args.out, system, stop_time=stop_time)
    except (opt.OptionError, SSPError) as exc:
        raise _error(exc) from None
    print(f"wrote {args.out} (Controller.u -> Plant.{ports.get('u', 'u')}, "
          f"Plant.{ports.get('theta_L', 'theta_L')} -> Controller.y; bound: Controller.r = {step_deg:g} deg"
          + "".join(f", {k} = {v:g}" for k, v in params.items()) + ")")
    return 0


def _refused_by_the_fmus(args, ports, params, step_deg) -> None:
    """One communication step of the loop with ``params`` set, so that a value the FMUs'
    own checks reject (a negative inertia) is refused before the SSP is written.

    Raises
    ------
    OptionError
        Naming the assignment, the FMU that refused it and its logged reason.
    """
    from qlqg.cosim_options import OptionError
    from qlqg.cosim.master import CosimError, simulate

    try:
        simulate(controller=args.controller, plant=args.plant, ports=ports, parameters=params,
                 step_deg=step_deg, stop_time=1e-3, step_size=1e-3)
    except CosimError as exc:
        named = [k for k in params if k.partition(".")[2] in str(exc)] or list(params)
        given = " ".join(f"{k}={params[k]:g}" for k in named)
        logged = [m.split("] ", 1)[-1] for m in exc.messages]
        raise OptionError(f"--param {given}: refused by {exc.component or 'the system'}: "
                          f"{logged[0] if logged else exc}") from None

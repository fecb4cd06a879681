"""The ``qlqg validate`` subcommand (the work is :func:`qlqg.studies.validation.run_validation`)."""
from __future__ import annotations

import sys

from qlqg.sweep_cli import _float, _int


def _list(name, text, parse):
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ValueError(f"{name}: expected a comma-separated list, got {text!r}")
    return [parse(name, t) for t in items]


def _controller(name, text):
    if text not in ("qlqg", "lqg"):
        raise ValueError(f"{name}: unknown controller {text!r}; known: qlqg, lqg")
    return text


def _positive(name, text):
    v = _float(name, text)
    if not (v > 0 and v < float("inf")):
        raise ValueError(f"{name} must be a finite number > 0, got {text!r}")
    return v


def add_parser(subparsers):
    """Add ``qlqg validate`` to ``subparsers``; returns its parser."""
    p = subparsers.add_parser(
        "validate",
        help="check the statistical linearization against Monte Carlo co-simulation on Dask",
        description=(
            "At each operating point R of the design, co-simulate the built FMUs (the real "
            "stick-slip plant with the QLQG/LTR and the LQG/LTR compensator) driven by white "
            "noise of intensity R (a zero-order-held N(0, R/h) sequence, seeded), several seeds "
            "per point, and compare sigma_x2, sigma_z2 and the friction's describing gain (95 % "
            "confidence intervals from batch means) with the prediction of the statistically "
            "linearized loop (Eq. 35). Runs on a local Dask cluster or on --scheduler; finished "
            "runs are kept in OUT/runs.jsonl, so running the command again resumes. Writes "
            "OUT/validation.json (with the Psi table of the exact QLQR at the design's rho and "
            "operating points, plus 10 rho, rho/10 and rho/100 for its slope, those rows marked as "
            "extrapolated beyond the design's rho; a --R value that is not one of the design's "
            "operating points is marked too), OUT/validation_sigma.png and OUT/validation_hist.png. "
            "If the Psi table fails after the runs, the Monte Carlo results are still written, "
            "validation.json records the failure, the message names it and the exit code is 1 "
            "(--skip psi leaves the table out). The prediction at each R depends on that R alone; "
            "where the linearized load sticks there is none, and the point is run and shown without "
            "one. Refused before any run, with exit code 1 and one line: an integral design (its "
            "Eq. 35 takes the command as white noise on the integrated channel, which no command "
            "through r reproduces), and a compensator whose loop has no stationary prediction (e.g. "
            "unstable when the load slides: the line names it and suggests --controllers or --R)."))
    p.add_argument("--design", metavar="D", default="build/design.json",
                   help="design.json the FMUs were built from (default: build/design.json)")
    p.add_argument("--build", metavar="DIR", default="build",
                   help="directory with Plant.fmu, Controller.fmu, ControllerLQG.fmu (default: build)")
    p.add_argument("--out", metavar="DIR", default="build/validation",
                   help="output directory (default: build/validation)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler; default: a local cluster")
    p.add_argument("--workers", metavar="N", default=None,
                   help="worker processes of the local cluster (default: one per CPU core)")
    p.add_argument("--connect-timeout", metavar="S", default="30",
                   help="seconds to wait for --scheduler and a first worker (default: 30)")
    p.add_argument("--seeds", metavar="N", default="4", help="runs (seeds) per point (default: 4)")
    p.add_argument("--duration", metavar="S", default="40",
                   help="measured time per run after the warm-up [s] (default: 40)")
    p.add_argument("--warmup", metavar="S", default="2", help="discarded warm-up per run [s] (default: 2)")
    p.add_argument("--batches", metavar="N", default="20",
                   help="batches per run for the confidence intervals (default: 20)")
    p.add_argument("--step-size", metavar="H", default="1e-3", help="communication step h [s] (default: 1e-3)")
    p.add_argument("--R", metavar="LIST", default=None,
                   help="comma-separated command intensities (default: the design's operating points)")
    p.add_argument("--controllers", metavar="LIST", default="qlqg,lqg",
                   help="comma-separated: qlqg, lqg (default: qlqg,lqg)")
    p.add_argument("--skip", metavar="STUDY", action="append", default=[], choices=("psi",),
                   help="leave out a side study: psi (the Psi table of the exact QLQR); validation.json "
                        "then records it as skipped")
    p.add_argument("--no-psi", action="store_true", help="the same as --skip psi")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args):
    """Run ``qlqg validate``; exit 0 when every run succeeded, 1 otherwise, 130 if interrupted."""
    from qlqg.studies.validation import PsiTableError, ValidationError, run_validation
    from qlqg.studies.montecarlo import check_grid

    try:
        kw = {
            "seeds": _int("--seeds", args.seeds, 1),
            "duration": _positive("--duration", args.duration),
            "warmup": _float("--warmup", args.warmup),
            "batches": _int("--batches", args.batches, 2),
            "step_size": _positive("--step-size", args.step_size),
            "R": None if args.R is None else _list("--R", args.R, _positive),
            "controllers": _list("--controllers", args.controllers, _controller),
            "workers": None if args.workers is None else _int("--workers", args.workers, 1),
            "scheduler": args.scheduler,
            "connect_timeout": _positive("--connect-timeout", args.connect_timeout),
        }
        if not kw["warmup"] >= 0:
            raise ValueError(f"--warmup must be >= 0, got {args.warmup!r}")
        check_grid(kw["duration"], kw["warmup"], kw["batches"], kw["step_size"], flags=True)
        if kw["scheduler"] is not None and kw["workers"] is not None:
            raise ValueError("--workers applies to the local cluster; do not give it with --scheduler")
        no_psi = args.no_psi or "psi" in args.skip
        from qlqg.report.validation_figures import make_validation_figures

        s = run_validation(args.design, args.build, args.out, psi=not no_psi, figures=make_validation_figures,
                           progress=False if args.no_progress or getattr(args, "quiet", False) else None,
                           log=lambda m: print(m, flush=True), **kw)
    except KeyboardInterrupt:
        print(f"\nqlqg validate: interrupted; finished runs are in {args.out}/runs.jsonl; run the same "
              "command again to resume", file=sys.stderr)
        return 130
    except PsiTableError as exc:                 # the Monte Carlo is whole: show it, then the failure
        _print_summary(exc.summary)
        _traceback(args)
        print(f"qlqg validate: error: {exc}", file=sys.stderr)
        return 1
    except (ValidationError, ValueError, OSError) as exc:
        _traceback(args)
        print(f"qlqg validate: error: {exc}", file=sys.stderr)
        return 1
    _print_summary(s)
    return 0


def _traceback(args):
    """With ``--verbose``, the traceback of the error being handled (to stderr), as every
    command's error path in :func:`qlqg.cli.main` shows it."""
    if getattr(args, "verbose", False):
        import traceback
        traceback.print_exc()


def _print_summary(s):
    """The console summary of a written validation (:class:`qlqg.studies.validation.ValidationSummary`)."""
    print(f"validate: {s.n_runs} runs ({s.n_runs - s.n_skipped} now, {s.n_skipped} already done), "
          f"{s.wall_time_s:.1f} s; wrote {s.json_path}")
    for path in s.figures.values():
        print(f"validate: figure {path}")
    print(f"  {'controller':<10} {'R':>7}  {'sigma_x2 predicted':>18}  {'simulated [95 % CI]':<32} "
          f"{'error':>7}  {'P(x2 = 0)':>9}")
    for p in s.data["points"]:
        sim = p["simulated"]["sigma_x2"]
        ci = f"{_g(sim['mean'])} [{_g(sim['ci95'][0])}, {_g(sim['ci95'][1])}]"
        err = p["rel_error"]["sigma_x2"]
        print(f"  {p['controller']:<10} {p['R']:>7.0e}  {_g(p['predicted']['sigma_x2']):>18}  {ci:<32} "
              f"{'n/a' if err is None else f'{100 * err:+.1f}%':>7}  {100 * p['zero_fraction']:>8.1f}%"
              + ("  (R not one of the design's operating points)" if p.get("extrapolated") else ""))
    for p in s.data["points"]:
        if p.get("prediction", "ok") != "ok":        # said once, in full, not turned into a ratio
            print(f"validate: {p['prediction_reason']}")
    psi = s.data.get("psi_study", {})
    if psi.get("status") == "done":
        marked = sum(1 for r in s.data["psi"] if r.get("extrapolated"))
        print(f"validate: Psi table, {len(s.data['psi'])} rows at rho = "
              + ", ".join(f"{q:g}" for q in psi["rhos"]) + f" ({marked} extrapolated beyond the design's "
              f"rho = {psi['design_rho']:g} or its operating points)")
        for f in psi.get("failed_rhos", []):
            print(f"validate: Psi table: rho = {f['rho']:g} (beyond the design's rho) left out: {f['error']}")
        for f in psi.get("failed_points", []):
            print(f"validate: Psi table: no row at rho = {f['rho']:g}, R = {f['R']:g}: {f['error']}")
    elif psi.get("status") == "skipped":
        print("validate: Psi table skipped")


def _g(v):
    """``v`` as ``.4g``, or ``none`` where it is missing (no prediction, no finite estimate)."""
    return "none" if v is None else f"{v:.4g}"

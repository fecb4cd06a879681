"""Benchmarks (``qlqg bench``): a list of named measurements, each the minimum of repeats.

A measurement is a :class:`Measurement` (name, callable, optional bar in
seconds, description) in :data:`MEASUREMENTS`; add one with
:func:`register`. :func:`run_benchmarks` times each (``time.perf_counter``,
minimum over ``repeat`` runs after one untimed warm-up) and returns a list of
result dictionaries; ``qlqg bench`` prints each as it completes (with a
progress line on stderr while it measures), then a table, and writes JSON
(``--json PATH``). A missed bar is printed as missed with the load average. Bars are reported, never asserted: speed is a
benchmark's business, not a test's.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

__all__ = ["Measurement", "MEASUREMENTS", "register", "run_benchmarks", "format_table",
           "format_line", "verdict", "add_bench"]


from qlqg.bench.registry import MEASUREMENTS, Measurement, register  # noqa: F401 (the public names)


# ------------------------------------------------------------------------ runner
def _loadavg():
    """The 1-minute load average (NaN where the OS has none): a missed bar on a busy
    machine is a different finding from one on an idle machine."""
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else float("nan")


def run_benchmarks(names=None, repeat=5, *, on_result=None, on_progress=None):
    """Time the selected measurements; minimum of ``repeat`` runs each.

    Parameters
    ----------
    names : sequence of str, optional
        Names or name prefixes (``"design."``) to run; default all.
    repeat : int
        Timed runs per measurement (>= 1), after one untimed warm-up run.
    on_result : callable, optional
        Called with each result dict as soon as its measurement completes.
    on_progress : callable, optional
        Called as ``on_progress(index, total, name, stage)`` before each run
        (``stage`` is ``"setup"``, ``"warm-up"`` or ``"run i/n"``).

    Returns
    -------
    list of dict
        ``name, description, seconds (min), mean_s, repeats, bar_s, within_bar,
        loadavg`` (1-minute load average when the measurement ended), ``details``.
    """
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise ValueError(f"repeat must be an integer >= 1, got repeat={repeat!r}")
    def matches(m, n):
        return m.name == n or (n.endswith(".") and m.name.startswith(n))

    selected = [m for m in MEASUREMENTS if not names or any(matches(m, n) for n in names)]
    unmatched = [n for n in names or () if not any(matches(m, n) for m in MEASUREMENTS)]
    if unmatched:       # each name: a typo among good names must not be dropped silently
        raise ValueError(f"no benchmark matches {', '.join(unmatched)}; "
                         f"known: {', '.join(m.name for m in MEASUREMENTS)}")
    say = on_progress or (lambda *a: None)
    say(0, len(selected), "fixtures", "setup")
    _bench_design.setup([m.name for m in selected])
    results = []
    for i, m in enumerate(selected, 1):
        say(i, len(selected), m.name, "warm-up")
        details = m.func()                       # warm-up (imports, caches)
        times = []
        n = repeat if m.max_repeat is None else min(repeat, m.max_repeat)
        for k in range(n):
            say(i, len(selected), m.name, f"run {k + 1}/{n}")
            t0 = time.perf_counter()
            details = m.func()
            times.append(time.perf_counter() - t0)
        best = min(times)
        results.append({
            "name": m.name, "description": m.description, "seconds": best,
            "mean_s": sum(times) / len(times), "repeats": n, "bar_s": m.bar_s,
            "within_bar": None if m.bar_s is None else best <= m.bar_s,
            "loadavg": _loadavg(),
            "details": details or {},
        })
        if on_result is not None:
            on_result(results[-1])
    return results


def verdict(r):
    """``ok``, ``MISSED (load average L on N cores)`` or ``""`` (no bar) for a result.

    A bar is the time bar ``bar_s`` or a measurement's own target (``details["meets_target"]``,
    e.g. the doStep cost ratios of :mod:`qlqg.bench.bench_fmu`).
    """
    checks = [r["within_bar"], r.get("details", {}).get("meets_target")]
    checks = [c for c in checks if c is not None]
    if not checks:
        return ""
    if all(checks):
        return "ok"
    return f"MISSED (load average {r.get('loadavg', float('nan')):.2f} on {os.cpu_count()} cores)"


def format_details(details, prefix=""):
    """``key=value, ...`` of a measurement's details; a nested dict as ``key.sub=value`` (no raw
    Python dict in what a user reads)."""
    parts = []
    for k, v in details.items():
        if isinstance(v, dict):
            parts.append(format_details(v, f"{prefix}{k}."))
        else:
            parts.append(f"{prefix}{k}={v}")
    return ", ".join(p for p in parts if p)


def format_line(r):
    """One result as a line, printed as soon as the measurement completes."""
    bar = "" if r["bar_s"] is None else f", bar {1e3 * r['bar_s']:.0f} ms"
    v = verdict(r)
    bar += f" {v}" if v else ""
    det = format_details(r["details"])
    return (f"{r['name']}: min {1e3 * r['seconds']:.3f} ms, mean {1e3 * r['mean_s']:.3f} ms "
            f"({r['repeats']} runs){bar}" + (f"  [{det}]" if det else ""))


def format_table(results):
    """Plain-text table of :func:`run_benchmarks` results."""
    rows = [("benchmark", "min [ms]", "mean [ms]", "bar [ms]", "", "details")]
    for r in results:
        bar = "" if r["bar_s"] is None else f"{1e3 * r['bar_s']:.0f}"
        det = format_details(r["details"])
        rows.append((r["name"], f"{1e3 * r['seconds']:.3f}", f"{1e3 * r['mean_s']:.3f}", bar,
                     verdict(r), det))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i in (0, 4, 5) else c.rjust(w)
                       for i, (c, w) in enumerate(zip(row, widths))).rstrip() for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


class _ProgressLine:
    """``bench [3/27] design.full_7: run 2/5`` on stderr: redrawn in place on a terminal,
    a line per measurement otherwise (so a log stays short)."""

    def __init__(self, stream):
        self.stream, self.tty = stream, bool(getattr(stream, "isatty", lambda: False)())
        self.shown = 0

    def __call__(self, i, n, name, stage):
        text = f"bench [{i}/{n}] {name}: {stage}"
        if self.tty:
            self.stream.write("\r" + text.ljust(self.shown))
            self.shown = len(text)
        elif stage in ("setup", "warm-up"):
            self.stream.write(text + "\n")
        self.stream.flush()

    def clear(self):
        if self.tty and self.shown:
            self.stream.write("\r" + " " * self.shown + "\r")
            self.stream.flush()
            self.shown = 0


def add_bench(subparsers):
    """``qlqg bench [--json PATH] [--repeat N] [--only NAME ...]``."""
    p = subparsers.add_parser(
        "bench", help="time the stages and print a table",
        description="Time named measurements (minimum of repeats) and print a table; "
                    "bars are targets, reported but not enforced.")
    p.add_argument("--json", metavar="PATH", type=Path, help="also write the results as JSON")
    p.add_argument("--repeat", metavar="N", type=int, default=5, help="timed runs each (default 5)")
    p.add_argument("--only", metavar="NAME", nargs="+", action="extend",     # given twice: both lists
                   help="run only these measurements (a name, or a prefix ending in '.'; "
                        "--only may be given more than once): "
                        + ", ".join(m.name for m in MEASUREMENTS))
    p.set_defaults(func=run_bench)
    return p


def run_bench(args):
    """Run, print, and optionally write JSON."""
    from qlqg.errors import CommandError
    if args.repeat < 1:
        raise CommandError(f"--repeat must be >= 1, got {args.repeat}")
    line = _ProgressLine(open(os.devnull, "w") if getattr(args, "quiet", False) else sys.stderr)

    def done(r):
        line.clear()
        print(format_line(r), flush=True)

    try:
        results = run_benchmarks(args.only, repeat=args.repeat, on_result=done, on_progress=line)
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    finally:
        line.clear()
    print()
    print(format_table(results))
    if args.json is not None:
        payload = {"python": sys.version.split()[0], "platform": platform.platform(),
                   "cpu_count": os.cpu_count(), "measurements": results}
        from design.io import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


# The FMU, co-simulation and sweep measurements (fmu.*, cosim.*, sweep.*) register themselves.
from . import bench_design as _bench_design  # noqa: E402
from . import bench_cosim as _bench_cosim  # noqa: E402,F401
from . import bench_run as _bench_run  # noqa: E402,F401
from . import bench_native as _bench_native  # noqa: E402,F401
from . import bench_tune as _bench_tune  # noqa: E402,F401
from . import bench_fmi3 as _bench_fmi3  # noqa: E402,F401
from . import bench_sweep as _bench_sweep  # noqa: E402,F401

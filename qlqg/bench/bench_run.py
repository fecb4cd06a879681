"""``qlqg bench`` measurement of the README's main command, ``qlqg run`` (bar: 60 s).

``run.end_to_end``: :func:`qlqg.run.run` into a fresh temporary
directory: design, build, the six co-simulations, the reference check, the
figures and the report. Registered into :data:`qlqg.bench.command.MEASUREMENTS` when
:mod:`qlqg.bench.command` is imported; a benchmark, never a timed test.
"""
from __future__ import annotations

import shutil
import tempfile

from qlqg.bench.registry import register

#: The issue's target for ``qlqg run``.
RUN_BAR_S = 60.0


@register("run.end_to_end", bar_s=RUN_BAR_S, max_repeat=1,
          description="qlqg run: design, build, 6 co-simulations, reference check, figures, report")
def _run_end_to_end():
    from qlqg.run import run

    out = tempfile.mkdtemp(prefix="qlqg-bench-run-")
    try:
        summary = run(out, progress=None)
        return {k: round(v, 2) for k, v in summary.timings.items() if k != "total_before_report"}
    finally:
        shutil.rmtree(out, ignore_errors=True)

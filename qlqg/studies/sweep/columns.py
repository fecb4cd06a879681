"""The sweep's result columns, its error and the lock of a result file."""
from __future__ import annotations

from qlqg.cosim.metrics import DIVERGED, OK
from qlqg.studies.sweep.cases import PLANT_PARAMETERS

#: The status of a case: ``ok`` (a servo response, with its metrics), ``diverged`` (a result with
#: no metric: never data for a figure or a verdict, :mod:`qlqg.cosim.metrics`), ``failed`` (it could not
#: run: the ``error`` column says why; ``--retry-failed`` runs it again).
FAILED = "failed"
STATUSES = (OK, DIVERGED, FAILED)


#: Columns of the result CSV, in order:
#:
#: - inputs: ``case_id`` (stable, see :func:`qlqg.studies.sweep.cases.case_id`), ``controller``
#:   (``qlqg``/``lqg``), ``amplitude_deg`` [deg], ``sample`` (0 = nominal plant),
#:   the plant parameters ``T_c`` [N.m], ``J_L`` [kg.m2], ``K_G`` [N.m/rad],
#:   ``B_m`` [N.m.s/rad] set on the plant FMU, ``stop_time`` and ``step_size`` [s];
#: - metrics of the normalized response y/r (definitions of
#:   :func:`qlqg.cosim.metrics.step_metrics`): ``overshoot_pct`` [%],
#:   ``settling_time_s`` (2 % band; empty = not settled by ``stop_time``),
#:   ``steady_state_error`` (1 - y(stop_time)/r), ``iae_s``
#:   (:func:`qlqg.studies.sweep.case.iae_normalized`); all empty for a diverged or failed case
#:   (no value: NaN in Python, an empty CSV cell, null in Parquet);
#: - ``status`` (:data:`STATUSES`: ``ok``, ``diverged`` or ``failed``), ``error`` (the failure, one line),
#:   ``wall_time_s`` of the case, ``worker`` (``host:pid`` that ran it), ``fmus``
#:   (content hash of the FMUs it ran), ``design`` (hash of the design the
#:   controller FMU carries: figures use the rows of one design only).
RESULT_COLUMNS = (
    "case_id", "controller", "amplitude_deg", "sample", *PLANT_PARAMETERS,
    "stop_time", "step_size",
    "overshoot_pct", "settling_time_s", "steady_state_error", "iae_s",
    "status", "error", "wall_time_s", "worker", "fmus", "design",
)

#: Metric columns (float; empty in the CSV for a diverged or failed case, and the settling time of
#: a response that did not settle).
METRIC_COLUMNS = ("overshoot_pct", "settling_time_s", "steady_state_error", "iae_s")

#: Columns of a Parquet result only: the SHA-256 of the plant FMU and of the controller FMU a
#: case ran, and with ``save_traces`` every N-th sample of t [s], y [rad] and u [N.m].
FMU_SHA_COLUMNS = ("plant_sha256", "controller_sha256")
TRACE_COLUMNS = ("trace_t", "trace_y", "trace_u")

_FLOAT_COLUMNS = ("amplitude_deg", *PLANT_PARAMETERS, "stop_time", "step_size",
                  *METRIC_COLUMNS, "wall_time_s")

#: At most this many Dask tasks per sweep: beyond it, cases are batched so a
#: sweep of millions of cases does not put millions of tasks on the scheduler.
MAX_TASKS = 2000


class SweepError(RuntimeError):
    """A sweep cannot start or go on (bad build directory, result file, cluster)."""


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by an interrupt (Ctrl-C, SIGTERM), with what its result file holds.

    Parameters
    ----------
    interrupt : KeyboardInterrupt
        The interrupt itself (a subclass says which signal).
    out : path-like
        The result file.
    saved, total : int
        Cases of the sweep in ``out`` after the interrupt; cases of the sweep.
    before : int
        Cases of the sweep that were in ``out`` before it started.
    """

    def __init__(self, interrupt, out, *, saved, total, before=0):
        super().__init__(f"sweep interrupted: {saved} of {total} cases saved in {out}")
        self.interrupt, self.out = interrupt, out
        self.saved, self.total, self.before = int(saved), int(total), int(before)

    def saved_text(self):
        """What is saved, in words: ``7 of 40 cases are saved in X (3 from an earlier run)``."""
        earlier = f" ({self.before} from an earlier run)" if self.before else ""
        return f"{self.saved} of {self.total} cases are saved in {self.out}{earlier}"


def try_lock(f) -> bool:
    """Lock the open file ``f`` for this process alone, without waiting (POSIX ``flock``, held
    until ``f`` is closed): False if another process holds it. Where there is no ``fcntl``
    (not POSIX) there is no lock, as documented: True."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return True
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True

"""Sweeps of co-simulations on Dask: amplitudes x controllers x plant variations.

Each case (see :mod:`qlqg.studies.sweep.cases`) is one co-simulation of the BUILT FMUs by
the project's FMPy master (:mod:`qlqg.cosim.master`), with the plant variation set
through the plant FMU's parameters. Cases run as Dask tasks:

- Engine: a :class:`distributed.LocalCluster` (processes, one worker per
  core, one thread each, since a co-simulation is pure Python and holds the
  GIL) by default, or an existing cluster given by its scheduler address.
- FMU distribution: the FMU files travel as bytes through Dask (the result of
  one task, fetched by each worker), and each worker process writes them to its own
  local directory once, cached by content hash. No shared file system is
  assumed; the workers need only this package installed (they import the
  sweep code and the master).
- FMUs: the native twins of ``build/native`` by default (``fmus="python"``: the
  pythonfmu ones). A worker runs its cases in one case process of its own
  (:mod:`qlqg.studies.sweep.case_runner`), which extracts and instantiates each FMU once and
  resets it between cases (:class:`qlqg.cosim.master.InstancePool`); a case longer
  than ``case_timeout`` is killed with that process and recorded as failed.
  pythonfmu FMUs run their slave in the Python of the process that loads them;
  :func:`_probe_worker` checks each worker can load them before the sweep starts.
- Results: one CSV row per case, appended and flushed as cases finish, so an
  interrupted sweep loses nothing; a re-run with the same output file skips
  the cases already there (matched by their stable ``case_id``). A case whose
  response diverged is a row with ``status = diverged`` and no metric; a failed case
  is a row with ``status = failed`` and its error; the sweep goes on. An
  output ending in ``.parquet`` is a Parquet dataset (:mod:`qlqg.studies.sweep.parquet`)
  with the same rows, the FMUs' SHA-256 and, optionally, sampled trajectories.
"""
from __future__ import annotations

import contextlib
import math
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qlqg.studies.sweep import cases as _cases
from qlqg.studies.sweep.cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS

from qlqg.studies.sweep.case import (case_metrics, iae_normalized, run_case, simulate_case, _error_text,  # noqa: F401
                                _row_of, _worker_id)
from qlqg.studies.sweep.columns import (DIVERGED, FAILED, FMU_SHA_COLUMNS, MAX_TASKS, METRIC_COLUMNS,  # noqa: F401
                                   OK, RESULT_COLUMNS, STATUSES, TRACE_COLUMNS, SweepError, SweepInterrupted,
                                   _FLOAT_COLUMNS, try_lock)
from qlqg.studies.sweep.engine import (CaseProgress, InterruptLatch, _make_progress_bar,  # noqa: F401
                                  _quiet_worker_logs, _stop_progress_bar, dask_client, silence_dask_logs,
                                  next_done)
from qlqg.studies.sweep.fmus import (FMU_KINDS, FmuBundle, _file_sha256, _worker_fmu_paths, load_fmus,  # noqa: F401
                                plant_nominal)
from qlqg.studies.sweep.results import ResultFile, read_results  # noqa: F401
from qlqg.studies.sweep.worker import _WORKER_RUNNER, _probe_worker, _run_batch, _worker_runner  # noqa: F401


@dataclass
class SweepSummary:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
        The result CSV.
    table : numpy.ndarray
        The results of this sweep's cases, in case order (see :func:`read_results`).
    n_cases, n_skipped, n_run, n_failed : int
        Cases of the sweep; already in the file; run now; failed (in ``table``).
    n_diverged : int
        Cases of ``table`` whose response diverged (``status = diverged``, no metric).
    wall_time_s : float
        Wall time of the run (engine start-up included).
    engine : str
        Description of the Dask engine ("" if nothing had to run).
    """

    out: Path
    table: np.ndarray
    n_cases: int
    n_skipped: int
    n_run: int
    n_failed: int
    wall_time_s: float
    engine: str = ""
    n_diverged: int = 0


def build_cases(bundle, *, amplitudes_deg=None, controllers=("qlqg", "lqg"), samples=1,
                bounds=None, seed=0, stop_time=2.0, step_size=1e-3):
    """The cases of a sweep on the FMUs of ``bundle`` (see :func:`run_sweep`)."""
    controllers = _cases.check_controllers(controllers)
    amplitudes = (_cases.default_amplitudes_deg() if amplitudes_deg is None
                  else _cases.check_amplitudes(amplitudes_deg))
    if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    if bounds is None:
        bounds = dict(_cases.DEFAULT_BOUNDS) if samples > 1 else {}
    plants = _cases.sample_plants(plant_nominal(bundle), bounds, samples, seed)
    return _cases.make_cases(amplitudes, controllers, plants, stop_time, step_size,
                             fmu_hashes={c: bundle.case_hash(c) for c in controllers},
                             design_hashes={c: bundle.design_hash(c) for c in controllers})


def run_sweep(build_dir="build", out="build/sweep.csv", *, amplitudes_deg=None,
              controllers=("qlqg", "lqg"), samples=1, bounds=None, seed=0,
              stop_time=2.0, step_size=1e-3, scheduler=None, workers=None,
              client=None, retry_failed=False, batch_size=None, progress=None,
              log=None, connect_timeout=30.0, fmus="native", case_timeout=None,
              save_traces=0, batch_seconds=None):
    """Run a sweep of co-simulations on Dask, resumable through its result file.

    Parameters
    ----------
    build_dir : path-like
        ``qlqg build`` output with ``Plant.fmu``, ``Controller.fmu``, ``ControllerLQG.fmu``.
    out : path-like
        Result CSV, one row per case (see :data:`RESULT_COLUMNS`), or, ending in
        ``.parquet``, a Parquet dataset (:mod:`qlqg.studies.sweep.parquet`); added to if it
        exists, skipping the cases already in it.
    amplitudes_deg : sequence of float, optional
        Step amplitudes [deg]; default 20 log-spaced from 0.5 to 50.
    controllers : sequence of str
        ``"qlqg"`` (QLQG/LTR) and/or ``"lqg"`` (LQG/LTR).
    samples : int
        Plant samples including the nominal sample 0 (1 = nominal only).
    bounds : mapping, optional
        Relative bounds of ``T_c, J_L, K_G, B_m`` for the Monte Carlo samples;
        default :data:`qlqg.studies.sweep.cases.DEFAULT_BOUNDS` when ``samples > 1``.
    seed : int
        Seed of the Monte Carlo samples.
    stop_time, step_size : float
        Simulated time per case and communication step h [s].
    scheduler : str, optional
        Address of an existing Dask scheduler; default: a new LocalCluster.
    workers : int, optional
        Local worker processes (default: one per core); not with ``scheduler``.
    client : distributed.Client, optional
        Use this client instead (neither ``scheduler`` nor ``workers``).
    retry_failed : bool
        Run again the cases whose recorded status is ``failed`` (not ``diverged``: a
        diverged response is a result, and the same case diverges again).
    batch_size : int, optional
        Cases per Dask task at most; default :func:`default_batch_size` (1 for a small sweep).
    batch_seconds : float, optional
        A task returns the rows of the cases it ran once they took this long, and the rest of
        its batch runs as a new task (default :data:`BATCH_SECONDS`): how soon finished cases
        reach the result file, and what an interrupt can lose.
    progress : file-like or None or False
        Where the progress bar is drawn; default ``sys.stderr``; False: none.
    log : callable, optional
        Called with one-line progress messages (default: none).
    connect_timeout : float
        Seconds to wait for the scheduler (and for a first worker) with ``scheduler``.
    fmus : {"native", "python"}
        Run the native FMUs of ``build_dir/native`` (default) or the pythonfmu ones.
    case_timeout : float, optional
        Seconds a case may take (default :data:`qlqg.studies.sweep.case_runner.DEFAULT_TIMEOUT`); a case
        that takes longer is killed and recorded as failed.
    save_traces : int
        With a Parquet ``out``: keep every ``save_traces``-th sample of y(t) and u(t) per
        case (0: none).

    Returns
    -------
    SweepSummary

    Raises
    ------
    ValueError
        On a bad argument.
    SweepError
        If the FMUs, the output file or the Dask engine are not usable.
    """
    controllers = _cases.check_controllers(controllers)
    _check_out_options(out, case_timeout, save_traces)
    bundle = load_fmus(build_dir, controllers, fmus)
    cases = build_cases(bundle, amplitudes_deg=amplitudes_deg, controllers=controllers,
                        samples=samples, bounds=bounds, seed=seed, stop_time=stop_time,
                        step_size=step_size)
    return run_cases(bundle, cases, out, scheduler=scheduler, workers=workers, client=client,
                     retry_failed=retry_failed, batch_size=batch_size, progress=progress,
                     log=log, connect_timeout=connect_timeout, case_timeout=case_timeout,
                     save_traces=save_traces, batch_seconds=batch_seconds)


def _check_out_options(out, case_timeout, save_traces):
    from qlqg.studies.sweep.parquet import is_parquet

    if case_timeout is not None and (isinstance(case_timeout, bool)
                                     or not isinstance(case_timeout, (int, float))
                                     or not case_timeout > 0 or not math.isfinite(case_timeout)):
        raise ValueError(f"case_timeout must be a number of seconds > 0, got {case_timeout!r}")
    if isinstance(save_traces, bool) or not isinstance(save_traces, int) or save_traces < 0:
        raise ValueError(f"save_traces must be an integer >= 0, got {save_traces!r}")
    if save_traces and not is_parquet(out):
        raise ValueError(f"save_traces needs a Parquet result (an out ending in .parquet), "
                         f"got out={str(out)!r}")


def open_results(out, save_traces=0):
    """The result file of a sweep: a :class:`ResultFile` (CSV) or, for a path ending in
    ``.parquet``, a :class:`qlqg.studies.sweep.parquet.ParquetResults` dataset."""
    from qlqg.studies.sweep.parquet import ParquetResults, is_parquet

    return ParquetResults(out, save_traces) if is_parquet(out) else ResultFile(out)


def run_cases(bundle, cases, out, *, scheduler=None, workers=None, client=None,
              retry_failed=False, batch_size=None, progress=None, log=None,
              connect_timeout=30.0, case_timeout=None, save_traces=0, batch_seconds=None):
    """Run given cases on Dask into a resumable result file (the engine of :func:`run_sweep`).

    Parameters
    ----------
    bundle : FmuBundle
        The FMUs (:func:`load_fmus`).
    cases : sequence of qlqg.studies.sweep.cases.Case
        The cases (e.g. :func:`build_cases`, or made by hand); ids must be unique.
    out, scheduler, workers, client, retry_failed, batch_size, progress, log, connect_timeout
    case_timeout, save_traces, batch_seconds
        As in :func:`run_sweep`.

    Returns
    -------
    SweepSummary
    """
    t_start = time.perf_counter()
    _check_out_options(out, case_timeout, save_traces)
    if not isinstance(bundle, FmuBundle):
        raise ValueError(f"bundle must be an FmuBundle (see load_fmus), got {type(bundle).__name__}")
    cases = list(cases)
    if not all(isinstance(c, _cases.Case) for c in cases):
        raise ValueError("cases must be qlqg.studies.sweep.cases.Case objects")
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        raise ValueError("cases have duplicate case ids")
    for c in cases:
        needed = (PLANT_FMU, CONTROLLERS[c.controller][1])
        if any(name not in bundle.files for name in needed):
            raise ValueError(f"case {c.case_id} needs {needed}, not all in the bundle")
    if client is not None and (scheduler is not None or workers is not None):
        raise ValueError("give either client, or scheduler/workers, not both")
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int)
                                   or batch_size < 1):
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if batch_seconds is not None and (isinstance(batch_seconds, bool) or not isinstance(batch_seconds, (int, float))
                                      or not 0 <= batch_seconds < math.inf):
        raise ValueError(f"batch_seconds must be a number of seconds >= 0, got {batch_seconds!r}")
    say = log or (lambda msg: None)
    options = {"save_traces": save_traces,
               "batch_seconds": BATCH_SECONDS if batch_seconds is None else float(batch_seconds)}
    if case_timeout is not None:
        options["case_timeout"] = float(case_timeout)
    results, before = open_results(out, save_traces), 0
    try:
        with results:
            before = sum(c in results.done for c in ids)
            n_skipped, n_run, engine = _run_todo(
                bundle, cases, results, out, say, retry_failed=retry_failed, client=client,
                scheduler=scheduler, workers=workers, connect_timeout=connect_timeout,
                batch_size=batch_size, progress=progress, options=options)
    except KeyboardInterrupt as exc:
        # the rows written so far are in the file (a Parquet result flushed them on closing)
        raise SweepInterrupted(exc, out, saved=sum(c in results.done for c in ids), total=len(cases),
                               before=before) from None
    table = read_results(out, ids)
    n_failed = int(np.count_nonzero(table["status"] == FAILED))
    n_diverged = int(np.count_nonzero(table["status"] == DIVERGED))
    return SweepSummary(Path(out), table, len(cases), n_skipped, n_run, n_failed,
                        time.perf_counter() - t_start, engine, n_diverged)


def _run_todo(bundle, cases, results, out, say, *, retry_failed, client, scheduler, workers,
              connect_timeout, batch_size, progress, options):
    """The cases not yet in ``results`` (and the failed ones with ``retry_failed``) on Dask;
    returns ``(n_skipped, n_run, engine)``."""
    def is_done(case):
        status = results.done.get(case.case_id)
        return status is not None and not (retry_failed and status == FAILED)

    todo = [c for c in cases if not is_done(c)]
    n_skipped = len(cases) - len(todo)
    say(f"sweep: {len(cases)} cases, {n_skipped} already in {out}, {len(todo)} to run")
    if not todo:
        return n_skipped, 0, ""
    if client is not None:
        return n_skipped, _execute(client, bundle, todo, results, batch_size, progress, options), \
            "given Dask client"
    with dask_client(scheduler, workers, connect_timeout) as (c, engine):
        say(f"sweep: engine {engine}")
        return n_skipped, _execute(c, bundle, todo, results, batch_size, progress, options), engine


#: Without ``batch_size``, a worker thread gets at least this many tasks of a sweep (so the
#: load stays balanced) and a task at most :data:`MAX_BATCH` cases.
TASKS_PER_THREAD = 20
MAX_BATCH = 50
#: A task returns the rows of its cases once they took this long [s], and the rest of its batch
#: runs as a new task: finished cases reach the result file within about this time (plus one
#: case), whatever a case costs; a batch of fast cases (a native case takes a few ms) still runs
#: whole, so the task overhead stays what it was.
BATCH_SECONDS = 1.0


def default_batch_size(n_cases, n_threads):
    """Cases per Dask task: 1 for small sweeps; more when there are many cases per worker
    thread (a native case takes a few ms, about what Dask spends on a task) and always
    enough that a sweep has at most :data:`MAX_TASKS` tasks."""
    per_thread = math.ceil(n_cases / (max(1, n_threads) * TASKS_PER_THREAD))
    return max(1, min(MAX_BATCH, per_thread), math.ceil(n_cases / MAX_TASKS))


def _the_bundle(bundle):
    """Dask task: the sweep's FMUs (see :func:`_execute`)."""
    return bundle


def _case_dict(bundle, case):
    """What a worker gets of a case: its plain data and the SHA-256 of its two FMUs."""
    d = case.as_dict()
    d["plant_sha256"] = bundle.sha256[PLANT_FMU]
    d["controller_sha256"] = bundle.sha256[CONTROLLERS[case.controller][1]]
    return d


def _execute(client, bundle, todo, results, batch_size, progress, options=None):
    """Run ``todo`` on ``client``, writing each row as its task finishes; returns rows written."""
    try:
        client.run(_probe_worker, bundle)
    except Exception as exc:   # noqa: BLE001 - any worker-side failure: say what and stop
        raise SweepError(f"a Dask worker cannot run the FMUs ({_error_text(exc)}); the workers "
                         f"need this package (qlqg-servo) and numpy installed") from None
    # The FMUs as the result of a task, not scattered data: a scattered value lost with the
    # worker(s) holding it cannot be recovered (the rest of the sweep would fail), a task's
    # result is computed again from its task spec on the scheduler.
    run = uuid.uuid4().hex[:8]
    bundle_future = client.submit(_the_bundle, bundle, key=f"qlqg-fmus-{bundle.key[:16]}-{run}",
                                  pure=False)
    size = batch_size or default_batch_size(len(todo), sum(client.nthreads().values()))
    options = {"batch_seconds": BATCH_SECONDS, **(options or {})}

    def submit(batch):
        return client.submit(_run_batch, batch, bundle_future, options, pure=False, retries=0,
                             key=f"qlqg-case-{batch[0]['case_id']}-{run}")

    def rest_of(batch, rows):
        # a task that returned after BATCH_SECONDS: the rest of its batch as a new task
        rest = batch[len(rows):]
        return (submit(rest), rest) if rest else None

    batches = [[_case_dict(bundle, c) for c in todo[i:i + size]] for i in range(0, len(todo), size)]
    futures = {submit(batch): batch for batch in batches}
    stream = sys.stderr if progress is None else progress
    bar = CaseProgress(stream, len(todo)) if stream else None
    # a batch whose task failed: every case of it is recorded as failed
    return collect(client, futures, bundle_future, bar, results.write,
                   lambda batch, err: [_row_of(case, FAILED, error=err) for case in batch],
                   rest_of)


def collect(client, futures, bundle_future, bar, write, on_failure, rest_of=None):
    """Pass each finished task's items to ``write``, as the tasks finish; returns how many.

    ``futures`` maps each task's future to its work. A task that itself failed (a worker
    died, e.g. an FMU crashed its process, and Dask gave up) gives the items
    ``on_failure(work, error_text)`` instead, and the rest goes on. ``rest_of(work, items)``,
    if given, returns ``(future, rest)`` of a new task for the work a finished task left
    undone, or None. On an error or an interrupt the tasks left are cancelled; the progress
    bar ``bar`` (or None: a :class:`qlqg.studies.sweep.engine.CaseProgress`, or distributed's) is
    stopped and the FMUs' task ``bundle_future`` cancelled in any case. The sweep's and
    ``qlqg validate``'s loop.
    """
    from distributed import as_completed

    advance = getattr(bar, "advance", None)
    latch = InterruptLatch()
    try:
        pending = as_completed(list(futures))
        with latch.watch():
            written = _collect_into(pending, futures, write, on_failure, rest_of, advance, latch)
    except BaseException as exc:
        # On an interrupt, a local cluster is closed next, which stops its workers;
        # cancelling first only makes each worker log a warning about the cancelled task.
        if isinstance(exc, KeyboardInterrupt) and getattr(client, "cluster", None) is not None:
            # their stderr is the user's terminal: the stop of a running case is no news there
            with contextlib.suppress(Exception):
                client.run(silence_dask_logs)
        else:
            client.cancel(list(futures))
        raise
    finally:
        if bar is not None:
            bar.stop() if advance is not None else _stop_progress_bar(bar)
        with contextlib.suppress(Exception):
            client.cancel([bundle_future])
    return written


def _collect_into(pending, futures, write, on_failure, rest_of, advance, latch):
    """The loop of :func:`collect`; returns the items written."""
    written = 0
    while (fut := next_done(pending, latch)) is not None:
        work = futures.pop(fut)
        try:
            items = fut.result()
        except Exception as exc:   # noqa: BLE001 - the task failed: record its work, go on
            items = on_failure(work, _error_text(exc))
        for item in items:
            write(item)
            written += 1
        if advance is not None:
            advance(len(items))
        fut.release()
        more = rest_of(work, items) if rest_of is not None else None
        if more is not None:
            futures[more[0]] = more[1]
            pending.add(more[0])
    return written

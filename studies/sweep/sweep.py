"""Sweeps of co-simulations on Dask: amplitudes x controllers x plant variations.

Each case (see :mod:`studies.sweep.cases`) is one co-simulation of the BUILT FMUs by
the project's FMPy master (:mod:`cosim.master`), with the plant variation set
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
  (:mod:`studies.sweep.case_runner`), which extracts and instantiates each FMU once and
  resets it between cases (:class:`cosim.master.InstancePool`); a case longer
  than ``case_timeout`` is killed with that process and recorded as failed.
  pythonfmu FMUs run their slave in the Python of the process that loads them;
  :func:`_probe_worker` checks each worker can load them before the sweep starts.
- Results: one CSV row per case, appended and flushed as cases finish, so an
  interrupted sweep loses nothing; a re-run with the same output file skips
  the cases already there (matched by their stable ``case_id``). A failed case
  is a row with ``status = failed`` and its error, and the sweep goes on. An
  output ending in ``.parquet`` is a Parquet dataset (:mod:`studies.sweep.parquet`)
  with the same rows, the FMUs' SHA-256 and, optionally, sampled trajectories.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import math
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studies.sweep import cases as _cases
from studies.sweep.cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS

from studies.sweep.case import (iae_normalized, run_case, simulate_case, step_metrics, _error_text,  # noqa: F401
                                _row_of, _worker_id)
from studies.sweep.columns import (FMU_SHA_COLUMNS, MAX_TASKS, METRIC_COLUMNS, RESULT_COLUMNS,  # noqa: F401
                                   TRACE_COLUMNS, SweepError, _FLOAT_COLUMNS, try_lock)
from studies.sweep.engine import _make_progress_bar, _quiet_worker_logs, _stop_progress_bar, dask_client  # noqa: F401
from studies.sweep.fmus import (FMU_KINDS, FmuBundle, _file_sha256, _worker_fmu_paths, load_fmus,  # noqa: F401
                                plant_nominal)
from studies.sweep.results import ResultFile, read_results  # noqa: F401
from studies.sweep.worker import _WORKER_RUNNER, _probe_worker, _run_batch, _worker_runner  # noqa: F401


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
              save_traces=0):
    """Run a sweep of co-simulations on Dask, resumable through its result file.

    Parameters
    ----------
    build_dir : path-like
        ``qlqg build`` output with ``Plant.fmu``, ``Controller.fmu``, ``ControllerLQG.fmu``.
    out : path-like
        Result CSV, one row per case (see :data:`RESULT_COLUMNS`), or, ending in
        ``.parquet``, a Parquet dataset (:mod:`studies.sweep.parquet`); added to if it
        exists, skipping the cases already in it.
    amplitudes_deg : sequence of float, optional
        Step amplitudes [deg]; default 20 log-spaced from 0.5 to 50.
    controllers : sequence of str
        ``"qlqg"`` (QLQG/LTR) and/or ``"lqg"`` (LQG/LTR).
    samples : int
        Plant samples including the nominal sample 0 (1 = nominal only).
    bounds : mapping, optional
        Relative bounds of ``T_c, J_L, K_G, B_m`` for the Monte Carlo samples;
        default :data:`studies.sweep.cases.DEFAULT_BOUNDS` when ``samples > 1``.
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
        Run again the cases whose recorded status is ``failed``.
    batch_size : int, optional
        Cases per Dask task; default :func:`default_batch_size` (1 for a small sweep).
    progress : file-like or None or False
        Where the progress bar is drawn; default ``sys.stderr``; False: none.
    log : callable, optional
        Called with one-line progress messages (default: none).
    connect_timeout : float
        Seconds to wait for the scheduler (and for a first worker) with ``scheduler``.
    fmus : {"native", "python"}
        Run the native FMUs of ``build_dir/native`` (default) or the pythonfmu ones.
    case_timeout : float, optional
        Seconds a case may take (default :data:`studies.sweep.case_runner.DEFAULT_TIMEOUT`); a case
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
                     save_traces=save_traces)


def _check_out_options(out, case_timeout, save_traces):
    from studies.sweep.parquet import is_parquet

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
    ``.parquet``, a :class:`studies.sweep.parquet.ParquetResults` dataset."""
    from studies.sweep.parquet import ParquetResults, is_parquet

    return ParquetResults(out, save_traces) if is_parquet(out) else ResultFile(out)


def run_cases(bundle, cases, out, *, scheduler=None, workers=None, client=None,
              retry_failed=False, batch_size=None, progress=None, log=None,
              connect_timeout=30.0, case_timeout=None, save_traces=0):
    """Run given cases on Dask into a resumable result file (the engine of :func:`run_sweep`).

    Parameters
    ----------
    bundle : FmuBundle
        The FMUs (:func:`load_fmus`).
    cases : sequence of studies.sweep.cases.Case
        The cases (e.g. :func:`build_cases`, or made by hand); ids must be unique.
    out, scheduler, workers, client, retry_failed, batch_size, progress, log, connect_timeout
    case_timeout, save_traces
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
        raise ValueError("cases must be studies.sweep.cases.Case objects")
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
    say = log or (lambda msg: None)
    n_run = 0
    engine = ""
    options = {"save_traces": save_traces}
    if case_timeout is not None:
        options["case_timeout"] = float(case_timeout)
    with open_results(out, save_traces) as results:
        def is_done(case):
            status = results.done.get(case.case_id)
            return status is not None and not (retry_failed and status == "failed")

        todo = [c for c in cases if not is_done(c)]
        n_skipped = len(cases) - len(todo)
        say(f"sweep: {len(cases)} cases, {n_skipped} already in {out}, {len(todo)} to run")
        if todo:
            if client is not None:
                engine = "given Dask client"
                n_run = _execute(client, bundle, todo, results, batch_size, progress, options)
            else:
                with dask_client(scheduler, workers, connect_timeout) as (c, engine):
                    say(f"sweep: engine {engine}")
                    n_run = _execute(c, bundle, todo, results, batch_size, progress, options)
    table = read_results(out, ids)
    n_failed = int(np.count_nonzero(table["status"] != "ok"))
    return SweepSummary(Path(out), table, len(cases), n_skipped, n_run, n_failed,
                        time.perf_counter() - t_start, engine)


TASKS_PER_THREAD = 20
MAX_BATCH = 50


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
    batches = [[_case_dict(bundle, c) for c in todo[i:i + size]] for i in range(0, len(todo), size)]
    futures = {}
    for batch in batches:
        key = f"qlqg-case-{batch[0]['case_id']}-{run}"
        futures[client.submit(_run_batch, batch, bundle_future, options, key=key, pure=False,
                              retries=0)] = batch
    stream = sys.stderr if progress is None else progress
    unit = "cases" if size == 1 else f"batches of {size} cases"
    bar = _make_progress_bar(list(futures), client, stream, unit) if stream else None
    # a batch whose task failed: every case of it is recorded as failed
    return collect(client, futures, bundle_future, bar, results.write,
                   lambda batch, err: [_row_of(case, "failed", error=err) for case in batch])


def collect(client, futures, bundle_future, bar, write, on_failure):
    """Pass each finished task's items to ``write``, as the tasks finish; returns how many.

    ``futures`` maps each task's future to its work. A task that itself failed (a worker
    died, e.g. an FMU crashed its process, and Dask gave up) gives the items
    ``on_failure(work, error_text)`` instead, and the rest goes on. On an error or an
    interrupt the tasks left are cancelled; the progress bar ``bar`` (or None) is
    stopped and the FMUs' task ``bundle_future`` cancelled in any case. The sweep's
    and ``qlqg validate``'s loop.
    """
    from distributed import as_completed

    written = 0
    try:
        for fut in as_completed(list(futures)):
            work = futures.pop(fut)
            try:
                items = fut.result()
            except Exception as exc:   # noqa: BLE001 - the task failed: record its work, go on
                items = on_failure(work, _error_text(exc))
            for item in items:
                write(item)
                written += 1
            fut.release()
    except BaseException as exc:
        # On an interrupt, a local cluster is closed next, which stops its workers;
        # cancelling first only makes each worker log a warning about the cancelled task.
        if isinstance(exc, KeyboardInterrupt) and getattr(client, "cluster", None) is not None:
            # their stderr is the user's terminal: the stop of a running case is no news there
            with contextlib.suppress(Exception):
                client.run(_quiet_worker_logs)
        else:
            client.cancel(list(futures))
        raise
    finally:
        if bar is not None:
            _stop_progress_bar(bar)
        with contextlib.suppress(Exception):
            client.cancel([bundle_future])
    return written

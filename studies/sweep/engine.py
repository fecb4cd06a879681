"""The sweep's engine: a Dask LocalCluster or an existing scheduler, and the progress bar."""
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

from studies.sweep.columns import SweepError


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start worker processes with SIGINT ignored (inherited through fork and exec).

    Ctrl-C in a terminal signals the whole foreground process group: without this
    every worker process prints its own KeyboardInterrupt traceback. The workers
    are stopped by the cluster's shutdown in the main process instead, which
    handles the interrupt once.
    """
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _local_dask_logs():
    """Errors only from distributed while a local cluster runs the sweep (unless the root logger
    asks for more, ``qlqg --verbose``): its workers share the user's terminal, and warnings such
    as "Event loop was unresponsive" on a loaded machine say nothing about the sweep. Yields a
    function that quiets the workers of a client the same way (or does nothing)."""
    import logging

    if logging.getLogger().getEffectiveLevel() <= logging.INFO:
        yield lambda client: None
        return
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.ERROR)

    def quiet(client):
        with contextlib.suppress(Exception):
            client.run(_quiet_worker_logs)
    try:
        yield quiet
    finally:
        log.setLevel(level)


@contextlib.contextmanager
def dask_client(scheduler=None, workers=None, timeout=30.0):
    """A :class:`distributed.Client` on a new LocalCluster or an existing scheduler.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``). Default: a
        new :class:`distributed.LocalCluster` for the duration of the context.
    workers : int, optional
        Number of local worker processes (one thread each); default: one per
        CPU core. Only without ``scheduler``.
    timeout : float
        Seconds to wait for the scheduler and for a first worker.

    Yields
    ------
    (distributed.Client, str)
        The client and a one-line description of the engine.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None and workers is not None:
        raise ValueError("workers applies to the local cluster only; "
                         "do not give it with a scheduler address")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool)
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        # the scheduler's HTTP server (health, metrics) on a free local port: the default
        # 8787 taken by another cluster would be a warning on every run
        with _local_dask_logs() as quiet:
            with _workers_ignore_sigint():
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address="127.0.0.1:0", host="127.0.0.1")
            with cluster, Client(cluster) as client:
                quiet(client)
                yield client, f"LocalCluster, {n} worker process(es) x 1 thread"
        return
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"scheduler must be an address like tcp://host:8786, got {scheduler!r}")
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError, AssertionError) as exc:
        # (distributed answers a malformed address with ValueError or AssertionError)
        reason = str(exc) or f"not a Dask scheduler address ({type(exc).__name__})"
        raise SweepError(f"cannot connect to the Dask scheduler at {scheduler!r}: {reason}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise SweepError(f"the Dask scheduler at {scheduler!r} has no worker "
                             f"(waited {timeout:g} s)") from None
        n = len(client.scheduler_info(n_workers=-1)["workers"])
        yield client, f"Dask scheduler {scheduler}, {n} worker(s)"
    finally:
        client.close()


_BAR_INTERVAL = 0.1   # s; the scheduler feeds the bar at this period


def _make_progress_bar(futures, client, stream, unit="tasks"):
    """A distributed TextProgressBar drawing to ``stream``, listening in the client's loop.

    On a terminal it redraws in place; to a file or pipe it writes a line when
    the count changes, at most every 2 s (and the last one), so logs stay short.
    """
    from distributed.diagnostics.progressbar import TextProgressBar

    n_tasks = len(futures)
    tty = bool(getattr(stream, "isatty", lambda: False)())

    class _Bar(TextProgressBar):
        _last_draw = (-1, -math.inf)

        def _draw_bar(self, remaining, all, **kwargs):
            # ``all`` also counts the tasks' dependencies (the scattered FMUs):
            # count our tasks only.
            done = max(0, n_tasks - remaining)
            now = time.monotonic()
            if not tty and (done == self._last_draw[0]
                            or (done < n_tasks and now - self._last_draw[1] < 2.0)):
                return
            self._last_draw = (done, now)
            frac = done / n_tasks if n_tasks else 1.0
            bar = "#" * int(self.width * frac)
            text = (f"[{bar:<{self.width}}] {done}/{n_tasks} {unit} | {int(100 * frac)}% "
                    f"| {self.elapsed:.1f} s")
            with contextlib.suppress(ValueError, OSError):
                stream.write(("\r" + text) if tty else (text + "\n"))
                stream.flush()

        def _draw_stop(self, **kwargs):
            if tty:
                with contextlib.suppress(ValueError, OSError):
                    stream.write("\n")
                    stream.flush()

    bar = _Bar(futures, scheduler=client.scheduler.address, loop=client.loop,
               start=False, width=30, interval=_BAR_INTERVAL)
    client.loop.add_callback(bar.listen)
    # The scheduler-side Progress waits until it sees every key; wait for its
    # first report before results are consumed and their keys released.
    deadline = time.monotonic() + 10.0
    while not hasattr(bar, "_last_response") and time.monotonic() < deadline:
        time.sleep(0.02)
    return bar


def _stop_progress_bar(bar, wait=2.0):
    """Let the bar draw its end, then close its feed (the scheduler sees the close
    at its next write, one interval later, and ends the feed without an error)."""
    deadline = time.monotonic() + wait
    while getattr(bar, "status", None) not in ("finished", "error") and time.monotonic() < deadline:
        time.sleep(0.02)
    with contextlib.suppress(Exception):
        bar.comm.abort()
    time.sleep(2.5 * _BAR_INTERVAL)


def _quiet_worker_logs():
    """On a local worker being shut down after an interrupt: only errors from distributed."""
    import logging

    logging.getLogger("distributed").setLevel(logging.ERROR)


#: Without --batch-size, a worker thread gets at least this many tasks of a sweep (so the
#: load stays balanced) and a task at most :data:`MAX_BATCH` cases.

"""The sweep's engine: a Dask LocalCluster or an existing scheduler, and the progress bars."""
from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time

from qlqg.studies.sweep.columns import SweepError


@contextlib.contextmanager
def _sigint_held():
    """Hold SIGINT back while the local cluster's worker processes start; yields ``release``.

    Ctrl-C in a terminal signals the whole foreground process group: a worker process that
    received it would print its own KeyboardInterrupt traceback, and the cluster's shutdown in
    the main process stops the workers anyway. So while the cluster starts, SIGINT is ignored
    (a disposition that fork and exec pass on to the worker processes and their case
    processes) and blocked in the main thread (a mask its new threads and processes inherit).
    A Ctrl-C that arrives meanwhile is not lost, as it would be if it were only ignored (the
    sweep ran on): a blocked signal is never discarded, it stays pending and is delivered to
    the handler of before by ``release()``, which the caller calls where the cluster's
    shutdown is in place. Elsewhere than in the main thread of a POSIX process, nothing is held.
    """
    import signal

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield lambda: None
        return
    # multiprocessing's resource tracker unblocks SIGINT in the thread that starts it: started now
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    held = [True]

    def release():
        if held[0]:
            held[0] = False
            signal.signal(signal.SIGINT, handler)          # first: a pending SIGINT goes to it
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    try:
        yield release
    finally:
        release()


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
        with _local_dask_logs() as quiet, _sigint_held() as release:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address="127.0.0.1:0", host="127.0.0.1")
            with cluster:
                release()           # a Ctrl-C held while the workers started: delivered here
                with Client(cluster) as client:
                    quiet(client)
                    try:
                        yield client, f"LocalCluster, {n} worker process(es) x 1 thread"
                    except KeyboardInterrupt:
                        # its workers share the user's terminal: their shutdown is no news there
                        with contextlib.suppress(Exception):
                            client.run(silence_dask_logs)
                        raise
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
    """On a local worker while the sweep runs: only errors from distributed."""
    import logging

    logging.getLogger("distributed").setLevel(logging.ERROR)


#: The loggers that a cluster's shutdown after an interrupt fills (with their descendants).
DASK_LOGGERS = ("distributed", "tornado", "asyncio")


def silence_dask_logs():
    """Nothing below CRITICAL from distributed, tornado or asyncio in this process, after an
    interrupt (in the CLI, and on a local worker about to be shut down, whose heartbeat to a
    scheduler already closing fails with a CommClosedError traceback): their loggers and every
    descendant with a level of its own (distributed's configuration gives ``tornado.application``
    ERROR, so a parent's level does not reach it: a SIGTERM mid-sweep printed tornado's traceback
    of distributed's ``sync.cancel`` NameError, measured here)."""
    import logging

    names = [n for n in list(logging.root.manager.loggerDict)
             if any(n == p or n.startswith(p + ".") for p in DASK_LOGGERS)]
    for name in {*DASK_LOGGERS, *names}:
        logging.getLogger(name).setLevel(logging.CRITICAL)


class InterruptLatch:
    """Keeps an interrupt that a signal handler raised, so that the sweep's loop stops even where
    Python could not propagate it.

    A signal handler runs between any two bytecodes of the main thread, also inside a
    ``__del__`` (a Dask future dropped in the loop): there the KeyboardInterrupt is "ignored"
    (printed with a traceback) and the sweep would run on. While :meth:`watch` is active, the
    handlers of SIGINT and SIGTERM are wrapped to remember what they raised, such an ignored
    interrupt is not printed, and :meth:`check` raises it again.
    """

    def __init__(self):
        self.exc = None

    @contextlib.contextmanager
    def watch(self):
        """Wrap the Python handlers of SIGINT and SIGTERM (main thread only) for the context."""
        import signal

        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        wrappers = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            prev = signal.getsignal(sig)
            if callable(prev):
                wrappers[sig] = (self._wrap(prev), prev)
                signal.signal(sig, wrappers[sig][0])
        hook = sys.unraisablehook

        def unraisable(u):
            if u.exc_value is None or u.exc_value is not self.exc:     # not the interrupt kept here
                hook(u)
        sys.unraisablehook = unraisable
        try:
            yield self
        finally:
            sys.unraisablehook = hook
            for sig, (wrapper, prev) in wrappers.items():
                if signal.getsignal(sig) is wrapper:     # not replaced (a first signal ignores the next)
                    signal.signal(sig, prev)

    def _wrap(self, prev):
        def handler(signum, frame):
            try:
                prev(signum, frame)
            except BaseException as exc:
                self.exc = exc
                raise
        return handler

    def check(self):
        """Raise the interrupt a handler raised, if any."""
        if self.exc is not None:
            raise self.exc


#: How often [s] the sweep's loop looks for an interrupt while it waits for a task.
POLL_SECONDS = 0.05


def next_done(pending, latch):
    """The next finished future of the ``as_completed`` set ``pending`` (None when none is left),
    waiting at most :data:`POLL_SECONDS` at a time (woken as a future finishes) and raising
    an interrupt ``latch`` keeps."""
    wake = getattr(pending, "thread_condition", None)      # what as_completed notifies
    while not pending.has_ready():
        if pending.is_empty():
            return None
        latch.check()
        if wake is None:
            time.sleep(POLL_SECONDS)
        else:
            with wake:
                wake.wait(timeout=POLL_SECONDS)
    latch.check()
    return next(pending)



class CaseProgress:
    """The sweep's progress bar, counting result rows as the client writes them.

    A count of cases, not of Dask tasks: a task runs a batch of cases and may hand the
    rest of its batch on to a new task (:func:`qlqg.studies.sweep.worker._run_batch`). On a
    terminal it redraws in place; to a file or pipe it writes a line when the count
    changes, at most every 2 s (and the last one), so logs stay short.

    Parameters
    ----------
    stream : file-like
        Where the bar is drawn.
    total : int
        Cases to run.
    unit : str
        What is counted (``"cases"``).
    """

    width = 30

    def __init__(self, stream, total, unit="cases"):
        self.stream, self.total, self.unit = stream, int(total), unit
        self.done = 0
        self.t0 = time.monotonic()
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._last = (-1, -math.inf)
        self._draw(force=True)

    def advance(self, n=1):
        """Count ``n`` more cases written."""
        self.done += int(n)
        self._draw()

    def stop(self):
        """Draw the end (the count reached, or where it stopped)."""
        self._draw(force=True)
        if self.tty:
            self._write("\n")

    def _draw(self, force=False):
        now = time.monotonic()
        if not force and not self.tty and (self.done == self._last[0]
                                           or (self.done < self.total and now - self._last[1] < 2.0)):
            return
        if self.done == self._last[0] and not self.tty:
            return
        self._last = (self.done, now)
        frac = self.done / self.total if self.total else 1.0
        text = (f"[{'#' * int(self.width * frac):<{self.width}}] {self.done}/{self.total} {self.unit} "
                f"| {int(100 * frac)}% | {now - self.t0:.1f} s")
        self._write(("\r" + text) if self.tty else (text + "\n"))

    def _write(self, text):
        with contextlib.suppress(ValueError, OSError):
            self.stream.write(text)
            self.stream.flush()

"""A sweep worker's case process: runs cases with reused FMU instances, under a timeout.

A Dask worker does not run a case itself. It keeps one child process (started
with :mod:`subprocess`, since Dask's worker processes are daemonic and may not
use :mod:`multiprocessing` children) and sends it one case at a time:

- the child holds a :class:`qlqg.cosim.master.InstancePool`, so each FMU is
  extracted and instantiated once per child and reset (``fmi2Reset``) between
  cases;
- the worker waits for each answer at most ``timeout`` seconds. A case that
  hangs (an FMU that never returns from ``fmi2DoStep``) cannot be stopped
  inside its thread, so the child is killed, the case is recorded as failed
  with the reason, and a new child runs the next case. An FMU that crashes its
  process (a segfault) kills only the child, and is recorded the same way.

Protocol: pickled messages over the child's stdin and a private duplicate of
its stdout (fd 1 itself is pointed at stderr, so whatever an FMU prints cannot
corrupt the protocol). One request, one answer.
"""
from __future__ import annotations

import os
import pickle
import select
import signal
import subprocess
import sys
import time

#: Default seconds a case may take before its process is killed (``qlqg sweep --case-timeout``).
DEFAULT_TIMEOUT = 300.0
#: Seconds the child may take to start (imports) before the worker gives up on it.
START_TIMEOUT = 120.0


class CaseProcessError(RuntimeError):
    """The case process could not be started or answered garbage."""


def _rss_bytes():
    """Resident set size of this process [bytes] (Linux ``/proc``; NaN elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return float("nan")


class CaseRunner:
    """The worker side: one child process, started on first use and replaced when killed.

    Parameters
    ----------
    timeout : float
        Seconds a case may take (> 0).
    """

    def __init__(self, timeout=DEFAULT_TIMEOUT):
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
            raise ValueError(f"timeout must be a number of seconds > 0, got {timeout!r}")
        self.timeout = float(timeout)
        self.proc = None
        self.rss_bytes = float("nan")     # the child's RSS after its last case
        self.started = 0                  # children started so far

    def _start(self):
        self.proc = subprocess.Popen([sys.executable, "-m", "qlqg.studies.sweep.case_runner"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=None, close_fds=True)
        self.started += 1
        reply = self._ask(("hello",), START_TIMEOUT)
        if reply is None or reply[0] != "hello":
            self._kill()
            raise CaseProcessError(f"the case process did not start ({reply!r})")

    def _kill(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            for f in (self.proc.stdin, self.proc.stdout):
                try:
                    f.close()
                except OSError:
                    pass
            from qlqg.cosim.instances import remove_pools_of

            remove_pools_of(self.proc.pid)      # the FMUs its InstancePool had extracted
            self.proc = None

    def _ask(self, msg, timeout):
        """Send ``msg``; its answer, ``"timeout"``, or None if the child died."""
        try:
            pickle.dump(msg, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            return None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            return "timeout"
        try:
            return pickle.load(self.proc.stdout)
        except (EOFError, pickle.UnpicklingError, OSError):
            return None

    def run(self, case, fmu_paths, save_traces=0):
        """Run one case in the child; returns its result row (:func:`qlqg.studies.sweep.case.run_case`).

        A timeout or the death of the child is a failed row naming it; the child is
        replaced for the next case.
        """
        from qlqg.studies.sweep.case import _row_of, _worker_id

        if self.proc is None or self.proc.poll() is not None:
            self._kill()
            self._start()
        t0 = time.perf_counter()
        reply = self._ask(("case", case, fmu_paths, int(save_traces)), self.timeout)
        wall = time.perf_counter() - t0
        if reply == "timeout":
            self._kill()
            return _row_of(case, "failed", wall=wall, worker=_worker_id(),
                           error=f"TimeoutError: the case did not finish within the case timeout "
                                 f"of {self.timeout:g} s (its process was killed; an FMU may hang)")
        if reply is None or reply[0] != "row":
            code = None
            if self.proc is not None:
                try:
                    code = self.proc.wait(5)      # its pipe closed: it is exiting
                except subprocess.TimeoutExpired:
                    pass
            self._kill()
            how = (f"killed by signal {-code}" if code is not None and code < 0
                   else f"exit code {code}" if code is not None else "no answer")
            return _row_of(case, "failed", wall=wall, worker=_worker_id(),
                           error=f"ProcessError: the case process died ({how}); an FMU may have "
                                 f"crashed it")
        _, row, self.rss_bytes = reply
        return row

    def close(self):
        """End the child (it exits on the end of its input); never raises."""
        if self.proc is None:
            return
        try:
            self.proc.stdin.close()
            self.proc.wait(5)
        except Exception:   # noqa: BLE001 - a child that does not go is killed
            pass
        self._kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _die_with_parent():
    """Linux: the child gets SIGKILL when its worker dies (even inside a hanging FMU call)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def main():
    """The child: answer requests until the end of stdin."""
    parent = os.getppid()
    _die_with_parent()
    if os.getppid() != parent:          # the worker died before prctl took effect
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the worker's shutdown ends the child
    proto = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)                        # FMU prints go to stderr, never into the protocol
    inp = sys.stdin.buffer

    from qlqg.cosim import master

    from qlqg.studies.sweep import case as one_case
    import control  # noqa: F401  (imported by the step metrics; not in a case's wall time)

    pool = master.InstancePool()
    try:
        while True:
            try:
                msg = pickle.load(inp)
            except EOFError:
                break
            if msg[0] == "hello":
                reply = ("hello", os.getpid())
            elif msg[0] == "case":
                _, case, paths, traces = msg
                reply = ("row", one_case.run_case(case, paths, pool=pool, save_traces=traces),
                         _rss_bytes())
            else:
                reply = ("error", f"unknown request {msg[0]!r}")
            pickle.dump(reply, proto, protocol=pickle.HIGHEST_PROTOCOL)
            proto.flush()
    finally:
        pool.close()


if __name__ == "__main__":
    main()

"""The FMU instances of a co-simulation: FMI log routing, one component's ``FMU2Slave``, the instance pool.

* :class:`_LogSink` collects each run's FMU log messages through one permanent
  FMI logger callback (:func:`_dispatch`), so a :class:`~qlqg.cosim.result.CosimError`
  can quote what the FMU said;
* :class:`_Component` is one FMU instance: its model description, value
  references, feedthrough dependencies, ``FMU2Slave`` (an FMI 3.0 FMU:
  :class:`qlqg.cosim.fmi3_runtime.FMU3Unit` on its scalar view) and status; it is
  terminated and freed by :meth:`_Component.release` (after ``fmi2Fatal`` only
  ``fmi2FreeInstance`` is called, since FMI 2.0 forbids further calls into a
  fatally failed instance);
* :class:`InstancePool` keeps instances across runs (a sweep worker's cases).
"""
from __future__ import annotations

import itertools
import os
import shutil
import tempfile
import threading
from collections import deque
from pathlib import Path

from .fmi3_runtime import scalar_view
from .fmu_runtime import extract_runtime
from .result import CosimError

__all__ = ["InstancePool"]

# The master shows the FMUs' logged messages in its errors (through the FMI logger), so the
# project's FMUs need not also write them to stderr (qlqg.fmi.fmi_base.FmiSlaveBase._mirror).
os.environ.setdefault("QLQG_FMU_STDERR", "0")
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


# FMPy formats the printf-style arguments of FMU log messages in a small C
# proxy (fmpy.logging.addLoggerProxy) that keeps ONE process-wide pointer to
# the Python logger it forwards to, the one of the last struct registered.
# A per-run Python callback would leave that pointer dangling once the run's
# callback object is garbage-collected, and the next FMU that logs through
# FMPy's default callbacks would crash the process. So there is one permanent
# dispatcher: messages are routed by the componentEnvironment each run puts in
# its callback struct; messages of other FMPy users (environment unknown) are
# printed exactly as FMPy's default logger prints them.
_SINKS: dict = {}
_SINK_IDS = itertools.count(1)
_SINK_LOCK = threading.Lock()


def _dispatch(env, instance, status, category, message):
    try:
        sink = _SINKS.get(env or 0)
        if sink is None:
            from fmpy.fmi1 import printLogMessage
            printLogMessage(env, instance, status, category, message)
            return
        sink.add(instance, status, category, message)
    except Exception:  # never raise into C
        pass


_DISPATCHER = None


def _dispatcher():
    global _DISPATCHER
    if _DISPATCHER is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE
        _DISPATCHER = fmi2CallbackLoggerTYPE(_dispatch)   # module-global: never freed
    return _DISPATCHER


class _LogSink:
    """Collects the FMU log messages of one run, per instance, via the permanent dispatcher."""

    def __init__(self, maxlen: int = 200):
        from ctypes import byref, c_void_p
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions)

        self.messages: dict[str, deque] = {}
        self._maxlen = maxlen
        with _SINK_LOCK:
            self.id = next(_SINK_IDS)
            _SINKS[self.id] = self
        cb = fmi2CallbackFunctions()
        cb.logger = _dispatcher()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.componentEnvironment = c_void_p(self.id)
        try:  # formats printf-style varargs in C, then calls the dispatcher
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(cb))
        except Exception:
            pass
        self.callbacks = cb

    def add(self, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else "?"
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        cat = category.decode("utf-8", "replace") if category else ""
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.setdefault(name, deque(maxlen=self._maxlen)).append(
            (int(status), f"[{label}{'/' + cat if cat else ''}] {text}"))

    def close(self):
        """Stop routing messages here (after the instances are freed)."""
        with _SINK_LOCK:
            _SINKS.pop(self.id, None)

    def of(self, name: str, min_status: int = 0) -> list[str]:
        return [m for s, m in self.messages.get(name, ()) if s >= min_status]


class _Component:
    """One FMU instance: model description, value references, FMU2Slave, status.

    ``fmu_path`` is an ``.fmu`` file (extracted into ``workdir``) or the directory of an
    extracted FMU (run where it is, as FMPy runs one).
    """

    def __init__(self, name: str, fmu_path: Path, workdir: Path):
        self.name = name
        self.path = Path(fmu_path)
        self.slave = None
        self.instantiated = False
        self.fatal = False
        self.failed = False
        from fmpy import read_model_description

        extracted = self.path.is_dir()
        if not extracted and not self.path.is_file():
            raise CosimError(f"component {name!r}: FMU file {str(self.path)!r} does not exist",
                             component=name)
        try:
            self.unzipdir = str(self.path) if extracted else extract_runtime(self.path, workdir / name)
            # from the extracted file: the zip's directory is not read twice
            md = read_model_description(self.unzipdir, validate=False)
            # an FMI 3.0 FMU as FMI 2.0-shaped scalars (array elements z[1], ..., Float64 as Real)
            self.md, self.flat = scalar_view(md)
        except Exception as exc:
            raise CosimError(f"component {name!r}: cannot read FMU {str(self.path)!r} "
                             f"(missing or corrupt): {exc}", component=name) from exc
        self.fmi3 = self.flat is not None
        if self.md.fmiVersion not in ("2.0", "3.0") or self.md.coSimulation is None:
            raise CosimError(f"component {name!r}: {str(self.path)!r} is not an FMI 2.0 or 3.0 "
                             f"co-simulation FMU (fmiVersion {self.md.fmiVersion!r})", component=name)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.outputs = [u.variable for u in self.md.outputs] or \
            [v for v in self.md.modelVariables if v.causality == "output"]
        for v in self.outputs:
            if v.type not in ("Real", "Integer", "Enumeration", "Boolean"):
                raise CosimError(f"component {name!r}: output {v.name!r} is {v.type}; only Real, "
                                 f"Integer, Enumeration and Boolean outputs are supported", component=name)
        # Real outputs are exchanged; the others are recorded (as numbers) only
        self.out_names = [v.name for v in self.outputs if v.type == "Real"]
        self.out_vr = [v.valueReference for v in self.outputs if v.type == "Real"]
        self.int_names = [v.name for v in self.outputs if v.type in ("Integer", "Enumeration")]
        self.int_vr = [v.valueReference for v in self.outputs if v.type in ("Integer", "Enumeration")]
        self.bool_names = [v.name for v in self.outputs if v.type == "Boolean"]
        self.bool_vr = [v.valueReference for v in self.outputs if v.type == "Boolean"]
        self.all_out_names = self.out_names + self.int_names + self.bool_names
        # direct feedthrough: output -> set of input names it depends on
        inputs = {v.name for v in self.md.modelVariables if v.causality == "input"}
        self.feedthrough: dict[str, set[str]] = {}
        for u in self.md.outputs:
            if u.dependencies is None:  # attribute absent: depends on all knowns (FMI 2.0 2.2.8)
                deps = set(inputs)
            else:
                deps = {d.name for d in u.dependencies if d.name in inputs}
            self.feedthrough[u.variable.name] = deps

    def var(self, name: str, causality: str):
        v = self.vars.get(name)
        if v is None:
            ports = sorted(x.name for x in self.md.modelVariables if x.causality == causality)
            raise CosimError(f"component {self.name!r}: FMU {str(self.path)!r} has no variable "
                             f"{name!r}; its {causality}s: {', '.join(map(repr, ports)) or 'none'}",
                             component=self.name)
        if v.causality != causality:
            raise CosimError(f"component {self.name!r}: variable {name!r} has causality "
                             f"{v.causality!r}, expected {causality!r}", component=self.name)
        if v.type != "Real":
            raise CosimError(f"component {self.name!r}: variable {name!r} is {v.type}; only Real is "
                             f"supported", component=self.name)
        return v

    def fmi_name(self, fname: str) -> str:
        """The name of the FMI function behind the master's call ``fname`` (an fmi2 name)."""
        if not self.fmi3:
            return fname
        from .fmi3_runtime import FMI3_NAMES
        return FMI3_NAMES.get(fname, fname.replace("fmi2", "fmi3", 1))

    def instantiate(self, logs: _LogSink):
        from .fmu_runtime import FMU2LeanSlave

        if self.fmi3:
            from .fmi3_runtime import FMU3Unit

            self.slave = FMU3Unit(self.flat, guid=self.md.guid, unzipDirectory=self.unzipdir,
                                  modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
            who = self.name.encode("utf-8")
            self.slave.instantiate(sink=lambda st, cat, text: logs.add(who, st, cat, text), loggingOn=True)
            self.instantiated = True
            return
        self.slave = FMU2LeanSlave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=self.name)
        # loggingOn=True: pythonfmu forwards messages to the logger only with logging enabled
        self.slave.instantiate(callbacks=logs.callbacks, loggingOn=True)
        self.instantiated = True

    def release(self):
        """Terminate (unless fatally failed) and free; never raises."""
        if self.slave is None:
            return
        if self.instantiated:
            if not self.fatal:
                try:
                    self.slave.terminate()
                except Exception:
                    pass
            try:
                self.slave.freeInstance()
            except Exception:
                pass
        else:
            try:
                self.slave.freeLibrary()
            except Exception:
                pass
        self.slave = None
        self.instantiated = False


#: The name of a pool's folder of extracted FMUs starts so, then its process's pid and "-".
POOL_PREFIX = "qlqg-pool-"


def remove_pools_of(pid: int) -> None:
    """Remove the extracted FMUs of process ``pid``'s pools (a killed process cannot remove them)."""
    for d in Path(tempfile.gettempdir()).glob(f"{POOL_PREFIX}{int(pid)}-*"):
        shutil.rmtree(d, ignore_errors=True)


def _remove_stale_pools(tmp: Path) -> None:
    """Remove the extracted FMUs of pools whose process is gone.

    A sweep's case process holds a pool and dies with its Dask worker by SIGKILL (so that it
    goes even from inside a hanging FMU call), which leaves no time to clean up; a worker shut
    down with its cluster takes its case process along so. The next pool removes what they left.
    POSIX only (``os.kill(pid, 0)`` asks whether a process exists; on Windows it would signal it).
    """
    if os.name != "posix":
        return
    for d in tmp.glob(f"{POOL_PREFIX}*-*"):
        pid = d.name[len(POOL_PREFIX):].split("-", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass                    # alive, another user's


class InstancePool:
    """FMU instances kept across runs of :func:`qlqg.cosim.stepping.run_system` (a sweep worker's cases).

    Each FMU file is read and extracted once and instantiated once; a later run of
    the same component resets the instance (``fmi2Reset``, FMI 2.0 section 2.1.6)
    and sets its parameters again, instead of extracting and instantiating anew.
    An instance whose run failed is freed; the next run instantiates a fresh one,
    so a case never inherits an instance left in an error state.

    Use as a context manager, or call :meth:`close` (frees every instance and
    removes the extracted files).
    """

    def __init__(self):
        _remove_stale_pools(Path(tempfile.gettempdir()))
        # the pid in the name: whoever kills this process can remove what it extracted
        self._workdir = Path(tempfile.mkdtemp(prefix=f"{POOL_PREFIX}{os.getpid()}-"))
        self._comps: dict[tuple[str, str], _Component] = {}
        self._busy = False
        self.logs = None

    def component(self, name: str, fmu_path) -> _Component:
        """The pooled component ``name`` for the FMU file ``fmu_path`` (extracted once)."""
        key = (name, str(Path(fmu_path).resolve()))
        comp = self._comps.get(key)
        if comp is None:
            comp = _Component(name, Path(fmu_path), self._workdir / f"{len(self._comps)}")
            self._comps[key] = comp
        return comp

    def _sink(self) -> "_LogSink":
        if self.logs is None:
            self.logs = _LogSink()
        self.logs.messages.clear()              # each run reports its own messages
        return self.logs

    def close(self):
        """Free every instance and remove the extracted FMUs; never raises."""
        for c in self._comps.values():
            c.release()
        self._comps.clear()
        if self.logs is not None:
            self.logs.close()
            self.logs = None
        shutil.rmtree(self._workdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


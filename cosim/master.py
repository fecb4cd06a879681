"""A fixed-step FMI 2.0 co-simulation master on FMPy's ``FMU2Slave``.

The master couples the FMU components of a :class:`cosim.ssp.SystemDescription`
(from FMU paths or from an ``.ssp`` archive) on an exact communication grid
``t_k = t_0 + k*h`` (computed from the integer ``k``, never as a running sum,
so the last point is ``t_stop`` to the last bit).

Coupling schemes
----------------
At every communication point the master exchanges values: it reads every
component's outputs, evaluates the system inputs (functions of time), and sets
every component's inputs from what they are connected to.

*Dependencies.* An output whose ``<ModelStructure><Outputs><Unknown
dependencies="...">`` lists inputs has *direct feedthrough*: its value changes
when those inputs are set, so the master must set those inputs and read that
output again before passing it on. The master orders this at-the-instant
propagation topologically; a cycle of feedthrough dependencies is an algebraic
loop, which a fixed-step explicit master cannot solve, and is reported as an
error before the simulation starts. An output without a ``dependencies``
attribute depends on all inputs (FMI 2.0, section 2.2.8); ``dependencies=""``
declares no feedthrough. The servo's plant and compensator declare no
feedthrough, so with either scheme every step is explicit.

``jacobi`` (default)
    All components step ``[t_k, t_k + h]`` with inputs exchanged at ``t_k``;
    outputs at ``t_{k+1}`` are exchanged only after all have stepped. The
    order of components does not matter.
``gauss-seidel``
    Components step one after another in the system's order (for the servo:
    Plant, then Controller). Before a component steps, its inputs are set from
    the *latest* outputs: those of components already stepped in this round are
    at ``t_{k+1}`` (freshly computed), the others still at ``t_k``. System
    inputs are held at their ``t_k`` value over the step.

Parameters
----------
Before initialization the master sets the system's own parameter values
(``SystemDescription.parameters``: an SSP's parameter bindings), then the
caller's ``parameters``, which override them. :func:`simulate` drives the
servo's command ``Controller.r`` with r(t) (:func:`cosim.ssp.servo_view`),
which replaces its bound value.

Results
-------
A :class:`CosimResult` with a NumPy structured array: ``time``, the system
inputs (``r``), the system outputs (``y``, ``u``), then every output of every
component as ``<Component>.<name>`` (Real outputs are exchanged; Integer and
Boolean outputs are recorded as numbers, a Boolean as 0/1); optionally written as CSV with a JSON
sidecar (``<name>.meta.json``) holding ``complete``, the error and the run
settings. Row ``k`` holds the values exchanged at ``t_k``: ``r(t_k)`` and the
outputs at ``t_k``.

Failures
--------
A missing or corrupt FMU, a failing instantiation or an FMI call returning
``fmi2Discard``/``fmi2Error``/``fmi2Fatal`` raise :class:`CosimError`, which
names the component, the simulation time, the FMI function and status and the
FMU's logged messages (captured through the FMI logger callback). The rows
computed so far are kept in ``error.result`` (``complete=False``) and, if a CSV
was requested, written beside it as ``<stem>.partial.csv`` (an earlier complete
result at the requested path is kept; see :func:`write_csv`). Instances are always terminated and freed
(after ``fmi2Fatal`` only ``fmi2FreeInstance`` is called, since FMI 2.0 forbids
further calls into a fatally failed instance), and extracted files removed.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import tempfile
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from .fmu_runtime import extract_runtime
from .ssp import COMMAND, Connection, SSPError, SystemDescription, read_ssp, servo_system, servo_view

__all__ = [
    "CosimError",
    "CosimResult",
    "StepInput",
    "run_system",
    "simulate",
    "write_csv",
    "partial_path",
    "ALGORITHMS",
]

ALGORITHMS = ("jacobi", "gauss-seidel")
# The master shows the FMUs' logged messages in its errors (through the FMI logger), so the
# project's FMUs need not also write them to stderr (fmi_common.fmi_base.FmiSlaveBase._mirror).
os.environ.setdefault("QLQG_FMU_STDERR", "0")
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class CosimError(RuntimeError):
    """A co-simulation failed; names component, time, FMI status and the FMU's log.

    Attributes
    ----------
    component : str or None
        The failing component (``None`` for a system-level problem).
    time : float or None
        Simulation time of the failing call (``None`` before the first step).
    function : str or None
        The FMI function, e.g. ``"fmi2DoStep"``.
    status : str or None
        ``"Discard"``, ``"Error"`` or ``"Fatal"`` for a failing FMI call.
    messages : list of str
        The FMU's logged messages (most recent last).
    result : CosimResult or None
        The results up to the failure, ``complete=False``.
    """

    def __init__(self, message, component=None, time=None, function=None, status=None,
                 messages=(), result=None):
        super().__init__(message)
        self.component = component
        self.time = time
        self.function = function
        self.status = status
        self.messages = list(messages)
        self.result = result


@dataclass
class CosimResult:
    """Results of one co-simulation run.

    Attributes
    ----------
    data : numpy structured array
        ``time, <inputs>, <outputs>, <Component>.<output>...``, SI units.
    complete : bool
        False if the run stopped early (then ``error`` says why).
    error : str or None
    algorithm : str
    step_size : float
    system : str
        The system's name.
    messages : dict of str to list of str
        Logged FMU messages per component (warnings and worse).
    info : dict
        What was run, added by the caller (sources and their sha256, command,
        parameters, metrics, ...); written into the sidecar beside the settings.
    """

    data: np.ndarray
    complete: bool
    error: str | None
    algorithm: str
    step_size: float
    system: str
    messages: dict[str, list[str]] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def time(self) -> np.ndarray:
        return self.data["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    @property
    def names(self) -> tuple[str, ...]:
        return self.data.dtype.names

    def meta(self) -> dict:
        """The sidecar metadata (what :func:`write_csv` writes as JSON)."""
        return {
            "complete": self.complete,
            "error": self.error,
            "system": self.system,
            "algorithm": self.algorithm,
            "step_size": self.step_size,
            "rows": int(len(self.data)),
            "columns": list(self.names),
            "units": "SI (angles in rad, torque in N.m, time in s)",
            **{k: v for k, v in self.info.items() if k not in ("complete", "error", "rows", "columns")},
        }

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write ``data`` as CSV and the metadata sidecar; see :func:`write_csv`."""
        return write_csv(self, path)


def _default_mode() -> int:
    """File mode a plain ``open(path, "w")`` would give (0666 minus the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _sidecar(path: Path) -> Path:
    return path.with_name(path.stem + ".meta.json")


def partial_path(path: str | os.PathLike) -> Path:
    """Where the rows of a failed run go: ``<stem>.partial<suffix>`` beside ``path``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def _write_atomic(path: Path, write) -> str:
    """``write(fh)`` into a temporary file beside ``path``; returns its name (not yet moved)."""
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp",
                                     delete=False, newline="") as fh:
        try:
            write(fh)
        except BaseException:
            fh.close()
            os.unlink(fh.name)
            raise
    os.chmod(fh.name, _default_mode())
    return fh.name


def write_csv(result: CosimResult, path: str | os.PathLike) -> Path | None:
    """Write a result as CSV (header ``time,r,y,u,...``) plus ``<stem>.meta.json``.

    A complete result replaces ``path`` and its sidecar (both written to
    temporary names and moved into place) and removes a stale
    ``<stem>.partial.*`` pair of an earlier failed run. A failed run
    (``complete=False``) never touches ``path``: an earlier good result stays.
    Its sidecar goes to ``<stem>.partial.meta.json`` (``"complete": false``
    and the error), its rows, if any, to ``<stem>.partial.csv``
    (:func:`partial_path`).

    Returns
    -------
    Path or None
        The CSV written: ``path``, the partial CSV, or ``None`` for a failed run
        without rows (only its sidecar is written).
    """
    # Not design.io.atomic_path: with the design package (scipy, plant_fmu) loaded, the
    # child process of tests/test_master.py::test_fatal_failure_is_reported segfaulted in
    # fmi2FreeInstance of the fatally failed pythonfmu instance in 8 of 40 runs (0 of 40
    # without), so the co-simulation master stays free of it and writes its files itself.
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    target = path if result.complete else partial_path(path)
    names = result.names

    def csv(fh):
        fh.write(",".join(names) + "\n")
        if len(result.data):
            arr = np.column_stack([result.data[n].astype(float) for n in names])
            np.savetxt(fh, arr, delimiter=",", fmt="%.17g")

    def meta(fh):
        data = result.meta()
        if "r" in names and "y" in names:   # a servo response that grew without bound is flagged
            from .stability import diverged
            data["diverged"] = diverged(result.data["r"], result.data["y"])
        json.dump(data, fh, indent=2)
        fh.write("\n")

    rows = result.complete or len(result.data) > 0
    tmp_csv = _write_atomic(target, csv) if rows else None
    try:
        tmp_meta = _write_atomic(_sidecar(target), meta)
    except BaseException:
        if tmp_csv:
            os.unlink(tmp_csv)
        raise
    if tmp_csv:
        os.replace(tmp_csv, target)
    else:       # a stale partial CSV of an earlier failure would not match this sidecar
        target.unlink(missing_ok=True)
    os.replace(tmp_meta, _sidecar(target))
    if result.complete:
        stale = partial_path(path)
        stale.unlink(missing_ok=True)
        _sidecar(stale).unlink(missing_ok=True)
    return target if rows else None


@dataclass(frozen=True)
class StepInput:
    """A step command: ``amplitude`` for ``t >= t_step``, else ``initial``."""

    amplitude: float
    t_step: float = 0.0
    initial: float = 0.0

    def __post_init__(self):
        for k in ("amplitude", "t_step", "initial"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{k} must be a finite number, got {v!r}")

    def __call__(self, t: float) -> float:
        return float(self.amplitude) if t >= self.t_step else float(self.initial)


# --------------------------------------------------------------------------- FMI plumbing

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
            self.md = read_model_description(self.unzipdir, validate=False)
        except Exception as exc:
            raise CosimError(f"component {name!r}: cannot read FMU {str(self.path)!r} "
                             f"(missing or corrupt): {exc}", component=name) from exc
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise CosimError(f"component {name!r}: {str(self.path)!r} is not an FMI 2.0 "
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
                             f"{name!r}; its {causality}s: {', '.join(ports) or 'none'}",
                             component=self.name)
        if v.causality != causality:
            raise CosimError(f"component {self.name!r}: variable {name!r} has causality "
                             f"{v.causality!r}, expected {causality!r}", component=self.name)
        if v.type != "Real":
            raise CosimError(f"component {self.name!r}: variable {name!r} is {v.type}; only Real is "
                             f"supported", component=self.name)
        return v

    def instantiate(self, logs: _LogSink):
        from .fmu_runtime import FMU2LeanSlave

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


class InstancePool:
    """FMU instances kept across runs of :func:`run_system` (a sweep worker's cases).

    Each FMU file is read and extracted once and instantiated once; a later run of
    the same component resets the instance (``fmi2Reset``, FMI 2.0 section 2.1.6)
    and sets its parameters again, instead of extracting and instantiating anew.
    An instance whose run failed is freed; the next run instantiates a fresh one,
    so a case never inherits an instance left in an error state.

    Use as a context manager, or call :meth:`close` (frees every instance and
    removes the extracted files).
    """

    def __init__(self):
        # the pid in the name: whoever kills this process can remove what it extracted
        self._workdir = Path(tempfile.mkdtemp(prefix=f"qlqg-pool-{os.getpid()}-"))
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


# --------------------------------------------------------------------------- the master

def _grid(start_time: float, stop_time: float, step_size: float) -> int:
    for name, v in (("start_time", start_time), ("stop_time", stop_time), ("step_size", step_size)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    if step_size <= 0:
        raise ValueError(f"step_size must be > 0, got {step_size!r}")
    if stop_time <= start_time:
        raise ValueError(f"stop_time must be > start_time, got stop_time={stop_time!r}, "
                         f"start_time={start_time!r}")
    n = round((stop_time - start_time) / step_size)
    if n < 1 or abs(start_time + n * step_size - stop_time) > 1e-9 * max(1.0, abs(stop_time)):
        raise ValueError(f"stop_time - start_time = {stop_time - start_time!r} is not an integer "
                         f"multiple of step_size={step_size!r}")
    if n > 50_000_000:
        raise ValueError(f"{n} steps requested (step_size={step_size!r}); at most 5e7 allowed")
    return int(n)


def _exchange_order(comps: dict[str, _Component], sources: dict[tuple[str, str], tuple[str | None, str]]):
    """Topological order of components for at-the-instant propagation (feedthrough).

    Edge A -> B if an output of A with direct feedthrough feeds B (B must be
    set after A has been set and re-read). A cycle is an algebraic loop.
    """
    ft_comps = {n for n, c in comps.items() if any(c.feedthrough.values())}
    edges = {n: set() for n in comps}
    for (dst_c, _dst_v), (src_c, src_v) in sources.items():
        if src_c is not None and src_c in ft_comps and comps[src_c].feedthrough.get(src_v):
            edges[src_c].add(dst_c)
    order, state = [], {}

    def visit(n, stack):
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            cyc = " -> ".join(stack[stack.index(n):] + [n])
            raise CosimError(f"algebraic loop through outputs with direct feedthrough: {cyc}. "
                             f"Declare the outputs' dependencies in the FMUs' ModelStructure "
                             f"(dependencies=\"\" for no feedthrough).")
        state[n] = 1
        for m in sorted(edges[n]):
            visit(m, stack + [n])
        state[n] = 2
        order.append(n)

    for n in comps:
        visit(n, [])
    order.reverse()
    return order, ft_comps


def run_system(system: SystemDescription, inputs: Mapping[str, Callable[[float], float]] | None = None,
               *, start_time: float = 0.0, stop_time: float = 2.0, step_size: float = 1e-3,
               algorithm: str = "jacobi", parameters: Mapping[str, float] | None = None,
               out: str | os.PathLike | None = None, pool: InstancePool | None = None) -> CosimResult:
    """Co-simulate a system of FMI 2.0 co-simulation FMUs on a fixed grid.

    Parameters
    ----------
    system : SystemDescription
        Components (FMU files), connections, system inputs and outputs.
    inputs : mapping of str to callable, optional
        System input name -> function of time ``f(t) -> float``; missing inputs are 0.
    start_time, stop_time : float
        ``stop_time - start_time`` must be an integer multiple of ``step_size``.
    step_size : float
        The communication step h > 0; communication points ``t_k = t_0 + k*h``.
    algorithm : {"jacobi", "gauss-seidel"}
        The coupling scheme (see the module docstring).
    parameters : mapping of str to float, optional
        Start values ``"<Component>.<variable>" -> value`` set before initialization,
        after the system's own (``system.parameters``, an SSP's parameter bindings),
        so they override those.
    out : path-like, optional
        Write the result as CSV (and the ``.meta.json`` sidecar), also on failure.
    pool : InstancePool, optional
        Take the FMU instances from this pool and leave them there (reset at the
        start of the next run) instead of extracting and instantiating them for
        this run only. The result is bitwise the same.

    Returns
    -------
    CosimResult

    Raises
    ------
    ValueError
        For bad arguments (named with their value).
    CosimError
        For failing FMUs; ``error.result`` holds the rows so far.
    """
    if pool is not None and not isinstance(pool, InstancePool):
        raise TypeError(f"pool must be an InstancePool, got {type(pool).__name__}")
    if not isinstance(system, SystemDescription):
        raise TypeError(f"system must be a SystemDescription, got {type(system).__name__}")
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    n_steps = _grid(start_time, stop_time, step_size)
    inputs = dict(inputs or {})
    for name, f in inputs.items():
        if name not in system.inputs:
            raise ValueError(f"inputs: {name!r} is not a system input (system inputs: {system.inputs!r})")
        if not callable(f):
            raise ValueError(f"inputs[{name!r}] must be a function of time, got {f!r}")
    parameters = {**system.parameters, **dict(parameters or {})}
    try:
        system.check()
    except SSPError as exc:
        raise CosimError(f"system {system.name!r}: {exc}") from exc

    # a directory to extract FMU files into (none for extracted FMUs: an SSP's, see simulate)
    workdir = None if pool is not None or all(Path(p).is_dir() for p in system.components.values()) \
        else Path(tempfile.mkdtemp(prefix="qlqg-cosim-"))
    comps: dict[str, _Component] = {}
    logs = None
    rows = None
    filled = 0
    columns: list[str] = ["time", *system.inputs, *system.outputs]
    t_now = None
    try:
        for cname, path in system.components.items():
            comps[cname] = (pool.component(cname, path) if pool is not None
                            else _Component(cname, Path(path), workdir))
        for c in comps.values():
            columns += [f"{c.name}.{o}" for o in c.all_out_names]

        # who drives what: component input -> (source component | None for system input, name)
        sources: dict[tuple[str, str], tuple[str | None, str]] = {}
        sys_out_src: dict[str, tuple[str, str]] = {}
        for conn in system.connections:
            if conn.start_element is not None:
                comps[conn.start_element].var(conn.start_connector, "output")
            if conn.end_element is None:
                sys_out_src[conn.end_connector] = (conn.start_element, conn.start_connector)
                continue
            comps[conn.end_element].var(conn.end_connector, "input")
            sources[(conn.end_element, conn.end_connector)] = (conn.start_element, conn.start_connector)
        for key in sys_out_src.values():
            if key[0] is None:
                raise CosimError(f"system {system.name!r}: a system input is connected straight to a "
                                 f"system output; not supported")
        order, ft_comps = _exchange_order(comps, sources)
        in_vr = {cn: [] for cn in comps}
        in_src = {cn: [] for cn in comps}
        for (dc, dv), src in sources.items():
            in_vr[dc].append(comps[dc].vars[dv].valueReference)
            in_src[dc].append(src)
        param_set = []
        for key, value in parameters.items():
            cname, _, vname = key.partition(".")
            if cname not in comps or not vname:
                raise ValueError(f"parameters: {key!r} is not '<Component>.<variable>' of this system")
            v = comps[cname].vars.get(vname)
            if v is None or v.causality not in ("parameter", "input") or v.type != "Real":
                raise ValueError(f"parameters: {key!r} is not a Real parameter or input of "
                                 f"{str(comps[cname].path)!r}")
            if (cname, vname) in sources:
                raise ValueError(f"parameters: {key!r} is an input driven by a connection")
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"parameters[{key!r}] must be a finite number, got {value!r}")
            param_set.append((cname, v.valueReference, float(value)))

        dtype = [(c, np.float64) for c in columns]
        rows = np.zeros(n_steps + 1, dtype=dtype)
        outvals: dict[str, dict[str, float]] = {cn: {} for cn in comps}
        sysin: dict[str, float] = {}
        logs = pool._sink() if pool is not None else _LogSink()

        def call(comp: _Component, fname: str, fn, *args):
            try:
                return fn(*args)
            except Exception as exc:
                st = getattr(exc, "status", None)
                label = _STATUS[st] if isinstance(st, int) and 0 <= st < len(_STATUS) else None
                if st == 4:
                    comp.fatal = True
                comp.failed = True
                msgs = logs.of(comp.name) if logs else []
                where = "before the first step" if t_now is None else f"at t = {t_now:.9g} s"
                text = (f"component {comp.name!r}: {fname} failed {where}"
                        + (f" with status fmi2{label}" if label else f": {exc}"))
                if msgs:
                    text += "; FMU log: " + " | ".join(msgs[-5:])
                raise CosimError(text, component=comp.name, time=t_now, function=fname,
                                 status=label, messages=msgs) from exc

        def eval_inputs(t: float):
            for name in system.inputs:
                f = inputs.get(name)
                v = 0.0 if f is None else f(t)
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    raise CosimError(f"system input {name!r} returned {v!r} at t = {t!r}, not a number",
                                     time=t) from None
                if not math.isfinite(v):
                    raise CosimError(f"system input {name!r} returned {v!r} at t = {t!r}", time=t)
                sysin[name] = v

        def value_of(src):
            sc, sv = src
            return sysin[sv] if sc is None else outvals[sc][sv]

        def read_outputs(comp: _Component):
            vals = outvals[comp.name]
            if comp.out_vr:
                vals.update(zip(comp.out_names, call(comp, "fmi2GetReal", comp.slave.getReal, comp.out_vr)))
            if comp.int_vr:
                vals.update(zip(comp.int_names,
                                call(comp, "fmi2GetInteger", comp.slave.getInteger, comp.int_vr)))
            if comp.bool_vr:
                vals.update(zip(comp.bool_names,
                                (bool(b) for b in call(comp, "fmi2GetBoolean", comp.slave.getBoolean,
                                                       comp.bool_vr))))

        def set_inputs(comp: _Component):
            if in_vr[comp.name]:
                vals = [float(value_of(s)) for s in in_src[comp.name]]
                call(comp, "fmi2SetReal", comp.slave.setReal, in_vr[comp.name], vals)

        def exchange(t: float, read_all: bool = True):
            """Values at the instant t: outputs -> inputs, feedthrough in topological order."""
            eval_inputs(t)
            if read_all:
                for c in comps.values():
                    read_outputs(c)
            for cn in order:
                set_inputs(comps[cn])
                if cn in ft_comps:
                    read_outputs(comps[cn])

        def record(k: int, t: float):
            nonlocal filled
            row = rows[k]
            row["time"] = t
            for name in system.inputs:
                row[name] = sysin[name]
            for name, (sc, sv) in sys_out_src.items():
                row[name] = outvals[sc][sv]
            for c in comps.values():
                for o in c.all_out_names:
                    row[f"{c.name}.{o}"] = outvals[c.name][o]
            filled = k + 1

        # ---- instantiate and initialize
        for c in comps.values():
            c.failed = c.fatal = False
            if c.slave is not None:          # pooled and used before: back to Instantiated
                call(c, "fmi2Reset", c.slave.reset)
                continue
            try:
                c.instantiate(logs)
            except Exception as exc:
                msgs = logs.of(c.name)
                raise CosimError(f"component {c.name!r}: fmi2Instantiate failed ({exc})"
                                 + ("; FMU log: " + " | ".join(msgs[-5:]) if msgs else ""),
                                 component=c.name, function="fmi2Instantiate", messages=msgs) from exc
        for c in comps.values():
            call(c, "fmi2SetupExperiment", c.slave.setupExperiment, None, float(start_time), float(stop_time))
        for cname, vr, value in param_set:
            c = comps[cname]
            call(c, "fmi2SetReal", c.slave.setReal, [vr], [value])
        for c in comps.values():
            call(c, "fmi2EnterInitializationMode", c.slave.enterInitializationMode)
        exchange(start_time)  # values exchanged at initialization
        for c in comps.values():
            call(c, "fmi2ExitInitializationMode", c.slave.exitInitializationMode)
        exchange(start_time)  # outputs may be recomputed on leaving initialization
        t_now = float(start_time)
        record(0, t_now)

        # ---- fixed-step loop on the exact grid t_k = t_0 + k*h
        comp_list = list(comps.values())
        if algorithm == "jacobi" and not ft_comps:
            def fail(c, fname, st, t):
                nonlocal t_now
                t_now = t
                call(c, fname, _raise_status, st)

            progress = [filled]
            try:
                _lean_jacobi(comp_list, fail, progress, rows, columns, system, sysin, sys_out_src, in_vr,
                             in_src, start_time, stop_time, step_size, n_steps, eval_inputs, inputs)
            finally:
                filled = progress[0]
            n_steps = 0                     # done; the general loop below is skipped
        for k in range(n_steps):
            t_now = start_time + k * step_size
            if algorithm == "jacobi":
                for c in comp_list:
                    call(c, "fmi2DoStep", c.slave.doStep, t_now, step_size)
            else:  # gauss-seidel: fresh outputs of earlier components feed later ones
                for i, c in enumerate(comp_list):
                    if i > 0:
                        set_inputs(c)
                    call(c, "fmi2DoStep", c.slave.doStep, t_now, step_size)
                    read_outputs(c)
            t_next = start_time + (k + 1) * step_size
            if k + 1 == n_steps:
                t_next = float(stop_time)
            t_now = t_next
            exchange(t_next, read_all=(algorithm == "jacobi"))
            record(k + 1, t_next)

        result = CosimResult(data=rows, complete=True, error=None, algorithm=algorithm,
                             step_size=float(step_size), system=system.name,
                             messages={cn: logs.of(cn, 1) for cn in comps})
        if out is not None:
            write_csv(result, out)
        return result
    except CosimError as exc:
        if rows is None:
            rows = np.zeros(0, dtype=[(c, np.float64) for c in columns])
        partial = CosimResult(data=rows[:filled].copy(), complete=False, error=str(exc),
                              algorithm=algorithm, step_size=float(step_size), system=system.name,
                              messages={cn: logs.of(cn, 1) for cn in comps} if logs else {})
        exc.result = partial
        if out is not None:
            write_csv(partial, out)
        raise
    finally:
        if pool is None:
            for c in comps.values():
                c.release()
            if logs is not None:
                logs.close()
            if workdir is not None:
                shutil.rmtree(workdir, ignore_errors=True)
        else:
            for c in comps.values():
                if c.failed and c.slave is not None:
                    c.release()              # never reuse an instance that failed
                elif c.slave is not None and not c.instantiated:
                    c.release()


class _StatusError(Exception):
    """A non-OK status of a raw FMI call, raised into ``run_system``'s ``call`` for its message."""

    def __init__(self, status):
        super().__init__(f"status {status}")
        self.status = status


def _raise_status(status):
    raise _StatusError(status)


def _lean_jacobi(comp_list, fail, progress, rows, columns, system, sysin, sys_out_src, in_vr, in_src,
                 start_time, stop_time, step_size, n_steps, eval_inputs, inputs=None):
    """The Jacobi stepping loop without feedthrough, lean; ``progress[0]``: rows filled.

    Everything a step needs is prepared once: the FMI functions as raw C function
    pointers taking plain addresses, the instance handles, the value references. The
    result table is the exchange buffer: ``fmi2GetReal`` writes a component's Real
    outputs straight into their columns of the step's row, and each ``fmi2SetReal``
    reads its value straight from the column of its source (a system input or a Real
    output), so a step makes only the FMI calls and no Python-level copies of values.
    A status above fmi2Warning goes to ``fail(component, function, status, t)``, which
    raises the general loop's CosimError.

    Where the C twin of this loop is available (:mod:`cosim.lean_loop`) and the system
    inputs are steps (or absent), the C loop runs the steps instead: the same calls with
    the same doubles, so bitwise the same result.
    """
    import ctypes

    from . import lean_loop

    # Only FMUs that run no Python: a Python slave (pythonfmu) called from C would run all
    # the Python of the loop, where a signal handler must not raise (cosim.cli), so Ctrl-C
    # would wait for the end of the run; its own cost dominates a step anyway.
    native = all(not (Path(c.unzipdir) / "resources" / "pythonfmu").is_dir() for c in comp_list)
    lib = lean_loop.library() if inputs is not None and n_steps > 0 and native else None
    if lib is not None:
        t_next = start_time + np.arange(1, n_steps + 1, dtype=np.float64) * step_size
        t_next[-1] = float(stop_time)
        values = lean_loop.input_values(inputs, system.inputs, t_next)
        if values is not None:
            table = rows.view(np.float64).reshape(len(rows), len(columns))
            done = lean_loop.run(lib, comp_list, table, {n: j for j, n in enumerate(columns)}, system,
                                 sys_out_src, in_vr, in_src, values, start_time, stop_time,
                                 step_size, n_steps)
            if done is not None:
                progress[0], failure = done
                if failure is not None:
                    fail(*failure)
                return

    VP, D, SZ, INT = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t, ctypes.c_int
    do_proto = ctypes.CFUNCTYPE(INT, VP, D, D, INT)
    get_proto = ctypes.CFUNCTYPE(INT, VP, VP, SZ, VP)     # fmi2Get/SetReal, GetBoolean, ...

    def raw(c, name, proto):
        return proto(ctypes.cast(c.slave._functions[name], VP).value)

    table = rows.view(np.float64).reshape(len(rows), len(columns))
    if not table.flags.c_contiguous:
        raise RuntimeError("internal: result table is not contiguous")
    ncol = len(columns)
    base = table.ctypes.data
    row_bytes = 8 * ncol
    flat = table.reshape(-1)
    col = {name: j for j, name in enumerate(columns)}
    keep = []                                      # ctypes objects referenced by address
    real_col = {}                                  # (component, Real output) -> column
    steps, gets, bools, sets = [], [], [], []
    for c in comp_list:
        inst = c.slave.component
        steps.append((c, raw(c, "fmi2DoStep", do_proto), inst))
        first = col[f"{c.name}.{c.all_out_names[0]}"] if c.all_out_names else 0
        for i, name in enumerate(c.out_names):
            real_col[c.name, name] = first + i
        if c.out_vr:
            vr = (ctypes.c_uint * len(c.out_vr))(*c.out_vr)
            keep.append(vr)
            gets.append((c, raw(c, "fmi2GetReal", get_proto), inst, ctypes.addressof(vr),
                         len(c.out_vr), 8 * first))
        for kind, vrs, off in (("fmi2GetInteger", c.int_vr, len(c.out_vr)),
                               ("fmi2GetBoolean", c.bool_vr, len(c.out_vr) + len(c.int_vr))):
            if vrs:
                vr = (ctypes.c_uint * len(vrs))(*vrs)
                buf = (ctypes.c_int * len(vrs))()
                keep += [vr, buf]
                bools.append((c, kind, raw(c, kind, get_proto), inst, ctypes.addressof(vr), len(vrs),
                              ctypes.addressof(buf), buf, first + off, kind == "fmi2GetBoolean"))
    for c in comp_list:
        if not in_vr[c.name]:
            continue
        set_r = raw(c, "fmi2SetReal", get_proto)
        for vr_value, (sc, sv) in zip(in_vr[c.name], in_src[c.name]):
            src = col[sv] if sc is None else real_col.get((sc, sv))
            if src is None:
                raise RuntimeError(f"internal: input of {c.name!r} from a non-Real output {sc}.{sv}")
            vr = (ctypes.c_uint * 1)(vr_value)
            keep.append(vr)
            sets.append((c, set_r, c.slave.component, ctypes.addressof(vr), 8 * src))
    sys_in = [(col[name], name) for name in system.inputs]
    sys_out = [(col[name], real_col[sc, sv]) for name, (sc, sv) in sys_out_src.items()]
    h = float(step_size)
    for k in range(n_steps):
        progress[0] = k + 1
        t = start_time + k * step_size
        for c, do, inst in steps:
            st = do(inst, t, h, 1)
            if st > 1:
                fail(c, "fmi2DoStep", st, t)
        t_next = float(stop_time) if k + 1 == n_steps else start_time + (k + 1) * step_size
        eval_inputs(t_next)
        at = (k + 1) * ncol
        row = base + (k + 1) * row_bytes
        flat[at] = t_next
        for j, name in sys_in:
            flat[at + j] = sysin[name]
        for c, get_r, inst, vr, n, off in gets:
            st = get_r(inst, vr, n, row + off)
            if st > 1:
                fail(c, "fmi2GetReal", st, t_next)
        for c, kind, get, inst, vr, n, buf_addr, buf, j, is_bool in bools:
            st = get(inst, vr, n, buf_addr)
            if st > 1:
                fail(c, kind, st, t_next)
            for i in range(n):
                flat[at + j + i] = (1.0 if buf[i] else 0.0) if is_bool else buf[i]
        for j, src in sys_out:
            flat[at + j] = flat[at + src]
        for c, set_r, inst, vr, off in sets:
            st = set_r(inst, vr, 1, row + off)
            if st > 1:
                fail(c, "fmi2SetReal", st, t_next)
        progress[0] = k + 2
    del keep


def _fmu_callers():
    from . import lean_loop

    return frozenset({_lean_jacobi.__code__, lean_loop.run.__code__})


#: Code of the functions that call FMI functions as raw C pointers (not through FMPy's Python
#: methods): a Python frame above one of them is FMU code (a pythonfmu slave), into which a
#: signal handler must not raise (see cosim.cli).
FMU_CALLERS = _fmu_callers()


def simulate(ssp: str | os.PathLike | None = None, *, controller: str | os.PathLike | None = None,
             plant: str | os.PathLike | None = None, step_deg: float | None = None,
             r: Callable[[float], float] | None = None, tau_d: Callable[[float], float] | None = None,
             start_time: float = 0.0, stop_time: float = 2.0, step_size: float = 1e-3,
             algorithm: str = "jacobi", parameters: Mapping[str, float] | None = None,
             ports: Mapping[str, str] | None = None,
             out: str | os.PathLike | None = None, pool: InstancePool | None = None) -> CosimResult:
    """Co-simulate the servo loop, from ``ServoLoop.ssp`` or from two FMU files.

    Parameters
    ----------
    ssp : path-like, optional
        An SSP archive written by :func:`cosim.ssp.write_ssp` (the loop of
        :func:`cosim.ssp.servo_system`, or any flat SSP with a system input
        ``r``); its parameter bindings are applied. Give either ``ssp`` or both
        ``controller`` and ``plant``.
    controller, plant : path-like, optional
        The compensator FMU and the plant FMU, coupled as :func:`cosim.ssp.servo_system`.
    step_deg : float, optional
        Step command amplitude in degrees (the paper: 0.5, 5, 50), applied at
        ``t = start_time``; converted to rad. Default: the SSP's bound command
        ``Controller.r`` (what other SSP engines run), else 5 deg. Ignored if
        ``r`` is given.
    r : callable, optional
        Command r(t) in rad instead of the step (drives ``Controller.r``).
    tau_d : callable, optional
        Disturbance torque on the load tau_d(t) in N.m (drives the plant's input
        ``tau_d``, or the port ``ports["tau_d"]``); default: the plant's own value.
    start_time, stop_time, step_size, algorithm, parameters, out, pool
        As in :func:`run_system`.
    ports : mapping of str to str, optional
        The plant's port names (``{"u": "MotorTorque", "theta_L": "LoadAngle",
        "tau_d": ...}``) for a plant FMU of another tool; see :data:`cosim.ssp.LOOP_PORTS`.

    Returns
    -------
    CosimResult
        Columns ``time, r, [tau_d,] y, u`` (rad, [N.m,] rad, N.m) then every FMU output.

    Examples
    --------
    >>> res = simulate("build/ServoLoop.ssp", step_deg=5.0)   # doctest: +SKIP
    >>> res["y"][-1] / res["r"][-1]                            # doctest: +SKIP
    """
    if (ssp is None) == (controller is None and plant is None):
        raise ValueError("give either ssp=... or both controller=... and plant=..., "
                         f"got ssp={ssp!r}, controller={controller!r}, plant={plant!r}")
    if ssp is None and (controller is None or plant is None):
        raise ValueError(f"controller and plant must both be given, got controller={controller!r}, "
                         f"plant={plant!r}")
    if step_deg is not None and r is None:
        if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float)) or not math.isfinite(step_deg):
            raise ValueError(f"step_deg must be a finite number of degrees, got {step_deg!r}")
    if r is not None and not callable(r):
        raise ValueError(f"r must be a function of time, got {r!r}")
    if tau_d is not None and not callable(tau_d):
        raise ValueError(f"tau_d must be a function of time, got {tau_d!r}")
    ports = dict(ports or {})
    tmp = None
    try:
        if ssp is not None:
            tmp = tempfile.mkdtemp(prefix="qlqg-ssp-")
            try:
                # a pooled instance outlives tmp: it gets FMU files, which the pool extracts itself
                system = read_ssp(ssp, tmp, unpack=pool is None)
                bound = system.parameters.get(COMMAND)
                system = servo_view(system)
                system = _with_disturbance(system, tau_d, ports)
            except SSPError as exc:
                err = CosimError(str(exc))
                err.result = CosimResult(data=np.zeros(0, dtype=[(c, np.float64) for c in ("time", "r", "y", "u")]),
                                         complete=False, error=str(exc), algorithm=algorithm,
                                         step_size=float(step_size), system=Path(ssp).stem)
                if out is not None:
                    write_csv(err.result, out)
                raise err from exc
        else:
            bound = None
            system = servo_view(servo_system(controller, plant, ports={k: v for k, v in ports.items()
                                                                       if k != "tau_d"}))
            system = _with_disturbance(system, tau_d, ports)
        if r is None:
            amplitude = math.radians(step_deg) if step_deg is not None else \
                (bound if bound is not None else math.radians(5.0))
            r = StepInput(amplitude, t_step=start_time)
        inputs = {"r": r}
        if tau_d is not None:
            inputs["tau_d"] = tau_d
        return run_system(system, inputs, start_time=start_time, stop_time=stop_time,
                          step_size=step_size, algorithm=algorithm, parameters=parameters, out=out,
                          pool=pool)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _with_disturbance(system: SystemDescription, tau_d, ports) -> SystemDescription:
    """``system`` with a system input ``tau_d`` driving the plant's disturbance port (if tau_d is given)."""
    if tau_d is None:
        return system
    port = ports.get("tau_d", "tau_d")
    if "Plant" not in system.components:
        raise SSPError(f"system {system.name!r} has no component 'Plant' to apply tau_d to")
    if "tau_d" in system.inputs:
        return system
    return SystemDescription(
        name=system.name, components=dict(system.components),
        connections=[*system.connections, Connection(None, "tau_d", "Plant", port)],
        inputs=[*system.inputs, "tau_d"], outputs=list(system.outputs), units=dict(system.units),
        description=system.description,
        parameters={k: v for k, v in system.parameters.items() if k != f"Plant.{port}"})

"""The master's stepping loop: :func:`run_system` couples FMI 2.0 FMUs on an exact fixed grid.

The loop couples the FMU components of a :class:`qlqg.cosim.system.SystemDescription`
on an exact communication grid ``t_k = t_0 + k*h`` (computed from the integer
``k``, never as a running sum, so the last point is ``t_stop`` to the last bit).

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
    order of components does not matter. Without feedthrough this runs the
    lean loop (:func:`_lean_jacobi`, or its C twin :mod:`qlqg.cosim.lean_loop`).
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
caller's ``parameters``, which override them.

Failures
--------
A missing or corrupt FMU, a failing instantiation or an FMI call returning
``fmi2Discard``/``fmi2Error``/``fmi2Fatal`` raise :class:`qlqg.cosim.result.CosimError`
(see :mod:`qlqg.cosim.result` for the rows kept and the files written). Instances are
always terminated and freed, and extracted files removed.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from .instances import _STATUS, InstancePool, _Component, _LogSink
from .result import CosimError, CosimResult, write_csv
from .system import SSPError, SystemDescription

__all__ = ["run_system", "ALGORITHMS", "FMU_CALLERS"]

ALGORITHMS = ("jacobi", "gauss-seidel")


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


def _check_sample_time(comp, h):
    """A firmware FMU (``qlqg.artefacts.sampled``) steps by whole samples only: refuse another h before
    the run (ValueError) rather than at its first fmi2DoStep."""
    md = comp.md
    if not (md.generationTool or "").startswith("qlqg-servo qlqg.artefacts.sampled"):
        return
    ts = next((float(v.start) for v in md.modelVariables if v.name == "sample_time" and v.start is not None), None)
    if ts is None or not ts > 0.0:
        return
    k = round(h / ts)
    if k < 1 or abs(h - k * ts) > 1e-6 * ts:       # the FMU's own tolerance (controller_fmu/sampled_fmi.c)
        # a bad option (ValueError, as for the grid), not a failed run: nothing is run or written
        raise ValueError(f"component {comp.name!r} is firmware sampled at TS = {ts:g} s: the step size "
                         f"h = {h:g} s must be a whole multiple of it (e.g. h = {max(1, k) * ts:g} s)")


def _checked_arguments(system, inputs, algorithm, pool, start_time, stop_time, step_size):
    """Refuse bad arguments before anything is extracted; returns (n_steps, inputs)."""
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
    return n_steps, inputs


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
    n_steps, inputs = _checked_arguments(system, inputs, algorithm, pool, start_time, stop_time, step_size)
    parameters = {**system.parameters, **dict(parameters or {})}
    try:
        system.check()
    except SSPError as exc:
        raise CosimError(f"system {system.name!r}: {exc}") from exc

    # a directory to extract FMU files into (none for extracted FMUs: an SSP's, see qlqg.cosim.master.simulate)
    workdir = None if pool is not None or all(Path(p).is_dir() for p in system.components.values()) \
        else Path(tempfile.mkdtemp(prefix="qlqg-cosim-"))
    run = _Run(system, inputs, algorithm, step_size, pool)
    try:
        run.load_components(workdir)
        run.wire()
        param_set = run.parameter_settings(parameters)
        run.allocate(n_steps)
        run.initialize(start_time, stop_time, param_set)
        run.step(start_time, stop_time, n_steps)
        result = run.result(complete=True, error=None)
        if out is not None:
            write_csv(result, out)
        return result
    except CosimError as exc:
        exc.result = run.result(complete=False, error=str(exc))
        if out is not None:
            write_csv(exc.result, out)
        raise
    finally:
        run.release(workdir)


class _Run:
    """The state of one :func:`run_system` call: components and their wiring, the exchanged
    values, the result rows filled so far, and the FMI call wrapper that turns a failing call
    into a :class:`CosimError` naming the component, the function and the time."""

    def __init__(self, system, inputs, algorithm, step_size, pool):
        self.system, self.inputs, self.algorithm = system, inputs, algorithm
        self.step_size, self.pool = step_size, pool
        self.comps: dict[str, _Component] = {}
        self.logs = None
        self.rows = None
        self.filled = 0
        self.columns: list[str] = ["time", *system.inputs, *system.outputs]
        self.t_now = None

    # ---- setting up
    def load_components(self, workdir):
        pool = self.pool
        for cname, path in self.system.components.items():
            self.comps[cname] = (pool.component(cname, path) if pool is not None
                                 else _Component(cname, Path(path), workdir))
        for c in self.comps.values():
            self.columns += [f"{c.name}.{o}" for o in c.all_out_names]
            _check_sample_time(c, self.step_size)

    def wire(self):
        """Who drives what: component input -> (source component | None for a system input, name)."""
        comps, system = self.comps, self.system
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
        self.sources, self.sys_out_src = sources, sys_out_src
        self.order, self.ft_comps = _exchange_order(comps, sources)
        self.in_vr = {cn: [] for cn in comps}
        self.in_src = {cn: [] for cn in comps}
        for (dc, dv), src in sources.items():
            self.in_vr[dc].append(comps[dc].vars[dv].valueReference)
            self.in_src[dc].append(src)

    def parameter_settings(self, parameters):
        """``(component, value reference, value)`` of each start value, checked (ValueError)."""
        comps, param_set = self.comps, []
        for key, value in parameters.items():
            cname, _, vname = key.partition(".")
            if cname not in comps or not vname:
                raise ValueError(f"parameters: {key!r} is not '<Component>.<variable>' of this system")
            v = comps[cname].vars.get(vname)
            if v is None or v.causality not in ("parameter", "input") or v.type != "Real":
                raise ValueError(f"parameters: {key!r} is not a Real parameter or input of "
                                 f"{str(comps[cname].path)!r}")
            if (cname, vname) in self.sources:
                raise ValueError(f"parameters: {key!r} is an input driven by a connection")
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"parameters[{key!r}] must be a finite number, got {value!r}")
            param_set.append((cname, v.valueReference, float(value)))
        return param_set

    def allocate(self, n_steps):
        self.rows = np.zeros(n_steps + 1, dtype=[(c, np.float64) for c in self.columns])
        self.outvals: dict[str, dict[str, float]] = {cn: {} for cn in self.comps}
        self.sysin: dict[str, float] = {}
        self.logs = self.pool._sink() if self.pool is not None else _LogSink()

    # ---- FMI calls and the exchange of values
    def call(self, comp: _Component, fname: str, fn, *args):
        fname = comp.fmi_name(fname)
        try:
            return fn(*args)
        except Exception as exc:
            st = getattr(exc, "status", None)
            label = _STATUS[st] if isinstance(st, int) and 0 <= st < len(_STATUS) else None
            if st == 4:
                comp.fatal = True
            comp.failed = True
            msgs = self.logs.of(comp.name) if self.logs else []
            where = "before the first step" if self.t_now is None else f"at t = {self.t_now:.9g} s"
            text = (f"component {comp.name!r}: {fname} failed {where}"
                    + (f" with status {fname[:4]}{label}" if label else f": {exc}"))
            if msgs:
                text += "; FMU log: " + " | ".join(msgs[-5:])
            raise CosimError(text, component=comp.name, time=self.t_now, function=fname,
                             status=label, messages=msgs) from exc

    def fail(self, c, fname, st, t):
        """A raw call's status above fmi2Warning (the lean loop), raised as :meth:`call` does."""
        self.t_now = t
        self.call(c, fname, _raise_status, st)

    def eval_inputs(self, t: float):
        for name in self.system.inputs:
            f = self.inputs.get(name)
            v = 0.0 if f is None else f(t)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise CosimError(f"system input {name!r} returned {v!r} at t = {t!r}, not a number",
                                 time=t) from None
            if not math.isfinite(v):
                raise CosimError(f"system input {name!r} returned {v!r} at t = {t!r}", time=t)
            self.sysin[name] = v

    def value_of(self, src):
        sc, sv = src
        return self.sysin[sv] if sc is None else self.outvals[sc][sv]

    def read_outputs(self, comp: _Component):
        vals, call = self.outvals[comp.name], self.call
        if comp.out_vr:
            vals.update(zip(comp.out_names, call(comp, "fmi2GetReal", comp.slave.getReal, comp.out_vr)))
        if comp.int_vr:
            vals.update(zip(comp.int_names,
                            call(comp, "fmi2GetInteger", comp.slave.getInteger, comp.int_vr)))
        if comp.bool_vr:
            vals.update(zip(comp.bool_names,
                            (bool(b) for b in call(comp, "fmi2GetBoolean", comp.slave.getBoolean,
                                                   comp.bool_vr))))

    def set_inputs(self, comp: _Component):
        if self.in_vr[comp.name]:
            vals = [float(self.value_of(s)) for s in self.in_src[comp.name]]
            self.call(comp, "fmi2SetReal", comp.slave.setReal, self.in_vr[comp.name], vals)

    def exchange(self, t: float, read_all: bool = True):
        """Values at the instant t: outputs -> inputs, feedthrough in topological order."""
        self.eval_inputs(t)
        if read_all:
            for c in self.comps.values():
                self.read_outputs(c)
        for cn in self.order:
            self.set_inputs(self.comps[cn])
            if cn in self.ft_comps:
                self.read_outputs(self.comps[cn])

    def record(self, k: int, t: float):
        row, outvals = self.rows[k], self.outvals
        row["time"] = t
        for name in self.system.inputs:
            row[name] = self.sysin[name]
        for name, (sc, sv) in self.sys_out_src.items():
            row[name] = outvals[sc][sv]
        for c in self.comps.values():
            for o in c.all_out_names:
                row[f"{c.name}.{o}"] = outvals[c.name][o]
        self.filled = k + 1

    # ---- the run
    def instantiate(self):
        """Fresh instances, or pooled ones reset (back to Instantiated)."""
        for c in self.comps.values():
            c.failed = c.fatal = False
            if c.slave is not None:
                self.call(c, "fmi2Reset", c.slave.reset)
                continue
            try:
                c.instantiate(self.logs)
            except Exception as exc:
                msgs = self.logs.of(c.name)
                fname = c.fmi_name("fmi2Instantiate")
                raise CosimError(f"component {c.name!r}: {fname} failed ({exc})"
                                 + ("; FMU log: " + " | ".join(msgs[-5:]) if msgs else ""),
                                 component=c.name, function=fname, messages=msgs) from exc

    def initialize(self, start_time, stop_time, param_set):
        self.instantiate()
        comps, call = self.comps, self.call
        for c in comps.values():
            call(c, "fmi2SetupExperiment", c.slave.setupExperiment, None, float(start_time), float(stop_time))
        for cname, vr, value in param_set:
            c = comps[cname]
            call(c, "fmi2SetReal", c.slave.setReal, [vr], [value])
        for c in comps.values():
            call(c, "fmi2EnterInitializationMode", c.slave.enterInitializationMode)
        self.exchange(start_time)  # values exchanged at initialization
        for c in comps.values():
            call(c, "fmi2ExitInitializationMode", c.slave.exitInitializationMode)
        self.exchange(start_time)  # outputs may be recomputed on leaving initialization
        self.t_now = float(start_time)
        self.record(0, self.t_now)

    def step(self, start_time, stop_time, n_steps):
        """The fixed-step loop on the exact grid t_k = t_0 + k*h."""
        comp_list = list(self.comps.values())
        # the lean loop calls fmi2 functions by address: FMI 3.0 units step in the general loop
        if self.algorithm == "jacobi" and not self.ft_comps and not any(c.fmi3 for c in comp_list):
            progress = [self.filled]
            try:
                _lean_jacobi(comp_list, self.fail, progress, self.rows, self.columns, self.system,
                             self.sysin, self.sys_out_src, self.in_vr, self.in_src, start_time, stop_time,
                             self.step_size, n_steps, self.eval_inputs, self.inputs)
            finally:
                self.filled = progress[0]
            return
        self.step_general(comp_list, start_time, stop_time, n_steps)

    def step_general(self, comp_list, start_time, stop_time, n_steps):
        call, step_size, jacobi = self.call, self.step_size, self.algorithm == "jacobi"
        for k in range(n_steps):
            self.t_now = start_time + k * step_size
            if jacobi:
                for c in comp_list:
                    call(c, "fmi2DoStep", c.slave.doStep, self.t_now, step_size)
            else:  # gauss-seidel: fresh outputs of earlier components feed later ones
                for i, c in enumerate(comp_list):
                    if i > 0:
                        self.set_inputs(c)
                    call(c, "fmi2DoStep", c.slave.doStep, self.t_now, step_size)
                    self.read_outputs(c)
            t_next = start_time + (k + 1) * step_size
            if k + 1 == n_steps:
                t_next = float(stop_time)
            self.t_now = t_next
            self.exchange(t_next, read_all=jacobi)
            self.record(k + 1, t_next)

    # ---- the outcome
    def result(self, complete, error):
        """The rows so far (all of them when ``complete``) and the FMUs' logs."""
        logs, rows = self.logs, self.rows
        if complete:
            return CosimResult(data=rows, complete=True, error=None, algorithm=self.algorithm,
                               step_size=float(self.step_size), system=self.system.name,
                               messages={cn: logs.of(cn, 1) for cn in self.comps})
        if rows is None:
            rows = np.zeros(0, dtype=[(c, np.float64) for c in self.columns])
        return CosimResult(data=rows[:self.filled].copy(), complete=False, error=error,
                           algorithm=self.algorithm, step_size=float(self.step_size), system=self.system.name,
                           messages={cn: logs.of(cn, 1) for cn in self.comps} if logs else {})

    def release(self, workdir):
        """Terminate and free the instances (a pool keeps the healthy ones) and the extracted files."""
        comps = self.comps
        if self.pool is None:
            for c in comps.values():
                c.release()
            if self.logs is not None:
                self.logs.close()
            if workdir is not None:
                shutil.rmtree(workdir, ignore_errors=True)
        else:
            for c in comps.values():
                if c.failed and c.slave is not None:
                    c.release()              # never reuse an instance that failed
                elif c.slave is not None and not c.instantiated:
                    c.release()


class _StatusError(Exception):
    """A non-OK status of a raw FMI call, raised into ``_Run.call`` for its message."""

    def __init__(self, status):
        super().__init__(f"status {status}")
        self.status = status


def _raise_status(status):
    raise _StatusError(status)


def _lean_jacobi(comp_list, fail, progress, rows, columns, system, sysin, sys_out_src, in_vr, in_src,
                 start_time, stop_time, step_size, n_steps, eval_inputs, inputs=None):
    """The Jacobi stepping loop without feedthrough, lean; ``progress[0]``: rows filled.

    Everything a step needs is prepared once (:func:`_raw_calls`): the FMI functions as raw
    C function pointers taking plain addresses, the instance handles, the value references.
    The result table is the exchange buffer: ``fmi2GetReal`` writes a component's Real
    outputs straight into their columns of the step's row, and each ``fmi2SetReal``
    reads its value straight from the column of its source (a system input or a Real
    output), so a step makes only the FMI calls and no Python-level copies of values.
    A status above fmi2Warning goes to ``fail(component, function, status, t)``, which
    raises the general loop's CosimError.

    Where the C twin of this loop is available (:mod:`qlqg.cosim.lean_loop`) and the system
    inputs are steps (or absent), the C loop runs the steps instead: the same calls with
    the same doubles, so bitwise the same result. This function's own frame is the one that
    calls the FMUs (:data:`FMU_CALLERS`), so the loop stays here.
    """
    if _lean_c_loop(comp_list, fail, progress, rows, columns, system, sys_out_src, in_vr, in_src,
                    start_time, stop_time, step_size, n_steps, inputs):
        return
    table = rows.view(np.float64).reshape(len(rows), len(columns))
    if not table.flags.c_contiguous:
        raise RuntimeError("internal: result table is not contiguous")
    ncol = len(columns)
    base = table.ctypes.data
    row_bytes = 8 * ncol
    flat = table.reshape(-1)
    col = {name: j for j, name in enumerate(columns)}
    keep, real_col, steps, gets, bools, sets = _raw_calls(comp_list, col, in_vr, in_src)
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


def _lean_c_loop(comp_list, fail, progress, rows, columns, system, sys_out_src, in_vr, in_src,
                 start_time, stop_time, step_size, n_steps, inputs):
    """Run the steps in the C twin (:mod:`qlqg.cosim.lean_loop`) where it can; whether it did."""
    from . import lean_loop

    # Only FMUs that run no Python: a Python slave (pythonfmu) called from C would run all
    # the Python of the loop, where a signal handler must not raise (cosim.cli), so Ctrl-C
    # would wait for the end of the run; its own cost dominates a step anyway.
    native = all(not (Path(c.unzipdir) / "resources" / "pythonfmu").is_dir() for c in comp_list)
    lib = lean_loop.library() if inputs is not None and n_steps > 0 and native else None
    if lib is None:
        return False
    t_next = start_time + np.arange(1, n_steps + 1, dtype=np.float64) * step_size
    t_next[-1] = float(stop_time)
    values = lean_loop.input_values(inputs, system.inputs, t_next)
    if values is None:
        return False
    table = rows.view(np.float64).reshape(len(rows), len(columns))
    done = lean_loop.run(lib, comp_list, table, {n: j for j, n in enumerate(columns)}, system,
                         sys_out_src, in_vr, in_src, values, start_time, stop_time,
                         step_size, n_steps)
    if done is None:
        return False
    progress[0], failure = done
    if failure is not None:
        fail(*failure)
    return True


def _raw_calls(comp_list, col, in_vr, in_src):
    """The lean loop's FMI calls as raw ctypes pointers with their arguments' addresses.

    Returns ``(keep, real_col, steps, gets, bools, sets)``: ``keep`` holds the ctypes
    arrays referenced by address (alive while the loop runs), ``real_col`` maps
    (component, Real output) to its column, the others are the per-step calls.
    """
    import ctypes

    VP, D, SZ, INT = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t, ctypes.c_int
    do_proto = ctypes.CFUNCTYPE(INT, VP, D, D, INT)
    get_proto = ctypes.CFUNCTYPE(INT, VP, VP, SZ, VP)     # fmi2Get/SetReal, GetBoolean, ...

    def raw(c, name, proto):
        return proto(ctypes.cast(c.slave._functions[name], VP).value)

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
    return keep, real_col, steps, gets, bools, sets


def _fmu_callers():
    from . import lean_loop

    return frozenset({_lean_jacobi.__code__, lean_loop.run.__code__})


#: Code of the functions that call FMI functions as raw C pointers (not through FMPy's Python
#: methods): a Python frame above one of them is FMU code (a pythonfmu slave), into which a
#: signal handler must not raise (see cosim.cli).
FMU_CALLERS = _fmu_callers()

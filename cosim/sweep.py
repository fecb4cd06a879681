"""Sweeps of co-simulations on Dask: amplitudes x controllers x plant variations.

Each case (see :mod:`cosim.cases`) is one co-simulation of the BUILT FMUs by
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
  (:mod:`cosim.case_runner`), which extracts and instantiates each FMU once and
  resets it between cases (:class:`cosim.master.InstancePool`); a case longer
  than ``case_timeout`` is killed with that process and recorded as failed.
  pythonfmu FMUs run their slave in the Python of the process that loads them;
  :func:`_probe_worker` checks each worker can load them before the sweep starts.
- Results: one CSV row per case, appended and flushed as cases finish, so an
  interrupted sweep loses nothing; a re-run with the same output file skips
  the cases already there (matched by their stable ``case_id``). A failed case
  is a row with ``status = failed`` and its error, and the sweep goes on. An
  output ending in ``.parquet`` is a Parquet dataset (:mod:`cosim.sweep_parquet`)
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

from . import cases as _cases
from .cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS

#: Columns of the result CSV, in order:
#:
#: - inputs: ``case_id`` (stable, see :func:`cosim.cases.case_id`), ``controller``
#:   (``qlqg``/``lqg``), ``amplitude_deg`` [deg], ``sample`` (0 = nominal plant),
#:   the plant parameters ``T_c`` [N.m], ``J_L`` [kg.m2], ``K_G`` [N.m/rad],
#:   ``B_m`` [N.m.s/rad] set on the plant FMU, ``stop_time`` and ``step_size`` [s];
#: - metrics of the normalized response y/r (definitions of
#:   :func:`cosim.experiments.step_metrics`): ``overshoot_pct`` [%],
#:   ``settling_time_s`` (2 % band; ``inf`` = not settled by ``stop_time``),
#:   ``steady_state_error`` (1 - y(stop_time)/r), ``iae_s`` (:func:`iae_normalized`);
#:   empty for a failed case;
#: - ``status`` (``ok`` or ``failed``), ``error`` (the failure, one line),
#:   ``wall_time_s`` of the case, ``worker`` (``host:pid`` that ran it), ``fmus``
#:   (content hash of the FMUs it ran), ``design`` (hash of the design the
#:   controller FMU carries: figures use the rows of one design only).
RESULT_COLUMNS = (
    "case_id", "controller", "amplitude_deg", "sample", *PLANT_PARAMETERS,
    "stop_time", "step_size",
    "overshoot_pct", "settling_time_s", "steady_state_error", "iae_s",
    "status", "error", "wall_time_s", "worker", "fmus", "design",
)

#: Metric columns (float; empty in the CSV for a failed case).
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


# --------------------------------------------------------------------------------------
# FMUs: loaded once on the client, shipped as bytes, written once per worker process
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FmuBundle:
    """The FMU files of a sweep, as bytes, with their content hashes.

    Attributes
    ----------
    files : dict
        File name (``Plant.fmu``, ``Controller.fmu``, ...) -> bytes.
    sha256 : dict
        File name -> SHA-256 hex digest of its bytes.
    """

    files: dict
    sha256: dict = field(default_factory=dict)
    kind: str = "python"

    @property
    def key(self):
        """Content hash of the whole bundle (names and bytes)."""
        h = hashlib.sha256()
        for name in sorted(self.sha256):
            h.update(name.encode() + b"\0" + self.sha256[name].encode() + b"\0")
        return h.hexdigest()

    def design_hash(self, controller):
        """16 hex digits of the SHA-256 of the ``resources/design.json`` in the controller's FMU
        (``""`` if it carries none)."""
        fmu = CONTROLLERS[controller][1]
        try:
            with zipfile.ZipFile(io.BytesIO(self.files[fmu])) as zf:
                return hashlib.sha256(zf.read("resources/design.json")).hexdigest()[:16]
        except (KeyError, zipfile.BadZipFile):
            return ""

    def case_hash(self, controller):
        """16 hex digits identifying the FMUs a case of ``controller`` runs."""
        fmu = CONTROLLERS[controller][1]
        text = f"{PLANT_FMU}:{self.sha256[PLANT_FMU]};{fmu}:{self.sha256[fmu]}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]


#: FMU kinds of a ``qlqg build`` directory -> their sub-directory: the pythonfmu FMUs at its
#: top, their native C twins (:mod:`cosim.native`, no Python at run time) in ``native/``.
FMU_KINDS = {"native": "native", "python": ""}


def load_fmus(build_dir, controllers, fmus="python"):
    """Read the plant FMU and the controllers' FMUs from a ``qlqg build`` directory.

    Parameters
    ----------
    build_dir : path-like
        Directory with ``Plant.fmu``, ``Controller.fmu`` and/or ``ControllerLQG.fmu``
        (and their native twins in ``native/``).
    controllers : sequence of str
        Controller keys (see :data:`cosim.cases.CONTROLLERS`).
    fmus : {"python", "native"}
        Which FMUs: the pythonfmu ones, or the native twins in ``build_dir/native``.

    Returns
    -------
    FmuBundle

    Raises
    ------
    SweepError
        If the directory or an FMU is missing or an FMU is not a zip with a
        ``modelDescription.xml``.
    """
    controllers = _cases.check_controllers(controllers)
    if fmus not in FMU_KINDS:
        raise ValueError(f"fmus must be one of {', '.join(FMU_KINDS)}, got {fmus!r}")
    top = Path(build_dir)
    if not top.is_dir():
        raise SweepError(f"build directory {str(top)!r} does not exist; "
                         f"run `qlqg build` first (or give --build DIR)")
    build_dir = top / FMU_KINDS[fmus]
    names = [PLANT_FMU] + [CONTROLLERS[c][1] for c in controllers]
    files, sha = {}, {}
    for name in names:
        path = build_dir / name
        if not path.is_file():
            raise SweepError(f"{str(path)!r} not found; run `qlqg build --out {top}` first"
                             + (" (it builds the native FMUs in native/)" if fmus == "native" else ""))
        data = path.read_bytes()
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                z.getinfo("modelDescription.xml")
        except (zipfile.BadZipFile, KeyError):
            raise SweepError(f"{str(path)!r} is not an FMU (not a zip with a "
                             f"modelDescription.xml)") from None
        files[name] = data
        sha[name] = hashlib.sha256(data).hexdigest()
    return FmuBundle(files, sha, fmus)


def plant_nominal(bundle):
    """Nominal plant parameters: the start values of the plant FMU's parameters.

    Returns
    -------
    dict
        ``{name: start value}`` for each name in :data:`cosim.cases.PLANT_PARAMETERS`.

    Raises
    ------
    SweepError
        If the plant FMU lacks one of them or has no numeric start value.
    """
    import fmpy

    with tempfile.TemporaryDirectory(prefix="qlqg-md-") as tmp:
        path = os.path.join(tmp, PLANT_FMU)
        with open(path, "wb") as f:
            f.write(bundle.files[PLANT_FMU])
        md = fmpy.read_model_description(path)
    by_name = {v.name: v for v in md.modelVariables}
    nominal = {}
    for name in PLANT_PARAMETERS:
        v = by_name.get(name)
        if v is None or v.causality != "parameter" or v.start is None:
            raise SweepError(f"{PLANT_FMU} has no parameter {name!r} with a start value; "
                             f"a sweep varies {', '.join(PLANT_PARAMETERS)}")
        nominal[name] = float(v.start)
    return nominal


_WORKER_FMUS = {}          # bundle key -> {file name: local path}; one per worker process
_WORKER_LOCK = threading.Lock()


def _worker_fmu_paths(bundle):
    """Write the bundle's FMUs to this process's local directory, once per content hash.

    In a Dask worker the directory is inside the worker's ``local_directory``,
    which Dask removes when the worker closes; elsewhere a temporary directory.
    """
    key = bundle.key
    with _WORKER_LOCK:
        paths = _WORKER_FMUS.get(key)
        if paths is not None and all(os.path.isfile(p) for p in paths.values()):
            return paths
        try:
            from distributed import get_worker

            base = get_worker().local_directory
        except (ImportError, ValueError):
            base = tempfile.gettempdir()
        root = os.path.join(base, "qlqg-fmus", key[:16])
        os.makedirs(root, exist_ok=True)
        paths = {}
        for name, data in bundle.files.items():
            path = os.path.join(root, name)
            if not (os.path.isfile(path) and _file_sha256(path) == bundle.sha256[name]):
                # Written here, not by design.io.atomic_path: a worker runs FMUs, and the
                # design package (scipy, plant_fmu) loaded beside them makes a fatally failed
                # pythonfmu instance crash the process now and then (see cosim.master.write_csv).
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "wb") as f:
                    f.write(data)
                os.replace(tmp, path)   # never a half-written FMU under the final name
            paths[name] = path
        _WORKER_FMUS[key] = paths
        return paths


def _file_sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------------------
# One case (runs in a worker)
# --------------------------------------------------------------------------------------

def simulate_case(case, fmu_paths, pool=None, save_traces=0):
    """Run one case with the project's master and compute its step metrics.

    The plant variation is set through the plant FMU's parameters
    (``Plant.T_c`` etc.) before initialization; the command is a step of
    ``amplitude_deg`` at t = 0.

    Parameters
    ----------
    case : dict
        :meth:`cosim.cases.Case.as_dict`.
    fmu_paths : dict
        FMU file name -> local path.
    pool : cosim.master.InstancePool, optional
        Reuse the FMU instances of this pool (reset between cases).
    save_traces : int
        If > 0, also return every ``save_traces``-th sample of t, y and u.

    Returns
    -------
    dict
        ``overshoot_pct``, ``settling_time_s``, ``steady_state_error``, ``iae_s``
        (and ``trace_t``, ``trace_y``, ``trace_u`` as float arrays with ``save_traces``).

    Raises
    ------
    cosim.master.CosimError
        If the co-simulation fails (the caller records it as a failed case).
    """
    from . import master

    controller_fmu = fmu_paths[CONTROLLERS[case["controller"]][1]]
    res = master.simulate(controller=controller_fmu, plant=fmu_paths[PLANT_FMU],
                          step_deg=float(case["amplitude_deg"]),
                          stop_time=float(case["stop_time"]), step_size=float(case["step_size"]),
                          parameters={f"Plant.{k}": float(v) for k, v in case["plant"].items()},
                          pool=pool)
    t, r, y = res["time"], res["r"], res["y"]
    if not np.all(np.isfinite(y)):
        raise FloatingPointError("the co-simulated output y is not finite")
    metrics = step_metrics(t, r, y)
    metrics["iae_s"] = iae_normalized(t, r, y)
    if save_traces:
        every = slice(None, None, int(save_traces))
        metrics.update(trace_t=t[every].copy(), trace_y=y[every].copy(), trace_u=res["u"][every].copy())
    return metrics


def step_metrics(t, r, y):
    """Overshoot [%], 2% settling time [s], steady-state error of a step response.

    The definitions of :func:`cosim.experiments.step_metrics` (the report's),
    except that a response not settled by the end of the run has settling time
    ``inf`` (longer than the run) instead of NaN, so that NaN in a result
    always means "no value" (a failed case).
    """
    from . import experiments

    m = experiments.step_metrics(t, r, y)
    settling = m["settling_time_s"]
    return {
        "overshoot_pct": float(m["overshoot_pct"]),
        "settling_time_s": math.inf if math.isnan(settling) else float(settling),
        "steady_state_error": float(m["steady_state_error"]),
    }


def iae_normalized(t, r, y):
    """Integral of the absolute error of the normalized response, int |1 - y/r| dt [s].

    Normalized by the step amplitude so that cases of different amplitudes
    compare (a 0.5 deg and a 50 deg step with the same shape have the same IAE).
    Trapezoidal rule on the communication grid.
    """
    t, r, y = (np.asarray(a, dtype=float) for a in (t, r, y))
    amplitude = float(r[-1])
    if amplitude == 0.0:
        raise ValueError("IAE: the command r is 0 at the end; cannot normalize")
    e = np.abs(r - y) / abs(amplitude)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)))


def _row_of(case, status, error="", metrics=None, wall=float("nan"), worker=""):
    row = {
        "case_id": case["case_id"], "controller": case["controller"],
        "amplitude_deg": case["amplitude_deg"], "sample": case["sample"],
        **{p: case["plant"].get(p, float("nan")) for p in PLANT_PARAMETERS},
        "stop_time": case["stop_time"], "step_size": case["step_size"],
        "status": status, "error": error, "wall_time_s": wall, "worker": worker,
        "fmus": case.get("fmus", ""), "design": case.get("design", ""),
        "plant_sha256": case.get("plant_sha256", ""),
        "controller_sha256": case.get("controller_sha256", ""),
    }
    for m in METRIC_COLUMNS:
        row[m] = (metrics or {}).get(m, float("nan"))
    return row


def _error_text(exc):
    text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())[:2000]   # one CSV line, bounded


def run_case(case, fmu_paths, pool=None, save_traces=0):
    """One case as a result row; an exception becomes ``status = failed`` with its error.

    ``pool`` and ``save_traces`` as in :func:`simulate_case`; the traces go into the
    row as ``trace_t``, ``trace_y``, ``trace_u`` (written by a Parquet result only).
    """
    t0 = time.perf_counter()
    try:
        metrics = simulate_case(case, fmu_paths, pool=pool, save_traces=save_traces)
        bad = [k for k in METRIC_COLUMNS if not isinstance(metrics[k], float) or math.isnan(metrics[k])]
        if bad:
            raise FloatingPointError(f"metric(s) {', '.join(bad)} are NaN")
        row = _row_of(case, "ok", metrics=metrics, wall=time.perf_counter() - t0,
                      worker=_worker_id())
        for k in TRACE_COLUMNS:
            if k in metrics:
                row[k] = metrics[k]
        return row
    except Exception as exc:   # noqa: BLE001 - a failed case is data, not a crash
        return _row_of(case, "failed", error=_error_text(exc), wall=time.perf_counter() - t0,
                       worker=_worker_id())


def _worker_id():
    """``host:pid`` of the process running a case (recorded in the ``worker`` column)."""
    return f"{socket.gethostname()}:{os.getpid()}"


_WORKER_RUNNER = {}       # the case process of this worker process (cosim.case_runner)


def _worker_runner(timeout):
    from .case_runner import CaseRunner

    with _WORKER_LOCK:
        runner = _WORKER_RUNNER.get("runner")
        if runner is None:
            runner = _WORKER_RUNNER["runner"] = CaseRunner(timeout)
        runner.timeout = float(timeout)
        return runner


def _run_batch(batch, bundle, options=None):
    """Dask task: run a batch of cases in this worker's case process; returns their rows.

    ``options``: ``case_timeout`` [s] (a case that takes longer is killed and recorded as
    failed) and ``save_traces`` (see :func:`simulate_case`).
    """
    from .case_runner import DEFAULT_TIMEOUT

    options = options or {}
    paths = _worker_fmu_paths(bundle)
    runner = _worker_runner(options.get("case_timeout", DEFAULT_TIMEOUT))
    return [runner.run(case, paths, options.get("save_traces", 0)) for case in batch]


def _probe_worker(bundle):
    """Dask ``client.run`` probe: can this worker load and instantiate the FMUs?

    Instantiating a pythonfmu FMU starts its slave in this process's Python,
    which is what a case does; it fails here, before the sweep, if the
    worker's environment cannot (e.g. no numpy, or no pythonfmu runtime).
    """
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    # Import what a case needs once here, not inside the first case's wall time
    # (python-control, used by the step metrics, takes seconds to import).
    import control  # noqa: F401

    from . import experiments, master  # noqa: F401
    paths = _worker_fmu_paths(bundle)
    for name, path in sorted(paths.items()):
        md = fmpy.read_model_description(path)
        unzip = fmpy.extract(path)
        try:
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                            modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName=f"probe_{name.split('.')[0]}")
            fmu.instantiate()
            fmu.freeInstance()
        finally:
            shutil.rmtree(unzip, ignore_errors=True)
    return {"pid": os.getpid(), "python": sys.version.split()[0], "fmpy": fmpy.__version__}


# --------------------------------------------------------------------------------------
# The result file: appended and flushed per row, resumable
# --------------------------------------------------------------------------------------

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


class ResultFile:
    """The sweep's CSV, opened for appending, locked against a second writer.

    On opening, an existing file must have the sweep's header; a last line
    without its newline (a write cut by a kill) is dropped, so the file stays
    a valid CSV. The rows already there are indexed by ``case_id`` (the last
    row of a case wins, so a retried case's new row replaces the old one).
    """

    def __init__(self, path):
        self.path = Path(path)
        if self.path.is_dir():
            raise SweepError(f"output {str(self.path)!r} is a directory, expected a CSV file path")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a+", newline="", encoding="utf-8")
        try:
            self._lock()
            self.done = self._load()
        except BaseException:
            self._f.close()
            raise
        self._writer = csv.writer(self._f, lineterminator="\n")
        if not self.done and self._f.tell() == 0:
            self._writer.writerow(RESULT_COLUMNS)
            self._f.flush()

    def _lock(self):
        if not try_lock(self._f):
            raise SweepError(f"{str(self.path)!r} is being written by another sweep")

    def _load(self):
        f = self._f
        f.seek(0)
        text = f.read()
        if not text:
            return {}
        if not text.endswith("\n"):
            # A row cut by an interruption: drop it (its case runs again).
            keep = text.rfind("\n") + 1
            f.truncate(keep)
            text = text[:keep]
        f.seek(0, os.SEEK_END)
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        if header is None:
            return {}
        if tuple(header) != RESULT_COLUMNS:
            raise SweepError(f"{str(self.path)!r} exists and is not a result file of this "
                             f"sweep (its header is {header[:4]}...); give another --out")
        done = {}
        for row in reader:
            if len(row) != len(RESULT_COLUMNS):
                raise SweepError(f"{str(self.path)!r}: line {reader.line_num} has {len(row)} "
                                 f"fields, expected {len(RESULT_COLUMNS)}")
            done[row[0]] = row[RESULT_COLUMNS.index("status")]
        return done

    def write(self, row):
        """Append one result row and flush it to the OS."""
        self._writer.writerow([_format(row[c]) for c in RESULT_COLUMNS])
        self._f.flush()
        self.done[row["case_id"]] = row["status"]

    def close(self):
        if not self._f.closed:
            self._f.flush()
            with contextlib.suppress(OSError):
                os.fsync(self._f.fileno())
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _format(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def read_results(path, case_ids=None):
    """Read a sweep's result CSV as a NumPy structured array.

    Parameters
    ----------
    path : path-like
        The CSV (or Parquet dataset) written by :func:`run_sweep`.
    case_ids : sequence of str, optional
        Keep only these cases, in this order (missing ones are left out).

    Returns
    -------
    numpy.ndarray
        Structured array with the fields of :data:`RESULT_COLUMNS`: floats for
        inputs and metrics (NaN where a failed case has no metric), ``sample``
        as int, strings otherwise. One record per case; the last row of a
        case wins.
    """
    from .sweep_parquet import is_parquet, read_results as read_parquet

    if is_parquet(path):
        return read_parquet(path, case_ids)
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != RESULT_COLUMNS:
            raise SweepError(f"{str(path)!r} is not a sweep result file (header {header})")
        rows = {}
        for row in reader:
            if len(row) == len(RESULT_COLUMNS):
                rows[row[0]] = row
    order = list(rows) if case_ids is None else [c for c in case_ids if c in rows]
    records = [rows[c] for c in order]
    dtype = []
    for i, col in enumerate(RESULT_COLUMNS):
        if col in _FLOAT_COLUMNS:
            dtype.append((col, "f8"))
        elif col == "sample":
            dtype.append((col, "i8"))
        else:
            width = max([1] + [len(r[i]) for r in records])
            dtype.append((col, f"U{width}"))
    out = np.zeros(len(records), dtype=dtype)
    for i, col in enumerate(RESULT_COLUMNS):
        values = [r[i] for r in records]
        if col in _FLOAT_COLUMNS:
            out[col] = [float(v) if v != "" else np.nan for v in values]
        elif col == "sample":
            out[col] = [int(v) for v in values]
        else:
            out[col] = values
    return out


# --------------------------------------------------------------------------------------
# Engine: LocalCluster or an existing scheduler; progress bar
# --------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------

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
        ``.parquet``, a Parquet dataset (:mod:`cosim.sweep_parquet`); added to if it
        exists, skipping the cases already in it.
    amplitudes_deg : sequence of float, optional
        Step amplitudes [deg]; default 20 log-spaced from 0.5 to 50.
    controllers : sequence of str
        ``"qlqg"`` (QLQG/LTR) and/or ``"lqg"`` (LQG/LTR).
    samples : int
        Plant samples including the nominal sample 0 (1 = nominal only).
    bounds : mapping, optional
        Relative bounds of ``T_c, J_L, K_G, B_m`` for the Monte Carlo samples;
        default :data:`cosim.cases.DEFAULT_BOUNDS` when ``samples > 1``.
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
        Seconds a case may take (default :data:`cosim.case_runner.DEFAULT_TIMEOUT`); a case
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
    from .sweep_parquet import is_parquet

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
    ``.parquet``, a :class:`cosim.sweep_parquet.ParquetResults` dataset."""
    from .sweep_parquet import ParquetResults, is_parquet

    return ParquetResults(out, save_traces) if is_parquet(out) else ResultFile(out)


def run_cases(bundle, cases, out, *, scheduler=None, workers=None, client=None,
              retry_failed=False, batch_size=None, progress=None, log=None,
              connect_timeout=30.0, case_timeout=None, save_traces=0):
    """Run given cases on Dask into a resumable result file (the engine of :func:`run_sweep`).

    Parameters
    ----------
    bundle : FmuBundle
        The FMUs (:func:`load_fmus`).
    cases : sequence of cosim.cases.Case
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
        raise ValueError("cases must be cosim.cases.Case objects")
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


def _quiet_worker_logs():
    """On a local worker being shut down after an interrupt: only errors from distributed."""
    import logging

    logging.getLogger("distributed").setLevel(logging.ERROR)


#: Without --batch-size, a worker thread gets at least this many tasks of a sweep (so the
#: load stays balanced) and a task at most :data:`MAX_BATCH` cases.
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

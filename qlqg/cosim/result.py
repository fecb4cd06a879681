"""What a co-simulation run gives back: ``CosimResult``, ``CosimError``, and their CSV + JSON files.

Results
-------
A :class:`CosimResult` holds a NumPy structured array: ``time``, the system
inputs (``r``), the system outputs (``y``, ``u``), then every output of every
component as ``<Component>.<name>`` (Real outputs are exchanged; Integer and
Boolean outputs are recorded as numbers, a Boolean as 0/1); optionally written
as CSV with a JSON sidecar (``<name>.meta.json``) holding ``complete``, the
error and the run settings (:func:`write_csv`). Row ``k`` holds the values
exchanged at ``t_k``: ``r(t_k)`` and the outputs at ``t_k``.

Failures
--------
A failing run raises :class:`CosimError`, which names the component, the
simulation time, the FMI function and status and the FMU's logged messages.
The rows computed so far are kept in ``error.result`` (``complete=False``)
and, if a CSV was requested, written beside it as ``<stem>.partial.csv``
(an earlier complete result at the requested path is kept; see
:func:`write_csv`).
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["CosimError", "CosimResult", "write_csv", "partial_path"]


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
            from .metrics import DIVERGED, OK, diverged
            status = ((result.info or {}).get("metrics") or {}).get("status")     # the run's own verdict
            data["diverged"] = status == DIVERGED if status else diverged(result.data["r"], result.data["y"])
            data["status"] = DIVERGED if data["diverged"] else OK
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


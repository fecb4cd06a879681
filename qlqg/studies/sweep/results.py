"""The sweep's result file: appended and flushed per row, resumable, read back as a structured array."""
from __future__ import annotations

import contextlib
import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from qlqg.studies.sweep.columns import _FLOAT_COLUMNS, RESULT_COLUMNS, SweepError, try_lock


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
    from qlqg.studies.sweep.parquet import is_parquet, read_results as read_parquet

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

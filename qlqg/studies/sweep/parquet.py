"""A sweep's results as a Parquet dataset: a directory of parts, written as cases finish.

``qlqg sweep --out results.parquet`` makes ``results.parquet/`` a dataset any Parquet
reader opens as one table (pyarrow, pandas, polars, DuckDB, Spark)::

    results.parquet/part-000000.parquet
    results.parquet/part-000001.parquet
    ...

- Rows are buffered and written as one part when :data:`PART_ROWS` rows are waiting
  or :data:`PART_SECONDS` have passed, and when the sweep ends or is interrupted. A
  part is written under a temporary name and renamed when complete, so a kill
  leaves only whole parts; the rows it had not written yet run again on resume.
- Columns: those of the CSV (:data:`qlqg.studies.sweep.columns.RESULT_COLUMNS`) and the SHA-256 of
  the plant and controller FMUs of the case, with their types (float64, int64,
  string); with ``save_traces`` also ``trace_t``, ``trace_y``, ``trace_u``
  (list<float64>: every N-th sample of t, y, u; null for a failed case).
- Resumable like the CSV: on opening, the ``case_id`` and ``status`` of the rows
  already there are read (the later part wins). A case run again (``--retry-failed``)
  writes its new row into a new part, and on closing the superseded rows are
  removed from the older parts (each part rewritten atomically), so the dataset
  holds each case once.
- One writer at a time: a lock file ``.lock`` in the directory (POSIX ``flock``).
"""
from __future__ import annotations

import contextlib
import math
import os
import re
import time
from pathlib import Path

import numpy as np

#: A part is written when this many rows wait, or when the oldest waited :data:`PART_SECONDS`.
PART_ROWS = 5000
PART_SECONDS = 30.0
_PART = re.compile(r"^part-(\d{6,})\.parquet$")


def is_parquet(path):
    """Whether ``path`` names a Parquet result (it ends in ``.parquet``)."""
    return str(path).endswith(".parquet")


def _schema(traces):
    import pyarrow as pa

    from qlqg.studies.sweep.columns import _FLOAT_COLUMNS, FMU_SHA_COLUMNS, RESULT_COLUMNS, TRACE_COLUMNS

    fields = []
    for col in (*RESULT_COLUMNS, *FMU_SHA_COLUMNS):
        typ = pa.float64() if col in _FLOAT_COLUMNS else pa.int64() if col == "sample" else pa.string()
        fields.append(pa.field(col, typ, nullable=col in _FLOAT_COLUMNS))
    if traces:
        fields += [pa.field(c, pa.list_(pa.float64())) for c in TRACE_COLUMNS]
    return pa.schema(fields)


def _parts(root):
    """The dataset's part files, in write order."""
    found = []
    for p in Path(root).iterdir():
        m = _PART.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


class ParquetResults:
    """The Parquet counterpart of :class:`qlqg.studies.sweep.results.ResultFile` (same interface).

    Parameters
    ----------
    path : path-like
        The dataset directory (ends in ``.parquet``; created if missing).
    save_traces : int
        Traces are stored (``> 0``) or not; a dataset holds the columns it was made with.
    part_rows, part_seconds : optional
        Override :data:`PART_ROWS` and :data:`PART_SECONDS`.
    """

    def __init__(self, path, save_traces=0, part_rows=None, part_seconds=None):
        from qlqg.studies.sweep.columns import SweepError

        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise SweepError(f"output {str(self.path)!r} exists and is not a Parquet dataset "
                             f"directory; give another --out")
        self.path.mkdir(parents=True, exist_ok=True)
        self.part_rows = PART_ROWS if part_rows is None else int(part_rows)
        self.part_seconds = PART_SECONDS if part_seconds is None else float(part_seconds)
        self._lockf = open(self.path / ".lock", "a")
        try:
            self._lock()
            for stale in self.path.glob(".part-*.tmp"):     # a part whose write was cut short
                stale.unlink()
            self.done, self._where, traces = self._load()
        except BaseException:
            self._lockf.close()
            raise
        if traces is not None and bool(traces) != bool(save_traces):
            self._lockf.close()
            raise SweepError(f"{str(self.path)!r} was written {'with' if traces else 'without'} "
                             f"traces; run it again {'with' if traces else 'without'} "
                             f"--save-traces, or give another --out")
        self.schema = _schema(save_traces)
        self._rows = []
        self._first = None
        self._superseded = set()
        parts = _parts(self.path)
        self._next = (int(_PART.match(parts[-1].name).group(1)) + 1) if parts else 0

    def _lock(self):
        from qlqg.studies.sweep.columns import SweepError, try_lock

        if not try_lock(self._lockf):
            raise SweepError(f"{str(self.path)!r} is being written by another sweep")

    def _load(self):
        import pyarrow.parquet as pq

        from qlqg.studies.sweep.columns import RESULT_COLUMNS, SweepError, TRACE_COLUMNS

        done, where, traces = {}, {}, None
        for part in _parts(self.path):
            try:
                names = pq.read_schema(part).names
                table = pq.read_table(part, columns=["case_id", "status"])
            except Exception as exc:   # noqa: BLE001 - pyarrow raises several kinds
                raise SweepError(f"{str(part)!r} is not a readable Parquet file ({exc})") from None
            if not set(RESULT_COLUMNS) <= set(names):
                raise SweepError(f"{str(part)!r} is not a part of a sweep result (columns "
                                 f"{names[:4]}...); give another --out")
            traces = TRACE_COLUMNS[0] in names
            for cid, status in zip(table.column("case_id").to_pylist(),
                                   table.column("status").to_pylist()):
                done[cid] = status
                where[cid] = part
        return done, where, traces

    def write(self, row):
        """Add one result row; a part is written when enough rows (or time) have gathered."""
        cid = row["case_id"]
        if cid in self._where:
            self._superseded.add(cid)        # its old row goes when the dataset is closed
        self._rows.append(row)
        self.done[cid] = row["status"]
        if self._first is None:
            self._first = time.monotonic()
        if (len(self._rows) >= self.part_rows
                or time.monotonic() - self._first >= self.part_seconds):
            self.flush()

    def flush(self):
        """Write the waiting rows as one part (atomically); nothing if none wait."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self._rows:
            return
        cols = {}
        for f in self.schema:
            values = [r.get(f.name) for r in self._rows]
            if pa.types.is_list(f.type):
                values = [None if v is None else np.asarray(v, dtype=float) for v in values]
            elif pa.types.is_floating(f.type):
                values = [None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
                          for v in values]
            elif pa.types.is_string(f.type):
                values = ["" if v is None else str(v) for v in values]
            cols[f.name] = values
        table = pa.table(cols, schema=self.schema)
        name = f"part-{self._next:06d}.parquet"
        _write_atomic(table, self.path / name)
        self._next += 1
        self._rows = []
        self._first = None

    def _drop_superseded(self):
        """Remove rows replaced by a newer row from the older parts (each rewritten atomically)."""
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        gone = pa.array(sorted(self._superseded))
        for part in sorted({self._where[c] for c in self._superseded}):
            table = pq.read_table(part)
            keep = pc.invert(pc.is_in(table.column("case_id"), value_set=gone))
            kept = table.filter(keep)
            if kept.num_rows:
                _write_atomic(kept, part)
            else:
                part.unlink()
        self._superseded.clear()

    def close(self):
        if self._lockf.closed:
            return
        try:
            self.flush()
            if self._superseded:
                self._drop_superseded()
        finally:
            self._lockf.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _write_atomic(table, path):
    import pyarrow.parquet as pq

    tmp = path.parent / f".part-{path.stem}.{os.getpid()}.tmp"
    try:
        pq.write_table(table, tmp, compression="zstd")
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def read_table(path, columns=None):
    """The dataset as one pyarrow Table, one row per case (the row of the latest part wins)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from qlqg.studies.sweep.columns import SweepError

    path = Path(path)
    if not path.is_dir():
        raise SweepError(f"{str(path)!r} is not a Parquet result dataset (no such directory)")
    parts = _parts(path)
    if not parts:
        raise SweepError(f"{str(path)!r} holds no result part")
    tables = [pq.read_table(p, columns=columns) for p in parts]
    table = pa.concat_tables(tables, promote_options="default") if len(tables) > 1 else tables[0]
    ids = table.column("case_id").to_pylist()
    last = {cid: i for i, cid in enumerate(ids)}
    if len(last) != len(ids):
        table = table.take(sorted(last.values()))
    return table


def read_results(path, case_ids=None):
    """The dataset as the structured array of :func:`qlqg.studies.sweep.sweep.read_results` (no traces)."""
    from qlqg.studies.sweep.columns import _FLOAT_COLUMNS, RESULT_COLUMNS

    table = read_table(path, columns=list(RESULT_COLUMNS))
    ids = table.column("case_id").to_pylist()
    index = {cid: i for i, cid in enumerate(ids)}
    order = list(range(len(ids))) if case_ids is None else [index[c] for c in case_ids if c in index]
    dtype, data = [], {}
    for col in RESULT_COLUMNS:
        values = table.column(col).to_pylist()
        values = [values[i] for i in order]
        if col in _FLOAT_COLUMNS:
            dtype.append((col, "f8"))
            values = [np.nan if v is None else v for v in values]
        elif col == "sample":
            dtype.append((col, "i8"))
        else:
            dtype.append((col, f"U{max([1] + [len(v) for v in values])}"))
        data[col] = values
    out = np.zeros(len(order), dtype=dtype)
    for col in RESULT_COLUMNS:
        out[col] = data[col]
    return out


def read_traces(path, case_ids=None):
    """``{case_id: (t, y, u)}`` of the cases with traces (float arrays), in dataset order."""
    from qlqg.studies.sweep.columns import SweepError, TRACE_COLUMNS

    import pyarrow.parquet as pq

    parts = _parts(path) if Path(path).is_dir() else []
    if not parts or TRACE_COLUMNS[0] not in pq.read_schema(parts[0]).names:
        raise SweepError(f"{str(path)!r} holds no traces (run the sweep with --save-traces N)")
    table = read_table(path, columns=["case_id", *TRACE_COLUMNS])
    want = None if case_ids is None else set(case_ids)
    out = {}
    cols = [table.column(c).to_pylist() for c in ("case_id", *TRACE_COLUMNS)]
    for cid, t, y, u in zip(*cols):
        if t is None or (want is not None and cid not in want):
            continue
        out[cid] = (np.asarray(t, float), np.asarray(y, float), np.asarray(u, float))
    return out

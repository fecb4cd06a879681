"""The runs of ``qlqg validate``: their store (``runs.jsonl``), the Dask task that runs them, and its execution.

Split out of :mod:`qlqg.studies.validation`, which plans the runs and reads their records;
:class:`ValidationError` is here because the store and the runs raise it first (the
validation module names it too).
"""
from __future__ import annotations

import json
import os
import sys
import time
import uuid
from pathlib import Path

import numpy as np

from qlqg.studies import montecarlo as mc

__all__ = ["ValidationError", "RunStore"]


class ValidationError(RuntimeError):
    """The validation cannot start (design, FMUs, output) or its runs failed.

    ``summary`` is the :class:`ValidationSummary` when the error comes after
    ``validation.json`` was written (failed runs, a failed Psi table), else None.
    """

    def __init__(self, message, summary=None):
        super().__init__(message)
        self.summary = summary



# -------------------------------------------------------------------------- the run store
class RunStore:
    """``runs.jsonl``: one line per finished run ``{"key", "spec", "result" | "error"}``.

    Lines are flushed and synced as written; a last line cut by a kill is
    dropped on opening, so the file always parses. The last line of a key wins.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.done = {}
        self._existed = self.path.exists()
        self._lock_path = self.path.with_name(self.path.name + ".lock")
        self._lockf = open(self._lock_path, "a")
        from qlqg.studies.sweep.sweep import try_lock

        if not try_lock(self._lockf):
            self._lockf.close()
            raise ValidationError(f"{str(self.path)!r} is being written by another qlqg validate")
        try:
            self._open()
        except BaseException:
            self._lockf.close()
            raise

    def _open(self):
        if self.path.exists():
            text = self.path.read_text(encoding="utf-8")
            lines = text.split("\n")
            if not text.endswith("\n"):
                lines = lines[:-1]          # a line cut by a kill: dropped, the run is redone
            good = []
            for ln in lines:
                if not ln.strip():
                    continue
                try:
                    rec = json.loads(ln)
                    self.done[rec["key"]] = rec
                    good.append(ln)
                except (ValueError, KeyError):
                    raise ValidationError(f"{str(self.path)!r} has a malformed line; remove it or "
                                          f"choose another --out") from None
            if not text.endswith("\n"):
                with open(self.path, "w", encoding="utf-8") as f:
                    f.write("".join(g + "\n" for g in good))
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, rec):
        self._f.write(json.dumps(rec, allow_nan=False) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done[rec["key"]] = rec

    def close(self):
        """Close; leave no lock file behind, and no empty ``runs.jsonl`` this store created
        (a run that failed before its first record, e.g. no scheduler)."""
        self._f.close()
        if not self._existed and self.path.stat().st_size == 0:
            self.path.unlink()
        self._lock_path.unlink(missing_ok=True)     # while still held: a later store makes a new one
        self._lockf.close()


def _key(spec, bundle):
    """Record key: the run's own hash and the hash of the FMUs it runs."""
    return f"{spec.key()}-{bundle.case_hash(spec.controller)}"


def _task(spec_dicts, bundle):
    """Dask task (and the serial path): run specs on this process; returns records."""
    from qlqg.studies.sweep.sweep import _error_text, _worker_fmu_paths, _worker_id

    paths = _worker_fmu_paths(bundle)
    out = []
    for sd in spec_dicts:
        spec = mc.RunSpec.from_dict(sd)
        ctrl = paths["Controller.fmu" if spec.controller == "qlqg" else "ControllerLQG.fmu"]
        t0 = time.perf_counter()
        rec = {"key": _key(spec, bundle), "spec": sd, "worker": _worker_id()}
        try:
            rec["result"] = mc.run_once(spec, ctrl, paths["Plant.fmu"])
        except Exception as exc:   # noqa: BLE001 - a failed run is data
            rec["error"] = _error_text(exc)
        rec["wall_time_s"] = time.perf_counter() - t0
        out.append(rec)
    return out


def _check_fmus_match(d, bundle):
    """The controller FMUs must carry the design's gains (start values of G[i], H[i])."""
    import tempfile

    import fmpy

    for name, G in (("Controller.fmu", d.G), ("ControllerLQG.fmu", d.lqg_ltr.G)):
        if name not in bundle.files:
            continue
        with tempfile.TemporaryDirectory(prefix="qlqg-md-") as tmp:
            path = os.path.join(tmp, name)
            with open(path, "wb") as f:
                f.write(bundle.files[name])
            md = fmpy.read_model_description(path)
        start = {v.name: v.start for v in md.modelVariables}
        for sym, M in (("G", G), ("H", d.H)):
            got = [float(start.get(f"{sym}[{i + 1}]", "nan")) for i in range(M.size)]
            if not np.allclose(got, np.ravel(M), rtol=1e-12, atol=0):
                raise ValidationError(f"{name} was not built from this design (its {sym} = {got}, the "
                                      f"design's {np.ravel(M).tolist()}); run `qlqg build` on the design first")


def _execute(client, bundle, todo, store, progress):
    from qlqg.studies.sweep.sweep import _error_text, _make_progress_bar, _probe_worker, _the_bundle, collect

    try:
        client.run(_probe_worker, bundle)
    except Exception as exc:   # noqa: BLE001
        raise ValidationError(f"a Dask worker cannot run the FMUs ({_error_text(exc)})") from None
    run = uuid.uuid4().hex[:8]
    # the FMUs as a task's result, as in the sweep: scattered data lost with a worker is gone
    # (every later run would fail), a task's result Dask computes again
    bfut = client.submit(_the_bundle, bundle, key=f"qlqg-validate-fmus-{run}", pure=False)
    futures = {client.submit(_task, [s.as_dict()], bfut, key=f"qlqg-validate-{_key(s, bundle)}-{run}", pure=False,
                             retries=0): s for s in todo}
    stream = sys.stderr if progress is None else progress
    bar = _make_progress_bar(list(futures), client, stream, "runs") if stream else None
    collect(client, futures, bfut, bar, store.write,
            lambda s, err: [{"key": _key(s, bundle), "spec": s.as_dict(), "error": err}])

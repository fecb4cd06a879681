"""The Dask worker's side of a sweep: its case process, batches of cases, and the probe before the sweep."""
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

from studies.sweep.case import _row_of, _worker_id, run_case
from studies.sweep.fmus import _WORKER_LOCK, _worker_fmu_paths


_WORKER_RUNNER = {}       # the case process of this worker process (studies.sweep.case_runner)


def _worker_runner(timeout):
    from studies.sweep.case_runner import CaseRunner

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
    from studies.sweep.case_runner import DEFAULT_TIMEOUT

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

    from cosim import master, metrics  # noqa: F401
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

"""The Dask worker's side of a sweep: its case process, batches of cases, and the probe before the sweep."""
from __future__ import annotations

import os
import shutil
import sys
import time

from qlqg.studies.sweep.fmus import _WORKER_LOCK, _worker_fmu_paths


_WORKER_RUNNER = {}       # the case process of this worker process (qlqg.studies.sweep.case_runner)


def _worker_runner(timeout):
    from qlqg.studies.sweep.case_runner import CaseRunner

    with _WORKER_LOCK:
        runner = _WORKER_RUNNER.get("runner")
        if runner is None:
            runner = _WORKER_RUNNER["runner"] = CaseRunner(timeout)
        runner.timeout = float(timeout)
        return runner


def _run_batch(batch, bundle, options=None):
    """Dask task: run a batch of cases in this worker's case process; returns their rows.

    ``options``: ``case_timeout`` [s] (a case that takes longer is killed and recorded as
    failed), ``save_traces`` (see :func:`qlqg.studies.sweep.case.simulate_case`) and
    ``batch_seconds``: once the cases run so far took that long, the task returns their
    rows (the first ``len(rows)`` cases of ``batch``) and leaves the rest of the batch to
    the client, which runs it as a new task. Finished cases then reach the result file
    within about that time, however slow a case is, while fast cases keep whole batches
    (the task overhead stays small). Without it, every case of the batch runs.
    """
    from qlqg.studies.sweep.case_runner import DEFAULT_TIMEOUT

    options = options or {}
    paths = _worker_fmu_paths(bundle)
    runner = _worker_runner(options.get("case_timeout", DEFAULT_TIMEOUT))
    budget = options.get("batch_seconds")
    t0 = time.monotonic()
    rows = []
    for case in batch:
        rows.append(runner.run(case, paths, options.get("save_traces", 0)))
        if budget is not None and time.monotonic() - t0 >= budget:
            break
    return rows


def _probe_worker(bundle):
    """Dask ``client.run`` probe: can this worker load and instantiate the FMUs?

    Instantiating a pythonfmu FMU starts its slave in this process's Python,
    which is what a case does; it fails here, before the sweep, if the
    worker's environment cannot (e.g. no numpy, or no pythonfmu runtime).
    """
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    # The master, once here, not inside the first validation run's wall time. The sweep's cases and
    # their step metrics (python-control, a second to import) run in the case process, which
    # imports them itself (qlqg.studies.sweep.case_runner): not here.
    from qlqg.cosim import master  # noqa: F401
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

"""Shared test fixtures: the builds of the designs, the plant FMU, zig's warm-up, an FMI log sink.

``paper_build`` and ``integral_build`` are ``build_all`` of the paper's design and of its
integral-action design, built once per machine and source state (tests/fmu_cache.py) and
read-only; ``cosim_support.unpacked_fmus`` gives their FMUs unpacked. zig's C libraries are
built in the background from the start of the run (tests/zig_warmup.py).

The log sink is one ctypes logger callback that lives as long as the process
(an FMU keeps a pointer to its callbacks; a per-test callback could be freed
while an instance still logs). It does not use FMPy's C logging proxy, which
keeps a single process-wide pointer to the last registered Python logger.
Messages are collected per instance name; give each instance a unique name.
"""
import os

# One BLAS thread per process, as the qlqg command sets it (qlqg/cli.py): the models' matrices are
# tiny, and on CI's 2 cores two workers' idle BLAS threads spin where the other worker would run.
# Before NumPy loads (an import below, or a test module's); a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from collections import defaultdict  # noqa: E402

import pytest  # noqa: E402
from fmpy import calloc, free  # noqa: E402
from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,  # noqa: E402
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

_MESSAGES = defaultdict(list)


def _on_log(env, instance, status, category, message):
    name = instance.decode("utf-8", "replace") if instance else ""
    text = message.decode("utf-8", "replace") if message else ""
    # the message is a printf format string (pythonfmu passes no arguments)
    _MESSAGES[name].append((int(status), (category or b"").decode(), text.replace("%%", "%")))


_LOGGER = fmi2CallbackLoggerTYPE(_on_log)
CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = _LOGGER
CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


_WARMUP = {}


#: The project's packages, whose bytecode the run writes once (:func:`_compile_project`).
PACKAGES = ("qlqg", "design", "plant_fmu", "controller_fmu")


def _compile_project():
    """Write the bytecode of :data:`PACKAGES` (``__pycache__``, git-ignored) before any worker starts.

    The suite starts some hundreds of Python processes (the ``qlqg`` command, Dask workers, the
    sweep's case processes), each importing the project from this checkout. Where
    ``PYTHONDONTWRITEBYTECODE`` is set (this machine's image sets it) none of them writes its
    bytecode, so each compiled the modules it imports anew: about 50 s of the run's CPU on 2 cores.
    The variable only stops writing; the processes read what is written here.
    """
    import compileall
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    for pkg in PACKAGES:
        compileall.compile_dir(root / pkg, quiet=1)


def pytest_sessionstart(session):
    """In the process that starts the run (not in each xdist worker, whose start comes after):
    the project's bytecode, then zig's warm-up in the background."""
    if not hasattr(session.config, "workerinput"):
        import zig_warmup

        _compile_project()
        _WARMUP["run"] = zig_warmup.start()


def pytest_sessionfinish(session):
    run = _WARMUP.pop("run", None)
    if run is not None:
        line = run.finish()
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(line)


#: The longest test files, longest first (measured: `.ci/run` prints the 25 slowest tests). Under
#: ``--dist loadfile`` each worker takes the next file in collection order, so the longest go
#: first and the short ones fill in at the end: no worker is left running one long file alone
#: (pyproject's ``--no-loadscope-reorder``: xdist would otherwise queue the files by their
#: number of tests, and the corpus files, three tests each, came last).
SLOW_FIRST = ("test_servo_box_runs_drawn.py", "test_servo_box_runs_users.py", "test_run.py", "test_sweep_scale.py",
              "test_tune_corpus_a.py", "test_tune_corpus_b.py", "test_sweep.py", "test_run_studies.py",
              "test_validate.py", "test_tune.py", "test_stability.py", "test_fmi_state_table.py", "test_servo_box.py",
              "test_sampled_fmu.py", "test_host_exit.py")


def pytest_collection_modifyitems(session, config, items):
    """The files of :data:`SLOW_FIRST` first, in its order; the others keep theirs (a stable sort,
    the same on every worker, so xdist sees one collection)."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))


def fmu_messages(instance_name):
    """(status, category, message) tuples logged so far by an FMU instance."""
    return _MESSAGES[instance_name]


@pytest.fixture(scope="session")
def dask_cli_cluster(tmp_path_factory):
    """A scheduler and one worker started as separate processes with the ``dask`` CLI (a user's own
    cluster), shared by the run's tests that do not test starting a local one (each start of a
    LocalCluster costs seconds of CPU: its processes import Dask and the project)."""
    import json
    import subprocess
    import sys
    import time
    from pathlib import Path

    venv_bin = Path(sys.executable).parent
    tmp = tmp_path_factory.mktemp("dask_cli")
    sched_file = tmp / "scheduler.json"
    logs = [open(tmp / "scheduler.log", "w"), open(tmp / "worker.log", "w")]
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(venv_bin / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(sched_file)],
            stdout=logs[0], stderr=subprocess.STDOUT, cwd=tmp))
        deadline = time.monotonic() + 30
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (tmp / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.05)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(venv_bin / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
             "--no-dashboard", "--local-directory", str(tmp / "worker")],
            stdout=logs[1], stderr=subprocess.STDOUT, cwd=tmp))
        yield address
    finally:
        for p in reversed(procs):          # the worker first, then the scheduler
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for f in logs:
            f.close()


@pytest.fixture(scope="session")
def plant_fmu_path(tmp_path_factory):
    """``Plant.fmu`` built by ``qlqg.artefacts.build.build_plant`` into a session temp dir."""
    from qlqg.artefacts.build import build_plant

    return build_plant(tmp_path_factory.mktemp("plant_fmu"))


@pytest.fixture(scope="session")
def paper_build():
    """``build_all`` of the paper's design (with ``sampled/``): read-only, see tests/fmu_cache.py."""
    import cosim_support

    return cosim_support.built()


@pytest.fixture(scope="session")
def integral_build():
    """``build_all`` of the paper's servo designed with integral action: read-only."""
    import cosim_support

    return cosim_support.built_integral()

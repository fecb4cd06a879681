"""The sweep's result columns, its error and the lock of a result file."""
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

from studies.sweep.cases import PLANT_PARAMETERS


#: Columns of the result CSV, in order:
#:
#: - inputs: ``case_id`` (stable, see :func:`studies.sweep.cases.case_id`), ``controller``
#:   (``qlqg``/``lqg``), ``amplitude_deg`` [deg], ``sample`` (0 = nominal plant),
#:   the plant parameters ``T_c`` [N.m], ``J_L`` [kg.m2], ``K_G`` [N.m/rad],
#:   ``B_m`` [N.m.s/rad] set on the plant FMU, ``stop_time`` and ``step_size`` [s];
#: - metrics of the normalized response y/r (definitions of
#:   :func:`cosim.metrics.step_metrics`): ``overshoot_pct`` [%],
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

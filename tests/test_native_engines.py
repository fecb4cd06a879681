"""``native/ServoLoop*.ssp`` in third-party engines, with no Python for the FMUs.

* ecos: its own command-line program (the C++ ``ecos`` binary that ecospy ships),
  started with an environment that holds nothing but ``LD_LIBRARY_PATH`` for
  ``libtbb.so.12`` (PyPI ``tbb``): no Python in the process at all.
* libcosim: libcosimpy in an isolated interpreter (``python -I -S``) whose
  ``sys.path`` holds only libcosimpy and the engine script: numpy, pythonfmu and
  this project cannot be imported there, so only an FMU that needs no Python runs.

Both run the SSP unmodified (its bindings: the design's plant and the 5 deg
command) and are compared with the project's master on the same file.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qlqg.cosim.master import simulate
from cosim_support import built, built_integral
from third_party_engines import tbb_lib_dir

H = 1e-3
N = 500
#: (build, SSP): the paper's design's three loops, and the integral design's QLQG/LTR loop (7 states).
SSPS = (("paper", "ServoLoop.ssp"), ("paper", "ServoLoopLQG.ssp"), ("paper", "ServoLoopPID.ssp"),
        ("integral", "ServoLoop.ssp"))


@pytest.fixture(scope="module")
def native_dirs(tmp_path_factory):
    return {"paper": built(tmp_path_factory) / "native", "integral": built_integral(tmp_path_factory) / "native"}


def _master(ssp):
    res = simulate(ssp, step_size=H, stop_time=N * H)       # the SSP's bound command
    assert res["r"][0] == pytest.approx(math.radians(5.0), rel=1e-15)
    return res


def _ecos_binary(tmp_path):
    """ecospy's ``ecos`` program, copied and made executable (the wheel installs it without the x bit)."""
    from importlib.util import find_spec

    # found, not imported: importing ecospy loads libecosc.so, which needs tbb on LD_LIBRARY_PATH
    src = Path(find_spec("ecospy").submodule_search_locations[0]) / "binaries" / "ecos"
    exe = tmp_path / "ecos"
    shutil.copyfile(src, exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.parametrize("build, which", SSPS)
def test_ecos_program_runs_the_native_loop_without_python(native_dirs, tmp_path, build, which):
    ssp = native_dirs[build] / which
    exe = _ecos_binary(tmp_path)
    # nothing else: no PYTHONHOME, PYTHONPATH, PATH; TMPDIR, where ecos leaves each SSP it unpacks,
    # is the test's own folder
    env = {"LD_LIBRARY_PATH": str(tbb_lib_dir()), "TMPDIR": str(tmp_path)}
    p = subprocess.run([str(exe), "simulate", "--path", str(ssp), "--stopTime", repr(N * H),
                        "--stepSize", repr(H), "--parameterSet", "default", "--noParallel"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    csv = tmp_path / (ssp.stem + ".csv")
    assert csv.is_file(), p.stdout[-2000:]
    header = [h.strip() for h in csv.read_text().splitlines()[0].split(",")]
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    t, y, u = col["time"], col["Plant::theta_L[REAL]"], col["Controller::u[REAL]"]
    ours = _master(ssp)
    k = np.round(t / H).astype(int)
    assert np.array_equal(k, np.arange(N))                 # rows at t_k = k h before each step, k < N
    # ecos writes 6 decimals: agreement to half a unit of the last printed digit
    assert np.max(np.abs(y - ours["y"][k])) <= 5e-7 + 1e-12
    assert np.max(np.abs(u - ours["u"][k])) <= 5e-7 + 1e-12
    assert np.max(np.abs(ours["y"])) > 0.05                 # the loop moved (5 deg = 0.087 rad)


_LIBCOSIM_RUN = """
import json, sys
sys.path[:0] = sys.argv[1:3]
try:
    import numpy
except ImportError:
    pass
else:
    raise SystemExit("numpy is importable: the test would prove nothing")
import third_party_engines as e
ssp, h, n, out = sys.argv[3], float(sys.argv[4]), int(sys.argv[5]), sys.argv[6]
def save(rows):
    with open(out, "w") as fh:
        json.dump(rows, fh)
e.run_libcosim(ssp, h, n, e.SIGNALS, save)
"""


@pytest.mark.parametrize("build, which", SSPS)
def test_libcosim_runs_the_native_loop_with_no_python_package_for_the_fmus(native_dirs, tmp_path, build, which):
    import libcosimpy

    ssp = native_dirs[build] / which
    only = tmp_path / "path"
    only.mkdir()
    (only / "libcosimpy").symlink_to(Path(libcosimpy.__file__).parent, target_is_directory=True)
    out = tmp_path / "rows.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    p = subprocess.run([sys.executable, "-I", "-S", "-c", _LIBCOSIM_RUN, str(only),
                        str(Path(__file__).parent), str(ssp), repr(H), str(N), str(out)],
                       env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    rows = np.array(json.loads(out.read_text()))
    ours = _master(ssp)
    k = np.round(rows[:, 0] / H).astype(int)               # row k holds t = (k + 1) h
    assert np.array_equal(k, np.arange(1, N + 1))
    A = math.radians(5.0)
    assert np.max(np.abs(rows[:, 1] - ours["y"][k])) / A <= 1e-12
    assert np.max(np.abs(rows[:, 2] - ours["u"][k])) <= 1e-9 * max(1.0, np.max(np.abs(ours["u"])))

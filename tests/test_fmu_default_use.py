"""An invalid FMU parameter under FMPy's default use (no debug logging) reaches the user.

pythonfmu 0.7 drops log messages of an instance made with loggingOn = false, and FMPy reads
the fmi2Discard that follows as a normal early end (exit 0). The FMUs therefore also write
each error once to the host's stderr; the project's master, which shows the FMU log itself,
turns that off.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_SIMULATE = """
import sys, fmpy
r = fmpy.simulate_fmu(sys.argv[1], start_values={"J_L": -1.0})
print("rows", len(r))
"""

def test_simulate_fmu_without_logging_shows_the_rejected_parameter(plant_fmu_path):
    env = {k: v for k, v in os.environ.items() if k != "QLQG_FMU_STDERR"}
    p = subprocess.run([sys.executable, "-c", _SIMULATE, str(plant_fmu_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0 and "rows 2" in p.stdout       # what FMPy itself makes of it (documented)
    lines = [ln for ln in p.stderr.splitlines() if "J_L = -1.0 rejected: must be > 0" in ln]
    assert lines and lines[0].startswith("Plant: error: parameter J_L = -1.0 rejected")
    assert len(lines) == len(set(lines))                     # each message once
    # a host that shows the FMU log itself turns the mirror off
    env["QLQG_FMU_STDERR"] = "0"
    p = subprocess.run([sys.executable, "-c", _SIMULATE, str(plant_fmu_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, env=env)
    assert "rejected" not in p.stderr


_MASTER = """
import sys
from qlqg.cosim.master import CosimError, simulate
try:
    simulate(sys.argv[1], parameters={"Plant.J_m": -1.0}, stop_time=0.1)
except CosimError as exc:
    print("CosimError:", exc)
"""


def test_the_master_shows_the_fmu_message_in_its_error_not_twice(tmp_path_factory):
    from cosim_support import built

    b = built(tmp_path_factory)
    env = {k: v for k, v in os.environ.items() if k != "QLQG_FMU_STDERR"}
    p = subprocess.run([sys.executable, "-c", _MASTER, str(b / "ServoLoop.ssp")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, env=env)
    assert "CosimError:" in p.stdout and "J_m = -1.0 rejected" in p.stdout
    assert "Plant: error:" not in p.stderr, p.stderr

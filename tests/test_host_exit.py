"""A non-Python host survives the pythonfmu Controller.fmu: the FMU Compliance Checker's process ends normally.

pythonfmu 0.7's Linux binary frees its interpreter state at the host's ``exit()``
and then writes into the freed block (see ``qlqg.fmi.fmi_base.guard_pythonfmu_exit``);
without the guard the checker aborted with ``free(): corrupted unsorted chunks``
in 14 of 20 runs. The checker (``fmuCheck.linux64``, not pip-installable) runs the
FMU as the README tells a non-Python host to: the interpreter's ``libpython``
preloaded, ``PYTHONHOME`` and ``PYTHONPATH`` pointing at an installation with NumPy.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

FMUCHECK = shutil.which("fmuCheck.linux64")
#: Without the guard 14 of 20 runs aborted: 20 runs that all end normally leave a chance of
#: 0.3^20 ~ 3e-11 that the corruption is back unseen.
RUNS = 20


def _libpython():
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    path = Path(sysconfig.get_config_var("LIBDIR") or "") / name
    return path if name.endswith((".so", ".so.1.0")) and path.is_file() else None


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    """``Controller.fmu`` of the paper's design, built as ``qlqg build`` builds it."""
    import design
    from qlqg.artefacts.build import build_controllers

    out = tmp_path_factory.mktemp("host-exit")
    design.write_design(design.design(), out / "design.json")
    return build_controllers(out / "design.json", out)["Controller"]


def _host_env():
    env = dict(os.environ)
    env.update(LD_PRELOAD=str(_libpython()), PYTHONHOME=sys.base_prefix,
               PYTHONPATH=sysconfig.get_paths()["purelib"])
    env.pop("OPENBLAS_NUM_THREADS", None)       # as a user's shell has it
    return env


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guarded binary is pythonfmu's Linux one")
@pytest.mark.skipif(FMUCHECK is None, reason="fmuCheck.linux64 (FMU Compliance Checker) is not installed; "
                    "it is not pip-installable: build it with ../shared/tools/build_fmucheck.sh")
@pytest.mark.skipif(_libpython() is None, reason="this Python has no shared libpython to preload")
def test_the_compliance_checker_ends_normally_20_times(controller_fmu, tmp_path):
    env = _host_env()

    def check(i):
        work = tmp_path / f"run{i}"
        work.mkdir()
        res = subprocess.run([FMUCHECK, "-k", "cs", "-o", "out.csv", "-e", "log.txt", str(controller_fmu)],
                             cwd=work, env=env, capture_output=True, text=True, timeout=300)
        log = (work / "log.txt").read_text(errors="replace") if (work / "log.txt").exists() else ""
        return i, res.returncode, res.stderr[-400:], log

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(check, range(RUNS)))
    abnormal = [(i, rc, err) for i, rc, err, _ in results if rc != 0]
    assert not abnormal, f"{len(abnormal)} of {RUNS} checker runs ended abnormally: {abnormal[:3]}"
    for i, _rc, _err, log in results:        # and each one checked the FMU to the end, cleanly
        assert "0 Warning(s)" in log and "0 Error(s)" in log, (i, log[-600:])
    rows = (tmp_path / "run0" / "out.csv").read_text().splitlines()
    assert len(rows) == 502, len(rows)       # header, t = 0 and 500 steps to the default stop time 2 s


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guard is for pythonfmu's Linux binary")
def test_an_instance_guards_the_exit_of_its_loaded_binary(controller_fmu, tmp_path):
    from fmpy import extract, instantiate_fmu, read_model_description

    from qlqg.fmi import fmi_base

    unzipdir = extract(str(controller_fmu), unzipdir=str(tmp_path / "fmu"))
    binary = os.path.realpath(Path(unzipdir) / "binaries" / "linux64" / "Controller.so")
    assert binary not in fmi_base._EXIT_GUARDED
    md = read_model_description(str(controller_fmu))
    fmu = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
    try:
        assert binary in fmi_base._EXIT_GUARDED
        # a second instance of the same binary registers nothing more
        assert fmi_base.guard_pythonfmu_exit(Path(unzipdir) / "resources") is True
    finally:
        fmu.freeInstance()


def test_the_guard_does_nothing_outside_a_loaded_fmu(tmp_path):
    from qlqg.fmi.fmi_base import _EXIT_GUARDED, guard_pythonfmu_exit

    before = set(_EXIT_GUARDED)
    assert guard_pythonfmu_exit(None) is False                   # the builder's instance
    (tmp_path / "binaries" / "linux64").mkdir(parents=True)
    (tmp_path / "binaries" / "linux64" / "X.so").write_bytes(b"not loaded")
    assert guard_pythonfmu_exit(tmp_path / "resources") is False  # a binary this process has not loaded
    assert _EXIT_GUARDED == before

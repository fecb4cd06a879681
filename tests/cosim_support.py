"""Shared, built-once artefacts for the co-simulation tests (not a test module).

``built()`` is ``qlqg.artefacts.pipeline.build_all`` of the paper's design, ``built_integral()``
that of its integral-action design: the directory holding ``design.json``, ``Plant.fmu``,
``Controller.fmu``, ``ControllerLQG.fmu``, ``ServoLoop.ssp``, ``ServoLoopLQG.ssp``, the PID
baseline, ``native/``, ``fmi3/`` (and, for the paper's, ``sampled/`` at :data:`SAMPLE_TIME`),
with every FMU also unpacked (:func:`fmu_cache.unpacked`). Built once per
machine and source state by :func:`fmu_cache.cached_build` and read-only: copy a file out
before changing it. The conftest fixtures ``paper_build`` and ``integral_build`` wrap them.
"""
from __future__ import annotations

from pathlib import Path

import fmu_cache

_CACHE: dict[str, Path] = {}
#: The sample time of the shared build's firmware FMUs (``sampled/``), s.
SAMPLE_TIME = 1e-3


def _paper_design():
    import design

    return design.design()


def _integral_design():
    import design

    return design.design(integral=True)


def built(tmp_path_factory=None) -> Path:
    """The paper's design, built (``tmp_path_factory``: kept for the callers; unused)."""
    if "dir" not in _CACHE:
        _CACHE["dir"] = fmu_cache.cached_build("paper", _paper_design, sample_time=SAMPLE_TIME)
    return _CACHE["dir"]


def _integral_other_design():
    import design

    return design.design(design.servo_plant(T_c=0.25, J_L=0.08), integral=True)


def built_integral_other() -> Path:
    """The second servo of issue 19 (T_c = 0.25, J_L = 0.08) designed with integral action, built."""
    if "integral-other" not in _CACHE:
        _CACHE["integral-other"] = fmu_cache.cached_build("integral-other", _integral_other_design)
    return _CACHE["integral-other"]


def unpacked_fmus(build_dir, fmus: dict) -> dict:
    """``{key: (model description, unpacked directory)}`` of ``fmus`` (``{key: path relative to
    build_dir}``) of a cached build: shared extractions, read-only (copy a tree before changing it)."""
    from fmpy import read_model_description

    build_dir = Path(build_dir)
    return {key: (read_model_description(str(build_dir / rel)), str(fmu_cache.unpacked(build_dir, rel)))
            for key, rel in fmus.items()}


def built_integral(tmp_path_factory=None) -> Path:
    """The paper's servo designed with integral action (``design(integral=True)``), built."""
    if "integral" not in _CACHE:
        _CACHE["integral"] = fmu_cache.cached_build("integral", _integral_design)
    return _CACHE["integral"]


def design_dict(build_dir: Path) -> dict:
    import json

    return json.loads((Path(build_dir) / "design.json").read_text())


def assert_validators_clean(fmu) -> None:
    """FMPy's validator and fmu-manipulation-toolbox's ``fmutool -check`` find nothing in ``fmu``."""
    import subprocess
    import sys

    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []
    res = subprocess.run([str(Path(sys.executable).parent / "fmutool"), "-input", str(fmu), "-check"],
                         capture_output=True, text=True, timeout=120)
    report = res.stdout + res.stderr
    assert res.returncode == 0, report
    assert "compliant with FMI-2.0" in report and "No semantic error" in report, report
    assert "ERROR" not in report and "WARNING" not in report, report


def replace_in_member(src, dst, member: str, old: bytes, new: bytes) -> None:
    """Write the zip ``src`` (an FMU) to ``dst`` (may be ``src``) with ``old`` replaced by ``new``
    in its member ``member``; ``old`` must be there."""
    import os
    import zipfile

    tmp = Path(dst).with_suffix(".tmp")
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == member:
                assert old in data, (member, old)
                data = data.replace(old, new)
            zout.writestr(item, data)
    os.replace(tmp, dst)


def declare_no_feedthrough(fmu) -> None:
    """pythonfmu declares no output dependencies; add ``dependencies=""`` to the output of
    index 2 of the test FMU ``fmu`` (rewritten in place), so that it has no feedthrough."""
    replace_in_member(fmu, fmu, "modelDescription.xml", b'<Unknown index="2"/>',
                      b'<Unknown index="2" dependencies=""/>')


def on_scheduler(args, address):
    """A command's ``args`` with ``--workers N`` (a local cluster of its own) replaced by
    ``--scheduler address`` (a running cluster: tests/conftest.py's ``dask_cli_cluster``)."""
    i = args.index("--workers")
    return [*args[:i], *args[i + 2:], "--scheduler", address]

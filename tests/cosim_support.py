"""Shared, built-once artefacts for the co-simulation tests (not a test module).

``built(tmp_path_factory)`` runs the paper's design and ``qlqg.artefacts.pipeline.build_all``
once per pytest process and returns the directory holding ``design.json``,
``Plant.fmu``, ``Controller.fmu``, ``ControllerLQG.fmu``, ``ServoLoop.ssp`` and
``ServoLoopLQG.ssp`` (and ``sampled/`` at :data:`SAMPLE_TIME`). Test modules wrap it in a fixture; the module-level cache
makes every module of one session reuse the same real build.
"""
from __future__ import annotations

from pathlib import Path

_CACHE: dict[str, Path] = {}
#: The sample time of the shared build's firmware FMUs (``sampled/``), s.
SAMPLE_TIME = 1e-3


def built(tmp_path_factory) -> Path:
    if "dir" not in _CACHE:
        import design

        from qlqg.artefacts.pipeline import build_all

        out = tmp_path_factory.mktemp("qlqg-build")
        d = design.design()
        design.write_design(d, out / "design.json")
        build_all(out / "design.json", out, sample_time=SAMPLE_TIME)
        _CACHE["dir"] = out
    return _CACHE["dir"]


def built_integral(tmp_path_factory) -> Path:
    """The paper's servo designed with integral action (``design(integral=True)``) and built, once."""
    if "integral" not in _CACHE:
        import design

        from qlqg.artefacts.pipeline import build_all

        out = tmp_path_factory.mktemp("qlqg-build-integral")
        design.write_design(design.design(integral=True), out / "design.json")
        build_all(out / "design.json", out)
        _CACHE["integral"] = out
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

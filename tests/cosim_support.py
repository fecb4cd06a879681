"""Shared, built-once artefacts for the co-simulation tests (not a test module).

``built(tmp_path_factory)`` runs the paper's design and ``cosim.pipeline.build_all``
once per pytest process and returns the directory holding ``design.json``,
``Plant.fmu``, ``Controller.fmu``, ``ControllerLQG.fmu``, ``ServoLoop.ssp`` and
``ServoLoopLQG.ssp``. Test modules wrap it in a fixture; the module-level cache
makes every module of one session reuse the same real build.
"""
from __future__ import annotations

from pathlib import Path

_CACHE: dict[str, Path] = {}


def built(tmp_path_factory) -> Path:
    if "dir" not in _CACHE:
        import design

        from cosim.pipeline import build_all

        out = tmp_path_factory.mktemp("qlqg-build")
        d = design.design()
        design.write_design(d, out / "design.json")
        build_all(out / "design.json", out)
        _CACHE["dir"] = out
    return _CACHE["dir"]


def design_dict(build_dir: Path) -> dict:
    import json

    return json.loads((Path(build_dir) / "design.json").read_text())

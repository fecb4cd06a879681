"""tests/fmu_cache.py, the on-disk cache of the designs' builds: keyed, locked, atomic, read-only.

``build_all`` is replaced by a fake that writes one small FMU (a zip) and counts its calls, and
the design by a string, so these run in a second; the real builds are the fixtures' (conftest's
``paper_build``), used by the FMU tests.
"""
import os
import stat
import threading
import time
import zipfile
from pathlib import Path

import pytest

import design
import fmu_cache
import qlqg.artefacts.pipeline as pipeline


@pytest.fixture
def fake(tmp_path, monkeypatch):
    """The cache in ``tmp_path/cache``; ``build_all`` a fake (its calls in ``calls``)."""
    monkeypatch.setenv(fmu_cache.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(design, "write_design", lambda d, path: Path(path).write_text(d))
    calls = []

    def build_all(design_path, out, sample_time=None):
        calls.append(Path(design_path).read_text())
        time.sleep(0.2)                          # long enough for a second caller to come meanwhile
        with zipfile.ZipFile(Path(out) / "Plant.fmu", "w") as z:
            z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        if "fail" in calls[-1]:
            raise RuntimeError("the build failed")
        return {}

    monkeypatch.setattr(pipeline, "build_all", build_all)
    return calls


def test_a_design_is_built_once_then_read_from_disk(fake):
    first = fmu_cache.cached_build("t", lambda: "design A")
    again = fmu_cache.cached_build("t", lambda: "design A")
    assert first == again and fake == ["design A"]
    assert (first / "design.json").read_text() == "design A"
    assert (fmu_cache.unpacked(first, "Plant.fmu") / "modelDescription.xml").is_file()


def test_another_design_or_sample_time_is_another_entry(fake):
    a = fmu_cache.cached_build("t", lambda: "design A")
    b = fmu_cache.cached_build("t", lambda: "design B")
    c = fmu_cache.cached_build("t", lambda: "design A", sample_time=1e-3)
    assert len({a, b, c}) == 3 and len(fake) == 3


def test_the_key_covers_the_sources_of_the_fmus():
    """Every C source and Python runtime file that goes into an FMU is hashed (a change rebuilds)."""
    hashed = {p for tree in fmu_cache.SOURCE_TREES for p in (fmu_cache.ROOT / tree).rglob("*")
              if p.suffix in fmu_cache.SOURCE_SUFFIXES}
    for name in ("plant_fmu/plant_model.c", "controller_fmu/controller_slave.py", "qlqg/fmi/fmi2_slave.c",
                 "qlqg/fmi/fmi_base.py", "qlqg/artefacts/native.py", "plant_fmu/model.py", "design/pid.py"):
        assert fmu_cache.ROOT / name in hashed, name


def test_two_workers_at_once_build_once(fake):
    out = []
    workers = [threading.Thread(target=lambda: out.append(fmu_cache.cached_build("t", lambda: "design A")))
               for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert len(out) == 2 and out[0] == out[1] and fake == ["design A"]


def test_a_failed_build_leaves_no_entry_and_the_next_builds_anew(fake, tmp_path):
    with pytest.raises(RuntimeError, match="the build failed"):
        fmu_cache.cached_build("t", lambda: "design fail")
    assert [p.name for p in (tmp_path / "cache").iterdir() if not p.name.endswith(".lock")] == []
    with pytest.raises(RuntimeError):
        fmu_cache.cached_build("t", lambda: "design fail")
    assert len(fake) == 2


def test_an_entry_is_read_only(fake):
    b = fmu_cache.cached_build("t", lambda: "design A")
    for p in (b / "Plant.fmu", b / "design.json", fmu_cache.unpacked(b, "Plant.fmu") / "modelDescription.xml"):
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o444, p


def test_the_cache_lives_under_the_user_cache_dir_unless_overridden(monkeypatch, tmp_path):
    monkeypatch.delenv(fmu_cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert fmu_cache.cache_root() == tmp_path / "qlqg-servo-tests"
    monkeypatch.setenv(fmu_cache.CACHE_ENV, str(tmp_path / "mine"))
    assert fmu_cache.cache_root() == tmp_path / "mine"

"""The FMUs of a design, built once per machine and kept on disk (test support, not a test module).

``qlqg.artefacts.pipeline.build_all`` of the paper's design takes a minute of CPU (pythonfmu
FMUs, the native twins for five zig targets, FMI 3.0, SSPs); each pytest worker of every run
used to pay it. :func:`cached_build` builds a design once and keeps the result under
:func:`cache_root` (an entry: ``build/``, what ``build_all`` wrote, and ``unpacked/``), keyed by
the hash of

* the design (its ``design.json``, byte for byte) and the sample time of ``sampled/``;
* every source that goes into the FMUs or decides how they are built: the ``.py``, ``.c`` and
  ``.h`` files of :data:`SOURCE_TREES` (the C sources, the Python runtime shipped in the
  pythonfmu FMUs, the builder modules), zig's version and the native build's flags, and the
  versions of Python, pythonfmu, numpy and scipy;

so a second run on the same machine, or the other xdist worker, reuses it, and a change to any
of them builds anew. Safe for concurrent workers and runs: one ``fcntl`` lock per entry (the
other waits, then finds the entry). Atomic: built in a temporary directory beside the entry and
renamed into place, so a failed or killed build leaves no entry. Its files are read-only
(0444; directories stay writable, so that a copy of a tree can be changed): a test that changes
an FMU or an unpacked file copies it out first (``shutil.copy``, ``shutil.copytree``).

Every ``.fmu`` of ``build/`` is also kept unpacked (:func:`unpacked`), so tests that need the
extracted binaries or ``sources/`` share one extraction too.

``QLQG_TEST_FMU_CACHE`` overrides where the entries live (default
``$XDG_CACHE_HOME/qlqg-servo-tests``, else ``~/.cache/qlqg-servo-tests``).
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import stat
import sys
import tempfile
import time
import zipfile
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The environment variable naming the cache directory.
CACHE_ENV = "QLQG_TEST_FMU_CACHE"
#: The trees whose files go into the FMUs or into how they are built (relative to the repository).
SOURCE_TREES = ("design", "plant_fmu", "controller_fmu", "qlqg/fmi", "qlqg/artefacts", "qlqg/cosim")
#: The extensions of those trees' files that matter (not caches, not build output).
SOURCE_SUFFIXES = (".py", ".c", ".h")
#: An entry's build_all output, and its FMUs unpacked (``unpacked/<path of the .fmu without .fmu>``).
BUILD, UNPACKED = "build", "unpacked"
#: An entry unused for this long is removed when another is built, s.
STALE_AFTER = 14 * 24 * 3600.0


def cache_root() -> Path:
    """The directory holding the cache entries (``$QLQG_TEST_FMU_CACHE`` wins)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "qlqg-servo-tests"


def sources_digest() -> str:
    """The hash of everything but the design that decides what the build writes."""
    from qlqg.artefacts.native import CFLAGS

    h = hashlib.sha256()
    for tree in SOURCE_TREES:
        for path in sorted((ROOT / tree).rglob("*")):
            if path.suffix in SOURCE_SUFFIXES and path.is_file() and "__pycache__" not in path.parts:
                h.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    # numpy and scipy compute build-time data (the sampled FMUs' discretization, tables)
    tools = [sys.version, *(version(p) for p in ("ziglang", "pythonfmu", "numpy", "scipy")), *CFLAGS]
    h.update("\0".join(tools).encode())
    return h.hexdigest()


def entry_key(design_json: bytes, sample_time=None) -> str:
    """The key of a build: the design, the sample time, and :func:`sources_digest`."""
    h = hashlib.sha256(design_json)
    h.update(repr(sample_time).encode() + sources_digest().encode())
    return h.hexdigest()[:24]


def cached_build(name: str, make_design, sample_time=None) -> Path:
    """The directory ``build_all`` of the design ``make_design()`` wrote (read-only), built if missing.

    ``name`` labels the entry (``paper``, ``integral``); ``sample_time`` as ``build_all``'s.
    """
    import design

    with tempfile.TemporaryDirectory() as tmp:     # the design's exact bytes are the key
        design.write_design(make_design(), Path(tmp) / "design.json")
        design_json = (Path(tmp) / "design.json").read_bytes()
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    key = entry_key(design_json, sample_time)
    entry = root / f"{name}-{key}"
    if not entry.is_dir():
        with _locked(root / f".{name}-{key}.lock"):
            if not entry.is_dir():                  # the other worker may have built it meanwhile
                _build_entry(entry, design_json, sample_time)
    os.utime(entry)                                 # in use: not stale
    return entry / BUILD


def unpacked(build_dir: Path, fmu: str) -> Path:
    """Where ``fmu`` (relative to a :func:`cached_build` directory, e.g. ``native/Plant.fmu``) is unpacked."""
    return Path(build_dir).parent / UNPACKED / Path(fmu).with_suffix("")


class _locked:
    """An exclusive ``fcntl`` lock on ``path`` for a ``with`` block (released if the process dies)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def _build_entry(entry: Path, design_json: bytes, sample_time):
    """Build into a temporary directory beside ``entry``, unpack, make read-only, rename."""
    from qlqg.artefacts.pipeline import build_all

    for old in entry.parent.glob(f".tmp-{entry.name}-*"):     # a killed build's leftovers (we hold the lock)
        _remove(old)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{entry.name}-", dir=entry.parent))
    try:
        build = tmp / BUILD
        build.mkdir()
        (build / "design.json").write_bytes(design_json)
        build_all(build / "design.json", build, sample_time=sample_time)
        for fmu in sorted(build.rglob("*.fmu")):
            with zipfile.ZipFile(fmu) as z:
                z.extractall(unpacked(build, fmu.relative_to(build)))
        _read_only(tmp)
        os.rename(tmp, entry)
    except BaseException:
        _remove(tmp)
        raise
    _remove_stale(entry.parent)


def _read_only(top: Path):
    """Files 0444 (0555 if executable)."""
    for dirpath, _dirs, filenames in os.walk(top):
        for f in filenames:
            p = os.path.join(dirpath, f)
            os.chmod(p, 0o555 if os.stat(p).st_mode & stat.S_IXUSR else 0o444)


def _remove(path: Path):
    """Remove an entry (its directories are writable: read-only files go)."""
    shutil.rmtree(path, ignore_errors=True)


def _remove_stale(root: Path):
    """Entries unused for :data:`STALE_AFTER` (of older sources): they would only fill the disk."""
    now = time.time()
    for entry in root.iterdir():
        if entry.is_dir() and not entry.name.startswith(".") and now - entry.stat().st_mtime > STALE_AFTER:
            _remove(entry)
            (root / f".{entry.name}.lock").unlink(missing_ok=True)

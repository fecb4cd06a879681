"""C libraries of the engine, compiled once per source hash by zig and loaded by ctypes.

The lean loop (:mod:`qlqg.cosim.lean_loop`), the C plant (:mod:`qlqg.cosim.c_plant`) and the
sampled-data study's engine (:mod:`qlqg.studies.sampled_loop`) are small C files compiled at first
use by zig's C compiler (:mod:`qlqg.cosim.zig_cc`, the ``ziglang`` runtime dependency) for Linux
x86_64 into the per-user cache ``$XDG_CACHE_HOME/qlqg-servo`` (default ``~/.cache/qlqg-servo``).
Each library is named by the hash of its sources and flags and written atomically (a temporary
file renamed), so concurrent processes never load a half-written one and a later process only
loads it.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import sys
import threading
from pathlib import Path

__all__ = ["FLAGS", "CompileError", "cache_dir", "native_host", "shared_library"]

#: The flags of every engine library: -ffp-contract=off (no fused multiply-add), so that the C
#: gives the bits of its Python twin.
FLAGS = ("-target", "x86_64-linux-gnu.2.17", "-std=c99", "-O2", "-ffp-contract=off", "-shared", "-fPIC")
_LOCK = threading.Lock()
_LIBS: dict = {}


class CompileError(RuntimeError):
    """zig could not compile a library (its message ends with zig's own)."""


def cache_dir() -> Path:
    """The per-user directory of the compiled libraries (:func:`qlqg.cosim.zig_cc.user_cache`)."""
    from .zig_cc import user_cache

    return user_cache()


def native_host() -> bool:
    """True where the libraries (built for x86_64 Linux) can be loaded."""
    return sys.platform == "linux" and platform.machine() in ("x86_64", "AMD64")


def shared_library(name, sources, extra=(), key=None):
    """The ctypes CDLL of ``sources`` compiled with :data:`FLAGS` and ``extra``, cached.

    Parameters
    ----------
    name : str
        The file's stem: ``<cache_dir>/<name>-<hash>.so``.
    sources : sequence of path-like
        The C files given to the compiler.
    extra : sequence of str
        More flags (``-I...``, ``-fvisibility=hidden``).
    key : bytes, optional
        What the name hashes besides the flags (default: the sources' bytes); include every
        header the sources read.

    Raises
    ------
    CompileError
        zig failed (its stderr in the message).
    OSError, subprocess.SubprocessError
        The cache is not writable, zig is missing or timed out, or the library does not load.
    """
    sources = [Path(s) for s in sources]
    if key is None:
        key = b"".join(s.read_bytes() for s in sources)
    digest = hashlib.sha256(key + repr((FLAGS, tuple(extra))).encode()).hexdigest()[:16]
    path = cache_dir() / f"{name}-{digest}.so"
    with _LOCK:
        if path not in _LIBS:
            if not path.is_file():
                _compile(path, sources, extra)
            _LIBS[path] = ctypes.CDLL(str(path))
        return _LIBS[path]


def _compile(path, sources, extra):
    """Compile into a temporary file beside ``path``, then rename it (atomic)."""
    from .zig_cc import CC

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    res = subprocess.run([*CC, *FLAGS, *extra, *map(str, sources), "-lm", "-o", str(tmp)],
                         capture_output=True, text=True, timeout=600)
    if res.returncode:
        tmp.unlink(missing_ok=True)
        raise CompileError(f"zig could not compile {path.name}: {res.stderr.strip()[-2000:]}")
    os.replace(tmp, path)

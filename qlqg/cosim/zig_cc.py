"""``python -m qlqg.cosim.zig_cc ARGS...``: zig's C compiler (PyPI ``ziglang``) with a cache of its own.

zig builds the C libraries of a target (mingw-w64's CRT for ``x86_64-windows-gnu``, glibc
stubs, compiler-rt) once and keeps them in its global cache (``~/.cache/zig``). Two
installations of ziglang, e.g. two virtual environments, rebuild and replace each other's
entries there: measured here, the first win64 compile after switching environments took
76 s every time instead of 0.1 s. So each Python environment gets a cache directory of its
own, ``~/.cache/qlqg-servo/zig-<hash of sys.prefix>`` (``$XDG_CACHE_HOME`` respected), and
pays that build once. A ``ZIG_GLOBAL_CACHE_DIR`` the user has set wins.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

__all__ = ["CC", "user_cache", "cache_dir", "main"]

#: The command prefix: ``[*CC, "-target", ..., "x.c", "-o", "x.so"]``.
CC = (sys.executable, "-m", "qlqg.cosim.zig_cc")


def user_cache() -> Path:
    """The project's per-user cache, ``$XDG_CACHE_HOME/qlqg-servo`` (default ``~/.cache/qlqg-servo``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "qlqg-servo"


def cache_dir() -> Path:
    """This Python environment's zig cache directory."""
    tag = hashlib.sha256(os.path.realpath(sys.prefix).encode()).hexdigest()[:12]
    return user_cache() / f"zig-{tag}"


def main(argv=None) -> int:
    env = dict(os.environ)
    env.setdefault("ZIG_GLOBAL_CACHE_DIR", str(cache_dir()))
    args = sys.argv[1:] if argv is None else list(argv)
    return subprocess.run([sys.executable, "-m", "ziglang", "cc", *args], env=env).returncode


if __name__ == "__main__":
    sys.exit(main())

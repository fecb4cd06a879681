"""``python -m qlqg.cosim.zig_cc ARGS...``: zig's C compiler (PyPI ``ziglang``) with a cache of its own.

zig builds the C libraries of a target (mingw-w64's CRT for ``x86_64-windows-gnu``, glibc
stubs, compiler-rt) once and keeps them in its global cache (``~/.cache/zig``). Two
installations of ziglang, e.g. two virtual environments, rebuild and replace each other's
entries there: measured here, the first win64 compile after switching environments took
76 s every time instead of 0.1 s. So each Python environment gets a cache directory of its
own, ``~/.cache/qlqg-servo/zig-<hash of sys.prefix>`` (``$XDG_CACHE_HOME`` respected), and
pays that build once. A ``ZIG_GLOBAL_CACHE_DIR`` the user has set wins.

zig also checks the files of its ``lib/`` (the C libraries' sources) by their file system
identity, not only their bytes: a reinstalled ziglang of the same version (a new virtual
environment at the same path, as CI makes for every run) invalidated every library built
before, and the first win64 executable took 59-72 s again (measured here; 0.5 s with the
libraries kept). So zig is given ``ZIG_LIB_DIR`` = :func:`lib_dir`, a tree of hard links (copies
where the file system has none) to ziglang's ``lib/`` that outlives the installation, one per
ziglang version; and since every environment then builds from the same files, they share one
cache per ziglang version (``zig-<version>``): a new environment, or a clone in another folder,
finds the libraries built. A ``ZIG_LIB_DIR`` the user has set wins (with a cache of the
environment's own); where the tree cannot be made (a read-only cache), zig uses its own.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["CC", "user_cache", "cache_dir", "lib_dir", "main"]

#: The file that marks a complete :func:`lib_dir` tree (written last, before the rename).
_COMPLETE = ".complete"

#: The command prefix: ``[*CC, "-target", ..., "x.c", "-o", "x.so"]``.
CC = (sys.executable, "-m", "qlqg.cosim.zig_cc")


def user_cache() -> Path:
    """The project's per-user cache, ``$XDG_CACHE_HOME/qlqg-servo`` (default ``~/.cache/qlqg-servo``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "qlqg-servo"


def cache_dir() -> Path:
    """zig's cache directory: one per ziglang version where zig builds from :func:`lib_dir` (the
    same files for every environment: measured here, another environment's zig found the win64
    libraries built by the first), else this Python environment's own."""
    return _cache_for(None if os.environ.get("ZIG_LIB_DIR") else lib_dir())


def _cache_for(lib):
    """The cache of zig building from ``lib`` (a :func:`lib_dir` tree), or from a lib/ of its own (None)."""
    if lib is not None:
        return user_cache() / f"zig-{lib.name[len('zig-lib-'):]}"
    tag = hashlib.sha256(os.path.realpath(sys.prefix).encode()).hexdigest()[:12]
    return user_cache() / f"zig-{tag}"


def _installed_lib():
    """ziglang's own ``lib/`` and version, or (None, None) where ziglang is not installed."""
    import importlib.util
    from importlib.metadata import PackageNotFoundError, version

    spec = importlib.util.find_spec("ziglang")
    try:
        ver = version("ziglang")
    except PackageNotFoundError:
        return None, None
    if spec is None or not spec.submodule_search_locations:
        return None, None
    return Path(list(spec.submodule_search_locations)[0]) / "lib", ver


def _link_tree(src: Path, dest: Path) -> None:
    """``dest``: the tree of ``src``, each file a hard link to its own (a copy where linking fails)."""
    for root, dirs, files in os.walk(src):
        out = dest / Path(root).relative_to(src)
        out.mkdir(exist_ok=True)
        for name in files:
            try:
                os.link(Path(root) / name, out / name)
            except OSError:
                shutil.copy2(Path(root) / name, out / name)


def lib_dir() -> Path | None:
    """ziglang's ``lib/`` as a tree that outlives the installation (``<user cache>/zig-lib-<version>``),
    made at the first call (under a lock where POSIX has one; atomically: built beside it, then
    renamed into place), or None where it cannot be made."""
    src, ver = _installed_lib()
    if src is None or not src.is_dir():
        return None
    dest = user_cache() / f"zig-lib-{ver}"
    if (dest / _COMPLETE).is_file():
        return dest
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        with open(dest.parent / f".zig-lib-{ver}.lock", "a") as lock:
            try:
                import fcntl
                fcntl.flock(lock.fileno(), fcntl.LOCK_EX)        # one maker; the others wait, then find it
            except ImportError:                                  # not POSIX: the rename decides
                pass
            if (dest / _COMPLETE).is_file():
                return dest
            tmp = Path(tempfile.mkdtemp(prefix=f".zig-lib-{ver}-", dir=dest.parent))
            try:
                _link_tree(src, tmp)
                (tmp / _COMPLETE).write_text(str(src), encoding="utf-8")
                shutil.rmtree(dest, ignore_errors=True)          # an incomplete tree of a killed maker
                os.rename(tmp, dest)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    except OSError:
        return dest if (dest / _COMPLETE).is_file() else None
    return dest


def main(argv=None) -> int:
    env = dict(os.environ)
    lib = None if env.get("ZIG_LIB_DIR") else lib_dir()      # cache_dir()'s choice, made once
    if lib is not None:
        env["ZIG_LIB_DIR"] = str(lib)
    env.setdefault("ZIG_GLOBAL_CACHE_DIR", str(_cache_for(lib)))
    args = sys.argv[1:] if argv is None else list(argv)
    return subprocess.run([sys.executable, "-m", "ziglang", "cc", *args], env=env).returncode


if __name__ == "__main__":
    sys.exit(main())

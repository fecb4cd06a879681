"""zig builds of a native FMU's sources in two steps: cached object files, then a link.

A design's numbers live only in the generated ``fmu_data.h``, which only the small binding
files (``plant_fmi.c``, ``controller_fmi.c``, ...) include. So each ``.c`` file is compiled
on its own into an object kept in the cache under the hash of everything it depends on (its
bytes, the bytes of the local headers it includes, transitively, the target, the flags and the
compiler's version): the exact flows, the FMI layers and the models (``flow.c`` alone takes a
second per target at ``-O2``) compile once per machine and source state, and a new design
compiles its binding and links (measured here: 58 s of CPU for the 31 binaries of a new design
in one step each, most of it recompiling the same model code).

The objects are compiled as the one-step build compiles them (:data:`qlqg.artefacts.native.CFLAGS`,
``-Werror``, ``-fPIC`` off Windows) and linked with the same flags (``-shared -s``, ``-lm``)
under the same file names (:func:`link_inputs`), so a binary is byte for byte the one-step build's.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

__all__ = ["RECIPE", "included_headers", "source_digest", "object_key", "cached_object", "pic_flags", "libm",
           "compiler_id", "compile_object", "link_inputs", "link_binary", "store"]

#: The build recipe, in every cache key (objects' and binaries'): bumped when the way a binary is
#: made from its sources changes, so that no binary of an earlier recipe stands in for a new one
#: (the binary cache outlives upgrades: it lives in the user's cache folder).
RECIPE = "objects-then-link-2"

_INCLUDE = re.compile(rb'^\s*#\s*include\s*"([^"]+)"', re.MULTILINE)


def included_headers(src_dir, name):
    """The local headers (files of ``src_dir``) that ``name`` includes, transitively, sorted."""
    src_dir = Path(src_dir)
    seen, todo = set(), [name]
    while todo:
        text = (src_dir / todo.pop()).read_bytes()
        for inc in _INCLUDE.findall(text):
            h = inc.decode("utf-8", "replace")
            if h not in seen and (src_dir / h).is_file():
                seen.add(h)
                todo.append(h)
    return sorted(seen)


def source_digest(src_dir, name):
    """The hash of the bytes ``src_dir/name``'s object depends on: its own and its local headers'."""
    src_dir = Path(src_dir)
    h = hashlib.sha256()
    for f in [name, *included_headers(src_dir, name)]:
        h.update(f.encode() + b"\0" + (src_dir / f).read_bytes() + b"\0")
    return h.hexdigest()


def object_key(src_dir, name, target, flags, compiler, digest=None):
    """The hash of what the object of ``src_dir/name`` for ``target`` depends on (``digest``: its
    :func:`source_digest`, when the caller has it already)."""
    digest = digest or source_digest(src_dir, name)
    return hashlib.sha256(json.dumps([RECIPE, target, list(flags), compiler, digest]).encode()).hexdigest()


def compiler_id(cc):
    """The compiler entry of an object's key: zig's version for the project's zig wrapper (the same
    compiler in every Python environment, whose own path is no part of it), else the command
    and zig's version."""
    from importlib.metadata import version

    from qlqg.cosim import zig_cc

    if tuple(map(str, cc))[1:] == tuple(zig_cc.CC)[1:]:
        return ["qlqg.cosim.zig_cc", version("ziglang")]
    return [*map(str, cc), version("ziglang")]


def cached_object(cache, key):
    """Where the object of ``key`` is kept (it may not be there yet)."""
    return Path(cache) / "fmu-objects" / key / "object.o"


def pic_flags(target):
    """``-fPIC``, except for Windows (``target`` None: the host's own compiler)."""
    return [] if target and "windows" in target else ["-fPIC"]


def libm(target):
    """``-lm``, except for Windows (whose C runtime has the math functions)."""
    return [] if target and "windows" in target else ["-lm"]


def compile_object(cc, src_dir, name, out, target, flags):
    """The command compiling ``src_dir/name`` alone into the object ``out``."""
    return [*cc, "-target", target, *flags, *pic_flags(target), f"-I{src_dir}", "-c", str(Path(src_dir) / name),
            "-o", str(out)]


def link_inputs(objs, folder):
    """The objects ``objs`` (source name -> object file) under the names a one-step build gives
    them (``flow.c`` -> ``folder/flow.o``), in source order; the paths to link.

    zig's Mach-O linker merges the literals of its inputs in an order that depends on their file
    names: the same objects linked as ``.../<key>/object.o`` (the cache) and as ``flow.o`` give
    binaries that differ in ``__const``. So every link sees the same names, whether its objects
    were compiled now or come from the cache. Hard links; a copy where the file system has none.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in sorted(objs):
        dest = folder / f"{Path(name).stem}.o"
        try:
            os.link(objs[name], dest)
        except OSError:
            shutil.copyfile(objs[name], dest)
        paths.append(dest)
    return paths


def link_binary(cc, objects, out, target, flags, link_flags):
    """The command linking ``objects`` into the stripped shared library ``out``. ``flags`` are the
    compile's: zig builds the runtime it links (compiler-rt) at their optimization, and without
    ``-O2`` it would link a debug one (3 times the code of the one-step build)."""
    return [*cc, "-target", target, *flags, *pic_flags(target), "-shared", "-s", *map(str, objects), "-o", str(out),
            *libm(target), *link_flags]


def store(out, cached):
    """Keep a built file in the cache (atomically; a failure only costs the cache)."""
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=cached.parent, prefix=".part-")
        os.close(fd)
        shutil.copyfile(out, tmp)
        os.replace(tmp, cached)
    except OSError:
        pass

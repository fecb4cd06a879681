"""zig's C libraries, built at the start of the pytest run in the background (test support).

zig builds the C libraries of a target (glibc stubs, mingw-w64's CRT, compiler-rt, libc++abi
not needed) the first time it links for it, about two minutes on a fresh machine for the
targets the project builds, and keeps them in its cache (:func:`qlqg.cosim.zig_cc.cache_dir`).
That used to happen inside whichever test came first. :func:`start` (conftest's
``pytest_sessionstart``, in the one process that starts the run: xdist's controller, or pytest
itself without xdist) links a trivial shared object per target, with the native build's flags,
and a trivial executable per target of the C test hosts (an executable needs more of the
target's libc; linked stripped, as the DLLs are, it shares their mingw-w64 CRT: unstripped, a
win64 host's first link built a second one, 75 s), all at once and without waiting, so tests that need no zig run meanwhile. A test that needs zig
meanwhile waits on zig's own cache lock for the library it needs, no longer. Once every target
has linked, a marker in zig's cache says so and later runs start nothing.
``QLQG_TEST_ZIG_WARMUP=0`` turns it off.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import tempfile
from importlib.metadata import version
from pathlib import Path

#: Set to ``0`` to start no warm-up.
ENV = "QLQG_TEST_ZIG_WARMUP"
#: One exported function: a library that exports nothing crashes zig 0.17's Mach-O linker.
_SOURCE = """#ifdef _WIN32
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif
EXPORT int qlqg_warmup(int x) { return x + 1; }
int main(void) { return qlqg_warmup(-1); }
"""
#: The zig targets the C test hosts (tests/fmi_host.c, fmi3_host.c) are built for, as executables.
HOST_TARGETS = ("aarch64-linux-gnu.2.17", "x86_64-linux-gnu.2.17", "x86_64-windows-gnu")


def targets() -> tuple[str, ...]:
    """The zig targets of the FMI 2.0 and FMI 3.0 builds (qlqg.artefacts.native) and lean_loop's."""
    from qlqg.artefacts.native import PLATFORMS, PLATFORMS_FMI3, zig_targets

    found = {t for spec, _ in (*PLATFORMS.values(), *PLATFORMS_FMI3.values()) for t in zig_targets(spec)}
    return tuple(sorted(found | {"x86_64-linux-gnu.2.17"}))


def command(target: str, src_dir: Path, out: Path) -> list[str]:
    """The link of the sources in ``src_dir`` for ``target``: an FMU binary's (flags, libm, install name)."""
    from qlqg.artefacts.native import compile_binary

    return compile_binary(src_dir, out, target)


def host_command(target: str, src_dir: Path, out: Path) -> list[str]:
    """The link of an executable for ``target`` as the tests link their C hosts."""
    from native_support import HOST_FLAGS, ZIG_CC

    libs = [] if "windows" in target else ["-ldl", "-lm"]
    return [*ZIG_CC, "-target", target, *HOST_FLAGS, str(src_dir / "warmup.c"), "-o", str(out), *libs]


def links(src_dir: Path) -> dict[str, list[str]]:
    """Every warm-up link by name: a shared object per :func:`targets`, an executable per host target."""
    out = {f"{t}.so": command(t, src_dir, src_dir / f"warmup-{t}.so") for t in targets()}
    out.update({f"{t} host": host_command(t, src_dir, src_dir / f"host-{t}") for t in HOST_TARGETS})
    return out


def _marker() -> Path:
    """The file that says zig's cache holds every target's libraries (zig, flags and targets hashed)."""
    from native_support import HOST_FLAGS
    from qlqg.artefacts.native import CFLAGS
    from qlqg.cosim import zig_cc

    cache = Path(os.environ.get("ZIG_GLOBAL_CACHE_DIR") or zig_cc.cache_dir())
    # zig's libraries are keyed by the lib/ they are built from (zig_cc.lib_dir: a new tree, a new warm-up)
    lib = os.environ.get("ZIG_LIB_DIR") or str(zig_cc.lib_dir())
    tag = hashlib.sha256("\0".join([version("ziglang"), lib, *CFLAGS, *HOST_FLAGS, *targets(), *HOST_TARGETS]).encode()
                         ).hexdigest()[:16]
    return cache / f"qlqg-tests-warm-{tag}"


class Warmup:
    """The warm-up's compiler processes (one per link of :func:`links`), started by :func:`start`."""

    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="qlqg-zig-warmup-"))
        (self.dir / "warmup.c").write_text(_SOURCE)
        # no pipes: nobody reads them while the run goes on (a full pipe would stall zig)
        self.procs = {name: subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                             start_new_session=True)
                      for name, cmd in links(self.dir).items()}

    def finish(self) -> str:
        """End the warm-up: processes still running are stopped (a short run does not wait for
        zig; zig's cache survives a killed build), the marker written if every target linked."""
        ok, left = [], []
        for name, proc in self.procs.items():
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)    # the process group: zig's own children too
                except ProcessLookupError:                 # it ended meanwhile
                    pass
                proc.wait()
                left.append(name)
            elif proc.returncode == 0:
                ok.append(name)
        shutil.rmtree(self.dir, ignore_errors=True)
        if len(ok) == len(self.procs):
            _marker().parent.mkdir(parents=True, exist_ok=True)
            _marker().write_text("\n".join(ok) + "\n")
        return (f"zig warm-up: {len(ok)} of {len(self.procs)} links done"
                + (f", stopped at the end of the run: {', '.join(left)}" if left else ""))


def start() -> Warmup | None:
    """Start the warm-up, unless turned off or zig's cache is already warm."""
    if os.environ.get(ENV, "1") == "0" or _marker().is_file():
        return None
    return Warmup()

"""The native FMUs' binaries as files: formats, architectures, exports, and aarch64 Linux under qemu.

Read with lief (a test extra; it parses ELF, PE and Mach-O, thin and fat) and, for the
fat header, with struct against ``<mach-o/fat.h>``. Checked, on the FMUs of one real
``qlqg build`` (cosim_support.built) and on zig builds of their shipped ``sources/``:

* ``binaries/darwin64`` is universal: two slices, x86_64 and arm64, aligned as lipo does,
  each byte for byte the thin build for its target (``x86_64-macos``, ``aarch64-macos``);
* every binary of every platform exports exactly the FMI 2.0 functions of the FMU's
  interface (the common and co-simulation sections of ``fmi2Functions.h``), nothing else;
* ``qlqg.artefacts.macho.fat_macho`` refuses what is not a thin 64-bit Mach-O of its declared type;
* an ``aarch64-linux-gnu.2.17`` build of the sources needs no glibc newer than 2.17 and,
  run under ``qemu-aarch64`` by the C host ``fmi_host.c`` built for aarch64, computes the
  x86_64 build's numbers.
"""
import re
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from cosim_support import built
from native_support import link_host

lief = pytest.importorskip("lief", reason="lief (a test extra) reads the binaries")

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")
SUFFIX = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
#: Symbols zig's Mach-O linker puts in every dylib's export trie: the image's own header
#: (``__mh_dylib_header``, ``___dso_handle``), data, not functions; Apple's ld64 keeps them
#: private. Measured with zig 0.17: ``-exported_symbols_list`` is ignored, ``-exported_symbol``
#: refused. Allowed by name, only on Mach-O; any other extra export fails.
MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}


def fmi2_functions():
    """The functions ``qlqg/fmi/fmi2Functions.h`` declares, by section: common, ME, CS."""
    text = (ROOT / "qlqg" / "fmi" / "fmi2Functions.h").read_text()
    decl = text[text.index("#define fmi2Version"):]        # the declarations (the #defines come before)
    common, rest = decl.split("Functions for FMI2 for Model Exchange", 1)
    me, cs = rest.split("Functions for FMI2 for Co-Simulation", 1)
    pick = lambda part: set(re.findall(r"FMI2_Export\s+fmi2\w+TYPE\s+(fmi2\w+)\s*;", part))  # noqa: E731
    return pick(common), pick(me), pick(cs)


def test_the_header_parses_into_the_standard_sections():
    common, me, cs = fmi2_functions()
    assert (len(common), len(me), len(cs)) == (25, 10, 9)          # FMI 2.0.x: 25 + 10 + 9 functions
    assert {"fmi2Instantiate", "fmi2GetFMUstate"} <= common and "fmi2DoStep" in cs
    assert "fmi2GetDerivatives" in me and not (common & me or common & cs or me & cs)


def expected_exports(model_description):
    """The FMI 2.0 functions a binary of this ``modelDescription.xml`` must export."""
    common, me, cs = fmi2_functions()
    root = ElementTree.fromstring(model_description)
    return common | (me if root.find("ModelExchange") is not None else set()) | (
        cs if root.find("CoSimulation") is not None else set())


# ------------------------------------------------------------------ readers
def elf_exports(data):
    b = lief.ELF.parse(list(data))
    return {s.name for s in b.dynamic_symbols
            if s.name and s.shndx != 0 and s.binding != lief.ELF.Symbol.BINDING.LOCAL}


def pe_exports(data):
    b = lief.PE.parse(list(data))
    return {e.name for e in b.get_export().entries} if b.has_exports else set()


def macho_exports(b):
    """The names in a thin Mach-O's export trie (what dlsym resolves), without the leading ``_``."""
    if b.has_dyld_info and len(b.dyld_info.exports):
        entries = b.dyld_info.exports
    else:
        entries = b.dyld_exports_trie.exports
    names = {e.symbol.name for e in entries}
    assert names == {s.name for s in b.exported_symbols}, "export trie and symbol table disagree"
    return {n[1:] if n.startswith("_") and n not in MACHO_LINKER_SYMBOLS else n for n in names}


_KEEP = []


def macho_slices(data):
    """[(cpu type name, cpu subtype, thin lief binary)] of a (fat or thin) Mach-O."""
    fat = lief.MachO.parse(list(data))
    assert fat is not None, "lief cannot parse the Mach-O"
    _KEEP.append(fat)              # the thin binaries live in the FatBinary: freeing it frees them
    return [(b.header.cpu_type.name, b.header.cpu_subtype, b) for b in fat]


def fat_arches(data):
    """The ``fat_arch`` table of a fat Mach-O, read here with struct (big-endian)."""
    magic, n = struct.unpack_from(">II", data)
    assert magic == 0xCAFEBABE, hex(magic)
    return [struct.unpack_from(">IIIII", data, 8 + 20 * k) for k in range(n)]


# ------------------------------------------------------------------ the built FMUs
@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


@pytest.fixture(scope="module")
def native_fmus(build_dir):
    fmus = sorted((build_dir / "native").glob("*.fmu")) + sorted((build_dir / "sampled").glob("*.fmu"))
    assert {"Plant", "Controller", "ControllerLQG", "ControllerSampled"} <= {p.stem for p in fmus}
    return fmus


def _thin_builds(fmu, tmp_path_factory, targets):
    """zig builds of ``fmu``'s shipped sources/ for ``targets`` (qlqg.artefacts.native.compile_targets)."""
    from qlqg.artefacts.native import compile_targets

    work = tmp_path_factory.mktemp(f"thin-{fmu.stem}")
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work, [n for n in zf.namelist() if n.startswith("sources/")])
    return compile_targets(work / "sources", work / "binaries", fmu.stem, targets)


def _slice_mismatch(fmu, folder, fat_slice, thin, tmp_path_factory):
    """Why a slice is not its thin build, for the failure message: each compared with a build of
    the shipped sources from nothing (empty caches: no cached object, binary or zig library)."""
    import hashlib
    import os

    from qlqg.artefacts.native import PLATFORMS_FMI3

    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("empty-cache"))
    try:
        fresh = _thin_builds(fmu, tmp_path_factory, [(folder, *PLATFORMS_FMI3[folder])])[folder].read_bytes()
    finally:
        if old is None:
            os.environ.pop("XDG_CACHE_HOME")
        else:
            os.environ["XDG_CACHE_HOME"] = old
    digest = {n: hashlib.sha256(b).hexdigest()[:12] for n, b in
              (("fat slice", fat_slice), ("thin build", thin), ("from nothing", fresh))}
    return (f"{fmu.name} {folder}: the universal slice is not the thin build of the shipped sources "
            f"(sha256 {digest}; sizes {len(fat_slice)}, {len(thin)}, {len(fresh)})")


def test_every_binary_exports_exactly_the_fmi2_functions(native_fmus):
    """ELF dynamic symbols defined, the PE export table, each Mach-O slice's export trie."""
    for fmu in native_fmus:
        with zipfile.ZipFile(fmu) as zf:
            want = expected_exports(zf.read("modelDescription.xml"))
            bins = {n.split("/")[1]: zf.read(n) for n in zf.namelist() if n.startswith("binaries/")}
        assert sorted(bins) == ["darwin64", "linux64", "win64"], (fmu.name, sorted(bins))
        assert elf_exports(bins["linux64"]) == want, fmu.name
        assert pe_exports(bins["win64"]) == want, fmu.name
        slices = macho_slices(bins["darwin64"])
        assert len(slices) == 2
        for cpu, _sub, b in slices:
            assert macho_exports(b) == want | MACHO_LINKER_SYMBOLS, (fmu.name, cpu)


def test_darwin64_is_universal_and_its_slices_are_the_thin_builds(native_fmus, tmp_path_factory):
    """Two slices (x86_64 subtype 3, arm64 subtype 0), dylibs, aligned 2^12 and 2^14, each
    byte for byte the thin build of the shipped sources for its target (compile_targets, as
    the FMI 3.0 folders x86_64-darwin and aarch64-darwin; from the binary cache when it has
    them: zig's output does not depend on the folder it is linked in); the thin builds export
    the FMI 2.0 functions too and name themselves @rpath/<id>.dylib."""
    for fmu in native_fmus:
        with zipfile.ZipFile(fmu) as zf:
            fat = zf.read(f"binaries/darwin64/{fmu.stem}.dylib")
            want = expected_exports(zf.read("modelDescription.xml"))
        arches = fat_arches(fat)
        assert [(a[0], a[1] & 0x00FFFFFF, a[4]) for a in arches] == [(0x01000007, 3, 12), (0x0100000C, 0, 14)]
        end = 8 + 20 * len(arches)
        for _ct, _st, offset, size, align in arches:
            assert offset % (1 << align) == 0 and offset >= end, (offset, align)
            end = offset + size
        assert end == len(fat)                         # nothing after the last slice
        assert [(cpu, sub) for cpu, sub, _ in macho_slices(fat)] == [("X86_64", 3), ("ARM64", 0)]
        for _cpu, _sub, b in macho_slices(fat):
            assert b.header.file_type == lief.MachO.Header.FILE_TYPE.DYLIB
            assert b.header.magic == lief.MachO.MACHO_TYPES.MAGIC_64
        thin = _thin_builds(fmu, tmp_path_factory, [("x86_64-darwin", "x86_64-macos", ".dylib"),
                                                    ("aarch64-darwin", "aarch64-macos", ".dylib")])
        for (_ct, _st, offset, size, _al), folder, cpu in zip(arches, ("x86_64-darwin", "aarch64-darwin"),
                                                              ("X86_64", "ARM64")):
            data = thin[folder].read_bytes()
            if fat[offset:offset + size] != data:
                pytest.fail(_slice_mismatch(fmu, folder, fat[offset:offset + size], data, tmp_path_factory))
            [(got_cpu, _sub, b)] = macho_slices(data)
            assert got_cpu == cpu and macho_exports(b) == want | MACHO_LINKER_SYMBOLS, (fmu.name, folder)
            ids = [c.name for c in b.commands if c.command == lief.MachO.LoadCommand.TYPE.ID_DYLIB]
            assert ids == [f"@rpath/{fmu.stem}.dylib"], ids     # not the build's temporary folder


def test_binary_headers_are_for_their_platforms(native_fmus):
    """ELF x86-64 shared object, PE32+ x86-64 DLL, Mach-O dylib slices: read from the headers."""
    for fmu in native_fmus:
        with zipfile.ZipFile(fmu) as zf:
            elf = zf.read(f"binaries/linux64/{fmu.stem}.so")
            pe = zf.read(f"binaries/win64/{fmu.stem}.dll")
        assert elf[:4] == b"\x7fELF" and elf[4] == 2 and struct.unpack_from("<HH", elf, 16) == (3, 0x3E)
        off = struct.unpack_from("<I", pe, 0x3C)[0]
        machine, _, _, _, _, _, chars = struct.unpack_from("<HHIIIHH", pe, off + 4)
        assert pe[off:off + 4] == b"PE\0\0" and machine == 0x8664 and chars & 0x2000   # IMAGE_FILE_DLL


# ------------------------------------------------------------------ qlqg.artefacts.macho
def _thin(cputype, subtype=0, magic=0xFEEDFACF, sizeofcmds=0, size=64):
    head = struct.pack("<IiiIIIII", magic, cputype, subtype, 6, 0, sizeofcmds, 0, 0)
    return head + b"\x11" * (size - len(head))


def test_fat_macho_layout_round_trip():
    from qlqg.artefacts.macho import fat_macho, fat_slices

    x86, arm = _thin(0x01000007, 3, size=5000), _thin(0x0100000C, 0, size=300)
    fat = fat_macho([("arm64", arm), ("x86_64", x86)])           # sorted by alignment, as lipo does
    assert fat_arches(fat) == [(0x01000007, 3, 4096, 5000, 12), (0x0100000C, 0, 16384, 300, 14)]
    assert fat[4096:9096] == x86 and fat[16384:] == arm and fat[48:4096] == b"\0" * (4096 - 48)
    assert [(a, s) for a, _e, s in fat_slices(fat)] == [("x86_64", x86), ("arm64", arm)]


@pytest.mark.parametrize("slices, match", [
    ([], "no slices"),
    ([("arm64", b"\x7fELF" + b"\0" * 60)], "an ELF file"),
    ([("arm64", b"MZ" + b"\0" * 62)], "a PE file"),
    ([("arm64", _thin(0x0100000C, magic=0xFEEDFACE))], "a 32-bit Mach-O"),
    ([("arm64", struct.pack(">II", 0xCAFEBABE, 1) + b"\0" * 56)], "already a fat Mach-O"),
    ([("arm64", _thin(0x01000007, 3))], r"declared arm64 .* its cputype is 0x01000007 \(x86_64\)"),
    ([("x86_64", _thin(0x01000007, 8))], "cpusubtype 0x8, expected 3"),
    ([("arm64", _thin(0x0100000C)[:20])], "shorter than a mach_header_64"),
    ([("arm64", _thin(0x0100000C, sizeofcmds=4000))], "overrun .*truncated"),
    ([("ppc64", _thin(0x01000012))], "unknown architecture 'ppc64'"),
    ([("arm64", _thin(0x0100000C)), ("arm64", _thin(0x0100000C))], "'arm64' given twice"),
    ([("arm64", "not bytes")], "expected bytes, got str"),
])
def test_fat_macho_refuses_what_is_no_thin_slice_of_its_type(slices, match):
    from qlqg.artefacts.macho import MachOError, fat_macho

    with pytest.raises(MachOError, match=match):
        fat_macho(slices)


def test_compile_targets_refuses_a_universal_binary_of_non_macos_targets(tmp_path):
    from qlqg.artefacts.native import NativeBuildError, compile_targets

    with pytest.raises(NativeBuildError, match="'x86_64-linux-gnu' is not x86_64-macos or aarch64-macos"):
        compile_targets(tmp_path, tmp_path / "out", "Plant", [("linux64", ("x86_64-linux-gnu", "aarch64-macos"), ".so")])
    with pytest.raises(NativeBuildError, match="folder 'linux64' given twice"):
        compile_targets(tmp_path, tmp_path / "out", "Plant", [("linux64", "x86_64-linux-gnu", ".so")] * 2)
    with pytest.raises(NativeBuildError, match="bad zig target"):
        compile_targets(tmp_path, tmp_path / "out", "Plant", [("linux64", None, ".so")])
    assert not (tmp_path / "out").exists()              # refused before anything is compiled or written


def test_a_new_designs_build_recompiles_only_its_binding_and_the_cache_changes_no_byte(native_fmus, tmp_path):
    """compile_targets compiles each .c alone into a cached object (qlqg.artefacts.objects): a design's
    numbers (fmu_data.h) reach only the objects of the files that include it, and a binary linked
    from cached objects is byte for byte the one compiled from nothing."""
    import uuid

    from qlqg.artefacts import objects
    from qlqg.artefacts.native import CFLAGS, ZIG_CC, _cached_binary, compile_binary, compile_targets
    from qlqg.cosim import zig_cc

    fmu = next(p for p in native_fmus if p.stem == "Controller")
    src = tmp_path / "sources"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(tmp_path, [n for n in zf.namelist() if n.startswith("sources/")])
    names = sorted(p.name for p in src.glob("*.c"))
    binding = [n for n in names if "fmu_data.h" in objects.included_headers(src, n)]
    assert binding == ["controller_fmi.c"] and "fmu_data.h" not in objects.included_headers(src, "flow.c")
    for n in names + ["fmu_data.h"]:                     # sources of their own: nothing of them is cached
        with (src / n).open("a") as f:
            f.write(f"/* {uuid.uuid4()} */\n")
    targets = [("x86_64-linux", "x86_64-linux-gnu.2.17", ".so"), ("aarch64-darwin", "aarch64-macos", ".dylib")]
    compile_targets(src, tmp_path / "a", "Controller", targets)
    flags, compiler = [*CFLAGS, "-Werror"], objects.compiler_id(ZIG_CC)

    def cached(zig_target):
        return {n: objects.cached_object(zig_cc.cache_dir(), objects.object_key(src, n, zig_target, flags,
                                                                                compiler)) for n in names}
    before = {t: cached(t) for _, t, _ in targets}
    with (src / "fmu_data.h").open("a") as f:           # a new design
        f.write(f"/* {uuid.uuid4()} */\n")
    after = {t: cached(t) for _, t, _ in targets}
    for _, t, _ in targets:
        assert [n for n in names if after[t][n] != before[t][n]] == binding, t
        assert all(p.is_file() for n, p in after[t].items() if n not in binding), t
    warm = compile_targets(src, tmp_path / "b", "Controller", targets)
    for _, t, suffix in targets:
        for p in [*after[t].values(), _cached_binary(src, t, suffix)]:
            p.unlink()
    cold = compile_targets(src, tmp_path / "c", "Controller", targets)
    one_step = tmp_path / "one" / "Controller.dylib"                  # zig's own build of all the files at once
    one_step.parent.mkdir()
    subprocess.run(compile_binary(src, one_step, "aarch64-macos"), check=True, capture_output=True)
    for folder, _, _ in targets:
        # zig's Mach-O linker: the same objects under other file names give another __const
        assert warm[folder].read_bytes() == cold[folder].read_bytes(), folder
    assert warm["x86_64-linux"].read_bytes()[:4] == b"\x7fELF"
    assert warm["aarch64-darwin"].read_bytes() == one_step.read_bytes()


# ------------------------------------------------------------------ aarch64 Linux under qemu
@pytest.fixture(scope="module")
def aarch64_builds(native_fmus, tmp_path_factory):
    """Plant and Controller from their sources/ for aarch64-linux-gnu.2.17 and x86_64-linux-gnu.2.17."""
    out = {}
    for fmu in native_fmus:
        if fmu.stem in ("Plant", "Controller"):
            out[fmu.stem] = _thin_builds(fmu, tmp_path_factory, [
                ("aarch64-linux", "aarch64-linux-gnu.2.17", ".so"), ("x86_64-linux", "x86_64-linux-gnu.2.17", ".so")])
    return out


def test_aarch64_linux_binary_needs_glibc_2_17_and_exports_the_fmi2_functions(aarch64_builds, native_fmus):
    for name, bins in aarch64_builds.items():
        b = lief.ELF.parse(str(bins["aarch64-linux"]))
        assert b.header.machine_type == lief.ELF.ARCH.AARCH64
        versions = {aux.name for req in b.symbols_version_requirement for aux in req.get_auxiliary_symbols()}
        glibc = {tuple(int(x) for x in v[len("GLIBC_"):].split(".")) for v in versions if v.startswith("GLIBC_")}
        assert glibc and max(glibc) <= (2, 17), sorted(versions)
        needed = set(b.libraries)
        assert needed <= {"libc.so.6", "libm.so.6"}, needed
        with zipfile.ZipFile(next(f for f in native_fmus if f.stem == name)) as zf:
            want = expected_exports(zf.read("modelDescription.xml"))
        assert elf_exports(bins["aarch64-linux"].read_bytes()) == want



#: (model, input, output) run by fmi_host: the plant driven by the torque, the compensator by y.
RUNS = (("Plant", "u", "theta_L"), ("Controller", "y", "u"))


@pytest.mark.parametrize("name, vin, vout", RUNS)
def test_aarch64_linux_binary_runs_under_qemu_like_x86_64(aarch64_builds, native_fmus, tmp_path, name, vin, vout):
    """The C host built for aarch64 runs the aarch64 build under qemu-aarch64; 2000 steps give
    the x86_64 build's numbers within 1e-9 (both are built with -ffp-contract=off, so no FMA
    contraction on aarch64 either; measured here with Debian's aarch64 glibc: bitwise equal,
    at 2000 and at 20000 steps, for both models)."""
    qemu = shutil.which("qemu-aarch64")
    if qemu is None:
        pytest.skip("qemu-aarch64 is not installed (Debian: qemu-user): the aarch64 build is only inspected")
    if not (AARCH64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").is_file():
        pytest.skip(f"no aarch64 glibc in {AARCH64_SYSROOT} (Debian: libc6-arm64-cross)")
    fmu = next(f for f in native_fmus if f.stem == name)
    with zipfile.ZipFile(fmu) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
        zf.extractall(tmp_path, [n for n in zf.namelist() if n.startswith("sources/")])
    vr = {v.get("name"): v.get("valueReference") for v in root.find("ModelVariables")}
    args = [root.get("guid"), vr[vin], vr[vout], "2000"]
    arm_host = link_host(HERE / "fmi_host.c", tmp_path / "sources", tmp_path / "host-aarch64", "aarch64-linux-gnu.2.17")
    x86_host = link_host(HERE / "fmi_host.c", tmp_path / "sources", tmp_path / "host-x86_64", "x86_64-linux-gnu.2.17")
    bins = aarch64_builds[name]
    arm = subprocess.run([qemu, "-L", str(AARCH64_SYSROOT), str(arm_host), str(bins["aarch64-linux"]), *args],
                         capture_output=True, text=True, timeout=300)
    x86 = subprocess.run([str(x86_host), str(bins["x86_64-linux"]), *args], capture_output=True, text=True,
                         timeout=120)
    assert arm.returncode == 0, arm.stderr
    assert x86.returncode == 0, x86.stderr
    y_arm, y_x86 = float(arm.stdout), float(x86.stdout)
    assert y_x86 != 0.0                                       # the run moved the output
    assert y_arm == pytest.approx(y_x86, rel=1e-9, abs=1e-12), (y_arm, y_x86)
    assert "must not be called in state Instantiated" in arm.stderr        # the state machine, on aarch64
    assert "step size h must be finite and > 0" in arm.stderr


# ------------------------------------------------------------------ FMI 3.0
def fmi3_functions():
    """The functions ``qlqg/fmi/fmi3Functions.h`` declares (FMI 3.0: 75, ME, CS and SE together)."""
    text = (ROOT / "qlqg" / "fmi" / "fmi3Functions.h").read_text()
    return set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+)\s*;", text))


#: FMI 3.0 platform -> (reader, machine): every binary of fmi3/*.fmu.
FMI3_MACHINES = {"x86_64-linux": ("elf", "X86_64"), "aarch64-linux": ("elf", "AARCH64"),
                 "x86_64-windows": ("pe", None), "x86_64-darwin": ("macho", "X86_64"),
                 "aarch64-darwin": ("macho", "ARM64")}


@pytest.fixture(scope="module")
def fmi3_fmus(build_dir):
    fmus = sorted((build_dir / "fmi3").glob("*.fmu"))
    assert {p.stem for p in fmus} == {"Plant", "Controller", "ControllerLQG"}
    return fmus


def test_every_fmi3_binary_is_for_its_platform_and_exports_exactly_the_fmi3_functions(fmi3_fmus):
    """The five platforms of FMI 3.0 in every FMI 3.0 FMU; each binary exports the 75 functions
    and nothing else (Mach-O: and zig's two image symbols); aarch64-linux needs glibc <= 2.17."""
    want = fmi3_functions()
    assert len(want) == 75
    for fmu in fmi3_fmus:
        with zipfile.ZipFile(fmu) as zf:
            bins = {n.split("/")[1]: zf.read(n) for n in zf.namelist()
                    if n.startswith("binaries/") and not n.endswith("/")}
        assert set(bins) == set(FMI3_MACHINES), (fmu.name, sorted(bins))
        for plat, (kind, machine) in FMI3_MACHINES.items():
            data = bins[plat]
            if kind == "elf":
                b = lief.ELF.parse(list(data))
                assert b.header.machine_type == getattr(lief.ELF.ARCH, machine), (fmu.name, plat)
                assert elf_exports(data) == want, (fmu.name, plat)
                versions = {aux.name for req in b.symbols_version_requirement for aux in req.get_auxiliary_symbols()}
                glibc = {tuple(int(x) for x in v[len("GLIBC_"):].split(".")) for v in versions
                         if v.startswith("GLIBC_")}
                assert glibc and max(glibc) <= (2, 17), (fmu.name, plat, sorted(versions))
            elif kind == "pe":
                assert pe_exports(data) == want, (fmu.name, plat)
            else:
                (cpu, _sub, b), = macho_slices(data)             # thin: FMI 3.0 has a folder per arch
                assert cpu == machine, (fmu.name, plat, cpu)
                assert macho_exports(b) - MACHO_LINKER_SYMBOLS == want, (fmu.name, plat)



@pytest.mark.parametrize("name, vin, vout", RUNS)
def test_fmi3_aarch64_linux_binary_runs_under_qemu_like_x86_64(fmi3_fmus, tmp_path, name, vin, vout):
    """The shipped FMI 3.0 aarch64-linux binary under qemu-aarch64, driven by tests/fmi3_host.c built
    for aarch64: 2000 steps give the x86_64-linux binary's output within 1e-9 (both built with
    -ffp-contract=off: no FMA contraction on either), and the state machine's refusals hold."""
    qemu = shutil.which("qemu-aarch64")
    if qemu is None:
        pytest.skip("qemu-aarch64 is not installed (Debian: qemu-user): the aarch64 binary is only inspected")
    if not (AARCH64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").is_file():
        pytest.skip(f"no aarch64 glibc in {AARCH64_SYSROOT} (Debian: libc6-arm64-cross)")
    fmu = next(f for f in fmi3_fmus if f.stem == name)
    with zipfile.ZipFile(fmu) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
        zf.extractall(tmp_path)
    vr = {v.get("name"): v.get("valueReference") for v in root.find("ModelVariables")}
    args = [root.get("instantiationToken"), vr[vin], vr[vout], "2000"]
    arm_host = link_host(HERE / "fmi3_host.c", tmp_path / "sources", tmp_path / "host-aarch64", "aarch64-linux-gnu.2.17")
    x86_host = link_host(HERE / "fmi3_host.c", tmp_path / "sources", tmp_path / "host-x86_64", "x86_64-linux-gnu.2.17")
    arm = subprocess.run([qemu, "-L", str(AARCH64_SYSROOT), str(arm_host),
                          str(tmp_path / "binaries" / "aarch64-linux" / f"{name}.so"), *args],
                         capture_output=True, text=True, timeout=300)
    x86 = subprocess.run([str(x86_host), str(tmp_path / "binaries" / "x86_64-linux" / f"{name}.so"), *args],
                         capture_output=True, text=True, timeout=120)
    assert arm.returncode == 0, arm.stderr
    assert x86.returncode == 0, x86.stderr
    y_arm, y_x86 = float(arm.stdout.strip().splitlines()[-1]), float(x86.stdout.strip().splitlines()[-1])
    assert y_x86 != 0.0
    assert y_arm == pytest.approx(y_x86, rel=1e-9, abs=1e-12), (y_arm, y_x86)
    assert "fmi3DoStep must not be called in state Instantiated" in arm.stderr

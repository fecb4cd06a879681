"""Universal (fat) Mach-O files: thin 64-bit slices merged into one, as Apple's ``lipo`` does.

zig compiles one architecture per call and does not merge Mach-O files; a macOS host of
either kind (x86_64, or arm64 on Apple silicon) loads one file from an FMU's ``darwin64``
folder, so that file carries both. The fat format is small (``<mach-o/fat.h>``):

* a big-endian header: ``FAT_MAGIC`` 0xcafebabe, ``nfat_arch``;
* ``nfat_arch`` big-endian ``fat_arch`` entries ``{cputype, cpusubtype, offset, size, align}``
  (``align`` a power of two, as its exponent);
* each slice, unchanged, at its offset, a multiple of ``2**align``: 2^12 for x86_64 and
  2^14 for arm64 (their page sizes, lipo's choice); slices sorted by alignment, the largest
  last (lipo's order), the gaps zero.

Each slice must be a thin 64-bit little-endian Mach-O (``MH_MAGIC_64`` 0xfeedfacf) of the
cpu type it is declared as; anything else is refused with :class:`MachOError` naming it.
"""
from __future__ import annotations

import struct

__all__ = ["FAT_MAGIC", "MH_MAGIC_64", "CPU_TYPES", "ALIGN", "MachOError", "thin_header", "fat_macho",
           "fat_slices"]

FAT_MAGIC = 0xCAFEBABE
MH_MAGIC_64 = 0xFEEDFACF
#: architecture name -> (cputype, cpusubtype) of ``<mach/machine.h>``: CPU_TYPE_X86_64
#: (CPU_TYPE_X86 | CPU_ARCH_ABI64) with CPU_SUBTYPE_X86_64_ALL, CPU_TYPE_ARM64
#: (CPU_TYPE_ARM | CPU_ARCH_ABI64) with CPU_SUBTYPE_ARM64_ALL.
CPU_TYPES = {"x86_64": (0x01000007, 3), "arm64": (0x0100000C, 0)}
#: architecture name -> the slice's alignment exponent in a fat file (lipo's).
ALIGN = {"x86_64": 12, "arm64": 14}
_CPU_SUBTYPE_MASK = 0xFF000000          # capability bits (e.g. CPU_SUBTYPE_LIB64) above the subtype
_MH_HEADER_64 = struct.Struct("<IiiIIIII")   # magic cputype cpusubtype filetype ncmds sizeofcmds flags reserved
_FAT_HEADER = struct.Struct(">II")
_FAT_ARCH = struct.Struct(">IIIII")


class MachOError(ValueError):
    """A slice is not a thin 64-bit Mach-O of its declared cpu type, or a fat file is malformed."""


def _arch_name(cputype):
    for name, (ct, _sub) in CPU_TYPES.items():
        if ct == cputype:
            return name
    return f"cputype {cputype:#x}"


def thin_header(data, arch, what="slice"):
    """The ``mach_header_64`` fields of ``data`` as a dict, checked to be a thin 64-bit Mach-O of ``arch``.

    Raises
    ------
    MachOError
        ``arch`` is not one of :data:`CPU_TYPES`, ``data`` is too short, is fat, 32-bit,
        big-endian or no Mach-O, its load commands overrun it, or its cpu type or subtype
        is another one.
    """
    if arch not in CPU_TYPES:
        raise MachOError(f"{what}: unknown architecture {arch!r}; known: {sorted(CPU_TYPES)}")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MachOError(f"{what} ({arch}): expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < _MH_HEADER_64.size:
        raise MachOError(f"{what} ({arch}): {len(data)} bytes, shorter than a mach_header_64 "
                         f"({_MH_HEADER_64.size})")
    be = struct.unpack_from(">I", data)[0]
    if be in (FAT_MAGIC, 0xCAFEBABF):
        raise MachOError(f"{what} ({arch}): already a fat Mach-O (magic {be:#010x}); slices must be thin")
    magic, cputype, cpusubtype, filetype, ncmds, sizeofcmds, flags, _ = _MH_HEADER_64.unpack_from(data)
    if magic != MH_MAGIC_64:
        kind = {0xFEEDFACE: "a 32-bit Mach-O", 0xCFFAEDFE: "a big-endian Mach-O",
                0x464C457F: "an ELF file"}.get(magic, "not a Mach-O")
        if data[:2] == b"MZ":
            kind = "a PE file"
        raise MachOError(f"{what} ({arch}): magic {magic:#010x}, {kind}; expected MH_MAGIC_64 {MH_MAGIC_64:#010x}")
    want_type, want_sub = CPU_TYPES[arch]
    if cputype & 0xFFFFFFFF != want_type:
        raise MachOError(f"{what}: declared {arch} (cputype {want_type:#010x}) but its cputype is "
                         f"{cputype & 0xFFFFFFFF:#010x} ({_arch_name(cputype & 0xFFFFFFFF)})")
    if (cpusubtype & 0xFFFFFFFF) & ~_CPU_SUBTYPE_MASK != want_sub:
        raise MachOError(f"{what} ({arch}): cpusubtype {cpusubtype & 0xFFFFFFFF:#x}, expected {want_sub}")
    if _MH_HEADER_64.size + sizeofcmds > len(data):
        raise MachOError(f"{what} ({arch}): {ncmds} load commands of {sizeofcmds} bytes overrun the "
                         f"{len(data)}-byte file (truncated?)")
    return {"cputype": cputype & 0xFFFFFFFF, "cpusubtype": cpusubtype & 0xFFFFFFFF, "filetype": filetype,
            "ncmds": ncmds, "sizeofcmds": sizeofcmds, "flags": flags}


def _round_up(n, align):
    step = 1 << align
    return (n + step - 1) // step * step


def fat_macho(slices):
    """One universal Mach-O of the thin ``slices``: ``[(arch, data), ...]`` with ``arch`` in
    :data:`CPU_TYPES` (``"x86_64"``, ``"arm64"``).

    Returns
    -------
    bytes
        The fat file: header, ``fat_arch`` table, then the slices unchanged, each at an
        offset that is a multiple of ``2**ALIGN[arch]``, ordered by alignment (lipo's order).

    Raises
    ------
    MachOError
        No slices, an architecture twice, or a slice that :func:`thin_header` refuses.
    """
    slices = list(slices)
    if not slices:
        raise MachOError("no slices to merge")
    seen = set()
    checked = []
    for i, item in enumerate(slices):
        try:
            arch, data = item
        except (TypeError, ValueError):
            raise MachOError(f"slice {i}: expected (arch, bytes), got {item!r:.80}") from None
        if arch in seen:
            raise MachOError(f"architecture {arch!r} given twice; a fat Mach-O holds one slice per cpu type")
        seen.add(arch)
        head = thin_header(data, arch, what=f"slice {i}")
        checked.append((ALIGN[arch], i, arch, bytes(data), head))
    checked.sort(key=lambda c: (c[0], c[1]))            # stable: by alignment, then as given
    offset = _FAT_HEADER.size + _FAT_ARCH.size * len(checked)
    table, body = [], []
    for align, _i, _arch, data, head in checked:
        start = _round_up(offset, align)
        body.append(b"\0" * (start - offset) + data)
        table.append(_FAT_ARCH.pack(head["cputype"], head["cpusubtype"], start, len(data), align))
        offset = start + len(data)
    if offset > 0xFFFFFFFF:
        raise MachOError(f"the fat file would be {offset} bytes; FAT_MAGIC offsets are 32-bit")
    return _FAT_HEADER.pack(FAT_MAGIC, len(checked)) + b"".join(table) + b"".join(body)


def fat_slices(data):
    """The ``[(arch, fat_arch dict, slice bytes), ...]`` of a fat Mach-O, each slice checked as
    :func:`thin_header` does (the inverse of :func:`fat_macho`)."""
    data = bytes(data)
    if len(data) < _FAT_HEADER.size or _FAT_HEADER.unpack_from(data)[0] != FAT_MAGIC:
        raise MachOError(f"not a fat Mach-O: first word {data[:4].hex() or 'missing'}, expected cafebabe")
    n = _FAT_HEADER.unpack_from(data)[1]
    if _FAT_HEADER.size + n * _FAT_ARCH.size > len(data):
        raise MachOError(f"fat header declares {n} architectures, more than the {len(data)}-byte file holds")
    out = []
    for k in range(n):
        cputype, cpusubtype, offset, size, align = _FAT_ARCH.unpack_from(data, _FAT_HEADER.size + k * _FAT_ARCH.size)
        arch = _arch_name(cputype)
        entry = {"cputype": cputype, "cpusubtype": cpusubtype, "offset": offset, "size": size, "align": align}
        if offset % (1 << align) or offset + size > len(data):
            raise MachOError(f"fat_arch {k} ({arch}): offset {offset} size {size} align 2^{align} "
                             f"is misaligned or overruns the {len(data)}-byte file")
        piece = data[offset:offset + size]
        if arch in CPU_TYPES:
            thin_header(piece, arch, what=f"fat_arch {k}")
        out.append((arch, entry, piece))
    return out

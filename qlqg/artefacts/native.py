"""Build the native FMUs: C99 + libm, no Python at run time, cross-compiled with zig.

Each native FMU is the twin of a pythonfmu FMU built from the same data: its
``modelDescription.xml`` is the twin's (variable names, value references, causality,
variability, units, start values, model structure) with the native capability flags, a
GUID of its own and the list of its C sources; the generated ``sources/fmu_data.h`` is
the variable table of that same description, plus, for a compensator, the design's
nonlinearity (the IRIDF table, or the LQG/LTR linear gain), its friction level ``T_c``
(what the tunable ``T_c_model`` is relative to) and whether it has integral action
(``design.json`` ``integral``: 5 gains, 7 states, the prefilter). The C is

* ``qlqg/fmi/fmi2_slave.c``: the FMI 2.0 co-simulation layer shared by all models, over
  ``qlqg/fmi/fmi_core.c`` (what the FMI 2.0 and 3.0 layers share: states, checks, FMU state);
* ``plant_fmu/plant_model.c`` or ``controller_fmu/controller_model.c``: the model's
  equations (the C twin of its ``model.py``), with ``plant_fmu/flow.c`` (exact flows);
* ``plant_fmu/plant_fmi.c`` or ``controller_fmu/controller_fmi.c``: the binding.

Binaries for the FMI 2.0 platforms ``linux64`` (glibc 2.17 and later), ``win64`` and
``darwin64`` are compiled by the zig C compiler from PyPI (``python -m ziglang cc``); the
``darwin64`` one is universal: zig's x86_64-macos and aarch64-macos slices merged into one
fat Mach-O by :mod:`qlqg.artefacts.macho` (zig does not merge them), so an arm64 host loads it.
:func:`compile_targets` compiles any list of (folder, zig target(s), suffix), e.g.
``aarch64-linux-gnu.2.17``, and is what every FMI version's build calls: each ``.c`` file
into an object cached by what it depends on (:mod:`qlqg.artefacts.objects`), then a link, so a
new design recompiles only the files that include its ``fmu_data.h``.
A build is atomic: the FMU is zipped to a temporary name beside the target and moved
into place only when complete.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from qlqg.artefacts import objects
from qlqg.cosim import zig_cc

__all__ = ["PLATFORMS", "PLATFORMS_FMI3", "ZIG_CC", "NativeBuildError", "build_native_fmu", "build_native",
           "fmu_data_header", "native_model_description", "compile_binary", "compile_targets", "zig_targets",
           "macho_arch", "write_fmu"]

_ROOT = Path(__file__).resolve().parents[2]
#: The zig C compiler of the ``ziglang`` package, with a cache of this environment's own
#: (:mod:`qlqg.cosim.zig_cc`).
ZIG_CC = zig_cc.CC
#: FMI 2.0 platform folder -> (zig target, or a tuple of macOS targets merged into one
#: universal Mach-O; shared-library suffix). FMI 2.0 has no aarch64 Linux folder.
PLATFORMS = {
    "linux64": ("x86_64-linux-gnu.2.17", ".so"),
    "win64": ("x86_64-windows-gnu", ".dll"),
    "darwin64": (("x86_64-macos", "aarch64-macos"), ".dylib"),
}
#: FMI 3.0 platform tuple -> (zig target, shared-library suffix): the binaries of the FMI 3.0
#: FMUs (:mod:`qlqg.artefacts.native_fmi3`).
PLATFORMS_FMI3 = {
    "x86_64-linux": ("x86_64-linux-gnu.2.17", ".so"),
    "x86_64-windows": ("x86_64-windows-gnu", ".dll"),
    "x86_64-darwin": ("x86_64-macos", ".dylib"),
    "aarch64-linux": ("aarch64-linux-gnu.2.17", ".so"),
    "aarch64-darwin": ("aarch64-macos", ".dylib"),
}
#: Flags of every build: strict C99, no FP contraction (the same numbers on every target),
#: only the fmi2 functions exported.
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra", "-pedantic")

_COMMON = ("qlqg/fmi/fmi2_slave.c", "qlqg/fmi/fmi_core.c", "qlqg/fmi/fmi_core.h", "qlqg/fmi/fmi2_model.h",
           "qlqg/fmi/fmi2Functions.h",
           "qlqg/fmi/fmi2FunctionTypes.h", "qlqg/fmi/fmi2TypesPlatform.h",
           "plant_fmu/flow.c", "plant_fmu/flow.h")
#: Model identifier -> (sources besides the common ones, description). The description is
#: completed by the servo the FMU carries (:func:`native_model_description`).
MODELS = {
    "Plant": (("plant_fmu/plant_model.c", "plant_fmu/plant_model.h", "plant_fmu/plant_fmi.c"),
              "Geared position servo (motor, compliant gearbox, load: the structure of the QLQG/LTR "
              "paper's section 3, Fig. 3) with real Coulomb "
              "stick-slip friction on the load: Eq. (36) with T_c*sgn(x2) in place of N_c*x2. Exact "
              "piecewise-linear stepping with located friction events; outputs have no direct "
              "feedthrough. Native build (C99 + libm, no Python at run time); C sources in sources/."),
    "Controller": (("controller_fmu/controller_model.c", "controller_fmu/controller_model.h",
                    "controller_fmu/controller_fmi.c"),
                   "Nonlinear QLQG/LTR compensator of a geared position servo with Coulomb friction on "
                   "the load (the QLQG/LTR method, Fig. 11, "
                   "Eq. 37-38): z' = N(z) z + B u + H (y - C z - r), u = -G z, where the friction row "
                   "carries the IRIDF function f(z2) (odd, piecewise linear, constant beyond the table) "
                   "in place of N_c*z2. The design's table, gains and model parameters are built in "
                   "(sources/fmu_data.h). Exact stepping with located crossings of the table's "
                   "breakpoints; no direct feedthrough. Native build (C99 + libm, no Python at run time)."),
    "ControllerLQG": (("controller_fmu/controller_model.c", "controller_fmu/controller_model.h",
                       "controller_fmu/controller_fmi.c"),
                      "Linear LQG/LTR compensator of a geared position servo with Coulomb friction on the "
                      "load (the QLQG/LTR method's baseline, section 4.1, "
                      "Fig. 4): z' = A z + B u + H (y - C z - r), u = -G z, with the Coulomb friction "
                      "modelled as the linear term linear_gain*z2. The design's gains and model parameters "
                      "are built in (sources/fmu_data.h). Exact zero-order-hold stepping; no direct "
                      "feedthrough. Native build (C99 + libm, no Python at run time)."),
    "ControllerPID": (("controller_fmu/pid_model.c", "controller_fmu/pid_model.h", "controller_fmu/pid_fmi.c"),
                      "PID position controller with Coulomb-friction feed-forward for a geared position servo "
                      "(the practitioner's baseline, design.pid): u = Kp e_b + Ki/s (r - y) + Kd s/(T_f s + 1) e_b + "
                      "T_ff sat(v_r/v_ff), e_b = b r - y (setpoint weight b), with v_r the velocity of the filtered command r/(T_r s + 1) (the "
                      "reference's velocity). The tuning is the parameters' start values. Exact stepping with "
                      "r and y held; no direct feedthrough. Native build (C99 + libm, no Python at run time)."),
}


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (compiler failure, bad twin or design); nothing is written."""


def _c_double(x):
    r = repr(float(x))
    if r in ("inf", "-inf", "nan"):
        raise NativeBuildError(f"non-finite number {r} in the FMU data")
    return r if any(ch in r for ch in ".e") else r + ".0"


def _c_string(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _variables(root):
    """(name, vr, type, causality, variability, start) of a model description, by value reference."""
    out = []
    for i, sv in enumerate(root.find("ModelVariables")):
        vr = int(sv.get("valueReference"))
        if vr != i:
            raise NativeBuildError(f"variable {sv.get('name')}: value reference {vr} is not its index {i}")
        typ = sv[0]
        if typ.tag == "Real":
            start = float(typ.get("start", "0"))
        elif typ.tag == "Boolean":
            start = 1.0 if typ.get("start", "false") in ("true", "1") else 0.0
        else:
            raise NativeBuildError(f"variable {sv.get('name')}: type {typ.tag} is not supported by the C layer")
        causality = sv.get("causality", "local")
        variability = sv.get("variability", "continuous")
        if causality not in ("parameter", "input", "output"):
            raise NativeBuildError(f"variable {sv.get('name')}: causality {causality} not supported")
        out.append((sv.get("name"), vr, typ.tag, causality, variability, start))
    return out


def fmu_data_header(root, identifier, guid, design=None):
    """The text of ``sources/fmu_data.h`` for a model description (and a compensator's design).

    Parameters
    ----------
    root : xml.etree.ElementTree.Element
        The native model description.
    identifier, guid : str
    design : dict, optional
        ``{"table": (x, f)}`` (QLQG/LTR) or ``{"linear_gain": g}`` (LQG/LTR), with
        ``"T_c"`` (the design's friction level, None if unknown: ``T_c_model`` then scales
        nothing) and ``"integral"`` (bool).
    """
    kinds = {"Real": "FMI_REAL", "Boolean": "FMI_BOOLEAN"}
    caus = {"parameter": "FMI_PARAMETER", "input": "FMI_INPUT", "output": "FMI_OUTPUT"}
    var = {"fixed": "FMI_FIXED", "tunable": "FMI_TUNABLE", "continuous": "FMI_CONTINUOUS",
           "discrete": "FMI_DISCRETE"}
    lines = ["/* Generated by qlqg/cosim/native.py from this FMU's modelDescription.xml (the variables of its",
             " * pythonfmu twin) and, for a compensator, its design.json. Do not edit. */",
             "#ifndef FMU_DATA_H", "#define FMU_DATA_H", "",
             f"#define FMU_MODEL_IDENTIFIER {_c_string(identifier)}",
             f"#define FMU_GUID {_c_string(guid)}", "",
             "/* name, value reference, type, causality, variability, start */",
             "#define FMU_VARIABLES { \\"]
    for name, vr, typ, c, v, start in _variables(root):
        if v not in var:
            raise NativeBuildError(f"variable {name}: variability {v} not supported")
        lines.append(f"    {{{_c_string(name)}, {vr}u, {kinds[typ]}, {caus[c]}, {var[v]}, {_c_double(start)}}}, \\")
    lines.append("}")
    if design is not None:
        lines.append("")
        if "table" in design:
            x, f = design["table"]
            lines += ["/* the IRIDF table of the QLQG/LTR design (design.json qlqg_ltr.nonlinearity) */",
                      f"#define DESIGN_TABLE_N {len(x)}",
                      "#define DESIGN_TABLE_X {" + ", ".join(map(_c_double, x)) + "}",
                      "#define DESIGN_TABLE_F {" + ", ".join(map(_c_double, f)) + "}",
                      "#define DESIGN_LINEAR_GAIN 0.0"]
        else:
            lines += ["/* the LQG/LTR design's linear friction model (design.json lqg_ltr.linear_gain) */",
                      "#define DESIGN_TABLE_N 0",
                      f"#define DESIGN_LINEAR_GAIN {_c_double(design['linear_gain'])}"]
        T_c = design.get("T_c")
        lines += ["/* the design's plant.T_c [N.m]: the friction model is scaled by T_c_model / T_c "
                  "(-1: unknown, no scaling) */",
                  f"#define DESIGN_T_C {_c_double(-1.0 if T_c is None else T_c)}",
                  "/* integral action (design.json integral): G, H of 5 entries, states z[1..7], "
                  "the parameter prefilter */",
                  f"#define DESIGN_INTEGRAL {1 if design.get('integral') else 0}"]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _start_values(root):
    """``{name: start}`` of the twin's Real parameters."""
    out = {}
    for sv in root.find("ModelVariables"):
        real = sv.find("Real")
        if sv.get("causality") == "parameter" and real is not None and real.get("start") is not None:
            out[sv.get("name")] = float(real.get("start"))
    return out


def native_model_description(twin_xml, identifier, sources, guid, servo=None):
    """The native FMU's description: its twin's with the native flags, GUID and SourceFiles.

    The FMU's ``description`` is :data:`MODELS`' text and the servo it carries: ``servo``
    (the design's ``plant`` parameters, for a compensator), else the twin's parameter start
    values (the plant's six; a compensator's five model parameters).
    """
    from plant_fmu.model import describe_servo

    root = ET.fromstring(twin_xml)
    cs = root.find("CoSimulation")
    if cs is None or cs.get("modelIdentifier") != identifier:
        raise NativeBuildError(f"the twin FMU is not a co-simulation FMU {identifier!r}")
    root.set("guid", guid)
    root.set("generationTool", "qlqg-servo qlqg.artefacts.native (C99, zig cc)")
    servo_text = describe_servo(_start_values(root) if servo is None else servo)
    which = "Start values: the servo" if identifier == "Plant" else "Designed for the servo"
    root.set("description", MODELS[identifier][1] + (f" {which} {servo_text}." if servo_text else ""))
    for key, value in (("needsExecutionTool", "false"), ("canHandleVariableCommunicationStepSize", "true"),
                       ("canInterpolateInputs", "false"), ("canBeInstantiatedOnlyOncePerProcess", "false"),
                       ("canGetAndSetFMUstate", "true"), ("canSerializeFMUstate", "true"),
                       ("canNotUseMemoryManagementFunctions", "true")):
        cs.set(key, value)
    for old in cs.findall("SourceFiles"):
        cs.remove(old)
    files = ET.SubElement(cs, "SourceFiles")
    for name in sources:
        if name.endswith(".c"):
            ET.SubElement(files, "File", name=name)
    ET.indent(root, space="\t")
    return root


def compile_binary(src_dir, out_path, target, cc=ZIG_CC, extra=()):
    """The command compiling the ``.c`` files of ``src_dir`` into a stripped shared library.

    ``target`` is a zig target (``PLATFORMS``), or None for the compiler's own platform
    (a system ``cc``).
    """
    src_dir = Path(src_dir)
    sources = sorted(str(p) for p in src_dir.glob("*.c"))
    cmd = [*cc, *(("-target", target) if target else ()), *CFLAGS, "-shared", "-s", f"-I{src_dir}", *sources,
           "-o", str(out_path), *extra]
    return cmd + objects.pic_flags(target) + objects.libm(target) + _link_flags(target, Path(out_path).name)


def _link_flags(target, name):
    """Linker flags of a target: a macOS dylib's install name is ``@rpath/<name>``, not the
    (temporary) path it was linked at, so the binary does not carry the build's folder."""
    return [f"-Wl,-install_name,@rpath/{name}"] if target and "-macos" in target else []


def _cached_binary(src_dir, zig_target, suffix, extra=()):
    """Where the binary of these sources for ``zig_target`` is kept (it may not be there yet).

    The key is everything the binary depends on: the bytes of every source (the generated
    ``fmu_data.h`` with the design's numbers included), the target, the flags, the compiler's
    version and the build recipe (:data:`qlqg.artefacts.objects.RECIPE`); so a rebuild of the
    same design costs a copy, not a compile (a ``qlqg run`` after ``qlqg build`` of the same
    design.json).
    """
    from importlib.metadata import version

    key = [objects.RECIPE, zig_target, suffix, list(CFLAGS), "-Werror", version("ziglang")]
    key += [list(extra)] if extra else []
    key += _link_flags(zig_target, "NAME")
    h = hashlib.sha256(json.dumps(key).encode())
    for p in sorted(Path(src_dir).iterdir()):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return zig_cc.cache_dir() / "fmu-binaries" / h.hexdigest() / f"binary{suffix}"


def _compile_and_link(src_dir, scratch, missing, cc, extra):
    """Build the binaries ``missing`` (``[(zig target, out, cached binary)]``): each ``.c`` file
    into an object (:mod:`qlqg.artefacts.objects`: from the cache, or compiled, all in
    parallel), then each binary's link (in parallel); keep the new objects and binaries."""
    if not missing:
        return
    flags = [*CFLAGS, "-Werror", *extra]
    compiler = objects.compiler_id(cc)
    digests = {p.name: objects.source_digest(src_dir, p.name) for p in sorted(Path(src_dir).glob("*.c"))}
    cache = zig_cc.cache_dir()
    pending, inputs = {}, []                     # pending: cached object -> (its build, the command)
    for i, (t, out, cached) in enumerate(missing):
        objs = {}
        for name, digest in digests.items():
            obj = objects.cached_object(cache, objects.object_key(src_dir, name, t, flags, compiler, digest))
            if obj not in pending and not obj.is_file():
                built = scratch / f"obj-{i}-{name}.o"
                pending[obj] = (built, objects.compile_object(cc, src_dir, name, built, t, flags))
            objs[name] = pending[obj][0] if obj in pending else obj
        inputs.append(objs)
    _run_all([cmd for _, cmd in pending.values()])
    for obj, (built, _) in pending.items():
        objects.store(built, obj)
    links = [objects.link_binary(cc, objects.link_inputs(objs, scratch / f"link-{i}"), out, t, flags,
                                 _link_flags(t, out.name))
             for i, ((t, out, _), objs) in enumerate(zip(missing, inputs))]
    _run_all(links)
    for t, out, cached in missing:
        objects.store(out, cached)


def _run_all(cmds):
    """Run compiler commands in parallel; raise NativeBuildError naming the first failure."""
    procs = []
    errors = []
    try:
        for cmd in cmds:
            # a session of its own: the compiler's own children (zig's clang) are ended with it
            procs.append((cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                                start_new_session=True)))
        for cmd, p in procs:
            out, err = p.communicate()
            if p.returncode:
                errors.append(f"{' '.join(cmd)}\n{err or out}")
    except BaseException:
        # Ctrl-C or SIGTERM: end the compilers before the caller removes the folder they write to
        # (a compiler still running would write into it after its removal, leaving it behind).
        for _, p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for _, p in procs:
            p.wait()
        raise
    if errors:
        raise NativeBuildError("compiling the native FMU failed:\n" + "\n".join(errors))


def zig_targets(spec):
    """The zig targets of a platform entry's first field: a target or a tuple of them."""
    targets = (spec,) if isinstance(spec, str) else tuple(spec) if isinstance(spec, (tuple, list)) else ()
    if not targets or not all(isinstance(t, str) and t for t in targets):
        raise NativeBuildError(f"bad zig target(s) {spec!r}: a target name or a non-empty tuple of them")
    return targets


def macho_arch(zig_target):
    """The Mach-O architecture (:data:`qlqg.artefacts.macho.CPU_TYPES`) of a macOS zig target."""
    from qlqg.artefacts.macho import CPU_TYPES

    cpu, _, os_name = zig_target.partition("-")
    arch = {"x86_64": "x86_64", "aarch64": "arm64"}.get(cpu)
    if not os_name.startswith("macos") or arch not in CPU_TYPES:
        raise NativeBuildError(f"zig target {zig_target!r} is not x86_64-macos or aarch64-macos: only macOS "
                               f"slices merge into one universal binary")
    return arch


def compile_targets(src_dir, out_dir, ident, targets, cc=ZIG_CC, extra=()):
    """Compile the C sources of ``src_dir`` for each platform of ``targets``; return the binaries.

    Parameters
    ----------
    src_dir : path-like
        The FMU's ``sources/`` (every ``.c`` file in it is compiled).
    out_dir : path-like
        Where the platform folders go: ``out_dir/<folder>/<ident><suffix>``.
    ident : str
        The model identifier (the binary's name).
    targets : iterable of (folder, zig target or tuple of macOS zig targets, suffix)
        E.g. ``[(f, *PLATFORMS[f]) for f in PLATFORMS]``, or FMI 3.0 entries such as
        ``("aarch64-linux", "aarch64-linux-gnu.2.17", ".so")``. A folder of several targets
        gets one universal Mach-O of their slices (:func:`qlqg.artefacts.macho.fat_macho`).
    cc : sequence of str
        The compiler command (zig's by default).
    extra : sequence of str
        Flags added to every compile (and to the cache key).

    Every (target, sources) binary is kept in the cache (:func:`_cached_binary`), a slice
    of a universal binary too, so a rebuild of the same sources costs copies and a merge;
    the compiles that remain run in parallel. Nothing but the binaries is left in
    ``out_dir`` (zig's import libraries and pdbs are dropped).

    Returns
    -------
    dict
        folder -> path of its binary.

    Raises
    ------
    NativeBuildError
        A compiler failure (naming the command), a bad target entry, a folder given twice,
        or slices that do not merge (:class:`qlqg.artefacts.macho.MachOError`'s message).
    """
    from qlqg.artefacts.macho import MachOError, fat_macho

    src_dir, out_dir = Path(src_dir), Path(out_dir)
    plan = []
    for entry in targets:
        try:
            folder, spec, suffix = entry
        except (TypeError, ValueError):
            raise NativeBuildError(f"bad platform entry {entry!r}: expected (folder, zig target(s), suffix)") from None
        if any(folder == f for f, _, _ in plan):
            raise NativeBuildError(f"platform folder {folder!r} given twice")
        ts = zig_targets(spec)
        for t in ts if len(ts) > 1 else ():
            macho_arch(t)                          # only macOS slices merge: refuse before compiling
        plan.append((folder, ts, suffix))
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {}
    with tempfile.TemporaryDirectory(prefix=".slices-", dir=out_dir) as scratch:
        scratch = Path(scratch)
        missing, slices = [], {}
        for folder, ts, suffix in plan:
            for t in ts:
                if (t, suffix) in slices:
                    continue
                out = scratch / f"{len(slices)}-{t}" / f"{ident}{suffix}"
                out.parent.mkdir()
                slices[t, suffix] = out
                cached = _cached_binary(src_dir, t, suffix, extra)
                if cached.is_file():               # the same sources, flags and compiler: the same binary
                    shutil.copyfile(cached, out)
                    continue
                missing.append((t, out, cached))
        _compile_and_link(src_dir, scratch, missing, cc, extra)
        for folder, ts, suffix in plan:
            final = out_dir / folder / f"{ident}{suffix}"
            final.parent.mkdir(parents=True, exist_ok=True)
            if len(ts) == 1:
                shutil.copyfile(slices[ts[0], suffix], final)
            else:
                try:
                    final.write_bytes(fat_macho([(macho_arch(t), slices[t, suffix].read_bytes()) for t in ts]))
                except MachOError as exc:
                    raise NativeBuildError(f"{folder}: merging the slices of {', '.join(ts)}: {exc}") from None
            result[folder] = final
    return result


#: The design a compensator was built from, as in its pythonfmu twin (``qlqg.cosim.stability`` reads it).
DESIGN_RESOURCE = "resources/design.json"


def _twin_description(twin_fmu):
    with zipfile.ZipFile(twin_fmu) as zf:
        return zf.read("modelDescription.xml")


def _twin_design(twin_fmu):
    """The twin's ``resources/design.json`` (bytes), or None (the plant has none)."""
    with zipfile.ZipFile(twin_fmu) as zf:
        return zf.read(DESIGN_RESOURCE) if DESIGN_RESOURCE in zf.namelist() else None


def _twin_pid_plant(twin_fmu):
    """The servo the PID twin was tuned for (its ``resources/pid.json`` ``plant``), or None."""
    with zipfile.ZipFile(twin_fmu) as zf:
        if "resources/pid.json" not in zf.namelist():
            return None
        plant = json.loads(zf.read("resources/pid.json")).get("plant")
    return plant if isinstance(plant, dict) else None


def write_fmu(target, root, src, binaries, design=None):
    """Zip an FMU into ``target``, atomically: ``root`` as modelDescription.xml, the files of ``src``
    as sources/, each binary (``.../<platform>/<file>``) under binaries/, and ``design`` (bytes, or
    None) as resources/design.json; checked before it replaces ``target``.

    The binaries are stored, not deflated: a host unzips the binary at every load, and inflating it
    took a tenth of the set-up of a native run (for ~150 KB more .fmu). The design is data only, not
    read at run time: for tools (the master's step check). Shared by the native FMI 2.0 and 3.0
    builds and the firmware FMUs.
    """
    src, target = Path(src), Path(target)
    zpath = src.parent / f".{target.name}.zip"
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml",
                    b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8"))
        for p in sorted(src.iterdir()):
            zf.write(p, f"sources/{p.name}")
        for out in binaries:
            zf.write(out, f"binaries/{out.parent.name}/{out.name}", compress_type=zipfile.ZIP_STORED)
        if design is not None:
            zf.writestr(DESIGN_RESOURCE, design)
    with zipfile.ZipFile(zpath) as zf:
        if zf.testzip() is not None:
            raise NativeBuildError(f"{zpath} is corrupt")
    os.replace(zpath, target)


def build_native_fmu(twin_fmu, dest_dir, design=None, platforms=None):
    """Build the native twin of a pythonfmu FMU into ``dest_dir``; return its path.

    Parameters
    ----------
    twin_fmu : path-like
        The pythonfmu FMU (``Plant.fmu``, ``Controller.fmu`` or ``ControllerLQG.fmu``) whose
        interface the native FMU takes over.
    dest_dir : path-like
        Output directory (created if needed).
    design : dict, optional
        The parsed design.json; required for the compensators (their nonlinearity).
    platforms : iterable of str, optional
        FMI platform folders to compile for (default: all of ``PLATFORMS``).

    Raises
    ------
    NativeBuildError
        A compiler failure, an unknown model or a missing design; nothing is written then.
    """
    platforms = tuple(PLATFORMS) if platforms is None else tuple(platforms)
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        raise NativeBuildError(f"unknown platform(s) {unknown}; known: {sorted(PLATFORMS)}")
    xml = _twin_description(twin_fmu)
    twin_design = _twin_design(twin_fmu)
    ident = ET.fromstring(xml).find("CoSimulation").get("modelIdentifier")
    if ident not in MODELS:
        raise NativeBuildError(f"no native model for FMU {ident!r} (known: {sorted(MODELS)})")
    files = _COMMON + MODELS[ident][0]
    data = None
    if ident not in ("Plant", "ControllerPID"):     # the PID's tuning is its start values
        if design is None:
            raise NativeBuildError(f"{ident}: the design is needed (its nonlinearity is built in)")
        from controller_fmu.model import design_parts

        try:
            parts = design_parts(design, "qlqg" if ident == "Controller" else "lqg")
        except ValueError as exc:
            raise NativeBuildError(f"{ident}: {exc}") from None
        if ident == "Controller":
            nl = design["qlqg_ltr"]["nonlinearity"]
            data = {"table": (list(nl["x"]), list(nl["f"]))}
        else:
            data = {"linear_gain": float(design["lqg_ltr"]["linear_gain"])}
        data.update(T_c=parts["T_c"], integral=parts["prefilter"] is not None)
    names = [Path(f).name for f in files] + ["fmu_data.h"]
    # the GUID names the interface, the data and the sources: a new build of other data differs
    # the GUID names the interface and the numbers, not the build: the twin's own GUID and its
    # build time are left out, so a rebuild of the same design has the same GUID and binaries
    # (and takes them from the cache, _cached_binary)
    h = hashlib.sha256(re.sub(rb'\s(guid|generationDateAndTime)="[^"]*"', b"", xml)
                       + json.dumps(data, sort_keys=True).encode())
    for f in files:
        h.update((_ROOT / f).read_bytes())
    guid = "{" + str(uuid.UUID(h.hexdigest()[:32])) + "}"
    servo = (design or {}).get("plant") if ident != "Plant" else None
    if ident == "ControllerPID":
        servo = _twin_pid_plant(twin_fmu)
    servo = servo if isinstance(servo, dict) else None
    root = native_model_description(xml, ident, names, guid, servo=servo)
    header = fmu_data_header(root, ident, guid, data)
    sources = {Path(f).name: (_ROOT / f).read_bytes() for f in files}
    sources["fmu_data.h"] = header.encode("utf-8")
    return package_fmu(dest_dir, ident, "native", sources, platforms, root, twin_design)


def package_fmu(dest_dir, ident, prefix, sources, platforms, root, design=None, *, table=PLATFORMS, late=None):
    """Compile ``sources`` (file name -> bytes, written in that order) for ``platforms`` (folders
    of ``table``) and zip them, the binaries and the model description ``root`` into
    ``dest_dir/<ident>.fmu``; ``late`` (name -> bytes) joins ``sources/`` after the compile.

    The work is done in a temporary directory beside the target (``.<prefix>-<ident>-*``), so a
    failed compile leaves nothing behind; returns the target's path.
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    target = dest_dir / f"{ident}.fmu"
    with tempfile.TemporaryDirectory(prefix=f".{prefix}-{ident}-", dir=dest_dir) as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
        binaries = compile_targets(src, tmp / "binaries", ident, [(p, *table[p]) for p in platforms])
        outs = [binaries[p] for p in platforms]
        for name, data in (late or {}).items():
            (src / name).write_bytes(data)
        write_fmu(target, root, src, outs, design)
    return target


def build_native(twins, dest_dir, design):
    """Build the native twins of the FMUs ``twins`` (paths) into ``dest_dir``; all or nothing.

    Returns
    -------
    dict
        model identifier -> path of the native FMU.
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    with tempfile.TemporaryDirectory(prefix=".native-", dir=dest_dir) as fresh:
        built = [build_native_fmu(t, fresh, design) for t in twins]
        for p in built:                     # all built: move them into place
            out[p.stem] = dest_dir / p.name
            os.replace(p, out[p.stem])
    return out

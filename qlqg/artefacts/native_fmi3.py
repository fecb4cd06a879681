"""Build the FMI 3.0 co-simulation FMUs (``fmi3/`` of ``qlqg build``) from the native FMI 2.0 ones.

An FMI 3.0 FMU is made from its FMI 2.0 native twin (``native/<Name>.fmu``,
:mod:`qlqg.artefacts.native`): the same C model, binding and generated ``fmu_data.h``
(variables, design numbers), compiled with the FMI 3.0 layer
``qlqg/fmi/fmi3_slave.c`` in place of ``fmi2_slave.c`` (both over the shared
``qlqg/fmi/fmi_core.c``, which the twin's ``sources/`` already carries), so both FMUs
compute with the same code. Its ``modelDescription.xml`` is the twin's translated to FMI 3.0
by the rule the C layer applies to the variable table:

* value reference 0 is the independent variable ``time``;
* consecutive scalars ``base[1]``, ..., ``base[n]`` of one type, causality and
  variability (a compensator's gains ``G``, ``H`` and state ``z``) become the
  one-dimensional ``Float64`` array ``base`` with ``<Dimension start="n"/>``, its start
  values listed in order; every other scalar stays a scalar; group k of the table (in
  order) has value reference k + 1. FMI 3.0 gives a variable one unit: an array whose
  entries have different units (G, H, z) declares none, and its description lists each
  entry's FMI 2.0 unit and description (:func:`array_description`);
* ``Real`` becomes ``Float64``, ``Boolean`` stays ``Boolean``; names, units, start
  values, causality, variability and descriptions are the twin's;
* ``ModelStructure``: an ``Output`` and an ``InitialUnknown`` per output variable, with
  the twin's dependencies mapped to the FMI 3.0 value references (none: no feedthrough).

The instantiation token is the twin's GUID hashed with the FMI 3.0 sources (so a
state or a token of one never passes for the other), written as ``FMU_GUID`` into the
FMU's own ``fmu_data.h``. ``sources/buildDescription.xml`` lists the C files.
Binaries for :data:`qlqg.artefacts.native.PLATFORMS_FMI3`; a build is atomic (all FMUs or none).
"""
from __future__ import annotations

import hashlib
import os
import re
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from qlqg.artefacts import native

__all__ = ["FMI3_LAYER", "array_description", "build_fmi3", "build_fmi3_fmu", "fmi3_model_description",
           "build_description", "groups"]

_ROOT = Path(__file__).resolve().parents[2]
#: The FMI 3.0 layer's files, replacing the FMI 2.0 layer's in ``sources/`` (``fmi_core.c``/``.h``, shared by
#: both layers, stay).
FMI3_LAYER = ("qlqg/fmi/fmi3_slave.c", "qlqg/fmi/fmi3Functions.h", "qlqg/fmi/fmi3FunctionTypes.h",
              "qlqg/fmi/fmi3PlatformTypes.h")
_FMI2_LAYER = {"fmi2_slave.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"}
_ELEMENT = re.compile(r"^(.+)\[([1-9][0-9]*)\]$")
#: FMI 3.0 co-simulation capabilities (no event mode, early return or intermediate update).
_CAPABILITIES = (("needsExecutionTool", "false"), ("canBeInstantiatedOnlyOncePerProcess", "false"),
                 ("canGetAndSetFMUState", "true"), ("canSerializeFMUState", "true"),
                 ("providesDirectionalDerivatives", "false"), ("providesAdjointDerivatives", "false"),
                 ("canHandleVariableCommunicationStepSize", "true"), ("maxOutputDerivativeOrder", "0"),
                 ("providesIntermediateUpdate", "false"), ("canReturnEarlyAfterIntermediateUpdate", "false"),
                 ("hasEventMode", "false"))


def _key(sv):
    typ = sv[0]
    return typ.tag, sv.get("causality", "local"), sv.get("variability", "continuous")


def groups(variables):
    """The FMI 3.0 variables of an FMI 2.0 ``ModelVariables`` list: ``[(name, [scalars], is_array)]``.

    The rule of ``qlqg/fmi/fmi3_slave.c`` (``make_groups``): a run ``base[1]``..``base[n]``
    of one type, causality and variability is the array ``base``.
    """
    out, i = [], 0
    while i < len(variables):
        m = _ELEMENT.match(variables[i].get("name"))
        j = i + 1
        if m and m.group(2) == "1":
            while j < len(variables):
                mj = _ELEMENT.match(variables[j].get("name"))
                if not (mj and mj.group(1) == m.group(1) and int(mj.group(2)) == j - i + 1
                        and _key(variables[j]) == _key(variables[i])):
                    break
                j += 1
            out.append((m.group(1), variables[i:j], True))
        else:
            out.append((variables[i].get("name"), variables[i:i + 1], False))
        i = j
    return out


def array_description(name, scalars):
    """The description of the array ``name`` made of the FMI 2.0 ``scalars``: every element's own
    description and unit, in order (FMI 3.0 declares one unit per variable, and the entries of G,
    H and z have different units)."""
    parts = []
    for i, sv in enumerate(scalars, start=1):
        unit = sv[0].get("unit")
        parts.append(f"{name}[{i}]" + (f" [{unit}]" if unit else "") + f": {sv.get('description') or ''}".rstrip())
    return f"{len(scalars)} entries. " + " | ".join(parts)


def _start(sv):
    typ = sv[0]
    return typ.get("start")


def fmi3_model_description(twin, token):
    """The FMI 3.0 ``modelDescription.xml`` root of the native FMI 2.0 description ``twin``.

    Parameters
    ----------
    twin : xml.etree.ElementTree.Element
        The FMI 2.0 native FMU's description (:func:`qlqg.artefacts.native.native_model_description`).
    token : str
        The instantiation token.
    """
    if twin.get("fmiVersion") != "2.0" or twin.find("CoSimulation") is None:
        raise native.NativeBuildError("the twin is not an FMI 2.0 co-simulation description")
    cs2 = twin.find("CoSimulation")
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    for key in ("modelName", "description", "author", "version", "copyright", "license", "generationTool",
                "generationDateAndTime", "variableNamingConvention"):
        if twin.get(key) is not None:
            root.set(key, twin.get(key))
    root.set("instantiationToken", token)
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=cs2.get("modelIdentifier"))
    for key, value in _CAPABILITIES:
        cs.set(key, value)
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        old = twin.find(tag)
        if old is not None:
            root.append(old)
    for cat in root.iter("Category"):          # "messages with fmi2Error status" -> fmi3Error
        if cat.get("description"):
            cat.set("description", cat.get("description").replace("fmi2", "fmi3"))
    if twin.find("TypeDefinitions") is not None:
        raise native.NativeBuildError("TypeDefinitions are not translated to FMI 3.0")
    variables = list(twin.find("ModelVariables"))
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", name="time", valueReference="0", causality="independent",
                  variability="continuous", description="Simulation time")
    vr3 = {}                 # FMI 2.0 index (1-based) -> FMI 3.0 value reference
    outputs = []
    for k, (name, scalars, is_array) in enumerate(groups(variables), start=1):
        first = scalars[0]
        typ = first[0]
        if typ.tag not in ("Real", "Boolean"):
            raise native.NativeBuildError(f"variable {first.get('name')}: type {typ.tag} is not supported")
        el = ET.SubElement(mv, "Float64" if typ.tag == "Real" else "Boolean", name=name, valueReference=str(k))
        desc = array_description(name, scalars) if is_array else first.get("description")
        if desc:
            el.set("description", desc)
        for key in ("causality", "variability", "initial"):
            if first.get(key) is not None:
                el.set(key, first.get(key))
        for key in ("declaredType", "quantity", "unit", "displayUnit", "min", "max", "nominal"):
            values = {sv[0].get(key) for sv in scalars}
            if key in ("unit", "displayUnit") and len(values) > 1:
                continue                      # mixed units: in the description (array_description)
            if len(values) > 1:
                raise native.NativeBuildError(f"array {name}: its elements differ in {key} ({sorted(map(str, values))})")
            if typ.get(key) is not None:
                el.set(key, typ.get(key))
        starts = [_start(sv) for sv in scalars]
        if any(s is not None for s in starts):
            if any(s is None for s in starts):
                raise native.NativeBuildError(f"array {name}: some elements have no start value")
            el.set("start", " ".join(starts))
        if is_array:
            ET.SubElement(el, "Dimension", start=str(len(scalars)))
        for sv in scalars:
            vr3[variables.index(sv) + 1] = k
        if first.get("causality") == "output":
            outputs.append(k)
    ms2 = twin.find("ModelStructure")

    def deps(unknown):
        d = unknown.get("dependencies")
        if d is None:
            return None
        return sorted({vr3[int(i)] for i in d.split()})

    out_deps, init_deps = {}, {}
    for tag, table in (("Outputs", out_deps), ("InitialUnknowns", init_deps)):
        for u in (ms2.find(tag) if ms2 is not None and ms2.find(tag) is not None else ()):
            k, d = vr3[int(u.get("index"))], deps(u)
            if k in table and table[k] != d:
                raise native.NativeBuildError(f"the elements of variable {k} differ in their {tag} dependencies")
            table[k] = d
    if sorted(out_deps) != outputs:
        raise native.NativeBuildError(f"the twin's Outputs {sorted(out_deps)} are not its outputs {outputs}")
    ms = ET.SubElement(root, "ModelStructure")
    for tag, table in (("Output", out_deps), ("InitialUnknown", init_deps)):
        for k in sorted(table):
            el = ET.SubElement(ms, tag, valueReference=str(k))
            if table[k] is not None:
                el.set("dependencies", " ".join(map(str, table[k])))
    ET.indent(root, space="\t")
    return root


def build_description(identifier, sources):
    """``sources/buildDescription.xml`` (FMI 3.0): one C99 configuration of ``sources`` (file names), libm."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier,
                       description="C99 (no Python at run time); build with -std=c99 -ffp-contract=off "
                                   "-fvisibility=hidden as a shared library linked with libm")
    fs = ET.SubElement(bc, "SourceFileSet", language="C99", compilerOptions="-ffp-contract=off")
    for name in sources:
        if name.endswith(".c"):
            ET.SubElement(fs, "SourceFile", name=name)
    ET.SubElement(fs, "IncludeDirectory", name=".")
    ET.SubElement(bc, "Library", name="m", external="true", description="the C math library (libm)")
    ET.indent(root, space="\t")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _token(twin_guid, layer_bytes):
    h = hashlib.sha256(b"FMI 3.0\0" + twin_guid.encode() + b"\0" + layer_bytes)
    return "{" + str(uuid.UUID(h.hexdigest()[:32])) + "}"


def build_fmi3_fmu(native_fmu, dest_dir, platforms=None):
    """Build the FMI 3.0 FMU of a native FMI 2.0 FMU (``native/<Name>.fmu``) into ``dest_dir``.

    Parameters
    ----------
    native_fmu : path-like
        The FMI 2.0 native FMU (:func:`qlqg.artefacts.native.build_native_fmu`).
    dest_dir : path-like
        Output directory (created if needed).
    platforms : iterable of str, optional
        FMI 3.0 platform tuples (default: all of :data:`qlqg.artefacts.native.PLATFORMS_FMI3`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    NativeBuildError
        A compiler failure, an unknown platform, or a twin that cannot be translated;
        nothing is written then.
    """
    table = native.PLATFORMS_FMI3
    platforms = tuple(table) if platforms is None else tuple(platforms)
    unknown = [p for p in platforms if p not in table]
    if unknown:
        raise native.NativeBuildError(f"unknown FMI 3.0 platform(s) {unknown}; known: {sorted(table)}")
    with zipfile.ZipFile(native_fmu) as zf:
        twin = ET.fromstring(zf.read("modelDescription.xml"))
        twin_sources = {n[len("sources/"):]: zf.read(n) for n in zf.namelist()
                        if n.startswith("sources/") and not n.endswith("/")}
        design = zf.read(native.DESIGN_RESOURCE) if native.DESIGN_RESOURCE in zf.namelist() else None
    ident = twin.find("CoSimulation").get("modelIdentifier")
    layer = {Path(f).name: (_ROOT / f).read_bytes() for f in FMI3_LAYER}
    token = _token(twin.get("guid"), b"".join(layer[k] for k in sorted(layer)))
    root = fmi3_model_description(twin, token)
    header = twin_sources.get("fmu_data.h", b"").decode("utf-8")
    guid_line = f'#define FMU_GUID "{twin.get("guid")}"'
    if guid_line not in header:
        raise native.NativeBuildError(f"{native_fmu}: sources/fmu_data.h does not define the twin's GUID")
    files = {n: b for n, b in twin_sources.items() if n not in _FMI2_LAYER}
    files.update(layer)
    files["fmu_data.h"] = header.replace(guid_line, f'#define FMU_GUID "{token}"  /* the instantiationToken */'
                                         ).encode("utf-8")
    return native.package_fmu(dest_dir, ident, "fmi3", files, platforms, root, design, table=table,
                              late={"buildDescription.xml": build_description(ident, sorted(files))})


def build_fmi3(native_fmus, dest_dir, platforms=None):
    """The FMI 3.0 FMUs of the native FMUs ``native_fmus`` (paths) into ``dest_dir``; all or nothing.

    Returns
    -------
    dict
        model identifier -> path of the FMI 3.0 FMU.
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    with tempfile.TemporaryDirectory(prefix=".fmi3-", dir=dest_dir) as fresh:
        built = [build_fmi3_fmu(p, fresh, platforms) for p in native_fmus]
        for p in built:
            out[p.stem] = dest_dir / p.name
            os.replace(p, out[p.stem])
    return out

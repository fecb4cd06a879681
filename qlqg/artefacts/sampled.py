"""The drive's firmware as an FMU: the exported sampled compensator in an FMI 2.0 co-simulation FMU.

``qlqg build --sample-time TS`` writes ``sampled/ControllerSampled.fmu`` (QLQG/LTR) and
``sampled/ControllerLQGSampled.fmu`` (LQG/LTR): native (C99, no Python at run time), built
by zig for the platforms of :mod:`qlqg.artefacts.native` from the C that ``qlqg export --format c``
writes (:mod:`qlqg.artefacts.c_export`, double precision) and ``controller_fmu/sampled_fmi.c``.
Its ``fmi2DoStep`` over ``h = k TS`` runs ``qlqg_step`` k times with ``r`` and ``y`` held,
so a HIL or vECU tool runs the drive's own computation; another ``h`` is refused (fmi2Error,
with the reason). ``u`` after a step is the torque of its last sample, computed from the
inputs at its start: coupled at ``h = TS`` the loop has the one sample of computation delay
of firmware that applies a torque at the next interrupt.

The interface is the compensator FMU's ``r``, ``y``, ``u`` and ``z[1..n]`` (names, units and
descriptions from the pythonfmu twin), with discrete outputs and the built-in
``sample_time`` (and ``u_max``) as fixed parameters that refuse another value.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

from qlqg.artefacts import native
from qlqg.artefacts.c_export import HEADER, SOURCE, c_sources, sampled_compensator

__all__ = ["SAMPLED", "SAMPLED_DIR", "build_sampled", "build_sampled_fmu"]

#: Folder of the sampled FMUs in a build.
SAMPLED_DIR = "sampled"
#: Compensator kind -> (model identifier, pythonfmu twin's file name, label).
SAMPLED = {"qlqg": ("ControllerSampled", "Controller.fmu", "QLQG/LTR"),
           "lqg": ("ControllerLQGSampled", "ControllerLQG.fmu", "LQG/LTR")}
_COMMON = ("qlqg/fmi/fmi2_slave.c", "qlqg/fmi/fmi_core.c", "qlqg/fmi/fmi_core.h", "qlqg/fmi/fmi2_model.h",
           "qlqg/fmi/fmi2Functions.h", "qlqg/fmi/fmi2FunctionTypes.h", "qlqg/fmi/fmi2TypesPlatform.h",
           "controller_fmu/sampled_fmi.c")
_ROOT = Path(__file__).resolve().parents[2]
#: SI base-unit exponents of the units this FMU may add to its twin's.
_BASE_UNITS = {"s": {"s": "1"}, "N.m": {"kg": "1", "m": "2", "s": "-2"}}


def _description(twin_xml, ident, sc, label, guid, sources):
    """The sampled FMU's model description, from the compensator twin's ``r``, ``y``, ``u``, ``z[i]``."""
    twin = ET.fromstring(twin_xml)
    keep = {"r", "y", "u", *(f"z[{i + 1}]" for i in range(sc.n))}
    twin_vars = {sv.get("name"): sv for sv in twin.find("ModelVariables")}
    missing = sorted(keep - set(twin_vars))
    if missing:
        raise native.NativeBuildError(f"{ident}: the compensator FMU has no variable(s) {missing}")
    limit = (f" The torque is limited to u_max = {sc.u_max:g} N.m, with anti-windup (the observer "
             "takes the torque the motor gets" + (", the integrator holds)." if sc.prefilter else ").")
             if sc.u_max is not None else "")
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": ident, "guid": guid,
        "description": (f"The {label} compensator{' with integral action' if sc.prefilter else ''} as the "
                        f"drive's firmware sampled at TS = {sc.TS:g} s (qlqg export --format c): each "
                        "sample the exact zero-order-hold map of the friction model's segment at its "
                        "start (sources/qlqg_compensator.c). fmi2DoStep over h = k TS runs the "
                        "firmware's step k times with r and y held; another h is refused. u after a "
                        "step is the torque of its last sample (one sample of computation delay when "
                        f"coupled at h = TS). Native build (C99, no Python at run time).{limit}"),
        "generationTool": "qlqg-servo qlqg.artefacts.sampled (C99, zig cc)",
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    for key in ("license", "version", "author", "copyright"):
        if twin.get(key):
            root.set(key, twin.get(key))
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": ident, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "canNotUseMemoryManagementFunctions": "true"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in sources:
        if name.endswith(".c"):
            ET.SubElement(files, "File", name=name)
    units = ET.SubElement(root, "UnitDefinitions")      # the twin's, those used here, and "s"
    twin_units = {u.get("name"): u for u in twin.iterfind("UnitDefinitions/Unit")}
    used = {twin_vars[name][0].get("unit") for name in keep} | {"s"} | ({"N.m"} if sc.u_max is not None else set())
    for name in sorted(u for u in used if u):
        if name in twin_units:
            units.append(twin_units[name])
        else:
            ET.SubElement(ET.SubElement(units, "Unit", name=name), "BaseUnit", _BASE_UNITS[name])
    if twin.find("LogCategories") is not None:
        root.append(twin.find("LogCategories"))
    de = twin.find("DefaultExperiment")
    stop = "2.0" if de is None else de.get("stopTime", "2.0")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=stop, stepSize=repr(sc.TS))
    mv = ET.SubElement(root, "ModelVariables")

    def add(name, causality, variability, description, unit, start=None):
        sv = ET.SubElement(mv, "ScalarVariable", name=name, valueReference=str(len(mv)), description=description,
                           causality=causality, variability=variability)
        real = ET.SubElement(sv, "Real")
        if start is not None:
            real.set("start", repr(float(start)))
        if unit:
            real.set("unit", unit)

    for name in ("r", "y"):
        t = twin_vars[name]
        add(name, "input", "continuous", t.get("description"), t[0].get("unit"), 0.0)
    outputs = ["u", *(f"z[{i + 1}]" for i in range(sc.n))]
    for name in outputs:
        t = twin_vars[name]
        text = (t.get("description") or name).replace("at the end of the last step", "after the last sample")
        add(name, "output", "discrete", text, t[0].get("unit"))
    add("sample_time", "parameter", "fixed", "The firmware's sample time TS, built in (its tables are "
        "computed for it); another value is refused", "s", sc.TS)
    if sc.u_max is not None:
        add("u_max", "parameter", "fixed", "The firmware's torque limit, built in; another value is refused",
            "N.m", sc.u_max)
    ms = ET.SubElement(root, "ModelStructure")
    index = {sv.get("name"): str(i + 1) for i, sv in enumerate(mv)}
    for tag in ("Outputs", "InitialUnknowns"):
        node = ET.SubElement(ms, tag)
        for name in outputs:
            ET.SubElement(node, "Unknown", {"index": index[name], "dependencies": ""})
    ET.indent(root, space="\t")
    return root


def build_sampled_fmu(design, kind, TS, twin_fmu, dest_dir, u_max=None, platforms=None):
    """Build the sampled compensator FMU of ``kind`` ("qlqg" or "lqg") into ``dest_dir``; its path.

    ``design`` is the parsed design.json, ``twin_fmu`` the compensator's pythonfmu FMU (its
    interface's texts). Raises ValueError for a bad TS or u_max and NativeBuildError for a
    failed build; nothing is written then.
    """
    platforms = tuple(native.PLATFORMS) if platforms is None else tuple(platforms)
    ident, _, label = SAMPLED[kind]
    sc = sampled_compensator(design, kind, TS, u_max)
    header, source = c_sources(sc, precision="double", label=label)
    twin_xml = native._twin_description(twin_fmu)
    names = [Path(f).name for f in _COMMON] + [HEADER, SOURCE, "fmu_data.h"]
    h = hashlib.sha256((header + source).encode() + json.dumps([ident, sc.TS, sc.u_max]).encode())
    for f in _COMMON:
        h.update((_ROOT / f).read_bytes())
    guid = "{" + str(uuid.UUID(h.hexdigest()[:32])) + "}"
    root = _description(twin_xml, ident, sc, label, guid, names)
    data = native.fmu_data_header(root, ident, guid)
    sources = {Path(f).name: (_ROOT / f).read_bytes() for f in _COMMON}
    sources.update({HEADER: header.encode("utf-8"), SOURCE: source.encode("utf-8"),
                    "fmu_data.h": data.encode("utf-8")})
    # the design: data for tools (the master's step check), not read at run time
    return native.package_fmu(dest_dir, ident, "sampled", sources, platforms, root,
                              native._twin_design(twin_fmu))


def build_sampled(design, TS, twins, dest_dir, u_max=None):
    """Both sampled FMUs into ``dest_dir``, all or nothing; ``twins``: kind -> pythonfmu FMU path.

    Returns model identifier -> path.
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    with tempfile.TemporaryDirectory(prefix=".sampled-", dir=dest_dir) as fresh:
        built = [build_sampled_fmu(design, kind, TS, twins[kind], fresh, u_max) for kind in SAMPLED]
        for p in built:
            out[p.stem] = dest_dir / p.name
            os.replace(p, out[p.stem])
    return out

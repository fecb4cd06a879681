"""The SSP 1.0 archive of a system: writing, validating and reading ``SystemStructure.ssd`` + ``resources/*.fmu``.

This module writes a :class:`qlqg.cosim.system.SystemDescription` as an SSP 1.0
archive (``SystemStructure.ssd`` plus ``resources/*.fmu``), the format SSP tools
(FMPy's ``fmpy.ssp``, libcosim, ecos, fmu-manipulation-toolbox's
``fmucontainer``, ...) load, and reads one back.

Everything of the servo loop (:func:`qlqg.cosim.system.servo_system`) that is not a
connection is a parameter binding (SSP 1.0 section 5.6, inline
``ssd:ParameterValues`` holding an SSV ``ssv:ParameterSet`` named
:data:`PARAMETER_SET`): the plant's parameters and the command
``Controller.r``. That is the form every SSP reader tried here accepts: libcosim
and ecos refuse connections to system-level connectors, FMPy's ``simulate_ssp``
overwrites every declared input connector each step (so ``Controller.r`` is
bound, not declared).

The SSD is validated against the SSP 1.0 XML schema that FMPy ships before it
is written, and the archive is written to a temporary name and moved into
place, so a failed write never leaves a half-written ``.ssp``.

The system's own names (:class:`~qlqg.cosim.system.SystemDescription`,
:class:`~qlqg.cosim.system.Connection`, :class:`~qlqg.cosim.system.SSPError`,
:func:`~qlqg.cosim.system.servo_system`, :func:`~qlqg.cosim.system.servo_view`, ...) are
re-exported here.
"""
from __future__ import annotations

import datetime
import functools
import io
import math
import os
import threading
import zipfile
from pathlib import Path
from typing import Iterable, Mapping
from xml.etree import ElementTree as ET

from .system import (COMMAND, DISTURBANCE_PORT, LOOP_PORTS, Connection, SSPError,  # noqa: F401
                     SystemDescription, servo_system, servo_view)
from .system import __all__ as _SYSTEM_NAMES

__all__ = [
    *_SYSTEM_NAMES,              # re-exported (see the module docstring)
    "fmpy_parameter_set",
    "PARAMETER_SET",
    "write_ssp",
    "write_servo_ssp",
    "read_ssp",
    "validate_ssd",
    "SSD_NAME",
]

#: Name of the system structure description inside an SSP archive (SSP 1.0, section 3).
SSD_NAME = "SystemStructure.ssd"

_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
}
_FMU_MIME = "application/x-fmu-sharedlibrary"
_NS["ssv"] = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"

#: Name of the SSV parameter set of every binding written here (ecos applies a set by name).
PARAMETER_SET = "default"


# --------------------------------------------------------------------------- writing

def _q(prefix: str, tag: str) -> str:
    return f"{{{_NS[prefix]}}}{tag}"


def _fmu_interface(fmu_path: Path):
    """Variables (by name) and unit definitions (by name) of an FMU, via FMPy."""
    from .fmi3_runtime import read_scalar_description

    try:       # an FMI 3.0 FMU as FMI 2.0-shaped scalars (its arrays' elements z[1], ...)
        md = read_scalar_description(fmu_path)[0]
    except Exception as exc:  # FMPy raises plain Exceptions for bad zips/XML
        raise SSPError(f"cannot read FMU {str(fmu_path)!r}: {exc}") from exc
    variables = {v.name: v for v in md.modelVariables}
    units = {u.name: u for u in md.unitDefinitions}
    return md, variables, units


def _var_unit(variable) -> str | None:
    if variable.unit:
        return variable.unit
    if variable.declaredType is not None and getattr(variable.declaredType, "unit", None):
        return variable.declaredType.unit
    return None


def _connector(parent: ET.Element, name: str, kind: str, unit: str | None) -> None:
    el = ET.SubElement(parent, _q("ssd", "Connector"), {"name": name, "kind": kind})
    real = ET.SubElement(el, _q("ssc", "Real"))
    if unit:
        real.set("unit", unit)


def _parameter_binding(el: ET.Element, comp: str, path: str, variables, values: Mapping[str, float]) -> None:
    """Inline SSV parameter binding of one component (SSP 1.0 5.6.1; names relative to it)."""
    if not values:
        return
    for var, value in values.items():
        v = variables.get(var)
        if v is None:
            raise SSPError(f"parameter {comp}.{var}: FMU {path!r} has no variable {var!r} "
                           f"(variables: {sorted(variables)!r})")
        if v.causality not in ("parameter", "input") or v.type != "Real":
            raise SSPError(f"parameter {comp}.{var}: a binding needs a Real parameter or input, "
                           f"the FMU's is a {v.type} {v.causality}")
    bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
    binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
    pv = ET.SubElement(binding, _q("ssd", "ParameterValues"))
    pset = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": "1.0", "name": PARAMETER_SET})
    params = ET.SubElement(pset, _q("ssv", "Parameters"))
    for var, value in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": var})
        ET.SubElement(p, _q("ssv", "Real"), {"value": repr(float(value))})


def build_ssd(system: SystemDescription, sources: Mapping[str, str],
              start_time: float = 0.0, stop_time: float | None = None) -> bytes:
    """The ``SystemStructure.ssd`` XML of ``system`` (SSP 1.0).

    Component connectors are declared only for connected variables, with the
    kind from the FMU variable's causality and the type and unit from the FMU;
    the unit definitions used are copied from the FMUs' ``UnitDefinitions``.
    ``system.parameters`` become one inline parameter binding per component
    (``ssd:ParameterValues`` / ``ssv:ParameterSet`` named :data:`PARAMETER_SET`,
    names relative to the component, as libcosim, ecos and FMPy read them).
    System connectors and connections to them are written only if the system
    has them (libcosim and ecos refuse those; :func:`servo_system` has none).

    Parameters
    ----------
    system : SystemDescription
    sources : mapping of str to str
        Component name -> path of its FMU inside the archive (``resources/X.fmu``).
    start_time, stop_time : float
        ``DefaultExperiment`` of the SSD.

    Returns
    -------
    bytes
        UTF-8 XML, validated against FMPy's SSP 1.0 schema.

    Raises
    ------
    SSPError
        If a connector does not exist in its FMU, is not a Real, has the wrong
        causality, a bound variable is not a Real parameter or input of its
        FMU, or the XML fails schema validation.
    """
    system.check()
    for prefix, uri in _NS.items():
        ET.register_namespace(prefix, uri)
    iface = {comp: _fmu_interface(Path(path)) for comp, path in system.components.items()}
    used_units: dict[str, object] = {}
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {
        "version": "1.0",
        "name": system.name,
        "generationTool": "qlqg-servo (qlqg.cosim.ssp)",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    })
    sys_el = ET.SubElement(root, _q("ssd", "System"), {"name": system.name})
    if system.description:
        sys_el.set("description", system.description)
    needed = _needed_connectors(system)
    bound = _bound_parameters(system)
    comp_elements = [_component_element(comp, path, sources[comp], iface[comp], needed[comp],
                                        bound.get(comp, {}), used_units)
                     for comp, path in system.components.items()]
    sys_units = _system_units(system, iface, used_units)
    if system.inputs or system.outputs:
        sys_conns = ET.SubElement(sys_el, _q("ssd", "Connectors"))
        for name in system.inputs:
            _connector(sys_conns, name, "input", sys_units.get(name))
        for name in system.outputs:
            _connector(sys_conns, name, "output", sys_units.get(name))
    elements = ET.SubElement(sys_el, _q("ssd", "Elements"))
    elements.extend(comp_elements)
    _connections(sys_el, system.connections)
    if used_units:
        _units(root, used_units)
    exp = {"startTime": repr(float(start_time))}
    if stop_time is not None:
        exp["stopTime"] = repr(float(stop_time))
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), exp)

    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    validate_ssd(xml)
    return xml


def _needed_connectors(system) -> dict[str, dict[str, str]]:
    """Connectors each component needs (its connected variables), with their kind."""
    needed: dict[str, dict[str, str]] = {c: {} for c in system.components}
    for c in system.connections:
        if c.start_element is not None:
            needed[c.start_element][c.start_connector] = "output"
        if c.end_element is not None:
            needed[c.end_element][c.end_connector] = "input"
    return needed


def _bound_parameters(system) -> dict[str, dict[str, float]]:
    """``system.parameters`` by component: component -> {variable: value}."""
    bound: dict[str, dict[str, float]] = {}
    for key, value in system.parameters.items():
        comp, _, var = key.partition(".")
        bound.setdefault(comp, {})[var] = float(value)
    return bound


def _component_element(comp, path, source, iface, needed, bound, used_units) -> ET.Element:
    """The ``ssd:Component`` of one FMU: its connectors (checked against the FMU) and parameter
    binding; the units its connectors use are added to ``used_units``."""
    md, variables, units = iface
    if md.coSimulation is None:
        raise SSPError(f"component {comp!r}: FMU {str(path)!r} does not support co-simulation")
    el = ET.Element(_q("ssd", "Component"), {"name": comp, "type": _FMU_MIME, "source": source})
    conns = ET.SubElement(el, _q("ssd", "Connectors"))
    for var_name, kind in needed.items():
        v = variables.get(var_name)
        if v is None:
            raise SSPError(f"component {comp!r}: FMU {str(path)!r} has no variable {var_name!r} "
                           f"(variables: {sorted(variables)!r})")
        if v.causality != kind:
            raise SSPError(f"component {comp!r}: variable {var_name!r} has causality "
                           f"{v.causality!r}, the connection needs {kind!r}")
        if v.type != "Real":
            raise SSPError(f"component {comp!r}: variable {var_name!r} is {v.type}, only Real is supported")
        unit = _var_unit(v)
        if unit:
            if unit not in units:
                raise SSPError(f"component {comp!r}: unit {unit!r} of {var_name!r} is not in the "
                               f"FMU's UnitDefinitions")
            used_units.setdefault(unit, units[unit])
        _connector(conns, var_name, kind, unit)
    if not len(conns):
        el.remove(conns)
    _parameter_binding(el, comp, str(path), variables, bound)
    return el


def _system_units(system, iface, used_units) -> dict[str, str]:
    """Units of the system connectors: given, or taken from what they are connected to; each
    one's definition is added to ``used_units`` from a component FMU that defines it."""
    sys_units = dict(system.units)
    for c in system.connections:
        if c.start_element is None and c.start_connector not in sys_units:
            v = iface[c.end_element][1][c.end_connector]
            if _var_unit(v):
                sys_units[c.start_connector] = _var_unit(v)
        if c.end_element is None and c.end_connector not in sys_units:
            v = iface[c.start_element][1][c.start_connector]
            if _var_unit(v):
                sys_units[c.end_connector] = _var_unit(v)
    for unit in sys_units.values():
        if unit not in used_units:
            for _, _, units in iface.values():
                if unit in units:
                    used_units[unit] = units[unit]
                    break
            else:
                raise SSPError(f"system connector unit {unit!r} is not defined by any component FMU")
    return sys_units


def _connections(sys_el: ET.Element, connections) -> None:
    """``ssd:Connections`` (none without connections); a system connector has no element."""
    parent = ET.SubElement(sys_el, _q("ssd", "Connections")) if connections else None
    for c in connections:
        attrs = {}
        if c.start_element is not None:
            attrs["startElement"] = c.start_element
        attrs["startConnector"] = c.start_connector
        if c.end_element is not None:
            attrs["endElement"] = c.end_element
        attrs["endConnector"] = c.end_connector
        ET.SubElement(parent, _q("ssd", "Connection"), attrs)


def _units(root: ET.Element, used_units) -> None:
    """``ssd:Units``: the FMUs' definitions of the units used, SI base exponents and factor/offset."""
    units_el = ET.SubElement(root, _q("ssd", "Units"))
    for name, unit in used_units.items():
        u_el = ET.SubElement(units_el, _q("ssc", "Unit"), {"name": name})
        b = unit.baseUnit
        attrs = {}
        if b is not None:
            for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                if getattr(b, k):
                    attrs[k] = str(int(getattr(b, k)))
            if b.factor != 1.0:
                attrs["factor"] = repr(float(b.factor))
            if b.offset != 0.0:
                attrs["offset"] = repr(float(b.offset))
        ET.SubElement(u_el, _q("ssc", "BaseUnit"), attrs)


def validate_ssd(xml: bytes | str | os.PathLike) -> None:
    """Validate an SSD against the SSP 1.0 schema shipped with FMPy.

    Parameters
    ----------
    xml : bytes or path-like
        The SSD XML itself (bytes), or an ``.ssd`` file, or an ``.ssp`` archive.

    Raises
    ------
    SSPError
        Listing the schema violations (line, column, message).
    """
    from lxml import etree

    try:
        if isinstance(xml, bytes):
            root = etree.fromstring(xml)
        else:
            p = Path(xml)
            if zipfile.is_zipfile(p):
                with zipfile.ZipFile(p) as zf:
                    root = etree.fromstring(zf.read(SSD_NAME))
            else:
                root = etree.parse(str(p)).getroot()
    except (OSError, KeyError, etree.XMLSyntaxError) as exc:
        raise SSPError(f"cannot read the SSD: {exc}") from exc
    schema = _ssd_schema()
    with _SCHEMA_LOCK:                      # an lxml schema is not for concurrent use
        if schema.validate(root):
            return
        problems = [f"{e.level_name} (line {e.line}, column {e.column}): {e.message}"
                    for e in schema.error_log]
    raise SSPError("\n".join(["Failed to validate SystemStructure.ssd:", *problems]))


_SCHEMA_LOCK = threading.Lock()


@functools.lru_cache(maxsize=1)
def _ssd_schema():
    """FMPy's SSP 1.0 SSD schema, compiled once per process (compiling it took most of a
    validation: ~1 ms, a tenth of a native 2 s run)."""
    from lxml import etree
    from fmpy.ssp import ssd as fmpy_ssd

    return etree.XMLSchema(file=os.path.join(os.path.dirname(fmpy_ssd.__file__), "schema",
                                             "SystemStructureDescription.xsd"))


def _atomic_zip(path: Path, members: Iterable[tuple[str, bytes | Path]]) -> Path:
    """Write a zip to a temporary file in the target directory, then rename it into place."""
    from design.io import atomic_path

    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for arcname, data in members:
            if isinstance(data, Path):
                # an FMU is a zip already: stored, not deflated again (no gain, and every
                # reader of the SSP would decompress it before unzipping it)
                stored = arcname.endswith(".fmu")
                zf.write(data, arcname, compress_type=zipfile.ZIP_STORED if stored else None)
            else:
                zf.writestr(arcname, data)
    return path


def write_ssp(path: str | os.PathLike, system: SystemDescription,
              start_time: float = 0.0, stop_time: float | None = None) -> Path:
    """Write ``system`` as an SSP 1.0 archive (SSD + ``resources/<Component>.fmu``).

    The FMUs are copied into the archive under their component's name.

    Parameters
    ----------
    path : path-like
        Target ``.ssp`` file; written to a temporary name, then moved into place.
    system : SystemDescription
    start_time, stop_time : float
        The SSD's ``DefaultExperiment``.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    SSPError
        For a missing FMU, a connector that does not match its FMU, or an SSD
        that fails schema validation (nothing is written then).
    """
    path = Path(path)
    if path.suffix != ".ssp":
        raise SSPError(f"path must end in .ssp, got {str(path)!r}")
    for comp, fmu in system.components.items():
        if not Path(fmu).is_file():
            raise SSPError(f"component {comp!r}: FMU file {str(fmu)!r} does not exist")
    sources = {comp: f"resources/{comp}.fmu" for comp in system.components}
    xml = build_ssd(system, sources, start_time=start_time, stop_time=stop_time)
    members: list[tuple[str, bytes | Path]] = [(SSD_NAME, xml)]
    members += [(sources[c], Path(f)) for c, f in system.components.items()]
    return _atomic_zip(path, members)


def write_servo_ssp(path: str | os.PathLike, controller: str | os.PathLike, plant: str | os.PathLike,
                    name: str | None = None, stop_time: float = 2.0, *,
                    command: float = math.radians(5.0),
                    plant_parameters: Mapping[str, float] | None = None,
                    ports: Mapping[str, str] | None = None) -> Path:
    """Write the servo loop (:func:`servo_system`) as ``ServoLoop.ssp``-style archive.

    Parameters
    ----------
    path : path-like
        Target file, e.g. ``build/ServoLoop.ssp``.
    controller, plant : path-like
        The compensator and plant FMUs.
    name : str, optional
        System name; defaults to the file's stem.
    stop_time : float
        ``DefaultExperiment`` stop time (the paper's step responses last 2 s).
    command, plant_parameters, ports
        As in :func:`servo_system`: the bound command r [rad] (default a 5 deg
        step, the paper's middle experiment), the plant's bound parameters (give
        the design's: ``design.json``'s ``plant``), the plant's port names.
    """
    path = Path(path)
    system = servo_system(controller, plant, name=name or path.stem, command=command,
                          plant_parameters=plant_parameters, ports=ports)
    return write_ssp(path, system, start_time=0.0, stop_time=stop_time)


# --------------------------------------------------------------------------- reading

def read_ssp(path: str | os.PathLike, extract_dir: str | os.PathLike, *,
             unpack: bool = False) -> SystemDescription:
    """Read an SSP archive into a :class:`SystemDescription` with extracted FMUs.

    The SSD is validated against the SSP 1.0 schema and parsed with FMPy's
    ``fmpy.ssp.ssd.read_ssd``. Only flat systems (components directly in the
    top-level system) are supported, which is what :func:`write_ssp` writes.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` file.
    extract_dir : path-like
        Directory the component FMUs are extracted to (the caller owns and
        removes it).
    unpack : bool
        False: each component is its ``.fmu`` file, ``<extract_dir>/<Component>.fmu``.
        True: each component is the directory ``<extract_dir>/<Component>/`` of its FMU,
        unzipped for running on this platform (``modelDescription.xml``, ``resources/``,
        this platform's ``binaries/``), as :func:`qlqg.cosim.master.run_system` runs it,
        without writing the ``.fmu`` files first.

    A component whose name is not a plain file name (``../x``, ``a/b``, ``C:``) is
    written as ``component-<index>`` instead, inside ``extract_dir``.

    Raises
    ------
    SSPError
        If the file is missing, not a zip, has no valid SSD, or references an
        FMU that is not in the archive.
    """
    from fmpy.ssp.ssd import read_ssd, Component

    path = Path(path)
    if not path.is_file():
        raise SSPError(f"SSP file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise SSPError(f"{str(path)!r} is not an SSP archive (not a zip file)")
    validate_ssd(path)
    try:
        ssd = read_ssd(str(path), validate=False)
    except Exception as exc:
        raise SSPError(f"cannot parse the SSD of {str(path)!r}: {exc}") from exc
    sys_obj = ssd.system
    components: dict[str, Path] = {}
    extract_dir = Path(extract_dir)
    extract_dir.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for el in sys_obj.elements:
            if not isinstance(el, Component):
                raise SSPError(f"{str(path)!r}: element {el.name!r} is not a component; "
                               f"only flat systems of FMUs are supported")
            if el.type not in (None, _FMU_MIME):
                raise SSPError(f"{str(path)!r}: component {el.name!r} has type {el.type!r}, not an FMU")
            src = el.source
            if src not in names:
                raise SSPError(f"{str(path)!r}: component {el.name!r} references {src!r}, "
                               f"which is not in the archive")
            where = f"{str(path)!r}: component {el.name!r}"
            try:
                data = zf.read(src)
            except Exception as exc:    # a bad CRC, damaged deflate data, a truncated archive
                raise SSPError(f"{where}: cannot read {src!r} from the archive (corrupt): {exc}") from None
            target = extract_dir / (_local_name(el.name, len(components)) + ("" if unpack else ".fmu"))
            if target.exists():
                raise SSPError(f"{where}: another component has the same name or file {target.name!r}")
            try:
                if unpack:    # from memory: a zip member is not seekable cheaply
                    from .fmu_runtime import extract_runtime

                    extract_runtime(zipfile.ZipFile(io.BytesIO(data)), target)
                else:
                    target.write_bytes(data)
            except OSError as exc:
                raise SSPError(f"{where}: cannot write {str(target)!r}: {exc}") from None
            except Exception as exc:    # not a zip, a bad CRC or compression method inside the FMU
                raise SSPError(f"{where}: {src!r} is not a readable FMU (a corrupt zip): "
                               f"{type(exc).__name__}: {exc}") from None
            if unpack and not (target / "modelDescription.xml").is_file():
                raise SSPError(f"{where}: {src!r} is not an FMU: it has no modelDescription.xml")
            components[el.name] = target
    parameters = {}
    for el in sys_obj.elements:
        for key, value in _bound_values(path, el).items():
            parameters[f"{el.name}.{key}"] = value
    connections = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
                   for c in sys_obj.connections]
    inputs = [c.name for c in sys_obj.connectors if c.kind == "input"]
    outputs = [c.name for c in sys_obj.connectors if c.kind == "output"]
    system = SystemDescription(name=sys_obj.name, components=components, connections=connections,
                               inputs=inputs, outputs=outputs, description=sys_obj.description or "",
                               parameters=parameters)
    try:
        system.check()
    except SSPError as exc:
        raise SSPError(f"{str(path)!r}: {exc}") from None
    return system


def _local_name(name: str, index: int) -> str:
    """The file name for a component inside the extract directory: its own name where that is
    a plain file name, else one by its index (a name such as ``../x`` or ``C:`` must not
    write outside the directory)."""
    plain = name not in ("", ".", "..") and not any(c in name for c in '/\\:\0')
    return name if plain else f"component-{index}"


def _bound_values(path, element) -> dict[str, float]:
    """Real values of an FMPy-parsed element's inline parameter bindings (name -> value)."""
    out = {}
    for b in element.parameterBindings:
        prefix = b.prefix or ""
        for pset in b.parameterValues:
            for p in pset.parameters:
                if p.type != "Real":
                    raise SSPError(f"{str(path)!r}: component {element.name!r}: parameter {p.name!r} is "
                                   f"{p.type}; only Real parameter values are supported")
                try:
                    value = float(p.value)
                except (TypeError, ValueError):
                    raise SSPError(f"{str(path)!r}: component {element.name!r}: parameter {p.name!r} "
                                   f"has value {p.value!r}, not a number") from None
                out[prefix + p.name] = value
    return out


def fmpy_parameter_set(path: str | os.PathLike):
    """The SSP's parameter bindings as the ``parameter_set`` of ``fmpy.ssp.simulate_ssp``.

    ``simulate_ssp`` does not read the bindings of the SSD itself; it applies a
    ``ParameterSet`` whose names are ``<Component>.<variable>``. This is that set,
    built from the archive's inline bindings (read by FMPy's ``read_ssd``).

    Examples
    --------
    >>> from fmpy.ssp.simulation import simulate_ssp            # doctest: +SKIP
    >>> simulate_ssp("build/ServoLoop.ssp", stop_time=2.0, step_size=1e-3,
    ...              parameter_set=fmpy_parameter_set("build/ServoLoop.ssp"))  # doctest: +SKIP
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    ssd = read_ssd(str(path), validate=True)
    pset = ParameterSet(name=PARAMETER_SET)
    for el in ssd.system.elements:
        for key, value in _bound_values(path, el).items():
            p = Parameter(name=f"{el.name}.{key}")
            p.type, p.value = "Real", repr(value)
            pset.parameters.append(p)
    return pset

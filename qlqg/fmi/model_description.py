"""Variable declaration of the project's pythonfmu slaves and the model description completed from it.

Shipped, like :mod:`qlqg.fmi.fmi_base` and byte-identical in every Python FMU of
the project, in ``resources/qlqg/fmi/``; imports only the standard library and
pythonfmu.

:class:`ModelDescriptionMixin` is the declaring half of
:class:`qlqg.fmi.fmi_base.FmiSlaveBase`: ``add_input`` / ``add_parameter`` /
``add_output`` register each variable with pythonfmu and keep what the plumbing
knows about it (a :class:`Declaration`: unit, range check, tunability, output
dependencies), and ``to_xml`` completes pythonfmu's model description from those
declarations: ``UnitDefinitions`` and units (:data:`UNIT_DEFINITIONS`),
``ModelStructure/Outputs`` with the declared ``dependencies``, ``InitialUnknowns``
and the capability flags (``needsExecutionTool="false"``, variable step size, FMU
state get/set/serialize). The range checks :func:`positive` and :func:`nonnegative`
are the ``check`` of a declaration.

The mixin keeps its tables on the instance that :class:`~qlqg.fmi.fmi_base.FmiSlaveBase`
creates (``_vars``, ``_by_vr``, ``_vals``, ``_setters``, ``_real_vrs``, ``_bool_vrs``)
and reads the class attributes ``description`` and ``unit_definitions``.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu.enums import Fmi2Causality, Fmi2Variability
from pythonfmu.variables import Boolean, Real

__all__ = ["ModelDescriptionMixin", "Declaration", "positive", "nonnegative", "UNIT_DEFINITIONS"]

#: Units known to the FMUs, as SI base-unit exponents (FMI 2.0 section 2.2.2).
UNIT_DEFINITIONS = {
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "1/s": {"s": -1},
}


def positive(value):
    """Range check: None if value > 0, else the reason."""
    return None if value > 0.0 else "must be > 0"


def nonnegative(value):
    """Range check: None if value >= 0, else the reason."""
    return None if value >= 0.0 else "must be >= 0"


class Declaration:
    """What the plumbing knows about one variable (declaration data only)."""

    __slots__ = ("name", "vr", "kind", "type", "unit", "check", "tunable",
                 "depends", "initial_depends")

    def __init__(self, name, vr, kind, type_, unit, check, tunable, depends, initial_depends):
        self.name = name
        self.vr = vr
        self.kind = kind              # "input" | "parameter" | "output"
        self.type = type_             # "Real" | "Boolean"
        self.unit = unit
        self.check = check
        self.tunable = tunable
        self.depends = depends
        self.initial_depends = initial_depends


class ModelDescriptionMixin:
    """Declaring variables, and the model description completed from the declarations.

    Mixed into :class:`qlqg.fmi.fmi_base.FmiSlaveBase` before pythonfmu's
    ``Fmi2Slave``, whose ``register_variable`` and ``to_xml`` it builds on.
    """

    # ------------------------------------------------------------ declaration
    def _add(self, name, kind, type_, start, unit, description, check=None, tunable=False,
             depends=(), initial_depends=None):
        if name in self._vars:
            raise ValueError(f"variable {name!r} declared twice")
        if unit is not None and unit not in self.unit_definitions:
            raise ValueError(f"variable {name!r}: unit {unit!r} is not in unit_definitions")
        vr = len(self._by_vr)
        causality = {"input": Fmi2Causality.input, "parameter": Fmi2Causality.parameter,
                     "output": Fmi2Causality.output}[kind]
        if kind == "parameter":
            variability = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        elif type_ == "Real":
            variability = Fmi2Variability.continuous
        else:
            variability = Fmi2Variability.discrete
        cls = Real if type_ == "Real" else Boolean
        getter = (lambda vr=vr: self._vals[vr])
        sv = cls(name, causality=causality, variability=variability, description=description,
                 getter=getter, setter=None)
        self.register_variable(sv, nested=False)
        if sv.value_reference != vr:
            raise RuntimeError("variables must be declared through FmiSlaveBase only")
        var = Declaration(name, vr, kind, type_, unit, check, tunable, tuple(depends),
                          None if initial_depends is None else tuple(initial_depends))
        self._vars[name] = var
        self._by_vr.append(var)
        self._vals.append(start)
        (self._real_vrs if type_ == "Real" else self._bool_vrs).add(vr)
        if kind != "output":
            self._setters[vr] = var
        return vr

    def add_input(self, name, start, unit, description, check=None):
        """Declare a continuous Real input; returns its value reference."""
        return self._add(name, "input", "Real", float(start), unit, description, check)

    def add_parameter(self, name, start, unit, description, check=None, tunable=False):
        """Declare a Real parameter (fixed, or tunable) with a range check."""
        return self._add(name, "parameter", "Real", float(start), unit, description, check, tunable)

    def add_output(self, name, start, unit, description, type_="Real", depends=(),
                   initial_depends=None):
        """Declare an output.

        Parameters
        ----------
        depends : sequence of str
            Inputs the output depends on directly (empty: no direct feedthrough).
        initial_depends : sequence of str or None
            Knowns (inputs, parameters) the output depends on in initialization
            mode; None leaves the attribute out (depends on all knowns).
        """
        value = bool(start) if type_ == "Boolean" else float(start)
        return self._add(name, "output", type_, value, unit, description,
                         depends=depends, initial_depends=initial_depends)

    # ------------------------------------------------------------ description
    def describe(self):
        """The modelDescription's ``description``: the class's ``description`` unless a slave
        describes its instance (e.g. the servo it was built for) by overriding this."""
        return type(self).description

    def to_xml(self, model_options=None):
        """pythonfmu's model description, completed to pass FMI checkers.

        Adds UnitDefinitions and units, output dependencies, InitialUnknowns and
        the capability flags; keeps pythonfmu's variables, log categories and
        DefaultExperiment.
        """
        root = super().to_xml(dict(model_options or {}))
        text = self.describe()
        if text:                       # pythonfmu reads only the class attribute
            root.set("description", text)
        cs = root.find("CoSimulation")
        cs.set("needsExecutionTool", "false")
        cs.set("canHandleVariableCommunicationStepSize", "true")
        cs.set("canInterpolateInputs", "false")
        cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
        cs.set("canGetAndSetFMUstate", "true")
        cs.set("canSerializeFMUstate", "true")

        used = sorted({v.unit for v in self._by_vr if v.unit is not None})
        if used:
            units = Element("UnitDefinitions")
            for name in used:
                unit = SubElement(units, "Unit", {"name": name})
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in self.unit_definitions[name].items()})
            root.insert(list(root).index(cs) + 1, units)

        for sv in root.find("ModelVariables"):
            var = self._vars[sv.get("name")]
            if var.unit is not None:
                sv.find(var.type).set("unit", var.unit)

        def index(name):
            return str(self._vars[name].vr + 1)

        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [v for v in self._by_vr if v.kind == "output"]
        if outputs:
            node = SubElement(structure, "Outputs")
            for v in outputs:
                for d in v.depends:
                    if self._vars[d].kind != "input":
                        raise ValueError(f"output {v.name}: dependency {d!r} is not an input")
                SubElement(node, "Unknown", {"index": index(v.name),
                                             "dependencies": " ".join(index(d) for d in v.depends)})
            node = SubElement(structure, "InitialUnknowns")
            for v in outputs:          # all outputs have initial="calculated"
                attrib = {"index": index(v.name)}
                if v.initial_depends is not None:
                    attrib["dependencies"] = " ".join(
                        sorted((index(d) for d in v.initial_depends), key=int))
                SubElement(node, "Unknown", attrib)
        return root

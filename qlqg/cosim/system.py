"""The co-simulation system in memory (``SystemDescription``, ``Connection``) and the paper's servo loop in it.

A :class:`SystemDescription` is the in-memory picture of a co-simulation
system: named FMU components, connections between their connectors,
parameter values (``"<Component>.<variable>" -> value``) and, optionally, the
system's own connectors (inputs such as the command ``r``, outputs such as the
measured angle ``y``). The master (:mod:`qlqg.cosim.master`, :mod:`qlqg.cosim.stepping`)
runs one; :mod:`qlqg.cosim.ssp` writes and reads it as an SSP 1.0 archive.

The servo loop of the paper (Fig. 4 and Fig. 11)::

                 +-------------+  u   +---------+  theta_L
    Controller.r |  Controller |----->|  Plant  |---------+
    (parameter)->| (Eq. 37-38) |      | (Fig.3) |         |
            +--->|  y          |      +---------+         |
            |    +-------------+                          |
            +---------------------------------------------+

Connections: ``Controller.u -> Plant.u`` and ``Plant.theta_L -> Controller.y``
(the plant's port names are free, see :func:`servo_system`). Everything else
is a parameter value: the plant's parameters (the servo the compensator was
designed for) and the command ``Controller.r`` (a constant, i.e. a step at the
start time), which an SSP holds as parameter bindings (see :mod:`qlqg.cosim.ssp`
for why). The project's master still drives ``Controller.r`` with any r(t)
(:func:`servo_view`).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

__all__ = [
    "Connection",
    "SystemDescription",
    "SSPError",
    "servo_system",
    "servo_view",
    "LOOP_PORTS",
    "DISTURBANCE_PORT",
    "COMMAND",
]

#: The ports the servo loop needs of a plant FMU: loop role -> (causality, unit, meaning).
LOOP_PORTS = {
    "u": ("input", "N.m", "motor torque T_m (the compensator's output u)"),
    "theta_L": ("output", "rad", "load angle theta_L (the measurement y = C x, Eq. 36)"),
}
#: The plant's optional disturbance input (needed only when a disturbance is applied).
DISTURBANCE_PORT = {"tau_d": ("input", "N.m", "disturbance torque on the load")}


class SSPError(ValueError):
    """An SSP file or system description is invalid (names the file and the problem)."""


@dataclass(frozen=True)
class Connection:
    """One connection of a system, as in an SSD ``<Connection>``.

    ``start_element``/``end_element`` is ``None`` for a connector of the system
    itself (a system input is a start connector, a system output an end
    connector).
    """

    start_element: str | None
    start_connector: str
    end_element: str | None
    end_connector: str

    def __str__(self) -> str:
        a = self.start_connector if self.start_element is None else f"{self.start_element}.{self.start_connector}"
        b = self.end_connector if self.end_element is None else f"{self.end_element}.{self.end_connector}"
        return f"{a} -> {b}"


@dataclass
class SystemDescription:
    """A co-simulation system: FMU components, connections, system connectors.

    Attributes
    ----------
    name : str
        System name (also the SSD's name).
    components : dict of str to Path
        Component name -> FMU file, in the order a Gauss-Seidel master steps them.
    connections : list of Connection
    inputs : list of str
        System input connectors (driven by the master's input functions).
    outputs : list of str
        System output connectors (recorded after the inputs).
    units : dict of str to str
        Optional unit of each system connector (e.g. ``{"r": "rad"}``); by
        default the unit of the FMU variable it is connected to.
    description : str
    parameters : dict of str to float
        ``"<Component>.<variable>" -> value``: start values applied before
        initialization (SSP parameter bindings), parameters or unconnected inputs.
    """

    name: str
    components: dict[str, Path]
    connections: list[Connection]
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    description: str = ""
    parameters: dict[str, float] = field(default_factory=dict)

    def check(self) -> None:
        """Check the topology: names exist, every component input is driven once.

        Raises
        ------
        SSPError
            Naming the offending connection or connector.
        """
        if not self.components:
            raise SSPError(f"system {self.name!r} has no components")
        sys_conns = set(self.inputs) | set(self.outputs)
        if len(sys_conns) != len(self.inputs) + len(self.outputs):
            raise SSPError(f"system {self.name!r}: system connector names must be unique, "
                           f"got inputs={self.inputs!r} outputs={self.outputs!r}")
        driven: dict[tuple[str | None, str], Connection] = {}
        for c in self.connections:
            for elem, conn in ((c.start_element, c.start_connector), (c.end_element, c.end_connector)):
                if elem is None and conn not in sys_conns:
                    raise SSPError(f"connection {c}: {conn!r} is not a system connector "
                                   f"(inputs {self.inputs!r}, outputs {self.outputs!r})")
                if elem is not None and elem not in self.components:
                    raise SSPError(f"connection {c}: unknown component {elem!r} "
                                   f"(components {list(self.components)!r})")
            if c.start_element is None and c.start_connector not in self.inputs:
                raise SSPError(f"connection {c}: a system connector that starts a connection must be an input")
            if c.end_element is None and c.end_connector not in self.outputs:
                raise SSPError(f"connection {c}: a system connector that ends a connection must be an output")
            key = (c.end_element, c.end_connector)
            if key in driven:
                raise SSPError(f"connections {driven[key]} and {c} drive the same connector")
            driven[key] = c
        for out in self.outputs:
            if (None, out) not in driven:
                raise SSPError(f"system output {out!r} is not connected")
        for key, value in self.parameters.items():
            comp, _, var = str(key).partition(".")
            if comp not in self.components or not var:
                raise SSPError(f"parameter {key!r}: not '<Component>.<variable>' of a component "
                               f"(components {list(self.components)!r})")
            if (comp, var) in driven:
                raise SSPError(f"parameter {key!r}: the variable is driven by connection "
                               f"{driven[(comp, var)]}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SSPError(f"parameter {key!r} must be a finite number, got {value!r}")


def servo_system(controller: str | os.PathLike, plant: str | os.PathLike,
                 name: str = "ServoLoop", description: str | None = None, *,
                 command: float = 0.0, plant_parameters: Mapping[str, float] | None = None,
                 ports: Mapping[str, str] | None = None) -> SystemDescription:
    """The paper's servo loop (Fig. 4 / Fig. 11) around two FMU files.

    Parameters
    ----------
    controller : path-like
        The compensator FMU (inputs ``y``, ``r``; output ``u``), Eq. (37-38).
    plant : path-like
        The plant FMU: this project's ``Plant.fmu`` (input ``u``, output
        ``theta_L``, Fig. 3) or another tool's with other port names (``ports``).
    name : str
        System name, e.g. ``"ServoLoop"`` or ``"ServoLoopLQG"``.
    command : float
        The command r in rad, bound to ``Controller.r`` (a step at the start
        time; the project's master can drive r(t) instead, see :func:`servo_view`).
    plant_parameters : mapping of str to float, optional
        Plant parameters to bind (``{"J_L": 0.08, ...}``): the servo the
        compensator was designed for. Default: none bound.
    ports : mapping of str to str, optional
        The plant's port for each loop role of :data:`LOOP_PORTS`
        (``{"u": "MotorTorque", "theta_L": "LoadAngle"}``); default the role names.

    Returns
    -------
    SystemDescription
        Components in the order Plant, Controller (the Gauss-Seidel order: the
        plant steps first, then the compensator uses the fresh measurement);
        connections ``Controller.u -> Plant.<u>``, ``Plant.<theta_L> -> Controller.y``;
        no system connectors.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise SSPError(f"name must be an identifier, got {name!r}")
    ports = dict(ports or {})
    unknown = sorted(set(ports) - set(LOOP_PORTS))
    if unknown:
        raise SSPError(f"ports: {unknown} are not loop roles; the roles are {sorted(LOOP_PORTS)}")
    u_port, y_port = ports.get("u", "u"), ports.get("theta_L", "theta_L")
    parameters = {f"Plant.{k}": v for k, v in (plant_parameters or {}).items()}
    parameters[COMMAND] = command
    return SystemDescription(
        name=name,
        components={"Plant": Path(plant), "Controller": Path(controller)},
        connections=[
            Connection("Controller", "u", "Plant", u_port),
            Connection("Plant", y_port, "Controller", "y"),
        ],
        parameters=parameters,
        description=description or "Position servo with Coulomb friction (plant) and its compensator "
                                   "(QLQG/LTR or LQG/LTR); command r (parameter Controller.r) and "
                                   "measured load angle y in rad, motor torque u in N.m.",
    )


#: The compensator's command input, bound as a parameter in the SSP and driven by the master.
COMMAND = "Controller.r"


def servo_view(system: SystemDescription) -> SystemDescription:
    """The servo loop with the system connectors the master records: input r, outputs y, u.

    A loop written by :func:`servo_system` (or read from its SSP) has no system
    connectors; this adds input ``r -> Controller.r`` (the binding of
    ``Controller.r`` is dropped: the master's r(t) drives it), output ``y``
    (what drives ``Controller.y``) and output ``u`` (``Controller.u``). A system
    that already has an input ``r`` is returned unchanged.

    Raises
    ------
    SSPError
        If the system has no component ``Controller`` with ``y`` driven by a
        component, or ``Controller.r`` is connected.
    """
    if "r" in system.inputs:
        return system
    if "Controller" not in system.components:
        raise SSPError(f"system {system.name!r} has neither a system input 'r' nor a component "
                       f"'Controller' (components {list(system.components)!r})")
    y_src = [c for c in system.connections if (c.end_element, c.end_connector) == ("Controller", "y")]
    if not y_src or y_src[0].start_element is None:
        raise SSPError(f"system {system.name!r}: Controller.y is not driven by a component output")
    if any((c.end_element, c.end_connector) == ("Controller", "r") for c in system.connections):
        raise SSPError(f"system {system.name!r}: Controller.r is connected; it must be free (the command)")
    taken = set(system.inputs) | set(system.outputs)
    if taken & {"y", "u"}:
        raise SSPError(f"system {system.name!r}: system connectors {sorted(taken & {'y', 'u'})} exist "
                       f"but no input 'r'")
    src = y_src[0]
    return SystemDescription(
        name=system.name, components=dict(system.components),
        connections=[*system.connections, Connection(None, "r", "Controller", "r"),
                     Connection(src.start_element, src.start_connector, None, "y"),
                     Connection("Controller", "u", None, "u")],
        inputs=[*system.inputs, "r"], outputs=[*system.outputs, "y", "u"],
        units={**system.units, "r": "rad", "y": "rad", "u": "N.m"}, description=system.description,
        parameters={k: v for k, v in system.parameters.items() if k != COMMAND})

"""What ``qlqg cosim`` adds to the master's Python API: parameters, command and disturbance
signals, plant port maps, checked before anything runs or is written.

* :func:`parse_assignments`: ``--param Component.name=VALUE`` and ``--map role=PORT``;
* :class:`TableSignal`: a command r(t) read from a CSV with columns ``time, r``;
* :class:`StepSignal` via :class:`qlqg.cosim.master.StepInput`: the disturbance ``tau_d``;
* :func:`check_parameters` / :func:`check_ports`: every name against the FMUs'
  model descriptions (unknown component, unknown variable, wrong causality,
  non-finite value), the message naming the FMU and listing what it has;
* :func:`file_sha256`: what ``meta.json`` records of the files run.

Values an FMU rejects as non-physical (a negative inertia) are found by the FMU's
own checks at initialization, before the first step (see ``commands.run_cosim``).
"""
from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

__all__ = ["OptionError", "parse_assignments", "TableSignal", "check_parameters", "check_ports",
           "file_sha256"]


class OptionError(ValueError):
    """A bad command-line value; the message names the option and the value."""


def parse_assignments(option: str, items: Iterable[str] | None, *, numeric: bool) -> dict:
    """``["A.b=1", ...]`` -> ``{"A.b": 1.0}`` (``numeric``) or ``{"u": "MotorTorque"}``.

    Raises
    ------
    OptionError
        For an item without ``=``, an empty name, a repeated name, or (``numeric``)
        a value that is not a finite number.
    """
    out: dict = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise OptionError(f"{option} {item!r}: expected NAME=VALUE")
        if name in out:
            raise OptionError(f"{option} {name} is given twice")
        if numeric:
            try:
                v = float(value)
            except ValueError:
                raise OptionError(f"{option} {name}={value}: the value is not a number") from None
            if not math.isfinite(v):
                raise OptionError(f"{option} {name}={value}: the value must be finite")
            out[name] = v
        else:
            out[name] = value
    return out


class TableSignal:
    """A signal given by samples ``(t_i, v_i)``: linear between samples, held outside them.

    A time given twice is a jump: the second value holds from that time on
    (right-continuous, as a command sampled at communication points is).

    Parameters
    ----------
    time, value : array_like
        Non-decreasing, finite times [s] (a time at most twice) and finite values.
    name : str
        The signal's column name (``r``).
    label : str, optional
        How error messages name the signal, e.g. ``--reference 'cmd.csv'`` (default: ``name``).
    """

    def __init__(self, time, value, name="r", label=None):
        label = label or name          # how messages name the signal (e.g. the CSV file)
        t = np.asarray(time, dtype=float)
        v = np.asarray(value, dtype=float)
        if t.ndim != 1 or t.size < 1 or v.shape != t.shape:
            raise OptionError(f"{label}: time and {name} must be two columns of the same length >= 1")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            bad = int(np.flatnonzero(~(np.isfinite(t) & np.isfinite(v)))[0])
            raise OptionError(f"{label}: row {bad + 1} is not finite (time {t[bad]:g}, {name} {v[bad]:g})")
        d = np.diff(t)
        if np.any(d < 0):
            k = int(np.flatnonzero(d < 0)[0])
            raise OptionError(f"{label}: time must not decrease (row {k + 2}: {t[k + 1]:g} after {t[k]:g})")
        if np.any((d[1:] == 0) & (d[:-1] == 0)):
            raise OptionError(f"{label}: a time may appear at most twice (a jump)")
        self.t, self.v, self.name = t, v, name

    @classmethod
    def from_csv(cls, path, column="r"):
        """Read a CSV with a header naming ``time`` and ``column`` (other columns ignored)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise OptionError(f"--reference {str(path)!r}: {exc.strerror or exc}") from None
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        if not lines:
            raise OptionError(f"--reference {str(path)!r}: the file is empty")
        header = [h.strip() for h in lines[0].split(",")]
        if "time" not in header or column not in header:
            raise OptionError(f"--reference {str(path)!r}: the header must name columns 'time' and "
                              f"{column!r}, got {header!r}")
        it, ic = header.index("time"), header.index(column)
        t, v = [], []
        for n, ln in enumerate(lines[1:], start=2):
            cells = [c.strip() for c in ln.split(",")]
            try:
                t.append(float(cells[it]))
                v.append(float(cells[ic]))
            except (IndexError, ValueError):
                raise OptionError(f"--reference {str(path)!r}: line {n} ({ln.strip()!r}) is not two "
                                  f"numbers in columns 'time' and {column!r}") from None
        try:
            return cls(t, v, name=column, label=f"--reference {str(path)!r}")
        except OptionError as exc:
            raise OptionError(str(exc)) from None

    def __call__(self, t: float) -> float:
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        if i < 0:
            return float(self.v[0])
        if i >= len(self.t) - 1:
            return float(self.v[-1])
        t0, t1 = self.t[i], self.t[i + 1]
        return float(self.v[i] + (self.v[i + 1] - self.v[i]) * (t - t0) / (t1 - t0))


def _model_description(fmu):
    """The FMU's description as FMI 2.0-shaped scalars (an FMI 3.0 FMU's arrays as ``z[1]``, ...)."""
    from qlqg.cosim.fmi3_runtime import read_scalar_description

    try:
        return read_scalar_description(fmu)[0]
    except Exception as exc:      # FMPy raises plain Exceptions for a bad zip / XML
        raise OptionError(f"cannot read FMU {str(fmu)!r}: {exc}") from None


def check_parameters(system, parameters: Mapping[str, float], option: str = "--param", *,
                     command_options: str = "--step-deg or --reference") -> None:
    """Each ``Component.variable`` names a Real parameter or free input of the system's FMUs.

    ``command_options`` names the options that set the command ``Controller.r`` (which
    ``--param`` may not set) in the message.

    Raises
    ------
    OptionError
        Naming the assignment and, for an unknown name, listing what exists.
    """
    driven = {(c.end_element, c.end_connector) for c in system.connections}
    for key, value in parameters.items():
        comp, _, var = key.partition(".")
        if comp not in system.components or not var:
            raise OptionError(f"{option} {key}={value:g}: unknown component {comp!r}; "
                              f"the system's components: {', '.join(map(repr, system.components))}")
        md = _model_description(system.components[comp])
        variables = {v.name: v for v in md.modelVariables}
        v = variables.get(var)
        settable = sorted(n for n, x in variables.items()
                          if x.type == "Real" and x.causality in ("parameter", "input")
                          and (comp, n) not in driven)
        if v is None:
            raise OptionError(f"{option} {key}={value:g}: {comp} has no variable {var!r}; "
                              f"its settable variables: {', '.join(map(repr, settable))}")
        if v.type != "Real" or v.causality not in ("parameter", "input"):
            raise OptionError(f"{option} {key}={value:g}: {comp}.{var} is a {v.type} {v.causality}, "
                              f"not a Real parameter or input; settable: {', '.join(map(repr, settable))}")
        if (comp, var) in driven:
            raise OptionError(f"{option} {key}={value:g}: {comp}.{var} is driven by a connection"
                              + (f" (the command: use {command_options})" if key == "Controller.r" else ""))


#: The SI base-unit exponents of the loop roles' units (FMI ``BaseUnit``: kg, m, s, rad).
_ROLE_UNITS = {"N.m": {"kg": 1, "m": 2, "s": -2, "rad": 0}, "rad": {"kg": 0, "m": 0, "s": 0, "rad": 1},
               "rad/s": {"kg": 0, "m": 0, "s": -1, "rad": 1}}


def _port_unit(md, v):
    """The unit a port declares (its own or its type's), or None."""
    unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None) if v.declaredType else None)
    return unit or None


def _unit_mismatch(md, v, unit):
    """Why port ``v``'s declared unit is not the role's ``unit``, or None (same unit, or none declared:
    then nothing is known to contradict the role). By the FMU's ``BaseUnit`` where it defines one
    (exponents, factor and offset), else by the name with ``.``, ``*`` and blanks taken out."""
    declared = _port_unit(md, v)
    if declared is None:
        return None
    base = next((u.baseUnit for u in md.unitDefinitions if u.name == declared and u.baseUnit), None)
    if base is not None and unit in _ROLE_UNITS:
        exps = {k: int(getattr(base, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")}
        want = {k: 0 for k in exps} | _ROLE_UNITS[unit]
        if exps == want and float(base.factor) == 1.0 and float(base.offset) == 0.0:
            return None
        return f"has unit {declared!r}, not the role's {unit!r}"
    norm = lambda t: "".join(ch for ch in t if ch not in ". *\u00b7")  # noqa: E731
    return None if norm(declared) == norm(unit) else f"has unit {declared!r}, not the role's {unit!r}"


def check_ports(fmu, ports: Mapping[str, str], roles: Mapping[str, tuple], *,
                label: str | None = None, mappable: bool = True,
                all_roles: Iterable[str] | None = None) -> None:
    """Each mapped port exists in ``fmu`` with the causality its loop role needs.

    Parameters
    ----------
    fmu : path-like
        The plant FMU.
    ports : mapping
        Loop role -> port name (``{"u": "MotorTorque"}``).
    roles : mapping
        Loop role -> ``(causality, unit, meaning)``: :data:`qlqg.cosim.ssp.LOOP_PORTS`,
        plus :data:`qlqg.cosim.ssp.DISTURBANCE_PORT` when a disturbance is applied.
    label : str, optional
        How the message names the FMU (default: ``the plant FMU '<fmu>'``), e.g. the
        component of an SSP whose FMU is an extracted temporary file.
    mappable : bool
        Whether the message may suggest ``--map`` (not for an SSP's plant).
    all_roles : iterable of str, optional
        Every role the command accepts in ``--map`` (default: ``roles``), e.g. also
        ``tau_d`` when no disturbance is applied.

    Raises
    ------
    OptionError
        Naming the role, the FMU and listing its ports of the needed causality.
    """
    known = list(roles) + [r for r in (all_roles or ()) if r not in roles]
    unknown = sorted(set(ports) - set(known))
    if unknown:
        raise OptionError(f"--map {unknown[0]}=...: {unknown[0]!r} is not a loop role; the roles are "
                          f"{', '.join(map(repr, known))}")
    md = _model_description(fmu)
    variables = {v.name: v for v in md.modelVariables}
    for role, (causality, unit, meaning) in roles.items():
        port = ports.get(role, role)
        v = variables.get(port)
        if v is not None and v.causality == causality and v.type == "Real":
            wrong = _unit_mismatch(md, v, unit)
            if wrong is None:
                continue
            given = f"--map {role}={port}: " if role in ports else ""
            who = label or f"the plant FMU {str(fmu)!r}"
            raise OptionError(f"{given}{who}: its {causality} {port!r} {wrong} (the loop's role {role!r}: {meaning})")
        have = sorted(n for n, x in variables.items() if x.causality == causality and x.type == "Real")
        what = f"has no Real {causality} {port!r}" if v is None or v.type != "Real" else \
            f"has {port!r} as {'an' if v.causality[0] in 'aeiou' else 'a'} {v.causality}, not an {causality}"
        given = f"--map {role}={port}: " if role in ports else ""
        hint = "" if role in ports or not mappable else f"; name it with --map {role}=PORT"
        who = label or f"the plant FMU {str(fmu)!r}"
        raise OptionError(f"{given}{who} {what} (the loop's role {role!r}: {meaning}); "
                          f"its Real {causality}s: {', '.join(map(repr, have)) or 'none'}{hint}")


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()

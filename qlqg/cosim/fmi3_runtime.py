"""FMI 3.0 co-simulation units in the master: a scalar view of their variables and a slave speaking the master's calls.

The master (:mod:`qlqg.cosim.stepping`, :mod:`qlqg.cosim.instances`) and the SSP writer name
variables as FMI 2.0 scalars (``z[1]``, Real). An FMI 3.0 FMU has ``Float64`` variables
and arrays (``z`` with a ``Dimension``). Two pieces let the same master couple both:

* :func:`scalar_view` turns an FMI 3.0 model description into the FMI 2.0 shape: each
  array element is a scalar variable named ``name[i]`` (1-based, as the FMI 2.0 native
  FMUs name them), ``Float64`` is reported as ``Real``, the independent variable is left
  out, and ``outputs`` / ``initialUnknowns`` list elements; each scalar's
  ``valueReference`` is its index in the returned table ``flat`` of
  ``(FMI 3.0 value reference, element index, element count, FMI 3.0 type)``.
* :class:`FMU3Unit` is FMPy's ``fmpy.fmi3.FMU3Slave`` with the calls the master makes of
  an ``FMU2Slave`` (``setupExperiment``, ``enterInitializationMode()``, ``getReal`` /
  ``setReal`` / ``getBoolean`` on the scalar view's value references, ``doStep(t, h)``),
  each mapped onto the FMI 3.0 functions (``fmi3GetFloat64`` of whole arrays, ...).

Descriptions of FMI 1.0 / 2.0 FMUs pass through :func:`scalar_view` unchanged.
"""
from __future__ import annotations

import math

from fmpy.fmi3 import FMU3Slave

__all__ = ["FMI3_NAMES", "FMU3Unit", "read_scalar_description", "scalar_view"]

#: The FMI 3.0 function of each FMI 2.0 call the master names in its errors.
FMI3_NAMES = {"fmi2GetReal": "fmi3GetFloat64", "fmi2SetReal": "fmi3SetFloat64", "fmi2GetInteger": "fmi3GetInt32",
              "fmi2SetupExperiment": "fmi3EnterInitializationMode", "fmi2Instantiate": "fmi3InstantiateCoSimulation"}


def _size(v):
    n = 1
    for d in v.dimensions:
        if d.start is None:
            raise ValueError(f"variable {v.name!r}: a Dimension set by a structural parameter is not supported")
        n *= int(d.start)
    return n


def scalar_view(md):
    """``(view, flat)``: the FMI 2.0-shaped description of ``md`` and its scalars' table.

    For an FMI 1.0 / 2.0 description, ``(md, None)``.
    """
    from attrs import evolve
    from fmpy.model_description import Unknown

    if not str(md.fmiVersion).startswith("3."):
        return md, None
    flat, scalars, elements = [], [], {}
    for v in md.modelVariables:
        if v.causality == "independent":
            continue
        n = _size(v)
        starts = str(v.start).split() if v.start is not None and n > 1 else [v.start] * n
        if len(starts) != n:
            starts = [starts[0] if starts else None] * n
        typ = "Real" if v.type == "Float64" else v.type
        mine = []
        for i in range(n):
            s = evolve(v, name=f"{v.name}[{i + 1}]" if v.dimensions else v.name, valueReference=len(flat),
                       type=typ, dimensions=[], dimensionValueReferences=[], start=starts[i])
            flat.append((v.valueReference, i, n, v.type))
            mine.append(s)
        elements[id(v)] = mine
        scalars += mine

    def expand(unknowns):
        out = []
        for u in unknowns:
            deps = None if u.dependencies is None else [e for d in u.dependencies for e in elements.get(id(d), ())]
            out += [Unknown(variable=e, dependencies=deps, dependenciesKind=None) for e in elements.get(id(u.variable), ())]
        return out

    view = evolve(md, modelVariables=scalars, outputs=expand(md.outputs),
                  initialUnknowns=expand(md.initialUnknowns))
    return view, flat


def read_scalar_description(path, validate=False):
    """:func:`fmpy.read_model_description` of ``path`` through :func:`scalar_view`: ``(view, flat)``."""
    from fmpy import read_model_description

    return scalar_view(read_model_description(str(path), validate=validate))


class FMU3Unit(FMU3Slave):
    """``fmpy.fmi3.FMU3Slave`` answering the master's FMI 2.0-style calls (see the module).

    Parameters
    ----------
    flat : list
        The table of :func:`scalar_view`.
    **kwargs
        ``FMU3Slave``'s (``guid`` = the instantiation token, ``unzipDirectory``,
        ``modelIdentifier``, ``instanceName``).
    """

    def __init__(self, flat, **kwargs):
        super().__init__(**kwargs)
        self._flat = flat
        self._plans = {}
        self._experiment = (None, 0.0, None)

    def instantiate(self, sink=None, loggingOn=False):          # noqa: D401 (FMPy's name)
        """Instantiate (co-simulation, no event mode); the FMU's messages go to ``sink(status, category, text)``."""
        if sink is None:
            return super().instantiate(loggingOn=loggingOn)

        def log(_env, status, category, message):
            try:
                sink(int(status), category or b"", message or b"")
            except Exception:                # never raise into C
                pass
        return super().instantiate(loggingOn=loggingOn, logMessage=log)

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        """Kept for :meth:`enterInitializationMode` (FMI 3.0 has no fmi3SetupExperiment)."""
        if not math.isfinite(startTime):
            raise ValueError(f"startTime must be finite, got {startTime!r}")
        self._experiment = (tolerance, float(startTime), None if stopTime is None else float(stopTime))

    def enterInitializationMode(self, tolerance=None, startTime=None, stopTime=None):
        tol, t0, t1 = self._experiment
        super().enterInitializationMode(tolerance=tol if tolerance is None else tolerance,
                                        startTime=t0 if startTime is None else startTime,
                                        stopTime=t1 if stopTime is None else stopTime)

    def doStep(self, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint=True):
        event, terminate, _early, last = super().doStep(currentCommunicationPoint, communicationStepSize,
                                                        noSetFMUStatePriorToCurrentPoint)
        if terminate:
            raise RuntimeError(f"fmi3DoStep at t = {currentCommunicationPoint!r}: the FMU asks to terminate the "
                               f"simulation (terminateSimulation, last successful time {last!r})")
        return event, terminate, _early, last

    def _plan(self, vrs):
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            order, offset = [], {}
            for p in key:
                vr3, _i, n, _t = self._flat[p]
                if vr3 not in offset:
                    offset[vr3] = sum(self._flat_size(v) for v in order)
                    order.append(vr3)
            total = sum(self._flat_size(v) for v in order)
            plan = (order, total, [offset[self._flat[p][0]] + self._flat[p][1] for p in key])
            self._plans[key] = plan
        return plan

    def _flat_size(self, vr3):
        for v, _i, n, _t in self._flat:
            if v == vr3:
                return n
        raise KeyError(vr3)

    def getReal(self, vr):
        order, total, pick = self._plan(vr)
        values = self.getFloat64(order, total)
        return [values[i] for i in pick]

    def getBoolean(self, vr):
        order, total, pick = self._plan(vr)
        values = super().getBoolean(order, total)
        return [values[i] for i in pick]

    def getInteger(self, vr):
        raise TypeError("FMI 3.0 Integer outputs are not supported by the master (only Float64 and Boolean)")

    def setReal(self, vr, values):
        order, total, pick = self._plan(vr)
        whole = all(self._flat[p][2] == 1 for p in vr) and len(order) == len(vr)
        if whole:
            self.setFloat64(order, [float(x) for x in values])
            return
        current = self.getFloat64(order, total)      # a part of an array: set it whole
        for i, x in zip(pick, values):
            current[i] = float(x)
        self.setFloat64(order, current)

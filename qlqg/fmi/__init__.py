"""The FMI plumbing shared by the project's FMUs, written once.

* ``fmi_base.py``: the pythonfmu base class of the Python FMUs (Plant.fmu,
  Controller.fmu, ControllerLQG.fmu): value and call-order checks, statuses, life
  cycle and FMU state; with ``model_description.py``, its variable declarations and
  the completed model description. Both are shipped byte-identical in every one of
  them as ``resources/qlqg/fmi/``;
* ``fmi_core.c`` with ``fmi_core.h``: the C core of the native FMUs' FMI layers, written
  once for FMI 2.0 and 3.0 (life-cycle states and their checks, statuses, logging, value
  checks, the step, the FMU state blob);
* ``fmi2_slave.c`` and ``fmi3_slave.c``: the FMI 2.0 and 3.0 co-simulation layers over
  that core (each only its standard's entry points, types, masks and logger), with the
  standards' headers; a model plugs in through ``fmi2_model.h``.

The models themselves live with their FMUs (``plant_fmu/``, ``controller_fmu/``).
"""

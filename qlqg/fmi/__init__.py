"""The FMI plumbing shared by the project's FMUs, written once.

* ``fmi_base.py``: the pythonfmu base class of the Python FMUs (Plant.fmu,
  Controller.fmu, ControllerLQG.fmu): value and call-order checks, statuses, life
  cycle and FMU state; with ``model_description.py``, its variable declarations and
  the completed model description. Both are shipped byte-identical in every one of
  them as ``resources/qlqg/fmi/``;
* ``fmi2_slave.c`` with ``fmi2_model.h``: the C FMI 2.0 co-simulation layer of
  the native FMUs (state masks, statuses, FMU state), with the standard's headers.

The models themselves live with their FMUs (``plant_fmu/``, ``controller_fmu/``).
"""

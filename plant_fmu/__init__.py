"""The friction plant: the servo's physics once in Python, its pythonfmu slave, and its C twin.

* ``model.py``: the servo's matrices (Eq. (36)) and the exact, event-located stick-slip stepping;
* ``flow.py``: exact affine flows (balanced matrix exponential); ``modal_signal.py``: the modal
  signals of a flow and the location of their first root (the friction events);
* ``plant_slave.py``: the pythonfmu slave of ``Plant.fmu`` (plumbing: variables, checks, statuses);
* ``plant_model.c``, ``flow.c``, ``plant_fmi.c``: the C twin of the model (tested against it) and
  its FMI binding, for the native ``Plant.fmu``.

Shipped in every pythonfmu FMU of the project (``resources/plant_fmu/``): numpy only.
"""

"""The compensators of Eq. (37)-(38): the model once in Python, the pythonfmu slaves, and the C twin.

* ``model.py``: the QLQG/LTR and LQG/LTR compensators (``Compensator``), their step and ``design.json``;
* ``piecewise.py``: the odd piecewise-affine IRIDF function and the exact flow of one of its segments;
* ``controller_slave.py``: the pythonfmu slaves of ``Controller.fmu`` and ``ControllerLQG.fmu``;
* ``controller_model.c``, ``controller_fmi.c``: the C twin of the model (tested against it) and its
  FMI binding, for the native compensator FMUs;
* ``pid.py``, ``pid_slave.py``, ``pid_model.c``, ``pid_fmi.c``: the PID baseline with Coulomb
  feed-forward (``design.pid``): its model, the slave of ``ControllerPID.fmu``, its C twin.

Shipped whole in every controller FMU (``resources/controller_fmu/``): numpy and ``plant_fmu`` only.
"""

"""The names of the built artefacts: each compensator's label, FMU and SSP, the plant FMU and its parameters.

``qlqg build`` writes these files (:data:`qlqg.artefacts.pipeline.ARTEFACTS`); the
studies that run them and the figures that label them take the names from here.
"""
from __future__ import annotations

__all__ = ["COMPENSATORS", "PLANT_FMU", "PLANT_PARAMETERS"]

#: Controller key -> (label, compensator FMU, SSP system of its loop).
COMPENSATORS = {
    "qlqg": ("QLQG/LTR", "Controller.fmu", "ServoLoop.ssp"),
    "lqg": ("LQG/LTR", "ControllerLQG.fmu", "ServoLoopLQG.ssp"),
    "pid": ("PID + Coulomb FF", "ControllerPID.fmu", "ServoLoopPID.ssp"),
}

#: File name of the plant FMU.
PLANT_FMU = "Plant.fmu"

#: The plant FMU's parameters that a sweep may vary (a subset of the servo's, section 3).
PLANT_PARAMETERS = ("T_c", "J_L", "K_G", "B_m")

"""The geared position servo of the paper (section 3, Fig. 3): the one place of its physics.

Pure Python/NumPy, no FMI. Used by the plant FMU, the compensator's internal
model, the design library's default plant and the monolithic reference.
"""
from __future__ import annotations

import numpy as np

#: Section 3 parameters of the paper (SI units).
SERVO_DEFAULTS = {
    "J_m": 1.42e-5,  # motor and gearbox input inertia [kg.m2]
    "B_m": 2e-4,     # motor plus gearbox input shaft damping [N.m/(rad/s)]
    "N_G": 100.0,    # gear ratio [-]
    "K_G": 6000.0,   # gearbox stiffness at the output [N.m/rad]
    "J_L": 0.0426,   # load and gearbox output shaft inertia [kg.m2]
    "T_c": 0.1,      # load Coulomb friction magnitude [N.m]
}


def servo_matrices(J_m, B_m, N_G, K_G, J_L):
    """Linear part of the servo, Eq. (36) with the friction term taken out.

    x' = A0 x + B u + e_f * tau_f,  y = C x, with the friction torque tau_f
    (Coulomb: -T_c sgn(x2); statistically linearized: -N_c x2) entering the
    load-speed row through ``e_f = [0, 1/J_L, 0, 0]``, and acting on
    ``c_f x = x2`` with ``c_f = [0, 1, 0, 0]``. Hence N(sigma) = A0 - N_c e_f c_f.

    States: x1 load angle, x2 load speed, x3 gearbox output twist, x4 motor speed.

    Returns
    -------
    A0 : (4, 4) ndarray
    B : (4, 1) ndarray
    C : (1, 4) ndarray
    c_f : (4,) ndarray   row that forms the friction element's input (x2)
    e_f : (4,) ndarray   column through which the friction torque enters
    """
    A0 = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, K_G / J_L, 0.0],
        [0.0, -1.0, 0.0, 1.0 / N_G],
        [0.0, 0.0, -K_G / (J_m * N_G), -B_m / J_m],
    ])
    B = np.array([[0.0], [0.0], [0.0], [1.0 / J_m]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    c_f = np.array([0.0, 1.0, 0.0, 0.0])
    e_f = np.array([0.0, 1.0 / J_L, 0.0, 0.0])
    return A0, B, C, c_f, e_f

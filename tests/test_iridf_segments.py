"""design.iridf.ridf_matrix: each segment from the lower or the upper incomplete gamma function.

ridf_matrix computes every node's incomplete gamma values once and shares them
between the two segments meeting there; this checks it against the formula
written out segment by segment (scipy.special, in this file).
"""
import math

import numpy as np
from scipy.special import gammainc, gammaincc

from design import iridf


def test_ridf_matrix_takes_each_segment_from_the_lower_or_upper_gamma_function():
    # reference written out segment by segment: P-difference where a^2/(2 s^2) < 1, else Q-difference
    x = np.concatenate(([0.0], np.geomspace(1e-3, 12.0, 30)))
    sigma = np.geomspace(0.01, 30.0, 57)
    M = iridf.ridf_matrix(x, sigma)
    a, b = x[:-1], x[1:]
    for i, s in enumerate(sigma):
        A, B = a * a / (2 * s * s), b * b / (2 * s * s)

        def pd(p):
            return np.where(A < 1.0, gammainc(p, B) - gammainc(p, A), gammaincc(p, A) - gammaincc(p, B))

        J1 = s**2 * pd(1.0)
        J2 = math.sqrt(2.0) * s**3 * (math.sqrt(math.pi) / 2) * pd(1.5)
        ref = np.zeros(x.size)
        ref[:-1] += (b * J1 - J2) / (b - a)
        ref[1:] += (J2 - a * J1) / (b - a)
        ref[-1] += s**2 * math.exp(-x[-1] ** 2 / (2 * s * s))
        ref *= 2.0 / (math.sqrt(2 * math.pi) * s**3)
        np.testing.assert_allclose(M[i], ref, rtol=1e-12, atol=1e-14 * np.max(np.abs(ref)))

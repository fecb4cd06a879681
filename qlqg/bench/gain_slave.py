"""A trivial pythonfmu FMU, y = k*u: the yardstick of the doStep benchmarks.

Deliberately a bare ``pythonfmu.Fmi2Slave`` with pythonfmu's default plumbing
(no checks, no state handling, pythonfmu's own model description): it measures
the cost of one FMI round trip through FMPy and pythonfmu, to which the plant
and controller FMUs are compared (``qlqg.bench.bench_fmu.plant_ratio``). It is not
meant to pass FMI checkers and is not shipped with the product.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Gain(Fmi2Slave):
    """y = k*u, no direct dynamics."""

    description = "Benchmark yardstick: y = k*u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.k = 1.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u
        return True

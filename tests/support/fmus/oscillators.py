"""N independent mass-spring-dampers as one FMI 3.0 Co-Simulation FMU with array variables,
packaged by pythonfmu3 in the tests: ``n`` is a structural parameter that sizes the arrays
F[n] (input, N), x[n], v[n] (outputs, m and m/s) and k[n] (parameter, N/m); unit masses,
damping c.  Each communication step is one semi-implicit Euler step per substep."""

import numpy as np
from pythonfmu3 import Dimension, Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, UInt64


class Oscillators(Fmi3Slave):
    author = "hil-cosim tests"
    description = "n oscillators as arrays: forces in; positions and velocities out"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.c = 2.0
        self._size(3)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(UInt64("n", causality=Fmi3Causality.structuralParameter,
                                      variability=Fmi3Variability.fixed, start=3, getter=lambda: self.n,
                                      setter=self._size))
        self.register_variable(Float64("c", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                       start=2.0))
        dims = [Dimension(valueReference="1")]
        for name, causality, variability in (("k", Fmi3Causality.parameter, Fmi3Variability.tunable),
                                             ("F", Fmi3Causality.input, Fmi3Variability.continuous),
                                             ("x", Fmi3Causality.output, Fmi3Variability.continuous),
                                             ("v", Fmi3Causality.output, Fmi3Variability.continuous)):
            # explicit getters and setters: pythonfmu3's default array setter calls numpy's
            # reshape(newshape=...), which numpy 2.4 no longer takes
            self.register_variable(Float64(name, causality=causality, variability=variability, dimensions=dims,
                                           getter=lambda name=name: getattr(self, name).tolist(),
                                           setter=lambda value, name=name: setattr(self, name,
                                                                                   np.array(value, dtype=float))))

    def _size(self, n):
        self.n = int(n)
        self.k = 100.0 * np.arange(1, self.n + 1)
        self.F, self.x, self.v = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)

    def do_step(self, current_time, step_size):
        h = step_size / 10
        for _ in range(10):
            self.v = self.v + h * (self.F - self.c * self.v - self.k * self.x)
            self.x = self.x + h * self.v
        return True

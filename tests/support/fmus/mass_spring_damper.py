"""A mass-spring-damper as an FMI 3.0 Co-Simulation FMU, packaged by pythonfmu3 in the tests:
force F [N] in; position x [m] and velocity v [m/s] out.  m x'' + c x' + k x = F, integrated
by RK4 in ``substeps`` steps per communication step."""

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, Int32


class MassSpringDamper(Fmi3Slave):
    author = "hil-cosim tests"
    description = "mass-spring-damper: force in; position and velocity out"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.F, self.x, self.v = 0.0, 0.0, 0.0
        self.m, self.k, self.c = 1.0, 100.0, 4.0
        self.substeps = 10
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("F", causality=Fmi3Causality.input, variability=Fmi3Variability.continuous,
                                       start=0.0, unit="N"))
        for name, unit in (("x", "m"), ("v", "m/s")):
            self.register_variable(Float64(name, causality=Fmi3Causality.output,
                                           variability=Fmi3Variability.continuous, unit=unit))
        for name in ("m", "k", "c"):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.tunable, start=getattr(self, name)))
        self.register_variable(Int32("substeps", causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed,
                                     start=10))

    def _accel(self, x, v):
        return (self.F - self.c * v - self.k * x) / self.m

    def do_step(self, current_time, step_size):
        h = step_size / self.substeps
        x, v = self.x, self.v
        for _ in range(self.substeps):
            a1 = self._accel(x, v)
            a2 = self._accel(x + h / 2 * v, v + h / 2 * a1)
            a3 = self._accel(x + h / 2 * (v + h / 2 * a1), v + h / 2 * a2)
            a4 = self._accel(x + h * (v + h / 2 * a2), v + h * a3)
            x += h / 6 * (v + 2 * (v + h / 2 * a1) + 2 * (v + h / 2 * a2) + (v + h * a3))
            v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.x, self.v = x, v
        return True

"""A first-order lag y' = u - y as an FMI 2.0 Co-Simulation FMU (pythonfmu), with an Integer
output ``steps`` (the steps taken: not for a Real-only channel map), which
misbehaves from ``fail_at`` [s] on, as ``mode`` says: 1 its doStep raises (status error),
2 it discards, 3 it sleeps ``sleep`` seconds each step (slower than a 1 ms period), 4 it
crashes the process (a segmentation fault)."""

import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class Faulty(Fmi2Slave):
    author = "hil-cosim tests"
    description = "a first-order lag that fails on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y = 0.0, 0.0
        self.fail_at, self.mode, self.sleep = 0.5, 0, 0.002
        self.steps = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output))
        for name in ("fail_at", "sleep"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        self.y += step_size * (self.u - self.y)
        self.steps += 1
        if current_time + 1e-9 >= self.fail_at:
            if self.mode == 1:
                raise RuntimeError("the model diverged")
            if self.mode == 2:
                return False
            if self.mode == 3:
                time.sleep(self.sleep)
            if self.mode == 4:
                import ctypes

                ctypes.string_at(0)
        return True

"""Joint-space PI control of the Stewart platform, one loop per leg (Vargas (2021), Table 7.4;
docs/models/stewart-control.md#pi): u = K_p e + K_i int(e) dt, e = q_d - q [m], then dead-zone
compensation (eq. (4.30)) and +-10 V."""

from __future__ import annotations

import numpy as np

from controller_service.controllers.base import (Command, NumberTunables, Rig, StewartMeasurement, check_names,
                                                  parameter)
from plant_fmu.params import StewartParams
from plant_fmu.stewart.actuator import dead_zone_compensation


class StewartPI(NumberTunables):
    """Tunable live: the gains and the compensation band (the integral stays as it is)."""

    kind = "stewart"
    NAME = "stewart-pi"
    PARAMETERS = ("kp", "ki", "l_c", "model")
    TUNABLE = ("kp", "ki", "l_c")

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "stewart-pi", self.PARAMETERS)
        self.kp = parameter(parameters, "kp", 500.0)  # V/m
        self.ki = parameter(parameters, "ki", 5.0)  # V/(m s)
        self.l_c = parameter(parameters, "l_c", 0.05)  # V, dead-zone compensation band
        self.model = StewartParams.defaults(**parameters.get("model", {}))
        self.dt = rig.period
        self.integral = np.zeros(6)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def step(self, m: StewartMeasurement) -> Command:
        error = m.ref_leg - m.leg_length
        self.integral += error * self.dt
        u = self.kp * error + self.ki * self.integral
        u = dead_zone_compensation(u, self.model, self.l_c)
        return Command(np.clip(u, -10.0, 10.0))

"""A proportional controller of the Stewart platform's six legs, with a feed-forward of the
reference leg velocity: a controller of one's own, run with
``--set 'controller.name="leg_p:LegP"'`` while this file's folder is on PYTHONPATH."""

import numpy as np

from controller_service.controllers.base import Command, Rig, StewartMeasurement, check_names, parameter


class LegP:
    kind = "stewart"                     # the plant it controls: "stewart" or "arm"
    PARAMETERS = ("kp", "kv")            # what [controller.parameters] may hold

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "leg_p:LegP", self.PARAMETERS)  # a misspelt name is refused
        self.kp = parameter(parameters, "kp", 500.0)   # V per m of leg error
        self.kv = parameter(parameters, "kv", 20.0)    # V per m/s of reference leg velocity
        self.period = rig.period                       # s, the loop period

    def reset(self) -> None:
        """Before the run's first tick."""

    def step(self, m: StewartMeasurement) -> Command:
        """One tick: measured legs in, six valve voltages out."""
        volts = self.kp * (m.ref_leg - m.leg_length) + self.kv * m.ref_leg_rate
        return Command(np.clip(volts, -10.0, 10.0))

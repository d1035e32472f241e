"""Joint PD control of the 2-DOF arm with gravity compensation on the nominal model:
tau = K_p (theta_d - theta) + K_d (omega_d - omega) + g_hat(theta) [N m], sent as
amplifier volts tau / gain, saturated at +-10 V."""

from __future__ import annotations

import numpy as np

from controller_service.controllers.base import (ArmMeasurement, Command, NumberTunables, Rig, check_names, parameter,
                                                  setting)
from plant_fmu.arm.dynamics import gravity_terms
from plant_fmu.params import ArmParams


class ArmPD(NumberTunables):
    """Tunable live: the gains."""

    kind = "arm"
    NAME = "arm-pd"
    PARAMETERS = ("kp", "kd", "gravity_compensation", "model")
    TUNABLE = ("kp", "kd")

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "arm-pd", self.PARAMETERS)
        self.kp = parameter(parameters, "kp", 40.0)  # N m/rad
        self.kd = parameter(parameters, "kd", 4.0)  # N m s/rad
        self.gravity_compensation = setting(parameters, "gravity_compensation", "bool", True)
        self.model = ArmParams.defaults(**parameters.get("model", {}))
        self.gain = rig.amplifier_gain

    def reset(self) -> None:
        pass

    def step(self, m: ArmMeasurement) -> Command:
        tau = self.kp * (m.ref_theta - m.theta) + self.kd * (m.ref_omega - m.omega)
        if self.gravity_compensation:
            tau = tau + gravity_terms(m.theta, self.model)
        return Command(np.clip(tau / self.gain, -10.0, 10.0))

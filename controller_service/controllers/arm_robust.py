"""Computed torque on the (identified) arm model plus a robust state-feedback gain (SPEC 3;
arm seed A-49 .. A-53, A-71 .. A-75):

    tau = M_hat(theta) (theta_d_dd - u) + n_hat(theta, omega),  u = -K x,
    x = [e1, e2, e1_dot, e2_dot],  e = theta_d - theta  [rad, rad/s],

so that with a perfect model e_dd = u.  K (2 x 4, rad/s^2 per rad and per rad/s) is the
``K`` parameter, as written by ``hil design arm --json``; ``K = [[kp, 0, kd, 0], [0, kp, 0, kd]]``
is a computed-torque PD.  ``model``: the controller's model parameters (ArmParams names,
e.g. the identified ``{m1 = ..., m2 = ..., c_coulomb = [...], v_viscous = [...]}``).

n_hat = v + g + f_hat: Coriolis, gravity and friction of the model at the measured angles and
velocities; the Coulomb term uses c_i tanh(omega_i / friction_speed) [rad/s] of the measured
(noisy) velocity.  Sent as amplifier volts tau / gain, saturated at +-10 V.
"""

from __future__ import annotations

import numpy as np

from controller_service.controllers.base import ArmMeasurement, Command, Rig, parameter
from controller_service.models.arm import friction_torque, gravity_terms, mass_matrix, velocity_terms
from controller_service.models.params import ArmParams


def gain_matrix(value) -> np.ndarray:
    """K (2, 4) from a nested list, with a clear error for any other shape or a non-finite entry."""
    try:
        K = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"controller.parameters.K must be a 2 x 4 table of numbers, got {value!r}") from None
    if K.shape != (2, 4) or not np.all(np.isfinite(K)):
        raise ValueError(f"controller.parameters.K must be a 2 x 4 table of finite numbers, got {value!r}")
    return K


class ArmRobust:
    kind = "arm"

    def __init__(self, parameters: dict, rig: Rig):
        if "K" not in parameters:
            raise ValueError("controller.parameters.K is required (2 x 4, e.g. from `hil design arm --json`)")
        self.K = gain_matrix(parameters["K"])
        self.friction_speed = parameter(parameters, "friction_speed", 0.02)  # rad/s
        if self.friction_speed <= 0:
            raise ValueError("controller.parameters.friction_speed must be > 0 [rad/s]")
        self.model = ArmParams.defaults(**parameters.get("model", {}), w_stick=self.friction_speed)
        self.gain = rig.amplifier_gain

    def reset(self) -> None:
        pass

    def step(self, m: ArmMeasurement) -> Command:
        x = np.concatenate([m.ref_theta - m.theta, m.ref_omega - m.omega])
        u = -self.K @ x
        n_hat = (velocity_terms(m.theta, m.omega, self.model) + gravity_terms(m.theta, self.model)
                 + friction_torque(m.omega, self.model))
        tau = mass_matrix(m.theta, self.model) @ (m.ref_alpha - u) + n_hat
        return Command(np.clip(tau / self.gain, -10.0, 10.0))

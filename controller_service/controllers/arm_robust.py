"""Computed torque on the (identified) arm model plus a robust state-feedback gain (Costa
(2016), eqs. (49) .. (53), (71) .. (75); docs/models/arm.md#error-dynamics):

    tau = M_hat(theta) (theta_d_dd - u) + n_hat(theta, omega),  u = -K x,
    x = [e1, e2, e1_dot, e2_dot],  e = theta_d - theta  [rad, rad/s],

so that with a perfect model e_dd = u.  K (2 x 4, rad/s^2 per rad and per rad/s) is the
``K`` parameter, as written by ``hil design arm --json``; ``K = [[kp, 0, kd, 0], [0, kp, 0, kd]]``
is a computed-torque PD.  ``model``: the controller's model parameters (ArmParams names,
e.g. the identified ``{m1 = ..., m2 = ..., c_coulomb = [...], v_viscous = [...]}``).

n_hat = v + g + f_hat: Coriolis, gravity and friction of the model at the measured angles and
velocities (:func:`plant_fmu.arm.dynamics.inverse_dynamics`); the Coulomb term is the
model's c_i tanh(omega_i / w_stick) of the measured (noisy) velocity, w_stick = 0.02 rad/s
unless ``model`` says otherwise (0.05 leaves the slow designs short of settling in 30 s).  Sent as amplifier volts tau / gain, saturated at +-10 V.
"""

from __future__ import annotations

import numpy as np

from controller_service.controllers.base import ArmMeasurement, Command, Rig, check_names
from plant_fmu.arm.dynamics import inverse_dynamics
from plant_fmu.params import ArmParams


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
    PARAMETERS = ("K", "model")

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "arm-robust", self.PARAMETERS)
        if "K" not in parameters:
            raise ValueError("controller.parameters.K is required (2 x 4, e.g. from `hil design arm --json`)")
        self.K = gain_matrix(parameters["K"])
        self.model = ArmParams.defaults(**parameters.get("model", {}))
        if not self.model.w_stick > 0:
            raise ValueError("controller.parameters.model.w_stick must be > 0 [rad/s]")
        self.gain = rig.amplifier_gain

    def reset(self) -> None:
        pass

    def step(self, m: ArmMeasurement) -> Command:
        x = np.concatenate([m.ref_theta - m.theta, m.ref_omega - m.omega])
        u = -self.K @ x
        tau = inverse_dynamics(m.theta, m.omega, m.ref_alpha - u, self.model)
        return Command(np.clip(tau / self.gain, -10.0, 10.0))

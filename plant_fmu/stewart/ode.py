"""The whole hydraulic Stewart plant as one ODE (docs/models/stewart-dynamics.md#plant-ode,
equation numbers of Vargas (2021)): a second implementation, in
numpy, that the tests compare the C FMU against.

State (42,) = [pose (6), pose_rate (6), P1 (6), P2 (6), spool (6), spool_rate (6),
               friction_speed (6)]  -- the order of the [[state]] table of model.toml
  pose = [p_x, p_y, p_z, alpha, beta, gamma] (m, rad), P1/P2 chamber pressures [Pa],
  spool position in volts [V] and its rate [V/s] (used only when p.valve_dynamics),
  friction_speed: rod speed remembered by the Stribeck level [m/s], a first-order lag of
  |x_d| with time constant tau_friction (memoryless when tau_friction <= 0).
Input u (6,): valve voltages [V].  The top is integrated in task space (no FK inside):
  (M + J^T M_p J) X_dd = J^T (F_h - F_a + F_stop - F_g) - (C + J^T M_p J_dot) X_dot - G.
Time t [s] enters only through the payload step: payload_step_mass rides on the top from
payload_step_time on (``payload_at``), as in the FMU.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant_fmu.stewart import actuator as act
from plant_fmu.params import StewartParams
from plant_fmu.stewart.dynamics import gravity_vector, rod_gravity_of_legs, task_space_acceleration
from plant_fmu.stewart.kinematics import _kin

__all__ = [
    "STATE_NAMES",
    "STATE_SIZE",
    "SLICES",
    "split_state",
    "payload_at",
    "state_derivative",
    "initial_state",
    "static_leg_forces",
    "outputs",
    "rk4_step",
]

STATE_NAMES = ("pose", "pose_rate", "P1", "P2", "spool", "spool_rate", "friction_speed")
STATE_SIZE = 6 * len(STATE_NAMES)
SLICES = {name: slice(6 * k, 6 * k + 6) for k, name in enumerate(STATE_NAMES)}


def split_state(state):
    """Views (pose, pose_rate, P1, P2, spool, spool_rate, friction_speed) of a (42,) state."""
    s = np.asarray(state, dtype=float)
    if s.shape != (STATE_SIZE,):
        raise ValueError(f"state must have shape ({STATE_SIZE},), got {s.shape}")
    return tuple(s[6 * k : 6 * k + 6] for k in range(len(STATE_NAMES)))


def _valve_input(u, spool, p: StewartParams):
    return spool if p.valve_dynamics else np.asarray(u, dtype=float)


def payload_at(p: StewartParams, t: float) -> StewartParams:
    """The parameters at time t [s]: payload_mass + payload_step_mass from payload_step_time on."""
    if t >= p.payload_step_time and p.payload_step_mass != 0.0:
        return dataclasses.replace(p, payload_mass=p.payload_mass + p.payload_step_mass)
    return p


def state_derivative(state, u, p: StewartParams, t: float = 0.0) -> np.ndarray:
    """d state / dt (42,) for valve voltages u (6,) [V] at time t [s]."""
    p = payload_at(p, t)
    X, X_dot, P1, P2, spool, spool_rate, fr_speed = split_state(state)
    u = np.broadcast_to(np.asarray(u, dtype=float), (6,))
    S, L, _, J, _, J_dot = _kin(X, p, 2, X_dot)
    x = L - p.l_min  # piston position
    x_d = J @ X_dot  # rod velocity = leg rate (eq. (3.14))
    u_e = act.dead_zone(_valve_input(u, spool, p), p)  # section 4.3.7
    P1_d, P2_d = act.pressure_rates(u_e, P1, P2, x, x_d, p)  # eqs. (4.9) .. (4.17), and the leak
    F_h = act.hydraulic_force(P1, P2, p)  # eq. (4.18)
    F_a = act.friction_force(x_d, p, _remembered(fr_speed, p))  # eqs. (6.3) / (6.4)
    F_stop, _ = act.end_stop_force(x, x_d, p)
    F_g = rod_gravity_of_legs(S, L, p)  # eq. (5.8)
    X_dd = task_space_acceleration(X, X_dot, F_h - F_a + F_stop, p, J=J, J_dot=J_dot, F_g=F_g)
    out = np.empty(STATE_SIZE)
    out[0:6] = X_dot
    out[6:12] = X_dd
    out[12:18] = P1_d
    out[18:24] = P2_d
    out[24:30] = spool_rate
    if p.valve_dynamics:  # eq. (4.1): spool'' = omega_v^2 (u - spool) - 2 xi_v omega_v spool'
        out[30:36] = p.omega_v**2 * (u - spool) - 2.0 * p.xi_v * p.omega_v * spool_rate
    else:  # the spool rests where it started (centred) and is not used
        out[30:36] = 0.0
    out[36:42] = act.friction_speed_rate(x_d, fr_speed, p)  # memory of the Stribeck level
    return out


def _remembered(fr_speed, p: StewartParams):
    """Speed the Stribeck level sees: the friction_speed state, or |x_d| without memory."""
    return fr_speed if p.tau_friction > 0.0 else None


def static_leg_forces(X, p: StewartParams) -> np.ndarray:
    """Leg forces f (6,) [N] that hold the top at rest at pose X: J^T (f - F_g) = G."""
    S, L, _, J = _kin(np.asarray(X, dtype=float), p, 1)
    F_g = rod_gravity_of_legs(S, L, p)
    return np.linalg.solve(J.T, gravity_vector(p)) + F_g


def initial_state(p: StewartParams) -> np.ndarray:
    """State at rest at pose_start, P2 = P2_start, P1 in static equilibrium, spool and
    friction_speed at 0.

    P1 = (f + P2 A_2) / A_1 with f = J^-T G + F_g, so the top neither accelerates nor do the
    pressures change while u = 0.
    """
    X0 = np.asarray(p.pose_start, dtype=float)
    f = static_leg_forces(X0, p)
    s = np.zeros(STATE_SIZE)
    s[0:6] = X0
    s[18:24] = p.P2_start
    s[12:18] = (f + s[18:24] * p.A_2) / p.A_1
    return s


def outputs(state, u, p: StewartParams) -> dict[str, np.ndarray]:
    """Plant outputs of the FMU: leg_length [m], leg_velocity [m/s], hydraulic_force [N],
    friction_force [N], end_stop (1.0 while a piston presses on a stop, else 0.0), each (6,)."""
    X, X_dot, P1, P2, _, _, fr_speed = split_state(state)
    _, L, _, J = _kin(X, p, 1)
    x = L - p.l_min
    x_d = J @ X_dot
    _, contact = act.end_stop_force(x, x_d, p)
    return {
        "leg_length": L,
        "leg_velocity": x_d,
        "hydraulic_force": act.hydraulic_force(P1, P2, p),
        "friction_force": act.friction_force(x_d, p, _remembered(fr_speed, p)),
        "end_stop": contact.astype(float),
    }


def rk4_step(state, u, dt: float, p: StewartParams, t: float = 0.0) -> np.ndarray:
    """One classical Runge-Kutta 4 step from t to t + dt [s] with u held constant (as the FMU's solver)."""
    s = np.asarray(state, dtype=float)
    k1 = state_derivative(s, u, p, t)
    k2 = state_derivative(s + 0.5 * dt * k1, u, p, t + 0.5 * dt)
    k3 = state_derivative(s + 0.5 * dt * k2, u, p, t + 0.5 * dt)
    k4 = state_derivative(s + dt * k3, u, p, t + dt)
    return s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

"""2-DOF planar arm (Costa (2016), eqs. (1) .. (33), Table 1; docs/models/arm.md).

Frame: base at the origin, x horizontal, y up; gravity a_g along -y.  theta = [theta_1,
theta_2] [rad]: theta_1 of link 1 from the x axis, theta_2 of link 2 relative to link 1
(counter-clockwise positive).  Point masses m1, m2 at the tips of links 1 and 2.
omega = theta_dot [rad/s], tau = joint torques [N m].  Functions broadcast over leading axes
(theta of shape (..., 2)).
"""

from __future__ import annotations

import numpy as np

from plant_fmu.params import ArmParams

__all__ = [
    "tip_position",
    "inverse_kinematics",
    "jacobian",
    "mass_matrix",
    "coriolis_matrix",
    "velocity_terms",
    "gravity_terms",
    "friction_torque",
    "forward_dynamics",
    "inverse_dynamics",
    "energy",
]


def _split(theta):
    th = np.asarray(theta, dtype=float)
    if th.shape[-1:] != (2,):
        raise ValueError(f"joint vectors must have shape (..., 2), got {th.shape}")
    return th[..., 0], th[..., 1]


def tip_position(theta, p: ArmParams) -> np.ndarray:
    """End-effector [x, y] (..., 2) [m] (eq. (1)): x = l1 c1 + l2 c12, y = l1 s1 + l2 s12."""
    t1, t2 = _split(theta)
    return np.stack(
        [p.l1 * np.cos(t1) + p.l2 * np.cos(t1 + t2), p.l1 * np.sin(t1) + p.l2 * np.sin(t1 + t2)],
        axis=-1,
    )


def inverse_kinematics(x, y, p: ArmParams, elbow: str = "down") -> np.ndarray:
    """Joint angles (..., 2) [rad] that put the tip at (x, y) [m] (eq. (2), both solutions).

    elbow='down': theta_2 = +acos(D) >= 0 (the thesis' eq. (2) solution; reaching towards +x the
    elbow lies below the shoulder-tip line); elbow='up': theta_2 = -acos(D) <= 0.
    D = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2).  Out of reach (|D| > 1): ValueError.
    """
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow must be 'up' or 'down', got {elbow!r}")
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    D = (x * x + y * y - p.l1**2 - p.l2**2) / (2.0 * p.l1 * p.l2)
    if np.any(np.abs(D) > 1.0 + 1e-12):
        raise ValueError("target out of the arm's reach")
    t2 = np.arccos(np.clip(D, -1.0, 1.0))
    if elbow == "up":
        t2 = -t2
    t1 = np.arctan2(y, x) - np.arctan2(p.l2 * np.sin(t2), p.l1 + p.l2 * np.cos(t2))
    t1 = (t1 + np.pi) % (2.0 * np.pi) - np.pi  # wrap to [-pi, pi)
    return np.stack(np.broadcast_arrays(t1, t2), axis=-1)


def jacobian(theta, p: ArmParams) -> np.ndarray:
    """Tip Jacobian d[x, y]/d theta (..., 2, 2) (eq. (3)); singular at theta_2 = 0, +-pi."""
    t1, t2 = _split(theta)
    s1, c1, s12, c12 = np.sin(t1), np.cos(t1), np.sin(t1 + t2), np.cos(t1 + t2)
    J = np.stack(
        [-p.l1 * s1 - p.l2 * s12, -p.l2 * s12, p.l1 * c1 + p.l2 * c12, p.l2 * c12], axis=-1
    )
    return J.reshape(J.shape[:-1] + (2, 2))


def mass_matrix(theta, p: ArmParams) -> np.ndarray:
    """M(theta) (..., 2, 2) [kg m^2] (eqs. (22) .. (33))."""
    _, t2 = _split(theta)
    c2 = np.cos(t2)
    m1, m2, l1, l2 = p.m1, p.m2, p.l1, p.l2
    m11 = (m1 + m2) * l1**2 + m2 * l2**2 + 2.0 * m2 * l1 * l2 * c2
    m12 = m2 * l2**2 + m2 * l1 * l2 * c2
    m22 = np.full_like(c2, m2 * l2**2)
    M = np.stack([m11, m12, m12, m22], axis=-1)
    return M.reshape(M.shape[:-1] + (2, 2))


def coriolis_matrix(theta, omega, p: ArmParams) -> np.ndarray:
    """C(theta, omega) (..., 2, 2) from the Christoffel symbols of M: v = C omega, M_dot - 2C skew.

    With h = m2 l1 l2 sin(theta_2): C = [[-h w2, -h (w1 + w2)], [h w1, 0]].
    """
    _, t2 = _split(theta)
    w1, w2 = _split(omega)
    h = p.m2 * p.l1 * p.l2 * np.sin(t2)
    C = np.stack([-h * w2, -h * (w1 + w2), h * w1, np.zeros_like(h * w1)], axis=-1)
    return C.reshape(C.shape[:-1] + (2, 2))


def velocity_terms(theta, omega, p: ArmParams) -> np.ndarray:
    """Coriolis/centrifugal torques v (..., 2) [N m] (eq. (43), corrected as in
    docs/models/arm.md#identification):
    v = [-m2 l1 l2 (2 w1 w2 + w2^2) s2, m2 l1 l2 w1^2 s2]."""
    _, t2 = _split(theta)
    w1, w2 = _split(omega)
    h = p.m2 * p.l1 * p.l2 * np.sin(t2)
    return np.stack([-h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1], axis=-1)


def gravity_terms(theta, p: ArmParams) -> np.ndarray:
    """Gravity torques g (..., 2) [N m], gravity a_g along -y:
    g = [(m1+m2) a_g l1 c1 + m2 a_g l2 c12, m2 a_g l2 c12]."""
    t1, t2 = _split(theta)
    c1, c12 = np.cos(t1), np.cos(t1 + t2)
    g2 = p.m2 * p.a_g * p.l2 * c12
    return np.stack([(p.m1 + p.m2) * p.a_g * p.l1 * c1 + g2, g2], axis=-1)


def friction_torque(omega, p: ArmParams, regularised: bool = True) -> np.ndarray:
    """Joint friction f (..., 2) [N m]: v_i w_i + c_i tanh(w_i / w_stick), or c_i sgn(w_i) if not
    regularised (eq. (33))."""
    w = np.asarray(omega, dtype=float)
    v = np.asarray(p.v_viscous)
    c = np.asarray(p.c_coulomb)
    coul = np.tanh(w / p.w_stick) if regularised else np.sign(w)
    return v * w + c * coul


def forward_dynamics(theta, omega, tau, p: ArmParams, regularised: bool = True) -> np.ndarray:
    """theta_dd (..., 2) [rad/s^2] from M theta_dd + v + g + f = tau."""
    M = mass_matrix(theta, p)
    rhs = (
        np.asarray(tau, dtype=float)
        - velocity_terms(theta, omega, p)
        - gravity_terms(theta, p)
        - friction_torque(omega, p, regularised)
    )
    return np.linalg.solve(M, rhs[..., None])[..., 0]


def inverse_dynamics(theta, omega, theta_dd, p: ArmParams, regularised: bool = True) -> np.ndarray:
    """tau (..., 2) [N m] = M theta_dd + v + g + f."""
    M = mass_matrix(theta, p)
    a = np.asarray(theta_dd, dtype=float)
    return (
        (M @ a[..., None])[..., 0]
        + velocity_terms(theta, omega, p)
        + gravity_terms(theta, p)
        + friction_torque(omega, p, regularised)
    )


def energy(theta, omega, p: ArmParams) -> np.ndarray:
    """Kinetic + potential energy [J]; potential zero at y = 0 (m1 a_g y1 + m2 a_g y2)."""
    t1, t2 = _split(theta)
    w = np.asarray(omega, dtype=float)
    M = mass_matrix(theta, p)
    kin = 0.5 * (w[..., None, :] @ M @ w[..., :, None])[..., 0, 0]
    y1 = p.l1 * np.sin(t1)
    y2 = y1 + p.l2 * np.sin(t1 + t2)
    return kin + p.a_g * (p.m1 * y1 + p.m2 * y2)

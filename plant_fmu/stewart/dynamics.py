"""Rigid-body dynamics of the Stewart platform's top, task and joint space (Vargas (2021),
chapters 3 and 5; docs/models/stewart-dynamics.md).

Task space (eq. (3.53)): M(X) X_dd + C(X, X_dot) X_dot + G = J^T tau, tau = axial forces the legs
apply to the top [N].  X = [p_x, p_y, p_z, alpha, beta, gamma] (m, rad), base frame z up.
The top has mass m + payload_mass (payload: point mass at the top-frame origin, no inertia)
and principal inertias I_x, I_y, I_z about the top-frame axes.  Each leg adds its piston rod
mass m_p moving along the leg (eq. (5.8)); other leg inertia is neglected.

Single pose per call (shapes (6,), (6, 6)); these are meant for a controller's 1 ms tick.
"""

from __future__ import annotations

import math

import numpy as np

from plant_fmu.params import StewartParams
from plant_fmu.stewart.kinematics import _check_pose, _kin

__all__ = [
    "mass_matrix",
    "mass_matrix_partials",
    "coriolis_matrix",
    "gravity_vector",
    "rod_gravity",
    "rod_gravity_of_legs",
    "joint_space_dynamics",
    "task_space_acceleration",
    "kinetic_energy",
]


def mass_matrix(X, p: StewartParams) -> np.ndarray:
    """M(X) (6, 6) [kg, kg m^2] (eq. (3.67)), translational mass m + payload_mass."""
    X = _check_pose(X)
    cb, sb = math.cos(X[4]), math.sin(X[4])
    cg, sg = math.cos(X[5]), math.sin(X[5])
    Ix, Iy, Iz = p.I_x, p.I_y, p.I_z
    M = np.zeros((6, 6))
    M[0, 0] = M[1, 1] = M[2, 2] = p.m + p.payload_mass
    M[3, 3] = Ix * cb * cb * cg * cg + Iy * cb * cb * sg * sg + Iz * sb * sb  # eq. (3.67) m44
    M[3, 4] = M[4, 3] = (Ix - Iy) * cb * cg * sg  # m45
    M[3, 5] = M[5, 3] = Iz * sb  # m46
    M[4, 4] = Ix * sg * sg + Iy * cg * cg  # m55 (m56 = 0)
    M[5, 5] = Iz  # m66
    return M


def mass_matrix_partials(X, p: StewartParams) -> np.ndarray:
    """D[k, i, j] = dM_ij / dX_k, shape (6, 6, 6); only k = 4 (beta), 5 (gamma) are non-zero."""
    X = _check_pose(X)
    D = np.zeros((6, 6, 6))
    D[3:, 3:, 3:] = _rot_partials(X, p)
    return D


def _rot_partials(X, p: StewartParams) -> np.ndarray:
    """dM_rot / d(alpha, beta, gamma), shape (3, 3, 3), from eq. (3.67) (cf. K_1..K_3, eqs. (3.69) .. (3.71))."""
    cb, sb = math.cos(X[4]), math.sin(X[4])
    cg, sg = math.cos(X[5]), math.sin(X[5])
    Ix, Iy, Iz = p.I_x, p.I_y, p.I_z
    D = np.zeros((3, 3, 3))
    # d/dbeta
    D[1, 0, 0] = -2.0 * cb * sb * (Ix * cg * cg + Iy * sg * sg - Iz)  # = 2 K_1
    D[1, 0, 1] = D[1, 1, 0] = -(Ix - Iy) * sb * cg * sg
    D[1, 0, 2] = D[1, 2, 0] = Iz * cb
    # d/dgamma
    D[2, 0, 0] = -2.0 * cb * cb * cg * sg * (Ix - Iy)  # = 2 K_2
    D[2, 0, 1] = D[2, 1, 0] = (Ix - Iy) * cb * (cg * cg - sg * sg)  # = 2 K_3
    D[2, 1, 1] = 2.0 * (Ix - Iy) * sg * cg
    return D


def coriolis_matrix(X, X_dot, p: StewartParams) -> np.ndarray:
    """C(X, X_dot) (6, 6) from the Christoffel symbols of M (eqs. (3.51), (3.52)).

    c_ij = sum_k c_ijk X_dot_k, c_ijk = (dM_ij/dX_k + dM_ik/dX_j - dM_jk/dX_i) / 2, so that
    M_dot - 2C is skew-symmetric.  Only the rotational block is non-zero.
    """
    X = _check_pose(X)
    X_dot = _check_pose(X_dot)
    cb, sb = math.cos(X[4]), math.sin(X[4])
    cg, sg = math.cos(X[5]), math.sin(X[5])
    Ix, Iy, Iz = p.I_x, p.I_y, p.I_z
    wa, wb, wg = float(X_dot[3]), float(X_dot[4]), float(X_dot[5])
    # non-zero partials of the rotational block of eq. (3.67) (D_alpha = 0):
    # Db = dM/dbeta = [[b00, b01, b02], [b01, 0, 0], [b02, 0, 0]]
    # Dg = dM/dgamma = [[g00, g01, 0], [g01, g11, 0], [0, 0, 0]]
    b00 = -2.0 * cb * sb * (Ix * cg * cg + Iy * sg * sg - Iz)  # 2 K_1 (eq. (3.69))
    b01 = -(Ix - Iy) * sb * cg * sg
    b02 = Iz * cb
    g00 = -2.0 * cb * cb * cg * sg * (Ix - Iy)  # 2 K_2 (eq. (3.70))
    g01 = (Ix - Iy) * cb * (cg * cg - sg * sg)  # 2 K_3 (eq. (3.71))
    g11 = 2.0 * (Ix - Iy) * sg * cg
    # T1[i][j] = sum_k dM_ij/dX_k w_k and Dw[i][j] = sum_k dM_jk/dX_i w_k, so
    # c_ij = (T1[i][j] + Dw[j][i] - Dw[i][j]) / 2 (eqs. (3.51), (3.52))
    T1 = ((wb * b00 + wg * g00, wb * b01 + wg * g01, wb * b02),
          (wb * b01 + wg * g01, wg * g11, 0.0),
          (wb * b02, 0.0, 0.0))  # fmt: skip
    Dw = ((0.0, 0.0, 0.0),
          (b00 * wa + b01 * wb + b02 * wg, b01 * wa, b02 * wa),
          (g00 * wa + g01 * wb, g01 * wa + g11 * wb, 0.0))  # fmt: skip
    C = np.zeros((6, 6))
    C[3:, 3:] = [[0.5 * (T1[i][j] + Dw[j][i] - Dw[i][j]) for j in range(3)] for i in range(3)]
    return C


def gravity_vector(p: StewartParams) -> np.ndarray:
    """G = [0, 0, (m + payload_mass) g, 0, 0, 0] [N] (eq. (3.66); the 12.3 mm c.o.m. offset is neglected)."""
    G = np.zeros(6)
    G[2] = (p.m + p.payload_mass) * p.g
    return G


def rod_gravity(X, p: StewartParams) -> np.ndarray:
    """F_g (6,) [N]: weight of each piston rod along its leg axis at pose X (eqs. (4.27), (5.8))."""
    return rod_gravity_of_legs(*_kin(_check_pose(X), p, 0), p)


def rod_gravity_of_legs(S, L, p: StewartParams) -> np.ndarray:
    """F_g = m_p g u_z [N] from leg vectors S (6, 3) [m] and lengths L (6,) [m], u = S / L."""
    return p.m_p * p.g * S[..., 2] / L


def kinetic_energy(X, X_dot, p: StewartParams) -> float:
    """Kinetic energy of the top, X_dot^T M X_dot / 2 [J] (eq. (3.65); rods not included)."""
    X_dot = np.asarray(X_dot, dtype=float)
    return 0.5 * float(X_dot @ mass_matrix(X, p) @ X_dot)


def joint_space_dynamics(X, X_dot, p: StewartParams, *, J=None, J_dot=None):
    """(Mbar, Cbar, Gbar) of Mbar q_dd + Cbar q_dot + Gbar + F_a = F_h (eqs. (5.11) .. (5.14)).

    Mbar = J^-T M J^-1 + m_p I, Cbar = J^-T (C - M J^-1 J_dot) J^-1, Gbar = J^-T G + F_g.
    Shapes (6, 6), (6, 6), (6,) in kg, N s/m, N.  J, J_dot may be passed if already known.
    """
    X = _check_pose(X)
    X_dot = _check_pose(X_dot)
    if J is None or J_dot is None:
        S, L, _, J_, _, J_dot_ = _kin(X, p, 2, X_dot)
        J = J_ if J is None else J
        J_dot = J_dot_ if J_dot is None else J_dot
    else:
        S, L = _kin(X, p, 0)
    Ji = np.linalg.inv(J)
    JiT = Ji.T
    M = mass_matrix(X, p)
    C = coriolis_matrix(X, X_dot, p)
    Mbar = JiT @ M @ Ji + p.m_p * np.eye(6)  # eq. (5.11)
    Cbar = JiT @ (C - M @ Ji @ J_dot) @ Ji  # eq. (5.12)
    F_g = rod_gravity_of_legs(S, L, p)
    Gbar = JiT @ gravity_vector(p) + F_g  # eq. (5.13)
    return Mbar, Cbar, Gbar


def task_space_acceleration(X, X_dot, leg_force, p: StewartParams, *, J=None, J_dot=None, F_g=None):
    """X_dd (6,) [m/s^2, rad/s^2] of the top driven by the net axial leg forces (the
    plant's equation of motion, docs/models/stewart-dynamics.md#plant-ode).

    Solves (M + J^T M_p J) X_dd = J^T (leg_force - F_g) - (C + J^T M_p J_dot) X_dot - G,
    leg_force = F_h - F_a + F_stop [N] per leg.  J, J_dot, F_g may be passed if already known.
    """
    X = _check_pose(X)
    X_dot = _check_pose(X_dot)
    if J is None or J_dot is None or F_g is None:
        S, L, _, J_, _, J_dot_ = _kin(X, p, 2, X_dot)
        J = J_ if J is None else J
        J_dot = J_dot_ if J_dot is None else J_dot
        if F_g is None:
            F_g = rod_gravity_of_legs(S, L, p)
    JT = J.T
    A = mass_matrix(X, p) + p.m_p * (JT @ J)
    rhs = (
        JT @ (np.asarray(leg_force, dtype=float) - F_g)
        - coriolis_matrix(X, X_dot, p) @ X_dot
        - p.m_p * (JT @ (J_dot @ X_dot))
        - gravity_vector(p)
    )
    return np.linalg.solve(A, rhs)

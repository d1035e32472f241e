"""Kinematics of the Stewart platform (Vargas (2021), eqs. (3.1) .. (3.41);
docs/models/stewart-kinematics.md).

Frames: the base frame is fixed, z up (gravity along -z); the top frame moves with the top.
Pose X = [p_x, p_y, p_z, alpha, beta, gamma] (m, rad): p is the top-frame origin in the base
frame and the top's orientation is R = Rx(alpha) Ry(beta) Rz(gamma) (XYZ, eq. (3.9)), mapping top-
frame vectors into the base frame.  Leg i runs from base joint B_i (base frame) to top joint
T_i (top frame): S_i = R T_i + p - B_i, L_i = |S_i|.

Every function accepts one pose (shape (6,)) or a stack of poses (shape (..., 6)) and
broadcasts; there are no Python loops over legs.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from plant_fmu.params import StewartParams

__all__ = [
    "FKResult",
    "base_joints",
    "top_joints",
    "rotation",
    "rotation_partials",
    "angular_velocity_matrix",
    "leg_vectors",
    "inverse_kinematics",
    "jacobian",
    "jacobian_dot",
    "leg_kinematics",
    "forward_kinematics",
    "singularity_measure",
]

# ---------------------------------------------------------------- joint positions (eqs. (3.1), (3.2))


@functools.lru_cache(maxsize=64)
def _base_joints(r_b: float, theta_b_deg: float, z_b: float) -> np.ndarray:
    i = np.arange(1, 7)
    # eq. (3.1): eta_i = 60 (i-1) + theta_b for i = 1,3,5; 60 i - theta_b for i = 2,4,6 [deg]
    eta = np.radians(np.where(i % 2 == 1, 60.0 * (i - 1) + theta_b_deg, 60.0 * i - theta_b_deg))
    out = np.stack([r_b * np.cos(eta), r_b * np.sin(eta), np.full(6, z_b)], axis=1)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def _top_joints(r_t: float, theta_t_deg: float, z_t: float) -> np.ndarray:
    i = np.arange(1, 7)
    # eq. (3.2) corrected (theta_t, not theta_b; docs/models/index.md#corrections):
    # lam_i = 60 i - theta_t for i = 1,3,5; 60 (i-1) + theta_t for i = 2,4,6 [deg]
    lam = np.radians(np.where(i % 2 == 1, 60.0 * i - theta_t_deg, 60.0 * (i - 1) + theta_t_deg))
    # T_z = -z_t (= +0.09791 m with the thesis' z_t)
    out = np.stack([r_t * np.cos(lam), r_t * np.sin(lam), np.full(6, -z_t)], axis=1)
    out.flags.writeable = False
    return out


def base_joints(p: StewartParams) -> np.ndarray:
    """Base joints B_i in the base frame, shape (6, 3) [m] (eq. (3.1)). Read-only array."""
    return _base_joints(p.r_b, p.theta_b, p.z_b)


def top_joints(p: StewartParams) -> np.ndarray:
    """Top joints T_i in the top frame, shape (6, 3) [m], T_z = -z_t (eq. (3.2), corrected). Read-only."""
    return _top_joints(p.r_t, p.theta_t, p.z_t)


# ---------------------------------------------------------------- rotation (eqs. (3.5) .. (3.9))
#
# Rotation matrices are handled as row-major 9-lists of entries (floats for one pose, arrays
# for a stack), so one pose costs a few scalar operations and a stack is fully vectorised.


def _trig(alpha, beta, gamma):
    if np.ndim(alpha) == 0 and np.ndim(beta) == 0 and np.ndim(gamma) == 0:
        a, b, g = float(alpha), float(beta), float(gamma)
        return (math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(g), math.sin(g)), True
    alpha, beta, gamma = np.broadcast_arrays(
        np.asarray(alpha, float), np.asarray(beta, float), np.asarray(gamma, float)
    )
    return (np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)), False


def _R(t):
    ca, sa, cb, sb, cg, sg = t
    # eq. (3.9): R = Rx(alpha) Ry(beta) Rz(gamma)
    return [cb * cg, -cb * sg, sb,
            ca * sg + sa * sb * cg, ca * cg - sa * sb * sg, -sa * cb,
            sa * sg - ca * sb * cg, sa * cg + ca * sb * sg, ca * cb]  # fmt: skip


def _D_alpha(M, zero):
    """d/dalpha of Rx(alpha) N(beta, gamma): Rx' N = [e_x]x Rx N, rows (r1, r2, r3) -> (0, -r3, r2)."""
    return [zero, zero, zero, -M[6], -M[7], -M[8], M[3], M[4], M[5]]


def _D_gamma(M, zero):
    """d/dgamma of N(alpha, beta) Rz(gamma): N Rz' = N Rz [e_z]x, columns (c1, c2, c3) -> (c2, -c1, 0)."""
    return [M[1], -M[0], zero, M[4], -M[3], zero, M[7], -M[6], zero]


def _R_beta(t):
    """dR/dbeta = Rx Ry' Rz."""
    ca, sa, cb, sb, cg, sg = t
    return [-sb * cg, sb * sg, cb,
            sa * cb * cg, -sa * cb * sg, sa * sb,
            -ca * cb * cg, ca * cb * sg, -ca * sb]  # fmt: skip


def _R_beta_beta(t):
    """d2R/dbeta2 = Rx Ry'' Rz."""
    ca, sa, cb, sb, cg, sg = t
    return [-cb * cg, cb * sg, -sb,
            -sa * sb * cg, sa * sb * sg, sa * cb,
            ca * sb * cg, -ca * sb * sg, -ca * cb]  # fmt: skip


def _matrices(entries, scalar: bool) -> np.ndarray:
    """9K entries -> array (..., K, 3, 3)."""
    if scalar:
        a = np.array(entries, dtype=float)
        return a.reshape(-1, 3, 3)
    a = np.stack(entries, axis=-1)
    return a.reshape(a.shape[:-1] + (-1, 3, 3))


def rotation(alpha, beta, gamma) -> np.ndarray:
    """R = Rx(alpha) Ry(beta) Rz(gamma) (eq. (3.9)), shape (..., 3, 3); angles in rad."""
    t, scalar = _trig(alpha, beta, gamma)
    return _matrices(_R(t), scalar)[..., 0, :, :]


def rotation_partials(alpha, beta, gamma):
    """(R, dR/dalpha, dR/dbeta, dR/dgamma), each of shape (..., 3, 3) (eqs. (3.9), (3.27) .. (3.29))."""
    t, scalar = _trig(alpha, beta, gamma)
    R = _R(t)
    zero = 0.0 * t[0]
    M = _matrices(R + _D_alpha(R, zero) + _R_beta(t) + _D_gamma(R, zero), scalar)
    return M[..., 0, :, :], M[..., 1, :, :], M[..., 2, :, :], M[..., 3, :, :]


def angular_velocity_matrix(X) -> np.ndarray:
    """A(X), shape (..., 3, 3): base-frame angular velocity omega = A [alpha_d, beta_d, gamma_d].

    Columns e_x, Rx(alpha) e_y, Rx(alpha) Ry(beta) e_z; dR/dangle_k = [a_k]x R.
    """
    X = np.asarray(X, dtype=float)
    a, b = X[..., 3], X[..., 4]
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rows = np.stack([one, zero, sb, zero, ca, -sa * cb, zero, sa, ca * cb], axis=-1)
    return rows.reshape(X.shape[:-1] + (3, 3))


# ---------------------------------------------------------------- inverse kinematics (eqs. (3.12), (3.13))


def _check_pose(X) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.shape[-1:] != (6,):
        raise ValueError(f"pose must have shape (..., 6), got {X.shape}")
    return X


def _transform(T: np.ndarray, Ms: np.ndarray) -> np.ndarray:
    """W[..., i, k, :] = Ms[..., k, :, :] @ T_i for K matrices at once, shape (..., 6, K, 3)."""
    K = Ms.shape[-3]
    Mt = Ms.reshape(Ms.shape[:-3] + (3 * K, 3))
    return (T @ np.swapaxes(Mt, -1, -2)).reshape(Ms.shape[:-3] + (6, K, 3))


def _kin(X: np.ndarray, p: StewartParams, order: int, X_dot=None):
    """Kinematic quantities of pose X.

    order 0: S, L.  order 1: also u, J.  order 2: also u_dot, J_dot (needs X_dot).
    """
    t, scalar = _trig(X[..., 3], X[..., 4], X[..., 5])
    R = _R(t)
    entries = R
    if order >= 1:
        zero = 0.0 * t[0]
        Ra, Rb, Rg = _D_alpha(R, zero), _R_beta(t), _D_gamma(R, zero)
        entries = R + Ra + Rb + Rg
        if order >= 2:
            ad, bd, gd = X_dot[..., 3], X_dot[..., 4], X_dot[..., 5]
            if scalar:
                ad, bd, gd = float(ad), float(bd), float(gd)
            Rd = [a * ad + b * bd + g * gd for a, b, g in zip(Ra, Rb, Rg)]  # R_dot
            Rbb = _R_beta_beta(t)
            # d/dt dR/dalpha = D_alpha(R_dot); d/dt dR/dgamma = D_gamma(R_dot);
            # d/dt dR/dbeta = D_alpha(Rb) alpha_d + Rbb beta_d + D_gamma(Rb) gamma_d
            Rb_a, Rb_g = _D_alpha(Rb, zero), _D_gamma(Rb, zero)
            Rbd = [x * ad + y * bd + z * gd for x, y, z in zip(Rb_a, Rbb, Rb_g)]
            entries = entries + _D_alpha(Rd, zero) + Rbd + _D_gamma(Rd, zero)
    W = _transform(top_joints(p), _matrices(entries, scalar))  # rows R T_i, dR_k T_i, ...
    S = W[..., 0, :] + (X[..., None, :3] - base_joints(p))  # eq. (3.12)
    L = np.sqrt((S * S).sum(axis=-1))  # eq. (3.13)
    if order == 0:
        return S, L
    u = S / L[..., None]
    # eq. (3.32): row i = [u_i, u_i dR/dalpha T_i, u_i dR/dbeta T_i, u_i dR/dgamma T_i]
    Wd = W[..., 1:4, :]  # dR_k T_i
    J = np.concatenate([u, (Wd @ u[..., :, None])[..., 0]], axis=-1)
    if order == 1:
        return S, L, u, J
    S_dot = (X_dot[..., None, None, 3:] @ Wd)[..., 0, :] + X_dot[..., None, :3]  # R_dot T_i + p_dot
    # d/dt (S_i / L_i) = (S_dot - u (u . S_dot)) / L
    u_dot = (S_dot - u * (u * S_dot).sum(axis=-1)[..., None]) / L[..., None]
    rot_dot = (Wd @ u_dot[..., :, None] + W[..., 4:7, :] @ u[..., :, None])[..., 0]
    J_dot = np.concatenate([u_dot, rot_dot], axis=-1)
    return S, L, u, J, u_dot, J_dot


def leg_vectors(X, p: StewartParams):
    """Leg vectors S_i = R T_i + p - B_i (..., 6, 3) [m] and lengths L_i (..., 6) [m] (eqs. (3.12), (3.13))."""
    return _kin(_check_pose(X), p, 0)


def inverse_kinematics(X, p: StewartParams) -> np.ndarray:
    """Leg lengths q = [L_1 .. L_6] (..., 6) [m] of pose X (eq. (3.13))."""
    return _kin(_check_pose(X), p, 0)[1]


# ---------------------------------------------------------------- Jacobian and its derivative (eqs. (3.14) .. (3.32))


def jacobian(X, p: StewartParams) -> np.ndarray:
    """Jacobian J(X), q_dot = J X_dot, shape (..., 6, 6) (eqs. (3.14) .. (3.32)).

    Row i: [u_i, u_i (dR/dalpha) T_i, u_i (dR/dbeta) T_i, u_i (dR/dgamma) T_i], u_i = S_i^T / L_i.
    """
    return _kin(_check_pose(X), p, 1)[3]


def jacobian_dot(X, X_dot, p: StewartParams) -> np.ndarray:
    """dJ/dt along the motion (X, X_dot), shape (..., 6, 6) (Appendix D); q_dd = J X_dd + J_dot X_dot."""
    return _kin(_check_pose(X), p, 2, _check_pose(X_dot))[5]


def leg_kinematics(X, X_dot, p: StewartParams):
    """All leg quantities in one pass: (q, q_dot, J, J_dot), shapes (..., 6), (..., 6), (..., 6, 6) x2.

    q = leg lengths [m], q_dot = J X_dot [m/s].  Cheaper than calling the functions one by one.
    """
    X, X_dot = _check_pose(X), _check_pose(X_dot)
    _, L, _, J, _, J_dot = _kin(X, p, 2, X_dot)
    q_dot = (J @ X_dot[..., :, None])[..., 0]
    return L, q_dot, J, J_dot


# ---------------------------------------------------------------- forward kinematics (eq. (3.41))


@dataclasses.dataclass(frozen=True)
class FKResult:
    """Result of forward kinematics.

    pose: last Newton iterate [p_x, p_y, p_z, alpha, beta, gamma] (m, rad) -- trust it only when
    ``converged`` is True.  iterations: Newton steps taken.  max_residual: max_i |L_i(pose) -
    L_i,measured| [m] at ``pose``.  jacobian: J(pose) (6, 6), computed on the way (reuse it).
    ``bool(result)`` is ``converged``.
    """

    pose: np.ndarray
    converged: bool
    iterations: int
    max_residual: float
    jacobian: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)

    def __bool__(self) -> bool:
        return self.converged


def forward_kinematics(
    L_measured,
    X_guess,
    p: StewartParams,
    tol: float = 1e-10,
    max_iter: int = 20,
) -> FKResult:
    """Pose from six measured leg lengths [m] by Newton-Raphson on f(X) = L(X) - L_measured (eq. (3.41)).

    Warm-start ``X_guess`` from the last pose.  Converged when max |f_i| < ``tol`` [m] (pass
    the position-sensor resolution to stop earlier).  Not converged -- and flagged so -- after
    ``max_iter`` steps, on a singular Jacobian or on a non-finite iterate (e.g. unreachable leg
    lengths).  A pose is never reported converged unless its residual is below ``tol``.
    """
    Lm = np.asarray(L_measured, dtype=float)
    if Lm.shape != (6,):
        raise ValueError(f"L_measured must have shape (6,), got {Lm.shape}")
    X = np.array(X_guess, dtype=float)
    if X.shape != (6,):
        raise ValueError(f"X_guess must have shape (6,), got {X.shape}")
    if not math.isfinite(float(np.abs(Lm).sum() + np.abs(X).sum())):
        return FKResult(X, False, 0, math.inf)
    it = 0
    while True:
        _, L, _, J = _kin(X, p, 1)
        f = L - Lm
        res = float(np.abs(f).max())
        if not math.isfinite(res):
            return FKResult(X, False, it, math.inf, J)
        if res < tol:
            return FKResult(X, True, it, res, J)
        if it >= max_iter:
            return FKResult(X, False, it, res, J)
        try:
            dX = np.linalg.solve(J, f)
        except np.linalg.LinAlgError:  # exactly singular J
            return FKResult(X, False, it, res, J)
        if not math.isfinite(float(np.abs(dX).sum())):
            return FKResult(X, False, it, res, J)
        X = X - dX  # Newton step on eq. (3.41)
        it += 1


def singularity_measure(X, p: StewartParams) -> np.ndarray:
    """Condition number of J(X) (2-norm); 1 is isotropic, inf at a singularity (det J = 0)."""
    J = jacobian(X, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.linalg.cond(J)

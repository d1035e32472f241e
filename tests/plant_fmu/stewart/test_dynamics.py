"""The top's rigid-body dynamics (docs/models/stewart-dynamics.md): M from the kinetic energy,
C from the Lagrangian (M_dot - 2C skew), G, and the joint-space form against the task-space
one."""

import math

import numpy as np
import pytest
from stewart_samples import P, RNG_SEED, random_pose, random_rate

from plant_fmu.stewart import dynamics as dyn
from plant_fmu.stewart import kinematics as kin


def _omega_body_seed(X):
    """Body-frame angular velocity matrix E of Vargas (2021), eq. (3.63) (typed from the thesis)."""
    b, g = X[4], X[5]
    cb, sb, cg, sg = math.cos(b), math.sin(b), math.cos(g), math.sin(g)
    return np.array([[cg * cb, sg, 0.0], [-sg * cb, cg, 0.0], [sb, 0.0, 1.0]])


def _kinetic_energy_indep(X, Xd, p=P):
    """Kinetic energy of the top from its body angular velocity (Vargas (2021), eqs. (3.55) ..
    (3.64))."""
    w = _omega_body_seed(X) @ Xd[3:]
    return 0.5 * p.m_total * Xd[:3] @ Xd[:3] + 0.5 * (p.I_x * w[0] ** 2 + p.I_y * w[1] ** 2 + p.I_z * w[2] ** 2)


def test_seed_angular_velocity_matches_rotation():
    rng = np.random.default_rng(RNG_SEED + 5)
    h = 1e-6
    for X, Xd in zip(random_pose(rng, 5), random_rate(rng, 5)):
        R = kin.rotation(*X[3:])
        Rdot = (kin.rotation(*(X[3:] + h * Xd[3:])) - kin.rotation(*(X[3:] - h * Xd[3:]))) / (2 * h)
        W = R.T @ Rdot  # body-frame [omega]x
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(w, _omega_body_seed(X) @ Xd[3:], atol=1e-8)
        # base-frame angular velocity helper
        np.testing.assert_allclose(kin.angular_velocity_matrix(X) @ Xd[3:], R @ w, atol=1e-8)


def test_mass_matrix_from_kinetic_energy():
    rng = np.random.default_rng(RNG_SEED + 6)
    p = P.replace(payload_mass=20.0, I_y=5.0)  # break the I_x = I_y symmetry too
    for X in random_pose(rng, 5):
        M = dyn.mass_matrix(X, p)
        np.testing.assert_allclose(M, M.T, atol=0)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        E = np.eye(6)
        Mref = np.array(
            [[_kinetic_energy_indep(X, E[i] + E[j], p) - _kinetic_energy_indep(X, E[i], p) - _kinetic_energy_indep(X, E[j], p)
              for j in range(6)] for i in range(6)]
        )  # fmt: skip
        np.testing.assert_allclose(M, Mref, atol=1e-12)
        assert M[0, 0] == pytest.approx(p.m + 20.0)


def _M_dot_fd(X, Xd, p=P, h=1e-6):
    return (dyn.mass_matrix(X + h * Xd, p) - dyn.mass_matrix(X - h * Xd, p)) / (2 * h)


def test_mass_matrix_partials():
    rng = np.random.default_rng(RNG_SEED + 7)
    h = 1e-6
    X = random_pose(rng)
    D = dyn.mass_matrix_partials(X, P.replace(I_y=5.0))
    for k, e in enumerate(np.eye(6)):
        fd = (dyn.mass_matrix(X + h * e, P.replace(I_y=5.0)) - dyn.mass_matrix(X - h * e, P.replace(I_y=5.0))) / (2 * h)
        np.testing.assert_allclose(D[k], fd, atol=1e-8)


@pytest.mark.parametrize("I_y", [4.31, 5.5])
def test_M_dot_minus_2C_is_skew(I_y):
    p = P.replace(I_y=I_y)
    rng = np.random.default_rng(RNG_SEED + 8)
    for X, Xd in zip(random_pose(rng, 10), random_rate(rng, 10)):
        N = _M_dot_fd(X, Xd, p) - 2 * dyn.coriolis_matrix(X, Xd, p)
        np.testing.assert_allclose(N, -N.T, atol=1e-8)
        # and C X_dot is the Christoffel form: M_dot X_dot - dT/dX, T = X_dot^T M X_dot / 2
        # (checked against an independent Lagrangian in the next test)


@pytest.mark.parametrize("I_y", [4.31, 5.5])
def test_coriolis_against_lagrangian(I_y):
    """C X_dot = d/dt(dT/dX_dot) - M X_dd - ... = M_dot X_dot - dT/dX (Euler-Lagrange, Vargas (2021), eq. (3.45))."""
    p = P.replace(I_y=I_y)
    rng = np.random.default_rng(RNG_SEED + 9)
    h = 1e-6
    for X, Xd in zip(random_pose(rng, 10), random_rate(rng, 10)):
        dT_dX = np.array(
            [(_kinetic_energy_indep(X + h * e, Xd, p) - _kinetic_energy_indep(X - h * e, Xd, p)) / (2 * h) for e in np.eye(6)]
        )
        # generalized momentum dT/dX_dot of the same energy: [m p_dot, E^T I E theta_dot];
        # along X_dd = 0 its time derivative is d/dt (M(X) X_dot)
        def p_mom(Xa):
            E = _omega_body_seed(Xa)
            return np.concatenate([p.m_total * Xd[:3], E.T @ np.diag([p.I_x, p.I_y, p.I_z]) @ E @ Xd[3:]])

        dp_dt = (p_mom(X + h * Xd) - p_mom(X - h * Xd)) / (2 * h)
        coriolis_force = dp_dt - dT_dX
        np.testing.assert_allclose(dyn.coriolis_matrix(X, Xd, p) @ Xd, coriolis_force, atol=1e-8)


def test_gravity_terms():
    G = dyn.gravity_vector(P.replace(payload_mass=10.0))
    np.testing.assert_allclose(G, [0, 0, (P.m + 10.0) * P.g, 0, 0, 0])
    rng = np.random.default_rng(RNG_SEED + 10)
    X = random_pose(rng)
    S, L = kin.leg_vectors(X, P)
    # leg axis direction cosine with the vertical, from the joint positions
    top = kin.top_joints(P) @ kin.rotation(*X[3:]).T + X[:3]
    cos_z = (top - kin.base_joints(P))[:, 2] / np.linalg.norm(top - kin.base_joints(P), axis=1)
    np.testing.assert_allclose(dyn.rod_gravity(X, P), P.m_p * P.g * cos_z, rtol=1e-14)


def test_task_space_without_rods_is_the_rigid_body_equation():
    p = P.replace(m_p=0.0)
    rng = np.random.default_rng(RNG_SEED + 11)
    for X, Xd in zip(random_pose(rng, 5), random_rate(rng, 5)):
        f = rng.uniform(-500, 1500, size=6)
        Xdd = dyn.task_space_acceleration(X, Xd, f, p)
        lhs = dyn.mass_matrix(X, p) @ Xdd + dyn.coriolis_matrix(X, Xd, p) @ Xd + dyn.gravity_vector(p)
        np.testing.assert_allclose(lhs, kin.jacobian(X, p).T @ f, atol=1e-9)


def test_joint_space_reconstructs_leg_forces():
    """Seed check 7.3.4: forward dynamics in task space, then inverse dynamics in joint space."""
    rng = np.random.default_rng(RNG_SEED + 12)
    for X, Xd in zip(random_pose(rng, 10), random_rate(rng, 10)):
        f = rng.uniform(-800, 1200, size=6)
        Xdd = dyn.task_space_acceleration(X, Xd, f, P)
        J, Jd = kin.jacobian(X, P), kin.jacobian_dot(X, Xd, P)
        q_d = J @ Xd
        q_dd = J @ Xdd + Jd @ Xd
        Mbar, Cbar, Gbar = dyn.joint_space_dynamics(X, Xd, P)
        np.testing.assert_allclose(Mbar, Mbar.T, atol=1e-9 * np.abs(Mbar).max())
        np.testing.assert_allclose(Mbar @ q_dd + Cbar @ q_d + Gbar, f, atol=1e-8)


def test_joint_space_power_balance():
    """Mbar_dot - 2 Cbar is skew (seed App. E) -- checked with Mbar_dot by finite differences."""
    rng = np.random.default_rng(RNG_SEED + 13)
    h = 1e-6
    for X, Xd in zip(random_pose(rng, 5), random_rate(rng, 5)):
        Mbar_p = dyn.joint_space_dynamics(X + h * Xd, Xd, P)[0]
        Mbar_m = dyn.joint_space_dynamics(X - h * Xd, Xd, P)[0]
        N = (Mbar_p - Mbar_m) / (2 * h) - 2 * dyn.joint_space_dynamics(X, Xd, P)[1]
        np.testing.assert_allclose(N, -N.T, atol=1e-6 * np.abs(N).max() + 1e-9)

"""The Stewart kinematics (docs/models/stewart-kinematics.md): geometry, rotations, IK and FK,
J and J_dot against finite differences and the thesis' check values."""

import math

import numpy as np
import pytest
from stewart_samples import P, RNG_SEED, X0, random_pose, random_rate

from controller_service.trajectories import TRAJECTORY_1, TRAJECTORY_2
from plant_fmu.stewart import kinematics as kin


def test_joint_geometry():
    B, T = kin.base_joints(P), kin.top_joints(P)
    assert B.shape == T.shape == (6, 3)
    np.testing.assert_allclose(np.hypot(B[:, 0], B[:, 1]), P.r_b, rtol=1e-14)
    np.testing.assert_allclose(np.hypot(T[:, 0], T[:, 1]), P.r_t, rtol=1e-14)
    np.testing.assert_allclose(B[:, 2], P.z_b)
    np.testing.assert_allclose(T[:, 2], 0.09791)  # T_z = -z_t (stewart-kinematics.md#geometry)
    # paired joints are 2 theta apart (base pairs 6-1, 2-3, 4-5; top pairs 1-2, 3-4, 5-6)
    ang_b = np.degrees(np.arctan2(B[:, 1], B[:, 0])) % 360
    ang_t = np.degrees(np.arctan2(T[:, 1], T[:, 0])) % 360
    for i, j in [(5, 0), (1, 2), (3, 4)]:
        assert (ang_b[j] - ang_b[i]) % 360 == pytest.approx(2 * P.theta_b)
    for i, j in [(0, 1), (2, 3), (4, 5)]:
        assert (ang_t[j] - ang_t[i]) % 360 == pytest.approx(2 * P.theta_t)


def test_home_pose_is_mid_stroke():
    L = kin.inverse_kinematics(X0, P)
    np.testing.assert_allclose(L, 0.683964, atol=1e-6)
    np.testing.assert_allclose(L, 0.5 * (P.l_min + P.l_max), atol=5e-5)  # mid-stroke (0.684 m)
    # independent: plain loop over legs with the formulas of stewart-kinematics.md#geometry
    for i in range(6):
        k = i + 1
        eta = math.radians(60 * (k - 1) + P.theta_b if k % 2 else 60 * k - P.theta_b)
        lam = math.radians(60 * k - P.theta_t if k % 2 else 60 * (k - 1) + P.theta_t)
        Bi = np.array([P.r_b * math.cos(eta), P.r_b * math.sin(eta), P.z_b])
        Ti = np.array([P.r_t * math.cos(lam), P.r_t * math.sin(lam), -P.z_t])
        assert np.linalg.norm(Ti + X0[:3] - Bi) == pytest.approx(L[i], abs=1e-14)


def _Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _Ry(b):
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _Rz(g):
    c, s = math.cos(g), math.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_rotation_and_partials():
    rng = np.random.default_rng(RNG_SEED)
    h = 1e-6
    for a, b, g in rng.uniform(-1.5, 1.5, size=(10, 3)):
        R = kin.rotation(a, b, g)
        np.testing.assert_allclose(R, _Rx(a) @ _Ry(b) @ _Rz(g), atol=1e-15)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        R0, Ra, Rb, Rg = kin.rotation_partials(a, b, g)
        np.testing.assert_allclose(R0, R, atol=1e-15)
        fd = lambda da, db, dg: (kin.rotation(a + da, b + db, g + dg) - kin.rotation(a - da, b - db, g - dg)) / (2 * h)
        np.testing.assert_allclose(Ra, fd(h, 0, 0), atol=1e-9)
        np.testing.assert_allclose(Rb, fd(0, h, 0), atol=1e-9)
        np.testing.assert_allclose(Rg, fd(0, 0, h), atol=1e-9)
    # batched angles broadcast
    ang = rng.uniform(-1, 1, size=(4, 3))
    Rs = kin.rotation(ang[:, 0], ang[:, 1], ang[:, 2])
    for k in range(4):
        np.testing.assert_allclose(Rs[k], kin.rotation(*ang[k]), atol=1e-15)


def test_leg_vectors_and_batching():
    rng = np.random.default_rng(RNG_SEED + 1)
    Xs = random_pose(rng, 7)
    S, L = kin.leg_vectors(Xs, P)
    assert S.shape == (7, 6, 3) and L.shape == (7, 6)
    for k in range(7):
        R = kin.rotation(*Xs[k, 3:])
        S_ref = kin.top_joints(P) @ R.T + Xs[k, :3] - kin.base_joints(P)
        np.testing.assert_allclose(S[k], S_ref, atol=1e-15)
        np.testing.assert_allclose(L[k], np.linalg.norm(S_ref, axis=1), atol=1e-15)
    Xd = random_rate(rng, 7)
    J, Jd = kin.jacobian(Xs, P), kin.jacobian_dot(Xs, Xd, P)
    for k in range(7):
        np.testing.assert_allclose(J[k], kin.jacobian(Xs[k], P), atol=1e-15)
        np.testing.assert_allclose(Jd[k], kin.jacobian_dot(Xs[k], Xd[k], P), atol=1e-14)


def test_jacobian_against_finite_differences_and_definition():
    rng = np.random.default_rng(RNG_SEED + 2)
    h = 1e-6
    T = kin.top_joints(P)
    for X in random_pose(rng, 10):
        J = kin.jacobian(X, P)
        Jfd = np.column_stack(
            [(kin.inverse_kinematics(X + h * e, P) - kin.inverse_kinematics(X - h * e, P)) / (2 * h) for e in np.eye(6)]
        )
        np.testing.assert_allclose(J, Jfd, atol=1e-8)
        # rows as Vargas (2021), eq. (3.32), writes them: [u_i, u_i dR/dalpha T_i, u_i dR/dbeta T_i, u_i dR/dgamma T_i]
        S, L = kin.leg_vectors(X, P)
        u = S / L[:, None]
        _, Ra, Rb, Rg = kin.rotation_partials(*X[3:])
        rows = np.column_stack([u, *[np.einsum("ia,ab,ib->i", u, D, T) for D in (Ra, Rb, Rg)]])
        np.testing.assert_allclose(J, rows, atol=1e-14)


def test_jacobian_dot_against_finite_differences():
    rng = np.random.default_rng(RNG_SEED + 3)
    h = 1e-6
    for X, Xd in zip(random_pose(rng, 10), random_rate(rng, 10)):
        Jd = kin.jacobian_dot(X, Xd, P)
        Jd_fd = (kin.jacobian(X + h * Xd, P) - kin.jacobian(X - h * Xd, P)) / (2 * h)
        np.testing.assert_allclose(Jd, Jd_fd, atol=1e-8)
        q, qd, J, Jd2 = kin.leg_kinematics(X, Xd, P)
        np.testing.assert_allclose(q, kin.inverse_kinematics(X, P), atol=0)
        np.testing.assert_allclose(qd, J @ Xd, atol=1e-15)
        np.testing.assert_allclose(Jd2, Jd, atol=0)


@pytest.mark.parametrize("traj", [TRAJECTORY_1, TRAJECTORY_2], ids=["traj1", "traj2"])
def test_ik_fk_round_trip_over_trajectory_workspace(traj):
    rng = np.random.default_rng(RNG_SEED + 4)
    t = rng.uniform(0.0, 20.0, size=40)
    X_true, _, _ = traj.pose(t)
    L_all = kin.inverse_kinematics(X_true, P)
    for X, L in zip(X_true, L_all):
        guess = X + rng.normal(size=6) * np.array([3e-3, 3e-3, 3e-3, 0.01, 0.01, 0.01])
        res = kin.forward_kinematics(L, guess, P, tol=1e-12)
        assert res.converged, res
        assert res.iterations <= 8
        assert np.max(np.abs(res.pose - X)) < 1e-9
        assert res.max_residual < 1e-12
        np.testing.assert_allclose(res.jacobian, kin.jacobian(res.pose, P), atol=1e-15)


def test_fk_reports_unreachable_leg_lengths():
    B, T = kin.base_joints(P), kin.top_joints(P)
    # legs 1 and 2 end at top joints |T1 - T2| apart and start at base joints |B1 - B2| apart:
    # no pose exists when L1 + L2 + |T1 - T2| < |B1 - B2| (triangle inequality)
    L = np.array([0.2, 0.2, 0.7, 0.7, 0.7, 0.7])
    assert L[0] + L[1] + np.linalg.norm(T[0] - T[1]) < np.linalg.norm(B[0] - B[1])
    res = kin.forward_kinematics(L, X0, P)
    assert not res.converged and not res
    assert res.max_residual > 1e-3
    # inconsistent lengths (one leg far longer than a rigid top allows)
    res = kin.forward_kinematics([0.6, 0.6, 0.6, 0.6, 0.6, 1.2], X0, P)
    assert not res.converged
    # non-finite measurement
    res = kin.forward_kinematics([np.nan, 0.68, 0.68, 0.68, 0.68, 0.68], X0, P)
    assert not res.converged
    # an iteration cap too small to converge is reported, not hidden
    X = X0 + np.array([0.03, -0.02, 0.05, 0.1, -0.1, 0.1])
    res = kin.forward_kinematics(kin.inverse_kinematics(X, P), X0, P, max_iter=1)
    assert not res.converged and res.iterations == 1
    assert res.max_residual == pytest.approx(
        np.max(np.abs(kin.inverse_kinematics(res.pose, P) - kin.inverse_kinematics(X, P)))
    )


def test_singularity_measure():
    assert 1.0 <= kin.singularity_measure(X0, P) < 20.0
    # det J changes sign across gamma = 90 deg at the home height: the measure must blow up there
    Xs = X0 + np.array([0, 0, 0, 0, 0, math.radians(89.0)])
    Xe = X0 + np.array([0, 0, 0, 0, 0, math.radians(91.0)])
    assert np.sign(np.linalg.det(kin.jacobian(Xs, P))) != np.sign(np.linalg.det(kin.jacobian(Xe, P)))
    Xsing = X0 + np.array([0, 0, 0, 0, 0, math.pi / 2])
    assert kin.singularity_measure(Xsing, P) > 1e8
    sv = np.linalg.svd(kin.jacobian(Xs, P), compute_uv=False)
    assert kin.singularity_measure(Xs, P) == pytest.approx(sv[0] / sv[-1])

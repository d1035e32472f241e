"""Tests of the Python Stewart-platform model (SPEC 2.1-2.4) against invariants and independent
computations (finite differences, energy, the seed's check values)."""

import dataclasses
import math
import pathlib
import sys
import tomllib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from plant_fmu.stewart import actuator as act  # noqa: E402
from plant_fmu.stewart import dynamics as dyn  # noqa: E402
from plant_fmu.stewart import kinematics as kin  # noqa: E402
from plant_fmu.stewart import ode as plant  # noqa: E402
from plant_fmu.params import StewartParams  # noqa: E402
from controller_service.trajectories import TRAJECTORY_1, TRAJECTORY_2  # noqa: E402

P = StewartParams.defaults()
X0 = np.array([0.0, 0.0, 0.6074, 0.0, 0.0, 0.0])
RNG_SEED = 20240611


def random_pose(rng, n=None):
    """Poses inside the workspace (a few cm, a few degrees around X0)."""
    shape = (6,) if n is None else (n, 6)
    d = rng.uniform(-1.0, 1.0, size=shape) * np.array([0.05, 0.05, 0.08, 0.12, 0.12, 0.15])
    return X0 + d


def random_rate(rng, n=None):
    shape = (6,) if n is None else (n, 6)
    return rng.uniform(-1.0, 1.0, size=shape) * np.array([0.2, 0.2, 0.2, 0.8, 0.8, 0.8])


# ---------------------------------------------------------------- parameters


def _toml_parameters():
    with open(ROOT / "plant_fmu" / "stewart" / "model.toml", "rb") as fh:
        return {e["name"]: e for e in tomllib.load(fh)["parameter"]}


def test_params_fields_are_the_toml_parameters_with_their_defaults():
    table = _toml_parameters()
    assert [f.name for f in dataclasses.fields(StewartParams)] == list(table)
    for name, entry in table.items():
        value = getattr(P, name)
        start = entry["start"]
        if isinstance(start, list):
            assert isinstance(value, tuple) and value == tuple(float(v) for v in start)
        else:
            assert value == start


def test_params_overrides_and_errors():
    q = StewartParams.defaults(payload_mass=50.0, pose_start=np.zeros(6))
    assert q.m_total == pytest.approx(P.m + 50.0)
    assert q.pose_start == (0.0,) * 6
    with pytest.raises(ValueError, match="no_such_param"):
        StewartParams.defaults(no_such_param=1.0)
    with pytest.raises(ValueError, match="friction_model"):
        StewartParams.defaults(friction_model=7)
    with pytest.raises(ValueError, match="c_slope"):
        StewartParams.defaults(c_slope=(1.0, 2.0))
    with pytest.raises(ValueError, match="bogus"):
        P.replace(bogus=1)
    assert P.replace(flow_model=2).flow_model == 2
    assert P.theta_b_rad == pytest.approx(math.radians(P.theta_b))
    assert P.theta_t_rad == pytest.approx(math.radians(P.theta_t))
    assert P.c == pytest.approx(P.l_max - P.l_min)
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.m = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------- geometry and kinematics


def test_joint_geometry():
    B, T = kin.base_joints(P), kin.top_joints(P)
    assert B.shape == T.shape == (6, 3)
    np.testing.assert_allclose(np.hypot(B[:, 0], B[:, 1]), P.r_b, rtol=1e-14)
    np.testing.assert_allclose(np.hypot(T[:, 0], T[:, 1]), P.r_t, rtol=1e-14)
    np.testing.assert_allclose(B[:, 2], P.z_b)
    np.testing.assert_allclose(T[:, 2], 0.09791)  # SPEC 7: T_z = -z_t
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
    # independent: plain loop over legs with the SPEC formulas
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
        # rows as SPEC 2.1 writes them: [u_i, u_i dR/dalpha T_i, u_i dR/dbeta T_i, u_i dR/dgamma T_i]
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


# ---------------------------------------------------------------- rigid-body dynamics


def _omega_body_seed(X):
    """Body-frame angular velocity matrix E of S-3.63 (typed from the seed)."""
    b, g = X[4], X[5]
    cb, sb, cg, sg = math.cos(b), math.sin(b), math.cos(g), math.sin(g)
    return np.array([[cg * cb, sg, 0.0], [-sg * cb, cg, 0.0], [sb, 0.0, 1.0]])


def _kinetic_energy_indep(X, Xd, p=P):
    """Kinetic energy of the top from its body angular velocity (S-3.55 .. S-3.64)."""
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
    """C X_dot = d/dt(dT/dX_dot) - M X_dd - ... = M_dot X_dot - dT/dX (Euler-Lagrange, S-3.45)."""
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


# ---------------------------------------------------------------- actuator


def test_dead_zone():
    u = np.array([-2.0, -0.1, -0.05, 0.0, 0.05, 0.1, 0.3])
    np.testing.assert_allclose(act.dead_zone(u, P), [-1.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2], atol=1e-15)
    q = P.replace(zmd=0.2, zme=0.3, md=2.0, me=0.5)
    np.testing.assert_allclose(act.dead_zone([1.0, -1.0, 0.15, -0.25], q), [1.6, -0.35, 0.0, 0.0])


@pytest.mark.parametrize("dz", [dict(), dict(zmd=0.2, zme=0.3, md=2.0, me=0.5)])
def test_dead_zone_compensation_round_trip(dz):
    p = P.replace(**dz) if dz else P
    l_c = 0.05
    u_d = np.concatenate([np.linspace(-10, -l_c, 200), np.linspace(l_c, 10, 200)])
    np.testing.assert_allclose(act.dead_zone(act.dead_zone_compensation(u_d, p, l_c), p), u_d, atol=1e-12)
    # continuous at +-l_c and monotone through the smoothing band
    v = np.linspace(-0.2, 0.2, 4001)
    c = act.dead_zone_compensation(v, p, l_c)
    assert np.all(np.diff(c) > 0)
    for edge in (-l_c, l_c):
        assert act.dead_zone_compensation(edge - 1e-12, p, l_c) == pytest.approx(act.dead_zone_compensation(edge + 1e-12, p, l_c), abs=1e-9)
    assert act.dead_zone_compensation(0.0, p, l_c) == 0.0


def test_signed_root():
    dl = P.dp_laminar
    dp = np.array([-4e6, -1e6, 1e6, 4e6])
    np.testing.assert_allclose(act.signed_root(dp, dl), np.sign(dp) * np.sqrt(np.abs(dp)), rtol=1e-4)
    x = np.linspace(-1e5, 1e5, 1001)
    r = act.signed_root(x, dl)
    np.testing.assert_allclose(r, -act.signed_root(-x, dl), atol=0)
    assert np.all(np.isfinite(r)) and np.all(np.diff(r) > 0)
    assert act.signed_root(0.0, dl) == 0.0
    # smooth at zero: slope 1/sqrt(dp_laminar)
    assert act.signed_root(1e-3, dl) / 1e-3 == pytest.approx(1 / math.sqrt(dl), rel=1e-9)


def test_flow_coefficients():
    x_d = np.array([0.0, 0.01, -0.02, 0.5, -0.5, 0.05])
    c = act.flow_coefficients(x_d, P)
    assert c.shape == (6, 4)
    for i in range(6):
        for k in range(4):
            expect = P.c_slope[k] * min(abs(x_d[i]), P.c_vsat[k]) + P.c_zero[k]
            assert c[i, k] == pytest.approx(expect, rel=1e-14)
    cc = act.flow_coefficients(x_d, P.replace(flow_model=2))
    np.testing.assert_allclose(cc, np.tile(P.c_const, (6, 1)))


def test_flows_branches_and_signs():
    P1 = np.full(4, 2.0e6)
    P2 = np.full(4, 1.5e6)
    x_d = np.array([0.0, 0.02, -0.02, 0.0])
    u_e = np.array([1.0, 2.0, -1.0, -3.0])
    q1, q2 = act.flows(u_e, P1, P2, x_d, P)
    c = act.flow_coefficients(x_d, P)
    r = lambda d: act.signed_root(d, P.dp_laminar)
    for i in range(4):
        if u_e[i] >= 0:
            assert q1[i] == pytest.approx(c[i, 0] * u_e[i] * r(P.P_s - P1[i]))
            assert q2[i] == pytest.approx(-c[i, 2] * u_e[i] * r(P2[i] - P.P_r))
            assert q1[i] > 0 > q2[i]  # supply into chamber 1, chamber 2 to return
        else:
            assert q1[i] == pytest.approx(c[i, 1] * u_e[i] * r(P1[i] - P.P_r))
            assert q2[i] == pytest.approx(-c[i, 3] * u_e[i] * r(P.P_s - P2[i]))
            assert q1[i] < 0 < q2[i]
    # a chamber above supply or below return: finite, reverse flow
    q1, q2 = act.flows(np.array([1.0]), np.array([6e6]), np.array([-1e5]), np.array([0.0]), P)
    assert np.isfinite(q1).all() and np.isfinite(q2).all() and q1[0] < 0 and q2[0] > 0
    # closed centre: no flow
    q1, q2 = act.flows(np.zeros(3), P1[:3], P2[:3], x_d[:3], P)
    assert np.all(q1 == 0) and np.all(q2 == 0)


def test_pressure_rates_are_mass_conservation():
    x = np.array([0.0, 0.1, 0.15, 0.3])
    x_d = np.array([0.05, -0.03, 0.0, 0.01])
    u_e = np.array([0.5, -0.7, 0.0, 2.0])
    P1 = np.array([1.0e6, 2.0e6, 3.0e6, 1.2e6])
    P2 = np.array([2.0e6, 1.0e6, 3.0e6, 4.0e6])
    V1, V2 = act.chamber_volumes(x, P)
    np.testing.assert_allclose(V1, P.V_10 + x * P.A_1)
    np.testing.assert_allclose(V2, P.V_20 + (P.c - x) * P.A_2)
    q1, q2 = act.flows(u_e, P1, P2, x_d, P)
    P1_d, P2_d = act.pressure_rates(u_e, P1, P2, x, x_d, P)
    # beta_c = -V dP/dV: dP/dt V / beta_c = inflow - volume growth rate (dV1/dt = A1 x_d, dV2/dt = -A2 x_d)
    np.testing.assert_allclose(P1_d * V1 / P.beta_c, q1 - P.A_1 * x_d, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(P2_d * V2 / P.beta_c, q2 + P.A_2 * x_d, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(act.hydraulic_force(P1, P2, P), P1 * P.A_1 - P2 * P.A_2)


def test_inverse_actuator_model_reconstructs_voltage():
    rng = np.random.default_rng(RNG_SEED + 14)
    n = 200
    x = rng.uniform(0.01, P.c - 0.01, n)
    mag = rng.uniform(0.3, 8.0, n)
    sgn = rng.choice([-1.0, 1.0], n)
    u_e = sgn * mag
    x_d = sgn * rng.uniform(0.0, 0.1, n)  # same sign as u_e (or 0 with u_e > 0)
    x_d[np.flatnonzero(sgn > 0)[:10]] = 0.0
    P1 = rng.uniform(0.2e6, 4.8e6, n)
    P2 = rng.uniform(0.2e6, 4.8e6, n)
    P1_d, P2_d = act.pressure_rates(u_e, P1, P2, x, x_d, P)
    F_h_dot = P.A_1 * P1_d - P.A_2 * P2_d  # d/dt of S-4.18
    u_rec = (F_h_dot - act.h_hat(x, x_d, P)) / act.u_hat(P1, P2, x, x_d, P)
    np.testing.assert_allclose(u_rec, u_e, rtol=1e-10)
    assert np.all(act.u_hat(P1, P2, x, x_d, P) > 0)
    # h_hat is the force rate of a closed valve
    P1_d0, P2_d0 = act.pressure_rates(np.zeros(n), P1, P2, x, x_d, P)
    np.testing.assert_allclose(P.A_1 * P1_d0 - P.A_2 * P2_d0, act.h_hat(x, x_d, P), rtol=1e-12, atol=1e-6)


def test_friction_models():
    v = np.linspace(-0.5, 0.5, 20001)
    F = act.friction_force(v, P)
    assert np.all(np.sign(F) == np.sign(v))
    assert np.all(np.isfinite(F))
    i = np.argmin(np.abs(v - 0.3))
    assert F[i] == pytest.approx(P.F_c_pos + (P.F_s_pos - P.F_c_pos) * math.exp(-0.3 / P.v_stribeck), rel=1e-12)
    assert act.friction_force(0.5, P) == pytest.approx(P.F_c_pos, rel=1e-6)
    assert act.friction_force(-0.5, P) == pytest.approx(-P.F_c_neg, rel=1e-6)
    assert F.max() <= P.F_s_pos and F.min() >= -P.F_s_neg
    # memoryless curve: breakaway peak a few v_stick from 0 (with v_stick = 1 mm/s the tanh
    # shaves ~10 % off F_s)
    p1 = P.replace(v_stick=0.001)
    F1 = act.friction_force(v, p1)
    assert F1.max() > 0.85 * P.F_s_pos and F1.min() < -0.85 * P.F_s_neg
    assert 0 < v[np.argmax(F1)] < 5 * p1.v_stick
    assert np.all(np.diff(F)[np.abs(v[:-1]) < 1e-4] > 0)  # steep but continuous through 0
    # with memory: a rod that just broke loose (remembered speed 0) sees the full static level
    np.testing.assert_allclose(
        act.friction_force(v, P, speed=np.zeros_like(v)),
        np.where(v >= 0, P.F_s_pos, P.F_s_neg) * np.tanh(v / P.v_stick),
        rtol=1e-14,
    )
    np.testing.assert_allclose(act.friction_force(v, P, speed=np.abs(v)), F, rtol=1e-14)
    Fc = act.friction_force(v, P.replace(friction_model=2))
    np.testing.assert_allclose(Fc, P.F_coulomb * np.tanh(v / P.v_stick))
    Fv = act.friction_force(v, P.replace(friction_model=3))
    np.testing.assert_allclose(Fv, P.b_viscous * v)


def test_friction_speed_memory():
    x_d = np.array([0.1, -0.05, 0.0])
    s = np.array([0.02, 0.06, 0.01])
    np.testing.assert_allclose(act.friction_speed_rate(x_d, s, P), (np.abs(x_d) - s) / P.tau_friction)
    assert np.all(act.friction_speed_rate(x_d, s, P.replace(tau_friction=0.0)) == 0)
    for model in (2, 3):  # no Stribeck level, no memory
        assert np.all(act.friction_speed_rate(x_d, s, P.replace(friction_model=model)) == 0)
    # the lag relaxes to |x_d|: integrate exactly-solvable s' = (|v| - s)/tau
    tau, v = P.tau_friction, 0.03
    s_t, dt = 0.0, tau / 1000
    for _ in range(3000):  # 3 tau, explicit Euler
        s_t += dt * act.friction_speed_rate(v, s_t, P)
    assert s_t == pytest.approx(v * (1 - math.exp(-3)), rel=2e-3)


def test_end_stops():
    x = np.array([-0.001, 0.0, 0.15, P.c, P.c + 0.002, -0.0005])
    x_d = np.array([-0.01, 0.0, 0.3, 0.0, 0.02, 0.01])
    F, contact = act.end_stop_force(x, x_d, P)
    np.testing.assert_array_equal(contact, [True, False, False, False, True, True])
    np.testing.assert_allclose(F[[1, 2, 3]], 0.0)
    assert F[0] == pytest.approx(P.k_stop * 0.001 + P.d_stop * 0.01)
    assert F[4] == pytest.approx(-P.k_stop * 0.002 - P.d_stop * 0.02)
    assert F[5] == pytest.approx(P.k_stop * 0.0005 - P.d_stop * 0.01)


# ---------------------------------------------------------------- whole plant


def test_initial_state_is_static_equilibrium():
    s = plant.initial_state(P)
    X, Xd, P1, P2, spool, spool_rate, fr_speed = plant.split_state(s)
    np.testing.assert_allclose(X, P.pose_start)
    assert np.all(Xd == 0) and np.all(spool == 0) and np.all(spool_rate == 0) and np.all(fr_speed == 0)
    np.testing.assert_allclose(P2, P.P2_start)
    ds = plant.state_derivative(s, np.zeros(6), P)
    assert np.max(np.abs(ds[6:12])) < 1e-10  # no acceleration
    assert np.max(np.abs(ds[12:24])) < 1e-6  # no pressure rates [Pa/s]
    assert np.all(ds[24:] == 0)
    # SPEC 8: static leg force at X0 about 162.8 N, chamber 1 at about 13 bar
    F_h = act.hydraulic_force(P1, P2, P)
    np.testing.assert_allclose(F_h, 162.8, rtol=0.01)
    np.testing.assert_allclose(P1, 13e5, rtol=0.02)
    # independent: vertical force balance of the symmetric home pose (rods' weight along the legs)
    S, L = kin.leg_vectors(X, P)
    cz = S[:, 2] / L
    assert 6 * (F_h[0] - P.m_p * P.g * cz[0]) * cz[0] == pytest.approx(P.m * P.g, rel=1e-12)


def test_initial_state_equilibrium_elsewhere_and_with_valve_dynamics():
    pose = (0.02, -0.01, 0.63, 0.05, -0.03, 0.1)
    p = P.replace(pose_start=pose, payload_mass=40.0, valve_dynamics=True)
    s = plant.initial_state(p)
    ds = plant.state_derivative(s, np.zeros(6), p)
    assert np.max(np.abs(ds)) < 1e-6
    # a short run at rest stays at rest (RK4 at the FMU's step: the tanh friction is stiff near 0)
    for _ in range(100):
        s = plant.rk4_step(s, np.zeros(6), p.step_size, p)
    np.testing.assert_allclose(s[:6], pose, atol=1e-12)
    np.testing.assert_allclose(s[6:12], 0.0, atol=1e-10)


def test_plant_derivative_is_consistent_with_joint_space_dynamics():
    rng = np.random.default_rng(RNG_SEED + 15)
    p = P.replace(valve_dynamics=True)
    for _ in range(5):
        s = plant.initial_state(P).copy()
        s[0:6] = random_pose(rng)
        s[6:12] = random_rate(rng) * 0.2
        s[12:24] = rng.uniform(0.5e6, 4.5e6, 12)
        s[24:30] = rng.uniform(-2, 2, 6)
        s[30:36] = rng.uniform(-50, 50, 6)
        s[36:42] = rng.uniform(0, 0.1, 6)
        u = rng.uniform(-3, 3, 6)
        ds = plant.state_derivative(s, u, p)
        X, Xd = s[0:6], s[6:12]
        np.testing.assert_allclose(ds[0:6], Xd)
        J, Jd = kin.jacobian(X, p), kin.jacobian_dot(X, Xd, p)
        q_d, q_dd = J @ Xd, J @ ds[6:12] + Jd @ Xd
        Mbar, Cbar, Gbar = dyn.joint_space_dynamics(X, Xd, p)
        out = plant.outputs(s, u, p)
        F_stop, _ = act.end_stop_force(out["leg_length"] - p.l_min, q_d, p)
        # friction from the remembered speed, which lags |q_d|
        np.testing.assert_allclose(out["friction_force"], act.friction_force(q_d, p, speed=s[36:42]))
        np.testing.assert_allclose(ds[36:42], (np.abs(q_d) - s[36:42]) / p.tau_friction)
        # S-5.14 with end stops: Mbar q_dd + Cbar q_d + Gbar + F_a = F_h + F_stop
        np.testing.assert_allclose(
            Mbar @ q_dd + Cbar @ q_d + Gbar + out["friction_force"], out["hydraulic_force"] + F_stop, atol=1e-8
        )
        # pressure rates use the spool (valve dynamics on), not u
        P1_d, P2_d = act.pressure_rates(act.dead_zone(s[24:30], p), s[12:18], s[18:24], out["leg_length"] - p.l_min, q_d, p)
        np.testing.assert_allclose(ds[12:18], P1_d)
        np.testing.assert_allclose(ds[18:24], P2_d)
        np.testing.assert_allclose(ds[24:30], s[30:36])
        np.testing.assert_allclose(ds[30:36], p.omega_v**2 * (u - s[24:30]) - 2 * p.xi_v * p.omega_v * s[30:36])
        # without valve dynamics the spool is not driven (it starts centred and stays) and u
        # drives the flows
        ds0 = plant.state_derivative(s, u, P)
        np.testing.assert_allclose(ds0[24:30], s[30:36])
        assert np.all(ds0[30:36] == 0)
        P1_d, _ = act.pressure_rates(act.dead_zone(u, P), s[12:18], s[18:24], out["leg_length"] - P.l_min, q_d, P)
        np.testing.assert_allclose(ds0[12:18], P1_d)


def test_state_layout_is_the_toml_state_table():
    with open(ROOT / "plant_fmu" / "stewart" / "model.toml", "rb") as fh:
        states = tomllib.load(fh)["state"]
    assert [e["name"] for e in states] == list(plant.STATE_NAMES)
    assert sum(e.get("size", 1) for e in states) == plant.STATE_SIZE == plant.initial_state(P).size
    for e in states:
        assert plant.SLICES[e["name"]].stop - plant.SLICES[e["name"]].start == e.get("size", 1)


def test_memoryless_friction_when_tau_is_zero():
    p = P.replace(tau_friction=0.0)
    s = plant.initial_state(p)
    s[6:12] = np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.0])
    s[36:42] = 0.5  # ignored
    out = plant.outputs(s, np.zeros(6), p)
    np.testing.assert_allclose(out["friction_force"], act.friction_force(out["leg_velocity"], p))


def test_outputs():
    rng = np.random.default_rng(RNG_SEED + 16)
    s = plant.initial_state(P).copy()
    s[0:6] = random_pose(rng)
    s[6:12] = random_rate(rng) * 0.1
    out = plant.outputs(s, np.zeros(6), P)
    assert set(out) >= {"leg_length", "leg_velocity", "hydraulic_force", "friction_force", "end_stop"}
    h = 1e-6
    L_fd = (kin.inverse_kinematics(s[0:6] + h * s[6:12], P) - kin.inverse_kinematics(s[0:6] - h * s[6:12], P)) / (2 * h)
    np.testing.assert_allclose(out["leg_velocity"], L_fd, atol=1e-9)
    np.testing.assert_allclose(out["friction_force"], act.friction_force(L_fd, P, speed=s[36:42]), rtol=1e-6, atol=1e-6)
    assert np.all(out["end_stop"] == 0.0)


def test_run_into_end_stop_stays_finite_and_is_flagged():
    # pure heave at 0.5 mm from full extension, every valve opened to extend (+5 V)
    B, T = kin.base_joints(P), kin.top_joints(P)
    d_xy = np.linalg.norm(T[0, :2] - B[0, :2])  # horizontal leg span, the same for every leg
    z_hi = math.sqrt((P.l_max - 0.0005) ** 2 - d_xy**2) - T[0, 2] + B[0, 2]
    np.testing.assert_allclose(kin.inverse_kinematics([0, 0, z_hi, 0, 0, 0], P), P.l_max - 0.0005, atol=1e-12)
    p = P.replace(pose_start=(0.0, 0.0, z_hi, 0.0, 0.0, 0.0))
    s = plant.initial_state(p)
    u = np.full(6, 5.0)
    flagged = False
    L_max_seen = 0.0
    for _ in range(400):  # 40 ms
        s = plant.rk4_step(s, u, p.step_size, p)
        out = plant.outputs(s, u, p)
        flagged |= bool(out["end_stop"].any())
        L_max_seen = max(L_max_seen, out["leg_length"].max())
    assert np.all(np.isfinite(s))
    assert flagged
    assert L_max_seen < P.l_max + 0.002
    assert out["end_stop"].all()  # pressed against the stop at the end, P1 near supply
    np.testing.assert_allclose(s[12:18], P.P_s, rtol=0.05)


def test_enumeration_parameters_take_item_names_as_the_fmu_does():
    from plant_fmu.params import FrictionModel

    assert StewartParams.defaults(friction_model="coulomb").friction_model == FrictionModel.COULOMB
    assert StewartParams.defaults(friction_model=3).friction_model == FrictionModel.VISCOUS
    with pytest.raises(ValueError, match="1=stribeck, 2=coulomb, 3=viscous"):
        StewartParams.defaults(friction_model="lugre")

"""Tests of the Python 2-DOF arm model (docs/models/arm.md) against invariants and independent
computations."""

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from scipy.integrate import solve_ivp


from plant_fmu.arm import dynamics as arm
from plant_fmu.params import ArmParams
from plant_fmu.variables import PACKAGE_DIR

P = ArmParams.defaults()
SEED = 777


def _states(rng, n):
    th = rng.uniform(-math.pi, math.pi, size=(n, 2))
    w = rng.uniform(-3.0, 3.0, size=(n, 2))
    return th, w


def _link_points(theta, p):
    """Positions of the two point masses (independent of the module)."""
    t1, t2 = theta
    p1 = np.array([p.l1 * math.cos(t1), p.l1 * math.sin(t1)])
    p2 = p1 + np.array([p.l2 * math.cos(t1 + t2), p.l2 * math.sin(t1 + t2)])
    return p1, p2


def _kinetic_indep(theta, omega, p, h=1e-6):
    """Kinetic energy from tip velocities by central differences of the positions along omega."""
    a1, a2 = _link_points(theta + h * omega, p)
    b1, b2 = _link_points(theta - h * omega, p)
    v1, v2 = (a1 - b1) / (2 * h), (a2 - b2) / (2 * h)
    return 0.5 * (p.m1 * v1 @ v1 + p.m2 * v2 @ v2)


def _kinetic_exact(theta, omega, p):
    """Kinetic energy from the point masses' velocities, differentiated by hand."""
    t1, t2 = theta
    w1, w2 = omega
    v1 = p.l1 * w1 * np.array([-math.sin(t1), math.cos(t1)])
    v2 = v1 + p.l2 * (w1 + w2) * np.array([-math.sin(t1 + t2), math.cos(t1 + t2)])
    return 0.5 * (p.m1 * v1 @ v1 + p.m2 * v2 @ v2)


def _potential_indep(theta, p):
    p1, p2 = _link_points(theta, p)
    return p.a_g * (p.m1 * p1[1] + p.m2 * p2[1])


def test_params_match_toml():
    with open(PACKAGE_DIR / "arm" / "model.toml", "rb") as fh:
        table = {e["name"]: e for e in tomllib.load(fh)["parameter"]}
    assert [f.name for f in dataclasses.fields(ArmParams)] == list(table)
    for name, e in table.items():
        v = getattr(P, name)
        assert v == (tuple(e["start"]) if isinstance(e["start"], list) else e["start"])
    with pytest.raises(ValueError, match="l3"):
        ArmParams.defaults(l3=1.0)
    assert ArmParams.defaults(m2=0.5).m2 == 0.5


def test_tip_and_jacobian():
    rng = np.random.default_rng(SEED)
    th, _ = _states(rng, 20)
    tips = arm.tip_position(th, P)
    h = 1e-6
    for k in range(20):
        np.testing.assert_allclose(tips[k], _link_points(th[k], P)[1], atol=1e-15)
        J = arm.jacobian(th[k], P)
        Jfd = np.column_stack(
            [(arm.tip_position(th[k] + h * e, P) - arm.tip_position(th[k] - h * e, P)) / (2 * h) for e in np.eye(2)]
        )
        np.testing.assert_allclose(J, Jfd, atol=1e-9)
    # singular when stretched or folded
    for t2 in (0.0, math.pi, -math.pi):
        assert abs(np.linalg.det(arm.jacobian([0.3, t2], P))) < 1e-15


@pytest.mark.parametrize("elbow", ["up", "down"])
def test_inverse_kinematics_round_trip(elbow):
    rng = np.random.default_rng(SEED + 1)
    r = rng.uniform(0.02, 0.49, 50)
    phi = rng.uniform(-math.pi, math.pi, 50)
    x, y = r * np.cos(phi), r * np.sin(phi)
    th = arm.inverse_kinematics(x, y, P, elbow=elbow)
    np.testing.assert_allclose(arm.tip_position(th, P), np.column_stack([x, y]), atol=1e-12)
    if elbow == "down":
        assert np.all(th[:, 1] >= 0)
    else:
        assert np.all(th[:, 1] <= 0)
    # scalar call gives one solution (2,)
    assert arm.inverse_kinematics(0.3, 0.1, P, elbow=elbow).shape == (2,)


def test_inverse_kinematics_errors():
    with pytest.raises(ValueError):
        arm.inverse_kinematics(0.6, 0.0, P)
    with pytest.raises(ValueError):
        arm.inverse_kinematics(0.3, 0.1, P, elbow="sideways")
    # the two elbows are mirror images about the shoulder-tip line
    up = arm.inverse_kinematics(0.3, 0.1, P, elbow="up")
    down = arm.inverse_kinematics(0.3, 0.1, P, elbow="down")
    assert up[1] == pytest.approx(-down[1])


def test_mass_matrix_spd_and_from_kinetic_energy():
    rng = np.random.default_rng(SEED + 2)
    p = ArmParams.defaults(m1=0.3, m2=0.7, l1=0.25, l2=0.4)
    th, _ = _states(rng, 20)
    E = np.eye(2)
    for t in th:
        M = arm.mass_matrix(t, p)
        np.testing.assert_allclose(M, M.T, atol=0)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        Mref = np.array(
            [[_kinetic_indep(t, E[i] + E[j], p) - _kinetic_indep(t, E[i], p) - _kinetic_indep(t, E[j], p) for j in range(2)]
             for i in range(2)]
        )  # fmt: skip
        np.testing.assert_allclose(M, Mref, atol=1e-9)


def test_coriolis_skew_and_velocity_terms_from_lagrangian():
    rng = np.random.default_rng(SEED + 3)
    p = ArmParams.defaults(m1=0.3, m2=0.7, l2=0.4)
    th, w = _states(rng, 20)
    h = 1e-6
    for t, om in zip(th, w):
        C = arm.coriolis_matrix(t, om, p)
        np.testing.assert_allclose(C @ om, arm.velocity_terms(t, om, p), atol=1e-14)
        M_dot = (arm.mass_matrix(t + h * om, p) - arm.mass_matrix(t - h * om, p)) / (2 * h)
        N = M_dot - 2 * C
        np.testing.assert_allclose(N, -N.T, atol=1e-8)
        # Euler-Lagrange: v = d/dt(dT/d omega)|_{theta_dd = 0} - dT/d theta, T from the tip velocities
        dT_dth = np.array(
            [(_kinetic_exact(t + h * e, om, p) - _kinetic_exact(t - h * e, om, p)) / (2 * h) for e in np.eye(2)]
        )
        v_ref = M_dot @ om - dT_dth
        np.testing.assert_allclose(arm.velocity_terms(t, om, p), v_ref, atol=1e-8)
        assert _kinetic_exact(t, om, p) == pytest.approx(0.5 * om @ arm.mass_matrix(t, p) @ om, rel=1e-12)


def test_gravity_is_gradient_of_potential():
    rng = np.random.default_rng(SEED + 4)
    th, _ = _states(rng, 20)
    h = 1e-6
    for t in th:
        g_fd = np.array([(_potential_indep(t + h * e, P) - _potential_indep(t - h * e, P)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(arm.gravity_terms(t, P), g_fd, atol=1e-8)
        assert arm.energy(t, [0.0, 0.0], P) == pytest.approx(_potential_indep(t, P), abs=1e-15)


def test_friction():
    w = np.array([[0.5, -2.0], [-1e-5, 3e-5], [0.0, 0.0]])
    f = arm.friction_torque(w, P)
    v, c = np.array(P.v_viscous), np.array(P.c_coulomb)
    np.testing.assert_allclose(f[0], v * w[0] + c * np.sign(w[0]), rtol=1e-12)  # |w| >> w_stick
    np.testing.assert_allclose(f[1], v * w[1] + c * np.tanh(w[1] / P.w_stick))
    np.testing.assert_allclose(f[2], 0.0)
    np.testing.assert_allclose(arm.friction_torque(w, P, regularised=False), v * w + c * np.sign(w))


def test_forward_and_inverse_dynamics_agree():
    rng = np.random.default_rng(SEED + 5)
    th, w = _states(rng, 20)
    tau = rng.uniform(-2, 2, size=(20, 2))
    acc = arm.forward_dynamics(th, w, tau, P)
    np.testing.assert_allclose(arm.inverse_dynamics(th, w, acc, P), tau, atol=1e-10)
    for k in range(3):
        np.testing.assert_allclose(arm.forward_dynamics(th[k], w[k], tau[k], P), acc[k], atol=1e-12)


def _integrate(p, y0, T, tau=(0.0, 0.0)):
    def rhs(_t, y):
        return np.concatenate([y[2:], arm.forward_dynamics(y[:2], y[2:], tau, p)])

    return solve_ivp(rhs, (0.0, T), y0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=False)


def test_energy_conserved_without_friction_and_torque():
    p = ArmParams.defaults(c_coulomb=(0.0, 0.0), v_viscous=(0.0, 0.0))
    y0 = np.array([0.4, 1.0, 2.0, -3.0])
    sol = _integrate(p, y0, 2.0)
    assert sol.success
    E = arm.energy(sol.y[:2].T, sol.y[2:].T, p)
    scale = abs(E[0]) + abs(arm.energy(y0[:2], [0, 0], p))
    assert np.max(np.abs(E - E[0])) / scale < 1e-8
    assert np.ptp(sol.y[1]) > 1.0  # the arm really moved


def test_friction_dissipates_energy():
    y0 = np.array([0.4, 1.0, 2.0, -3.0])
    sol = _integrate(P, y0, 0.2)
    E = arm.energy(sol.y[:2].T, sol.y[2:].T, P)
    assert np.all(np.diff(E) <= 1e-12)

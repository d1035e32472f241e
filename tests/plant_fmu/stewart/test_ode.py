"""The whole Stewart plant as one ODE (docs/models/stewart-dynamics.md#plant-ode): its initial
equilibrium, its consistency with the joint-space dynamics, its state layout and outputs, end
stops."""

import tomllib

import math

import numpy as np
import pytest
from stewart_samples import P, RNG_SEED, random_pose, random_rate

from plant_fmu.params import StewartParams
from plant_fmu.variables import PACKAGE_DIR
from plant_fmu.stewart import actuator as act
from plant_fmu.stewart import dynamics as dyn
from plant_fmu.stewart import kinematics as kin
from plant_fmu.stewart import ode as plant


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
    # static leg force at X0 about 162.8 N, chamber 1 at about 13 bar (stewart-hydraulics.md#initial-state)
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
    # a short run at rest stays at rest (RK4 at 0.1 ms: the tanh friction is stiff near 0)
    for _ in range(100):
        s = plant.rk4_step(s, np.zeros(6), 1e-4, p)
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
        # Vargas (2021), eq. (5.14) with end stops: Mbar q_dd + Cbar q_d + Gbar + F_a = F_h + F_stop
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
    with open(PACKAGE_DIR / "stewart" / "model.toml", "rb") as fh:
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
    for _ in range(400):  # 40 ms of RK4 at 0.1 ms
        s = plant.rk4_step(s, u, 1e-4, p)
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

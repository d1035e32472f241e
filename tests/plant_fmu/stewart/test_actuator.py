"""The hydraulic actuator (docs/models/stewart-hydraulics.md): dead zone and its compensation,
orifice root, flows, mass conservation in the chambers, the inverse model, friction and end
stops."""

import math

import numpy as np
import pytest
from stewart_samples import P, RNG_SEED

from plant_fmu.stewart import actuator as act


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
    F_h_dot = P.A_1 * P1_d - P.A_2 * P2_d  # d/dt of Vargas (2021), eq. (4.18)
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

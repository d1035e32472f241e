"""stewart-ct with ``friction_compensation = "adaptive"`` (controller_service/controllers/
composite_adaptation.py): the friction regressor against the plant's Stribeck curve, the leg
balance the composite law predicts against the plant's own motion and forces, real runs whose
logged estimates are compared to the plant's payload and friction levels, and the refusal of
bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.controllers.base import Rig
from controller_service.controllers.composite_adaptation import stribeck_regressor
from controller_service.controllers.payload_adaptation import payload_regressor
from controller_service.controllers.stewart_ct import (MassCoriolis, PoseEstimate, StewartCT, task_motion,
                                                       unloaded_dynamics)
from io_bridge.log.reader import read_run_log
from plant_fmu.params import FrictionModel, StewartParams
from plant_fmu.stewart.actuator import friction_force
from plant_fmu.stewart.dynamics import coriolis_matrix, mass_matrix
from plant_fmu.stewart.kinematics import jacobian, jacobian_dot
from testkit import events, hil_run

CONFIG = "stewart_ct_adaptive_friction_traj1_ideal_200kg"
PAYLOAD = 200.0  # kg, the config's
STEP_TIME, STEP_MASS = 3.0, 150.0  # s, kg
PLANT = StewartParams.defaults()  # the plant's friction levels (the config leaves them as they are)
LEVELS = np.array([PLANT.F_c_pos, PLANT.F_s_pos, PLANT.F_c_neg, PLANT.F_s_neg])


@pytest.fixture(scope="module")
def loaded_run(bundled_run):
    """The bundled config as a user runs it (20 s): 200 kg and the friction the controller
    starts without."""
    return bundled_run(CONFIG)


@pytest.fixture(scope="module")
def empty_run(tmp_path_factory):
    """The same controller at 0 kg."""
    return hil_run(CONFIG, tmp_path_factory.mktemp("empty"), "plant.parameters.payload_mass=0")


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    """No payload until 3 s, then 150 kg; 6.5 s."""
    return hil_run(CONFIG, tmp_path_factory.mktemp("step"), "plant.parameters.payload_mass=0",
                   f"plant.parameters.payload_step_mass={STEP_MASS}", f"plant.parameters.payload_step_time={STEP_TIME}",
                   duration=6.5)


def estimates(run):
    """(t [s], payload estimate [kg], friction levels [N] (n, 4)) from the logged commands."""
    log = read_run_log(run.path, topics=["/command"])
    t = log.arrays("/command", "seq") * run.config["run"]["period"]
    return t, log.arrays("/command", "estimates.payload_mass"), log.arrays("/command", "estimates.friction_levels")


def test_regressor_is_the_plants_steady_stribeck_curve():
    """Phi(q_dot) theta equals the plant model's memoryless Stribeck friction (Vargas (2021),
    eq. (6.3)) with levels theta, on both sides of 0 and at 0."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        levels = rng.uniform(10.0, 500.0, 4)
        p = PLANT.replace(friction_model=FrictionModel.STRIBECK, F_c_pos=levels[0], F_s_pos=levels[1],
                          F_c_neg=levels[2], F_s_neg=levels[3])
        q_dot = np.r_[rng.normal(0.0, 0.02, 4), 0.0, -1e-4]
        np.testing.assert_allclose(stribeck_regressor(q_dot, p.v_stribeck, p.v_stick) @ levels,
                                   friction_force(q_dot, p), rtol=1e-12, atol=1e-12)


def test_the_leg_balance_holds_on_the_plants_own_motion(loaded_run):
    """The composite law's prediction y = F_h - (Mbar0 q_dd + Cbar0 q_dot + Gbar0) = Y(q_dd) m_L +
    F_a (Vargas (2021), eq. (5.9)), evaluated with the controller's model on the plant's logged
    truth (pose, leg rates, hydraulic and friction forces; q_dd by central differences): the residual is small
    against the payload's share."""
    _, run, _ = loaded_run
    ct = StewartCT({"payload": "adaptive", "friction_compensation": "adaptive"}, Rig())
    tr, h = run.truth, run.config["run"]["period"]
    worst, share = 0.0, 0.0
    for k in range(2000, 6000, 50):
        X, X_dot, q_dot = tr["pose"][k], tr["pose_rate"][k], tr["leg_velocity"][k]
        q_dd = (tr["leg_velocity"][k + 1] - tr["leg_velocity"][k - 1]) / (2 * h)
        J, J_dot = jacobian(X, ct.model), jacobian_dot(X, X_dot, ct.model)
        Ji = np.linalg.inv(J)
        M, C = mass_matrix(X, ct.model), coriolis_matrix(X, X_dot, ct.model)
        mass, load = unloaded_dynamics(ct.model, MassCoriolis(M, C), PoseEstimate(X, X_dot, J, Ji, J_dot, 0), q_dot)
        y = tr["hydraulic_force"][k] - (mass @ q_dd + load)
        payload = PAYLOAD * payload_regressor(Ji, task_motion(Ji, J_dot, q_dd, q_dot)[0], ct.model.g)
        worst = max(worst, np.abs(y - payload - tr["friction_force"][k]).max())
        share = max(share, np.abs(payload).max())
    print(f"leg balance residual max {worst:.2f} N against a payload share up to {share:.0f} N")
    assert worst < 0.01 * share


def test_the_estimates_converge_to_the_plants_payload_and_friction(loaded_run):
    stdout, run, _ = loaded_run
    print(stdout)
    t, mass, levels = estimates(run)
    settled = t >= 5.0
    print(f"payload estimate from 5 s: {mass[settled].min():.1f} .. {mass[settled].max():.1f} kg for {PAYLOAD:g}; "
          f"levels at {t[-1]:.1f} s {np.round(levels[-1], 1).tolist()} N for {LEVELS.tolist()}")
    assert np.all(np.abs(mass[settled] - PAYLOAD) < 0.05 * PAYLOAD)  # within 5 % after 5 s
    np.testing.assert_allclose(levels[-1], LEVELS, rtol=0.10)
    assert not events(run, "fk_failure") and not run.truth["end_stop"][run.time >= 1.0].any()


def test_tracking_at_200_kg_is_within_10_percent_of_the_same_controller_at_0_kg(loaded_run, empty_run):
    """The joints RMSE at 200 kg against the same controller's at 0 kg, as ``hil metrics``
    computes it (over 2-20 s), and the estimate at 0 kg."""
    loaded, empty = (run.metrics["joint_rmse_m"] for _, run, _ in (loaded_run, empty_run))
    _, mass, _ = estimates(empty_run[1])
    print(f"joints RMSE {loaded * 1e3:.4f} mm at {PAYLOAD:g} kg, {empty * 1e3:.4f} mm at 0 kg "
          f"({loaded / empty - 1:+.1%}); the estimate at 0 kg {mass.min():.2f} .. {mass.max():.2f} kg")
    assert loaded < 1.10 * empty
    assert 0.0 <= mass.min() and mass.max() < 0.05 * PAYLOAD


def test_the_estimate_stays_near_zero_without_payload_and_follows_a_step(step_run):
    stdout, run, _ = step_run
    t, mass, _ = estimates(run)
    before, after = mass[(t >= 1.0) & (t < STEP_TIME)], mass[t >= STEP_TIME + 2.5]
    print(f"payload estimate 1..{STEP_TIME:g} s: {before.min():.2f} .. {before.max():.2f} kg; from "
          f"+2.5 s after the {STEP_MASS:g} kg step: {after.min():.1f} .. {after.max():.1f} kg")
    assert 0.0 <= before.min() and before.max() < 0.05 * STEP_MASS
    assert np.all(np.abs(after - STEP_MASS) < 0.05 * STEP_MASS)


@pytest.mark.parametrize("bad,key,why", [
    ({"friction_compensation": "learned"}, "friction_compensation", "must be one of"),
    ({"friction_compensation": "adaptive", "friction_gain": 0.0}, "friction_gain", "must be > 0"),
    ({"friction_compensation": "adaptive", "friction_high": -5.0}, "friction_high", "must be > 0"),
    ({"friction_compensation": "adaptive", "adaptation_forgetting": float("nan")}, "adaptation_forgetting",
     "must be finite"),
    ({"friction_compensation": "adaptive", "adaptation_weight": 0.0}, "adaptation_weight", "must be > 0"),
    ({"friction_compensation": "adaptive", "adaptation_cutoff": "fast"}, "adaptation_cutoff", "must be a number"),
    ({"friction_compensation": "adaptive", "adaptation_forgeting": 1.0}, "adaptation_forgeting",
     "did you mean 'adaptation_forgetting'"),
])
def test_bad_friction_adaptation_parameters_are_refused_naming_the_key(bad, key, why):
    with pytest.raises(ValueError) as e:
        StewartCT(bad, Rig())
    assert f"controller.parameters.{key}" in str(e.value) and why in str(e.value)

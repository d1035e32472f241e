"""stewart-ct with ``payload = "adaptive"`` (controller_service/controllers/payload_adaptation.py):
the payload regressor against the model's joint-space dynamics, a real run with a payload
step mid-run (0 -> 150 kg at 10 s, the plant's payload_step_mass) whose logged estimate is
compared to the known payload, and the refusal of bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.controllers.base import Rig
from controller_service.controllers.payload_adaptation import payload_regressor
from controller_service.controllers.stewart_ct import StewartCT
from plant_fmu.params import StewartParams
from plant_fmu.stewart.dynamics import joint_space_dynamics
from plant_fmu.stewart.kinematics import jacobian, jacobian_dot
from controller_service.trajectories import TRAJECTORY_1
from io_bridge.log.reader import read_run_log
from testkit import CONFIGS, events, hil_run, joint_rmse

STEP_TIME, STEP_MASS = 10.0, 150.0  # s, kg


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    """Adaptive CT with Stribeck compensation (the model's levels are the plant's), Trajectory
    1, ideal I/O, 14 s: no payload until 10 s, then 150 kg that the controller is not told of."""
    return hil_run("stewart_ct_adaptive_stribeck_traj1_ideal_200kg", tmp_path_factory.mktemp("step"),
                   "plant.parameters.payload_mass=0", f"plant.parameters.payload_step_mass={STEP_MASS}",
                   f"plant.parameters.payload_step_time={STEP_TIME}", duration=14.0)


def test_the_estimate_stays_bounded_at_no_payload_and_converges_on_the_step(step_run):
    stdout, run, _ = step_run
    print(stdout)
    commands = read_run_log(run.path, topics=["/command"]).topics["/command"]
    seq = np.array([c.seq for c in commands])
    mass = np.array([c.estimates.payload_mass for c in commands])
    assert all(c.estimates.HasField("payload_mass") for c in commands)
    t = seq * run.config["run"]["period"]
    before = mass[(t >= 1.0) & (t < STEP_TIME)]
    after = mass[t >= STEP_TIME + 2.5]
    at = {s: mass[np.searchsorted(t, STEP_TIME + s)] for s in (0.5, 1.0, 1.5, 2.0, 2.5)}
    print(f"payload estimate, no payload (1..10 s): {before.min():.2f} .. {before.max():.2f} kg; after the "
          f"{STEP_MASS:g} kg step: " + ", ".join(f"+{s} s {m:.1f}" for s, m in at.items())
          + f"; from +2.5 s on {after.min():.1f} .. {after.max():.1f} kg")
    assert 0.0 <= before.min() and before.max() < 0.05 * STEP_MASS  # bounded, near the true 0 kg
    assert np.all(np.abs(after - STEP_MASS) < 0.05 * STEP_MASS)  # within 5 % 2.5 s after the step
    # and the tracking recovers: the joint error late after the step as before it
    settled, nominal = joint_rmse(run, STEP_TIME + 2.5, 14.0), joint_rmse(run, 2.0, STEP_TIME)
    print(f"joints RMSE 2..10 s {nominal * 1e3:.3f} mm, 12.5..14 s {settled * 1e3:.3f} mm")
    assert settled < 2.0 * nominal + 0.05e-3
    assert not events(run, "fk_failure") and not run.truth["end_stop"][run.time >= 1.0].any()


def test_regressor_is_the_payloads_part_of_the_joint_space_dynamics():
    """Y m equals Mbar nu_dot + Cbar nu + Gbar with m kg at the top-frame origin minus the same
    without it (Vargas (2021), eqs. (5.11) .. (5.13), from stewart_dynamics), along Trajectory 1."""
    empty, loaded = StewartParams.defaults(), StewartParams.defaults(payload_mass=73.0)
    rng = np.random.default_rng(2)
    for t in np.linspace(0.0, 10.0, 21):
        X, X_dot, _ = TRAJECTORY_1.pose(t)
        J, J_dot = jacobian(X, empty), jacobian_dot(X, X_dot, empty)
        Ji = np.linalg.inv(J)
        nu, nu_dot = J @ X_dot + rng.normal(0, 0.01, 6), rng.normal(0, 0.5, 6)
        forces = []
        for p in (empty, loaded):
            Mbar, Cbar, Gbar = joint_space_dynamics(X, X_dot, p, J=J, J_dot=J_dot)
            forces.append(Mbar @ nu_dot + Cbar @ nu + Gbar)
        accel = Ji @ (nu_dot - J_dot @ (Ji @ nu))
        np.testing.assert_allclose(73.0 * payload_regressor(Ji, accel, empty.g), forces[1] - forces[0],
                                   rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("bad,key,why", [
    ({"payload": "learned"}, "payload", "must be one of 'fixed', 'adaptive'"),
    ({"payload": "adaptive", "payload_gain": 0.0}, "payload_gain", "must be > 0"),
    ({"payload": "adaptive", "payload_gain": float("inf")}, "payload_gain", "must be finite"),
    ({"payload": "adaptive", "payload_bounds": [100.0, 50.0]}, "payload_bounds", "0 <= low < high"),
    ({"payload": "adaptive", "payload_bounds": [-10.0, 50.0]}, "payload_bounds", "0 <= low < high"),
    ({"payload": "adaptive", "payload_bounds": 500.0}, "payload_bounds", "must be [low, high] kg"),
    ({"payload": "adaptive", "model": {"payload_mass": 600.0}}, "model.payload_mass", "within payload_bounds"),
    ({"payload_gian": 1.0}, "payload_gian", "did you mean 'payload_gain'"),
])
def test_bad_payload_parameters_are_refused_naming_the_key(bad, key, why):
    with pytest.raises(ValueError) as e:
        StewartCT(bad, Rig())
    assert f"controller.parameters.{key}" in str(e.value) and why in str(e.value)


@pytest.mark.parametrize("config", ["stewart_ct_observer_traj1_microlabbox", "stewart_ct_observer_traj2_microlabbox",
                                    "stewart_ct_adaptive_traj1_ideal_200kg",
                                    "stewart_ct_adaptive_stribeck_traj1_ideal_200kg",
                                    "stewart_ct_observer_adaptive_traj1_microlabbox_200kg",
                                    "stewart_ct_adaptive_friction_traj1_ideal_200kg"])
def test_the_bundled_configs_load_and_their_controller_takes_them(config):
    """The configs of docs/results/stewart-beyond.md#table: valid, the plant accepts its
    parameters, stewart-ct its own."""
    from io_bridge.run.launch import prepare

    cfg, plant = prepare(CONFIGS / f"{config}.toml")
    try:
        ct = StewartCT(cfg.controller.parameters.to_dict(), Rig(cfg.run.period, cfg.io_settings()))
    finally:
        plant.close()
    assert (ct._observer is not None) == ("observer" in config)
    assert ct._payload_adaptive == ("adaptive" in config)
    assert (ct._composite is not None) == ("friction" in config)

"""stewart-ct with ``velocity_estimator = "observer"`` (controller_service/controllers/leg_observer.py):
a real run with MicroLabBox I/O (bridge, controller in its own process over zenoh, MCAP log
read back), its logged estimates against the plant's truth in the same log, its commands
replayed from the logged sensors, the prediction against the actuator model, and the refusal
of bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.controllers.base import Rig
from controller_service.controllers.leg_observer import LegObserver
from controller_service.controllers.stewart_ct import StewartCT
from plant_fmu.params import StewartParams
from plant_fmu.stewart.actuator import dead_zone, pressure_rates
from controller_service.protocol.measurement import from_sensors as measurement
from controller_service.protocol import wire_pb2
from io_bridge.analysis.metrics import metrics_of
from io_bridge.log.reader import read_run_log
from io_bridge.log.rundata import sensors_as_sent
from testkit import events, hil, hil_run, joint_rmse

CONFIG = "stewart_ct_observer_traj1_microlabbox"
SEED_EXPERIMENT_JOINT_RMSE = 1.01e-3  # m, Vargas (2021), Table 7.6, CT Trajectory 1, experiment
RIG_FILTER_JOINT_RMSE = 2.33e-3  # m, stewart_ct_traj1_microlabbox over 2..20 s (README), the rig's filter


@pytest.fixture(scope="module")
def observer_run(tmp_path_factory):
    """CT with the observer, Trajectory 1, MicroLabBox I/O, 6 s (the metrics over 0.6..6 s)."""
    return hil_run(CONFIG, tmp_path_factory.mktemp("observer"), duration=6.0)


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_observer_estimates_track_the_plants_truth(observer_run):
    """The logged estimates (/command estimates) against the truth of the same ticks (/truth),
    over the metric window: the leg velocity to a few mm/s, several times closer than the
    rig's three-stage filter (/sensors leg_velocity) in the same run; the leg lengths closer
    than one raw reading's noise (30 um); the pressures within the sensors' static offsets."""
    _, run, _ = observer_run
    log = read_run_log(run.path, topics=["/command", "/sensors"])
    est = log.arrays("/command", ["estimates.leg_length", "estimates.leg_velocity", "estimates.p1"])
    n = len(run.time)
    inside = run.time >= 0.1 * run.duration
    truth = run.truth
    v_err = rms((est["estimates.leg_velocity"][:n] - truth["leg_velocity"])[inside])
    rig_err = rms((log.arrays("/sensors", "leg_velocity")[:n] - truth["leg_velocity"])[inside])
    L_err = rms((est["estimates.leg_length"][:n] - truth["leg_length"])[inside])
    p1_err = np.abs(est["estimates.p1"][:n] - truth["p1"])[inside].max()
    speed = rms(truth["leg_velocity"][inside])
    print(f"leg velocity error rms: observer {v_err * 1e3:.2f} mm/s, rig filter {rig_err * 1e3:.2f} mm/s "
          f"(legs move at {speed * 1e3:.1f} mm/s rms); leg length error rms {L_err * 1e6:.1f} um; "
          f"p1 error max {p1_err / 1e5:.2f} bar")
    assert v_err < 4e-3 and v_err < rig_err / 3.0
    assert L_err < 30e-6
    assert p1_err < 1e5  # the offsets are up to 0.5 bar, the noise 0.4 bar at most


def test_observer_brings_ct_below_the_seeds_experiment(observer_run):
    """Joint RMSE below the seed's CT experiment (1.01 mm) and well below the rig filter's
    2.33 mm, no end stop, no saturation, no FK failure, and not growing over the run."""
    stdout, run, _ = observer_run
    print(stdout)
    m = metrics_of(run)
    early, late = joint_rmse(run, 1.0, 3.5), joint_rmse(run, 3.5, 6.0)
    print(f"joints RMSE {m['joint_rmse_m'] * 1e3:.3f} mm; 1..3.5 s {early * 1e3:.3f} mm, 3.5..6 s {late * 1e3:.3f} mm")
    assert m["joint_rmse_m"] < SEED_EXPERIMENT_JOINT_RMSE < RIG_FILTER_JOINT_RMSE
    assert late < 1.5 * early
    window = run.time >= 0.1 * run.duration  # after the start-up, which saturates (the reference starts away)
    assert not run.truth["end_stop"][window].any()
    assert np.abs(run.truth["valve_voltage"][window]).max() < 9.99
    assert not events(run, "fk_failure") and run.info.status == "completed"


def test_the_logged_commands_replay_bit_for_bit(observer_run):
    """The controller is a function of the sensor messages alone, with no clock in it, so that
    lockstep runs stay byte-identical: the run's /sensors through a fresh stewart-ct (the run's
    parameters and rig) give the logged /command, estimates included, bit for bit."""
    _, run, _ = observer_run
    config = run.config
    io = {k: v for k, v in config["io"].items() if k != "seed"}
    ct = StewartCT(config["controller"]["parameters"], Rig(config["run"]["period"], io))
    sensors, commands = sensors_as_sent(run.path), read_run_log(run.path, topics=["/command"]).topics["/command"]
    assert len(commands) == len(sensors) == 6000
    for logged_sensors, logged in zip(sensors, commands):
        cmd = ct.step(measurement(wire_pb2.StewartSensors.FromString(logged_sensors.SerializeToString())))
        assert cmd.volts.tolist() == list(logged.valve_voltage)
        assert cmd.estimates["leg_velocity"].tolist() == list(logged.estimates.leg_velocity)


@pytest.mark.parametrize("bad,key,why", [
    ({"velocity_estimator": "kalman"}, "velocity_estimator", "must be one of 'rig', 'observer'"),
    ({"velocity_estimator": "observer", "observer_pressure_noise": 0.0}, "observer_pressure_noise", "must be > 0"),
    ({"velocity_estimator": "observer", "observer_position_noise": -1e-6}, "observer_position_noise", "must be > 0"),
    ({"velocity_estimator": "observer", "observer_flow_noise": "x"}, "observer_flow_noise", "must be a number"),
    ({"velocity_estimator": "observer", "observer_flow_speed_noise": float("nan")}, "observer_flow_speed_noise",
     "must be finite"),
    ({"velocity_estimator": "observer", "observer_disturbance_noise": 0}, "observer_disturbance_noise",
     "must be > 0"),
    ({"observer_gain": 1.0}, "observer_gain", "unknown parameter"),
])
def test_bad_observer_parameters_are_refused_naming_the_key(bad, key, why):
    with pytest.raises(ValueError) as e:
        StewartCT(bad, Rig())
    assert f"controller.parameters.{key}" in str(e.value) and why in str(e.value)


def test_hil_run_refuses_a_bad_observer_parameter_before_starting(tmp_path):
    done = hil("run", f"hil_configs/{CONFIG}.toml", "--log-dir", str(tmp_path), "--quiet",
               "--set", "controller.parameters.observer_pressure_noise=0")
    assert done.returncode == 2
    assert done.stderr == "hil run: controller.parameters.observer_pressure_noise: must be > 0, got 0\n"
    assert not list(tmp_path.glob("*.mcap"))


def test_prediction_is_the_actuator_model_and_its_jacobian():
    """One prediction against the model functions: the pressures move by h times
    stewart_actuator.pressure_rates (Vargas (2021), eqs. (4.12) .. (4.17)) at v' = v + h (Mbar^-1
    (F_h - load) + d) and the dead-zoned command; and the F the covariance goes through against a numerical
    Jacobian of that step (read off the covariance: F e_j e_j^T F^T = cov' - Q)."""
    p = StewartParams.defaults()
    observer = LegObserver(p, Rig(1e-3, {"preset": "ideal"}))
    rng = np.random.default_rng(11)
    z = np.column_stack((rng.uniform(0.58, 0.80, 6), rng.choice([-1, 1], 6) * rng.uniform(0.005, 0.025, 6),
                         rng.uniform(0.5e6, 4.5e6, 6), rng.uniform(0.5e6, 4.5e6, 6), rng.normal(0.0, 2.0, 6)))
    mass_inverse = np.linalg.inv(np.diag(rng.uniform(30.0, 90.0, 6)) + rng.normal(0.0, 2.0, (6, 6)))
    load, volts = rng.normal(0.0, 300.0, 6), rng.choice([-1, 1], 6) * rng.uniform(0.3, 4.0, 6)

    def step(state, cov):
        observer.z, observer.cov = state.copy(), cov.copy()
        observer.dynamics(mass_inverse, load)
        observer.applied(volts)
        observer.predict()
        return observer.z.copy(), observer.cov.copy()

    after, Q = step(z, np.zeros((6, 5, 5)))
    h = observer.h
    v = z[:, 1] + h * (mass_inverse @ (p.A_1 * z[:, 2] - p.A_2 * z[:, 3] - load) + z[:, 4])
    P1_d, P2_d = pressure_rates(dead_zone(volts, p), z[:, 2], z[:, 3], z[:, 0] - p.l_min, v, p)
    np.testing.assert_allclose(after[:, 1], v, rtol=1e-12)
    np.testing.assert_allclose(after[:, 0], z[:, 0] + h * v, rtol=1e-12)
    np.testing.assert_allclose(after[:, 2], z[:, 2] + h * P1_d, rtol=1e-12)
    np.testing.assert_allclose(after[:, 3], z[:, 3] + h * P2_d, rtol=1e-12)
    scale = np.array([1e-3, 1e-3, 1e5, 1e5, 1.0])  # the filter's units
    for j in range(5):
        unit = np.zeros((6, 5, 5))
        unit[:, j, j] = 1.0
        column = step(z, unit)[1] - Q
        F_j = column[:, :, j] / np.sqrt(column[:, j, j])[:, None]  # column j of each leg's F
        numeric = np.empty((6, 5))
        for leg in range(6):  # each leg's own partials (the mean couples the legs through Mbar^-1)
            dz = np.zeros((6, 5))
            dz[leg, j] = 1e-4 * scale[j]
            numeric[leg] = (step(z + dz, Q)[0] - step(z - dz, Q)[0])[leg] / (2 * dz[leg, j]) * scale[j] / scale
        np.testing.assert_allclose(F_j, numeric, rtol=1e-5, atol=1e-8)

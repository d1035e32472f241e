"""stewart-ct with ``velocity_estimator = "observer"`` (controller_service/controllers/leg_observer.py):
a real run with MicroLabBox I/O (bridge, controller in its own process over zenoh, MCAP log
read back), its logged estimates against the plant's truth in the same log, determinism, and
the refusal of bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.controllers.base import Rig
from controller_service.controllers.stewart_ct import StewartCT
from io_bridge.logreader import metrics_of
from test_ct import events, hil, hil_run, joint_rmse
from test_runtime import data_messages

CONFIG = "stewart_ct_observer_traj1_microlabbox"
SEED_EXPERIMENT_JOINT_RMSE = 1.01e-3  # m, Table S-7.6, CT Trajectory 1, experiment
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
    est = run.log.arrays("/command", ["estimates.leg_length", "estimates.leg_velocity", "estimates.p1"])
    n = len(run.time)
    inside = run.time >= 0.1 * run.duration
    truth = run.truth
    v_err = rms((est["estimates.leg_velocity"][:n] - truth["leg_velocity"])[inside])
    rig_err = rms((run.log.arrays("/sensors", "leg_velocity")[:n] - truth["leg_velocity"])[inside])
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
    assert not events(run, "fk_failure") and run.log.status == "completed"


def test_observer_runs_are_deterministic(tmp_path):
    """Two lockstep runs with the observer log identical /sensors, /command (estimates
    included), /truth and /events."""
    logs = [hil_run(CONFIG, tmp_path / str(i), duration=0.5)[2] for i in range(2)]
    a, b = data_messages(logs[0]), data_messages(logs[1])
    assert len(a["/command"]) == 500 and a == b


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
    assert "controller.parameters.observer_pressure_noise must be > 0" in done.stderr + done.stdout
    assert not list(tmp_path.glob("*.mcap"))

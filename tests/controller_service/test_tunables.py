"""Parameters that change while the loop runs (``hil tune``): a controller tuned mid-run
steps as one built with the new value and the same state; the I/O chain's retuned filter
follows the first-order Butterworth of the new cutoff from the state the old one left."""

from __future__ import annotations

import numpy as np
import pytest
from chains import L_MAX, L_MIN, stewart_chain, stewart_reset, stewart_sense

from controller_service.controllers.arm_pd import ArmPD
from controller_service.controllers.base import ArmMeasurement, Binding, ChannelMeasurement, Rig
from controller_service.controllers.pid import PID
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.controllers.stewart_pi import StewartPI
from controller_service.microlabbox.signals import butter1
from controller_service.trajectories import TRAJECTORY_1
from plant_fmu.params import StewartParams

P = StewartParams.defaults()


def stewart_measurements(n: int, seed: int = 3):
    """n ticks near Trajectory 1 (legs 1 mm off the reference, pressures near the static ones)."""
    from controller_service.controllers.base import StewartMeasurement

    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 1.0 + k * 1e-3
        X, X_dot, X_dd = TRAJECTORY_1.pose(t)
        q, q_dot, q_dd = TRAJECTORY_1.legs(t, P)
        out.append(StewartMeasurement(k, t, q + rng.normal(0, 1e-3, 6), q_dot, np.full(6, 1.3e6), np.full(6, 2.0e6),
                                      X, X_dot, X_dd, q, q_dot, q_dd))
    return out


def steps(controller, measurements, tune_at=None, tune=()) -> np.ndarray:
    out = []
    for k, m in enumerate(measurements):
        if k == tune_at:
            for name, value in tune:
                controller.tune(name, value)
        out.append(controller.step(m).volts)
    return np.asarray(out)


def test_a_pi_tuned_mid_run_steps_as_one_with_the_new_gains_and_the_same_integral():
    ms = stewart_measurements(40)
    tuned = StewartPI({"kp": 500.0, "ki": 5.0}, Rig())
    before = steps(tuned, ms[:20])
    after = steps(tuned, ms[20:], 0, [("kp", 650.0), ("ki", 9.0)])
    fresh = StewartPI({"kp": 650.0, "ki": 9.0}, Rig())
    fresh.integral[:] = sum(m.ref_leg - m.leg_length for m in ms[:20]) * 1e-3  # the integral the first 20 ticks left
    np.testing.assert_allclose(after, steps(fresh, ms[20:]), rtol=1e-12)
    assert not np.allclose(after[0], steps(StewartPI({"kp": 500.0, "ki": 5.0}, Rig()), ms)[20])
    assert tuned.tunables() == {"kp": 650.0, "ki": 9.0, "l_c": 0.05} and before.shape == (20, 6)


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_computed_torque_tuned_steps_as_one_built_with_the_new_gains(backend):
    """Its gains are stateless: tuned after a reset it gives what a controller built with them gives."""
    ms = stewart_measurements(30)
    tuned = StewartCT({"backend": backend}, Rig())
    tuned.tune("k_d", 400.0)
    tuned.tune("lam", [250.0, 260.0, 270.0, 280.0, 290.0, 300.0])
    fresh = StewartCT({"backend": backend, "k_d": 400.0, "lam": [250.0, 260.0, 270.0, 280.0, 290.0, 300.0]}, Rig())
    np.testing.assert_array_equal(steps(tuned, ms), steps(fresh, ms))
    assert tuned.tunables()["k_d"] == [400.0] * 6 and tuned.tunables()["lam"][5] == 300.0
    with pytest.raises(ValueError, match=r"^controller\.parameters\.k_t must be finite and >= 0"):
        tuned.tune("k_t", -1.0)
    with pytest.raises(ValueError, match=r"^controller\.parameters\.b_friction: not a tunable parameter of "
                                         r"stewart-ct; tunable: k_d, k_t, k_a, lam$"):
        tuned.tune("b_friction", 10.0)
    assert tuned.tunables()["k_t"] == [200.0] * 6  # a refused value changes nothing


def test_arm_pd_tuned_steps_as_one_built_with_the_new_gains():
    rig = Rig(io={"amplifier_gain": 2.0})
    m = ArmMeasurement(0, 0.0, np.array([0.1, -0.2]), np.array([0.3, 0.1]), np.array([0.2, 0.1]),
                       np.array([0.0, 0.0]), np.zeros(2))
    tuned = ArmPD({}, rig)
    tuned.tune("kd", 6.0)
    np.testing.assert_array_equal(tuned.step(m).volts, ArmPD({"kd": 6.0}, rig).step(m).volts)


def test_a_pid_loop_tuned_by_its_actuators_name_and_given_a_setpoint():
    rig = Rig(channels=Binding(("speed", "angle"), ("voltage", "brake"), ("speed",)))
    loops = [{"sensor": "speed", "actuator": "voltage", "kp": 1.0, "ki": 2.0},
             {"sensor": "angle", "actuator": "brake", "kp": 0.5, "setpoint": 0.2}]
    tuned = PID({"loop": loops}, rig)
    assert tuned.tunables()["loop.voltage.setpoint"] is None and tuned.tunables()["loop.brake.setpoint"] == 0.2
    ms = [ChannelMeasurement(k, k * 1e-3, np.array([0.1 * k, 0.05]), np.array([1.0]), np.zeros(0)) for k in range(10)]
    first = steps(tuned, ms[:5])
    tuned.tune("loop.voltage.kp", 3.0)
    tuned.tune("loop.voltage.setpoint", 0.7)  # from now on in place of the speed's signal
    fresh = PID({"loop": [{**loops[0], "kp": 3.0, "setpoint": 0.7}, loops[1]]}, rig)
    steps(fresh, ms[:5])  # the same integral and rate state: the integral does not depend on kp
    fresh.loops[0].integral = tuned.loops[0].integral
    np.testing.assert_allclose(steps(tuned, ms[5:]), steps(fresh, ms[5:]), rtol=1e-12)
    assert first.shape == (5, 2)
    with pytest.raises(ValueError, match=r"^controller\.parameters\.loop\.voltage\.tf: not a tunable parameter"):
        tuned.tune("loop.voltage.tf", 0.1)


def test_a_retuned_filter_follows_the_new_cutoff_from_the_state_the_old_one_left():
    """The position filter at 100 rad/s for 50 ticks, retuned to 40 rad/s: from then on
    y_k = b0 x_k + z_k, z_{k+1} = b1 x_k - a1 y_k with the new coefficients (transposed direct
    form II), z the state the old filter left, read off the outputs it gave."""
    io = stewart_chain({"preset": "ideal", "filter_position": True, "position_cutoff": 100.0})
    rng = np.random.default_rng(5)
    wave = 0.05 * np.sin(np.arange(120)[:, None] * 0.03 + np.arange(6))
    x = (L_MIN + L_MAX) / 2 + wave + rng.normal(0, 1e-3, (120, 6))
    stewart_reset(io, x[0])
    y = []
    for k in range(120):
        if k == 50:
            for leg in range(6):
                io.tune_sensor(leg, "cutoff", 40.0)
        y.append(stewart_sense(io, x[k], np.zeros(6), np.full(6, 1e6), np.full(6, 1e6))[0]["leg_length"].copy())
    y = np.asarray(y)
    (b0_old, b1_old), (_, a1_old) = butter1(100.0, 1e-3)
    (b0, b1), (_, a1) = butter1(40.0, 1e-3)
    z = b1_old * x[49] - a1_old * y[49]
    for k in range(50, 120):
        expected = b0 * x[k] + z
        np.testing.assert_allclose(y[k], expected, rtol=0, atol=1e-12)
        z = b1 * x[k] - a1 * expected

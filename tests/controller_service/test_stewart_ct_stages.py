"""stewart-ct's tick stage by stage: each stage of the numpy reference (stewart_ct.py) against
the compiled stage of the same name (native/ct.c), both fed the reference's inputs for that
stage, so that a divergence names its stage.  At random physical states (poses in the
workspace, leg rates, pressures within [P_r, P_s], the last tick's state) and at every state of
a recorded run, for each option that changes a stage."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from testkit import hil_run

from controller_service.controllers import stewart_ct as ct
from controller_service.controllers.base import Rig
from controller_service.controllers.native import ctwork
from controller_service.controllers.payload_adaptation import payload_regressor
from controller_service.protocol.measurement import from_sensors
from controller_service.protocol.messages import StewartSensors
from hil_configs import bundled
from io_bridge.config.load import load_config
from io_bridge.log.rundata import sensors_as_sent
from plant_fmu.stewart.kinematics import inverse_kinematics, jacobian

RTOL = 1e-12  # of each output's largest entry, as the whole-tick comparison

STAGES = ("readings_valid", "pose_estimate", "mass_coriolis", "unloaded_dynamics", "sliding_variable", "task_motion",
          "joint_dynamics", "payload_regressor", "friction_compensation", "mechanical_law", "tau_d_rate",
          "hydraulic_law", "inverse_valve_model", "valve_command", "dead_zone_compensation", "saturation")

OPTIONS = {"plain": {}, "stribeck": {"friction_compensation": "stribeck", "lam": [300, 280, 260, 300, 320, 300]},
           "adaptive": {"friction_compensation": "adaptive", "payload": "adaptive"},
           "reference velocity, unfiltered": {"actuator_velocity": "reference", "tau_d_dot_cutoff": 0.0},
           "constant flow": {"model": {"flow_model": 2}, "l_c": 0.2, "u_limit": 3.0}}


def struct(ctype, values) -> ctwork.Structure:
    """The ctypes struct ``ctype`` holding a dataclass's or NamedTuple's fields."""
    fields = values._asdict() if hasattr(values, "_asdict") else dataclasses.asdict(values)
    out = ctype()
    for name, value in fields.items():
        if isinstance(getattr(out, name), (int, float)):
            setattr(out, name, value)
        else:
            np.ctypeslib.as_array(getattr(out, name))[...] = value
    return out


class StageCheck:
    """One controller's stages, reference and compiled, tick after tick; the worst error of each."""

    def __init__(self, options: dict, rig: Rig | None = None):
        self.ct = ct.StewartCT(options, rig or Rig())
        self.native = self.ct._native
        self.worst = dict.fromkeys(STAGES, 0.0)
        self.ticks = 0  # with a pose, so through every stage

    def same(self, stage: str, compiled, reference) -> None:
        """``compiled`` (an array, a number, or a ctypes struct) against ``reference`` (the same,
        or a NamedTuple of the struct's fields)."""
        if hasattr(reference, "_fields"):
            fields = ctwork.arrays(compiled)
            for name in reference._fields:
                self.same(f"{stage}: {name}", fields[name], getattr(reference, name))
            return
        compiled, reference = np.asarray(compiled, float), np.asarray(reference, float)
        scale = np.abs(reference).max()
        err = np.abs(compiled - reference).max()
        assert err <= RTOL * scale, f"stage {stage}: max |C - numpy| = {err:.3g}, above {RTOL:g} of {scale:.3g}"
        name = stage.split(":")[0]
        self.worst[name] = max(self.worst[name], err / max(scale, 1e-300))

    def tick(self, q, q_dot, P1, P2, ref_leg, ref_rate, ref_accel, ref_pose, last: ct.LastPose,
             memory: ct.TauDotMemory, levels, m_hat: float):
        """Every stage on these inputs and state (as StewartCT._control); the valve command, or
        None where the tick stops (bad readings, no pose)."""
        c, n, p = self.ct, self.native, self.ct.model
        valid = ct.readings_valid(c.legs, q, q_dot, P1, P2)
        assert n.readings_valid(q, q_dot, P1, P2) == valid, "stage readings_valid"
        if not valid:
            return None
        pose = ct.pose_estimate(p, c.fk, last, q, q_dot, ref_pose)
        compiled = n.pose_estimate(struct(ctwork.LastPose, last), q, q_dot, ref_pose)
        assert (compiled is None) == (pose is None), "stage pose_estimate: only one found a pose"
        if pose is None:
            return None
        self.same("pose_estimate", compiled, pose)
        c_pose = struct(ctwork.PoseEstimate, pose)
        body = ct.mass_coriolis(p, pose.X, pose.X_dot)
        self.same("mass_coriolis", n.mass_coriolis(pose.X, pose.X_dot), body)
        c_body = struct(ctwork.MassCoriolis, body)
        self.same("unloaded_dynamics", n.unloaded_dynamics(c_body, c_pose, q_dot),
                  ct.unloaded_dynamics(p, body, pose, q_dot))
        sliding = ct.sliding_variable(c.gains, q, q_dot, ref_leg, ref_rate, ref_accel)
        self.same("sliding_variable", n.sliding_variable(q, q_dot, ref_leg, ref_rate, ref_accel), sliding)
        motion = ct.task_motion(pose.Ji, pose.J_dot, sliding.nu_dot, sliding.nu)
        self.same("task_motion", n.task_motion(pose.Ji, pose.J_dot, sliding.nu_dot, sliding.nu), motion)
        dynamics = ct.joint_dynamics(p, body, pose.J, pose.Ji, motion, sliding.nu_dot)
        self.same("joint_dynamics", n.joint_dynamics(c_body, pose.J, pose.Ji, struct(ctwork.TaskMotion, motion),
                                                     sliding.nu_dot), dynamics)
        Y = payload_regressor(pose.Ji, motion.a, p.g)
        self.same("payload_regressor", n.payload_regressor(pose.Ji, motion.a, p.g), Y)
        Y = Y if c._payload_adaptive else None
        F_a = ct.friction_compensation(c.friction, levels, q_dot)
        self.same("friction_compensation", n.friction_compensation(levels, q_dot), F_a)
        tau_d = ct.mechanical_law(c.gains, dynamics, F_a, sliding.s, Y, m_hat)
        self.same("mechanical_law", n.mechanical_law(dynamics, F_a, sliding.s, Y, m_hat), tau_d)
        tau_l, s_l, P1_l, P2_l = tau_d.tolist(), sliding.s.tolist(), P1.tolist(), P2.tolist()
        rate = ct.tau_d_rate(c.tau_filter, memory, tau_l)
        self.same("tau_d_rate", n.tau_d_rate(struct(ctwork.TauDotMemory, memory), tau_d), rate)
        hydraulic = ct.hydraulic_law(c.gains, c.actuator, P1_l, P2_l, s_l, tau_l, rate.tau_d_dot)
        self.same("hydraulic_law", n.hydraulic_law(P1, P2, sliding.s, tau_d, rate.tau_d_dot), hydraulic)
        x_d = ref_rate if c._reference_velocity else q_dot
        valve = ct.inverse_valve_model(c.actuator, q.tolist(), x_d.tolist(), P1_l, P2_l)
        self.same("inverse_valve_model", n.inverse_valve_model(q, x_d, P1, P2), valve)
        u_d = ct.valve_command(c.u_hat_min, hydraulic.F_h_dot_des, valve.u_hat, valve.h_hat)
        self.same("valve_command", n.valve_command(hydraulic.F_h_dot_des, valve.u_hat, valve.h_hat), u_d)
        u = ct.dead_zone_compensation(c.dead_zone, u_d)
        self.same("dead_zone_compensation", n.dead_zone_compensation(u_d), u)
        volts = ct.saturation(c.u_limit, u)
        self.same("saturation", n.saturation(u), volts)
        self.ticks += 1
        return np.array(volts)


def random_state(rng, check: StageCheck):
    """A physical tick's inputs and state: a pose in the workspace moving at a random rate, its
    legs and leg rates, pressures within [P_r, P_s], a reference near the legs, the last tick's
    pose 1 ms back (tracking, or not locked) and tau_d memory, levels and m_hat."""
    p = check.ct.model
    home = np.array(p.pose_start)
    X = home + rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.06, 0.15, 0.15, 0.2]
    X_dot = rng.uniform(-1, 1, 6) * [0.3, 0.3, 0.3, 1.0, 1.0, 1.0]
    q, J = inverse_kinematics(X, p), jacobian(X, p)
    q_dot = J @ X_dot
    P1, P2 = rng.uniform(p.P_r, p.P_s, (2, 6))
    ref_leg, ref_rate, ref_accel = q + rng.normal(0, 2e-3, 6), q_dot + rng.normal(0, 0.01, 6), rng.normal(0, 0.5, 6)
    ref_pose = X + rng.normal(0, 1e-3, 6)
    X_last = X - 1e-3 * X_dot
    last = ct.LastPose(X_last, np.linalg.inv(jacobian(X_last, p)), inverse_kinematics(X_last, p), rng.random() < 0.7)
    memory = ct.TauDotMemory(rng.normal(0, 500, 6).tolist(), rng.normal(0, 1e4, 6).tolist(),
                             rng.normal(0, 1e4, 6).tolist(), rng.random() < 0.8)
    levels = rng.uniform(10.0, 500.0, 4).tolist()
    if rng.random() < 0.05:  # bad readings: a leg beyond its range, or a NaN pressure
        if rng.random() < 0.5:
            q = q.copy()
            q[rng.integers(6)] = p.l_max + 0.05
        else:
            P1 = P1.copy()
            P1[rng.integers(6)] = np.nan
    return (q, q_dot, P1, P2, ref_leg, ref_rate, ref_accel, ref_pose), last, memory, levels, rng.uniform(0, 500)


@pytest.mark.parametrize("name", OPTIONS)
def test_each_stage_matches_at_random_states(name):
    """2000 random physical states per option: each compiled stage gives the reference's outputs
    to 1e-12 of their largest entry, on the same inputs."""
    check = StageCheck(OPTIONS[name])
    rng = np.random.default_rng(sum(map(ord, name)))
    for _ in range(2000):
        inputs, last, memory, levels, m_hat = random_state(rng, check)
        check.tick(*inputs, last, memory, levels, m_hat)
    assert check.ticks >= 1800  # nearly every state goes through every stage
    print(name, check.ticks, {k: f"{v:.1e}" for k, v in check.worst.items()})


@pytest.fixture(scope="module")
def recorded_sensors(tmp_path_factory):
    """The /sensors of a real 2 s lockstep CT run, MicroLabBox I/O (noise, quantisation, the
    velocity filter), numpy backend: what the controller saw, tick by tick."""
    _, _, path = hil_run("stewart_ct_traj1_microlabbox", tmp_path_factory.mktemp("ct_stages"), duration=2.0,
                         *['controller.parameters.backend="numpy"'])
    return [from_sensors(StewartSensors.FromString(m.SerializeToString())) for m in sensors_as_sent(path)]


@pytest.mark.parametrize("name", ["plain", "stribeck", "adaptive", "reference velocity, unfiltered"])
def test_each_stage_matches_over_a_recorded_run(recorded_sensors, name):
    """Every tick of the recorded run: a numpy controller steps along the sensors; on its state
    before each tick (last pose, tau_d memory, friction levels, m_hat), each compiled stage gives
    the reference's outputs to 1e-12; and the stages in turn give the controller's command."""
    base = load_config(bundled("stewart_ct_traj1_microlabbox"))
    rig = Rig(base.run.period, base.io_settings())
    parameters = {**dict(base.controller.parameters), **OPTIONS[name]}
    check = StageCheck(parameters, rig)
    reference = ct.StewartCT({**parameters, "backend": "numpy"}, rig)
    for m in recorded_sensors:
        state = (reference._last_pose, reference._tau_memory, reference._stribeck_levels(),
                 reference._payload_estimate() if reference._payload_adaptive else 0.0)
        volts = check.tick(m.leg_length, m.leg_velocity, m.p1, m.p2, m.ref_leg, m.ref_leg_rate, m.ref_leg_accel,
                           m.ref_pose, *state)
        command = reference.step(m)
        if volts is None:
            assert command.flags
        else:
            np.testing.assert_array_equal(command.volts, volts)
    assert check.ticks == len(recorded_sensors)
    print(name, check.ticks, {k: f"{v:.1e}" for k, v in check.worst.items()})

"""The computed-torque controller (stewart-ct, docs/models/stewart-control.md#computed-torque):
real runs (bridge, controller in its own process over zenoh on loopback, MCAP logs read back)
against Vargas (2021), Table 7.6, the MicroLabBox I/O, a payload the controller does not know,
its inverse dynamics on a logged PI run, and forward-kinematics failures.  Each run is made
once and shared (the bundled configs' runs once per session: conftest.bundled_run)."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import TESTS, events, hil, hil_run, joint_rmse

from controller_service.controllers.base import FLAG_FK_FAILED, Rig, StewartMeasurement
from controller_service.controllers.stewart_ct import StewartCT
from plant_fmu.params import StewartParams
from plant_fmu.stewart.actuator import dead_zone_compensation, h_hat, piston_position, u_hat
from plant_fmu.stewart.dynamics import joint_space_dynamics
from plant_fmu.stewart.kinematics import jacobian, jacobian_dot
from controller_service.trajectories import TRAJECTORY_1
from io_bridge.analysis.compare import compare
from io_bridge.analysis.metrics import SEED_TABLE_7_6, metrics_of
from io_bridge.log.reader import read_run_log

#: the plain implementation of docs/results/stewart.md#plain-implementation, CT Trajectory 1: mm, deg, mm
PLAIN_CT = ((0.59, 1.63), (0.074, 0.200), (0.68, 2.24))


def table_rows(m: dict) -> tuple:
    """((transl. RMSE, EMA) mm, (rot. RMSE, EMA) deg, (joints RMSE, EMA) mm), as Table 7.6."""
    return ((m["translation_rmse_m"] * 1e3, m["translation_max_m"] * 1e3), (m["rotation_rmse_deg"], m["rotation_max_deg"]),
            (m["joint_rmse_m"] * 1e3, m["joint_max_m"] * 1e3))


# ---------------------------------------------------------------- the runs, once per module


@pytest.fixture(scope="module")
def ct_ideal(bundled_run):
    """CT, Trajectory 1, ideal I/O, the full 20 s (the seed's CT simulation column)."""
    return bundled_run("stewart_ct_traj1_ideal")


@pytest.fixture(scope="module")
def ct_microlabbox(bundled_run):
    """CT, Trajectory 1, MicroLabBox I/O, 20 s (the seed's CT experiment column)."""
    return bundled_run("stewart_ct_traj1_microlabbox")


# ---------------------------------------------------------------- against the seed and PI


def test_ct_trajectory1_ideal_stands_beside_the_seed(ct_ideal):
    """Tolerances.  The seed's CT simulation (Table 7.6) is the target, but no plant with
    stiction gets there: the plain implementation (PLAIN_CT: regularised Stribeck, no true
    stiction) got about 3x the seed's errors (joints 0.68 mm vs 0.23 mm), and making its
    plant's friction viscous, like the controller's model, brought the joint error to 0.009
    mm.  So CT accuracy is set by the friction the controller does not model, and how the
    plant treats stiction moves the numbers (ours: regularised Stribeck with frictional
    memory, plant_fmu/README.md).  We assert (1) every RMSE and EMA within 3.5x the seed's
    (the CT law works, and the gap is no larger than the plain implementation's), and (2)
    within 20 % of the plain implementation, whose set-up (ideal I/O, same gains, same
    controller model) is the closest to ours, and with the valve range of its CT run."""
    stdout, run, _ = ct_ideal
    print(stdout)
    m = metrics_of(run)
    ours = table_rows(m)
    seed = SEED_TABLE_7_6["CT, Trajectory 1, simulation"]
    for name, (rmse, ema), (seed_rmse, seed_ema), (plain_rmse, plain_ema) in zip(
            ("translation", "rotation", "joints"), ours, seed, PLAIN_CT):
        print(f"{name}: ours {rmse:.3f} / {ema:.3f}, seed {seed_rmse} / {seed_ema} ({rmse / seed_rmse:.1f}x / "
              f"{ema / seed_ema:.1f}x), plain {plain_rmse} / {plain_ema}")
        assert rmse <= 3.5 * seed_rmse and ema <= 3.5 * seed_ema, name
        assert rmse == pytest.approx(plain_rmse, rel=0.20), name
        assert ema == pytest.approx(plain_ema, rel=0.20), name
    # the plain implementation's CT valve voltages: -4.92 .. 2.69 V
    assert m["valve_min_v"] == pytest.approx(-4.92, abs=0.3) and m["valve_max_v"] == pytest.approx(2.69, abs=0.3)
    assert not events(run, "fk_failure")
    assert run.info.status == "completed"


def test_ct_beats_pi_by_a_wide_margin_in_every_row(ct_ideal, pi_traj1_ideal):
    """The seed: about 15x in joint RMSE.  Ours is smaller (our CT is about 3x the seed's,
    our PI matches the seed's), but CT must win by at least 2.5x in each of the six numbers."""
    ct, pi = table_rows(metrics_of(ct_ideal[1])), table_rows(metrics_of(pi_traj1_ideal[1]))
    for name, c, p in zip(("translation", "rotation", "joints"), ct, pi):
        print(f"{name}: PI {p[0]:.3f} / {p[1]:.3f}, CT {c[0]:.3f} / {c[1]:.3f}: {p[0] / c[0]:.1f}x / {p[1] / c[1]:.1f}x")
        assert p[0] >= 2.5 * c[0] and p[1] >= 2.5 * c[1], name
    assert ct[2][0] * 4 <= pi[2][0]  # joints RMSE: at least 4x


def test_hil_compare_puts_the_seed_rows_beside_ours(ct_ideal, pi_traj1_ideal, ct_microlabbox):
    logs = [str(r[2]) for r in (pi_traj1_ideal, ct_ideal, ct_microlabbox)]
    done = hil("compare", *logs)
    assert done.returncode == 0, done.stderr
    print(done.stdout)
    assert done.stdout == compare(logs) + "\n"
    lines = done.stdout.splitlines()
    order = [i for i, line in enumerate(lines) if line.startswith("| seed: ") or line.startswith("| stewart_")]
    labels = [lines[i].split("|")[1].strip() for i in order]
    assert labels[0] == "seed: PI, Trajectory 1, simulation"
    assert labels[1] == "stewart_pi_traj1_ideal (stewart-pi, trajectory1, ideal)"
    assert labels[2] == "seed: CT, Trajectory 1, simulation"
    assert labels[3] == "stewart_ct_traj1_ideal (stewart-ct, trajectory1, ideal)"
    assert labels[4] == "seed: CT, Trajectory 1, experiment"
    assert labels[5] == "stewart_ct_traj1_microlabbox (stewart-ct, trajectory1, microlabbox)"
    assert "| 0.34 / 1.23 | 0.04 / 0.14 | 0.23 / 1.10 |" in lines[order[2]]
    bad = hil("compare", str(TESTS / "no_such.mcap"))
    assert bad.returncode == 2 and "no such file" in bad.stderr.lower()


# ---------------------------------------------------------------- MicroLabBox I/O


def test_microlabbox_degrades_ct_gracefully(ct_microlabbox, ct_ideal):
    stdout, run, _ = ct_microlabbox
    print(stdout)
    mlb, ideal = metrics_of(run), metrics_of(ct_ideal[1])
    for key in ("translation_rmse_m", "rotation_rmse_deg", "joint_rmse_m", "joint_max_m"):
        assert mlb[key] > ideal[key], key  # the errors grow ...
    assert mlb["joint_rmse_m"] < 4e-3 and mlb["joint_max_m"] < 15e-3  # ... but stay bounded
    # stable: no growth over the run (last 6 s against 2..8 s), no end stop, no FK failure
    early, late = joint_rmse(run, 2.0, 8.0), joint_rmse(run, 14.0, 20.0)
    print(f"joint RMSE 2..8 s {early * 1e3:.2f} mm, 14..20 s {late * 1e3:.2f} mm")
    assert late < 2.0 * early
    assert not run.truth["end_stop"][run.time >= 2.0].any()
    assert not events(run, "fk_failure")
    # valve volts: the controller's commands inside +-10 V, finite, and no sustained saturation
    command = read_run_log(run.path, topics=["/command"]).arrays("/command", "valve_voltage")[: len(run.time)]
    assert np.all(np.isfinite(command)) and np.abs(command).max() <= 10.0
    after = command[run.time >= 2.0]
    saturated = (np.abs(after) >= 9.99).any(axis=1).mean()
    print(f"command range {after.min():.2f} .. {after.max():.2f} V, ticks at the limit after 2 s: {saturated:.3%}")
    assert saturated < 0.01
    applied = run.truth["valve_voltage"]
    assert np.abs(applied).max() <= 10.0
    assert int(run.info.metadata["run_status"]["clamped_commands"]) == 0


# ---------------------------------------------------------------- inverse dynamics (seed 7.3.4)


def test_inverse_dynamics_reconstructs_the_hydraulic_forces_of_a_pi_run(pi_traj1_ideal):
    """The seed's check 7.3.4: the forces a logged run needed, rebuilt by the controller's
    inverse dynamics from the run's ground-truth motion: F_h = Mbar q_dd + Cbar q_dot + Gbar +
    F_a, q_dd by central differences of the logged leg velocities (1 ms), F_a the logged
    friction.  Ticks in end-stop contact are left out (the stop force is not in the model)."""
    run = pi_traj1_ideal[1]
    ct = StewartCT({}, Rig())
    tr, h = run.truth, run.config["run"]["period"]
    X, X_dot, v, F_a, F_h = (tr[k] for k in ("pose", "pose_rate", "leg_velocity", "friction_force", "hydraulic_force"))
    ks = np.arange(1, len(run.time) - 1, 2)
    ks = ks[~tr["end_stop"][ks].any(axis=1)]
    assert len(ks) > 9000
    rebuilt = np.empty((len(ks), 6))
    for j, k in enumerate(ks):
        q_dd = (v[k + 1] - v[k - 1]) / (2 * h)
        J, J_dot = jacobian(X[k], ct.model), jacobian_dot(X[k], X_dot[k], ct.model)
        rebuilt[j] = ct.inverse_dynamics(X[k], X_dot[k], J, np.linalg.inv(J), J_dot, q_dd, v[k]) + F_a[k]
        if j % 500 == 0:  # and it is the model's joint-space dynamics (Vargas (2021), eq. (5.14))
            Mbar, Cbar, Gbar = joint_space_dynamics(X[k], X_dot[k], ct.model, J=J, J_dot=J_dot)
            np.testing.assert_allclose(rebuilt[j], Mbar @ q_dd + Cbar @ v[k] + Gbar + F_a[k], rtol=1e-9, atol=1e-6)
    error = rebuilt - F_h[ks]
    span = F_h[ks].max() - F_h[ks].min()
    rms, p99, worst = np.sqrt(np.mean(error**2)), np.percentile(np.abs(error), 99), np.abs(error).max()
    print(f"F_h span {span:.0f} N; reconstruction error rms {rms:.2f} N ({rms / span:.3%}), p99 {p99:.2f} N, "
          f"max {worst:.1f} N ({worst / span:.2%}, at a stick-slip transition)")
    assert span > 1000.0
    assert rms < 0.005 * span and p99 < 0.01 * span and worst < 0.05 * span


# ---------------------------------------------------------------- robustness


def test_unknown_100_kg_payload_stays_stable(tmp_path):
    """The same controller, unchanged (its model has no payload), with 100 kg on the plant."""
    stdout, run, _ = hil_run("stewart_ct_traj1_ideal", tmp_path, "plant.parameters.payload_mass=100", duration=10.0)
    m = metrics_of(run)
    print(stdout)
    (t_rmse, t_ema), (r_rmse, r_ema), (j_rmse, j_ema) = table_rows(m)
    print(f"payload 100 kg, Trajectory 1, 1..10 s: transl. {t_rmse:.2f} / {t_ema:.2f} mm, rot. {r_rmse:.3f} / "
          f"{r_ema:.3f} deg, joints {j_rmse:.2f} / {j_ema:.2f} mm, valve {m['valve_min_v']:.2f} .. {m['valve_max_v']:.2f} V")
    assert run.info.status == "completed" and not events(run, "fk_failure")
    assert np.all(np.isfinite(run.truth["leg_length"]))
    assert not run.truth["end_stop"][run.time >= 1.0].any()
    assert j_rmse < 3.0 and j_ema < 10.0  # bounded, within a few times the nominal
    assert joint_rmse(run, 6.0, 10.0) < 2.0 * joint_rmse(run, 1.0, 5.0)  # not growing
    assert np.abs(run.truth["valve_voltage"]).max() <= 10.0


# ---------------------------------------------------------------- forward-kinematics failure


def measurement_at(t: float, p: StewartParams, seq: int = 0, **changes) -> StewartMeasurement:
    """The platform exactly on the reference at t, chamber pressures near the static ones."""
    X, X_dot, X_dd = TRAJECTORY_1.pose(t)
    q, q_dot, q_dd = TRAJECTORY_1.legs(t, p)
    fields = dict(seq=seq, time=t, leg_length=q, leg_velocity=q_dot, p1=np.full(6, 1.3e6), p2=np.full(6, 2.0e6),
                  ref_pose=X, ref_pose_rate=X_dot, ref_pose_accel=X_dd, ref_leg=q, ref_leg_rate=q_dot,
                  ref_leg_accel=q_dd)
    fields.update(changes)
    return StewartMeasurement(**fields)


def test_fk_failure_gives_the_flagged_safe_command_and_the_pose_is_reacquired():
    p = StewartParams.defaults()
    ct = StewartCT({"leg_margin": 10.0}, Rig())  # a wide margin: 5 m legs reach the Newton iteration
    good = ct.step(measurement_at(1.0, p, 1000))
    assert good.flags == 0 and np.all(np.isfinite(good.volts)) and np.abs(good.volts).max() <= 10.0
    legs = TRAJECTORY_1.legs(1.001, p)[0].copy()
    legs[2] = 5.0  # no pose has it: the top joints are within 0.8 m of each other, the base ones 1 m
    bad = ct.step(measurement_at(1.001, p, 1001, leg_length=legs))
    assert bad.flags & FLAG_FK_FAILED
    assert bad.volts.tolist() == [0.0] * 6  # closed centre: the platform holds
    still = ct.step(measurement_at(1.002, p, 1002, leg_length=legs))  # keeps trying, still flagged
    assert still.flags & FLAG_FK_FAILED and still.volts.tolist() == [0.0] * 6
    back = ct.step(measurement_at(1.003, p, 1003))  # the reading recovers: pose re-acquired
    assert back.flags == 0 and np.all(np.isfinite(back.volts))
    assert ct.last["tau_d_dot"] == [0.0] * 6  # no derivative across the gap
    np.testing.assert_allclose(ct.last["pose"], TRAJECTORY_1.pose(1.003)[0], atol=1e-6)


@pytest.mark.parametrize("field,index,value", [
    ("leg_length", 3, np.nan), ("leg_length", 0, 0.2), ("leg_length", 5, 1.5), ("leg_velocity", 1, np.nan),
    ("leg_velocity", 2, np.inf), ("p1", 4, np.nan), ("p2", 0, -np.inf), ("ref_leg", 1, np.nan),
    ("ref_leg_accel", 5, np.nan), ("ref_pose", 0, np.nan)])
def test_bad_input_never_gives_nan(field, index, value):
    """Non-finite or impossible readings: the flagged safe command, never NaN; a NaN in the
    reference pose (only a fallback start of FK) changes nothing."""
    p = StewartParams.defaults()
    ct = StewartCT({}, Rig())
    ct.step(measurement_at(2.0, p, 2000))
    m = measurement_at(2.001, p, 2001)
    arr = np.array(getattr(m, field), dtype=float)
    arr[index] = value
    setattr(m, field, arr)
    cmd = ct.step(m)
    assert np.all(np.isfinite(cmd.volts))
    if field == "ref_pose":
        assert cmd.flags == 0
    else:
        assert cmd.flags & FLAG_FK_FAILED and cmd.volts.tolist() == [0.0] * 6
    again = ct.step(measurement_at(2.002, p, 2002))
    assert again.flags == 0 and np.all(np.isfinite(again.volts))


def test_fk_failure_in_a_run_is_logged_and_the_run_goes_on(tmp_path):
    """A corrupted leg 3 (5 m at ticks 1000..1019, NaN at 1500..1504, tests/ct_faults.py)
    in a real run: each such tick is flagged, logged as "fk_failure" and answered with 0 V;
    the controller re-acquires the pose and tracks again."""
    from ct_faults import NAN_TICKS, UNREACHABLE_TICKS

    stdout, run, _ = hil_run("stewart_ct_traj1_ideal", tmp_path, 'controller.name="ct_faults:CorruptsOneLeg"',
                          "controller.parameters.leg_margin=10.0", duration=2.5)
    print(stdout)
    assert run.info.status == "completed"
    bad = sorted(set(UNREACHABLE_TICKS) | set(NAN_TICKS))
    assert [e.seq for e in events(run, "fk_failure")] == bad
    commands = read_run_log(run.path, topics=["/command"]).topics["/command"]
    flagged = [c.seq for c in commands if c.flags & FLAG_FK_FAILED]
    assert flagged == bad
    volts = np.array([c.valve_voltage for c in commands])
    assert np.all(np.isfinite(volts))
    assert np.all(volts[bad] == 0.0)
    assert np.all(run.truth["valve_voltage"][bad] == 0.0)
    # it tracks again: the joint error after the faults is as small as before them
    assert joint_rmse(run, 1.6, 2.5) < 1.5e-3
    assert joint_rmse(run, 1.6, 2.5) < 2.0 * joint_rmse(run, 0.5, 1.0)


# ---------------------------------------------------------------- the controller's pieces


def test_fast_paths_equal_the_model_functions():
    """The controller's inline inverse actuator model, dead-zone compensation and inverse
    dynamics give the numbers of plant_fmu.stewart."""
    p = StewartParams.defaults()
    rng = np.random.default_rng(4)
    ct = StewartCT({}, Rig())
    for k in range(40):
        t = 0.5 * k
        m = measurement_at(t, p, k, leg_length=TRAJECTORY_1.legs(t, p)[0] + rng.normal(0, 2e-3, 6),
                           leg_velocity=rng.normal(0, 0.05, 6), p1=rng.uniform(0.2e6, 4.8e6, 6),
                           p2=rng.uniform(0.2e6, 4.8e6, 6))
        cmd = ct.step(m)
        assert cmd.flags == 0
        x = piston_position(m.leg_length, p)
        np.testing.assert_allclose(ct.last["u_hat"], u_hat(m.p1, m.p2, x, m.leg_velocity, p), rtol=1e-12)
        np.testing.assert_allclose(ct.last["h_hat"], h_hat(x, m.leg_velocity, p), rtol=1e-12)
        np.testing.assert_allclose(cmd.volts, np.clip(dead_zone_compensation(np.array(ct.last["u_d"]), p, 0.05), -10, 10),
                                   rtol=1e-12, atol=1e-12)
        X, X_dot = ct.last["pose"], ct.last["pose_rate"]
        J = jacobian(X, p)
        J_dot = jacobian_dot(X, X_dot, p)
        Mbar, Cbar, Gbar = joint_space_dynamics(X, X_dot, p, J=J, J_dot=J_dot)
        a, b = rng.normal(0, 1, 6), rng.normal(0, 0.1, 6)
        np.testing.assert_allclose(ct.inverse_dynamics(X, X_dot, J, np.linalg.inv(J), J_dot, a, b),
                                   Mbar @ a + Cbar @ b + Gbar, rtol=1e-10, atol=1e-8)


def test_tracking_pose_is_the_converged_newton_pose():
    """Tick by tick along Trajectory 1 (legs off the reference by a drifting offset) the
    controller's one-step pose is the pose forward_kinematics converges to, its J_dot the
    model's within the documented 1e-4, and it takes the one-step path nearly always."""
    from plant_fmu.stewart.kinematics import forward_kinematics

    p = StewartParams.defaults()
    ct = StewartCT({}, Rig())
    one_step = 0
    for k in range(1000, 1400):
        t = k * 1e-3
        q, q_dot, _ = TRAJECTORY_1.legs(t, p)
        offset = 1e-3 * np.sin(np.arange(6) + 3.0 * t)
        legs, rates = q + offset, q_dot + 3e-3 * np.cos(np.arange(6) + 3.0 * t)
        cmd = ct.step(measurement_at(t, p, k, leg_length=legs, leg_velocity=rates))
        assert cmd.flags == 0
        one_step += ct.last["fk_iterations"] == 1 and k > 1000
        X, X_dot = ct.last["pose"], ct.last["pose_rate"]
        exact = forward_kinematics(legs, X, p, tol=1e-13, max_iter=5)
        assert exact.converged
        np.testing.assert_allclose(X, exact.pose, atol=2e-6)  # fk_tol = 1e-6 m on the legs, |J^-1| < 1.4
        np.testing.assert_allclose(X_dot, np.linalg.solve(exact.jacobian, rates), rtol=1e-4, atol=1e-8)
        J_dot = jacobian_dot(exact.pose, X_dot, p)
        assert np.abs(ct.last["J_dot"] - J_dot).max() <= 1e-3 * np.abs(J_dot).max() + 1e-9
    assert one_step >= 395


def test_unknown_or_bad_parameters_are_refused():
    for bad in ({"kd": 500.0}, {"k_d": "x"}, {"lam": [1, 2]}, {"actuator_velocity": "true"}, {"friction_compensation": "lugre"}, {"u_hat_min": 0},
                {"model": {"no_such": 1}}):
        with pytest.raises(ValueError):
            StewartCT(bad, Rig())
    ct = StewartCT({"k_d": [500.0] * 6, "model": {"payload_mass": 50.0}}, Rig())
    assert ct.model.payload_mass == 50.0


def test_stribeck_compensation_is_the_models_friction_curve():
    """friction_compensation = "stribeck": tau_d carries F_a(q_dot) of the model's Stribeck law
    (Vargas (2021), eq. (6.3)) in place of B q_dot; the difference of the two controllers' tau_d
    is exactly that."""
    from plant_fmu.stewart.actuator import friction_force

    p = StewartParams.defaults()
    q_dot = np.array([0.02, -0.01, 0.004, -0.05, 0.0, 0.1])
    m = measurement_at(3.0, p, leg_velocity=q_dot)
    taus = []
    for compensation in ("viscous", "stribeck"):
        ct = StewartCT({"friction_compensation": compensation}, Rig())
        ct.step(m)
        taus.append(ct.last["tau_d"])
    expected = friction_force(q_dot, p.replace(friction_model=1)) - 1500.0 * q_dot
    np.testing.assert_allclose(taus[1] - taus[0], expected, rtol=1e-9, atol=1e-6)

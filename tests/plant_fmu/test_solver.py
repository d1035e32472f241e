"""The Stewart FMU's Co-Simulation solver (docs/models/fmus.md#solver): the linearly implicit
ROS34PW2 at the default parameters against a tight reference, the classical Runge-Kutta 4 of
the same FMU at 1e-5 s, over 20 s of an open-loop input, of the commands of a PI run replayed,
and of the PI and CT runs of Trajectory 1 in closed loop; its order; ``hil bench fmu``."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from testkit import hil

from controller_service.controllers.base import Rig, StewartMeasurement
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.controllers.stewart_pi import StewartPI
from controller_service.trajectories import TRAJECTORY_1
from io_bridge.run.plant import PlantError, PlantFMU
from plant_fmu.params import STEWART_ONE_TOLERANCE as ONE_TOLERANCE
from plant_fmu.params import STEWART_REFERENCE as REFERENCE
from plant_fmu.params import STEWART_RK4 as RK4
from plant_fmu.params import StewartParams

# the solver's bound against the reference (docs/models/fmus.md#solver-accuracy): legs, pressures
LEG_TOLERANCE = 0.01e-3  # m
PRESSURE_TOLERANCE = 0.05e5  # Pa


def open_loop_input(k):
    """Valve volts of tick k: phase-shifted 0.5 Hz sines, biased so that extending is faster
    (the legs reverse every second, so stiction acts on each of them)."""
    s = np.sin(2 * np.pi * 0.5 * k * 1e-3 + np.arange(6))
    return 1.5 * s - 0.3 * (s > 0)


def replay(volts, parameters=None):
    """Leg lengths (n, 6) [m] and pressures (n, 12) [Pa] at the start of each 1 ms tick when
    the valves get volts[k] over tick k."""
    legs, pressures = np.empty((len(volts), 6)), np.empty((len(volts), 12))
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters(parameters or {})
        plant.initialize()
        for k, u in enumerate(volts):
            out = plant.outputs()
            legs[k], pressures[k] = out["leg_length"], np.r_[out["P1"], out["P2"]]
            plant.set_input("valve_voltage", u)
            plant.step(k * 1e-3, 1e-3)
    return legs, pressures


CONTROLLERS = {  # the parameters of hil_configs/stewart_{pi,ct}_traj1_ideal.toml
    "pi": lambda: StewartPI({"kp": 500.0, "ki": 5.0}, Rig()),
    "ct": lambda: StewartCT({"k_d": 500.0, "k_t": 200.0, "k_a": 50.0, "lam": 300.0, "b_friction": 1500.0}, Rig()),
}


def closed_loop(controller, seconds, parameters):
    """The seed's PI or CT on Trajectory 1 (ideal I/O: the true legs) in closed loop with the
    FMU; returns the valve volts of each tick and the legs and pressures as replay() does."""
    p = StewartParams.defaults()
    control = CONTROLLERS[controller]()
    n = int(round(seconds * 1e3))
    volts, legs, pressures = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 12))
    q, q_dot, q_dd = TRAJECTORY_1.legs(np.arange(n) * 1e-3, p)
    X, X_dot, X_dd = TRAJECTORY_1.pose(np.arange(n) * 1e-3)
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters(parameters)
        plant.initialize()
        for k in range(n):
            out = plant.outputs()
            legs[k], pressures[k] = out["leg_length"], np.r_[out["P1"], out["P2"]]
            m = StewartMeasurement(k, k * 1e-3, out["leg_length"], out["leg_velocity"], out["P1"], out["P2"],
                                   X[k], X_dot[k], X_dd[k], q[k], q_dot[k], q_dd[k])
            volts[k] = control.step(m).volts
            plant.set_input("valve_voltage", volts[k])
            plant.step(k * 1e-3, 1e-3)
    return volts, legs, pressures


@pytest.fixture(scope="module")
def pi_reference():
    """The 20 s PI run of Trajectory 1 on the reference solver: the start at -10 V, breakaway,
    the reversals with stick-slip."""
    return closed_loop("pi", 20.0, REFERENCE)


def deviation(run, reference):
    legs, pressures = run
    return np.abs(legs - reference[0]).max(), np.abs(pressures - reference[1]).max()


def test_rosenbrock_follows_the_reference_in_open_loop():
    volts = [open_loop_input(k) for k in range(20000)]
    reference = replay(volts, REFERENCE)
    d_leg, d_p = deviation(replay(volts), reference)
    rk4_leg, rk4_p = deviation(replay(volts, RK4), reference)
    print(f"open loop, 20 s, against RK4 at 1e-5 s: default solver legs {d_leg * 1e3:.5f} mm, pressures "
          f"{d_p / 1e5:.5f} bar (RK4 at 1e-4 s: {rk4_leg * 1e3:.2g} mm, {rk4_p / 1e5:.2g} bar)")
    assert np.ptp(reference[0], axis=0).min() > 0.01  # every leg really moved
    assert d_leg < LEG_TOLERANCE and d_p < PRESSURE_TOLERANCE


def test_rosenbrock_follows_the_reference_under_pi_commands(pi_reference):
    """The PI's commands of the reference run, replayed: the plant's own integration error,
    without the closed loop's amplification of it at stick-slip."""
    volts, *reference = pi_reference
    d_leg, d_p = deviation(replay(volts), reference)
    rk4_leg, rk4_p = deviation(replay(volts, RK4), reference)
    print(f"PI commands, 20 s, against RK4 at 1e-5 s: default solver legs {d_leg * 1e3:.5f} mm, pressures "
          f"{d_p / 1e5:.5f} bar (RK4 at 1e-4 s: {rk4_leg * 1e3:.5f} mm, {rk4_p / 1e5:.5f} bar); "
          f"valves {volts.min():.1f} .. {volts.max():.1f} V")
    assert volts.min() == -10.0  # the start saturates the valves: the hardest transient of a run
    assert d_leg < LEG_TOLERANCE and d_p < PRESSURE_TOLERANCE


@pytest.fixture(scope="module")
def ct_reference():
    """The 20 s CT run of Trajectory 1 on the reference solver."""
    return closed_loop("ct", 20.0, REFERENCE)


def joint_rmse(legs):
    """Joint RMSE [m] over 2..20 s of leg lengths [m] against Trajectory 1's (Table 7.6)."""
    q = TRAJECTORY_1.legs(np.arange(len(legs)) * 1e-3, StewartParams.defaults())[0]
    return np.sqrt(np.mean((q - legs)[2000:] ** 2))


# What the default achieves point by point in closed loop (max over 20 s, legs [m], pressures
# [Pa]): PI about twice the measured 0.78 mm / 24 bar, CT the solver's bound above (measured 0.0027 mm / 0.025 bar)
CLOSED_LOOP_BOUND = {"pi": (1.5e-3, 50e5), "ct": (LEG_TOLERANCE, PRESSURE_TOLERANCE)}


@pytest.mark.parametrize("controller", ["pi", "ct"])
def test_closed_loop_trajectory1_against_the_reference(controller, pi_reference, ct_reference):
    """Point by point a closed loop drifts from the reference wherever a leg hunts in stick-slip
    (the PI on Trajectory 1, at about 15 Hz): the limit cycle's phase takes up any integration
    error, and the discontinuous stick-slip amplifies it. Shown on RK4 at 0.1 ms, whose error
    under the replayed commands is 100 times below the bound's 0.01 mm and which misses that
    in closed loop all the same. Held: the bounds above, and the Table 7.6 joint RMSE within
    1 um (a tenth of its printed digit) of the reference's."""
    volts, *reference = {"pi": pi_reference, "ct": ct_reference}[controller]
    rosenbrock, rk4 = closed_loop(controller, 20.0, {})[1:], closed_loop(controller, 20.0, RK4)[1:]
    d_leg, d_p = deviation(rosenbrock, reference)
    rk4_leg, rk4_p = deviation(rk4, reference)
    rk4_replayed = deviation(replay(volts, RK4), reference)[0]
    rmse = [joint_rmse(legs) * 1e3 for legs in (reference[0], rosenbrock[0], rk4[0])]
    print(f"{controller.upper()}, Trajectory 1, closed loop, 20 s, against RK4 at 1e-5 s: default solver legs "
          f"{d_leg * 1e3:.5f} mm, pressures {d_p / 1e5:.4f} bar; RK4 at 1e-4 s {rk4_leg * 1e3:.5f} mm, "
          f"{rk4_p / 1e5:.4f} bar (under the replayed commands {rk4_replayed * 1e3:.5f} mm); joint RMSE reference "
          f"{rmse[0]:.6f} mm, default {rmse[1]:.6f} mm, RK4 at 1e-4 s {rmse[2]:.6f} mm")
    bound_leg, bound_p = CLOSED_LOOP_BOUND[controller]
    assert d_leg < bound_leg and d_p < bound_p
    assert abs(rmse[1] - rmse[0]) < 1e-3 and abs(rmse[2] - rmse[0]) < 1e-3
    if controller == "pi":
        assert rk4_replayed < LEG_TOLERANCE / 100 < LEG_TOLERANCE < rk4_leg
    else:  # CT does not hunt: the breakaways of a rod at rest are what the stick tolerance is for
        one_leg, one_p = deviation(closed_loop(controller, 20.0, ONE_TOLERANCE)[1:], reference)
        print(f"CT with one tolerance ({ONE_TOLERANCE['stick_tolerance']:g}) for every state: legs "
              f"{one_leg * 1e3:.5f} mm, pressures {one_p / 1e5:.4f} bar")
        assert one_leg < LEG_TOLERANCE and PRESSURE_TOLERANCE < one_p


TIGHT = {"tolerance": 3e-9, "stick_tolerance": 3e-10}  # the default's ratio of the two kept


def test_pi_closed_loop_meets_the_bound_only_at_a_tight_tolerance(pi_reference):
    """The bound (LEG_TOLERANCE, PRESSURE_TOLERANCE) is well posed for PI in closed loop: the
    reference moves by less than a quarter of it when its step is halved, and the same ROS34PW2
    meets it at a tolerance 10 000 times tighter than the default's (measured 0.0010 mm / 0.017
    bar, at 13 times the default's cost: plant_fmu/README.md)."""
    reference = pi_reference[1:]
    halved = deviation(closed_loop("pi", 20.0, {"solver": "rk4", "step_size": 5e-6})[1:], reference)
    began = time.perf_counter()
    tight = deviation(closed_loop("pi", 20.0, TIGHT)[1:], reference)
    seconds = time.perf_counter() - began
    print(f"PI, Trajectory 1, closed loop, 20 s, against RK4 at 1e-5 s: RK4 at 5e-6 s legs {halved[0] * 1e3:.5f} mm, "
          f"pressures {halved[1] / 1e5:.4f} bar; tolerance {TIGHT['tolerance']:g} legs {tight[0] * 1e3:.5f} mm, "
          f"pressures {tight[1] / 1e5:.4f} bar, the run {seconds:.1f} s")
    assert halved[0] < LEG_TOLERANCE / 4 and halved[1] < PRESSURE_TOLERANCE / 4
    assert tight[0] < LEG_TOLERANCE and tight[1] < PRESSURE_TOLERANCE


def test_hil_bench_fmu_prints_the_default_solver_beside_rk4():
    """``hil bench fmu``: both plants, the Stewart FMU's default, the default without its stick
    tolerance and RK4 at 0.1 ms measured in the same run; the default's C step at least 3 times
    cheaper than RK4's (measured 6x)."""
    done = hil("bench", "fmu", "--steps", "1000")
    print(done.stdout)
    assert done.returncode == 0, done.stderr
    rows = {tuple(cells[:2]): [float(x) for x in re.findall(r"[\d.]+", " ".join(cells[2:]))]
            for cells in (line.strip("| ").split(" | ") for line in done.stdout.splitlines())
            if cells[0] in ("StewartHydraulic", "PlanarArm2DOF")}
    assert set(rows) == {("StewartHydraulic", "defaults"), ("StewartHydraulic", "stick_tolerance=3e-05"),
                         ("StewartHydraulic", "solver=rk4, step_size=0.0001"),
                         ("PlanarArm2DOF", "defaults"), ("PlanarArm2DOF", "solver=rosenbrock, step_size=0.001")}
    assert all(len(v) == 4 and min(v) > 0 for v in rows.values())  # C p50 (mean), fmpy p50 (mean)
    assert 3 * rows["StewartHydraulic", "defaults"][0] < rows["StewartHydraulic", "solver=rk4, step_size=0.0001"][0]


def test_rosenbrock_is_of_third_order():
    """With smooth equations (viscous friction, constant flow coefficients, no dead-zone
    crossing) and every step at step_size (tolerance out of the way), halving the step divides
    the error by about 2^3."""
    smooth = {"friction_model": "viscous", "flow_model": "constant"}
    volts = [np.full(6, 1.0) + 0.2 * np.sin(k * 1e-3 * 20 + np.arange(6)) for k in range(200)]
    reference = replay(volts, {**smooth, **REFERENCE})
    errors = [deviation(replay(volts, {**smooth, "tolerance": 1e9, "stick_tolerance": 1e9, "step_size": h}),
                        reference)[1]
              for h in (1e-3, 5e-4, 2.5e-4)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    print(f"pressure error at steps 1, 0.5, 0.25 ms: {[f'{e:.3g} Pa' for e in errors]}, ratios {ratios}")
    assert all(6.0 < r < 10.0 for r in ratios)


def test_the_arm_offers_the_same_solver():
    """The arm's rosenbrock at 1 ms steps against its RK4 at 5e-6 s under torque sines."""
    def angles(parameters):
        with PlantFMU("PlanarArm2DOF") as arm:
            arm.set_parameters(parameters)
            arm.initialize()
            rows = []
            for k in range(2000):
                arm.set_input("torque", [2.0 * np.sin(5e-3 * k), np.sin(7e-3 * k + 1.0)])
                arm.step(k * 1e-3, 1e-3)
                rows.append(arm.outputs()["theta"])
        return np.array(rows)

    reference = angles({"solver": "rk4", "step_size": 5e-6})
    error = np.abs(angles({"solver": "rosenbrock", "step_size": 1e-3}) - reference).max()
    print(f"arm, 2 s: rosenbrock at 1 ms {error:.2e} rad from RK4 at 5e-6 s (swing {np.ptp(reference):.2f} rad)")
    assert np.ptp(reference) > 0.5 and error < 1e-6


@pytest.mark.parametrize("parameters,named", [({"solver": 7}, "solver = 7"), ({"step_size": 0.0}, "step_size = 0"),
                                              ({"tolerance": -1e-5}, "tolerance = -1e-05"),
                                              ({"stick_tolerance": 0.0}, "stick_tolerance = 0 must be positive"),
                                              ({"stick_band": -1e-4}, "stick_band = -0.0001 must not be negative")])
def test_bad_solver_parameters_are_refused_by_name(parameters, named):
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters(parameters)
        with pytest.raises(PlantError, match="invalid parameter: " + named):
            plant.initialize()

"""The plant FMUs: FMI validity, CS and ME simulation, agreement of the C model with the
independent Python model, physical sanity, bad input and bad parameters."""

from __future__ import annotations

import numpy as np
import pytest
from stewart_fmu import ModelExchangeFMU, random_states
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from scipy.optimize import brentq

from plant_fmu.stewart import actuator as act
from plant_fmu.stewart import ode as stewart_plant
from plant_fmu.arm.dynamics import energy as arm_energy
from plant_fmu.params import ArmParams, StewartParams
from io_bridge.run.plant import PlantError, PlantFMU
from plant_fmu import PLANTS, plant

HOME_LEG = 0.683964  # m, every leg at the home pose (docs/models/stewart-kinematics.md#inverse-kinematics)
N_STATES = stewart_plant.STATE_SIZE


@pytest.mark.parametrize("model", list(PLANTS))
def test_fmpy_validation_finds_no_problem(model):
    assert validate_fmu(str(plant(model).fmu())) == []


@pytest.mark.parametrize("model", list(PLANTS))
@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_simulate_fmu_runs_in_both_modes(model, fmi_type):
    result = simulate_fmu(str(plant(model).fmu()), stop_time=0.2, output_interval=1e-3, fmi_type=fmi_type)
    assert len(result) == 201
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name])), name


def test_cs_and_me_agree_on_a_moving_platform():
    """The FMU's own RK4 (CS) and FMPy's CVode (ME) integrate the same equations."""
    inputs = {f"valve_voltage[{i}]": 1.0 + 0.1 * i for i in range(1, 7)}
    kwargs = dict(stop_time=0.3, output_interval=1e-3, start_values=inputs, output=["leg_length[1]", "P1[1]"])
    cs = simulate_fmu(str(plant("StewartHydraulic").fmu()), fmi_type="CoSimulation", **kwargs)
    me = simulate_fmu(str(plant("StewartHydraulic").fmu()), fmi_type="ModelExchange", relative_tolerance=1e-8, **kwargs)
    assert abs(cs["leg_length[1]"][-1] - cs["leg_length[1]"][0]) > 5e-3  # it moved
    assert np.abs(cs["leg_length[1]"] - me["leg_length[1]"]).max() < 2e-5  # m
    assert np.abs(cs["P1[1]"] - me["P1[1]"]).max() < 5e3  # Pa, the solver's 0.05 bar bound (3.1e3 in this breakaway)


@pytest.mark.parametrize("overrides", [{}, {"valve_dynamics": True, "flow_model": 2, "friction_model": 2},
                                       {"friction_model": 3, "payload_mass": 120.0},
                                       {"leak_coefficient": 2e-11}])
def test_model_exchange_derivatives_match_python_model(overrides):
    """>= 1000 random states: C derivatives vs the numpy model written from the same equations."""
    me = ModelExchangeFMU(**overrides)
    p = StewartParams.defaults(**overrides)
    states, inputs = random_states(np.random.default_rng(7), 1000)
    worst_mech = worst_pressure = 0.0
    for state, u in zip(states, inputs):
        c = me.derivatives(state, u)
        py = stewart_plant.state_derivative(state, u, p)
        mech = np.linalg.norm(c[6:12] - py[6:12]) / np.linalg.norm(py[6:12])
        pres = np.linalg.norm(c[12:24] - py[12:24]) / np.linalg.norm(py[12:24])
        worst_mech, worst_pressure = max(worst_mech, mech), max(worst_pressure, pres)
        np.testing.assert_array_equal(c[0:6], state[6:12])
        np.testing.assert_allclose(c[24:], py[24:], rtol=1e-12, atol=1e-9)  # spool, friction memory
    me.close()
    print(f"worst relative error: mechanical {worst_mech:.2e}, pressures {worst_pressure:.2e}")
    assert worst_mech < 1e-9
    assert worst_pressure < 1e-9


def run_stewart(seconds, voltage, **parameters):
    """Run the Stewart FMU with constant valve voltages; return the outputs at each 1 ms."""
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters(parameters)
        plant.initialize()
        plant.set_input("valve_voltage", np.broadcast_to(voltage, (6,)))
        rows = [plant.outputs()]
        for k in range(int(round(seconds / 1e-3))):
            plant.step(k * 1e-3, 1e-3)
            rows.append(plant.outputs())
    return {name: np.array([r[name] for r in rows]) for name in rows[0]}


def test_home_pose_and_holding_with_closed_valves():
    out = run_stewart(2.0, 0.0)
    np.testing.assert_allclose(out["leg_length"][0], HOME_LEG, atol=1e-6)
    assert np.abs(out["leg_length"] - out["leg_length"][0]).max() < 1e-9  # holds at mid-stroke
    # static leg force: 162.8 N per leg at X0 (docs/models/stewart-hydraulics.md#initial-state)
    np.testing.assert_allclose(out["hydraulic_force"][0], 162.8, rtol=2e-3)


def steady_speed(voltage, load, p):
    """Rod speed at which both orifices pass the flow that a constant-speed piston needs,
    with the chamber forces balancing ``load`` plus friction (Vargas (2021), eqs. (4.9), (4.10),
    (4.18))."""
    ue = float(act.dead_zone(np.array([voltage]), p)[0])

    def residual(v):
        c = act.flow_coefficients(np.full(6, v), p)[0]
        f = load + float(act.friction_force(np.array([v]), p)[0])
        if v > 0:  # q1 = A1 v into chamber 1, q2 = -A2 v out of chamber 2
            p1 = p.P_s - (p.A_1 * v / (c[0] * ue)) ** 2
            p2 = p.P_r + (p.A_2 * v / (c[2] * ue)) ** 2
        else:
            p1 = p.P_r + (p.A_1 * v / (c[1] * ue)) ** 2
            p2 = p.P_s - (p.A_2 * v / (c[3] * ue)) ** 2
        return p1 * p.A_1 - p2 * p.A_2 - f

    return brentq(residual, 1e-4, 1.0) if voltage > 0 else brentq(residual, -1.0, -1e-4)


@pytest.mark.parametrize("voltage", [2.0, -2.0])
def test_valve_voltage_moves_platform_at_orifice_speed(voltage):
    out = run_stewart(0.6, voltage)
    p = StewartParams.defaults()
    heave = out["pose"][:, 2] - out["pose"][0, 2]
    assert np.sign(heave[-1]) == np.sign(voltage) and abs(heave[-1]) > 0.01
    # after the pressure transient, all legs move together at the orifice-limited speed
    measured = out["leg_velocity"][300:600].mean()
    expected = steady_speed(voltage, out["hydraulic_force"][0, 0], p)
    print(f"{voltage:+.0f} V: leg speed {measured:.4f} m/s, orifice equations {expected:.4f} m/s")
    assert measured == pytest.approx(expected, rel=0.05)


def test_piston_driven_into_end_stop_stays_finite_and_is_flagged():
    out = run_stewart(4.0, 10.0)
    p = StewartParams.defaults()
    assert all(np.all(np.isfinite(v)) for v in out.values())
    assert out["end_stop"][-1].min() == 1.0 and out["end_stop"][0].max() == 0.0
    assert out["leg_length"].max() < p.l_max + 1e-3  # the stop holds within 1 mm
    assert np.all(out["P1"][-1] < p.P_s * 1.01)


def test_cs_solver_is_deterministic():
    a = run_stewart(0.3, 1.5)
    b = run_stewart(0.3, 1.5)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


def test_arm_without_friction_conserves_energy():
    pa = ArmParams.defaults()
    with PlantFMU("PlanarArm2DOF") as arm:
        arm.set_parameters({"c_coulomb": [0.0, 0.0], "v_viscous": [0.0, 0.0], "theta_start": [0.4, 0.3]})
        arm.initialize()
        e0 = arm.outputs()["energy"][0]
        energies = []
        for k in range(10_000):
            arm.step(k * 1e-3, 1e-3)
            out = arm.outputs()
            energies.append(out["energy"][0])
        moved = abs(out["theta"][0] - 0.4)
    drift = np.abs(np.array(energies) - e0).max() / abs(e0)
    # the FMU's energy output against the Python model's formula at the start state
    assert e0 == pytest.approx(float(arm_energy(np.array([0.4, 0.3]), np.zeros(2), pa)), rel=1e-12)
    print(f"arm energy drift over 10 s: {drift:.2e}")
    assert moved > 0.5 and drift < 1e-6


def test_arm_with_friction_comes_to_rest():
    """Spun up by a torque pulse in a horizontal plane (no gravity), friction stops it."""
    with PlantFMU("PlanarArm2DOF") as arm:
        arm.set_parameters({"a_g": 0.0})
        arm.initialize()
        arm.set_input("torque", [3.0, -2.0])
        for k in range(200):
            arm.step(k * 1e-3, 1e-3)
        spinning = np.abs(arm.outputs()["omega"]).min()
        arm.set_input("torque", [0.0, 0.0])
        for k in range(200, 3000):
            arm.step(k * 1e-3, 1e-3)
        out = arm.outputs()
    assert spinning > 1.0
    assert np.abs(out["omega"]).max() < 1e-6


def test_non_finite_input_is_an_error_with_a_message():
    with PlantFMU("StewartHydraulic") as plant:
        plant.initialize()
        for bad in (float("nan"), float("inf")):
            with pytest.raises(PlantError, match=r"valve_voltage\[2\] = (nan|inf) is not finite"):
                plant.set_input("valve_voltage", [0.0, bad, 0.0, 0.0, 0.0, 0.0])
        plant.step(0.0, 1e-3)  # the plant runs on with the last good inputs
        assert np.all(np.isfinite(plant.outputs()["leg_length"]))


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("model", ["StewartHydraulic", "PlanarArm2DOF"])
def test_a_refused_step_is_an_error_with_the_fmus_message(model, fmi_version):
    """The per-tick calls go to the C functions directly: a status above warning is still a
    PlantError that says what the FMU logged, and the plant steps on afterwards."""
    with PlantFMU(model, fmi_version=fmi_version) as plant:
        plant.initialize()
        before = plant.outputs()
        with pytest.raises(PlantError, match=r"doStep at t = 0\.000000 s failed: .*step size must be positive"):
            plant.step(0.0, -1e-3)
        assert all(np.array_equal(v, before[k]) for k, v in plant.outputs().items())
        plant.step(0.0, 1e-3)


@pytest.mark.parametrize("model,parameters,named", [
    ("StewartHydraulic", {"m": -1.0}, "m = -1"),
    ("StewartHydraulic", {"l_min": 0.9}, "l_max"),
    ("StewartHydraulic", {"V_10": 0.0}, "V_10"),
    ("StewartHydraulic", {"V_20": -1e-5}, "V_20"),
    ("StewartHydraulic", {"payload_mass": -5.0}, "payload_mass"),
    ("StewartHydraulic", {"payload_mass": 5000.0}, "payload_mass"),
    ("StewartHydraulic", {"friction_model": 7}, "friction_model"),
    ("PlanarArm2DOF", {"m2": -0.1}, "m2"),
    ("PlanarArm2DOF", {"l1": 0.0}, "l1"),
])
def test_out_of_range_parameters_are_rejected_at_initialization(model, parameters, named):
    with PlantFMU(model) as plant:
        plant.set_parameters(parameters)
        with pytest.raises(PlantError, match="invalid parameter: " + named.replace("[", r"\[")):
            plant.initialize()


def open_loop_response(step_size, seconds=20.0):
    """20 s open-loop response to phase-shifted 0.5 Hz valve sines (the platform heaves,
    tilts and twists through velocity reversals, so stiction acts on every leg)."""
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters({"step_size": step_size})
        plant.initialize()
        n = int(round(seconds / 1e-3))
        legs, pressures, friction = np.empty((n, 6)), np.empty((n, 12)), np.empty((n, 6))
        for k in range(n):
            s = np.sin(2 * np.pi * 0.5 * k * 1e-3 + np.arange(6))
            plant.set_input("valve_voltage", 1.5 * s - 0.3 * (s > 0))  # biased: extending is faster
            plant.step(k * 1e-3, 1e-3)
            out = plant.outputs()
            legs[k], friction[k] = out["leg_length"], out["friction_force"]
            pressures[k] = np.r_[out["P1"], out["P2"]]
    return legs, pressures, friction


def friction_reversals(friction, band=1.0):
    """(n - 1, 6) True where a leg's friction force [N] has reversed its sign since the last
    time it was beyond +-band: a force that only grazes zero (a rod all but stuck, |F| below
    band) and turns back is no reversal."""
    side = np.where(friction > band, 1, np.where(friction < -band, -1, 0))
    last = np.maximum.accumulate(np.where(side != 0, np.arange(len(side))[:, None], 0), axis=0)
    side = np.take_along_axis(side, last, axis=0)  # the side the force was last seen on
    return (np.diff(side, axis=0) != 0) & (side[:-1] != 0)


def test_default_step_is_converged_and_stiction_does_not_chatter():
    """Halving the internal step changes nothing the rig's sensors could see, and the
    friction force changes sign only where the legs reverse."""
    default = StewartParams.defaults().step_size
    legs, pressures, friction = open_loop_response(default)
    legs2, pressures2, friction2 = open_loop_response(default / 2)
    d_leg = np.abs(legs - legs2).max()
    d_p = np.abs(pressures - pressures2).max()
    changes = friction_reversals(friction)
    flips, flips2 = changes.sum(axis=0), friction_reversals(friction2).sum(axis=0)
    burst = max(np.convolve(changes[:, i], np.ones(50), "same").max() for i in range(6))  # in 50 ms
    print(f"step {default:g} s vs {default / 2:g} s over 20 s: max leg difference {d_leg * 1e3:.6f} mm, "
          f"max pressure difference {d_p / 1e5:.6f} bar; friction sign changes per leg {flips.tolist()} "
          f"(half step {flips2.tolist()}), at most {burst:.0f} within 50 ms")
    assert np.ptp(legs, axis=0).min() > 0.02  # every leg really moved
    assert d_leg < 0.02e-3 and d_p < 0.1e5
    np.testing.assert_array_equal(flips, flips2)
    assert burst <= 6  # no chatter: a reversal may bounce a few times (stick-slip), never buzz every tick


def test_hil_fmu_export_writes_fmus_that_rebuild_from_their_sources(tmp_path):
    """The exported FMU carries sources/ from which another tool can rebuild its binary."""
    import subprocess
    import sys
    import zipfile

    done = subprocess.run([sys.executable, "-m", "io_bridge.cli", "fmu", "export", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    for model in list(PLANTS):
        fmu = tmp_path / f"{model}.fmu"
        unpacked = tmp_path / model
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unpacked)
        sources = sorted((unpacked / "sources").glob("*.c"))
        listed = read_model_description(str(fmu)).buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert {s.name for s in sources} == set(listed)  # <SourceFiles> names every C file
        library = next((unpacked / "binaries").glob("*/*.so"))
        library.unlink()
        subprocess.run(["cc", "-shared", "-fPIC", "-O2", f"-I{unpacked / 'sources'}", *map(str, sources), "-o",
                        str(library), "-lm"], check=True)
        rebuilt = tmp_path / f"rebuilt_{model}.fmu"
        with zipfile.ZipFile(rebuilt, "w") as z:
            for path in unpacked.rglob("*"):
                if path.is_file():
                    z.write(path, path.relative_to(unpacked).as_posix())
        assert validate_fmu(str(rebuilt)) == []
        a = simulate_fmu(str(fmu), stop_time=0.05, output_interval=1e-3)
        b = simulate_fmu(str(rebuilt), stop_time=0.05, output_interval=1e-3)
        for name in a.dtype.names:
            np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=1e-12)

"""Tunable FMU parameters, set between steps (a payload set down, friction levels, the
Stewart legs' internal leakage, the arm's masses and friction), and the leakage itself: the
modelDescriptions declare them, a value set between steps holds from then on (the same
physics as the built-in payload step, the friction law with the new levels), a fixed
parameter is still refused, and the leak drives a leg's two chamber pressures together as
the Python model (plant_fmu/stewart/ode.py) does."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from io_bridge.run.plant import PlantError, PlantFMU
from plant_fmu import FMI_VERSIONS, plant
from plant_fmu.arm.dynamics import energy as arm_energy
from plant_fmu.params import ArmParams, StewartParams
from plant_fmu.stewart import ode as stewart_plant
from plant_fmu.variables import load

TUNABLE = {
    "StewartHydraulic": {"payload_mass", "leak_coefficient", "F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg", "F_coulomb",
                         "b_viscous"},
    "PlanarArm2DOF": {"m1", "m2", "c_coulomb", "v_viscous"},
}
STEP = 1e-3  # communication step [s]
LEVELS = ("F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg")


def valve_sines(k: int) -> np.ndarray:
    """Phase-shifted 0.5 Hz valve voltages [V] at step k: every leg moves and reverses."""
    s = np.sin(2 * np.pi * 0.5 * k * STEP + np.arange(6))
    return 1.5 * s - 0.3 * (s > 0)


def run(parameters: dict, steps: int, tune_at: int | None = None, tuned: dict | None = None, fmi_version: int = 2,
        voltage=valve_sines):
    """Outputs after each step (and at the start) of a Stewart run; with ``tuned`` set just
    after the outputs at step ``tune_at`` are read, and the outputs read once more right after."""
    rows, after_tuning = [], None
    with PlantFMU("StewartHydraulic", fmi_version=fmi_version) as fmu:
        fmu.set_parameters(parameters)
        fmu.initialize()
        rows.append(fmu.outputs())
        for k in range(steps):
            if k == tune_at:
                fmu.set_parameters(tuned)
                after_tuning = fmu.outputs()
            fmu.set_input("valve_voltage", voltage(k))
            fmu.step(k * STEP, STEP)
            rows.append(fmu.outputs())
    return {n: np.array([r[n] for r in rows]) for n in rows[0]}, after_tuning


# ---- (d) the modelDescriptions ----


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
@pytest.mark.parametrize("model", list(TUNABLE))
def test_the_model_descriptions_declare_the_tunable_parameters(model, fmi_version):
    """Both FMI versions, read with fmpy: exactly these parameters are tunable, the others fixed
    (FMI 2.0 names array elements, c_coulomb[1]; FMI 3.0 the array, c_coulomb)."""
    variables = read_model_description(str(plant(model).fmu(fmi_version))).modelVariables
    parameters = {v.name.split("[")[0]: v.variability for v in variables if v.causality == "parameter"}
    assert {n for n, variability in parameters.items() if variability == "tunable"} == TUNABLE[model]
    assert {variability for n, variability in parameters.items() if n not in TUNABLE[model]} == {"fixed"}
    table = load(plant(model).folder)
    assert {v.base for v in table.variables if v.variability == "tunable"} == TUNABLE[model]


def test_only_a_real_parameter_can_be_declared_tunable():
    from plant_fmu.variables import _parameter_variability

    assert _parameter_variability({"name": "x"}, "Real") == "fixed"
    assert _parameter_variability({"name": "x", "variability": "tunable"}, "Real") == "tunable"
    with pytest.raises(ValueError, match="only a Real parameter can be tunable"):
        _parameter_variability({"name": "solver", "variability": "tunable"}, "Enumeration")
    with pytest.raises(ValueError, match='variability must be "fixed" or "tunable"'):
        _parameter_variability({"name": "x", "variability": "continuous"}, "Real")


# ---- (a) a payload set down between steps ----


@pytest.mark.parametrize("solver", [{}, {"solver": "rk4", "step_size": 1e-4}], ids=["rosenbrock", "rk4"])
def test_payload_mass_set_between_steps_is_the_built_in_payload_step(solver):
    """payload_mass set to 150 kg between steps at T = 0.4 s, against payload_step_mass =
    150 kg at payload_step_time = T (a time event inside the FMU): two routes to the same
    physics, the top moving under the valve sines.  RK4 takes both through the same numbers.
    The Rosenbrock solver starts its step afresh at step_size after a tuning (the step it had
    came from the equations before it), not at a time event; at T a rod is near rest and the
    solver on short steps, so the two runs take different steps and agree within its
    tolerance."""
    T, steps = 400, 700
    stepped, _ = run({**solver, "payload_step_mass": 150.0, "payload_step_time": T * STEP}, steps)
    tuned, _ = run(solver, steps, tune_at=T, tuned={"payload_mass": 150.0})
    unloaded, _ = run(solver, steps)
    d_leg = np.abs(tuned["leg_length"] - stepped["leg_length"]).max()
    d_p = max(np.abs(tuned[n] - stepped[n]).max() for n in ("P1", "P2"))
    effect = np.abs(stepped["leg_length"] - unloaded["leg_length"]).max()
    print(f"{solver or 'rosenbrock'}: tuned against stepped: legs {d_leg * 1e3:.2e} mm, pressures {d_p / 1e5:.2e} bar; "
          f"the payload's own effect on the legs {effect * 1e3:.3f} mm")
    for name in stepped:
        np.testing.assert_array_equal(tuned[name][: T + 1], stepped[name][: T + 1])  # the same run up to T
    assert effect > 0.5e-3  # 150 kg more on the top moves the legs
    if solver:
        assert d_leg == 0.0 and d_p == 0.0
    else:
        assert d_leg < 1e-9 and d_p < 10.0  # 1 nm and 0.1 mbar


def test_payload_mass_tuned_in_fmi3_as_in_fmi2():
    """The FMI 3.0 wrapper passes a tuning on as the FMI 2.0 one does: the same run, bit for bit."""
    reference, _ = run({}, 100, tune_at=50, tuned={"payload_mass": 80.0})
    got, _ = run({}, 100, tune_at=50, tuned={"payload_mass": 80.0}, fmi_version=3)
    for name in reference:
        np.testing.assert_array_equal(got[name], reference[name])


# ---- (b) fixed parameters stay fixed, bad tunings are refused ----


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
@pytest.mark.parametrize("name,value,said", [
    ("m", 90.0, "parameter m is fixed after initialization"),
    ("beta_c", 1e9, "parameter beta_c is fixed after initialization"),
    ("payload_step_mass", 10.0, "parameter payload_step_mass is fixed after initialization"),
    ("friction_model", 2, "Integer and Boolean parameters are fixed after initialization"),
])
def test_a_fixed_parameter_is_refused_between_steps(fmi_version, name, value, said):
    """The setter fails with the FMU's message naming the parameter, and the run goes on as if
    nothing had been tried."""
    with PlantFMU("StewartHydraulic", fmi_version=fmi_version) as fmu:
        fmu.initialize()
        fmu.step(0.0, STEP)
        with pytest.raises(PlantError, match=said):
            fmu.set_parameters({name: value})
        fmu.step(STEP, STEP)
        untouched = fmu.outputs()
    reference, _ = run({}, 2, voltage=lambda k: np.zeros(6), fmi_version=fmi_version)
    for key, values in untouched.items():
        np.testing.assert_array_equal(values, reference[key][-1])


def test_a_tuning_that_breaks_a_rule_is_refused_and_the_old_value_kept():
    """A tunable parameter is checked by the rules of initialization when it is set: a
    negative payload is refused, naming it and the value it keeps, and the run goes on with
    the old value."""
    with PlantFMU("StewartHydraulic") as fmu:
        fmu.set_parameters({"payload_mass": 30.0})
        fmu.initialize()
        for k in range(20):
            if k == 10:
                with pytest.raises(PlantError, match=r"payload_mass = -5 must not be negative; payload_mass keeps 30"):
                    fmu.set_parameters({"payload_mass": -5.0})
            fmu.set_input("valve_voltage", valve_sines(k))
            fmu.step(k * STEP, STEP)
        refused = fmu.outputs()
    reference, _ = run({"payload_mass": 30.0}, 20)
    for key, values in refused.items():
        np.testing.assert_array_equal(values, reference[key][-1])


def test_a_tunable_parameter_is_not_taken_after_the_fmu_terminated():
    with PlantFMU("StewartHydraulic") as fmu:
        fmu.initialize()
        fmu._fmu.terminate()
        with pytest.raises(PlantError, match="parameter payload_mass is tunable only between steps"):
            fmu.set_parameters({"payload_mass": 10.0})


# ---- (e) friction levels ----


def test_friction_levels_changed_between_steps_hold_from_the_next_step_on():
    """The four Stribeck levels doubled between steps at 0.25 s, every rod sliding: up to then
    the run is the untouched one; the outputs read right after the change are evaluated anew
    at the same state, with twice the friction force (the Stribeck curve is linear in its
    levels); from the next step on the friction force differs from the untouched run's."""
    K = 250
    p = StewartParams.defaults()
    doubled = {name: 2.0 * getattr(p, name) for name in LEVELS}
    untouched, _ = run({}, 450)
    changed, after = run({}, 450, tune_at=K, tuned=doubled)
    for name in untouched:
        np.testing.assert_array_equal(changed[name][: K + 1], untouched[name][: K + 1])
    np.testing.assert_array_equal(after["friction_force"], 2.0 * untouched["friction_force"][K])
    np.testing.assert_array_equal(after["leg_length"], untouched["leg_length"][K])  # the state is kept
    assert np.abs(untouched["friction_force"][K]).min() > 10.0  # every rod slides: friction acts
    differs = np.abs(changed["friction_force"][K + 1:] - untouched["friction_force"][K + 1:]) > 1.0
    print(f"friction force differs by more than 1 N on {differs.mean():.0%} of the leg-steps after the change")
    assert differs[0].all()  # from the next step on, on every leg
    assert differs.mean() > 0.8


# ---- (c) internal leakage ----


def test_leakage_drives_the_chambers_of_a_leg_at_rest_together():
    """On the single-actuator bench, the legs held at rest keep their volumes: with the
    valves closed (0 V, in the dead zone) only the leak moves oil, from the higher pressure to
    the lower, and the pressure difference decays as exp(-(beta_c / V1 + beta_c / V2)
    leak_coefficient t), every chamber's oil conserved (P1 / b1 + P2 / b2 constant)."""
    leak = 1e-11
    out, _ = run({"test_bench_leg": 1, "solver": "rk4", "step_size": 1e-5, "leak_coefficient": leak}, 100,
                 voltage=lambda k: np.zeros(6))
    p = StewartParams.defaults()
    x = out["leg_length"][0, 1:] - p.l_min  # the held legs 2..6
    b1, b2 = p.beta_c / (p.V_10 + x * p.A_1), p.beta_c / (p.V_20 + (p.c - x) * p.A_2)
    t = np.arange(101)[:, None] * STEP
    gap = out["P1"][:, 1:] - out["P2"][:, 1:]
    np.testing.assert_allclose(out["leg_length"][:, 1:] - out["leg_length"][0, 1:], 0.0, rtol=0, atol=1e-12)  # at rest
    assert np.abs(gap[0]).min() > 5e5  # 10 bar apart at the start
    np.testing.assert_allclose(gap, gap[0] * np.exp(-(b1 + b2) * leak * t), rtol=1e-7, atol=1.0)
    oil = out["P1"][:, 1:] / b1 + out["P2"][:, 1:] / b2
    np.testing.assert_allclose(oil / oil[0], 1.0, rtol=0, atol=1e-12)
    assert np.abs(gap[-1]).max() < 0.01 * np.abs(gap[0]).min()  # together within 0.1 s


def test_leakage_in_the_fmu_as_in_the_python_model():
    """The whole platform, valves closed, with the leak: the FMU's RK4 against ode.py's RK4 at
    the same 0.1 ms step over 0.1 s, in which each leg's pressures close most of their 7 bar
    gap while the top settles on the oil."""
    parameters = {"solver": "rk4", "step_size": 1e-4, "leak_coefficient": 1e-11}
    out, _ = run(parameters, 100, voltage=lambda k: np.zeros(6))
    p = StewartParams.defaults(**parameters)
    s = stewart_plant.initial_state(p)
    states = [s]
    for k in range(1000):
        s = stewart_plant.rk4_step(s, np.zeros(6), 1e-4, p, k * 1e-4)
        if k % 10 == 9:
            states.append(s)
    states = np.array(states)
    gap = out["P1"] - out["P2"]
    print(f"pressure gap {np.abs(gap[0]).max() / 1e5:.2f} bar at the start, {np.abs(gap[-1]).max() / 1e5:.3f} bar "
          f"after 0.1 s; the legs moved {np.abs(out['leg_length'] - out['leg_length'][0]).max() * 1e3:.3f} mm")
    assert np.abs(gap[-1]).max() < 0.1 * np.abs(gap[0]).min()
    np.testing.assert_allclose(out["P1"], states[:, stewart_plant.SLICES["P1"]], rtol=0, atol=1.0)  # Pa
    np.testing.assert_allclose(out["P2"], states[:, stewart_plant.SLICES["P2"]], rtol=0, atol=1.0)
    np.testing.assert_allclose(out["pose"], states[:, stewart_plant.SLICES["pose"]], rtol=0, atol=1e-10)


def test_leakage_set_between_steps_holds_from_the_next_step_on():
    """leak_coefficient tuned from 0 at 50 ms: the pressures hold until then and close their
    gap afterwards."""
    out, _ = run({}, 150, tune_at=50, tuned={"leak_coefficient": 1e-11}, voltage=lambda k: np.zeros(6))
    gap = np.abs(out["P1"] - out["P2"])
    np.testing.assert_allclose(gap[:51], gap[:1].repeat(51, axis=0), rtol=1e-9)
    assert gap[-1].max() < 0.1 * gap[50].min()


# ---- the arm ----


def test_arm_masses_and_friction_tuned_between_steps():
    """m2 and the friction of the arm set between steps: the energy output at the same state is
    the Python model's with the new mass, and the run goes on with it."""
    with PlantFMU("PlanarArm2DOF") as arm:
        arm.set_parameters({"theta_start": [0.4, 0.3]})
        arm.initialize()
        for k in range(100):
            arm.step(k * STEP, STEP)
        before = arm.outputs()
        arm.set_parameters({"m2": 0.6, "c_coulomb": [0.0, 0.0], "v_viscous": [0.0, 0.0]})
        after = arm.outputs()
        e0 = after["energy"][0]
        for k in range(100, 1100):
            arm.step(k * STEP, STEP)
        drift = abs(arm.outputs()["energy"][0] - e0) / abs(e0)
    pa = ArmParams.defaults(theta_start=(0.4, 0.3))
    np.testing.assert_array_equal(after["theta"], before["theta"])
    assert before["energy"][0] == pytest.approx(float(arm_energy(before["theta"], before["omega"], pa)), rel=1e-12)
    assert e0 == pytest.approx(float(arm_energy(after["theta"], after["omega"], pa.replace(m2=0.6))), rel=1e-12)
    assert drift < 1e-6  # without friction from then on, the energy is conserved

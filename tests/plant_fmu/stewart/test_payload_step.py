"""The Stewart plant's payload step (``payload_step_mass`` from ``payload_step_time`` on):
the C FMU against the Python reference model on both sides of the step, a real step, and
the step as a time event: the Co-Simulation solvers end a step exactly there and Model
Exchange importers are told its time."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu

from plant_fmu.stewart import ode as stewart_plant
from plant_fmu.params import STEWART_REFERENCE, STEWART_RK4, StewartParams
from io_bridge.run.plant import PlantError, PlantFMU
from plant_fmu import FMI_VERSIONS, plant
from stewart_fmu import ModelExchangeFMU, random_states

STEP = {"payload_mass": 20.0, "payload_step_mass": 150.0, "payload_step_time": 10.0}


@pytest.mark.parametrize("t", [9.999, 10.0, 12.0])
def test_model_exchange_derivatives_follow_the_step_as_the_python_model(t):
    """C derivatives vs the numpy model at time t, and the step's effect itself: the top's
    acceleration differs from the one without the step only from payload_step_time on."""
    me = ModelExchangeFMU(**STEP)
    me.fmu.setTime(t)
    p = StewartParams.defaults(**STEP)
    before = p.replace(payload_step_mass=0.0)
    states, inputs = random_states(np.random.default_rng(3), 200)
    changed = 0
    for state, u in zip(states, inputs):
        c = me.derivatives(state, u)
        py = stewart_plant.state_derivative(state, u, p, t)
        np.testing.assert_allclose(c[6:24], py[6:24], rtol=1e-9, atol=1e-6)
        changed += not np.allclose(py[6:12], stewart_plant.state_derivative(state, u, before, t)[6:12])
    me.close()
    assert changed == (200 if t >= 10.0 else 0)


def test_the_step_lands_on_the_platform_mid_run():
    """Valves closed: the top holds its start until the step, then sinks on the oil columns."""
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters({"payload_step_mass": 150.0, "payload_step_time": 0.2})
        plant.initialize()
        legs = [plant.outputs()["leg_length"]]
        for k in range(400):
            plant.step(k * 1e-3, 1e-3)
            legs.append(plant.outputs()["leg_length"])
    legs = np.array(legs)
    sag = legs[0] - legs
    print(f"sag at 0.2 s {sag[200].max() * 1e6:.3f} um, at 0.4 s {sag[-1].min() * 1e6:.1f} um")
    assert np.abs(sag[:201]).max() < 1e-9
    assert sag[-1].min() > 20e-6  # 150 kg more on six oil columns


def test_a_negative_step_is_refused_naming_the_parameter():
    with PlantFMU("StewartHydraulic") as plant:
        plant.set_parameters({"payload_step_mass": -1.0})
        with pytest.raises(PlantError, match="payload_step_mass"):
            plant.initialize()


MID_STEP = {"payload_step_mass": 150.0, "payload_step_time": 0.20031}  # inside a 1 ms step, off every grid


def sinking(parameters: dict, steps: int = 400):
    """Leg lengths (n, 6) [m] and pressures (n, 12) [Pa] after each 1 ms step, valves
    closed, with the payload step MID_STEP."""
    legs, pressures = np.empty((steps, 6)), np.empty((steps, 12))
    with PlantFMU("StewartHydraulic") as fmu:
        fmu.set_parameters({**MID_STEP, **parameters})
        fmu.initialize()
        for k in range(steps):
            fmu.step(k * 1e-3, 1e-3)
            out = fmu.outputs()
            legs[k], pressures[k] = out["leg_length"], np.r_[out["P1"], out["P2"]]
    return legs, pressures


@pytest.fixture(scope="module")
def sinking_reference():
    """:func:`sinking` on the reference solver (RK4 at 1e-5 s)."""
    return sinking(STEWART_REFERENCE)


@pytest.mark.parametrize("solver", [{}, {"tolerance": 1e-2, "stick_tolerance": 1e-2}, STEWART_RK4],
                         ids=["rosenbrock", "rosenbrock-loose", "rk4"])
def test_the_solvers_end_a_step_at_the_payload_step(solver, sinking_reference):
    """Against RK4 at 1e-5 s, within the solver's bounds of 0.01 mm and 0.05 bar, even at a
    tolerance 300 times the default: no step straddles the jump (rosenbrock's error estimate
    would refuse such steps only down to its tolerance: 0.18 bar at 1e-2 before the time event)."""
    reference = sinking_reference
    legs, pressures = sinking(solver)
    d_leg, d_p = np.abs(legs - reference[0]).max(), np.abs(pressures - reference[1]).max()
    print(f"{solver or 'defaults'}: legs {d_leg * 1e3:.6f} mm, pressures {d_p / 1e5:.5f} bar from the reference "
          f"(sag {(reference[0][0] - reference[0][-1]).min() * 1e6:.1f} um)")
    assert (reference[0][0] - reference[0][-1]).min() > 20e-6  # the top sank on its oil columns
    assert d_leg < 0.01e-3 and d_p < 0.05e5


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
def test_model_exchange_is_told_the_payload_step(fmi_version):
    """The next event time of fmi2NewDiscreteStates / fmi3UpdateDiscreteStates: fmpy's CVode
    stops at the step (the output has the event's time twice, before and after)."""
    result = simulate_fmu(str(plant("StewartHydraulic").fmu(fmi_version)), fmi_type="ModelExchange",
                          stop_time=0.3, output_interval=1e-3, start_values=MID_STEP)
    assert list(result["time"]).count(MID_STEP["payload_step_time"]) == 2

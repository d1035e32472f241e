"""The Stewart plant's payload step (``payload_step_mass`` from ``payload_step_time`` on):
the C FMU against the Python reference model on both sides of the step, and a real step."""

from __future__ import annotations

import numpy as np
import pytest

from plant_fmu.stewart import ode as stewart_plant
from plant_fmu.params import StewartParams
from io_bridge.run.plant import PlantError, PlantFMU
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

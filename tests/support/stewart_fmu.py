"""The Stewart FMU in Model Exchange and random plant states: what the tests that hold the C
model to the Python model (plant_fmu/stewart/ode.py) share."""

from ctypes import POINTER, c_double

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model

from plant_fmu import plant
from plant_fmu.stewart import ode as stewart_plant

N_STATES = stewart_plant.STATE_SIZE


class ModelExchangeFMU:
    """The Stewart FMU in Model Exchange, to read its derivatives at any state."""

    def __init__(self, **parameters):
        path = str(plant("StewartHydraulic").fmu())
        md = read_model_description(path)
        variables = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(path),
                             modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for name, value in parameters.items():
            v = variables[name]
            setter = {"Real": self.fmu.setReal, "Boolean": self.fmu.setBoolean}.get(v.type, self.fmu.setInteger)
            setter([v.valueReference], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.fmu.enterContinuousTimeMode()
        self.u_refs = [variables[f"valve_voltage[{i}]"].valueReference for i in range(1, 7)]

    def derivatives(self, state, u):
        x = np.array(state, dtype=float)
        dx = np.zeros(N_STATES)
        self.fmu.setReal(self.u_refs, list(u))
        self.fmu.setContinuousStates(x.ctypes.data_as(POINTER(c_double)), N_STATES)
        self.fmu.getDerivatives(dx.ctypes.data_as(POINTER(c_double)), N_STATES)
        return dx

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def random_states(rng, n):
    """Random plant states around both reference trajectories' workspace, any chamber pressure."""
    pose = np.column_stack([
        rng.uniform(-0.05, 0.05, n), rng.uniform(-0.06, 0.06, n), rng.uniform(0.52, 0.70, n),
        np.radians(rng.uniform(-7, 7, (n, 3))),
    ])
    rate = np.column_stack([rng.uniform(-0.1, 0.1, (n, 3)), rng.uniform(-0.3, 0.3, (n, 3))])
    pressures = rng.uniform(-0.2e6, 5.5e6, (n, 12))  # beyond P_r and P_s too
    spool = np.column_stack([rng.uniform(-10, 10, (n, 6)), rng.uniform(-500, 500, (n, 6))])
    friction_speed = rng.uniform(0.0, 0.2, (n, 6))
    return np.hstack([pose, rate, pressures, spool, friction_speed]), rng.uniform(-10, 10, (n, 6))

"""Python models of the plants' physics (SPEC 2.1-2.4 and 3), written from the SPEC.

Modules:

- ``params``: parameter dataclasses loaded from ``plant_fmu/*/model.toml`` (the single table).
- ``stewart_kinematics``: geometry, IK, Jacobian, J_dot, forward kinematics (SPEC 2.1).
- ``stewart_dynamics``: rigid-body dynamics of the top, task and joint space (SPEC 2.2).
- ``stewart_actuator``: valve, flows, chambers, friction, end stops, inverse model (SPEC 2.3, 2.4).
- ``stewart_plant``: the whole hydraulic Stewart plant as one ODE (reference for the C FMU).
- ``arm``: 2-DOF planar arm kinematics and dynamics (SPEC 3).

Units are SI throughout (m, rad, s, kg, N, Pa, V) unless a name says otherwise.
"""

from .params import ArmParams, StewartParams

__all__ = ["ArmParams", "StewartParams"]

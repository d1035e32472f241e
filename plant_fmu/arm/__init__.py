"""The 2-DOF planar arm (docs/models/arm.md): ``model.c`` and ``model.toml`` of the FMU, and in Python
``dynamics`` (kinematics, M, C, v, g, friction, forward and inverse dynamics, energy)."""

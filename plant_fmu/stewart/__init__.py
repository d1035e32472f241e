"""The hydraulic Stewart platform (docs/models/stewart-*.md): ``model.c`` and ``model.toml`` of the FMU,
and in Python ``kinematics`` (IK, FK, J, J_dot), ``dynamics`` (M, C, G of the top, joint
space), ``actuator`` (valve, flows, chambers, friction, end stops, inverse model) and ``ode``
(the whole plant as one ODE, the reference the tests hold the C FMU to).  SI units (m, rad,
s, kg, N, Pa, V) unless a name says otherwise."""

"""A DC motor as a Co-Simulation FMU (FMI 2.0), packaged at install by pythonfmu, a
third-party exporter: ``hil run dc_motor_pid`` puts it in the loop.

Armature current i [A] and speed w [rad/s] of a permanent-magnet motor driven by a voltage V
[V], and its angle theta [rad]:

    L di/dt = V - R i - K w,    J dw/dt = K i - b w,    dtheta/dt = w

with the parameters of the classic DC motor speed example (Control Tutorials for MATLAB and
Simulink): R = 1 Ohm, L = 0.5 H, K = 0.01 V s/rad (= N m/A), J = 0.01 kg m^2, b = 0.1 N m s.
Each communication step is integrated by RK4 in ``substeps`` equal steps.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class DCMotor(Fmi2Slave):
    author = "hil-cosim"
    description = "DC motor: voltage in; speed, current and angle out"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.V = 0.0
        self.w, self.i, self.theta = 0.0, 0.0, 0.0
        self.R, self.L, self.K, self.J, self.b = 1.0, 0.5, 0.01, 0.01, 0.1
        self.substeps = 10
        self.register_variable(Real("V", causality=Fmi2Causality.input, description="armature voltage [V]"))
        for name, text in (("w", "speed [rad/s]"), ("i", "armature current [A]"), ("theta", "angle [rad]")):
            self.register_variable(Real(name, causality=Fmi2Causality.output, description=text))
        for name, text in (("R", "armature resistance [Ohm]"), ("L", "armature inductance [H]"),
                           ("K", "motor constant [V s/rad]"), ("J", "rotor inertia [kg m^2]"),
                           ("b", "viscous friction [N m s]")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                        description=text))
        self.register_variable(Integer("substeps", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, description="RK4 steps per step"))

    def _rates(self, i, w):
        return (self.V - self.R * i - self.K * w) / self.L, (self.K * i - self.b * w) / self.J

    def do_step(self, current_time, step_size):
        h = step_size / self.substeps
        i, w, theta = self.i, self.w, self.theta
        for _ in range(self.substeps):
            a1, b1 = self._rates(i, w)
            a2, b2 = self._rates(i + h / 2 * a1, w + h / 2 * b1)
            a3, b3 = self._rates(i + h / 2 * a2, w + h / 2 * b2)
            a4, b4 = self._rates(i + h * a3, w + h * b3)
            theta += h / 6 * (w + 2 * (w + h / 2 * b1) + 2 * (w + h / 2 * b2) + (w + h * b3))
            i += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            w += h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        self.i, self.w, self.theta = i, w, theta
        return True

"""Reference trajectories: the Stewart platform's sines (Vargas (2021), section 7.1;
docs/models/stewart-control.md#trajectories) and the arm's step, quintic move and
identification excitation (Costa (2016), eqs. (101), (102); docs/models/arm.md#identification).

Each pose coordinate k of X = [p_x, p_y, p_z, alpha, beta, gamma] (m, rad) follows
X_k(t) = A_k sin(2 pi f_k t + phi_k) + offset_k; the joint references q_d, q_d_dot, q_d_dd
follow from inverse kinematics, J and J_dot (q_dd = J X_dd + J_dot X_dot).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from plant_fmu.params import StewartParams
from plant_fmu.stewart.kinematics import leg_kinematics

__all__ = ["REFERENCES", "SIGNAL_KINDS", "StewartSineTrajectory", "TRAJECTORY_1", "TRAJECTORY_2", "quintic_blend",
           "arm_excitation", "arm_reference", "signal_values"]

#: reference kinds of a run config (``reference.kind``) -> the plant kind they drive; the
#: first of each plant is its default ("signals": a user FMU's ``[[reference.signal]]`` tables)
REFERENCES = {"stewart_sine": "stewart", "arm_step": "arm", "arm_quintic": "arm", "arm_excitation": "arm",
              "signals": "channels"}
SIGNAL_KINDS = ("constant", "step", "sine", "table")


def _vec6(name: str, v) -> tuple[float, ...]:
    a = np.broadcast_to(np.asarray(v, dtype=float), (6,))
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class StewartSineTrajectory:
    """One sine per pose coordinate, all in SI: amplitude (m, rad), frequency [Hz],
    phase [rad], offset (m, rad); each a 6-tuple in the order of X."""

    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]
    phase: tuple[float, ...]
    offset: tuple[float, ...]

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _vec6(f.name, getattr(self, f.name)))
        if any(f < 0 for f in self.frequency):
            raise ValueError("frequencies must be >= 0")

    @classmethod
    def from_table(cls, amplitude, frequency, phase, offset) -> "StewartSineTrajectory":
        """Build from a trajectory table (Vargas (2021), Tables 7.1, 7.2): translations in m,
        angles (alpha, beta, gamma) in degrees."""
        scale = np.array([1.0, 1.0, 1.0, math.pi / 180, math.pi / 180, math.pi / 180])
        return cls(
            amplitude=np.asarray(amplitude, float) * scale,
            frequency=frequency,
            phase=phase,
            offset=np.asarray(offset, float) * scale,
        )

    def pose(self, t):
        """(X, X_dot, X_dd) at time(s) t [s]: shape (6,) for scalar t, (n, 6) for t of shape (n,)."""
        t = np.asarray(t, dtype=float)
        A = np.asarray(self.amplitude)
        w = 2.0 * math.pi * np.asarray(self.frequency)
        arg = t[..., None] * w + np.asarray(self.phase)
        s, c = np.sin(arg), np.cos(arg)
        X = A * s + np.asarray(self.offset)
        X_dot = A * w * c
        X_dd = -A * w * w * s
        return X, X_dot, X_dd

    def legs(self, t, p: StewartParams):
        """(q_d, q_d_dot, q_d_dd) [m, m/s, m/s^2] at time(s) t: IK, J X_dot, J X_dd + J_dot X_dot."""
        X, X_dot, X_dd = self.pose(t)
        q, q_dot, J, J_dot = leg_kinematics(X, X_dot, p)
        q_dd = (J @ X_dd[..., :, None] + J_dot @ X_dot[..., :, None])[..., 0]
        return q, q_dot, q_dd


_PI = math.pi

#: Trajectory 1 of Vargas (2021), section 7.1 (table angles in degrees, converted to rad).
TRAJECTORY_1 = StewartSineTrajectory.from_table(
    amplitude=[0.04, 0.02, 0.08, 6.0, 8.0, 1.0],
    frequency=[0.1, 0.01, 0.1, 0.12, 0.2, 0.06],
    phase=[_PI / 1.1, _PI / 3, -_PI / 4, -_PI / 8, -_PI / 5, 0.0],
    offset=[0.0, 0.0, 0.6074, 0.0, 0.0, 0.0],
)

#: Trajectory 2 of Vargas (2021), section 7.1 (ship deck; table angles in degrees, converted to rad).
TRAJECTORY_2 = StewartSineTrajectory.from_table(
    amplitude=[0.012, 0.055, 0.13, 0.36, 0.16, 0.085],
    frequency=[0.1576] * 6,
    phase=[-_PI / 2.5, 2.1 * _PI / 3, _PI / 2, -_PI / 2, -3 * _PI / 4, _PI / 2],
    offset=[0.0, 0.007, 0.6, 0.0, -1.42, 0.09],
)


def quintic_blend(t, move_time: float):
    """s(t), s_dot, s_dd of the quintic 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / move_time
    clipped to [0, 1]: from 0 to 1 with zero velocity and acceleration at both ends."""
    tau = np.clip(np.asarray(t, dtype=float) / move_time, 0.0, 1.0)
    inside = (np.asarray(t) > 0) & (np.asarray(t) < move_time)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    s_dot = np.where(inside, 30 * tau**2 * (1 - tau) ** 2 / move_time, 0.0)
    s_dd = np.where(inside, 60 * tau * (1 - tau) * (1 - 2 * tau) / move_time**2, 0.0)
    return s, s_dot, s_dd


#: Costa (2016), Table 2: w1, w2 [rad/s]; per joint the amplitudes (A1, A2 | B1, B2) and the frequency
#: factors (a1, a2 | b1, b2) of its two cosines.
EXCITATION_W = (25.0, 15.0)
EXCITATION_AMPLITUDE = ((0.2, 1.7), (0.6, 1.3))
EXCITATION_FACTOR = ((1.0, 0.019), (0.4, 0.01))


def arm_excitation(t, theta_max: float):
    """(theta, theta_dot, theta_dd), each (n, 2) [rad, rad/s, rad/s^2], of the identification
    excitation (Costa (2016), eqs. (101), (102), Table 2): joint j follows
    sum_k amplitude_jk theta_max / 2 cos(factor_jk w_k t)."""
    t = np.asarray(t, dtype=float)[:, None, None]  # (n, joint, component)
    amp = np.asarray(EXCITATION_AMPLITUDE) * theta_max / 2.0
    rate = np.asarray(EXCITATION_FACTOR) * np.asarray(EXCITATION_W)
    c, s = np.cos(rate * t), np.sin(rate * t)
    return (amp * c).sum(-1), (-amp * rate * s).sum(-1), (-amp * rate**2 * c).sum(-1)


def arm_reference(reference, t):
    """(theta_d, omega_d, alpha_d), each (n, 2), of an arm reference table at times t:
    ``arm_step`` jumps from ``start`` to ``target`` at ``step_time``; ``arm_quintic`` moves
    between them along a quintic polynomial over ``move_time`` starting at t = 0;
    ``arm_excitation`` is :func:`arm_excitation` with ``theta_max``."""
    t = np.asarray(t, dtype=float)
    if reference["kind"] == "arm_excitation":
        return arm_excitation(t, reference["theta_max"])
    start, target = np.asarray(reference["start"], float), np.asarray(reference["target"], float)
    if reference["kind"] == "arm_step":
        s = (t >= reference["step_time"]).astype(float)
        s_dot = s_dd = np.zeros_like(t)
    elif reference["kind"] == "arm_quintic":
        s, s_dot, s_dd = quintic_blend(t, reference["move_time"])
    else:
        raise ValueError(f"not an arm reference: {reference['kind']!r}")
    span = target - start
    return start + s[:, None] * span, s_dot[:, None] * span, s_dd[:, None] * span


def signal_values(signal, t) -> np.ndarray:
    """The values of one ``[[reference.signal]]`` table at times t [s], in its sensor's unit:
    ``constant`` (``value``), ``step`` (``initial`` before ``time``, ``value`` from it on),
    ``sine`` (``offset + amplitude sin(2 pi frequency t + phase)``, frequency in Hz, phase in
    rad), ``table`` (``times`` and ``values``, linear between them, held beyond the ends)."""
    t = np.asarray(t, dtype=float)
    kind = signal["kind"]
    if kind == "constant":
        return np.full(t.shape, float(signal["value"]))
    if kind == "step":
        return np.where(t >= signal["time"], float(signal["value"]), float(signal["initial"]))
    if kind == "sine":
        return signal["offset"] + signal["amplitude"] * np.sin(2 * math.pi * signal["frequency"] * t + signal["phase"])
    if kind == "table":
        return np.interp(t, signal["times"], signal["values"])
    raise ValueError(f"not a signal kind: {kind!r}; one of {', '.join(SIGNAL_KINDS)}")

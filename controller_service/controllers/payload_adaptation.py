"""Online estimate of the Stewart platform's payload mass by the Slotine-Li adaptation law
(Slotine and Li 1988, Vargas (2021)'s reference for its eq. (5.19)), for ``stewart-ct``'s
``payload = "adaptive"`` (docs/results/stewart-beyond.md#payload-adaptation; equation numbers
are those of Vargas (2021)).

The payload is a point mass m_L at the top-frame origin, as the plant's ``payload_mass``:
it adds m_L to the translational block of M (eq. (3.67)) and m_L g to G (eq. (3.66)), and
nothing to the inertias or C.  In eq. (5.19) it is therefore linear, Mbar nu_dot + Cbar nu +
Gbar = (the model without payload) + Y m_L, with the regressor (leg forces per kg, [N/kg] =
[m/s^2])

  Y = J^-T [a_x, a_y, a_z + g, 0, 0, 0]^T,   a = J^-1 (nu_dot - J_dot J^-1 nu)   (eqs. (5.11) .. (5.13))

a being the task-space acceleration of the reference velocity nu.  CT adds Y m_hat to tau_d,
and the estimate follows the Slotine-Li law with projection onto [m_min, m_max]:

  m_hat_dot = -gamma Y^T s,   s = q_dot - nu   (eq. (5.20))

which makes V = s^T Mbar s / 2 + (m_hat - m_L)^2 / (2 gamma) decrease as -s^T K_D s for the
mechanical subsystem (the Lyapunov function of eq. (5.27), with the adaptation term added);
the projection only stops a step that would leave the bounds, which can only lower V.  One
Euler step per tick; the bounds are physical (an empty top, the rig's rating).

The centre of mass is not estimated.  An offset r (top frame) would add the first moments
h = m_L r as three more parameters, through the payload's potential m_L g p_z + g (R h)_z: at
small angles its moments are g [h_y, -h_x, 0] plus terms in the tilt, so h_x and h_y are
excited by gravity alone while h_z is excited only by the tilt (at most 8 deg on Trajectory 1,
sin = 0.14).  Identifiable, then, horizontally; but the plant's payload sits at the top-frame
origin (docs/models/stewart-dynamics.md#gravity: the thesis neglects its own 12.3 mm offset,
eq. (3.66)), so in this plant there is no offset to find, and its three parameters would only
add noise to the mass estimate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PayloadAdaptation", "payload_regressor"]


def payload_regressor(Ji: np.ndarray, accel: np.ndarray, g: float) -> np.ndarray:
    """Y = J^-T [a_x, a_y, a_z + g, 0, 0, 0] [N/kg] (6,): the leg forces per kg of payload at the
    top-frame origin; ``Ji`` = J^-1 (6, 6), ``accel`` the task-space acceleration (6,) [m/s^2]."""
    return Ji[0] * accel[0] + Ji[1] * accel[1] + Ji[2] * (accel[2] + g)


class PayloadAdaptation:
    """The payload estimate m_hat [kg] and its Slotine-Li update with projection (module docstring)."""

    def __init__(self, gain: float, bounds: tuple[float, float], initial: float, period: float):
        self.gain = gain  # gamma [kg s^2/m^2]
        self.low, self.high = bounds  # kg
        self.initial = initial  # kg, within the bounds (stewart_ct checks it)
        self.period = period  # s
        self.reset()

    def reset(self) -> None:
        self.mass = self.initial  # m_hat [kg]

    def update(self, Y: np.ndarray, s: np.ndarray) -> float:
        """One tick of m_hat_dot = -gamma Y^T s (Y [N/kg], s [m/s], both (6,)), projected onto
        the bounds; returns the new m_hat [kg]."""
        step = -self.gain * float(Y @ s) * self.period
        self.mass = min(max(self.mass + step, self.low), self.high)
        return self.mass

"""Composite adaptation (Slotine and Li 1989) of the legs' Stribeck friction levels, and of the
payload beside them, for ``stewart-ct``'s ``friction_compensation = "adaptive"``
(docs/results/stewart-beyond.md#adaptive-friction; equation numbers are those of Vargas (2021)).

**The friction.** The rod friction of eq. (6.3) (the steady curve, tanh-regularised as the
plant's) is linear in its four levels [F_c_pos, F_s_pos, F_c_neg, F_s_neg] [N] once its shape
(v_stribeck, v_stick) is fixed:

  F_a(x_d) = (F_c + (F_s - F_c) e) r = F_c (1 - e) r + F_s e r,  e = exp(-|x_d| / v_stribeck),
  r = tanh(x_d / v_stick),  with the levels of the sign of x_d

so per leg the regressor row is [(1 - e) r, e r, 0, 0] for x_d >= 0 and [0, 0, (1 - e) r, e r]
below (``stribeck_regressor``).  The six cylinders are one design: the legs share the levels.
The shape is the controller's model's (``hil identify stewart`` identifies it); the levels
start at 0.  With ``payload = "adaptive"`` the payload mass m_L joins them, theta = [m_L,
levels], its regressor Y that of payload_adaptation.py.

**Why composite.** The payload law alone cannot tell a missing weight from the friction the
seed's viscous B q_dot misses (its levels differ by direction), and adapting the levels beside
it by the same gradient law (theta_dot = -Gamma Phi^T s) leaves them nearly collinear: over
eight pairs of gains, the estimate of 200 kg after 5 s came no closer than 182-205 kg (README).  The composite
law adds a prediction error from the leg balance the rig measures, and a least-squares gain
that scales each direction by what the motion has shown of it:

  y = F_h - (Mbar0 q_dd + Cbar0 q_dot + Gbar0) = W theta,  W = [Y(q_dd), Phi(q_dot)]   (eq. (5.9))
  theta_hat_dot = -P (Phi_c^T s + W_f^T R (W_f theta_hat - y_f))
  P^-1_dot = -lambda (P^-1 - Gamma^-1) + W_f^T R W_f

with F_h = P1 A_1 - P2 A_2 from the measured pressures, Mbar0, Cbar0, Gbar0 the controller's
model without payload, q_dd the backward difference of q_dot, y_f and W_f both low-passed at
``cutoff`` (the same linear filter on both sides keeps y_f = W_f theta), and Phi_c the control
regressor (Y along the reference motion nu, Phi at q_dot).  For the mechanical subsystem, with
theta~ = theta_hat - theta and y_f = W_f theta, V = s^T Mbar s / 2 + theta~^T P^-1 theta~ / 2 has

  V_dot = -s^T K_D s - theta~^T W_f^T R W_f theta~ / 2 - lambda theta~^T (P^-1 - Gamma^-1) theta~ / 2 <= 0

(Slotine and Li, Applied Nonlinear Control, 9.3): P^-1 forgets towards Gamma^-1, so P stays
between 0 and the gradient gain Gamma.  Euler steps once per tick, then projection onto the
bounds, which can only lower V.
"""

from __future__ import annotations

import math

import numpy as np

from plant_fmu.stewart.actuator import stribeck_friction

__all__ = ["CompositeAdaptation", "stribeck_regressor"]


_UNIT_LEVELS = tuple(np.eye(4))  # column j of Phi: the curve with level j at 1 N, the others at 0


def stribeck_regressor(q_dot: np.ndarray, v_stribeck: float, v_stick: float) -> np.ndarray:
    """Phi (6, 4): the friction F_a [N] of each leg per unit of the levels [F_c_pos, F_s_pos,
    F_c_neg, F_s_neg], at leg velocities ``q_dot`` (6,) [m/s] (module docstring): the steady
    curve of ``plant_fmu.stewart.actuator.stribeck_friction`` at unit levels, column by column,
    since it is linear in them."""
    v = np.asarray(q_dot, dtype=float)[:, None]
    return stribeck_friction(v, np.abs(v), _UNIT_LEVELS, v_stribeck, v_stick)


class CompositeAdaptation:
    """theta_hat ([m_L [kg]] + 4 friction levels [N]) and its composite update (module docstring)."""

    def __init__(self, gains, low, high, initial, *, forgetting: float, weight: float, cutoff: float,
                 period: float):
        self.gains = np.asarray(gains, dtype=float)  # Gamma's diagonal: [kg s^2/m^2] for m_L, [N/m] for the levels
        self.low, self.high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        self.initial = np.asarray(initial, dtype=float)
        self.forgetting = forgetting  # lambda [1/s]
        self.weight = weight  # R [m/(N s)] times identity
        self.period = period  # s
        self._filter = math.exp(-cutoff * period)  # y_f, W_f: first-order low-pass at cutoff [rad/s]
        self.reset()

    def reset(self) -> None:
        self.theta = self.initial.copy()
        self._prior = np.diag(1.0 / self.gains)  # Gamma^-1
        self.information = self._prior.copy()  # P^-1
        self._y = np.zeros(6)
        self._W = np.zeros((6, len(self.theta)))

    def update(self, control: np.ndarray, s: np.ndarray, W: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One tick: ``control`` Phi_c (6, n) and ``s`` [m/s] of the tracking term, ``W`` (6, n)
        and ``y`` [N] (6,) of this tick's leg balance (unfiltered); returns the new theta_hat."""
        a, h = self._filter, self.period
        self._W = a * self._W + (1.0 - a) * W
        self._y = a * self._y + (1.0 - a) * y
        W_f, R = self._W, self.weight
        error = W_f @ self.theta - self._y
        self.information += h * (self.forgetting * (self._prior - self.information) + R * (W_f.T @ W_f))
        step = np.linalg.solve(self.information, control.T @ s + R * (W_f.T @ error))
        self.theta = np.clip(self.theta - h * step, self.low, self.high)
        return self.theta

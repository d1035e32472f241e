"""Least-squares identification of the 2-DOF arm (Costa (2016), eqs. (34) .. (45), eq. (43)
corrected; docs/models/arm.md#identification).

The inverse dynamics is linear in v = [m1, m2, c1, v1, c2, v2] (eqs. (40), (41)): tau = W v
with the 2 x 6 regressor W(theta, theta_dot, theta_dd) of eqs. (42), (43) (corrected: a minus
before l1 l2 (2 th1_d th2_d + th2_d^2) s2 in w12, and sgn(theta1_d) in w13).  The rows of
every sample are stacked (eq. (44)) and solved by least squares (eq. (45)); the residual
variance (eq. (37)), the covariance (eq. (38)) and the relative standard deviation sigma%
(eq. (39)) follow.

From measured signals (:func:`equations`):

- The velocity (noisy tachometer) and the angle (encoder) are low-passed by a zero-phase
  Butterworth filter F (order 4, ``cutoff_hz``, :func:`scipy.signal.sosfiltfilt`): the
  excitation lies below 4 Hz, the noise is white up to 500 Hz.
- The torque command tau_k is held over [t_k, t_k+1) (zero-order hold), so it pairs with the
  mean acceleration over that interval, (omega_k+1 - omega_k) / dt, and with angle and velocity
  at the interval's middle (the means of both ends).
- Both sides of tau = W v are then filtered by the same F ("parallel filtering"; F is linear,
  so F(tau) = F(W) v still holds).  Without it the friction's jump at every velocity reversal
  is in tau but smoothed out of the filtered acceleration, and c2 comes out 12 % low even from
  noise-free data (measured on the excitation run of ``hil_configs/arm_identification.toml``).
- Equations of a joint whose filtered velocity is below ``omega_min`` in magnitude are dropped:
  near a reversal the joint sticks, and sgn(theta_dot) there does not describe the friction.
- ``skip`` seconds at both ends are dropped (the start-up and the filters' edges).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import butter, sosfiltfilt

from plant_fmu.params import ArmParams

__all__ = ["PARAMETERS", "SEED_ESTIMATE", "ArmEstimate", "equations", "identify", "least_squares", "regressor", "true_values"]

PARAMETERS = ("m1", "m2", "c1", "v1", "c2", "v2")  # eq. (41); kg, kg, N m, N m s, N m, N m s

#: Costa (2016)'s identification (Tables 3, 4): parameter -> (value, sigma %).
SEED_ESTIMATE = {"m1": (0.2504, 0.0653), "c1": (0.9785, 0.2602), "v1": (1.0034, 0.0455),
                 "m2": (0.2498, 0.0291), "c2": (0.9869, 0.2611), "v2": (1.0018, 0.0385)}


def regressor(theta, omega, alpha, l1: float, l2: float, a_g: float) -> np.ndarray:
    """W (n, 2, 6) of eqs. (42), (43) (corrected) at angles theta [rad], velocities omega
    [rad/s] and accelerations alpha [rad/s^2], each (n, 2): row j gives tau_j [N m]."""
    t1, t2 = theta[:, 0], theta[:, 1]
    w1, w2 = omega[:, 0], omega[:, 1]
    a1, a2 = alpha[:, 0], alpha[:, 1]
    c1, c2, s2, c12 = np.cos(t1), np.cos(t2), np.sin(t2), np.cos(t1 + t2)
    zero = np.zeros_like(t1)
    w11 = l1**2 * a1 + a_g * l1 * c1
    w12 = ((l1**2 + l2**2 + 2 * l1 * l2 * c2) * a1 + (l2**2 + l1 * l2 * c2) * a2
           - l1 * l2 * (2 * w1 * w2 + w2**2) * s2 + a_g * l1 * c1 + a_g * l2 * c12)
    w22 = (l2**2 + l1 * l2 * c2) * a1 + l2**2 * a2 + l1 * l2 * w1**2 * s2 + a_g * l2 * c12
    row1 = [w11, w12, np.sign(w1), w1, zero, zero]
    row2 = [zero, w22, zero, zero, np.sign(w2), w2]
    return np.stack([np.stack(row1, -1), np.stack(row2, -1)], axis=1)


@dataclasses.dataclass(frozen=True)
class ArmEstimate:
    """Least-squares estimate of PARAMETERS with the statistics of eqs. (37) .. (39).

    ``white_covariance`` is eq. (38), sigma^2 (W^T W)^-1: right for independent residuals.  The
    residuals of filtered equations are correlated over about the filter's response time, so
    eq. (38) understates the spread (by 4-10x here, measured against repeated noisy runs);
    ``covariance`` is the Newey-West (Bartlett kernel) estimate that allows for it."""

    value: np.ndarray  # (6,) in the units of PARAMETERS
    covariance: np.ndarray  # (6, 6), Newey-West
    white_covariance: np.ndarray  # (6, 6), eq. (38)
    residual_variance: float  # sigma^2 of eq. (37) [N^2 m^2]
    rows: int  # stacked equations used
    dropped_rows: int  # equations not used (slow joint, run edges)
    condition_number: float  # of the stacked W (2-norm)
    lags: int  # Newey-West bandwidth [samples]

    @property
    def sigma_percent(self) -> np.ndarray:
        """Eq. (39) with the Newey-West covariance: 100 sigma_i / |v_i|."""
        return 100.0 * np.sqrt(np.diag(self.covariance)) / np.abs(self.value)

    @property
    def white_sigma_percent(self) -> np.ndarray:
        """Eq. (39) with eq. (38) as printed in the thesis."""
        return 100.0 * np.sqrt(np.diag(self.white_covariance)) / np.abs(self.value)

    def as_dict(self) -> dict:
        return {
            **{name: {"value": float(v), "sigma_percent": float(s), "white_sigma_percent": float(w)}
               for name, v, s, w in zip(PARAMETERS, self.value, self.sigma_percent, self.white_sigma_percent)},
            "residual_variance": self.residual_variance, "covariance": self.covariance.tolist(),
            "white_covariance": self.white_covariance.tolist(), "rows": self.rows,
            "dropped_rows": self.dropped_rows, "condition_number": self.condition_number, "lags": self.lags,
        }


def least_squares(W: np.ndarray, tau: np.ndarray, keep: np.ndarray | None = None, lags: int = 0) -> ArmEstimate:
    """Solve the stacked W v = tau (eqs. (44), (45)) for v.  W (n, 2, 6), tau (n, 2) [N m] with the
    samples in time order; ``keep`` (n, 2) selects the equations to use (default all);
    ``lags``: Newey-West bandwidth in samples (0: the covariance is eq. (38)'s)."""
    keep = np.ones(tau.shape, dtype=bool) if keep is None else keep
    A, b = W[keep], tau[keep]
    v, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ v
    variance = float(r @ r / (len(b) - len(v)))  # eq. (37)
    bread = np.linalg.inv(A.T @ A)
    score = np.einsum("tjp,tj->tp", W, np.where(keep, tau - W @ v, 0.0))  # per sample: sum_j w_j r_j
    meat = score.T @ score
    for lag in range(1, lags + 1):
        g = score[lag:].T @ score[:-lag]
        meat += (1.0 - lag / (lags + 1.0)) * (g + g.T)
    dof = len(b) / (len(b) - len(v))
    return ArmEstimate(value=v, covariance=dof * bread @ meat @ bread, white_covariance=variance * bread,
                       residual_variance=variance, rows=int(len(b)), dropped_rows=int(keep.size - keep.sum()),
                       condition_number=float(np.linalg.cond(A)), lags=int(lags))


def equations(time, theta, omega, torque, p: ArmParams, *, cutoff_hz: float = 15.0, omega_min: float = 0.05,
              skip: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(W (n, 2, 6), tau (n, 2), keep (n, 2)) of the zero-order-hold intervals of a run, both
    sides filtered (see the module docstring).  time (n + 1,) [s] equally spaced; theta [rad],
    omega [rad/s] as measured and torque [N m] as commanded (torque_k held over [t_k, t_k+1)),
    each (n + 1, 2); the lengths l1, l2 and a_g from ``p``."""
    time = np.asarray(time, float)
    dt = float(np.median(np.diff(time)))
    sos = butter(4, cutoff_hz, fs=1.0 / dt, output="sos")
    th = sosfiltfilt(sos, np.asarray(theta, float), axis=0)
    w = sosfiltfilt(sos, np.asarray(omega, float), axis=0)
    w_mid = 0.5 * (w[1:] + w[:-1])
    W = regressor(0.5 * (th[1:] + th[:-1]), w_mid, np.diff(w, axis=0) / dt, p.l1, p.l2, p.a_g)
    tau = np.asarray(torque, float)[:-1]
    t_mid = 0.5 * (time[1:] + time[:-1])
    inside = (t_mid >= time[0] + skip) & (t_mid <= time[-1] - skip)
    keep = (np.abs(w_mid) >= omega_min) & inside[:, None]
    return sosfiltfilt(sos, W, axis=0), sosfiltfilt(sos, tau, axis=0), keep


def identify(time, theta, omega, torque, p: ArmParams, *, cutoff_hz: float = 15.0, omega_min: float = 0.05,
             skip: float = 0.2) -> ArmEstimate:
    """The estimate from one run's measured signals (arguments as :func:`equations`), with a
    Newey-West bandwidth of three periods of the filter's cutoff."""
    W, tau, keep = equations(time, theta, omega, torque, p, cutoff_hz=cutoff_hz, omega_min=omega_min, skip=skip)
    dt = float(np.median(np.diff(np.asarray(time, float))))
    return least_squares(W, tau, keep, lags=round(3.0 / (cutoff_hz * dt)))


def true_values(p: ArmParams) -> np.ndarray:
    """PARAMETERS of an ArmParams (the FMU's parameter values)."""
    return np.array([p.m1, p.m2, p.c_coulomb[0], p.v_viscous[0], p.c_coulomb[1], p.v_viscous[1]], float)

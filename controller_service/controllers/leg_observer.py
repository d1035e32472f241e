"""A model-based observer of the Stewart legs: an extended Kalman filter on each leg's
hydraulic and mechanical model, for ``stewart-ct``'s ``velocity_estimator = "observer"``.

Per leg, state z = [L, v, P1, P2, d]: leg length [m], leg (rod) velocity [m/s], chamber
pressures [Pa], and d [m/s^2], the leg acceleration the model does not explain (friction, an
unknown payload, sensor offsets).  Over one tick h, semi-implicit Euler (the velocity first,
so that the oil-column mode near 80 Hz stays stable at h = 1 ms):

  v'  = v + h (a + d),  a = [Mbar^-1 (F_h - Cbar q_dot - Gbar)]_i,  F_h = P1 A_1 - P2 A_2
                                                          (S-5.14 without F_a; S-4.18)
  L'  = L + h v'
  P1' = P1 + h beta_c / V1(L) (q1(u_e, P1, v') - A_1 v')   (S-4.12, S-4.14, S-4.16)
  P2' = P2 + h beta_c / V2(L) (q2(u_e, P2, v') + A_2 v')   (S-4.13, S-4.15, S-4.17)
  d'  = d + w_d                                            (a random walk)

Mbar^-1 and Cbar q_dot + Gbar come from the controller's model at the tick's pose
(:meth:`LegObserver.dynamics`); the six legs are propagated together through Mbar^-1, the
covariance leg by leg with its diagonal.  q1, q2 are the valve flows of S-4.9, S-4.10 with
the velocity-dependent c_i (S-6.11 .. S-6.14), branching on the sign of u_e as the plant does
(SPEC 7); u_e is the dead-zoned voltage (S-4.3.7) the rig applied over the tick: the
controller's own command through a replica of the rig's command chain (100 rad/s filter,
saturation, DAC; ``rig.io``).

Why both halves.  The chambers integrate A v: a velocity error of 1 mm/s moves P1 by about 4
kPa per tick at mid-stroke, so the pressures carry the velocity with little lag.  But the
seed's flow law makes q1 grow with |v| as fast as A_1 v does once |u| exceeds about 1.6 V,
and then two velocities explain the same pressures; the mechanical half (the force the
pressures make accelerates the leg) keeps the estimate on the right one, and it removes the
lag that would otherwise close a loop through CT's h_hat (a velocity error there is a
force-rate error of 2.9 MN/m times it).

Measurements: the raw ADC readings of L, P1, P2 (``raw_volts``, nominal calibration), not the
rig's filtered values, whose 100 rad/s filters lag 10 ms.

**Noise model** (the ``ObserverNoise`` fields; defaults for the ``microlabbox`` preset):
- ``position`` 32 um rms: the preset's 30 um white noise and the 36.6 um ADC step
  (lsb / sqrt 12 = 10.6 um), added in quadrature.
- ``pressure`` 10 kPa rms: the preset's 0.1 bar white noise (the 1.2 kPa ADC step adds 0.4 %).
  The static sensor offsets (up to +-0.5 bar) are not noise: in the chamber equations a
  constant offset is a pressure level, seen only through the orifice roots (under 1 % of a
  flow); in the force it is a constant, which d takes up.
- ``flow`` [m^3/s]: the rms flow-model error of each chamber per tick.
- ``flow_speed`` [m/s]: the rms error of the rod speed the c_i are taken at; times the flow
  law's slope it adds to the flow noise, so that the pressures are trusted less for v where
  that slope rivals A (above).
- ``disturbance`` [m/s^2 per tick]: the rms change of d over one tick.
The filter runs in mm, mm/s, bar, bar and m/s^2 so that its covariance is well scaled, with
the linearised F of the step (the flows' partials in P and v included) and sequential scalar
updates (the three readings are independent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller_service.controllers.base import Rig
from controller_service.models.params import FlowModel, StewartParams
from controller_service.models.stewart_actuator import chamber_volumes, dead_zone, flow_coefficients, signed_root
from io_bridge.sensors import make_io

__all__ = ["LegObserver", "ObserverNoise"]

_SCALE = np.array([1e-3, 1e-3, 1e5, 1e5, 1.0])  # filter units: mm, mm/s, bar, bar, m/s^2
_MEASURED = (0, 2, 3)  # L, P1, P2: rows of the raw readings
_LEGS = np.arange(6)


@dataclass(frozen=True)
class ObserverNoise:
    """The observer's noise model (module docstring), SI units."""

    position: float = 32e-6  # m rms, one raw leg-length reading
    pressure: float = 1.0e4  # Pa rms, one raw pressure reading
    flow: float = 5e-7  # m^3/s rms per tick, flow-model error of a chamber
    flow_speed: float = 0.005  # m/s rms, error of the rod speed the c_i are taken at
    disturbance: float = 1.0  # m/s^2 rms change of d per tick


def _root_slope(dp, dp_laminar):
    """d/d(dp) of ``signed_root``: (dp^2/2 + dl^2) / (dp^2 + dl^2)^(5/4) [Pa^-0.5]."""
    r2 = dp * dp + dp_laminar * dp_laminar
    return (0.5 * dp * dp + dp_laminar * dp_laminar) / (r2 * np.sqrt(np.sqrt(r2)))


class LegObserver:
    """Extended Kalman filter of the six legs' [L, v, P1, P2, d] (module docstring).

    Each tick: :meth:`estimate` with the tick's raw ADC volts; then :meth:`dynamics` with the
    model at the tick's pose (when the controller has one) and :meth:`applied` with the
    command the controller sends."""

    def __init__(self, model: StewartParams, rig: Rig, noise: ObserverNoise = ObserverNoise()):
        self.model = p = model
        self.noise = noise
        self.h = rig.period
        self._io = make_io("stewart", rig.io, params=p, dt=self.h)  # the rig's calibration and command chain
        self._R = (np.array([noise.position, 0.0, noise.pressure, noise.pressure, 0.0]) / _SCALE) ** 2
        if p.flow_model == FlowModel.CONSTANT:
            self._c_slope, self._c_vsat = np.zeros(4), np.zeros(4)
        else:
            self._c_slope, self._c_vsat = np.asarray(p.c_slope), np.asarray(p.c_vsat)
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next reading starts the filter at rest."""
        self._io.reset(np.full(6, 0.5 * (self.model.l_min + self.model.l_max)))  # command filter at 0 V
        self.z = None  # (6, 5) SI
        self.cov = None  # (6, 5, 5) in filter units
        self._u_e = np.zeros(6)
        self._mass_inverse = None  # Mbar^-1 [1/kg] (6, 6)
        self._load = np.zeros(6)  # Cbar q_dot + Gbar [N]

    def dynamics(self, mass_inverse: np.ndarray, load: np.ndarray) -> None:
        """The controller's model at this tick's pose: Mbar^-1 [1/kg] (6, 6) and the leg forces
        Cbar q_dot + Gbar [N] (6,) that the next prediction uses."""
        self._mass_inverse, self._load = mass_inverse, load

    def applied(self, volts) -> None:
        """The controller's command of this tick: the dead-zoned voltage the rig will apply
        over the next tick (its command filter, saturation and DAC)."""
        self._u_e = dead_zone(self._io.actuate(volts), self.model)

    def estimate(self, raw_volts) -> np.ndarray | None:
        """[L, v, P1, P2, d] of each leg (6, 5) after the tick's raw ADC readings (18,) [V];
        None when a reading is not finite (the state is then only predicted)."""
        y = self._io.engineering_units(raw_volts).reshape(3, 6).T  # (6, 3): L, P1, P2
        finite = bool(np.isfinite(y).all())
        if self.z is None:
            if not finite:
                return None
            self.z = np.column_stack((y[:, 0], np.zeros(6), y[:, 1], y[:, 2], np.zeros(6)))
            self.cov = np.zeros((6, 5, 5))
            self.cov[:, _LEGS[:5], _LEGS[:5]] = self._R + np.array([0.0, 100.0, 0.0, 0.0, 100.0])  # 10 mm/s, 10 m/s^2
            return self.z.copy()
        self._predict()
        if not finite:
            return None
        self._update(y)
        return self.z.copy()

    # ------------------------------------------------------------------ the filter

    def _predict(self) -> None:
        p, h, u_e, noise = self.model, self.h, self._u_e, self.noise
        L, v, P1, P2, dist = self.z.T
        # mechanics: v' = v + h (Mbar^-1 (F_h - load) + d)
        if self._mass_inverse is None:  # no pose yet: the legs hold (d carries the rest)
            m_inv, accel = np.zeros(6), dist.copy()
        else:
            m_inv = np.diag(self._mass_inverse)
            accel = self._mass_inverse @ (p.A_1 * P1 - p.A_2 * P2 - self._load) + dist
        v_new = v + h * accel
        # chambers at v' (S-4.9 .. S-4.17)
        V1, V2 = chamber_volumes(L - p.l_min, p)
        c = flow_coefficients(v_new, p)  # (6, 4)
        pos = u_e >= 0.0
        k1 = np.where(pos, 0, 1)
        k2 = k1 + 2
        d1 = np.where(pos, p.P_s - P1, P1 - p.P_r)  # q1 = c u_e root(d1)
        d2 = np.where(pos, P2 - p.P_r, p.P_s - P2)  # q2 = -c u_e root(d2)
        c1, c2 = c[_LEGS, k1], c[_LEGS, k2]
        r1, r2 = signed_root(d1, p.dp_laminar), signed_root(d2, p.dp_laminar)
        q1, q2 = c1 * u_e * r1, -c2 * u_e * r2
        b1, b2 = p.beta_c / V1, p.beta_c / V2
        P1_d, P2_d = b1 * (q1 - p.A_1 * v_new), b2 * (q2 + p.A_2 * v_new)
        self.z = np.column_stack((L + h * v_new, v_new, P1 + h * P1_d, P2 + h * P2_d, dist))
        # partials of the flows: dc/dv = c_slope sgn(v) below c_vsat
        speed, sgn = np.abs(v_new), np.sign(v_new)
        slope1, slope2 = self._c_slope[k1] * np.abs(u_e * r1), self._c_slope[k2] * np.abs(u_e * r2)
        dq1_dv = np.where(speed < self._c_vsat[k1], self._c_slope[k1], 0.0) * sgn * u_e * r1
        dq2_dv = -np.where(speed < self._c_vsat[k2], self._c_slope[k2], 0.0) * sgn * u_e * r2
        dq1_dP1 = -c1 * np.abs(u_e) * _root_slope(d1, p.dp_laminar)
        dq2_dP2 = -c2 * np.abs(u_e) * _root_slope(d2, p.dp_laminar)
        # F = (chambers at v') o (mechanics), in filter units: F_s[i, j] = F[i, j] scale_j / scale_i
        mech = np.zeros((6, 5, 5))
        mech[:, _LEGS[:5], _LEGS[:5]] = 1.0
        mech[:, 1, 2] = h * m_inv * p.A_1 * (1e5 / 1e-3)
        mech[:, 1, 3] = -h * m_inv * p.A_2 * (1e5 / 1e-3)
        mech[:, 1, 4] = h / 1e-3
        hyd = np.zeros((6, 5, 5))
        hyd[:, _LEGS[:5], _LEGS[:5]] = 1.0
        hyd[:, 0, 1] = h
        hyd[:, 2, 0] = -h * p.A_1 / V1 * P1_d * (1e-3 / 1e5)  # d(beta/V1)/dL = -beta A_1 / V1^2
        hyd[:, 2, 1] = h * b1 * (dq1_dv - p.A_1) * (1e-3 / 1e5)
        hyd[:, 2, 2] = 1.0 + h * b1 * dq1_dP1
        hyd[:, 3, 0] = h * p.A_2 / V2 * P2_d * (1e-3 / 1e5)  # d(beta/V2)/dL = +beta A_2 / V2^2
        hyd[:, 3, 1] = h * b2 * (dq2_dv + p.A_2) * (1e-3 / 1e5)
        hyd[:, 3, 3] = 1.0 + h * b2 * dq2_dP2
        F = hyd @ mech
        cov = F @ self.cov @ F.transpose(0, 2, 1)
        # process noise: flows (with the c_i law's slope times its speed error), and d
        w1 = noise.flow**2 + (slope1 * noise.flow_speed) ** 2
        w2 = noise.flow**2 + (slope2 * noise.flow_speed) ** 2
        cov[:, 2, 2] += (b1 * h / 1e5) ** 2 * w1
        cov[:, 3, 3] += (b2 * h / 1e5) ** 2 * w2
        cov[:, 4, 4] += noise.disturbance**2
        self.cov = cov

    def _update(self, y: np.ndarray) -> None:
        zs = self.z / _SCALE
        cov = self.cov
        for col, j in enumerate(_MEASURED):
            innovation = y[:, col] / _SCALE[j] - zs[:, j]
            gain = cov[:, :, j] / (cov[:, j, j] + self._R[j])[:, None]  # (6, 5)
            zs += gain * innovation[:, None]
            cov = cov - gain[:, :, None] * cov[:, j, None, :]
        self.cov = 0.5 * (cov + cov.transpose(0, 2, 1))
        self.z = zs * _SCALE

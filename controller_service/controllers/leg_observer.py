"""A model-based observer of the Stewart legs: an extended Kalman filter on each leg's
hydraulic and mechanical model, for ``stewart-ct``'s ``velocity_estimator = "observer"``
(docs/results/stewart-beyond.md#observer; equation numbers are those of Vargas (2021)).

Per leg, state z = [L, v, P1, P2, d]: leg length [m], leg (rod) velocity [m/s], chamber
pressures [Pa], and d [m/s^2], the leg acceleration the model does not explain (friction, an
unknown payload, sensor offsets).  Over one tick h, semi-implicit Euler (the velocity first,
so that the oil-column mode near 80 Hz stays stable at h = 1 ms):

  v'  = v + h (a + d),  a = [Mbar^-1 (F_h - Cbar q_dot - Gbar)]_i,  F_h = P1 A_1 - P2 A_2
                                                          (eq. (5.14) without F_a; eq. (4.18))
  L'  = L + h v'
  P1' = P1 + h beta_c / V1(L) (q1(u_e, P1, v') - A_1 v')   (eqs. (4.12), (4.14), (4.16))
  P2' = P2 + h beta_c / V2(L) (q2(u_e, P2, v') + A_2 v')   (eqs. (4.13), (4.15), (4.17))
  d'  = d + w_d                                            (a random walk)

Mbar^-1 and Cbar q_dot + Gbar come from the controller's nominal model at the tick's pose
(:meth:`LegObserver.dynamics`; a payload estimate is not fed back, ``stewart_ct`` says why);
the six legs are propagated together through Mbar^-1, the covariance leg by leg with its
diagonal.  q1, q2 are the valve flows of eqs. (4.9), (4.10) with the velocity-dependent c_i
(eqs. (6.11) .. (6.14)), branching on the sign of u_e as the plant does (not on the rod
velocity as the thesis' inverse model); u_e is the dead-zoned voltage (section 4.3.7) the rig
applied over the tick: the controller's own command through a replica of the rig's command
chain (100 rad/s filter, saturation, DAC; ``rig.io``), taken to act over [t_k, t_k + h) as in
lockstep.  (In realtime
the rig applies the answer to tick k - 1 at tick k; the replica is then a tick early.)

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
the linearised F of the step (the flows' partials in P and v included) and one update with
the three readings of each leg (independent: R is diagonal).

**Tuning.** ``position`` and ``pressure`` are the preset's noise, not tuned.  ``flow``,
``flow_speed`` and ``disturbance`` were tuned once, on 20 s of CT on Trajectory 1 with
MicroLabBox I/O (``io.seed`` 1): joints RMSE 0.76 mm there and 0.71 mm on Trajectory 2, leg
velocity error 2.2 and 1.8 mm/s rms.  Multiplying or dividing any one of them by about 3
moves the joints RMSE by at most +-10 %; the sensor offsets of ``io.seed`` 2..4 give
0.71-0.74 mm (Trajectory 1) and 0.64-0.67 mm (Trajectory 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import sqrt

import numpy as np

from controller_service.controllers.base import Rig
from plant_fmu.params import FlowModel, StewartParams
from plant_fmu.stewart.actuator import dead_zone
from controller_service.microlabbox.rigs import make_io

__all__ = ["LegObserver", "ObserverNoise"]

_SCALE = np.array([1e-3, 1e-3, 1e5, 1e5, 1.0])  # filter units: mm, mm/s, bar, bar, m/s^2
_MEASURED = [0, 2, 3]  # L, P1, P2: the states read
# the entries of F off the identity, in the order predict lists them; the states with process noise
_F_ROWS = [0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3]
_F_COLS = [1, 2, 3, 4, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1, 2, 3, 4]
_NOISY = [2, 3, 4]


@dataclass(frozen=True)
class ObserverNoise:
    """The observer's noise model (module docstring), SI units."""

    position: float = 32e-6  # m rms, one raw leg-length reading
    pressure: float = 1.0e4  # Pa rms, one raw pressure reading
    flow: float = 5e-7  # m^3/s rms per tick, flow-model error of a chamber
    flow_speed: float = 0.005  # m/s rms, error of the rod speed the c_i are taken at
    disturbance: float = 1.0  # m/s^2 rms change of d per tick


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
        self._R_measured = np.diag(self._R[list(_MEASURED)])
        if p.flow_model == FlowModel.CONSTANT:  # c_i = c_slope_i min(|v|, c_vsat_i) + c_zero_i
            self._c_slope, self._c_vsat, self._c_zero = (0.0,) * 4, (0.0,) * 4, tuple(p.c_const)
        else:
            self._c_slope, self._c_vsat, self._c_zero = tuple(p.c_slope), tuple(p.c_vsat), tuple(p.c_zero)
        self._F_identity = np.tile(np.eye(5), (6, 1, 1))
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next reading starts the filter at rest."""
        self._io.reset_command(0.0)
        self.z = None  # (6, 5) SI
        self.cov = None  # (6, 5, 5) in filter units
        self._u_e = [0.0] * 6
        self._mass_inverse = None  # Mbar^-1 [1/kg] (6, 6)
        self._load = np.zeros(6)  # Cbar q_dot + Gbar [N]

    def dynamics(self, mass_inverse: np.ndarray, load: np.ndarray) -> None:
        """The controller's model at this tick's pose: Mbar^-1 [1/kg] (6, 6) and the leg forces
        Cbar q_dot + Gbar [N] (6,) that the next prediction uses."""
        self._mass_inverse, self._load = mass_inverse, load

    def applied(self, volts) -> None:
        """The controller's command of this tick: the dead-zoned voltage the rig will apply
        over the next tick (its command filter, saturation and DAC)."""
        self._u_e = dead_zone(self._io.actuate(volts), self.model).tolist()

    def estimate(self, raw_volts) -> np.ndarray | None:
        """[L, v, P1, P2, d] of each leg (6, 5) after the tick's raw ADC readings (18,) [V];
        None when a reading is not finite (the state is then only predicted)."""
        y = self._io.engineering_units(raw_volts).reshape(3, 6).T  # (6, 3): L, P1, P2
        finite = bool(np.isfinite(y).all())
        if self.z is None:
            if not finite:
                return None
            self.z = np.column_stack((y[:, 0], np.zeros(6), y[:, 1], y[:, 2], np.zeros(6)))
            self.cov = self._F_identity * (self._R + np.array([0.0, 100.0, 0.0, 0.0, 100.0]))  # v 10 mm/s, d 10 m/s^2
            return self.z.copy()
        self.predict()
        if not finite:
            return None
        self.update(y)
        return self.z.copy()

    # ------------------------------------------------------------------ the filter

    def predict(self) -> None:
        """One tick of the process model and its covariance: F cov F^T + Q.  The six legs'
        flows and partials run on Python floats (numpy's per-call overhead dominates on six
        numbers); a test checks them against ``stewart_actuator.pressure_rates`` and a
        numerical Jacobian."""
        p, h = self.model, self.h
        z = self.z
        dist = z[:, 4]
        if self._mass_inverse is None:  # no pose yet: the legs hold (d carries the rest)
            m_inv, accel = [0.0] * 6, dist
        else:  # mechanics: v' = v + h (Mbar^-1 (F_h - load) + d)
            m_inv = np.diag(self._mass_inverse).tolist()
            accel = self._mass_inverse @ (p.A_1 * z[:, 2] - p.A_2 * z[:, 3] - self._load) + dist
        v_new = (z[:, 1] + h * accel).tolist()
        A1, A2, Ps, Pr, dl2, beta, l_min, c = p.A_1, p.A_2, p.P_s, p.P_r, p.dp_laminar**2, p.beta_c, p.l_min, p.c
        slope, vsat, zero = self._c_slope, self._c_vsat, self._c_zero
        q_flow2, speed_noise, w_d = self.noise.flow**2, self.noise.flow_speed, self.noise.disturbance
        rows, entries, q = [], [], []
        for i, (L, _, P1, P2, d) in enumerate(z.tolist()):
            v, u = v_new[i], self._u_e[i]
            # chambers at v' (eqs. (4.9) .. (4.17)): q1 = c_a u root(d1), q2 = -c_b u root(d2)
            if u >= 0.0:
                ka, kb, d1, d2 = 0, 2, Ps - P1, P2 - Pr
            else:
                ka, kb, d1, d2 = 1, 3, P1 - Pr, Ps - P2
            speed = -v if v < 0.0 else v
            c_a = slope[ka] * min(speed, vsat[ka]) + zero[ka]  # eqs. (6.11) .. (6.14)
            c_b = slope[kb] * min(speed, vsat[kb]) + zero[kb]
            e1, e2 = sqrt(sqrt(d1 * d1 + dl2)), sqrt(sqrt(d2 * d2 + dl2))
            r1, r2 = d1 / e1, d2 / e2  # signed_root
            q1, q2 = c_a * u * r1, -c_b * u * r2
            x = L - l_min
            b1, b2 = beta / (p.V_10 + x * A1), beta / (p.V_20 + (c - x) * A2)  # eqs. (4.14), (4.15)
            P1_d, P2_d = b1 * (q1 - A1 * v), b2 * (q2 + A2 * v)
            rows.append((L + h * v, v, P1 + h * P1_d, P2 + h * P2_d, d))
            # partials: dc/dv = c_slope sgn(v) below c_vsat; d root/d dp = (dp^2/2 + dl^2) / e^5
            sgn = (v > 0.0) - (v < 0.0)
            dq1_dv = (slope[ka] if speed < vsat[ka] else 0.0) * sgn * u * r1
            dq2_dv = -(slope[kb] if speed < vsat[kb] else 0.0) * sgn * u * r2
            abs_u = -u if u < 0.0 else u
            dq1_dP1 = -c_a * abs_u * (0.5 * d1 * d1 + dl2) / e1**5
            dq2_dP2 = -c_b * abs_u * (0.5 * d2 * d2 + dl2) / e2**5
            # F = (chambers at v') o (mechanics), in filter units (F[i, j] scale_j / scale_i)
            m12, m13, m14 = h * m_inv[i] * A1 * 1e8, -h * m_inv[i] * A2 * 1e8, h * 1e3
            h20, h21 = -h * A1 * b1 / beta * P1_d * 1e-8, h * b1 * (dq1_dv - A1) * 1e-8
            h30, h31 = h * A2 * b2 / beta * P2_d * 1e-8, h * b2 * (dq2_dv + A2) * 1e-8
            h22, h33 = 1.0 + h * b1 * dq1_dP1, 1.0 + h * b2 * dq2_dP2
            entries.append((h, h * m12, h * m13, h * m14, m12, m13, m14,
                            h20, h21, h22 + h21 * m12, h21 * m13, h21 * m14,
                            h30, h31, h31 * m12, h33 + h31 * m13, h31 * m14))
            # process noise: the flows (with the c_i law's slope times its speed error), and d
            w1 = q_flow2 + (slope[ka] * abs_u * abs(r1) * speed_noise) ** 2
            w2 = q_flow2 + (slope[kb] * abs_u * abs(r2) * speed_noise) ** 2
            q.append((w1 * (b1 * h * 1e-5) ** 2, w2 * (b2 * h * 1e-5) ** 2, w_d * w_d))
        self.z = np.array(rows)
        F = self._F_identity.copy()
        F[:, _F_ROWS, _F_COLS] = entries
        cov = F @ self.cov @ F.transpose(0, 2, 1)
        cov[:, _NOISY, _NOISY] += q
        self.cov = cov

    def update(self, y: np.ndarray) -> None:
        """The Kalman update with the three readings of each leg (L, P1, P2), in filter units."""
        zs = self.z / _SCALE
        cov = self.cov
        PHt = cov[:, :, _MEASURED]  # (6, 5, 3)
        S = PHt[:, _MEASURED, :] + self._R_measured  # (6, 3, 3)
        gain = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
        innovation = y / _SCALE[_MEASURED] - zs[:, _MEASURED]
        zs += (gain @ innovation[:, :, None])[:, :, 0]
        cov = cov - gain @ PHt.transpose(0, 2, 1)
        self.cov = 0.5 * (cov + cov.transpose(0, 2, 1))
        self.z = zs * _SCALE

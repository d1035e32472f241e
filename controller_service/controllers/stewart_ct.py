"""Computed-torque control of the hydraulic Stewart platform in joint space (SPEC 2.4, seed
chapter 5, gains of Table S-7.5): Slotine-Li law for the mechanical subsystem, McDonell's law
for the hydraulic one.

Each tick, from the measured legs q, leg velocities q_dot and chamber pressures P1, P2 only
(never the plant's ground truth):

  pose         X = FK(q), Newton-Raphson (S-3.41) warm-started from the last pose advanced by
               one period of its rate; X_dot = J^-1 q_dot (a solve, J from the FK result)
  dynamics     Mbar, Cbar, Gbar of the controller's own model (S-5.11 .. S-5.13), with J_dot
  errors       e = q - q_d, nu = q_d_dot - Lambda e, nu_dot = q_d_dd - Lambda (q_dot - q_d_dot),
               s = q_dot - nu
  mechanical   tau_d = Mbar nu_dot + Cbar nu + Gbar + F_a_hat - K_D s,  F_a_hat = B q_dot  (S-5.19)
  hydraulic    F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d),  F_h = P1 A_1 - P2 A_2 (S-5.23)
  valve        u_d = (F_h_dot_des - h_hat) / max(u_hat, u_hat_min)                         (S-5.26)
               u_hat, h_hat of S-4.24, S-4.25: flow branch by the sign of the rod velocity and
               velocity-dependent c_i (as the seed, SPEC 7); then dead-zone compensation
               (S-4.30, l_c) and saturation at +-u_limit.

**tau_d_dot** is a filtered backward difference: d_k = (tau_d[k] - tau_d[k-1]) / h, then a
first-order low-pass discretised with the bilinear (Tustin) rule at ``tau_d_dot_cutoff``
rad/s (default 1000 rad/s, about 160 Hz: it removes the tick-to-tick jitter of the
difference, mostly from stick-slip and sensor quantization, at about 1 ms of extra lag; set
it to 0 for the plain backward difference of SPEC 8).  On the first tick and the first tick
after a forward-kinematics failure there is no previous tau_d and tau_d_dot is 0.  The
analytic derivative would need q_ddd_d and the measured joint acceleration, which the rig
does not give.

**Forward-kinematics failure** (no convergence within ``fk_max_iter`` Newton steps to
``fk_tol``, a pose outside the workspace, a singular J), a **non-finite input** or a leg
reading outside the stroke by more than ``leg_margin``: the command is the safe one, all
valves at 0 V (closed centre, the platform holds), with ``flags = FLAG_FK_FAILED``; the bridge
logs an "fk_failure" event for it.  The next ticks keep trying to re-acquire the pose: from the
last good pose, then from the reference pose of the tick (the reference, not ground truth),
then from the home pose ``pose_start`` of the controller's model.  The controller never
returns NaN.

Parameters (``[controller.parameters]``): ``k_d`` [N s/m] = 500, ``k_t`` [N/m] = 200, ``k_a``
[1/s] = 50, ``lam`` [1/s] = 300 (each a number, i.e. times identity, or 6 numbers for a
diagonal), ``b_friction`` [N s/m] = 1500, ``l_c`` [V] = 0.05, ``u_limit`` [V] = 10,
``u_hat_min`` [N/(s V)] = 1000, ``tau_d_dot_cutoff`` [rad/s] = 1000, ``fk_tol`` [m] = 1e-6,
``fk_max_iter`` = 10, ``leg_margin`` [m] = 0.01, and ``model``: overrides of the
controller's model parameters (StewartParams names, e.g. ``model = {payload_mass = 50}``);
the controller's model never comes from the plant.

The hot path is written for a 1 ms tick: the inverse actuator model is evaluated here from
constants precomputed at construction (``u_hat``/``h_hat`` of
``controller_service.models.stewart_actuator`` give the same numbers, a test checks it),
the dead-zone compensation likewise.
"""

from __future__ import annotations

import math

import numpy as np

from controller_service.controllers.base import FLAG_FK_FAILED, Command, Rig, StewartMeasurement, parameter
from controller_service.models.params import FlowModel, StewartParams
from controller_service.models.stewart_dynamics import joint_space_dynamics
from controller_service.models.stewart_kinematics import forward_kinematics, jacobian_dot

__all__ = ["StewartCT"]

_MAX_POSE_RATE = 50.0  # m/s or rad/s: beyond this X_dot = J^-1 q_dot means J is (near) singular


def _diagonal(parameters: dict, name: str, default: float) -> np.ndarray:
    """A gain given as one number (times identity) or six numbers (a diagonal), as a (6,) array."""
    value = parameters.get(name, default)
    if isinstance(value, (list, tuple)):
        if len(value) != 6 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ValueError(f"controller.parameters.{name} must be a number or 6 numbers, got {value!r}")
        out = np.array(value, dtype=float)
    else:
        out = np.full(6, parameter(parameters, name, default))
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise ValueError(f"controller.parameters.{name} must be finite and >= 0, got {value!r}")
    return out


class StewartCT:
    """Computed-torque controller (SPEC 2.4), registered as ``stewart-ct``."""

    kind = "stewart"

    def __init__(self, parameters: dict, rig: Rig):
        self.k_d = _diagonal(parameters, "k_d", 500.0)  # N s/m
        self.k_t = _diagonal(parameters, "k_t", 200.0)  # N/m
        self.k_a = _diagonal(parameters, "k_a", 50.0)  # 1/s
        self.lam = _diagonal(parameters, "lam", 300.0)  # 1/s
        self.b_friction = parameter(parameters, "b_friction", 1500.0)  # N s/m, F_a_hat = B x_d
        self.l_c = abs(parameter(parameters, "l_c", 0.05))  # V
        self.u_limit = parameter(parameters, "u_limit", 10.0)  # V
        self.u_hat_min = parameter(parameters, "u_hat_min", 1000.0)  # N/(s V)
        self.tau_d_dot_cutoff = parameter(parameters, "tau_d_dot_cutoff", 1000.0)  # rad/s, 0: unfiltered
        self.fk_tol = parameter(parameters, "fk_tol", 1e-6)  # m
        self.fk_max_iter = int(parameter(parameters, "fk_max_iter", 10))
        self.leg_margin = parameter(parameters, "leg_margin", 0.01)  # m
        if self.u_limit <= 0 or self.u_hat_min <= 0 or self.fk_tol <= 0 or self.fk_max_iter < 1:
            raise ValueError("controller.parameters: u_limit, u_hat_min, fk_tol must be > 0 and fk_max_iter >= 1")
        model = parameters.get("model", {})
        if not isinstance(model, dict):
            raise ValueError("controller.parameters.model must be a table of model parameter overrides")
        self.model = p = StewartParams.defaults(**model)
        self.dt = rig.period
        self._safe_volts = np.zeros(6)
        self._home = np.array(p.pose_start, dtype=float)
        self._leg_lo, self._leg_hi = p.l_min - self.leg_margin, p.l_max + self.leg_margin
        # tau_d_dot filter: Tustin discretisation of w / (s + w) on the backward difference
        if self.tau_d_dot_cutoff > 0:
            k = 2.0 / self.dt
            self._fa = (k - self.tau_d_dot_cutoff) / (k + self.tau_d_dot_cutoff)  # y_k = fa y_{k-1} + fb (d_k + d_{k-1})
            self._fb = self.tau_d_dot_cutoff / (k + self.tau_d_dot_cutoff)
        else:
            self._fa, self._fb = 0.0, None
        # inverse actuator model constants (S-4.21 .. S-4.25, SPEC 2.3)
        self._A1, self._A2 = p.A_1, p.A_2
        self._Ps, self._Pr, self._dl2 = p.P_s, p.P_r, p.dp_laminar**2
        self._bA1, self._bA2 = p.beta_c * p.A_1, p.beta_c * p.A_2
        self._bA11, self._bA22 = p.beta_c * p.A_1**2, p.beta_c * p.A_2**2
        self._V10_lmin = p.V_10 - p.l_min * p.A_1  # V1 = V_10 + (q - l_min) A_1
        self._V20_lmax = p.V_20 + p.l_max * p.A_2  # V2 = V_20 + (c - (q - l_min)) A_2
        if p.flow_model == FlowModel.CONSTANT:
            self._c_slope, self._c_vsat = np.zeros((4, 1)), np.zeros((4, 1))
            self._c_zero = np.array(p.c_const, dtype=float)[:, None]
        else:
            self._c_slope = np.array(p.c_slope, dtype=float)[:, None]
            self._c_vsat = np.array(p.c_vsat, dtype=float)[:, None]
            self._c_zero = np.array(p.c_zero, dtype=float)[:, None]
        # dead-zone compensation (S-4.30)
        zmd, zme, md, me = p.zmd, abs(p.zme), p.md, p.me
        self._dz = (1.0 / me, zme, (zme + self.l_c / me) / self.l_c, (zmd + self.l_c / md) / self.l_c, 1.0 / md, zmd)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        self._pose = self._home.copy()  # last good pose
        self._pose_rate = np.zeros(6)
        self._locked = False  # the last tick had a good pose
        self._tau_prev = None  # tau_d of the last good tick
        self._diff_prev = np.zeros(6)  # backward difference of the last good tick
        self._tau_dot = np.zeros(6)  # filtered tau_d_dot
        self.fk_failures = 0
        self.last = {}  # intermediate values of the last tick (tau_d, tau_d_dot, F_h, u_hat, ...), for tests

    def _safe(self) -> Command:
        self.fk_failures += 1
        self._locked = False
        self._tau_prev = None
        return Command(self._safe_volts.copy(), FLAG_FK_FAILED)

    # ------------------------------------------------------------------ pieces

    def estimate_pose(self, q: np.ndarray, ref_pose: np.ndarray | None = None):
        """FK result of the measured legs, or None: warm start from the last pose (advanced by
        one period of its rate while locked), then the reference pose, then the home pose."""
        p = self.model
        if self._locked:
            starts = (self._pose + self.dt * self._pose_rate, ref_pose, self._home)
        else:
            starts = (self._pose, ref_pose, self._home)
        for start in starts:
            if start is None:
                continue
            fk = forward_kinematics(q, start, p, tol=self.fk_tol, max_iter=self.fk_max_iter)
            X = fk.pose
            # a converged pose must be a pose of this machine: top above the base, tilt below 90 deg
            if fk.converged and X[2] > 0.0 and abs(X[3]) < 1.5 and abs(X[4]) < 1.5 and abs(X[5]) < 3.2:
                return fk
        return None

    def inverse_actuator(self, P1, P2, q, x_d):
        """(u_hat [N/(s V)], h_hat [N/s]) of F_h_dot = u_hat u + h_hat (S-4.24, S-4.25), per leg,
        branches by the sign of the rod velocity x_d, velocity-dependent c_i."""
        c = self._c_slope * np.minimum(np.abs(x_d), self._c_vsat) + self._c_zero  # (4, 6): c1..c4
        pos = x_d >= 0.0
        d1 = np.where(pos, self._Ps - P1, P1 - self._Pr)
        d2 = np.where(pos, P2 - self._Pr, self._Ps - P2)
        r1 = d1 / np.sqrt(np.sqrt(d1 * d1 + self._dl2))  # signed orifice root
        r2 = d2 / np.sqrt(np.sqrt(d2 * d2 + self._dl2))
        f1 = np.where(pos, c[0], c[1]) * r1  # S-4.21
        f2 = -np.where(pos, c[2], c[3]) * r2  # S-4.22
        V1 = self._V10_lmin + self._A1 * q
        V2 = self._V20_lmax - self._A2 * q
        u_hat = self._bA1 * f1 / V1 - self._bA2 * f2 / V2  # S-4.24
        h_hat = -(self._bA11 / V1 + self._bA22 / V2) * x_d  # S-4.25
        return u_hat, h_hat

    def dead_zone_compensation(self, u_d):
        """S-4.30 with l_c (same as stewart_actuator.dead_zone_compensation)."""
        inv_me, zme, slope_neg, slope_pos, inv_md, zmd = self._dz
        l_c = self.l_c
        return np.where(u_d <= -l_c, u_d * inv_me - zme,
                        np.where(u_d < 0.0, slope_neg * u_d, np.where(u_d < l_c, slope_pos * u_d, u_d * inv_md + zmd)))

    # ------------------------------------------------------------------ the tick

    def step(self, m: StewartMeasurement) -> Command:
        q, q_dot, P1, P2 = m.leg_length, m.leg_velocity, m.p1, m.p2
        q_d, qd_d, qdd_d = m.ref_leg, m.ref_leg_rate, m.ref_leg_accel
        total = (q.sum() + q_dot.sum() + P1.sum() + P2.sum() + q_d.sum() + qd_d.sum() + qdd_d.sum())
        if not math.isfinite(total) or q.min() < self._leg_lo or q.max() > self._leg_hi:
            return self._safe()
        fk = self.estimate_pose(q, m.ref_pose)
        if fk is None:
            return self._safe()
        X, J = fk.pose, fk.jacobian
        X_dot = np.linalg.solve(J, q_dot)  # X_dot = J^-1 q_dot
        if not np.abs(X_dot).max() < _MAX_POSE_RATE:
            return self._safe()
        p = self.model
        J_dot = jacobian_dot(X, X_dot, p)
        Mbar, Cbar, Gbar = joint_space_dynamics(X, X_dot, p, J=J, J_dot=J_dot)

        # Slotine-Li (S-5.15 .. S-5.20)
        e = q - q_d
        nu = qd_d - self.lam * e
        nu_dot = qdd_d - self.lam * (q_dot - qd_d)
        s = q_dot - nu
        tau_d = Mbar @ nu_dot + Cbar @ nu + Gbar + self.b_friction * q_dot - self.k_d * s  # S-5.19

        # tau_d_dot: filtered backward difference (module docstring)
        if self._tau_prev is None:
            diff = np.zeros(6)
            self._tau_dot = np.zeros(6)
        else:
            diff = (tau_d - self._tau_prev) * (1.0 / self.dt)
            if self._fb is None:
                self._tau_dot = diff
            else:
                self._tau_dot = self._fa * self._tau_dot + self._fb * (diff + self._diff_prev)
        self._tau_prev, self._diff_prev = tau_d, diff

        # McDonell (S-5.23 .. S-5.26)
        F_h = P1 * self._A1 - P2 * self._A2
        F_h_dot_des = self._tau_dot - self.k_t * s - self.k_a * (F_h - tau_d)
        u_hat, h_hat = self.inverse_actuator(P1, P2, q, q_dot)
        u_d = (F_h_dot_des - h_hat) / np.maximum(u_hat, self.u_hat_min)
        u = self.dead_zone_compensation(u_d)
        np.clip(u, -self.u_limit, self.u_limit, out=u)

        self._pose, self._pose_rate, self._locked = X, X_dot, True
        self.last = {"pose": X, "pose_rate": X_dot, "tau_d": tau_d, "tau_d_dot": self._tau_dot, "F_h": F_h,
                     "u_hat": u_hat, "h_hat": h_hat, "u_d": u_d, "fk_iterations": fk.iterations}
        return Command(u)

"""Computed-torque control of the hydraulic Stewart platform in joint space (SPEC 2.4, seed
chapter 5, gains of Table S-7.5): the Slotine-Li law for the mechanical subsystem and
McDonell's law for the hydraulic one.  Registered as ``stewart-ct``.

Each tick uses the measured legs q, leg velocities q_dot and chamber pressures P1, P2, and
the reference; it never reads the plant's ground truth:

  pose         X = FK(q): Newton-Raphson on S-3.41 warm-started from the last pose (it usually
               converges in one step); X_dot = J^-1 q_dot; J_dot (``StewartCT._kinematics``)
  errors       e = q - q_d, nu = q_d_dot - Lambda e, nu_dot = q_d_dd - Lambda (q_dot - q_d_dot),
               s = q_dot - nu                                                (S-5.15 .. S-5.20)
  mechanical   tau_d = Mbar nu_dot + Cbar nu + Gbar + F_a_hat - K_D s,  F_a_hat = B q_dot  (S-5.19),
               or with ``friction_compensation = "stribeck"`` the Stribeck curve of S-6.3 with
               the model's levels (e.g. identified by ``hil identify stewart``)
               Mbar, Cbar, Gbar of the controller's own model (S-5.11 .. S-5.13), with J_dot
  hydraulic    F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d),  F_h = P1 A_1 - P2 A_2 (S-5.23)
  valve        u_d = (F_h_dot_des - h_hat) / max(u_hat, u_hat_min)                      (S-5.26)
               u_hat, h_hat of S-4.24, S-4.25: the flow branch is chosen by the sign of the
               rod velocity, with the velocity-dependent c_i (as the seed, SPEC 7); then the
               dead-zone compensation (S-4.30, l_c) and the saturation at +-u_limit.

**tau_d_dot** is a filtered backward difference: d_k = (tau_d[k] - tau_d[k-1]) / h, then a
first-order low-pass at ``tau_d_dot_cutoff`` rad/s, discretised with the bilinear (Tustin)
rule. The default is 1000 rad/s, about 1 ms of lag. With the MicroLabBox I/O it takes a third
off the tick-to-tick jitter of the difference (measured by replaying the sensors of a
Trajectory 1 run: 454 -> 293 N/s rms, from the velocity dead band and the sensor noise). Set
the cutoff to 0 for the plain backward difference of SPEC 8. Measured on Trajectory 1, any
cutoff from 30 rad/s to unfiltered gives the same metrics within 4 % (ideal I/O) and 1 %
(MicroLabBox I/O): the reference moves at 0.01 to 0.2 Hz, far below every cutoff tried, so the
filter only removes the tick-to-tick part. On the first tick, and on the first tick after a
failure, there is no previous tau_d, so tau_d_dot is 0. An analytic derivative would need the
measured joint acceleration, which the rig does not give.

**The rod velocity of the inverse actuator model** (``actuator_velocity``): "measured", the
default and the seed's law, uses q_dot. "reference" uses q_d_dot instead: the branch, the c_i
and h_hat then follow the desired motion, in the spirit of the desired compensation of Sadegh
and Horowitz. It is not the seed's law. The MicroLabBox velocity estimator has a 10 rad/s stage
that lags about 0.1 s, and there "reference" cuts the joint RMSE by about four on both
trajectories. On Trajectory 2 with ideal I/O it raises the EMA instead (1.41 -> 3.01 mm: a leg
touches its stop at l_min). See the README.

**The leg velocity** (``velocity_estimator``): "rig", the default and the seed's, takes the
sensors message as it is: the filtered legs, the three-stage velocity filter of Fig. S-7.5
and the filtered pressures (with ideal I/O: the plant's own values).  "observer" takes legs,
leg velocities and pressures from ``leg_observer.LegObserver``, an extended Kalman filter on
each leg's hydraulic and mechanical model that reads the raw ADC volts of the sensors message
and the controller's own commands (its module docstring gives the model and the noise
model).  Its prediction uses Mbar^-1 and Cbar q_dot + Gbar of this tick's pose.  With the
MicroLabBox I/O it takes the joint RMSE of Trajectory 1 from 2.33 to 0.76 mm and of Trajectory
2 from 4.88 to 0.71 mm, without saturation or end-stop contact (README).

**The payload** (``payload``): "fixed", the default, is the model's ``payload_mass``.
"adaptive" estimates it online (``payload_adaptation``): tau_d gets Y m_hat, the payload's
part of S-5.19 (Y the regressor of the gravity and inertia terms of a point mass at the
top-frame origin), and m_hat follows the Slotine-Li law m_hat_dot = -gamma Y^T s, projected
onto ``payload_bounds``; the model's ``payload_mass`` is then the estimate's start.  The
estimate goes to the run log (the command's ``estimates.payload_mass``).  gamma = 200 kg
s^2/m^2 was tuned on Trajectory 1 with ideal I/O and the identified Stribeck model: from 0 to
200 kg in about 1.5 s, then within 2 %.  With the seed's viscous friction model the estimate
also takes up the friction the model misses (its levels differ by direction): at 200 kg it
wanders between 170 and 299 kg, mean 223 kg, after 5 s (README).

**Adapted friction** (``friction_compensation = "adaptive"``): the Stribeck curve of the model's
shape (v_stribeck, v_stick) with its four levels estimated online from 0, and with ``payload =
"adaptive"`` the payload beside them, by the composite law of ``composite_adaptation`` (the
Slotine-Li tracking term plus a prediction error of the leg balance from the measured
pressures, with a least-squares gain).  The gains: ``payload_gain`` and ``friction_gain`` bound
the gain from above, ``adaptation_forgetting`` lambda = 10 1/s, ``adaptation_weight`` R = 0.05,
``adaptation_cutoff`` 50 rad/s, tuned once on Trajectory 1 with ideal I/O at 200 kg: the
estimate is within 1.7 % from 5 s on (196.6-203.0 kg) and the levels within 3 % of the plant's;
the joint RMSE is 0.0373 mm at 200 kg against 0.0360 mm at 0 kg (README).  Estimates logged:
``estimates.payload_mass`` and ``estimates.friction_levels``.

**Failure**: FK does not converge within ``fk_max_iter`` Newton steps to ``fk_tol``, or it
converges to a pose that is not one of this machine (top below the base, |alpha| or |beta|
at or beyond 1.5 rad), or J is (near) singular (|J^-1| > 100 or |X_dot| > 50), or an input is
non-finite, or a leg reading is outside the stroke by more than ``leg_margin``. The command
is then the safe one, every valve at 0 V (closed centre, the platform holds), with
``flags = FLAG_FK_FAILED``, and the bridge logs an "fk_failure" event for it. The next ticks
keep trying to re-acquire the pose: from the last good pose, then from the reference pose of
the tick (the reference, not ground truth), then from the home pose ``pose_start`` of the
controller's model. The controller never returns NaN.

**Parameters** (``[controller.parameters]``; unknown names are an error): ``k_d`` [N s/m] =
500, ``k_t`` [N/m] = 200, ``k_a`` [1/s] = 50, ``lam`` [1/s] = 300 (each a number, i.e. times
identity, or 6 numbers for a diagonal); ``b_friction`` [N s/m] = 1500;
``friction_compensation`` = "viscous" (the seed's B q_dot), "stribeck" (the model's F_c_pos,
F_s_pos, F_c_neg, F_s_neg, v_stribeck, regularised by its v_stick, at q_dot) or "adaptive" (the
same curve, its levels estimated: above), with ``friction_gain`` [N/m] = 2e4, ``friction_high``
[N] = 2000 (each level within [0, friction_high]), ``adaptation_forgetting`` [1/s] = 10,
``adaptation_weight`` [m/(N s)] = 0.05 and ``adaptation_cutoff`` [rad/s] = 50 (each > 0);
``l_c`` [V] = 0.05;
``u_limit`` [V] = 10; ``u_hat_min`` [N/(s V)] = 1000 (2.6 % of u_hat at rest at mid-stroke,
38.7 kN/(s V)); ``tau_d_dot_cutoff`` [rad/s] = 1000; ``actuator_velocity`` = "measured";
``fk_tol`` [m] = 1e-6 (below the 37 um ADC step of the position); ``fk_max_iter`` = 10;
``leg_margin`` [m] = 0.01; ``backend`` = "compiled" (the tick in C, below) or "numpy"; ``model``, a table of overrides of the controller's model
parameters (StewartParams names, e.g. ``model = {payload_mass = 50}``); ``velocity_estimator``
= "rig" or "observer", with the observer's noise model ``observer_position_noise`` [m] =
32e-6, ``observer_pressure_noise`` [Pa] = 1e4, ``observer_flow_noise`` [m^3/s] = 5e-7,
``observer_flow_speed_noise`` [m/s] = 0.005, ``observer_disturbance_noise`` [m/s^2] = 1 (each
> 0); ``payload`` = "fixed" or "adaptive", with ``payload_gain`` gamma [kg s^2/m^2] = 200 (> 0)
and ``payload_bounds`` [kg] = [0, 500] (0 <= low < high; the rig's rating).  The controller's
model never comes from the plant.

**Cost.** The tick runs inside a zenoh callback every 1 ms. Kinematics and J_dot come from
``plant_fmu.stewart``. While tracking, one pass of ``leg_kinematics`` gives the FK
residual, J and J_dot together (``_kinematics``). Mbar nu_dot + Cbar nu + Gbar is formed with
matrix-vector products (``inverse_dynamics``), never as the matrices. One J^-1 is formed per
tick, for X_dot, the dynamics and the next tick's first Newton step; on 6x6 that is cheaper
than the solves. The per-leg part (McDonell, u_hat, h_hat, dead zone, saturation) runs on
Python floats, because numpy's per-call overhead dominates on six numbers. Tests check each
against the model functions (``forward_kinematics``, ``joint_space_dynamics``, ``u_hat``,
``h_hat``, ``dead_zone_compensation``). ``hil bench controller`` measures the tick.

**Compiled** (``backend = "compiled"``, the default): the whole tick above, from the leg range
check to the saturation, runs in C (``native/ct.c``, built at install with
plant_fmu/stewart/platform.c, the FMU's own rotation, leg vectors, J and inertia) in one call;
the observer and the adaptation laws stay here and take its Mbar, Cbar q_dot + Gbar, Y and F_h
(the adapted levels go into its Stribeck curve before each tick).  The
numpy code is the reference: tests compare FK, J, J_dot, M, C, Mbar, Cbar, Gbar and the laws'
outputs to it to 1e-12 and a lockstep run gives the same metrics.  The controller's state
(last pose, its J^-1, the tau_d filter) then lives in the C work area.
"""

from __future__ import annotations

import math
from math import sqrt

import numpy as np

from controller_service.controllers.base import (FLAG_FK_FAILED, Command, Rig, StewartMeasurement, check_names,
                                                 parameter, setting)
from controller_service.controllers.composite_adaptation import CompositeAdaptation, stribeck_regressor
from controller_service.controllers.leg_observer import LegObserver, ObserverNoise
from controller_service.controllers.payload_adaptation import PayloadAdaptation, payload_regressor
from controller_service.settings import is_number
from plant_fmu.params import FlowModel, FrictionModel, StewartParams
from plant_fmu.stewart.actuator import stribeck_friction
from plant_fmu.stewart.dynamics import coriolis_matrix, gravity_vector, mass_matrix
from plant_fmu.stewart.kinematics import base_joints, forward_kinematics, jacobian_dot, leg_kinematics, top_joints

__all__ = ["StewartCT"]

_MAX_POSE_RATE = 50.0  # m/s or rad/s: beyond this X_dot = J^-1 q_dot means J is (near) singular
_MAX_JINV = 100.0  # max |(J^-1)_ij| [1/1, rad/m]: at most 1.35 on Trajectories 1 and 2; beyond, near singular
PAYLOAD_GAIN = 200.0  # kg s^2/m^2, gamma of payload = "adaptive" (tuned: see the module docstring)
PAYLOAD_BOUNDS = (0.0, 500.0)  # kg: an empty top .. the rig's rating
FRICTION_GAIN = 2e4  # N/m, Gamma of the levels of friction_compensation = "adaptive" (tuned: module docstring)
FRICTION_HIGH = 2000.0  # N, the upper bound of each adapted friction level
ADAPTATION_FORGETTING = 10.0  # 1/s, lambda of the composite law
ADAPTATION_WEIGHT = 0.05  # m/(N s), R of the composite law
ADAPTATION_CUTOFF = 50.0  # rad/s, the low-pass of the composite law's prediction error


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


def _leg_observer(parameters: dict, model: StewartParams, rig: Rig) -> LegObserver | None:
    """The leg observer of ``velocity_estimator = "observer"`` with its noise model, or None."""
    if setting(parameters, "velocity_estimator", "str", "rig", choices=("rig", "observer")) == "rig":
        return None
    default = ObserverNoise()
    noise = {name: setting(parameters, f"observer_{name}_noise", "float", getattr(default, name), gt=0.0)
             for name in ("position", "pressure", "flow", "flow_speed", "disturbance")}
    return LegObserver(model, rig, ObserverNoise(**noise))


def _payload_adaptation(parameters: dict, initial: float, period: float) -> PayloadAdaptation | None:
    """The payload estimate of ``payload = "adaptive"`` (starting at ``initial`` kg), or None."""
    if setting(parameters, "payload", "str", "fixed", choices=("fixed", "adaptive")) == "fixed":
        return None
    gain = setting(parameters, "payload_gain", "float", PAYLOAD_GAIN, gt=0.0)
    bounds = parameters.get("payload_bounds", PAYLOAD_BOUNDS)
    if not (isinstance(bounds, (list, tuple)) and len(bounds) == 2 and all(is_number(b) for b in bounds)
            and all(math.isfinite(b) for b in bounds) and 0.0 <= bounds[0] < bounds[1]):
        raise ValueError(f"controller.parameters.payload_bounds must be [low, high] kg with 0 <= low < high, "
                         f"got {bounds!r}")
    if not bounds[0] <= initial <= bounds[1]:
        raise ValueError(f"controller.parameters.model.payload_mass = {initial:g} kg, the estimate's start, "
                         f"must lie within payload_bounds {list(bounds)}")
    return PayloadAdaptation(gain, (float(bounds[0]), float(bounds[1])), initial, period)


def _composite_adaptation(parameters: dict, compensation: str, payload: PayloadAdaptation | None,
                          period: float) -> CompositeAdaptation | None:
    """The composite estimate of ``friction_compensation = "adaptive"`` (the four levels, and
    the payload first when ``payload`` is adaptive), or None."""
    if compensation != "adaptive":
        return None
    gain = setting(parameters, "friction_gain", "float", FRICTION_GAIN, gt=0.0)
    high = setting(parameters, "friction_high", "float", FRICTION_HIGH, gt=0.0)
    gains, low, highs, initial = [gain] * 4, [0.0] * 4, [high] * 4, [0.0] * 4
    if payload is not None:
        gains, low, highs = [payload.gain] + gains, [payload.low] + low, [payload.high] + highs
        initial = [payload.initial] + initial
    return CompositeAdaptation(
        gains, low, highs, initial, period=period,
        forgetting=setting(parameters, "adaptation_forgetting", "float", ADAPTATION_FORGETTING, gt=0.0),
        weight=setting(parameters, "adaptation_weight", "float", ADAPTATION_WEIGHT, gt=0.0),
        cutoff=setting(parameters, "adaptation_cutoff", "float", ADAPTATION_CUTOFF, gt=0.0))


def task_motion(Ji: np.ndarray, J_dot: np.ndarray, q_dd: np.ndarray, q_d: np.ndarray):
    """(a, b): the top's X_dot = b = J^-1 q_d and X_dd = a = J^-1 (q_dd - J_dot b) for leg rates
    q_d [m/s] and accelerations q_dd [m/s^2] (S-3.14 and its derivative)."""
    b = Ji @ q_d
    return Ji @ (q_dd - J_dot @ b), b


class StewartCT:
    """Computed-torque controller (SPEC 2.4), registered as ``stewart-ct``."""

    kind = "stewart"

    PARAMETERS = ("k_d", "k_t", "k_a", "lam", "b_friction", "friction_compensation", "l_c", "u_limit", "u_hat_min",
                  "tau_d_dot_cutoff", "actuator_velocity", "fk_tol", "fk_max_iter", "leg_margin", "model",
                  "velocity_estimator", "observer_position_noise", "observer_pressure_noise", "observer_flow_noise",
                  "observer_flow_speed_noise", "observer_disturbance_noise", "payload", "payload_gain",
                  "payload_bounds", "friction_gain", "friction_high", "adaptation_forgetting", "adaptation_weight",
                  "adaptation_cutoff", "backend")

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "stewart-ct", self.PARAMETERS)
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
        for name in ("l_c", "u_limit", "u_hat_min", "fk_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"controller.parameters.{name} must be > 0")
        if self.fk_max_iter < 1 or self.tau_d_dot_cutoff < 0 or self.leg_margin < 0:
            raise ValueError("controller.parameters: fk_max_iter must be >= 1, tau_d_dot_cutoff and leg_margin >= 0")
        velocity = setting(parameters, "actuator_velocity", "str", "measured", choices=("measured", "reference"))
        self._reference_velocity = velocity == "reference"
        compensation = setting(parameters, "friction_compensation", "str", "viscous",
                               choices=("viscous", "stribeck", "adaptive"))
        self._stribeck = compensation != "viscous"
        model = parameters.get("model", {})
        if not isinstance(model, dict):
            raise ValueError("controller.parameters.model must be a table of model parameter overrides")
        p = StewartParams.defaults(**model)
        payload = _payload_adaptation(parameters, p.payload_mass, rig.period)
        self._composite = _composite_adaptation(parameters, compensation, payload, rig.period)
        self._adaptation = payload if self._composite is None else None  # else the composite law has it
        self._payload_adaptive = payload is not None
        if self._payload_adaptive:  # the payload is the estimate's, not the model's
            p = p.replace(payload_mass=0.0)
        self.model = p
        self._friction_model = p.replace(friction_model=FrictionModel.STRIBECK)
        self._observer = _leg_observer(parameters, p, rig)
        self.dt = rig.period
        self._inv_dt = 1.0 / self.dt
        self._safe_volts = np.zeros(6)
        self._home = np.array(p.pose_start, dtype=float)
        self._G, self._m_p, self._m_p_g = gravity_vector(p), p.m_p, p.m_p * p.g
        self._rod_masses = p.m_p * np.eye(6)  # M_p of Mbar (S-5.11)
        self._leg_lo, self._leg_hi = p.l_min - self.leg_margin, p.l_max + self.leg_margin
        # tau_d_dot filter: Tustin discretisation of w / (s + w) on the backward difference
        if self.tau_d_dot_cutoff > 0:
            k = 2.0 / self.dt
            # y_k = fa y_{k-1} + fb (d_k + d_{k-1})
            self._fa = (k - self.tau_d_dot_cutoff) / (k + self.tau_d_dot_cutoff)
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
        if p.flow_model == FlowModel.CONSTANT:  # c_i = c_slope_i min(|x_d|, c_vsat_i) + c_zero_i
            self._c_slope, self._c_vsat, self._c_zero = (0.0,) * 4, (0.0,) * 4, tuple(p.c_const)
        else:
            self._c_slope, self._c_vsat, self._c_zero = tuple(p.c_slope), tuple(p.c_vsat), tuple(p.c_zero)
        self._k_t, self._k_a = self.k_t.tolist(), self.k_a.tolist()
        # dead-zone compensation (S-4.30)
        zmd, zme, md, me = p.zmd, abs(p.zme), p.md, p.me
        self._dz = (1.0 / me, zme, (zme + self.l_c / me) / self.l_c, (zmd + self.l_c / md) / self.l_c, 1.0 / md, zmd)
        backend = setting(parameters, "backend", "str", "compiled", choices=("compiled", "numpy"))
        self._native = self._native_work() if backend == "compiled" else None
        self.reset()

    def _native_work(self):
        """The compiled tick's work area with this controller's model and gains."""
        from controller_service.controllers.native.ctwork import NativeCT

        p, fr, n = self.model, self._friction_model, NativeCT()
        n.set(base=base_joints(p), top=top_joints(p), mass=p.m + p.payload_mass, inertia=(p.I_x, p.I_y, p.I_z),
              m_p=p.m_p, g=p.g, home=self._home, leg_lo=self._leg_lo, leg_hi=self._leg_hi, k_d=self.k_d,
              k_t=self.k_t, k_a=self.k_a, lam=self.lam, b_friction=self.b_friction,
              stribeck=(fr.F_c_pos, fr.F_s_pos, fr.F_c_neg, fr.F_s_neg, fr.v_stribeck, fr.v_stick),
              fa=self._fa, fb=self._fb or 0.0, filtered=self._fb is not None, inv_dt=self._inv_dt, A1=self._A1,
              A2=self._A2, Ps=self._Ps, Pr=self._Pr, dl2=self._dl2, bA1=self._bA1, bA2=self._bA2, bA11=self._bA11,
              bA22=self._bA22, V10=self._V10_lmin, V20=self._V20_lmax, c_slope=self._c_slope, c_vsat=self._c_vsat,
              c_zero=self._c_zero, dz=self._dz, l_c=self.l_c, u_limit=self.u_limit, u_hat_min=self.u_hat_min,
              fk_tol=self.fk_tol, fk_max_iter=self.fk_max_iter, use_stribeck=self._stribeck,
              reference_velocity=self._reference_velocity, adaptive=self._payload_adaptive,
              # obs_mass, obs_load: Mbar and Cbar q_dot + Gbar for the observer and the composite law's leg balance
              observer=self._observer is not None or self._composite is not None)
        self._native_in = tuple(n.view(name) for name in ("q", "q_dot", "P1", "P2", "ref_leg", "ref_rate",
                                                          "ref_accel", "ref_pose"))
        self._native_levels = n.view("stribeck")[:4]  # F_c_pos, F_s_pos, F_c_neg, F_s_neg [N]
        self._native_out = {name: n.view(name) for name in ("u", "X", "X_dot", "tau_d", "s", "Y", "tdot", "F_h",
                                                            "u_hat", "h_hat", "u_d", "J_dot", "obs_mass",
                                                            "obs_load")}
        return n

    @property
    def backend(self) -> str:
        """ "compiled" or "numpy": where the tick runs."""
        return "numpy" if self._native is None else "compiled"

    @property
    def last(self) -> dict:
        """Intermediate values of the last good tick (pose, pose_rate, tau_d, tau_d_dot, F_h,
        u_hat, h_hat, u_d, fk_iterations, J_dot, and the estimates), for tests."""
        if self._last is None:  # the compiled tick's: copied out on demand
            o = self._native_out
            self._last = {"pose": o["X"].copy(), "pose_rate": o["X_dot"].copy(), "tau_d": o["tau_d"].copy(),
                          "tau_d_dot": o["tdot"].tolist(), "F_h": o["F_h"].tolist(), "u_hat": o["u_hat"].tolist(),
                          "h_hat": o["h_hat"].tolist(), "u_d": o["u_d"].tolist(),
                          "fk_iterations": self._native.work.steps, "J_dot": o["J_dot"].copy(),
                          **self._last_estimates}
        return self._last

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        self._pose = self._home.copy()  # last good pose
        self._Ji = None  # the inverse of its Jacobian
        self._q = None  # its legs
        self._locked = False  # the last tick had a good pose
        self._tau_prev = None  # tau_d of the last good tick
        self._diff_prev = [0.0] * 6  # backward difference of the last good tick
        self._tau_dot = [0.0] * 6  # filtered tau_d_dot
        self._last = {}  # intermediate values of the last tick (``last``); None: the compiled tick's
        self._last_estimates = {}
        if self._native is not None:
            self._native.set(pose=self._home, locked=0, has_prev=0, diff_prev=0.0, tau_dot=0.0)
        if self._observer is not None:
            self._observer.reset()
        if self._adaptation is not None:
            self._adaptation.reset()
        if self._composite is not None:
            self._composite.reset()
        self._qd_prev = None  # q_dot of the last good tick, for the composite law's q_dd

    def _safe(self) -> Command:
        self._locked = False
        self._tau_prev = self._qd_prev = None
        if self._native is not None:
            self._native.work.locked = self._native.work.has_prev = 0
        return Command(self._safe_volts.copy(), FLAG_FK_FAILED)

    # ------------------------------------------------------------------ pieces

    def estimate_pose(self, q: np.ndarray, ref_pose: np.ndarray | None = None):
        """FK result of the measured legs by Newton-Raphson (``forward_kinematics``), or None.

        Starts, in turn: the last pose, the reference pose of the tick and the home pose.  A
        converged pose must be one of this machine: top above the base, |alpha|, |beta| < 1.5
        rad."""
        for start in (self._pose, ref_pose, self._home):
            if start is None:
                continue
            fk = forward_kinematics(q, start, self.model, tol=self.fk_tol, max_iter=self.fk_max_iter)
            if fk.converged and self._plausible(fk.pose):
                return fk
        return None

    @staticmethod
    def _plausible(X) -> bool:
        return X[2] > 0.0 and abs(X[3]) < 1.5 and abs(X[4]) < 1.5

    def _kinematics(self, q, q_dot, ref_pose):
        """(X, X_dot, J, J^-1, J_dot, Newton steps) of the measured legs, or None on failure.

        Newton-Raphson on S-3.41 warm-started from the last pose.  While tracking, its first
        evaluation (L and J at the last pose) is the last tick's, so the first step is X =
        X_last + J_last^-1 (q - q_last), and one pass of ``leg_kinematics`` at X gives the
        residual, J and J_dot together.  When max |L - q| < fk_tol it has converged (the usual
        case: the legs move about 0.1 mm per tick and the residual after the step is ~1e-8 m).
        J_dot is then taken along X_dot = J_last^-1 q_dot, which differs from J^-1 q_dot by
        O(h |J_dot| / |J|), about 1e-4 relative.  Otherwise, and when re-acquiring,
        ``forward_kinematics`` iterates to convergence and J_dot is taken along J^-1 q_dot."""
        p = self.model
        if self._locked:
            Ji_last = self._Ji
            X = self._pose + Ji_last @ (q - self._q)
            X_dot_guess = Ji_last @ q_dot
            L, _, J, J_dot = leg_kinematics(X, X_dot_guess, p)
            if np.abs(L - q).max() < self.fk_tol and self._plausible(X):
                steps, J_dot_known = 1, True
            else:
                J_dot_known = False
        else:
            J_dot_known = False
        if not J_dot_known:
            fk = self.estimate_pose(q, ref_pose)
            if fk is None:
                return None
            X, J, steps = fk.pose, fk.jacobian, fk.iterations
        try:
            Ji = np.linalg.inv(J)  # for X_dot, inverse_dynamics and the next tick: cheaper than the solves
        except np.linalg.LinAlgError:
            return None
        if not np.abs(Ji).max() < _MAX_JINV:  # near a singularity (also catches NaN)
            return None
        X_dot = Ji @ q_dot  # X_dot = J^-1 q_dot
        if not np.abs(X_dot).max() < _MAX_POSE_RATE:  # also catches NaN
            return None
        if not J_dot_known:
            J_dot = jacobian_dot(X, X_dot, p)
        return X, X_dot, J, Ji, J_dot, steps

    def inverse_dynamics(self, X, X_dot, J, Ji, J_dot, q_dd, q_d):
        """Mbar q_dd + Cbar q_d + Gbar (S-5.11 .. S-5.14) [N] without forming Mbar, Cbar:
        J^-T (M J^-1 (q_dd - J_dot J^-1 q_d) + C J^-1 q_d + G) + M_p q_dd + F_g, F_g = m_p g u_z
        (u_z = J[:, 2]).  Same numbers as ``joint_space_dynamics`` (a test checks it), at half
        its cost: six matrix-vector products instead of seven matrix products and a second
        leg-vector evaluation."""
        M, C = mass_matrix(X, self.model), coriolis_matrix(X, X_dot, self.model)
        return self._leg_forces(M, C, J, Ji, *task_motion(Ji, J_dot, q_dd, q_d), q_dd)

    def _leg_forces(self, M, C, J, Ji, a, b, q_dd):
        """J^-T (M a + C b + G) + M_p q_dd + F_g [N]: the top moving at X_dot = b, X_dd = a,
        M and C (S-3.67, S-3.51) at its pose."""
        return (M @ a + C @ b + self._G) @ Ji + self._m_p * q_dd + self._m_p_g * J[:, 2]

    def _joint_dynamics(self, M, C, J, Ji, J_dot, q_dot):
        """(Mbar [kg], Cbar q_dot + Gbar [N]) at this pose (S-5.11 .. S-5.13) of the controller's
        model, without the payload estimate: for the observer's mechanics (fed back into the
        observer, the estimate closed a loop through s that drove it into its bounds:
        MicroLabBox, +200 kg; the observer's d takes up a payload instead) and the composite
        law's leg balance."""
        zero = np.zeros(6)
        mass = Ji.T @ M @ Ji + self._rod_masses
        return mass, self._leg_forces(M, C, J, Ji, *task_motion(Ji, J_dot, zero, q_dot), zero)

    # ------------------------------------------------------------------ the tick

    def step(self, m: StewartMeasurement) -> Command:
        """One tick: legs, leg velocities and pressures from the rig's filters, or from the
        observer (which then learns the command)."""
        if self._observer is None:
            return self._control(m, m.leg_length, m.leg_velocity, m.p1, m.p2)
        raw = m.raw_volts
        z = self._observer.estimate(raw) if raw is not None and len(raw) == 18 else None
        cmd = self._safe() if z is None else self._control(m, z[:, 0], z[:, 1], z[:, 2], z[:, 3])
        self._observer.applied(cmd.volts)
        return cmd

    def _control(self, m: StewartMeasurement, q, q_dot, P1, P2) -> Command:
        """CT from legs q [m], leg velocities q_dot [m/s], chamber pressures P1, P2 [Pa] (6,)."""
        if self._native is not None:
            return self._control_compiled(m, q, q_dot, P1, P2)
        q_l, qd_l, P1_l, P2_l = q.tolist(), q_dot.tolist(), P1.tolist(), P2.tolist()
        # NaN fails the range check; a non-finite reference reaches u, which is checked at the end
        if not (q.min() >= self._leg_lo and q.max() <= self._leg_hi
                and math.isfinite(sum(qd_l) + sum(P1_l) + sum(P2_l))):
            return self._safe()
        kinematics = self._kinematics(q, q_dot, m.ref_pose)
        if kinematics is None:
            return self._safe()
        X, X_dot, J, Ji, J_dot, steps = kinematics
        M, C = mass_matrix(X, self.model), coriolis_matrix(X, X_dot, self.model)
        if self._observer is not None or self._composite is not None:
            mass, load = self._joint_dynamics(M, C, J, Ji, J_dot, q_dot)
            if self._observer is not None:
                self._observer.dynamics(np.linalg.inv(mass), load)

        # Slotine-Li (S-5.15 .. S-5.20)
        qd_d = m.ref_leg_rate
        nu = qd_d - self.lam * (q - m.ref_leg)  # e = q - q_d
        nu_dot = m.ref_leg_accel - self.lam * (q_dot - qd_d)
        s = q_dot - nu
        if self._stribeck:  # the steady Stribeck curve (S-6.3) with the model's or the estimated levels
            fr = self._friction_model
            f_a = stribeck_friction(q_dot, np.abs(q_dot), self._stribeck_levels(), fr.v_stribeck, fr.v_stick)
        else:
            f_a = self.b_friction * q_dot
        a, b = task_motion(Ji, J_dot, nu_dot, nu)
        tau_d = self._leg_forces(M, C, J, Ji, a, b, nu_dot) + f_a - self.k_d * s
        Y = None
        if self._payload_adaptive:  # + Y m_hat, the payload's part of S-5.19
            Y = payload_regressor(Ji, a, self.model.g)
            tau_d += self._payload_estimate() * Y

        # From here on per leg, in plain Python floats: for six numbers that is several times
        # faster than numpy's per-call overhead.
        tau_l, s_l = tau_d.tolist(), s.tolist()
        v_l = qd_d.tolist() if self._reference_velocity else qd_l  # rod velocity of the inverse actuator model
        prev, dprev, yprev = self._tau_prev, self._diff_prev, self._tau_dot
        fa, fb, inv_dt = self._fa, self._fb, self._inv_dt
        k_t, k_a, A1, A2, Ps, Pr, dl2 = self._k_t, self._k_a, self._A1, self._A2, self._Ps, self._Pr, self._dl2
        bA1, bA2, bA11, bA22, V10, V20 = self._bA1, self._bA2, self._bA11, self._bA22, self._V10_lmin, self._V20_lmax
        (s1, s2, s3, s4), (w1, w2, w3, w4), (z1, z2, z3, z4) = self._c_slope, self._c_vsat, self._c_zero
        inv_me, zme, slope_neg, slope_pos, inv_md, zmd = self._dz
        l_c, lim, uh_min = self.l_c, self.u_limit, self.u_hat_min
        diff_l, tdot_l, fh_l, uh_l, hh_l, ud_l, u_l = ([0.0] * 6 for _ in range(7))
        for i in range(6):
            # tau_d_dot: filtered backward difference (module docstring)
            if prev is not None:
                d = (tau_l[i] - prev[i]) * inv_dt
                diff_l[i] = d
                tdot_l[i] = d if fb is None else fa * yprev[i] + fb * (d + dprev[i])
            # McDonell (S-5.23): F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d)
            p1, p2, x_d, qi = P1_l[i], P2_l[i], v_l[i], q_l[i]
            F_h = p1 * A1 - p2 * A2
            F_h_dot_des = tdot_l[i] - k_t[i] * s_l[i] - k_a[i] * (F_h - tau_l[i])
            # inverse actuator (S-4.21 .. S-4.25): branch by the sign of the rod velocity,
            # velocity-dependent c_i, signed orifice root dp / (dp^2 + dp_laminar^2)^(1/4)
            speed = -x_d if x_d < 0.0 else x_d
            if x_d >= 0.0:
                c_a, c_b, d1, d2 = s1 * min(speed, w1) + z1, s3 * min(speed, w3) + z3, Ps - p1, p2 - Pr
            else:
                c_a, c_b, d1, d2 = s2 * min(speed, w2) + z2, s4 * min(speed, w4) + z4, p1 - Pr, Ps - p2
            f1 = c_a * d1 / sqrt(sqrt(d1 * d1 + dl2))  # S-4.21
            f2 = -c_b * d2 / sqrt(sqrt(d2 * d2 + dl2))  # S-4.22
            V1 = V10 + A1 * qi  # V_10 + x A_1
            V2 = V20 - A2 * qi  # V_20 + (c - x) A_2
            uh = bA1 * f1 / V1 - bA2 * f2 / V2  # S-4.24
            hh = -(bA11 / V1 + bA22 / V2) * x_d  # S-4.25
            u_d = (F_h_dot_des - hh) / (uh if uh > uh_min else uh_min)  # S-5.26, u_hat guarded
            # dead-zone compensation (S-4.30), then saturation
            if u_d <= -l_c:
                u = u_d * inv_me - zme
            elif u_d < 0.0:
                u = slope_neg * u_d
            elif u_d < l_c:
                u = slope_pos * u_d
            else:
                u = u_d * inv_md + zmd
            fh_l[i], uh_l[i], hh_l[i], ud_l[i] = F_h, uh, hh, u_d
            u_l[i] = lim if u > lim else (-lim if u < -lim else u)
        if not math.isfinite(sum(u_l) + sum(fh_l)):  # a non-finite reference got this far
            return self._safe()

        self._pose, self._Ji, self._q, self._locked = X, Ji, q, True
        self._tau_prev, self._diff_prev, self._tau_dot = tau_l, diff_l, tdot_l
        self._last = {"pose": X, "pose_rate": X_dot, "tau_d": tau_d, "tau_d_dot": tdot_l, "F_h": fh_l,
                     "u_hat": uh_l, "h_hat": hh_l, "u_d": ud_l, "fk_iterations": steps,
                     "J_dot": J_dot}
        estimates = {}
        if self._observer is not None:
            estimates.update(leg_length=q, leg_velocity=q_dot, p1=P1, p2=P2)
        balance = None if self._composite is None else (mass, load, Ji, J_dot, np.array(fh_l))
        self._adapt(estimates, q_dot, Y, s, balance)
        self._last.update(estimates)
        return Command(np.array(u_l), estimates=estimates or None)

    def _control_compiled(self, m: StewartMeasurement, q, q_dot, P1, P2) -> Command:
        """``_control`` in one call of the compiled tick (native/ct.c); the observer and the
        payload update here, on its outputs."""
        v_q, v_qd, v_p1, v_p2, v_rl, v_rr, v_ra, v_rp = self._native_in
        v_q[:], v_qd[:], v_p1[:], v_p2[:] = q, q_dot, P1, P2
        v_rl[:], v_rr[:], v_ra[:], v_rp[:] = m.ref_leg, m.ref_leg_rate, m.ref_leg_accel, m.ref_pose
        if self._payload_adaptive:
            self._native.work.m_hat = self._payload_estimate()
        if self._composite is not None:
            self._native_levels[:] = self._composite.theta[-4:]
        code = self._native.step()  # 1: good, 0: failed, -1: failed after the pose (as _control)
        o = self._native_out
        if code != 0 and self._observer is not None:  # the observer's mechanics at this pose
            self._observer.dynamics(np.linalg.inv(o["obs_mass"]), o["obs_load"].copy())
        if code != 1:
            return self._safe()
        estimates = {}
        if self._observer is not None:
            estimates.update(leg_length=q, leg_velocity=q_dot, p1=P1, p2=P2)
        balance = None if self._composite is None else (
            o["obs_mass"], o["obs_load"], self._native.view("Jinv"), o["J_dot"], o["F_h"])
        self._adapt(estimates, q_dot, o["Y"].copy(), o["s"].copy(), balance)
        self._last, self._last_estimates = None, estimates
        return Command(o["u"].copy(), estimates=estimates or None)

    def _payload_estimate(self) -> float:
        """m_hat [kg] of ``payload = "adaptive"``: the Slotine-Li law's, or the composite law's."""
        return self._adaptation.mass if self._adaptation is not None else float(self._composite.theta[0])

    def _stribeck_levels(self):
        """[F_c_pos, F_s_pos, F_c_neg, F_s_neg] [N] of the friction compensation: the estimate's,
        or the model's."""
        if self._composite is not None:
            return self._composite.theta[-4:].tolist()
        fr = self._friction_model
        return [fr.F_c_pos, fr.F_s_pos, fr.F_c_neg, fr.F_s_neg]

    def _adapt(self, estimates: dict, q_dot, Y, s, balance) -> None:
        """After a good tick: log the estimates it used, then update them along s [m/s]: the
        payload's by Slotine-Li on Y [N/kg]; the composite law's on the control regressor
        [Y, Phi(q_dot)] and the tick's leg balance ``balance`` = (Mbar0, Cbar0 q_dot + Gbar0,
        J^-1, J_dot, F_h) (None without the composite law)."""
        if self._payload_adaptive:
            estimates["payload_mass"] = self._payload_estimate()
        if self._adaptation is not None:
            self._adaptation.update(Y, s)
        composite = self._composite
        if composite is None:
            return
        estimates["friction_levels"] = composite.theta[-4:].copy()
        fr = self._friction_model
        phi = stribeck_regressor(q_dot, fr.v_stribeck, fr.v_stick)
        if self._qd_prev is not None:  # q_dd by the backward difference; no update on the first tick
            mass, load, Ji, J_dot, F_h = balance
            q_dd = (q_dot - self._qd_prev) * self._inv_dt
            y = F_h - (mass @ q_dd + load)
            W, control = phi, phi
            if self._payload_adaptive:
                Y_motion = payload_regressor(Ji, task_motion(Ji, J_dot, q_dd, q_dot)[0], self.model.g)
                W, control = np.column_stack((Y_motion, phi)), np.column_stack((Y, phi))
            composite.update(control, s, W, y)
        self._qd_prev = np.array(q_dot, dtype=float)

"""Computed-torque control of the hydraulic Stewart platform in joint space (Vargas (2021),
chapter 5, gains of Table 7.5; docs/models/stewart-control.md#computed-torque): the Slotine-Li
law for the mechanical subsystem and McDonell's law for the hydraulic one.  Registered as
``stewart-ct``.  Equation numbers below are those of Vargas (2021).

Each tick uses the measured legs q, leg velocities q_dot and chamber pressures P1, P2, and
the reference; it never reads the plant's ground truth:

  pose         X = FK(q): Newton-Raphson on eq. (3.41) warm-started from the last pose (it usually
               converges in one step); X_dot = J^-1 q_dot; J_dot (``pose_estimate``)
  errors       e = q - q_d, nu = q_d_dot - Lambda e, nu_dot = q_d_dd - Lambda (q_dot - q_d_dot),
               s = q_dot - nu                                                (eqs. (5.15) .. (5.20))
  mechanical   tau_d = Mbar nu_dot + Cbar nu + Gbar + F_a_hat - K_D s,  F_a_hat = B q_dot  (eq. (5.19)),
               or with ``friction_compensation = "stribeck"`` the Stribeck curve of eq. (6.3) with
               the model's levels (e.g. identified by ``hil identify stewart``)
               Mbar, Cbar, Gbar of the controller's own model (eqs. (5.11) .. (5.13)), with J_dot
  hydraulic    F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d),  F_h = P1 A_1 - P2 A_2 (eq. (5.23))
  valve        u_d = (F_h_dot_des - h_hat) / max(u_hat, u_hat_min)                      (eq. (5.26))
               u_hat, h_hat of eqs. (4.24), (4.25): the flow branch is chosen by the sign of the
               rod velocity, with the velocity-dependent c_i (as the thesis; the plant branches
               on the valve voltage); then the
               dead-zone compensation (eq. (4.30), l_c) and the saturation at +-u_limit.

**The stages.** ``StewartCT._control`` is these functions in turn, each named for what it
computes; native/ct.c has each under the same name (ct_ prefixed), in the same order, with the
same parameter structs (the frozen dataclasses below: ``LegRange``, ``FkSettings``,
``CtGains``, ``FrictionCompensation``, ``TauDotFilter``, ``ActuatorModel``,
``DeadZoneCompensation``), so that the two read side by side:

  readings_valid          the legs within their admitted range, rates and pressures finite
  pose_estimate           X, X_dot, J, J^-1, J_dot (pose, above)
  mass_coriolis           M (eq. (3.67)), C (eq. (3.51)) of the top at the pose
  unloaded_dynamics       Mbar0, Cbar0 q_dot + Gbar0: the observer's and the composite law's
  sliding_variable        nu, nu_dot, s (errors, above)
  task_motion             the top's X_dd, X_dot along nu_dot, nu
  joint_dynamics          Mbar nu_dot + Cbar nu + Gbar (eqs. (5.11) .. (5.14))
  payload_regressor       Y (payload = "adaptive", below)
  friction_compensation   F_a_hat
  mechanical_law          tau_d (eq. (5.19))
  tau_d_rate              tau_d_dot (below)
  hydraulic_law           F_h, F_h_dot_des (eq. (5.23))
  inverse_valve_model     u_hat, h_hat (eqs. (4.21) .. (4.25))
  valve_command           u_d (eq. (5.26))
  dead_zone_compensation  eq. (4.30)
  saturation              +-u_limit

**tau_d_dot** is a filtered backward difference: d_k = (tau_d[k] - tau_d[k-1]) / h, then a
first-order low-pass at ``tau_d_dot_cutoff`` rad/s, discretised with the bilinear (Tustin)
rule. The default is 1000 rad/s, about 1 ms of lag. With the MicroLabBox I/O it takes a third
off the tick-to-tick jitter of the difference (measured by replaying the sensors of a
Trajectory 1 run: 454 -> 293 N/s rms, from the velocity dead band and the sensor noise). Set
the cutoff to 0 for the plain backward difference (that of the plain implementation of
docs/results/stewart.md#plain-implementation). Measured on Trajectory 1, any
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
sensors message as it is: the filtered legs, the three-stage velocity filter of Fig. 7.5
and the filtered pressures (with ideal I/O: the plant's own values).  "observer" takes legs,
leg velocities and pressures from ``leg_observer.LegObserver``, an extended Kalman filter on
each leg's hydraulic and mechanical model that reads the raw ADC volts of the sensors message
and the controller's own commands (its module docstring gives the model and the noise
model).  Its prediction uses Mbar^-1 and Cbar q_dot + Gbar of this tick's pose.  With the
MicroLabBox I/O it takes the joint RMSE of Trajectory 1 from 2.33 to 0.76 mm and of Trajectory
2 from 4.88 to 0.71 mm, without saturation or end-stop contact (README).

**The payload** (``payload``): "fixed", the default, is the model's ``payload_mass``.
"adaptive" estimates it online (``payload_adaptation``): tau_d gets Y m_hat, the payload's
part of eq. (5.19) (Y the regressor of the gravity and inertia terms of a point mass at the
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
residual, J and J_dot together (``pose_estimate``). Mbar nu_dot + Cbar nu + Gbar is formed with
matrix-vector products (``joint_dynamics``), never as the matrices. One J^-1 is formed per
tick, for X_dot, the dynamics and the next tick's first Newton step; on 6x6 that is cheaper
than the solves. The per-leg part (McDonell, u_hat, h_hat, dead zone, saturation) runs on
Python floats, because numpy's per-call overhead dominates on six numbers. Tests check each
against the model functions (``forward_kinematics``, ``joint_space_dynamics``, ``u_hat``,
``h_hat``, ``dead_zone_compensation``). ``hil bench controller`` measures the tick.

**Compiled** (``backend = "compiled"``, the default): the whole tick above, from
``readings_valid`` to ``saturation``, runs in C (``native/ct.c``, built at install with
plant_fmu/stewart/platform.c and friction.c, the FMU's own rotation, leg vectors, J, inertia
and Stribeck curve) in one call; the observer and the adaptation laws stay here and take its
Mbar0, Cbar0 q_dot + Gbar0, Y and F_h (the adapted levels go into its Stribeck curve before
each tick).  The numpy code is the reference: tests compare each stage's outputs to it on the
same inputs to 1e-12 (random states and a recorded run), FK, J, J_dot, Mbar, Cbar, Gbar and the
whole tick's outputs too, and a lockstep run gives the same metrics.  The controller's state
(``LastPose``, ``TauDotMemory``) then lives in the C work area.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from math import sqrt
from typing import NamedTuple

import numpy as np

from controller_service.controllers.base import (FLAG_FK_FAILED, Command, Rig, StewartMeasurement, check_names,
                                                 not_tunable, parameter, setting)
from controller_service.controllers.composite_adaptation import CompositeAdaptation, stribeck_regressor
from controller_service.controllers.leg_observer import LegObserver, ObserverNoise
from controller_service.controllers.payload_adaptation import PayloadAdaptation, payload_regressor
from controller_service.settings import is_number
from plant_fmu.params import FlowModel, StewartParams
from plant_fmu.stewart.actuator import stribeck_friction
from plant_fmu.stewart.dynamics import coriolis_matrix, mass_matrix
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


# ---------------------------------------------------------------- the stages' parameters
# Each a struct of the same name and fields in native/ct.c (and ctwork.py).


@dataclass(frozen=True)
class LegRange:
    """The admitted leg readings [m]: the stroke widened by ``leg_margin`` on both sides."""

    low: float
    high: float


@dataclass(frozen=True)
class FkSettings:
    """Newton-Raphson on eq. (3.41): converged when max |L - q| < ``tol`` [m], within ``max_iter`` steps."""

    tol: float
    max_iter: int


@dataclass(frozen=True)
class CtGains:
    """Per leg (6,): K_D [N s/m], K_T [N/m], K_A [1/s], Lambda [1/s]."""

    k_d: np.ndarray
    k_t: np.ndarray
    k_a: np.ndarray
    lam: np.ndarray


@dataclass(frozen=True)
class FrictionCompensation:
    """F_a_hat: ``b_friction`` B q_dot [N s/m], or with ``stribeck`` the steady Stribeck curve of
    the shape ``v_stribeck``, ``v_stick`` [m/s] (its levels are an input of the stage)."""

    stribeck: bool
    b_friction: float
    v_stribeck: float
    v_stick: float


@dataclass(frozen=True)
class TauDotFilter:
    """tau_d_dot's low-pass: y_k = fa y_{k-1} + fb (d_k + d_{k-1}) on the backward difference d_k
    when ``filtered`` (the Tustin rule at ``tau_d_dot_cutoff``); ``inv_dt`` 1/h [1/s]."""

    filtered: bool
    fa: float
    fb: float
    inv_dt: float

    @classmethod
    def of(cls, cutoff: float, period: float) -> TauDotFilter:
        """The filter of w / (s + w) at ``cutoff`` w [rad/s] (0: none) for ticks of ``period`` [s]."""
        if cutoff <= 0:
            return cls(False, 0.0, 0.0, 1.0 / period)
        k = 2.0 / period
        return cls(True, (k - cutoff) / (k + cutoff), cutoff / (k + cutoff), 1.0 / period)


@dataclass(frozen=True)
class FlowCoefficient:
    """c_i = slope min(|x_d|, v_sat) + zero [m^3/(s V Pa^0.5)] (eqs. (6.11) .. (6.14))."""

    slope: float
    v_sat: float
    zero: float


@dataclass(frozen=True)
class ActuatorModel:
    """The controller's model of each leg's cylinder and valve (eqs. (4.14) .. (4.25)): areas ``A1``,
    ``A2`` [m^2]; supply and return pressure ``Ps``, ``Pr`` [Pa]; ``dl2`` = dp_laminar^2 [Pa^2];
    ``bA1``, ``bA2`` = beta_c A_1, beta_c A_2 [N/m]; ``bA11``, ``bA22`` = beta_c A_1^2, beta_c
    A_2^2 [N m]; ``V10``, ``V20`` [m^3] such that V1 = V10 + A1 q, V2 = V20 - A2 q at leg length
    q; the flow coefficients ``c1`` .. ``c4``."""

    A1: float
    A2: float
    Ps: float
    Pr: float
    dl2: float
    bA1: float
    bA2: float
    bA11: float
    bA22: float
    V10: float
    V20: float
    c1: FlowCoefficient
    c2: FlowCoefficient
    c3: FlowCoefficient
    c4: FlowCoefficient

    @classmethod
    def of(cls, p: StewartParams) -> ActuatorModel:
        if p.flow_model == FlowModel.CONSTANT:
            c = [FlowCoefficient(0.0, 0.0, zero) for zero in p.c_const]
        else:
            c = [FlowCoefficient(*values) for values in zip(p.c_slope, p.c_vsat, p.c_zero)]
        return cls(A1=p.A_1, A2=p.A_2, Ps=p.P_s, Pr=p.P_r, dl2=p.dp_laminar**2, bA1=p.beta_c * p.A_1,
                   bA2=p.beta_c * p.A_2, bA11=p.beta_c * p.A_1**2, bA22=p.beta_c * p.A_2**2,
                   V10=p.V_10 - p.l_min * p.A_1,  # V1 = V_10 + (q - l_min) A_1
                   V20=p.V_20 + p.l_max * p.A_2,  # V2 = V_20 + (c - (q - l_min)) A_2
                   c1=c[0], c2=c[1], c3=c[2], c4=c[3])


@dataclass(frozen=True)
class DeadZoneCompensation:
    """Eq. (4.30) with the band ``l_c`` [V]: u = u_d ``inv_me`` - ``zme`` below -l_c, u = u_d ``inv_md``
    + ``zmd`` above l_c, ``slope_neg`` u_d and ``slope_pos`` u_d across the band."""

    inv_me: float
    zme: float
    slope_neg: float
    slope_pos: float
    inv_md: float
    zmd: float
    l_c: float

    @classmethod
    def of(cls, p: StewartParams, l_c: float) -> DeadZoneCompensation:
        zmd, zme, md, me = p.zmd, abs(p.zme), p.md, p.me
        return cls(inv_me=1.0 / me, zme=zme, slope_neg=(zme + l_c / me) / l_c, slope_pos=(zmd + l_c / md) / l_c,
                   inv_md=1.0 / md, zmd=zmd, l_c=l_c)


# ---------------------------------------------------------------- the state between ticks


class LastPose(NamedTuple):
    """The last good tick's pose [m, rad], its J^-1 and its legs q [m]; ``locked``: that tick was
    the last one (the next may take the tracking step)."""

    pose: np.ndarray
    Ji: np.ndarray
    q: np.ndarray
    locked: bool


class TauDotMemory(NamedTuple):
    """The last good tick's tau_d [N], difference and tau_d_dot [N/s] (6 each); ``has_prev``
    False: there is none (the first tick, or the first after a failure)."""

    tau_d: list
    difference: list
    tau_d_dot: list
    has_prev: bool


NO_TAU_D = TauDotMemory([0.0] * 6, [0.0] * 6, [0.0] * 6, False)


# ---------------------------------------------------------------- the stages' outputs


class PoseEstimate(NamedTuple):
    X: np.ndarray  # pose [m, rad]
    X_dot: np.ndarray  # J^-1 q_dot [m/s, rad/s]
    J: np.ndarray
    Ji: np.ndarray  # J^-1
    J_dot: np.ndarray
    steps: int  # Newton steps


class MassCoriolis(NamedTuple):
    M: np.ndarray  # eq. (3.67) [kg, kg m^2]
    C: np.ndarray  # eq. (3.51) [kg/s, kg m^2/s]


class UnloadedDynamics(NamedTuple):
    mass: np.ndarray  # Mbar0 [kg]
    load: np.ndarray  # Cbar0 q_dot + Gbar0 [N]


class SlidingVariable(NamedTuple):
    nu: np.ndarray  # [m/s]
    nu_dot: np.ndarray  # [m/s^2]
    s: np.ndarray  # [m/s]


class TaskMotion(NamedTuple):
    a: np.ndarray  # X_dd [m/s^2, rad/s^2]
    b: np.ndarray  # X_dot [m/s, rad/s]


class TauDotRate(NamedTuple):
    difference: list  # the backward difference [N/s]
    tau_d_dot: list  # filtered [N/s]


class HydraulicForces(NamedTuple):
    F_h: list  # [N]
    F_h_dot_des: list  # [N/s]


class ForceRateModel(NamedTuple):
    """F_h_dot = u_hat u + h_hat."""

    u_hat: list  # [N/(s V)]
    h_hat: list  # [N/s]


# ---------------------------------------------------------------- the stages, in the tick's order
# Each a function of the same name (ct_ prefixed) in native/ct.c.  The vector stages run on
# numpy arrays (6,) [SI]; from tau_d_rate on, per leg on lists of six Python floats.


def readings_valid(legs: LegRange, q, q_dot, P1, P2) -> bool:
    """Every leg reading q [m] within ``legs`` (NaN is not) and the rates [m/s] and pressures [Pa]
    finite.  A non-finite reference reaches u, which the tick checks at the end."""
    return bool(q.min() >= legs.low and q.max() <= legs.high
                and math.isfinite(sum(q_dot.tolist()) + sum(P1.tolist()) + sum(P2.tolist())))


def pose_estimate(p: StewartParams, fk: FkSettings, last: LastPose, q, q_dot, ref_pose) -> PoseEstimate | None:
    """The pose of the measured legs q [m] at rates q_dot [m/s], or None on failure.

    While tracking (``last.locked``), the first Newton evaluation (L and J at the last pose) is
    the last tick's, so the first step is X = X_last + J_last^-1 (q - q_last), and one pass of
    ``leg_kinematics`` at X gives the residual, J and J_dot together.  When max |L - q| < tol
    it has converged (the usual case: the legs move about 0.1 mm per tick and the residual
    after the step is ~1e-8 m).  J_dot is then taken along X_dot = J_last^-1 q_dot, which
    differs from J^-1 q_dot by O(h |J_dot| / |J|), about 1e-4 relative.  Otherwise, and when
    re-acquiring, ``forward_kinematics`` iterates to convergence from the last pose, the
    reference pose ``ref_pose``, the home pose, and J_dot is taken along J^-1 q_dot.  A pose
    must be one of this machine (``_plausible``), J^-1 and X_dot not beyond the singularity
    bounds."""
    tracked = _tracking_step(p, fk, last, q, q_dot) if last.locked else None
    if tracked is not None:
        X, J, J_dot, steps = tracked
    else:
        fk_result = _converged_pose(p, fk, q, (last.pose, ref_pose, np.array(p.pose_start, dtype=float)))
        if fk_result is None:
            return None
        X, J, J_dot, steps = fk_result.pose, fk_result.jacobian, None, fk_result.iterations
    try:
        Ji = np.linalg.inv(J)  # for X_dot, the dynamics and the next tick: cheaper than the solves
    except np.linalg.LinAlgError:
        return None
    if not np.abs(Ji).max() < _MAX_JINV:  # near a singularity (also catches NaN)
        return None
    X_dot = Ji @ q_dot  # X_dot = J^-1 q_dot
    if not np.abs(X_dot).max() < _MAX_POSE_RATE:  # also catches NaN
        return None
    if J_dot is None:
        J_dot = jacobian_dot(X, X_dot, p)
    return PoseEstimate(X, X_dot, J, Ji, J_dot, steps)


def _tracking_step(p: StewartParams, fk: FkSettings, last: LastPose, q, q_dot):
    """(X, J, J_dot, 1) of the tracking step of ``pose_estimate`` if it has converged, else None."""
    X = last.pose + last.Ji @ (q - last.q)
    L, _, J, J_dot = leg_kinematics(X, last.Ji @ q_dot, p)
    if np.abs(L - q).max() < fk.tol and _plausible(X):
        return X, J, J_dot, 1
    return None


def _converged_pose(p: StewartParams, fk: FkSettings, q, starts):
    """The first plausible converged ``forward_kinematics`` result from ``starts`` in turn, or None."""
    for start in starts:
        if start is None:
            continue
        result = forward_kinematics(q, start, p, tol=fk.tol, max_iter=fk.max_iter)
        if result.converged and _plausible(result.pose):
            return result
    return None


def _plausible(X) -> bool:
    """A pose of this machine: the top above the base, |alpha|, |beta| < 1.5 rad."""
    return X[2] > 0.0 and abs(X[3]) < 1.5 and abs(X[4]) < 1.5


def mass_coriolis(p: StewartParams, X, X_dot) -> MassCoriolis:
    """M (eq. (3.67)) and C (eq. (3.51)) of the top at pose X moving at X_dot."""
    return MassCoriolis(mass_matrix(X, p), coriolis_matrix(X, X_dot, p))


def unloaded_dynamics(p: StewartParams, body: MassCoriolis, pose: PoseEstimate, q_dot) -> UnloadedDynamics:
    """(Mbar0 [kg], Cbar0 q_dot + Gbar0 [N]) at this pose (eqs. (5.11) .. (5.13)) of the controller's
    model, without the payload estimate: for the observer's mechanics (fed back into the
    observer, the estimate closed a loop through s that drove it into its bounds: MicroLabBox,
    +200 kg; the observer's d takes up a payload instead) and the composite law's leg balance."""
    zero = np.zeros(6)
    mass = pose.Ji.T @ body.M @ pose.Ji + p.m_p * np.eye(6)  # + M_p (eq. (5.11))
    load = joint_dynamics(p, body, pose.J, pose.Ji, task_motion(pose.Ji, pose.J_dot, zero, q_dot), zero)
    return UnloadedDynamics(mass, load)


def sliding_variable(gains: CtGains, q, q_dot, ref_leg, ref_rate, ref_accel) -> SlidingVariable:
    """Slotine-Li (eqs. (5.15) .. (5.20)): e = q - q_d, nu = q_d_dot - Lambda e,
    nu_dot = q_d_dd - Lambda (q_dot - q_d_dot), s = q_dot - nu."""
    nu = ref_rate - gains.lam * (q - ref_leg)
    nu_dot = ref_accel - gains.lam * (q_dot - ref_rate)
    return SlidingVariable(nu, nu_dot, q_dot - nu)


def task_motion(Ji: np.ndarray, J_dot: np.ndarray, q_dd: np.ndarray, q_d: np.ndarray) -> TaskMotion:
    """The top's X_dd = a = J^-1 (q_dd - J_dot b) and X_dot = b = J^-1 q_d for leg rates q_d [m/s]
    and accelerations q_dd [m/s^2] (eq. (3.14) and its derivative)."""
    b = Ji @ q_d
    return TaskMotion(Ji @ (q_dd - J_dot @ b), b)


def joint_dynamics(p: StewartParams, body: MassCoriolis, J, Ji, motion: TaskMotion, q_dd) -> np.ndarray:
    """Mbar q_dd + Cbar q_d + Gbar (eqs. (5.11) .. (5.14)) [N] for the top moving as ``motion`` (that of
    q_dd, q_d), without forming Mbar, Cbar: J^-T (M a + C b + G) + M_p q_dd + F_g, F_g = m_p g u_z
    (u_z = J[:, 2]).  Six matrix-vector products."""
    top = body.M @ motion.a + body.C @ motion.b
    top[2] += (p.m + p.payload_mass) * p.g  # + G (eq. (3.66), as gravity_vector)
    return top @ Ji + p.m_p * q_dd + (p.m_p * p.g) * J[:, 2]


# payload_regressor (payload_adaptation.py): Y = J^-T [a_x, a_y, a_z + g, 0, 0, 0] [N/kg]


def friction_compensation(friction: FrictionCompensation, levels, q_dot) -> np.ndarray:
    """F_a_hat [N] at the leg rates q_dot: B q_dot, or the steady Stribeck curve (eq. (6.3)) of
    ``levels`` (F_c_pos, F_s_pos, F_c_neg, F_s_neg) [N] (``stribeck_friction``, the plant's)."""
    if friction.stribeck:
        return stribeck_friction(q_dot, np.abs(q_dot), levels, friction.v_stribeck, friction.v_stick)
    return friction.b_friction * q_dot


def mechanical_law(gains: CtGains, dynamics, F_a, s, Y, m_hat: float) -> np.ndarray:
    """tau_d = Mbar nu_dot + Cbar nu + Gbar + F_a_hat - K_D s (eq. (5.19)) [N], + Y m_hat [kg] unless
    ``Y`` is None (the fixed payload)."""
    tau_d = dynamics + F_a - gains.k_d * s
    if Y is not None:
        tau_d += m_hat * Y
    return tau_d


def tau_d_rate(tau_filter: TauDotFilter, memory: TauDotMemory, tau_d: list) -> TauDotRate:
    """tau_d_dot [N/s] (module docstring): d = (tau_d - tau_d_prev) / h, then y = fa y' + fb (d + d')
    when filtered; both 0 without a previous tau_d."""
    if not memory.has_prev:
        return TauDotRate([0.0] * 6, [0.0] * 6)
    inv_dt = tau_filter.inv_dt
    d = [(tau - prev) * inv_dt for tau, prev in zip(tau_d, memory.tau_d)]
    if not tau_filter.filtered:
        return TauDotRate(d, list(d))
    fa, fb = tau_filter.fa, tau_filter.fb
    return TauDotRate(d, [fa * y + fb * (di + dp) for y, di, dp in zip(memory.tau_d_dot, d, memory.difference)])


def hydraulic_law(gains: CtGains, actuator: ActuatorModel, P1, P2, s, tau_d, tau_d_dot) -> HydraulicForces:
    """McDonell (eq. (5.23)): F_h = P1 A_1 - P2 A_2 [N] (eq. (4.18)),
    F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d) [N/s]."""
    A1, A2 = actuator.A1, actuator.A2
    F_h = [p1 * A1 - p2 * A2 for p1, p2 in zip(P1, P2)]
    F_h_dot_des = [rate - k_t * s_i - k_a * (force - tau) for rate, k_t, s_i, k_a, force, tau
                   in zip(tau_d_dot, gains.k_t.tolist(), s, gains.k_a.tolist(), F_h, tau_d)]
    return HydraulicForces(F_h, F_h_dot_des)


def inverse_valve_model(actuator: ActuatorModel, q, x_d, P1, P2) -> ForceRateModel:
    """u_hat [N/(s V)] and h_hat [N/s] of F_h_dot = u_hat u + h_hat (eqs. (4.21) .. (4.25)) at legs q
    [m], rod velocities x_d [m/s] and pressures P1, P2 [Pa]: the flow branch by the sign of x_d,
    velocity-dependent c_i, the signed orifice root dp / (dp^2 + dp_laminar^2)^(1/4)."""
    m = actuator
    Ps, Pr, dl2, A1, A2, V10, V20 = m.Ps, m.Pr, m.dl2, m.A1, m.A2, m.V10, m.V20
    bA1, bA2, bA11, bA22 = m.bA1, m.bA2, m.bA11, m.bA22
    (s1, w1, z1), (s2, w2, z2), (s3, w3, z3), (s4, w4, z4) = (
        (c.slope, c.v_sat, c.zero) for c in (m.c1, m.c2, m.c3, m.c4))
    u_hat, h_hat = [], []
    for qi, v, p1, p2 in zip(q, x_d, P1, P2):
        speed = -v if v < 0.0 else v
        if v >= 0.0:
            c_a, c_b, d1, d2 = s1 * min(speed, w1) + z1, s3 * min(speed, w3) + z3, Ps - p1, p2 - Pr
        else:
            c_a, c_b, d1, d2 = s2 * min(speed, w2) + z2, s4 * min(speed, w4) + z4, p1 - Pr, Ps - p2
        f1 = c_a * d1 / sqrt(sqrt(d1 * d1 + dl2))  # eq. (4.21)
        f2 = -c_b * d2 / sqrt(sqrt(d2 * d2 + dl2))  # eq. (4.22)
        V1 = V10 + A1 * qi  # V_10 + x A_1
        V2 = V20 - A2 * qi  # V_20 + (c - x) A_2
        u_hat.append(bA1 * f1 / V1 - bA2 * f2 / V2)  # eq. (4.24)
        h_hat.append(-(bA11 / V1 + bA22 / V2) * v)  # eq. (4.25)
    return ForceRateModel(u_hat, h_hat)


def valve_command(u_hat_min: float, F_h_dot_des, u_hat, h_hat) -> list:
    """u_d = (F_h_dot_des - h_hat) / max(u_hat, u_hat_min) [V] (eq. (5.26))."""
    return [(rate - h) / (u if u > u_hat_min else u_hat_min) for rate, u, h in zip(F_h_dot_des, u_hat, h_hat)]


def dead_zone_compensation(dz: DeadZoneCompensation, u_d) -> list:
    """The command [V] that the valve's dead zone turns into u_d (eq. (4.30)), linear across the
    band |u_d| < l_c."""
    l_c = dz.l_c
    u = []
    for v in u_d:
        if v <= -l_c:
            u.append(v * dz.inv_me - dz.zme)
        elif v < 0.0:
            u.append(dz.slope_neg * v)
        elif v < l_c:
            u.append(dz.slope_pos * v)
        else:
            u.append(v * dz.inv_md + dz.zmd)
    return u


def saturation(u_limit: float, u) -> list:
    """u clipped to +-u_limit [V]."""
    return [u_limit if v > u_limit else (-u_limit if v < -u_limit else v) for v in u]


# ---------------------------------------------------------------- the controller


class StewartCT:
    """Computed-torque controller (module docstring), registered as ``stewart-ct``."""

    kind = "stewart"

    PARAMETERS = ("k_d", "k_t", "k_a", "lam", "b_friction", "friction_compensation", "l_c", "u_limit", "u_hat_min",
                  "tau_d_dot_cutoff", "actuator_velocity", "fk_tol", "fk_max_iter", "leg_margin", "model",
                  "velocity_estimator", "observer_position_noise", "observer_pressure_noise", "observer_flow_noise",
                  "observer_flow_speed_noise", "observer_disturbance_noise", "payload", "payload_gain",
                  "payload_bounds", "friction_gain", "friction_high", "adaptation_forgetting", "adaptation_weight",
                  "adaptation_cutoff", "backend")

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "stewart-ct", self.PARAMETERS)
        self.gains = CtGains(k_d=_diagonal(parameters, "k_d", 500.0), k_t=_diagonal(parameters, "k_t", 200.0),
                             k_a=_diagonal(parameters, "k_a", 50.0), lam=_diagonal(parameters, "lam", 300.0))
        b_friction = parameter(parameters, "b_friction", 1500.0)  # N s/m, F_a_hat = B x_d
        l_c = abs(parameter(parameters, "l_c", 0.05))  # V
        self.u_limit = parameter(parameters, "u_limit", 10.0)  # V
        self.u_hat_min = parameter(parameters, "u_hat_min", 1000.0)  # N/(s V)
        tau_d_dot_cutoff = parameter(parameters, "tau_d_dot_cutoff", 1000.0)  # rad/s, 0: unfiltered
        fk_tol = parameter(parameters, "fk_tol", 1e-6)  # m
        fk_max_iter = int(parameter(parameters, "fk_max_iter", 10))
        leg_margin = parameter(parameters, "leg_margin", 0.01)  # m
        for name, value in (("l_c", l_c), ("u_limit", self.u_limit), ("u_hat_min", self.u_hat_min),
                            ("fk_tol", fk_tol)):
            if not value > 0:
                raise ValueError(f"controller.parameters.{name} must be > 0")
        if fk_max_iter < 1 or tau_d_dot_cutoff < 0 or leg_margin < 0:
            raise ValueError("controller.parameters: fk_max_iter must be >= 1, tau_d_dot_cutoff and leg_margin >= 0")
        velocity = setting(parameters, "actuator_velocity", "str", "measured", choices=("measured", "reference"))
        self._reference_velocity = velocity == "reference"
        compensation = setting(parameters, "friction_compensation", "str", "viscous",
                               choices=("viscous", "stribeck", "adaptive"))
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
        self._observer = _leg_observer(parameters, p, rig)
        self.dt = rig.period
        self._inv_dt = 1.0 / self.dt
        self._safe_volts = np.zeros(6)
        # the stages' parameters
        self.legs = LegRange(p.l_min - leg_margin, p.l_max + leg_margin)
        self.fk = FkSettings(fk_tol, fk_max_iter)
        self.friction = FrictionCompensation(compensation != "viscous", b_friction, p.v_stribeck, p.v_stick)
        self.tau_filter = TauDotFilter.of(tau_d_dot_cutoff, self.dt)
        self.actuator = ActuatorModel.of(p)
        self.dead_zone = DeadZoneCompensation.of(p, l_c)
        backend = setting(parameters, "backend", "str", "compiled", choices=("compiled", "numpy"))
        self._native = self._native_work() if backend == "compiled" else None
        self.reset()

    def _native_work(self):
        """The compiled tick's work area with this controller's parameters."""
        from controller_service.controllers.native.ctwork import NativeCT

        p, n = self.model, NativeCT()
        w = n.work
        n.set(w.model, base=base_joints(p), top=top_joints(p), mass=p.m + p.payload_mass,
              inertia=(p.I_x, p.I_y, p.I_z), m_p=p.m_p, g=p.g, home=p.pose_start)
        for name in ("legs", "fk", "gains", "friction", "tau_filter", "actuator", "dead_zone"):
            n.set(getattr(w, name), **asdict(getattr(self, name)))
        n.set(w, u_hat_min=self.u_hat_min, u_limit=self.u_limit, reference_velocity=self._reference_velocity,
              payload_adaptive=self._payload_adaptive,
              # out.unloaded: Mbar0 and Cbar0 q_dot + Gbar0 for the observer and the composite law's leg balance
              unloaded=self._observer is not None or self._composite is not None)
        n.set(w.levels, **dict(zip(("F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg"), self._model_levels())))
        self._native_in = tuple(n.view(f"in.{name}") for name in ("q", "q_dot", "P1", "P2", "ref_leg", "ref_rate",
                                                                  "ref_accel", "ref_pose"))
        self._native_levels = n.view("levels")  # F_c_pos, F_s_pos, F_c_neg, F_s_neg [N]
        self._native_out = {name: n.view(f"out.{name}") for name in (
            "u", "pose.X", "pose.X_dot", "pose.Ji", "pose.J_dot", "tau_d", "sliding.s", "Y", "rate.tau_d_dot",
            "hydraulic.F_h", "valve.u_hat", "valve.h_hat", "u_d", "unloaded.mass", "unloaded.load")}
        return n

    TUNABLE = ("k_d", "k_t", "k_a", "lam")

    def tunables(self) -> dict:
        """The gains, tunable live: six numbers each, one per leg."""
        return {name: getattr(self.gains, name).tolist() for name in self.TUNABLE}

    def tune(self, name: str, value) -> None:
        """A gain, live (one number for every leg, or six); checked as at start."""
        if name not in self.TUNABLE:
            raise not_tunable(name, "stewart-ct", self.TUNABLE)
        self.gains = replace(self.gains, **{name: _diagonal({name: value}, name, 0.0)})
        if self._native is not None:
            self._native.set(self._native.work.gains, **asdict(self.gains))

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
            self._last = {"pose": o["pose.X"].copy(), "pose_rate": o["pose.X_dot"].copy(),
                          "tau_d": o["tau_d"].copy(), "tau_d_dot": o["rate.tau_d_dot"].tolist(),
                          "F_h": o["hydraulic.F_h"].tolist(), "u_hat": o["valve.u_hat"].tolist(),
                          "h_hat": o["valve.h_hat"].tolist(), "u_d": o["u_d"].tolist(),
                          "fk_iterations": self._native.work.out.pose.steps, "J_dot": o["pose.J_dot"].copy(),
                          **self._last_estimates}
        return self._last

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        home = np.array(self.model.pose_start, dtype=float)
        self._last_pose = LastPose(home, np.zeros((6, 6)), np.zeros(6), False)  # pose_estimate's first start: home
        self._tau_memory = NO_TAU_D
        self._last = {}  # intermediate values of the last tick (``last``); None: the compiled tick's
        self._last_estimates = {}
        if self._native is not None:
            w = self._native.work
            self._native.set(w.last, pose=home, locked=0)
            self._native.set(w.memory, has_prev=0, difference=0.0, tau_d_dot=0.0)
        if self._observer is not None:
            self._observer.reset()
        if self._adaptation is not None:
            self._adaptation.reset()
        if self._composite is not None:
            self._composite.reset()
        self._qd_prev = None  # q_dot of the last good tick, for the composite law's q_dd

    def _safe(self) -> Command:
        """The safe command (every valve at 0 V); the next tick re-acquires the pose and has no
        previous tau_d."""
        self._last_pose = self._last_pose._replace(locked=False)
        self._tau_memory = NO_TAU_D
        self._qd_prev = None
        if self._native is not None:
            self._native.work.last.locked = self._native.work.memory.has_prev = 0
        return Command(self._safe_volts.copy(), FLAG_FK_FAILED)

    # ------------------------------------------------------------------ pieces

    def inverse_dynamics(self, X, X_dot, J, Ji, J_dot, q_dd, q_d):
        """Mbar q_dd + Cbar q_d + Gbar (eqs. (5.11) .. (5.14)) [N] (``joint_dynamics`` at pose X moving at
        X_dot).  Same numbers as ``joint_space_dynamics`` (a test checks it), at half its cost:
        six matrix-vector products instead of seven matrix products and a second leg-vector
        evaluation."""
        return joint_dynamics(self.model, mass_coriolis(self.model, X, X_dot), J, Ji, task_motion(Ji, J_dot, q_dd, q_d),
                              q_dd)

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
        """CT from legs q [m], leg velocities q_dot [m/s], chamber pressures P1, P2 [Pa] (6,): the
        stages in turn, as ct_step of native/ct.c."""
        if self._native is not None:
            return self._control_compiled(m, q, q_dot, P1, P2)
        p = self.model
        if not readings_valid(self.legs, q, q_dot, P1, P2):
            return self._safe()
        pose = pose_estimate(p, self.fk, self._last_pose, q, q_dot, m.ref_pose)
        if pose is None:
            return self._safe()
        body = mass_coriolis(p, pose.X, pose.X_dot)
        unloaded = None
        if self._observer is not None or self._composite is not None:
            unloaded = unloaded_dynamics(p, body, pose, q_dot)
            if self._observer is not None:
                self._observer.dynamics(np.linalg.inv(unloaded.mass), unloaded.load)
        sliding = sliding_variable(self.gains, q, q_dot, m.ref_leg, m.ref_leg_rate, m.ref_leg_accel)
        motion = task_motion(pose.Ji, pose.J_dot, sliding.nu_dot, sliding.nu)
        dynamics = joint_dynamics(p, body, pose.J, pose.Ji, motion, sliding.nu_dot)
        Y = payload_regressor(pose.Ji, motion.a, p.g) if self._payload_adaptive else None
        F_a = friction_compensation(self.friction, self._stribeck_levels(), q_dot)
        m_hat = self._payload_estimate() if Y is not None else 0.0
        tau_d = mechanical_law(self.gains, dynamics, F_a, sliding.s, Y, m_hat)
        # From here on per leg, in plain Python floats: for six numbers that is several times
        # faster than numpy's per-call overhead.
        tau_l, s_l, P1_l, P2_l = tau_d.tolist(), sliding.s.tolist(), P1.tolist(), P2.tolist()
        rate = tau_d_rate(self.tau_filter, self._tau_memory, tau_l)
        hydraulic = hydraulic_law(self.gains, self.actuator, P1_l, P2_l, s_l, tau_l, rate.tau_d_dot)
        x_d = m.ref_leg_rate if self._reference_velocity else q_dot  # the rod velocity of the inverse model
        valve = inverse_valve_model(self.actuator, q.tolist(), x_d.tolist(), P1_l, P2_l)
        u_d = valve_command(self.u_hat_min, hydraulic.F_h_dot_des, valve.u_hat, valve.h_hat)
        u = saturation(self.u_limit, dead_zone_compensation(self.dead_zone, u_d))
        if not math.isfinite(sum(u) + sum(hydraulic.F_h)):  # a non-finite reference got this far
            return self._safe()

        self._last_pose = LastPose(pose.X, pose.Ji, q, True)
        self._tau_memory = TauDotMemory(tau_l, rate.difference, rate.tau_d_dot, True)
        self._last = {"pose": pose.X, "pose_rate": pose.X_dot, "tau_d": tau_d, "tau_d_dot": rate.tau_d_dot,
                      "F_h": hydraulic.F_h, "u_hat": valve.u_hat, "h_hat": valve.h_hat, "u_d": u_d,
                      "fk_iterations": pose.steps, "J_dot": pose.J_dot}
        estimates = {}
        if self._observer is not None:
            estimates.update(leg_length=q, leg_velocity=q_dot, p1=P1, p2=P2)
        balance = None if self._composite is None else (
            unloaded.mass, unloaded.load, pose.Ji, pose.J_dot, np.array(hydraulic.F_h))
        self._adapt(estimates, q_dot, Y, sliding.s, balance)
        self._last.update(estimates)
        return Command(np.array(u), estimates=estimates or None)

    def _control_compiled(self, m: StewartMeasurement, q, q_dot, P1, P2) -> Command:
        """``_control`` in one call of the compiled tick (native/ct.c); the observer and the
        adaptation laws update here, on its outputs."""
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
            self._observer.dynamics(np.linalg.inv(o["unloaded.mass"]), o["unloaded.load"].copy())
        if code != 1:
            return self._safe()
        estimates = {}
        if self._observer is not None:
            estimates.update(leg_length=q, leg_velocity=q_dot, p1=P1, p2=P2)
        balance = None if self._composite is None else (
            o["unloaded.mass"], o["unloaded.load"], o["pose.Ji"], o["pose.J_dot"], o["hydraulic.F_h"])
        self._adapt(estimates, q_dot, o["Y"].copy(), o["sliding.s"].copy(), balance)
        self._last, self._last_estimates = None, estimates
        return Command(o["u"].copy(), estimates=estimates or None)

    def _payload_estimate(self) -> float:
        """m_hat [kg] of ``payload = "adaptive"``: the Slotine-Li law's, or the composite law's."""
        return self._adaptation.mass if self._adaptation is not None else float(self._composite.theta[0])

    def _model_levels(self) -> list:
        """[F_c_pos, F_s_pos, F_c_neg, F_s_neg] [N] of the controller's model."""
        p = self.model
        return [p.F_c_pos, p.F_s_pos, p.F_c_neg, p.F_s_neg]

    def _stribeck_levels(self):
        """[F_c_pos, F_s_pos, F_c_neg, F_s_neg] [N] of the friction compensation: the estimate's,
        or the model's."""
        if self._composite is not None:
            return self._composite.theta[-4:].tolist()
        return self._model_levels()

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
        fr = self.friction
        phi = stribeck_regressor(q_dot, fr.v_stribeck, fr.v_stick)
        if self._qd_prev is not None:  # q_dd by the backward difference; no update on the first tick
            mass, load, Ji, J_dot, F_h = balance
            q_dd = (q_dot - self._qd_prev) * self._inv_dt
            y = F_h - (mass @ q_dd + load)
            W, control = phi, phi
            if self._payload_adaptive:
                Y_motion = payload_regressor(Ji, task_motion(Ji, J_dot, q_dd, q_dot).a, self.model.g)
                W, control = np.column_stack((Y_motion, phi)), np.column_stack((Y, phi))
            composite.update(control, s, W, y)
        self._qd_prev = np.array(q_dot, dtype=float)

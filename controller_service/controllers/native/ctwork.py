"""ctypes binding of the compiled CT tick (ct.c): one ``Structure`` per C struct, member by
member (``CtWork``'s layout is checked against the library's at load), and ``NativeCT``, one
controller's work area with numpy views on it, its tick and each of its stages on its own (the
stages of stewart_ct.py, under the same names)."""

from __future__ import annotations

import ctypes
import functools
from ctypes import POINTER, Structure, byref, c_double, c_int, c_size_t, c_void_p
from pathlib import Path

import numpy as np

from controller_service.controllers.native.build import BUILD_DIR, LIBRARY

D6 = c_double * 6
D66 = (c_double * 6) * 6
D63 = (c_double * 3) * 6


# ---- parameters (stewart_ct.py's dataclasses of the same names)

class CtModel(Structure):
    _fields_ = [("base", D63), ("top", D63), ("mass", c_double), ("inertia", c_double * 3), ("m_p", c_double),
                ("g", c_double), ("home", D6)]


class LegRange(Structure):
    _fields_ = [("low", c_double), ("high", c_double)]


class FkSettings(Structure):
    _fields_ = [("tol", c_double), ("max_iter", c_int), ("pad", c_int)]


class CtGains(Structure):
    _fields_ = [("k_d", D6), ("k_t", D6), ("k_a", D6), ("lam", D6)]


class StribeckLevels(Structure):
    _fields_ = [("F_c_pos", c_double), ("F_s_pos", c_double), ("F_c_neg", c_double), ("F_s_neg", c_double)]


class FrictionCompensation(Structure):
    _fields_ = [("stribeck", c_int), ("pad", c_int), ("b_friction", c_double), ("v_stribeck", c_double),
                ("v_stick", c_double)]


class TauDotFilter(Structure):
    _fields_ = [("filtered", c_int), ("pad", c_int), ("fa", c_double), ("fb", c_double), ("inv_dt", c_double)]


class FlowCoefficient(Structure):
    _fields_ = [("slope", c_double), ("v_sat", c_double), ("zero", c_double)]


class ActuatorModel(Structure):
    _fields_ = [(name, c_double) for name in ("A1", "A2", "Ps", "Pr", "dl2", "bA1", "bA2", "bA11", "bA22", "V10",
                                              "V20")] + [(name, FlowCoefficient) for name in ("c1", "c2", "c3", "c4")]


class DeadZoneCompensation(Structure):
    _fields_ = [(name, c_double) for name in ("inv_me", "zme", "slope_neg", "slope_pos", "inv_md", "zmd", "l_c")]


# ---- state

class LastPose(Structure):
    _fields_ = [("pose", D6), ("Ji", D66), ("q", D6), ("locked", c_int), ("pad", c_int)]


class TauDotMemory(Structure):
    _fields_ = [("tau_d", D6), ("difference", D6), ("tau_d_dot", D6), ("has_prev", c_int), ("pad", c_int)]


# ---- inputs and the stages' outputs

class CtInputs(Structure):
    _fields_ = [(name, D6) for name in ("q", "q_dot", "P1", "P2", "ref_leg", "ref_rate", "ref_accel", "ref_pose")]


class PoseEstimate(Structure):
    _fields_ = [("X", D6), ("X_dot", D6), ("J", D66), ("Ji", D66), ("J_dot", D66), ("steps", c_int), ("pad", c_int)]


class MassCoriolis(Structure):
    _fields_ = [("M", D66), ("C", D66)]


class UnloadedDynamics(Structure):
    _fields_ = [("mass", D66), ("load", D6)]


class SlidingVariable(Structure):
    _fields_ = [("nu", D6), ("nu_dot", D6), ("s", D6)]


class TaskMotion(Structure):
    _fields_ = [("a", D6), ("b", D6)]


class TauDotRate(Structure):
    _fields_ = [("difference", D6), ("tau_d_dot", D6)]


class HydraulicForces(Structure):
    _fields_ = [("F_h", D6), ("F_h_dot_des", D6)]


class ForceRateModel(Structure):
    _fields_ = [("u_hat", D6), ("h_hat", D6)]


class CtStages(Structure):
    """Every stage's outputs of the last tick, in stage order."""

    _fields_ = [("pose", PoseEstimate), ("body", MassCoriolis), ("unloaded", UnloadedDynamics),
                ("sliding", SlidingVariable), ("motion", TaskMotion), ("dynamics", D6), ("Y", D6), ("F_a", D6),
                ("tau_d", D6), ("rate", TauDotRate), ("hydraulic", HydraulicForces), ("valve", ForceRateModel),
                ("u_d", D6), ("u_compensated", D6), ("u", D6)]


class CtWork(Structure):
    """ct.c's CtWork: parameters, options, adapted parameters, state, inputs and outputs of one
    controller (SI units)."""

    _fields_ = [("model", CtModel), ("legs", LegRange), ("fk", FkSettings), ("gains", CtGains),
                ("friction", FrictionCompensation), ("tau_filter", TauDotFilter), ("actuator", ActuatorModel),
                ("dead_zone", DeadZoneCompensation), ("u_hat_min", c_double), ("u_limit", c_double),
                ("reference_velocity", c_int), ("unloaded", c_int), ("payload_adaptive", c_int), ("pad", c_int),
                ("levels", StribeckLevels), ("m_hat", c_double), ("last", LastPose), ("memory", TauDotMemory),
                ("in", CtInputs), ("out", CtStages)]


_LAYOUT = ("model", "legs", "fk", "gains", "friction", "tau_filter", "actuator", "dead_zone", "u_hat_min",
           "reference_velocity", "levels", "m_hat", "last", "memory", "in", "out")  # the order of ct_layout


def _layout() -> tuple:
    """(sizeof, offsets) of CtWork as ct_layout gives them."""
    offsets = [getattr(CtWork, name).offset for name in _LAYOUT]
    return ctypes.sizeof(CtWork), offsets + [CtWork.out.offset + CtStages.u.offset]


def _array(*shape):
    return np.ctypeslib.ndpointer(dtype=np.float64, shape=shape, flags="C_CONTIGUOUS")


def _pointers(*types):
    return [POINTER(t) for t in types]


def _signatures() -> dict:
    """name -> (argtypes, restype) of the library's entry points."""
    a6, a66 = _array(6), _array(6, 6)
    return {
        "ct_layout": ([POINTER(c_size_t)], c_size_t),
        "ct_step": ([c_void_p], c_int),
        "ct_forward_kinematics": ([POINTER(CtModel), a6, a6, c_double, c_int, a6, a66, POINTER(c_int)], c_int),
        "ct_leg_kinematics": ([POINTER(CtModel), a6, a6, a6, a66, a66], None),
        "ct_joint_space": ([POINTER(CtModel), a6, a6, a66, a66, a66, a66, a6], c_int),
        # the stages, in the tick's order
        "ct_readings_valid": ([POINTER(LegRange), a6, a6, a6, a6], c_int),
        "ct_pose_estimate": (_pointers(CtModel, FkSettings, LastPose) + [a6, a6, a6, POINTER(PoseEstimate)], c_int),
        "ct_mass_coriolis": ([POINTER(CtModel), a6, a6, POINTER(MassCoriolis)], None),
        "ct_unloaded_dynamics": (_pointers(CtModel, MassCoriolis, PoseEstimate) + [a6, POINTER(UnloadedDynamics)],
                                 None),
        "ct_sliding_variable": ([POINTER(CtGains), a6, a6, a6, a6, a6, POINTER(SlidingVariable)], None),
        "ct_task_motion": ([a66, a66, a6, a6, POINTER(TaskMotion)], None),
        "ct_joint_dynamics": (_pointers(CtModel, MassCoriolis) + [a66, a66, POINTER(TaskMotion), a6, a6], None),
        "ct_payload_regressor": ([a66, a6, c_double, a6], None),
        "ct_friction_compensation": (_pointers(FrictionCompensation, StribeckLevels) + [a6, a6], None),
        "ct_mechanical_law": ([POINTER(CtGains), a6, a6, a6, c_void_p, c_double, a6], None),
        "ct_tau_d_rate": (_pointers(TauDotFilter, TauDotMemory) + [a6, POINTER(TauDotRate)], None),
        "ct_hydraulic_law": (_pointers(CtGains, ActuatorModel) + [a6] * 5 + [POINTER(HydraulicForces)], None),
        "ct_inverse_valve_model": ([POINTER(ActuatorModel)] + [a6] * 4 + [POINTER(ForceRateModel)], None),
        "ct_valve_command": ([c_double, a6, a6, a6, a6], None),
        "ct_dead_zone_compensation": ([POINTER(DeadZoneCompensation), a6, a6], None),
        "ct_saturation": ([c_double, a6, a6], None),
    }


@functools.lru_cache(maxsize=1)
def library(path: Path | None = None) -> ctypes.CDLL:
    """The compiled tick, built at install (``python -m controller_service.controllers.native.build``
    rebuilds it); its struct layout is checked against ``CtWork``."""
    path = path or BUILD_DIR / LIBRARY
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: reinstall the package (pip install -e .) or run "
                                "python -m controller_service.controllers.native.build")
    lib = ctypes.CDLL(str(path))
    for name, (argtypes, restype) in _signatures().items():
        function = getattr(lib, name)
        function.argtypes, function.restype = argtypes, restype
    offsets = (c_size_t * (len(_LAYOUT) + 1))()
    size = lib.ct_layout(offsets)
    if (size, list(offsets)) != _layout():
        raise RuntimeError(f"{path}: its CtWork layout differs from ctwork.CtWork (rebuild it)")
    return lib


def _vector(values) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=float)


def arrays(struct: Structure) -> dict:
    """The fields of a ctypes struct by name: arrays as numpy arrays (copies), numbers and
    nested structs as they are."""
    fields = {}
    for name, _ in struct._fields_:
        value = getattr(struct, name)
        if name != "pad":
            fields[name] = np.ctypeslib.as_array(value).copy() if isinstance(value, ctypes.Array) else value
    return fields


class NativeCT:
    """One controller's work area in C and numpy views on it (``view("out.u")``): write the
    inputs, ``step()``, read the outputs; or call one stage on given inputs."""

    def __init__(self):
        self.lib = library()
        self.work = CtWork()
        self.address = ctypes.addressof(self.work)
        self._step = self.lib.ct_step
        self._views: dict[str, np.ndarray] = {}

    def view(self, name: str) -> np.ndarray:
        """The array field ``name`` (dotted for a nested one, e.g. "out.pose.X"), or a struct of
        doubles, as a numpy array sharing the work area's memory."""
        if name not in self._views:
            value = self.work
            for part in name.split("."):
                value = getattr(value, part)
            if isinstance(value, Structure):  # of doubles only, e.g. "levels"
                value = (c_double * (ctypes.sizeof(value) // ctypes.sizeof(c_double))).from_buffer(value)
            self._views[name] = np.ctypeslib.as_array(value)
        return self._views[name]

    def set(self, struct: Structure, **values) -> None:
        """Set fields of ``struct`` (a member of the work area): numbers, arrays or, for a
        nested struct, a dict of its fields."""
        for name, value in values.items():
            current = getattr(struct, name)
            if isinstance(current, Structure):
                self.set(current, **value)
            elif isinstance(current, (int, float)):
                setattr(struct, name, type(current)(value))
            else:
                np.ctypeslib.as_array(current)[...] = value

    def step(self) -> int:
        """One tick of ct_step: 1 with the volts in view("out.u"); 0 on failure, -1 on failure after
        the pose (out.unloaded is this tick's)."""
        return self._step(self.address)

    # ---- the stages on given inputs, for the tests against the numpy reference (stewart_ct.py's
    # functions of the same names, the parameters the work area's)

    def readings_valid(self, q, q_dot, P1, P2) -> bool:
        return bool(self.lib.ct_readings_valid(byref(self.work.legs), *map(_vector, (q, q_dot, P1, P2))))

    def pose_estimate(self, last: LastPose, q, q_dot, ref_pose) -> PoseEstimate | None:
        out = PoseEstimate()
        ok = self.lib.ct_pose_estimate(byref(self.work.model), byref(self.work.fk), byref(last),
                                       *map(_vector, (q, q_dot, ref_pose)), byref(out))
        return out if ok else None

    def mass_coriolis(self, X, X_dot) -> MassCoriolis:
        out = MassCoriolis()
        self.lib.ct_mass_coriolis(byref(self.work.model), _vector(X), _vector(X_dot), byref(out))
        return out

    def unloaded_dynamics(self, body: MassCoriolis, pose: PoseEstimate, q_dot) -> UnloadedDynamics:
        out = UnloadedDynamics()
        self.lib.ct_unloaded_dynamics(byref(self.work.model), byref(body), byref(pose), _vector(q_dot), byref(out))
        return out

    def sliding_variable(self, q, q_dot, ref_leg, ref_rate, ref_accel) -> SlidingVariable:
        out = SlidingVariable()
        self.lib.ct_sliding_variable(byref(self.work.gains), *map(_vector, (q, q_dot, ref_leg, ref_rate, ref_accel)),
                                     byref(out))
        return out

    def task_motion(self, Ji, J_dot, q_dd, q_d) -> TaskMotion:
        out = TaskMotion()
        self.lib.ct_task_motion(*map(_vector, (Ji, J_dot, q_dd, q_d)), byref(out))
        return out

    def joint_dynamics(self, body: MassCoriolis, J, Ji, motion: TaskMotion, q_dd) -> np.ndarray:
        out = np.empty(6)
        self.lib.ct_joint_dynamics(byref(self.work.model), byref(body), _vector(J), _vector(Ji), byref(motion),
                                   _vector(q_dd), out)
        return out

    def payload_regressor(self, Ji, a, g: float) -> np.ndarray:
        out = np.empty(6)
        self.lib.ct_payload_regressor(_vector(Ji), _vector(a), g, out)
        return out

    def friction_compensation(self, levels, q_dot) -> np.ndarray:
        """F_a_hat [N] for ``levels`` (F_c_pos, F_s_pos, F_c_neg, F_s_neg) [N]."""
        out = np.empty(6)
        self.lib.ct_friction_compensation(byref(self.work.friction), byref(StribeckLevels(*levels)), _vector(q_dot),
                                          out)
        return out

    def mechanical_law(self, dynamics, F_a, s, Y, m_hat: float) -> np.ndarray:
        """tau_d [N]; ``Y`` None for the fixed payload."""
        out, Y = np.empty(6), None if Y is None else _vector(Y)
        self.lib.ct_mechanical_law(byref(self.work.gains), *map(_vector, (dynamics, F_a, s)),
                                   None if Y is None else Y.ctypes.data, m_hat, out)
        return out

    def tau_d_rate(self, memory: TauDotMemory, tau_d) -> TauDotRate:
        out = TauDotRate()
        self.lib.ct_tau_d_rate(byref(self.work.tau_filter), byref(memory), _vector(tau_d), byref(out))
        return out

    def hydraulic_law(self, P1, P2, s, tau_d, tau_d_dot) -> HydraulicForces:
        out = HydraulicForces()
        self.lib.ct_hydraulic_law(byref(self.work.gains), byref(self.work.actuator),
                                  *map(_vector, (P1, P2, s, tau_d, tau_d_dot)), byref(out))
        return out

    def inverse_valve_model(self, q, x_d, P1, P2) -> ForceRateModel:
        out = ForceRateModel()
        self.lib.ct_inverse_valve_model(byref(self.work.actuator), *map(_vector, (q, x_d, P1, P2)), byref(out))
        return out

    def valve_command(self, F_h_dot_des, u_hat, h_hat) -> np.ndarray:
        out = np.empty(6)
        self.lib.ct_valve_command(self.work.u_hat_min, *map(_vector, (F_h_dot_des, u_hat, h_hat)), out)
        return out

    def dead_zone_compensation(self, u_d) -> np.ndarray:
        out = np.empty(6)
        self.lib.ct_dead_zone_compensation(byref(self.work.dead_zone), _vector(u_d), out)
        return out

    def saturation(self, u) -> np.ndarray:
        out = np.empty(6)
        self.lib.ct_saturation(self.work.u_limit, _vector(u), out)
        return out

    # ---- pieces below the stages

    def forward_kinematics(self, L, start, tol: float, max_iter: int):
        """(converged, pose, J, iterations) of Newton-Raphson on Vargas (2021), eq. (3.41) from ``start``."""
        X, J, it = np.empty(6), np.empty((6, 6)), c_int(0)
        ok = self.lib.ct_forward_kinematics(byref(self.work.model), _vector(L), _vector(start), tol, max_iter, X, J,
                                            byref(it))
        return bool(ok), X, J, it.value

    def leg_kinematics(self, X, X_dot):
        """(L, J, J_dot) of pose X [m, rad] moving at X_dot."""
        L, J, J_dot = np.empty(6), np.empty((6, 6)), np.empty((6, 6))
        self.lib.ct_leg_kinematics(byref(self.work.model), _vector(X), _vector(X_dot), L, J, J_dot)
        return L, J, J_dot

    def joint_space(self, X, X_dot, J, J_dot):
        """(Mbar, Cbar, Gbar) of Vargas (2021), eqs. (5.11) .. (5.13), or None if J is singular."""
        Mbar, Cbar, Gbar = np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
        if self.lib.ct_joint_space(byref(self.work.model), _vector(X), _vector(X_dot), _vector(J), _vector(J_dot),
                                   Mbar, Cbar, Gbar):
            return None
        return Mbar, Cbar, Gbar

"""ctypes binding of the compiled CT tick (ct.c): ``CtWork`` mirrors its struct field by
field (checked against the library's sizeof and offsets at load), ``NativeCT`` holds one
controller's work area with numpy views on its inputs and outputs."""

from __future__ import annotations

import ctypes
import functools
from ctypes import c_double, c_int, c_size_t, c_void_p
from pathlib import Path

import numpy as np

from controller_service.controllers.native.build import BUILD_DIR, LIBRARY

D6 = c_double * 6
D66 = (c_double * 6) * 6
D63 = (c_double * 3) * 6
D4 = c_double * 4

_FIELDS = [
    # model
    ("base", D63), ("top", D63), ("mass", c_double), ("inertia", c_double * 3), ("m_p", c_double),
    ("g", c_double), ("home", D6), ("leg_lo", c_double), ("leg_hi", c_double),
    ("k_d", D6), ("k_t", D6), ("k_a", D6), ("lam", D6), ("b_friction", c_double), ("stribeck", D6),
    ("fa", c_double), ("fb", c_double), ("inv_dt", c_double), ("A1", c_double), ("A2", c_double),
    ("Ps", c_double), ("Pr", c_double), ("dl2", c_double), ("bA1", c_double), ("bA2", c_double),
    ("bA11", c_double), ("bA22", c_double), ("V10", c_double), ("V20", c_double),
    ("c_slope", D4), ("c_vsat", D4), ("c_zero", D4), ("dz", D6), ("l_c", c_double), ("u_limit", c_double),
    ("u_hat_min", c_double), ("fk_tol", c_double),
    # state
    ("pose", D6), ("Ji", D66), ("q_last", D6), ("tau_prev", D6), ("diff_prev", D6), ("tau_dot", D6),
    # inputs
    ("q", D6), ("q_dot", D6), ("P1", D6), ("P2", D6), ("ref_leg", D6), ("ref_rate", D6), ("ref_accel", D6),
    ("ref_pose", D6), ("m_hat", c_double),
    # outputs
    ("u", D6), ("X", D6), ("X_dot", D6), ("J", D66), ("Jinv", D66), ("J_dot", D66), ("tau_d", D6), ("s", D6),
    ("Y", D6), ("tdot", D6), ("F_h", D6), ("u_hat", D6), ("h_hat", D6), ("u_d", D6), ("obs_mass", D66),
    ("obs_load", D6),
    ("fk_max_iter", c_int), ("use_stribeck", c_int), ("filtered", c_int), ("reference_velocity", c_int),
    ("observer", c_int), ("adaptive", c_int), ("locked", c_int), ("has_prev", c_int), ("steps", c_int),
    ("pad", c_int),
]


class CtWork(ctypes.Structure):
    """ct.c's CtWork: model, gains, state, inputs and outputs of one controller (SI units)."""

    _fields_ = _FIELDS


def _pointer(*shape):
    return np.ctypeslib.ndpointer(dtype=np.float64, shape=shape, flags="C_CONTIGUOUS")


@functools.lru_cache(maxsize=1)
def library(path: Path | None = None) -> ctypes.CDLL:
    """The compiled tick, built at install (``python -m controller_service.controllers.native.build``
    rebuilds it); its struct layout is checked against ``CtWork``."""
    path = path or BUILD_DIR / LIBRARY
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: reinstall the package (pip install -e .) or run "
                                "python -m controller_service.controllers.native.build")
    lib = ctypes.CDLL(str(path))
    for name in ("ct_work_size", "ct_offset_pad", "ct_offset_u"):
        getattr(lib, name).restype = c_size_t
    if (lib.ct_work_size(), lib.ct_offset_pad(), lib.ct_offset_u()) != (
            ctypes.sizeof(CtWork), CtWork.pad.offset, CtWork.u.offset):
        raise RuntimeError(f"{path}: its CtWork layout differs from ctwork.CtWork (rebuild it)")
    lib.ct_step.argtypes = [c_void_p]
    lib.ct_step.restype = c_int
    lib.ct_forward_kinematics.argtypes = [c_void_p, _pointer(6), _pointer(6), c_double, c_int, _pointer(6),
                                          _pointer(6, 6), ctypes.POINTER(c_int)]
    lib.ct_forward_kinematics.restype = c_int
    lib.ct_leg_kinematics.argtypes = [c_void_p, _pointer(6), _pointer(6), _pointer(6), _pointer(6, 6),
                                      _pointer(6, 6)]
    lib.ct_leg_kinematics.restype = None
    lib.ct_mass_coriolis.argtypes = [c_void_p, _pointer(6), _pointer(6), _pointer(6, 6), _pointer(6, 6)]
    lib.ct_mass_coriolis.restype = None
    lib.ct_joint_space.argtypes = [c_void_p, _pointer(6), _pointer(6), _pointer(6, 6), _pointer(6, 6),
                                   _pointer(6, 6), _pointer(6, 6), _pointer(6)]
    lib.ct_joint_space.restype = c_int
    return lib


class NativeCT:
    """One controller's work area in C and numpy views on it (``view(name)``): write the
    inputs, ``step()``, read the outputs."""

    def __init__(self):
        self.lib = library()
        self.work = CtWork()
        self.address = ctypes.addressof(self.work)
        self._step = self.lib.ct_step
        self._views: dict[str, np.ndarray] = {}

    def view(self, name: str) -> np.ndarray:
        """The field ``name`` as a numpy array sharing the struct's memory."""
        if name not in self._views:
            self._views[name] = np.ctypeslib.as_array(getattr(self.work, name))
        return self._views[name]

    def set(self, **values) -> None:
        """Set model fields (numbers or arrays)."""
        for name, value in values.items():
            current = getattr(self.work, name)
            if isinstance(current, (int, float)):
                setattr(self.work, name, type(current)(value))
            else:
                self.view(name)[...] = value

    def step(self) -> int:
        """One tick of ct_step: 1 with the volts in view("u"); 0 on failure, -1 on failure after
        the pose (obs_mass and obs_load are this tick's)."""
        return self._step(self.address)

    # ---- the pieces, for the tests against the numpy reference

    def forward_kinematics(self, L, start, tol: float, max_iter: int):
        """(converged, pose, J, iterations) of Newton-Raphson on S-3.41 from ``start``."""
        X, J, it = np.empty(6), np.empty((6, 6)), c_int(0)
        ok = self.lib.ct_forward_kinematics(self.address, np.ascontiguousarray(L, float),
                                            np.ascontiguousarray(start, float), tol, max_iter, X, J,
                                            ctypes.byref(it))
        return bool(ok), X, J, it.value

    def leg_kinematics(self, X, X_dot):
        """(L, J, J_dot) of pose X [m, rad] moving at X_dot."""
        L, J, J_dot = np.empty(6), np.empty((6, 6)), np.empty((6, 6))
        self.lib.ct_leg_kinematics(self.address, np.ascontiguousarray(X, float), np.ascontiguousarray(X_dot, float),
                                   L, J, J_dot)
        return L, J, J_dot

    def mass_coriolis(self, X, X_dot):
        """(M, C) (S-3.67, S-3.51) at pose X moving at X_dot."""
        M, C = np.empty((6, 6)), np.empty((6, 6))
        self.lib.ct_mass_coriolis(self.address, np.ascontiguousarray(X, float), np.ascontiguousarray(X_dot, float),
                                  M, C)
        return M, C

    def joint_space(self, X, X_dot, J, J_dot):
        """(Mbar, Cbar, Gbar) of S-5.11 .. S-5.13, or None if J is singular."""
        Mbar, Cbar, Gbar = np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
        if self.lib.ct_joint_space(self.address, np.ascontiguousarray(X, float), np.ascontiguousarray(X_dot, float),
                                   np.ascontiguousarray(J, float), np.ascontiguousarray(J_dot, float),
                                   Mbar, Cbar, Gbar):
            return None
        return Mbar, Cbar, Gbar

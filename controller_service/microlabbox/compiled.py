"""The I/O chains run in C (``io_chain.c``, built at install by ``build.py``): every channel
of one tick in one call through ctypes.

:class:`CompiledStewartIO` and :class:`CompiledArmIO` are :class:`StewartIO` and
:class:`ArmIO` with ``reset``, ``sense`` and ``actuate`` in C: the numpy classes set up
every figure (gains, offsets, filter coefficients, the noise generator) and stay the
reference the tests compare against, bit for bit.  The noise is the reference's: the same
generator's blocks of ticks, handed to C one block at a time.

ctypes (stdlib) rather than cffi or numba: a call with its pointers prepared costs about
0.4 us, as cffi's; numba would add about 2 s of import and compilation to every process.
``PyDLL`` keeps the GIL over the call (a few microseconds), so no other thread of the
bridge can step in between.
"""

from __future__ import annotations

import ctypes
from ctypes import c_double, c_int, c_void_p
from functools import cache

import numpy as np

from controller_service.microlabbox.arm import N_JOINTS, ArmIO
from controller_service.microlabbox.build import LIBRARY
from controller_service.microlabbox.signals import LowPass, Noise, Quantizer
from controller_service.microlabbox.stewart import N_LEGS, StewartIO

N_SENSORS = 3 * N_LEGS


class _Quantizer(ctypes.Structure):
    _fields_ = [("on", c_int), ("relative", c_int), ("lo", c_double), ("lsb", c_double),
                ("inv_lsb", c_double), ("code_min", c_double), ("code_max", c_double)]


class _LowPass(ctypes.Structure):
    _fields_ = [("on", c_int)] + [(name, c_double * N_SENSORS) for name in ("b0", "b1", "a1", "z")]


class _NoiseBlock(ctypes.Structure):
    _fields_ = [("row", c_void_p), ("rows_left", c_int)]


class _StewartChain(ctypes.Structure):
    _fields_ = [
        ("gain", c_double * N_SENSORS), ("bias_sensor", c_double * N_SENSORS),
        ("noise", _NoiseBlock), ("adc", _Quantizer),
        ("conv_lo", c_int), ("conv_hi", c_int),
        ("bias", c_double * N_SENSORS), ("inv_gain", c_double * N_SENSORS),
        ("filt_lo", c_int), ("filt_hi", c_int), ("lp", _LowPass),
        ("estimator", c_int), ("inv_dt", c_double), ("deadband", c_double),
        ("lp1", _LowPass), ("lp2", _LowPass), ("previous", c_double * N_LEGS),
        ("command_lp", _LowPass), ("saturation", c_int), ("saturation_limit", c_double),
        ("dac", _Quantizer), ("started", c_int),
    ]


class _ArmChain(ctypes.Structure):
    _fields_ = [
        ("encoder", c_int), ("counts_per_rad", c_double), ("rad_per_count", c_double),
        ("noise", _NoiseBlock), ("tacho_gain", c_double), ("adc", _Quantizer),
        ("saturation", c_int), ("saturation_limit", c_double), ("dac", _Quantizer),
        ("amplifier_gain", c_double),
    ]


@cache
def _library() -> ctypes.PyDLL:
    if not LIBRARY.exists():
        raise FileNotFoundError(f"{LIBRARY} is missing: install the project (pip install .) "
                                "or run `python -m controller_service.microlabbox.build`")
    lib = ctypes.PyDLL(str(LIBRARY))
    for name, result, n_args in (("stewart_reset", None, 3), ("stewart_sense", c_int, 3),
                                 ("stewart_actuate", None, 3), ("arm_sense", c_int, 3),
                                 ("arm_actuate", None, 3)):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = result, [c_void_p] * n_args
    return lib


def _quantizer(q: Quantizer | None) -> _Quantizer:
    if q is None:
        return _Quantizer(on=0)
    if q._k0 is not None:  # the reference's codes counted from 0 V
        return _Quantizer(on=1, relative=1, lo=q.lo, lsb=q.lsb, inv_lsb=q._inv_lsb, code_min=q._k0,
                          code_max=q._k0 + q._cmax)
    return _Quantizer(on=1, relative=0, lo=q.lo, lsb=q.lsb, inv_lsb=q._inv_lsb, code_min=0.0, code_max=q._cmax)


def _low_pass(f: LowPass | None) -> _LowPass:
    out = _LowPass(on=int(f is not None))
    if f is not None:
        n = f.n_channels
        out.b0[:n], out.b1[:n], out.a1[:n] = f._b0.tolist(), f._b1.tolist(), f._a1.tolist()
    return out


class _Buffers:
    """The arrays one chain's C calls read and write, with their addresses."""

    def __init__(self, **sizes: int):
        for name, size in sizes.items():
            a = np.zeros(size)
            setattr(self, name, a)
            setattr(self, name + "_p", a.ctypes.data)


class _NoiseFeed:
    """Hands the reference's noise to a chain's ``NoiseBlock``, one block of ticks at a time."""

    def __init__(self, noise: Noise | None, block: _NoiseBlock):
        self._noise, self._c = noise, block
        self._rows = None  # the block C reads; kept alive here
        if noise is not None:
            self.refill()

    def refill(self) -> None:
        self._rows = np.ascontiguousarray(self._noise.block())
        self._c.row, self._c.rows_left = self._rows.ctypes.data, self._rows.shape[0]


#: where each array of a sensors message lies in a chain's output buffer, in the message's order
_STEWART_SPANS = tuple((i * N_LEGS, (i + 1) * N_LEGS) for i in range(4)) + ((4 * N_LEGS, 4 * N_LEGS + N_SENSORS),)
_ARM_SPANS = ((0, N_JOINTS), (N_JOINTS, 2 * N_JOINTS), (2 * N_JOINTS, 4 * N_JOINTS))


def _split(out: np.ndarray, spans) -> list[list[float]]:
    # one tolist and list slices: lists of floats copy several times faster into protobuf than arrays
    flat = out.tolist()
    return [flat[a:b] for a, b in spans]


class CompiledStewartIO(StewartIO):
    """:class:`StewartIO` with its per-tick chain in C (module docstring)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        c = self._c = _StewartChain()
        c.gain[:], c.bias_sensor[:] = self._gain.tolist(), self._bias_sensor.tolist()
        c.bias[:], c.inv_gain[:] = self._bias.tolist(), self._inv_gain.tolist()
        c.adc = _quantizer(self.adc)
        if self._conv is not None:
            c.conv_lo, c.conv_hi = self._conv.start, self._conv.stop
        if self._filt is not None:
            c.filt_lo, c.filt_hi = self._filt.start, self._filt.stop
        c.lp = _low_pass(self._lp)
        if self._vel is not None:
            c.estimator, c.inv_dt, c.deadband = 1, self._vel._inv_dt, self._vel.deadband
            c.lp1, c.lp2 = _low_pass(self._vel.lp1), _low_pass(self._vel.lp2)
        c.command_lp = _low_pass(self._cmd_lp)
        if self._sat is not None:
            c.saturation, c.saturation_limit = 1, self._sat.limit
        c.dac = _quantizer(self.dac)
        self._feed = _NoiseFeed(self._noise, c.noise)
        self._c_p = ctypes.addressof(c)
        self._buf = _Buffers(plant=4 * N_LEGS, out=4 * N_LEGS + N_SENSORS, command=N_LEGS, applied=N_LEGS)
        self._lib = _library()

    def reset(self, leg_length, leg_velocity=None, p1=None, p2=None, command=0.0) -> None:
        zeros = np.zeros(N_LEGS)
        np.concatenate([zeros if a is None else a for a in (leg_length, leg_velocity, p1, p2)],
                       out=self._buf.plant)
        self._buf.command[:] = command
        self._lib.stewart_reset(self._c_p, self._buf.plant_p, self._buf.command_p)

    def _sense(self, leg_length, leg_velocity, p1, p2) -> np.ndarray:
        """The chain's output buffer after one tick: the four measured arrays, then the raw volts."""
        b = self._buf
        np.concatenate((leg_length, leg_velocity, p1, p2), out=b.plant)
        if self._lib.stewart_sense(self._c_p, b.plant_p, b.out_p):
            self._feed.refill()
        return b.out

    def sense(self, leg_length, leg_velocity, p1, p2) -> tuple[dict[str, np.ndarray], np.ndarray]:
        out = self._sense(leg_length, leg_velocity, p1, p2).copy()
        values = {"leg_length": out[:N_LEGS], "leg_velocity": out[N_LEGS:2 * N_LEGS],
                  "p1": out[2 * N_LEGS:3 * N_LEGS], "p2": out[3 * N_LEGS:4 * N_LEGS]}
        return values, out[4 * N_LEGS:]

    def sense_lists(self, leg_length, leg_velocity, p1, p2) -> list[list[float]]:
        """:meth:`sense` as lists of floats, leg_length, leg_velocity, p1, p2 and raw volts, the
        order of the sensors message's arrays (:func:`~controller_service.protocol.measurement.sensors_message`)."""
        return _split(self._sense(leg_length, leg_velocity, p1, p2), _STEWART_SPANS)

    def actuate(self, volts) -> np.ndarray:
        b = self._buf
        b.command[:] = volts
        self._lib.stewart_actuate(self._c_p, b.command_p, b.applied_p)
        return b.applied.copy()


class CompiledArmIO(ArmIO):
    """:class:`ArmIO` with its per-tick chain in C (module docstring)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        c = self._c = _ArmChain(encoder=int(self._encoder), counts_per_rad=self.counts_per_rad,
                                rad_per_count=self.rad_per_count, tacho_gain=self.tacho_gain,
                                adc=_quantizer(self.adc), dac=_quantizer(self.dac),
                                amplifier_gain=self.amplifier_gain)
        if self._sat is not None:
            c.saturation, c.saturation_limit = 1, self._sat.limit
        self._feed = _NoiseFeed(self._noise, c.noise)
        self._c_p = ctypes.addressof(c)
        self._buf = _Buffers(plant=2 * N_JOINTS, out=4 * N_JOINTS, command=N_JOINTS, torque=N_JOINTS)
        self._lib = _library()

    def _sense(self, theta, theta_dot) -> np.ndarray:
        """The chain's output buffer after one tick: angles, velocities, then the raw readings."""
        b = self._buf
        np.concatenate((theta, theta_dot), out=b.plant)
        if self._lib.arm_sense(self._c_p, b.plant_p, b.out_p):
            self._feed.refill()
        return b.out

    def sense(self, theta, theta_dot) -> tuple[dict[str, np.ndarray], np.ndarray]:
        out = self._sense(theta, theta_dot).copy()
        return {"theta": out[:N_JOINTS], "theta_dot": out[N_JOINTS:2 * N_JOINTS]}, out[2 * N_JOINTS:]

    def sense_lists(self, theta, theta_dot) -> list[list[float]]:
        """:meth:`sense` as lists of floats, theta, theta_dot and raw readings (the sensors
        message's arrays in order)."""
        return _split(self._sense(theta, theta_dot), _ARM_SPANS)

    def actuate(self, volts) -> np.ndarray:
        b = self._buf
        b.command[:] = volts
        self._lib.arm_actuate(self._c_p, b.command_p, b.torque_p)
        return b.torque.copy()

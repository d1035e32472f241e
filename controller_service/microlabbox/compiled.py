"""The I/O chain run in C (``io_chain.c``, built at install by ``build.py``): every channel of
one tick in one call through ctypes.

:class:`CompiledChain` is :class:`~controller_service.microlabbox.chain.IOChain` with
``reset``, ``sense`` and ``actuate`` in C: the numpy class sets up every figure (gains,
offsets, filter coefficients, the noise generator) and stays the reference the tests compare
against, bit for bit.  The noise is the reference's: the same generator's blocks of ticks,
handed to C one block at a time.

ctypes (stdlib) rather than cffi or numba: a call with its pointers prepared costs about
0.4 us, as cffi's; numba would add about 2 s of import and compilation to every process.
``PyDLL`` keeps the GIL over the call (a few microseconds), so no other thread of the
bridge can step in between.
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, c_double, c_int, c_void_p
from functools import cache

import numpy as np

from controller_service.microlabbox.build import LIBRARY
from controller_service.microlabbox.chain import IOChain
from controller_service.microlabbox.signals import LowPass, Quantizer, butter1


class _Quantizer(ctypes.Structure):
    _fields_ = [("on", c_int), ("relative", c_int), ("lo", c_double), ("lsb", c_double),
                ("inv_lsb", c_double), ("code_min", c_double), ("code_max", c_double)]


class _LowPass(ctypes.Structure):
    _fields_ = [("on", c_int), ("b0", c_double), ("b1", c_double), ("a1", c_double), ("z", c_double)]


class _NoiseBlock(ctypes.Structure):
    _fields_ = [("row", c_void_p), ("rows_left", c_int), ("width", c_int)]


class _Sensor(ctypes.Structure):
    _fields_ = [("source", c_int), ("derived_from", c_int), ("raw", c_int), ("convert", c_int),
                ("noise_column", c_int), ("gain", c_double), ("bias_sensor", c_double), ("bias", c_double),
                ("inv_gain", c_double), ("converter", _Quantizer), ("filter", _LowPass), ("inv_dt", c_double),
                ("deadband", c_double), ("previous", c_double), ("rate_filter", _LowPass),
                ("rate_filter_2", _LowPass)]


class _Actuator(ctypes.Structure):
    _fields_ = [("filter", _LowPass), ("saturation", c_int), ("limit", c_double), ("dac", _Quantizer),
                ("scale", c_double), ("offset", c_double)]


class _Chain(ctypes.Structure):
    _fields_ = [("n_sensors", c_int), ("n_raw", c_int), ("n_actuators", c_int), ("sensors", POINTER(_Sensor)),
                ("actuators", POINTER(_Actuator)), ("noise", _NoiseBlock), ("started", c_int)]


@cache
def _library() -> ctypes.PyDLL:
    if not LIBRARY.exists():
        raise FileNotFoundError(f"{LIBRARY} is missing: install the project (pip install .) "
                                "or run `python -m controller_service.microlabbox.build`")
    lib = ctypes.PyDLL(str(LIBRARY))
    for name, result, n_args in (("chain_reset", None, 4), ("chain_sense", c_int, 4), ("chain_actuate", None, 3)):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = result, [c_void_p] * n_args
    return lib


def _quantizer(q) -> _Quantizer:
    """A converter of the reference (a Quantizer, "encoder" or "none"), or a DAC (a Quantizer or None)."""
    if q == "encoder":  # whole counts, no span
        return _Quantizer(on=1, relative=1, lo=0.0, lsb=1.0, inv_lsb=1.0, code_min=-np.inf, code_max=np.inf)
    if not isinstance(q, Quantizer):
        return _Quantizer(on=0)
    if q._k0 is not None:  # the reference's codes counted from 0 V
        return _Quantizer(on=1, relative=1, lo=q.lo, lsb=q.lsb, inv_lsb=q._inv_lsb, code_min=q._k0,
                          code_max=q._k0 + q._cmax)
    return _Quantizer(on=1, relative=0, lo=q.lo, lsb=q.lsb, inv_lsb=q._inv_lsb, code_min=0.0, code_max=q._cmax)


def _low_pass(f: LowPass | None, i: int = 0) -> _LowPass:
    if f is None:
        return _LowPass(on=0)
    return _LowPass(on=1, b0=f._b0[i], b1=f._b1[i], a1=f._a1[i])


class _NoiseFeed:
    """Hands the reference's noise to the chain's ``NoiseBlock``, one block of ticks at a time."""

    def __init__(self, chain: IOChain, block: _NoiseBlock):
        self._noise, self._c = chain._noise, block
        self._rows = None  # the block C reads; kept alive here
        if self._noise is not None:
            block.width = len(chain.noise_columns)
            self.refill()

    def refill(self) -> None:
        self._rows = np.ascontiguousarray(self._noise.block())
        self._c.row, self._c.rows_left = self._rows.ctypes.data, self._rows.shape[0]

    def rescale(self, column: int, std: float) -> None:
        """Noise column ``column`` at ``std`` [V] from the next tick on: the rows C has not read
        yet scaled to it, and the blocks to come drawn at it."""
        old = float(self._noise._std[column])
        left = self._c.rows_left
        if left and old > 0:
            self._rows[-left:, column] *= std / old
        self._noise._std[column] = std


class CompiledChain(IOChain):
    """:class:`IOChain` with its per-tick chain in C (module docstring).  :meth:`sense_at`
    reads the plant's values from a fixed buffer (the rig's: the FMU's output array) and
    returns the output buffer, which the next call overwrites."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        sensors = self.channels.sensors
        n, n_raw, n_act = len(sensors), len(self._measured), len(self.channels.actuators)
        self._sensors = (_Sensor * n)()
        filtered = {j: k for k, j in enumerate(self._filtered)}
        for j, i in enumerate(self._measured):
            self._sensors[i] = _Sensor(
                source=self.sources[i], derived_from=-1, raw=j, convert=int(self._convert[j]),
                noise_column=self.noise_columns.index(j) if self._noise is not None and j in self.noise_columns else -1,
                gain=self._gain[j], bias_sensor=self._bias_sensor[j], bias=self._bias[j], inv_gain=self._inv_gain[j],
                converter=_quantizer(self._converter.quantizers[j]),
                filter=_low_pass(self._lp, filtered[j]) if j in filtered else _LowPass(on=0))
        for (i, source), rate in zip(self._derived, self._rates):
            self._sensors[i] = _Sensor(source=self.sources[i], derived_from=source, raw=-1, noise_column=-1,
                                       inv_dt=rate.inv_dt, deadband=rate.deadband,
                                       rate_filter=_low_pass(rate.lp1), rate_filter_2=_low_pass(rate.lp2))
        self._actuators = (_Actuator * n_act)()
        cmd_filtered = {j: k for k, j in enumerate(self._cmd_filtered)}
        for j, a in enumerate(self.channels.actuators):
            self._actuators[j] = _Actuator(
                filter=_low_pass(self._cmd_lp, cmd_filtered[j]) if j in cmd_filtered else _LowPass(on=0),
                saturation=int(a.saturation), limit=a.limit, dac=_quantizer(self._dac[j]),
                scale=self._scale[j], offset=self._offset[j])
        c = self._c = _Chain(n_sensors=n, n_raw=n_raw, n_actuators=n_act, sensors=self._sensors,
                             actuators=self._actuators)
        self._feed = _NoiseFeed(self, c.noise)
        self._c_p = ctypes.addressof(c)
        self._lib = _library()
        self.out = np.zeros(n + n_raw)  # the values of every channel, then the raw readings
        self._out_p = self.out.ctypes.data
        self._zeros, self._command, self._applied = (np.zeros(max(n_act, 1)) for _ in range(3))
        self._zeros_p, self._command_p, self._applied_p = (a.ctypes.data for a in (self._zeros, self._command,
                                                                                   self._applied))
        self._plant = np.zeros(0)

    def _plant_pointer(self, plant) -> int:
        self._plant = np.ascontiguousarray(plant, dtype=float)  # kept alive for the call
        return self._plant.ctypes.data

    def reset(self, plant, command=0.0) -> None:
        self._command[:len(self.channels.actuators)] = command
        scratch = np.zeros(len(self.out))
        self._lib.chain_reset(self._c_p, self._plant_pointer(plant), self._command_p, scratch.ctypes.data)

    def reset_command(self, command=0.0) -> None:
        for j, v in zip(self._cmd_filtered, self._per_actuator(command)[self._cmd_filtered].tolist()):
            f = self._actuators[j].filter
            f.z = (f.b1 - f.a1) * v  # io_chain.c's low_pass_reset

    def sense_at(self, plant_address: int) -> np.ndarray:
        """One tick on the plant values at ``plant_address`` (a float64 buffer that the sources
        index): the output buffer, the values of every channel, then the raw readings."""
        if self._lib.chain_sense(self._c_p, plant_address, self._out_p, self._zeros_p):
            self._feed.refill()
        return self.out

    # ---- a measured channel's conditioning changed while a fault lasts ----

    def sensor_conditioning(self, name: str) -> dict:
        """What :meth:`override_sensor` changes of measured channel ``name``, to restore it."""
        s = self._sensors[self.channels.names[name]]
        return {"gain": s.gain, "bias_sensor": s.bias_sensor, "noise_column": s.noise_column, "convert": s.convert,
                "converter": _Quantizer.from_buffer_copy(s.converter)}

    def override_sensor(self, name: str, gain: float | None = None, bias: float | None = None,
                        noise: bool | None = None, bits: int | None = None) -> None:
        """Measured channel ``name`` from the next tick on: volts = ``gain`` value + ``bias``
        [V] (each given), its noise off (``noise=False``), its ADC at ``bits``; its value read
        back from the converter, so that the change reaches it in any preset."""
        i = self.channels.names[name]
        s, c = self._sensors[i], self.channels.sensors[i]
        if gain is not None:
            s.gain = gain
        if bias is not None:
            s.bias_sensor = bias
        if noise is False:
            s.noise_column = -1
        if bits is not None:
            s.converter = _quantizer(Quantizer(bits, c.adc_span))
        s.convert = 1

    def restore_sensor(self, name: str, conditioning: dict) -> None:
        """Put back what :meth:`sensor_conditioning` returned."""
        s = self._sensors[self.channels.names[name]]
        for key, value in conditioning.items():
            setattr(s, key, value)

    # ---- settings changed while the loop runs (hil tune) ----

    @property
    def noisy(self) -> bool:
        """Whether the chain draws noise (its level may then change while the loop runs)."""
        return self._noise is not None

    def tune_sensor(self, index: int, name: str, value: float) -> None:
        """Sensor channel ``index``'s ``cutoff``, ``derivative_cutoff``, ``derivative_cutoff_2``
        [rad/s] (a filter's coefficients; its state goes on) or ``noise_std`` [unit], from the
        next tick on."""
        s = self._sensors[index]
        if name == "noise_std":
            j = self._measured.index(index)
            std = value * self._gain[j] * self.channels.noise  # V, as the chain draws it
            self._noise_std[j] = std
            self._feed.rescale(self.noise_columns.index(j), std)
            return
        target = {"cutoff": s.filter, "derivative_cutoff": s.rate_filter, "derivative_cutoff_2": s.rate_filter_2}[name]
        (b0, b1), (_, a1) = butter1(value, self.dt)
        target.b0, target.b1, target.a1 = b0, b1, a1

    def tune_actuator(self, index: int, name: str, value: float) -> None:
        """Actuator channel ``index``'s command ``cutoff`` [rad/s] or saturation ``limit`` [V]."""
        a = self._actuators[index]
        if name == "limit":
            a.limit = value
        else:
            (b0, b1), (_, a1) = butter1(value, self.dt)
            a.filter.b0, a.filter.b1, a.filter.a1 = b0, b1, a1

    def last_raw(self, name: str) -> float:
        """Measured channel ``name``'s raw reading of the last tick (its converter's output)."""
        return float(self.out[len(self.channels.sensors) + self._sensors[self.channels.names[name]].raw])

    def sense(self, plant) -> tuple[np.ndarray, np.ndarray]:
        out = self.sense_at(self._plant_pointer(plant)).copy()
        n = len(self.channels.sensors)
        return out[:n], out[n:]

    def actuate(self, volts) -> np.ndarray:
        n = len(self.channels.actuators)
        self._command[:n] = volts
        self._lib.chain_actuate(self._c_p, self._command_p, self._applied_p)
        return self._applied[:n].copy()


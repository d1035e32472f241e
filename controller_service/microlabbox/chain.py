"""The MicroLabBox I/O chain of any :class:`~controller_service.microlabbox.channels.ChannelMap`,
in numpy: the reference.  Runs use its compiled twin
(:class:`~controller_service.microlabbox.compiled.CompiledChain`, ``io_chain.c``), which
performs the same operations in the same order and is tested against this bit for bit.

One tick of :meth:`IOChain.sense`, for each measured channel (the model page
``docs/models/microlabbox.md``; Vargas 2021, sections 6.1.3 and 7.2):

1. volts = value * scale' + offset' (+ one row of noise), where scale' = scale (1 +
   gain_error) and offset' = offset + (offset_error + the drawn offset) scale' (the sensor's
   errors, when on);
2. the converter's reading: the ADC's level, an encoder's whole count, or the volts;
3. the value read back by the nominal calibration, (reading - offset) / scale, when anything
   on the way changed it (else the plant's value passes exactly);
4. the channel's low-pass filter;

then each derived channel: the backward difference of its source's filtered value, a
low-pass, a dead band and a second low-pass (Vargas 2021, Fig. 7.5).  Filters start in steady
state at the first measurement, or at :meth:`IOChain.reset`'s plant values, so a plant at rest
gives no start-up transient.

A command of the actuators [V] goes through low-pass, saturation and DAC, then scale and
offset to the plant input's unit (:meth:`IOChain.actuate`).

Plant values come as one flat vector (the rig's: every Real output of the FMU); ``sources``
gives each sensor channel's index in it (a derived channel's: the plant rate it starts from,
or -1).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from controller_service.microlabbox.channels import ChannelMap, SensorChannel
from controller_service.microlabbox.signals import Dac, LowPass, Noise, Quantizer, Saturation


def _errors(c: SensorChannel, drawn: float) -> tuple[float, float]:
    """(scale', offset') of a measured channel: the conditioning with the sensor's errors."""
    if not c.errors:
        return c.scale, c.offset
    gain = c.scale * (1.0 + c.gain_error)
    return gain, c.offset + (c.offset_error + drawn) * gain


class _Converter:
    """The quantizer of each measured channel, applied channel by channel: an ADC
    (:class:`~controller_service.microlabbox.signals.Quantizer` over its span), an encoder's
    counter (whole counts, no span), or none."""

    def __init__(self, channels: Sequence[SensorChannel]):
        self.quantizers = [Quantizer(c.adc_bits, c.adc_span) if c.converter == "adc" else c.converter
                           for c in channels]

    def __call__(self, volts: np.ndarray) -> np.ndarray:
        out = volts.copy()
        for i, q in enumerate(self.quantizers):
            if q == "encoder":
                out[i] = np.rint(volts[i])
            elif q != "none":
                out[i] = q(volts[i:i + 1])[0]
        return out


class _Rate:
    """A derived channel's estimator: (x_k - x_{k-1}) / dt, low-pass, dead band, low-pass."""

    def __init__(self, c: SensorChannel, dt: float):
        self.inv_dt = 1.0 / dt
        self.deadband = float(c.derivative_deadband)
        self.lp1 = LowPass(c.derivative_cutoff, dt) if c.derivative_cutoff else None
        self.lp2 = LowPass(c.derivative_cutoff_2, dt) if c.derivative_cutoff_2 else None
        self.previous = 0.0

    def dead(self, v: float) -> float:
        return v * (abs(v) >= self.deadband) if self.deadband > 0.0 else v

    def start(self, position: float, rate: float) -> None:
        self.previous = position
        if self.lp1 is not None:
            self.lp1.reset(rate)
        if self.lp2 is not None:
            self.lp2.reset(self.dead(rate))

    def __call__(self, position: float) -> float:
        v = position - self.previous
        v *= self.inv_dt
        self.previous = position
        if self.lp1 is not None:
            v = float(self.lp1(np.array([v]))[0])
        v = self.dead(v)
        if self.lp2 is not None:
            v = float(self.lp2(np.array([v]))[0])
        return v


class IOChain:
    """The I/O chain of ``channels`` at loop period ``dt`` [s], its random elements drawn from
    ``seed`` (:mod:`~controller_service.microlabbox.channels`).  ``sources``: each sensor
    channel's index in the plant's value vector (module docstring); None for a chain that only
    actuates and converts readings (a controller's model of the rig)."""

    def __init__(self, channels: ChannelMap, dt: float = 0.001, seed: int = 0, sources: Sequence[int] | None = None):
        self.channels, self.dt, self.seed = channels, float(dt), int(seed)
        sensors, measured = channels.sensors, channels.measured
        self.sources = list(sources) if sources is not None else [-1] * len(sensors)
        if len(self.sources) != len(sensors):
            raise ValueError(f"{len(self.sources)} sources for {len(sensors)} sensor channels")
        self._measured = [i for i, c in enumerate(sensors) if not c.derived]
        self._derived = [(i, channels.names[c.derivative_of]) for i, c in enumerate(sensors) if c.derived]

        children = dict(zip(channels.streams, np.random.SeedSequence(self.seed).spawn(len(channels.streams))))
        drawn = np.zeros(len(measured))
        with_offset = [j for j, c in enumerate(measured) if c.offset_max is not None]
        if with_offset:
            limits = np.array([measured[j].offset_max for j in with_offset])
            drawn[with_offset] = np.random.default_rng(children["offsets"]).uniform(-limits, limits)
        self.offsets = np.array([d if c.errors and (c.offset_max or 0.0) > 0 else 0.0
                                 for c, d in zip(measured, drawn)])  # unit, as applied
        gains = [_errors(c, d) for c, d in zip(measured, self.offsets)]
        self._gain = np.array([g for g, _ in gains])
        self._bias_sensor = np.array([b for _, b in gains])
        self._bias = np.array([c.offset for c in measured])  # the nominal calibration
        self._inv_gain = 1.0 / np.array([c.scale for c in measured])

        columns = [j for j, c in enumerate(measured) if c.noise_std is not None]
        std = np.array([measured[j].noise_std * self._gain[j] * channels.noise for j in columns])  # V
        self.noise_columns = columns
        noisy = channels.noise and bool(np.any(std > 0))
        truncation = [measured[j].noise_truncation for j in columns]
        if all(t is None for t in truncation):
            clip = None
        elif len(set(truncation)) == 1:
            clip = truncation[0]
        else:
            clip = np.array([math.inf if t is None else t for t in truncation])
        self._noise = Noise(children["noise"], std, clip) if noisy else None
        self._noise_std = np.zeros(len(measured))
        if noisy:
            self._noise_std[columns] = std

        self._converter = _Converter(measured)
        self._convert = np.array([c.converter != "none" or self._noise_std[j] > 0 or (
            c.errors and (c.gain_error != 0 or c.offset_error != 0 or self.offsets[j] != 0 or (c.offset_max or 0) > 0))
            for j, c in enumerate(measured)])
        self._filtered = [j for j, c in enumerate(measured) if c.cutoff]
        self._lp = LowPass([measured[j].cutoff for j in self._filtered], dt, len(self._filtered)) \
            if self._filtered else None
        self._rates = [_Rate(sensors[i], dt) for i, _ in self._derived]

        actuators = channels.actuators
        self._cmd_filtered = [j for j, a in enumerate(actuators) if a.cutoff]
        self._cmd_lp = LowPass([actuators[j].cutoff for j in self._cmd_filtered], dt, len(self._cmd_filtered)) \
            if self._cmd_filtered else None
        self._sat = [Saturation(a.limit) if a.saturation else None for a in actuators]
        self._dac = [Dac(a.dac_bits, a.dac_span) if a.dac else None for a in actuators]
        self._scale = np.array([a.scale for a in actuators])
        self._offset = np.array([a.offset for a in actuators])
        self._started = False

    # ---- figures of the channels (for the log and the tests) ----

    def lsb(self, name: str) -> float:
        """The converter's resolution of measured channel ``name`` in its unit (0 without one)."""
        c = self.channels.sensor(name)
        if c.converter == "adc":
            return (c.adc_span[1] - c.adc_span[0]) / (1 << c.adc_bits) / abs(c.scale)
        return 1.0 / abs(c.scale) if c.converter == "encoder" else 0.0

    def error_bound(self, name: str) -> float:
        """Worst-case error of a constant value on measured channel ``name`` once its filter
        has settled, in its unit: noise at its truncation, the drawn offset range, half an lsb."""
        j = [c.name for c in self.channels.measured].index(name)
        c = self.channels.measured[j]
        truncation = c.noise_truncation or math.inf
        noise = self._noise_std[j] / abs(self._gain[j]) * truncation if self._noise_std[j] else 0.0
        offset = (c.offset_max or 0.0) + abs(c.offset_error) if c.errors else 0.0
        return noise + offset + 0.5 * self.lsb(name)

    def describe(self) -> dict[str, Any]:
        """The channels, the drawn offsets and the converters' resolutions, for the run log."""
        measured = self.channels.measured
        return {"seed": self.seed, "dt": self.dt,
                "sensors": [c.__dict__ for c in self.channels.sensors],
                "actuators": [a.__dict__ for a in self.channels.actuators],
                "offsets": dict(zip((c.name for c in measured), self.offsets.tolist())),
                "lsb": {c.name: self.lsb(c.name) for c in measured}}

    def engineering_units(self, raw) -> np.ndarray:
        """Raw readings of the first ``len(raw)`` measured channels -> their values by the
        nominal calibration (the sensor's errors stay in)."""
        raw = np.asarray(raw, dtype=float)
        n = len(raw)
        return (raw - self._bias[:n]) * self._inv_gain[:n]

    # ---- the chain ----

    def _read(self, plant: np.ndarray, noisy: bool) -> tuple[np.ndarray, np.ndarray]:
        """(values read back, raw readings) of the measured channels."""
        value = plant[[self.sources[i] for i in self._measured]]
        volts = value * self._gain
        volts += self._bias_sensor
        if noisy and self._noise is not None:
            volts[self.noise_columns] += self._noise.next()
        raw = self._converter(volts)
        meas = np.where(self._convert, (raw - self._bias) * self._inv_gain, value)
        return meas, raw

    def _rate_start(self, plant: np.ndarray, i: int) -> float:
        return float(plant[self.sources[i]]) if self.sources[i] >= 0 else 0.0

    def _start(self, meas: np.ndarray, plant: np.ndarray, command=0.0) -> None:
        if self._lp is not None:
            self._lp.reset(meas[self._filtered])
        position = dict(zip(self._measured, meas))
        for (i, source), rate in zip(self._derived, self._rates):
            rate.start(position[source], self._rate_start(plant, i))
        self.reset_command(command)
        self._started = True

    def reset(self, plant, command=0.0) -> None:
        """Every filter in steady state at the noiseless measurement of ``plant`` (the plant's
        value vector), each estimator at its plant rate, the command filter at ``command`` [V]."""
        plant = np.asarray(plant, dtype=float)
        meas, _ = self._read(plant, noisy=False)
        self._start(meas, plant, command)

    def reset_command(self, command=0.0) -> None:
        """The command filters in steady state at ``command`` [V] (scalar or one per actuator)."""
        if self._cmd_lp is not None:
            self._cmd_lp.reset(self._per_actuator(command)[self._cmd_filtered])

    def _per_actuator(self, command) -> np.ndarray:
        return np.broadcast_to(np.asarray(command, dtype=float), (len(self.channels.actuators),))

    def sense(self, plant) -> tuple[np.ndarray, np.ndarray]:
        """(every sensor channel's value in its unit, the raw readings of the measured ones)."""
        plant = np.asarray(plant, dtype=float)
        meas, raw = self._read(plant, noisy=True)
        if not self._started:
            self._start(meas, plant)
        if self._lp is not None:
            meas[self._filtered] = self._lp(meas[self._filtered])
        out = np.empty(len(self.channels.sensors))
        out[self._measured] = meas
        filtered = dict(zip(self._measured, meas))
        for (i, source), rate in zip(self._derived, self._rates):
            out[i] = rate(filtered[source])
        return out, raw

    def actuate(self, volts) -> np.ndarray:
        """Command volts, one per actuator -> the plant inputs in their units."""
        u = np.array(volts, dtype=float)
        if self._cmd_lp is not None:
            u[self._cmd_filtered] = self._cmd_lp(u[self._cmd_filtered])
        for j, (sat, dac) in enumerate(zip(self._sat, self._dac)):
            if sat is not None:
                u[j] = sat(u[j:j + 1])[0]
            if dac is not None:
                u[j] = dac(u[j:j + 1])[0]
        return u * self._scale + self._offset

    def safe_input(self) -> np.ndarray:
        """The plant inputs of every actuator's safe command (no filter: the watchdog's value at once)."""
        return np.array([a.safe for a in self.channels.actuators]) * self._scale + self._offset

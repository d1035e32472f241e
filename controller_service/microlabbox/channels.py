"""The channel map: which plant variable each MicroLabBox channel reads or drives, and every
element of its chain, stated once.

A :class:`SensorChannel` reads one plant output through the conditioning (``volts = scale *
value + offset``), the sensor's errors, noise, a converter (the ADC over a span, or an
encoder's counter) and a low-pass filter; a derived channel differentiates another channel's
filtered value (backward difference, low-pass, dead band, low-pass), as the Stewart rig makes
its leg velocities.  An :class:`ActuatorChannel` takes a command in volts through a low-pass
filter, saturation and the DAC, then scales it to the plant input's unit.  A
:class:`ChannelMap` is the ordered set of both; the built-in plants' maps are made from their
``[io]`` settings (``stewart.py``, ``arm.py``), a user's FMU gets its map from ``[[io.sensor]]``
and ``[[io.actuator]]`` tables (``settings.py``), and one chain runs every map (``chain.py``,
compiled in ``io_chain.c``).

Random elements draw from child streams of the run's ``io.seed``
(``numpy.random.SeedSequence(seed).spawn``): the sensor offsets from the first child when any
channel declares a random offset range (``offset_max``, even with its errors switched off),
the noise from the next child, so switching an element on or off never changes the samples
of another.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Converter = Literal["adc", "encoder", "none"]


@dataclass(frozen=True)
class SensorChannel:
    """One sensor channel.  Units: ``unit`` is the plant variable's; volts at the converter.

    A measured channel names its plant output ``variable`` (an FMI scalar, or an element
    ``y[2]`` of an FMI 3.0 array); a derived channel names the channel it differentiates in
    ``derivative_of`` and may name the plant variable it estimates in ``variable`` (its truth,
    and the rate its estimator starts from; 0 without one)."""

    name: str
    variable: str | None
    unit: str = ""
    derivative_of: str | None = None
    scale: float = 1.0  # V per unit (encoder: counts per unit)
    offset: float = 0.0  # V at a value of 0
    errors: bool = True  # apply gain_error, offset_error and the drawn offset
    gain_error: float = 0.0  # relative error of scale
    offset_error: float = 0.0  # unit, a fixed offset of the sensor
    offset_max: float | None = None  # unit: an offset drawn once, uniform in +-offset_max
    noise_std: float | None = None  # unit rms, white; None: the channel takes no noise column
    noise_truncation: float | None = None  # sigma at which the noise is clipped; None: not clipped
    converter: Converter = "none"
    adc_bits: int = 14
    adc_span: tuple[float, float] = (-10.0, 10.0)  # V
    cutoff: float | None = None  # rad/s, first-order Butterworth low-pass; None: no filter
    derivative_cutoff: float | None = None  # rad/s, low-pass after the difference (derived channels)
    derivative_deadband: float = 0.0  # unit/s: the rate is set to 0 where smaller
    derivative_cutoff_2: float | None = None  # rad/s, low-pass after the dead band

    @property
    def derived(self) -> bool:
        return self.derivative_of is not None


@dataclass(frozen=True)
class ActuatorChannel:
    """One actuator channel: a command [V] -> low-pass, saturation, DAC -> ``scale * volts +
    offset`` in the plant input's ``unit``; ``safe`` [V] is what the watchdog applies."""

    name: str
    variable: str
    unit: str = ""
    cutoff: float | None = None  # rad/s, command low-pass; None: no filter
    saturation: bool = True
    limit: float = 10.0  # V, symmetric clamp before the DAC
    dac: bool = False
    dac_bits: int = 16
    dac_span: tuple[float, float] = (-10.0, 10.0)  # V
    scale: float = 1.0  # plant input unit per V
    offset: float = 0.0  # plant input at 0 V
    safe: float = 0.0  # V

    @property
    def volts_range(self) -> tuple[float, float]:
        """The command range that reaches the plant [V]: the saturation's, within the DAC's span."""
        lo, hi = (-self.limit, self.limit) if self.saturation else (float("-inf"), float("inf"))
        if self.dac:
            lsb = (self.dac_span[1] - self.dac_span[0]) / (1 << self.dac_bits)
            lo, hi = max(lo, self.dac_span[0]), min(hi, self.dac_span[1] - lsb)
        return lo, hi


@dataclass(frozen=True)
class ChannelMap:
    """The sensor and actuator channels of a rig, in the order of the wire's values."""

    sensors: tuple[SensorChannel, ...]
    actuators: tuple[ActuatorChannel, ...]
    noise: bool = True  # the noise switch: off, no channel is noisy whatever its noise_std
    names: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "names", {c.name: i for i, c in enumerate(self.sensors)})

    @property
    def measured(self) -> list[SensorChannel]:
        """The channels read from a plant output, in order (each has a raw reading)."""
        return [c for c in self.sensors if not c.derived]

    @property
    def streams(self) -> tuple[str, ...]:
        """The child streams of the seed, in order (module docstring)."""
        offsets = any(c.offset_max is not None for c in self.measured)
        noise = any(c.noise_std is not None for c in self.measured)
        return ("offsets",) * offsets + ("noise",) * noise

    def sensor(self, name: str) -> SensorChannel:
        return self.sensors[self.names[name]]

    def actuator_index(self, name: str) -> int:
        return [a.name for a in self.actuators].index(name)

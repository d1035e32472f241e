"""What a controller sees each tick and what it returns, and their sensors messages.

:class:`StewartMeasurement` and :class:`ArmMeasurement` mirror ``StewartSensors`` and
``ArmSensors`` of ``wire.proto`` field by field, a field ``ref_<name>`` being the message's
``reference.<name>``: :func:`to_sensors` and :func:`from_sensors` convert between the two
by those names, so a sensor field is written once here and once in the ``.proto``.
:class:`ChannelMeasurement` is any plant's ``ChannelSensors``: its values in the order of the
run's channel layout (``layout.py`` binds them by name).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .messages import ArmSensors, ChannelSensors, StewartSensors, floats


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass
class StewartMeasurement:
    """One tick of the Stewart rig: filtered sensor values (SI) and the reference."""

    seq: int
    time: float  # s
    leg_length: np.ndarray  # m
    leg_velocity: np.ndarray  # m/s
    p1: np.ndarray  # Pa
    p2: np.ndarray  # Pa
    ref_pose: np.ndarray  # [p_x, p_y, p_z, alpha, beta, gamma], m and rad
    ref_pose_rate: np.ndarray
    ref_pose_accel: np.ndarray
    ref_leg: np.ndarray  # q_d, m
    ref_leg_rate: np.ndarray
    ref_leg_accel: np.ndarray
    raw_volts: np.ndarray = field(default_factory=_empty)  # ADC readings: 6 positions, 6 p1, 6 p2, V


@dataclass
class ArmMeasurement:
    """One tick of the arm: encoder angles, tachometer velocities and the reference."""

    seq: int
    time: float  # s
    theta: np.ndarray  # rad
    omega: np.ndarray  # rad/s
    ref_theta: np.ndarray
    ref_omega: np.ndarray
    ref_alpha: np.ndarray
    raw_volts: np.ndarray = field(default_factory=_empty)  # encoder counts 1, 2 and velocity volts 1, 2


@dataclass
class ChannelMeasurement:
    """One tick of any plant: every sensor channel's value in its unit (the layout's order),
    the reference of the channels that have one (the layout's ``references``), raw readings."""

    seq: int
    time: float  # s
    values: np.ndarray
    reference: np.ndarray
    raw: np.ndarray = field(default_factory=_empty)


@dataclass
class Command:
    """Volts for the rig's DAC (valves or amplifier), status flags (messages.FLAG_*), and
    optionally what the controller estimated this tick, for the run log: a dict of
    wire.proto's StewartEstimates fields (e.g. ``{"leg_velocity": v, "payload_mass": 12.0}``)."""

    volts: np.ndarray
    flags: int = 0
    estimates: dict[str, Any] | None = None


class _Layout:
    """How one measurement type maps onto its sensors message."""

    def __init__(self, measurement: type, message: type):
        self.measurement, self.message = measurement, message
        names = [f.name for f in dataclasses.fields(measurement)]
        self.scalars = [n for n in names if n in ("seq", "time")]
        self.arrays = [n for n in names if n not in self.scalars and not n.startswith("ref_")]
        self.references = [(n, n[4:]) for n in names if n.startswith("ref_")]
        self.reference_names = [r for _, r in self.references]


_LAYOUTS = [_Layout(StewartMeasurement, StewartSensors), _Layout(ArmMeasurement, ArmSensors)]
_BY_MEASUREMENT = {layout.measurement: layout for layout in _LAYOUTS}
_BY_MESSAGE = {layout.message: layout for layout in _LAYOUTS}
_BY_NAME = {layout.message.DESCRIPTOR.full_name: layout for layout in _LAYOUTS}


def _extend(into, names: list[str], arrays) -> None:
    for name, values in zip(names, arrays):
        getattr(into, name).extend(values)


def sensors_message(message: type, seq: int, time: float, arrays: list, reference: list) -> StewartSensors | ArmSensors:
    """The sensors message of type ``message`` from its arrays in the order of the
    measurement's array fields and its reference rows in the order of its ``ref_`` fields,
    each a list of floats: :func:`to_sensors` without the measurement, the bridge's per-tick path
    (fields extended in place: 4.4 us, where keyword arguments took 6.1)."""
    layout = _BY_MESSAGE[message]
    msg = message(seq=seq, time=time)
    _extend(msg, layout.arrays, arrays)
    _extend(msg.reference, layout.reference_names, reference)
    return msg


def channel_sensors(seq: int, time: float, values: list, reference: list, raw: list) -> ChannelSensors:
    """A ChannelSensors message from lists of floats (the bridge's per-tick path)."""
    msg = ChannelSensors(seq=seq, time=time)
    msg.values.extend(values)
    msg.reference.extend(reference)
    msg.raw.extend(raw)
    return msg


def to_sensors(m: StewartMeasurement | ArmMeasurement | ChannelMeasurement
               ) -> StewartSensors | ArmSensors | ChannelSensors:
    """The sensors message of a measurement."""
    if isinstance(m, ChannelMeasurement):
        return channel_sensors(m.seq, m.time, floats(m.values), floats(m.reference), floats(m.raw))
    layout = _BY_MEASUREMENT[type(m)]
    return sensors_message(layout.message, m.seq, m.time, [floats(getattr(m, n)) for n in layout.arrays],
                           [floats(getattr(m, n)) for n, _ in layout.references])


def set_reference(msg: StewartSensors | ArmSensors, row) -> None:
    """Fill ``msg.reference`` from one row of the reference (the ``ref_`` fields in order)."""
    layout = _BY_NAME[msg.DESCRIPTOR.full_name]  # a log reader's classes are built from the log's schema
    msg.ClearField("reference")
    _extend(msg.reference, layout.reference_names, [floats(v) for v in row])


def from_sensors(msg: StewartSensors | ArmSensors | ChannelSensors
                 ) -> StewartMeasurement | ArmMeasurement | ChannelMeasurement:
    """The measurement a controller steps on, from a sensors message: numpy arrays, SI units."""
    if isinstance(msg, ChannelSensors):
        return ChannelMeasurement(msg.seq, msg.time, np.array(msg.values[:]), np.array(msg.reference[:]),
                                  np.array(msg.raw[:]))
    layout = _BY_MESSAGE[type(msg)]
    values = {n: getattr(msg, n) for n in layout.scalars}
    values.update((n, np.array(getattr(msg, n)[:])) for n in layout.arrays)  # slicing first: 5x faster
    reference = msg.reference
    values.update((n, np.array(getattr(reference, r)[:])) for n, r in layout.references)
    return layout.measurement(**values)

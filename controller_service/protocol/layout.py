"""The run's channel layout (``ChannelLayout`` of ``wire.proto``): what the bridge announces
before tick 0 so that a controller binds its channels by name, and what the log's metadata
keeps.  :func:`channel_layout` builds it with its id; :class:`Binding` looks names up in it."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

from controller_service.settings import did_you_mean

from .messages import PROTOCOL_REVISION, Channel, ChannelLayout


def channel_layout(run_id: str, period: float, sensors: list[Channel], actuators: list[Channel],
                   references: list[str], raw: list[str], sensors_message: str, command_message: str) -> ChannelLayout:
    """The layout with its ``layout_id``: the first 8 bytes of the SHA-256 of its other fields,
    serialised deterministically."""
    layout = ChannelLayout(protocol=PROTOCOL_REVISION, run_id=run_id, period=period, sensors=sensors,
                           actuators=actuators, references=references, raw=raw, sensors_message=sensors_message,
                           command_message=command_message)
    digest = hashlib.sha256(layout.SerializeToString(deterministic=True)).digest()
    layout.layout_id = int.from_bytes(digest[:8], "little") or 1  # 0 means "none" in a hello
    return layout


def channel(name: str, unit: str, lo: float = -math.inf, hi: float = math.inf, variable: str = "",
            plant_unit: str = "") -> Channel:
    return Channel(name=name, unit=unit, min=lo, max=hi, variable=variable, plant_unit=plant_unit)


@dataclass(frozen=True)
class Binding:
    """The channel names of a layout, for a controller to bind by name: ``sensors``,
    ``actuators`` and ``references`` (the sensor channels with a reference), each in the order
    of the messages' values."""

    sensors: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ()
    references: tuple[str, ...] = ()

    @classmethod
    def of(cls, layout: ChannelLayout) -> "Binding":
        return cls(tuple(c.name for c in layout.sensors), tuple(c.name for c in layout.actuators),
                   tuple(layout.references))

    def sensor(self, name: str, key: str = "sensor") -> int:
        """The index of sensor channel ``name``; ValueError naming ``key``, with the close match."""
        return _index(self.sensors, name, key, "sensor")

    def actuator(self, name: str, key: str = "actuator") -> int:
        return _index(self.actuators, name, key, "actuator")

    def reference(self, name: str, key: str = "sensor") -> int | None:
        """The index of the reference of sensor channel ``name`` (None: it has none)."""
        self.sensor(name, key)
        return self.references.index(name) if name in self.references else None


def _index(names: tuple[str, ...], name: str, key: str, role: str) -> int:
    if name in names:
        return names.index(name)
    hint = did_you_mean(name, names)
    known = f"; {hint}" if hint else f"; the {role} channels: {', '.join(names)}"
    raise ValueError(f"{key}: no {role} channel {name!r}{known}")

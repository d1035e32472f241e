"""The controller plug-in interface: what a controller sees each tick and what it returns.

A controller is a class with ``kind`` (the messages it speaks: "stewart" or "arm" for the
built-in plants' own, "channels" for any plant's channel messages), built as
``Controller(parameters, rig)`` where ``parameters`` is the run config's
``[controller.parameters]`` table and ``rig`` describes the I/O (period, ``[io]`` settings,
the channels by name), with ``reset()`` before a run and ``step(measurement) -> Command`` once
per tick.  A controller names its parameters in ``PARAMETERS`` and refuses others
(:func:`check_names`).

A controller may also let some parameters change while the loop runs (``hil tune``): it then
has ``tunables() -> {name: value}`` (the tunable parameters and their values now) and
``tune(name, value)``, which sets one, checked as at start (ValueError naming
``controller.parameters.NAME``, the controller unchanged).  The controller process applies a
tune just before the step of the tick it arrives with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from controller_service.protocol.layout import Binding
from controller_service.protocol.measurement import ArmMeasurement, ChannelMeasurement, Command, StewartMeasurement
from controller_service.protocol.messages import FLAG_FK_FAILED
from controller_service.settings import check_value, did_you_mean

__all__ = ["ArmMeasurement", "Binding", "ChannelMeasurement", "Command", "FLAG_FK_FAILED", "Rig", "StewartMeasurement",
           "NumberTunables", "check_names", "not_tunable", "parameter",
           "setting"]


@dataclass
class Rig:
    """What the controller may know of the rig: loop period [s], the ``[io]`` settings and the
    channels by name (:class:`~controller_service.protocol.layout.Binding`: a controller of
    any plant binds its sensors and actuators with ``rig.channels.sensor(name)``)."""

    period: float = 1e-3
    io: dict[str, Any] = field(default_factory=dict)
    channels: Binding = field(default_factory=Binding)

    def to_json(self) -> dict:
        """The rig as the controller process receives it (``--rig``)."""
        c = self.channels
        return {"period": self.period, "io": self.io, "channels": {
            "sensors": list(c.sensors), "actuators": list(c.actuators), "references": list(c.references)}}

    @classmethod
    def from_json(cls, data: dict) -> "Rig":
        c = data.get("channels", {})
        return cls(period=data.get("period", 1e-3), io=data.get("io", {}),
                   channels=Binding(tuple(c.get("sensors", ())), tuple(c.get("actuators", ())),
                                    tuple(c.get("references", ()))))

    @property
    def amplifier_gain(self) -> float:
        """Arm amplifier, N m per V."""
        return float(self.io["amplifier_gain"])  # the resolved I/O settings always carry it


def check_names(parameters: dict[str, Any], controller: str, known: tuple[str, ...]) -> None:
    """Refuse a parameter name the controller does not know (a typo must not be ignored)."""
    unknown = sorted(set(parameters) - set(known))
    if unknown:
        hint = did_you_mean(unknown[0], known)
        raise ValueError(f"controller.parameters.{unknown[0]}: unknown parameter of {controller}; "
                         + (f"{hint} " if hint else "") + f"known: {', '.join(known)}")


def setting(parameters: dict[str, Any], name: str, kind: str, default: Any, **rules) -> Any:
    """Controller parameter ``name`` (``default`` if absent) checked as ``kind`` bool / str /
    int / float with ``rules`` (choices, gt, ge, le) by controller_service.settings; ValueError naming it."""
    value, why = check_value(kind, parameters.get(name, default), **rules)
    if why is not None:
        raise ValueError(f"controller.parameters.{name} {why}")
    return value


def not_tunable(name: str, controller: str, tunable) -> ValueError:
    """The error of a ``tune`` of a parameter that is not tunable."""
    return ValueError(f"controller.parameters.{name}: not a tunable parameter of {controller}; tunable: "
                      f"{', '.join(tunable) or 'none'}")


class NumberTunables:
    """``tunables`` and ``tune`` of a controller whose tunable parameters (``TUNABLE``) are
    numbers kept in attributes of the same names; ``NAME``: its registered name."""

    NAME = ""
    TUNABLE: tuple[str, ...] = ()

    def tunables(self) -> dict:
        return {name: getattr(self, name) for name in self.TUNABLE}

    def tune(self, name: str, value) -> None:
        if name not in self.TUNABLE:
            raise not_tunable(name, self.NAME, self.TUNABLE)
        setattr(self, name, parameter({name: value}, name, 0.0))


def parameter(parameters: dict[str, Any], name: str, default: float) -> float:
    """A finite numeric controller parameter."""
    return setting(parameters, name, "float", default)

"""The controller plug-in interface: what a controller sees each tick and what it returns.

A controller is a class with ``kind`` (a plant kind, "stewart" or "arm"), built as
``Controller(parameters, rig)`` where ``parameters`` is the run config's
``[controller.parameters]`` table and ``rig`` describes the I/O (period, amplifier gain),
with ``reset()`` before a run and ``step(measurement) -> Command`` once per tick.  A
controller names its parameters in ``PARAMETERS`` and refuses others (:func:`check_names`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from controller_service.protocol.measurement import ArmMeasurement, Command, StewartMeasurement
from controller_service.protocol.messages import FLAG_FK_FAILED
from controller_service.settings import check_value, did_you_mean

__all__ = ["ArmMeasurement", "Command", "FLAG_FK_FAILED", "Rig", "StewartMeasurement", "check_names", "parameter",
           "setting"]


@dataclass
class Rig:
    """What the controller may know of the rig: loop period [s] and the I/O settings."""

    period: float = 1e-3
    io: dict[str, Any] = field(default_factory=dict)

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


def parameter(parameters: dict[str, Any], name: str, default: float) -> float:
    """A finite numeric controller parameter."""
    return setting(parameters, name, "float", default)

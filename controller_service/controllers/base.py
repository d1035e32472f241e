"""The controller plug-in interface: what a controller sees each tick and what it returns.

A controller is a class with ``kind`` ("stewart" or "arm"), built as
``Controller(parameters, rig)`` where ``parameters`` is the run config's
``[controller.parameters]`` table and ``rig`` describes the I/O (period, amplifier gain),
with ``reset()`` before a run and ``step(measurement) -> Command`` once per tick.  A
controller names its parameters in ``PARAMETERS`` and refuses others (:func:`check_names`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from io_bridge.checks import check_value, did_you_mean
from io_bridge.wire import FLAG_FK_FAILED  # noqa: F401  (re-exported for controllers: bit 0 of Command.flags)


@dataclass
class Rig:
    """What the controller may know of the rig: loop period [s] and the I/O settings."""

    period: float = 1e-3
    io: dict[str, Any] = field(default_factory=dict)

    @property
    def amplifier_gain(self) -> float:
        """Arm amplifier, N m per V."""
        return float(self.io["amplifier_gain"])  # the resolved I/O settings always carry it


@dataclass
class StewartMeasurement:
    """One tick of the Stewart rig: filtered sensor values (SI), the reference, and the raw
    ADC volts (six positions, six p1, six p2; see io_bridge.sensors.StewartIO.RAW_NAMES)."""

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
    raw_volts: np.ndarray | None = None  # the 18 ADC readings before the rig's filters, V (wire.proto)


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


@dataclass
class Command:
    """Volts for the rig's DAC (valves or amplifier), status flags, and optionally what the
    controller estimated this tick, for the run log: a dict of io_bridge/wire.proto's
    StewartEstimates fields (e.g. ``{"leg_velocity": v, "payload_mass": 12.0}``)."""

    volts: np.ndarray
    flags: int = 0
    estimates: dict[str, Any] | None = None


def check_names(parameters: dict[str, Any], controller: str, known: tuple[str, ...]) -> None:
    """Refuse a parameter name the controller does not know (a typo must not be ignored)."""
    unknown = sorted(set(parameters) - set(known))
    if unknown:
        hint = did_you_mean(unknown[0], known)
        raise ValueError(f"controller.parameters.{unknown[0]}: unknown parameter of {controller}; "
                         + (f"{hint} " if hint else "") + f"known: {', '.join(known)}")


def setting(parameters: dict[str, Any], name: str, kind: str, default: Any, **rules) -> Any:
    """Controller parameter ``name`` (``default`` if absent) checked as ``kind`` bool / str /
    int / float with ``rules`` (choices, gt, ge, le) by io_bridge.checks; ValueError naming it."""
    value, why = check_value(kind, parameters.get(name, default), **rules)
    if why is not None:
        raise ValueError(f"controller.parameters.{name} {why}")
    return value


def parameter(parameters: dict[str, Any], name: str, default: float) -> float:
    """A finite numeric controller parameter."""
    return setting(parameters, name, "float", default)

"""The channel map and compiled I/O chain of a rig: a built-in plant's from its ``[io]``
settings, a user's FMU's from its channel tables."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from controller_service.microlabbox.arm import arm_map
from controller_service.microlabbox.channels import ChannelMap
from controller_service.microlabbox.compiled import CompiledChain
from controller_service.microlabbox.settings import channel_map_of
from controller_service.microlabbox.stewart import stewart_map
from plant_fmu import plant


def _param(params, name: str, default: float) -> float:
    if params is None:
        return default
    if isinstance(params, Mapping):
        return float(params.get(name, default))
    return float(getattr(params, name, default))


def channel_map(kind: str, io: Mapping[str, Any], params=None) -> ChannelMap:
    """The channel map of a rig: ``kind`` a built-in plant's kind or model name with its
    ``[io]`` settings (a preset plus overrides; ``params``: a mapping or object with the
    Stewart's ``l_min``, ``l_max``), or ``"channels"`` with a user FMU's resolved ``[io]``
    (its ``sensor`` and ``actuator`` tables)."""
    if kind == "channels":
        return channel_map_of(io["sensor"], io["actuator"])
    if plant(kind).kind == "stewart":
        return stewart_map(io, _param(params, "l_min", 0.534), _param(params, "l_max", 0.834))
    return arm_map(io)


def make_io(kind: str, io: Mapping[str, Any] | None = None, params=None, seed: int = 0, dt: float = 0.001,
            sources: Sequence[int] | None = None) -> CompiledChain:
    """The compiled I/O chain of a rig (:func:`channel_map`); ``seed``: of every noise sample
    and sensor offset; ``dt``: the loop period [s]; ``sources``: each sensor channel's index
    in the plant's value vector (None: a chain that only actuates and converts readings)."""
    return CompiledChain(channel_map(kind, io or {}, params), dt=dt, seed=seed, sources=sources)


"""The built-in plants' I/O chains as the tests drive them: the rig's channel map on a plant
vector laid out [L (6), v (6), p1 (6), p2 (6)] (Stewart) or [theta (2), omega (2)] (arm),
sensed into the named arrays of the plants' sensors messages."""

from __future__ import annotations

import numpy as np

from controller_service.microlabbox.arm import arm_map
from controller_service.microlabbox.chain import IOChain
from controller_service.microlabbox.compiled import CompiledChain
from controller_service.microlabbox.stewart import stewart_map

L_MIN, L_MAX = 0.534, 0.834
#: the Stewart map's sensor channels (leg lengths, p1, p2, leg velocities) in the plant vector
STEWART_SOURCES = list(range(6)) + list(range(12, 24)) + list(range(6, 12))
ARM_SOURCES = [0, 1, 2, 3]


def stewart_chain(settings=None, seed: int = 0, numpy: bool = False, l_min: float = L_MIN, l_max: float = L_MAX,
                  dt: float = 0.001):
    cls = IOChain if numpy else CompiledChain
    return cls(stewart_map(settings, l_min, l_max), dt=dt, seed=seed, sources=STEWART_SOURCES)


def arm_chain(settings=None, seed: int = 0, numpy: bool = False):
    return (IOChain if numpy else CompiledChain)(arm_map(settings), seed=seed, sources=ARM_SOURCES)


def stewart_sense(io, L, v, p1, p2) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """({leg_length, leg_velocity, p1, p2}, the 18 raw volts) of one tick."""
    out, raw = io.sense(np.concatenate([L, v, p1, p2]))
    return {"leg_length": out[:6], "leg_velocity": out[18:24], "p1": out[6:12], "p2": out[12:18]}, raw[:18]


def stewart_reset(io, L, v=None, p1=None, p2=None, command=0.0) -> None:
    zeros = np.zeros(6)
    io.reset(np.concatenate([L, *(zeros if a is None else a for a in (v, p1, p2))]), command)


def arm_sense(io, theta, omega) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """({theta, theta_dot}, the raw encoder counts and tachometer volts) of one tick."""
    out, raw = io.sense(np.concatenate([theta, omega]))
    return {"theta": out[:2], "theta_dot": out[2:4]}, raw

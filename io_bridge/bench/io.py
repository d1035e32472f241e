"""``hil bench io``: the MicroLabBox I/O chain's cost per tick, sense + actuate [us], of the
numpy reference (``IOChain``) beside the compiled chain the runs use (``CompiledChain``), on
the Stewart platform's and the arm's channel maps with the ``microlabbox`` preset, on a moving
plant.  The two take turns, one pass of ``ticks`` ticks each, so that the machine's load hits
both alike."""

from __future__ import annotations

import gc
import math
import time

import numpy as np

from controller_service.microlabbox.chain import IOChain
from controller_service.microlabbox.compiled import CompiledChain
from controller_service.microlabbox.rigs import channel_map
from controller_service.trajectories import TRAJECTORY_1, arm_excitation
from io_bridge.analysis.metrics import percentiles
from io_bridge.run.machine import machine
from plant_fmu.params import StewartParams

CHAINS = {"numpy": IOChain, "compiled": CompiledChain}
#: each plant's sensor channels' sources in the plant vector of :func:`plant_sequence`
SOURCES = {"stewart": list(range(6)) + list(range(12, 24)) + list(range(6, 12)), "arm": [0, 1, 2, 3]}


def plant_sequence(kind: str, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """The plant vectors ``sense`` reads and ``actuate``'s volts for ``ticks`` 1 ms ticks of a
    moving plant: Trajectory 1's leg lengths [m], rates [m/s] and pressures swinging 40..60 /
    30..50 bar, or the arm's excitation [rad, rad/s]; commands swinging over +-3 V."""
    t = np.arange(ticks) * 1e-3
    swing = np.sin(2 * math.pi * 0.5 * t)[:, None]
    if kind == "stewart":
        q, q_dot, _ = TRAJECTORY_1.legs(t, StewartParams.defaults())
        p1, p2 = 50e5 + 10e5 * swing * np.ones(6), 40e5 - 10e5 * swing * np.ones(6)
        return np.hstack([q, q_dot, p1, p2]), 3.0 * swing * np.ones(6)
    theta, omega, _ = arm_excitation(t, math.pi / 2)
    return np.hstack([theta, omega]), 3.0 * swing * np.ones(2)


def tick_us(io, inputs: list[tuple], commands: np.ndarray) -> np.ndarray:
    """Each tick's ``io.sense`` + ``io.actuate`` time [us]."""
    out = np.empty(len(inputs))
    clock = time.perf_counter
    for k, (x, u) in enumerate(zip(inputs, commands)):
        began = clock()
        io.sense(x)
        io.actuate(u)
        out[k] = clock() - began
    return out * 1e6


def bench_io(ticks: int = 5000, passes: int = 5) -> dict:
    """Per-tick sense + actuate [us] of each plant's numpy and compiled chain (``microlabbox``
    preset, seed 1), ``passes`` passes each taking turns; prints p50 / p99 and returns them."""
    print(f"I/O chain per tick, sense + actuate, microlabbox preset: {passes} passes of {ticks} ticks, "
          f"numpy and compiled taking turns ({machine()})")
    print("| plant | chain | p50 / p99 [us] | p50 of each pass [us] |\n|---|---|---|---|")
    figures = {}
    for kind in SOURCES:
        inputs, commands = plant_sequence(kind, ticks)
        times = {name: [] for name in CHAINS}
        channels = channel_map(kind, {"preset": "microlabbox"})
        for _ in range(passes):
            for name, cls in CHAINS.items():
                io = cls(channels, seed=1, sources=SOURCES[kind])
                gc.collect()
                times[name].append(tick_us(io, inputs, commands))
        for name, per_pass in times.items():
            p = figures[(kind, name)] = percentiles(np.concatenate(per_pass))
            each = ", ".join(f"{np.median(t):.1f}" for t in per_pass)
            print(f"| {kind} | {name} | {p['p50']:.1f} / {p['p99']:.1f} | {each} |")
        ratio = figures[(kind, "numpy")]["p50"] / figures[(kind, "compiled")]["p50"]
        print(f"| {kind} | numpy / compiled, p50 | {ratio:.1f}x | |")
    return figures

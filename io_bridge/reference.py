"""The run's reference, tick by tick, from its config (a RunConfig or a logged config's dict):
what the bridge sends to the controller, and what a reader of a log recomputes where the
log's ``/sensors`` records leave it out (the built-in plants')."""

from __future__ import annotations

import numpy as np

from controller_service.trajectories import TRAJECTORY_1, TRAJECTORY_2, arm_reference, signal_values
from plant_fmu import plant

TRAJECTORIES = {"trajectory1": TRAJECTORY_1, "trajectory2": TRAJECTORY_2}
REFERENCE_BLOCK = 100  # ticks computed at once: Stewart 0.3 ms (0.6 on a slow minute), inside a tick's idle time


class ReferenceBlocks:
    """The reference at every tick, computed ``block`` ticks at a time by ``compute(times)``
    (a tuple of arrays, one row per time [s]) and kept as lists of floats, which copy into
    protobuf several times faster than arrays: memory independent of the run's length.  The
    bridge calls :meth:`prepare` for the next tick after each tick's command, so that the
    computation of a block (Stewart: 1000 ticks took 3.3-4 ms, and the four to five ticks after
    it came late in a realtime run) falls in a tick's idle time, not before its sensors go out."""

    def __init__(self, compute, period: float, block: int = REFERENCE_BLOCK):
        self.compute, self.period, self.block = compute, period, block
        self._first, self._rows = -1, ()

    def prepare(self, seq: int) -> None:
        """Have the block of tick ``seq`` at hand."""
        first = seq - seq % self.block
        if first != self._first:
            self._rows = [a.tolist() for a in self.compute((first + np.arange(self.block)) * self.period)]
            self._first = first

    def row(self, seq: int) -> list:
        """The reference at tick ``seq``: one row of each array, as lists."""
        self.prepare(seq)
        i = seq - self._first
        return [a[i] for a in self._rows]


def _signals(signals: list):
    def compute(t):
        return (np.column_stack([signal_values(s, t) for s in signals]) if signals else np.zeros((len(t), 0)),)

    return compute


def reference_blocks(config) -> ReferenceBlocks:
    """The run's reference from its config: the Stewart's poses and legs, the arm's joints, or
    a user FMU's signals (one value per ``[[reference.signal]]``, in order)."""
    period, reference = float(config["run"]["period"]), config["reference"]
    if reference["kind"] == "signals":
        return ReferenceBlocks(_signals(list(reference["signal"])), period)
    row = plant(config["plant"]["model"])
    if row.kind == "stewart":
        trajectory, params = TRAJECTORIES[reference["trajectory"]], row.params.of_plant(config["plant"]["parameters"])
        return ReferenceBlocks(lambda t: (*trajectory.pose(t), *trajectory.legs(t, params)), period)
    return ReferenceBlocks(lambda t: arm_reference(reference, t), period)

"""The bridge's bookkeeping of ticks, in memory that does not grow with the run's length.

:class:`RecentTicks` holds what the bridge must remember of a tick until its records are
logged (when its sensors went out, its answer's latency, compute time, flags and estimates, its FMU
step, its jitter, whether it was late), in a ring of :data:`RING` ticks: an answer to a tick
older than that is too late for anything.  :class:`TimingStat` keeps the p50, p99 and max of a
per-tick duration in a log-spaced histogram.
"""

from __future__ import annotations

import math

import numpy as np

RING = 4096  # ticks remembered: 4 s at 1 ms


class TimingStat:
    """p50, p99 and max of durations [s] in fixed memory: bins 1 % wide from 0.1 us to 1000 s
    give each percentile within 1 %, the max is exact; NaN values are not counted."""

    LOW, HIGH, RATIO = 1e-7, 1e3, 1.01

    def __init__(self):
        self._scale = 1.0 / math.log(self.RATIO)
        self.counts = np.zeros(int(math.log(self.HIGH / self.LOW) * self._scale) + 2, dtype=np.int64)
        self.n = 0
        self.max = math.nan

    def add(self, value: float) -> None:
        if not value == value:  # NaN
            return
        i = int(math.log(value / self.LOW) * self._scale) + 1 if value > self.LOW else 0
        self.counts[min(i, len(self.counts) - 1)] += 1
        self.n += 1
        if not value <= self.max:
            self.max = value

    def percentile(self, q: float) -> float:
        """The q-th percentile [s] (the geometric middle of its bin), NaN without values."""
        if self.n == 0:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q / 100 * self.n)))
        return min(self.LOW * self.RATIO ** (i - 0.5), self.max) if i > 0 else self.LOW

    def percentiles(self) -> dict[str, float]:
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": self.max}


class RecentTicks:
    """Per-tick facts of the last :data:`RING` ticks, looked up by tick number (seq)."""

    FIELDS = ("published", "latency", "compute", "step", "jitter")

    def __init__(self):
        self._seq = [-1] * RING
        self.published = [math.nan] * RING  # perf_counter time its sensors went out
        self.latency = [math.nan] * RING  # s, sensors out -> answer in
        self.compute = [math.nan] * RING  # s, as the controller reported
        self.step = [math.nan] * RING  # s, the FMU step
        self.jitter = [math.nan] * RING  # s, realtime: start minus deadline
        self.flags = [0] * RING  # the answer's controller flags
        self.estimates = [None] * RING  # the StewartEstimates the answer carried, if any
        self.answered = [False] * RING
        self.late = [False] * RING

    def start(self, seq: int, published: float, jitter: float = math.nan) -> None:
        """Tick ``seq`` begins: its slot is cleared and its sensors went out at ``published``."""
        i = seq % RING
        self._seq[i] = seq
        self.published[i], self.jitter[i] = published, jitter
        self.latency[i] = self.compute[i] = self.step[i] = math.nan
        self.flags[i], self.estimates[i], self.answered[i], self.late[i] = 0, None, False, False

    def slot(self, seq: int) -> int | None:
        """The slot of tick ``seq`` if it has begun and is still remembered, else None."""
        i = seq % RING
        return i if self._seq[i] == seq else None

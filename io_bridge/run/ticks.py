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
    give each percentile within 1 %, the max is exact; NaN values are not counted.  :meth:`add`
    only keeps its value (0.05 us, where binning it took 0.5): every BLOCK values are binned
    at once, and whatever is read (``counts``, ``n``, ``max``, percentiles) bins the rest first."""

    LOW, HIGH, RATIO = 1e-7, 1e3, 1.01
    BLOCK = 256

    def __init__(self):
        self._scale = 1.0 / math.log(self.RATIO)
        self._counts = np.zeros(int(math.log(self.HIGH / self.LOW) * self._scale) + 2, dtype=np.int64)
        self._n = 0
        self._max = math.nan
        self._kept: list[float] = []

    def add(self, value: float) -> None:
        self._kept.append(value)
        if len(self._kept) == self.BLOCK:
            self._bin_kept()

    def _bin_kept(self) -> None:
        kept, self._kept = self._kept, []
        self.add_many(np.array(kept, dtype=float))

    def add_many(self, values: np.ndarray) -> None:
        """:meth:`add` of each of ``values`` [s] at once (NaN not counted)."""
        values = values[values == values]
        if not len(values):
            return
        i = np.where(values > self.LOW, np.log(np.maximum(values, self.LOW) / self.LOW) * self._scale + 1, 0)
        np.add.at(self._counts, np.minimum(i.astype(np.int64), len(self._counts) - 1), 1)
        self._n += len(values)
        top = float(values.max())
        if not top <= self._max:
            self._max = top

    @property
    def counts(self) -> np.ndarray:
        """Values per bin."""
        self._bin_kept()
        return self._counts

    @property
    def n(self) -> int:
        """Values counted (NaN not)."""
        self._bin_kept()
        return self._n

    @property
    def max(self) -> float:
        """The largest value counted [s], NaN without values."""
        self._bin_kept()
        return self._max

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


class StageClock:
    """Where a tick's time goes, at the cost of one ``perf_counter()`` stored per stage: tick
    k calls :meth:`stamp` at the end of each stage, in the order of ``stages``, after
    :meth:`begin`; every BLOCK ticks the durations [s] go, vectorised, into one
    :class:`TimingStat` per stage and one for ``work``, the tick's time minus ``wait``."""

    BLOCK = 256  # ticks folded at once (about 0.1 ms of numpy, every 0.256 s at 1 kHz)

    def __init__(self, stages: tuple[str, ...], wait: str | None = None):
        self.stages, self._wait = stages, (stages.index(wait) if wait else None)
        self.stats = {name: TimingStat() for name in (*stages, "work")}
        self._width = len(stages) + 1
        self._buf = [math.nan] * (self.BLOCK * self._width)
        self._i = 0  # next stamp's index in _buf
        self._row = 0

    def begin(self, now: float) -> None:
        """A tick's first stamp (the end of its wait for the deadline, or its start)."""
        self._i = self._row * self._width
        self._buf[self._i] = now
        self._i += 1

    def stamp(self, now: float) -> None:
        self._buf[self._i] = now
        self._i += 1

    def end(self) -> None:
        """The tick is done (all its stamps made); folds every BLOCK ticks."""
        self._row += 1
        if self._row == self.BLOCK:
            self.fold()

    def fold(self) -> None:
        rows = np.asarray(self._buf, dtype=float).reshape(self.BLOCK, self._width)[:self._row]
        durations = np.diff(rows, axis=1)
        for j, name in enumerate(self.stages):
            self.stats[name].add_many(durations[:, j])
        work = rows[:, -1] - rows[:, 0]
        if self._wait is not None:
            work = work - durations[:, self._wait]
        self.stats["work"].add_many(work)
        self._row = 0
        self._buf = [math.nan] * (self.BLOCK * self._width)

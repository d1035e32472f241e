"""The machine a run is on, and its floor: what it does to a loop with no work, the floor
under a realtime run's timing figures (the realtime test and ``hil bench`` measure it beside
their runs), and a process's peak memory."""

from __future__ import annotations

import math
import os
import platform
import resource
import time
from pathlib import Path

import numpy as np

from controller_service import realtime
from io_bridge.analysis.metrics import percentiles


def machine() -> str:
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {load}"


def rss_mb(who: int) -> float:
    """Peak resident set size [MB] of ``who`` (resource.RUSAGE_SELF or RUSAGE_CHILDREN)."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def machine_floor(seconds: float = 5.0, busy: bool = True, poll_idle: bool = False) -> dict:
    """What this machine does to a loop with no work at all, the floor under every realtime
    figure: the jitter [us] of a bare loop sleeping to absolute 1 ms deadlines and the fraction
    of them it overran by more than one period (``overrun_fraction``), and the gaps
    of a busy loop reading the clock (a gap over 2 ms is the host taking the CPU away; ``busy`` False: no busy loop).
    ``poll_idle``: with idle cores polling, as while a run with that ``run.scheduling`` lasts."""
    if not poll_idle:
        return _floor(seconds, busy)
    normal = realtime.current()
    realtime.apply(realtime.Scheduling(poll_idle=True), quiet=True)
    try:
        return _floor(seconds, busy)
    finally:
        realtime.restore(normal)


def _floor(seconds: float, busy: bool) -> dict:
    n = int(seconds * 1e3)
    jitter = np.empty(n)
    t0 = time.perf_counter() + 0.01
    for k in range(n):
        deadline = t0 + k * 1e-3
        remaining = deadline - time.perf_counter()
        if remaining > 0:
            time.sleep(remaining)
        jitter[k] = time.perf_counter() - deadline
    gaps, last = [], time.perf_counter()
    end = last + (seconds if busy else 0.0)
    while last < end:
        now = time.perf_counter()
        if now - last > 2e-3:
            gaps.append(now - last)
        last = now
    return {"sleep_jitter_us": {k: v * 1e6 for k, v in percentiles(jitter).items()},
            "overrun_fraction": float(np.mean(jitter > 1e-3)),
            "busy_gaps_over_2ms": len(gaps), "busy_gap_max_ms": max(gaps, default=0.0) * 1e3,
            "busy_lost_fraction": sum(gaps) / seconds if busy else math.nan}

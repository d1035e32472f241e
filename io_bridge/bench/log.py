"""``hil bench log``: what the run log costs per tick and per simulated second.

A lockstep in-process PI run (Stewart Trajectory 1, ideal) writes its log; its records are then
written again, tick by tick in the file's order, one batch per tick as the bridge writes them,
through a fresh :class:`RunLogWriter`: the caller's cost per tick (serialise, hand over to the
writer thread) and the thread's, which writes the chunks (compress, write) meanwhile; the close
waits for it to finish."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from io_bridge.log.reader import stream_log
from io_bridge.log.writer import RunLogWriter


def replay(path: str | Path, out_dir: str | Path) -> dict:
    """Write the records of log ``path`` again, grouped by tick (log time), into ``out_dir``;
    per-tick wall time [us] percentiles, mean, and the new file's kB per simulated second."""
    ticks: list[list] = []
    last = None
    for topic, log_time, msg in stream_log(path):
        if log_time != last:
            ticks.append([])
            last = log_time
        ticks[-1].append((topic, msg, log_time))
    out = Path(out_dir) / "replay.mcap"
    writer = RunLogWriter(out)
    cost = np.empty(len(ticks))
    began = time.perf_counter()
    for i, records in enumerate(ticks):
        start = time.perf_counter()
        with writer.batch():
            for topic, msg, log_time in records:
                writer.write(topic, msg, log_time)
        cost[i] = time.perf_counter() - start
    handed = time.perf_counter()
    writer.close()
    closed = time.perf_counter()
    seconds = max(t[0][2] for t in ticks if t) * 1e-9 + 1e-3
    us = cost * 1e6
    return {"ticks": len(ticks), "p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "mean_us": float(us.mean()),
            "total_us_per_tick": (closed - began) / len(ticks) * 1e6, "close_ms": (closed - handed) * 1e3,
            "kB_per_sim_s": out.stat().st_size / 1e3 / seconds}


def bench_log(duration: float = 5.0) -> dict:
    """A ``duration`` s run's log written again and timed per tick; prints a table."""
    from hil_configs import bundled
    from io_bridge.bench.inprocess import InProcessController
    from io_bridge.run.launch import run

    with tempfile.TemporaryDirectory() as tmp:
        result = run(bundled("stewart_pi_traj1_ideal"), [f"run.duration={duration}", f'run.log_dir="{tmp}"'],
                     quiet=True, out=None, controller=InProcessController())
        figures = replay(result.log, tmp)
    print(f"Run log cost, PI Stewart Trajectory 1 ideal, {figures['ticks']} ticks written again")
    print("| figure | value |\n|---|---|")
    print(f"| the caller's cost per tick p50 / p99 / max | {figures['p50_us']:.1f} / {figures['p99_us']:.1f} / "
          f"{figures['max_us']:.0f} us |")
    print(f"| the caller's cost per tick, mean | {figures['mean_us']:.1f} us |")
    print(f"| wall time per tick, first write to closed file (the thread's chunks, compression, writes) | "
          f"{figures['total_us_per_tick']:.1f} us |")
    print(f"| close: waiting for the thread, summary, fsync | {figures['close_ms']:.1f} ms |")
    print(f"| MCAP size | {figures['kB_per_sim_s']:.0f} kB per simulated second |")
    return figures

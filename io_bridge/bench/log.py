"""``hil bench log``: what the run log costs per tick and per simulated second, and where its
bytes go.

A lockstep in-process PI run (Stewart Trajectory 1, ideal) writes its log; its records are then
written again, tick by tick in the file's order, one batch per tick as the bridge writes them,
through a fresh :class:`RunLogWriter`: the caller's cost per tick (serialise, hand over to the
writer thread) and the thread's, which writes the chunks (compress, write) meanwhile; the close
waits for it to finish.  :func:`bytes_per_tick` compresses each topic's records alone, and each
field of ``/truth`` and ``/sensors`` alone, as the writer's chunks are."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import zstandard

from controller_service.protocol.messages import is_repeated_field
from io_bridge.log.reader import stream_log
from io_bridge.log.writer import DEFAULT_CHUNK_SIZE, RunLogWriter

FIELDS_OF = ("/truth", "/sensors")  # the 1 kHz topics whose fields bytes_per_tick takes apart


def ticks_of(path: str | Path) -> list[list]:
    """The records of log ``path``, (topic, message, log time [ns]) each, grouped by log time
    (a lockstep run's tick: its sensors, command, truth, timing and scene)."""
    ticks: list[list] = []
    last = None
    for topic, log_time, msg in stream_log(path):
        if log_time != last:
            ticks.append([])
            last = log_time
        ticks[-1].append((topic, msg, log_time))
    return ticks


def replay(path: str | Path, out_dir: str | Path) -> dict:
    """Write the records of log ``path`` again, grouped by tick (log time), into ``out_dir``;
    per-tick wall time [us] percentiles, mean, and the new file's kB per simulated second."""
    ticks = ticks_of(path)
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


def _compressed(records: list[bytes], chunk_size: int) -> int:
    """Bytes of ``records`` in chunks of ``chunk_size``, each compressed as the mcap writer does."""
    total, chunk = 0, bytearray()
    for data in records:
        chunk += data
        if len(chunk) >= chunk_size:
            total += len(zstandard.compress(bytes(chunk)))
            chunk.clear()
    return total + (len(zstandard.compress(bytes(chunk))) if chunk else 0)


def _field_alone(msg, field):
    """A message of ``msg``'s type holding only ``field`` of it."""
    one = type(msg)()
    if is_repeated_field(field):  # of scalars or of messages (StewartSensors.tune)
        getattr(one, field.name).extend(getattr(msg, field.name))
    elif field.type == field.TYPE_MESSAGE:
        getattr(one, field.name).CopyFrom(getattr(msg, field.name))
    else:
        setattr(one, field.name, getattr(msg, field.name))
    return one


def bytes_per_tick(path: str | Path, chunk_size: int = DEFAULT_CHUNK_SIZE) -> dict[str, float]:
    """Compressed bytes per tick (a tick: a /truth record) of each topic's records alone, and of
    each field of :data:`FIELDS_OF` alone ("/truth.pose": one field per record), in chunks of
    ``chunk_size`` compressed as the mcap writer compresses them (zstd, its default level)."""
    records: dict[str, list] = {}
    for topic, _, msg in stream_log(path):
        records.setdefault(topic, []).append(msg)
    ticks = max(len(records.get("/truth", ())), 1)
    out = {topic: _compressed([m.SerializeToString() for m in msgs], chunk_size) / ticks
           for topic, msgs in records.items()}
    for topic in FIELDS_OF:
        msgs = records.get(topic, [])
        for field in msgs[0].DESCRIPTOR.fields if msgs else ():
            alone = [_field_alone(m, field).SerializeToString() for m in msgs]
            out[f"{topic}.{field.name}"] = _compressed(alone, chunk_size) / ticks
    return out


def bench_log(duration: float = 5.0) -> dict:
    """A ``duration`` s run's log written again and timed per tick; prints a table."""
    from hil_configs import bundled
    from io_bridge.run.inprocess import InProcessController
    from io_bridge.run.launch import run

    with tempfile.TemporaryDirectory() as tmp:
        result = run(bundled("stewart_pi_traj1_ideal"), [f"run.duration={duration}", f'run.log_dir="{tmp}"'],
                     quiet=True, out=None, controller=InProcessController())
        figures = replay(result.log, tmp)
        figures["bytes_per_tick"] = bytes_per_tick(result.log)
    print(f"Run log cost, PI Stewart Trajectory 1 ideal, {figures['ticks']} ticks written again")
    print("| figure | value |\n|---|---|")
    print(f"| the caller's cost per tick p50 / p99 / max | {figures['p50_us']:.1f} / {figures['p99_us']:.1f} / "
          f"{figures['max_us']:.0f} us |")
    print(f"| the caller's cost per tick, mean | {figures['mean_us']:.1f} us |")
    print(f"| wall time per tick, first write to closed file (the thread's chunks, compression, writes) | "
          f"{figures['total_us_per_tick']:.1f} us |")
    print(f"| close: waiting for the thread, summary, fsync | {figures['close_ms']:.1f} ms |")
    print(f"| MCAP size | {figures['kB_per_sim_s']:.0f} kB per simulated second |")
    print("\nWhere the bytes go: each topic's records alone, and each field of /truth and /sensors alone,"
          " compressed as the writer's chunks (zstd, 64 kB)")
    print("| topic / field | bytes per tick |\n|---|---|")
    for name, size in figures["bytes_per_tick"].items():
        print(f"| {name} | {size:.1f} |")
    return figures

"""``hil bench transport``: the zenoh round trip of one tick under each way of receiving and
publishing, and with the processes pinned and raised to SCHED_FIFO.

As ``hil bench link`` (:mod:`io_bridge.bench.pingpong`), over the run's secured link, one
link per variant, the variants taking turns one round trip at a time:

- ``callback``: a Python callback on zenoh's thread on both sides (the bridge's side puts
  the payload in a queue its main thread blocks on; the responder answers from the callback);
- ``recv``: a FIFO handler on both sides, ``recv()`` in the main thread (zenoh's ``z_ping``);
- ``+express``: publishers with ``CongestionControl.BLOCK`` and ``express=True`` (no batching);
- ``+priority``: and ``Priority.REAL_TIME`` (``recv+priority``: without express);
- ``+sched``: and both processes pinned to different cores at SCHED_FIFO (the responder from
  its start, this side during its turns; every thread of each, zenoh's too);
- ``+poll_idle``: and idle cores polling instead of halting during its turns (``run.scheduling``'s
  ``poll_idle``, a request to the kernel that holds for the whole machine).
"""

from __future__ import annotations

import numpy as np

from io_bridge.analysis.metrics import percentiles
from io_bridge.run.machine import machine
from io_bridge.bench.pingpong import Way, sensors_payload, take_turns

VARIANTS = {
    "callback": Way(),
    "callback+express": Way(express=True),
    "recv": Way(recv=True),
    "recv+express": Way(recv=True, express=True),
    "recv+express+priority": Way(recv=True, express=True, priority=True),
    "recv+priority": Way(recv=True, priority=True),
    "recv+express+priority+sched": Way(recv=True, express=True, priority=True, sched=True),
    "recv+priority+sched": Way(recv=True, priority=True, sched=True),
    "recv+priority+sched+poll_idle": Way(recv=True, priority=True, sched=True, poll_idle=True),
}


def bench_transport(round_trips: int = 5000) -> dict:
    """``round_trips`` round trips per variant, taking turns; prints a table [us]."""
    times = take_turns(VARIANTS, round_trips)
    figures = {}
    for name, t in times.items():
        figures[name] = {k: v * 1e6 for k, v in percentiles(t).items()}
        figures[name]["minus_callback_paired"] = float(np.median(t - times["callback"])) * 1e6
    print(f"Transport benchmark: zenoh round trip of one tick ({len(sensors_payload(1))}-byte sensors out, a command "
          f"back) over the run's secured loopback link, {round_trips} per variant, taking turns ({machine()})")
    print("| variant | round trip p50 / p99 / max | minus callback's, median over the turns |\n|---|---|---|")
    for name, f in figures.items():
        print(f"| {name} | {f['p50']:.0f} / {f['p99']:.0f} / {f['max']:.0f} us | {f['minus_callback_paired']:+.1f} us |")
    return figures

"""``hil bench link``: what the link's authentication and access control cost per tick.

The zenoh round trip of one tick (:mod:`io_bridge.bench.pingpong`: this process publishes
tick k's sensors and blocks until the command answering k, as the lockstep loop does; a
responder process answers from a callback) over three links on
loopback: open (no authentication, no access control), user/password authentication alone,
and authentication with the run's access control (what every run uses).  The links take
turns, one round trip at a time, and each link's round trip is compared with the open
link's of the same turn.
"""

from __future__ import annotations

import numpy as np

from io_bridge.analysis.metrics import percentiles
from io_bridge.run.machine import machine
from io_bridge.bench.pingpong import SECURITY, Way, sensors_payload, take_turns


def bench_link(round_trips: int = 20_000) -> dict:
    """``round_trips`` round trips per link, the links taking turns; prints a table."""
    times = take_turns({security: Way(security=security) for security in SECURITY}, round_trips)
    figures = {}
    for name, t in times.items():
        figures[name] = {k: v * 1e6 for k, v in percentiles(t).items()}
        figures[name]["mean"] = float(np.mean(t)) * 1e6
        # paired within each turn, so that what the machine does at that moment cancels out
        figures[name]["minus_open_paired"] = float(np.median(t - times["open"])) * 1e6
    print(f"Link benchmark: zenoh round trip of one tick ({len(sensors_payload(1))}-byte sensors out, a command "
          f"back), {round_trips} per link, the links taking turns ({machine()})")
    print("| link | round trip p50 / p99 / max | mean | minus open's, median over the turns |\n|---|---|---|---|")
    for name, f in figures.items():
        print(f"| {name} | {f['p50']:.0f} / {f['p99']:.0f} / {f['max']:.0f} us | {f['mean']:.1f} us "
              f"| {f['minus_open_paired']:+.1f} us |")
    return figures

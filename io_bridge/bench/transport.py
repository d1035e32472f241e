"""``hil bench transport``: the zenoh round trip of one tick under each way of receiving and
publishing, and with the processes pinned and raised to SCHED_FIFO.

As ``hil bench link`` (a Stewart sensors message out, the command answering its seq back,
between this process and a responder in its own process, over the run's secured link on
loopback), one link per variant, the variants taking turns one round trip at a time so that
the machine's load hits all alike:

- ``callback``: a Python callback on zenoh's thread on both sides (the bridge's side puts
  the payload in a queue its main thread blocks on; the responder answers from the callback);
- ``recv``: a FIFO handler on both sides, ``recv()`` in the main thread (zenoh's ``z_ping``);
- ``+express``: publishers with ``CongestionControl.BLOCK`` and ``express=True`` (no batching);
- ``+priority``: and ``Priority.REAL_TIME`` (``recv+priority``: without express);
- ``+sched``: and both processes pinned to different cores at SCHED_FIFO (the responder from
  its start, this side during its turns; every thread of each, zenoh's too).
"""

from __future__ import annotations

import queue
import subprocess
import sys
import time

import numpy as np
import zenoh

from controller_service import realtime
from controller_service.protocol import messages
from controller_service.protocol.keys import keys
from io_bridge.analysis.metrics import percentiles
from io_bridge.bench.link import RUN_ID, _sensors, _settings
from io_bridge.bench.machine import machine
from controller_service.protocol.access import dictionary_file, dump_credentials, load_credentials, new_credentials
from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session, zenoh_config

#: variant -> (receive in the main thread, express + BLOCK, REAL_TIME priority, pinned + SCHED_FIFO)
VARIANTS = {
    "callback": (False, False, False, False),
    "callback+express": (False, True, False, False),
    "recv": (True, False, False, False),
    "recv+express": (True, True, False, False),
    "recv+express+priority": (True, True, True, False),
    "recv+priority": (True, False, True, False),
    "recv+express+priority+sched": (True, True, True, True),
    "recv+priority+sched": (True, False, True, True),
}


def _publisher(session, key: str, express: bool, priority: bool):
    options = {}
    if express:
        options.update(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    if priority:
        options["priority"] = zenoh.Priority.REAL_TIME
    return session.declare_publisher(key, **options)


class _Link:
    """The bridge side of one variant and its responder process, over the run's secured link."""

    def __init__(self, variant: str):
        self.variant = variant
        self.recv, express, priority, self.sched = VARIANTS[variant]
        self.endpoint = loopback_endpoint(free_tcp_port())
        credentials = new_credentials()
        with dictionary_file(credentials) as users:
            self.session = open_session(config=zenoh_config(listen=[self.endpoint],
                                                            extra=_settings("auth+acl", "bridge", credentials, users)))
        k = keys(RUN_ID)
        if self.recv:
            self.subscriber = self.session.declare_subscriber(k.command, zenoh.handlers.FifoChannel(256))
        else:
            self.answers: queue.SimpleQueue = queue.SimpleQueue()
            self.subscriber = self.session.declare_subscriber(k.command,
                                                              lambda s: self.answers.put(s.payload.to_bytes()))
        self.publisher = _publisher(self.session, k.sensors, express, priority)
        self.seq = 0
        self.responder = subprocess.Popen([sys.executable, "-m", "io_bridge.bench.transport", variant, self.endpoint],
                                          stdin=subprocess.PIPE, text=True)
        self.responder.stdin.write(dump_credentials(credentials))
        self.responder.stdin.close()

    def _next(self, timeout: float) -> bytes | None:
        if not self.recv:
            try:
                return self.answers.get(timeout=timeout)
            except queue.Empty:
                return None
        sample = self.subscriber.try_recv() if timeout < 1.0 else self.subscriber.recv()
        return None if sample is None else sample.payload.to_bytes()

    def warm_up(self, n: int = 200, timeout: float = 30.0) -> None:
        """Until ``n`` answers came back (the first sensors go out before the responder listens)."""
        began, got = time.monotonic(), 0
        while got < n:
            if time.monotonic() - began > timeout:
                raise RuntimeError(f"no answer from the {self.variant} responder at {self.endpoint}")
            self.seq += 1
            self.publisher.put(_sensors(self.seq))
            time.sleep(0.005)
            while self._next(0.0) is not None:
                got += 1

    def round_trip(self) -> float:
        """One round trip [s]: publish tick k, block until the command answering k."""
        self.seq += 1
        payload = _sensors(self.seq)
        began = time.perf_counter()
        self.publisher.put(payload)
        while messages.decode(messages.StewartCommand, self._next(30.0)).seq != self.seq:
            pass
        return time.perf_counter() - began

    def close(self) -> None:
        self.responder.terminate()
        self.responder.wait(10)
        self.subscriber.undeclare()
        self.session.close()


def bench_transport(round_trips: int = 5000) -> dict:
    """``round_trips`` round trips per variant, taking turns; prints a table [us]."""
    links = {name: _Link(name) for name in VARIANTS}
    names = list(VARIANTS)
    normal = realtime.current()
    try:
        for link in links.values():
            link.warm_up()
        times = {name: np.empty(round_trips) for name in names}
        for turn in range(round_trips):
            for name in names[turn % len(names):] + names[:turn % len(names)]:
                link = links[name]
                if link.sched:
                    realtime.apply(realtime.Scheduling(cpu=0, fifo=True), quiet=True)  # every thread, zenoh's too
                times[name][turn] = link.round_trip()
                if link.sched:
                    realtime.restore(normal)
    finally:
        for link in links.values():
            link.close()
    figures = {}
    for name, t in times.items():
        figures[name] = {k: v * 1e6 for k, v in percentiles(t).items()}
        figures[name]["minus_callback_paired"] = float(np.median(t - times["callback"])) * 1e6
    print(f"Transport benchmark: zenoh round trip of one tick ({len(_sensors(1))}-byte sensors out, a command "
          f"back) over the run's secured loopback link, {round_trips} per variant, taking turns ({machine()})")
    print("| variant | round trip p50 / p99 / max | minus callback's, median over the turns |\n|---|---|---|")
    for name, f in figures.items():
        print(f"| {name} | {f['p50']:.0f} / {f['p99']:.0f} / {f['max']:.0f} us | {f['minus_callback_paired']:+.1f} us |")
    return figures


def respond(variant: str, endpoint: str) -> None:
    """The responder of ``variant``: answer every sensors message with a command of its seq."""
    use_recv, express, priority, sched = VARIANTS[variant]
    if sched:
        realtime.apply(realtime.Scheduling(cpu=1, fifo=True), quiet=True)
    credentials = load_credentials("-")
    session = open_session(config=zenoh_config(connect=[endpoint],
                                               extra=_settings("auth+acl", "controller", credentials)))
    k = keys(RUN_ID)
    publisher = _publisher(session, k.command, express, priority)

    def answer(sample) -> None:
        seq = messages.decode(messages.StewartSensors, sample.payload.to_bytes()).seq
        publisher.put(messages.encode(messages.command("stewart", seq, [0.5] * 6, 0, 1e-4)))

    if use_recv:
        subscriber = session.declare_subscriber(k.sensors, zenoh.handlers.FifoChannel(256))
        for sample in subscriber:  # until terminated
            answer(sample)
    subscriber = session.declare_subscriber(k.sensors, answer)
    while subscriber:
        time.sleep(3600)  # until terminated


if __name__ == "__main__":
    respond(sys.argv[1], sys.argv[2])

"""The zenoh round trip of one tick, the measure of ``hil bench link`` and ``hil bench transport``.

This process plays the bridge's side: it publishes a Stewart sensors message of tick k and
blocks until the command answering k.  A responder in its own process
(``python -m io_bridge.bench.pingpong``) plays the controller's side: it decodes the sensors
and answers.  A :class:`Way` says how the link is secured, how each side receives
(a callback on zenoh's thread, or ``recv()`` on a FIFO handler in the main thread, as zenoh's
``z_ping``), how it publishes and whether both processes run pinned at SCHED_FIFO.
:func:`take_turns` runs the round trips of several links one at a time in turn, so that the
machine's load hits all of them alike.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import zenoh

from controller_service import realtime
from controller_service.protocol import messages
from controller_service.protocol.access import (RunCredentials, bridge_settings, controller_settings,
                                                dictionary_file, dump_credentials, load_credentials)
from controller_service.protocol.keys import keys
from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session, zenoh_config

RUN_ID = "bench-link"
SECURITY = ("open", "auth", "auth+acl")  # no authentication; user/password; and the run's access control
WARM_UP = 200  # answers each link gets before its round trips are timed


@dataclass(frozen=True)
class Way:
    """How one link runs (``security`` one of :data:`SECURITY`)."""

    security: str = "auth+acl"
    recv: bool = False  # a FIFO handler and recv() in the main thread, instead of a callback
    express: bool = False  # publishers with CongestionControl.BLOCK and express=True
    priority: bool = False  # publishers at Priority.REAL_TIME
    sched: bool = False  # both processes pinned to different cores at SCHED_FIFO
    poll_idle: bool = False  # idle cores poll during this link's turns (this side holds the request)


def sensors_payload(seq: int) -> bytes:
    """A Stewart sensors message of the real size (six legs, 18 ADC readings, a reference)."""
    six = [0.1] * 6
    reference = messages.StewartReference(pose=six, pose_rate=six, pose_accel=six, leg=six, leg_rate=six,
                                          leg_accel=six)
    return messages.encode(messages.StewartSensors(seq=seq, time=seq * 1e-3, leg_length=six, leg_velocity=six,
                                                   p1=six, p2=six, raw_volts=[0.5] * 18, reference=reference))


def _settings(way: Way, side: str, credentials, users=None) -> dict:
    if way.security == "open":
        return {}
    if side == "controller":
        return controller_settings(credentials)
    settings = bridge_settings(RUN_ID, credentials, users)
    if way.security == "auth":
        del settings["access_control"]
    return settings


def _publisher(session, key: str, way: Way):
    options = {}
    if way.express:
        options.update(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    if way.priority:
        options["priority"] = zenoh.Priority.REAL_TIME
    return session.declare_publisher(key, **options)


class Link:
    """The bridge's side of one link and its responder process."""

    def __init__(self, way: Way):
        self.way = way
        self.endpoint = loopback_endpoint(free_tcp_port())
        credentials = RunCredentials.new()
        with dictionary_file(*credentials.all()) as users:
            self.session = open_session(config=zenoh_config(listen=[self.endpoint],
                                                            extra=_settings(way, "bridge", credentials, users)))
        k = keys(RUN_ID)
        if way.recv:
            self.subscriber = self.session.declare_subscriber(k.command, zenoh.handlers.FifoChannel(256))
        else:
            self.answers: queue.SimpleQueue = queue.SimpleQueue()
            self.subscriber = self.session.declare_subscriber(k.command,
                                                              lambda s: self.answers.put(s.payload.to_bytes()))
        self.publisher = _publisher(self.session, k.sensors, way)
        self.seq = 0
        self.responder = subprocess.Popen([sys.executable, "-m", "io_bridge.bench.pingpong", self.endpoint,
                                           json.dumps(asdict(way))], stdin=subprocess.PIPE, text=True)
        self.responder.stdin.write(dump_credentials(credentials.controller))
        self.responder.stdin.close()

    def _next(self, timeout: float) -> bytes | None:
        """The next answer's payload, None after ``timeout`` [s] (recv: 0 polls, else blocks)."""
        if not self.way.recv:
            try:
                return self.answers.get(timeout=timeout)
            except queue.Empty:
                return None
        sample = self.subscriber.try_recv() if timeout < 1.0 else self.subscriber.recv()
        return None if sample is None else sample.payload.to_bytes()

    def warm_up(self, n: int = WARM_UP, timeout: float = 30.0) -> None:
        """Until ``n`` answers came back (the first sensors go out before the responder listens)."""
        began, got = time.monotonic(), 0
        while got < n:
            if time.monotonic() - began > timeout:
                raise RuntimeError(f"no answer from the responder at {self.endpoint} ({self.way})")
            self.seq += 1
            self.publisher.put(sensors_payload(self.seq))
            time.sleep(0.005)
            while self._next(0.0) is not None:
                got += 1

    def round_trip(self) -> float:
        """One round trip [s]: publish tick k, block until the command answering k."""
        self.seq += 1
        payload = sensors_payload(self.seq)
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


def take_turns(ways: dict[str, Way], round_trips: int) -> dict[str, np.ndarray]:
    """``round_trips`` round trips [s] over each link, one at a time in turn (each turn led by
    another); a ``sched`` link's turns run this side pinned as the run's bridge is (its loop on
    core 0, its zenoh threads on core 1) at SCHED_FIFO, a ``poll_idle`` one's with idle cores
    polling (:mod:`controller_service.realtime`)."""
    links = {name: Link(way) for name, way in ways.items()}
    names = list(ways)
    normal = realtime.current()
    try:
        for link in links.values():
            link.warm_up(min(WARM_UP, round_trips))  # 5 ms apart: a short bench warms up as long as it measures
        times = {name: np.empty(round_trips) for name in names}
        for turn in range(round_trips):
            for name in names[turn % len(names):] + names[:turn % len(names)]:
                link = links[name]
                changed = link.way.sched or link.way.poll_idle
                if changed:
                    realtime.apply(realtime.Scheduling(cpu=realtime.BRIDGE_CPU if link.way.sched else None,
                                                       fifo=link.way.sched, io_cpu=realtime.CONTROLLER_CPU,
                                                       poll_idle=link.way.poll_idle), quiet=True)
                times[name][turn] = link.round_trip()
                if changed:
                    realtime.restore(normal)
    finally:
        for link in links.values():
            link.close()
    return times


def respond(endpoint: str, way: Way) -> None:
    """The responder: answer every sensors message with a command of its seq, until terminated."""
    if way.sched:
        realtime.apply(realtime.Scheduling(cpu=realtime.CONTROLLER_CPU, fifo=True), quiet=True)
    credentials = load_credentials("-") if way.security != "open" else None
    session = open_session(config=zenoh_config(connect=[endpoint], extra=_settings(way, "controller", credentials)))
    k = keys(RUN_ID)
    publisher = _publisher(session, k.command, way)

    def answer(sample) -> None:
        seq = messages.decode(messages.StewartSensors, sample.payload.to_bytes()).seq
        publisher.put(messages.encode(messages.command("stewart", seq, [0.5] * 6, 0, 1e-4)))

    if way.recv:
        for sample in session.declare_subscriber(k.sensors, zenoh.handlers.FifoChannel(256)):
            answer(sample)
    subscriber = session.declare_subscriber(k.sensors, answer)
    while subscriber:
        time.sleep(3600)


if __name__ == "__main__":
    respond(sys.argv[1], Way(**json.loads(sys.argv[2])))

"""``hil bench link``: what the link's authentication and access control cost per tick.

The zenoh round trip of one tick, between this process (the bridge's side: publish a
sensors message of tick k, block on a queue fed by the command subscriber until the command
answering k, as the lockstep loop does) and a responder in its own process (the controller's
side: decode the sensors and answer from the callback, as ``ControllerNode`` does), over
three links on loopback: open (no
authentication, no access control), user/password authentication alone, and authentication
with the run's access control (what every run uses).  The links take turns, one round trip
at a time, so that the machine's load hits all three alike, and each link's round trip is
compared with the open link's of the same turn.
"""

from __future__ import annotations

import queue
import subprocess
import sys
import time

import numpy as np

from controller_service.protocol import messages
from controller_service.protocol.access import (bridge_settings, controller_settings, dictionary_file,
                                                dump_credentials, load_credentials, new_credentials)
from controller_service.protocol.keys import keys
from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session, zenoh_config
from io_bridge.analysis.metrics import percentiles
from io_bridge.bench.machine import machine

LINKS = ("open", "auth", "auth+acl")
RUN_ID = "bench-link"


def _sensors(seq: int) -> bytes:
    """A Stewart sensors message of the real size (six legs, 18 ADC readings, a reference)."""
    six = [0.1] * 6
    reference = messages.StewartReference(pose=six, pose_rate=six, pose_accel=six, leg=six, leg_rate=six,
                                          leg_accel=six)
    return messages.encode(messages.StewartSensors(seq=seq, time=seq * 1e-3, leg_length=six, leg_velocity=six,
                                                   p1=six, p2=six, raw_volts=[0.5] * 18, reference=reference))


def _settings(link: str, side: str, credentials, users=None) -> dict:
    if link == "open":
        return {}
    if side == "controller":
        return controller_settings(credentials)
    settings = bridge_settings(RUN_ID, credentials, users)
    if link == "auth":
        del settings["access_control"]
    return settings


class _Link:
    """One bridge-side session and its responder process, over link ``link``."""

    def __init__(self, link: str):
        self.endpoint = loopback_endpoint(free_tcp_port())
        credentials = new_credentials()
        with dictionary_file(credentials) as users:
            self.session = open_session(config=zenoh_config(listen=[self.endpoint],
                                                            extra=_settings(link, "bridge", credentials, users)))
        k = keys(RUN_ID)
        self.answers: queue.SimpleQueue = queue.SimpleQueue()
        self.subscriber = self.session.declare_subscriber(k.command, lambda s: self.answers.put(s.payload.to_bytes()))
        self.publisher = self.session.declare_publisher(k.sensors)
        self.seq = 0
        self.responder = subprocess.Popen([sys.executable, "-m", "io_bridge.bench.link", link, self.endpoint],
                                          stdin=subprocess.PIPE, text=True)
        self.responder.stdin.write(dump_credentials(credentials))
        self.responder.stdin.close()

    def round_trips(self, n: int, timeout: float = 30.0) -> np.ndarray:
        """``n`` round trips [s], each until the command answering its tick; the first ones
        wait for the responder to come up."""
        out = np.empty(n)
        for i in range(n):
            self.seq += 1
            payload = _sensors(self.seq)
            began = time.perf_counter()
            self.publisher.put(payload)
            while True:
                try:
                    if messages.decode(messages.StewartCommand, self.answers.get(timeout=0.1)).seq == self.seq:
                        break
                except queue.Empty:
                    if time.perf_counter() - began > timeout:
                        raise RuntimeError(f"no answer from the responder at {self.endpoint}") from None
                    self.publisher.put(payload)  # before the responder's subscription arrived
            out[i] = time.perf_counter() - began
        return out

    def close(self) -> None:
        self.responder.terminate()
        self.responder.wait(10)
        self.subscriber.undeclare()
        self.session.close()


def bench_link(round_trips: int = 20_000) -> dict:
    """``round_trips`` round trips per link, the links taking turns one round trip at a time
    (each turn led by another); prints a table."""
    links = {name: _Link(name) for name in LINKS}
    try:
        for link in links.values():
            link.round_trips(200)  # warm up: the responder comes up, the routes settle
        times = {name: np.empty(round_trips) for name in LINKS}
        for turn in range(round_trips):
            for name in LINKS[turn % 3:] + LINKS[:turn % 3]:
                times[name][turn] = links[name].round_trips(1)[0]
    finally:
        for link in links.values():
            link.close()
    figures = {}
    for name, t in times.items():
        figures[name] = {k: v * 1e6 for k, v in percentiles(t).items()}
        figures[name]["mean"] = float(np.mean(t)) * 1e6
        # paired within each turn, so that what the machine does at that moment cancels out
        figures[name]["minus_open_paired"] = float(np.median(t - times["open"])) * 1e6
    print(f"Link benchmark: zenoh round trip of one tick ({len(_sensors(1))}-byte sensors out, a command back), "
          f"{round_trips} per link, the links taking turns ({machine()})")
    print("| link | round trip p50 / p99 / max | mean | minus open's, median over the turns |\n|---|---|---|---|")
    for name, f in figures.items():
        print(f"| {name} | {f['p50']:.0f} / {f['p99']:.0f} / {f['max']:.0f} us | {f['mean']:.1f} us "
              f"| {f['minus_open_paired']:+.1f} us |")
    return figures


def respond(link: str, endpoint: str) -> None:
    """The responder: answer every sensors message with a command of its seq, from the callback."""
    credentials = load_credentials("-") if link != "open" else None
    session = open_session(config=zenoh_config(connect=[endpoint],
                                               extra=_settings(link, "controller", credentials)))
    k = keys(RUN_ID)
    publisher = session.declare_publisher(k.command)
    def answer(sample) -> None:
        seq = messages.decode(messages.StewartSensors, sample.payload.to_bytes()).seq
        publisher.put(messages.encode(messages.command("stewart", seq, [0.5] * 6, 0, 1e-4)))

    subscriber = session.declare_subscriber(k.sensors, answer)
    while subscriber:
        time.sleep(3600)  # until terminated


if __name__ == "__main__":
    respond(sys.argv[1], sys.argv[2])

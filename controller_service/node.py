"""A controller as its own process: joins the run's link with the run's credentials,
subscribes to the run's sensors over zenoh, answers each tick with a command, says hello
(with the id of the channel layout the bridge announced, once it has checked it names the
channels it was given) until the bridge starts, stops when the bridge reports the run's end,
retires it (after a swap) or its liveliness token goes away (``python -m controller_service NAME --run-id ID --connect
ENDPOINT``, credentials on stdin)."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
import traceback

import zenoh

from controller_service import realtime
from controller_service.controllers.base import Rig
from controller_service.controllers.registry import resolve
from controller_service.protocol import messages
from controller_service.protocol.access import Credentials, controller_settings
from controller_service.protocol.keys import keys
from controller_service.protocol.layout import Binding
from controller_service.protocol.mailbox import Mailbox, loop_publisher
from controller_service.protocol.measurement import from_sensors
from controller_service.protocol.session import open_session, zenoh_config

VERSION = "0.1.0"
HOUSEKEEPING = 0.2  # s between hellos (until the run starts) and checks for a silent bridge


class ControllerNode:
    """A controller attached to a run's keys on a zenoh session: answers each sensors
    message with a command and notes when the bridge reports the end of the run.

    Sensors come to :meth:`on_sensors`, a callback on zenoh's thread, or with ``main_thread``
    to a :class:`Mailbox` that :meth:`answer` reads in the caller's thread (one hand-off
    less; the controller process does this).  Callbacks run on zenoh's threads; :meth:`close`
    waits for the one running, and the ones after it return at once, so nothing uses the
    session once it is closed."""

    def __init__(self, name: str, run_id: str, parameters: dict, rig: Rig, session, main_thread: bool = False,
                 slot: str = "controller", from_seq: int = 0):
        self.name, self.run_id = name, run_id
        self.rig = rig
        self.layout_id = 0  # of the layout the bridge announced, once checked
        self.controller = resolve(name)(parameters, rig)
        self.controller.reset()
        self.kind = self.controller.kind
        self._sensors_type = messages.sensors_type(self.kind)
        self.keys = keys(run_id)
        self.from_seq = from_seq  # sensors of earlier ticks are not answered
        swap = slot == "swap"  # started beside the running controller, to take over from it
        self.beside = swap or from_seq > 0  # sensors do not mean the bridge took its hello: a status does
        self.hello_key = self.keys.hello_swap if swap else self.keys.hello
        self.session = session
        self.publisher = loop_publisher(session, self.keys.command_swap if swap else self.keys.command)
        self.ended = threading.Event()
        self.started = threading.Event()
        self.failure: list[str] = []
        self.last_seen = time.monotonic()
        self._lock = threading.Lock()  # held by a callback, and by close() to end them
        self._closed = False
        self.mailbox = Mailbox(session, self.keys.sensors) if main_thread else None
        self.subscribers = [self.mailbox or session.declare_subscriber(self.keys.sensors, self.on_sensors),
                            session.declare_subscriber(self.keys.status, self.on_status),
                            session.declare_subscriber(self.keys.layout, self.on_layout)]

    def answer(self, timeout: float) -> None:
        """With ``main_thread``: answer the next sensors message, if one comes within ``timeout`` s."""
        got = self.mailbox.get(timeout)
        if got is not None:
            self._answer(got[1], got[0])

    def on_sensors(self, sample) -> None:
        self._answer(sample.payload.to_bytes(), time.perf_counter())

    def _answer(self, payload: bytes, began: float) -> None:
        """Decode, step the controller, publish the command; ``began``: when the sensors came [s]."""
        with self._lock:
            if self._closed:
                return
            if not self.beside:
                self.started.set()
            self.last_seen = time.monotonic()
            try:
                msg = messages.decode(self._sensors_type, payload)
                if msg.seq < self.from_seq:
                    return
                for setting in msg.tune:
                    self._tune(setting)
                cmd = self.controller.step(from_sensors(msg))
                out = messages.command(self.kind, msg.seq, cmd.volts, cmd.flags, time.perf_counter() - began,
                                       cmd.estimates)
                self.publisher.put(out.SerializeToString())
            except Exception:
                self.failure.append(traceback.format_exc())
                self.ended.set()

    def _tune(self, setting) -> None:
        """A parameter change the sensors message brought (hil tune; the bridge checked it on its
        twin of this controller): applied before this tick's step."""
        try:
            self.controller.tune(setting.key, json.loads(setting.value_json))
        except (AttributeError, ValueError, TypeError) as exc:  # reported; the controller goes on as it was
            print(f"controller {self.name}: tune {setting.key}: {exc}", file=sys.stderr)

    def on_status(self, sample) -> None:
        try:
            status = messages.decode(messages.BridgeStatus, sample.payload.to_bytes())
        except messages.WireError:
            return
        with self._lock:
            if self._closed:
                return
            self.last_seen = time.monotonic()
            if status.state in messages.FINAL_STATES or os.getpid() in status.retired:
                self.ended.set()
            elif os.getpid() in status.welcomed:
                self.started.set()
            elif status.state == messages.BridgeStatus.STARTING and not self.started.is_set():
                self.say_hello()  # the bridge is waiting for its controller

    def on_layout(self, sample) -> None:
        """The bridge's channel layout: bound when it names the channels this controller was
        given (a built-in plant's controller may start without it)."""
        try:
            layout = messages.decode(messages.ChannelLayout, sample.payload.to_bytes())
        except messages.WireError:
            return
        with self._lock:
            if self._closed or self.layout_id == layout.layout_id:
                return
            given, announced = self.rig.channels, Binding.of(layout)
            if given.sensors and given != announced:
                self.failure.append(f"the bridge's channels {announced} are not the ones this controller was "
                                    f"given, {given}")
                self.ended.set()
                return
            self.layout_id = layout.layout_id
            if not self.started.is_set():
                self.say_hello()

    def on_bridge(self, sample) -> None:
        """A change of the bridge's liveliness token: its going away before the run's end
        means the bridge is gone (killed, or its host lost)."""
        if sample.kind == zenoh.SampleKind.DELETE and not self.ended.is_set():
            self.failure.append("lost the bridge: its liveliness token went away before the run's end")
            self.ended.set()

    def say_hello(self) -> None:
        hello = messages.controller_hello(self.run_id, self.name, VERSION, os.getpid(), self.layout_id)
        self.session.put(self.hello_key, hello.SerializeToString())

    def close(self) -> None:
        with self._lock:
            self._closed = True
        for sub in self.subscribers:
            sub.undeclare()


def serve(name: str, run_id: str, connect: str, credentials: Credentials, parameters: dict, rig: Rig,
          idle_timeout: float = 30.0, scheduling: realtime.Scheduling = realtime.Scheduling(),
          slot: str = "controller", from_seq: int = 0) -> int:
    """Run controller ``name`` against the bridge at ``connect``, authenticated with the
    run's ``credentials``, until the run ends, its threads scheduled as ``scheduling`` says;
    ``slot`` "swap": as the controller that takes over from the running one (its own command
    and hello keys), answering the sensors of tick ``from_seq`` and after.  Returns the process
    exit code (0 when the bridge reported the end of the run, or retired this controller after
    a swap).

    A Ctrl-C (SIGINT) ends it with one line, ``interrupted``, at any moment.  ``hil run``
    starts the process with SIGINT blocked, so that a terminal's Ctrl-C, which reaches the
    whole process group, cannot land in its imports; it is unblocked here, and one that came
    meanwhile is taken at once."""
    sys.setswitchinterval(50e-6)  # zenoh's callback threads get in quickly while the main thread computes
    session = node = None
    failure: list[str] = []
    normal = realtime.current()
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        try:
            session = open_session(config=zenoh_config(connect=[connect], extra=controller_settings(credentials)))
        except zenoh.ZError as exc:
            print(f"controller {name}: the bridge at {connect} refused the link or is not there: {exc}",
                  file=sys.stderr)
            return 1
        node = ControllerNode(name, run_id, parameters, rig, session, main_thread=True, slot=slot, from_seq=from_seq)
        failure = node.failure
        node.subscribers.append(session.liveliness().declare_subscriber(node.keys.bridge, node.on_bridge,
                                                                        history=True))
        realtime.apply(scheduling, f"controller {name}")
        looked = 0.0
        with realtime.Loop(scheduling) as gc_loop:
            answered = 0
            while not node.ended.is_set():
                node.answer(HOUSEKEEPING)
                answered += 1
                gc_loop.collect(answered)
                if time.monotonic() - looked < HOUSEKEEPING:
                    continue
                looked = time.monotonic()
                if not node.started.is_set():
                    node.say_hello()
                if time.monotonic() - node.last_seen > idle_timeout:
                    node.failure.append(f"no word from the bridge for {idle_timeout} s")
                    break
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # one is enough: the ones after it change nothing
        failure.insert(0, "interrupted")
    realtime.restore(normal)  # the rest at normal priority: a controller swapped out ends beside the new one
    if node is not None:
        node.close()
    if session is not None:
        session.close()
    if failure:
        print(f"controller {name}: {failure[0]}", file=sys.stderr)
        return 1
    return 0

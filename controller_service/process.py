"""A controller as its own process: subscribes to the run's sensors over zenoh, answers
each tick with a command, says hello until the bridge starts, stops when the bridge
reports the run's end (``hil controller NAME --run-id ID --connect ENDPOINT``)."""

from __future__ import annotations

import sys
import threading
import time
import traceback

import numpy as np

from controller_service.controllers.base import ArmMeasurement, Rig, StewartMeasurement
from controller_service.registry import resolve
from io_bridge import wire, wire_pb2
from io_bridge.transport import keys, open_session

FINAL_STATES = {wire_pb2.BridgeStatus.COMPLETED, wire_pb2.BridgeStatus.ABORTED, wire_pb2.BridgeStatus.FAILED}
VERSION = "0.1.0"


def measurement(msg) -> StewartMeasurement | ArmMeasurement:
    """Wire sensors message -> the controller's view, numpy arrays in SI units."""
    def a(field):  # a protobuf repeated field as an array; slicing first is 5x faster
        return np.array(field[:])

    r = msg.reference
    if isinstance(msg, wire_pb2.StewartSensors):
        return StewartMeasurement(msg.seq, msg.time, a(msg.leg_length), a(msg.leg_velocity), a(msg.p1), a(msg.p2),
                                  a(r.pose), a(r.pose_rate), a(r.pose_accel), a(r.leg), a(r.leg_rate),
                                  a(r.leg_accel))
    return ArmMeasurement(msg.seq, msg.time, a(msg.theta), a(msg.omega), a(r.theta), a(r.omega), a(r.alpha))


def command_message(kind: str, seq: int, volts, flags: int, compute: float):
    volts = np.asarray(volts, dtype=float).tolist()  # protobuf copies a list much faster than an array
    if kind == "stewart":
        return wire_pb2.StewartCommand(seq=seq, valve_voltage=volts, flags=flags, compute_time=compute)
    return wire_pb2.ArmCommand(seq=seq, voltage=volts, flags=flags, compute_time=compute)


def serve(name: str, run_id: str, connect: str, parameters: dict, rig: Rig, idle_timeout: float = 30.0) -> int:
    """Run controller ``name`` against the bridge at ``connect`` until the run ends.
    Returns the process exit code (0 when the bridge reported the end of the run)."""
    sys.setswitchinterval(50e-6)  # the zenoh callback thread computes; the main thread only waits
    controller = resolve(name)(parameters, rig)
    controller.reset()
    kind = controller.kind
    sensors_type = wire.sensors_type(kind)
    k = keys(run_id)
    session = open_session(connect=[connect])
    publisher = session.declare_publisher(k.command)
    ended = threading.Event()
    failure: list[str] = []
    last_seen = [time.monotonic()]
    started = threading.Event()

    def on_sensors(sample) -> None:
        began = time.perf_counter()
        started.set()
        last_seen[0] = time.monotonic()
        try:
            msg = wire.decode(sensors_type, sample.payload.to_bytes())
            cmd = controller.step(measurement(msg))
            out = command_message(kind, msg.seq, cmd.volts, cmd.flags, time.perf_counter() - began)
            publisher.put(out.SerializeToString())
        except Exception:
            failure.append(traceback.format_exc())
            ended.set()

    def on_status(sample) -> None:
        try:
            status = wire.decode(wire_pb2.BridgeStatus, sample.payload.to_bytes())
        except wire.WireError:
            return
        last_seen[0] = time.monotonic()
        if status.state in FINAL_STATES:
            ended.set()

    subscribers = [session.declare_subscriber(k.sensors, on_sensors), session.declare_subscriber(k.status, on_status)]
    hello = wire_pb2.ControllerHello(run_id=run_id, controller=name, version=VERSION, pid=__import__("os").getpid())
    try:
        while not ended.wait(0.2):
            if not started.is_set():
                session.put(k.hello, hello.SerializeToString())
            if time.monotonic() - last_seen[0] > idle_timeout:
                failure.append(f"no word from the bridge for {idle_timeout} s")
                break
    except KeyboardInterrupt:
        failure.append("interrupted")
    for sub in subscribers:
        sub.undeclare()
    session.close()
    if failure:
        print(f"controller {name}: {failure[0]}", file=sys.stderr)
        return 1
    return 0

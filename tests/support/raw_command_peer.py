"""A controller written against the wire protocol alone (as a controller in another
language would be): answers every sensors message with 0 V, but before every 25th answer
it sends a payload of the wrong schema or no protobuf at all, or with ``ahead``, a +10 V
command for 5 ticks later.  Usage: raw_command_peer.py RUN_ID ENDPOINT [ahead], the run's
credentials on stdin"""

import sys
import time

from controller_service.protocol import wire_pb2
from controller_service.protocol.access import controller_settings, load_credentials
from controller_service.protocol.keys import keys
from controller_service.protocol.session import open_session, zenoh_config

run_id, endpoint = sys.argv[1], sys.argv[2]
ahead = sys.argv[3:] == ["ahead"]
k = keys(run_id)
session = open_session(config=zenoh_config(connect=[endpoint], extra=controller_settings(load_credentials("-"))))
publisher = session.declare_publisher(k.command)
ended = []
GARBAGE = (b"\xff\xfe not protobuf", wire_pb2.BridgeStatus(run_id="x", state=1, reason="wrong schema").SerializeToString())


def on_sensors(sample):
    msg = wire_pb2.StewartSensors.FromString(sample.payload.to_bytes())
    if msg.seq % 25 == 24 and ahead:
        publisher.put(wire_pb2.StewartCommand(seq=msg.seq + 5, valve_voltage=[10.0] * 6).SerializeToString())
    elif msg.seq % 25 == 24:
        publisher.put(GARBAGE[(msg.seq // 25) % 2])
    publisher.put(wire_pb2.StewartCommand(seq=msg.seq, valve_voltage=[0.0] * 6).SerializeToString())


def on_status(sample):
    if wire_pb2.BridgeStatus.FromString(sample.payload.to_bytes()).state >= 2:
        ended.append(True)


subs = [session.declare_subscriber(k.sensors, on_sensors), session.declare_subscriber(k.status, on_status)]
hello = wire_pb2.ControllerHello(run_id=run_id, controller="raw_command_peer").SerializeToString()
deadline = time.monotonic() + 60
while not ended and time.monotonic() < deadline:
    session.put(k.hello, hello)
    time.sleep(0.1)
session.close()

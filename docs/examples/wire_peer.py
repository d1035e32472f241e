"""A Stewart controller that speaks the wire protocol with nothing of this project but the
messages generated from wire.proto, as a controller in another language would: zenoh, the
run's credentials from stdin, the keys, ControllerHello, one command per sensors message.

Usage (``hil run`` starts it): wire_peer.py RUN_ID ENDPOINT, the credentials on stdin."""

import json
import sys
import threading

import zenoh

from controller_service.protocol import wire_pb2  # protoc --python_out of wire.proto

run_id, endpoint = sys.argv[1], sys.argv[2]
credentials = json.loads(sys.stdin.readline())           # {"user": ..., "password": ...}

config = zenoh.Config()
for key, value in {
    "mode": "peer",
    "connect/endpoints": [endpoint],                      # tcp/127.0.0.1:PORT, the bridge
    "listen/endpoints": [],
    "scouting/multicast/enabled": False,                  # loopback only: no scouting at all
    "scouting/gossip/enabled": False,
    "transport/auth/usrpwd/user": credentials["user"],
    "transport/auth/usrpwd/password": credentials["password"],
}.items():
    config.insert_json5(key, json.dumps(value))

KP = 500.0                                                # V per m of leg error
done = threading.Event()

with zenoh.open(config) as session:
    keys = {name: f"hil/{run_id}/{name}" for name in ("sensors", "command", "hello", "status", "bridge")}
    command = session.declare_publisher(keys["command"])

    def on_sensors(sample):
        sensors = wire_pb2.StewartSensors.FromString(sample.payload.to_bytes())
        volts = [max(-10.0, min(10.0, KP * (q_d - q)))
                 for q_d, q in zip(sensors.reference.leg, sensors.leg_length)]
        command.put(wire_pb2.StewartCommand(seq=sensors.seq, valve_voltage=volts).SerializeToString())

    def on_status(sample):
        state = wire_pb2.BridgeStatus.FromString(sample.payload.to_bytes()).state
        if state in (wire_pb2.BridgeStatus.COMPLETED, wire_pb2.BridgeStatus.ABORTED, wire_pb2.BridgeStatus.FAILED):
            done.set()

    def on_bridge(sample):                                # the bridge's liveliness token
        if sample.kind == zenoh.SampleKind.DELETE:
            done.set()

    subscribers = [session.declare_subscriber(keys["sensors"], on_sensors),
                   session.declare_subscriber(keys["status"], on_status),
                   session.liveliness().declare_subscriber(keys["bridge"], on_bridge, history=True)]
    hello = wire_pb2.ControllerHello(run_id=run_id, controller="wire_peer", version="1").SerializeToString()
    while not done.wait(0.1):                             # hello until the run ends: the bridge
        session.put(keys["hello"], hello)                 # needs only the first few

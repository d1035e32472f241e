"""A controller written against the wire protocol alone, as one in another language would be:
it learns the run's channels from the ChannelLayout the bridge announces (nothing on its
command line but the run id and the endpoint), binds the sensor, actuator and reference it is
told by name, says hello with the layout's id, and answers every ChannelSensors with a
proportional law u = KP (reference - sensor) on that actuator (0 V on the others).  Usage:
channel_peer.py RUN_ID ENDPOINT SENSOR ACTUATOR KP [PROTOCOL], the run's credentials on stdin
(PROTOCOL: the revision its hello names, default hil.v1.1)."""

import sys
import time

from controller_service.protocol import wire_pb2
from controller_service.protocol.access import controller_settings, load_credentials
from controller_service.protocol.keys import keys
from controller_service.protocol.session import open_session, zenoh_config

run_id, endpoint, sensor, actuator, kp = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5])
protocol = sys.argv[6] if len(sys.argv) > 6 else "hil.v1.1"
k = keys(run_id)
session = open_session(config=zenoh_config(connect=[endpoint], extra=controller_settings(load_credentials("-"))))
publisher = session.declare_publisher(k.command)
bound, ended = {}, []


def on_layout(sample):
    layout = wire_pb2.ChannelLayout.FromString(sample.payload.to_bytes())
    if layout.sensors_message != "hil.v1.ChannelSensors" or bound:
        return
    bound.update(id=layout.layout_id, sensor=[c.name for c in layout.sensors].index(sensor),
                 reference=list(layout.references).index(sensor),
                 actuator=[c.name for c in layout.actuators].index(actuator), n=len(layout.actuators))


def on_sensors(sample):
    msg = wire_pb2.ChannelSensors.FromString(sample.payload.to_bytes())
    u = [0.0] * bound["n"]
    u[bound["actuator"]] = kp * (msg.reference[bound["reference"]] - msg.values[bound["sensor"]])
    publisher.put(wire_pb2.ChannelCommand(seq=msg.seq, values=u).SerializeToString())


def on_status(sample):
    if wire_pb2.BridgeStatus.FromString(sample.payload.to_bytes()).state >= 2:
        ended.append(True)


subs = [session.declare_subscriber(k.layout, on_layout), session.declare_subscriber(k.sensors, on_sensors),
        session.declare_subscriber(k.status, on_status)]
deadline = time.monotonic() + 60
while not ended and time.monotonic() < deadline:
    if bound:
        session.put(k.hello, wire_pb2.ControllerHello(run_id=run_id, controller="channel_peer", layout_id=bound["id"],
                                                      protocol=protocol).SerializeToString())
    time.sleep(0.1)
session.close()

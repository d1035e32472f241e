"""Logs of the first hil.v1 layout, whose schemas name their descriptor files
io_bridge/wire.proto and io_bridge/log.proto (today's logs name controller_service/protocol/
wire.proto and io_bridge/log/log.proto) and whose channels carry the plants' own messages
(StewartSensors, ArmCommand, ...): one Stewart and one arm run of 50 ticks each, read with
today's reader."""


import numpy as np
import batch_metrics
import pytest
from testkit import DATA
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.log.rundata import read_run



def _decoded_by_mcap(path, topic, fields):
    """Per-tick arrays of ``fields`` of ``topic``, read with mcap's own reader and decoder."""
    with open(path, "rb") as f:
        rows = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=[topic])]
    return {name: np.array([_get(m, name) for m in rows]) for name in fields}


def _schema_files(path, topic):
    """The .proto file names in the schema of ``topic``'s channel."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    channel = next(c for c in summary.channels.values() if c.topic == topic)
    return [fd.name for fd in FileDescriptorSet.FromString(summary.schemas[channel.schema_id].data).file]


def _get(message, dotted):
    for part in dotted.split("."):
        message = getattr(message, part)
    return list(message) if not isinstance(message, (int, float)) else message


@pytest.mark.parametrize("name", ["v1-stewart_pi_traj1_microlabbox.mcap", "v1-arm_pd_step.mcap"])
def test_a_log_of_the_first_layout_reads_completely(name):
    run = read_run(DATA / name)
    assert run.info.complete and run.ticks == len(run.time) == 50
    assert _schema_files(DATA / name, "/sensors") == ["io_bridge/wire.proto"]  # the first layout's descriptor name
    truth = "/truth"
    if run.kind == "stewart":
        ref = _decoded_by_mcap(DATA / name, "/sensors", ["time", "reference.pose", "reference.leg"])
        true = _decoded_by_mcap(DATA / name, truth, ["pose", "leg_length", "valve_voltage"])
        expected = batch_metrics.stewart(ref["time"], true["pose"], ref["reference.pose"], true["leg_length"],
                                         ref["reference.leg"], 0.05, true["valve_voltage"])
    else:
        ref = _decoded_by_mcap(DATA / name, "/sensors", ["time", "reference.theta"])
        true = _decoded_by_mcap(DATA / name, truth, ["theta", "torque"])
        expected = batch_metrics.arm(ref["time"], true["theta"], ref["reference.theta"], 0.05, true["torque"])
    assert batch_metrics.agree(metrics_from_log(DATA / name), expected)

"""The bridge's gate for controller commands (docs/reference/wire-protocol.md#refused): rejected,
clamped, never raising."""

import math

import numpy as np
import pytest
from testkit import filled

from controller_service.protocol import messages as wire
from io_bridge.log import log_pb2
from io_bridge.run.commands import decode_command


def _cmd(values, kind="stewart", seq=5):
    return wire.encode(wire.command(kind, seq, values, compute_time=1e-5))


def test_decode_command_ok():
    r = decode_command(_cmd([0.0, 1.0, -2.5, 10.0, -10.0, 3.0]), "stewart", 6)
    assert r.status == "ok" and r.ok and r.reason == "" and r.seq == 5
    assert r.command.seq == 5 and r.command.compute_time == 1e-5
    np.testing.assert_array_equal(r.values, [0.0, 1.0, -2.5, 10.0, -10.0, 3.0])
    r = decode_command(_cmd([0.5, -0.5], "arm"), "arm", 2)
    assert r.status == "ok" and list(r.command.voltage) == [0.5, -0.5]


def test_decode_command_clamps_1e9_volts():
    r = decode_command(_cmd([1e9, -1e9, 0.0, 10.5, -3.0, 2.0], seq=9), "stewart", 6)
    assert r.status == "clamped" and r.ok and "clamped" in r.reason
    assert list(r.command.valve_voltage) == [10.0, -10.0, 0.0, 10.0, -3.0, 2.0]
    assert r.command.seq == 9
    np.testing.assert_array_equal(r.values, r.command.valve_voltage)
    assert list(r.raw.valve_voltage)[0] == 1e9  # the message as received is kept
    r = decode_command(_cmd([1e9, 0.0], "arm"), "arm", 2, limit=5.0)
    assert r.status == "clamped" and list(r.command.voltage) == [5.0, 0.0]
    # finite volts whose sum overflows to inf (the fast check's sum) are clamped, not rejected
    r = decode_command(_cmd([1.7e308, 1.7e308, 0.0, 0.0, -1.7e308, 1.0]), "stewart", 6)
    assert r.status == "clamped" and list(r.command.valve_voltage) == [10.0, 10.0, 0.0, 0.0, -10.0, 1.0]


@pytest.mark.parametrize("values,why", [
    ([0.0] * 5, "5 channels, expected 6"),
    ([0.0] * 7, "7 channels, expected 6"),
    ([], "0 channels"),
    ([0.0, math.nan, 0.0, 0.0, 0.0, 0.0], "non-finite"),
    ([0.0, 0.0, math.inf, 0.0, 0.0, 0.0], "non-finite"),
    ([-math.inf, 0.0, 0.0, 0.0, 0.0, 0.0], "non-finite"),
    ([math.inf, -math.inf, 0.0, 0.0, 0.0, 0.0], "non-finite"),  # their sum is NaN
    ([0.0, 0.0, 0.0, 0.0, 0.0, math.nan], "non-finite"),  # min() and max() pass a NaN last
])
def test_decode_command_rejects_bad_values(values, why):
    r = decode_command(_cmd(values), "stewart", 6)
    assert r.status == "rejected" and not r.ok and r.command is None and r.values is None
    assert why in r.reason


@pytest.mark.parametrize("payload", [
    b"\xff\xff\xff\xff garbage bytes",
    b"\x0a",  # a length-delimited field with no length
    bytes(range(256)),
])
def test_decode_command_rejects_garbage(payload):
    r = decode_command(payload, "stewart", 6)
    assert r.status == "rejected" and r.command is None and r.reason


@pytest.mark.parametrize("other", [wire.StewartSensors, wire.ArmSensors, wire.ControllerHello,
                                   wire.BridgeStatus, log_pb2.StewartTruth])
def test_decode_command_rejects_other_schema(other):
    r = decode_command(wire.encode(filled(other())), "stewart", 6)
    assert r.status == "rejected" and r.command is None, (other, r)
    # and the arm command gate too
    r = decode_command(wire.encode(filled(other())), "arm", 2)
    assert r.status == "rejected" and r.command is None, (other, r)


def test_decode_command_arm_vs_stewart_channel_count():
    # StewartCommand and ArmCommand share the wire layout: the channel count tells them apart
    r = decode_command(_cmd([0.0] * 6), "arm", 2)
    assert r.status == "rejected" and "6 channels, expected 2" in r.reason

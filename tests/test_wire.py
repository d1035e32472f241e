"""Wire protocol: generated code, encode/decode round trips, measurements, the bridge's command gate."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from google.protobuf.descriptor import FieldDescriptor

from controller_service.protocol import codegen, wire_pb2
from controller_service.protocol import messages as wire
from controller_service.protocol.measurement import (ArmMeasurement, StewartMeasurement, from_sensors,
                                                     to_sensors)
from io_bridge.log import log_pb2
from io_bridge.run.commands import decode_command


def _fill(msg, seed=1):
    """Set every field of ``msg`` (recursively) to a non-default value."""
    rng = np.random.default_rng(seed)
    for fd in msg.DESCRIPTOR.fields:
        repeated = fd.is_repeated
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            _fill(getattr(msg, fd.name), seed + 1)
            continue
        if fd.type == FieldDescriptor.TYPE_DOUBLE:
            vals = rng.normal(size=6).tolist()
        elif fd.type == FieldDescriptor.TYPE_FLOAT:
            vals = rng.normal(size=18).astype(np.float32).tolist()
        elif fd.type == FieldDescriptor.TYPE_STRING:
            vals = [f"{fd.name}-value"]
        elif fd.type == FieldDescriptor.TYPE_BOOL:
            vals = [True]
        elif fd.type == FieldDescriptor.TYPE_ENUM:
            vals = [fd.enum_type.values[-1].number]
        else:  # integers
            vals = [int(rng.integers(1, 2**31))]
        if repeated:
            getattr(msg, fd.name).extend(vals)
        else:
            setattr(msg, fd.name, vals[0])
    return msg


ALL_TYPES = [getattr(wire_pb2, n) for n in wire_pb2.DESCRIPTOR.message_types_by_name] + \
            [getattr(log_pb2, n) for n in log_pb2.DESCRIPTOR.message_types_by_name]


def test_generated_modules():
    assert wire.PROTOCOL_VERSION == "hil.v1" == wire_pb2.DESCRIPTOR.package == log_pb2.DESCRIPTOR.package
    assert wire_pb2.DESCRIPTOR.name == "controller_service/protocol/wire.proto"
    names = {t.DESCRIPTOR.name for t in ALL_TYPES}
    assert {"StewartSensors", "StewartCommand", "ArmSensors", "ArmCommand", "ControllerHello",
            "BridgeStatus", "StewartTruth", "ArmTruth", "TickTiming", "RunEvent"} <= names
    truth = log_pb2.StewartTruth.DESCRIPTOR.fields_by_name
    for f in ("pose", "pose_rate", "leg_length", "leg_velocity", "p1", "p2", "hydraulic_force",
              "friction_force", "end_stop", "valve_voltage"):
        assert truth[f].is_repeated and truth[f].type == FieldDescriptor.TYPE_DOUBLE
    assert set(log_pb2.TickTiming.DESCRIPTOR.fields_by_name) >= {
        "seq", "wall_time", "step_duration", "tick_jitter", "latency", "late", "controller_compute"}


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.DESCRIPTOR.name)
def test_round_trip_every_message(cls):
    msg = _fill(cls())
    payload = wire.encode(msg)
    assert payload
    back = wire.decode(cls, payload)
    assert back == msg
    assert wire.encode(back) == payload


def _fields_equal(a, b):
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(np.asarray(x, float), np.asarray(y, float)), name


def test_measurements_round_trip_through_the_wire():
    rng = np.random.default_rng(3)
    s = StewartMeasurement(7, 0.007, *(rng.normal(size=6) for _ in range(10)),
                           rng.normal(size=18).astype(np.float32).astype(float))
    msg = wire.decode_sensors(wire.encode(to_sensors(s)), "stewart")
    assert msg.seq == 7 and list(msg.reference.leg) == s.ref_leg.tolist() and len(msg.raw_volts) == 18
    _fields_equal(from_sensors(msg), s)
    a = ArmMeasurement(3, 0.003, *(rng.normal(size=2) for _ in range(5)), np.array([4.0, -2.0, 0.5, 0.25]))
    back = from_sensors(wire.decode_sensors(wire.encode(to_sensors(a)), "arm"))
    _fields_equal(back, a)
    assert isinstance(back.theta, np.ndarray) and back.seq == 3
    st = wire.bridge_status("run-1", "ABORTED", tick=12, reason="watchdog", late_commands=2)
    assert wire.decode(wire.BridgeStatus, wire.encode(st)).state == wire.BridgeStatus.ABORTED
    h = wire.controller_hello("run-1", "pi", "0.1", 42)
    assert wire.decode(wire.ControllerHello, wire.encode(h)).pid == 42
    with pytest.raises(ValueError):
        wire.decode_sensors(b"", "crane")


def test_decode_raises_on_garbage_and_other_schema():
    with pytest.raises(wire.WireError):
        wire.decode(wire.StewartSensors, b"\xff\xff\xffnot protobuf")
    sensors = wire.encode(_fill(wire.StewartSensors()))
    with pytest.raises(wire.WireError, match="not a hil.v1.StewartCommand"):
        wire.decode(wire.StewartCommand, sensors)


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


@pytest.mark.parametrize("values,why", [
    ([0.0] * 5, "5 channels, expected 6"),
    ([0.0] * 7, "7 channels, expected 6"),
    ([], "0 channels"),
    ([0.0, math.nan, 0.0, 0.0, 0.0, 0.0], "non-finite"),
    ([0.0, 0.0, math.inf, 0.0, 0.0, 0.0], "non-finite"),
    ([-math.inf, 0.0, 0.0, 0.0, 0.0, 0.0], "non-finite"),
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
    r = decode_command(wire.encode(_fill(other())), "stewart", 6)
    assert r.status == "rejected" and r.command is None, (other, r)
    # and the arm command gate too
    r = decode_command(wire.encode(_fill(other())), "arm", 2)
    assert r.status == "rejected" and r.command is None, (other, r)


def test_decode_command_arm_vs_stewart_channel_count():
    # StewartCommand and ArmCommand share the wire layout: the channel count tells them apart
    r = decode_command(_cmd([0.0] * 6), "arm", 2)
    assert r.status == "rejected" and "6 channels, expected 2" in r.reason


@pytest.mark.parametrize("module", [wire_pb2, log_pb2], ids=lambda m: m.__name__)
def test_codegen_generates_the_modules_the_packages_import(tmp_path, module):
    proto = module.DESCRIPTOR.name  # e.g. controller_service/protocol/wire.proto
    written = codegen.generate(proto, tmp_path)
    stem = proto.rsplit("/", 1)[1].replace(".proto", "_pb2")
    assert {p.name for p in written} == {f"{stem}.py", f"{stem}.pyi"}
    # the generated code is what the package imports (same descriptor bytes)
    assert written[0].read_text() == Path(module.__file__).read_text()


def test_codegen_without_grpcio_tools_says_so(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "grpc_tools", None)  # makes `import grpc_tools` fail
    monkeypatch.setitem(sys.modules, "grpc_tools.protoc", None)
    with pytest.raises(codegen.ProtogenError, match="grpcio-tools is required"):
        codegen.generate(codegen.WIRE_PROTO, tmp_path)
    assert not list(tmp_path.rglob("*.py"))

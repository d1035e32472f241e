"""Wire protocol: generated code, encode/decode round trips, measurements, code generation."""

import sys
from pathlib import Path

import numpy as np
import pytest
from testkit import filled
from google.protobuf.descriptor import FieldDescriptor

from controller_service.protocol import codegen, wire_pb2
from controller_service.protocol import messages as wire
from controller_service.protocol.measurement import (ArmMeasurement, StewartMeasurement, from_sensors,
                                                     to_sensors)
from io_bridge.log import log_pb2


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
    msg = filled(cls())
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
    sensors = wire.encode(filled(wire.StewartSensors()))
    with pytest.raises(wire.WireError, match="not a hil.v1.StewartCommand"):
        wire.decode(wire.StewartCommand, sensors)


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

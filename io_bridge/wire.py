"""Thin helpers over the generated wire protocol (io_bridge/wire.proto -> wire_pb2).

Payloads on zenoh are serialized protobuf messages of package ``hil.v1``.  This module
builds and parses them, and :func:`decode_command` is the bridge's gate for controller
commands (SPEC 6: malformed or non-finite commands are rejected, out-of-range ones clamped,
and the bridge runs on).

Schema check: protobuf happily parses bytes of one message type as another.  A payload is
taken for "another schema" when a field number the target type knows arrives with a
different wire type (protobuf keeps it as an unknown field), or when the bytes do not parse
at all.  Unknown fields with numbers the target does not define are ignored, as
protobuf's forward-compatibility rules intend (a newer peer may add fields).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np
from google.protobuf import unknown_fields as _unknown_fields
from google.protobuf.message import DecodeError, Message

try:
    from . import wire_pb2
except ImportError as exc:  # a source checkout that was never installed
    raise ImportError(
        "io_bridge/wire_pb2.py is missing: it is generated at install time from "
        "io_bridge/wire.proto. Run `pip install -e .` or `python -m io_bridge.protogen`."
    ) from exc

PROTOCOL_VERSION = "hil.v1"
assert wire_pb2.DESCRIPTOR.package == PROTOCOL_VERSION

StewartReference = wire_pb2.StewartReference
StewartSensors = wire_pb2.StewartSensors
StewartCommand = wire_pb2.StewartCommand
StewartEstimates = wire_pb2.StewartEstimates
ArmReference = wire_pb2.ArmReference
ArmSensors = wire_pb2.ArmSensors
ArmCommand = wire_pb2.ArmCommand
ControllerHello = wire_pb2.ControllerHello
BridgeStatus = wire_pb2.BridgeStatus

Kind = Literal["stewart", "arm"]
Status = Literal["ok", "clamped", "rejected"]

#: plant kind -> (sensors type, command type, name of the command's voltage field)
KINDS: dict[str, tuple[type, type, str]] = {
    "stewart": (StewartSensors, StewartCommand, "valve_voltage"),
    "arm": (ArmSensors, ArmCommand, "voltage"),
}
#: StewartCommand.flags / ArmCommand.flags bit 0
FLAG_FK_FAILED = 1
DEFAULT_LIMIT = 10.0  # V, the DAC's range

# wire type each protobuf field type uses (packed repeated scalars arrive as 2, but an
# unpacked element is legal too: both are accepted for repeated scalars)
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5


class WireError(ValueError):
    """A payload that is not a valid message of the expected type."""


def _expected_wire_types(field) -> set[int]:
    fd = field
    t = fd.type
    if t in (fd.TYPE_DOUBLE, fd.TYPE_FIXED64, fd.TYPE_SFIXED64):
        base = _I64
    elif t in (fd.TYPE_FLOAT, fd.TYPE_FIXED32, fd.TYPE_SFIXED32):
        base = _I32
    elif t in (fd.TYPE_STRING, fd.TYPE_BYTES, fd.TYPE_MESSAGE):
        return {_LEN}
    else:
        base = _VARINT
    is_repeated = getattr(fd, "is_repeated", None)
    if is_repeated is None:  # older protobuf runtimes
        is_repeated = fd.label == fd.LABEL_REPEATED
    return {base, _LEN} if is_repeated else {base}


def schema_mismatch(message: Message) -> str | None:
    """Why ``message`` (just parsed) looks like bytes of another schema, or None.

    Checks the unknown fields kept by the parser: one whose number the type defines but
    whose wire type differs means the bytes were written for another message type.
    Nested messages are checked too.
    """
    desc = message.DESCRIPTOR
    unknown = _unknown_fields.UnknownFieldSet(message)
    if len(unknown):
        fields = desc.fields_by_number
        for uf in unknown:
            fd = fields.get(uf.field_number)
            if fd is not None and uf.wire_type not in _expected_wire_types(fd):
                return (f"not a {desc.full_name}: field {uf.field_number} "
                        f"({fd.name}) arrived with wire type {uf.wire_type}")
    nested = _MESSAGE_FIELDS.get(desc)
    if nested is None:
        nested = _MESSAGE_FIELDS[desc] = [
            (fd.name, _is_repeated(fd)) for fd in desc.fields if fd.type == fd.TYPE_MESSAGE]
    for name, repeated in nested:
        if repeated:
            for item in getattr(message, name):
                why = schema_mismatch(item)
                if why:
                    return why
        elif message.HasField(name):
            why = schema_mismatch(getattr(message, name))
            if why:
                return why
    return None


_MESSAGE_FIELDS: dict[Any, list[tuple[str, bool]]] = {}


def _is_repeated(fd) -> bool:
    r = getattr(fd, "is_repeated", None)
    return r if r is not None else fd.label == fd.LABEL_REPEATED


# --------------------------------------------------------------------------- encode / decode

def encode(message: Message) -> bytes:
    """Serialize any wire message (deterministic field order)."""
    return message.SerializeToString(deterministic=True)


def decode(message_type: type, payload: bytes | bytearray | memoryview) -> Any:
    """Parse ``payload`` as ``message_type``; raise :class:`WireError` with the reason."""
    msg = message_type()
    try:
        msg.ParseFromString(bytes(payload))
    except DecodeError as exc:
        raise WireError(f"payload does not parse as {message_type.DESCRIPTOR.full_name}: "
                        f"{exc}") from None
    why = schema_mismatch(msg)
    if why:
        raise WireError(why)
    return msg


def _floats(values) -> list[float]:
    """A sequence (list, tuple, numpy array) as a list of floats: protobuf copies a list of
    Python floats several times faster than a numpy array."""
    return np.asarray(values, dtype=float).tolist()


def _reference(cls, values: dict[str, Any] | Message | None):
    if values is None:
        return None
    if isinstance(values, Message):
        return values
    return cls(**{k: _floats(v) for k, v in values.items()})


def stewart_sensors(seq: int, time: float, leg_length: Sequence[float],
                    leg_velocity: Sequence[float], p1: Sequence[float], p2: Sequence[float],
                    raw_volts: Sequence[float] = (), reference: dict | Message | None = None,
                    ) -> StewartSensors:
    """Build a StewartSensors; ``reference`` a StewartReference or a dict of its fields."""
    return StewartSensors(seq=seq, time=time, leg_length=_floats(leg_length),
                          leg_velocity=_floats(leg_velocity), p1=_floats(p1), p2=_floats(p2),
                          raw_volts=_floats(raw_volts), reference=_reference(StewartReference, reference))


def stewart_command(seq: int, valve_voltage: Sequence[float], flags: int = 0,
                    compute_time: float = 0.0, estimates: dict[str, Any] | None = None) -> StewartCommand:
    """Build a StewartCommand; ``estimates`` a dict of StewartEstimates fields (arrays or numbers)."""
    cmd = StewartCommand(seq=seq, valve_voltage=_floats(valve_voltage), flags=flags, compute_time=compute_time)
    if estimates:
        cmd.estimates.CopyFrom(StewartEstimates(**{k: v if np.ndim(v) == 0 else _floats(v) for k, v in estimates.items()}))
    return cmd


def estimates_of(command: Message) -> StewartEstimates | None:
    """The StewartEstimates a command carries, or None (none sent, or an arm command)."""
    return command.estimates if "estimates" in command.DESCRIPTOR.fields_by_name and command.HasField("estimates") else None


def arm_sensors(seq: int, time: float, theta: Sequence[float], omega: Sequence[float],
                raw_volts: Sequence[float] = (), reference: dict | Message | None = None,
                ) -> ArmSensors:
    return ArmSensors(seq=seq, time=time, theta=_floats(theta), omega=_floats(omega),
                      raw_volts=_floats(raw_volts), reference=_reference(ArmReference, reference))


def arm_command(seq: int, voltage: Sequence[float], flags: int = 0,
                compute_time: float = 0.0) -> ArmCommand:
    return ArmCommand(seq=seq, voltage=_floats(voltage), flags=flags, compute_time=compute_time)


def controller_hello(run_id: str, controller: str, version: str = "", pid: int = 0
                     ) -> ControllerHello:
    return ControllerHello(run_id=run_id, controller=controller, version=version, pid=pid)


def bridge_status(run_id: str, state: int | str, tick: int = 0, reason: str = "",
                  **counters: int) -> BridgeStatus:
    """``state``: a BridgeStatus.State value or its name ("RUNNING"); ``counters``:
    late_commands, missing_commands, rejected_commands, clamped_commands."""
    if isinstance(state, str):
        state = BridgeStatus.State.Value(state.upper())
    return BridgeStatus(run_id=run_id, state=state, tick=tick, reason=reason, **counters)


def decode_sensors(payload: bytes, kind: Kind) -> StewartSensors | ArmSensors:
    """Controller side: parse a sensors payload of plant ``kind`` (raises WireError)."""
    return decode(_kind(kind)[0], payload)


def command_type(kind: Kind) -> type:
    return _kind(kind)[1]


def command(kind: Kind, seq: int, volts: Sequence[float], flags: int = 0, compute_time: float = 0.0,
            estimates: dict[str, Any] | None = None):
    """The command message of plant ``kind`` ("stewart": valve volts, "arm": amplifier volts);
    ``estimates`` (Stewart only) as for :func:`stewart_command`."""
    if kind == "stewart":
        return stewart_command(seq, volts, flags, compute_time, estimates)
    if estimates:
        raise ValueError("estimates are a StewartCommand field; the arm's command has none")
    return arm_command(seq, volts, flags, compute_time)


def sensors_type(kind: Kind) -> type:
    return _kind(kind)[0]


def _kind(kind: str) -> tuple[type, type, str]:
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown plant kind {kind!r}: one of {', '.join(KINDS)}") from None


# --------------------------------------------------------------------------- command gate

@dataclass(frozen=True)
class CommandResult:
    """Outcome of :func:`decode_command`.

    ``command``: the message to apply (values clamped into +-limit), None when rejected.
    ``status``: "ok", "clamped" or "rejected"; ``reason``: empty when ok.
    ``values``: the voltages to apply as a float64 array (None when rejected).
    ``raw``: the message as parsed, before clamping (None when it did not parse).
    """

    command: StewartCommand | ArmCommand | None
    status: Status
    reason: str = ""
    values: np.ndarray | None = None
    raw: StewartCommand | ArmCommand | None = None

    @property
    def ok(self) -> bool:
        return self.status != "rejected"

    @property
    def seq(self) -> int | None:
        return None if self.raw is None else self.raw.seq


def decode_command(payload: bytes | bytearray | memoryview, kind: Kind, n_channels: int,
                   limit: float = DEFAULT_LIMIT) -> CommandResult:
    """Parse and check a controller command of plant ``kind`` with ``n_channels`` voltages.

    Rejected (command None): the payload does not parse, is another schema, has a number of
    voltages other than ``n_channels``, or a NaN/inf voltage.  Clamped: finite voltages
    beyond +-``limit`` are set to +-``limit`` (1e9 V -> 10 V) and flagged.  Never raises on
    bad input.
    """
    _, cls, field = _kind(kind)
    raw = cls()
    try:
        raw.ParseFromString(bytes(payload))
    except DecodeError as exc:
        return CommandResult(None, "rejected", f"payload does not parse as "
                             f"{cls.DESCRIPTOR.full_name} ({len(payload)} bytes): {exc}")
    why = schema_mismatch(raw)
    if why:
        return CommandResult(None, "rejected", why, raw=raw)
    volts = getattr(raw, field)
    if len(volts) != n_channels:
        return CommandResult(None, "rejected", f"{field} has {len(volts)} channels, "
                             f"expected {n_channels}", raw=raw)
    bad = [i for i, v in enumerate(volts) if not math.isfinite(v)]
    if bad:
        return CommandResult(None, "rejected", "non-finite " + ", ".join(
            f"{field}[{i}]={volts[i]!r}" for i in bad), raw=raw)
    vals = list(volts)
    over = [i for i, v in enumerate(vals) if v > limit or v < -limit]
    if not over:
        return CommandResult(raw, "ok", "", np.array(vals, dtype=np.float64), raw)
    reason = "clamped to +-%g V: " % limit + ", ".join(f"{field}[{i}]={vals[i]!r}" for i in over)
    for i in over:
        vals[i] = limit if vals[i] > 0 else -limit
    cmd = cls()
    cmd.CopyFrom(raw)
    del getattr(cmd, field)[:]
    getattr(cmd, field).extend(vals)
    return CommandResult(cmd, "clamped", reason, np.array(vals, dtype=np.float64), raw)


# --------------------------------------------------------------------------- schemas

def file_descriptor_set(message_class: type) -> bytes:
    """Serialized FileDescriptorSet of ``message_class`` and its imports (an MCAP
    "protobuf" schema); mcap-protobuf-support's own builder."""
    from mcap_protobuf.schema import build_file_descriptor_set

    return build_file_descriptor_set(message_class).SerializeToString()


__all__ = [
    "PROTOCOL_VERSION", "KINDS", "FLAG_FK_FAILED", "DEFAULT_LIMIT", "WireError",
    "CommandResult", "StewartReference", "StewartSensors", "StewartCommand", "StewartEstimates", "ArmReference",
    "ArmSensors", "ArmCommand", "ControllerHello", "BridgeStatus", "encode", "decode",
    "decode_sensors", "decode_command", "schema_mismatch", "stewart_sensors",
    "stewart_command", "estimates_of", "arm_sensors", "arm_command", "controller_hello", "bridge_status",
    "command_type", "sensors_type", "file_descriptor_set",
]

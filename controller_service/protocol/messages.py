"""The wire messages (``wire.proto`` -> ``wire_pb2``, package ``hil.v1``): build, encode and
decode them, and tell a payload of another schema from a valid one.

Payloads on zenoh are serialized protobuf messages.  :data:`KINDS` names each plant kind's
sensors and command messages; :func:`decode` refuses a payload that does not parse, or that
parses only as bytes of another schema (:func:`schema_mismatch`).  The sensors message is
built from, and turned into, a controller's measurement in ``measurement.py``.

Schema check: protobuf happily parses bytes of one message type as another.  A payload is
taken for "another schema" when a field number the target type knows arrives with a
different wire type (protobuf keeps it as an unknown field), or when the bytes do not parse
at all.  Unknown fields with numbers the target does not define are ignored, as
protobuf's forward-compatibility rules intend (a newer peer may add fields).
"""

from __future__ import annotations

from typing import Any, Literal, Sequence

import numpy as np
from google.protobuf import unknown_fields as _unknown_fields
from google.protobuf.message import DecodeError, Message

try:
    from . import wire_pb2
except ImportError as exc:  # a source checkout that was never installed
    raise ImportError(
        "controller_service/protocol/wire_pb2.py is missing: it is generated at install time from "
        "wire.proto. Run `pip install -e .` or `python -m controller_service.protocol.codegen`."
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
ChannelSensors = wire_pb2.ChannelSensors
ChannelCommand = wire_pb2.ChannelCommand
Channel = wire_pb2.Channel
ChannelLayout = wire_pb2.ChannelLayout
Setting = wire_pb2.Setting
ControlRequest = wire_pb2.ControlRequest
ControlReply = wire_pb2.ControlReply
Swap = wire_pb2.Swap
Change = wire_pb2.Change
ViewFrame = wire_pb2.ViewFrame
ViewRecord = wire_pb2.ViewRecord

#: the protocol revision this package speaks: hil.v1 plus the channel messages and the layout
#: (.1), and a live run's control, view, swap slot and tune settings (.2)
PROTOCOL_REVISION = f"{PROTOCOL_VERSION}.2"

Kind = Literal["stewart", "arm", "channels"]

#: plant kind -> (sensors type, command type, name of the command's voltage field); "channels":
#: any plant, its values in the order of the run's ChannelLayout
KINDS: dict[str, tuple[type, type, str]] = {
    "stewart": (StewartSensors, StewartCommand, "valve_voltage"),
    "arm": (ArmSensors, ArmCommand, "voltage"),
    "channels": (ChannelSensors, ChannelCommand, "values"),
}
#: StewartCommand.flags / ArmCommand.flags bit 0
FLAG_FK_FAILED = 1
#: BridgeStatus states after which a run is over
FINAL_STATES = frozenset({BridgeStatus.COMPLETED, BridgeStatus.ABORTED, BridgeStatus.FAILED})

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
    return {base, _LEN} if is_repeated_field(fd) else {base}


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
            (fd.name, is_repeated_field(fd)) for fd in desc.fields if fd.type == fd.TYPE_MESSAGE]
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


def is_repeated_field(fd) -> bool:
    """Whether field descriptor ``fd`` is repeated (``is_repeated``, or ``label`` on older protobuf runtimes)."""
    r = getattr(fd, "is_repeated", None)
    return r if r is not None else fd.label == fd.LABEL_REPEATED


# --------------------------------------------------------------------------- encode / decode

def encode(message: Message) -> bytes:
    """Serialize any wire message (deterministic field order)."""
    return message.SerializeToString(deterministic=True)


def parse(message_type: type, payload: bytes | bytearray | memoryview) -> tuple[Any, str | None]:
    """``(message, None)`` for a valid payload; else ``(message or None, why)``: the message
    as parsed when the bytes parse but belong to another schema, None when they do not parse."""
    msg = message_type()
    try:
        msg.ParseFromString(bytes(payload))
    except DecodeError as exc:
        return None, (f"payload does not parse as {message_type.DESCRIPTOR.full_name} "
                      f"({len(payload)} bytes): {exc}")
    return msg, schema_mismatch(msg)


def decode(message_type: type, payload: bytes | bytearray | memoryview) -> Any:
    """Parse ``payload`` as ``message_type``; raise :class:`WireError` with the reason."""
    msg, why = parse(message_type, payload)
    if why:
        raise WireError(why)
    return msg


def floats(values) -> list[float]:
    """A sequence (list, tuple, numpy array) as a list of floats: protobuf copies a list of
    Python floats several times faster than a numpy array."""
    return np.asarray(values, dtype=float).tolist()


def controller_hello(run_id: str, controller: str, version: str = "", pid: int = 0, layout_id: int = 0
                     ) -> ControllerHello:
    return ControllerHello(run_id=run_id, controller=controller, version=version, pid=pid, layout_id=layout_id,
                           protocol=PROTOCOL_REVISION)


def speaks_this_major(hello: ControllerHello) -> bool:
    """Whether a hello's protocol is this package's major version (an empty one is hil.v1.0)."""
    return not hello.protocol or hello.protocol.split(".")[:2] == PROTOCOL_VERSION.split(".")


def bridge_status(run_id: str, state: int | str, tick: int = 0, reason: str = "",
                  **counters: int) -> BridgeStatus:
    """``state``: a BridgeStatus.State value or its name ("RUNNING"); ``counters``:
    late_commands, missing_commands, rejected_commands, clamped_commands, ahead_commands,
    overrun_ticks."""
    if isinstance(state, str):
        state = BridgeStatus.State.Value(state.upper())
    return BridgeStatus(run_id=run_id, state=state, tick=tick, reason=reason, **counters)


def decode_sensors(payload: bytes, kind: Kind) -> StewartSensors | ArmSensors:
    """Controller side: parse a sensors payload of plant ``kind`` (raises WireError)."""
    return decode(_kind(kind)[0], payload)


def command(kind: Kind, seq: int, volts: Sequence[float], flags: int = 0, compute_time: float = 0.0,
            estimates: dict[str, Any] | None = None):
    """The command message of plant ``kind`` ("stewart": valve volts, "arm": amplifier volts);
    ``estimates`` (Stewart only): a dict of StewartEstimates fields (arrays or numbers)."""
    _, cls, field = _kind(kind)
    msg = cls(seq=seq, flags=flags, compute_time=compute_time, **{field: floats(volts)})
    if estimates:
        if kind != "stewart":
            raise ValueError("estimates are a StewartCommand field; the arm's command has none")
        msg.estimates.CopyFrom(StewartEstimates(**{k: v if np.ndim(v) == 0 else floats(v)
                                                   for k, v in estimates.items()}))
    return msg


def estimates_of(command: Message) -> StewartEstimates | None:
    """The StewartEstimates a command carries, or None (none sent, or an arm command)."""
    return command.estimates if "estimates" in command.DESCRIPTOR.fields_by_name and command.HasField("estimates") \
        else None


def sensors_type(kind: Kind) -> type:
    return _kind(kind)[0]


def _kind(kind: str) -> tuple[type, type, str]:
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown plant kind {kind!r}: one of {', '.join(KINDS)}") from None


__all__ = [
    "PROTOCOL_VERSION", "KINDS", "FLAG_FK_FAILED", "FINAL_STATES", "WireError", "StewartReference",
    "StewartSensors", "StewartCommand", "StewartEstimates", "ArmReference", "ArmSensors", "ArmCommand", "ControllerHello",
    "BridgeStatus", "ChannelSensors", "ChannelCommand", "Channel", "ChannelLayout", "Setting", "ControlRequest",
    "ControlReply", "Swap", "Change", "ViewFrame", "ViewRecord", "PROTOCOL_REVISION",
    "encode", "parse", "decode", "decode_sensors", "schema_mismatch", "command", "estimates_of", "controller_hello",
    "speaks_this_major", "bridge_status", "sensors_type",
]

"""The run log read back: the messages of an MCAP run log, decoded, as a stream.

:func:`stream_log` reads the file front to back with a non-seeking stream reader (it never
needs the summary), one chunk in memory at a time, and yields each message decoded with
mcap-protobuf-support's DecoderFactory.  It stops cleanly where a truncated or corrupt file
ends, and a message whose bytes do not decode is counted, not raised: the :class:`LogInfo`
it fills says what it could not read, and ``complete`` is True only for a whole log.

:func:`read_run_log` keeps every message of a short log in memory (:class:`RunLog`);
:func:`read_metadata` reads only the metadata records, skipping the chunks.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from io import BytesIO
from operator import attrgetter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
from google.protobuf.message import DecodeError
from google.protobuf.message import Message as _PbMessage
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap_protobuf.decoder import DecoderFactory

from io_bridge.log.writer import RUN_STATUS


class _StrictInput:
    """File wrapper whose short reads raise EndOfFile (mcap's reader only notices an
    empty read, so a record cut in the middle would otherwise come back short)."""

    def __init__(self, f):
        self._f = f
        self.offset = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.offset += len(data)
        if n is not None and n >= 0 and len(data) < n:
            raise EndOfFile()
        return data


@dataclass
class LogInfo:
    """What reading a log learned about the file besides its messages.

    ``schemas``: topic -> message type name; ``metadata``: name -> dict (a later record of
    the same name wins); ``has_footer``; ``truncated``: the file ended inside a record;
    ``error``: what stopped the reader early (None for a clean end); ``undecodable``: topic ->
    messages whose bytes did not decode as their schema; ``bytes_read``: offset of the end
    of the last whole record."""

    path: Path
    schemas: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    header: Header | None = None
    has_footer: bool = False
    truncated: bool = False
    error: str | None = None
    undecodable: Counter = field(default_factory=Counter)
    bytes_read: int = 0

    @property
    def complete(self) -> bool:
        """Footer and run_status read, and every message decoded."""
        return self.has_footer and RUN_STATUS in self.metadata and self.error is None and not self.undecodable

    @property
    def status(self) -> str | None:
        """The run_status record's status ("completed", "aborted", ...), None if absent."""
        return self.metadata.get(RUN_STATUS, {}).get("status")

    @property
    def problem(self) -> str:
        """Why the log is not complete, in a few words ("" when it is)."""
        if self.complete:
            return ""
        parts = [self.error] if self.error else []
        parts += [f"{n} {topic} message(s) do not decode" for topic, n in sorted(self.undecodable.items())]
        if not parts:
            parts.append("no run_status record" if self.has_footer else "no footer")
        return "; ".join(parts)


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length [bytes] of the record that follows
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time [ns], publish time [ns]
_CHUNK_RECORDS = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel}


def _chunk_records(chunk: Chunk, validate_crc: bool) -> list[Any]:
    """The records of a chunk: a Message as (channel id, log time [ns], data), a Schema or
    Channel as mcap's record.  mcap decompresses the chunk and checks its CRC; the walk over
    the records reads each message's head with one struct unpack (mcap's own walk makes one
    call per field, half the time of reading a log back)."""
    stream, size = get_chunk_data_stream(chunk, validate_crc=validate_crc)
    data = stream.read(size) if size else b""
    records, offset = [], 0
    while offset < size:
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        offset += _RECORD_HEAD.size
        end = offset + length
        if end > size:
            raise McapError(f"a record of {length} bytes runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, offset)
            records.append((channel_id, log_time, data[offset + _MESSAGE_HEAD.size:end]))
        elif opcode in _CHUNK_RECORDS:
            records.append(_CHUNK_RECORDS[opcode].read(ReadDataStream(BytesIO(data[offset:end]))))
        offset = end
    return records


def _records(f, info: LogInfo, chunks: bool = True, **options) -> Iterator[Any]:
    """The records of the open log ``f`` (``options``: mcap's StreamReader's) but its header,
    footer and metadata, which go into ``info`` with the bytes read, and with ``chunks`` the
    records inside each chunk (:func:`_chunk_records`) in its place; a cut end
    (``truncated``) or corrupt data (``error``) ends them where it breaks.  A file that is not
    MCAP at all raises McapError (InvalidMagic)."""
    stream = _StrictInput(f)
    records = StreamReader(stream, emit_chunks=True, **options).records
    validate_crc = options.get("validate_crcs", False)
    while True:
        try:
            record = next(records)
            inside = _chunk_records(record, validate_crc) if chunks and isinstance(record, Chunk) else None
        except StopIteration:
            return
        except EndOfFile:
            info.truncated = True
            return
        except Exception as exc:  # corrupt data (CRC, zstd): keep what came before
            if info.header is None:  # not an MCAP file at all (InvalidMagic, ...)
                raise
            info.error = f"{type(exc).__name__}: {exc}"
            return
        info.bytes_read = stream.offset
        if isinstance(record, Metadata):
            info.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Header):
            info.header = record
        elif isinstance(record, Footer):
            info.has_footer = True
        elif inside is not None:
            yield from inside
        elif isinstance(record, Message):  # outside a chunk
            yield record.channel_id, record.log_time, record.data
        else:
            yield record


def stream_log(path: str | os.PathLike, topics: Iterable[str] | None = None, info: LogInfo | None = None,
               validate_crcs: bool = True) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time [ns], decoded message) of every message on ``topics`` (None: all), in
    the order of the file, filling ``info`` as it reads.  A file that is not MCAP at all raises
    McapError (InvalidMagic); a truncated or corrupt one ends the stream where it breaks."""
    wanted = None if topics is None else set(topics)
    info = info if info is not None else LogInfo(Path(path))
    factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, Any]] = {}  # channel id -> (topic, decoder or None when not wanted)
    with open(path, "rb") as f:
        for record in _records(f, info, validate_crcs=validate_crcs):
            if isinstance(record, tuple):  # a message: (channel id, log time, data)
                channel_id, log_time, data = record
                channel = channels.get(channel_id)
                if channel is None:
                    info.error = f"a message on the unknown channel {channel_id}"
                    break
                topic, decoder = channel
                if decoder is not None:
                    try:
                        message = decoder(data)
                    except (DecodeError, ValueError):
                        info.undecodable[topic] += 1
                        continue
                    yield topic, log_time, message
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas.get(record.schema_id)
                info.schemas[record.topic] = schema.name if schema else ""
                keep = wanted is None or record.topic in wanted
                channels[record.id] = (record.topic, (factory.decoder_for(record.message_encoding, schema)
                                                      or bytes) if keep else None)
    if info.truncated and info.error is None:
        info.error = "the file ends inside a record (the run was killed, or the disk was full)"


def read_metadata(path: str | os.PathLike) -> LogInfo:
    """The metadata records (and header and footer) of a log, read without decompressing its
    chunks: cheap on a long log, and on a live run's log while it is written (its config, io,
    plant, run and layout records precede tick 0); a cut end stops it as :func:`stream_log`."""
    info = LogInfo(Path(path))
    with open(path, "rb") as f:
        for _ in _records(f, info, chunks=False):  # the chunks, skipped unread
            pass
    return info


@dataclass
class RunLog(LogInfo):
    """A short run log held in memory by :func:`read_run_log`: ``topics``: topic -> decoded
    messages in log-time order; ``log_times``: topic -> int64 ns array aligned with them."""

    topics: dict[str, list[Any]] = field(default_factory=dict)
    log_times: dict[str, np.ndarray] = field(default_factory=dict)

    def arrays(self, topic: str, fields: str | Iterable[str]) -> np.ndarray | dict[str, np.ndarray]:
        """Stack fields of every message on ``topic`` into numpy arrays.

        A repeated field gives an ``n_messages x n`` array, a scalar field a 1-D array of
        length ``n_messages``; nested fields with dots ("reference.pose").  ``fields`` a
        single name -> that array; a list of names -> dict name -> array.  A repeated field
        whose length differs between messages raises ValueError.
        """
        msgs = self.topics.get(topic)
        if msgs is None:
            raise KeyError(f"no topic {topic!r} in {self.path} (have: {sorted(self.topics)})")
        single = isinstance(fields, str)
        names = [fields] if single else list(fields)
        out = {name: _stack(msgs, name, topic) for name in names}
        return out[names[0]] if single else out


def _stack(msgs: list[Any], name: str, topic: str) -> np.ndarray:
    if not msgs:
        return np.zeros((0,))
    value = attrgetter(name)  # a dotted name reads a nested field
    try:
        first = value(msgs[0])
    except AttributeError:
        raise KeyError(f"{msgs[0].DESCRIPTOR.full_name} on {topic!r} has no field "
                       f"{name!r}") from None
    if isinstance(first, (int, float, bool)) and not isinstance(first, _PbMessage):
        dtype = (np.bool_ if isinstance(first, bool) else
                 np.int64 if isinstance(first, int) else np.float64)
        if dtype is np.int64 and any(value(m) >= 2**63 for m in msgs):
            dtype = np.uint64
        return np.fromiter(map(value, msgs), dtype=dtype, count=len(msgs))
    rows = list(map(value, msgs))
    lengths = {len(r) for r in rows}
    if len(lengths) != 1:
        raise ValueError(f"{topic!r}.{name}: lengths differ between messages "
                         f"({sorted(lengths)[:5]}...), cannot stack")
    n = lengths.pop()
    arr = np.empty((len(rows), n), dtype=np.float64)
    for i, r in enumerate(rows):
        arr[i, :] = r
    return arr


def read_run_log(path: str | os.PathLike, *, topics: Iterable[str] | None = None,
                 validate_crcs: bool = True) -> RunLog:
    """Every message on ``topics`` (None: all) of a short log, in memory and in log-time order
    (see :func:`stream_log` for what a broken file gives).  For a long log stream it instead."""
    log = RunLog(Path(path))
    rows: dict[str, list[tuple[int, int, Any]]] = {}  # topic -> (log time, order, message)
    for order, (topic, log_time, message) in enumerate(stream_log(path, topics, log, validate_crcs)):
        rows.setdefault(topic, []).append((log_time, order, message))
    for topic in log.schemas if topics is None else topics:  # a topic asked for but absent: no message
        rows.setdefault(topic, [])
    for topic, items in rows.items():
        items.sort(key=lambda x: (x[0], x[1]))  # log-time order, stable
        log.topics[topic] = [m for _, _, m in items]
        log.log_times[topic] = np.fromiter((t for t, _, _ in items), dtype=np.int64, count=len(items))
    return log

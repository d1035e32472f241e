"""The run log read back: every record of an MCAP run log, decoded.

:func:`read_run_log` reads the file front to back with a non-seeking stream reader (it
never needs the summary), decodes every message with mcap-protobuf-support's
DecoderFactory, and stops cleanly where a truncated file ends: ``complete`` is False and
everything in the chunks before the cut is returned.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from google.protobuf.message import Message as _PbMessage
from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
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
class RunLogAttachment:
    name: str
    media_type: str
    data: bytes
    log_time: int
    create_time: int


@dataclass
class RunLog:
    """A run log as read back by :func:`read_run_log`.

    ``topics``: topic -> decoded protobuf messages in log-time order; ``log_times``:
    topic -> int64 ns array aligned with it; ``schemas``: topic -> message type name;
    ``metadata``: name -> dict (a later record of the same name wins); ``attachments``;
    ``has_footer``; ``complete``: footer read *and* a run_status record present;
    ``truncated``: the file ended inside the data; ``error``: what stopped the reader early
    (None for a clean end); ``bytes_read``: offset of the end of the last whole record.
    """

    path: Path
    topics: dict[str, list[Any]] = field(default_factory=dict)
    log_times: dict[str, np.ndarray] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[RunLogAttachment] = field(default_factory=list)
    header: Header | None = None
    has_footer: bool = False
    truncated: bool = False
    error: str | None = None
    bytes_read: int = 0

    @property
    def complete(self) -> bool:
        return self.has_footer and RUN_STATUS in self.metadata

    @property
    def status(self) -> str | None:
        """The run_status record's status ("completed", "aborted", ...), None if absent."""
        return self.metadata.get(RUN_STATUS, {}).get("status")

    def attachment(self, name: str) -> RunLogAttachment:
        for a in self.attachments:
            if a.name == name:
                return a
        raise KeyError(f"no attachment {name!r} in {self.path}")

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


def _get_path(msg: Any, dotted: str) -> Any:
    value = msg
    for part in dotted.split("."):
        value = getattr(value, part)
    return value


def _stack(msgs: list[Any], name: str, topic: str) -> np.ndarray:
    if not msgs:
        return np.zeros((0,))
    try:
        first = _get_path(msgs[0], name)
    except AttributeError:
        raise KeyError(f"{msgs[0].DESCRIPTOR.full_name} on {topic!r} has no field "
                       f"{name!r}") from None
    if isinstance(first, (int, float, bool)) and not isinstance(first, _PbMessage):
        dtype = (np.bool_ if isinstance(first, bool) else
                 np.int64 if isinstance(first, int) else np.float64)
        if dtype is np.int64 and any(_get_path(m, name) >= 2**63 for m in msgs):
            dtype = np.uint64
        return np.fromiter((_get_path(m, name) for m in msgs), dtype=dtype, count=len(msgs))
    rows = [_get_path(m, name) for m in msgs]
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
    """Read a run log front to back; a truncated or killed run's file reads up to the last
    whole chunk, with ``complete`` False and no exception.  A file that is not MCAP at all
    raises McapError (InvalidMagic).

    ``topics``: decode only these topics (a long run has millions of messages; the others
    are skipped, not kept).  ``validate_crcs``: check each chunk's CRC.
    """
    wanted = None if topics is None else set(topics)
    log = RunLog(path=Path(path))
    factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    rows: dict[str, list[tuple[int, int, Any]]] = {}  # topic -> (log time, order, message)
    order = 0
    with open(log.path, "rb") as f:
        stream = _StrictInput(f)
        reader = StreamReader(stream, validate_crcs=validate_crcs)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except EndOfFile:
                log.truncated = True
                log.error = "file ends inside a record (truncated: run killed or still running)"
                break
            except Exception as exc:  # corrupt data (CRC, zstd): keep what came before
                if log.header is None:  # not an MCAP file at all (InvalidMagic, ...)
                    raise
                log.error = f"{type(exc).__name__}: {exc}"
                break
            if isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    log.error = f"message on unknown channel {record.channel_id}"
                    break
                if ch.topic in rows:
                    decoder = decoders[ch.id]
                    rows[ch.topic].append((record.log_time, order, record.data
                                           if decoder is None else decoder(record.data)))
                    order += 1
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                decoders[record.id] = factory.decoder_for(record.message_encoding, schema)
                log.schemas[record.topic] = schema.name if schema else ""
                if wanted is None or record.topic in wanted:
                    rows.setdefault(record.topic, [])
            elif isinstance(record, Metadata):
                log.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                log.attachments.append(RunLogAttachment(
                    record.name, record.media_type, bytes(record.data), record.log_time,
                    record.create_time))
            elif isinstance(record, Header):
                log.header = record
            elif isinstance(record, Footer):
                log.has_footer = True
            log.bytes_read = stream.offset

    for topic, items in rows.items():
        items.sort(key=lambda x: (x[0], x[1]))  # log-time order, stable
        log.topics[topic] = [m for _, _, m in items]
        log.log_times[topic] = np.fromiter((t for t, _, _ in items), dtype=np.int64,
                                           count=len(items))
    return log

"""The run log: one MCAP file per run, protobuf-encoded and self-describing.

Writing
-------
:class:`RunLogWriter` wraps mcap-protobuf-support's writer.  Every protobuf message type
(ours from wire.proto / log.proto, Foxglove's well-known ones) gets its schema (a
FileDescriptorSet) and channel on first use, so Foxglove and rerun open the file without
project code.

- Chunks are zstd-compressed and about :data:`DEFAULT_CHUNK_SIZE` bytes uncompressed,
  about 45 ticks of a 1 kHz Stewart run (~1.4 kB of records per tick).  Closing a chunk
  (message indexes, zstd, which holds the GIL) stalls the caller in proportion to its size:
  measured 0.55 ms at 64 kB against 19.8 ms at 2 MB, for 1 % more bytes.
- The file is written through an unbuffered OS file descriptor, and the MCAP writer only
  writes whole records (a finished chunk with its message indexes, a metadata record, an
  attachment), so as soon as a chunk is complete it is in the kernel: a run that is killed
  (even SIGKILL) leaves a file readable by :func:`read_run_log` up to its last completed
  chunk, losing at most the chunk in progress.  It is not fsync'ed per chunk (power loss is
  out of scope); :meth:`RunLogWriter.close` fsyncs.
- Timestamps are nanoseconds.  Data channels take ``log_time = simulated time in ns`` and,
  unless given, ``publish_time = log_time``; the per-topic ``sequence`` counts from 0.  So
  two lockstep runs of the same configuration produce byte-identical data messages (and
  chunks); wall-clock facts belong in metadata or in TickTiming messages.
- :meth:`RunLogWriter.close` writes a final metadata record ``run_status``
  (``{"status": ..., ...}``), then the summary and footer.

Reading
-------
:func:`read_run_log` reads the file front to back with a non-seeking stream reader (it
never needs the summary), decodes every message with mcap-protobuf-support's
DecoderFactory, and stops cleanly where a truncated file ends: ``complete`` is False and
everything in the chunks before the cut is returned.

Foxglove well-known schemas
---------------------------
- ``/tf``: ``foxglove.FrameTransform`` parent "base" -> child "top" from a pose
  ``[x, y, z, alpha, beta, gamma]`` with ``R = Rx(alpha) Ry(beta) Rz(gamma)``, i.e. scipy's
  *intrinsic* ``from_euler("XYZ", [alpha, beta, gamma])`` (intrinsic rotations compose by
  right-multiplication: Rx, then about the new y, then about the newest z).
- ``/scene``: ``foxglove.SceneUpdate`` with one entity "legs": six line primitives from
  the base joints to the top joints (points in the base = world frame), each coloured by
  its force on a diverging scale (blue = pulling/negative, grey = 0, red = pushing/positive).
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from google.protobuf.message import Message as _PbMessage
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.writer import Writer as _ProtobufWriter

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

#: Uncompressed chunk size, bytes: small enough that closing a chunk stays within half a
#: 1 ms tick (see the module docstring).
DEFAULT_CHUNK_SIZE = 64 * 1024
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
RUN_STATUS = "run_status"
PROFILE = ""  # no ROS profile: plain protobuf channels

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


# --------------------------------------------------------------------------- output file

class _WriteThroughFile:
    """A binary output file with no user-space buffer: each write() reaches the kernel.

    The MCAP writer buffers records itself and calls write() once per finished record
    group, so this costs a few syscalls per chunk, and a killed process loses nothing that
    write() returned from.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)  # never over an existing log
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        total = len(view)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        if self._fd >= 0:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    @property
    def closed(self) -> bool:
        return self._fd < 0


# --------------------------------------------------------------------------- Foxglove helpers

def _timestamp(time_ns: int) -> Timestamp:
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return Timestamp(seconds=sec, nanos=nsec)


def pose_quaternion(pose: Sequence[float]) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` of ``R = Rx(alpha) Ry(beta) Rz(gamma)`` for a pose
    ``[x, y, z, alpha, beta, gamma]`` (scipy intrinsic "XYZ"): q = q_x(alpha) q_y(beta) q_z(gamma),
    in closed form (it runs in the bridge loop; scipy's Rotation costs 25 us a call)."""
    sa, ca = math.sin(0.5 * pose[3]), math.cos(0.5 * pose[3])
    sb, cb = math.sin(0.5 * pose[4]), math.cos(0.5 * pose[4])
    sg, cg = math.sin(0.5 * pose[5]), math.cos(0.5 * pose[5])
    return np.array([sa * cb * cg + ca * sb * sg, ca * sb * cg - sa * cb * sg,
                     ca * cb * sg + sa * sb * cg, ca * cb * cg - sa * sb * sg])


def frame_transform(pose: Sequence[float], time_ns: int, parent: str = "base",
                    child: str = "top") -> FrameTransform:
    """foxglove.FrameTransform parent -> child for a pose [x, y, z, alpha, beta, gamma]."""
    if len(pose) != 6:
        raise ValueError(f"pose needs 6 values [x, y, z, alpha, beta, gamma], got {len(pose)}")
    qx, qy, qz, qw = (float(v) for v in pose_quaternion(pose))
    return FrameTransform(
        timestamp=_timestamp(time_ns), parent_frame_id=parent, child_frame_id=child,
        translation=Vector3(x=float(pose[0]), y=float(pose[1]), z=float(pose[2])),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))


_GREY = np.array([0.75, 0.75, 0.75])
_RED = np.array([0.85, 0.10, 0.10])
_BLUE = np.array([0.10, 0.30, 0.90])


def force_colors(forces, scale: float) -> np.ndarray:
    """RGBA in [0, 1], shape (..., 4), of forces on a diverging scale: -scale blue, 0 grey,
    +scale red (clipped); a non-finite force is magenta."""
    f = np.asarray(forces, dtype=float)
    t = np.clip(np.nan_to_num(f / scale if scale > 0 else 0.0 * f), -1.0, 1.0)[..., None]
    rgb = _GREY + np.abs(t) * (np.where(t >= 0, _RED, _BLUE) - _GREY)
    rgb[~np.isfinite(f)] = (1.0, 0.0, 1.0)
    return np.concatenate([rgb, np.ones(rgb.shape[:-1] + (1,))], axis=-1)


def legs_scene_update(base_points: Sequence[Sequence[float]],
                      top_points: Sequence[Sequence[float]], forces: Sequence[float],
                      time_ns: int, *, force_scale: float, frame_id: str = "base",
                      thickness: float = 0.02, entity_id: str = "legs") -> SceneUpdate:
    """foxglove.SceneUpdate: one entity with a line per leg, base joint -> top joint.

    ``base_points``/``top_points``: n x 3 joint positions in ``frame_id`` (the base = world
    frame), ``forces``: n values coloured by :func:`force_colors` on ``force_scale``.
    """
    base = np.asarray(base_points, dtype=float)
    top = np.asarray(top_points, dtype=float)
    f = np.asarray(forces, dtype=float).reshape(-1)
    if base.ndim != 2 or base.shape[1] != 3 or top.shape != base.shape or f.shape[0] != base.shape[0]:
        raise ValueError(f"legs_scene_update needs n x 3 base and top points and n forces, "
                         f"got {base.shape}, {top.shape}, {f.shape}")
    lines = []
    for b, t, (r, g, bl, a) in zip(base.tolist(), top.tolist(), force_colors(f, force_scale).tolist()):
        lines.append(LinePrimitive(
            type=LinePrimitive.LINE_LIST, thickness=thickness, scale_invariant=False,
            points=[Point3(x=b[0], y=b[1], z=b[2]), Point3(x=t[0], y=t[1], z=t[2])],
            color=Color(r=r, g=g, b=bl, a=a)))
    entity = SceneEntity(timestamp=_timestamp(time_ns), frame_id=frame_id, id=entity_id,
                         lines=lines)
    return SceneUpdate(entities=[entity])


# --------------------------------------------------------------------------- writer

class RunLogWriter:
    """Writes one run's MCAP log (see the module docstring); an existing file at ``path`` is
    never overwritten (FileExistsError)."""

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd"):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}")
        if chunk_size <= 0:
            raise ValueError("chunk_size must be positive")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _WriteThroughFile(self.path)
        try:
            self._writer = _ProtobufWriter(self._file, chunk_size=chunk_size,
                                           compression=_COMPRESSION[compression],
                                           profile=PROFILE)
        except BaseException:
            self._file.close()
            raise
        self._sequence: dict[str, int] = defaultdict(int)
        self.message_count = 0
        self.status: str | None = None

    @property
    def closed(self) -> bool:
        return self.status is not None

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f"run log {self.path} is closed ({self.status})")

    def write(self, topic: str, message: _PbMessage, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append ``message`` on ``topic``; the first message of a topic registers its
        schema and channel (one protobuf type per topic)."""
        self._check_open()
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError(f"log time must be >= 0 ns, got {log_time_ns}")
        seq = self._sequence[topic]
        self._writer.write_message(
            topic, message, log_time=log_time_ns,
            publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
            sequence=seq & 0xFFFFFFFF)
        self._sequence[topic] = seq + 1
        self.message_count += 1

    def write_frame_transform(self, pose: Sequence[float], log_time_ns: int, *,
                              parent: str = "base", child: str = "top",
                              topic: str = TF_TOPIC) -> FrameTransform:
        msg = frame_transform(pose, log_time_ns, parent, child)
        self.write(topic, msg, log_time_ns)
        return msg

    def write_legs(self, base_points, top_points, forces, log_time_ns: int, *,
                   force_scale: float, frame_id: str = "base", thickness: float = 0.02,
                   topic: str = SCENE_TOPIC) -> SceneUpdate:
        msg = legs_scene_update(base_points, top_points, forces, log_time_ns,
                                force_scale=force_scale, frame_id=frame_id,
                                thickness=thickness)
        self.write(topic, msg, log_time_ns)
        return msg

    def write_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """A metadata record (written at once, outside chunks); values are str()-ed."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else str(v)
                                         for k, v in data.items()})

    def write_attachment(self, name: str, data: bytes, media_type: str, *,
                         log_time_ns: int = 0, create_time_ns: int = 0) -> None:
        """An attachment (e.g. the run config as "application/toml"), written at once."""
        self._check_open()
        self._writer.add_attachment(create_time=int(create_time_ns), log_time=int(log_time_ns),
                                    name=name, media_type=media_type, data=bytes(data))

    def close(self, status: str = "completed", **details: Any) -> None:
        """Write the ``run_status`` metadata ({"status": status, **details}), the summary
        and footer, fsync and close.  A second call does nothing."""
        if self.closed:
            return
        try:
            self._writer.add_metadata(RUN_STATUS, {"status": str(status), **{
                str(k): str(v) for k, v in details.items()}})
            self._writer.finish()
            self._file.fsync()
        finally:
            self.status = str(status)
            self._file.close()

    def __enter__(self) -> "RunLogWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("completed")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("aborted", reason="KeyboardInterrupt")
        else:
            self.close("failed", reason=f"{exc_type.__name__}: {exc}")


# --------------------------------------------------------------------------- reader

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


__all__ = [
    "DEFAULT_CHUNK_SIZE", "TF_TOPIC", "SCENE_TOPIC", "RUN_STATUS", "RunLogWriter", "RunLog",
    "RunLogAttachment", "read_run_log", "frame_transform", "pose_quaternion",
    "legs_scene_update", "force_colors",
]

"""The run log's writer: one MCAP file per run, protobuf-encoded and self-describing.

:class:`RunLogWriter` wraps mcap-protobuf-support's writer.  Every protobuf message type
(ours from wire.proto / log.proto, Foxglove's well-known ones) gets its schema (a
FileDescriptorSet) and channel on first use, so Foxglove and rerun open the file without
project code.

- No per-message index records (:data:`INDEX_TYPES`); chunks are zstd-compressed and about :data:`DEFAULT_CHUNK_SIZE` bytes uncompressed,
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

The 3D scene's messages are built in ``scene.py``; ``reader.py`` reads a log back.
"""

from __future__ import annotations

import os
from collections import defaultdict
from importlib.metadata import version
from pathlib import Path
from typing import Any, Mapping, Sequence

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message as _PbMessage
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as _McapWriter
from mcap_protobuf.schema import register_schema

from io_bridge.errors import HilError
from io_bridge.log.scene import SCENE_TOPIC, TF_TOPIC, frame_transform, legs_scene_update

#: Uncompressed chunk size, bytes: small enough that closing a chunk stays within half a
#: 1 ms tick (see the module docstring).
DEFAULT_CHUNK_SIZE = 64 * 1024
RUN_STATUS = "run_status"
PROFILE = ""  # no ROS profile: plain protobuf channels
LIBRARY = f"hil-cosim/{version('hil-cosim')} mcap-python/{version('mcap')}"  # the header's writer field

#: Indexes written: chunk, metadata and attachment indexes, no per-message indexes (optional in
#: MCAP; 16 bytes per message, uncompressed: 7 % of a Stewart run's file).  Readers find a
#: chunk by its time range in the chunk index and scan it.
INDEX_TYPES = IndexType.CHUNK | IndexType.METADATA | IndexType.ATTACHMENT

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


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


class LogWriteError(HilError):
    """The log file refused a write (disk full, file too large, I/O error); the message says why."""


class RunLogWriter:
    """Writes one run's MCAP log (see the module docstring); an existing file at ``path`` is
    never overwritten (FileExistsError).

    A write the file refuses (a full disk) raises :class:`LogWriteError` once and leaves the
    writer broken: the file is closed where it stands, readable up to its last complete
    record, and every later write raises the same error without touching it."""

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd"):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}")
        if chunk_size <= 0:
            raise ValueError("chunk_size must be positive")
        self.path = Path(path)
        self._file = _WriteThroughFile(self.path)
        try:
            self._writer = _McapWriter(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                                       index_types=INDEX_TYPES)
            self._writer.start(profile=PROFILE, library=LIBRARY)
        except BaseException:
            self._file.close()
            raise
        self._sequence: dict[str, int] = defaultdict(int)
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, message type name)
        self.message_count = 0
        self.status: str | None = None
        self.error: LogWriteError | None = None

    @property
    def closed(self) -> bool:
        return self.status is not None

    def _check_open(self) -> None:
        if self.error is not None:
            raise self.error
        if self.closed:
            raise ValueError(f"run log {self.path} is closed ({self.status})")

    def _broken(self, exc: OSError) -> LogWriteError:
        self.error = LogWriteError(f"{self.path}: {exc.strerror or exc}")
        self._file.close()
        return self.error

    def write(self, topic: str, message: _PbMessage, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append ``message`` on ``topic``; the first message of a topic registers its
        schema and channel (one protobuf type per topic)."""
        self._check_open()
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError(f"log time must be >= 0 ns, got {log_time_ns}")
        seq = self._sequence[topic]
        try:
            self._writer.add_message(
                self._channel(topic, message), log_time=log_time_ns, data=message.SerializeToString(),
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=seq & 0xFFFFFFFF)
        except OSError as exc:
            raise self._broken(exc) from None
        self._sequence[topic] = seq + 1
        self.message_count += 1

    def _channel(self, topic: str, message: _PbMessage) -> int:
        """The channel id of ``topic``, registering its schema and channel on first use."""
        name = message.DESCRIPTOR.full_name
        known = self._channels.get(topic)
        if known is None:
            schema_id = register_schema(self._writer, type(message))
            known = self._channels[topic] = (self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_id), name)
        elif known[1] != name:
            raise ValueError(f"topic '{topic}' has type {known[1]}, cannot write a {name}")
        return known[0]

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
        try:
            self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else str(v)
                                             for k, v in data.items()})
        except OSError as exc:
            raise self._broken(exc) from None

    def close(self, status: str = "completed", **details: Any) -> None:
        """Write the ``run_status`` metadata ({"status": status, **details}), the summary
        and footer, fsync and close.  Never raises: a file that refuses the writes is left
        readable up to its last complete record (:attr:`error` says why).  A second call
        does nothing."""
        if self.closed:
            return
        self.status = str(status)
        if self.error is not None:
            return
        try:
            self._writer.add_metadata(RUN_STATUS, {"status": str(status), **{
                str(k): str(v) for k, v in details.items()}})
            self._writer.finish()
            self._file.fsync()
        except OSError as exc:
            self._broken(exc)
        finally:
            self._file.close()

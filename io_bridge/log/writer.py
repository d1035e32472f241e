"""The run log's writer: one MCAP file per run, protobuf-encoded and self-describing.

:class:`RunLogWriter` wraps mcap-protobuf-support's writer.  Every protobuf message type
(ours from wire.proto / log.proto, Foxglove's well-known ones) gets its schema (a
FileDescriptorSet) and channel on first use, so Foxglove and rerun open the file without
project code.

- **Off the caller's thread.**  ``write`` serialises the message and queues it;
  ``write_later`` queues a function that builds a tick's messages.  One writer thread
  (``hil-log``; the bridge runs it pinned with its loop, one SCHED_FIFO priority below it)
  builds, serialises and numbers them and hands them to the MCAP writer in the order they
  were queued, so the file is the same bytes as if they were written in place.  A
  :meth:`RunLogWriter.batch` queues a tick's records as one hand-over at its end: the thread
  then works while the loop sleeps or waits, and closing a chunk (zstd and crc32 release the
  GIL, so does the write) does not stall the tick.  At most :data:`MAX_BACKLOG` hand-overs
  wait; a writer further behind (a stalled disk) makes the next write wait for it rather
  than lose records.
- No per-message index records (:data:`INDEX_TYPES`); chunks are zstd-compressed and about
  :data:`DEFAULT_CHUNK_SIZE` bytes uncompressed, about 45 ticks of a 1 kHz Stewart run
  (~1.4 kB of records per tick).
- The file is written through an unbuffered OS file descriptor, and the MCAP writer only
  writes whole records (a finished chunk with its message indexes, a metadata record, an
  attachment), so as soon as a chunk is complete it is in the kernel: a run that is killed
  (even SIGKILL) leaves a file readable by :func:`read_run_log` up to its last completed
  chunk, losing the chunk in progress and what the thread had not taken yet (it keeps up
  within a tick).  It is not fsync'ed per chunk (power loss is out of scope);
  :meth:`RunLogWriter.close` fsyncs.
- Timestamps are nanoseconds.  Data channels take ``log_time = simulated time in ns`` and,
  unless given, ``publish_time = log_time``; the per-topic ``sequence`` counts from 0.  So
  two lockstep runs of the same configuration produce byte-identical data messages (and
  chunks); wall-clock facts belong in metadata or in TickTiming messages.
- A **tap** (:attr:`RunLogWriter.tap`, the live view's frames) is shown the records on the
  writer thread as they are written: a list of (topic, message type's full name, serialised
  bytes, log time [ns]), one tick's records for a ``write_later``, one record for a ``write``.
  It must not block; one that raises is dropped, and the log goes on whole.
- :meth:`RunLogWriter.close` writes a final metadata record ``run_status``
  (``{"status": ..., ...}``), then the summary and footer.

The 3D scene's messages are built in ``scene.py``; ``reader.py`` reads a log back.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import defaultdict
from contextlib import contextmanager
from importlib.metadata import version
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from google.protobuf.message import Message as _PbMessage
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as _McapWriter
from mcap_protobuf.schema import register_schema

from io_bridge.errors import HilError

#: Uncompressed chunk size, bytes: closing a chunk takes time in proportion to its size
#: (measured in the caller's thread: 0.55 ms at 64 kB against 19.8 ms at 2 MB, for 1 % more bytes).
DEFAULT_CHUNK_SIZE = 64 * 1024
MAX_BACKLOG = 4096  # hand-overs queued for the writer thread before a write waits for it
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


def _strings(data: Mapping[str, Any]) -> dict[str, str]:
    """A metadata record's map: keys and values str()-ed."""
    return {str(k): str(v) for k, v in data.items()}


class LogWriteError(HilError):
    """The log file refused a write (disk full, file too large, I/O error); the message says why."""


class RunLogWriter:
    """Writes one run's MCAP log (see the module docstring); an existing file at ``path`` is
    never overwritten (FileExistsError).

    A write the file refuses (a full disk) makes the next ``write`` (or ``write_metadata``)
    raise :class:`LogWriteError`, and every later one the same error without touching the
    file, which is closed where it stands, readable up to its last complete record."""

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
        self._sequence: dict[str, int] = defaultdict(int)  # topic -> next sequence (the thread's)
        self._types: dict[str, str] = {}  # topic -> message type name
        self._channels: dict[str, int] = {}  # topic -> channel id (the thread's)
        self._batch: list | None = None  # records of the open batch, handed over at its end
        self._queue: queue.SimpleQueue = queue.SimpleQueue()  # lists of records; None: closing
        self.message_count = 0  # messages written (by the thread)
        #: shown every record once written, on the writer thread (the module docstring); None: none
        self.tap: Callable[[list], None] | None = None
        self.status: str | None = None
        self.error: LogWriteError | None = None
        self._thread = threading.Thread(target=self._drain, name="hil-log", daemon=True)
        self._thread.start()

    @property
    def closed(self) -> bool:
        return self.status is not None

    @property
    def thread_id(self) -> int | None:
        """The writer thread's native id (the bridge runs it below its loop, on the loop's core)."""
        return self._thread.native_id

    def _check_open(self) -> None:
        if self.error is not None:
            raise self.error
        if self.closed:
            raise ValueError(f"run log {self.path} is closed ({self.status})")

    def _check_type(self, topic: str, message: _PbMessage) -> None:
        name = message.DESCRIPTOR.full_name
        known = self._types.setdefault(topic, name)
        if known != name:
            raise ValueError(f"topic '{topic}' has type {known}, cannot write a {name}")

    def _broken(self, why: str) -> None:
        self.error = LogWriteError(f"{self.path}: {why}")
        self._file.close()

    # ---- the writer thread ----

    def _drain(self) -> None:
        """Write the hand-overs in their order until the ``None`` that :meth:`close` queues;
        after a refused write, drop the rest."""
        while (records := self._queue.get()) is not None:
            if self._file.closed:
                continue
            try:
                for record in records:
                    if record[0] == "metadata":
                        self._writer.add_metadata(record[1], record[2])
                    elif record[0] == "message":
                        self._add(*record[1:])
                        if self.tap is not None:
                            self._tapped([(record[1], record[2].DESCRIPTOR.full_name, record[3], record[4])])
                    else:  # "build": the records a function returns
                        built = [] if self.tap is not None else None
                        for topic, message, log_time in record[1](*record[2]):
                            self._check_type(topic, message)
                            data = message.SerializeToString()
                            self._add(topic, type(message), data, log_time, log_time)
                            if built is not None:
                                built.append((topic, message.DESCRIPTOR.full_name, data, log_time))
                        if built:
                            self._tapped(built)
            except OSError as exc:
                self._broken(exc.strerror or str(exc))
            except Exception as exc:  # a record that cannot be built: the caller's next write says so
                self.error = self.error or LogWriteError(f"{self.path}: a record could not be built ({exc!r})")

    def _tapped(self, records: list) -> None:
        """Show the records just written to :attr:`tap`; one that raises is dropped, never a record."""
        try:
            self.tap(records)
        except Exception:
            self.tap = None

    def _add(self, topic: str, message_type, data: bytes, log_time: int, publish_time: int) -> None:
        """One message into the MCAP writer, with the topic's next sequence number."""
        seq = self._sequence[topic]
        self._writer.add_message(self._channel(topic, message_type), log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=seq & 0xFFFFFFFF)
        self._sequence[topic] = seq + 1
        self.message_count += 1

    def _channel(self, topic: str, message_type) -> int:
        """The channel id of ``topic``, registering its schema and channel on first use."""
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = register_schema(self._writer, message_type)
            channel = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_id)
        return channel

    # ---- the caller's side ----

    def _put(self, records: list) -> None:
        while self._queue.qsize() >= MAX_BACKLOG and self.error is None:
            time.sleep(1e-3)  # the thread is behind (a stalled disk): wait for it, lose nothing
        self._queue.put(records)

    def _hand_over(self, record: tuple) -> None:
        if self._batch is not None:
            self._batch.append(record)
        else:
            self._put([record])

    @contextmanager
    def batch(self):
        """The records written inside go to the writer thread together, at the end (a tick's:
        the thread then writes them while the loop waits)."""
        if self._batch is not None:  # nested: the outer batch hands them over
            yield
            return
        self._batch = []
        try:
            yield
        finally:
            records, self._batch = self._batch, None
            if records:
                self._put(records)

    def write(self, topic: str, message: _PbMessage, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append ``message`` on ``topic`` (serialised now, written by the thread); the first
        message of a topic registers its schema and channel (one protobuf type per topic)."""
        self._check_open()
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError(f"log time must be >= 0 ns, got {log_time_ns}")
        self._check_type(topic, message)
        self._hand_over(("message", topic, type(message), message.SerializeToString(), log_time_ns,
                         log_time_ns if publish_time_ns is None else int(publish_time_ns)))

    def write_later(self, build: Callable[..., Iterable[tuple[str, _PbMessage, int]]], *args) -> None:
        """Append the records ``build(*args)`` returns, (topic, message, log time [ns]) each,
        building and serialising them on the writer thread: the caller pays only the hand-over.
        ``build`` must use only its arguments, which the caller no longer changes.  If it
        raises, the rest of its records are dropped and every later write raises
        :class:`LogWriteError` with the reason; :meth:`close` still ends the file whole."""
        self._check_open()
        self._hand_over(("build", build, args))

    def write_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """A metadata record (outside chunks, in its place among the records); values are str()-ed."""
        self._check_open()
        self._hand_over(("metadata", name, _strings(data)))

    def close(self, status: str = "completed", **details: Any) -> None:
        """Write the ``run_status`` metadata ({"status": status, **details}) after everything
        queued, then the summary and footer, fsync and close.  Never raises: a file that
        refuses the writes is left readable up to its last complete record (:attr:`error`
        says why).  A second call does nothing."""
        if self.closed:
            return
        self.status = str(status)
        self._queue.put([("metadata", RUN_STATUS, _strings({"status": status, **details}))])
        self._queue.put(None)
        self._thread.join()
        if self._file.closed:  # the disk refused a write
            return
        try:
            self._writer.finish()
            self._file.fsync()
        except OSError as exc:
            self._broken(exc.strerror or str(exc))
        finally:
            self._file.close()
